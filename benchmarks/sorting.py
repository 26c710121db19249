"""Pairwise orders (`ur5jax.sorting`) against XLA's sort, alone and inside the optimisers.

    python -m benchmarks.sorting [--sizes 50,100,200,300,400,600] [--generations 250]

First table: one stable order of n values by (float value, index), the key pair of the
archive's orders, as `jnp.lexsort` and as `sorting.lexsort` with the pairwise order forced,
each timed in a jitted loop of 200 orders (compile time apart); and 100 rows of 100 values
ordered by value alone (MOEA/D's visiting order at P = 100).  Second table: MOEA/D and
NSGA-II on ZDT1 (P = 100, float32), median of 5 warm runs, with every order of the
optimisers by XLA's sort (`PAIRWISE_LIMIT = 0`, the baseline) and with ur5jax's, in one
process; seed 0's fronts are compared bit for bit.
"""
from __future__ import annotations

import contextlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import OneLineParser, device_name, print_table, time_compiled
from ur5jax import optim, sorting
from ur5jax.optim.problems import PROBLEMS

LOOP = 200


def _looped(order):
    """LOOP orders of x, each on the previous order's first entry nudged, so that XLA
    can hoist none of them out of the loop."""
    def run(x):
        def body(x, _):
            first = order(x)[..., :1].astype(x.dtype)
            return x + 1e-7 * first, None
        return jax.lax.scan(body, x, None, length=LOOP)[0]
    return run


@contextlib.contextmanager
def pairwise_limit(limit: int):
    """sorting.PAIRWISE_LIMIT = limit for the programs traced inside (jax's caches are
    cleared on entry, as the limit is read when a program is traced)."""
    saved, sorting.PAIRWISE_LIMIT = sorting.PAIRWISE_LIMIT, limit
    jax.clear_caches()
    try:
        yield
    finally:
        sorting.PAIRWISE_LIMIT = saved


def _keys(with_index: bool):
    """(index, value) as the archive's orders have them, or the value alone (MOEA/D's rows)."""
    return (lambda v: (jnp.arange(v.shape[-1]), v)) if with_index else (lambda v: (v,))


def order_rows(sizes, repeats=3):
    rows = []
    rng = np.random.default_rng(0)
    shapes = [(n,) for n in sizes] + [(100, 100)]
    for shape in shapes:
        x = jnp.asarray(rng.random(shape), jnp.float32)
        keys = _keys(len(shape) == 1)
        sort_compile, sort_s = time_compiled(_looped(lambda v: jnp.lexsort(keys(v))), x, repeats=repeats)
        with pairwise_limit(shape[-1]):
            pair_compile, pair_s = time_compiled(_looped(lambda v: sorting.lexsort(keys(v))), x, repeats=repeats)
            same = bool(jnp.all(jax.jit(lambda v: sorting.lexsort(keys(v)))(x) == jnp.lexsort(keys(x))))
        rows.append(["x".join(map(str, shape)), sort_s / LOOP * 1e6, pair_s / LOOP * 1e6, sort_s / pair_s,
                     sort_compile, pair_compile, same])
    return rows


def optimiser_rows(generations: int, seeds=5):
    problem = PROBLEMS["zdt1"]
    rows = []
    for algorithm in ("moead", "nsga2"):
        fronts, cells = [], []

        def one(seed):
            start = time.perf_counter()
            result = optim.optimize(problem.evaluate, problem.lower, problem.upper, algorithm=algorithm,
                                    population=100, generations=generations, seed=seed)
            return result, time.perf_counter() - start

        for limit in (0, sorting.PAIRWISE_LIMIT):
            with pairwise_limit(limit):
                first, first_s = one(0)
                times = [one(seed)[1] for seed in range(seeds)]
            fronts.append(first.front)
            cells += [float(np.median(times)), first_s - float(np.median(times))]
        rows.append([algorithm, *cells, cells[0] / cells[2], bool(np.array_equal(fronts[0], fronts[1]))])
    return rows


def main(argv=None) -> None:
    parser = OneLineParser("benchmarks.sorting", description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="50,100,200,300,400,600")
    parser.add_argument("--generations", type=int, default=250)
    args = parser.parse_args(argv)
    try:
        sizes = [int(s) for s in args.sizes.split(",")]
    except ValueError:
        parser.error(f"--sizes must be comma-separated integers, got {args.sizes!r}")
    if not sizes or min(sizes) < 1 or args.generations < 1:
        parser.error("--sizes must be positive integers and --generations at least 1")
    print_table(f"One stable order, {device_name()}, float32, the best of 3 loops of {LOOP} "
                f"(us per order; compile s of the loop apart)",
                ["n", "XLA sort us", "pairwise us", "speed-up", "sort compile s", "pairwise compile s", "same order"],
                order_rows(sizes))
    print_table(f"ZDT1, P = 100, {args.generations} generations, float32, median of 5 warm runs (s); compile "
                f"s = first run - median; PAIRWISE_LIMIT = {sorting.PAIRWISE_LIMIT}",
                ["algorithm", "XLA sorts run s", "compile s", "ur5jax run s", "compile s", "speed-up", "same front"],
                optimiser_rows(args.generations))


if __name__ == "__main__":
    main()
