"""ur5jax.refine: the descent against a plain-Python transcription, the never-worse rule,
the hybrid loop's pass schedule, and refinement of a colliding path of the arm.

The oracle (`naive_descend`) follows the module docstring step by step for one row at a
time with NumPy and a toy problem whose gradients are written out by hand: Adam's
moment updates, the augmented Lagrangian or the growing penalty, the backtracking on
CDP, the clip to the bounds.  The cases make the switches matter: the two constraint
treatments, rho and the step size give different iterates here (asserted), so a
descent that ignored one of them would fail.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ur5jax
from ur5jax import methods, optim, problem
from ur5jax.optim import moead
from ur5jax.refine import (HybridConfig, boundary_subproblems, descend, inject_archive, refine_state,
                           refinement_cost, start_rows)
from ur5jax.refine import run as run_hybrid
from ur5jax.scene import get_scene

LOWER, UPPER = np.array([-1.0, -1.0]), np.array([3.0, 2.0])
TARGET = np.array([2.0, 0.0])


def toy(x):
    """f = (|x|^2, |x - (2, 0)|^2), cv = max(0, 1 - x0 - x1); x (P, 2)."""
    f = jnp.stack([jnp.sum(x**2, axis=1), jnp.sum((x - TARGET) ** 2, axis=1)], axis=1)
    return f, jnp.maximum(0.0, 1.0 - x[:, 0] - x[:, 1])


def toy_numpy(x):
    f = np.array([x @ x, (x - TARGET) @ (x - TARGET)])
    grad_f = np.stack([2 * x, 2 * (x - TARGET)])                                     # (m, n)
    cv = max(0.0, 1.0 - x[0] - x[1])
    grad_cv = -np.ones(2) if cv > 0 else np.zeros(2)
    return f, grad_f, cv, grad_cv


def cdp_better(g_a, cv_a, g_b, cv_b):
    if cv_a <= 0 and cv_b > 0:
        return True
    if cv_a > 0 and cv_b > 0:
        return cv_a < cv_b
    return cv_a <= 0 and cv_b <= 0 and g_a < g_b


def naive_descend(x, weight, reference, scale, steps, step_size, constraint, rho):
    """One row, weighted-sum decomposition: the points visited after x (S, n), their f, cv."""
    b1, b2, eps = 0.9, 0.999, 1e-8
    m = v = np.zeros_like(x)
    multiplier, eta = 0.0, 1.0
    best_x, best_g, best_cv = x, np.inf, np.inf
    visited = []
    for s in range(steps):
        f, grad_f, cv, grad_cv = toy_numpy(x)
        g = float(np.sum(weight * (f - reference) / scale))
        grad = (weight / scale) @ grad_f
        if constraint == "augmented_lagrangian":
            grad = grad + (multiplier + rho * cv) * grad_cv
        else:
            grad = grad + rho * 2.0**s * grad_cv
        m = b1 * m + (1 - b1) * grad
        v = b2 * v + (1 - b2) * grad**2
        update = -step_size * (m / (1 - b1 ** (s + 1))) / (np.sqrt(v / (1 - b2 ** (s + 1))) + eps)
        if not cdp_better(best_g, best_cv, g, cv):
            best_x, best_g, best_cv, eta = x, g, cv, min(1.0, 2.0 * eta)
        else:
            eta = 0.5 * eta
        if constraint == "augmented_lagrangian":
            multiplier += rho * cv
        visited.append((x, f, cv))
        x = np.clip(best_x + eta * update, LOWER, UPPER)
    f, _, cv, _ = toy_numpy(x)
    visited = visited[1:] + [(x, f, cv)]
    return (np.array([p[0] for p in visited]), np.array([p[1] for p in visited]),
            np.array([p[2] for p in visited]))


STARTS = np.array([[0.1, 0.2], [-0.5, 0.4], [1.5, 1.0], [0.9, -0.8]])   # infeasible, infeasible, feasible, ...
WEIGHTS = np.array([[1.0, 0.0], [0.3, 0.7], [0.5, 0.5], [0.0, 1.0]])
REFERENCE, SCALE = np.array([-0.1, -0.2]), np.array([2.0, 4.0])
STEPS = 12


@functools.lru_cache(maxsize=None)   # one compile per case, shared by the two tests that use it
def compiled_descend(constraint, rho, step_size):
    config = HybridConfig(refine_steps=STEPS, step_size=step_size, constraint=constraint, penalty=rho)
    return jax.jit(lambda x: descend(toy, x, jnp.asarray(LOWER), jnp.asarray(UPPER), jnp.asarray(WEIGHTS),
                                            jnp.asarray(REFERENCE), jnp.asarray(SCALE), config, STEPS,
                                            decomposition="weighted_sum"))(jnp.asarray(STARTS))


@pytest.mark.parametrize("constraint, rho, step_size", [
    ("augmented_lagrangian", 10.0, 0.2), ("augmented_lagrangian", 0.5, 0.2), ("penalty", 0.5, 0.2),
    ("penalty", 0.5, 0.05)])
def test_descend_matches_the_plain_transcription(constraint, rho, step_size):
    visited = compiled_descend(constraint, rho, step_size)
    for row in range(len(STARTS)):
        x, f, cv = naive_descend(STARTS[row], WEIGHTS[row], REFERENCE, SCALE, STEPS, step_size, constraint, rho)
        np.testing.assert_allclose(np.asarray(visited.x[:, row]), x, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(np.asarray(visited.f[:, row]), f, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(np.asarray(visited.cv[:, row]), cv, rtol=1e-10, atol=1e-12)


def test_a_learning_rate_per_row_equals_separate_descents():
    """descend's step_size gives each row its own rate: row i equals the descent of all
    rows at rate i (rows do not interact), and the rates differ enough to matter."""
    rates = (0.3, 0.05, 0.2, 0.1)

    def run(step_size=None, rate=0.2):
        config = HybridConfig(refine_steps=STEPS, step_size=rate)
        return jax.jit(lambda x: descend(toy, x, jnp.asarray(LOWER), jnp.asarray(UPPER), jnp.asarray(WEIGHTS),
                                         jnp.asarray(REFERENCE), jnp.asarray(SCALE), config, STEPS,
                                         decomposition="weighted_sum", step_size=step_size))(jnp.asarray(STARTS))

    mixed = run(jnp.asarray(rates))
    for row, rate in enumerate(rates):
        alone = run(rate=rate)
        np.testing.assert_allclose(np.asarray(mixed.x[:, row]), np.asarray(alone.x[:, row]), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(np.asarray(mixed.cv[:, row]), np.asarray(alone.cv[:, row]), rtol=1e-12, atol=1e-14)
    assert np.max(np.abs(np.asarray(mixed.x) - np.asarray(run().x))) > 1e-3


def test_run_wants_a_boundary_rate_per_objective():
    state, options = toy_state()
    with pytest.raises(ValueError, match="one value per objective"):
        run_hybrid(state, 0, toy, LOWER, UPPER, generations=1, options=options,
                   config=HybridConfig(extreme_step_size=(0.01,)))
    for bad in ((), (0.01, -1.0), [0.01, 0.05]):
        with pytest.raises(ValueError, match="extreme_step_size"):
            HybridConfig(extreme_step_size=bad)


def test_the_switches_change_the_iterates():
    """The cases above differ pairwise, so the transcription test sees every switch."""
    runs = [np.asarray(compiled_descend(*case).x) for case in [("augmented_lagrangian", 10.0, 0.2),
                                                       ("augmented_lagrangian", 0.5, 0.2),
                                                       ("penalty", 0.5, 0.2), ("penalty", 0.5, 0.05)]]
    for a in range(len(runs)):
        for b in range(a):
            assert np.max(np.abs(runs[a] - runs[b])) > 1e-3


def test_refine_never_returns_a_worse_point_and_improves_some():
    f0, cv0 = toy(jnp.asarray(STARTS))
    out = ur5jax.refine(toy, STARTS, LOWER, UPPER, weights=WEIGHTS, steps=8, step_size=0.3)
    ideal = np.minimum(np.min(np.asarray(f0), axis=0), np.asarray(out.f).min(axis=0))
    scale = np.asarray(f0).max(axis=0) - np.asarray(f0).min(axis=0)

    def g(f):
        return np.asarray(moead.scalarise(jnp.asarray(f), jnp.asarray(WEIGHTS), jnp.asarray(ideal),
                                          jnp.asarray(scale), "tchebycheff", 5.0))

    g0, g1 = g(f0), g(out.f)
    for row in range(len(STARTS)):
        assert not cdp_better(g0[row], float(cv0[row]), g1[row], float(out.cv[row]))
    np.testing.assert_array_equal(np.asarray(out.improved), [True] * 4)
    assert np.all(np.asarray(out.cv) == 0)                   # the two infeasible starts were repaired
    one = ur5jax.refine(toy, STARTS[2], LOWER, UPPER, weights=WEIGHTS[2], ideal=ideal, scale=scale)
    assert one.x.shape == (2,) and one.f.shape == (2,) and one.cv.shape == ()


@pytest.mark.parametrize("kwargs, message", [
    (dict(step_size=-0.1), "step_size must be a positive"), (dict(steps=0), "refine_steps must be"),
    (dict(constraint="barrier"), "constraint must be one of"), (dict(decomposition="max"), "decomposition")])
def test_refine_refuses_bad_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ur5jax.refine(toy, STARTS, LOWER, UPPER, **kwargs)


# ------------------------------------------------------------------ the hybrid loop on a toy problem

P = 8


def toy_state(epsilon_generations=0.0):
    options = optim.make_options("moead", epsilon_generations=epsilon_generations)
    return optim.init(jax.random.PRNGKey(3), toy, LOWER, UPPER, population=P, options=options), options


def test_a_pass_never_worsens_a_subproblem_under_cdp():
    state, options = toy_state()
    config = HybridConfig(step_size=0.3)
    one_pass = jax.jit(refine_state, static_argnames=("evaluate", "config", "steps"))
    after = one_pass(state, toy, jnp.asarray(LOWER), jnp.asarray(UPPER), options, config, 6)
    scale = np.where(np.asarray(moead.nadir(after)) - np.asarray(after.ideal) > 0,
                     np.asarray(moead.nadir(after)) - np.asarray(after.ideal), 1.0)

    def g(f):
        return np.asarray(moead.scalarise(f, after.weights, after.ideal, jnp.asarray(scale), "tchebycheff", 5.0))

    before_g, after_g = g(state.f), g(after.f)
    worse = [cdp_better(before_g[i], float(state.cv[i]), after_g[i], float(after.cv[i])) for i in range(P)]
    better = [cdp_better(after_g[i], float(after.cv[i]), before_g[i], float(state.cv[i])) for i in range(P)]
    assert not any(worse) and sum(better) >= P // 2
    np.testing.assert_allclose(np.asarray(toy(after.x)[0]), np.asarray(after.f), rtol=1e-12)
    assert np.all(np.asarray(after.ideal) <= np.asarray(state.ideal))
    volume = [ur5jax.hypervolume(np.asarray(s.archive.f)[np.asarray(s.archive.valid)], [30.0, 30.0])
              for s in (state, after)]
    assert volume[1] > volume[0]


def test_run_places_the_passes_and_resumes_exactly():
    """First pass before generation 0, a boundary pass before t = 2 (refine_every 2): the
    same state as composing the pieces by hand; 2 + 2 generations equal 4, the second
    call placing the pass at its first generation."""
    state, options = toy_state(epsilon_generations=3.0)
    config = HybridConfig(refine_every=2, refine_steps=2, extreme_steps=3, step_size=0.1, extreme_step_size=(0.3, 0.02))
    lower, upper = jnp.asarray(LOWER), jnp.asarray(UPPER)
    whole, history = run_hybrid(state, 0, toy, lower, upper, generations=4, options=options, config=config)
    part, _ = run_hybrid(state, 0, toy, lower, upper, generations=2, options=options, config=config)
    part, _ = run_hybrid(part, 2, toy, lower, upper, generations=2, options=options, config=config)

    one_pass = jax.jit(refine_state, static_argnames=("evaluate", "config", "steps"))
    by_hand = one_pass(state, toy, lower, upper, options, config, 2)
    for t in range(4):
        if t == 2:
            by_hand = one_pass(by_hand, toy, lower, upper, options, config, 3, boundary_subproblems(by_hand.weights),
                               jnp.asarray([0.3, 0.02]))  # objective j's subproblem at extreme_step_size[j]
        by_hand, _ = optim.run(by_hand, toy, lower, upper, generations=1, options=options)
    for a, b in ((whole, by_hand), (whole, part)):
        for name in ("x", "f", "cv", "ideal"):
            np.testing.assert_allclose(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)), rtol=1e-9,
                                       atol=1e-12)
        np.testing.assert_array_equal(np.asarray(a.archive.valid), np.asarray(b.archive.valid))
    assert history["hypervolume"].shape == (4,)
    # without the boundary pass the state differs, so the comparison above sees the pass
    plain = one_pass(state, toy, lower, upper, options, config, 2)
    for t in range(4):
        plain, _ = optim.run(plain, toy, lower, upper, generations=1, options=options)
    assert np.max(np.abs(np.asarray(plain.x) - np.asarray(whole.x))) > 1e-6
    np.testing.assert_array_equal(np.asarray(boundary_subproblems(state.weights)), [P - 1, 0])


@pytest.mark.parametrize("fast_start, energy_start, fast_copies, energy_copies",
                         [(0, 0, 1, 1), (11, 0, 1, 1), (0, 5, 1, 1), (11, 5, 1, 1), (11, 5, 3, 1), (0, 5, 3, 1),
                          (0, 5, 1, 2), (11, 5, 3, 2), (11, 0, 1, 2)])
def test_refinement_cost_counts_the_passes(fast_start, energy_start, fast_copies, energy_copies):
    config = HybridConfig(refine_every=3, refine_steps=4, extreme_steps=7, fast_start_steps=fast_start,
                          fast_start_copies=fast_copies, energy_start_steps=energy_start,
                          energy_start_copies=energy_copies)

    def by_hand(start, generations):
        first = [t for t in range(start, start + generations) if t == 0]
        boundary = [t for t in range(start, start + generations) if t > 0 and t % 3 == 0]
        # each copy a row: its steps with gradients, its last point plain; no copies of a start that is off
        copies = [steps for steps in [fast_start] * fast_copies + [energy_start] * energy_copies if steps]
        return (10 * len(first) + len(copies) * len(first) + 2 * len(boundary),
                40 * len(first) + sum(copies) * len(first) + 14 * len(boundary))

    for start, generations in [(0, 0), (0, 1), (0, 3), (0, 4), (0, 10), (1, 2), (2, 5), (3, 1), (4, 2), (5, 9)]:
        assert refinement_cost(10, 2, start, generations, config) == by_hand(start, generations)
    if fast_start:   # more copies than subproblems: start_rows gives each row once, and the cost counts P
        many = dataclasses.replace(config, fast_start_copies=25)
        assert len(start_rows(jnp.stack([jnp.linspace(0, 1, 10), 1 - jnp.linspace(0, 1, 10)], 1), 0, 25)) == 10
        assert refinement_cost(10, 2, 0, 1, many) == refinement_cost(10, 2, 0, 1, dataclasses.replace(
            config, fast_start_copies=10))


@pytest.mark.parametrize("fast_start, energy_start, fast_copies, energy_copies",
                         [(6, 0, 1, 1), (0, 6, 1, 1), (6, 4, 1, 1), (6, 4, 3, 2)])
def test_start_copies_refine_into_the_archive_and_boundary_passes_inject_them(fast_start, energy_start,
                                                                              fast_copies, energy_copies):
    """fast_start_steps / energy_start_steps: before generation 0 a copy of the boundary
    subproblem of objective 0 / 1 (the fastest path / the least energy) descends at that
    end's rate; the population keeps its rows, the archive gets the visited points; the
    boundary pass at t = 2 first injects the archive's best into those subproblems.  The
    same state as the pieces composed by hand, and not the state of the run without
    the copies."""
    state, options = toy_state()
    config = HybridConfig(refine_every=2, refine_steps=2, extreme_steps=3, step_size=0.1,
                          extreme_step_size=(0.3, 0.02), fast_start_steps=fast_start,
                          fast_start_copies=fast_copies, energy_start_steps=energy_start,
                          energy_start_copies=energy_copies)
    lower, upper = jnp.asarray(LOWER), jnp.asarray(UPPER)
    whole, _ = run_hybrid(state, 0, toy, lower, upper, generations=4, options=options, config=config)
    plain, _ = run_hybrid(state, 0, toy, lower, upper, generations=4, options=options,
                          config=dataclasses.replace(config, fast_start_steps=0, energy_start_steps=0))

    one_pass = jax.jit(refine_state, static_argnames=("evaluate", "config", "steps"))
    ends = boundary_subproblems(state.weights)
    started = [k for k, steps in enumerate((fast_start, energy_start)) if steps]
    by_hand = one_pass(state, toy, lower, upper, options, config, 2)
    for k in started:
        copies = (fast_copies, energy_copies)[k]
        # the boundary subproblem's row, then its neighbours on the weight lattice (ends: [P - 1, 0])
        rows = jnp.asarray([P - 1 - j for j in range(copies)] if k == 0 else list(range(copies)))
        np.testing.assert_array_equal(np.asarray(start_rows(state.weights, k, copies)), np.asarray(rows))
        copy = one_pass(by_hand, toy, lower, upper, options, config, (fast_start, energy_start)[k], rows,
                        jnp.full(rows.shape, (0.3, 0.02)[k]),
                        jnp.tile(by_hand.weights[ends[k]], (copies, 1)))   # every copy on the boundary's weights
        for name in ("x", "f"):     # each copy moved, and their rows stay out of the population
            assert not np.any(np.all(np.asarray(getattr(copy, name))[np.asarray(rows)]
                                     == np.asarray(getattr(by_hand, name))[np.asarray(rows)], axis=1))
        by_hand = by_hand._replace(archive=copy.archive, ideal=copy.ideal)
    for t in range(4):
        if t == 2:
            injected = inject_archive(by_hand, ends[jnp.asarray(started)], options)
            # on this toy the archive's point wins there, so a loop that skipped the injection would differ
            assert not np.array_equal(np.asarray(injected.x[ends]), np.asarray(by_hand.x[ends]))
            by_hand = one_pass(injected, toy, lower, upper, options, config, 3, ends, jnp.asarray([0.3, 0.02]))
        by_hand, _ = optim.run(by_hand, toy, lower, upper, generations=1, options=options)
    for name in ("x", "f", "cv", "ideal"):
        np.testing.assert_allclose(np.asarray(getattr(whole, name)), np.asarray(getattr(by_hand, name)), rtol=1e-9,
                                   atol=1e-12)
    assert np.max(np.abs(np.asarray(plain.x) - np.asarray(whole.x))) > 1e-6
    if fast_copies > 1:   # the copies beside the boundary ones reach the archive: not the run with one copy each
        # (the case (6, 4, 1, 1) above has compiled that run: four generations, so the same program)
        one, _ = run_hybrid(state, 0, toy, lower, upper, generations=4, options=options,
                            config=dataclasses.replace(config, fast_start_copies=1, energy_start_copies=1))
        assert not np.array_equal(np.asarray(one.archive.x), np.asarray(whole.archive.x))


def test_inject_archive_takes_only_a_better_point():
    """The fastest subproblem (weight (1, 0): f0 = |x|^2 decides) takes the archive's
    point nearest the origin when that beats its own solution under CDP (an infeasible
    solution loses to any archive point), and keeps its solution otherwise."""
    state, options = toy_state()
    row = boundary_subproblems(state.weights)[:1]
    archive_x = jnp.asarray([[0.6, 0.5], [1.0, 1.0], [2.0, 0.0]])     # feasible (x0 + x1 >= 1)
    archive = optim.archive_update(state.archive._replace(valid=jnp.zeros_like(state.archive.valid)), archive_x,
                                   *toy(archive_x))
    for own, taken in (([0.1, 0.1], True), ([0.5, 0.5], False), ([0.6, 0.5], False)):
        x = state.x.at[row].set(jnp.asarray([own]))
        f, cv = toy(x)
        before = state._replace(x=x, f=f, cv=cv, archive=archive, ideal=jnp.minimum(state.ideal, jnp.min(f, axis=0)))
        after = inject_archive(before, row, options)
        want = [0.6, 0.5] if taken else own
        np.testing.assert_allclose(np.asarray(after.x[row[0]]), want)
        np.testing.assert_allclose(np.asarray(after.f), np.asarray(toy(after.x)[0]), rtol=1e-12)
        np.testing.assert_allclose(np.asarray(after.cv), np.asarray(toy(after.x)[1]), atol=1e-12)
        others = np.arange(P) != int(row[0])
        np.testing.assert_array_equal(np.asarray(after.x)[others], np.asarray(before.x)[others])
    # an empty archive (nothing feasible found yet) injects nothing, even into an infeasible row
    empty = before._replace(archive=archive._replace(valid=jnp.zeros_like(archive.valid)),
                            x=state.x.at[row].set(jnp.asarray([[0.1, 0.1]])))
    empty = empty._replace(f=toy(empty.x)[0], cv=toy(empty.x)[1])
    assert float(empty.cv[row[0]]) > 0
    np.testing.assert_array_equal(np.asarray(inject_archive(empty, row, options).x), np.asarray(empty.x))


# ------------------------------------------------------------------ the arm


def arm_method(robot, **switches):
    """The incremental encoding (hybrid's) on the thesis scene, N = 2, K = 2."""
    return methods.prepare(robot, get_scene(robot, "thesis"), "incremental", n_waypoints=2,
                           problem_config=problem.ProblemConfig(samples_per_segment=2, **switches))


def straight_lines(method):
    return jnp.stack([methods.seed_vector(method, "straight", 4.0), methods.seed_vector(method, "straight", 6.0)])


@pytest.mark.slow  # 22 s; the default run refines the same colliding straight lines to feasible ones, their
# kept points re-evaluated, through README's snippet (tests/test_readme.py, float32)
@pytest.mark.parametrize("constraint", ["augmented_lagrangian", "penalty"])
def test_refine_reduces_the_violation_of_a_colliding_path(robot64, constraint):
    """The thesis scene's straight line passes through an obstacle."""
    method = arm_method(robot64)
    x = straight_lines(method)
    _, cv0 = method.evaluate(x)
    assert np.all(np.asarray(cv0) > 0.1)
    out = ur5jax.refine(method.evaluate, x, method.encoding.lower, method.encoding.upper,
                        weights=jnp.array([[0.5, 0.5], [0.0, 1.0]]), steps=25, step_size=0.05, constraint=constraint)
    assert np.all(np.asarray(out.cv) < 0.75 * np.asarray(cv0)) and np.all(np.asarray(out.improved))
    np.testing.assert_allclose(np.asarray(method.evaluate(out.x)[1]), np.asarray(out.cv), rtol=1e-9)


@pytest.mark.slow
def test_refine_reduces_the_energy_of_a_feasible_path(robot64):
    """Collision off, the straight line is feasible; refining for energy alone lowers it."""
    method = arm_method(robot64, collision=False)
    x = straight_lines(method)
    f0, cv0 = method.evaluate(x)
    assert np.all(np.asarray(cv0) == 0)
    out = ur5jax.refine(method.evaluate, x, method.encoding.lower, method.encoding.upper, weights=[0.0, 1.0],
                        steps=20, step_size=0.05)
    assert np.all(np.asarray(out.cv) == 0)
    assert np.all(np.asarray(out.f[:, 1]) < 0.995 * np.asarray(f0[:, 1])), (np.asarray(f0), np.asarray(out.f))
