#!/usr/bin/env python3
"""Greedy vs decoder only (``dispatch``) vs GA vs PSO on the first instances of test sets.

    .venv/bin/python scripts/bench_metaheuristics.py                    # S1 and S2, 10 each
    .venv/bin/python scripts/bench_metaheuristics.py --scenarios S1 --limit 3 --json out.json

Every planner runs through ``run_episode`` (the one simulator, nominal parameters; greedy
online with CCT, the offline plans in plan mode) and every schedule is validated. Printed
per instance: makespan and solve time of each planner (planning + decisions, wall seconds
as ``run_episode`` records them, and the CPU seconds of this process, which a busy shared
machine inflates much less); then the means per scenario. GA and PSO run with their default budgets unless
``--pop-size``/``--n-gen``/``--time-limit`` say otherwise. The instances run one after
another on one core: solve times are those of a quiet machine only if it is quiet.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.bench.tables import metaheuristics_table  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["S1", "S2"])
    ap.add_argument("--limit", type=int, default=10, help="first N instances of each test set")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pop-size", type=int, default=None)
    ap.add_argument("--n-gen", type=int, default=None)
    ap.add_argument("--time-limit", type=float, default=None)
    ap.add_argument("--json", type=Path, default=None, help="write every row and the means here")
    args = ap.parse_args(argv)
    budget = {k: v for k, v in (("pop_size", args.pop_size), ("n_gen", args.n_gen),
                                ("time_limit", args.time_limit)) if v is not None}
    return metaheuristics_table(args.scenarios, args.limit, args.seed, budget, args.json)


if __name__ == "__main__":
    sys.exit(main())
