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
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.core.errors import InputError  # noqa: E402
from hetuav_ros.core.testsets import load_testset  # noqa: E402
from hetuav_ros.core.validate import validate_schedule  # noqa: E402
from hetuav_ros.planners import planner_from_spec, run_episode  # noqa: E402

PLANNERS = ["greedy", "ha", "mmfa", "cbba"]
SCENARIOS = ["S1", "S2", "S3", "S4"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=SCENARIOS)
    ap.add_argument("--limit", type=int, default=10, help="first N instances of each test set")
    ap.add_argument("--planners", nargs="+", default=PLANNERS, help="planner specs: name or name:key=value,...")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="write every row and the means here")
    args = ap.parse_args(argv)
    planners = args.planners
    for label in planners:  # bad names and options fail before any run
        try:
            planner_from_spec(label)
        except InputError as e:
            print(f"error: --planners {label}: {e}", file=sys.stderr)
            return 2

    print(f"# {platform.python_implementation()} {platform.python_version()}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}, seed {args.seed}")
    print(f"{'scenario':8s} {'planner':22s} {'makespan':>15s} {'success':>8s} {'solve [s]':>10s} {'cpu [s]':>8s}"
          f" {'rounds':>7s} {'messages':>9s}")
    rows, means = [], {}
    for scenario in args.scenarios:
        instances = load_testset(scenario, limit=args.limit)
        for label in planners:
            runs = []
            for inst in instances:
                cpu0 = time.process_time()
                s = run_episode(inst, planner_from_spec(label), seed=args.seed)
                cpu = time.process_time() - cpu0
                problems = validate_schedule(inst, s)
                if problems:
                    print(f"{inst.name} {label}: invalid schedule: {problems[0]}", file=sys.stderr)
                    return 1
                info = s.planner.get("info", {})
                runs.append({"scenario": scenario, "instance": inst.name, "planner": label,
                             "makespan": s.metrics["makespan"], "success_rate": s.metrics["success_rate"],
                             "solve_time": s.planner["solve_time"], "cpu_time": cpu,
                             "deadlock": s.outcome["deadlock"], "timeout": s.outcome["timeout"], "info": info})
            rows.extend(runs)
            m = {key: statistics.mean(r[key] for r in runs)
                 for key in ("makespan", "success_rate", "solve_time", "cpu_time")}
            m["makespan_std"] = statistics.pstdev(r["makespan"] for r in runs)
            for key in ("rounds", "messages"):
                if all(key in r["info"] for r in runs):
                    m[key] = statistics.mean(r["info"][key] for r in runs)
            means.setdefault(scenario, {})[label] = m
            extra = (f" {m['rounds']:7.1f} {m['messages']:9.0f}" if "rounds" in m and "messages" in m else "")
            print(f"{scenario:8s} {label:22s} {m['makespan']:8.2f} ±{m['makespan_std']:5.2f} {m['success_rate']:8.3f}"
                  f" {m['solve_time']:10.3f} {m['cpu_time']:8.3f}{extra}", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"seed": args.seed, "limit": args.limit, "planners": args.planners,
                                         "rows": rows, "means": means}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
