#!/usr/bin/env python3
"""Micro-benchmark: per-decision cost of the simulator and the observation builder.

Runs the greedy planner (``get_planner("greedy")``) through the simulator on instances of
scenarios S1..S4 (``generator.generate_scenario``), building every decision's observation
with one ``ObservationBuilder`` per UAV (as the training env does), and reports the mean
microseconds per decision split into

- ``sim``: ``sim.view()`` + ``sim.act(a)`` (the simulator's share of a decision),
- ``obs``: ``ObservationBuilder.build(view)``,
- ``plan``: ``planner.decide(view)`` (greedy; not part of the target),

plus decisions per episode, simulator construction and ``sim.schedule()`` (metrics) per
episode, and machine information. Targets (sim + obs per decision): <= 250 us on S2 and
<= 1000 us on S4.

    python3 scripts/bench_sim.py                      # all scenarios, 20 episodes each
    python3 scripts/bench_sim.py -s S4 -e 50 --json out.json
    python3 scripts/bench_sim.py --profile S4         # cProfile of sim + obs on S4
"""

from __future__ import annotations

import argparse
import cProfile
import datetime
import json
import os
import platform
import pstats
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from hetuav_ros.core.observation import ObservationBuilder  # noqa: E402
from hetuav_ros.core.simulator import Simulator  # noqa: E402
from hetuav_ros.planners import get_planner  # noqa: E402

TARGETS_US = {"S2": 250.0, "S4": 1000.0}
SIZES = {"S1": (9, 3, 20, 3), "S2": (15, 5, 20, 5), "S3": (25, 5, 20, 5), "S4": (50, 5, 50, 5)}


def make_instance(name: str, seed: int):
    try:
        from hetuav_ros.core.generator import generate_scenario
    except ImportError:  # generator not there yet: same sizes, own numpy draw
        return _fallback_instance(name, seed)
    return generate_scenario(name, seed)


def _fallback_instance(name: str, seed: int):
    from hetuav_ros.core.model import Instance, Task, UavType
    n, m, p, d = SIZES[name]
    rng = np.random.default_rng(seed)
    ks = rng.choice(np.arange(1, 2**d), size=m, replace=False)
    skills = [tuple(int((k >> j) & 1) for j in range(d)) for k in ks]
    fleet = np.sum(np.array(skills), axis=0) * (n // m)
    tasks = []
    for _ in range(p):
        r = np.zeros(d, dtype=int)
        while not r.any():
            r = rng.integers(0, np.minimum(fleet, 1) + 1)
        tasks.append(Task(tuple(rng.random(2)), tuple(int(x) for x in r), float(rng.uniform(0.1, 5.0))))
    types = tuple(UavType(skills[i], tuple(rng.random(2)), count=n // m) for i in range(m))
    return Instance(types, tuple(tasks), name=f"{name}-fallback-{seed}")


def machine_info() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
        "platform": platform.platform(), "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
    }


def run_episode(inst, seed: int, window: int) -> dict:
    pc = time.perf_counter
    planner = get_planner("greedy")
    planner.reset(inst, seed)
    t0 = pc()
    sim = Simulator(inst, seed=seed)
    builders = [ObservationBuilder(inst, window) for _ in range(inst.n)]
    t_setup = pc() - t0
    t_sim = t_obs = t_plan = 0.0
    while not sim.done:
        a0 = pc()
        view = sim.view()
        a1 = pc()
        builders[view.uav].build(view)
        a2 = pc()
        action = planner.decide(view)
        a3 = pc()
        sim.act(action)
        a4 = pc()
        t_sim += (a1 - a0) + (a4 - a3)
        t_obs += a2 - a1
        t_plan += a3 - a2
    a0 = pc()
    sched = sim.schedule(planner={"name": "greedy"})
    t_sched = pc() - a0
    return {"decisions": sim.decisions, "sim": t_sim, "obs": t_obs, "plan": t_plan, "setup": t_setup,
            "schedule": t_sched, "makespan": sched.metrics["makespan"], "rollbacks": int(sim.rollbacks.sum())}


def bench(name: str, episodes: int, seed0: int, window: int) -> dict:
    insts = [make_instance(name, seed0 + k) for k in range(episodes)]
    run_episode(insts[0], seed0, window)  # warm-up (imports, caches)
    rows = [run_episode(inst, seed0 + k, window) for k, inst in enumerate(insts)]
    dec = sum(r["decisions"] for r in rows)
    us = lambda key: 1e6 * sum(r[key] for r in rows) / dec  # noqa: E731
    per_ep = lambda key: 1e3 * sum(r[key] for r in rows) / len(rows)  # noqa: E731
    out = {
        "scenario": name, "n_p_d": [insts[0].n, insts[0].p, insts[0].d], "episodes": episodes,
        "decisions_per_episode": dec / len(rows),
        "us_per_decision": {"sim": us("sim"), "obs": us("obs"), "sim+obs": us("sim") + us("obs"), "plan": us("plan")},
        "ms_per_episode": {"setup": per_ep("setup"), "schedule": per_ep("schedule")},
        "rollbacks_per_episode": sum(r["rollbacks"] for r in rows) / len(rows),
        "mean_makespan": float(np.mean([r["makespan"] for r in rows])),
    }
    if name in TARGETS_US:
        out["target_us"] = TARGETS_US[name]
        out["meets_target"] = out["us_per_decision"]["sim+obs"] <= TARGETS_US[name]
    return out


def profile(name: str, episodes: int, seed0: int, window: int, top: int) -> None:
    insts = [make_instance(name, seed0 + k) for k in range(episodes)]
    run_episode(insts[0], seed0, window)
    prof = cProfile.Profile()
    prof.enable()
    for k, inst in enumerate(insts):
        run_episode(inst, seed0 + k, window)
    prof.disable()
    st = pstats.Stats(prof)
    st.sort_stats("tottime").print_stats(top)
    st.sort_stats("cumulative").print_stats(top)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-s", "--scenarios", nargs="+", default=["S1", "S2", "S3", "S4"])
    ap.add_argument("-e", "--episodes", type=int, default=20)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--window", type=int, default=6)
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument("--profile", metavar="SCENARIO", help="cProfile this scenario instead of benchmarking")
    ap.add_argument("--top", type=int, default=30)
    args = ap.parse_args(argv)
    info = machine_info()
    print("machine: " + ", ".join(f"{k}={v}" for k, v in info.items()))
    if args.profile:
        profile(args.profile, args.episodes, args.seed0, args.window, args.top)
        return 0
    results = []
    print(f"{'scen':4} {'n,p,d':>9} {'dec/ep':>7} {'sim us':>8} {'obs us':>8} {'sim+obs':>8} {'plan us':>8} "
          f"{'setup ms':>8} {'sched ms':>8} {'target':>7}")
    for name in args.scenarios:
        r = bench(name, args.episodes, args.seed0, args.window)
        results.append(r)
        u, e = r["us_per_decision"], r["ms_per_episode"]
        tgt = "" if "target_us" not in r else f"{'OK' if r['meets_target'] else 'MISS'} {r['target_us']:.0f}"
        print(f"{name:4} {','.join(map(str, r['n_p_d'])):>9} {r['decisions_per_episode']:7.1f} {u['sim']:8.1f} "
              f"{u['obs']:8.1f} {u['sim+obs']:8.1f} {u['plan']:8.1f} {e['setup']:8.2f} {e['schedule']:8.2f} {tgt:>7}")
    if args.json:
        args.json.write_text(json.dumps({"machine": info, "results": results}, indent=2))
    return 0 if all(r.get("meets_target", True) for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
