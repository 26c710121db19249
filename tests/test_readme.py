"""What a new user meets: README.md's examples run as printed, and the terminal stays quiet.

The code is parsed out of README.md itself, so an edit there that breaks an example
fails here.  The sweep examples run in the order printed, from one clean folder, with
the sizes of tests/test_sweep.py appended (the later value of a key wins), so each
example's own keys, seeds and --out are what runs.
"""

import argparse
import logging
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks import scaling
from tests.conftest import user_environment
from tests.test_sweep import ROOT, TINY
from ur5jax import results, sweep

README = (ROOT / "README.md").read_text()


def code_blocks(language: str) -> list[tuple[str, str]]:
    """(heading of the section, text) of every fenced block of `language` in README.md."""
    blocks, heading = [], ""
    for part in re.split(r"(^```[^\n]*\n.*?^```$)", README, flags=re.S | re.M):
        if part.startswith("```"):
            first, _, body = part.partition("\n")
            if first[3:].strip() == language:
                blocks.append((heading, body.rsplit("```", 1)[0]))
        else:
            headings = re.findall(r"^#+ (.+)$", part, flags=re.M)
            heading = headings[-1] if headings else heading
    return blocks


def commands(module: str) -> list[list[str]]:
    """The argument lists of every `python -m MODULE ...` in README.md's bash blocks, in
    order; `\\` continuations joined, `A && B` split, comments and VAR=value prefixes dropped."""
    found = []
    for _, text in code_blocks("bash"):
        for line in text.replace("\\\n", " ").splitlines():
            for part in line.split("&&"):
                tokens = shlex.split(part, comments=True)
                if module in tokens and tokens[tokens.index(module) - 1] == "-m":
                    found.append(tokens[tokens.index(module) + 1:])
    return found


def test_library_snippet_prints_a_front():
    """The "Library use" snippet, run as printed in a fresh interpreter (float32 and XLA's
    default level, as a user gets it), prints a non-empty front and a positive hypervolume."""
    (snippet,) = [text for heading, text in code_blocks("python") if heading == "Library use"]
    code = snippet + "\nprint(len(result.front))\n"
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env=user_environment())
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.strip().splitlines()
    assert int(lines[-1]) > 0  # front points
    assert float(lines[-2]) > 0  # the snippet's hypervolume


def test_refine_snippet_makes_both_paths_feasible():
    """The snippet of "The hybrid method", run as printed (float32): both straight lines
    start in collision and `ur5jax.refine` brings both back feasible, as the text says."""
    (snippet,) = [text for heading, text in code_blocks("python") if heading == "The hybrid method"]
    code = snippet + (
        "\nf, cv = method.evaluate(out.x)"   # the kept points again: their f and cv are what came back
        "\nprint(float(jnp.min(method.evaluate(x)[1])), float(jnp.max(out.cv)), bool(jnp.all(out.improved)),"
        " float(jnp.max(cv)), float(jnp.max(jnp.abs(f / out.f - 1))))\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    before, after, improved, again, f_error = done.stdout.strip().splitlines()[-1].split()
    assert float(before) > 0 and float(after) == 0.0 and improved == "True"
    assert float(again) < 1e-6 and float(f_error) < 1e-5    # to float32 rounding: another program evaluates


def _sweep_examples() -> list[list[str]]:
    examples = [args for args in commands("ur5jax.sweep") if "--distributed" not in args]  # test_sweep.py runs those
    assert examples[0] == [], "the set-up command (the default sweep) comes first"
    return examples


def _run_in_order(examples, smaller, tmp_path, monkeypatch, capsys):
    """Run each sweep example in `tmp_path` with the overrides `smaller` appended; each
    must succeed, say where it wrote on stdout, and write a folder of its own."""
    monkeypatch.chdir(tmp_path)
    folders = []
    for args in examples:
        assert sweep.main(args + smaller) == 0, args
        out = Path(args[args.index("--out") + 1]) if "--out" in args else Path("runs/quick")
        assert (out / "summary.json").is_file(), args
        assert f"runs written to {out}" in capsys.readouterr().out, args
        folders.append(out)
    assert len(set(folders)) == len(folders), "two examples share a folder"


def test_sweep_examples_run_in_order(tmp_path, monkeypatch, capsys):
    """The set-up command and the one-scene examples of "The sweep", in order, one method
    each (compilation dominates; the `--out` of each is what is checked): none is refused
    for another configuration in its folder."""
    examples = [args for args in _sweep_examples() if "--scenes" not in args and "large" not in args]
    assert len(examples) >= 4
    _run_in_order(examples, TINY + ["--methods", "direct"], tmp_path, monkeypatch, capsys)


@pytest.mark.slow
def test_every_sweep_example_runs_in_order(tmp_path, monkeypatch, capsys):
    """Every sweep example of README.md with all its methods, the several-scene and
    `large` ones included."""
    _run_in_order(_sweep_examples(), TINY, tmp_path, monkeypatch, capsys)


@pytest.mark.slow
def test_cpu_scaling_example_shards(tmp_path):
    """README's CPU command of benchmarks.scaling finishes, each sweep sharded over its
    host devices (the benchmark stops otherwise), at TINY size."""
    (args,) = [a for a in commands("benchmarks.scaling") if "quick" in a]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    done = subprocess.run([sys.executable, "-m", "benchmarks.scaling", *args, "--", *TINY, "--methods", "direct"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "2 seeds" in done.stdout
    rows = [line for line in done.stdout.splitlines() if re.match(r"\| [12] ", line)]
    assert len(rows) == 2


def test_scaling_seed_count_divides_over_every_device_count():
    assert scaling.seed_count("quick", [1, 2], None) == 2  # the preset's 1 seed, rounded up
    assert scaling.seed_count("large", [1, 2, 4, 8], None) == 8
    assert scaling.seed_count("quick", [1, 2, 4], 8) == 8
    with pytest.raises(ValueError, match="give a multiple of 4"):
        scaling.seed_count("large", [1, 4], 6)
    args = argparse.Namespace(out="runs/scaling", preset="quick", generations=50)
    command, out = scaling.sweep_command(2, 4, args, ["--methods", "direct"])
    assert command[command.index("--seeds") + 1] == "0,1,2,3"
    assert out == Path("runs/scaling/devices_2") and command[-2:] == ["--methods", "direct"]


def test_mjx_import_prints_nothing_on_stdout():
    """mujoco-mjx prints "Failed to import warp" when the optional warp is absent; the
    import of the mjx backend (dynamics._import_mjx) drops that line."""
    code = "from ur5jax import dynamics; print(dynamics._import_mjx().__name__)"
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout == "mujoco.mjx\n"


def test_resaving_a_step_a_kill_left_unfinished_logs_no_warning(tmp_path, caplog):
    """A sweep killed while orbax saved step 2 leaves 2.orbax-checkpoint-tmp; the resume
    saves step 2 again, and orbax's warning about the leftover stays off the terminal."""
    (tmp_path / "checkpoints" / "2.orbax-checkpoint-tmp").mkdir(parents=True)
    checkpoints = results.Checkpointer(tmp_path / "checkpoints")
    with caplog.at_level(logging.INFO, logger="absl"):
        checkpoints.save(2, {"x": np.arange(3.0)})
    assert checkpoints.steps()[0] == 2
    checkpoints.close()
    assert caplog.records, "orbax logged nothing at all: the check below would be empty"
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING], [r.getMessage() for r in caplog.records]
