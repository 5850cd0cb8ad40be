"""Planners on the first instances of the test sets, one printed table each: the baselines
(greedy, HA, MMFA, CBBA by spec) and the metaheuristics (greedy, dispatch, GA, PSO).

``scripts/bench_baselines_simple.py`` and ``scripts/bench_metaheuristics.py`` are the entry
points; every run goes through ``episodes.validated_episode`` (an invalid schedule stops the
table: exit 1).
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
from pathlib import Path
from typing import Sequence

from ..core.errors import InputError
from ..core.testsets import load_testset
from ..planners import get_planner, planner_from_spec
from .episodes import InvalidSchedule, validated_episode

BASELINES = ["greedy", "ha", "mmfa", "cbba"]
METAHEURISTICS = ["greedy", "dispatch", "ga", "pso"]


def baselines_table(scenarios: Sequence[str], limit: int, planners: Sequence[str], seed: int,
                    json_path: Path | None = None) -> int:
    """Each planner spec on the first ``limit`` instances of each scenario: mean makespan
    (and its standard deviation), success rate, solve and CPU time, CBBA's rounds and messages."""
    for label in planners:  # bad names and options fail before any run
        try:
            planner_from_spec(label)
        except InputError as e:
            print(f"error: --planners {label}: {e}", file=sys.stderr)
            return 2

    print(f"# {platform.python_implementation()} {platform.python_version()}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}, seed {seed}")
    print(f"{'scenario':8s} {'planner':22s} {'makespan':>15s} {'success':>8s} {'solve [s]':>10s} {'cpu [s]':>8s}"
          f" {'rounds':>7s} {'messages':>9s}")
    rows, means = [], {}
    try:
        for scenario in scenarios:
            instances = load_testset(scenario, limit=limit)
            for label in planners:
                runs = []
                for inst in instances:
                    s, cpu = validated_episode(inst, planner_from_spec(label), seed, label)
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
    except InvalidSchedule as e:
        print(e, file=sys.stderr)
        return 1
    if json_path:
        json_path.write_text(json.dumps({"seed": seed, "limit": limit, "planners": list(planners),
                                         "rows": rows, "means": means}, indent=1, default=str))
    return 0


def _cell(r: dict) -> str:
    return f"{r['makespan']:10.2f} /{r['solve_time']:6.2f} /{r['cpu_time']:6.2f}"


def metaheuristics_table(scenarios: Sequence[str], limit: int, seed: int, budget: dict,
                         json_path: Path | None = None) -> int:
    """Greedy, dispatch, GA and PSO (``budget``: their pop_size/n_gen/time_limit) on the first
    ``limit`` instances of each scenario: per instance makespan / wall s / CPU s, then the means."""
    from ..planners import decoding  # noqa: F401  (registers "dispatch")

    rows = []
    summary = {}
    try:
        for scenario in scenarios:
            print(f"== {scenario} (first {limit}); makespan / wall s / CPU s")
            print(f"{'instance':10s}" + "".join(f"{name:>26s}" for name in METAHEURISTICS), flush=True)
            srows = []
            for inst in load_testset(scenario, limit=limit):
                row = {"scenario": scenario, "instance": inst.name}
                for name in METAHEURISTICS:
                    planner = get_planner(name, **(budget if name in ("ga", "pso") else {}))
                    s, cpu = validated_episode(inst, planner, seed, name)
                    row[name] = {"makespan": s.metrics["makespan"], "success_rate": s.metrics["success_rate"],
                                 "solve_time": s.planner["solve_time"], "cpu_time": cpu,
                                 "info": s.planner.get("info", {})}
                srows.append(row)
                print(f"{inst.name:10s}" + "".join(_cell(row[n]) for n in METAHEURISTICS), flush=True)
            means = {n: {"makespan": statistics.mean(r[n]["makespan"] for r in srows),
                         "success_rate": statistics.mean(r[n]["success_rate"] for r in srows),
                         "solve_time": statistics.mean(r[n]["solve_time"] for r in srows),
                         "cpu_time": statistics.mean(r[n]["cpu_time"] for r in srows)} for n in METAHEURISTICS}
            print(f"{'mean':10s}" + "".join(_cell(means[n]) for n in METAHEURISTICS))
            print(f"{'success':10s}" + "".join(f"{means[n]['success_rate']:26.2f}" for n in METAHEURISTICS), flush=True)
            summary[scenario] = means
            rows.extend(srows)
    except InvalidSchedule as e:
        print(e, file=sys.stderr)
        return 1
    if json_path:
        json_path.write_text(json.dumps({"budget": budget, "seed": seed, "rows": rows, "means": summary}, indent=1))
    return 0
