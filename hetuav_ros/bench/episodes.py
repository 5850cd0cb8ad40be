"""The measuring loop of the small benchmark scripts, once: a planner on an instance through
``run_episode``, timed, its schedule validated; and a planner wrapper timing each decision.

``hetuav bench`` (``sweep.run_one``) is the harness for sweeps; the scripts under
``scripts/`` that print one table each measure through these.
"""

from __future__ import annotations

import time

from ..core.validate import validate_schedule
from ..core.view import UavView
from ..planners.base import OnlinePlanner
from ..planners.episode import run_episode


class InvalidSchedule(RuntimeError):
    """A measured schedule failed the validator; the message names instance, planner, problem."""


def validated_episode(instance, planner, seed: int, label: str | None = None, **episode_kw):
    """``run_episode(instance, planner, seed, **episode_kw)``, validated: (schedule, CPU
    seconds of this process). An invalid schedule raises ``InvalidSchedule``
    ``"<instance> <label>: invalid schedule: <first problem>"``."""
    cpu = time.process_time()
    schedule = run_episode(instance, planner, seed=seed, **episode_kw)
    cpu = time.process_time() - cpu
    problems = validate_schedule(instance, schedule)
    if problems:
        raise InvalidSchedule(f"{instance.name} {label or planner.name}: invalid schedule: {problems[0]}")
    return schedule, cpu


class TimedPlanner(OnlinePlanner):
    """Wraps an online planner and records the CPU seconds (``clock``: ``time.process_time``
    by default, every thread of the process) and the wall seconds of each of its decisions."""

    def __init__(self, inner: OnlinePlanner, clock=time.process_time):
        self.inner, self.name, self.kind = inner, inner.name, inner.kind
        self.replan_points = getattr(inner, "replan_points", False)  # the rules it decides by (planners.base.rules_for)
        self.clock = clock
        self.cpu: list[float] = []
        self.wall: list[float] = []
        self.reset_cpu: list[float] = []
        """CPU seconds of each ``reset`` and ``prepare`` (a planner's one-time work at the
        mission's start, e.g. the look-ahead's common plan)."""

    def settings(self):
        return self.inner.settings()

    def reset(self, instance, seed):
        c0 = self.clock()
        self.inner.reset(instance, seed)
        prepare = getattr(self.inner, "prepare", None)
        if prepare is not None:
            prepare()
        self.reset_cpu.append(self.clock() - c0)

    def decide(self, view: UavView) -> int:
        c0, t0 = self.clock(), time.perf_counter()
        a = self.inner.decide(view)
        self.wall.append(time.perf_counter() - t0)
        self.cpu.append(self.clock() - c0)
        return a
