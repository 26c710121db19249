"""Inverse-dynamics throughput: rnea vs mjx.inverse vs MuJoCo C mj_inverse in a Python loop.

    python -m benchmarks.dynamics [--batch 100000] [--dtype float32]

All three run on the same random states in one process; compile time is reported apart.
The JAX backends are compiled twice: with XLA's default options and with ur5jax's
(ur5jax/compiler.py, what the library uses).  The ratio column is calls/s relative to mjx
compiled with the same options (SPEC.md section 4; issue target: rnea >= 20x mjx at batch
1e5 on a 2-core CPU).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import ur5jax
from benchmarks.common import device_name, print_table, time_compiled
from ur5jax import compiler


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=100_000)
    parser.add_argument("--c-loop", type=int, default=20_000, help="states for the MuJoCo C loop")
    parser.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    args = parser.parse_args()
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    dtype = jnp.dtype(args.dtype)

    robot = ur5jax.load_robot(dtype=dtype)
    rng = np.random.default_rng(0)
    states = [jnp.asarray(rng.uniform(-3, 3, (args.batch, 6)), dtype) for _ in range(3)]

    rows = []
    for label, options in (("XLA defaults", {}), ("ur5jax options", compiler.options())):
        timed = {}
        for backend in ("mjx", "rnea"):
            fn = lambda q, qd, qdd, b=backend: ur5jax.inverse_dynamics(robot, q, qd, qdd, backend=b)
            timed[backend] = time_compiled(fn, *states, compiler_options=options)
        for backend, (compile_s, run_s) in timed.items():
            ratio = timed["mjx"][1] / run_s
            rows.append([f"{backend} (jit+vmap, {label})", args.batch, compile_s, run_s, args.batch / run_s, ratio])

    model, data = robot.mj_model, mujoco.MjData(robot.mj_model)
    host = [np.asarray(s[: args.c_loop], np.float64) for s in states]
    start = time.perf_counter()
    for k in range(args.c_loop):
        data.qpos[:], data.qvel[:], data.qacc[:] = host[0][k], host[1][k], host[2][k]
        mujoco.mj_inverse(model, data)
    run_s = time.perf_counter() - start
    rows.append(["MuJoCo C mj_inverse (Python loop, float64)", args.c_loop, 0.0, run_s, args.c_loop / run_s, "-"])
    print_table(
        f"inverse dynamics, {args.dtype}, device {device_name()}",
        ["backend", "states", "compile_s", "run_s", "calls/s", "x mjx (same options)"],
        rows,
    )


if __name__ == "__main__":
    main()
