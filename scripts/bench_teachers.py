#!/usr/bin/env python3
"""How much of an offline plan survives the online rules: the imitation teachers compared.

    .venv/bin/python scripts/bench_teachers.py --scenario S1 --instances 12 --teachers dispatch,ga:n_gen=10

For each teacher spec (``planners.base.make_teacher``): the mean makespan of its plan in plan
mode (``run_episode`` of the offline planner, no CCT) and followed under the online rules
with CCT (``PlanTeacher``), next to the greedy planner's, on generated instances with
TRAINING seeds (5000 + k by default: never a test-set seed).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.core.generator import generate_scenario  # noqa: E402
from hetuav_ros.core.testsets import TRAINING_SEED_LIMIT  # noqa: E402
from hetuav_ros.planners import get_planner, run_episode  # noqa: E402
from hetuav_ros.planners.base import PlanTeacher, make_teacher  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="S1")
    ap.add_argument("--instances", type=int, default=12)
    ap.add_argument("--first-seed", type=int, default=5000)
    ap.add_argument("--teachers", default="dispatch,ga:n_gen=10", help="comma list of teacher specs")
    a = ap.parse_args(argv)
    seeds = range(a.first_seed, a.first_seed + a.instances)
    if a.instances < 1 or a.first_seed < 0 or seeds[-1] >= TRAINING_SEED_LIMIT:
        ap.error(f"--first-seed/--instances: seeds must lie in [0, {TRAINING_SEED_LIMIT})")
    instances = [generate_scenario(a.scenario, s) for s in seeds]
    greedy = get_planner("greedy")
    base = np.mean([run_episode(inst, greedy, seed=s).metrics["makespan"] for inst, s in zip(instances, seeds)])
    print(f"| {a.scenario}, {a.instances} instances (seeds {seeds[0]}-{seeds[-1]}) | plan mode | followed online (CCT) | planning s / episode |")
    print("|---|---|---|---|")
    print(f"| greedy planner | - | {base:.2f} | - |")
    for spec in a.teachers.split(","):
        teacher = make_teacher(spec)
        if not isinstance(teacher, PlanTeacher):
            ap.error(f"--teachers: {spec!r} is an online planner (nothing to follow)")
        plan_mode, online, spent = [], [], 0.0
        for inst, s in zip(instances, seeds):
            plan_mode.append(run_episode(inst, teacher.planner, seed=s).metrics["makespan"])
            t0 = time.perf_counter()
            online.append(run_episode(inst, teacher, seed=s).metrics["makespan"])
            spent += time.perf_counter() - t0
        print(f"| {spec} | {np.mean(plan_mode):.2f} | {np.mean(online):.2f} | {spent / len(seeds):.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
