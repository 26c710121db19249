"""Stable sorting orders of small arrays by pairwise comparison, equal to jnp.lexsort's.

XLA:CPU runs a sort as a comparison sort that calls its compiled comparator once per
comparison: about 14 us for 200 values with two keys on this project's 2-core CPU, and
MOEA/D's visiting order sorts P rows of P uniforms every generation (27 % of a MOEA/D
run on ZDT1 at P = 100).  Up to `PAIRWISE_LIMIT` values the order is computed instead
from all n^2 comparisons, which vectorise: each value's rank is the number of values
that go before it (an earlier key decides, ties go to the lower index, as in a stable
sort), and the order is the inverse permutation of the ranks.  `python -m
benchmarks.sorting` on that CPU: one order of 200 values 1.3-2.3x faster than the sort,
of 600 values 1.1x, 100 rows of 100 values 6x (the machine's speed moves each run).

It serves the sorts that run many times a generation: MOEA/D's visiting order (P sorts),
the archive's pruning rounds (a sort a round) and its dominance sweep (also twice in
every nadir estimate), NSGA-II's copy detection (P + 2P rows).  A sort that runs once a
generation keeps jnp's: a pairwise order compiles about 0.06 s longer than a sort, which
a run of a few hundred generations does not win back (measured with every sort of the
optimisers pairwise: runs 1.3-2x faster, compilation 0.5 s longer per program; with these
sites only, compilation about 0.1 s longer).

Keys compare as jax's sort comparator compares them (`_sort_lt_comparator` in
jax/_src/lax/lax.py): floats in the total order -inf < ... < -0.0 = 0.0 < ... < inf < NaN,
every NaN equal, integers and booleans as themselves.  Floats are mapped to integers with
that order (`sort_key`), so the order is the sort's permutation exactly, and whatever is
computed from it keeps every bit.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array

PAIRWISE_LIMIT = 400  # longest axis sorted by comparisons (n^2 work); a sort above it


def sort_key(x: Array) -> Array:
    """An integer array that orders as jax's sort comparator orders x.

    Floats: the bits as a signed integer, negative values flipped (x ^ max) so that a
    larger magnitude is smaller, after -0.0 is mapped to 0.0 and every NaN to the
    positive quiet NaN (larger than inf).  The standardising is done on the integer
    bits, where no algebraic simplification can drop it.  Other dtypes are returned as
    they are (booleans as int32).
    """
    x = jnp.asarray(x)
    if x.dtype == jnp.bool_:
        return x.astype(jnp.int32)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        return x
    if x.dtype.itemsize not in (4, 8):
        x = x.astype(jnp.float32)
    signed = jnp.int64 if x.dtype.itemsize == 8 else jnp.int32
    bits = jax.lax.bitcast_convert_type(x, signed)
    nan_bits = jax.lax.bitcast_convert_type(jnp.asarray(jnp.nan, x.dtype), signed)
    bits = jnp.where(x == 0, jnp.zeros_like(bits), bits)
    bits = jnp.where(jnp.isnan(x), nan_bits, bits)
    return jnp.where(bits < 0, bits ^ jnp.iinfo(signed).max, bits)


def lexsort(keys, axis: int = -1) -> Array:
    """`jnp.lexsort(keys, axis)`: the stable order by the last key, then the one before,
    ..., ties by index; the same permutation, of jnp.lexsort's dtype.

    Args:
      keys: a sequence of arrays of one shape (the last is the primary key).
      axis: the axis sorted along.
    """
    keys = [jnp.asarray(k) for k in keys]
    if keys[0].ndim == 0 or keys[0].shape[axis] > PAIRWISE_LIMIT:
        return jnp.lexsort(keys, axis=axis)
    ordered = [jnp.moveaxis(sort_key(k), axis, -1) for k in keys]
    order = _pairwise_order
    for _ in range(ordered[0].ndim - 1):
        order = jax.vmap(order)
    return jnp.moveaxis(order(*ordered), -1, axis)


def argsort(x: Array, axis: int = -1) -> Array:
    """`jnp.argsort(x, axis, stable=True)`, the same permutation (`lexsort`)."""
    return lexsort((x,), axis=axis)


def ranks_and_order(keys) -> tuple[Array, Array]:
    """(rank, order) of (n,) keys: order = `lexsort(keys)`, rank its inverse, int32
    (rank[order[k]] = k).  Pairwise, the ranks come first and the order from them; by
    jnp's sort, the other way round."""
    keys = [jnp.asarray(k) for k in keys]
    n = keys[0].shape[0]
    if n > PAIRWISE_LIMIT:
        order = jnp.lexsort(keys)
        return _inverse(order.astype(jnp.int32), jnp.int32), order
    rank = _pairwise_ranks(*[sort_key(k) for k in keys])
    return rank, _inverse(rank, jnp.arange(n).dtype)


def _pairwise_ranks(*keys: Array) -> Array:
    """(n,) int32: how many entries go before each in the stable lexicographic order of
    keys ((n,) integers each, the last primary); before[i, j] = i goes before j."""
    index = jnp.arange(keys[0].shape[0])
    before = index[:, None] < index[None, :]                                # ties: the lower index first
    for key in keys:                                                        # least significant first
        earlier, later = key[:, None], key[None, :]
        before = (earlier < later) | ((earlier == later) & before)
    return jnp.sum(before, axis=0, dtype=jnp.int32)


def _pairwise_order(*keys: Array) -> Array:
    """The stable lexicographic order of keys ((n,) integers each), of jnp.lexsort's dtype."""
    return _inverse(_pairwise_ranks(*keys), jnp.arange(keys[0].shape[0]).dtype)


def _inverse(permutation: Array, dtype) -> Array:
    """The inverse of a permutation of 0 .. n - 1: result[permutation[i]] = i, of dtype."""
    n = permutation.shape[0]
    return jnp.zeros(n, dtype).at[permutation].set(jnp.arange(n, dtype=dtype), unique_indices=True)
