"""The swarm as a service, for real: ``launch_swarm.py --serve`` (one process per node) and
the ``hetuav task`` / ``hetuav fleet`` tools, each its own process on the same loopback DDS
(and Zenoh) configuration. Nothing may be left behind (``clean_machine``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed: bash scripts/setup_env.sh ros")

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "scripts" / "launch_swarm.py"
HETUAV = [sys.executable, "-m", "hetuav_ros"]


def small_instance(path: Path) -> None:
    """S1-like, but skill 2 is carried by no UAV (the instance's own tasks need skills 0 and 1)."""
    from hetuav_ros.core.instance_io import save_instance
    from hetuav_ros.core.model import Instance, Task, UavType

    types = (UavType((1, 0, 0), (0.1, 0.1), 0.2, 2), UavType((0, 1, 0), (0.9, 0.1), 0.2, 2),
             UavType((1, 1, 0), (0.5, 0.9), 0.2, 1))
    tasks = tuple(Task((0.2 + 0.15 * k, 0.3 + 0.1 * (k % 3)), ((1, 0, 0), (0, 1, 0), (1, 1, 0))[k % 3], 1.0)
                  for k in range(5))
    save_instance(Instance(uav_types=types, tasks=tasks, name="serve-small"), path)


def wait_for(path: Path, proc: subprocess.Popen, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, f"the launcher exited {proc.returncode} before serving"
        assert time.monotonic() < end, f"no endpoint file after {timeout} s"
        time.sleep(0.2)


def tool(*args: str, timeout: float = 90) -> subprocess.CompletedProcess:
    return subprocess.run([*HETUAV, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def world_log(out: Path) -> str:
    """The end of the world's log, for a failure's message."""
    logs = sorted((out / "logs").glob("world*")) if (out / "logs").is_dir() else []
    return "".join(f"\n--- {f.name}\n" + f.read_text(errors="replace")[-3000:] for f in logs)


@pytest.mark.parametrize("transport", ["ros2", "zenoh"])
def test_serve_add_three_tasks_with_the_cli_then_sigint(clean_machine, transport):
    if transport == "zenoh":
        pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed")
    inst_path, out, ep = clean_machine / "inst.json", clean_machine / "run", clean_machine / "endpoint.json"
    small_instance(inst_path)
    cmd = [sys.executable, str(LAUNCH), str(inst_path), "--serve", "--planner", "greedy", "--time-scale", "20",
           "--transport", transport, "--endpoint", str(ep), "-o", str(out)]
    launcher = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        wait_for(ep, launcher, 120)
        endpoint = json.loads(ep.read_text())
        assert endpoint["transport"] == transport and endpoint["pid"] == launcher.pid
        where = ["--endpoint", str(ep)]
        a = tool("task", "add", "--position", "0.3,0.6", "--requirement", "1,1,0", "--duration", "1.5", "--wait",
                 "--timeout", "80", *where)
        assert a.returncode == 0, a.stdout + a.stderr + world_log(out)
        assert a.stdout.splitlines()[0].startswith("task 5 accepted") and "task 5 done" in a.stdout
        b = tool("task", "add", "--position", "0.7,0.4", "--requirement", "0,1,0", "--duration", "1", "--wait",
                 "--timeout", "80", *where)
        assert b.returncode == 0 and "task 6 done" in b.stdout, b.stdout + b.stderr + world_log(out)
        c = tool("task", "add", "--position", "0.5,0.5", "--requirement", "0,0,1", "--duration", "1", *where)
        assert c.returncode == 1 and "rejected: uncoverable" in c.stderr, c.stdout + c.stderr
        bad = tool("task", "add", "--position", "0.5", "--requirement", "0,1,0", "--duration", "1", *where)
        assert bad.returncode == 2 and "--position" in bad.stderr     # refused here: nothing sent
        fleet = tool("fleet", "--once", "--json", *where)
        assert fleet.returncode == 0, fleet.stderr
        status = json.loads(fleet.stdout)
        assert status["schema"] == "hetuav.fleet/1" and len(status["uavs"]) == 5 and len(status["tasks"]) == 7
        launcher.send_signal(signal.SIGINT)
        stdout, stderr = launcher.communicate(timeout=60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.communicate()
    assert launcher.returncode == 0, stdout[-2000:] + stderr[-3000:]
    assert not ep.exists()  # the launcher removed its endpoint file
    from hetuav_ros.core.instance_io import load_instance
    from hetuav_ros.core.schedule import load_schedule
    from hetuav_ros.core.validate import validate_schedule

    sched = load_schedule(out / "schedule.json")
    assert validate_schedule(load_instance(inst_path), sched) == []
    assert [r["task"] for r in sched.requested] == [5, 6] and all(t.status == "done" for t in sched.tasks)
    summary = json.loads((out / "metrics.json").read_text())
    service = summary["service"]
    assert [r["state"] for r in service["requests"]] == ["done", "done"]
    # task 6 comes while the UAVs of task 5 fly home (the same busy period) or after (a new one)
    assert service["requests_rejected"] == {"uncoverable": 1} and len(service["busy_periods"]) in (2, 3)
    assert all(p["makespan"] > 0 for p in service["busy_periods"])
