"""Timing helpers shared by the benchmark scripts: compile apart from execution."""

from __future__ import annotations

import argparse
import time

import jax


def time_compiled(fn, *args, repeats: int = 3, compiler_options=None):
    """(compile_s, best run_s) of jax.jit(fn, compiler_options=...)(*args); compile timed
    through lower().compile()."""
    start = time.perf_counter()
    compiled = jax.jit(fn, compiler_options=compiler_options).lower(*args).compile()
    compile_s = time.perf_counter() - start
    jax.block_until_ready(compiled(*args))  # warm-up
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        best = min(best, time.perf_counter() - start)
    return compile_s, best


def device_name() -> str:
    dev = jax.devices()[0]
    return f"{dev.platform}:{getattr(dev, 'device_kind', '')}"


def precision() -> str:
    """"float64" where jax_enable_x64 is on, else "float32"."""
    return "float64" if jax.config.jax_enable_x64 else "float32"


def print_table(title: str, header: list[str], rows: list[list]) -> None:
    cells = [header] + [[f"{c:.3g}" if isinstance(c, float) else str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    print(f"\n{title}")
    for k, row in enumerate(cells):
        print("| " + " | ".join(c.ljust(w) for c, w in zip(row, widths)) + " |")
        if k == 0:
            print("|" + "|".join("-" * (w + 2) for w in widths) + "|")


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line (`name: error: ...`) and exit status 2, like the
    sweep's bad input."""

    def __init__(self, name: str, **kwargs):
        super().__init__(prog=name, **kwargs)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")
