"""benchmarks.fronts' choice of algorithm families (its tables are measured, not tested)."""

import json

import pytest

from benchmarks import fronts


def test_fronts_runs_only_the_chosen_family(tmp_path, capsys):
    out = tmp_path / "fronts.json"
    fronts.main(["--problems", "zdt1", "--algorithms", "nsga2", "--seeds", "1", "--generations", "3",
                 "--population", "8", "--no-reference", "--json", str(out)])
    (row,) = json.loads(out.read_text())["rows"]
    assert set(row) == {"problem", "n", "nsga2", "nsga2-epsilon"}
    assert row["nsga2"]["run_s"] > 0 and row["nsga2"]["feasible"] == 1
    header = next(line for line in capsys.readouterr().out.splitlines() if "IGD" in line)
    assert "nsga2 IGD" in header and "moead" not in header


def test_fronts_refuses_an_unknown_family(capsys):
    with pytest.raises(SystemExit) as exit_info:
        fronts.main(["--algorithms", "nsga2,pso"])
    assert exit_info.value.code == 2 and "--algorithms takes moead and/or nsga2" in capsys.readouterr().err
