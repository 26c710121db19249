"""Pareto dominance and the constraint-domination principle (CDP).

Deb 2000 ("An efficient constraint handling method for genetic algorithms",
CMAME 186) ranks solutions by three rules, used by C-MOEA/D inside a subproblem
(thesis 3.3.3) and by NSGA-II in its tournament and sorting (Deb et al. 2002,
section VI "constrained domination"):

1. a feasible solution (cv == 0) beats an infeasible one (cv > 0);
2. of two infeasible solutions the smaller violation wins;
3. of two feasible solutions the better objective wins: a smaller scalar g
   (MOEA/D) or Pareto dominance (NSGA-II).

Every function broadcasts over leading axes, so one comparison written for one
pair serves a whole (P, P) matrix.

The epsilon-constrained comparison (Takahama & Sakai 2006, "Constrained
optimization by the epsilon constrained differential evolution with gradient-based
mutation and feasible elites", CEC) is CDP with "feasible" read as cv <= epsilon:
`epsilon_level` maps every cv <= epsilon to 0 before the comparison, so two such
solutions compare on their objectives. With epsilon = 0 it is CDP exactly. The
epsilon level starts at the violation of the theta-th best member of the first
population and falls to 0 at generation Tc:
  epsilon(t) = epsilon(0) (1 - t/Tc)^cp  for t < Tc,  0 for t >= Tc.
While nothing is feasible CDP compares every pair on cv alone, the same single
objective for every subproblem of MOEA/D, and the population collapses onto one
point of the violation landscape (on MW1 a local minimum of cv with a spread of
0.002 in f1, in 4 of 10 seeds); the epsilon level keeps the objectives, and so the
spread along the front, in the comparison until the population is near the
feasible region (MW1 with Tc = 0.8 x 250 generations: 9 to 10 of 10 seeds feasible).
It does harm where the feasible region is small beside the infeasible one and the
objectives pull out of it, as on the robot: the level lets faster, cheaper paths
through the obstacles win, and on the thesis scene (direct, P = 50, N = 27, straight
start, Tc = 0.8 x 2000) one of two seeds ended with no feasible path at all (smallest
violation 0.0018), where CDP made every member of both feasible; from a uniform start
(400 generations) CDP brought the smallest violation to 0.7-0.9 and the level left it
at 10-14. So CDP (epsilon_generations = 0) is the default and the level an option.
"""
from __future__ import annotations

import jax.numpy as jnp
from jax import Array


def cdp_better(g_a: Array, cv_a: Array, g_b: Array, cv_b: Array) -> Array:
    """Whether a is strictly better than b under CDP with scalar objectives.

    Deb 2000, rules 1-3 with a scalar g (as C-MOEA/D applies them to the
    decomposed objective g(x | w)).

    Args:
      g_a, g_b: (...) scalar objective values (smaller is better).
      cv_a, cv_b: (...) constraint violations, >= 0; feasible iff 0.

    Returns:
      (...) bool, True where a beats b. Ties (equal g when both feasible, equal
      cv when both infeasible) are False both ways.
    """
    feasible_a = cv_a <= 0
    feasible_b = cv_b <= 0
    return (
        (feasible_a & ~feasible_b)                      # rule 1
        | (~feasible_a & ~feasible_b & (cv_a < cv_b))   # rule 2
        | (feasible_a & feasible_b & (g_a < g_b))       # rule 3
    )


def dominates(f_a: Array, f_b: Array) -> Array:
    """Pareto dominance for minimisation: a <= b everywhere and a < b somewhere.

    Args:
      f_a, f_b: (..., m) objective vectors.

    Returns:
      (...) bool.
    """
    return jnp.all(f_a <= f_b, axis=-1) & jnp.any(f_a < f_b, axis=-1)


def constrained_dominates(f_a: Array, cv_a: Array, f_b: Array, cv_b: Array) -> Array:
    """Constrained domination of Deb et al. 2002 (NSGA-II, section VI-B).

    a constrained-dominates b iff a is feasible and b is not, or both are
    infeasible and cv_a < cv_b, or both are feasible and a Pareto-dominates b.

    Args:
      f_a, f_b: (..., m) objective vectors.
      cv_a, cv_b: (...) violations, >= 0.

    Returns:
      (...) bool.
    """
    feasible_a = cv_a <= 0
    feasible_b = cv_b <= 0
    return (
        (feasible_a & ~feasible_b)
        | (~feasible_a & ~feasible_b & (cv_a < cv_b))
        | (feasible_a & feasible_b & dominates(f_a, f_b))
    )


def constrained_domination_matrix(f: Array, cv: Array) -> Array:
    """All pairs of `constrained_dominates`: D[i, j] = i constrained-dominates j.

    Args:
      f: (N, m) objectives.
      cv: (N,) violations.

    Returns:
      (N, N) bool.
    """
    return constrained_dominates(f[:, None, :], cv[:, None], f[None, :, :], cv[None, :])


def cdp_best_index(g: Array, cv: Array, mask: Array, axis: int = 0) -> tuple[Array, Array]:
    """Index of the CDP-best entry (Deb 2000) along `axis` among masked entries.

    Feasible entries come first, ordered by g; infeasible ones follow, ordered
    by cv; ties go to the lowest index.

    Args:
      g: (..., N, ...) scalar objectives.
      cv: same shape, violations.
      mask: same shape, bool; entries that may be chosen.
      axis: the axis to reduce.

    Returns:
      (index, any): the chosen index (int32, `axis` removed; 0 where nothing is
      masked) and whether any entry was masked.
    """
    feasible = mask & (cv <= 0)
    any_feasible = jnp.any(feasible, axis=axis, keepdims=True)
    # Rule 1: when a feasible candidate exists only feasible ones compete, on g
    # (rule 3); otherwise all masked ones compete on cv (rule 2).
    key = jnp.where(any_feasible, jnp.where(feasible, g, jnp.inf),
                    jnp.where(mask, cv, jnp.inf))
    index = jnp.argmin(key, axis=axis).astype(jnp.int32)
    return index, jnp.any(mask, axis=axis)


def initial_epsilon(cv: Array, quantile) -> Array:
    """epsilon(0): the violation of the member at `quantile` of the sorted first
    population (Takahama & Sakai 2006: theta = 0.2 N), ()."""
    position = jnp.asarray(quantile * (cv.shape[0] - 1), jnp.int32)
    return jnp.sort(jnp.where(jnp.isfinite(cv), cv, jnp.finfo(cv.dtype).max))[position]


def epsilon_schedule(epsilon_0: Array, generation: Array, generations, exponent) -> Array:
    """epsilon(t) = epsilon(0) (1 - t/Tc)^cp for t < Tc, else 0 (Takahama & Sakai 2006).

    Args:
      epsilon_0: () initial level.
      generation: () generations done, t.
      generations: Tc, where the level reaches 0 (0: CDP from the start).
      exponent: cp.
    """
    progress = generation / jnp.maximum(generations, 1)
    return jnp.where(generation < generations,
                     epsilon_0 * jnp.clip(1.0 - progress, 0.0, 1.0) ** exponent, 0.0)


def state_epsilon(state, options) -> Array:
    """The epsilon level of an optimiser state's generation (Takahama & Sakai 2006):
    `epsilon_schedule` of its epsilon_0 and generation under the options'
    epsilon_generations and epsilon_exponent (MOEA/D's and NSGA-II's step, hybrid's passes)."""
    return epsilon_schedule(state.epsilon_0, state.generation, options.epsilon_generations,
                            options.epsilon_exponent)


def epsilon_level(cv: Array, epsilon: Array) -> Array:
    """The violation the epsilon-constrained comparison sees: 0 where cv <= epsilon."""
    return jnp.where(cv <= epsilon, jnp.zeros_like(cv), cv)
