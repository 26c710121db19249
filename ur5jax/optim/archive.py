"""External archive of feasible non-dominated solutions with a fixed capacity.

The archive is a pytree of arrays of static size plus a validity mask, so it
lives inside `jax.lax.scan` and can be checkpointed. Entries are feasible
(cv == 0), mutually non-dominated (Pareto, minimisation) and distinct in f.
When more candidates qualify than there are slots, the ones with the largest
crowding distance (Deb et al. 2002, section III-B) are kept, which keeps the
extremes (infinite crowding) and spreads the rest.
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from ur5jax.optim.cdp import dominates
from ur5jax.optim.ranking import crowding_distance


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
    pair = usable[:, None] & usable[None, :]                                   # (C+P, C+P)
    dominated = jnp.any(dominates(all_f[:, None, :], all_f[None, :, :]) & pair, axis=0)
    # A later copy of an earlier objective vector is dropped (the archive entry
    # comes first, so an existing entry is never replaced by its duplicate).
    size = all_f.shape[0]
    earlier = jnp.arange(size)[:, None] < jnp.arange(size)[None, :]
    same = jnp.all(all_f[:, None, :] == all_f[None, :, :], axis=-1)
    duplicate = jnp.any(same & pair & earlier, axis=0)
    keep = usable & ~dominated & ~duplicate                                    # (C+P,) bool
    crowding = crowding_distance(all_f, jnp.where(keep, 0, 1))                 # (C+P,)
    order = jnp.lexsort((-crowding, ~keep))[:capacity]                         # kept first
    return Archive(x=all_x[order], f=all_f[order], valid=keep[order])
