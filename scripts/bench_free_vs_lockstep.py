#!/usr/bin/env python3
"""Free-running against lockstep on the fixed test sets, and how sensitive a mission is to
the order of simultaneous decisions (the yardstick for the difference).

    .venv/bin/python scripts/bench_free_vs_lockstep.py                       # policy, S1-S4, 20 instances each
    .venv/bin/python scripts/bench_free_vs_lockstep.py --planner greedy --instances 50 --scenarios S1 S2

Per instance of each scenario:

- lockstep: ``run_episode(instance, planner, seed=0)``; the lockstep deployment reproduces it
  exactly (tests/test_ros_agents.py, tests/test_ros_multiprocess.py);
- free: the same agents as the node processes (``ros.in_process.run_mission``, in-memory bus)
  in free mode: at an instant every free UAV decides at once on what it has heard;
- order: ``run_episode`` with episode seeds 1..K: only the order in which the simulator
  serves UAVs that decide at the same instant changes (the planners named here draw no
  other random numbers without perturbations).

Prints, per scenario: mean relative makespan difference free vs lockstep with a 95 %
confidence interval (t distribution), the per-instance range, the share of instances within
2 %, success rates; and the same for seed k vs seed 0 (lockstep against itself). Writes
``--json`` (default out/free_vs_lockstep.json).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hetuav_ros.bench.free_vs_lockstep import free_vs_lockstep  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", nargs="+", default=["S1", "S2", "S3", "S4"])
    ap.add_argument("--instances", type=int, default=20)
    ap.add_argument("--planner", default="policy")
    ap.add_argument("--order-seeds", type=int, default=2, help="K: lockstep with episode seeds 1..K (default 2)")
    ap.add_argument("--time-scale", type=float, default=1000.0,
                    help="free mode: simulation units per wall second between instants (default 1000)")
    ap.add_argument("--json", default=str(ROOT / "out" / "free_vs_lockstep.json"))
    a = ap.parse_args(argv)
    report = free_vs_lockstep(a.scenarios, a.instances, a.planner, a.order_seeds, a.time_scale)
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
