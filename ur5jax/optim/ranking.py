"""Non-dominated sorting and crowding distance (Deb et al. 2002, NSGA-II).

Both are written with static shapes so that they run inside `jax.lax.scan`.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array


def pareto_ranks(domination: Array, needed: int | Array | None = None) -> Array:
    """Front index of every point by repeated peeling of non-dominated sets.

    Deb et al. 2002, section III-A: front 0 holds the points no one dominates;
    front k the points dominated only by points of fronts < k. Peeling stops
    as soon as at least `needed` points carry a rank (NSGA-II survival only
    needs enough fronts to fill the population); the rest keep rank N.

    Args:
      domination: (N, N) bool, D[i, j] = i dominates j (any dominance relation
        that is a strict partial order, e.g. constrained domination).
      needed: stop once this many points are ranked; None ranks everybody.

    Returns:
      (N,) int32 ranks in [0, N); N for points left unranked.
    """
    n = domination.shape[0]
    needed = n if needed is None else needed

    def cond(carry):
        ranks, count, front = carry
        return (count < needed) & (front < n)

    def body(carry):
        ranks, count, front = carry
        unranked = ranks == n                                            # (N,) bool
        dominated = jnp.any(domination & unranked[:, None], axis=0)      # (N,) bool
        in_front = unranked & ~dominated
        ranks = jnp.where(in_front, front, ranks)
        return ranks, count + jnp.sum(in_front, dtype=jnp.int32), front + 1

    ranks0 = jnp.full((n,), n, dtype=jnp.int32)
    ranks, _, _ = jax.lax.while_loop(cond, body, (ranks0, jnp.int32(0), jnp.int32(0)))
    return ranks


def crowding_distance(f: Array, ranks: Array) -> Array:
    """Crowding distance of every point within its own front.

    Deb et al. 2002, section III-B: for each objective sort the front, give
    the two boundary points infinity and every interior point the gap
    (f[next] - f[prev]) / (f_max - f_min) of its neighbours, summed over
    objectives. An objective with zero range in a front adds 0 to its
    interior points.

    Args:
      f: (N, m) objectives.
      ranks: (N,) int front indices (points of equal rank form one front).

    Returns:
      (N,) float, >= 0 or inf.
    """
    n, m = f.shape
    distance = jnp.zeros((n,), f.dtype)
    for k in range(m):
        order = jnp.lexsort((f[:, k], ranks))          # (N,) by rank, then f_k
        fs = f[order, k]                               # (N,)
        rs = ranks[order]                              # (N,)
        same_prev = jnp.concatenate([jnp.zeros((1,), bool), rs[1:] == rs[:-1]])
        same_next = jnp.concatenate([rs[:-1] == rs[1:], jnp.zeros((1,), bool)])
        f_min = jax.ops.segment_min(fs, rs, num_segments=n + 1)[rs]   # (N,)
        f_max = jax.ops.segment_max(fs, rs, num_segments=n + 1)[rs]   # (N,)
        span = f_max - f_min
        gap = jnp.roll(fs, -1) - jnp.roll(fs, 1)
        interior = same_prev & same_next
        contribution = jnp.where(
            interior, jnp.where(span > 0, gap / jnp.where(span > 0, span, 1), 0), jnp.inf)
        distance = distance.at[order].add(contribution)
    return distance
