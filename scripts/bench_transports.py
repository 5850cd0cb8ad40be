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
sys.path.insert(0, str(ROOT / "scripts"))

from bench_swarm import run_one  # noqa: E402  (the measurement code of the ROS 2 benchmark)

TRANSPORTS = {
    "zenoh": {"transport": "zenoh"},
    "zenoh-router": {"transport": "zenoh", "zenoh_router": True},
    "ros2": {"transport": "ros2"},
    "ros2-server": {"transport": "ros2", "dds_discovery": "server"},
    "mixed": {"transport": "mixed"},
}


def _fmt(x) -> str:
    if isinstance(x, bool):
        return "yes" if x else "no"
    return "-" if x is None else f"{x:g}" if isinstance(x, (int, float)) else str(x)


def _round(x, digits: int = 2):
    return None if x is None else round(x, digits)


def _pair(d: dict | None, a: str = "median", b: str = "p99") -> str:
    """``"a / b"`` of a measurement dict (``-`` when it is missing)."""
    return "-" if not d else f"{_fmt(d.get(a))} / {_fmt(d.get(b))}"


def table(rows: list[dict], transports: list[str]) -> str:
    """One markdown table per (mode, seed): a line per measure, a column per transport."""
    out = []
    keys = sorted({(r["mode"], r["seed"]) for r in rows})
    for mode, seed in keys:
        by = {r["label"]: r for r in rows if r["mode"] == mode and r["seed"] == seed}
        cols = [t for t in transports if t in by]
        n = next(iter(by.values()))["n"]
        out.append(f"\n**{next(iter(by.values()))['scenario']} seed {seed}, {n} UAV processes, {mode}**\n")
        out.append("| measure | " + " | ".join(cols) + " |")
        out.append("|---|" + "---|" * len(cols))

        def line(label: str, get) -> None:
            out.append(f"| {label} | " + " | ".join(get(by[c]) for c in cols) + " |")

        line("mission complete", lambda r: _fmt(r["mission_complete"]))
        line("discovery, launcher start -> full mesh (s)", lambda r: _fmt(r["discovery_from_launch_s"]))
        line("discovery, world's count (s)", lambda r: _fmt(_round(r["discovery_world_s"])))
        line("RSS per UAV process, median / max (MB)", lambda r: _pair(r["uav_rss_mb"], "median", "max"))
        line("PSS per UAV process, median / max (MB)", lambda r: _pair(r["uav_pss_mb"], "median", "max"))
        line("free -> world received, p50 / p99 (ms)", lambda r: _pair(r["latency_free_to_received_ms"]))
        line("  the same after t = 0, p50 / p99 (ms)",
             lambda r: _pair((r["latency_free_to_received_ms"] or {}).get("after_start")))
        line("ticket round trip, p50 / p99 (ms)", lambda r: _pair(r.get("ticket_round_trip_ms")))
        line("mission wall time (s)", lambda r: _fmt(_round(r["mission_wall_s"])))
        line("makespan", lambda r: _fmt(_round(r["makespan"], 3)))
        line("load average before / after", lambda r: f"{r['load_average_1min']['before']} / "
                                                     f"{r['load_average_1min']['after']}")
    return "\n".join(out)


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
    print(table(rows, transports))
    print(f"\nwrote {args.json}")
    return 0 if all(r["mission_complete"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
