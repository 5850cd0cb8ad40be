"""The CP-SAT planner measured: time to proven optimality (part a), quality against greedy
(part b), against every other baseline (part c). ``scripts/bench_cpsat.py`` is the entry
point and describes the parts; every schedule goes through ``episodes.validated_episode``.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from ..core.files import read_json
from ..core.generator import generate
from ..core.model import Instance
from ..core.testsets import load_testset
from ..planners import get_planner
from .episodes import InvalidSchedule, validated_episode


def run_one(inst: Instance, time_limit: float, num_workers: int, seed: int) -> dict:
    """CP-SAT and greedy on one instance, both through the simulator and validated."""
    try:
        greedy, _ = validated_episode(inst, get_planner("greedy"), seed)
        sched, _ = validated_episode(inst, get_planner("cpsat", time_limit=time_limit, num_workers=num_workers), seed)
    except InvalidSchedule as e:
        raise SystemExit(str(e)) from None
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
            w0 = time.perf_counter()
            try:
                sched, cpu = validated_episode(inst, get_planner(name), 0)
            except InvalidSchedule as e:
                raise SystemExit(str(e)) from None
            wall = time.perf_counter() - w0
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


def run_parts(args) -> int:
    """The parts ``args.part`` names (``scripts/bench_cpsat.py``'s options), then ``--json``."""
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
