"""scripts/sample_threads.py: CPU per thread name of matching processes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "sample_threads.py"


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_counts_the_cpu_of_a_busy_matching_process():
    busy = subprocess.Popen([sys.executable, "-c", "import time\nend = time.time() + 20\nwhile time.time() < end: pass",
                             "busy-probe-4711"])
    try:
        r = subprocess.run([sys.executable, str(SCRIPT), "--match", "busy-probe-4711", "--window", "1"],
                           capture_output=True, text=True, timeout=30)
    finally:
        busy.kill()
        busy.wait()
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("1 processes matching 'busy-probe-4711'")
    name, ticks = lines[1].split()
    assert name == "python" and int(ticks) >= 20   # a spinning thread: ~100 ticks per second


def test_no_matching_process_is_exit_1():
    r = subprocess.run([sys.executable, str(SCRIPT), "--match", "no-such-process-9q8w", "--window", "0.1"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 1 and r.stdout.startswith("0 processes")
