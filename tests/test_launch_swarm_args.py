"""scripts/launch_swarm.py refuses bad options with one line naming the option, before it starts anything."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

LAUNCH = Path(__file__).resolve().parents[1] / "scripts" / "launch_swarm.py"


@pytest.mark.parametrize("option,value", [("--failure-prob", "1.5"), ("--param-variation", "-0.1"),
                                          ("--dynamic-rate", "2"), ("--time-scale", "0")])
def test_bad_option_is_one_line_naming_it(tmp_path, option, value):
    r = subprocess.run([sys.executable, str(LAUNCH), "--scenario", "S1", option, value, "-o", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0] and lines[0].startswith("launch_swarm: error:"), r.stderr
    assert not (tmp_path / "run").exists()  # nothing written
