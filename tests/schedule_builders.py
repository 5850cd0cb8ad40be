"""Hand-built instances and schedules for tests of the validator, metrics and plots.

The tiny instance (all distances and times are exact binary fractions):

    type 0: skills (1, 0), base (0, 0),    speed 0.25, one UAV  -> uav_0
    type 1: skills (1, 1), base (0.75, 0), speed 0.5,  one UAV  -> uav_1
    task 0: at (0.75, 1.0), requirement (1, 1), duration 2.0
    task 1: at (0.75, 0.5), requirement (0, 1), duration 1.5

    distances: base0-task0 = 1.25 (5.0 time units for uav_0);
               base1-task0 = 1.0, task0-task1 = 0.5, task1-base1 = 0.5 (2, 1, 1 for uav_1).
"""

from __future__ import annotations

import math
from typing import Any

from hetuav_ros.core.metrics import compute_metrics
from hetuav_ros.core.model import Instance, Task, UavType
from hetuav_ros.core.schedule import Event, Schedule, Segment, TaskRecord, TaskRun, UavTimeline


def tiny_instance() -> Instance:
    return Instance(
        uav_types=(
            UavType(skills=(1, 0), base=(0.0, 0.0), speed=0.25, count=1),
            UavType(skills=(1, 1), base=(0.75, 0.0), speed=0.5, count=1),
        ),
        tasks=(
            Task(position=(0.75, 1.0), requirement=(1, 1), duration=2.0),
            Task(position=(0.75, 0.5), requirement=(0, 1), duration=1.5),
        ),
        name="tiny",
    )


class Timeline:
    """Builds one UAV's segments in order: each call starts where the last one ended."""

    def __init__(self, inst: Instance, u: int, speed: float | None = None):
        self.inst = inst
        self.u = u
        self.speed = float(inst.uav_speed[u]) if speed is None else speed
        self.t = 0.0
        self.pos = [float(x) for x in inst.uav_base[u]]
        self.segments: list[Segment] = []

    def _dest(self, task: int | None) -> list[float]:
        src = self.inst.uav_base[self.u] if task is None else self.inst.task_pos[task]
        return [float(x) for x in src]

    def add(self, kind: str, end: float, end_pos: list[float] | None = None, target: int | None = None) -> "Timeline":
        """A raw segment from the current time and position."""
        end_pos = list(self.pos) if end_pos is None else end_pos
        self.segments.append(Segment(kind, self.t, end, list(self.pos), list(end_pos), target))
        self.t, self.pos = end, list(end_pos)
        return self

    def fly(self, task: int | None = None, until: float | None = None) -> "Timeline":
        """Fly to ``task`` (None: own base); ``until`` cuts the flight short at that time."""
        dest = self._dest(task)
        full = math.dist(self.pos, dest) / self.speed
        if until is None or until >= self.t + full:
            return self.add("fly", self.t + full, dest, task)
        f = (until - self.t) / full
        mid = [a + f * (b - a) for a, b in zip(self.pos, dest)]
        return self.add("fly", until, mid, task)

    def wait(self, task: int, until: float) -> "Timeline":
        return self.add("wait", until, target=task)

    def execute(self, task: int, until: float) -> "Timeline":
        return self.add("execute", until, target=task)

    def idle(self, until: float) -> "Timeline":
        return self.add("base", until)

    def fail(self) -> "Timeline":
        return self.add("failed", self.t)


def derive_tasks(inst: Instance, timelines: list[Timeline]) -> list[TaskRecord]:
    """Task records from execute segments: one completing run per (task, start, end)."""
    runs: dict[int, dict[tuple[float, float], list[int]]] = {j: {} for j in range(inst.p)}
    for tl in timelines:
        for s in tl.segments:
            if s.kind == "execute":
                runs[s.target].setdefault((s.start, s.end), []).append(tl.u)
    out = []
    for j in range(inst.p):
        rs = [TaskRun(a, b, sorted(c)) for (a, b), c in sorted(runs[j].items())]
        out.append(TaskRecord(id=j, status="done" if rs else "failed", runs=rs))
    return out


def build_schedule(
    inst: Instance,
    timelines: list[Timeline],
    *,
    tasks: list[TaskRecord] | None = None,
    end_time: float | None = None,
    outcome: dict[str, Any] | None = None,
    perturbation: dict[str, Any] | None = None,
    events: list[Event] | None = None,
    with_metrics: bool = True,
) -> Schedule:
    """A Schedule from builders; tasks derived from executes unless given; metrics computed."""
    try:
        from hetuav_ros.core.instance_io import instance_digest
        digest = instance_digest(inst)
    except ImportError:
        digest = ""
    pert = {
        "failure_prob": 0.0, "param_variation": 0.0, "dynamic_rate": 0.0, "seed": 0,
        "uav_speed": [tl.speed for tl in timelines],
        "task_duration": inst.task_dur.tolist(),
        "failure_time": [None] * inst.n,
        "appear_time": [0.0] * inst.p,
    }
    pert.update(perturbation or {})
    # Failures placed by hand are not drawn: they are injected (as a launcher's kills are),
    # under the first seed whose draw fails no UAV.
    injected = [{"uav": u, "t": t} for u, t in enumerate(pert["failure_time"]) if t is not None]
    if injected and "seed" not in (perturbation or {}):
        pert["seed"] = quiet_seed(inst, pert)
    if end_time is None:
        end_time = max((tl.t for tl in timelines), default=0.0)
    out = {"end_time": end_time, "timeout": False, "deadlock": False, "decisions": 0, "rollbacks": 0}
    out.update(outcome or {})
    sched = Schedule(
        instance_name=inst.name,
        instance_digest=digest,
        planner={"name": "hand"},
        sim={"cct": True, "alpha": 1.5, "beta": 1.2, "t_hist0": 1.0, "cct_min": 0.0,
             "t_limit": inst.t_limit, "eta": 10.0},
        perturbation=pert,
        uavs=[UavTimeline(id=tl.u, type=int(inst.uav_type[tl.u]), speed=tl.speed, segments=tl.segments)
              for tl in timelines],
        tasks=derive_tasks(inst, timelines) if tasks is None else tasks,
        events=events or [],
        outcome=out,
        injected={"failures": injected},
    )
    for j, rec in enumerate(sched.tasks):
        rec.appear = pert["appear_time"][j]
    if with_metrics:
        refresh_metrics(inst, sched)
    return sched


def quiet_seed(inst: Instance, pert: dict[str, Any]) -> int:
    """The first seed whose draw (at the levels of ``pert``) fails no UAV."""
    from hetuav_ros.core.config import Perturbation
    from hetuav_ros.core.simulator import draw_perturbation

    levels = Perturbation(**{k: v for k, v in pert.items() if k in Perturbation().to_dict()})
    return next(s for s in range(10_000) if all(math.isinf(x) for x in draw_perturbation(inst, levels, s).failure_time))


def refresh_metrics(inst: Instance, sched: Schedule) -> Schedule:
    """Store freshly computed metrics (after a test changed the schedule on purpose)."""
    sched.metrics = compute_metrics(inst, sched)
    return sched


def reference_schedule(inst: Instance | None = None) -> Schedule:
    """The valid reference schedule A (expected metrics in tests/test_metrics.py).

    uav_0: fly base->task0 [0, 5], execute task0 [5, 7], fly task0->base [7, 12]
    uav_1: fly base->task0 [0, 2], wait task0 [2, 5], execute task0 [5, 7],
           fly task0->task1 [7, 8], execute task1 [8, 9.5], fly task1->base [9.5, 10.5]
    task 0: coalition {uav_0, uav_1} over [5, 7]; task 1: {uav_1} over [8, 9.5].
    """
    inst = inst or tiny_instance()
    u0 = Timeline(inst, 0).fly(0).execute(0, 7.0).fly(None)
    u1 = Timeline(inst, 1).fly(0).wait(0, 5.0).execute(0, 7.0).fly(1).execute(1, 9.5).fly(None)
    return build_schedule(inst, [u0, u1], outcome={"decisions": 5, "rollbacks": 0})


def no_wait_schedule(inst: Instance | None = None) -> Schedule:
    """Schedule B: uav_1 does both tasks alone, uav_0 idles at base. No waiting at all.

    uav_0: base [0, 7.5]
    uav_1: fly [0, 2], execute task0 [2, 4], fly [4, 5], execute task1 [5, 6.5], fly [6.5, 7.5]
    """
    inst = inst or tiny_instance()
    u0 = Timeline(inst, 0).idle(7.5)
    u1 = Timeline(inst, 1).fly(0).execute(0, 4.0).fly(1).execute(1, 6.5).fly(None)
    return build_schedule(inst, [u0, u1], outcome={"decisions": 4})


def failure_schedule(inst: Instance | None = None) -> Schedule:
    """Schedule C: schedule B, but uav_0 fails at t = 9 while idling at base.

    uav_0: base [0, 9], failed [9, 9]
    uav_1: as in B, back at base at 7.5
    """
    inst = inst or tiny_instance()
    u0 = Timeline(inst, 0).idle(9.0).fail()
    u1 = Timeline(inst, 1).fly(0).execute(0, 4.0).fly(1).execute(1, 6.5).fly(None)
    return build_schedule(
        inst, [u0, u1], outcome={"decisions": 4},
        perturbation={"failure_prob": 0.1, "failure_time": [9.0, None]},
        events=[Event(t=9.0, kind="failure", uav=0)],
    )


def timeout_schedule(inst: Instance | None = None) -> Schedule:
    """Schedule D: uav_0 waits at task 0 for a partner that never comes; the episode times out.

    uav_0: fly [0, 5], wait task0 [5, 100]; uav_1: base [0, 100]. Nothing is done.
    """
    inst = inst or tiny_instance()
    u0 = Timeline(inst, 0).fly(0).wait(0, 100.0)
    u1 = Timeline(inst, 1).idle(100.0)
    return build_schedule(inst, [u0, u1], outcome={"timeout": True, "decisions": 2, "rollbacks": 1},
                          events=[Event(t=40.0, kind="rollback", uav=0, task=0)])
