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
