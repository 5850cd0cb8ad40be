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
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.core.files import read_json  # noqa: E402
from hetuav_ros.core.generator import generate  # noqa: E402
from hetuav_ros.core.model import Instance  # noqa: E402
from hetuav_ros.core.testsets import load_testset  # noqa: E402
from hetuav_ros.core.validate import validate_schedule  # noqa: E402
from hetuav_ros.planners import get_planner, run_episode  # noqa: E402


def run_one(inst: Instance, time_limit: float, num_workers: int, seed: int) -> dict:
    """CP-SAT and greedy on one instance, both through the simulator and validated."""
    greedy = run_episode(inst, get_planner("greedy"), seed=seed)
    sched = run_episode(inst, get_planner("cpsat", time_limit=time_limit, num_workers=num_workers), seed=seed)
    for who, s in (("greedy", greedy), ("cpsat", sched)):
        problems = validate_schedule(inst, s)
        if problems:
            raise SystemExit(f"{inst.name}: the {who} schedule is invalid: {problems[:3]}")
    info = sched.planner["info"]
    return {
        "instance": inst.name, "n": inst.n, "p": inst.p, "status": info["status"],
        "wall_time": round(info["wall_time"], 3), "solve_time": round(sched.planner["solve_time"], 3),
        "objective": info["objective"], "lower_bound": info["lower_bound"], "model_bound": info["model_bound"],
        "gap": info["gap"], "retimed": sched.metrics["makespan"], "greedy": greedy.metrics["makespan"],
        "hint_objective": info.get("hint_objective"), "hint_source": info.get("hint_source"),
        "source": info.get("source", "cpsat"), "hints": info.get("hints"),
        "hint_generations": info.get("hint_generations"), "cpsat_objective": info.get("cpsat_objective"),
        "hint_time": info.get("hint_time"), "solve_limit": info.get("solve_limit"),
    }


def fmt(x, nd=3) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def part_a(args) -> list[dict]:
    print(f"## a) 9 UAVs, 3 types, 8 tasks, d = 3; time limit {args.limit_a:g} s, {args.workers} workers\n")
    print("| instance | status | time to optimal (s) | objective | lower bound | re-timed | greedy |")
    print("|---|---|---|---|---|---|---|")
    rows = []
    for seed in range(10):
        inst = generate(9, 3, 8, 3, seed, name=f"gen-9x8-{seed}")
        r = run_one(inst, args.limit_a, args.workers, seed=0)
        rows.append(r)
        t = fmt(r["wall_time"], 2) if r["status"] == "OPTIMAL" else f"> {args.limit_a:g}"
        print(f"| {r['instance']} | {r['status']} | {t} | {fmt(r['objective'])} | {fmt(r['lower_bound'])} "
              f"| {fmt(r['retimed'])} | {fmt(r['greedy'])} |", flush=True)
    solved = [r for r in rows if r["status"] == "OPTIMAL"]
    if solved:
        times = sorted(r["wall_time"] for r in solved)
        print(f"\nproven optimal: {len(solved)}/{len(rows)}; time to optimal: median {times[len(times) // 2]:.2f} s, "
              f"max {times[-1]:.2f} s\n")
    return rows


BASELINES = ["greedy", "dispatch", "ha", "mmfa", "cbba", "ga", "pso"]
TIE = 1e-6


def load() -> str:
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def run_baselines(insts, path: Path) -> dict:
    """Makespan, wall and CPU seconds of every baseline on every instance (cached in ``path``)."""
    cache = read_json(path, "cache") if path.exists() else {}  # the bounded reader: a FIFO is refused
    for inst in insts:
        for name in BASELINES:
            key = f"{inst.name}/{name}"
            if key in cache:
                continue
            c0, w0 = time.process_time(), time.perf_counter()
            sched = run_episode(inst, get_planner(name), seed=0)
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            problems = validate_schedule(inst, sched)
            if problems:
                raise SystemExit(f"{inst.name}: the {name} schedule is invalid: {problems[:3]}")
            cache[key] = {"makespan": sched.metrics["makespan"], "success_rate": sched.metrics.get("success_rate"),
                          "wall": wall, "cpu": cpu, "load": load()}
            print(f"  baseline {key}: {sched.metrics['makespan']:.3f} ({wall:.1f} s wall, {cpu:.1f} s CPU, "
                  f"load {load()})", flush=True)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(cache, indent=1) + "\n")
    return cache


def part_c(args) -> list[dict]:
    insts = [inst for sc in ("S1", "S2") for inst in load_testset(sc, args.count_c)]
    base = run_baselines(insts, args.baselines)
    if args.baselines_only:
        return []
    print(f"## c) first {args.count_c} of S1 and S2; CP-SAT time limit {args.limit_c:g} s, {args.workers} workers, "
          f"against {', '.join(BASELINES)} (default budgets)\n")
    print("| instance | status | wall (s) | CPU (s) | load | best hint (ticks) | GA/PSO gens | CP-SAT objective "
          "| lower bound | plan from | re-timed | best other | by | result |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for inst in insts:
        c0 = time.process_time()
        r = run_one(inst, args.limit_c, args.workers, seed=0)
        r["cpu"] = time.process_time() - c0
        r["load"] = load()
        others = {name: base[f"{inst.name}/{name}"]["makespan"] for name in BASELINES}
        best = min(others, key=others.get)
        r["best_other"], r["best_other_name"] = others[best], best
        r["others"] = others
        d = r["retimed"] - others[best]
        r["result"] = "win" if d < -TIE else "tie" if d <= TIE else "loss"
        rows.append(r)
        gens = r["hint_generations"] or {}
        print(f"| {r['instance']} | {r['status']} | {fmt(r['solve_time'], 1)} | {fmt(r['cpu'], 1)} | {r['load']} "
              f"| {fmt(r['hint_objective'])} ({r['hint_source']}) | {gens.get('ga', '-')}/{gens.get('pso', '-')} "
              f"| {fmt(r['cpsat_objective'])} | {fmt(r['lower_bound'])} | {r['source']} | {fmt(r['retimed'])} "
              f"| {fmt(others[best])} | {best} | {r['result']} |", flush=True)
    for sc in ("S1", "S2"):
        sr = [r for r in rows if r["instance"].startswith(sc)]
        if not sr:
            continue
        w = sum(r["result"] == "win" for r in sr)
        t = sum(r["result"] == "tie" for r in sr)
        n = len(sr)
        mean = sum(r["retimed"] for r in sr) / n
        means = {name: sum(r["others"][name] for r in sr) / n for name in BASELINES}
        improved = sum(r["cpsat_objective"] is not None and r["hint_objective"] is not None
                       and r["cpsat_objective"] < r["hint_objective"] for r in sr)
        print(f"\n{sc}: cpsat {w} wins / {t} ties / {n - w - t} losses against the best other baseline; "
              f"CP-SAT improved on its best hint on {improved}/{n}; "
              f"mean re-timed makespan cpsat {mean:.3f}, " + ", ".join(f"{k} {v:.3f}" for k, v in means.items())
              + f"; mean lower bound {sum(r['lower_bound'] for r in sr) / n:.3f}; "
              f"max wall {max(r['solve_time'] for r in sr):.1f} s")
    return rows


def part_b(args) -> list[dict]:
    print(f"## b) first {args.count} of S1 and S2; time limit {args.limit_b:g} s, {args.workers} workers\n")
    print("| instance | status | wall (s) | objective | lower bound | gap | re-timed | greedy | re-timed / greedy |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    for scenario in ("S1", "S2"):
        for inst in load_testset(scenario, args.count):
            r = run_one(inst, args.limit_b, args.workers, seed=0)
            rows.append(r)
            print(f"| {r['instance']} | {r['status']} | {fmt(r['wall_time'], 1)} | {fmt(r['objective'])} "
                  f"| {fmt(r['lower_bound'])} | {fmt(100 * r['gap'], 1)} % | {fmt(r['retimed'])} | {fmt(r['greedy'])} "
                  f"| {fmt(r['retimed'] / r['greedy'])} |", flush=True)
    return rows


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
    out = {}
    if "a" in args.part:
        out["a"] = part_a(args)
    if "b" in args.part:
        out["b"] = part_b(args)
    if "c" in args.part:
        out["c"] = part_c(args)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
