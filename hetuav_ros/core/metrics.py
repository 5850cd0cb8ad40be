"""Every evaluation metric, computed from a finished schedule (paper sections 4.1.3 and 5.1).

This is the one place a metric is defined. The simulator stores ``compute_metrics`` in
``Schedule.metrics``; the validator recomputes it and compares; tables and plots read
``METRICS`` for names and definitions. ``docs/METRICS.md`` explains the choices made
where the paper is ambiguous or contradicts itself.

Metrics read only the schedule's record (segments, runs, outcome), never planner state.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .model import Instance
from .schedule import Schedule, Segment

DEFAULT_ETA = 10.0
"""eta of Equation 4: the wastage w_i charged for a task that was not done."""

METRICS: list[tuple[str, str]] = [
    ("success_rate", "tasks done / p (a task is done when it has a completing, non-interrupted run; p counts "
                     "the instance's tasks and those requested at run time, cancelled ones left out; 1 when p = 0)"),
    ("tasks_done", "number of tasks with a completing run"),
    ("tasks_failed", "p - tasks_done: tasks not done when the episode ended (status failed or open)"),
    ("makespan", "Equation 1: time the last non-failed UAV is back at its base for good; t_limit on timeout or deadlock"),
    ("flight_time", "sum over UAVs of the duration of fly segments"),
    ("waiting_total", "sum over UAVs of the duration of wait segments"),
    ("execution_total", "sum over UAVs of the duration of execute segments"),
    ("time_cost", "(flight_time + waiting_total + execution_total) / n: mean busy time per UAV"),
    ("waiting_time", "waiting_total / n: mean waiting time per UAV"),
    ("travel_distance", "sum over UAVs of the distance flown (fly segments, cut-short flights to the point reached)"),
    ("waiting_efficiency", "execution_total / waiting_total (None when waiting_total == 0); higher is better"),
    ("ability_wastage", "W of Equations 3-4: mean over all p tasks of w_i (excess skill share of the coalition, eta if not done)"),
    ("reward", "Equation 2 without CCT penalties: -makespan - ability_wastage"),
    ("rollbacks", "CCT countdown expiries (outcome.rollbacks)"),
    ("decisions", "task-selection decisions taken by all UAVs (outcome.decisions)"),
    ("timeout", "the episode ran past t_limit (outcome.timeout)"),
    ("deadlock", "the episode stopped with tasks left and no progress possible (outcome.deadlock)"),
]
METRIC_KEYS: tuple[str, ...] = tuple(k for k, _ in METRICS)


def compute_metrics(instance: Instance, schedule: Schedule, eta: float | None = None) -> dict[str, Any]:
    """All metrics of ``METRICS``, in that order, as plain Python values.

    ``eta`` defaults to ``schedule.sim["eta"]``, else ``DEFAULT_ETA``.
    """
    if eta is None:
        eta = schedule.sim.get("eta")
    if eta is None:
        eta = DEFAULT_ETA
    eta = float(eta)
    if instance.p < len(schedule.tasks):
        instance = schedule.instance_with_requests(instance)  # the tasks requested at run time too
    n = instance.n
    cancelled = {j for j, rec in enumerate(schedule.tasks) if rec.status == "cancelled"}
    p = instance.p - len(cancelled)
    outcome = schedule.outcome
    timeout = bool(outcome.get("timeout", False))
    deadlock = bool(outcome.get("deadlock", False))

    flight = waiting = execution = distance = 0.0
    for u in schedule.uavs:
        for s in u.segments:
            dur = s.end - s.start
            if s.kind == "fly":
                flight += dur
                distance += _dist(s.start_pos, s.end_pos)
            elif s.kind == "wait":
                waiting += dur
            elif s.kind == "execute":
                execution += dur

    done = 0
    wastage = []  # w_i of Equation 4, one per task
    for j in range(instance.p):
        if j in cancelled:
            continue  # withdrawn by its requester: not part of the mission
        rec = schedule.tasks[j] if j < len(schedule.tasks) else None
        run = rec.done_run if rec is not None else None
        if run is None:
            wastage.append(eta)
            continue
        done += 1
        r = instance.task_req[j]
        v_c = instance.uav_skills[list(run.coalition)].sum(axis=0) if run.coalition else np.zeros_like(r)
        if np.all(v_c >= r):
            wastage.append(float(np.abs(v_c - r).sum()) / float(r.sum()))
        else:
            wastage.append(eta)
    ability_wastage = float(np.mean(wastage)) if wastage else 0.0

    if timeout or deadlock:
        t_limit = schedule.sim.get("t_limit")
        makespan = float(instance.t_limit if t_limit is None else t_limit)
    else:
        makespan = _makespan(schedule)

    return {
        "success_rate": done / p if p else 1.0,
        "tasks_done": done,
        "tasks_failed": p - done,
        "makespan": makespan,
        "flight_time": flight,
        "waiting_total": waiting,
        "execution_total": execution,
        "time_cost": (flight + waiting + execution) / n,
        "waiting_time": waiting / n,
        "travel_distance": distance,
        "waiting_efficiency": None if waiting == 0 else execution / waiting,
        "ability_wastage": ability_wastage,
        "reward": -makespan - ability_wastage,
        "rollbacks": int(outcome.get("rollbacks", 0)),
        "decisions": int(outcome.get("decisions", 0)),
        "timeout": timeout,
        "deadlock": deadlock,
    }


def total_time(segments: list[Segment]) -> float:
    """TotalTime(phi_u) of Equation 1: end of the UAV's last segment that is not idling at base.

    Idling at base after the last return does not count; a UAV that never left has 0.
    """
    for s in reversed(segments):
        if s.kind != "base":
            return float(s.end)
    return 0.0


def uav_failed(segments: list[Segment]) -> bool:
    return bool(segments) and segments[-1].kind == "failed"


def _makespan(schedule: Schedule) -> float:
    """Equation 1 over the UAVs that did not fail; over all UAVs when every one failed."""
    alive = [total_time(u.segments) for u in schedule.uavs if not uav_failed(u.segments)]
    if alive:
        return max(alive)
    return max((total_time(u.segments) for u in schedule.uavs), default=0.0)


def _dist(a: Any, b: Any) -> float:
    return math.dist(a, b)
