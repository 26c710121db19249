"""The sweep's configuration: one frozen dataclass tree, named presets, TOML and overrides.

A configuration is built as  preset  ->  TOML file (tables merged over it)  ->
`--key value` overrides (dotted keys for nested tables, e.g. `--problem.collision false`),
each step through `dataclasses.replace`, and validated once.  The sweep writes the
resolved tree back out (config.json) so that `--config DIR/config.json` reproduces a run.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import typing
from pathlib import Path

from ur5jax.hrrt import HRRTConfig
from ur5jax.problem import ProblemConfig
from ur5jax.refine import HybridConfig

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

METHODS = ("direct", "incremental", "two_layer")
"""The thesis's three methods (chapter 6): the default of a sweep."""
ALL_METHODS = METHODS + ("hybrid",)
"""Every method a sweep accepts: the thesis's three and hybrid (ur5jax.refine); what
experiments.methods runs by default."""
ALGORITHM_NAMES = ("moead", "nsga2", "pso")
INITIALISATIONS = ("uniform", "straight", "hrrt")


class ConfigError(ValueError):
    """A configuration is malformed or inconsistent; the message is one line."""


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """Everything one sweep needs; a grid of methods x scenes x seeds.

    methods: any of ALL_METHODS; default the thesis's three (METHODS), hybrid on request
    (`--methods hybrid`: its refinement costs gradient steps and its compilation a
    quarter of a minute on a CPU).  scenes: shipped scene
    names, TOML paths or "random:SEED".  algorithm and `options` (the optimiser's options
    by name, e.g. {"decomposition": "pbi", "update": "batched"}).  n_waypoints N,
    dq_max (rad), h_min / h_max (s) as in SPEC.md section 5.  initialisation: "uniform"
    (the thesis: uniform in the bounds), "straight" (the straight joint-space line plus
    Gaussian noise of `init_noise` rad) or "hrrt" (the HRRT path plus noise).
    init_duration: total time (s) of the seeded paths.  chunk: generations per compiled
    chunk, progress step and checkpoint.  reference_point: (time s, energy J) of the
    summary's hypervolume; empty = 2 x the duration and 3 x the energy of the scene's
    straight-line seed path (the same for all methods of a scene).  planner: the HRRT of
    two_layer (and of initialisation "hrrt"), planner_trees trees grown at once
    (hrrt.HRRTConfig: RRT-Connect by default, the batch stopped once `enough` trees
    reached the goal; `planner.enough none` runs every tree to its end).  hybrid: its
    gradient refinement (ur5jax.refine.HybridConfig); its first population takes every
    path of planner_trees trees per seed, each grown to its end.  pad_scenes: pad every
    scene's spheres (masked, `Scene.padded`) to the largest count among the sweep's scenes,
    so that the groups of one method share one compiled program (from the persistent
    compilation cache) and one compiled planner: the compile is paid once per method
    rather than per scene, and the smaller scenes' collision checks cost as much as the
    largest's.  On by default only in the GPU-sized `large` preset.  The padding spheres
    never touch the arm, so only the order of the violation's sums can change (rounding).
    """

    preset: str = "quick"
    methods: tuple[str, ...] = METHODS
    scenes: tuple[str, ...] = ("thesis",)
    seeds: tuple[int, ...] = (0,)
    algorithm: str = "moead"
    population: int = 50
    generations: int = 100
    chunk: int = 25
    n_waypoints: int = 27
    dq_max: float = 0.5
    h_min: float = 0.01
    h_max: float = 2.0
    initialisation: str = "straight"
    init_noise: float = 0.2
    init_duration: float = 8.0
    reference_point: tuple[float, ...] = ()
    robot: str = ""
    options: dict = dataclasses.field(default_factory=dict)
    problem: ProblemConfig = ProblemConfig()
    planner: HRRTConfig = HRRTConfig()
    planner_trees: int = 64
    hybrid: HybridConfig = HybridConfig()
    pad_scenes: bool = False

    def to_dict(self) -> dict:
        return _to_plain(self)


def _to_plain(value):
    if dataclasses.is_dataclass(value):
        return {f.name: _to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple):
        return [_to_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _to_plain(v) for k, v in value.items()}
    return value


# ---------------------------------------------------------------------------- presets


# hybrid at N = 8 (the quick preset): an energy start of 100 steps (energy_start_steps, as
# HYBRID_N27's 300 below), no fast start.  Without it benchmarks.methods (preset quick,
# seeds 0-4, this CPU, 2026-12-21) missed one target, shelf's least energy (20.82 against
# incremental's 20.66 J).  Equal evaluations at one r, without -> with, hypervolume /
# fastest s / least J: thesis 4310 / 1.409 / 79.0 -> 4289 / 1.417 / 79.4; shelf 559 /
# 0.958 / 20.82 -> 559 / 0.964 / 20.42 (lower on 3 of 5 seeds); narrow_gap 516 / 0.820 /
# 16.59 -> 517 / 0.804 / 16.61 (README, the hybrid method: every target met since).
HYBRID_N8 = HybridConfig(energy_start_steps=100)


def quick() -> SweepConfig:
    """Every method on the thesis scene at a small budget: minutes on a 2-core CPU."""
    return SweepConfig(
        preset="quick",
        population=40,
        generations=150,
        chunk=50,
        n_waypoints=8,
        problem=ProblemConfig(samples_per_segment=4),
        planner_trees=32,
        hybrid=HYBRID_N8,
    )


# hybrid's boundary-pass rates at N = 27 (the thesis and large presets): the fast end's
# intervals are a third of those at N = 8, and so is its rate.  experiments.methods --full
# --methods hybrid (thesis scene, seeds 0-4, CPU): with (0.01, 0.05) hypervolume 4006
# [3971, 4195], fastest 1.50 s, least energy 98.1 J; with (0.003, 0.05) 4080 [4030, 4169],
# 1.41 s, 96.4 J (two_layer: 1.38 s).  And a fast start (refine.HybridConfig.fast_start_steps,
# 300 steps): seeds 0-9 on 2026-12-19 (mujoco 4.2.0), without -> with, hypervolume 4118 ->
# 4077, fastest 1.428 -> 1.370 s (quicker on 8 of 10 seeds), least energy 92.9 -> 96.1 J.
# An energy start (energy_start_steps, 300 steps on a copy of the least-energy subproblem,
# whose first row is now the straight line, methods.STRAIGHT_ROWS): benchmarks.methods --full,
# seeds 0-4, equal evaluations, 2026-12-20 (CPU), hypervolume / least energy / fastest path,
# before -> after: shelf 493 -> 551, 26.1 -> 21.0 J (incremental: 23.7 J), 0.911 -> 0.906 s;
# narrow_gap 477 -> 491, 18.8 -> 17.7 J, 0.811 -> 0.808 s (two_layer: 0.825 s; rerun 2026-12-21); thesis 4112
# -> 4045, 91.4 -> 95.2 J, 1.370 s both (refine.HybridConfig has the straight row alone).
# Four fast-start copies (fast_start_copies; refine.HybridConfig has the A/B): narrow_gap,
# seeds 0-4, equal evaluations at r = 4.5 (this CPU, 2026-12-21), 1 -> 4 -> 8 copies:
# hypervolume 491 -> 496 -> 491, fastest 0.808 -> 0.787 -> 0.787 s, least 17.7 -> 17.6 -> 17.6 J.
HYBRID_N27 = HybridConfig(extreme_step_size=(0.003, 0.05), fast_start_steps=300, fast_start_copies=4,
                          energy_start_steps=300)


def thesis() -> SweepConfig:
    """The thesis's setting (chapter 6): 2000 generations x 50, N = 27, K = 8."""
    return SweepConfig(preset="thesis", population=50, generations=2000, chunk=100, n_waypoints=27,
                       hybrid=HYBRID_N27)


def large() -> SweepConfig:
    """GPU-sized: populations of 1000 on every shipped scene, 8 seeds, sharded over devices."""
    return SweepConfig(
        preset="large",
        scenes=("thesis", "shelf", "narrow_gap"),
        seeds=tuple(range(8)),
        population=1000,
        generations=2000,
        chunk=100,
        n_waypoints=27,
        planner_trees=256,
        pad_scenes=True,
        hybrid=HYBRID_N27,
    )


PRESETS = {"quick": quick, "thesis": thesis, "large": large}


# ---------------------------------------------------------------------------- building


def _coerce(value, annotation, where: str):
    """Convert a TOML/CLI value to the field's type, or raise ConfigError."""
    origin = typing.get_origin(annotation)
    members = typing.get_args(annotation)
    if type(None) in members:  # Optional[X]: "none" / "null" or an X
        if value is None or (isinstance(value, str) and value.lower() in ("none", "null")):
            return None
        (inner,) = [m for m in members if m is not type(None)]
        return _coerce(value, inner, where)
    if annotation in (int, "int"):
        if isinstance(value, bool):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        if isinstance(value, str):
            try:
                value = int(value)
            except ValueError:
                raise ConfigError(f"{where} must be an integer, got {value!r}") from None
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    if annotation in (float, "float"):
        if isinstance(value, bool):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{where} must be a number, got {value!r}") from None
        if not math.isfinite(number):
            raise ConfigError(f"{where} must be finite, got {value!r}")
        return number
    if annotation in (bool, "bool"):
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no"):
            return value.lower() in ("true", "1", "yes")
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if annotation in (str, "str"):
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}")
        return value
    if annotation in (tuple, "tuple") or origin is tuple:
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        element = typing.get_args(annotation)[:1]
        if element and element[0] is not Ellipsis:
            return tuple(_coerce(v, element[0], f"{where}[{k}]") for k, v in enumerate(value))
        return tuple(value)
    if annotation in (dict, "dict"):
        if isinstance(value, str):
            try:
                value = json.loads(value)
            except json.JSONDecodeError:
                raise ConfigError(f"{where} must be a table (JSON on the command line), got {value!r}") from None
        if not isinstance(value, dict):
            raise ConfigError(f"{where} must be a table, got {value!r}")
        return dict(value)
    return value


def merge(config, data: dict, where: str = ""):
    """`config` with the fields in `data` (nested dicts for nested dataclasses) replaced."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'configuration'} must be a table, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(config)}
    hints = typing.get_type_hints(type(config))
    changes = {}
    for key, value in data.items():
        name = f"{where}.{key}" if where else key
        if key not in fields:
            raise ConfigError(f"unknown configuration key '{name}'; known: {', '.join(sorted(fields))}")
        current = getattr(config, key)
        if dataclasses.is_dataclass(current):
            changes[key] = merge(current, value, name)
        elif isinstance(current, dict):  # merged key by key: a file's table, then --options.KEY
            changes[key] = {**current, **_coerce(value, hints[key], name)}
        else:
            changes[key] = _coerce(value, hints[key], name)
    try:
        return dataclasses.replace(config, **changes)
    except (ValueError, TypeError) as err:
        raise ConfigError(f"{where or 'configuration'}: {err}") from None


def parse_overrides(pairs: list[str]) -> dict:
    """['--a.b', 'v', '--c', 'w'] -> {'a': {'b': 'v'}, 'c': 'w'}; also --key=value."""
    out: dict = {}
    items = list(pairs)
    while items:
        token = items.pop(0)
        if not token.startswith("--") or len(token) < 3:
            raise ConfigError(f"expected an override --key value, got {token!r}")
        key, sep, value = token[2:].partition("=")
        if not sep:
            if not items:
                raise ConfigError(f"override --{key} needs a value")
            value = items.pop(0)
        node = out
        parts = key.replace("-", "_").split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def load_file(path: str | Path) -> dict:
    """A TOML or JSON configuration file as a dict (ConfigError when it cannot be read)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"configuration file {path} does not exist")
    text = path.read_text()
    try:
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: malformed {'JSON' if path.suffix == '.json' else 'TOML'}: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the configuration must be a table of keys, got {type(data).__name__}")
    return data


def build(preset: str | None = None, file: str | Path | None = None, overrides: list[str] = ()) -> SweepConfig:
    """Preset -> file -> overrides, validated.  A saved config.json names its preset."""
    data = load_file(file) if file is not None else {}
    name = preset or data.get("preset") or "quick"
    if not isinstance(name, str) or name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    config = PRESETS[name]()
    if data:
        config = merge(config, data)
    config = merge(config, parse_overrides(list(overrides)))
    config = dataclasses.replace(config, preset=name)
    config = dataclasses.replace(config, options=checked_options(config))
    validate(config)
    return config


def checked_options(config: SweepConfig) -> dict:
    """The optimiser options, each a field of the algorithm's options dataclass and
    coerced to its type (command-line values arrive as strings)."""
    from ur5jax import optim

    if config.algorithm not in ALGORITHM_NAMES:
        raise ConfigError(f"unknown algorithm {config.algorithm!r}; choose from {', '.join(ALGORITHM_NAMES)}")
    if "reference_point" in config.options:
        raise ConfigError("options.reference_point is set by the sweep; use the top-level reference_point")
    cls = optim.ALGORITHMS[config.algorithm].options
    hints = typing.get_type_hints(cls)
    coerced = {}
    for key, value in config.options.items():
        if key not in hints:
            known = ", ".join(sorted(h for h in hints if h != "reference_point"))
            raise ConfigError(f"unknown {config.algorithm} option 'options.{key}'; known: {known}")
        coerced[key] = _coerce(value, hints[key], f"options.{key}")
    try:
        optim.make_options(config.algorithm, **coerced)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"options: {err}") from None
    neighbourhood = coerced.get("neighbourhood")
    if neighbourhood is not None and not 2 <= neighbourhood <= config.population:
        raise ConfigError(f"options.neighbourhood must be in [2, population = {config.population}], got {neighbourhood}")
    return coerced


def validate(config: SweepConfig) -> None:
    """Raise ConfigError naming the first inconsistency."""
    if not config.methods:
        raise ConfigError("methods must name at least one method")
    for m in config.methods:
        if m not in ALL_METHODS:
            raise ConfigError(f"unknown method {m!r}; choose from {', '.join(ALL_METHODS)}")
    if len(set(config.methods)) != len(config.methods):
        raise ConfigError("methods lists a method twice")
    if "hybrid" in config.methods and config.algorithm != "moead":
        raise ConfigError(f"hybrid refines MOEA/D's subproblems; it needs algorithm moead, got {config.algorithm!r}")
    if len(config.hybrid.extreme_step_size) != 2:  # (time, energy)
        raise ConfigError(f"hybrid: extreme_step_size needs one value per objective (time, energy), "
                          f"got {list(config.hybrid.extreme_step_size)}")
    if not config.scenes:
        raise ConfigError("scenes must name at least one scene")
    if not config.seeds:
        raise ConfigError("seeds must list at least one seed")
    for s in config.seeds:
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s < 2**32:
            raise ConfigError(f"seeds must be integers in [0, 2^32), got {s!r}")
    if len(set(config.seeds)) != len(config.seeds):
        raise ConfigError("seeds lists a seed twice")
    if config.algorithm not in ALGORITHM_NAMES:
        raise ConfigError(f"unknown algorithm {config.algorithm!r}; choose from {', '.join(ALGORITHM_NAMES)}")
    if config.population < 4:
        raise ConfigError(f"population must be at least 4, got {config.population}")
    if config.generations < 1:
        raise ConfigError(f"generations must be at least 1, got {config.generations}")
    if config.chunk < 1:
        raise ConfigError(f"chunk must be at least 1, got {config.chunk}")
    if config.n_waypoints < 1:
        raise ConfigError(f"n_waypoints must be at least 1, got {config.n_waypoints}")
    if not 0 < config.h_min < config.h_max:
        raise ConfigError(f"need 0 < h_min < h_max, got h_min={config.h_min}, h_max={config.h_max}")
    if not config.dq_max > 0:
        raise ConfigError(f"dq_max must be positive, got {config.dq_max}")
    if config.initialisation not in INITIALISATIONS:
        raise ConfigError(f"unknown initialisation {config.initialisation!r}; choose from {', '.join(INITIALISATIONS)}")
    if config.init_noise < 0:
        raise ConfigError(f"init_noise must be >= 0, got {config.init_noise}")
    if not config.init_duration > 0:
        raise ConfigError(f"init_duration must be positive, got {config.init_duration}")
    if config.reference_point:
        if len(config.reference_point) != 2:
            raise ConfigError(f"reference_point must be (time_s, energy_J), got {list(config.reference_point)}")
        for v in config.reference_point:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"reference_point entries must be positive numbers, got {list(config.reference_point)}")
    if config.planner_trees < 1:
        raise ConfigError(f"planner_trees must be at least 1, got {config.planner_trees}")
    p = config.planner
    for name in ("max_nodes", "max_iterations"):
        if getattr(p, name) < 2:
            raise ConfigError(f"planner.{name} must be at least 2, got {getattr(p, name)}")
    for name in ("step", "resolution", "shortcut_max_length"):
        if not getattr(p, name) > 0:
            raise ConfigError(f"planner.{name} must be positive, got {getattr(p, name)}")
    if not 0 <= p.goal_bias <= 1:
        raise ConfigError(f"planner.goal_bias must be in [0, 1], got {p.goal_bias}")
    if p.attraction < 0 or p.shortcut_iterations < 0:
        raise ConfigError("planner.attraction and planner.shortcut_iterations must be >= 0")
    if config.problem.backend == "mjx" and config.problem.samples_per_segment > 64:
        raise ConfigError("problem.samples_per_segment > 64 with the mjx backend would not fit in memory")
