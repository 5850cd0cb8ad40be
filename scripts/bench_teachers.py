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
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.bench.teachers import NotATeacher, teachers_table  # noqa: E402
from hetuav_ros.core.testsets import TRAINING_SEED_LIMIT  # noqa: E402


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
    try:
        return teachers_table(a.scenario, seeds, a.teachers)
    except NotATeacher as e:
        ap.error(f"--teachers: {e}")


if __name__ == "__main__":
    sys.exit(main())
