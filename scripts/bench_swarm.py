#!/usr/bin/env python3
"""Measure the decentralised deployment: one world_sim + N uav_node processes per mission.

    .venv/bin/python scripts/bench_swarm.py --scenario S4 --seeds 0 --modes lockstep,free
    .venv/bin/python scripts/bench_swarm.py --scenario S2 --seeds 0,1,2 --modes lockstep,free --time-scale 5

For each mission it reports: discovery (launcher start -> the world saw every UAV with a
full mesh; and the world's own count from its start), memory of each UAV process (RSS and
PSS, the peak of samples taken every 0.5 s during the mission), whether torch was loaded
in any UAV process, the latency from a UAV learning it is free to the world receiving its
answer (median, p99, max), mission wall time, and the results (success, makespan). With
both modes, the relative difference of free-running to lockstep, per instance.
Writes everything to --json (default out/bench_swarm.json). Needs rclpy (requirements/ros.txt).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hetuav_ros.bench.swarm import free_vs_lockstep, run_one  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="S4")
    ap.add_argument("--seeds", default="0", help="comma-separated episode/instance seeds")
    ap.add_argument("--modes", default="lockstep,free")
    ap.add_argument("--time-scale", type=float, default=5.0, help="free mode: sim units per wall second")
    ap.add_argument("--planner", default="greedy", metavar="SPEC",
                    help="the UAVs' planner spec, e.g. policy:path=policies/x.npz (default greedy)")
    ap.add_argument("--out", default=str(ROOT / "out" / "bench_swarm"))
    ap.add_argument("--json", default=str(ROOT / "out" / "bench_swarm.json"))
    args = ap.parse_args()
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        for mode in args.modes.split(","):
            print(f"[bench_swarm] {args.scenario} seed {seed} {mode} ...", file=sys.stderr, flush=True)
            row = run_one(Path(args.out) / f"{args.scenario}-{seed}-{mode}", args.scenario, seed, mode,
                          args.time_scale, args.planner)
            rows.append(row)
            print(json.dumps(row), flush=True)
    comparison = free_vs_lockstep(rows)
    report = {"host": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}, "runs": rows,
              "free_vs_lockstep": comparison}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    for c in comparison:
        print(f"seed {c['seed']}: makespan lockstep {c['makespan_lockstep']:.3f}, free {c['makespan_free']:.3f} "
              f"({100 * c['relative_difference']:+.2f}%), success {c['success_lockstep']} / {c['success_free']}")
    print(f"wrote {args.json}")
    return 0 if all(r["mission_complete"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
