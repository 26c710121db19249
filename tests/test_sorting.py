"""ur5jax.sorting against jax's own sort: the same permutation, ties, signed zeros, NaN
and infinities included, for every dtype and axis the optimisers sort."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ur5jax import sorting


def awkward(rng, shape, dtype):
    """Values with many ties, both zeros, both infinities and NaNs of both signs."""
    pool = np.array([0.0, -0.0, 1.5, -1.5, 2.0, np.inf, -np.inf, np.nan, -np.nan, 1e-30, -1e-30, 3.25], dtype)
    values = rng.choice(pool, size=shape)
    return np.where(rng.random(shape) < 0.3, rng.normal(size=shape).astype(dtype), values)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_sort_key_orders_as_jax_sorts(dtype):
    rng = np.random.default_rng(0)
    x = jnp.asarray(awkward(rng, (500,), dtype))
    key = sorting.sort_key(x)
    assert key.dtype == (jnp.int64 if dtype == np.float64 else jnp.int32)
    ordered = x[jnp.argsort(x, stable=True)]
    keys = np.asarray(sorting.sort_key(ordered))
    assert np.all(np.diff(keys) >= 0)                          # jax's order is the keys' order
    same = np.asarray(ordered[1:] == ordered[:-1]) | np.asarray(jnp.isnan(ordered[1:]) & jnp.isnan(ordered[:-1]))
    np.testing.assert_array_equal(np.diff(keys) == 0, same)   # equal exactly where jax counts them equal
    assert int(sorting.sort_key(jnp.asarray(-0.0, dtype))) == int(sorting.sort_key(jnp.asarray(0.0, dtype)))


@pytest.mark.parametrize("n", [1, 7, 200, sorting.PAIRWISE_LIMIT + 1])   # the last one by jnp.lexsort
def test_lexsort_gives_jnp_lexsorts_permutation(n):
    rng = np.random.default_rng(n)
    floats = jnp.asarray(awkward(rng, (n,), np.float32))
    ints = jnp.asarray(rng.integers(0, 4, n), jnp.int32)
    bools = jnp.asarray(rng.random(n) < 0.5)
    words = jnp.asarray(rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32))   # unsigned order
    cases = [(floats,), (ints,), (bools,), (words,), (floats, ints), (jnp.arange(n), floats, ints),
             (-floats, ints), (words, bools), (floats, floats[::-1], ints)]

    @jax.jit
    def both(cases):
        return ([sorting.lexsort(keys) for keys in cases], [jnp.lexsort(keys) for keys in cases],
                sorting.argsort(floats), jnp.argsort(floats, stable=True), sorting.ranks_and_order(cases[-1]))

    got, want, got_argsort, want_argsort, (rank, order) = both(cases)
    np.testing.assert_array_equal(np.asarray(order), np.asarray(want[-1]))
    assert rank.dtype == jnp.int32
    np.testing.assert_array_equal(np.asarray(rank)[np.asarray(order)], np.arange(n))   # the order's inverse
    for got_order, want_order in zip(got, want):
        assert got_order.dtype == want_order.dtype
        np.testing.assert_array_equal(np.asarray(got_order), np.asarray(want_order))
    np.testing.assert_array_equal(np.asarray(got_argsort), np.asarray(want_argsort))


def test_lexsort_along_any_axis_of_a_batch():
    rng = np.random.default_rng(3)
    x = jnp.asarray(awkward(rng, (3, 50, 4), np.float64))
    y = jnp.asarray(rng.integers(0, 3, (3, 50, 4)), jnp.int32)

    @jax.jit
    def both(x, y):
        axes = (0, 1, -1)
        return ([sorting.lexsort((x, y), axis=a) for a in axes] + [sorting.argsort(x, axis=1)]
                + [jax.vmap(lambda a, b: sorting.lexsort((a, b)))(x[:, :, 0], y[:, :, 0])],
                [jnp.lexsort((x, y), axis=a) for a in axes] + [jnp.argsort(x, axis=1, stable=True)]
                + [jnp.lexsort((x[:, :, 0], y[:, :, 0]))])

    for got, want in zip(*both(x, y)):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
