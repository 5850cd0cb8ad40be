"""The fast-start benchmark's own logic (``hetuav_ros.bench.fast_start``): its target checks, its
thread classes, and a small bare-process run (rclpy)."""

from __future__ import annotations

import os

import pytest

from hetuav_ros.bench.fast_start import cpu_s, memory_kb, targets, thread_class


def _row(scenario, label, spawn, discovery, pss, p99):
    return {"scenario": scenario, "label": label, "spawn": spawn, "discovery_from_launch_s": discovery,
            "uav_pss_mb": {"median": pss}, "latency_free_to_received_ms": {"p99": p99}}


def test_targets_are_the_issues_ratios_on_one_run():
    rows = [_row("S4", "ros2", "exec", 45.0, 50.0, 100.0), _row("S4", "ros2", "fork", 15.0, 33.0, 60.0),
            _row("S4", "zenoh-router", "exec", 12.0, 34.0, 30.0), _row("S4", "zenoh-router", "fork", 5.0, 22.0, 25.0)]
    got = {t["target"]: (t["value"], t["holds"]) for t in targets(rows)}
    assert got["ros2 discovery, fork <= 1/3 of exec"] == (pytest.approx(1 / 3, abs=1e-3), True)
    assert got["PSS per UAV, fork < exec (median MB)"] == ([50.0, 33.0], True)
    assert got["fork: ros2 discovery <= 2x zenoh-router's"] == (3.0, False)
    assert got["exec: ros2 p99 <= 3x zenoh-router's"] == (pytest.approx(3.33, abs=0.01), False)
    assert got["fork: ros2 p99 <= 3x zenoh-router's"] == (2.4, True)
    rows[1]["discovery_from_launch_s"] = 16.0  # just over a third
    assert not next(t for t in targets(rows) if t["target"].startswith("ros2 discovery, fork"))["holds"]


def test_thread_classes_follow_fast_dds_thread_names():
    assert thread_class(10, 10, "python") == "main (Python)"
    assert thread_class(10, 11, "dds.udp.7412") == "dds.udp (receive)"
    assert thread_class(10, 12, "dds.ev.3") == "dds.ev (timers)"
    assert thread_class(10, 13, "dds.shm.7411") == "dds.shm (receive)"
    assert thread_class(10, 14, "rx-2") == "zenoh runtime"
    assert thread_class(10, 15, "python") == "other"


def test_proc_readers_see_this_process_and_not_a_missing_one():
    assert cpu_s(os.getpid()) > 0
    rss, pss = memory_kb(os.getpid())
    assert rss >= pss > 0
    assert cpu_s(2 ** 22 + 7) is None and memory_kb(2 ** 22 + 7) is None


def test_three_bare_rclpy_processes_meet_and_are_measured(tmp_path):
    pytest.importorskip("rclpy", reason="rclpy is not installed: bash scripts/setup_env.sh ros")
    from conftest import processes_mentioning

    from hetuav_ros.bench.fast_start import run_bare

    r = run_bare(tmp_path, 3, timeout=60, alive_lease=0.5, steady_s=0.5)
    assert r["met"] == 3 and r["discovery_from_launch_s"] > 0
    assert r["uav_pss_mb"]["median"] > 0 and r["startup_cpu_per_uav_s"]["median"] > 0
    assert "main (Python)" in r["threads_at_discovery"] and r["steady"]["udp_datagrams_per_s"] is not None
    assert not processes_mentioning("hetuav_ros.bench.fast_start bare 3 ")  # every bare process stopped
