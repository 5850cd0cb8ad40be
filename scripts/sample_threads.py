#!/usr/bin/env python3
"""CPU time per thread name of the processes whose command line contains a pattern.

    .venv/bin/python scripts/sample_threads.py --match uav_node --after 22 --window 6

Waits ``--after`` seconds (e.g. for a swarm's discovery to end), then reads every matching
process's threads from ``/proc/<pid>/task/*/stat`` twice, ``--window`` seconds apart, and
prints the CPU they used in between, summed by thread name (``python`` = the interpreter's
threads, ``dds.ev.0`` = Fast DDS's event thread, ``dds.udp.<port>`` = its receive threads),
in clock ticks (1/100 s). Linux only. docs/ROS.md, "Measurements", uses it on a 50-UAV swarm.
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time
from pathlib import Path


def snapshot(pattern: str, skip: int) -> dict[tuple[str, str], tuple[str, int]]:
    """(pid, tid) -> (thread name, utime + stime in ticks) for every matching process."""
    out = {}
    needle = pattern.encode()
    for pid in (p for p in os.listdir("/proc") if p.isdigit() and int(p) != skip):
        try:
            if needle not in Path(f"/proc/{pid}/cmdline").read_bytes():
                continue
            for tid in os.listdir(f"/proc/{pid}/task"):
                stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
                name = stat[stat.index("(") + 1:stat.rindex(")")]
                fields = stat[stat.rindex(")") + 2:].split()
                out[(pid, tid)] = (name, int(fields[11]) + int(fields[12]))
        except OSError:  # the process or thread has gone
            continue
    return out


def by_name(before: dict, after: dict) -> collections.Counter:
    used: collections.Counter = collections.Counter()
    for key, (name, ticks) in after.items():
        if key in before:
            used[name] += ticks - before[key][1]
    return used


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--match", required=True, help="a substring of the processes' command lines")
    ap.add_argument("--after", type=float, default=0.0, metavar="S", help="seconds to wait first (default 0)")
    ap.add_argument("--window", type=float, default=5.0, metavar="S", help="seconds between the two reads (default 5)")
    ap.add_argument("--top", type=int, default=15, help="rows to print (default 15)")
    args = ap.parse_args(argv)
    if args.after < 0 or args.window <= 0:
        ap.error(f"--after = {args.after}, --window = {args.window}: need --after >= 0 and --window > 0")
    time.sleep(args.after)
    before = snapshot(args.match, os.getpid())
    time.sleep(args.window)
    after = snapshot(args.match, os.getpid())
    used = by_name(before, after)
    pids = {pid for pid, _ in after}
    print(f"{len(pids)} processes matching {args.match!r}, {sum(used.values())} ticks in {args.window:g} s")
    for name, ticks in used.most_common(args.top):
        print(f"{name:24s} {ticks}")
    return 0 if pids else 1


if __name__ == "__main__":
    sys.exit(main())
