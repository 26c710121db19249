"""Gradient refinement of decision vectors on their own scalarised objectives; the hybrid loop.

The path evaluator is differentiable (problem.py), which no evolutionary library of the
thesis's field uses.  A refinement pass takes solutions x_i, each with the weight vector
w_i of its MOEA/D subproblem, and makes S projected Adam steps (Kingma & Ba 2015, optax)
on

    L_i(x) = g(f(x) | w_i, z**, s) + c(cv(x)),

g the decomposition of the subproblem (Zhang & Li 2007 eqs. 1-4, `moead.scalarise`) with
MOEA/D's normalisation s = nadir - ideal, and z** = z* - 0.1 s the utopian point of the
Tchebycheff method (Miettinen 1999, "Nonlinear multiobjective optimization", section 3.4:
the weighted Tchebycheff problem measured from z** = z* - eps, so that a point may pass
the ideal z* without the |.| turning it back).  The constraint term c is one of

    "augmented_lagrangian"  lambda cv + (rho / 2) cv^2, lambda <- lambda + rho cv after
                            every step (the method of multipliers, Hestenes 1969, Powell
                            1969; Nocedal & Wright 2006 eq. 17.39 with the single equality
                            cv(x) = 0, one gradient step per multiplier update), lambda = 0
                            at the start of a pass;
    "penalty"               mu_s cv with mu_s = rho 2^s at step s (an increasing exact l1
                            penalty, Nocedal & Wright 2006 section 17.2: feasible once mu
                            exceeds the multiplier),

rho = `penalty`.  Steps are taken from the best point of the pass so far under CDP on
(g, cv) (Deb 2000), with a step scale per row that halves when a step lands on a worse
point and doubles (up to 1) when it does not: a backtracking line search along Adam's
direction (Armijo 1966, with CDP as the merit), so that a feasible start near a
constraint boundary is not thrown out of the feasible set by every step.  After each
step x is clipped to the bounds (projected gradient).

Of x_i and the S points a pass visited, the subproblem keeps the best under the same CDP
comparison as MOEA/D's replacement (Deb 2000 on g(. | w_i); at the run's epsilon
level, `cdp.epsilon_level`, when one is set), so a pass never makes a subproblem worse;
every visited point is offered to the archive.  One pass over k solutions costs k S value-and-gradient
evaluations and k plain ones (its last point).

`refine` is the library entry point (given paths, given weights).  `run` is the hybrid
method's loop, MOEA/D generations (ur5jax.optim) with two kinds of pass:
- before generation 0, every subproblem, `refine_steps` steps: the seeded first
  population made feasible and moved towards its subproblems;
- before every generation t > 0 with t % refine_every == 0, the m boundary subproblems
  (weight 1 on one objective: the fastest and the least-energy path), `extreme_steps`
  steps, each at its own learning rate (`extreme_step_size`, one per objective).  Their
  neighbourhoods are one-sided, and the fastest path lies on the constraint boundary
  (the torque and speed limits), where variation alone converges slowly; they also fix
  the front's ends.  benchmarks/methods.py measures both
  kinds of pass by leaving each out;
- with `fast_start_steps` / `energy_start_steps` (the presets with N = 27; at N = 8 the
  energy start alone), before
  generation 0 copies of the fastest (`fast_start_copies` of them, from the solutions of
  the subproblems next to it) / of the least-energy subproblem (`energy_start_copies`,
  1 in every preset) take that many
  steps at its end's rate, their visited points entering only the archive and the ideal
  point, and every boundary pass first lets that subproblem take the archive's best
  point for it where that is better under CDP (archive injection, `inject_archive`).
Nothing here knows about robots: `evaluate` is any differentiable population evaluator
x (P, n) -> (f (P, m), cv (P,)).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax import Array

from ur5jax import compiler, optim
from ur5jax.optim import cdp, moead
from ur5jax.optim.common import Evaluate, as_bounds, check_start, evaluate_population, join_problem, split_problem

CONSTRAINT_TREATMENTS = ("augmented_lagrangian", "penalty")
UTOPIA_MARGIN = 0.1  # z** = z* - UTOPIA_MARGIN * scale (Miettinen 1999, section 3.4)
PENALTY_GROWTH = 2.0  # mu_s = rho * PENALTY_GROWTH ** s of the "penalty" treatment


def _positive(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < math.inf:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def _count(name: str, value, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


@dataclasses.dataclass(frozen=True)
class HybridConfig:
    """Settings of the gradient refinement (static under jit: hashable).

    refine_steps: S, Adam steps of the first pass (every subproblem, before generation 0).
    refine_every: a pass on the boundary subproblems before every generation t > 0 with
    t % refine_every == 0.  extreme_steps: Adam steps of such a pass.  step_size: Adam's
    learning rate of the first pass, in the units of x (rad for waypoints and increments,
    s for intervals).  extreme_step_size: the boundary passes' learning rate, one per
    objective, for the subproblem that weighs that objective most.
    extreme_step_size (0.01, 0.05) rather than step_size for both: the fastest path's
    optimum lies on the torque and speed limits, where a step of 0.05 s throws the 0.15 s
    intervals of a fast path (preset quick) back and forth across them, while the least
    energy lies inside and needs the reach.  benchmarks/methods.py, preset quick, 5 seeds,
    equal evaluations, medians thesis / shelf / narrow_gap: fastest path 1.49 / 1.08 /
    0.905 s -> 1.416 / 0.952 / 0.828 s (two_layer's: 1.426 / 1.19 / 0.917 s), least energy
    78.7 / 20.4 / 16.6 J -> 77.8 / 20.5 / 16.6 J, hypervolume 4291 / 562 / 513 -> 4348 /
    563 / 513; at the thesis size (experiments.methods --full, 5 seeds) hypervolume 4025
    -> 4006, least energy 97.9 -> 98.1 J, fastest 1.53 -> 1.50 s, within the spread across
    seeds; there (N = 27) the fast end's intervals are a third as long, and the presets
    with N = 27 use (0.003, 0.05) (`config.HYBRID_N27`: 4080, 96.4 J, 1.41 s).  0.01 for
    both ends made the energy end worse (81.5 / 20.7 / 16.8 J); steps in log h (a
    relative step, one rate) gave the CPU size the same fast end but cost the thesis size
    2 % of hypervolume on 9 of 10 seeds.
    fast_start_steps: 0 (off), or the steps of a pass before generation 0 on a copy of
    the first objective's boundary subproblem (the fastest path), at that objective's
    extreme_step_size, whose visited points enter only the archive (and the ideal point);
    every boundary pass then first takes the archive's best point for that subproblem
    where it is better under CDP (`inject_archive`).  At N = 27 the fast end's tree
    path, seeded too fast, loses its shape to less violating children within 10
    generations (README, the hybrid method); the copy keeps the tree's shape while its
    timing is refined.  Written into the population at generation 0 instead, the
    feasible fast path's children took over the still infeasible subproblems and the
    front shrank towards the fast end (thesis preset, seeds 0-9: hypervolume 4118 ->
    4016, least energy 92.9 -> 101 J, fastest 1.428 -> 1.368 s); through the archive,
    from generation refine_every: 4077, 96.1 J, 1.370 s; the copy left in the archive
    without injection: 4037, 98.6 J, 1.414 s (it stays where its steps left it, while
    the injected one is refined by every boundary pass).  `config.HYBRID_N27` sets 300.
    fast_start_copies: how many such copies, each `fast_start_steps` steps on the fastest
    subproblem's weights: the boundary subproblem's solution and those of the
    fast_start_copies - 1 subproblems next to it (`start_rows`; in the "trees" first
    population the next shortest tree paths, each a little slower), so that the archive,
    and through it the fast end, gets the quickest of several shapes as timed by descent
    rather than by their length.  At N = 27 the shortest tree path was not the quickest
    one: benchmarks.methods --full, narrow_gap, seeds 0-4, equal evaluations at r = 4.5
    (this CPU, 2026-12-21), 1 -> 4 -> 8 copies: fastest 0.808 -> 0.787 -> 0.787 s (per
    seed 0.837 / 0.798 / 0.787 / 0.808 / 0.843 -> 0.780 / 0.804 / 0.787 / 0.808 / 0.778
    with 4), hypervolume 491 -> 496 -> 491 (1410 -> 1350 -> 1270 generations), least
    energy 17.7 -> 17.6 -> 17.6 J.  `config.HYBRID_N27` sets 4.
    energy_start_steps: the same for the second objective's boundary subproblem (the
    least energy), whose row the "trees" first population keeps on the straight line
    (methods.STRAIGHT_ROWS).  At N = 27 with 64 trees the straight line was otherwise
    not in the first population at all, and the energy end started from a tree path
    (36-64 J on `shelf`, seeds 0-4, the least of all 50 rows 22-35 J, where the
    straight line, slightly colliding, has 19.9 J); 300 steps from the straight line
    at rate 0.01 reach 23.9 J feasible (at 0.05: 40.8 J).  benchmarks.methods --full,
    seeds 0-4, equal evaluations (this CPU, 2026-12-20), hypervolume / fastest s /
    least J on thesis; shelf; narrow_gap:
      tree path at row 0, no energy start  4112 / 1.370 / 91.4; 493 / 0.911 / 26.1; 477 / 0.811 / 18.8
      straight row 0                       3991 / 1.364 / 102; 526 / 0.884 / 22.4; 492 / 0.818 / 17.9
      straight row 0 and energy start 300  4045 / 1.370 / 95.2; 551 / 0.906 / 21.0; 491 / 0.808 / 17.7
    (two_layer's fastest 1.381 / 1.169 / 0.825 s, incremental's least 97.2 / 23.7 /
    21.0 J; narrow_gap's last row rerun on 2026-12-21, the committed code not giving
    back the first record, README).  Given the straight row, the energy start lowered
    the least energy on all three scenes, raised the hypervolume on thesis and shelf
    (narrow_gap: within the spread) and slowed their fastest paths by 0.4 and 2.5 %
    (narrow_gap's is quicker).  The thesis scene's
    least energy varies widely across seeds and variants (a range of 23-30 J over 5
    seeds; its straight line runs through an obstacle), so its medians decide little.
    At 0.01 instead of 0.05 for the energy end's passes (shelf): 552 / 0.896 s /
    21.1 J, so that rate stays.
    `config.HYBRID_N27` sets 300, `config.HYBRID_N8` (preset quick) 100: at N = 8 it
    lowered shelf's least energy from 20.82 to 20.42 J (incremental's: 20.66 J), the
    other scenes' medians within the seeds' spread (config.py).
    energy_start_copies: as fast_start_copies for the energy start: its boundary
    subproblem's solution (the straight line, in the "trees" first population) and those
    of the energy_start_copies - 1 subproblems next to it (the population's longest tree
    paths, timed slowest).  1 in every preset.  4 with config.HYBRID_N27 otherwise
    (benchmarks.methods --full, seeds 0-4, equal evaluations at the r of
    docs/methods_thesis_cpu.json, this CPU, 2026-12-22), hypervolume / fastest s / least
    J, 1 -> 4 copies: thesis 3963 / 1.372 / 105.1 -> 4037 / 1.361 / 97.8 (per seed 84.6 /
    108.9 / 113.7 / 90.4 / 105.1 -> 90.4 / 107.2 / 97.8 / 107.1 / 89.0 J: two seeds worse,
    three better), shelf 547 / 0.887 / 22.1 -> 546 / 0.895 / 21.8, narrow_gap 496 / 0.787 /
    17.6 -> 498 / 0.811 / 17.3: the least energy lower on all three, the fastest path
    slower on two, thesis' least energy still above incremental's 97.2 J.  With
    fast_start_steps 600 as well (same script, 2026-12-22): 4107 / 1.369 / 92.6,
    547 / 0.902 / 21.9, 497 / 0.798 / 17.2, every target of the README's table met on
    all three scenes (600 steps alone on thesis: 3938 / 1.370 / 106.0; on an H100 the
    600 steps reached narrow_gap's GPU miss, 0.825 -> 0.810 s).  Not adopted: on an
    H100 (same script, the H200 rows' r) the pair gave thesis 4026 / 1.374 / 99.5 J
    (above incremental's 97.8) and narrow_gap's fastest 0.830 s (two_layer 0.820), two
    GPU misses for the baseline's one (README, the hybrid method).
    constraint: one of CONSTRAINT_TREATMENTS.  penalty: rho, the weight of the violation
    (cv is O(1) for a clear violation, g spans about 1 across the front).
    step_size 0.05 rather than 0.02 (measured while it drove the boundary passes too):
    thesis scene, preset quick, 500 generations' worth of
    evaluations, 3 seeds, median hypervolume 4339 [4289, 4365] against 4289 [4269, 4315]
    (overlapping spreads: a small gain at most); at step 0.02, refine_every 10 or
    extreme_steps 80 in place of 20 and 40 moved it by less than the spread (4299, 4261).
    """

    refine_every: int = 20
    refine_steps: int = 5
    extreme_steps: int = 40
    fast_start_steps: int = 0
    fast_start_copies: int = 1
    energy_start_steps: int = 0
    energy_start_copies: int = 1
    step_size: float = 0.05
    extreme_step_size: tuple[float, ...] = (0.01, 0.05)
    constraint: str = "augmented_lagrangian"
    penalty: float = 10.0

    def __post_init__(self):
        _count("refine_every", self.refine_every, 1)
        _count("refine_steps", self.refine_steps, 1)
        _count("extreme_steps", self.extreme_steps, 1)
        _count("fast_start_steps", self.fast_start_steps, 0)
        _count("fast_start_copies", self.fast_start_copies, 1)
        _count("energy_start_steps", self.energy_start_steps, 0)
        _count("energy_start_copies", self.energy_start_copies, 1)
        for name in ("step_size", "penalty"):
            _positive(name, getattr(self, name))
        if not isinstance(self.extreme_step_size, tuple) or not self.extreme_step_size:
            raise ValueError(f"extreme_step_size must be a tuple of positive numbers, one per objective, "
                             f"got {self.extreme_step_size!r}")
        for value in self.extreme_step_size:
            _positive("extreme_step_size", value)
        if self.constraint not in CONSTRAINT_TREATMENTS:
            raise ValueError(f"constraint must be one of {', '.join(CONSTRAINT_TREATMENTS)}, got {self.constraint!r}")

    @property
    def start_steps(self) -> tuple[int, int]:
        """Steps of each start copy of the boundary subproblems, per objective (0: none)."""
        return self.fast_start_steps, self.energy_start_steps

    @property
    def start_copies(self) -> tuple[int, int]:
        """Start copies per objective where its start is on (`start_rows`), else 0."""
        return tuple(copies if steps else 0 for steps, copies in zip(self.start_steps,
                                                                  (self.fast_start_copies, self.energy_start_copies)))


class Iterates(NamedTuple):
    """The points one pass visited after its start: x (S, k, n), f (S, k, m), cv (S, k)
    (cv = inf where the evaluation gave NaN)."""

    x: Array
    f: Array
    cv: Array


class Refined(NamedTuple):
    """What `refine` returns: x (P, n), f (P, m), cv (P,) of the kept points, and
    improved (P,) bool, where a visited point replaced the given one."""

    x: Array
    f: Array
    cv: Array
    improved: Array


def descend(evaluate: Evaluate, x: Array, lower: Array, upper: Array, weights: Array, reference: Array,
            scale: Array, config: HybridConfig, steps: int, *, decomposition: str = "tchebycheff",
            theta=5.0, step_size=None) -> Iterates:
    """`steps` projected Adam steps with backtracking on every row's L_i (module
    docstring), all rows at once.

    Args:
      evaluate: x (k, n) -> (f (k, m), cv (k,)), differentiable.
      x: (k, n) starting points.
      lower, upper: (n,) bounds.
      weights: (k, m) weight vector of each row.
      reference: (m,) the point g is measured from (z**).
      scale: (m,) positive normalisation.
      config: step size, constraint treatment, rho.
      steps: S (static).
      decomposition, theta: as `moead.scalarise`.
      step_size: (k,) Adam's learning rate of each row, or one for all; None = config.step_size.

    Returns:
      Iterates of the S points evaluated after x itself (the last one by a plain evaluation).
    """
    augmented = config.constraint == "augmented_lagrangian"
    rows = x.shape[0]
    rate = jnp.broadcast_to(jnp.asarray(config.step_size if step_size is None else step_size, x.dtype),
                            (rows,))[:, None]                                  # (k, 1)
    adam = optax.scale_by_adam()  # optax.adam(lr) is this followed by a scale of -lr

    def loss(x, multiplier, rho):
        f, cv = evaluate_population(evaluate, x)                                # (k, m), (k,)
        g = moead.scalarise(f, weights, reference, scale, decomposition, theta)  # (k,)
        per_row = g + multiplier * cv + 0.5 * rho * cv**2 if augmented else g + rho * cv
        usable = jnp.isfinite(per_row)                                          # (k,) bool
        return jnp.sum(jnp.where(usable, per_row, 0.0)), (f, cv, g, usable)

    def step(carry, s):
        x, adam_state, multiplier, best_x, best_g, best_cv, eta = carry
        rho = config.penalty if augmented else config.penalty * PENALTY_GROWTH**s
        (_, (f, cv, g, usable)), grad = jax.value_and_grad(loss, has_aux=True)(x, multiplier, rho)
        grad = jnp.where(usable[:, None] & jnp.isfinite(grad), grad, 0.0)      # (k, n)
        updates, adam_state = adam.update(grad, adam_state)
        updates = -rate * updates                                                # (k, n)
        accept = ~cdp.cdp_better(best_g, best_cv, g, cv)                        # (k,) x no worse than the best
        best_x = jnp.where(accept[:, None], x, best_x)
        best_g = jnp.where(accept, g, best_g)
        best_cv = jnp.where(accept, cv, best_cv)
        eta = jnp.where(accept, jnp.minimum(1.0, 2.0 * eta), 0.5 * eta)          # (k,) step scale
        if augmented:
            multiplier = multiplier + config.penalty * jnp.where(usable, cv, 0.0)  # (17.39)
        x_next = jnp.clip(best_x + eta[:, None] * updates, lower, upper)
        return (x_next, adam_state, multiplier, best_x, best_g, best_cv, eta), (x, f, cv)

    never = jnp.full((rows,), jnp.inf, x.dtype)  # the first point is always accepted
    start = (x, adam.init(x), jnp.zeros(rows, x.dtype), x, never, never, jnp.ones(rows, x.dtype))
    (x_last, *_), (xs, fs, cvs) = jax.lax.scan(step, start, jnp.arange(steps, dtype=x.dtype))
    f_last, cv_last = evaluate_population(evaluate, x_last)
    return Iterates(
        x=jnp.concatenate([xs[1:], x_last[None]]),
        f=jnp.concatenate([fs[1:], f_last[None]]),
        cv=jnp.concatenate([cvs[1:], cv_last[None]]),
    )


def best_of(g_current: Array, cv_current: Array, g_iterates: Array, cv_iterates: Array) -> Array:
    """(k,) int32: 0 where the current solution stays, s in 1..S where iterate s - 1 is
    strictly better under CDP (Deb 2000: feasible first, then g; else smaller cv); ties
    keep the current one.

    Args:
      g_current, cv_current: (k,).  g_iterates, cv_iterates: (S, k).
    """
    g = jnp.concatenate([g_current[None], g_iterates])                          # (S + 1, k)
    cv = jnp.concatenate([cv_current[None], cv_iterates])
    index, _ = cdp.cdp_best_index(g, cv, jnp.ones(g.shape, bool), axis=0)
    return index


def _take(current: Array, iterates: Array, index: Array) -> Array:
    """Row i of `current` (index 0) or of iterates[index - 1]; current (k, ...), iterates (S, k, ...)."""
    stacked = jnp.concatenate([current[None], iterates])                        # (S + 1, k, ...)
    return stacked[index, jnp.arange(current.shape[0])]


@compiler.jit(static_argnames=("static", "config", "decomposition"))
def _refine(arrays, static, x, lower, upper, weights, ideal, scale, config, decomposition, theta):
    evaluate = join_problem(arrays, static)
    f, cv = evaluate_population(evaluate, x)
    weights = jnp.full_like(f, 1.0 / f.shape[1]) if weights is None else jnp.broadcast_to(weights, f.shape)
    ideal = moead.finite_min(f) if ideal is None else ideal
    if scale is None:
        scale = jnp.max(jnp.where(jnp.isfinite(f), f, -jnp.inf), axis=0) - ideal
    scale = moead.positive_scale(scale)
    visited = descend(evaluate, x, lower, upper, weights, ideal - UTOPIA_MARGIN * scale, scale, config,
                      config.refine_steps, decomposition=decomposition, theta=theta)
    ideal = jnp.minimum(ideal, moead.finite_min(visited.f))

    def g(f):
        return moead.scalarise(f, weights, ideal, scale, decomposition, theta)

    index = best_of(g(f), cv, g(visited.f), visited.cv)
    return Refined(_take(x, visited.x, index), _take(f, visited.f, index), _take(cv, visited.cv, index), index > 0)


def refine(evaluate: Evaluate, x, lower, upper, *, weights=None, ideal=None, scale=None,
           decomposition: str = "tchebycheff", theta: float = 5.0, steps: int = 5, step_size: float = 0.02,
           constraint: str = "augmented_lagrangian", penalty: float = 10.0) -> Refined:
    """Refine given decision vectors (e.g. encoded paths) by gradient steps through `evaluate`.

    Each row x_i descends its own L_i (module docstring) and keeps, of itself and the
    points visited, the best under CDP on g(. | w_i) measured from the ideal point (the
    given or derived one, lowered to the best value visited): never worse than given.

    Args:
      evaluate: x (P, n) -> (f (P, m), cv (P,)), differentiable (problem.make_evaluator).
      x: (P, n) decision vectors, or (n,) for one.
      lower, upper: (n,) bounds.
      weights: (m,) or (P, m) weight vectors; None = equal weights 1/m.
      ideal: (m,) ideal point z*; None = the best value per objective among the rows.
      scale: (m,) normalisation; None = the rows' worst minus ideal (1 where that is 0).
      decomposition, theta: "tchebycheff" (default), "weighted_sum" or "pbi"; PBI's theta.
      steps: S Adam steps.  step_size, constraint, penalty: see HybridConfig.

    Returns:
      Refined(x, f, cv, improved), with the shapes of x (one row: x (n,), f (m,), cv ()).

    Raises:
      ValueError: a setting out of range (HybridConfig's checks).
    """
    config = HybridConfig(refine_steps=steps, step_size=step_size, constraint=constraint, penalty=penalty)
    if decomposition not in moead.DECOMPOSITIONS:
        raise ValueError(f"decomposition must be one of {moead.DECOMPOSITIONS}, got {decomposition!r}")
    lower, upper = as_bounds(lower, upper)
    x = jnp.asarray(x, lower.dtype)
    single = x.ndim == 1

    def given(value):
        return None if value is None else jnp.asarray(value, lower.dtype)

    arrays, static = split_problem(evaluate)
    out = _refine(arrays, static, x[None] if single else x, lower, upper, given(weights), given(ideal), given(scale),
                  config, decomposition, theta)
    return Refined(*(leaf[0] for leaf in out)) if single else out


def boundary_subproblems(weights: Array) -> Array:
    """(m,) int32: for each objective, the subproblem that weighs it most (weight 1 on
    a simplex lattice: the fastest and the least-energy path for the arm)."""
    return jnp.argmax(weights, axis=0).astype(jnp.int32)


def start_rows(weights: Array, objective: int, copies: int) -> Array:
    """(copies,) int32: the subproblems whose solutions start the copies of objective's
    boundary subproblem, that one first and then the nearest by weight vector (Euclidean),
    ties by index: the boundary row of `moead.neighbourhoods(weights, copies)`, which is
    NumPy for MOEA/D's set-up, here on the traced weights and not capped at T."""
    boundary = weights[boundary_subproblems(weights)[objective]]
    return jnp.argsort(jnp.sum((weights - boundary) ** 2, axis=1), stable=True)[:copies].astype(jnp.int32)


def refine_state(state: moead.MOEADState, evaluate: Evaluate, lower: Array, upper: Array,
                 options: moead.MOEADOptions, config: HybridConfig, steps: int, rows=None,
                 step_size=None, weights=None) -> moead.MOEADState:
    """One refinement pass of `steps` steps over the subproblems `rows` ((k,) int32,
    distinct; None = all) of a MOEA/D state.

    Normalises as MOEA/D's step does (ideal and `moead.nadir`, or none), descends from
    z** (module docstring), updates the ideal with every visited point (Zhang & Li 2007
    step 2.3), keeps per subproblem the best of its solution and its iterates under the
    replacement's comparison (CDP at the epsilon level of the state's generation), and
    offers every visited point to the archive.  k (S + 1) evaluations, k S of them with
    gradients.  step_size: (k,) the rows' learning rates, as `descend`.  weights: (k, m) or (m,)
    the weight vectors the rows descend on and are compared under (None: their own; the
    start copies pass the boundary subproblem's).
    """
    rows = jnp.arange(state.x.shape[0]) if rows is None else rows
    x, f, cv = state.x[rows], state.f[rows], state.cv[rows]
    weights = state.weights[rows] if weights is None else jnp.broadcast_to(weights, (rows.shape[0], weights.shape[-1]))

    scale = moead.normalisation(state, state.ideal, options)
    visited = descend(evaluate, x, lower, upper, weights, state.ideal - UTOPIA_MARGIN * scale, scale, config, steps,
                      decomposition=options.decomposition, theta=options.theta, step_size=step_size)
    ideal = jnp.minimum(state.ideal, moead.finite_min(visited.f))
    scale = moead.normalisation(state, ideal, options)

    def g(f):
        return moead.scalarise(f, weights, ideal, scale, options.decomposition, options.theta)

    epsilon = cdp.state_epsilon(state, options)
    index = best_of(g(f), cdp.epsilon_level(cv, epsilon), g(visited.f), cdp.epsilon_level(visited.cv, epsilon))
    n, m = x.shape[1], f.shape[1]
    archive = optim.archive_update(state.archive, visited.x.reshape(-1, n), visited.f.reshape(-1, m),
                                   visited.cv.reshape(-1))
    return state._replace(x=state.x.at[rows].set(_take(x, visited.x, index)),
                          f=state.f.at[rows].set(_take(f, visited.f, index)),
                          cv=state.cv.at[rows].set(_take(cv, visited.cv, index)), ideal=ideal, archive=archive)


def inject_archive(state: moead.MOEADState, rows: Array, options: moead.MOEADOptions) -> moead.MOEADState:
    """Archive injection: each subproblem of `rows` takes the archive's best point under
    its g where that point is better than its solution under the replacement's comparison
    (CDP, Deb 2000, at the epsilon level of the state's generation; archive points are
    feasible).  While the archive is empty nothing changes.

    Args:
      state: a MOEA/D state (population, weights, ideal, archive).
      rows: (k,) int32 distinct subproblems.
      options: its MOEADOptions (decomposition, normalisation, epsilon level).

    Returns:
      The state with those rows' x, f, cv replaced where the archive's point won.
    """
    scale = moead.normalisation(state, state.ideal, options)
    weights = state.weights[rows]                                               # (k, m)
    archive_f = state.archive.f.astype(state.f.dtype)                           # (C, m)

    def g(f):
        return moead.scalarise(f, weights, state.ideal, scale, options.decomposition, options.theta)

    g_archive = g(archive_f[:, None])                                           # (C, k)
    g_own = g(state.f[rows])                                                    # (k,)
    cv_own = cdp.epsilon_level(state.cv[rows], cdp.state_epsilon(state, options))  # (k,)
    # entry 0 is the row's own solution (ties keep it), entries 1.. the archive's slots, empty ones masked out
    index, _ = cdp.cdp_best_index(jnp.concatenate([g_own[None], g_archive]),
                                  jnp.concatenate([cv_own[None], jnp.zeros_like(g_archive)]),
                                  jnp.concatenate([jnp.ones((1, rows.shape[0]), bool),
                                                   jnp.broadcast_to(state.archive.valid[:, None], g_archive.shape)]))
    take, slot = index > 0, jnp.maximum(index - 1, 0)                          # (k,)
    x = jnp.where(take[:, None], state.archive.x[slot].astype(state.x.dtype), state.x[rows])
    f = jnp.where(take[:, None], archive_f[slot], state.f[rows])
    cv = jnp.where(take, jnp.zeros_like(cv_own), state.cv[rows])
    return state._replace(x=state.x.at[rows].set(x), f=state.f.at[rows].set(f), cv=state.cv.at[rows].set(cv))


def run(state: moead.MOEADState, start, evaluate: Evaluate, lower, upper, *, generations: int,
        options: moead.MOEADOptions, config: HybridConfig):
    """`generations` MOEA/D generations t = start, start + 1, ... with the passes of the
    module docstring: all subproblems before t = 0, the boundary ones before every t > 0
    with t % refine_every == 0.

    `start` is the number of generations the state has done, passed apart from
    state.generation so that under a vmap over runs (the sweep's seeds) it stays one
    number and a pass is a real branch, not a select that would run it every
    generation; MOEA/D's steps see it too (`optim.run`'s `start`), so it must equal
    state.generation.  k1 + k2 generations in two calls equal k1 + k2 in one.  The problem is
    split into traced arrays and a static rest (`optim.common.split_problem`), so
    evaluators of equal-shape scenes share one compiled loop.

    Returns:
      (state, history) as `optim.run`.

    Raises:
      ValueError: config.extreme_step_size does not hold one rate per objective, or
        start differs from state.generation (where both are concrete).
    """
    check_start(start, state.generation)
    objectives = state.f.shape[-1]
    if len(config.extreme_step_size) != objectives:
        raise ValueError(f"extreme_step_size needs one value per objective ({objectives}), "
                         f"got {config.extreme_step_size!r}")
    arrays, static = split_problem(evaluate)
    return _run(state, start, arrays, static, lower, upper, generations, options, config)


@compiler.jit(static_argnames=("static", "generations", "config"))
def _run(state, start, arrays, static, lower, upper, generations, options, config):
    evaluate = join_problem(arrays, static)
    lower, upper = as_bounds(lower, upper)
    ends = boundary_subproblems(state.weights)  # the weights never change; ends[:1] is the fastest path's
    end_rates = jnp.asarray(config.extreme_step_size)

    starts = config.start_steps  # copies of the boundary subproblems
    started = [k for k, steps in enumerate(starts) if steps]

    def first_pass(state):
        state = refine_state(state, evaluate, lower, upper, options, config, config.refine_steps)
        for k in started:  # copies of boundary subproblem k; only their archive and ideal are kept
            rows = start_rows(state.weights, k, config.start_copies[k])
            copy = refine_state(state, evaluate, lower, upper, options, config, starts[k], rows,
                                jnp.full(rows.shape, end_rates[k]), weights=state.weights[ends[k]])
            state = state._replace(archive=copy.archive, ideal=copy.ideal)  # z*: every point evaluated
        return state

    def boundary_pass(state):
        if started:
            state = inject_archive(state, ends[jnp.asarray(started)], options)
        return refine_state(state, evaluate, lower, upper, options, config, config.extreme_steps, ends, end_rates)

    def one_generation(state, t):
        state = jax.lax.cond(t == 0, first_pass, lambda s: s, state)
        state = jax.lax.cond((t > 0) & (t % config.refine_every == 0), boundary_pass, lambda s: s, state)
        state, history = optim.run(state, evaluate, lower, upper, generations=1, options=options, start=t)
        return state, {key: value[0] for key, value in history.items()}

    return jax.lax.scan(one_generation, state, jnp.asarray(start, jnp.int32) + jnp.arange(generations))


def refinement_cost(population: int, objectives: int, start: int, generations: int,
                    config: HybridConfig) -> tuple[int, int]:
    """(plain evaluations, value-and-gradient evaluations), in rows, that `run`'s passes
    spend in generations start .. start + generations - 1: P (S + 1) for the first pass,
    fast_start_copies x (fast_start_steps + 1) and energy_start_copies x
    (energy_start_steps + 1) (each count at most P) more for the copies of the boundary
    subproblems (where they are on), m (extreme_steps + 1) for each boundary pass."""
    first = int(start == 0 < generations)
    boundary = len(range(max(start, 1) + (-max(start, 1)) % config.refine_every, start + generations,
                         config.refine_every))
    copies = [min(c, population) for c in config.start_copies]  # start_rows gives at most P rows
    plain = population * first + first * sum(copies) + objectives * boundary
    return plain, (population * config.refine_steps * first
                   + first * sum(c * steps for c, steps in zip(copies, config.start_steps))
                   + objectives * config.extreme_steps * boundary)
