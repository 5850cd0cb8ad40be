"""Fixtures shared by the tests: a small random policy file, and clean-up checks for the
multi-process tests (ROS 2 and Zenoh swarms)."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest


def processes_mentioning(text: str) -> list[int]:
    """PIDs of the processes (not this one) whose command line contains ``text``."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmd:
            found.append(int(pid))
    return found


def start_mission(cmd: list[str], out: Path, timeout: float):
    """Start the launcher ``cmd`` (its output folder ``out``) and return it once its world
    reports the running phase (within ``timeout`` seconds); the launcher must still run."""
    import subprocess
    import time

    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    status = out / "logs" / "world_sim.stdout"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and p.poll() is None:
        if status.is_file() and '"phase": "running"' in status.read_text():
            break
        time.sleep(0.05)
    assert p.poll() is None, p.communicate()
    return p


@pytest.fixture
def clean_machine(tmp_path):
    """A folder for one swarm run; afterwards no process of the run (their command lines
    name the folder) and no new Fast DDS shared-memory file may be left. Leftover processes
    are SIGKILLed (only those) and the test fails."""
    from hetuav_ros.transport.dds import clean_shm, shm_files

    before = shm_files()
    yield tmp_path
    left = processes_mentioning(str(tmp_path))
    for pid in left:  # only processes of this test's own run
        os.kill(pid, signal.SIGKILL)
    clean_shm()  # files of processes the launcher SIGKILLed on purpose (fastdds keeps live ones)
    assert not left, f"processes left behind: {left}"
    assert not (shm_files() - before), f"shared-memory files left behind: {sorted(shm_files() - before)}"


def check_killed_mission(out: Path, victim: int, notice_within_s: float):
    """The checks every kill-a-UAV mission shares (launch_swarm's output folder ``out``):
    the mission completed with a valid schedule, the victim was SIGKILLed at or after its
    planned time and noticed within ``notice_within_s`` wall seconds, its timeline ends
    failed, and every other UAV process exited 0. Returns (summary, instance, schedule)."""
    import json

    from hetuav_ros.core.instance_io import load_instance
    from hetuav_ros.core.schedule import load_schedule
    from hetuav_ros.core.validate import validate_schedule

    summary = json.loads((out / "metrics.json").read_text())
    assert summary["mission_complete"] and summary["schedule_valid"]
    kill = summary["kills"][0]
    noticed = summary["deployment"]["failures_noticed"][f"uav_{victim}"]
    assert kill["uav"] == victim and kill["t"] >= kill["planned_t"]
    assert noticed["wall"] - kill["wall"] < notice_within_s, \
        f"a killed UAV must be noticed within {notice_within_s} s of wall time"
    inst = load_instance(out / "instance.json")
    sched = load_schedule(out / "schedule.json")
    assert validate_schedule(inst, sched) == []
    assert sched.uavs[victim].segments[-1].kind == "failed"
    codes = summary["processes"]["uav_exit_codes"]
    assert codes[f"uav_{victim}"] == -signal.SIGKILL
    bad = {u: c for u, c in codes.items() if u != f"uav_{victim}" and c != 0}
    assert not bad, f"surviving UAVs exited {bad}; their logs end:\n" + "\n".join(
        f"--- {u}\n" + "\n".join((out / "logs" / f"{u}.log").read_text(errors="replace").splitlines()[-40:])
        for u in list(bad)[:3] if (out / "logs" / f"{u}.log").is_file())
    return summary, inst, sched


def write_random_policy(path: Path, seed: int = 0, scale: float = 0.3):
    """A small policy (d_model 32, 4 heads) with random weights, saved to ``path`` in the
    shipped format: (model config, weights). Untrained, so it makes varied decisions."""
    import numpy as np

    from hetuav_ros.policy.checkpoint import Checkpoint, save_checkpoint
    from hetuav_ros.policy.spec import ModelConfig, param_shapes

    cfg = ModelConfig(d_model=32, n_heads=4, ff_hidden=48)
    rng = np.random.default_rng(seed)
    weights = {k: (rng.normal(size=s) * scale).astype(np.float32) for k, s in param_shapes(cfg).items()}
    save_checkpoint(path, Checkpoint(cfg, weights))
    return cfg, weights


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory) -> Path:
    """``write_random_policy``'s file, one per test module."""
    path = tmp_path_factory.mktemp("pol") / "random.npz"
    write_random_policy(path)
    return path


@pytest.fixture
def plain_tables(monkeypatch):
    """Plain-text tables whatever is installed, so the CLI's output is the same everywhere."""
    from hetuav_ros.cli import output

    monkeypatch.setattr(output, "USE_RICH", False)


@pytest.fixture
def instance_file(tmp_path) -> Path:
    """S1 seed 7, written by ``hetuav gen``."""
    from hetuav_ros.cli import main

    path = tmp_path / "inst.json"
    assert main(["gen", "--scenario", "S1", "--seed", "7", "-o", str(path)]) == 0
    return path
