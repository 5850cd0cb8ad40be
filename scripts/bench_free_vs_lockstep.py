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
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hetuav_ros.core.testsets import load_testset  # noqa: E402
from hetuav_ros.planners import planner_from_spec  # noqa: E402
from hetuav_ros.planners.episode import run_episode  # noqa: E402
from hetuav_ros.ros.in_process import run_mission  # noqa: E402
from hetuav_ros.ros.world_agent import FREE  # noqa: E402


def _success(schedule) -> float:
    return float(schedule.metrics["success_rate"])


def _stats(rel: list[float]) -> dict:
    from scipy import stats

    a = np.asarray(rel)
    half = float(stats.t.ppf(0.975, len(a) - 1) * a.std(ddof=1) / np.sqrt(len(a))) if len(a) > 1 else float("nan")
    return {"mean": float(a.mean()), "ci95": half, "min": float(a.min()), "max": float(a.max()),
            "within_2pct": float(np.mean(np.abs(a) <= 0.02)), "n": int(len(a))}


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
    report = {"planner": a.planner, "instances": a.instances, "order_seeds": a.order_seeds,
              "time_scale": a.time_scale, "machine": f"{platform.processor() or platform.machine()}, "
              f"{platform.python_version()}", "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "scenarios": {}}
    print(f"| scenario | free - lockstep: mean [95 % CI] | range | within 2 % | seed k - seed 0 (lockstep): mean "
          f"[95 % CI] | range | within 2 % | success lockstep / free |")
    print("|---|---|---|---|---|---|---|---|")
    for sc in a.scenarios:
        free_rel, order_rel, succ_l, succ_f, rows = [], [], [], [], []
        for inst in load_testset(sc, a.instances):
            lock = run_episode(inst, planner_from_spec(a.planner), seed=0)
            m0 = lock.metrics["makespan"]
            res = run_mission(inst, planner=a.planner, seed=0, mode=FREE, time_scale=a.time_scale, max_wall=600)
            mf = res.schedule.metrics["makespan"]
            free_rel.append(mf / m0 - 1)
            succ_l.append(_success(lock))
            succ_f.append(_success(res.schedule))
            others = [run_episode(inst, planner_from_spec(a.planner), seed=k).metrics["makespan"]
                      for k in range(1, a.order_seeds + 1)]
            order_rel += [m / m0 - 1 for m in others]
            rows.append({"instance": inst.name, "lockstep": m0, "free": mf, "free_outcome": res.outcome,
                         "order_seeds": others})
        fs, os_ = _stats(free_rel), _stats(order_rel)
        report["scenarios"][sc] = {"free_vs_lockstep": fs, "seed_vs_seed0": os_, "success_lockstep":
                                   float(np.mean(succ_l)), "success_free": float(np.mean(succ_f)), "runs": rows}
        pct = lambda x: f"{100 * x:+.1f} %"  # noqa: E731
        print(f"| {sc} ({fs['n']}) | {pct(fs['mean'])} [{100 * fs['ci95']:.1f}] | {pct(fs['min'])} .. {pct(fs['max'])}"
              f" | {100 * fs['within_2pct']:.0f} % | {pct(os_['mean'])} [{100 * os_['ci95']:.1f}] | "
              f"{pct(os_['min'])} .. {pct(os_['max'])} | {100 * os_['within_2pct']:.0f} % | "
              f"{np.mean(succ_l):.3f} / {np.mean(succ_f):.3f} |", flush=True)
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
