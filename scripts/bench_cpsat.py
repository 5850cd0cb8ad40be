#!/usr/bin/env python3
"""Benchmark the CP-SAT planner: time to proven optimality, and quality against greedy.

Part a: 10 generated instances (9 UAVs, 3 types, 8 tasks, d = 3; seeds 0..9, below the
test-set seeds), time limit 30 s: status and the time CP-SAT took to prove optimality.
Part b: the first 5 instances of the S1 and S2 test sets, time limit 60 s: objective,
proven lower bound, gap, and the simulator's re-timed makespan against greedy's.
Part c (the issue's target): the first 10 instances of S1 and S2, CP-SAT with time limit
60 s against every other baseline at its default budget (greedy, dispatch, ha, mmfa, cbba,
ga, pso): per instance the best hint CP-SAT started from (its integer makespan and planner;
the GA and PSO hints are short runs of those planners, see ``cpsat``: on a quiet machine
they finish their default generations, printed as "GA/PSO gens"), CP-SAT's own objective,
the lower bound, whose plan was returned, the re-timed makespan, wall and CPU seconds, the
best other baseline and win / tie / loss (tie: within 1e-6). The baselines
are deterministic (GA and PSO stop on their generation budget, not on time), so they run
once and are cached in ``--baselines`` (JSON; delete it to re-run them). CPU seconds are
this process's (``time.process_time``: all of CP-SAT's threads), and the 1-minute load
average is printed with each row: the machine is shared.

Every schedule is run through the one simulator (``run_episode``) and checked with
``validate_schedule``. Makespans in time units; times in wall-clock seconds.

    .venv/bin/python scripts/bench_cpsat.py                  # both parts (about 15 min at most)
    .venv/bin/python scripts/bench_cpsat.py --part a --json out.json
    .venv/bin/python scripts/bench_cpsat.py --part c --json out/bench_cpsat_c.json   # about 20 min + baselines
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.bench.cpsat import run_baselines, run_parts  # noqa: E402,F401  (run_baselines: tests)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("a", "b", "c", "ab", "abc"), default="ab", help="which part(s) to run")
    ap.add_argument("--limit-a", type=float, default=30.0, help="time limit of part a (s)")
    ap.add_argument("--limit-b", type=float, default=60.0, help="time limit of part b (s)")
    ap.add_argument("--count", type=int, default=5, help="instances per test set in part b")
    ap.add_argument("--limit-c", type=float, default=60.0, help="CP-SAT time limit of part c (s)")
    ap.add_argument("--count-c", type=int, default=10, help="instances per test set in part c")
    ap.add_argument("--baselines", type=Path, default=Path("out/bench_cpsat_baselines.json"),
                    help="cache of the baselines' results in part c")
    ap.add_argument("--baselines-only", action="store_true", help="part c: run (or complete) the baselines only")
    ap.add_argument("--workers", type=int, default=8, help="CP-SAT workers")
    ap.add_argument("--json", type=Path, help="also write the rows to this JSON file")
    args = ap.parse_args(argv)
    return run_parts(args)


if __name__ == "__main__":
    sys.exit(main())
