"""The thesis's three methods (chapter 6) as encodings + seeding + one population evaluator.

- direct (thesis "original method"): waypoints and intervals optimised together.
- incremental (thesis method 2): joint increments dq^k and intervals; a variation of dq^k
  moves every later waypoint with it.
- two_layer (thesis method 1): HRRT fixes the waypoints (thesis 6.3.1, SPEC.md section 8),
  MOEA/D then optimises the N + 1 intervals only.

Any optimiser of ur5jax.optim runs on the result: the method only says what x means, how
the first population is drawn, and how x is scored.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ur5jax import encodings, problem
from ur5jax.encodings import Encoding
from ur5jax.hrrt import HRRTResult
from ur5jax.robot import Robot
from ur5jax.scene import Scene

INTERVAL_NOISE = 0.3  # log-normal spread of seeded intervals: exp(N(0, 0.3)) in [0.55, 1.8] (1 sigma)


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
    """The encoding of `name` on `scene` with the bounds of SPEC.md section 5."""
    fixed = None
    if name == "two_layer":
        if plan is None:
            raise ValueError("two_layer needs the HRRT waypoints (plan)")
        fixed = jnp.asarray(plan.waypoints, scene.q_start.dtype)
    return encodings.make_encoding(
        name, n_waypoints, scene.q_start, scene.q_goal, fixed_waypoints=fixed,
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
        n_h = enc.n_waypoints + 1
        along = encodings.make_encoding(
            "two_layer", enc.n_waypoints, enc.q_start, enc.q_goal,
            fixed_waypoints=jnp.asarray(method.plan.waypoints, enc.q_start.dtype),
            h_min=float(enc.lower[-n_h]), h_max=float(enc.upper[-n_h]),
        )
        waypoints, intervals = encodings.decode(along, encodings.initial_guess(along, duration))
        return jnp.clip(encodings.encode(enc, waypoints, intervals), enc.lower, enc.upper)
    return encodings.initial_guess(enc, duration)


def initial_population(method: Method, key, population: int, *, initialisation: str, noise: float,
                       duration: float) -> jax.Array:
    """The first population (P, n), deterministic in `key`.

    "uniform": uniform in the bounds (the thesis).  Otherwise the seed path of
    `seed_vector` as individual 0 and P - 1 perturbations of it: Gaussian noise of `noise`
    rad on the waypoint (or increment) entries and log-normal factors exp(N(0, 0.3)) on the
    intervals, clipped to the bounds.
    """
    enc = method.encoding
    lower, upper = enc.lower, enc.upper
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
