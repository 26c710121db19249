"""`python -m ur5jax.sweep`: a grid of methods x scenes x seeds, with resumable results.

    python -m ur5jax.sweep [--preset quick|thesis|large] [--config FILE] [--out DIR]
                           [--resume] [--fresh] [--key value ...] [--distributed ...]

Per (method, scene) group, all seeds run as one vmapped batch (sharded over the devices
when there are several); each run is the optimiser's compiled loop, advanced in chunks of
`chunk` generations with a progress bar and an orbax checkpoint after every chunk.  A
sweep killed at any moment and started again with the same command continues from the
last checkpoint and gives the same results as an uninterrupted one.  Outputs (SPEC.md
section 11) in DIR: config.json, summary.json, fronts.csv, paths/*.npz, *.png, report.md.

Several hosts: with --distributed every process runs this same command (one process per
host), after jax.distributed.initialize; the seeds are sharded over the devices of all
processes.  --out must be one shared folder: every process writes its part of the orbax
checkpoints there, and process 0 alone writes the results and shows progress.

One sweep at a time per --out: a process that finds --out locked by a live one (its
.lock names the holder) stops with one line and exit status 2; a lock left by a killed
process is taken over (results.FolderLock).  With --distributed, process 0 holds it for
all processes.  On resume, a checkpoint or a group's result.json that cannot be read is
reported in one line on stderr and skipped: the group continues from its newest readable
checkpoint, or runs again from the start.

Bad input stops before any work with one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ur5jax import config as config_lib
from ur5jax import methods as methods_lib
from ur5jax import compiler, encodings, optim, problem, results
from ur5jax.hrrt import HRRTError, plan as hrrt_plan
from ur5jax.metrics import hypervolume
from ur5jax.refine import refinement_cost
from ur5jax.robot import RobotError, load_robot
from ur5jax.scene import SceneError, get_scene

EXIT_BAD_INPUT = 2


class SweepError(Exception):
    """Bad input found before any work: one line, exit status 2."""


# ---------------------------------------------------------------------------- set-up


@dataclasses.dataclass
class Prepared:
    """Everything validated and built before the first generation runs."""

    config: config_lib.SweepConfig
    robot: object
    scenes: dict
    plans: dict
    out: Path
    fingerprint: dict
    plan_seconds: dict
    replace: bool  # --fresh on an existing sweep: delete it once validation has passed
    lock: results.FolderLock | None  # held by process 0 (or by none where --out cannot be locked)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and exit 2, like every other bad input
        raise SweepError(message)


def _parse(argv):
    parser = _Parser(
        prog="python -m ur5jax.sweep",
        description="Energy- and time-optimal UR5 paths: a grid of methods x scenes x seeds.",
        epilog="Any configuration key can be overridden: --generations 200, --problem.collision false, "
        "--options '{\"update\": \"batched\"}'.  See README.md.",
    )
    parser.add_argument("--preset", help=f"one of {', '.join(config_lib.PRESETS)} (default quick)")
    parser.add_argument("--config", help="a TOML file, or the config.json a sweep wrote")
    parser.add_argument("--out", help="output folder (default runs/PRESET)")
    parser.add_argument("--resume", action="store_true", help="continue a sweep in --out (also the default when --out holds the same configuration)")
    parser.add_argument("--fresh", action="store_true", help="delete --out and start again")
    parser.add_argument("--distributed", action="store_true",
                        help="one of several processes (hosts): call jax.distributed.initialize first")
    parser.add_argument("--coordinator", help="with --distributed: HOST:PORT of process 0 (default: detected)")
    parser.add_argument("--num-processes", type=int, help="with --distributed: how many processes")
    parser.add_argument("--process-id", type=int, help="with --distributed: this process's index")
    parser.add_argument("--compile-cache", metavar="DIR",
                        help="JAX's persistent compilation cache: a folder, or 'off' (default: "
                        "$JAX_COMPILATION_CACHE_DIR if set, else ~/.cache/ur5jax/jax)")
    return parser.parse_known_args(argv)


DEFAULT_COMPILE_CACHE = Path.home() / ".cache" / "ur5jax" / "jax"


def use_compile_cache(folder: str | None) -> None:
    """Turn on JAX's persistent compilation cache, so a rerun, a resume or another sweep of
    the same shapes loads its programs instead of compiling them (on the 2-core CPU the
    evaluator's first call: 2.7 s compiling, 0.8 s from the cache).  `folder` 'off' leaves
    it off; None keeps a folder already given to JAX (JAX_COMPILATION_CACHE_DIR), else
    DEFAULT_COMPILE_CACHE.  The cache changes no result: a program loaded from it is the
    one XLA would compile.  Programs that compile in under 0.5 s are not stored, unless
    JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS says otherwise (the tests set 0, so that
    their sweep subprocesses load even the small programs and eager operations)."""
    folder = compile_cache_folder(folder, jax.config.jax_compilation_cache_dir)
    if folder is not None:
        jax.config.update("jax_compilation_cache_dir", folder)
        if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def compile_cache_folder(flag: str | None, current: str | None) -> str | None:
    """The cache folder for --compile-cache `flag` when JAX already has `current`."""
    if flag == "off":
        return None
    return flag or current or str(DEFAULT_COMPILE_CACHE)


def _start_distributed(args) -> None:
    """jax.distributed.initialize, before anything starts a backend.  Without the three
    values JAX detects them (SLURM, Open MPI, ...).  On CPU the processes' collectives go
    through gloo."""
    given = [args.coordinator, args.num_processes, args.process_id]
    if not args.distributed:
        if any(v is not None for v in given):
            raise SweepError("--coordinator, --num-processes and --process-id need --distributed")
        return
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    except (RuntimeError, ValueError) as err:
        raise SweepError(f"--distributed: {str(err).splitlines()[0]}") from None


def prepare(argv) -> Prepared:
    """Parse, build and validate everything; raise SweepError with one line."""
    args, rest = _parse(argv)
    _start_distributed(args)
    use_compile_cache(args.compile_cache)
    try:
        cfg = config_lib.build(args.preset, args.config, rest)
        robot = load_robot(cfg.robot or None)
        scenes = {}
        for spec in cfg.scenes:
            scene = get_scene(robot, spec)
            if scene.name in scenes:
                raise SweepError(f"two scenes are named {scene.name!r}; give each scene a distinct name")
            scenes[scene.name] = scene
    except (config_lib.ConfigError, SceneError, RobotError) as err:
        raise SweepError(str(err)) from None
    if cfg.pad_scenes:
        scenes = padded_to_common_size(scenes)
    if jax.process_count() > 1 and len(cfg.seeds) % jax.device_count():
        raise SweepError(f"--distributed: {len(cfg.seeds)} seeds do not divide over the {jax.device_count()} "
                         "devices of all processes; give a multiple of that many seeds")
    out = Path(args.out or f"runs/{cfg.preset}")
    if out.exists() and not out.is_dir():
        raise SweepError(f"--out {out} is a file, not a folder")
    created = _primary() and not out.exists()
    lock = _lock(out)
    try:
        return _prepare_out(args, cfg, robot, scenes, out, lock)
    except BaseException:
        if lock:
            lock.release()
        if created and not any(out.iterdir()):
            out.rmdir()
        raise


def _lock(out: Path) -> results.FolderLock | None:
    """Process 0 creates --out if needed and locks it; every process stops, with the same
    SweepError, when another sweep holds it.  Where the file system has no locks the sweep
    goes on unlocked after a warning."""
    lock, holder, held = None, None, False
    if _primary():
        out.mkdir(parents=True, exist_ok=True)
        try:
            lock = results.FolderLock(out)
        except results.FolderLocked as err:
            held, holder = True, err.holder
        except OSError as err:
            _warn(f"cannot lock {out} ({_reason(err)}); make sure no other sweep writes there")
    if not _everywhere(not held):
        holder = holder or results.lock_holder(out)
        raise SweepError(f"another sweep is writing to {out}: {results.describe_holder(holder)}; "
                         "wait for it to finish, or stop it and run this command again")
    return lock


def _read_stamp(path: Path):
    """config.json or fingerprint.json of the sweep in --out; a damaged one is a SweepError
    (the folder cannot be resumed, only replaced), not a traceback."""
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise SweepError(f"{path} cannot be read ({type(err).__name__}: {err}); "
                         "use --fresh to replace the sweep, or --out elsewhere") from None


def _missing_keys(previous, current, prefix: str = "") -> list[str]:
    """The dotted keys of the configuration `current` (its settings, not the free-form
    optimiser `options`, whose keys are the user's) that `previous` lacks."""
    if not isinstance(previous, dict) or not isinstance(current, dict):
        return []
    missing = []
    for key, value in current.items():
        if key not in previous:
            missing.append(prefix + key)
        elif prefix or key != "options":
            missing += _missing_keys(previous[key], value, f"{prefix}{key}.")
    return missing


def _prepare_out(args, cfg, robot, scenes, out: Path, lock) -> Prepared:
    """prepare()'s second half, with --out locked: check what --out holds, plan the paths."""
    fingerprint = _fingerprint(cfg, robot, scenes)
    is_sweep = (out / "config.json").exists()
    leftovers = [p for p in out.iterdir() if not p.name.startswith(".")] if out.is_dir() else []
    if leftovers and not is_sweep:
        raise SweepError(f"{out} exists and is not a sweep folder; choose another --out")
    if is_sweep and not args.fresh:
        previous = _read_stamp(out / "config.json")
        current = _jsonable(cfg.to_dict())
        missing = _missing_keys(previous, current)
        if missing:  # a setting added to ur5jax since: the old run did not have it, so cannot go on
            raise SweepError(f"{out} was written by an older ur5jax (it has no setting {missing[0]}); "
                             "use --fresh to start it again, or --out elsewhere")
        if previous != current:
            raise SweepError(
                f"{out} holds a sweep with another configuration; use --out elsewhere, --fresh to replace it, "
                f"or --config {out / 'config.json'} to resume it"
            )
        stamp = out / "fingerprint.json"
        if stamp.exists() and _read_stamp(stamp) != _jsonable(fingerprint):
            raise SweepError(
                f"{out} was run with other scene contents, robot file, precision or device count; "
                "use --fresh to start it again"
            )
    elif args.resume and not is_sweep:
        raise SweepError(f"--resume: {out} holds no sweep to resume")

    plans, plan_seconds = {}, {}
    need_plan = "two_layer" in cfg.methods or cfg.initialisation == "hrrt"
    if need_plan:
        for name, scene in scenes.items():
            start = time.perf_counter()
            try:
                plans[name] = hrrt_plan(robot, scene, n_trees=cfg.planner_trees, seed=cfg.seeds[0],
                                        config=cfg.planner, n_waypoints=cfg.n_waypoints)
            except HRRTError as err:
                raise SweepError(str(err)) from None
            plan_seconds[name] = time.perf_counter() - start
    return Prepared(cfg, robot, scenes, plans, out, fingerprint, plan_seconds, args.fresh and is_sweep, lock)


def padded_to_common_size(scenes: dict) -> dict:
    """Each scene with its spheres padded (masked) to the largest sphere array among them
    (SweepConfig.pad_scenes)."""
    size = max(scene.centres.shape[0] for scene in scenes.values())
    return {name: scene.padded(size) if scene.centres.shape[0] < size else scene for name, scene in scenes.items()}


def _fingerprint(cfg, robot, scenes) -> dict:
    """What config.json does not pin down: the scenes' and the MJCF's contents, the float
    precision and the device count.  A resume with any of them changed is refused."""
    return {
        "scenes": {name: scene.to_dict() for name, scene in scenes.items()},
        "robot_sha256": hashlib.sha256(Path(robot.path).read_bytes()).hexdigest(),
        "x64": bool(jax.config.jax_enable_x64),
        "devices": len(jax.devices()),
    }


def _jsonable(data):
    return json.loads(json.dumps(data))


# ---------------------------------------------------------------------------- running


def _shard(tree, n_batch: int, replicated=None):
    """Place the leading (seed) axis across the devices (of every process) when it divides
    evenly; the compiled init and chunks then run each device's seeds there
    (jax.sharding).  Every process holds the whole tree and contributes its devices'
    rows.  The arrays of `replicated` (the problem the seeds share) are copied to every
    device of the same mesh.  Returns (tree, replicated, number of devices used)."""
    devices = jax.devices()
    if len(devices) < 2 or n_batch % len(devices):
        return tree, replicated, 1
    mesh = jax.sharding.Mesh(np.array(devices), ("seeds",))

    def place(spec):
        sharding = jax.sharding.NamedSharding(mesh, spec)

        def one(leaf):
            if not isinstance(leaf, (jax.Array, np.ndarray)):
                return leaf
            rows = np.asarray(leaf)
            return jax.make_array_from_callback(rows.shape, sharding, lambda index: rows[index])
        return one

    tree = jax.tree_util.tree_map(place(jax.sharding.PartitionSpec("seeds")), tree)
    replicated = jax.tree_util.tree_map(place(jax.sharding.PartitionSpec()), replicated)
    return tree, replicated, len(devices)


def _to_host(tree):
    """NumPy copies of arrays that may be sharded over the devices of several processes."""
    if jax.process_count() == 1:
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


def _primary() -> bool:
    """Whether this process writes the files and shows progress (process 0)."""
    return jax.process_index() == 0


def _everywhere(ok: bool) -> bool:
    """Whether `ok` holds in every process (gathered from all of them when there are several)."""
    if jax.process_count() == 1:
        return ok
    from jax.experimental import multihost_utils

    return bool(np.all(multihost_utils.process_allgather(np.array(ok))))


def _warn(message: str, progress=None) -> None:
    """One line on stderr from process 0, above the progress bars (tqdm) when given."""
    if _primary():
        (progress.write if progress else print)(f"ur5jax.sweep: warning: {message}", file=sys.stderr)


def _reason(err: Exception) -> str:
    """The first line of an error, cut to a length that fits one line of a terminal."""
    text = f"{type(err).__name__}: {(str(err).splitlines() or [''])[0]}"
    return text if len(text) <= 160 else text[:157] + "..."


def _barrier(name: str) -> None:
    """Wait for every process (no-op with one)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def reference_point(prep: Prepared, scene_name: str) -> np.ndarray:
    """(time s, energy J) of the hypervolume: configured, or `scene_reference_point`, the
    same for every method of a scene."""
    cfg = prep.config
    if cfg.reference_point:
        return np.asarray(cfg.reference_point, float)
    return scene_reference_point(prep.robot, prep.scenes[scene_name], cfg)


def scene_reference_point(robot, scene, cfg: config_lib.SweepConfig) -> np.ndarray:
    """(time s, energy J): 2 x the duration and 3 x the energy of the scene's straight-line
    seed path (benchmarks.methods uses it too)."""
    enc = methods_lib.make_encoding("direct", scene, robot, n_waypoints=cfg.n_waypoints, dq_max=cfg.dq_max,
                                    h_min=cfg.h_min, h_max=cfg.h_max)
    straight = encodings.initial_guess(enc, cfg.init_duration)
    # jitted (the program _save_best_path runs for direct's paths): the eager `problem.score`
    # dispatched op by op and took 5.3 s of the thesis preset's first group on the 2-core CPU
    _, score = problem.score_with_trajectory(robot, scene, enc, cfg.problem, straight)
    f = np.asarray(score.objectives)
    return np.array([2.0 * f[0], 3.0 * f[1]])


def hybrid_trees(robot, scene, cfg: config_lib.SweepConfig) -> tuple[jax.Array, jax.Array]:
    """hybrid's HRRT paths for every seed: (waypoints (S, T, N, 6), found (S,)), T =
    planner_trees trees grown from jax.random.key(seed) (methods.tree_paths)."""
    per_seed = [methods_lib.tree_paths(robot, scene, jax.random.key(seed), cfg.planner_trees, cfg.planner,
                                       cfg.n_waypoints) for seed in cfg.seeds]
    return tuple(jnp.stack(parts) for parts in zip(*per_seed))


# The init and chunk programs of a group, one function object per static setting (and
# output sharding; the last 64 settings are kept), so that a later group or sweep in the
# same process with the same settings and shapes reuses JAX's traced, lowered and
# compiled program instead of tracing it again; everything else is an argument.  With
# the robots of one model sharing their MjModel (`robot._canonical`), the tiny sweep of
# tests/test_sweep.py run a second time in one process took 1.9 s instead of 8.9 s (the
# 2-core CPU, compilation cache warm both times).
@functools.lru_cache(maxsize=64)
def _init_program(algorithm: str, population: int, placement: tuple) -> Callable:
    return compiler.jit(jax.vmap(lambda k, x, evaluate, lo, up, opt: optim.init(
        k, evaluate, lo, up, algorithm=algorithm, population=population, options=opt, initial_x=x),
        in_axes=(0, 0, None, None, None, None)), **dict(placement))


@functools.lru_cache(maxsize=64)
def _chunk_program(method_name: str, generations: int, hybrid, placement: tuple) -> Callable:
    return compiler.jit(jax.vmap(lambda s, t, evaluate, lo, up, opt: methods_lib.run_chunk(
        method_name, s, t, evaluate, lo, up, generations=generations, options=opt, hybrid=hybrid),
        in_axes=(0, None, None, None, None, None)), **dict(placement))


def run_group(prep: Prepared, method_name: str, scene_name: str, progress) -> list[dict]:
    """All seeds of one (method, scene): resume, run in chunks, checkpoint, return runs."""
    cfg, scene = prep.config, prep.scenes[scene_name]
    group_dir = prep.out / "groups" / f"{method_name}-{scene_name}"
    done_file = group_dir / "result.json"

    def warn(message):
        _warn(f"{method_name} on {scene_name}: {message}", progress)

    if done_file.exists():
        try:
            return json.loads(done_file.read_text())["runs"]
        except (OSError, ValueError, KeyError, TypeError) as err:  # cut short, or not a group's result
            warn(f"{done_file.relative_to(prep.out)} cannot be read ({_reason(err)}); the group runs again")

    start = time.perf_counter()
    method = methods_lib.prepare(
        prep.robot, scene, method_name, n_waypoints=cfg.n_waypoints, problem_config=cfg.problem,
        dq_max=cfg.dq_max, h_min=cfg.h_min, h_max=cfg.h_max, plan=prep.plans.get(scene_name),
    )
    ref = reference_point(prep, scene_name)
    options = optim.make_options(cfg.algorithm, **{**cfg.options, "reference_point": tuple(ref)})
    lower, upper = method.encoding.lower, method.encoding.upper
    seeds = jnp.asarray(cfg.seeds, jnp.uint32)
    keys = jax.vmap(jax.random.PRNGKey)(seeds)
    init_keys = jax.vmap(lambda k: jax.random.split(k)[0])(keys)
    run_keys = jax.vmap(lambda k: jax.random.split(k)[1])(keys)
    planner_s = prep.plan_seconds.get(scene_name, 0.0) if method_name == "two_layer" else 0.0
    trees = None
    if method_name == "hybrid":  # its trees are part of its wall time, and reported apart too
        t0 = time.perf_counter()
        trees = jax.block_until_ready(hybrid_trees(prep.robot, scene, cfg))
        planner_s = time.perf_counter() - t0
    x0 = jax.vmap(
        lambda k, t: methods_lib.initial_population(
            method, k, cfg.population, initialisation=methods_lib.SEEDING.get(method_name, cfg.initialisation),
            noise=cfg.init_noise, duration=cfg.init_duration, trees=t,
        )
    )(init_keys, trees)
    problem_args = (method.evaluate, lower, upper, options)
    (x0, run_keys), problem_args, n_devices = _shard((x0, run_keys), len(cfg.seeds), problem_args)

    # The problem (scene, encoding), its bounds and the options are arguments, not
    # constants, so groups of equal-shape scenes lower to one program, which the
    # persistent compilation cache then serves (`problem.Evaluator`).
    # Every output (states, histories) is batched over the seeds: keep it sharded as the
    # seeds are, or a later call would be handed a sharding it was not compiled for.
    placement = (("out_shardings", x0.sharding),) if n_devices > 1 else ()
    init_fn = _init_program(cfg.algorithm, cfg.population, placement)
    t0 = time.perf_counter()
    compiled_init = init_fn.lower(run_keys, x0, *problem_args).compile()
    compile_s = time.perf_counter() - t0
    state = compiled_init(run_keys, x0, *problem_args)

    n_seeds, total = len(cfg.seeds), cfg.generations
    history = {k: np.full((n_seeds, total), np.nan) for k in ("hypervolume", "feasible_fraction", "min_cv")}
    checkpoints = results.Checkpointer(group_dir / "checkpoints")
    spent = np.zeros(2)  # (wall_s, compile_s) of earlier sessions of this group
    done, restored = newest_readable(checkpoints, {"state": state, "history": history, "spent": spent}, warn)
    state, spent = restored["state"], np.asarray(restored["spent"])
    history = {k: np.asarray(v) for k, v in restored["history"].items()}

    compiled_chunks = {}
    bar = progress(total=total, initial=done, desc=f"{method_name} on {scene_name}", unit="gen", leave=False,
                   disable=not _primary())
    while done < total:
        k = min(cfg.chunk, total - done)
        if k not in compiled_chunks:
            chunk_fn = _chunk_program(method_name, k, cfg.hybrid, placement)
            t0 = time.perf_counter()
            compiled_chunks[k] = chunk_fn.lower(state, jnp.int32(done), *problem_args).compile()
            compile_s += time.perf_counter() - t0
        state, hist = compiled_chunks[k](state, jnp.int32(done), *problem_args)
        hist = _to_host(hist)
        for key in history:
            history[key][:, done : done + k] = hist[key]
        done += k
        elapsed = spent + [time.perf_counter() - start, compile_s]
        checkpoints.save(done, {"state": state, "history": history, "spent": elapsed})
        bar.update(k)
    bar.close()
    checkpoints.close()
    wall_s, compile_s = spent + [time.perf_counter() - start, compile_s]

    runs = []
    state = _to_host(state)
    paths_dir = prep.out / "paths"
    for i, seed in enumerate(cfg.seeds):
        one = jax.tree_util.tree_map(lambda a: a[i], state)
        res = optim.make_result(one, {k: v[i] for k, v in history.items()}, options)
        front = res.front
        refined, gradients = refinement_cost(cfg.population, 2, 0, cfg.generations, cfg.hybrid) \
            if method_name == "hybrid" else (0, 0)
        runs.append({
            "method": method_name,
            "scene": scene_name,
            "seed": int(seed),
            "algorithm": cfg.algorithm,
            "update": res.update,
            "population": cfg.population,
            "generations": cfg.generations,
            "evaluations": res.evaluations + refined,
            "gradient_evaluations": gradients,
            "wall_s": wall_s,
            "compile_s": compile_s,
            "planner_s": planner_s,
            "batched_seeds": n_seeds,
            "devices": n_devices,
            "hypervolume": float(hypervolume(front, ref)) if len(front) else 0.0,
            "reference_point": [float(v) for v in ref],
            "n_feasible": int(np.sum(res.cv <= 0)),
            "front": [[float(a), float(b)] for a, b in front],
            "history": {k: [None if np.isnan(v) else float(v) for v in history[k][i]] for k in history},
        })
        if _primary():
            _save_best_path(prep, method, res, paths_dir / f"{method_name}-{scene_name}-seed{seed}.npz")
    _barrier(f"{group_dir.name} done")  # every process has closed its checkpoints
    if _primary():
        results.write_json(done_file, {"runs": runs})
        shutil.rmtree(group_dir / "checkpoints", ignore_errors=True)
    return runs


def newest_readable(checkpoints: results.Checkpointer, like: dict, warn) -> tuple[int, dict]:
    """(generations done, restored tree) from the newest checkpoint that every process can
    read, or (0, like) when none can.  A save cut short by a kill, and each checkpoint that
    cannot be read, is reported by `warn` in one line; an unreadable one is deleted, so the
    next save of its step is not skipped.

    `verify` finds a missing or changed file before orbax opens it.  What orbax still
    rejects (a checkpoint of another orbax version, say) comes as ValueError, OSError,
    KeyError or a JSON error depending on the file; any Exception means this checkpoint is
    no use, and an older one or generation 0 gives the same results, only later and with a
    line saying so, so any Exception counts as unreadable.
    """
    for step in checkpoints.unfinished:
        warn(f"the checkpoint at generation {step} was left unfinished by an interrupted save; skipped")
    for step in checkpoints.steps():
        try:
            checkpoints.verify(step)
            restored, why = checkpoints.restore(step, like), None
        except Exception as err:  # see the docstring
            restored, why = None, _reason(err)
        if _everywhere(why is None):
            return step, restored
        warn(f"the checkpoint at generation {step} cannot be read ({why or 'by another process'}); skipped")
        checkpoints.delete(step)
    return 0, like


def _save_best_path(prep: Prepared, method: methods_lib.Method, res, path: Path) -> None:
    """The least-energy feasible solution (or, with none, the least-violating one)."""
    if len(res.front):
        x = res.archive_x[int(np.argmin(res.front[:, 1]))]
        feasible = True
    else:
        x = res.x[int(np.argmin(res.cv))]
        feasible = False
    traj, score = problem.score_with_trajectory(prep.robot, method.scene, method.encoding, prep.config.problem, jnp.asarray(x))
    results.write_npz(
        path, x=x, waypoints=traj.waypoints, intervals=traj.intervals, t=traj.t, q=traj.q, qd=traj.qd,
        qdd=traj.qdd, tau=traj.tau, objectives=score.objectives, violation=score.violation, breakdown=score.breakdown,
        constraint_names=np.array(problem.CONSTRAINTS), feasible=feasible,
    )


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        prep = prepare(argv)
    except SweepError as err:
        print(f"ur5jax.sweep: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return _sweep(prep)
    finally:
        if prep.lock:
            prep.lock.release()


def _sweep(prep: Prepared) -> int:
    """Run every group and write the outputs (main, with --out locked)."""
    from tqdm import tqdm  # the progress-bar library

    cfg = prep.config
    primary = _primary()
    _barrier("validated")  # every process has read --out before process 0 changes it
    if primary:
        if prep.replace:  # all but the lock
            for old in prep.out.iterdir():
                if old.name == results.LOCK_NAME:
                    continue
                if old.is_dir():
                    shutil.rmtree(old)
                else:
                    old.unlink()
        for stale in prep.out.rglob(".*.tmp"):  # left by a kill during an atomic write
            stale.unlink()
        results.write_json(prep.out / "config.json", cfg.to_dict())
        results.write_json(prep.out / "fingerprint.json", prep.fingerprint)
    _barrier("out ready")
    groups = [(m, s) for s in prep.scenes for m in cfg.methods]
    runs = []
    with tqdm(total=len(groups), desc="sweep", unit="group", disable=not primary) as bar:
        for method_name, scene_name in groups:
            bar.set_postfix_str(f"{method_name} on {scene_name}")
            runs.extend(run_group(prep, method_name, scene_name, tqdm))
            bar.update(1)
    summary = {"config": cfg.to_dict(), "runs": [{k: v for k, v in r.items() if k != "history"} for r in runs],
               "devices": [str(d) for d in jax.devices()], "processes": jax.process_count(),
               "host": compiler.host_cpu(),
               "hrrt": {name: {"success_rate": p.success_rate, "best_length_rad": float(p.length[p.best_tree]),
                               "wall_s": prep.plan_seconds[name]}
                        for name, p in prep.plans.items()}}
    if primary:
        results.write_fronts_csv(prep.out / "fronts.csv", runs)
        from ur5jax import report

        report.write_all(prep.out, cfg, runs, prep)
        results.write_json(prep.out / "summary.json", summary)
        print(f"ur5jax.sweep: {len(runs)} runs written to {prep.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
