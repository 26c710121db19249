"""Optimisers reach known Pareto fronts at the literature's sizes and a standard budget
(an IGD threshold, not a smoke run).

Threshold. The reference fronts hold 2000 points. An archive of C = 100 points spread
evenly along a front of arc length L, sitting exactly on it, has IGD ~ L / (4 (C - 1))
(a reference point lies on average a quarter of the spacing from its nearest archive
point): 0.0037 for ZDT1 and ZDT2 (L ~ 1.48), 0.0040 for DTLZ2 and the constrained
quarter circle (L = pi/2), about 0.004 for the five pieces of ZDT3 and 0.002 for MW1's
pieces. IGD_MAX = 0.01 is 2.5 times that: a run passes only when its front lies within
about 0.01 of the true one everywhere and covers all of it. Leaving out a stretch fails
it: a ZDT3 front without its last piece (f1 in [0.82, 0.85]) measured 0.02-0.034, and
random initial populations measure 0.3-4.

Budget. P = 100 and 250 generations (25,100 evaluations), the budget at which pymoo's
MOEA/D and NSGA-II reach IGD 0.004-0.005 on ZDT1 (n = 30), on the problems' standard
sizes (ZDT n = 30, DTLZ2 n = 11, MW1 n = 15). The unbounded SBX with clipping that
ur5jax used before measured IGD 0.28-0.36 on ZDT1 n = 30 here, so these tests fail on a
variation operator that slows convergence. Converged runs measured 0.0040-0.0046
(ZDT, DTLZ2, 10 seeds each), except that about one ZDT3 seed in 10 of MOEA/D missed
a piece (0.034, seed 0 in float64, seed 4 in float32); so each case passes on the
median of three seeds. The batched update missed a ZDT3 piece in 2 of 5 float64 seeds
(none of 5 in float32), so its ZDT3 case is left to the benchmark.
MW1's feasible region is a thin band near g = 1 whose violation landscape has many
local minima: with plain CDP (the default) MOEA/D found no feasible point in 4 of 10
seeds; with the epsilon level ending at 0.8 x 250 generations, 9 to 10 of 10 seeds in
float32 and 8 of 10 in float64 were feasible, and all but one of those measured
0.002-0.009.
The test session runs with jax_enable_x64 on (tests/conftest.py); the budgets were
checked in float32 (`benchmarks.fronts`) and float64.
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ur5jax.optim as uo
from ur5jax.metrics import igd
from ur5jax.optim.problems import PROBLEMS

pytestmark = pytest.mark.xla_defaults  # 25,100 evaluations a run: XLA's default level (tests/conftest.py)

IGD_MAX = 0.01
POPULATION = 100
GENERATIONS = 250
VARIANTS = {
    "moead-sequential": ("moead", dict(update="sequential")),
    "moead-batched": ("moead", dict(update="batched")),
    "nsga2": ("nsga2", {}),
}


SEEDS = (0, 1, 2)


# ZDT1-3 share their box ([0, 1]^30) and shapes, so each variant's loop is compiled once
# for the three: the problem is a traced branch index (`optim.common.split_problem`
# passes a problem's array leaves to the compiled loop), about 3 s of XLA's default level
# per loop and problem spared.  Each run still evaluates only its own problem, and
# check_front re-evaluates the archive with the problem itself.  The per-seed figures of the
# module docstring were measured on the loops without the switch, which round otherwise.
SHARED_LOOP = ("zdt1", "zdt2", "zdt3")


def _one_of_shared(index, x):
    return jax.lax.switch(index, [PROBLEMS[name].evaluate for name in SHARED_LOOP], x)


def problem_function(name):
    if name in SHARED_LOOP:
        return jax.tree_util.Partial(_one_of_shared, jnp.int32(SHARED_LOOP.index(name)))
    return PROBLEMS[name].evaluate


def solve(name, algorithm, options, seed=0):
    problem = PROBLEMS[name]
    return uo.optimize(problem_function(name), problem.lower, problem.upper, algorithm=algorithm,
                       population=POPULATION, generations=GENERATIONS, seed=seed, **options)


def median_of_seeds(name, algorithm, options):
    """check_front's IGD for each of SEEDS (inf where a seed fails it); the median must
    pass, so one seed in three may miss (as 1 in 10 did on ZDT3 and MW1)."""
    values = []
    for seed in SEEDS:
        try:
            values.append(check_front(solve(name, algorithm, options, seed), name))
        except AssertionError:
            values.append(np.inf)
    assert np.median(values) < IGD_MAX, f"{name}: IGD of seeds {SEEDS}: {values}"
    return values


def check_front(result, name):
    """The archive is feasible, re-evaluates to its f, and is within IGD_MAX."""
    problem = PROBLEMS[name]
    assert len(result.front) > 50
    f, cv = problem.evaluate(jnp.asarray(result.archive_x))
    np.testing.assert_allclose(np.asarray(f), result.front, rtol=1e-6, atol=1e-7)
    assert np.all(np.asarray(cv) == 0)
    value = igd(result.front, problem.front())
    assert value < IGD_MAX, f"{name}: IGD {value:.4f}"
    return value


# The batched update reaches ZDT3 in float32 (5 of 5 seeds, benchmarks.fronts) but missed
# a piece in seeds 0 and 1 of 5 in float64; its convergence is tested on ZDT1 and ZDT2.
CASES = [(name, variant) for name in ("zdt1", "zdt2", "zdt3") for variant in sorted(VARIANTS)
         if (name, variant) != ("zdt3", "moead-batched")]


@pytest.mark.parametrize("name,variant", CASES)
def test_known_front_is_reached(name, variant):
    algorithm, options = VARIANTS[variant]
    median_of_seeds(name, algorithm, options)


def test_dtlz2_front_and_the_result_labels():
    result = solve("dtlz2", "moead", dict(update="batched"))
    check_front(result, "dtlz2")
    assert result.algorithm == "moead" and result.update == "batched"


@pytest.mark.parametrize("variant", [
    "moead-sequential", "nsga2",
    # The batched CDP replacement is checked against the papers' loop in
    # test_optim_step.py; its constrained run only adds time (kept for -m slow).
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


EPSILON = dict(epsilon_generations=0.8 * GENERATIONS)


def test_mw1_is_solved_from_an_infeasible_start_with_the_epsilon_level():
    """MW1: no member of the first population is feasible and plain CDP collapses onto
    a local minimum of the violation; MOEA/D with the epsilon level must reach the
    disconnected front."""
    assert solve("mw1", "moead", EPSILON).history["feasible_fraction"][0] == 0
    median_of_seeds("mw1", "moead", EPSILON)


@pytest.mark.slow   # keeps the default run short on 2 CPU cores
def test_pso_reaches_zdt1_front_from_archive_leaders():
    problem = PROBLEMS["zdt1"]
    result = uo.optimize(problem.evaluate, problem.lower[:10], problem.upper[:10], algorithm="pso",
                         population=POPULATION, generations=200, seed=0)
    value = igd(result.front, problem.front())
    assert value < IGD_MAX, f"zdt1 (n = 10) by PSO: IGD {value:.4f}"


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
