"""Free-running against lockstep on the fixed test sets, and how sensitive a mission is to
the order of simultaneous decisions (``scripts/bench_free_vs_lockstep.py`` is the entry
point and describes the columns).
"""

from __future__ import annotations

import platform
import time
from typing import Sequence

import numpy as np

from ..core.testsets import load_testset
from ..planners import planner_from_spec
from ..planners.episode import run_episode
from ..ros.in_process import run_mission
from ..ros.world_agent import FREE
from .validation import ci95_half_width


def _success(schedule) -> float:
    return float(schedule.metrics["success_rate"])


def _stats(rel: list[float]) -> dict:
    a = np.asarray(rel)
    half = ci95_half_width(a)
    return {"mean": float(a.mean()), "ci95": half, "min": float(a.min()), "max": float(a.max()),
            "within_2pct": float(np.mean(np.abs(a) <= 0.02)), "n": int(len(a))}


def free_vs_lockstep(scenarios: Sequence[str], instances: int, planner: str, order_seeds: int,
                     time_scale: float) -> dict:
    """Prints the Markdown table, one row per scenario; returns the report (``--json``)."""
    report = {"planner": planner, "instances": instances, "order_seeds": order_seeds,
              "time_scale": time_scale, "machine": f"{platform.processor() or platform.machine()}, "
              f"{platform.python_version()}", "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "scenarios": {}}
    print(f"| scenario | free - lockstep: mean [95 % CI] | range | within 2 % | seed k - seed 0 (lockstep): mean "
          f"[95 % CI] | range | within 2 % | success lockstep / free |")
    print("|---|---|---|---|---|---|---|---|")
    for sc in scenarios:
        free_rel, order_rel, succ_l, succ_f, rows = [], [], [], [], []
        for inst in load_testset(sc, instances):
            lock = run_episode(inst, planner_from_spec(planner), seed=0)
            m0 = lock.metrics["makespan"]
            res = run_mission(inst, planner=planner, seed=0, mode=FREE, time_scale=time_scale, max_wall=600)
            mf = res.schedule.metrics["makespan"]
            free_rel.append(mf / m0 - 1)
            succ_l.append(_success(lock))
            succ_f.append(_success(res.schedule))
            others = [run_episode(inst, planner_from_spec(planner), seed=k).metrics["makespan"]
                      for k in range(1, order_seeds + 1)]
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
    return report
