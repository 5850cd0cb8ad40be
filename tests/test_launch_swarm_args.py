"""scripts/launch_swarm.py refuses bad options with one line naming the option, before it starts anything."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

LAUNCH = Path(__file__).resolve().parents[1] / "scripts" / "launch_swarm.py"


@pytest.mark.parametrize("option,value", [("--failure-prob", "1.5"), ("--param-variation", "-0.1"),
                                          ("--dynamic-rate", "2"), ("--time-scale", "0"),
                                          ("--decision-timeout", "0"), ("--decision-timeout", "inf"),
                                          ("--timeout", "-1"), ("--timeout", "nan"), ("--discovery-timeout", "0"),
                                          ("--death-grace", "-0.5"), ("--domain-id", "999"), ("--seed", "-1"),
                                          ("--kill-seed", "-2")])
def test_bad_option_is_one_line_naming_it(tmp_path, option, value):
    r = subprocess.run([sys.executable, str(LAUNCH), "--scenario", "S1", option, value, "-o", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0] and lines[0].startswith("launch_swarm: error:"), r.stderr
    assert not (tmp_path / "run").exists()  # nothing written


@pytest.mark.parametrize("spec,named", [("greedy:nosuch=1", "nosuch"), ("policy:strategy=sample,strategy=greedy",
                                                                       "strategy"), ("ga", "offline planner")])
def test_bad_planner_spec_is_one_line_naming_the_key(tmp_path, spec, named):
    r = subprocess.run([sys.executable, str(LAUNCH), "--scenario", "S1", "--planner", spec, "-o", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0] and lines[0].startswith("launch_swarm: error:"), r.stderr
    assert not (tmp_path / "run").exists()


def test_the_strategy_shortcut_is_gone(tmp_path):
    r = subprocess.run([sys.executable, str(LAUNCH), "--scenario", "S1", "--strategy", "sample"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "unrecognized arguments: --strategy" in r.stderr


@pytest.mark.parametrize("args,named", [(["--endpoint", "x.json"], "--endpoint goes with --serve"),
                                         (["--serve", "--timeout", "0"], "--timeout")])
def test_serve_options_are_checked(tmp_path, args, named):
    r = subprocess.run([sys.executable, str(LAUNCH), "--scenario", "S1", *args, "-o", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], r.stderr
    assert not (tmp_path / "run").exists()


def test_the_plan_base_gets_the_mission_folders_plan_cache(tmp_path):
    """lookahead with base=plan (the default) without plan_cache: the nodes share one under the mission folder;
    a cache given, or any other spec, is passed on as it is."""
    from hetuav_ros.ros.launch import with_plan_cache

    assert with_plan_cache("lookahead:base=plan,budget=4", tmp_path) == \
        f"lookahead:base=plan,budget=4,plan_cache={tmp_path}"
    assert with_plan_cache("lookahead", tmp_path) == f"lookahead:plan_cache={tmp_path}"  # plan: the default base
    for spec in ("lookahead:base=earliest", "lookahead:base=plan,plan_cache=/x", "online:ga", "policy"):
        assert with_plan_cache(spec, tmp_path) == spec
