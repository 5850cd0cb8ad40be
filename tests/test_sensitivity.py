"""The sensitivity sweeps (bench/sensitivity.py): cells, resuming, paired differences, reports."""

from __future__ import annotations

import json

import pytest

from hetuav_ros.bench import sensitivity


def test_a_simulator_sweep_resumes_and_pairs_with_the_reference(tmp_path, capsys):
    path = tmp_path / "alpha.json"
    res = sensitivity.sim_cells(path, "alpha", [1.5, 3.0], ["S1"], 2)
    assert res["reference"] == 1.5 and [c["value"] for c in res["cells"]] == [1.5, 3.0]
    assert all(len(c["metrics"]) == 2 and c["metrics"][0]["invalid"] is None for c in res["cells"])
    stored = json.loads(path.read_text())
    assert stored == res
    capsys.readouterr()
    again = sensitivity.sim_cells(path, "alpha", [1.5, 3.0], ["S1"], 2)  # nothing left to run
    assert again == res and "makespan" not in capsys.readouterr().err
    rows = {r["value"]: r for r in sensitivity.summary_rows(res)}
    assert rows[1.5]["diff_pct"] is None
    ms = [[m["makespan"] for m in c["metrics"]] for c in res["cells"]]
    want = sum(b - a for a, b in zip(*ms)) / 2 / (sum(ms[0]) / 2) * 100
    assert rows[3.0]["diff_pct"] == pytest.approx(want)
    sensitivity.write_report(res, tmp_path / "alpha", "CCT alpha")
    md = (tmp_path / "alpha.md").read_text()
    assert "| S1 | **1.5** |" in md and "reference" in md and (tmp_path / "alpha.png").stat().st_size > 0


def test_a_sweep_of_another_kind_starts_over(tmp_path):
    path = tmp_path / "x.json"
    sensitivity.sim_cells(path, "alpha", [1.5], ["S1"], 1)
    res = sensitivity.sim_cells(path, "beta", [1.2], ["S1"], 1)
    assert res["param"] == "beta" and len(res["cells"]) == 1


def test_the_window_changes_no_decision(tmp_path):
    res = sensitivity.window_cells(tmp_path / "w.json", [3, 6], ["S1"], 2)
    a, b = (c["metrics"] for c in res["cells"])
    assert a == b


def test_trained_cells_read_the_training_seed_and_skip_missing_runs(tmp_path, capsys):
    from hetuav_ros.planners.policy import DEFAULT_POLICY
    res = sensitivity.policy_cells(tmp_path / "t.json", "clip", 0.2,
                                   [(0.2, str(DEFAULT_POLICY)), (0.5, str(tmp_path / "none.npz"))], "S1", 1)
    assert len(res["cells"]) == 1 and res["cells"][0]["train_seed"] == 1
    assert "not trained yet" in capsys.readouterr().err
    assert "| training seed |" in sensitivity.markdown(res)
