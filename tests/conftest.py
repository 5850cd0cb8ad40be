"""Fixtures shared by the multi-process tests (ROS 2 and Zenoh swarms)."""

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
