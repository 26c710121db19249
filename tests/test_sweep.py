"""The sweep CLI: bad input exits 2 before any work; outputs; resume after a kill, past
damaged checkpoints; one sweep per folder; sharding."""

import errno
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ur5jax
from tests.test_refine import LOWER, UPPER, toy
from ur5jax import config as config_lib
from ur5jax import compiler, methods, optim, problem, results, sweep
from ur5jax.refine import HybridConfig

TINY = ["--population", "6", "--generations", "6", "--chunk", "2", "--n_waypoints", "2",
        "--problem.samples_per_segment", "2", "--planner_trees", "4", "--init_duration", "6"]
ROOT = Path(__file__).resolve().parent.parent
# the sweep in a subprocess, with host devices set up by the environment
SWEEP_SCRIPT = "import sys, ur5jax.sweep as s; sys.exit(s.main(sys.argv[1:]))"


def host_devices_env(count: int) -> dict:
    """count CPU devices, float64 and the XLA flags of this test session (conftest.py), so
    that runs compare with the in-process ones."""
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={count}".strip()
    return {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu", "JAX_ENABLE_X64": "1"}


def run_main(args, capsys):
    code = sweep.main(args)
    captured = capsys.readouterr()
    return code, captured.err


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


BAD_SCENE = """
start = { q = [0.4928, -1.8067, -1.6863, 1.9222, 1.5708, 1.0780] }
goal = { q = [1.6243, 2.2188, 0.7098, 1.7838, 1.5708, -0.0535] }
floor_height = -0.9
[[obstacles]]
spheres = [[%s]]
"""


@pytest.mark.parametrize(
    "args, message",
    [
        (["--preset", "huge"], "unknown preset 'huge'"),
        (["--populaton", "10"], "unknown configuration key 'populaton'"),
        (["--population", "many"], "population must be an integer"),
        (["--init_noise", "nan"], "init_noise must be finite"),
        (["--h_min", "3.0"], "need 0 < h_min < h_max"),
        (["--methods", "direct,teleport"], "unknown method 'teleport'"),
        (["--problem.energy", "signed"], "energy must be one of"),
        (["--problem.collision", "maybe"], "problem.collision must be true or false"),
        (["--scenes", "atlantis"], "unknown scene 'atlantis'"),
        (["--robot", "/nonexistent/ur5.xml"], "cannot load MJCF"),
        (["--generations"], "needs a value"),
        (["--reference_point", "1"], "reference_point must be"),
        (["--options", '{"update": "bogus"}'], "update must be one of"),
        (["--options", '{"steady_state_from": 0}'], "steady_state_from must be a positive integer"),
        (["--options.bogus", "1"], "unknown moead option 'options.bogus'"),
        (["--options.neighbourhood", "1000"], "options.neighbourhood must be in"),
        (["--seeds", "4294967296"], "seeds must be integers in"),
        (["--scenes", "random:-1"], "non-negative integer seed"),
        (["--preset"], "expected one argument"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    code, err = run_main(args + ["--out", str(out)], capsys)
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0] and lines[0].startswith("ur5jax.sweep: error:")
    assert not out.exists()


@pytest.mark.parametrize(
    "sphere, message",
    [
        ("0.0, 0.5, 0.5, -0.1", "radius must be positive"),
        ("0.0, 0.5, nan, 0.1", "NaN"),
        ("0.38, 0.08, 0.45, 0.1", "start state is in collision"),
        ("0.5, 0.5", "4 numbers"),
    ],
)
def test_bad_scene_files(tmp_path, capsys, sphere, message):
    scene = write(tmp_path / "bad.toml", BAD_SCENE % sphere)
    code, err = run_main(["--scenes", str(scene), "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_bad_scene_goals_and_files(tmp_path, capsys):
    unreachable = write(tmp_path / "far.toml", BAD_SCENE.replace("[[obstacles]]\nspheres = [[%s]]\n", "").replace(
        "goal = { q = [1.6243, 2.2188, 0.7098, 1.7838, 1.5708, -0.0535] }", "goal = { position = [2.5, 0.0, 0.3] }"))
    out_of_bounds = write(tmp_path / "oob.toml", BAD_SCENE.replace("[[obstacles]]\nspheres = [[%s]]\n", "").replace("0.4928", "7.5"))
    broken_config = write(tmp_path / "broken.toml", "population = [\n")
    broken_mjcf = write(tmp_path / "broken.xml", "<mujoco><worldbody><body></mujoco>")
    for args, message in [
        (["--scenes", str(unreachable)], "unreachable"),
        (["--scenes", str(out_of_bounds)], "outside"),
        (["--config", str(broken_config)], "malformed TOML"),
        (["--config", str(tmp_path / "missing.toml")], "does not exist"),
        (["--robot", str(broken_mjcf)], "cannot load MJCF"),
    ]:
        code, err = run_main(args + ["--out", str(tmp_path / "out")], capsys)
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, (args, err)
    assert not (tmp_path / "out").exists()


def test_fresh_refuses_a_folder_that_is_not_a_sweep(tmp_path, capsys):
    out = tmp_path / "thesis_draft"
    out.mkdir()
    (out / "chapter1.tex").write_text("precious")
    code, err = run_main(["--out", str(out), "--fresh"], capsys)
    assert code == 2 and "not a sweep folder" in err
    assert (out / "chapter1.tex").read_text() == "precious"


def test_options_merge_key_by_key_and_coerce(tmp_path):
    file = write(tmp_path / "c.toml", "[options]\ntheta = 3.0\n")
    cfg = config_lib.build(None, file, ["--options.update", "batched", "--options.normalise", "false"])
    assert cfg.options == {"theta": 3.0, "update": "batched", "normalise": False}


def test_config_file_and_overrides_compose(tmp_path):
    file = write(tmp_path / "c.toml", 'preset = "thesis"\ngenerations = 7\n[problem]\ncollision = false\n[options]\nupdate = "batched"\n')
    cfg = config_lib.build(None, file, ["--population", "12", "--problem.samples_per_segment", "3"])
    assert (cfg.preset, cfg.generations, cfg.population, cfg.n_waypoints) == ("thesis", 7, 12, 27)
    assert cfg.problem.collision is False and cfg.problem.samples_per_segment == 3
    assert cfg.options == {"update": "batched"}
    saved = tmp_path / "config.json"
    results.write_json(saved, cfg.to_dict())
    assert config_lib.build(None, saved) == cfg  # the saved configuration reproduces the run


def fronts(out: Path):
    summary = json.loads((out / "summary.json").read_text())
    return {(r["method"], r["scene"], r["seed"]): np.asarray(r["front"]) for r in summary["runs"]}


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "clean"
    assert sweep.main(TINY + ["--methods", "direct,two_layer", "--out", str(out)]) == 0
    return out


def test_sweep_writes_every_output(tiny_sweep):
    for name in ["config.json", "summary.json", "fronts.csv", "report.md", "fronts.png", "hypervolume.png",
                 "profiles.png", "arm_thesis.png"]:
        assert (tiny_sweep / name).is_file(), name
    summary = json.loads((tiny_sweep / "summary.json").read_text())
    assert set(summary) >= {"config", "runs"}
    assert summary["host"] == compiler.host_cpu()   # the CPU XLA compiled for (float32 bits differ by it)
    fields = {"method", "scene", "seed", "population", "generations", "evaluations", "wall_s", "compile_s",
              "hypervolume", "reference_point", "n_feasible", "front"}
    for run in summary["runs"]:
        assert fields <= set(run)
        assert run["evaluations"] == 6 * 7
        assert run["compile_s"] < run["wall_s"]
    with np.load(tiny_sweep / "paths" / "two_layer-thesis-seed0.npz") as data:
        assert data["q"].shape[1] == 6 and data["tau"].shape == data["q"].shape
        assert data["intervals"].shape == (3,) and data["waypoints"].shape == (4, 6)
    assert "| two_layer | thesis | 0 |" in (tiny_sweep / "report.md").read_text()
    assert not any((tiny_sweep / "groups").glob("*/checkpoints"))  # cleaned after each group
    assert not (tiny_sweep / results.LOCK_NAME).exists()  # released at the end


def test_a_second_sweep_in_the_process_traces_no_group_again(tiny_sweep, tmp_path, monkeypatch):
    """The fixture's configuration again in this process, with its own robot and scenes:
    every group's init and chunk programs come from the first sweep's traces
    (`sweep._init_program`, `sweep._chunk_program`, robots of one model sharing their
    MjModel), so neither optim.init nor methods.run_chunk is traced again, and the
    fronts are the first sweep's."""
    traced = []

    def counting(name, real):
        return lambda *args, **kwargs: traced.append(name) or real(*args, **kwargs)

    monkeypatch.setattr(sweep.optim, "init", counting("init", sweep.optim.init))
    monkeypatch.setattr(sweep.methods_lib, "run_chunk", counting("run_chunk", sweep.methods_lib.run_chunk))
    out = tmp_path / "again"
    assert sweep.main(TINY + ["--methods", "direct,two_layer", "--out", str(out)]) == 0
    assert traced == []
    again, first = fronts(out), fronts(tiny_sweep)
    assert again.keys() == first.keys() and all(np.array_equal(again[k], first[k]) for k in first)


@pytest.mark.parametrize("method", ["direct", "hybrid"])
def test_chunk_programs_keep_the_phase_switch_a_branch_over_seeds(method):
    """The sweep's chunk program (vmapped over seeds) hands MOEA/D the generation apart
    (`optim.run(start=...)`, through `methods.run_chunk` and hybrid's loop), so that
    `steady_state_from` adds a branch to it rather than a select of both updates.  The
    evaluator is an argument of the program and takes no part in its branches, so a toy
    one stands in for the arm's (tracing the arm's gradient passes took 13 s): tests/test_refine.py's."""
    evaluate = jax.tree_util.Partial(toy)                  # a pytree, as the sweep's evaluators are
    lower, upper = jnp.asarray(LOWER), jnp.asarray(UPPER)
    hybrid = HybridConfig(refine_every=2, refine_steps=1, extreme_steps=1)

    def branches(options):
        states = jax.eval_shape(jax.vmap(lambda key: optim.init(key, evaluate, lower, upper, algorithm="moead",
                                                                population=6, options=options)),
                                jax.random.split(jax.random.PRNGKey(0), 2))             # traced, not run
        chunk = sweep._chunk_program(method, 2, hybrid, ())
        return str(jax.make_jaxpr(chunk)(states, jnp.int32(0), evaluate, lower, upper, options)).count("cond[")

    assert branches(optim.make_options("moead", steady_state_from=1)) > branches(optim.make_options("moead"))


def test_rerun_of_a_finished_sweep_keeps_results_and_other_config_is_refused(tiny_sweep, capsys):
    before = fronts(tiny_sweep)
    assert sweep.main(TINY + ["--methods", "direct,two_layer", "--out", str(tiny_sweep)]) == 0
    after = fronts(tiny_sweep)
    assert before.keys() == after.keys() and all(np.array_equal(before[k], after[k]) for k in before)
    code, err = run_main(TINY + ["--methods", "direct", "--out", str(tiny_sweep)], capsys)
    assert code == 2 and "another configuration" in err


def test_a_folder_from_an_older_ur5jax_is_refused_with_the_missing_setting(tiny_sweep, tmp_path, capsys):
    """A config.json without a setting added since (here hybrid.extreme_step_size) is one
    line naming it, exit 2, and the folder is left as it was."""
    out = tmp_path / "older"
    out.mkdir()
    old = json.loads((tiny_sweep / "config.json").read_text())
    del old["hybrid"]["extreme_step_size"]
    (out / "config.json").write_text(json.dumps(old))
    code, err = run_main(TINY + ["--methods", "direct,two_layer", "--out", str(out)], capsys)
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1
    assert "written by an older ur5jax (it has no setting hybrid.extreme_step_size)" in lines[0]
    assert sorted(p.name for p in out.iterdir()) == ["config.json"]
    # an optimiser option the first run did not set is another configuration, not an older ur5jax
    code, err = run_main(TINY + ["--methods", "direct,two_layer", "--options", '{"update": "batched"}',
                                 "--out", str(tiny_sweep)], capsys)
    assert code == 2 and "another configuration" in err


def test_resume_refuses_changed_scene_contents(tiny_sweep, tmp_path, capsys):
    out = tmp_path / "copy"
    out.mkdir()
    (out / "config.json").write_text((tiny_sweep / "config.json").read_text())
    stamp = json.loads((tiny_sweep / "fingerprint.json").read_text())
    stamp["scenes"]["thesis"]["obstacles"][0]["spheres"][0][3] += 0.01  # as if the TOML had been edited
    (out / "fingerprint.json").write_text(json.dumps(stamp))
    code, err = run_main(TINY + ["--methods", "direct,two_layer", "--out", str(out)], capsys)
    assert code == 2 and "other scene contents" in err


@pytest.mark.parametrize("damaged", ["config.json", "fingerprint.json"])
def test_damaged_stamp_is_one_line_and_touches_nothing(tiny_sweep, tmp_path, capsys, damaged):
    """A config.json or fingerprint.json cut short (a disk filled up, a hand edit) is one line
    naming the file, exit status 2, and the folder is left as it was."""
    out = tmp_path / "copy"
    out.mkdir()
    for name in ("config.json", "fingerprint.json"):
        (out / name).write_text((tiny_sweep / name).read_text())
    text = (out / damaged).read_text()
    (out / damaged).write_text(text[: len(text) // 2])
    before = files_of(out)
    code, err = run_main(TINY + ["--methods", "direct,two_layer", "--out", str(out)], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert f"{out / damaged} cannot be read (JSONDecodeError" in lines[0] and "--fresh" in lines[0]
    assert files_of(out) == before


def without_timings(data):
    """`data` less every field whose name ends in _s (wall_s, compile_s, planner_s)."""
    if isinstance(data, dict):
        return {k: without_timings(v) for k, v in data.items() if not k.endswith("_s")}
    if isinstance(data, list):
        return [without_timings(v) for v in data]
    return data


def assert_same_outputs(out: Path, reference: Path):
    """summary.json (every field but the timings), fronts.csv and every array of every saved
    path are the same in both folders."""
    summary = without_timings(json.loads((out / "summary.json").read_text()))
    assert summary == without_timings(json.loads((reference / "summary.json").read_text()))
    assert (out / "fronts.csv").read_text() == (reference / "fronts.csv").read_text()
    names = sorted(p.name for p in (reference / "paths").glob("*.npz"))
    assert sorted(p.name for p in (out / "paths").glob("*.npz")) == names and names
    for name in names:
        with np.load(out / "paths" / name) as got, np.load(reference / "paths" / name) as want:
            assert got.files == want.files
            for key in want.files:
                np.testing.assert_array_equal(got[key], want[key], err_msg=f"{name}: {key}")


def wait_until_stopped(pid: int, timeout: float = 10.0):
    """kill(SIGSTOP) returns before the signal is taken: a thread that is running on the other
    core, or inside a write, goes on for a moment and may still touch the checkpoint folder.
    Wait until every thread of `pid` is in the stopped state ('T' in /proc/PID/task/*/stat)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        states = []
        for task in os.listdir(f"/proc/{pid}/task"):
            try:
                with open(f"/proc/{pid}/task/{task}/stat") as f:
                    states.append(f.read().rsplit(")", 1)[1].split()[0])
            except OSError:  # the thread ended meanwhile (ENOENT or ESRCH)
                pass
        if "Z" in states:
            pytest.fail(f"process {pid} ended before it could be stopped")
        if states and all(state in "tT" for state in states):
            return
        time.sleep(0.001)
    pytest.fail(f"process {pid} was sent SIGSTOP but did not stop within {timeout} s")


def stop_during_save(proc: subprocess.Popen, checkpoints: Path, step: int):
    """SIGSTOP `proc` while orbax writes checkpoint `step` into its temporary folder in
    `checkpoints`.  The folder is looked for again once the process is stopped, so it is
    sure to be there when the caller kills it."""
    unfinished = f"{step}{results.ORBAX_TMP_SUFFIX}"

    def saving():
        return checkpoints.is_dir() and any(name.startswith(unfinished) for name in os.listdir(checkpoints))

    while proc.poll() is None:
        if saving():
            proc.send_signal(signal.SIGSTOP)
            wait_until_stopped(proc.pid)
            if saving():
                return
            proc.send_signal(signal.SIGCONT)
        time.sleep(0.001)
    pytest.fail(f"the sweep ended (status {proc.returncode}) before this poll saw its save of checkpoint {step}")


def files_of(folder: Path) -> dict:
    return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


def test_kill_during_a_save_then_resume_equals_clean_run(tiny_sweep, tmp_path, capsys):
    """A real sweep, killed (-9) while orbax writes two_layer's checkpoint at generation 6,
    with 2 and 4 on disk.  While it is stopped, a second sweep on the same --out is refused.
    Then checkpoint 4's data files are truncated and the finished group's result.json is
    cut in half; the same command again reports each of the three in one line, takes over
    the dead process's lock, and writes what the uninterrupted sweep wrote."""
    out = tmp_path / "killed"
    args = TINY + ["--methods", "direct,two_layer", "--out", str(out)]
    checkpoints = out / "groups" / "two_layer-thesis" / "checkpoints"
    with open(tmp_path / "killed.err", "w") as log:
        proc = subprocess.Popen([sys.executable, "-c", SWEEP_SCRIPT, *args], env=host_devices_env(1), cwd=ROOT,
                                stdout=subprocess.DEVNULL, stderr=log)
    try:
        stop_during_save(proc, checkpoints, 6)
        finished = sorted(n for n in os.listdir(checkpoints) if n.isdigit())
        assert finished == ["2", "4"]  # the two newest are kept
        before = files_of(out)
        code, err = run_main(args, capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert f"another sweep is writing to {out}: process {proc.pid} on host {socket.gethostname()}" in err
        assert files_of(out) == before  # the refused sweep wrote nothing
    finally:
        proc.kill()
        proc.wait()
    for data in (checkpoints / "4").rglob("d/*"):
        data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    result = out / "groups" / "direct-thesis" / "result.json"
    result.write_text(result.read_text()[: result.stat().st_size // 2])

    code, err = run_main(args, capsys)
    assert code == 0, err[-2000:]
    warnings = [line for line in err.splitlines() if "ur5jax.sweep: warning:" in line]
    assert len(warnings) == 3, warnings
    assert "direct on thesis: groups/direct-thesis/result.json cannot be read (JSONDecodeError" in warnings[0]
    assert "two_layer on thesis: the checkpoint at generation 6 was left unfinished by an interrupted save" in warnings[1]
    assert "two_layer on thesis: the checkpoint at generation 4 cannot be read (ValueError: default/d/" in warnings[2]
    assert "Traceback" not in err
    assert not (out / results.LOCK_NAME).exists()
    assert_same_outputs(out, tiny_sweep)


def tree_at(generation: float) -> dict:
    """A small tree shaped like a group's checkpoint, every number `generation`."""
    return {"state": {"x": np.full((1, 6, 14), generation)}, "history": {"hypervolume": np.full((1, 6), generation)},
            "spent": np.full(2, generation)}


def test_newest_readable_skips_changed_checkpoints_down_to_generation_zero(tmp_path):
    """One flipped byte (which orbax would read without noticing) makes checkpoint 4
    unreadable: 2 is restored.  With 2 damaged as well the group starts at generation 0.
    Each skipped checkpoint is one line and is deleted; so is an unfinished save's folder."""
    checkpoints = results.Checkpointer(tmp_path / "checkpoints")
    for step in (2, 4):
        checkpoints.save(step, tree_at(step))
    checkpoints.close()
    unfinished = tmp_path / "checkpoints" / f"6{results.ORBAX_TMP_SUFFIX}"
    (unfinished / "default").mkdir(parents=True)
    checkpoints = results.Checkpointer(tmp_path / "checkpoints")
    assert checkpoints.unfinished == [6] and not unfinished.exists()
    data = sorted((tmp_path / "checkpoints" / "4").rglob("d/*"))[-1]
    flipped = bytearray(data.read_bytes())
    flipped[-1] ^= 1
    data.write_bytes(bytes(flipped))
    said = []
    done, restored = sweep.newest_readable(checkpoints, tree_at(0), said.append)
    assert done == 2 and float(restored["state"]["x"].mean()) == 2 and float(restored["spent"][0]) == 2
    assert said.pop(0) == "the checkpoint at generation 6 was left unfinished by an interrupted save; skipped"
    assert said == [f"the checkpoint at generation 4 cannot be read (ValueError: {data.relative_to(tmp_path / 'checkpoints' / '4')} "
                    "differs from what was saved); skipped"]
    assert checkpoints.steps() == [2]
    (tmp_path / "checkpoints" / "2" / "default" / "_METADATA").unlink()
    done, restored = sweep.newest_readable(checkpoints, tree_at(0), said.append)
    assert done == 0 and float(restored["spent"][0]) == 0
    assert said[-1] == "the checkpoint at generation 2 cannot be read (ValueError: default/_METADATA is missing); skipped"
    assert checkpoints.steps() == []
    checkpoints.close()


def test_lock_refuses_a_second_holder_and_takes_over_a_dead_ones(tmp_path, capsys):
    first = results.FolderLock(tmp_path)
    with pytest.raises(results.FolderLocked) as refused:
        results.FolderLock(tmp_path)
    assert refused.value.holder["pid"] == os.getpid() and refused.value.holder["host"] == socket.gethostname()
    code, err = run_main(TINY + ["--methods", "direct", "--out", str(tmp_path)], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"another sweep is writing to {tmp_path}: process {os.getpid()} on host {socket.gethostname()}" in err
    assert [p.name for p in tmp_path.iterdir()] == [results.LOCK_NAME]
    first.release()
    assert not (tmp_path / results.LOCK_NAME).exists()
    # what a killed sweep leaves: the file with its name in it, and no flock on it
    (tmp_path / results.LOCK_NAME).write_text(json.dumps({"pid": 999999999, "host": "gone", "started": "then"}))
    second = results.FolderLock(tmp_path)
    assert results.lock_holder(tmp_path)["pid"] == os.getpid()
    (tmp_path / results.LOCK_NAME).unlink()  # someone removed it by hand, and another sweep started
    third = results.FolderLock(tmp_path)
    second.release()
    assert (tmp_path / results.LOCK_NAME).exists()  # the third's, left alone
    third.release()
    third.release()  # a second release does nothing
    assert not (tmp_path / results.LOCK_NAME).exists()


def test_lock_is_held_through_fresh_and_released_when_the_sweep_fails(tmp_path, capsys, monkeypatch):
    """A bad input found after the lock (no HRRT path) leaves no folder behind; a sweep
    that fails keeps its lock through --fresh, which deletes everything else, and releases
    it when it fails."""
    out = tmp_path / "failing"

    def no_path(*args, **kwargs):
        raise sweep.HRRTError("no tree reached the goal")

    monkeypatch.setattr(sweep, "hrrt_plan", no_path)
    code, err = run_main(TINY + ["--methods", "two_layer", "--out", str(out)], capsys)
    assert code == 2 and "no tree reached the goal" in err and not out.exists()

    seen = []

    def interrupted(prep, *args):
        seen.append((results.lock_holder(prep.out), sorted(p.name for p in prep.out.iterdir())))
        raise KeyboardInterrupt("simulated Ctrl-C")

    monkeypatch.setattr(sweep, "run_group", interrupted)
    for extra in ([], ["--fresh"]):
        with pytest.raises(KeyboardInterrupt):
            sweep.main(TINY + ["--methods", "direct", "--out", str(out)] + extra)
        assert not (out / results.LOCK_NAME).exists()
        (out / "paths").mkdir(exist_ok=True)  # as if the sweep had written some, for --fresh to delete
    assert seen[0][0]["pid"] == os.getpid() and seen[1][0]["pid"] == os.getpid()
    assert seen[1][1] == [".lock", "config.json", "fingerprint.json"]


def test_a_folder_that_cannot_be_locked_is_used_after_a_warning(tmp_path, capsys, monkeypatch):
    def no_locks(fd, operation):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(results.fcntl, "flock", no_locks)
    prep = sweep.prepare(TINY + ["--methods", "direct", "--out", str(tmp_path / "unlocked")])
    assert prep.lock is None
    err = capsys.readouterr().err.strip()
    assert err.startswith("ur5jax.sweep: warning: cannot lock") and "No locks available" in err
    assert len(err.splitlines()) == 1


def test_pad_scenes_gives_every_scene_the_largest_sphere_count(tmp_path):
    """--pad_scenes true pads the thesis scene (5 spheres) to random:1's 12; without it the
    scenes keep their own counts; the saved configuration says which."""
    shapes = {}
    for flag in ("false", "true"):
        prep = sweep.prepare(TINY + ["--methods", "direct", "--scenes", "thesis,random:1", "--pad_scenes", flag,
                                     "--out", str(tmp_path / flag)])
        shapes[flag] = {name: scene.centres.shape[0] for name, scene in prep.scenes.items()}
        assert prep.config.pad_scenes == (flag == "true")
        assert prep.scenes["thesis"].n_spheres == 5
    assert shapes == {"false": {"thesis": 5, "random1": 12}, "true": {"thesis": 12, "random1": 12}}


@pytest.mark.slow  # 30 s; the default run shards seeds over host devices, 2 in each of two processes,
# through test_two_processes_share_the_seeds, against the same single-device run
def test_seeds_shard_over_four_host_devices(tiny_sweep, tmp_path):
    """XLA_FLAGS gives 4 CPU devices: 4 seeds run one per device, and seed 0 matches the
    single-device run of the same configuration."""
    out = tmp_path / "sharded"
    args = TINY + ["--methods", "direct", "--seeds", "0,1,2,3", "--out", str(out)]
    done = subprocess.run([sys.executable, "-c", SWEEP_SCRIPT, *args], env=host_devices_env(4), cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["devices"]) == 4 and all(r["devices"] == 4 for r in summary["runs"])
    sharded, single = fronts(out), fronts(tiny_sweep)
    assert len(sharded) == 4
    np.testing.assert_allclose(sharded[("direct", "thesis", 0)], single[("direct", "thesis", 0)], rtol=1e-6)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _two_processes(args, logs: Path):
    """Run the sweep as 2 processes of 2 host devices each; [(returncode, stderr, stdout)].
    The logs go to files, not pipes: a full pipe would stall one process at a barrier."""
    args = args + ["--distributed", "--coordinator", f"localhost:{_free_port()}", "--num-processes", "2"]
    logs.mkdir()
    procs = []
    for i in range(2):
        with open(logs / f"process{i}.err", "w") as err, open(logs / f"process{i}.out", "w") as out:
            procs.append(subprocess.Popen([sys.executable, "-c", SWEEP_SCRIPT, *args, "--process-id", str(i)],
                                          env=host_devices_env(2), cwd=ROOT, stdout=out, stderr=err))
    try:
        codes = [p.wait(timeout=600) for p in procs]
    finally:
        for p in procs:
            p.kill()
    return [(code, (logs / f"process{i}.err").read_text(), (logs / f"process{i}.out").read_text())
            for i, code in enumerate(codes)]


def test_two_processes_share_the_seeds(tiny_sweep, tmp_path):
    """--distributed with 2 processes of 2 host devices each: the 4 seeds run one per
    device of both processes, process 0 alone writes, and seed 0 matches the single-device
    run of the same configuration."""
    out = tmp_path / "two_processes"
    done = _two_processes(TINY + ["--methods", "direct", "--seeds", "0,1,2,3", "--out", str(out)], tmp_path / "logs")
    for code, err, _ in done:
        assert code == 0, err[-2000:]
    assert "runs written" in done[0][2] and "runs written" not in done[1][2]  # on stdout, process 0 only
    summary = json.loads((out / "summary.json").read_text())
    assert summary["processes"] == 2 and len(summary["devices"]) == 4
    assert all(r["devices"] == 4 for r in summary["runs"])
    sharded, single = fronts(out), fronts(tiny_sweep)
    assert len(sharded) == 4
    np.testing.assert_allclose(sharded[("direct", "thesis", 0)], single[("direct", "thesis", 0)], rtol=1e-6)


@pytest.mark.slow  # 10-15 s; the default run has the lock in two processes through test_two_processes_share_the_seeds
def test_two_processes_stop_together_on_a_folder_another_sweep_holds(tmp_path):
    """Process 0 alone takes the lock; both processes stop with the same line."""
    out = tmp_path / "locked"
    out.mkdir()
    lock = results.FolderLock(out)
    try:
        done = _two_processes(TINY + ["--methods", "direct", "--seeds", "0,1,2,3", "--out", str(out)], tmp_path / "logs")
    finally:
        lock.release()
    for code, err in done:
        assert code == 2 and f"another sweep is writing to {out}: process {os.getpid()} on host" in err, err[-2000:]
    assert list(out.iterdir()) == []


def test_two_processes_refuse_seeds_that_do_not_divide(tmp_path):
    out = tmp_path / "three_seeds"
    done = _two_processes(TINY + ["--methods", "direct", "--seeds", "0,1,2", "--out", str(out)], tmp_path / "logs")
    for code, err, _ in done:
        assert code == 2 and "3 seeds do not divide over the 4 devices" in err, err[-2000:]
    assert not out.exists()


def test_process_options_need_distributed(capsys, tmp_path):
    code, err = run_main(TINY + ["--coordinator", "localhost:1", "--out", str(tmp_path / "x")], capsys)
    assert code == 2 and "need --distributed" in err and not (tmp_path / "x").exists()


def test_compile_cache_flag_sets_jax_persistent_cache(monkeypatch, tmp_path):
    """--compile-cache DIR points JAX's persistent cache there, 'off' leaves JAX alone,
    and no flag keeps a folder JAX already has (JAX_COMPILATION_CACHE_DIR) or else uses
    ~/.cache/ur5jax/jax."""
    from ur5jax import sweep as sweep_module
    assert sweep_module.compile_cache_folder("off", "/elsewhere") is None
    assert sweep_module.compile_cache_folder(str(tmp_path), "/elsewhere") == str(tmp_path)
    assert sweep_module.compile_cache_folder(None, "/elsewhere") == "/elsewhere"
    assert sweep_module.compile_cache_folder(None, None) == str(sweep_module.DEFAULT_COMPILE_CACHE)
    calls = []
    monkeypatch.setattr(sweep_module.jax.config, "update", lambda name, value: calls.append((name, value)))
    sweep_module.use_compile_cache("off")
    assert calls == []
    sweep_module.use_compile_cache(str(tmp_path))
    assert ("jax_compilation_cache_dir", str(tmp_path)) in calls
