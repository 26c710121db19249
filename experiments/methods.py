"""Chapter 6: every method on the thesis scene over several seeds, beside the thesis.

    python -m experiments.methods [--full] [--out DIR] [--seeds 0,1,2,3,4] [--fresh] [--SWEEP-KEY VALUE ...]

Runs the sweep (`ur5jax.sweep`, in this process) with every method it knows
(ur5jax.config.ALL_METHODS: the thesis's direct, incremental, two_layer, then hybrid and
any method added there later) on the thesis scene: by default the sweep's `quick` preset (population 40, 150
generations, N = 8, K = 4), with --full its `thesis` preset (the thesis's 50 x 2000,
N = 27, K = 8; for a GPU), both over seeds 0..4 (at least 5 seeds: the exact one-sided
rank test of two samples of 5 reaches p = 1/252).  Any other `--key value` is a sweep
override (`--methods direct,incremental`, `--algorithm nsga2`, `--problem.collision
false`, ...), validated before any work; the sweep's folder is DIR/sweep and resumes as
the sweep does (--fresh replaces it).

From the sweep's runs (DIR/sweep/groups/*/result.json, which keep the per-generation
history), per method: the median and spread (interquartile range, min-max) across seeds
of the final front's hypervolume against the scene's one reference point (the sweep's:
2 x the time and 3 x the energy of the straight-line seed path, the same for all
methods), the extremes of each front (shortest time, least energy), the feasible rate
(feasible members of the final population, and seeds with a non-empty feasible front),
and the run time beside the thesis's MATLAB times (ur5jax.thesis), naming the CPU or GPU.

The thesis's claims, tested, each reported as holds / does not hold / not decided:
- two_layer's front is worse than direct's, and incremental converges better than
  direct: an exact one-sided Mann-Whitney U test of the seeds' final hypervolumes
  (`rank_sum_p_value`), at ALPHA = 0.05 each way: "holds" if the claimed direction is
  significant, "does not hold" if the opposite one is, else "not decided".
- two_layer runs far faster than direct: the seeds of one method run as one vmapped
  batch with one wall time, so there is one timing per method and no rank test; it holds
  when direct's run time (compilation excluded) is at least FAR = 2 times two_layer's
  (HRRT planning included), and does not hold otherwise.  The thesis measured 24x.

Writes fronts.png (every method's fronts on one figure), hypervolume.png (median and
min-max band against the generation), table.md, table.json; DIR/sweep holds the sweep's
own outputs (summary.json, report.md, ...).
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from experiments import cli
from ur5jax import config as config_lib
from ur5jax import sweep, thesis
from ur5jax.report import COLOURS

NAME = "methods"
MIN_SEEDS = 5
DEFAULT_SEEDS = "0,1,2,3,4"
ALPHA = 0.05
FAR = 2.0


def parse_args(argv):
    """(args, sweep argv): the sweep's arguments are built and validated here."""

    def options(parser):
        parser.add_argument("--seeds", default=DEFAULT_SEEDS, help=f"sweep seeds, at least {MIN_SEEDS} (default %(default)s)")
        parser.add_argument("--fresh", action="store_true", help="replace an earlier sweep in DIR/sweep")

    args, rest = cli.parse(NAME, "Every method on the thesis scene over seeds, beside the thesis (chapter 6).", (),
                           argv, options=options, passthrough=True)
    taken = sorted({a.split("=")[0] for a in rest} & {"--preset", "--config", "--resume", "--distributed"})
    if taken:
        raise cli.BadInput(f"{taken[0]}: methods runs the sweep itself (preset quick, or thesis with --full)")
    preset = "thesis" if args.full else "quick"
    overrides = ["--methods", ",".join(config_lib.ALL_METHODS), "--seeds", args.seeds, *rest]
    try:
        cfg = config_lib.build(preset, None, overrides)
    except config_lib.ConfigError as err:
        raise cli.BadInput(str(err)) from None
    if len(cfg.seeds) < MIN_SEEDS:
        raise cli.BadInput(f"--seeds must list at least {MIN_SEEDS} seeds for the rank tests, got {len(cfg.seeds)}")
    args.sweep_argv = ["--preset", preset, "--out", str(args.out / "sweep"), *(["--fresh"] if args.fresh else []),
                       *overrides]
    return args


def run(args):
    """The sweep, then its analysis; the sweep's exit status if it refused its input
    (it said why in one line and wrote nothing)."""
    code = sweep.main(args.sweep_argv)
    return code if code else analyse(args.out)


def main(argv=None) -> int:
    return cli.main(NAME, parse_args, run, argv)


# ---------------------------------------------------------------------------- statistics


def midranks(values: np.ndarray) -> np.ndarray:
    """Ranks 1..n of `values`, ties given the mean of the ranks they share."""
    _, inverse, counts = np.unique(values, return_inverse=True, return_counts=True)
    ends = np.cumsum(counts)
    return ((ends - counts + 1 + ends) / 2.0)[inverse]


def rank_sum_p_value(a, b) -> float:
    """Exact one-sided p-value that sample `a` tends to exceed sample `b` (Mann-Whitney U).

    Mann & Whitney 1947: under H0 (both from one distribution) every split of the pooled
    midranks into |a| and |b| values is equally likely; the p-value is the share of
    splits whose rank sum for `a` is at least the observed one (U_a = W_a - |a|(|a|+1)/2,
    the same ordering).  The null distribution is counted exactly, ties included, by a
    subset-sum recursion over the doubled (integer) midranks:
        ways[j, s] = number of j-subsets of the pooled values with doubled rank sum s.
    Exact in float64 while C(|a| + |b|, |a|) < 2^53 (up to about 25 + 25 seeds).
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    doubled = np.rint(2.0 * midranks(np.concatenate([a, b]))).astype(int)     # (n + m,)
    n, total = a.size, int(doubled.sum())
    ways = np.zeros((n + 1, total + 1))
    ways[0, 0] = 1.0
    for r in doubled:                        # 0/1 knapsack: each value joins a subset or not
        ways[1:, r:] = ways[1:, r:] + ways[:-1, : total + 1 - r]
    observed = int(doubled[:n].sum())
    return float(ways[n, observed:].sum() / math.comb(doubled.size, n))


def rank_verdict(claimed_larger, claimed_smaller) -> dict:
    """holds / does not hold / not decided for "the first sample tends to be larger"."""
    p_claim = rank_sum_p_value(claimed_larger, claimed_smaller)
    p_opposite = rank_sum_p_value(claimed_smaller, claimed_larger)
    verdict = "holds" if p_claim < ALPHA else "does not hold" if p_opposite < ALPHA else "not decided"
    return {"verdict": verdict, "test": "exact one-sided Mann-Whitney U on final hypervolume",
            "p_claimed_direction": p_claim, "p_opposite_direction": p_opposite}


# ---------------------------------------------------------------------------- analysis


def load_runs(sweep_dir) -> list[dict]:
    """Every run of the sweep, with its per-generation history (groups/*/result.json)."""
    summary = json.loads((sweep_dir / "summary.json").read_text())
    groups = {(r["method"], r["scene"]) for r in summary["runs"]}
    runs = []
    for method, scene in sorted(groups):
        runs += json.loads((sweep_dir / "groups" / f"{method}-{scene}" / "result.json").read_text())["runs"]
    return runs


def _spread(values) -> dict:
    values = np.asarray(values, float)
    return {"median": cli.finite(np.median(values)), "q25": cli.finite(np.quantile(values, 0.25)),
            "q75": cli.finite(np.quantile(values, 0.75)), "min": cli.finite(values.min()),
            "max": cli.finite(values.max())}


def method_stats(runs: list[dict]) -> dict:
    """Statistics of one (method, scene) across its seeds."""
    fronts = [np.asarray(r["front"], float).reshape(-1, 2) for r in runs]
    with_front = [f for f in fronts if len(f)]
    first = runs[0]
    run_s = first["wall_s"] - first["compile_s"] + first.get("planner_s", 0.0)
    return {
        "seeds": [r["seed"] for r in runs],
        "hypervolume": [r["hypervolume"] for r in runs],
        "hypervolume_stats": _spread([r["hypervolume"] for r in runs]),
        "shortest_time_s": _spread([f[:, 0].min() for f in with_front]) if with_front else None,
        "least_energy_J": _spread([f[:, 1].min() for f in with_front]) if with_front else None,
        "feasible_rate": _spread([r["n_feasible"] / r["population"] for r in runs]),
        "seeds_with_feasible_front": len(with_front),
        "front_points": _spread([len(f) for f in fronts]),
        "population": first["population"], "generations": first["generations"],
        "wall_s": first["wall_s"], "compile_s": first["compile_s"], "planner_s": first.get("planner_s", 0.0),
        "run_s": run_s, "batched_seeds": first["batched_seeds"], "devices": first["devices"],
        "evaluations": first["evaluations"],
        "thesis_matlab_s": thesis.THESIS_SECONDS.get(first["method"]),
        "thesis_collision_s": thesis.THESIS_COLLISION_SECONDS.get(first["method"]),
        # seconds per path evaluation, the thesis's over ours (all seeds of the batch count)
        "speedup_per_evaluation": (thesis.THESIS_SECONDS[first["method"]] / thesis.THESIS_PATH_EVALUATIONS
                                   / (run_s / (first["evaluations"] * first["batched_seeds"]))
                                   if first["method"] in thesis.THESIS_SECONDS and run_s > 0 else None),
    }


def claims(stats: dict) -> dict:
    """The thesis's chapter-6 claims on one scene (module docstring); methods not run: not decided."""
    out = {}

    def missing(*names):
        return {"verdict": "not decided", "test": f"needs {', '.join(names)} in the sweep"}

    if {"direct", "two_layer"} <= set(stats):
        ratio = stats["direct"]["run_s"] / stats["two_layer"]["run_s"]
        out["two_layer_faster"] = {"verdict": "holds" if ratio >= FAR else "does not hold",
                                   "test": f"direct's run time / two_layer's >= {FAR:g} (one batched timing each)",
                                   "ratio": ratio, "thesis_ratio": thesis.THESIS_SECONDS["direct"] / thesis.THESIS_SECONDS["two_layer"]}
        out["two_layer_worse"] = rank_verdict(stats["direct"]["hypervolume"], stats["two_layer"]["hypervolume"])
    else:
        out["two_layer_faster"], out["two_layer_worse"] = missing("direct", "two_layer"), missing("direct", "two_layer")
    if {"direct", "incremental"} <= set(stats):
        out["incremental_better"] = rank_verdict(stats["incremental"]["hypervolume"], stats["direct"]["hypervolume"])
    else:
        out["incremental_better"] = missing("direct", "incremental")
    for name, claim in out.items():
        claim["claim"] = thesis.THESIS_CLAIMS[name]
    return out


def analyse(out) -> cli.Outputs:
    """Tables and figures of the finished sweep in out/sweep."""
    sweep_dir = out / "sweep"
    runs = load_runs(sweep_dir)
    config = json.loads((sweep_dir / "config.json").read_text())
    scenes = list(dict.fromkeys(r["scene"] for r in runs))
    data = {"preset": config["preset"], "population": config["population"], "generations": config["generations"],
            "n_waypoints": config["n_waypoints"], "samples_per_segment": config["problem"]["samples_per_segment"],
            "algorithm": config["algorithm"], "seeds": config["seeds"], "device": cli.device_name(),
            "alpha": ALPHA, "scenes": {}}
    for scene in scenes:
        mine = [r for r in runs if r["scene"] == scene]
        stats = {m: method_stats([r for r in mine if r["method"] == m]) for m in dict.fromkeys(r["method"] for r in mine)}
        data["scenes"][scene] = {"reference_point": mine[0]["reference_point"], "methods": stats, "claims": claims(stats)}
    outputs = cli.Outputs(out)
    outputs.figure("fronts.png", plot_fronts(runs, scenes))
    outputs.figure("hypervolume.png", plot_hypervolume(runs, scenes))
    outputs.table(table_markdown(data), data)
    return outputs


# ---------------------------------------------------------------------------- outputs


def _range(stats, digits=".3g") -> str:
    if stats is None:
        return "-"
    return f"{stats['median']:{digits}} [{stats['min']:{digits}}, {stats['max']:{digits}}]"


def table_markdown(data: dict) -> str:
    parts = [
        "# Chapter 6: the methods on the thesis scene",
        f"Sweep preset `{data['preset']}`: {data['algorithm']}, population {data['population']}, "
        f"{data['generations']} generations, N = {data['n_waypoints']}, K = {data['samples_per_segment']}, seeds "
        f"{', '.join(map(str, data['seeds']))}; measured on {data['device']}.  Cells: median [min, max] across seeds.",
    ]
    for scene, block in data["scenes"].items():
        ref = ", ".join(f"{v:.4g}" for v in block["reference_point"])
        quality = [[m, _range(s["hypervolume_stats"], ".4g"),
                    f"{s['hypervolume_stats']['q25']:.4g} - {s['hypervolume_stats']['q75']:.4g}",
                    _range(s["shortest_time_s"]), _range(s["least_energy_J"]), _range(s["feasible_rate"], ".0%"),
                    f"{s['seeds_with_feasible_front']}/{len(s['seeds'])}", _range(s["front_points"], ".0f")]
                   for m, s in block["methods"].items()]
        times = [[m, f"{s['evaluations']:,}", s["batched_seeds"], s["wall_s"], s["compile_s"], s["planner_s"], s["run_s"],
                  _thousands(s["thesis_matlab_s"]), _thousands(s["thesis_collision_s"]), _thousands(s["speedup_per_evaluation"])]
                 for m, s in block["methods"].items()]
        verdicts = [[c["claim"], c["verdict"], c["test"],
                     ", ".join(f"{k} {c[k]:.3g}" for k in ("p_claimed_direction", "p_opposite_direction", "ratio", "thesis_ratio") if k in c)]
                    for c in block["claims"].values()]
        parts += [
            f"## Scene `{scene}` (hypervolume reference point: {ref} s, J)",
            cli.markdown_table(["method", "hypervolume", "IQR", "shortest time (s)", "least energy (J)",
                                "feasible in final population", "seeds with a feasible front", "front points"], quality),
            f"### Run time on {data['device']}, beside the thesis's MATLAB (one {thesis.GENERATIONS} x "
            f"{thesis.POPULATION} run: {thesis.THESIS_PATH_EVALUATIONS:,} path evaluations)",
            cli.markdown_table(["method", "path evaluations per seed", "seeds in the batch", "wall s", "compile s",
                                "HRRT s", "run s (wall - compile + HRRT)", "thesis MATLAB s",
                                "of it, the collision check", "speed-up per path evaluation"], times),
            "Wall time is the sweep's, per (method, scene) group: all its seeds in one batch, compilation and "
            "checkpoints included; the first group also pays one-off work (the reference point's scoring). "
            "HRRT planning (two_layer) includes the planner's compilation.  Speed-up: the thesis's seconds per path "
            "evaluation over ours (run s / (evaluations x seeds in the batch)).",
            "### The thesis's claims",
            cli.markdown_table(["claim", "verdict", "test", "numbers"], verdicts),
        ]
    parts += ["![fronts](fronts.png)", "![hypervolume](hypervolume.png)"]
    return "\n\n".join(parts)


def _thousands(value) -> str | None:
    return None if value is None else f"{value:,.0f}"


def _colour(method: str, index: int) -> str:
    return COLOURS.get(method, f"C{index + 3}")


def _median_run(runs: list[dict]) -> dict:
    order = sorted(runs, key=lambda r: r["hypervolume"])
    return order[(len(order) - 1) // 2]


def plot_fronts(runs: list[dict], scenes: list[str]):
    plt = cli.pyplot()
    fig, axes = plt.subplots(1, len(scenes), figsize=(7 * len(scenes), 5.2), squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        mine = [r for r in runs if r["scene"] == scene]
        for k, method in enumerate(dict.fromkeys(r["method"] for r in mine)):
            group = [r for r in mine if r["method"] == method]
            median = _median_run(group)
            for r in group:
                front = np.asarray(r["front"], float).reshape(-1, 2)
                is_median = r is median
                ax.plot(front[:, 0], front[:, 1], "o-" if is_median else ".-", ms=4 if is_median else 2,
                        lw=1.5 if is_median else 0.6, alpha=1.0 if is_median else 0.35, color=_colour(method, k),
                        label=f"{method} (seed {r['seed']}: median hypervolume; others faint)" if is_median else None)
        ax.set_xlabel("running time f1 (s)")
        ax.set_ylabel("energy f2 (J)")
        ax.set_title(f"feasible fronts of every seed: {scene}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_hypervolume(runs: list[dict], scenes: list[str]):
    plt = cli.pyplot()
    fig, axes = plt.subplots(1, len(scenes), figsize=(7 * len(scenes), 4.8), squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        mine = [r for r in runs if r["scene"] == scene]
        for k, method in enumerate(dict.fromkeys(r["method"] for r in mine)):
            curves = np.array([[np.nan if v is None else v for v in r["history"]["hypervolume"]]
                               for r in mine if r["method"] == method], float)                  # (seeds, G)
            generation = np.arange(1, curves.shape[1] + 1)
            colour = _colour(method, k)
            ax.plot(generation, np.nanmedian(curves, axis=0), color=colour, lw=1.8, label=f"{method}: median")
            ax.fill_between(generation, np.nanmin(curves, axis=0), np.nanmax(curves, axis=0), color=colour, alpha=0.2)
        ax.set_xlabel("generation")
        ax.set_ylabel("hypervolume of the archive (s J)")
        ax.set_title(f"convergence on {scene}: median and min-max over seeds")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return fig


if __name__ == "__main__":
    sys.exit(main())
