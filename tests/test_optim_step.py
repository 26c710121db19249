"""One whole MOEA/D generation against a plain-Python transcription of the papers' loop.

`naive_step` follows Zhang & Li 2007 / Li & Zhang 2009 step by step with Python loops
(pool, parents, child, ideal, archive nadir without dominance-resistant points,
normalised scalarisation, CDP with the epsilon level, sequential or batched replacement
honouring nr, or the steady-state loop that mates each child after the previous one has
replaced) and uses the same random numbers as `moead.step` (the same
`draw_uniforms` block, the kernels of `variation.py`, which tests/test_variation.py
checks against their distributions).
Every generation of a short run must give the same population, bit for bit up to
float64 rounding. The cases are chosen so that the switches matter: the oracle's
sequential, batched and steady-state updates, neighbourhood-only and all-eligible pools,
archive and population nadirs, both signs of PBI's penalty, and children that copy a
parent replacing or not (`drop_copies`) give different populations here (asserted
below), so a step that ignored any of them would fail.
"""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ur5jax.optim as uo
from ur5jax.optim import moead
from ur5jax.optim.archive import dominated_pairwise
from ur5jax.optim.common import draw_uniforms
from ur5jax.optim.problems import mw2, zdt1
from ur5jax.optim.variation import de_rand_1, polynomial_mutation, sbx

# The kernels run compiled: eager dispatch of each small op would dominate the test.
sbx, de_rand_1, polynomial_mutation = (jax.jit(k) for k in (sbx, de_rand_1, polynomial_mutation))
P, N = 12, 6
LOWER, UPPER = np.zeros(N), np.ones(N)
GENERATIONS = 6


def naive_g(f, w, ideal, scale, decomposition, theta, pbi_sign=1.0):
    normalised = (f - ideal) / scale
    if decomposition == "weighted_sum":
        return float(np.sum(w * normalised))
    if decomposition == "tchebycheff":
        return float(np.max(np.maximum(w, 1e-6) * np.abs(normalised)))
    direction = w / np.linalg.norm(w)
    d1 = float(normalised @ direction)
    d2 = float(np.linalg.norm(normalised - d1 * direction))
    return d1 + pbi_sign * theta * d2


def naive_better(g_a, cv_a, g_b, cv_b):
    """Deb 2000: feasible beats infeasible; smaller cv; smaller g."""
    if cv_a == 0 and cv_b > 0:
        return True
    if cv_a > 0 and cv_b > 0:
        return cv_a < cv_b
    return cv_a == 0 and cv_b == 0 and g_a < g_b


def naive_dominates(a, b):
    return all(x <= y for x, y in zip(a, b)) and any(x < y for x, y in zip(a, b))


def naive_nadir(held, ideal, keep_resistant=False):
    """Worst per objective of the rows `held`, leaving out (unless keep_resistant) the
    rows that no row dominates but one dominates under the weak trade-off
    t_k = z_k + alpha sum_{j != k} z_j of the objectives z normalised by the worst."""
    worst = held.max(axis=0)
    z = (held - ideal) / np.where(worst - ideal > 0, worst - ideal, 1.0)
    alpha = moead.TRADE_OFF
    traded = [[z[i, k] + alpha * (z[i].sum() - z[i, k]) for k in range(z.shape[1])]
              for i in range(len(z))]
    kept = []
    for i in range(len(held)):
        dominated = any(naive_dominates(held[j], held[i]) for j in range(len(held)))
        traded_dominated = any(naive_dominates(traded[j], traded[i]) for j in range(len(held)))
        if keep_resistant or dominated or not traded_dominated:
            kept.append(held[i])
    return np.max(kept, axis=0)


def naive_child(u, i, x, neighbours, options, all_eligible):
    """Subproblem i's child of the population x, whether it copies x_i or a parent, and
    its visiting order (steps 2.1-2.2 and 2.4's order; K = P here: the papers' loop)."""
    nearby = u["pool"][i] < options.delta
    pool = list(neighbours[i]) if nearby else list(range(P))
    first = min(int(u["first"][i] * len(pool)), len(pool) - 1)
    offset = min(int(u["second"][i] * (len(pool) - 1)), len(pool) - 2)
    a, b = pool[first], pool[(first + 1 + offset) % len(pool)]
    if options.variation == "sbx":
        c1, c2 = sbx(u["pair"][i], u["spread"][i], u["cross"][i], u["swap"][i], x[a], x[b],
                     LOWER, UPPER, options.eta_c, options.p_c)
        trial = c1 if u["pick"][i] < 0.5 else c2
    else:
        trial = de_rand_1(u["cross"][i], u["repair"][i], x[i], x[a], x[b], LOWER, UPPER,
                          options.de_f, options.de_cr)
    child = np.asarray(polynomial_mutation(u["mutate_r"][i], u["mutate"][i], trial, LOWER, UPPER,
                                           options.eta_m, 1.0 / N))
    copy = any(np.array_equal(child, x[j]) for j in (a, b, i))
    if nearby and not all_eligible:                              # the pool in random order
        visits = [neighbours[i][k] for k in np.argsort(u["visit"][i][:neighbours.shape[1]], kind="stable")]
    else:                                                        # everyone in random order
        visits = list(np.argsort(u["visit"][i], kind="stable"))
    return child, copy, visits


def naive_step(state, key, evaluate, options, *, update=None, all_eligible=False,
               nadir_of=("population", "archive"), keep_resistant=False, pbi_sign=1.0, drop_copies=None):
    """The next (x, f, cv, ideal); the keyword switches give the deliberately wrong
    variants used to show that the comparison can fail."""
    update = options.update if update is None else update
    nr = options.nr
    if options.steady_state_from is not None and int(state.generation) >= options.steady_state_from:
        update = "steady_state"                                  # the second phase
        nr = options.nr if options.steady_state_nr is None else options.steady_state_nr
    sequential = update == "sequential"
    drop_copies = options.drop_copies if drop_copies is None else drop_copies
    x, f, cv = (np.asarray(a) for a in (state.x, state.f, state.cv))
    weights, neighbours = np.asarray(state.weights), np.asarray(state.neighbours)
    u = {k: np.asarray(v) for k, v in draw_uniforms(
        key, P, x.dtype, **moead._draw_widths(N, P, options.variation)).items()}
    archive_f = np.asarray(state.archive.f)[np.asarray(state.archive.valid)]
    generation, tc = int(state.generation), options.epsilon_generations
    epsilon = float(state.epsilon_0) * (1 - generation / tc) ** options.epsilon_exponent \
        if generation < tc else 0.0
    level = lambda v: 0.0 if v <= epsilon else float(v)

    def normalisation(population_f, ideal):
        held = []                                                 # the nadir's sources
        if "population" in nadir_of:
            held.append(population_f)
        if "archive" in nadir_of and len(archive_f):
            held.append(archive_f)
        nadir = naive_nadir(np.concatenate(held), ideal, keep_resistant)
        return np.where(nadir - ideal > 0, nadir - ideal, 1.0)

    def scorer(ideal, scale):
        return lambda values, j: naive_g(values, weights[j], ideal, scale, options.decomposition,
                                         options.theta, pbi_sign)

    # Compiled, as in the step: eager dispatch rounds the objectives differently (by an
    # ulp), and a child that copies a member must tie with it exactly, as it does there.
    evaluate = jax.jit(evaluate)
    if update == "steady_state":                                 # Zhang & Li 2007, child by child
        new_x, new_f, new_cv, ideal = x.copy(), f.copy(), cv.copy(), np.asarray(state.ideal)
        for i in range(P):
            child, copy, visits = naive_child(u, i, new_x, neighbours, options, all_eligible)
            f_child, cv_child = (np.asarray(a)[0] for a in evaluate(jnp.asarray(child[None])))
            ideal = np.minimum(ideal, f_child)
            g = scorer(ideal, normalisation(new_f, ideal))
            if drop_copies and copy:
                continue
            replaced = 0
            for j in visits:
                if replaced == nr:
                    break
                if naive_better(g(new_f[j], j), level(new_cv[j]), g(f_child, j), level(cv_child)):
                    continue
                replaced += 1
                new_x[j], new_f[j], new_cv[j] = child, f_child, cv_child
        return new_x, new_f, new_cv, ideal

    children, copies, visits = zip(*(naive_child(u, i, x, neighbours, options, all_eligible) for i in range(P)))
    children = np.stack(children)
    f_children, cv_children = (np.asarray(a) for a in evaluate(jnp.asarray(children)))
    ideal = np.minimum(np.asarray(state.ideal), f_children.min(axis=0))        # step 2.3
    g = scorer(ideal, normalisation(f, ideal))

    new_x, new_f, new_cv = x.copy(), f.copy(), cv.copy()
    chosen = {}
    for c in range(P):                                           # step 2.4
        if drop_copies and copies[c]:                            # a copy takes no subproblem
            continue
        replaced = 0
        for k, j in enumerate(visits[c]):
            if replaced == nr:
                break
            if j in visits[c][:k]:                               # a repeated draw
                continue
            if sequential:
                current = (g(new_f[j], j), level(new_cv[j]))
            else:
                current = (g(f[j], j), level(cv[j]))
            if naive_better(*current, g(f_children[c], j), level(cv_children[c])):
                continue
            replaced += 1
            if sequential:
                new_x[j], new_f[j], new_cv[j] = children[c], f_children[c], cv_children[c]
            else:
                chosen.setdefault(j, []).append(c)
    for j, takers in chosen.items():
        best = takers[0]
        for c in takers[1:]:
            if naive_better(g(f_children[c], j), level(cv_children[c]),
                            g(f_children[best], j), level(cv_children[best])):
                best = c
        new_x[j], new_f[j], new_cv[j] = children[best], f_children[best], cv_children[best]
    return new_x, new_f, new_cv, ideal


# T = 4 of 12 (not the default 2) so that children compete for subproblems and the
# sequential and batched replacements part ways. MW2 starts infeasible, so epsilon(0) > 0.
CASES = {
    "tchebycheff-sequential-sbx": (zdt1, dict(decomposition="tchebycheff", update="sequential")),
    "tchebycheff-batched-sbx": (zdt1, dict(decomposition="tchebycheff", update="batched")),
    "pbi-sequential-de": (zdt1, dict(decomposition="pbi", variation="de")),
    "weighted_sum-batched-de-epsilon": (mw2, dict(
        decomposition="weighted_sum", update="batched", variation="de", epsilon_generations=4.0)),
    "tchebycheff-sequential-sbx-epsilon": (mw2, dict(epsilon_generations=4.0)),
    # Half the pairs left uncrossed, so that about a sixth of the children copy a parent
    # (unmutated with probability (1 - 1/6)^6) while MW2 is still infeasible.
    "tchebycheff-sequential-sbx-copies": (mw2, dict(p_c=0.5, drop_copies=True)),
    # Zhang & Li 2007's loop: on ZDT1, where g decides (and ties: a child with a member's
    # f1 must replace it, scored with the same rounding), and on MW2 while it is infeasible
    # (the CDP ranks by cv) with the epsilon level and children that copy a parent, so that
    # every rule of the comparison is read child by child.
    "tchebycheff-steady_state-sbx": (zdt1, dict(update="steady_state")),
    "tchebycheff-steady_state-sbx-epsilon-copies": (mw2, dict(
        update="steady_state", epsilon_generations=4.0, p_c=0.5, drop_copies=True)),
    # Two phases: sequential for generations 0-2, then steady-state with nr = 3.
    "tchebycheff-switch-sbx": (zdt1, dict(steady_state_from=3, steady_state_nr=3)),
}


def states_of(problem, options):
    """The states of a short run (from moead.step itself), with their step keys."""
    step = jax.jit(moead.step, static_argnames=("evaluate",))
    state = moead.init(jax.random.PRNGKey(5), problem, LOWER, UPPER, P, options)
    keys = jax.random.split(jax.random.PRNGKey(6), GENERATIONS)
    out = []
    for key in keys:
        out.append((state, key))
        state = step(state, key, problem, jnp.asarray(LOWER), jnp.asarray(UPPER), options)
        state = state._replace(generation=state.generation + 1)
    out.append((state, None))
    return out


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    problem, overrides = CASES[request.param]
    options = uo.make_options("moead", neighbourhood=4, **overrides)
    return request.param, problem, options, states_of(problem, options)


def test_step_matches_the_papers_loop(case):
    _, problem, options, states = case
    for (state, key), (following, _) in zip(states[:-1], states[1:]):
        x, f, cv, ideal = naive_step(state, key, problem, options)
        np.testing.assert_allclose(np.asarray(following.x), x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(following.f), f, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(following.cv), cv, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(following.ideal), ideal, rtol=0, atol=1e-12)


def test_each_steady_state_child_is_scored_with_the_nadir_of_the_population_it_meets(case):
    """The steady-state loop recomputes the scale only after a child that replaced
    something or lowered the ideal (`moead._steady_state_scan`); every child must still be
    scored with nadir - ideal of the population as it met it and the ideal after it."""
    name, problem, options, states = case
    if "steady_state" not in name and "switch" not in name:
        pytest.skip("no steady-state generation in this case")
    scan = jax.jit(moead._steady_state_scan, static_argnames=("evaluate", "options"))
    checked = moved = 0
    for state, key in states[:-1]:
        if options.update != "steady_state" and int(state.generation) < options.steady_state_from:
            continue
        late = moead.late_options(options)
        u, a, b, visits, first = moead.generation_draws(state, key, options)
        _, _, (f_met, ideal_met, scale_met) = scan(state, u, a, b, visits, first, problem,
                                                   jnp.asarray(LOWER), jnp.asarray(UPPER), late)
        for i in range(state.x.shape[0]):
            expected = moead.normalisation(state._replace(f=f_met[i]), ideal_met[i], late)
            np.testing.assert_allclose(np.asarray(scale_met[i]), np.asarray(expected), rtol=0, atol=1e-12)
        moved += len({tuple(np.asarray(v)) for v in ideal_met}) > 1
        checked += 1
    assert checked and moved   # some child lowered the ideal within a generation


def differs(states, problem, options, wrong_options=None, **wrong):
    """Whether the wrong variant of the oracle (other switches or other options)
    gives another population somewhere along the run."""
    for state, key in states[:-1]:
        right = naive_step(state, key, problem, options)[0]
        other = naive_step(state, key, problem, wrong_options or options, **wrong)[0]
        if not np.allclose(other, right, atol=1e-12):
            return True
    return False


OTHER_UPDATE = {"sequential": "batched", "batched": "sequential", "steady_state": "sequential"}
# The switches each case must be sensitive to; together they cover every switch.
SENSITIVE = {
    "tchebycheff-sequential-sbx": ("pool", "update"),
    "tchebycheff-batched-sbx": ("pool", "update"),
    "pbi-sequential-de": ("pool", "pbi"),
    "weighted_sum-batched-de-epsilon": ("pool", "epsilon"),
    "tchebycheff-sequential-sbx-epsilon": ("pool", "update", "epsilon"),
    "tchebycheff-sequential-sbx-copies": ("pool", "update", "copies"),
    "tchebycheff-steady_state-sbx": ("pool", "update"),
    "tchebycheff-steady_state-sbx-epsilon-copies": ("pool", "update", "epsilon", "copies"),
    "tchebycheff-switch-sbx": ("pool", "update", "switch", "late_nr"),
}


def test_the_cases_tell_the_switches_apart(case):
    """Each switch the step reads changes the outcome in these cases, so the
    comparison above would catch a step that ignored it."""
    name, problem, options, states = case
    wrong = {
        "pool": lambda: differs(states, problem, options, all_eligible=True),
        "update": lambda: differs(states, problem, options, update=OTHER_UPDATE[options.update]),
        "pbi": lambda: differs(states, problem, options, pbi_sign=-1.0),
        "epsilon": lambda: differs(states, problem, options,
                                   dataclasses.replace(options, epsilon_generations=0.0)),
        "copies": lambda: differs(states, problem, options, drop_copies=not options.drop_copies),
        "switch": lambda: differs(states, problem, options,
                                  dataclasses.replace(options, steady_state_from=None)),
        "late_nr": lambda: differs(states, problem, options,
                                   dataclasses.replace(options, steady_state_nr=None)),
    }
    for switch in SENSITIVE[name]:
        assert wrong[switch](), f"{name}: the oracle does not notice the {switch} switch"


@pytest.mark.parametrize("where", ["archive", "population"])
def test_the_nadir_is_the_worst_of_population_and_archive(case, where):
    """One far-off value, in the archive (which keeps extremes the population has
    left) or in the population, widens the normalisation: the step must follow the
    oracle, and a nadir from the other source alone would give another population."""
    name, problem, options, states = case
    if not name.startswith("tchebycheff") or problem is not zdt1:
        pytest.skip("the normalisation is checked on the unconstrained Tchebycheff cases")
    state, key = states[-2]
    far = jnp.maximum(jnp.max(state.f, axis=0), jnp.max(state.archive.f, axis=0)) + jnp.asarray([0.0, 50.0])
    if where == "archive":
        archive = state.archive
        state = state._replace(archive=archive._replace(f=archive.f.at[0].set(far),
                                                        valid=archive.valid.at[0].set(True)))
    else:
        state = state._replace(f=state.f.at[0].set(far))
    step = jax.jit(moead.step, static_argnames=("evaluate",))
    following = step(state, key, problem, jnp.asarray(LOWER), jnp.asarray(UPPER), options)
    x = naive_step(state, key, problem, options)[0]
    np.testing.assert_allclose(np.asarray(following.x), x, rtol=0, atol=1e-12)
    other = "population" if where == "archive" else "archive"
    assert not np.allclose(naive_step(state, key, problem, options, nadir_of=(other,))[0], x)


def test_a_dominance_resistant_point_does_not_set_the_nadir(case):
    """An archive point a hair better in f1 than everything held and far worse in f2
    (non-dominated, yet dominated under the weak trade-off) is left out of the
    nadir: the step must follow the oracle, and the old nadir, which kept it,
    would give another population."""
    name, problem, options, states = case
    if not name.startswith("tchebycheff") or problem is not zdt1:
        pytest.skip("the normalisation is checked on the unconstrained Tchebycheff cases")
    state, key = states[-2]
    held = np.concatenate([np.asarray(state.f), np.asarray(state.archive.f)[np.asarray(state.archive.valid)]])
    resistant = jnp.asarray([held[:, 0].min() - 1e-4, held[:, 1].max() + 50.0])
    archive = state.archive
    free = int(np.sum(np.asarray(archive.valid)))     # the first empty slot: no held point is lost
    assert free < archive.valid.shape[0]
    state = state._replace(archive=archive._replace(f=archive.f.at[free].set(resistant),
                                                    valid=archive.valid.at[free].set(True)))
    assert float(moead.nadir(state)[1]) < float(resistant[1])
    step = jax.jit(moead.step, static_argnames=("evaluate",))
    following = step(state, key, problem, jnp.asarray(LOWER), jnp.asarray(UPPER), options)
    x = naive_step(state, key, problem, options)[0]
    np.testing.assert_allclose(np.asarray(following.x), x, rtol=0, atol=1e-12)
    assert not np.allclose(naive_step(state, key, problem, options, keep_resistant=True)[0], x)


def test_the_nadir_leaves_out_only_dominance_resistant_points():
    """A constructed state: a front, a dominated far point (kept: it holds the scale
    open, see `moead.nadir`) and a non-dominated far point a hair better in f1 (left
    out); its copy in the population shares its verdict."""
    front = np.asarray([[0.1, 1.0], [0.5, 0.5], [1.0, 0.1]])
    dominated = np.asarray([[2.0, 3.0]])
    resistant = np.asarray([[0.0999, 40.0]])
    f = jnp.asarray(np.concatenate([front, dominated, resistant]))
    state = uo.init(jax.random.PRNGKey(0), zdt1, LOWER, UPPER, population=5)
    archive = state.archive._replace(f=state.archive.f.at[:2].set(jnp.asarray(np.concatenate([front[:1], resistant]))),
                                     valid=state.archive.valid.at[:].set(False).at[:2].set(True))
    state = state._replace(f=f, archive=archive, ideal=jnp.asarray([0.0999, 0.1]))
    np.testing.assert_allclose(np.asarray(moead.nadir(state)), [2.0, 3.0])
    naive = naive_nadir(np.concatenate([np.asarray(f), np.asarray(archive.f)[:2]]), np.asarray(state.ideal))
    np.testing.assert_allclose(naive, [2.0, 3.0])
    keep_all = naive_nadir(np.asarray(f), np.asarray(state.ideal), keep_resistant=True)
    np.testing.assert_allclose(keep_all, [2.0, 40.0])


@pytest.mark.parametrize("objectives", [2, 3])
def test_the_sort_finds_the_dominated_rows_the_pairwise_comparison_finds(objectives):
    """`moead._dominated` (one sort for m = 2, pairwise otherwise) against a naive
    loop, on grids with many ties and copies (which keep their verdict), infinities
    and rows not held."""
    rng = np.random.default_rng(11)
    dominated = jax.jit(moead._dominated)
    for trial in range(40):
        n = 30
        f = rng.integers(0, 4, size=(n, objectives)).astype(float) if trial % 2 \
            else rng.uniform(size=(n, objectives))
        f[rng.integers(0, n)] = np.inf
        held = (rng.uniform(size=n) < 0.7) & np.all(np.isfinite(f), axis=1)
        naive = [held[i] and any(held[j] and naive_dominates(f[j], f[i]) for j in range(n))
                 for i in range(n)]
        np.testing.assert_array_equal(np.asarray(dominated(f, held)), naive)
        if objectives == 2:
            np.testing.assert_array_equal(np.asarray(moead._dominated_2d(f, held)),
                                          np.asarray(dominated_pairwise(f, held)))


def test_a_row_with_a_non_finite_objective_still_counts_its_finite_values():
    """The dominance test judges only finite rows; the nadir is still the worst finite
    value per objective of the rest, as it was before the test."""
    f = jnp.asarray([[0.1, 1.0], [0.5, 0.5], [1.0, 0.1], [3.0, np.inf], [0.2, np.nan]])
    state = uo.init(jax.random.PRNGKey(0), zdt1, LOWER, UPPER, population=5)
    state = state._replace(f=f, archive=state.archive._replace(valid=state.archive.valid.at[:].set(False)),
                           ideal=jnp.asarray([0.1, 0.1]))
    np.testing.assert_allclose(np.asarray(moead.nadir(state)), [3.0, 1.0])
