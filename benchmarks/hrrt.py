"""Heuristic RRT throughput: T trees on one scene grown, shortcut and resampled in one call.

    python -m benchmarks.hrrt [--scene thesis] [--trees 100] [--seed 0] [--dtype float32]
                                [--step 0.2] [--resolution 0.025] [--max-nodes 1024] ...

Compilation is timed apart (lower().compile()); the run time is the best of --repeats calls
of the compiled function with fresh keys.  Reports the success rate and the joint-space
path lengths (rad) before and after shortcutting (SPEC.md section 8, thesis Table 6-2).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

import ur5jax
from benchmarks.common import device_name, print_table
from ur5jax import hrrt
from ur5jax.scene import get_scene


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="thesis")
    parser.add_argument("--trees", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--waypoints", type=int, default=27)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    defaults = hrrt.HRRTConfig()
    numeric = {"float": float, "int": int}  # HRRTConfig's annotations are strings
    for field in dataclasses.fields(defaults):
        if field.type in numeric:
            parser.add_argument(
                "--" + field.name.replace("_", "-"), type=numeric[field.type], default=getattr(defaults, field.name)
            )
    args = parser.parse_args()
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    overrides = {f.name: getattr(args, f.name) for f in dataclasses.fields(defaults) if hasattr(args, f.name)}
    config = dataclasses.replace(defaults, **overrides)

    robot = ur5jax.load_robot(dtype=jnp.dtype(args.dtype))
    scene = get_scene(robot, args.scene)
    keys = jax.random.split(jax.random.key(args.seed), args.trees)
    start = time.perf_counter()
    compiled = hrrt.plan_batch.lower(robot, scene, keys, config, args.waypoints).compile()
    compile_s = time.perf_counter() - start
    run_s = float("inf")
    for repeat in range(args.repeats):
        keys = jax.random.split(jax.random.key(args.seed + repeat), args.trees)
        start = time.perf_counter()
        plans = jax.block_until_ready(compiled(robot, scene, keys))
        run_s = min(run_s, time.perf_counter() - start)

    plans = jax.device_get(plans)  # the last repeat's trees
    success = np.asarray(plans.trees.success)
    reasons = np.bincount(np.asarray(plans.trees.reason), minlength=len(hrrt.Reason))
    raw, short = np.asarray(plans.raw.length)[success], np.asarray(plans.shortened.length)[success]
    stat = lambda v, f: float(f(v)) if v.size else float("nan")
    print(f"config: {config}")
    print_table(
        f"HRRT, scene {scene.name}, {args.trees} trees in one call, {args.dtype}, device {device_name()}",
        ["trees", "compile_s", "run_s", "success", "buffer full", "iteration cap", "iterations max",
         "raw mean", "raw min", "short mean", "short min", "nodes short mean"],
        [[args.trees, compile_s, run_s, float(success.mean()), int(reasons[hrrt.Reason.BUFFER_FULL]),
          int(reasons[hrrt.Reason.ITERATION_CAP]), int(np.max(plans.trees.iterations)),
          stat(raw, np.mean), stat(raw, np.min), stat(short, np.mean), stat(short, np.min),
          stat(np.asarray(plans.shortened.n_points)[success], np.mean)]],
    )
    print("lengths: joint-space arc length in rad; raw = as grown, short = after shortcutting")


if __name__ == "__main__":
    main()
