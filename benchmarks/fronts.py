"""Front quality of ur5jax's optimisers beside pymoo's, same problems, budget and process.

For every problem of `ur5jax.optim.problems` (ZDT1-4, ZDT6, DTLZ1, DTLZ2 with two
objectives, the constrained MW1-3 and C1-DTLZ1), P = 100 and 250 generations after
the initial population (25,100 evaluations), 5 seeds: the median IGD (against the
same dense reference front for everybody) of
- ur5jax MOEA/D, sequential and batched replacement, and ur5jax NSGA-II, each with
  its defaults; the result is the run's archive (`OptimizeResult.front`);
- pymoo (an established library, the optional `bench` extra): MOEA/D with its
  defaults on the unconstrained problems (pymoo's MOEA/D refuses constraints) and
  NSGA-II with its defaults on all; the result is the final population's feasible
  non-dominated set (`res.F`).
A run that finds no feasible point scores IGD = inf. Also printed: how many seeds
found a feasible front, and the median wall time of one warm run (ur5jax's compile
time apart, paid once per problem and variant). The ratio columns compare each ur5jax
variant with the reference of its kind (MOEA/D with pymoo's MOEA/D where it exists,
else with pymoo's NSGA-II; NSGA-II with pymoo's NSGA-II): IGD / reference IGD, and
the speed-up, reference run s / ur5jax run s. Besides ur5jax's defaults (Li & Zhang
2009's nr = 2 and delta = 0.9, T = 10 % of P, objectives normalised, as the robot
needs), MOEA/D also runs as Zhang & Li 2007's own algorithm (`moead-zl2007`: the
steady-state loop and the paper's setting, with pymoo's neighbourhood-mating
probability 0.9 as delta), the one pymoo implements, for a like-for-like comparison.

    python -m benchmarks.fronts [--problems zdt1,mw1] [--algorithms moead,nsga2] [--seeds 5]
                                [--generations 250] [--population 100] [--x64] [--json FILE]
                                [--moead-options JSON]

--moead-options adds MOEA/D options to every ur5jax MOEA/D variant (a variant's own
settings win), e.g. '{"drop_copies": true}'; `--seeds 60 --no-reference` with it gives
the README's 60-seed medians.

--algorithms nsga2 runs ur5jax's NSGA-II variants and pymoo's NSGA-II only (a few
minutes, where pymoo's MOEA/D alone takes about half an hour).
"""
from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np

from benchmarks.common import device_name, precision, print_table
from ur5jax import compiler, optim
from ur5jax.metrics import igd
from ur5jax.optim.problems import PROBLEMS

VARIANTS = {
    "moead-sequential": ("moead", dict(update="sequential")),
    "moead-batched": ("moead", dict(update="batched")),
    # Zhang & Li 2007's own algorithm as pymoo's MOEA/D runs it: the steady-state loop
    # (each child mated from the population as the previous one left it), every improving
    # neighbour replaced (nr = T = 20), objectives not normalised, and pymoo's
    # prob_neighbor_mating = 0.9 as delta (here, as in Li & Zhang 2009, the other 10 %
    # also replace in the whole population; pymoo replaces in the neighbourhood).  delta
    # 0.9 against 1.0 over seeds 0-19: DTLZ1 0.0021 / 0.0024, ZDT4 0.0057 / 0.0060, the
    # other five unconstrained problems within 2.5 %.
    "moead-zl2007": ("moead", dict(update="steady_state", neighbourhood=20, nr=20, delta=0.9,
                                   normalise=False)),
    # The epsilon-level comparison (Takahama & Sakai 2006) ending at 80 % of the run
    # (an epsilon_generations below 1 is read as that share of the generations).
    "moead-epsilon": ("moead", dict(epsilon_generations=0.8)),
    # The epsilon level with ur5jax's defaults for 50 generations, then the steady-state
    # update with nr = 10 (`steady_state_from`): the first generations decide the
    # constrained problems, the steady-state loop converges the rest.
    "moead-epsilon-steady": ("moead", dict(epsilon_generations=0.8, steady_state_from=50, steady_state_nr=10)),
    "nsga2": ("nsga2", {}),
    "nsga2-epsilon": ("nsga2", dict(epsilon_generations=0.8)),
}
REFERENCE = {"moead-sequential": "pymoo-moead", "moead-batched": "pymoo-moead",
             "moead-zl2007": "pymoo-moead", "moead-epsilon": "pymoo-moead",
             "moead-epsilon-steady": "pymoo-moead",
             "nsga2": "pymoo-nsga2", "nsga2-epsilon": "pymoo-nsga2"}
"""Each variant's reference (pymoo's NSGA-II where pymoo's MOEA/D refuses constraints)."""


def _igd(front: np.ndarray, reference: np.ndarray) -> float:
    return float(igd(front, reference)) if len(front) else float("inf")


def run_ur5jax(problem, algorithm, options, seeds, population, generations, reference):
    """Median IGD, feasible seed count, compile s, median warm run s."""
    if 0 < options.get("epsilon_generations", 0) < 1:
        options = {**options, "epsilon_generations": options["epsilon_generations"] * generations}

    def one(seed):
        start = time.perf_counter()
        result = optim.optimize(problem.evaluate, problem.lower, problem.upper, algorithm=algorithm,
                                population=population, generations=generations, seed=seed,
                                **options)
        return result, time.perf_counter() - start

    _, first_s = one(10_000)                     # compiles; not reported as a run
    values, times, feasible = [], [], 0
    for seed in seeds:
        result, seconds = one(seed)
        values.append(_igd(result.front, reference))
        times.append(seconds)
        feasible += len(result.front) > 0
    run_s = float(np.median(times))
    return float(np.median(values)), feasible, max(first_s - run_s, 0.0), run_s


def run_pymoo(problem, algorithm, seeds, population, generations, reference):
    """Median IGD, feasible seed count, median run s of pymoo's `algorithm`."""
    from pymoo.algorithms.moo.moead import MOEAD
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem as PymooProblem
    from pymoo.optimize import minimize
    from pymoo.util.ref_dirs import get_reference_directions

    dtype = np.float64 if jax.config.jax_enable_x64 else np.float32

    class Wrapped(PymooProblem):
        def __init__(self):
            super().__init__(n_var=len(problem.lower), n_obj=2, xl=problem.lower, xu=problem.upper,
                             n_ieq_constr=1 if problem.constrained else 0)

        def _evaluate(self, x, out, *args, **kwargs):
            f, cv = problem.evaluate(np.asarray(x, dtype))
            out["F"] = np.asarray(f, np.float64)
            if problem.constrained:
                out["G"] = np.asarray(cv, np.float64)[:, None]

    values, times, feasible = [], [], 0
    for seed in seeds:
        if algorithm == "moead":
            method = MOEAD(get_reference_directions("uniform", 2, n_partitions=population - 1))
        else:
            method = NSGA2(pop_size=population)
        start = time.perf_counter()
        result = minimize(Wrapped(), method, ("n_gen", generations + 1), seed=seed, verbose=False)
        times.append(time.perf_counter() - start)
        front = np.zeros((0, 2)) if result.F is None else np.atleast_2d(result.F)
        values.append(_igd(front, reference))
        feasible += len(front) > 0
    return float(np.median(values)), feasible, float(np.median(times))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default=",".join(name for name in PROBLEMS
                                                       if name != "constrained_circle"))
    parser.add_argument("--algorithms", default="moead,nsga2",
                        help="the algorithm families to run, ur5jax's variants and pymoo's reference alike")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--generations", type=int, default=250)
    parser.add_argument("--population", type=int, default=100)
    parser.add_argument("--x64", action="store_true", help="run everything in float64")
    parser.add_argument("--no-reference", action="store_true", help="ur5jax's rows only")
    parser.add_argument("--json", help="also write the rows to this JSON file")
    parser.add_argument("--moead-options", default="{}",
                        help="JSON object of MOEA/D options added to every ur5jax MOEA/D variant "
                             "(the variant's own settings win), e.g. '{\"drop_copies\": true}'")
    args = parser.parse_args(argv)
    extra = _moead_options(parser, args.moead_options)
    algorithms = args.algorithms.split(",")
    unknown = sorted(set(algorithms) - {"moead", "nsga2"})
    if unknown:
        parser.error(f"--algorithms takes moead and/or nsga2, got {args.algorithms!r}")
    variants = {name: (algorithm, {**extra, **options} if algorithm == "moead" else options)
                for name, (algorithm, options) in VARIANTS.items() if algorithm in algorithms}
    if args.x64:
        jax.config.update("jax_enable_x64", True)
    try:
        import pymoo  # noqa: F401
        have_pymoo = not args.no_reference
    except ImportError:
        have_pymoo = False
        print("pymoo is not installed (pip install -e '.[bench]'): ur5jax's rows only")

    seeds = list(range(args.seeds))
    rows, records = [], []
    for name in args.problems.split(","):
        problem = PROBLEMS[name]
        reference = problem.front()
        record = {"problem": name, "n": len(problem.lower)}
        for variant, (algorithm, options) in variants.items():
            value, feasible, compile_s, run_s = run_ur5jax(
                problem, algorithm, options, seeds, args.population, args.generations, reference)
            record[variant] = dict(igd=value, feasible=feasible, compile_s=compile_s, run_s=run_s)
        if have_pymoo:
            for algorithm in ("moead", "nsga2"):
                if algorithm == "moead" and (problem.constrained or "moead" not in algorithms):
                    continue
                if algorithm == "nsga2" and "nsga2" not in algorithms and not problem.constrained:
                    continue   # pymoo's NSGA-II is MOEA/D's reference only where its MOEA/D refuses constraints
                value, feasible, run_s = run_pymoo(problem, algorithm, seeds, args.population,
                                                   args.generations, reference)
                record[f"pymoo-{algorithm}"] = dict(igd=value, feasible=feasible, run_s=run_s)
        records.append(record)
        rows.append(_row(record, len(seeds), variants))
        print(f"{name} done", flush=True)

    header = ["problem", "n"]
    for variant in variants:
        header += [f"{variant} IGD", "feasible", "run s"]
    header += ["pymoo MOEA/D IGD", "run s", "pymoo NSGA-II IGD", "feasible", "run s"]
    header += [f"{variant} / ref" for variant in variants] + [f"{variant} speed-up" for variant in variants]
    host = compiler.host_cpu()
    print_table(f"Median over {len(seeds)} seeds, P = {args.population}, {args.generations} "
                f"generations, jax {jax.__version__} on {device_name()}"
                + (f" ({host['cpu']}, {host['isa']})" if host else "") + f", {precision()}; "
                + (f"MOEA/D options added: {json.dumps(extra)}; " if extra else "")
                + f"ur5jax compile s per problem and variant: "
                f"{np.median([r[v]['compile_s'] for r in records for v in variants]):.2f} (median)",
                header, rows)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({"population": args.population, "generations": args.generations,
                       "seeds": seeds, "precision": precision(), "device": device_name(), "host": host,
                       "moead_options": extra, "rows": records}, handle, indent=1)


def _moead_options(parser, text: str) -> dict:
    """The --moead-options JSON as a dict of valid MOEADOptions fields, or a one-line
    parser error (exit 2)."""
    try:
        extra = json.loads(text)
    except json.JSONDecodeError as err:
        parser.error(f"--moead-options: not JSON ({err.msg})")
    if not isinstance(extra, dict):
        parser.error(f"--moead-options: a JSON object of MOEA/D options, got {text!r}")
    try:
        optim.make_options("moead", **extra)
    except (TypeError, ValueError) as err:
        parser.error(f"--moead-options: {str(err).splitlines()[0]}")
    return extra


def _reference(record, variant):
    """The reference row of `variant` in `record`, or None."""
    key = REFERENCE[variant]
    if key not in record and key == "pymoo-moead":
        key = "pymoo-nsga2"
    return record.get(key)


def _row(record, seeds, variants):
    def cell(entry, field):
        return "-" if entry is None else entry[field]

    row = [record["problem"], record["n"]]
    for variant in variants:
        entry = record[variant]
        row += [entry["igd"], f"{entry['feasible']}/{seeds}", entry["run_s"]]
    moead, nsga2 = record.get("pymoo-moead"), record.get("pymoo-nsga2")
    row += [cell(moead, "igd"), cell(moead, "run_s"), cell(nsga2, "igd"),
            "-" if nsga2 is None else f"{nsga2['feasible']}/{seeds}", cell(nsga2, "run_s")]
    for field in ("igd", "run_s"):
        for variant in variants:
            reference = _reference(record, variant)
            if reference is None:
                row.append("-")
                continue
            mine, theirs = record[variant][field], reference[field]
            ratio = mine / theirs if field == "igd" else theirs / mine
            row.append(ratio if np.isfinite(ratio) else ("inf" if field == "igd" else "-"))
    return row


if __name__ == "__main__":
    main()
