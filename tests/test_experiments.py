"""The experiment scripts (experiments/): each runs at a tiny size in this process, and
what it writes is checked for content that could be wrong; bad input exits 2, writes
nothing; the rank test against brute-force enumeration."""

import itertools
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import matplotlib.image
import numpy as np
import pytest

import ur5jax
from experiments import cli, conflict_2d, methods, pso_3d, workspace
from ur5jax import config as config_lib
from ur5jax import problem, thesis

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = {"workspace": workspace, "conflict_2d": conflict_2d, "pso_3d": pso_3d, "methods": methods}
# the sweep's smallest sizes (tests/test_sweep.py), for the methods experiment
TINY_SWEEP = ["--population", "6", "--generations", "4", "--chunk", "2", "--n_waypoints", "2",
              "--problem.samples_per_segment", "2", "--planner_trees", "4", "--init_duration", "6"]


def run_script(module, out: Path, *args) -> dict:
    """Run a script's main in this process; its table.json."""
    assert module.main([*args, "--out", str(out)]) == 0
    return json.loads((out / "table.json").read_text())


def assert_png(path: Path) -> None:
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 200
    assert np.ptp(image[..., :3]) > 0.5  # not a blank canvas


def assert_finite_json(value) -> None:
    """Every number in table.json is finite (the writer refuses NaN; check what came back)."""
    if isinstance(value, dict):
        for v in value.values():
            assert_finite_json(v)
    elif isinstance(value, list):
        for v in value:
            assert_finite_json(v)
    elif isinstance(value, float):
        assert math.isfinite(value)


# ---------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("name, args, message", [
    ("workspace", ["--bogus"], "unrecognized arguments: --bogus"),
    ("workspace", ["--samples", "10"], "--samples must be at least 100"),
    ("workspace", ["--samples", "many"], "invalid int value"),
    ("conflict_2d", ["--population", "3"], "--population must be at least 4"),
    ("conflict_2d", ["--generations", "0"], "--generations must be at least 1"),
    ("pso_3d", ["--waypoints", "0"], "--waypoints must be at least 1"),
    ("pso_3d", ["--particles", "1"], "--particles must be at least 2"),
    ("methods", ["--seeds", "0,1,2"], "at least 5 seeds"),
    ("methods", ["--populaton", "10"], "unknown configuration key 'populaton'"),
    ("methods", ["--population", "2"], "population must be at least 4"),
    ("methods", ["--preset", "large"], "--preset: methods runs the sweep itself"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, name, args, message):
    out = tmp_path / "out"
    assert SCRIPTS[name].main([*args, "--out", str(out)]) == cli.EXIT_BAD_INPUT
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"experiments.{name}: error:") and message in lines[0]
    assert not out.exists()


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    out = tmp_path / "file"
    out.write_text("keep me")
    assert workspace.main(["--out", str(out)]) == cli.EXIT_BAD_INPUT
    assert "is a file" in capsys.readouterr().err and out.read_text() == "keep me"


def test_full_switch_and_explicit_sizes():
    args = workspace.parse_args(["--full"])
    assert args.samples == thesis.WORKSPACE_SAMPLES == 60_000
    assert workspace.parse_args([]).samples == 20_000
    assert workspace.parse_args(["--full", "--samples", "500"]).samples == 500
    assert methods.parse_args(["--full"]).sweep_argv[:2] == ["--preset", "thesis"]
    assert methods.parse_args([]).sweep_argv[:2] == ["--preset", "quick"]
    assert "--fresh" in methods.parse_args(["--fresh"]).sweep_argv and "--fresh" not in methods.parse_args([]).sweep_argv


def test_runs_as_a_module_from_the_repository_root(tmp_path):
    """`python -m experiments.NAME` from the root, in a shell with no PYTHONPATH."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "-m", "experiments.workspace", "--samples", "1", "--out", str(tmp_path / "o")],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "experiments.workspace: error: --samples must be at least 100" in done.stderr


# ---------------------------------------------------------------------------- chapter 4


@pytest.fixture(scope="module")
def workspace_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("workspace")
    return out, run_script(workspace, out, "--samples", "3000")


def test_workspace_table_matches_its_samples(workspace_out):
    out, table = workspace_out
    robot = ur5jax.load_robot()
    assert_png(out / "workspace.png")
    assert_finite_json(table)
    with np.load(out / "workspace.npz") as data:
        q, position, w, kind = data["q"], data["position"], data["manipulability"], data["singular_kind"]
    assert q.shape == (3000, 6) and table["samples"] == 3000
    assert np.all(np.abs(q) <= 2 * np.pi)  # Table 4-3
    assert table["singular_share"] == pytest.approx(np.mean(w < table["singular_threshold"]))
    assert sum(table["singular_share_by_kind"].values()) == pytest.approx(table["singular_share"])
    for i, axis in enumerate("xyz"):
        assert table["extent_m"][axis] == pytest.approx([position[:, i].min(), position[:, i].max()])
    assert 0.05 < table["singular_share"] < 0.95
    # the flange sits d4 off the arm plane, and d6 can take back at most d6 of it
    d4, d6 = float(robot.dh[3, 1]), float(robot.dh[5, 1])
    assert d4 - d6 - 1e-9 <= table["min_radius_from_z_axis_m"] < d4 - d6 + 0.02
    assert np.all((kind == -1) == (w >= table["singular_threshold"]))
    factors = workspace.singular_factors(robot, q)[kind >= 0]  # each label names the smallest factor
    assert np.all(factors[np.arange(len(factors)), kind[kind >= 0]] == factors.min(axis=1))


def test_workspace_positions_and_manipulability_are_the_robots(workspace_out):
    out, _ = workspace_out
    robot = ur5jax.load_robot()
    with np.load(out / "workspace.npz") as data:
        q, position, w = data["q"][:50], data["position"][:50], data["manipulability"][:50]
    pose = np.asarray(ur5jax.forward_kinematics(robot, jnp.asarray(q)))
    np.testing.assert_allclose(position, pose[:, :3, 3], atol=1e-9)
    # det J = a2 a3 s3 s5 (a2 c2 + a3 c23 + d5 s234): the singular labels' factors rebuild w
    a2, a3, d5 = robot.dh[1, 0], robot.dh[2, 0], robot.dh[4, 1]
    scale = abs(a2 * a3) * (abs(a2) + abs(a3) + abs(d5))
    np.testing.assert_allclose(np.prod(workspace.singular_factors(robot, q), axis=1) * scale, w, atol=1e-9)


# ---------------------------------------------------------------------------- chapter 5.2


@pytest.fixture(scope="module")
def conflict_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("conflict_2d")
    return out, run_script(conflict_2d, out, "--population", "20", "--generations", "150")


def test_conflict_2d_energy_and_time_optima_differ(conflict_out):
    out, table = conflict_out
    assert_png(out / "conflict_2d.png")
    assert_finite_json(table)
    model = table["models"]["energy_time"]
    fastest, frugal = model["extremes"]["best_time"], model["extremes"]["best_energy"]
    assert fastest["objectives"][0] < 0.9 * frugal["objectives"][0]       # time
    assert frugal["objectives"][1] < 0.9 * fastest["objectives"][1]       # energy
    assert not np.allclose(fastest["speeds"], frugal["speeds"], atol=0.1)
    assert model["conflicts"] and model["gap"] > conflict_2d.TOLERANCE


def test_conflict_2d_verdicts_are_computed_from_the_fronts(conflict_out):
    _, table = conflict_out
    for name, model in table["models"].items():
        front = np.asarray(model["front"])
        assert len(front) >= 1 and model["n_feasible"] >= 1
        decided = conflict_2d.decide(front)
        assert decided["conflicts"] == model["conflicts"] and decided["gap"] == pytest.approx(model["gap"])
        for solution in model["extremes"].values():  # stored paths are feasible and score what the front says
            points, speeds = conflict_2d.path_of(conflict_2d.MODELS[[m.name for m in conflict_2d.MODELS].index(name)],
                                                 jnp.asarray(solution["x"]))
            values, violation = conflict_2d.measures(points, speeds)
            assert float(violation) == 0.0
            assert [float(values[k]) for k in model["objectives"]] == pytest.approx(solution["objectives"], rel=1e-6)


def test_conflict_2d_decision_rule_can_say_both():
    trade_off = np.array([[1.0, 10.0], [2.0, 5.0], [4.0, 1.0]])
    assert conflict_2d.decide(trade_off)["conflicts"]
    one_best = np.array([[1.0, 1.0], [1.01, 0.99]])
    assert not conflict_2d.decide(one_best)["conflicts"]
    assert conflict_2d.decide(one_best)["spread"] == pytest.approx([0.01, 1 / 99])


def test_conflict_2d_measures_obey_the_kinematics():
    # around the circles: up the y axis, then right along y = 5
    points = jnp.array([[0, 0], [0, 1], [0, 2], [0, 3], [0, 4], [0, 5], [2.5, 5], [5, 5]], float)
    speeds = jnp.array([0, 1, 1, 1, 1, 1, 1, 0], float)
    values, violation = conflict_2d.measures(points, speeds)
    assert float(values["length"]) == pytest.approx(10.0)
    # (5-10): h = 2 l / (v + v') for each segment
    assert float(values["time"]) == pytest.approx(2 * 1 / (0 + 1) + 4 * 2 * 1 / (1 + 1) + 2 * 2.5 / (1 + 1) + 2 * 2.5 / (1 + 0))
    # kinetic energy put in (0 -> 1 m/s) and taken out (1 -> 0), unit mass: 1/2 + 1/2 J, where
    # the signed sum of l a would be 0
    assert float(values["energy"]) == pytest.approx(1.0)
    assert float(violation) == 0.0
    straight = jnp.linspace(0.0, 5.0, 8)[:, None] * jnp.ones(2)
    _, blocked = conflict_2d.measures(straight, speeds)
    assert float(blocked) > 0  # the layout blocks the straight line (5-8)
    hard_start = speeds.at[1].set(8.0)  # 0 -> 8 m/s within 1 m: 32 m/s^2, within ACC_MAX; within 0.5 m: 64
    _, fine = conflict_2d.measures(points, hard_start)
    short = points.at[1].set(jnp.array([0.0, 0.5]))
    _, too_fast = conflict_2d.measures(short, hard_start)
    assert float(fine) == 0.0 and float(too_fast) == pytest.approx(64 / (2 * 0.5) / conflict_2d.ACC_MAX - 1)


# ---------------------------------------------------------------------------- chapter 5.3


@pytest.fixture(scope="module")
def pso_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("pso_3d")
    return out, run_script(pso_3d, out, "--particles", "6", "--iterations", "8", "--waypoints", "2")


def test_pso_3d_least_energy_is_not_the_shortest_path(pso_out):
    out, table = pso_out
    assert_png(out / "pso_3d.png")
    assert_finite_json(table)
    paths = table["paths"]
    least, line, joint_line = paths["least_energy"], paths["straight_flange_line"], paths["straight_joint_line"]
    assert all(p["feasible"] for p in paths.values())
    assert least["energy_J"] < 0.95 * line["energy_J"]
    assert least["flange_length_m"] > 1.05 * line["flange_length_m"]
    # particle 0 is the straight joint line; PSO moved off it, and its best is the path shown
    assert least["energy_J"] < joint_line["energy_J"]
    assert least["energy_J"] == pytest.approx(table["best_energy_per_iteration"][-1])
    # no path can spend less than the potential energy it gains: int |P| dt >= |int P dt|
    assert 20.0 < table["energy_floor_J"] < min(p["energy_J"] for p in paths.values())
    assert not np.allclose(least["waypoints"], line["waypoints"], atol=1e-2)
    # the flange line is (nearly) the straight segment, the shortest flange path
    chord = np.linalg.norm(np.subtract(thesis.ARM_FLANGE_GOAL, thesis.ARM_FLANGE_START))
    assert chord <= line["flange_length_m"] < 1.05 * chord
    for p in paths.values():
        assert p["time_s"] == pytest.approx(pso_3d.DURATION)
        assert p["max_acceleration_rad_s2"] <= pso_3d.ACC_MAX and p["max_speed_rad_s"] <= table["speed_max_rad_s"]


def test_pso_3d_end_states_reach_the_thesis_positions(pso_out):
    _, table = pso_out
    robot = ur5jax.load_robot()
    flange = np.asarray(ur5jax.forward_kinematics(robot, jnp.asarray([table["q_start"], table["q_goal"]])))
    np.testing.assert_allclose(flange[:, :3, 3], [thesis.ARM_FLANGE_START, thesis.ARM_FLANGE_GOAL], atol=1e-6)
    np.testing.assert_allclose(flange[:, :3, :3], np.broadcast_to(np.eye(3), (2, 3, 3)), atol=1e-6)


def test_pso_3d_end_states_are_the_ik_pair_of_least_weighted_distance(pso_out):
    """Brute force over every valid (start, goal) pair of IK solutions, goal wrapped to the start."""
    _, table = pso_out
    robot = ur5jax.load_robot()
    weights = np.asarray(ur5jax.kinematics.GOAL_WEIGHTS)
    starts, valid = (np.asarray(v) for v in ur5jax.inverse_kinematics(robot, pso_3d.flange_pose(robot, thesis.ARM_FLANGE_START)))
    costs = []
    for start in starts[valid]:
        goals, ok = (np.asarray(v) for v in ur5jax.inverse_kinematics(
            robot, pso_3d.flange_pose(robot, thesis.ARM_FLANGE_GOAL), reference=jnp.asarray(start)))
        costs += [np.sqrt(np.sum(weights * (goal - start) ** 2)) for goal in goals[ok]]
    chosen = np.sqrt(np.sum(weights * np.subtract(table["q_goal"], table["q_start"]) ** 2))
    assert len(costs) > 8 and chosen == pytest.approx(min(costs), abs=1e-9)


def test_pso_3d_acceleration_limit_enters_the_violation(monkeypatch):
    robot = ur5jax.load_robot()
    task = pso_3d.Task(robot, 2)
    x = task.waypoint_vector(pso_3d.flange_line(robot, task.scene.q_start, task.scene.q_goal, 2))
    traj, energy, violation = task.score(x)
    _, plain = problem.score_with_trajectory(robot, task.scene, task.encoding, pso_3d.CONFIG, task.full_vector(x))
    peak = np.abs(np.asarray(traj.qdd)).max(axis=0)  # (6,) rad/s^2
    assert float(violation) == float(plain.violation) == 0.0 and peak.max() <= pso_3d.ACC_MAX
    assert float(energy) == pytest.approx(float(plain.objectives[1]))
    monkeypatch.setattr(pso_3d, "ACC_MAX", 0.5 * peak.max())  # now the line is too abrupt
    _, _, violation = task.score(x)
    excess = np.sum(np.maximum(0.0, peak / pso_3d.ACC_MAX - 1.0))
    assert excess >= 1.0 and float(violation) == pytest.approx(excess)


# ---------------------------------------------------------------------------- chapter 6


def test_rank_sum_p_value_matches_enumeration():
    rng = np.random.default_rng(0)
    for a, b in [(rng.normal(size=5), rng.normal(size=5)), ([0, 0, 1, 2, 2], [0, 1, 1, 3, 0, 0]),
                 (rng.integers(0, 3, 4), rng.integers(0, 3, 6))]:
        pooled = np.concatenate([a, b]).astype(float)
        ranks = methods.midranks(pooled)
        observed = ranks[: len(a)].sum()
        splits = [ranks[list(c)].sum() for c in itertools.combinations(range(pooled.size), len(a))]
        brute = np.mean(np.asarray(splits) >= observed - 1e-9)
        assert methods.rank_sum_p_value(a, b) == pytest.approx(brute, abs=1e-12)
    assert methods.rank_sum_p_value([6, 7, 8, 9, 10], [1, 2, 3, 4, 5]) == pytest.approx(1 / 252)
    assert methods.rank_sum_p_value([1, 2, 3, 4, 5], [6, 7, 8, 9, 10]) == pytest.approx(1.0)
    np.testing.assert_allclose(methods.midranks(np.array([3.0, 1.0, 3.0, 2.0])), [3.5, 1.0, 3.5, 2.0])


def _stats(hypervolume, run_s):
    return {"hypervolume": hypervolume, "run_s": run_s}


def test_claims_are_decided_each_way():
    high, low = [10, 11, 12, 13, 14], [1, 2, 3, 4, 5]
    mixed = [1, 12, 3, 14, 5]
    verdicts = methods.claims({"direct": _stats(high, 100.0), "two_layer": _stats(low, 10.0),
                               "incremental": _stats(mixed, 90.0)})
    assert verdicts["two_layer_faster"]["verdict"] == "holds" and verdicts["two_layer_faster"]["ratio"] == 10.0
    assert verdicts["two_layer_worse"]["verdict"] == "holds"
    assert verdicts["incremental_better"]["verdict"] == "not decided"
    verdicts = methods.claims({"direct": _stats(low, 15.0), "two_layer": _stats(high, 10.0),
                               "incremental": _stats(high, 90.0)})
    assert verdicts["two_layer_faster"]["verdict"] == "does not hold"
    assert verdicts["two_layer_worse"]["verdict"] == "does not hold"
    assert verdicts["incremental_better"]["verdict"] == "holds"
    verdicts = methods.claims({"direct": _stats(low, 1.0)})
    assert {v["verdict"] for v in verdicts.values()} == {"not decided"}
    # each undecided claim keeps its own text (they once shared one dict, and both
    # two_layer rows of table.md read "two_layer's front is worse")
    assert {name: v["claim"] for name, v in verdicts.items()} == {name: thesis.THESIS_CLAIMS[name] for name in verdicts}


@pytest.fixture(scope="module")
def methods_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("methods")
    return out, run_script(methods, out, "--methods", "direct,incremental", *TINY_SWEEP)


def test_methods_tables_follow_the_sweep(methods_out):
    out, table = methods_out
    assert_png(out / "fronts.png")
    assert_png(out / "hypervolume.png")
    assert_finite_json(table)
    summary = json.loads((out / "sweep" / "summary.json").read_text())
    block = table["scenes"]["thesis"]
    assert set(block["methods"]) == {"direct", "incremental"}  # the --methods override reached the sweep
    assert table["seeds"] == [0, 1, 2, 3, 4] and table["device"] == cli.device_name()
    for name, stats in block["methods"].items():
        runs = [r for r in summary["runs"] if r["method"] == name]
        assert stats["seeds"] == [r["seed"] for r in runs] == [0, 1, 2, 3, 4]
        assert stats["hypervolume_stats"]["median"] == pytest.approx(np.median([r["hypervolume"] for r in runs]))
        assert stats["run_s"] == pytest.approx(runs[0]["wall_s"] - runs[0]["compile_s"])
        assert stats["thesis_matlab_s"] == thesis.THESIS_SECONDS[name]
    assert block["claims"]["two_layer_worse"]["verdict"] == "not decided"  # two_layer was not run
    incremental = block["claims"]["incremental_better"]
    expected = methods.rank_verdict(block["methods"]["incremental"]["hypervolume"], block["methods"]["direct"]["hypervolume"])
    assert incremental["verdict"] == expected["verdict"] in ("holds", "does not hold", "not decided")
    assert "thesis MATLAB s" in (out / "table.md").read_text()


def test_methods_default_is_every_sweep_method():
    argv = methods.parse_args([]).sweep_argv
    assert argv[argv.index("--methods") + 1].split(",") == list(config_lib.ALL_METHODS)
    assert "hybrid" in config_lib.ALL_METHODS
