"""Sweep scaling over devices: one sweep per device count, each in a fresh process.

    python -m benchmarks.scaling [--devices 1,2,4,8] [--preset large] [--generations 200]
                                 [--seeds S] [--out runs/scaling] [-- extra sweep overrides]

Each count n runs `python -m ur5jax.sweep --preset PRESET --generations G --seeds
0,...,S-1` in a subprocess that sees n devices: on GPU the first n of
CUDA_VISIBLE_DEVICES, on CPU n host devices
(XLA_FLAGS=--xla_force_host_platform_device_count=n, which only tests the sharding: host
devices share the same cores).  The sweep shards each group's seeds over its devices
(ur5jax/sweep.py, jax.sharding) only when the device count divides the seed count, so
every count must divide S.  By default S is the preset's seed count (8 for `large`, 1
for `quick`) rounded up to a multiple of every count: `--preset quick --devices 1,2`
runs 2 seeds.

Printed per count: the sweep's wall time (interpreter start-up and figures included),
its compile and HRRT times, the path evaluations per second on the wall time and on the
time outside compilation and HRRT planning (which do not shard), and the efficiency
(wall rate / n) / (wall rate on 1 device).  Issue target: >= 85% at 4 GPUs.  A count
whose sweep did not shard over all its devices stops the benchmark.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from benchmarks.common import OneLineParser, print_table
from ur5jax import config as config_lib


def _probe() -> tuple[str, int]:
    """(platform, device count) of a fresh process: the parent never starts a backend, so
    it holds no GPU memory the sweeps need."""
    code = "import jax; print(jax.default_backend(), jax.device_count())"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.split()
    return out[0], int(out[1])


def _environment(platform: str, n: int) -> dict:
    env = dict(os.environ)
    if platform == "gpu":
        visible = env.get("CUDA_VISIBLE_DEVICES")
        ids = visible.split(",") if visible else [str(i) for i in range(n)]
        env["CUDA_VISIBLE_DEVICES"] = ",".join(ids[:n])
    else:
        flags = env.get("XLA_FLAGS", "")
        env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
    return env


def seed_count(preset: str, counts: list[int], requested: int | None) -> int:
    """The number of seeds every sweep runs: `requested`, or the preset's seed count rounded
    up to a multiple of every device count.  Raises ValueError when a count does not divide it."""
    multiple = math.lcm(*counts)
    seeds = requested if requested is not None else -(-len(config_lib.PRESETS[preset]().seeds) // multiple) * multiple
    if seeds < 1 or seeds % multiple:
        raise ValueError(f"--seeds {seeds} does not divide over {','.join(map(str, counts))} devices; "
                         f"give a multiple of {multiple}")
    return seeds


def sweep_command(n: int, seeds: int, args, extra: list[str]) -> tuple[list[str], Path]:
    """(command line, output folder) of the sweep on n devices."""
    out = Path(args.out) / f"devices_{n}"
    command = [sys.executable, "-m", "ur5jax.sweep", "--preset", args.preset, "--out", str(out), "--fresh",
               "--generations", str(args.generations), "--seeds", ",".join(map(str, range(seeds))), *extra]
    return command, out


def run_one(n: int, seeds: int, platform: str, args, extra: list[str]) -> dict:
    """One sweep on n devices; its wall time and the totals of its summary.json."""
    command, out = sweep_command(n, seeds, args, extra)
    start = time.perf_counter()
    subprocess.run(command, check=True, env=_environment(platform, n), stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    summary = json.loads((out / "summary.json").read_text())
    runs = summary["runs"]
    if any(r["devices"] != n for r in runs):
        raise SystemExit(f"benchmarks.scaling: the sweep on {n} devices did not shard over all of them "
                         "(the seed count must be a multiple of every device count)")
    groups = {(r["method"], r["scene"]): r for r in runs}  # compile and planner time are per group
    return {
        "devices": n,
        "wall_s": wall,
        "compile_s": sum(r["compile_s"] for r in groups.values()),
        "planner_s": sum(h["wall_s"] for h in summary["hrrt"].values()),
        "evaluations": sum(r["evaluations"] for r in runs),
    }


def main() -> None:
    parser = OneLineParser("benchmarks.scaling", description=__doc__.splitlines()[0])
    parser.add_argument("--devices", default="", help="comma-separated counts (default 1, 2, 4, ... up to all)")
    parser.add_argument("--preset", default="large")
    parser.add_argument("--generations", type=int, default=200)
    parser.add_argument("--seeds", type=int, help="seeds per sweep (default: the preset's, rounded up to a multiple "
                        "of every device count)")
    parser.add_argument("--out", default="runs/scaling")
    args, extra = parser.parse_known_args()
    extra = [e for e in extra if e != "--"]

    platform, available = _probe()
    counts = [int(v) for v in args.devices.split(",")] if args.devices else \
        [2**k for k in range(available.bit_length()) if 2**k <= available]
    if platform == "gpu" and max(counts) > available:
        parser.error(f"asked for {max(counts)} devices, {available} GPUs are visible")
    if args.preset not in config_lib.PRESETS:
        parser.error(f"unknown preset {args.preset!r}; choose one of {', '.join(config_lib.PRESETS)}")
    try:
        seeds = seed_count(args.preset, counts, args.seeds)
    except ValueError as err:
        parser.error(str(err))

    measured = [run_one(n, seeds, platform, args, extra) for n in counts]
    base = next((m for m in measured if m["devices"] == 1), measured[0])
    base_rate = base["evaluations"] / base["wall_s"] / base["devices"]
    rows = []
    for m in measured:
        rate = m["evaluations"] / m["wall_s"]
        busy = m["evaluations"] / max(m["wall_s"] - m["compile_s"] - m["planner_s"], 1e-9)
        rows.append([m["devices"], m["wall_s"], m["compile_s"], m["planner_s"], m["evaluations"], rate, busy,
                     rate / m["devices"] / base_rate])
    print_table(
        f"sweep scaling, preset {args.preset}, {seeds} seeds, {args.generations} generations, {platform}",
        ["devices", "wall_s", "compile_s", "hrrt_s", "evaluations", "paths/s", "paths/s outside compile+hrrt",
         f"efficiency vs {base['devices']}"],
        rows,
    )


if __name__ == "__main__":
    main()
