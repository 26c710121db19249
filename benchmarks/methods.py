"""The four methods and hybrid's ablations on the shipped scenes, at equal evaluations and at equal wall time.

direct, incremental, two_layer (thesis chapter 6) and hybrid (ur5jax.refine), and hybrid
with one component changed at a time:
- "hybrid -refine": the trees' first population, plain MOEA/D (no gradient refinement);
- "hybrid -boundary passes": the first pass over all subproblems only, none on the
  boundary subproblems later;
- "hybrid -trees (straight)": refinement from the straight line plus noise (no HRRT);
- "hybrid -incremental (direct)": all of hybrid on the direct encoding, where the tree
  paths enter exactly (the incremental one clips their steps to dq_max).
Every variant runs the scene's seeds as one vmapped batch (as the sweep does), with the
sweep's settings of the chosen preset; all variants of a scene share one reference point
(the sweep's: 2 x the time and 3 x the energy of the straight-line path).

Two budgets:
- equal evaluations: each thesis method runs G generations, P (1 + G) path evaluations.
  One refinement step evaluates its rows with their gradient, which costs r times an
  evaluation; r is measured here on each scene (one jitted value-and-gradient of the
  seeded population beside one evaluation of it, timed in turns, fastest of 9, same
  process).  A pass of S steps over k rows therefore counts k (S r + 1) evaluations
  (refine.refinement_cost), and a hybrid variant runs the largest number of generations
  (a multiple of 10) whose evaluations and passes fit into P (1 + G).  HRRT planning
  counts no path evaluations, for two_layer as for hybrid.
- equal wall time: W = direct's wall time for G generations; every variant then runs
  chunks of 10 generations while the clock says the next one fits into W (the slowest
  chunk after the first as its estimate), its set-up included (HRRT planning as the sweep does it: two_layer's plan once per
  scene, hybrid's trees for every seed, each timed apart); the wall column says what it
  took.  Compilation is not counted (printed apart).
MOEA/D runs with its defaults (CDP, Tchebycheff, sequential replacement) in every variant.

Printed per scene and budget: generations, path evaluations (gradient steps as r
evaluations), wall s, median hypervolume [min, max] over the seeds, the median of the
fastest feasible path's time and of the least energy, how many seeds found a feasible
path and the smallest feasible share of a final population; then the issue's targets,
and a figure of the four methods' fronts per scene (median-hypervolume seed, equal
evaluations).

    python -m benchmarks.methods [--full] [--scenes thesis,shelf,narrow_gap] [--seeds 5]
                                 [--generations G] [--variants NAMES] [--budgets evaluations,wall]
                                 [--figure docs/methods_fronts.png] [--json FILE [--resume]]

--json writes every run after it ends; --resume keeps the runs a file already holds (same
settings, same device: the file says which) and runs only the rest, so that a machine
whose commands are cut off after a few minutes (a scene at the thesis size takes longer
than one such command) finishes the benchmark over several commands; --variants limits a
command to some variants and --budgets to one budget (an equal-wall-time run also needs
direct's equal-evaluations run, which then runs first).  The targets are printed for each
scene and budget whose four methods have run (the ablations' column where they have
too), the figure for the scenes whose four methods have run at equal evaluations.

The default is the reduced size for a CPU (preset quick: P = 40, N = 8, K = 4; G = 500,
16 HRRT trees per seed); --full is the thesis size (preset thesis: P = 50, G = 2000,
N = 27, K = 8, 64 trees) for a GPU.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import OneLineParser, device_name, precision, print_table
from ur5jax import compiler, hrrt, methods, optim
from ur5jax import config as config_lib
from ur5jax.metrics import hypervolume
from ur5jax.optim import moead
from ur5jax.refine import HybridConfig, refinement_cost
from ur5jax.refine import run as run_hybrid
from ur5jax.results import atomic_write_text
from ur5jax.report import COLOURS
from ur5jax.robot import load_robot
from ur5jax.scene import get_scene
from ur5jax.sweep import hybrid_trees, scene_reference_point, use_compile_cache


@dataclasses.dataclass(frozen=True)
class Variant:
    """name; method (of methods.METHODS); first population; refinement: "default" (the
    configuration's), "first" (the first pass only: no boundary pass, no start copies) or None
    (plain MOEA/D)."""

    name: str
    method: str
    initialisation: str
    refinement: str | None


THESIS = [Variant(name, name, "straight", None) for name in config_lib.METHODS]
HYBRID = Variant("hybrid", "hybrid", "trees", "default")
ABLATIONS = [
    Variant("hybrid -refine", "hybrid", "trees", None),
    Variant("hybrid -boundary passes", "hybrid", "trees", "first"),
    Variant("hybrid -trees (straight)", "hybrid", "straight", "default"),
    Variant("hybrid -incremental (direct)", "direct", "trees", "default"),
]
VARIANTS = THESIS + [HYBRID] + ABLATIONS
HEADER = ["scene", "budget", "variant", "gens", "evaluations", "wall s", "HV median [min, max]",
          "fastest s", "least J", "feasible seeds", "pop. feasible (min)"]
"""The columns of the table of runs (`_row`)."""
CHUNK = 10  # generations per compiled call (refine.run places the passes by generation)


def gradient_cost_ratio(method: methods.Method, x, repeats: int = 9) -> float:
    """r: seconds of one value-and-gradient of the population's scalarised loss over
    seconds of one evaluation of it (x (rows, n)), jitted; the two are timed in turns and
    the fastest of `repeats` of each kept, so that a change of load on a shared machine
    meets both alike."""
    weights = jnp.full((x.shape[0], 2), 0.5, x.dtype)

    def loss(x):
        f, cv = method.evaluate(x)
        return jnp.sum(moead.scalarise(f, weights, jnp.zeros(2, x.dtype), jnp.ones(2, x.dtype), "tchebycheff", 5.0)
                       + cv)

    functions = [compiler.jit(method.evaluate), compiler.jit(jax.value_and_grad(loss))]
    best = [float("inf")] * 2
    for fn in functions:
        jax.block_until_ready(fn(x))
    for _ in range(repeats):
        for k, fn in enumerate(functions):
            start = time.perf_counter()
            jax.block_until_ready(fn(x))
            best[k] = min(best[k], time.perf_counter() - start)
    return best[1] / best[0]


class Scene:
    """Everything one scene's variants share: methods, plan, reference point, keys."""

    def __init__(self, robot, name: str, cfg: config_lib.SweepConfig):
        self.cfg, self.name = cfg, name
        scene = get_scene(robot, name)
        plan_args = dict(n_trees=cfg.planner_trees, seed=cfg.seeds[0], config=cfg.planner, n_waypoints=cfg.n_waypoints)
        hrrt.plan(robot, scene, **plan_args)  # compiles
        start = time.perf_counter()
        self.plan = hrrt.plan(robot, scene, **plan_args)
        self.plan_s = time.perf_counter() - start
        self.methods = {
            m: methods.prepare(robot, scene, m, n_waypoints=cfg.n_waypoints, problem_config=cfg.problem,
                               dq_max=cfg.dq_max, h_min=cfg.h_min, h_max=cfg.h_max, plan=self.plan)
            for m in config_lib.ALL_METHODS
        }
        jax.block_until_ready(hybrid_trees(robot, scene, cfg))  # compiles
        start = time.perf_counter()
        self.trees = jax.block_until_ready(hybrid_trees(robot, scene, cfg))  # (S, T, N, 6), (S,)
        self.trees_s = time.perf_counter() - start
        self.reference = scene_reference_point(robot, scene, cfg)
        keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(cfg.seeds, jnp.uint32))
        self.init_keys = jax.vmap(lambda k: jax.random.split(k)[0])(keys)
        self.run_keys = jax.vmap(lambda k: jax.random.split(k)[1])(keys)
        self.compile_s = 0.0
        self.compiled = {}

    def options(self) -> moead.MOEADOptions:
        """MOEA/D's defaults with the scene's reference point (the same for every run length)."""
        return optim.make_options("moead", reference_point=tuple(self.reference))

    def compile(self, variant: Variant):
        """(first population, init, chunk) compiled for the batch of seeds."""
        if variant.name in self.compiled:
            return self.compiled[variant.name]
        cfg, m = self.cfg, self.methods[variant.method]
        lower, upper = m.encoding.lower, m.encoding.upper

        def first(key, trees):
            return methods.initial_population(m, key, cfg.population, initialisation=variant.initialisation,
                                              noise=cfg.init_noise, duration=cfg.init_duration, trees=trees)

        def init(key, x, options):
            return optim.init(key, m.evaluate, lower, upper, algorithm="moead", population=cfg.population,
                              options=options, initial_x=x)

        def advance(state, start, options):
            if variant.refinement:
                return run_hybrid(state, start, m.evaluate, lower, upper, generations=CHUNK, options=options,
                                  config=self.refinement(variant))
            return optim.run(state, m.evaluate, lower, upper, generations=CHUNK, options=options, start=start)

        options = self.options()
        begin = time.perf_counter()
        first_c = compiler.jit(jax.vmap(first)).lower(self.init_keys, self.trees).compile()
        x0 = first_c(self.init_keys, self.trees)
        init_c = compiler.jit(jax.vmap(init, in_axes=(0, 0, None))).lower(self.run_keys, x0, options).compile()
        state = init_c(self.run_keys, x0, options)
        chunk_c = compiler.jit(jax.vmap(advance, in_axes=(0, None, None))).lower(state, jnp.int32(0), options).compile()
        self.compile_s += time.perf_counter() - begin
        self.compiled[variant.name] = (first_c, init_c, chunk_c)
        return self.compiled[variant.name]

    def take_compile_s(self) -> float:
        """Seconds compiled since the last call."""
        seconds, self.compile_s = self.compile_s, 0.0
        return seconds

    def run(self, variant: Variant, generations: int | None = None, seconds: float | None = None) -> dict:
        """One batch of seeds, timed: set-up (HRRT planning), first population and init, then
        chunks of CHUNK generations: `generations` of them (a multiple of CHUNK), or, with
        `seconds`, as many as the clock allows (`next_chunk_fits`)."""
        first_c, init_c, chunk_c = self.compile(variant)
        options = self.options()
        setup = self.setup_s(variant)
        start = time.perf_counter()
        state = jax.block_until_ready(init_c(self.run_keys, first_c(self.init_keys, self.trees), options))
        first_s = time.perf_counter() - start
        chunk_s, done = [], 0
        while (done < generations) if seconds is None else \
                next_chunk_fits(setup + time.perf_counter() - start, chunk_s, seconds):
            begin = time.perf_counter()
            state, _ = jax.block_until_ready(chunk_c(state, jnp.int32(done), options))
            chunk_s.append(time.perf_counter() - begin)
            done += CHUNK
        wall = setup + time.perf_counter() - start
        record = self.summarise(variant, jax.device_get(state), done, wall)
        return {**record, "setup_s": setup, "first_s": first_s, "chunk_s": float(np.mean(chunk_s)) if chunk_s else 0.0}

    def setup_s(self, variant: Variant) -> float:
        """Seconds of planning a variant's run needs before its first population: two_layer's
        plan (once per scene), hybrid's trees (every seed's)."""
        if variant.method == "two_layer":
            return self.plan_s
        return self.trees_s if variant.initialisation == "trees" else 0.0

    def refinement(self, variant: Variant) -> HybridConfig | None:
        """The refinement settings of `variant` (None: no passes)."""
        if variant.refinement == "first":  # no boundary pass within any run of this benchmark, no start copies
            return dataclasses.replace(self.cfg.hybrid, refine_every=10**9, fast_start_steps=0, energy_start_steps=0)
        return self.cfg.hybrid if variant.refinement else None

    def cost(self, variant: Variant, generations: int) -> tuple[int, int]:
        """(plain, value-and-gradient) evaluations of `generations` generations, in rows."""
        config = self.refinement(variant)
        plain, gradient = (0, 0) if config is None else refinement_cost(
            self.cfg.population, 2, 0, generations, config)
        return self.cfg.population * (1 + generations) + plain, gradient

    def summarise(self, variant: Variant, state, generations: int, wall: float) -> dict:
        cfg = self.cfg
        forward, gradient = self.cost(variant, generations)
        fronts, volumes, fastest, least, feasible_share = [], [], [], [], []
        for i in range(len(cfg.seeds)):
            valid = np.asarray(state.archive.valid[i])
            front = np.asarray(state.archive.f[i])[valid]
            front = front[np.argsort(front[:, 0])]
            fronts.append(front.tolist())
            volumes.append(float(hypervolume(front, self.reference)) if len(front) else 0.0)
            fastest.append(float(front[:, 0].min()) if len(front) else float("inf"))
            least.append(float(front[:, 1].min()) if len(front) else float("inf"))
            feasible_share.append(float(np.mean(np.asarray(state.cv[i]) <= 0)))
        return dict(variant=variant.name, generations=generations, forward=forward, gradient=gradient,
                    wall_s=wall, hypervolume=volumes, fastest=fastest, least_energy=least,
                    feasible_share=feasible_share, fronts=fronts)


def next_chunk_fits(spent: float, chunk_s: list[float], seconds: float) -> bool:
    """Whether a run that has spent `spent` s, its chunks having taken `chunk_s`, may
    start one more within `seconds`: the slowest chunk after the first bounds the next
    (a boundary pass makes its chunk slower).  The first chunk bounds it only while no
    other has run: it holds hybrid's pass over every subproblem and the start copies,
    which never come again (one NVIDIA H200, `thesis`, solved from two runs' mean chunk
    times: about 0.64 s against 0.022 s for a later one, and with it as the bound hybrid
    stopped at 1.6 s of W = 2.3 s)."""
    return spent + max(chunk_s[1:] or chunk_s[:1] or [0.0]) <= seconds


def equal_evaluations(scene: "Scene", variant: Variant, ratio: float) -> int:
    """The largest multiple of CHUNK of generations whose plain evaluations plus r times
    the value-and-gradient ones fit into the thesis methods' P (1 + G)."""
    def cost(g):
        plain, gradient = scene.cost(variant, g)
        return plain + ratio * gradient

    budget, g = scene.cfg.population * (1 + scene.cfg.generations), 0
    while cost(g + CHUNK) <= budget:
        g += CHUNK
    return g


def _row(scene: str, budget: str, record: dict, ratio: float) -> list:
    hv = np.asarray(record["hypervolume"])
    return [scene, budget, record["variant"], record["generations"],
            int(record["forward"] + ratio * record["gradient"]), record["wall_s"],
            f"{np.median(hv):.4g} [{hv.min():.4g}, {hv.max():.4g}]", float(np.median(record["fastest"])),
            float(np.median(record["least_energy"])), f"{sum(np.isfinite(record['fastest']))}/{hv.size}",
            f"{100 * min(record['feasible_share']):.0f}%"]


EVALUATIONS, WALL = "equal evaluations", "equal wall time"
DIRECT = next(v for v in THESIS if v.name == "direct")


def select_variants(spec: str | None) -> list[Variant]:
    """The variants named in `spec` (comma-separated, as printed; None or "": all), in VARIANTS' order."""
    if not spec:
        return list(VARIANTS)
    names = [name.strip() for name in spec.split(",")]
    known = [v.name for v in VARIANTS]
    for name in names:
        if name not in known:
            raise ValueError(f"unknown variant {name!r}; choose from {', '.join(known)}")
    return [v for v in VARIANTS if v.name in names]


def select_budgets(spec: str) -> tuple[str, ...]:
    """The budgets named in `spec` ("evaluations" and/or "wall", comma-separated)."""
    names = {"evaluations": EVALUATIONS, "wall": WALL}
    given = [b.strip() for b in spec.split(",")]
    if any(b not in names for b in given):
        raise ValueError(f"--budgets takes evaluations and/or wall, got {spec!r}")
    return tuple(names[b] for b in names if b in given)


def pending(selected: list[Variant], scene_records: dict,
            budgets: tuple[str, ...] = (EVALUATIONS, WALL)) -> tuple[list[Variant], list[Variant]]:
    """(equal-evaluations, equal-wall-time) runs of one scene still to do: the selected
    variants that `scene_records` ({budget: {variant: record}}) lacks, in the chosen
    `budgets`, with direct's equal-evaluations run first when a wall-time run needs its W
    and it is missing."""
    done_evals, done_wall = scene_records.get(EVALUATIONS, {}), scene_records.get(WALL, {})
    evals = [v for v in selected if v.name not in done_evals] if EVALUATIONS in budgets else []
    wall = [v for v in selected if v.name not in done_wall] if WALL in budgets else []
    if wall and DIRECT.name not in done_evals and DIRECT not in evals:
        evals.insert(0, DIRECT)
    return evals, wall


def load_runs(path: str, settings: dict) -> tuple[dict, dict]:
    """(records {(scene, budget): {variant: record}}, per-scene measurements) of an earlier
    run's JSON, refused (ValueError, one line) unless it was written with the same
    `settings` (preset, generations, trees, seeds, hybrid settings, device, precision, jax):
    equal wall time compares only runs of one machine."""
    try:
        with open(path) as handle:
            data = json.load(handle)
    except (OSError, ValueError) as err:
        raise ValueError(f"--resume: cannot read {path}: {str(err).splitlines()[0]}") from None
    if not isinstance(data, dict) or "scenes" not in data or "runs" not in data:
        raise ValueError(f"--resume: {path} is not a benchmarks.methods file with per-scene measurements")
    for key, value in json.loads(json.dumps(settings)).items():
        if data.get(key) != value:
            raise ValueError(f"--resume: {path} was written with {key} {data.get(key)!r}, this run has {value!r}; "
                             "give another --json")
    records = {}
    try:
        for run in data["runs"]:
            run = dict(run)
            records.setdefault((run.pop("scene"), run.pop("budget")), {})[run["variant"]] = run
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"--resume: {path} holds a run without its scene, budget or variant") from None
    return records, data["scenes"]


def complete_runs(records: dict, scenes: list[str]) -> tuple[dict, list[str], list[str]]:
    """(records of the (scene, budget) pairs of `scenes` whose four methods have run, in
    that order; "scene, budget" of the others; the scenes whose four methods have run at
    equal evaluations, for the figure)."""
    complete, missing = {}, []
    for key in ((s, b) for s in scenes for b in (EVALUATIONS, WALL)):
        by_variant = records.get(key, {})
        if all(m in by_variant for m in config_lib.ALL_METHODS):  # the ablations may come later
            complete[key] = by_variant
        else:
            missing.append(", ".join(key))
    return complete, missing, [s for s in scenes if (s, EVALUATIONS) in complete]


def scene_rows(name: str, records: dict, info: dict) -> list[list]:
    """The table's rows of one scene, its variants in VARIANTS' order."""
    rows = []
    for budget in (EVALUATIONS, WALL):
        label = "evaluations" if budget == EVALUATIONS else f"wall {info.get('wall_budget', float('nan')):.1f} s"
        by_variant = records.get((name, budget), {})
        rows += [_row(name, label, by_variant[v.name], info["ratio"]) for v in VARIANTS if v.name in by_variant]
    return rows


def scene_note(name: str, records: dict, info: dict) -> str:
    """One line of a scene's measurements: r, hybrid's generations at equal evaluations, W,
    the planning seconds (of the last command that ran the scene; each run keeps its own
    set-up seconds) and the compile seconds of all its commands."""
    hybrid = records.get((name, EVALUATIONS), {}).get("hybrid")
    return (f"{name}: r = {info['ratio']:.1f} (value-and-gradient / evaluation of {info['rows']} paths), "
            + (f"hybrid {hybrid['generations']} generations at equal evaluations, " if hybrid else "")
            + (f"W = {info['wall_budget']:.1f} s, " if "wall_budget" in info else "")
            + f"HRRT plan {info['plan_s']:.1f} s (trees {info['trees_s']:.1f} s), compile {info['compile_s']:.0f} s")


def targets(records: dict) -> list[list]:
    """The issue's targets per scene and budget (each with the four methods' runs): hybrid's
    median hypervolume above each thesis method's, its fastest path no slower than
    two_layer's, its least energy no higher than incremental's (medians), every seed's
    final population feasible; and the best ablation's median hypervolume beside hybrid's
    ("not run" where no ablation has)."""
    rows = []
    for (scene, budget), by_variant in records.items():
        med = {name: {key: float(np.median(r[key])) for key in ("hypervolume", "fastest", "least_energy")}
               for name, r in by_variant.items()}
        hybrid = med["hybrid"]
        best_other = max(med[name]["hypervolume"] for name in config_lib.METHODS)
        ablation = max(((v["hypervolume"], k) for k, v in med.items() if k.startswith("hybrid -")), default=None)
        rows.append([scene, budget,
                     "yes" if hybrid["hypervolume"] > best_other else f"no ({hybrid['hypervolume']:.4g} vs {best_other:.4g})",
                     "yes" if hybrid["fastest"] <= med["two_layer"]["fastest"] else
                     f"no ({hybrid['fastest']:.3g} vs {med['two_layer']['fastest']:.3g})",
                     "yes" if hybrid["least_energy"] <= med["incremental"]["least_energy"] else
                     f"no ({hybrid['least_energy']:.4g} vs {med['incremental']['least_energy']:.4g})",
                     "yes" if min(by_variant["hybrid"]["feasible_share"]) == 1.0 else "no",
                     "not run" if ablation is None else
                     f"{ablation[1]}: {ablation[0]:.4g}" + (" (above hybrid)" if ablation[0] > hybrid["hypervolume"] else "")])
    return rows


def plot_fronts(records: dict, scenes: list[str], path: Path) -> None:
    """One panel per scene: the front of each method's median-hypervolume seed, equal evaluations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

    fig, axes = plt.subplots(1, len(scenes), figsize=(4.6 * len(scenes), 4.0), squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        for name in config_lib.ALL_METHODS:
            record = records[(scene, EVALUATIONS)][name]
            order = np.argsort(record["hypervolume"])
            median_seed = int(order[len(order) // 2])
            front = np.asarray(record["fronts"][median_seed])
            if len(front):
                ax.plot(front[:, 0], front[:, 1], "o-", ms=3, lw=1.2, color=COLOURS[name],
                        label=f"{name} (HV {record['hypervolume'][median_seed]:.4g})")
            else:  # the median seed found no feasible path: say so rather than leave the method out
                ax.plot([], [], "o-", ms=3, lw=1.2, color=COLOURS[name], label=f"{name} (no feasible path)")
        ax.set_title(scene)
        ax.set_xlabel("running time (s)")
        ax.set_ylabel("energy (J)")
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))   # 0.5, 1, 2, 5, 10 s, plain numbers
        ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Fronts at equal path evaluations (median-hypervolume seed of each method)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None):
    parser = OneLineParser("benchmarks.methods", description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="the thesis size (preset thesis), for a GPU")
    parser.add_argument("--scenes", default="thesis,shelf,narrow_gap")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--generations", type=int, help="G (default 500, with --full 2000)")
    parser.add_argument("--trees", type=int, help="HRRT trees per seed (default 16, with --full 64)")
    parser.add_argument("--variants", help="comma-separated variants to run (default all: "
                        + ", ".join(v.name for v in VARIANTS) + ")")
    parser.add_argument("--budgets", default="evaluations,wall", help="evaluations and/or wall (default both)")
    parser.add_argument("--figure", default="docs/methods_fronts.png")
    parser.add_argument("--json", help="also write every run (fronts included) to this JSON file, after each run")
    parser.add_argument("--resume", action="store_true", help="keep the runs already in --json (same settings, "
                        "device and jax) and run only the missing ones; a file not there yet starts afresh")
    parser.add_argument("--compile-cache", metavar="DIR", help="JAX's persistent compilation cache, as the "
                        "sweep's: a folder, or 'off' (default: $JAX_COMPILATION_CACHE_DIR if set, else "
                        "~/.cache/ur5jax/jax)")
    args = parser.parse_args(argv)
    if args.resume and not args.json:
        parser.error("--resume needs --json FILE")
    if args.json:
        if Path(args.json).exists() and not args.resume:
            parser.error(f"--json {args.json} exists; add --resume to keep its runs, or give another file")
        folder = Path(args.json).resolve().parent
        if not folder.is_dir() or not os.access(folder, os.W_OK):
            parser.error(f"--json {args.json}: {folder} is not a writable folder")
    for flag, value in (("--seeds", args.seeds), ("--generations", args.generations), ("--trees", args.trees)):
        if value is not None and value < 1:
            parser.error(f"{flag} must be a positive integer, got {value}")
    try:
        selected = select_variants(args.variants)
        budgets = select_budgets(args.budgets)
    except ValueError as err:
        parser.error(str(err))
    from tqdm import tqdm

    use_compile_cache(args.compile_cache)
    preset = "thesis" if args.full else "quick"
    generations = args.generations or (2000 if args.full else 500)
    trees = args.trees or (64 if args.full else 16)
    cfg = config_lib.build(preset, None, ["--seeds", ",".join(map(str, range(args.seeds))), "--generations",
                                          str(generations), "--planner_trees", str(trees)])
    robot = load_robot()
    scenes = list(dict.fromkeys(name.strip() for name in args.scenes.split(",")))  # once each, in order
    for name in scenes:
        try:
            get_scene(robot, name)
        except ValueError as err:
            parser.error(f"--scenes: {str(err).splitlines()[0]}")
    settings = {"preset": preset, "generations": cfg.generations, "trees": trees, "seeds": list(cfg.seeds),
                "hybrid": dataclasses.asdict(cfg.hybrid), "device": device_name(), "precision": precision(),
                "jax": jax.__version__}
    records, measured = {}, {}
    if args.resume and Path(args.json).exists():
        try:
            records, measured = load_runs(args.json, settings)
        except ValueError as err:
            parser.error(str(err))
    elif args.resume:
        print(f"--resume: {args.json} is not there yet; starting it")
    todo = {name: pending(selected, {b: records.get((name, b), {}) for b in (EVALUATIONS, WALL)}, budgets)
            for name in scenes}
    with tqdm(total=sum(len(e) + len(w) for e, w in todo.values()), desc="benchmarks.methods", unit="run") as bar:
        for name in scenes:
            evals, wall = todo[name]
            if not evals and not wall:
                continue
            scene = Scene(robot, name, cfg)
            info = measured.setdefault(name, {"compile_s": 0.0})
            if "ratio" not in info:  # once per scene, kept by --resume so that the budgets stay the same
                sample = scene.compile(HYBRID)[0](scene.init_keys, scene.trees)
                sample = sample.reshape(-1, scene.methods["hybrid"].encoding.n_variables)
                info.update(ratio=gradient_cost_ratio(scene.methods["hybrid"], sample), rows=sample.shape[0])
            info.update(plan_s=scene.plan_s, trees_s=scene.trees_s)
            for budget, variants in ((EVALUATIONS, evals), (WALL, wall)):
                if budget == WALL and variants:
                    info["wall_budget"] = records[(name, EVALUATIONS)][DIRECT.name]["wall_s"]
                for variant in variants:
                    bar.set_postfix_str(f"{name}: {variant.name}, {budget}")
                    if budget == EVALUATIONS:
                        record = scene.run(variant, equal_evaluations(scene, variant, info["ratio"]))
                    else:
                        record = scene.run(variant, seconds=info["wall_budget"])
                    records.setdefault((name, budget), {})[variant.name] = record
                    info["compile_s"] += scene.take_compile_s()
                    if args.json:  # after every run, so that a time limit keeps the finished ones
                        write_json(args.json, settings, measured, records)
                    bar.update(1)
            print_table(f"{name}, as it finished", HEADER, scene_rows(name, records, info))
            print(scene_note(name, records, info))

    shown = [name for name in scenes if name in measured]
    print_table(f"{len(cfg.seeds)} seeds per scene, preset {preset} (P = {cfg.population}, G = {cfg.generations}, "
                f"N = {cfg.n_waypoints}, K = {cfg.problem.samples_per_segment}, {trees} HRRT trees), hybrid "
                f"{cfg.hybrid.refine_steps} steps of {cfg.hybrid.step_size} on all subproblems first, "
                f"{cfg.hybrid.extreme_steps} on the boundary ones every {cfg.hybrid.refine_every} generations, "
                f"{cfg.hybrid.constraint}; jax {jax.__version__} on {device_name()}, {precision()}",
                HEADER, [row for name in shown for row in scene_rows(name, records, measured[name])])
    for name in shown:
        print(scene_note(name, records, measured[name]))
    complete, missing, drawn = complete_runs(records, shown)
    if complete:
        print_table("Targets (medians over seeds)", ["scene", "budget", "HV above the thesis methods",
                                                      "fastest <= two_layer", "least energy <= incremental",
                                                      "all feasible", "best ablation's HV"], targets(complete))
    if missing:
        print(f"no targets for {'; '.join(missing)}: not all four methods have run (--resume runs the rest)")
    if drawn:
        plot_fronts(records, drawn, Path(args.figure))
        print(f"figure: {args.figure}" + (f" ({', '.join(drawn)}; the other scenes lack a method)"
                                          if len(drawn) < len(shown) else ""))


def write_json(path: str, settings: dict, measured: dict, records: dict) -> None:
    """Every run so far (fronts included), with the settings, the device and each scene's
    measurements (r, W, planning and compile seconds); written as the sweep writes its
    files (`results.atomic_write_text`), so that a run stopped while writing leaves the
    previous file whole."""
    atomic_write_text(path, json.dumps({
        **settings, "scenes": measured,
        "notes": [scene_note(name, records, info) for name, info in measured.items()],
        "runs": [{"scene": s, "budget": b, **r} for (s, b), rs in records.items() for r in rs.values()]}))


if __name__ == "__main__":
    main()
