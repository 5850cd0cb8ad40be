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
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.core.testsets import load_testset  # noqa: E402
from hetuav_ros.core.validate import validate_schedule  # noqa: E402
from hetuav_ros.planners import get_planner, run_episode  # noqa: E402
import hetuav_ros.planners.decoding  # noqa: E402,F401  (registers "dispatch")

PLANNERS = ["greedy", "dispatch", "ga", "pso"]


def _cell(r: dict) -> str:
    return f"{r['makespan']:10.2f} /{r['solve_time']:6.2f} /{r['cpu_time']:6.2f}"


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
    rows = []
    summary = {}
    for scenario in args.scenarios:
        print(f"== {scenario} (first {args.limit}); makespan / wall s / CPU s")
        print(f"{'instance':10s}" + "".join(f"{name:>26s}" for name in PLANNERS), flush=True)
        srows = []
        for inst in load_testset(scenario, limit=args.limit):
            row = {"scenario": scenario, "instance": inst.name}
            for name in PLANNERS:
                planner = get_planner(name, **(budget if name in ("ga", "pso") else {}))
                cpu = time.process_time()
                s = run_episode(inst, planner, seed=args.seed)
                cpu = time.process_time() - cpu
                problems = validate_schedule(inst, s)
                if problems:
                    print(f"{inst.name} {name}: invalid schedule: {problems[0]}", file=sys.stderr)
                    return 1
                row[name] = {"makespan": s.metrics["makespan"], "success_rate": s.metrics["success_rate"],
                             "solve_time": s.planner["solve_time"], "cpu_time": cpu, "info": s.planner.get("info", {})}
            srows.append(row)
            print(f"{inst.name:10s}" + "".join(_cell(row[n]) for n in PLANNERS), flush=True)
        means = {n: {"makespan": statistics.mean(r[n]["makespan"] for r in srows),
                     "success_rate": statistics.mean(r[n]["success_rate"] for r in srows),
                     "solve_time": statistics.mean(r[n]["solve_time"] for r in srows),
                     "cpu_time": statistics.mean(r[n]["cpu_time"] for r in srows)} for n in PLANNERS}
        print(f"{'mean':10s}" + "".join(_cell(means[n]) for n in PLANNERS))
        print(f"{'success':10s}" + "".join(f"{means[n]['success_rate']:26.2f}" for n in PLANNERS), flush=True)
        summary[scenario] = means
        rows.extend(srows)
    if args.json:
        args.json.write_text(json.dumps({"budget": budget, "seed": args.seed, "rows": rows, "means": summary},
                                        indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
