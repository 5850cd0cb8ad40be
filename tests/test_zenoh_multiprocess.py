"""The Zenoh deployment with one OS process per node: scripts/launch_swarm.py --transport zenoh|mixed,
and scripts/netns_swarm.py (several "hosts" as network namespaces).

- lockstep over Zenoh peers, with perturbations: the schedule equals the in-process simulator's;
- free-running through a Zenoh router, a UAV SIGKILLed mid-mission: noticed within 200 ms,
  the mission completes, the schedule validates (and the recording, with rerun-sdk);
- mixed: some UAVs on ROS 2, the others and the world on Zenoh, through the bridge;
- Ctrl-C stops every process; no process (and, with DDS, no /dev/shm file) is left behind;
- network namespaces: world and UAVs on three "hosts" joined through a router namespace.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed: bash scripts/setup_env.sh zenoh")

from hetuav_ros.core.config import Perturbation  # noqa: E402
from hetuav_ros.core.instance_io import load_instance  # noqa: E402
from hetuav_ros.core.schedule import load_schedule  # noqa: E402
from hetuav_ros.core.validate import validate_schedule  # noqa: E402
from hetuav_ros.planners import get_planner, run_episode  # noqa: E402
from conftest import check_killed_mission, processes_mentioning, start_mission  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "scripts" / "launch_swarm.py"
NETNS = ROOT / "scripts" / "netns_swarm.py"


def _has(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


def launch(out: Path, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(LAUNCH), *args, "--planner", "greedy", "-o", str(out), "--timeout", str(timeout)]
    env = {**os.environ, "XDG_CONFIG_HOME": str(out.parent / "xdg"), "XDG_DATA_HOME": str(out.parent / "xdg")}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout + 60, env=env)


def without_planner(schedule) -> dict:
    d = schedule.to_dict()
    d.pop("planner")
    return d


def check_equals_simulator(out: Path, seed: int, pert: Perturbation) -> dict:
    inst = load_instance(out / "instance.json")
    sched = load_schedule(out / "schedule.json")
    assert validate_schedule(inst, sched) == []
    ref = run_episode(inst, get_planner("greedy"), seed=seed, perturbation=pert)
    assert without_planner(sched) == without_planner(ref), "lockstep schedule differs from run_episode's"
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["mission_complete"] and summary["deployment"]["cct"]["mismatch"] == 0
    assert summary["deployment"]["rejected_decisions"] == 0
    return summary


def test_lockstep_over_zenoh_reproduces_the_simulator(clean_machine):
    out = clean_machine / "run"
    pert = Perturbation(failure_prob=0.2, param_variation=0.2, dynamic_rate=0.2)
    r = launch(out, "--scenario", "S2", "--seed", "1", "--transport", "zenoh", "--failure-prob", "0.2",
               "--param-variation", "0.2", "--dynamic-rate", "0.2")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    summary = check_equals_simulator(out, 1, pert)
    assert summary["transport"]["kind"] == "zenoh"
    params = json.loads((out / "logs" / "world_sim.params.json").read_text())
    assert params["/**"]["ros__parameters"]["death_grace"] == 0.0  # no grace needed over Zenoh


def test_kill_through_a_router_noticed_within_200_ms(clean_machine):
    out = clean_machine / "run"
    args = ["--scenario", "S1", "--seed", "2", "--transport", "zenoh", "--zenoh-router", "--time-mode", "free",
            "--time-scale", "8", "--kill", "uav_2@4.0"]
    record = _has("rerun")
    if record:
        args += ["--record", str(out / "mission.rrd")]
    r = launch(out, *args)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    summary, inst, sched = check_killed_mission(out, victim=2, notice_within_s=0.2)  # 200 ms over Zenoh
    assert "listening on tcp/127.0.0.1:" in (out / "logs" / "zenoh_router.log").read_text()
    if record:
        from hetuav_ros.viz.recording import verify_recording

        info = verify_recording(out / "mission.rrd")
        assert info["n_uavs"] == inst.n and info["events_by_kind"].get("uav_lost") == 1


@pytest.mark.skipif(not _has("rclpy"), reason="rclpy is not installed: bash scripts/setup_env.sh ros")
def test_mixed_mission_ros2_and_zenoh_uavs_through_the_bridge(clean_machine):
    out = clean_machine / "run"
    r = launch(out, "--scenario", "S1", "--seed", "0", "--transport", "mixed")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    summary = check_equals_simulator(out, 0, Perturbation())
    assert summary["transport"]["ros2_uavs"] == [0, 2, 4, 6, 8]
    bridge = (out / "logs" / "bridge.log").read_text()
    assert "stopped:" in bridge and "'ros2_to_zenoh': 0" not in bridge and "'zenoh_to_ros2': 0" not in bridge


def test_ctrl_c_stops_every_zenoh_process(clean_machine):
    out = clean_machine / "run"
    cmd = [sys.executable, str(LAUNCH), "--scenario", "S1", "--seed", "0", "--planner", "greedy", "--transport",
           "zenoh", "--zenoh-router", "--time-mode", "free", "--time-scale", "0.5", "-o", str(out)]
    p = start_mission(cmd, out, 60)
    assert len(processes_mentioning(str(out))) >= 11  # the launcher, router, world and 9 UAVs
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=30)
    assert p.returncode == 130, stderr[-2000:]
    assert not processes_mentioning(str(out))


@pytest.mark.parametrize("mode", ["client", "peer"])
def test_multi_host_mission_in_network_namespaces(clean_machine, mode):
    out = clean_machine / "run"
    r = subprocess.run([sys.executable, str(NETNS), "--scenario", "S1", "--seed", "0", "--zenoh-mode", mode,
                        "-o", str(out), "--timeout", "90"], capture_output=True, text=True, timeout=180)
    if r.returncode == 77:
        pytest.skip(r.stderr.strip())
    report = json.loads(r.stdout)
    assert r.returncode == 0 and report["ok"], report["problems"] or r.stderr[-3000:]
    assert report["mission_complete"] and report["schedule_valid"] and report["schedule_equals_simulator"]
    assert len(report["namespaces"]) >= 4  # router, world, two UAV sites
    assert all(a.startswith("10.99.") or a in ("0.0.0.0", "127.0.0.1") for a in report["socket_addresses"])
    assert all(c["rx_bytes"] > 0 for c in report["router_counters"].values())
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert not any(ns in listed for ns in report["namespaces"]), "namespaces left behind"
