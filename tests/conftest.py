"""Shared test set-up.

The whole test session runs with jax_enable_x64 on, so the oracles compare in float64;
float32 behaviour is tested with explicit float32 robots and inputs (`robot32`).
Switching x64 per test would recompile every jitted function each time.

Compilation dominates the run time: many tests build the same evaluator, optimiser loop
or sweep chunk again (a new closure, so a new jit), and the sweep tests start
subprocesses that compile it once more.  JAX's persistent compilation cache, in a fresh
folder per session (`COMPILATION_CACHE`) that is set through the environment before jax
is imported, serves those repeats from disk: to this process and, as the subprocesses
inherit the environment, to them, and to the pytest-xdist workers (pyproject.toml runs
one per core): the session that creates the folder deletes it at the end, so no test
depends on an earlier run.  A cache hit returns the executable XLA compiled for the
same program and options, so results do not change.
"""

import importlib.metadata
import os
import re
import shutil
import tempfile

_CACHE_KEY = "UR5JAX_TEST_COMPILATION_CACHE"
OWNS_CACHE = _CACHE_KEY not in os.environ  # an xdist worker inherits its controller's folder
if OWNS_CACHE:
    os.environ[_CACHE_KEY] = tempfile.mkdtemp(prefix="ur5jax-test-jax-cache-")
COMPILATION_CACHE = os.environ[_CACHE_KEY]
os.environ["JAX_COMPILATION_CACHE_DIR"] = COMPILATION_CACHE
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"  # default 1 s: most test programs compile faster
os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"

# Compiling is most of the suite's time, and most of compiling is LLVM's optimisation of
# the code XLA emits.  Unless UR5JAX_TEST_XLA_DEFAULTS is set (not to 0), the session and the
# processes it starts compile at --xla_backend_optimization_level=0: the same HLO
# programs (XLA's own passes and fusions are unchanged), LLVM unoptimised, about 3x
# faster to compile (MOEA/D's loop on ZDT1: 2.8 s -> 0.8 s on the 2-core CPU) and
# rounded otherwise in the last bits (MOEA/D's fronts differ from the default level's
# in float64 too).  The tests marked `xla_defaults` mostly run rather than compile (at
# level 0 their loops ran 2-4x longer): they take XLA's default level back for ur5jax's
# entry points (`compiler.extra_options`).  `.ci/run` runs the suite both ways.
# With jaxlib 0.10 the session also emits every loop with XLA:CPU's classic emitter,
# as ur5jax's own entry points are compiled there (`compiler.CPU_OPTIONS`), so that the
# tests' own jits and the eager operations of their oracles compile as fast (test_kinematics,
# test_collision, test_variation and test_optim_step in one process, 2026-12-25, the
# 2-core CPU, three runs each way alternated: 88-93 s -> 62-67 s); jaxlib 0.11 no
# longer knows the flag, and XLA stops at an unknown flag in XLA_FLAGS.
XLA_DEFAULTS = os.environ.get("UR5JAX_TEST_XLA_DEFAULTS", "").lower() not in ("", "0", "false", "no")
LEVEL_0 = "--xla_backend_optimization_level=0"
CLASSIC_EMITTER = "--xla_cpu_use_fusion_emitters=false"
XLA_DEFAULT_LEVEL = 3  # DebugOptions' default (xla/debug_options_flags.cc)


def _jaxlib_below(major: int, minor: int) -> bool:
    try:
        found = re.match(r"(\d+)\.(\d+)", importlib.metadata.version("jaxlib"))
    except importlib.metadata.PackageNotFoundError:
        return False
    return found is not None and (int(found[1]), int(found[2])) < (major, minor)


TEST_FLAGS = () if XLA_DEFAULTS else (LEVEL_0, *((CLASSIC_EMITTER,) if _jaxlib_below(0, 11) else ()))
_flags = os.environ.get("XLA_FLAGS", "").split()
# the flags this session added (an xdist worker finds its controller's already there and
# inherits ADDED through UR5JAX_TEST_ADDED_FLAGS): user_environment removes these alone
ADDED = tuple(os.environ.get("UR5JAX_TEST_ADDED_FLAGS", " ".join(flag for flag in TEST_FLAGS
                                                                  if flag not in _flags)).split())
os.environ["UR5JAX_TEST_ADDED_FLAGS"] = " ".join(ADDED)
os.environ["XLA_FLAGS"] = " ".join(_flags + [flag for flag in TEST_FLAGS if flag not in _flags])
if not os.environ["XLA_FLAGS"]:
    del os.environ["XLA_FLAGS"]

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import pytest  # noqa: E402

import ur5jax  # noqa: E402
from ur5jax import compiler  # noqa: E402


def pytest_xdist_auto_num_workers(config):
    """`-n auto` (pyproject.toml): one worker per core, at most 4.  Each worker is a JAX
    process of its own (about 1 GiB) that compiles on one thread, and its session
    fixtures (robots, scenes) are built once per worker."""
    return max(1, min(os.cpu_count() or 1, 4))


# The test files by the CPU time of their tests, most first, measured (jax 0.10.2, the
# 2-core CPU, 2026-12-15): pytest-xdist hands each worker the next file when it runs out
# (pyproject.toml: --dist loadfile, --no-loadscope-reorder), so the heavy ones go first
# and the short ones fill the end; xdist's own order, by test count, left one worker
# on test_readme.py while the other idled.  A file not named here goes after them.
HEAVIEST_FIRST = ("test_hrrt.py", "test_optim_fronts.py", "test_optim.py", "test_problem.py", "test_hybrid.py",
                  "test_experiments.py", "test_sweep.py", "test_refine.py", "test_readme.py", "test_dynamics.py",
                  "test_optim_step.py", "test_spline.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(HEAVIEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))   # stable: a file's own order stays


def user_environment(env=None) -> dict:
    """`env` (default os.environ) without the XLA flags this session added (`ADDED`; flags
    that were in XLA_FLAGS before stay): a process that compiles as a user's does."""
    env = dict(os.environ if env is None else env)
    flags = " ".join(flag for flag in env.get("XLA_FLAGS", "").split() if flag not in ADDED)
    if flags:
        env["XLA_FLAGS"] = flags
    else:
        env.pop("XLA_FLAGS", None)
    return env


@pytest.fixture(autouse=True)
def _xla_defaults_where_marked(request):
    """Tests marked `xla_defaults` compile ur5jax's entry points at XLA's default level."""
    if XLA_DEFAULTS or request.node.get_closest_marker("xla_defaults") is None:
        yield
        return
    with compiler.extra_options(xla_backend_optimization_level=XLA_DEFAULT_LEVEL):
        yield


def pytest_unconfigure(config):
    if OWNS_CACHE:
        shutil.rmtree(COMPILATION_CACHE, ignore_errors=True)


@pytest.fixture(scope="session")
def robot64():
    return ur5jax.load_robot(dtype=jnp.float64)


@pytest.fixture(scope="session")
def robot32():
    return ur5jax.load_robot(dtype=jnp.float32)
