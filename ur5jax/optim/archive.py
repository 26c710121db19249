"""External archive of feasible non-dominated solutions with a fixed capacity.

The archive is a pytree of arrays of static size plus a validity mask, so it
lives inside `jax.lax.scan` and can be checkpointed. Entries are feasible
(cv == 0), mutually non-dominated (Pareto, minimisation) and distinct in f.
When more candidates qualify than there are slots, the most crowded entry is
removed one at a time, crowding distances (Deb et al. 2002, section III-B)
recomputed after each removal, until the rest fit. This keeps the extremes
(infinite crowding) and spreads the rest much more evenly than cutting by a
single crowding computation, which removes whole clusters at once and leaves
gaps (the same remedy as Kukkonen & Deb 2006, "Improved pruning of
non-dominated solutions based on crowding distance").
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from ur5jax import compiler, sorting
from ur5jax.optim.cdp import dominates


class Archive(NamedTuple):
    """Fixed-capacity archive; C = capacity.

    Fields:
      x: (C, n) decision vectors.
      f: (C, m) objective vectors.
      valid: (C,) bool, which slots hold an entry; valid entries come first.
    """

    x: Array
    f: Array
    valid: Array


def archive_init(capacity: int, n: int, m: int, dtype=jnp.float32) -> Archive:
    """An empty archive with `capacity` slots for n variables and m objectives."""
    return Archive(
        x=jnp.zeros((capacity, n), dtype),
        f=jnp.zeros((capacity, m), dtype),
        valid=jnp.zeros((capacity,), bool),
    )


def archive_update(archive: Archive, x: Array, f: Array, cv: Array) -> Archive:
    """Merge candidates into the archive, keeping the feasible non-dominated set.

    Args:
      archive: the current archive, capacity C.
      x: (P, n) candidate decision vectors.
      f: (P, m) candidate objectives.
      cv: (P,) candidate violations; only cv == 0 may enter.

    Returns:
      The new archive, capacity C: the non-dominated, f-distinct, feasible
      members of archive + candidates, truncated by crowding distance.
    """
    capacity = archive.valid.shape[0]
    all_x = jnp.concatenate([archive.x, x.astype(archive.x.dtype)])            # (C+P, n)
    all_f = jnp.concatenate([archive.f, f.astype(archive.f.dtype)])            # (C+P, m)
    usable = jnp.concatenate([archive.valid, cv <= 0]) & jnp.all(jnp.isfinite(all_f), -1)
    if all_f.shape[1] == 2:
        keep = prune_by_crowding_2d(all_f, _non_dominated_2d(all_f, usable), capacity)
    else:
        keep = prune_by_crowding(all_f, _non_dominated_pairwise(all_f, usable), capacity)
    order = jnp.argsort(~keep, stable=True)[:capacity]                          # kept first
    return Archive(x=all_x[order], f=all_f[order], valid=keep[order])


def dominated_pairwise(f: Array, held: Array) -> Array:
    """(N,) bool: the held rows of f (N, m) that a held row dominates, by (N, N)
    comparisons, any m (a copy does not dominate)."""
    pair = held[:, None] & held[None, :]                                       # (N, N)
    return jnp.any(dominates(f[:, None, :], f[None, :, :]) & pair, axis=0)


def _non_dominated_pairwise(f: Array, usable: Array) -> Array:
    """The usable rows that no usable row dominates, each objective vector once (its
    first copy, so an archive entry is never replaced by its duplicate). (N, N)
    comparisons, any m."""
    pair = usable[:, None] & usable[None, :]                                   # (N, N)
    dominated = dominated_pairwise(f, usable)
    size = f.shape[0]
    earlier = jnp.arange(size)[:, None] < jnp.arange(size)[None, :]
    same = jnp.all(f[:, None, :] == f[None, :, :], axis=-1)
    duplicate = jnp.any(same & pair & earlier, axis=0)
    return usable & ~dominated & ~duplicate


def dominance_sweep_2d(f: Array, held: Array) -> tuple[Array, Array, Array]:
    """The one sort behind every two-objective dominance test here (Kung, Luccio &
    Preparata 1975), O(N log N) time and O(N) memory.

    In the order of (f1, f2, index) the rows before a row have f1 <= its f1, and those
    that dominate it are among them; so a row is dominated exactly when a held row
    before its block of copies has f2 <= its f2 (a copy does not dominate).

    Args:
      f: (N, 2) objectives.
      held: (N,) bool, the rows that take part.

    Returns:
      order (N,) the sort; first (N,) bool, in sorted order, the first row of each block
      of copies; dominated (N,) bool, in sorted order, whether a held row dominates it.
      Rows not held sort last, as copies of +inf.
    """
    size = f.shape[0]
    big = jnp.asarray(jnp.inf, f.dtype)
    f1 = jnp.where(held, f[:, 0], big)
    f2 = jnp.where(held, f[:, 1], big)
    order = sorting.lexsort((jnp.arange(size), f2, f1))                      # by f1, f2, index
    s1, s2 = f1[order], f2[order]
    first = jnp.concatenate([jnp.ones(1, bool), (s1[1:] != s1[:-1]) | (s2[1:] != s2[:-1])])
    block_start = jax.lax.cummax(jnp.where(first, jnp.arange(size), 0))
    best_so_far = jax.lax.cummin(s2)                                          # inclusive
    before_block = jnp.where(block_start > 0, best_so_far[jnp.maximum(block_start - 1, 0)], big)
    return order, first, before_block <= s2


def _non_dominated_2d(f: Array, usable: Array) -> Array:
    """`_non_dominated_pairwise` for m = 2 by one sort (`dominance_sweep_2d`); of equal
    rows the first (lowest index) is kept."""
    order, first, dominated = dominance_sweep_2d(f, usable)
    kept_sorted = first & ~dominated & usable[order]
    return jnp.zeros(f.shape[0], bool).at[order].set(kept_sorted)


def prune_by_crowding(f: Array, keep: Array, capacity: int) -> Array:
    """Drop the most crowded kept point, one at a time, until `capacity` remain.

    Crowding distance as Deb et al. 2002 (section III-B) over the kept points
    (one front): per objective, boundary points get infinity and interior ones
    (f[next] - f[prev]) / (f_max - f_min) of their kept neighbours. Removing a
    point does not change the sorted order of the others, so every objective
    is sorted once and each round only finds the kept neighbours again
    (a cumulative max/min over the sorted order, O(N m)). Ties go to the
    lower index.

    Args:
      f: (N, m) objectives of mutually non-dominated points.
      keep: (N,) bool, the points kept so far.
      capacity: how many may stay.

    Returns:
      (N,) bool, a subset of `keep` of size min(capacity, sum(keep)).
    """
    n, m = f.shape
    orders = jnp.argsort(f, axis=0, stable=True)                              # (N, m)
    sorted_f = jnp.take_along_axis(f, orders, axis=0)                          # (N, m)
    positions = jnp.arange(n)[:, None]

    def crowding(keep):
        kept = keep[orders]                                                    # (N, m) sorted
        previous = jax.lax.cummax(jnp.where(kept, positions, -1), axis=0)
        previous = jnp.concatenate([jnp.full((1, m), -1), previous[:-1]])       # strictly before
        following = jax.lax.cummin(jnp.where(kept, positions, n), axis=0, reverse=True)
        following = jnp.concatenate([following[1:], jnp.full((1, m), n)])       # strictly after
        low = jnp.min(jnp.where(kept, sorted_f, jnp.inf), axis=0)              # (m,)
        high = jnp.max(jnp.where(kept, sorted_f, -jnp.inf), axis=0)
        span = jnp.where(high > low, high - low, 1.0)
        gap = (jnp.take_along_axis(sorted_f, jnp.clip(following, 0, n - 1), axis=0)
               - jnp.take_along_axis(sorted_f, jnp.clip(previous, 0, n - 1), axis=0)) / span
        boundary = (previous < 0) | (following >= n)
        contribution = jnp.where(boundary, jnp.inf, jnp.where(high > low, gap, 0.0))
        per_point = jnp.zeros((n, m), f.dtype).at[orders, jnp.arange(m)].set(contribution)
        return jnp.where(keep, jnp.sum(per_point, axis=1), jnp.inf)            # (N,)

    def too_many(keep):
        return jnp.sum(keep) > capacity

    def drop_most_crowded(keep):
        return keep.at[jnp.argmin(crowding(keep))].set(False)

    return jax.lax.while_loop(too_many, drop_most_crowded, keep)


def prune_by_crowding_2d(f: Array, keep: Array, capacity: int) -> Array:
    """`prune_by_crowding` for m = 2, the same points dropped in far fewer rounds.

    On a two-objective front sorted by f1 both objectives share each point's kept
    neighbours, so its crowding is (f1[next] - f1[prev])/span1 + (f2[prev] - f2[next])/span2,
    the extremes (infinite) stay, the spans stay fixed, and dropping a point changes
    only its two neighbours' crowding, which can only grow. So the one-at-a-time
    removal's next steps can be taken together: in the order of (crowding, index),
    a prefix of the kept interior points whose every member is smaller than each
    neighbour's crowding after an earlier member's removal, and adjacent to none of
    the earlier members, is exactly what dropping the minimum again and again would
    drop first. Each round drops the longest such prefix (at least the minimum, at
    most the excess): a few rounds a generation where one-at-a-time took the excess,
    up to P. Where no interior point is left (capacity < 2) the lowest kept index
    goes, one per round. Off the CPU the first rounds are peeled out of the loop
    (`compiler.peeled_while_loop`), the same points dropped.

    Args:
      f: (N, 2) objectives of mutually non-dominated points (where keep).
      keep: (N,) bool, the points kept so far.
      capacity: how many may stay.

    Returns:
      (N,) bool, a subset of `keep` of size min(capacity, sum(keep)).
    """
    n = f.shape[0]
    big = jnp.asarray(jnp.inf, f.dtype)
    order = jnp.lexsort((jnp.arange(n), jnp.where(keep, f[:, 0], big)))      # kept by f1 first
    sorted_f = f[order]
    positions = jnp.arange(n)
    kept_f = jnp.where(keep[order][:, None], sorted_f, jnp.nan)
    span = jnp.nanmax(kept_f, axis=0) - jnp.nanmin(kept_f, axis=0)
    span = jnp.where(span > 0, span, 1.0)                                      # (2,)
    index = order                                                              # original index

    def between(a, b):                                  # crowding of a point between a and b
        gap = jnp.abs(sorted_f[jnp.clip(b, 0, n - 1)] - sorted_f[jnp.clip(a, 0, n - 1)])
        return jnp.where((a < 0) | (b >= n), big, jnp.sum(gap / span, axis=-1))

    def too_many(kept):
        return jnp.sum(kept) > capacity

    def drop_round(kept):
        previous = jax.lax.cummax(jnp.where(kept, positions, -1))
        previous = jnp.concatenate([jnp.full((1,), -1), previous[:-1]])         # strictly before
        following = jax.lax.cummin(jnp.where(kept, positions, n), reverse=True)
        following = jnp.concatenate([following[1:], jnp.full((1,), n)])         # strictly after
        value = jnp.where(kept, between(previous, following), big)             # (N,) crowding
        # Removing i alone: its neighbours' new crowding.
        before_previous = jnp.where(previous >= 0, previous[jnp.maximum(previous, 0)], -1)
        after_following = jnp.where(following < n, following[jnp.minimum(following, n - 1)], n)
        grown = jnp.minimum(jnp.where(previous >= 0, between(before_previous, following), big),
                            jnp.where(following < n, between(previous, after_following), big))
        rank, rank_order = sorting.ranks_and_order((index, value))             # by (crowding, index)
        ranked_value = value[rank_order]
        ranked_grown = grown[rank_order]
        lowest_grown_before = jnp.concatenate([jnp.full((1,), big), jax.lax.cummin(ranked_grown)[:-1]])
        neighbour_rank = lambda j: jnp.where((j >= 0) & (j < n), rank[jnp.clip(j, 0, n - 1)], n)
        adjacent_before = (neighbour_rank(previous)[rank_order] < jnp.arange(n)) | \
                          (neighbour_rank(following)[rank_order] < jnp.arange(n))
        fits = jnp.isfinite(ranked_value) & (ranked_value < lowest_grown_before) & ~adjacent_before
        fits = fits | (jnp.arange(n) == 0) & jnp.isfinite(ranked_value)     # the minimum always
        length = jnp.minimum(jnp.argmin(jnp.concatenate([fits, jnp.zeros(1, bool)])),
                             jnp.sum(kept) - capacity)
        drop_ranked = (jnp.arange(n) < length)
        drop = jnp.zeros(n, bool).at[rank_order].set(drop_ranked)
        fallback = positions == jnp.argmax(kept)                               # no interior left
        return kept & ~jnp.where(jnp.any(drop), drop, fallback)

    kept_sorted = compiler.peeled_while_loop(too_many, drop_round, keep[order], compiler.peel_rounds())
    return jnp.zeros(n, bool).at[order].set(kept_sorted)
