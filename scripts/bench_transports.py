#!/usr/bin/env python3
"""Zenoh against ROS 2 in one run: the same missions, one world + N UAV processes each.

    .venv/bin/python scripts/bench_transports.py                       # S4 (50 UAVs), seed 0, lockstep + free
    .venv/bin/python scripts/bench_transports.py --transports zenoh,ros2 --modes lockstep --seeds 0,1
    .venv/bin/python scripts/bench_transports.py --transports zenoh,zenoh-router,ros2

Each mission is measured by ``scripts/bench_swarm.py``'s ``run_one`` (the same code for
every transport): discovery (launcher start -> the world saw every UAV in a full mesh;
target <= 10 s over Zenoh), peak RSS and PSS of each UAV process, the latency from a UAV
learning it is free to the world receiving its broadcast answer (p50 / p99, target p99 <=
20 ms over Zenoh; it includes the planner's decision, so it bounds the broadcast latency
from above), the ticket round trip, the mission's result. Transports alternate per mission
(zenoh, ros2, zenoh, ...) so that both see the same machine load. ``zenoh-router``: Zenoh
through a router the launcher starts (clients) instead of peers. ``ros2``: DDS with simple
discovery (the launcher's default); ``ros2-server``: with the mission's Fast DDS discovery
server (``--dds-discovery server``).

Writes --json (default out/bench_transports.json) and prints a markdown table, one column per
transport, ready for docs/BENCHMARKS.md. Needs eclipse-zenoh (requirements/zenoh.txt) and,
for ros2, rclpy (requirements/ros.txt).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hetuav_ros.bench.swarm import TRANSPORTS, run_one, transport_table  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog="\n\n".join(__doc__.split("\n\n")[1:]),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="S4", help="S4: 50 UAVs (default)")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--modes", default="lockstep,free")
    ap.add_argument("--transports", default="zenoh,ros2", help=f"comma-separated, of {', '.join(TRANSPORTS)}")
    ap.add_argument("--time-scale", type=float, default=5.0)
    ap.add_argument("--planner", default="greedy")
    ap.add_argument("--out", default=str(ROOT / "out" / "bench_transports"))
    ap.add_argument("--json", default=str(ROOT / "out" / "bench_transports.json"))
    args = ap.parse_args()
    transports = [t for t in args.transports.split(",") if t]
    unknown = [t for t in transports if t not in TRANSPORTS]
    if unknown:
        ap.error(f"--transports {unknown}: expected some of {', '.join(TRANSPORTS)}")
    rows = []
    t0 = time.monotonic()
    for seed in (int(s) for s in args.seeds.split(",")):
        for mode in args.modes.split(","):
            for label in transports:
                print(f"[bench_transports] {args.scenario} seed {seed} {mode} over {label} ...", file=sys.stderr,
                      flush=True)
                row = run_one(Path(args.out) / f"{args.scenario}-{seed}-{mode}-{label}", args.scenario, seed, mode,
                              args.time_scale, args.planner, swarm_options=TRANSPORTS[label])
                row["label"] = label
                rows.append(row)
                print(json.dumps(row), flush=True)
    report = {"host": {"cpus": os.cpu_count(), "python": sys.version.split()[0], "machine": platform.machine()},
              "wall_s": round(time.monotonic() - t0, 1), "runs": rows}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(transport_table(rows, transports))
    print(f"\nwrote {args.json}")
    return 0 if all(r["mission_complete"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
