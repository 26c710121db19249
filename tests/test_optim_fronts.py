"""Optimisers reach known Pareto fronts (an IGD threshold, not a smoke run).

Threshold. The reference fronts hold 2000 points. An archive of C = 100
points spread evenly along a front of arc length L, sitting exactly on it,
has IGD ~ L / (4 (C - 1)) (a reference point lies on average a quarter of the
spacing from its nearest archive point): 0.0037 for ZDT1 and ZDT2 (L ~ 1.48),
0.0040 for DTLZ2 and the constrained quarter circle (L = pi/2), about 0.004
for the five pieces of ZDT3. IGD_MAX = 0.01 is 2.5 times that: a run passes
only when its front lies within about 0.01 of the true one everywhere and
covers all of it. Leaving out a stretch fails it: a ZDT3 front without its
last piece (f1 in [0.82, 0.85]) measured 0.02, and random initial populations
measure 0.3-4. Converged runs measured 0.0039-0.0047 here (3 seeds each).

Budgets. P = 100, n = 10 (DTLZ2: 11; constrained: 6), 300 generations;
ZDT3 with MOEA/D takes 700, because with T = 10 its far-right pieces (f2
down to -0.77) are reached late (at 300-500 generations 2 of 3 seeds still
missed the last piece; at 700 all 5 seeds tried had it). NSGA-II at 200
generations missed a ZDT3 piece in 1 of 3 seeds under float64; at 300 none
did, in float32 or float64. The test session runs with jax_enable_x64 on
(tests/conftest.py); the budgets were checked under both precisions.
"""
import jax.numpy as jnp
import numpy as np
import pytest

import ur5jax.optim as uo
from ur5jax.metrics import igd
from tests.test_optim_problems import PROBLEMS, reference_front

IGD_MAX = 0.01
POPULATION = 100
GENERATIONS = {("moead", "zdt3"): 700, "moead": 300, "nsga2": 300, "pso": 200}
VARIANTS = {
    "moead-sequential": ("moead", dict(update="sequential")),
    "moead-batched": ("moead", dict(update="batched")),
    "nsga2": ("nsga2", {}),
}


def solve(problem, algorithm, options, seed=0):
    evaluate, n = PROBLEMS[problem]
    generations = GENERATIONS.get((algorithm, problem), GENERATIONS[algorithm])
    return uo.optimize(evaluate, np.zeros(n), np.ones(n), algorithm=algorithm,
                       population=POPULATION, generations=generations, seed=seed, **options)


def check_front(result, problem):
    """The archive is feasible, re-evaluates to its f, and is within IGD_MAX."""
    evaluate, _ = PROBLEMS[problem]
    assert len(result.front) > 50
    f, cv = evaluate(jnp.asarray(result.archive_x))
    np.testing.assert_allclose(np.asarray(f), result.front, rtol=1e-6, atol=1e-7)
    assert np.all(np.asarray(cv) == 0)
    value = igd(result.front, reference_front(problem))
    assert value < IGD_MAX, f"{problem}: IGD {value:.4f}"
    return value


@pytest.mark.parametrize("problem", ["zdt1", "zdt2", "zdt3", "dtlz2"])
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_known_front_is_reached(problem, variant):
    algorithm, options = VARIANTS[variant]
    result = solve(problem, algorithm, options)
    check_front(result, problem)
    assert result.algorithm == algorithm
    assert result.update == options.get("update", "batched")


@pytest.mark.parametrize("variant", [
    "moead-sequential", "nsga2",
    # The batched CDP replacement is checked against a naive loop in
    # test_optim.py; its constrained run only adds time (kept for -m slow).
    pytest.param("moead-batched", marks=pytest.mark.slow)])
def test_constrained_front_is_reached(variant):
    """constrained_circle: the unconstrained optimum (0, 0) is infeasible and the
    front is the constraint boundary |f| = 1; CDP must hold the population on
    the feasible side and spread it along the arc."""
    algorithm, options = VARIANTS[variant]
    result = solve("constrained_circle", algorithm, options)
    check_front(result, "constrained_circle")
    radius = np.linalg.norm(result.front, axis=1)
    assert np.all(radius >= 1.0 - 1e-6)                      # feasible side of the boundary
    assert np.median(radius) < 1.01                          # and pressed against it
    assert result.history["feasible_fraction"][-1] > 0.5


@pytest.mark.slow   # keeps the default run near two minutes on 2 CPU cores
def test_pso_reaches_zdt1_front_from_archive_leaders():
    check_front(solve("zdt1", "pso", {}), "zdt1")


def constrained_linear(x):
    """min sum x subject to sum x >= 1 on [0, 1]^n: optimum 1 on the hyperplane,
    while the unconstrained optimum 0 is infeasible."""
    total = jnp.sum(x, axis=1)
    return total[:, None], jnp.maximum(0.0, 1.0 - total)


def test_pso_single_objective_with_constraint():
    """m == 1: pbest and gbest by CDP on f[:, 0]; the swarm must end on the
    constraint boundary sum x = 1, not at the infeasible unconstrained optimum."""
    n = 10
    result = uo.optimize(constrained_linear, np.zeros(n), np.ones(n), algorithm="pso",
                         population=30, generations=300, seed=0)
    assert result.front.shape == (1, 1)                      # the best feasible point
    assert 1.0 - 1e-6 <= result.front[0, 0] < 1.0 + 1e-3
    assert np.all(np.diff(result.history["hypervolume"]) >= 0)   # 1-D archive HV never drops
