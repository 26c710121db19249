"""The path evaluator against the NumPy + MuJoCo C reference (benchmarks/reference_evaluator.py)."""

import dataclasses
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks.reference_evaluator import evaluate_path
from tests.conftest import LEVEL_0, user_environment
from ur5jax import encodings, problem
from ur5jax.scene import load_scene


@pytest.fixture(scope="module")
def thesis(robot64):
    return load_scene(robot64, "thesis")


def reference(robot, scene, encoding, x, k=8, energy="absolute"):
    waypoints, intervals = encodings.decode(encoding, jnp.asarray(x))
    return evaluate_path(
        robot.mj_model, np.asarray(scene.centres), np.asarray(scene.radii), float(scene.floor_height),
        np.asarray(waypoints), np.asarray(intervals), k=k, energy=energy,
    )


def paths(encoding, seed=0):
    """A slow straight path (collides), a fast one (breaks the drive limits), a wiggly one."""
    rng = np.random.default_rng(seed)
    slow = np.asarray(encodings.initial_guess(encoding, 4.0))
    fast = np.asarray(encodings.initial_guess(encoding, 0.5))
    wiggly = np.clip(slow + rng.normal(0, 0.3, slow.shape), encoding.lower, encoding.upper)
    return [slow, fast, wiggly]


@pytest.mark.parametrize("name", ["direct", "incremental"])
def test_matches_reference_evaluator(robot64, thesis, name):
    enc = encodings.make_encoding(name, 4, thesis.q_start, thesis.q_goal)
    cfg = problem.ProblemConfig(samples_per_segment=6)
    for k, x in enumerate(paths(enc)):
        out = problem.score(robot64, thesis, enc, cfg, jnp.asarray(x))
        f_ref, b_ref = reference(robot64, thesis, enc, x, k=6)
        np.testing.assert_allclose(out.objectives, f_ref, rtol=1e-9)
        got = dict(zip(problem.CONSTRAINTS, np.asarray(out.breakdown)))
        for key, value in b_ref.items():
            assert got[key] == pytest.approx(value, rel=1e-7, abs=1e-10), (k, key)
        assert float(out.violation) == pytest.approx(sum(b_ref.values()), rel=1e-7, abs=1e-10)
    # the three test paths exercise the constraints: collision, drive limits
    scores = [problem.score(robot64, thesis, enc, cfg, jnp.asarray(x)).breakdown for x in paths(enc)]
    assert scores[0][problem.CONSTRAINTS.index("collision")] > 0
    assert np.asarray(scores[1])[:6].sum() > 0


def test_positive_energy_and_floor_against_reference(robot64, thesis):
    floor_scene = dataclasses.replace(thesis, floor_height=jnp.asarray(0.0))  # the goal reaches below z = 0
    enc = encodings.make_encoding("direct", 3, thesis.q_start, thesis.q_goal)
    x = paths(enc)[2]
    cfg = problem.ProblemConfig(samples_per_segment=5, energy="positive")
    out = problem.score(robot64, floor_scene, enc, cfg, jnp.asarray(x))
    f_ref, b_ref = reference(robot64, floor_scene, enc, x, k=5, energy="positive")
    np.testing.assert_allclose(out.objectives, f_ref, rtol=1e-9)
    assert float(out.breakdown[problem.CONSTRAINTS.index("floor")]) == pytest.approx(b_ref["floor"], rel=1e-9)
    assert b_ref["floor"] > 0
    absolute = problem.score(robot64, floor_scene, enc, dataclasses.replace(cfg, energy="absolute"), jnp.asarray(x))
    assert float(out.objectives[1]) < float(absolute.objectives[1])


def test_joint_bound_violation_of_incremental_encoding(robot64, thesis):
    enc = encodings.make_encoding("incremental", 4, thesis.q_start, thesis.q_goal, dq_max=3.0)
    x = np.array(encodings.initial_guess(enc, 4.0))
    x[:12] = 3.0  # q^2 = q^0 + 6: joints 1, 4, 5, 6 end beyond 2 pi
    out = problem.score(robot64, thesis, enc, problem.ProblemConfig(), jnp.asarray(x))
    _, b_ref = reference(robot64, thesis, enc, x)
    assert b_ref["joint_bounds"] > 0
    assert float(out.breakdown[problem.CONSTRAINTS.index("joint_bounds")]) == pytest.approx(b_ref["joint_bounds"], rel=1e-9)


def test_energy_converges_in_samples_per_segment(robot64, thesis):
    enc = encodings.make_encoding("direct", 6, thesis.q_start, thesis.q_goal)
    for x in paths(enc)[:2]:  # smooth paths
        e8 = float(problem.score(robot64, thesis, enc, problem.ProblemConfig(samples_per_segment=8), jnp.asarray(x)).objectives[1])
        e64 = float(problem.score(robot64, thesis, enc, problem.ProblemConfig(samples_per_segment=64), jnp.asarray(x)).objectives[1])
        assert abs(e8 - e64) <= 0.01 * e64  # SPEC.md section 6: K = 8 within 1% of K = 64


def test_switches_remove_constraints_from_violation(robot64, thesis):
    enc = encodings.make_encoding("direct", 4, thesis.q_start, thesis.q_goal)
    x = jnp.asarray(paths(enc)[0])
    on = problem.score(robot64, thesis, enc, problem.ProblemConfig(), x)
    off = problem.score(robot64, thesis, enc, problem.ProblemConfig(collision=False), x)
    c = problem.CONSTRAINTS.index("collision")
    assert float(on.breakdown[c]) > 0
    assert float(off.violation) == pytest.approx(float(on.violation) - float(on.breakdown[c]))
    manip = problem.score(robot64, thesis, enc, problem.ProblemConfig(manipulability=True, min_manipulability=10.0), x)
    assert float(manip.breakdown[problem.CONSTRAINTS.index("manipulability")]) > 0  # 10 is beyond any UR5 state


def test_population_evaluator_eager_jit_vmap(robot64, thesis):
    enc = encodings.make_encoding("direct", 3, thesis.q_start, thesis.q_goal)
    xs = jnp.asarray(np.stack(paths(enc)))
    cfg = problem.ProblemConfig(samples_per_segment=4)
    evaluate = problem.make_evaluator(robot64, thesis, enc, cfg, breakdown=True)
    f, cv, b = evaluate(xs)
    assert f.shape == (3, 2) and cv.shape == (3,) and b.shape == (3, len(problem.CONSTRAINTS))
    for k in range(3):
        eager = problem.score(robot64, thesis, enc, cfg, xs[k])
        np.testing.assert_allclose(f[k], eager.objectives, rtol=1e-12)
        np.testing.assert_allclose(cv[k], eager.violation, rtol=1e-12, atol=1e-15)
    mapped = jax.vmap(lambda x: problem.score(robot64, thesis, enc, cfg, x))(xs)
    np.testing.assert_allclose(mapped.objectives, f, rtol=1e-12)


def test_mjx_backend_gives_same_scores(robot64, thesis):
    enc = encodings.make_encoding("direct", 2, thesis.q_start, thesis.q_goal)
    x = jnp.asarray(paths(enc)[2])
    a = problem.score(robot64, thesis, enc, problem.ProblemConfig(samples_per_segment=3), x)
    b = problem.score(robot64, thesis, enc, problem.ProblemConfig(samples_per_segment=3, backend="mjx"), x)
    np.testing.assert_allclose(a.objectives, b.objectives, rtol=1e-9)
    np.testing.assert_allclose(a.breakdown, b.breakdown, rtol=1e-9, atol=1e-12)


def test_differentiable(robot64, thesis):
    enc = encodings.make_encoding("direct", 3, thesis.q_start, thesis.q_goal)
    x = jnp.asarray(paths(enc)[2])
    cfg = problem.ProblemConfig(samples_per_segment=4)

    @jax.jit
    def fn(v):
        scores = problem.score(robot64, thesis, enc, cfg, v)
        return scores.objectives[1] + scores.violation

    grad = jax.jit(jax.grad(fn))(x)
    assert np.all(np.isfinite(np.asarray(grad)))
    e = np.zeros(x.shape)
    e[-1] = 1e-6  # the last interval: energy depends smoothly on it
    fd = (float(fn(x + e)) - float(fn(x - e))) / 2e-6
    assert float(grad[-1]) == pytest.approx(fd, rel=1e-4)


def test_peak_is_the_max_differentiated_through_the_first_maximum():
    """problem.peak: jnp.max's value; its derivative is jnp.max's where the maximum is
    unique, and all of it goes to the first of tied maxima (jnp.max shares it)."""
    a = jnp.asarray([[0.3, -1.0, 2.0], [0.7, 4.0, 2.0], [0.1, 4.0, 1.0]])
    np.testing.assert_array_equal(np.asarray(problem.peak(a)), np.asarray(jnp.max(a, axis=0)))
    assert float(problem.peak(jnp.asarray([[-2.0], [-3.0]]), 0.0)[0]) == 0.0   # initial, as jnp.max's
    tangent = jnp.asarray([[1.0, 10.0, 100.0], [2.0, 20.0, 200.0], [3.0, 30.0, 300.0]])
    _, ours = jax.jvp(problem.peak, (a,), (tangent,))
    _, theirs = jax.jvp(lambda v: jnp.max(v, axis=0), (a,), (tangent,))
    np.testing.assert_allclose(np.asarray(ours), [2.0, 20.0, 100.0])       # rows 1, 1 (first of the tie), 0
    np.testing.assert_allclose(np.asarray(theirs), [2.0, 25.0, 150.0])     # column 1: (20 + 30) / 2; column 2: (100 + 200) / 2
    np.testing.assert_allclose(np.asarray(jax.grad(lambda v: jnp.sum(problem.peak(v) ** 2))(a)),
                               [[0, 0, 4.0], [1.4, 8.0, 0], [0, 0, 0]])


GRADIENT_AT_O0 = textwrap.dedent("""
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    import ur5jax
    from ur5jax import encodings, problem
    from ur5jax.scene import load_scene
    robot = ur5jax.load_robot(dtype=jnp.float64)
    scene = load_scene(robot, "thesis")
    enc = encodings.make_encoding("direct", 3, scene.q_start, scene.q_goal)
    slow = np.asarray(encodings.initial_guess(enc, 4.0))
    x = np.clip(slow + np.random.default_rng(0).normal(0, 0.3, slow.shape), enc.lower, enc.upper)
    cfg = problem.ProblemConfig(samples_per_segment=4)
    def fn(v):
        scores = problem.score(robot, scene, enc, cfg, v)
        return scores.objectives[1] + scores.violation
    print(bool(np.all(np.isfinite(np.asarray(jax.jit(jax.grad(fn))(jnp.asarray(x)))))))
""")


@pytest.mark.slow  # 13 s in a process of its own; the default run has the cause through
# test_peak_is_the_max_differentiated_through_the_first_maximum and this gradient at XLA's level (test_differentiable)
def test_gradient_is_finite_at_the_cpu_backends_lowest_optimisation_level():
    """The wiggly path of test_differentiable with XLA's CPU code at LLVM level 0: with
    jnp.max in place of problem.peak every entry of this gradient was NaN (0 / 0 in
    jnp.max's derivative, which finds the maxima by equality), at level 2 finite."""
    env = {key: value for key, value in user_environment().items() if key != "JAX_COMPILATION_CACHE_DIR"}
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {LEVEL_0}".strip()   # level 0 alone, XLA's default emitter
    done = subprocess.run([sys.executable, "-c", GRADIENT_AT_O0], env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split()[-1] == "True", done.stdout


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="energy"):
        problem.ProblemConfig(energy="signed")
    with pytest.raises(ValueError, match="samples_per_segment"):
        problem.ProblemConfig(samples_per_segment=0)


def test_blocked_evaluation_equals_one_vmap(robot64, thesis):
    enc = encodings.make_encoding("direct", 3, thesis.q_start, thesis.q_goal)
    cfg = problem.ProblemConfig(samples_per_segment=4)
    rng = np.random.default_rng(3)
    base = np.asarray(encodings.initial_guess(enc, 4.0))
    xs = jnp.asarray(np.clip(base + rng.normal(0, 0.2, (7, base.size)), enc.lower, enc.upper))
    whole = problem.make_evaluator(robot64, thesis, enc, cfg, block_size=None)(xs)
    blocked = problem.make_evaluator(robot64, thesis, enc, cfg, block_size=3)(xs)  # 7 = 3 + 3 + 1
    for a, b in zip(whole, blocked):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


def test_equal_shape_scenes_lower_to_one_optimiser_program(robot64):
    """The evaluator is a pytree whose scene is traced: two random scenes of the same
    sphere count give the same lowered optimiser loop (so one compilation, or one entry
    of the persistent cache, serves both), and their scores still differ."""
    from ur5jax import optim
    from ur5jax.scene import get_scene
    programs, scores = [], []
    for spec in ("random:1", "random:2"):
        scene = get_scene(robot64, spec)
        enc = encodings.make_encoding("direct", 3, scene.q_start, scene.q_goal)
        evaluate = problem.make_evaluator(robot64, scene, enc, problem.ProblemConfig(samples_per_segment=2))
        x = jnp.tile(encodings.initial_guess(enc, 6.0), (4, 1))
        state = optim.init(jax.random.PRNGKey(0), evaluate, enc.lower, enc.upper, population=4,
                           initial_x=x, neighbourhood=2)
        run = jax.jit(lambda s, ev, lo, up: optim.run(s, ev, lo, up, generations=1, neighbourhood=2))
        programs.append(run.lower(state, evaluate, enc.lower, enc.upper).as_text())
        scores.append(np.asarray(evaluate.scene.centres))
    assert programs[0] == programs[1]
    assert not np.allclose(scores[0], scores[1])          # the data the program receives differ


def test_padded_scene_scores_as_the_original(robot64, thesis):
    """SweepConfig.pad_scenes: the thesis scene padded to random:1's sphere count scores
    every path as the unpadded one (to rounding: only the violation's sum gets longer) and
    lowers to random:1's program."""
    from ur5jax.scene import get_scene
    other = get_scene(robot64, "random:1")
    padded = thesis.padded(other.centres.shape[0])
    assert padded.centres.shape != thesis.centres.shape
    enc = encodings.make_encoding("direct", 3, thesis.q_start, thesis.q_goal)
    config = problem.ProblemConfig(samples_per_segment=2)
    x = jnp.asarray(np.stack(paths(enc)))
    plain, pad = (problem.make_evaluator(robot64, s, enc, config) for s in (thesis, padded))
    (f0, cv0), (f1, cv1) = plain(x), pad(x)
    assert float(np.max(cv0)) > 0                        # the straight path collides
    np.testing.assert_allclose(f1, f0, rtol=1e-12)
    np.testing.assert_allclose(cv1, cv0, rtol=1e-12, atol=1e-15)
    lowered = [jax.jit(lambda ev, x: ev(x)).lower(ev, x).as_text()
               for ev in (pad, problem.make_evaluator(robot64, other, enc, config))]
    assert lowered[0] == lowered[1]
