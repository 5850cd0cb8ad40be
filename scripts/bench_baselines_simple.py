#!/usr/bin/env python3
"""Greedy vs HA vs MMFA vs CBBA on the first instances of the test sets S1..S4.

    .venv/bin/python scripts/bench_baselines_simple.py                        # S1..S4, 10 each
    .venv/bin/python scripts/bench_baselines_simple.py --scenarios S1 --limit 3 --json out.json
    .venv/bin/python scripts/bench_baselines_simple.py --planners ha ha:cost=arrival cbba:graph=ring

A planner is a name or ``name:key=value,key=value`` (constructor options; values are read
as JSON when they parse, as strings otherwise). Every planner runs through ``run_episode``
(the one simulator, nominal parameters; greedy online with CCT, the offline plans in plan
mode) and every schedule is validated (an invalid one stops the run). Printed per scenario
and planner: mean makespan (with its standard deviation), mean success rate, mean solve
time (``run_episode``'s wall clock: planning + decisions, seconds) and mean CPU time of the
same; for CBBA also the mean auction rounds and messages. Instances run one after another
in this process; on a shared machine the CPU time is the steadier of the two times.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.bench.tables import BASELINES, baselines_table  # noqa: E402

SCENARIOS = ["S1", "S2", "S3", "S4"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=SCENARIOS)
    ap.add_argument("--limit", type=int, default=10, help="first N instances of each test set")
    ap.add_argument("--planners", nargs="+", default=BASELINES, help="planner specs: name or name:key=value,...")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="write every row and the means here")
    args = ap.parse_args(argv)
    return baselines_table(args.scenarios, args.limit, args.planners, args.seed, args.json)


if __name__ == "__main__":
    sys.exit(main())
