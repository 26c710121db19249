"""benchmarks.fronts' choice of algorithm families and benchmarks.methods' split into resumable
commands (their tables are measured, not tested)."""

import dataclasses
import json
from pathlib import Path

import pytest

from benchmarks import fronts, methods
from ur5jax import config as config_lib

ROOT = Path(__file__).resolve().parent.parent


def test_fronts_runs_only_the_chosen_family(tmp_path, capsys):
    out = tmp_path / "fronts.json"
    fronts.main(["--problems", "zdt1", "--algorithms", "nsga2", "--seeds", "1", "--generations", "3",
                 "--population", "8", "--no-reference", "--json", str(out)])
    (row,) = json.loads(out.read_text())["rows"]
    assert set(row) == {"problem", "n", "nsga2", "nsga2-epsilon"}
    assert row["nsga2"]["run_s"] > 0 and row["nsga2"]["feasible"] == 1
    header = next(line for line in capsys.readouterr().out.splitlines() if "IGD" in line)
    assert "nsga2 IGD" in header and "moead" not in header


def test_fronts_adds_moead_options_to_every_moead_variant(tmp_path, monkeypatch):
    """--moead-options reaches every ur5jax MOEA/D variant (a variant's own settings
    winning) and no NSGA-II one, and the JSON records it."""
    runs = []

    def fake_run(problem, algorithm, options, *args):
        runs.append((algorithm, dict(options)))
        return 0.1, 1, 0.0, 0.1

    monkeypatch.setattr(fronts, "run_ur5jax", fake_run)
    out = tmp_path / "fronts.json"
    fronts.main(["--problems", "zdt1", "--no-reference", "--json", str(out),
                 "--moead-options", '{"drop_copies": true, "nr": 3}'])
    assert len(runs) == len(fronts.VARIANTS)
    for (algorithm, options), (name, (_, own)) in zip(runs, fronts.VARIANTS.items()):
        if algorithm == "moead":
            assert options == {"drop_copies": True, "nr": 3, **own}, name
        else:
            assert options == own, name
    assert [o["nr"] for a, o in runs if a == "moead"].count(20) == 1   # Zhang & Li's own nr stays
    assert json.loads(out.read_text())["moead_options"] == {"drop_copies": True, "nr": 3}


@pytest.mark.parametrize("text, message", [
    ("{drop_copies: 1}", "--moead-options: not JSON"),
    ("[1]", "--moead-options: a JSON object"),
    ('{"bogus": 1}', "unknown moead option(s) ['bogus']"),
    ('{"drop_copies": "yes"}', "MOEADOptions.drop_copies must be True or False"),
])
def test_fronts_refuses_bad_moead_options_in_one_line(text, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        fronts.main(["--moead-options", text])
    err = capsys.readouterr().err.strip().splitlines()   # argparse: usage, then the one error line
    assert exit_info.value.code == 2 and "error: " in err[-1] and message in err[-1], err


def test_fronts_refuses_an_unknown_family(capsys):
    with pytest.raises(SystemExit) as exit_info:
        fronts.main(["--algorithms", "nsga2,pso"])
    assert exit_info.value.code == 2 and "--algorithms takes moead and/or nsga2" in capsys.readouterr().err


def _record(variant, wall_s=1.0):
    return dict(variant=variant, generations=10, forward=440, gradient=0, wall_s=wall_s, hypervolume=[1.0, 2.0],
                fastest=[1.5, float("inf")], least_energy=[20.0, float("inf")], feasible_share=[1.0, 0.5],
                fronts=[[[1.5, 20.0]], []], setup_s=0.0, first_s=0.1, chunk_s=0.1)


def test_methods_runs_only_what_a_resumed_file_lacks():
    names = [v.name for v in methods.select_variants("hybrid, direct")]
    assert names == ["direct", "hybrid"]  # VARIANTS' order, whatever the order given
    with pytest.raises(ValueError, match="unknown variant 'hybrid -tree'"):
        methods.select_variants("hybrid -tree")
    assert methods.select_budgets("wall, evaluations") == (methods.EVALUATIONS, methods.WALL)
    with pytest.raises(ValueError, match="--budgets takes evaluations and/or wall"):
        methods.select_budgets("")
    hybrid = methods.select_variants("hybrid")
    # nothing done: the wall-time run needs W, so direct's equal-evaluations run comes first
    evals, wall = methods.pending(hybrid, {})
    assert [v.name for v in evals] == ["direct", "hybrid"] and [v.name for v in wall] == ["hybrid"]
    done = {methods.EVALUATIONS: {"direct": _record("direct"), "hybrid": _record("hybrid")}}
    evals, wall = methods.pending(hybrid, done)
    assert evals == [] and [v.name for v in wall] == ["hybrid"]
    assert methods.pending(hybrid, {**done, methods.WALL: {"hybrid": _record("hybrid")}}) == ([], [])
    # one budget at a time: the evaluations alone; the wall time alone still needs W
    assert [v.name for v in methods.pending(hybrid, {}, (methods.EVALUATIONS,))[0]] == ["hybrid"]
    assert methods.pending(hybrid, {}, (methods.EVALUATIONS,))[1] == []
    evals, wall = methods.pending(hybrid, {}, (methods.WALL,))
    assert [v.name for v in evals] == ["direct"] and [v.name for v in wall] == ["hybrid"]


def test_methods_json_resumes_only_with_the_same_settings(tmp_path):
    path = str(tmp_path / "methods.json")
    settings = {"preset": "quick", "generations": 10, "trees": 2, "seeds": [0, 1],
                "hybrid": {"extreme_step_size": (0.01, 0.05)}, "device": "cpu:cpu", "precision": "float32"}
    measured = {"thesis": {"compile_s": 3.0, "ratio": 4.5, "rows": 80, "plan_s": 0.1, "trees_s": 0.2,
                           "wall_budget": 2.5}}
    records = {("thesis", methods.EVALUATIONS): {"direct": _record("direct", 2.5)},
               ("thesis", methods.WALL): {"direct": _record("direct", 2.4)}}
    methods.write_json(path, settings, measured, records)
    assert [f.name for f in tmp_path.iterdir()] == ["methods.json"]  # no temporary file left beside it
    loaded, loaded_measured = methods.load_runs(path, settings)  # tuples come back from JSON as lists
    assert loaded == records and loaded_measured == measured
    assert methods.scene_rows("thesis", loaded, loaded_measured["thesis"])[1][1] == "wall 2.5 s"
    with pytest.raises(ValueError, match="written with device 'cpu:cpu', this run has 'gpu:NVIDIA H200'"):
        methods.load_runs(path, {**settings, "device": "gpu:NVIDIA H200"})
    with pytest.raises(ValueError, match="written with seeds"):
        methods.load_runs(path, {**settings, "seeds": [0, 1, 2]})


def test_methods_refuses_bad_input_in_one_line(tmp_path, capsys):
    done = str(tmp_path / "done.json")
    methods.write_json(done, {"preset": "thesis", "device": "gpu:NVIDIA H200"}, {}, {})
    for argv, message in ((["--resume"], "--resume needs --json FILE"),
                          (["--variants", "hybrid,pso"], "unknown variant 'pso'"),
                          (["--seeds", "0"], "--seeds must be a positive integer"),
                          (["--budgets", "evaluations,time"], "--budgets takes evaluations and/or wall"),
                          (["--json", done], "exists; add --resume to keep its runs"),
                          (["--json", str(tmp_path / "no" / "such.json")], "is not a writable folder"),
                          (["--scenes", "thesis,nowhere"], "--scenes: unknown scene 'nowhere'"),
                          (["--json", done, "--resume"], "was written with preset 'thesis', this run has 'quick'")):
        with pytest.raises(SystemExit) as exit_info:
            methods.main(argv)
        err = capsys.readouterr().err
        assert exit_info.value.code == 2 and message in err and err.count("\n") == 1, err


def test_methods_targets_need_the_four_methods_not_the_ablations():
    by_variant = {m: _record(m) for m in ("direct", "incremental", "two_layer")}
    by_variant["hybrid"] = {**_record("hybrid"), "hypervolume": [3.0, 4.0]}
    (row,) = methods.targets({("thesis", methods.EVALUATIONS): by_variant})
    assert row[2] == "yes" and row[-1] == "not run"
    by_variant["hybrid -refine"] = {**_record("hybrid -refine"), "hypervolume": [5.0, 5.0]}
    (row,) = methods.targets({("thesis", methods.EVALUATIONS): by_variant})
    assert row[-1] == "hybrid -refine: 5 (above hybrid)"
    by_variant["hybrid"]["hypervolume"] = [1.0, 1.5]  # below the thesis methods' median 1.5
    assert methods.targets({("thesis", methods.EVALUATIONS): by_variant})[0][2] == "no (1.25 vs 1.5)"

    # which (scene, budget) pairs have their four methods, in the scenes' order
    records = {("shelf", methods.WALL): by_variant, ("thesis", methods.EVALUATIONS): by_variant,
               ("shelf", methods.EVALUATIONS): {"direct": _record("direct")}}
    complete, missing, drawn = methods.complete_runs(records, ["thesis", "shelf"])
    assert list(complete) == [("thesis", methods.EVALUATIONS), ("shelf", methods.WALL)]
    assert missing == ["thesis, equal wall time", "shelf, equal evaluations"] and drawn == ["thesis"]


def test_methods_wall_budget_bounds_the_next_chunk_by_the_slowest_after_the_first():
    # hybrid's first chunk holds the pass over every subproblem (here 5 s); later ones 1-2 s
    assert methods.next_chunk_fits(0.0, [], 1.0) and not methods.next_chunk_fits(1.5, [], 1.0)
    assert not methods.next_chunk_fits(6.0, [5.0], 10.0)   # only the first has run: it is the bound
    assert methods.next_chunk_fits(8.0, [5.0, 1.0, 2.0], 10.0)   # 8 + 2 fits, though 8 + 5 would not
    assert not methods.next_chunk_fits(8.5, [5.0, 1.0, 2.0], 10.0)


@pytest.mark.parametrize("name, preset", [("methods_quick_cpu.json", "quick"), ("methods_thesis_cpu.json", "thesis"),
                                          ("methods_thesis_h200.json", "thesis")])
def test_published_methods_files_hold_the_presets_hybrid_settings(name, preset):
    """docs/methods_*.json (the README's tables and figures) were measured with the hybrid
    settings the presets give now, so a changed default cannot leave them standing
    unmeasured, and `--resume` on them (load_runs compares the settings) still works."""
    data = json.loads((ROOT / "docs" / name).read_text())
    assert data["preset"] == preset
    hybrid = config_lib.build(preset, None, []).hybrid
    assert data["hybrid"] == json.loads(json.dumps(dataclasses.asdict(hybrid)))
