"""scripts/compare_transport_runs.py: pairs two sets of bench_transports result files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "compare_transport_runs.py"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=60)


def _mission(seed: int, p99: float, complete: bool = True, failed: dict | None = None) -> dict:
    return {"seed": seed, "transport": "ros2", "label": "ros2", "mission_complete": complete,
            "latency_free_to_received_ms": {"median": p99 / 3, "p99": p99}, "mission_wall_s": 5.0,
            "discovery_from_launch_s": 20.0, "failures_noticed": failed or {}}


def test_pairs_missions_by_position_and_seed(tmp_path):
    new = tmp_path / "new.json"
    old = tmp_path / "old.json"
    new.write_text(json.dumps({"runs": [_mission(0, 30.0), _mission(1, 60.0, failed={"uav_2": {}})]}))
    old.write_text(json.dumps({"runs": [_mission(1, 70.0), _mission(0, 50.0)]}))  # other order: paired by seed
    r = _run("--new", str(new), "--old", str(old))
    assert r.returncode == 0, r.stderr
    assert "over 50 ms: 1" in r.stdout.splitlines()[0]             # 60 > 50 among the new
    assert "[(1, ['uav_2'])]" in r.stdout.splitlines()[0]
    assert "mean -15.0 ms, 2 of 2 lower: [-20.0, -10.0]" in r.stdout


def test_bad_input_names_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    r = _run("--new", str(bad), "--old", str(bad))
    assert r.returncode != 0 and str(bad) in r.stderr
    r = _run("--new", str(bad), str(bad), "--old", str(bad))
    assert r.returncode == 2 and "paired by position" in r.stderr


def test_the_shipped_liveliness_lease_comparison_reads():
    res = ROOT / "docs" / "results" / "swarm-s4-policy"
    r = _run("--new", *sorted(map(str, res.glob("lease085_after_*.json"))),
             "--old", *sorted(map(str, res.glob("lease085_before_*.json"))))
    assert r.returncode == 0, r.stderr
    assert "12 of 12 lower" in r.stdout
