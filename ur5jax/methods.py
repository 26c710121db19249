"""The thesis's three methods (chapter 6) as encodings + seeding + one population evaluator.

- direct (thesis "original method"): waypoints and intervals optimised together.
- incremental (thesis method 2): joint increments dq^k and intervals; a variation of dq^k
  moves every later waypoint with it.
- two_layer (thesis method 1): HRRT fixes the waypoints (thesis 6.3.1, SPEC.md section 8),
  MOEA/D then optimises the N + 1 intervals only.
- hybrid (beyond the thesis, its outlook 7.2): the incremental encoding, a first
  population from many HRRT trees grown at once plus the straight line (initialisation
  "trees"), and MOEA/D whose subproblems are refined by gradient steps through the
  differentiable evaluator (ur5jax.refine.run, `run_chunk`).

Any optimiser of ur5jax.optim runs on the thesis methods: the method only says what x
means, how the first population is drawn, and how x is scored; hybrid runs MOEA/D.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ur5jax import encodings, hrrt, optim, problem
from ur5jax.encodings import Encoding
from ur5jax.hrrt import HRRTConfig, HRRTResult
from ur5jax.refine import HybridConfig, run as run_hybrid
from ur5jax.robot import Robot
from ur5jax.scene import Scene

ENCODING_OF = {"direct": "direct", "incremental": "incremental", "two_layer": "two_layer", "hybrid": "incremental"}
"""The encoding (SPEC.md section 5) of every method."""
SEEDING = {"hybrid": "trees"}
"""Methods that always draw their first population one way (else the sweep's initialisation)."""
INTERVAL_NOISE = 0.3  # log-normal spread of seeded intervals: exp(N(0, 0.3)) in [0.55, 1.8] (1 sigma)
FASTEST_SHARE = 0.125  # "trees": the tree paths' durations fall log-uniformly to duration / 8 (a choice, not tuned)
STRAIGHT_ROWS = 1  # "trees": rows 0 .. STRAIGHT_ROWS - 1 (the energy end) keep the straight population's rows


@dataclasses.dataclass(frozen=True, eq=False)
class Method:
    """One method on one scene: what x means and how it is scored.

    evaluate: the jitted population evaluator x (P, n) -> (f (P, 2), cv (P,)).  plan: the HRRT result the waypoints came
    from (two_layer, or any method seeded with "hrrt"), else None.
    """

    name: str
    scene: Scene
    encoding: Encoding
    evaluate: Callable
    plan: HRRTResult | None


def make_encoding(name: str, scene: Scene, robot: Robot, *, n_waypoints: int, dq_max: float, h_min: float,
                  h_max: float, plan: HRRTResult | None = None) -> Encoding:
    """The encoding of method `name` (ENCODING_OF) on `scene` with the bounds of SPEC.md section 5."""
    fixed = None
    if name == "two_layer":
        if plan is None:
            raise ValueError("two_layer needs the HRRT waypoints (plan)")
        fixed = jnp.asarray(plan.waypoints, scene.q_start.dtype)
    if name not in ENCODING_OF:
        raise ValueError(f"unknown method {name!r}; choose one of {', '.join(ENCODING_OF)}")
    return encodings.make_encoding(
        ENCODING_OF[name], n_waypoints, scene.q_start, scene.q_goal, fixed_waypoints=fixed,
        q_lower=np.asarray(robot.joint_lower), q_upper=np.asarray(robot.joint_upper),
        dq_max=dq_max, h_min=h_min, h_max=h_max,
    )


def prepare(robot: Robot, scene: Scene, name: str, *, n_waypoints: int, problem_config: problem.ProblemConfig,
            dq_max: float = 0.5, h_min: float = 0.01, h_max: float = 2.0, plan: HRRTResult | None = None) -> Method:
    """Build the method `name` on `scene` (plan: HRRT result, needed by two_layer)."""
    encoding = make_encoding(name, scene, robot, n_waypoints=n_waypoints, dq_max=dq_max, h_min=h_min, h_max=h_max, plan=plan)
    return Method(
        name=name,
        scene=scene,
        encoding=encoding,
        evaluate=problem.make_evaluator(robot, scene, encoding, problem_config),
        plan=plan,
    )


def seed_vector(method: Method, initialisation: str, duration: float) -> jax.Array:
    """The noise-free seed path as a decision vector (n,).

    "straight": the straight joint-space line (two_layer: the HRRT waypoints); "hrrt":
    the HRRT waypoints for every encoding.  Intervals split `duration` in proportion to
    the segments' joint-space lengths (encodings.initial_guess).
    """
    enc = method.encoding
    if initialisation == "hrrt" and enc.name != "two_layer":
        if method.plan is None:
            raise ValueError("initialisation 'hrrt' needs an HRRT plan")
        return path_vector(enc, method.plan.waypoints, duration)
    return encodings.initial_guess(enc, duration)


def path_vector(encoding: Encoding, waypoints, duration) -> jax.Array:
    """The decision vector (n,) of the path through `waypoints` (N, 6) rad (start and goal
    excluded) taking `duration` s, the intervals in proportion to the segments' joint-space
    lengths (encodings.initial_guess), clipped to the bounds."""
    n_h = encoding.n_waypoints + 1
    along = encodings.make_encoding(
        "two_layer", encoding.n_waypoints, encoding.q_start, encoding.q_goal,
        fixed_waypoints=jnp.asarray(waypoints, encoding.q_start.dtype),
        h_min=float(np.asarray(encoding.lower)[-n_h]), h_max=float(np.asarray(encoding.upper)[-n_h]),
    )
    full, intervals = encodings.decode(along, encodings.initial_guess(along, duration))
    return jnp.clip(encodings.encode(encoding, full, intervals), encoding.lower, encoding.upper)


def tree_paths(robot: Robot, scene: Scene, key, n_trees: int, planner: HRRTConfig,
               n_waypoints: int) -> tuple[jax.Array, jax.Array]:
    """Grow `n_trees` HRRTs at once (hrrt.plan_batch, keys split from `key`), every tree to
    its own end (planner.enough = None) and every path shortcut.

    Returns:
      waypoints (T, N, 6) rad, the shortcut paths resampled to N waypoints, shortest
      first, then the trees that failed; and found () int32, how many reached the goal.
    """
    plans = hrrt.plan_batch(robot, scene, jax.random.split(key, n_trees),
                            dataclasses.replace(planner, enough=None), n_waypoints)
    success = plans.trees.success[plans.kept]                                         # (T,) bool
    order = jnp.argsort(jnp.where(success, plans.shortened.length, jnp.inf), stable=True)
    return plans.waypoints[order], jnp.sum(success, dtype=jnp.int32)


def _tree_population(method: Method, key, population: int, *, noise: float, duration: float,
                     trees: tuple[jax.Array, jax.Array]) -> jax.Array:
    """The "trees" first population (P, n): see `initial_population`."""
    waypoints, found = trees                                                         # (T, N, 6), ()
    rows = jnp.arange(population)
    rank = population - 1 - rows                                                     # (P,) 0 at row P - 1
    durations = duration * FASTEST_SHARE ** (rows / max(population - 1, 1))           # (P,) s
    paths = waypoints[jnp.minimum(rank, waypoints.shape[0] - 1)]                      # (P, N, 6)
    seeded = jax.vmap(lambda w, d: path_vector(method.encoding, w, d))(paths, durations)
    straight = initial_population(method, key, population, initialisation="straight", noise=noise, duration=duration)
    return jnp.where(((rank < found) & (rows >= STRAIGHT_ROWS))[:, None], seeded, straight)


def initial_population(method: Method, key, population: int, *, initialisation: str, noise: float,
                       duration: float, trees: tuple[jax.Array, jax.Array] | None = None) -> jax.Array:
    """The first population (P, n), deterministic in `key` (and `trees`).

    "uniform": uniform in the bounds (the thesis).  "trees" (hybrid's): `trees` is what
    `tree_paths` returned; of the k trees that reached the goal, row P - 1 - j takes the
    j-th shortest path (j < k), timed to duration x 8^(-i / (P - 1)) at row i (a spread
    of durations, so the seeds cover the time axis of the front), except rows below
    STRAIGHT_ROWS; the other rows are the "straight" population, row 0 the noise-free
    straight line.  MOEA/D's subproblem i weighs time by i / (P - 1), so the short
    collision-free paths start at the fast end and the straight line (the shortest
    joint-space path, not necessarily collision-free), with noise, at the energy end,
    its noise-free row always there even when k >= P (see refine.HybridConfig's
    energy_start_steps for what that row is worth).
    Otherwise the seed path of `seed_vector` as individual 0 and P - 1 perturbations of
    it: Gaussian noise of `noise` rad on the waypoint (or increment) entries and
    log-normal factors exp(N(0, 0.3)) on the intervals, clipped to the bounds.
    """
    enc = method.encoding
    lower, upper = enc.lower, enc.upper
    if initialisation == "trees":
        if enc.name == "two_layer":
            raise ValueError("initialisation 'trees' moves the waypoints; two_layer fixes them")
        if trees is None:
            raise ValueError("initialisation 'trees' needs the HRRT paths of tree_paths (trees)")
        return _tree_population(method, key, population, noise=noise, duration=duration, trees=trees)
    key_uniform, key_q, key_h = jax.random.split(key, 3)
    if initialisation == "uniform":
        u = jax.random.uniform(key_uniform, (population, lower.shape[0]), lower.dtype)
        return lower + u * (upper - lower)
    base = seed_vector(method, initialisation, duration)  # (n,)
    n_h = enc.n_waypoints + 1
    n_q = base.shape[0] - n_h
    q_noise = noise * jax.random.normal(key_q, (population, n_q), base.dtype)
    h_factor = jnp.exp(INTERVAL_NOISE * jax.random.normal(key_h, (population, n_h), base.dtype))
    x = jnp.concatenate([base[None, :n_q] + q_noise, base[None, n_q:] * h_factor], axis=1)
    x = x.at[0].set(base)
    return jnp.clip(x, lower, upper)


def run_chunk(name: str, state, start, evaluate, lower, upper, *, generations: int, options,
              hybrid: HybridConfig):
    """Advance `state` by `generations` generations: `ur5jax.refine.run` for method `name`
    "hybrid" (`start`: the generations done, which fixes where its refinement passes
    fall), else `optim.run`; either way `start` keeps MOEA/D's branches on the
    generation real branches under the sweep's vmap over seeds (`optim.run`)."""
    if name == "hybrid":
        return run_hybrid(state, start, evaluate, lower, upper, generations=generations, options=options,
                          config=hybrid)
    return optim.run(state, evaluate, lower, upper, generations=generations, options=options, start=start)
