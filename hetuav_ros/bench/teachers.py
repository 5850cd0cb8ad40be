"""How much of an offline plan survives the online rules: the imitation teachers compared
(``scripts/bench_teachers.py`` is the entry point).

For each teacher spec (``online:NAME[:KEY=VALUE,...]``): the mean makespan of its plan in
plan mode, followed under the online legality rule without CCT, and followed under the
online rules with CCT (``PlanTeacher``), next to the greedy planner's.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from ..core.config import SimConfig
from ..core.generator import generate_scenario
from ..planners import get_planner, run_episode
from ..planners.base import OfflinePlanner
from ..planners.follow import PlanTeacher
from ..planners.spec import planner_from_spec


class NotATeacher(ValueError):
    """A teacher spec names an online planner: there is no plan to follow."""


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


def teacher_planners(specs: Sequence[str]) -> list[PlanTeacher]:
    """The teachers of ``specs``, each planning through a ``Memo``; an online planner's spec
    (nothing to follow) raises ``NotATeacher`` naming it."""
    out = []
    for spec in specs:
        teacher = planner_from_spec(spec)
        if not isinstance(teacher, PlanTeacher):
            raise NotATeacher(f"{spec!r} is an online planner (nothing to follow)")
        out.append(PlanTeacher(Memo(teacher.planner), cache_dir=teacher.cache_dir))
    return out


def teachers_table(scenario: str, seeds: range, specs: Sequence[str]) -> int:
    """Prints the Markdown table of the teachers of ``specs`` on ``scenario``'s generated
    instances of ``seeds``. A spec of an online planner raises ``NotATeacher`` before its row."""
    instances = [generate_scenario(scenario, s) for s in seeds]
    greedy = get_planner("greedy")
    base = np.mean([run_episode(inst, greedy, seed=s).metrics["makespan"] for inst, s in zip(instances, seeds)])
    print(f"| {scenario}, {len(seeds)} instances (seeds {seeds[0]}-{seeds[-1]}) | plan mode | online rule, no CCT "
          "| followed online (CCT) | planning s / episode |")
    print("|---|---|---|---|---|")
    print(f"| greedy planner | - | - | {base:.2f} | - |")
    for spec in specs:
        teacher, = teacher_planners([spec])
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
