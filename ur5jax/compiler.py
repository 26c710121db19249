"""XLA compiler options for ur5jax's jitted functions, and the `jit` that applies them.

On XLA:CPU (jax 0.10.2, this project's 2-core CPU), three defaults of the compiler make
ur5jax's programs 1.3x to 14x slower.  They route every reduction and many elementwise
clusters through YNNPACK / XNNPACK custom fusions, which cannot fuse with their
neighbours.  On top of that, the new MLIR fusion emitters generate slower loops than the
classic emitter for the small-vector arithmetic of the kinematics, the dynamics and the
collision check.  So every intermediate of shape (paths, samples, capsules, spheres, 3)
is written to memory and read back.  Turning the three off (`CPU_OPTIONS`) measured, on
that CPU in float32 (XLA's defaults -> these options):

    path evaluator, thesis scene, P = 1e4, N = 27, K = 8   2.0e3 -> 4.9e3 paths/s
    rnea inverse dynamics, 1e5 states                       1.2e6 -> 1.6e6 states/s
    MJX inverse dynamics, 1e5 states                        2.6e4 -> 3.7e5 states/s
    the default sweep (python -m ur5jax.sweep)              45 s -> 29-36 s

`python -m benchmarks.evaluator` and `python -m benchmarks.dynamics` rerun the first
three in one process each.  The options change only how XLA fuses and emits loops, not the
arithmetic; results agree to rounding.

The options are applied only to the outermost jit of a computation.  A jitted function
called inside another jit is inlined into it and compiled with the outer one's options.
So every entry point of ur5jax (the evaluator, the optimisers' loops, the HRRT, the
batched kinematics and dynamics, the sweep's chunks) is built with `jit` below.
Elsewhere (a GPU, or an XLA that no longer knows an option) the options that do not
apply are dropped.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
from typing import Any, Callable, Iterator

import jax
import jax.numpy as jnp

# DebugOptions fields of XLA:CPU (xla/xla.proto).  An empty fusion type list turns the
# YNNPACK / XNNPACK fusions off.
CPU_OPTIONS: dict[str, Any] = {
    "xla_cpu_experimental_ynn_fusion_type": "",
    "xla_cpu_experimental_xnn_fusion_type": "",
    "xla_cpu_use_fusion_emitters": False,
}


def accepted(candidates: dict[str, Any]) -> dict[str, Any]:
    """The entries of `candidates` that this XLA accepts as compile options.

    Each option is tried on a trivial program: XLA rejects an unknown name
    ("No such compile option"), so an option that a later XLA drops is left out
    instead of failing every compile.
    """
    kept = {}
    for name, value in candidates.items():
        try:
            jax.jit(lambda: 0, compiler_options={name: value}).lower().compile()
        except Exception:  # XLA's INVALID_ARGUMENT for an unknown or mistyped option
            continue
        kept[name] = value
    return kept


@functools.cache
def _options_for(backend: str) -> tuple[tuple[str, Any], ...]:
    return tuple(accepted(CPU_OPTIONS).items()) if backend == "cpu" else ()


# Options `extra_options` adds for the duration of a block, as sorted (name, value) pairs;
# a context variable, so a block in one thread leaves the others' compiles alone.
_EXTRA: contextvars.ContextVar[tuple[tuple[str, Any], ...]] = contextvars.ContextVar("ur5jax_extra_options",
                                                                                      default=())


def _with_extra(extra: tuple[tuple[str, Any], ...]) -> dict[str, Any]:
    return {**dict(_options_for(jax.default_backend())), **dict(extra)}


def options() -> dict[str, Any]:
    """Compile options for the default backend: CPU_OPTIONS (those XLA knows) on CPU, none
    elsewhere, probed once per process; inside `extra_options`, those too."""
    return _with_extra(_EXTRA.get())


@functools.cache
def _accepted_items(items: tuple[tuple[str, Any], ...]) -> tuple[tuple[str, Any], ...]:
    return tuple(sorted(accepted(dict(items)).items()))


@contextlib.contextmanager
def extra_options(**candidates: Any) -> Iterator[dict[str, Any]]:
    """Within the block, ur5jax's entry points (every `jit` below called at the top level)
    compile with `candidates` on top of `options()`, those this XLA accepts (`accepted`);
    blocks nest, the inner value of an option winning.  Yields the options in force.

    An XLA option given here overrides the same one in XLA_FLAGS, which covers the whole
    process (eager operations and plain `jax.jit` included).  tests/conftest.py uses the
    two together: the test session compiles at XLA_FLAGS' --xla_backend_optimization_level=0,
    and the tests that mostly run rather than compile take XLA's default level 3 back here.
    """
    added = dict(_accepted_items(tuple(sorted(candidates.items()))))
    token = _EXTRA.set(tuple(sorted({**dict(_EXTRA.get()), **added}.items())))
    try:
        yield options()
    finally:
        _EXTRA.reset(token)


class _Jit:
    """jax.jit(fun, **kwargs) that adds options() when it is the outermost jit.

    jax refuses compile options on a jit staged into another one (the outer one's
    options apply), so a call with a tracer among its arguments goes to a plain jit, and
    so does a call inside a jit with constant arguments only, which jax reports with a
    ValueError.  Under an eager vmap or grad the call also goes to the plain jit: correct,
    without the options.  The optioned jit is built at the first top-level call: the
    backend is unknown before, and asking for it at import time would start it before a
    user can set XLA_FLAGS or call jax.distributed.initialize.  There is one per set of
    options in force (`extra_options`), each with its own cache of compiled programs.
    `lower`, `trace` and the other attributes of jax.jit's function are forwarded to the
    optioned one.  `fun` is the undecorated function (the benchmarks jit it with XLA's
    defaults for a baseline).
    """

    def __init__(self, fun: Callable, kwargs: dict):
        self.fun = fun
        self._plain = jax.jit(fun, **kwargs)
        self._kwargs = kwargs
        self._tops = {}
        functools.update_wrapper(self, fun, updated=())  # not fun's __dict__: a wrapped _Jit's caches stay its own

    def _get(self):
        tops = self.__dict__.get("_tops")
        if tops is None:  # an instance not made by __init__ (copy, unpickling)
            raise AttributeError("_tops")
        extra = _EXTRA.get()
        top = tops.get(extra)
        if top is None:
            top = tops[extra] = jax.jit(self.fun, compiler_options=_with_extra(extra), **self._kwargs)
        return top

    def __call__(self, *args, **kwargs):
        leaves = jax.tree_util.tree_leaves((args, kwargs))
        if any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):
            return self._plain(*args, **kwargs)
        try:
            return self._get()(*args, **kwargs)
        except ValueError as err:  # staged into an outer jit with constant arguments only
            if "can only be passed to top-level" not in str(err):
                raise
            return self._plain(*args, **kwargs)

    def __getattr__(self, name):
        if name.startswith("__") or name == "_tops":
            raise AttributeError(name)
        return getattr(self._get(), name)


def jit(fun: Callable | None = None, **kwargs) -> Callable:
    """`jax.jit` with ur5jax's compile options; use as `@jit` or `@jit(static_argnames=...)`."""
    if fun is None:
        return lambda f: _Jit(f, kwargs)
    return _Jit(fun, kwargs)


def unroll(length: int, limit: int = 32) -> int:
    """`unroll` for a `lax.scan` of `length` steps inside ur5jax's compiled programs.

    1 (a rolled loop) on CPU, where the rolled scans of the spline solve and the
    Newton-Euler passes compiled and ran faster than unrolled ones (spline.py,
    dynamics.py). Elsewhere up to `limit` steps per loop iteration: on a GPU each
    iteration of an XLA while loop launches its body's kernels anew and checks its
    condition, so the many short loops of one generation (the spline's 2 x (N + 2)
    steps, the 2 x 6 joints, the P children of the sequential replacement) cost more
    in launches than in arithmetic; `python -m benchmarks.gpu` measures it.
    """
    return 1 if jax.default_backend() == "cpu" else max(1, min(length, limit))


def peeled_while_loop(cond: Callable, body: Callable, init: Any, peel: int) -> Any:
    """`jax.lax.while_loop(cond, body, init)` with its first `peel` iterations taken out
    of the loop: each is computed unconditionally and kept only where `cond` held, so
    the result is the loop's exactly.

    On a GPU each iteration of an XLA while loop is a launch of its body plus a copy of
    the condition to the host, which waits for the device before it decides.  The
    archive truncation runs 0-6 rounds a generation at the thesis size: peeled, the
    usual rounds join the generation's own kernels and the loop that is left checks
    its condition once (`python -m benchmarks.gpu` measures it).  On a CPU a loop
    iteration costs no launch, and the peeled rounds would be computed even when not
    needed, so `peel_rounds()` is 0 there.
    """
    for _ in range(peel):
        stepped = body(init)
        go = cond(init)
        init = jax.tree_util.tree_map(lambda new, old: jnp.where(go, new, old), stepped, init)
    return jax.lax.while_loop(cond, body, init)


def peel_rounds(count: int = 4) -> int:
    """How many iterations `peeled_while_loop` takes out of a loop on the default backend:
    0 on CPU (see there), `count` elsewhere."""
    return 0 if jax.default_backend() == "cpu" else count


# The x86 vector extensions XLA:CPU compiles for, widest first (/proc/cpuinfo flag names).
_ISAS = (("avx512f", "AVX-512"), ("avx2", "AVX2"), ("avx", "AVX"), ("sse4_2", "SSE4.2"))


def host_cpu(cpuinfo: str | None = None) -> dict[str, str]:
    """{"cpu": model name, "isa": the widest of AVX-512 / AVX2 / AVX / SSE4.2 it has} of
    this host, from /proc/cpuinfo (or the text given); {} where it has no model name line
    (not Linux, or not x86: aarch64's cpuinfo has none).  The host's extensions, not a
    cap that XLA_FLAGS=--xla_cpu_max_isa may set.

    XLA:CPU compiles for the host's vector extensions, and the rounding that follows
    differs between them, so float32 optimiser runs reproduce to the bit on hosts of one
    kind only: on this project's AMD EPYC (AVX2), MOEA/D on ZDT4 (P = 100 x 250, seeds
    0-4) gave per-seed IGDs 0.0071 / 0.0137 / 0.0059 / 0.0141 / 0.0069, and the same
    code compiled with `--xla_cpu_max_isa=AVX` 0.0072 / 0.0137 / 0.0050 / 0.0099 /
    0.0069.  The sweep's summary.json and benchmarks.fronts' JSON record it
    (benchmarks.methods' JSON does not yet).
    """
    if cpuinfo is None:
        try:
            with open("/proc/cpuinfo") as file:
                cpuinfo = file.read()
        except OSError:
            return {}
    fields = {}
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    if "model name" not in fields:
        return {}
    flags = set(fields.get("flags", "").split())
    isa = next((name for flag, name in _ISAS if flag in flags), "other")
    return {"cpu": fields["model name"], "isa": isa}
