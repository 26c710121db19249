"""The hybrid method: its first population from many HRRT trees, the sweep end to end on a
random scene, and bad hybrid settings (one line, exit status 2, nothing written)."""

import dataclasses
import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tests.test_sweep import ROOT, TINY, run_main
from ur5jax import config as config_lib
from ur5jax import encodings, hrrt, methods, problem
from ur5jax.hrrt import HRRTConfig
from ur5jax.refine import HybridConfig, refinement_cost
from ur5jax.scene import get_scene

P, N, TREES = 6, 2, 4


@pytest.fixture(scope="module")
def hybrid(robot64):
    """hybrid with increments bounded by 4 pi, so that every tree path fits the encoding."""
    scene = get_scene(robot64, "thesis")
    return methods.prepare(robot64, scene, "hybrid", n_waypoints=N, dq_max=4 * np.pi,
                           problem_config=problem.ProblemConfig(samples_per_segment=2))


def test_hybrid_is_registered_beside_the_thesis_methods():
    assert config_lib.ALL_METHODS == ("direct", "incremental", "two_layer", "hybrid")
    assert config_lib.METHODS == ("direct", "incremental", "two_layer")   # what experiments/ reproduce
    assert config_lib.build(None, None, []).methods == config_lib.METHODS
    assert config_lib.build(None, None, ["--methods", "hybrid"]).methods == ("hybrid",)
    assert set(methods.ENCODING_OF) == set(config_lib.ALL_METHODS) and methods.ENCODING_OF["hybrid"] == "incremental"


def trees_of(hybrid, robot, planner=HRRTConfig()):
    return methods.tree_paths(robot, hybrid.scene, jax.random.key(3), TREES, planner, N)


def test_trees_population_puts_the_shortest_paths_at_the_fast_end(hybrid, robot64):
    key = jax.random.PRNGKey(7)
    trees = trees_of(hybrid, robot64)
    x = methods.initial_population(hybrid, key, P, initialisation="trees", noise=0.2, duration=4.0, trees=trees)
    every = dataclasses.replace(HRRTConfig(), enough=None)   # every tree to its end, every path shortcut
    plans = hrrt.plan_batch(robot64, hybrid.scene, jax.random.split(jax.random.key(3), TREES), every, N)
    assert bool(jnp.all(plans.trees.success)) and int(trees[1]) == TREES   # every tree reaches the goal here
    lengths = np.asarray(plans.shortened.length)
    assert len(set(lengths.round(9))) == TREES   # distinct paths
    by_length = np.argsort(lengths)
    for j in range(TREES):
        row = P - 1 - j
        path, intervals = encodings.decode(hybrid.encoding, x[row])
        np.testing.assert_allclose(np.asarray(path[1:-1]), np.asarray(plans.waypoints[by_length[j]]), atol=1e-9)
        np.testing.assert_allclose(float(jnp.sum(intervals)), 4.0 * 8.0 ** (-row / (P - 1)), rtol=1e-9)
    straight = methods.initial_population(hybrid, key, P, initialisation="straight", noise=0.2, duration=4.0)
    np.testing.assert_array_equal(np.asarray(x[:P - TREES]), np.asarray(straight[:P - TREES]))


def test_trees_population_keeps_the_straight_line_at_the_energy_end(hybrid, robot64):
    """With a tree path for every row (thesis size: 64 trees, P = 50), row 0, the
    subproblem of the least energy, is still the noise-free straight line, and rows
    1 .. P - 1 take the tree paths, shortest at the fast end."""
    key = jax.random.PRNGKey(7)
    waypoints, _ = trees_of(hybrid, robot64)                               # (TREES, N, 6)
    many = jnp.concatenate([waypoints, waypoints + 0.01])[:P]              # P distinct paths, in order
    x = methods.initial_population(hybrid, key, P, initialisation="trees", noise=0.2, duration=4.0,
                                   trees=(many, jnp.int32(P)))
    np.testing.assert_array_equal(np.asarray(x[0]), np.asarray(encodings.initial_guess(hybrid.encoding, 4.0)))
    for row in range(1, P):
        path, intervals = encodings.decode(hybrid.encoding, x[row])
        np.testing.assert_allclose(np.asarray(path[1:-1]), np.asarray(many[P - 1 - row]), atol=1e-9)
        np.testing.assert_allclose(float(jnp.sum(intervals)), 4.0 * 8.0 ** (-row / (P - 1)), rtol=1e-9)


def test_tree_paths_are_clipped_to_the_increment_bound(hybrid, robot64):
    """With the default dq_max = 0.5 rad a tree path's longer steps are cut to the bound
    (the remainder goes to the last segment): the vector is the clipped encoding."""
    narrow = methods.prepare(robot64, hybrid.scene, "hybrid", n_waypoints=N,
                             problem_config=problem.ProblemConfig(samples_per_segment=2))
    waypoints, _ = trees_of(hybrid, robot64)
    wide, x = (methods.path_vector(m.encoding, waypoints[0], 4.0) for m in (hybrid, narrow))
    n_q = N * 6
    assert float(jnp.max(jnp.abs(wide[:n_q]))) > 0.5                     # the path has a step over the bound
    np.testing.assert_allclose(np.asarray(x[:n_q]), np.clip(np.asarray(wide[:n_q]), -0.5, 0.5), atol=1e-12)
    np.testing.assert_allclose(np.asarray(x[n_q:]), np.asarray(wide[n_q:]), atol=1e-12)


def test_trees_population_is_the_straight_one_without_trees(hybrid, robot64):
    key = jax.random.PRNGKey(7)
    trees = trees_of(hybrid, robot64, HRRTConfig(max_iterations=2))
    x = methods.initial_population(hybrid, key, P, initialisation="trees", noise=0.2, duration=4.0, trees=trees)
    straight = methods.initial_population(hybrid, key, P, initialisation="straight", noise=0.2, duration=4.0)
    assert int(trees[1]) == 0
    np.testing.assert_array_equal(np.asarray(x), np.asarray(straight))
    with pytest.raises(ValueError, match="needs the HRRT paths"):
        methods.initial_population(hybrid, key, P, initialisation="trees", noise=0.2, duration=4.0)


HYBRID_TINY = ["--methods", "hybrid", "--hybrid.refine_every", "2", "--hybrid.refine_steps", "2",
               "--hybrid.extreme_steps", "2", "--hybrid.energy_start_steps", "3"]  # quick's start: 100


def test_hybrid_runs_in_the_sweep_on_a_random_scene(tmp_path, capsys):
    out = tmp_path / "out"
    code, err = run_main(TINY + HYBRID_TINY + ["--scenes", "random:5", "--seeds", "0,1", "--out", str(out)], capsys)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    config = HybridConfig(refine_every=2, refine_steps=2, extreme_steps=2, energy_start_steps=3)
    plain, gradient = refinement_cost(6, 2, 0, 6, config)   # P = 6, 6 generations (TINY)
    assert summary["config"]["hybrid"] == {**vars(config), "extreme_step_size": list(config.extreme_step_size)}
    assert [r["seed"] for r in summary["runs"]] == [0, 1]
    for run in summary["runs"]:
        assert run["method"] == "hybrid" and run["scene"] == "random5"
        # P (1 + G) of MOEA/D; the first pass: 6 rows x 2 steps; the energy start: 1 row x 3 steps;
        # boundary passes before t = 2, 4: 2 rows x 2 steps
        assert plain == 6 + 1 + 2 * 2 and gradient == 6 * 2 + 3 + 2 * 2 * 2
        assert run["evaluations"] == 6 * 7 + plain and run["gradient_evaluations"] == gradient
        assert run["hypervolume"] >= 0 and all(len(point) == 2 for point in run["front"])
    assert (out / "paths" / "hybrid-random5-seed0.npz").exists()


@pytest.mark.parametrize("args, message", [
    (["--hybrid.step_size", "-0.1"], "hybrid: step_size must be a positive finite number"),
    (["--hybrid.refine_steps", "0"], "hybrid: refine_steps must be an integer >= 1"),
    (["--hybrid.extreme_steps", "0"], "hybrid: extreme_steps must be an integer >= 1"),
    (["--hybrid.refine_every", "0"], "hybrid: refine_every must be an integer >= 1"),
    (["--hybrid.fast_start_steps", "-1"], "hybrid: fast_start_steps must be an integer >= 0"),
    (["--hybrid.energy_start_steps", "-2"], "hybrid: energy_start_steps must be an integer >= 0"),
    (["--hybrid.fast_start_copies", "0"], "hybrid: fast_start_copies must be an integer >= 1"),
    (["--hybrid.energy_start_copies", "0"], "hybrid: energy_start_copies must be an integer >= 1"),
    (["--hybrid.constraint", "barrier"], "hybrid: constraint must be one of augmented_lagrangian, penalty"),
    (["--hybrid.penalty", "0"], "hybrid: penalty must be a positive finite number"),
    (["--hybrid.extreme_step_size", "0.01,0"], "hybrid: extreme_step_size must be a positive finite number"),
    (["--hybrid.extreme_step_size", "0.01"], "hybrid: extreme_step_size needs one value per objective"),
    (["--hybrid.temperature", "1"], "unknown configuration key 'hybrid.temperature'"),
    (["--methods", "hybrid", "--algorithm", "nsga2"], "hybrid refines MOEA/D's subproblems"),
])
def test_bad_hybrid_settings_exit_2_with_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    code, err = run_main(args + ["--out", str(out)], capsys)
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and message in lines[0] and lines[0].startswith("ur5jax.sweep: error:")
    assert not out.exists()


def test_presets_with_27_waypoints_give_the_fast_end_a_finer_rate():
    """thesis and large (N = 27) carry config.HYBRID_N27 (a finer fast-end rate, the fast
    (four copies) and the energy start), which another hybrid override keeps and an extreme_step_size
    override replaces; quick (N = 8) carries config.HYBRID_N8 (the default rates, an
    energy start of 100 steps, no fast start)."""
    for preset in ("thesis", "large"):
        cfg = config_lib.build(preset, None, ["--hybrid.extreme_steps", "7"])
        assert cfg.n_waypoints == 27 and cfg.hybrid.extreme_steps == 7
        assert cfg.hybrid.extreme_step_size == (0.003, 0.05) and cfg.hybrid.fast_start_steps == 300
        assert cfg.hybrid.energy_start_steps == 300 and cfg.hybrid.fast_start_copies == 4
        assert cfg.hybrid.energy_start_copies == 1
    quick = config_lib.build("quick", None, []).hybrid
    assert quick.extreme_step_size == (0.01, 0.05) and quick.fast_start_steps == 0
    assert quick.energy_start_steps == 100
    overridden = config_lib.build("thesis", None, ["--hybrid.extreme_step_size", "0.02,0.04"])
    assert overridden.hybrid.extreme_step_size == (0.02, 0.04)


def test_a_bad_hybrid_setting_through_the_command_line(tmp_path):
    """`python -m ur5jax.sweep` itself: one line on stderr, exit status 2, no --out."""
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "ur5jax.sweep", "--methods", "hybrid", "--hybrid.refine_steps", "0",
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2 and lines == ["ur5jax.sweep: error: hybrid: refine_steps must be an integer >= 1, got 0"]
    assert done.stdout == "" and not out.exists()
