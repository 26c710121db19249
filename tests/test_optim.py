"""Building blocks of ur5jax.optim against naive loops, and the run machinery:
determinism, chunked == single run (bit for bit), no recompilation, vmap."""
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ur5jax.optim as uo
from ur5jax import compiler
from ur5jax.optim import moead
from ur5jax.optim.archive import prune_by_crowding, prune_by_crowding_2d
from ur5jax.optim.problems import zdt1

# --------------------------------------------------------------- naive oracles


def naive_cdp_better(g_a, cv_a, g_b, cv_b):
    if cv_a == 0 and cv_b > 0:
        return True
    if cv_a > 0 and cv_b > 0:
        return cv_a < cv_b
    if cv_a == 0 and cv_b == 0:
        return g_a < g_b
    return False


def naive_dominates(a, b):
    return all(x <= y for x, y in zip(a, b)) and any(x < y for x, y in zip(a, b))


def naive_constrained_dominates(f_a, cv_a, f_b, cv_b):
    if cv_a == 0 and cv_b > 0:
        return True
    if cv_a > 0 and cv_b > 0:
        return cv_a < cv_b
    if cv_a == 0 and cv_b == 0:
        return naive_dominates(f_a, f_b)
    return False


def naive_ranks(f, cv):
    n = len(f)
    ranks, remaining, front = [None] * n, set(range(n)), 0
    while remaining:
        current = [i for i in remaining
                   if not any(naive_constrained_dominates(f[j], cv[j], f[i], cv[i]) for j in remaining)]
        for i in current:
            ranks[i] = front
        remaining -= set(current)
        front += 1
    return ranks


def naive_crowding(f, ranks):
    n, m = f.shape
    distance = np.zeros(n)
    for r in set(ranks):
        members = [i for i in range(n) if ranks[i] == r]
        for k in range(m):
            ordered = sorted(members, key=lambda i: (f[i, k], i))
            span = f[ordered[-1], k] - f[ordered[0], k]
            distance[ordered[0]] = distance[ordered[-1]] = np.inf
            for s in range(1, len(ordered) - 1):
                if span > 0:
                    distance[ordered[s]] += (f[ordered[s + 1], k] - f[ordered[s - 1], k]) / span
    return distance


def random_objectives(rng, n, m=2, levels=5):
    """Objectives on a coarse grid (many ties) and violations, a third of them 0."""
    f = rng.integers(0, levels, size=(n, m)).astype(np.float32)
    cv = np.where(rng.uniform(size=n) < 0.35, 0.0, rng.integers(1, 4, size=n)).astype(np.float32)
    return f, cv


# ------------------------------------------------------------ CDP and ranking


def test_cdp_ordering_matches_naive_double_loop():
    rng = np.random.default_rng(0)
    g = rng.integers(0, 3, 40).astype(np.float32)
    cv = np.where(rng.uniform(size=40) < 0.5, 0.0, rng.integers(1, 3, 40)).astype(np.float32)
    better = np.asarray(uo.cdp_better(g[:, None], cv[:, None], g[None, :], cv[None, :]))
    expected = np.array([[naive_cdp_better(g[i], cv[i], g[j], cv[j]) for j in range(40)]
                         for i in range(40)])
    np.testing.assert_array_equal(better, expected)
    assert not np.any(better & better.T)                    # antisymmetric: a strict order


def test_constrained_domination_matrix_matches_naive_double_loop():
    rng = np.random.default_rng(1)
    for m in (2, 3):
        f, cv = random_objectives(rng, 30, m)
        matrix = np.asarray(uo.constrained_domination_matrix(f, cv))
        expected = np.array([[naive_constrained_dominates(f[i], cv[i], f[j], cv[j])
                              for j in range(30)] for i in range(30)])
        np.testing.assert_array_equal(matrix, expected)


def test_pareto_ranks_and_crowding_match_naive():
    rng = np.random.default_rng(2)
    for _ in range(5):
        f, cv = random_objectives(rng, 25)
        expected = naive_ranks(f, cv)
        domination = uo.constrained_domination_matrix(f, cv)
        np.testing.assert_array_equal(np.asarray(uo.pareto_ranks(domination)), expected)
        partial = np.asarray(uo.pareto_ranks(domination, needed=10))
        ranked = partial < 25
        assert ranked.sum() >= 10
        np.testing.assert_array_equal(partial[ranked], np.asarray(expected)[ranked])
        assert np.all(np.asarray(expected)[~ranked] > partial[ranked].max())
        f_real = rng.uniform(size=(25, 2)).astype(np.float32)
        crowding = np.asarray(uo.crowding_distance(f_real, jnp.asarray(expected)))
        np.testing.assert_allclose(crowding, naive_crowding(f_real, expected), rtol=1e-5)


def test_cdp_best_index():
    g = jnp.array([3.0, 1.0, 2.0, 0.0])
    cv = jnp.array([0.0, 0.0, 0.5, 0.2])
    assert int(uo.cdp_best_index(g, cv, jnp.array([True, True, True, True]))[0]) == 1
    assert int(uo.cdp_best_index(g, cv, jnp.array([False, False, True, True]))[0]) == 3
    index, any_masked = uo.cdp_best_index(g, cv, jnp.zeros(4, bool))
    assert not bool(any_masked)


# ------------------------------------------------------------------- archive


def naive_nondominated_unique(f):
    keep = []
    for i in range(len(f)):
        if any(naive_dominates(f[j], f[i]) for j in range(len(f))):
            continue
        if any(np.array_equal(f[i], f[j]) for j in keep):
            continue
        keep.append(i)
    return f[keep]


def as_set(f):
    return {tuple(row) for row in np.asarray(f).tolist()}


def test_archive_keeps_exactly_the_feasible_nondominated_set():
    rng = np.random.default_rng(3)
    archive = uo.archive_init(64, 3, 2)
    seen = []
    update = jax.jit(uo.archive_update)
    for _ in range(6):
        f, cv = random_objectives(rng, 20, levels=8)
        x = rng.uniform(size=(20, 3)).astype(np.float32)
        archive = update(archive, x, f, cv)
        seen.append(f[cv == 0])
        expected = naive_nondominated_unique(np.concatenate(seen))
        valid = np.asarray(archive.valid)
        assert len(expected) <= 64 and valid.sum() == len(expected)
        assert as_set(np.asarray(archive.f)[valid]) == as_set(expected)
        assert np.all(valid[: valid.sum()])                  # valid entries first


def test_two_objective_filter_matches_the_pairwise_one():
    """The O(N log N) sort for m = 2 keeps exactly the rows the (N, N) comparison keeps,
    on grids with many ties and copies, infinities and unusable rows."""
    from ur5jax.optim.archive import _non_dominated_2d, _non_dominated_pairwise
    rng = np.random.default_rng(12)
    fast, slow = jax.jit(_non_dominated_2d), jax.jit(_non_dominated_pairwise)
    for trial in range(60):
        n = 40
        f = rng.integers(0, 5, size=(n, 2)).astype(float) if trial % 2 else rng.uniform(size=(n, 2))
        f[rng.integers(0, n)] = np.inf
        usable = (rng.uniform(size=n) < 0.7) & np.all(np.isfinite(f), axis=1)
        np.testing.assert_array_equal(np.asarray(fast(f, usable)), np.asarray(slow(f, usable)))


def test_archive_capacity_keeps_extremes_and_matching_x():
    rng = np.random.default_rng(4)
    t = rng.uniform(size=200).astype(np.float32)
    f = np.stack([t, 1 - t], axis=1)                         # all mutually non-dominated
    x = np.stack([t, 2 * t], axis=1)
    archive = uo.archive_update(uo.archive_init(16, 2, 2), x, f, np.zeros(200, np.float32))
    assert int(archive.valid.sum()) == 16
    kept = np.asarray(archive.f)
    assert t.min() in kept[:, 0] and t.max() in kept[:, 0]
    np.testing.assert_array_equal(np.asarray(archive.x)[:, 0], kept[:, 0])
    gaps = np.diff(np.sort(kept[:, 0]))
    assert gaps.max() < 3 * (t.max() - t.min()) / 15           # spread, not clustered


@pytest.mark.parametrize("prune_fn, peel", [(prune_by_crowding, 0), (prune_by_crowding_2d, 0),
                                         (prune_by_crowding_2d, 3)])
def test_prune_by_crowding_matches_naive_iterative_removal(prune_fn, peel, monkeypatch):
    """Both the general removal (one point a round) and the two-objective one (many
    points a round) drop exactly what dropping the most crowded point again and again
    drops; fronts of many sizes, uneven spacing, an unkept start, several capacities.
    peel = 3: the GPU's form, the first rounds taken out of the loop."""
    monkeypatch.setattr(compiler, "peel_rounds", lambda count=4: peel)
    rng = np.random.default_rng(5)
    # A new function for each case: jax.jit(prune) would share the trace cache of `prune`
    # itself, so the peel = 3 case would rerun the programs traced for peel = 0.  capacity
    # is traced (it only enters comparisons): one compile per front size.
    prune = jax.jit(lambda f, keep, capacity: prune_fn(f, keep, capacity))
    for trial in range(12):
        n = (9, 23, 39)[trial % 3]
        t = np.sort(rng.uniform(size=n) ** rng.uniform(0.5, 3)).astype(np.float64)
        f = np.stack([t, (1 - t) ** rng.uniform(0.5, 2)], axis=1)
        start = rng.uniform(size=n) < 0.85
        capacity = int(rng.integers(2, max(3, start.sum())))
        keep = start.copy()
        while keep.sum() > capacity:
            distance = np.full(n, np.inf)
            members = np.flatnonzero(keep)
            distance[members] = naive_crowding(f[members], [0] * len(members))
            keep[np.argmin(distance)] = False
        pruned = np.asarray(prune(jnp.asarray(f), jnp.asarray(start), capacity))
        np.testing.assert_array_equal(pruned, keep)


def test_weights_and_neighbourhoods():
    w = moead.uniform_weights(7, 2)
    np.testing.assert_allclose(w.sum(1), 1.0)
    np.testing.assert_allclose(w[:, 0], np.linspace(0, 1, 7))
    w3 = moead.uniform_weights(15, 3)                        # H = 4: C(6, 2) = 15
    assert len({tuple(r) for r in w3.round(9)}) == 15 and np.allclose(w3.sum(1), 1.0)
    with pytest.raises(ValueError):
        moead.uniform_weights(16, 3)
    neighbours = moead.neighbourhoods(w, 3)
    np.testing.assert_array_equal(neighbours[:, 0], np.arange(7))
    assert set(neighbours[3]) == {2, 3, 4}


# ------------------------------------------------------- MOEA/D replacement


def naive_replacement(g_current, cv_current, g_children, cv_children, visits, first, nr,
                      sequential):
    """Li & Zhang 2009 step 2.4 as loops: child c walks visits[c] (skipping repeats) and
    replaces where the subproblem's holder is not CDP-better, at most nr times;
    batched: against the start-of-generation holder, then the CDP-best taker wins."""
    population = len(g_current)
    source = [-1] * population
    g_now, cv_now = list(g_current), list(cv_current)
    chosen = {}
    for c in range(len(cv_children)):
        count = 0
        for k, j in enumerate(visits[c]):
            if count == nr:
                break
            reference = (g_now[j], cv_now[j]) if sequential else (g_current[j], cv_current[j])
            if first[c, k] and not naive_cdp_better(*reference, g_children[c, k], cv_children[c]):
                count += 1
                if sequential:
                    source[j], g_now[j], cv_now[j] = c, g_children[c, k], cv_children[c]
                else:
                    chosen.setdefault(j, []).append((c, g_children[c, k]))
    for j, takers in chosen.items():
        best, best_g = takers[0]
        for c, g in takers[1:]:
            if naive_cdp_better(g, cv_children[c], best_g, cv_children[best]):
                best, best_g = c, g
        source[j] = best
    return source


@pytest.mark.parametrize("sequential", [True, False])
def test_replacement_variants_match_naive_loops(sequential):
    rng = np.random.default_rng(7)
    replacement = moead.sequential_replacement if sequential else moead.batched_replacement
    replacement = jax.jit(replacement)
    p, t = 12, 5
    for nr in (1, 2, 3):
        g_current = rng.integers(0, 4, p).astype(np.float32)
        cv_current = np.where(rng.uniform(size=p) < 0.6, 0, rng.integers(1, 3, p)).astype(np.float32)
        g_children = rng.integers(0, 4, (p, t)).astype(np.float32)
        cv_children = np.where(rng.uniform(size=p) < 0.6, 0, rng.integers(1, 3, p)).astype(np.float32)
        visits = rng.integers(0, p, (p, t)).astype(np.int32)      # with repeats
        first = np.array([[j not in row[:k] for k, j in enumerate(row)] for row in visits])
        source = replacement(g_current, cv_current, g_children, cv_children, visits, first, nr)
        expected = naive_replacement(g_current, cv_current, g_children, cv_children, visits,
                                     first, nr, sequential)
        np.testing.assert_array_equal(np.asarray(source), expected)


def test_visiting_order():
    """A neighbourhood pool is visited whole in a random order; a whole-population pool
    visits T uniform draws, repeats flagged; the first visits are uniform."""
    neighbours = np.tile(np.arange(4, dtype=np.int32), (2000, 1)) + 3
    u = np.random.default_rng(8).uniform(size=(2000, 4))
    visits, first = moead.visiting_order(u, np.arange(2000) < 1000, neighbours)
    visits, first = np.asarray(visits), np.asarray(first)
    assert all(sorted(row) == [3, 4, 5, 6] for row in visits[:1000]) and first[:1000].all()
    counts = np.bincount(visits[:1000, 0] - 3, minlength=4)
    assert counts.min() > 200                                # each neighbour first ~1/4
    anywhere = visits[1000:]
    assert anywhere.max() < 2000 and len(np.unique(anywhere[:, 0])) > 500
    expected_first = np.array([[j not in row[:k] for k, j in enumerate(row)] for row in anywhere])
    np.testing.assert_array_equal(first[1000:], expected_first)
    # K = P (the papers' loop): a whole-population pool is a permutation of everyone, and a
    # neighbourhood its T members followed by padding that is never visited.
    u = np.random.default_rng(9).uniform(size=(6, 6))
    visits, first = moead.visiting_order(u, np.arange(6) < 3, np.tile(np.arange(2, dtype=np.int32), (6, 1)))
    visits, first = np.asarray(visits), np.asarray(first)
    assert all(sorted(row) == list(range(6)) for row in visits[3:]) and first[3:].all()
    assert all(sorted(row[:2]) == [0, 1] for row in visits[:3]) and not first[:3, 2:].any()
    assert moead.visit_width(50, 5, None) == 50 and moead.visit_width(10_000, 100, None) == moead.MAX_VISITS
    assert moead.visit_width(10_000, 100, 64) == 100


# ------------------------------------------------ run machinery and the API

N = 6
LOWER, UPPER = np.zeros(N), np.ones(N)
SMALL = dict(population=16)
# Every test below reuses these (problem, shapes, options), so the compiled
# init/run programs come from jit's cache after the first use.
ALGORITHM_OPTIONS = [("moead", {}),
                     ("moead", dict(update="batched", variation="de", decomposition="pbi")),
                     ("nsga2", {}), ("pso", {})]


def trees_equal(a, b):
    leaves_a, leaves_b = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(leaves_a) == len(leaves_b) and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(leaves_a, leaves_b))


@pytest.mark.parametrize("algorithm,options", ALGORITHM_OPTIONS)
def test_chunked_run_equals_single_run_bit_for_bit(algorithm, options):
    state = uo.init(jax.random.PRNGKey(3), zdt1, LOWER, UPPER, algorithm=algorithm, **SMALL,
                    **options)
    single, history = uo.run(state, zdt1, LOWER, UPPER, generations=20, **options)
    half, history_1 = uo.run(state, zdt1, LOWER, UPPER, generations=10, **options)
    chunked, history_2 = uo.run(half, zdt1, LOWER, UPPER, generations=10, **options)
    assert trees_equal(single, chunked)
    assert trees_equal(history, uo.concatenate_histories([history_1, history_2]))
    assert int(single.generation) == 20
    assert set(history) == {"hypervolume", "feasible_fraction", "archive_size", "min_cv"}
    assert all(v.shape == (20,) for v in history.values())
    # Determinism: the same key gives the same run, another key another run.
    again, _ = uo.run(uo.init(jax.random.PRNGKey(3), zdt1, LOWER, UPPER, algorithm=algorithm,
                              **SMALL, **options), zdt1, LOWER, UPPER, generations=20, **options)
    assert trees_equal(single, again)
    other, _ = uo.run(uo.init(jax.random.PRNGKey(4), zdt1, LOWER, UPPER, algorithm=algorithm,
                              **SMALL, **options), zdt1, LOWER, UPPER, generations=20, **options)
    assert not np.array_equal(np.asarray(single.x), np.asarray(other.x))


def test_second_call_does_not_recompile_and_one_evaluate_per_generation():
    traces, calls = [], []

    def counted(x):
        traces.append(1)                                     # runs only while tracing
        jax.debug.callback(lambda: calls.append(1))          # runs at every execution
        return zdt1(x)

    first = uo.optimize(counted, LOWER, UPPER, algorithm="moead", population=16, generations=7,
                        seed=0)
    traced = len(traces)
    assert len(calls) == 8                                   # init + one call per generation
    # New seed and a new traced number (delta): same compiled programs.
    second = uo.optimize(counted, LOWER, UPPER, algorithm="moead", population=16, generations=7,
                         seed=1, delta=0.8)
    assert len(traces) == traced
    assert len(calls) == 16
    assert not np.array_equal(first.x, second.x)


def test_vmap_over_seeds_equals_separate_runs():
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    options = uo.make_options("moead")
    states = jax.vmap(lambda k: moead.init(k, zdt1, LOWER, UPPER, 16, options))(keys)
    states, history = jax.vmap(lambda s: moead.run(s, zdt1, LOWER, UPPER, 10, options))(states)
    assert history["hypervolume"].shape == (3, 10)
    for i in (0, 2):
        single, _ = moead.run(moead.init(keys[i], zdt1, LOWER, UPPER, 16, options), zdt1, LOWER,
                              UPPER, 10, options)
        np.testing.assert_allclose(np.asarray(states.f[i]), np.asarray(single.f), rtol=1e-6)


def test_generation_given_apart_keeps_the_phase_switch_a_branch_under_vmap():
    """With `start`, the steps of a vmapped run see one generation number, so MOEA/D's
    switch to the steady-state update is a `cond` that runs one side (without it, vmap
    turns it into a select of both); chunks with their own start give the separate runs
    (to rounding: the branch compiles apart from the select), and a start that is not
    the state's generation is refused."""
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    options = uo.make_options("moead", steady_state_from=4)
    states = jax.vmap(lambda k: moead.init(k, zdt1, LOWER, UPPER, 16, options))(keys)

    def chunk(start):
        return jax.vmap(lambda s: uo.run(s, zdt1, LOWER, UPPER, generations=4, options=options, start=start))

    def branches(start):
        return str(jax.make_jaxpr(chunk(start))(states)).count("cond[")

    assert branches(jnp.int32(0)) > branches(None)
    first, _ = chunk(jnp.int32(0))(states)
    given, history = chunk(jnp.int32(4))(first)                                  # generations 4-7: the switch
    assert history["hypervolume"].shape == (3, 4)
    np.testing.assert_array_equal(np.asarray(given.generation), [8, 8, 8])
    for i in (0, 2):
        single, _ = uo.run(jax.tree_util.tree_map(lambda a: a[i], states), zdt1, LOWER, UPPER, generations=8,
                           options=options)
        for field in ("x", "f", "ideal"):
            np.testing.assert_allclose(np.asarray(getattr(given, field)[i]), np.asarray(getattr(single, field)),
                                       rtol=1e-6)
    one = jax.tree_util.tree_map(lambda a: a[0], states)
    with pytest.raises(ValueError, match="start must equal the state's generation count 0, got 3"):
        uo.run(one, zdt1, LOWER, UPPER, generations=2, options=options, start=3)


def test_optimize_result_packaging():
    result = uo.optimize(zdt1, LOWER, UPPER, algorithm="moead", population=16, generations=10,
                         seed=0, reference_point=(1.1, 1.1))
    assert result.algorithm == "moead" and result.update == "sequential"
    assert result.evaluations == 16 * 11
    assert result.x.shape == (16, N) and result.f.shape == (16, 2) and result.cv.shape == (16,)
    k = len(result.front)
    assert 0 < k <= 16 and result.archive_x.shape == (k, N)
    assert np.all(np.diff(result.front[:, 0]) >= 0)            # sorted by f1
    f, cv = zdt1(jnp.asarray(result.archive_x))
    np.testing.assert_allclose(np.asarray(f), result.front, rtol=1e-6)
    assert np.all(np.asarray(cv) == 0)
    for i, j in itertools.permutations(range(k), 2):
        assert not naive_dominates(result.front[i], result.front[j])
    assert result.history["archive_size"][-1] == k
    assert np.all(np.diff(result.history["hypervolume"]) >= -1e-6)   # archive HV never drops much
    assert uo.optimize(zdt1, LOWER, UPPER, algorithm="nsga2", population=16, generations=10).update \
        == "batched"


def test_initial_population_can_be_given():
    start = np.linspace(-0.5, 1.5, 16 * N).reshape(16, N)
    state = uo.init(jax.random.PRNGKey(3), zdt1, LOWER, UPPER, algorithm="nsga2", population=16,
                    initial_x=start)
    np.testing.assert_allclose(np.asarray(state.x), np.clip(start, 0, 1), rtol=1e-7)
    np.testing.assert_allclose(np.asarray(state.f), np.asarray(zdt1(jnp.clip(start, 0, 1))[0]),
                               rtol=1e-6)
    with pytest.raises(ValueError, match="initial_x"):
        uo.init(jax.random.PRNGKey(3), zdt1, LOWER, UPPER, algorithm="nsga2", population=16,
                initial_x=start[:8])


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="decomposition"):
        uo.make_options("moead", decomposition="chebyshev")
    with pytest.raises(ValueError, match="max_visits"):
        uo.make_options("moead", max_visits=0)
    for name, value in (("delta", 1.5), ("eta_c", float("nan")), ("nr", 0), ("de_f", 0.0),
                        ("epsilon_generations", -1.0), ("epsilon_quantile", 2.0)):
        with pytest.raises(ValueError, match=name):
            uo.make_options("moead", **{name: value})
    with pytest.raises(ValueError, match="p_c"):
        uo.make_options("nsga2", p_c=float("inf"))
    for algorithm, name in (("moead", "normalise"), ("nsga2", "eliminate_duplicates")):
        with pytest.raises(ValueError, match=f"{name} must be True or False, got 'false'"):
            uo.make_options(algorithm, **{name: "false"})
        assert getattr(uo.make_options(algorithm, **{name: False}), name) is False
    with pytest.raises(TypeError, match="unknown moead option"):
        uo.make_options("moead", eta=3.0)
    with pytest.raises(ValueError, match="unknown algorithm"):
        uo.make_options("cmaes")
