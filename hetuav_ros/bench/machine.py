"""The machine line of a benchmark report: CPU model, cores, RAM, OS, Python, commit, date."""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def ram_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 2**20  # kB -> GiB
    except (OSError, ValueError, IndexError):
        pass
    return None


def git_commit() -> str | None:
    """Short commit of the checkout, ``+dirty`` when the work tree has changes."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              timeout=5)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True, timeout=5)
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def machine_line(now: datetime.datetime | None = None) -> str:
    """e.g. ``Intel(R) Xeon(R) Processor, 2 cores, 23.4 GiB RAM, Linux 6.1, Python 3.11.9,
    commit 1a2b3c4, 2025-01-31 12:00 UTC``."""
    now = now or datetime.datetime.now(datetime.timezone.utc)
    ram = ram_gib()
    parts = [cpu_model(), f"{os.cpu_count()} cores"]
    if ram is not None:
        parts.append(f"{ram:.1f} GiB RAM")
    parts += [f"{platform.system()} {platform.release().split('-')[0]}", f"Python {platform.python_version()}"]
    commit = git_commit()
    if commit:
        parts.append(f"commit {commit}")
    parts.append(now.strftime("%Y-%m-%d %H:%M UTC"))
    return ", ".join(parts)
