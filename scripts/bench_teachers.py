#!/usr/bin/env python3
"""How much of an offline plan survives the online rules: the imitation teachers compared.

    .venv/bin/python scripts/bench_teachers.py --scenario S1 --instances 12 --teachers online:dispatch online:ga:n_gen=10

For each teacher (a planner spec ``online:NAME[:KEY=VALUE,...]``, ``planners/spec.py``): the mean makespan of its plan in plan
mode (``run_episode`` of the offline planner: any open task legal, home always legal, no
CCT), followed under the online legality rule without CCT, and followed under the online
rules with CCT (``PlanTeacher``, what the policy imitates and must itself obey), next to the
greedy planner's, on generated instances with TRAINING seeds (5000 + k by default: never a
test-set seed). The two online columns split what a plan loses to decentralised execution
into the legality rule (a UAV contributes to every task it picks, and goes home only when
no open task needs it) and the CCT rollbacks.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.core.config import SimConfig  # noqa: E402
from hetuav_ros.core.generator import generate_scenario  # noqa: E402
from hetuav_ros.core.testsets import TRAINING_SEED_LIMIT  # noqa: E402
from hetuav_ros.planners import get_planner, run_episode  # noqa: E402
from hetuav_ros.planners.base import OfflinePlanner  # noqa: E402
from hetuav_ros.planners.follow import PlanTeacher  # noqa: E402
from hetuav_ros.planners.spec import planner_from_spec  # noqa: E402


class Memo(OfflinePlanner):
    """The wrapped planner, planning each (instance, seed) once for the three runs."""

    def __init__(self, planner: OfflinePlanner):
        self.planner, self.name, self.plans = planner, planner.name, {}

    def settings(self):
        return self.planner.settings()

    def plan(self, instance, seed, start=None):
        assert start is None
        key = (id(instance), seed)
        if key not in self.plans:
            self.plans[key] = self.planner.plan(instance, seed)
        return self.plans[key]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="S1")
    ap.add_argument("--instances", type=int, default=12)
    ap.add_argument("--first-seed", type=int, default=5000)
    ap.add_argument("--teachers", nargs="+", default=["online:dispatch", "online:ga:n_gen=10"], metavar="SPEC",
                    help="teacher specs online[:cache=DIR]:NAME[:KEY=VALUE,...]")
    a = ap.parse_args(argv)
    seeds = range(a.first_seed, a.first_seed + a.instances)
    if a.instances < 1 or a.first_seed < 0 or seeds[-1] >= TRAINING_SEED_LIMIT:
        ap.error(f"--first-seed/--instances: seeds must lie in [0, {TRAINING_SEED_LIMIT})")
    instances = [generate_scenario(a.scenario, s) for s in seeds]
    greedy = get_planner("greedy")
    base = np.mean([run_episode(inst, greedy, seed=s).metrics["makespan"] for inst, s in zip(instances, seeds)])
    print(f"| {a.scenario}, {a.instances} instances (seeds {seeds[0]}-{seeds[-1]}) | plan mode | online rule, no CCT "
          "| followed online (CCT) | planning s / episode |")
    print("|---|---|---|---|---|")
    print(f"| greedy planner | - | - | {base:.2f} | - |")
    for spec in a.teachers:
        teacher = planner_from_spec(spec)
        if not isinstance(teacher, PlanTeacher):
            ap.error(f"--teachers: {spec!r} is an online planner (nothing to follow)")
        teacher = PlanTeacher(Memo(teacher.planner), cache_dir=teacher.cache_dir)
        plan_mode, no_cct, online, spent = [], [], [], 0.0
        for inst, s in zip(instances, seeds):
            t0 = time.perf_counter()
            plan_mode.append(run_episode(inst, teacher.planner, seed=s).metrics["makespan"])
            spent += time.perf_counter() - t0  # planning + one simulation; the online runs reuse the plan
            no_cct.append(run_episode(inst, teacher, seed=s, config=SimConfig(cct=False)).metrics["makespan"])
            online.append(run_episode(inst, teacher, seed=s).metrics["makespan"])
        print(f"| {spec} | {np.mean(plan_mode):.2f} | {np.mean(no_cct):.2f} | {np.mean(online):.2f} "
              f"| {spent / len(seeds):.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
