"""Following a plan: ``PlanFollower`` (the simulator's plan mode), ``PlanTeacher`` (an offline
plan under the online rules) and ``evaluate_plan`` (a plan's outcome, for search)."""

from __future__ import annotations

import fcntl
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.atomic import check_output, write_text_atomic
from ..core.config import SimConfig
from ..core.errors import InputError
from ..core.files import read_json
from ..core.instance_io import instance_digest
from ..core.model import Instance
from ..core.simulator import Simulator, StartState
from ..core.view import DONE, OPEN, UavView
from .base import OfflinePlanner, OnlinePlanner, Plan


class PlanFollower(OnlinePlanner):
    """Executes a ``Plan`` in the simulator's plan mode: each UAV goes to the next task of its
    sequence that is still open (a task started or done without it is skipped), then home."""

    name = "plan"

    def __init__(self, plan: Plan):
        self.plan = plan
        self.next_index: list[int] = [0] * len(plan.sequences)

    def decide(self, view: UavView) -> int:
        return self.next_action(view.uav, view.task_status)

    def next_action(self, u: int, task_status: np.ndarray) -> int:
        seq = self.plan.sequences[u]
        while self.next_index[u] < len(seq):
            j = seq[self.next_index[u]]
            self.next_index[u] += 1
            if task_status[j] == OPEN:
                return j + 1
        return 0


class PlanTeacher(OnlinePlanner):
    """An offline planner's plan followed under the ONLINE rules (CCT on, online legality):
    the imitation teacher of the policy (``TrainConfig.bc_teacher``), and a way to see how
    much of a plan's quality survives decentralised execution. The planner spec
    ``online:NAME`` (``online:cache=DIR:NAME`` with a plan cache) builds one (``spec.py``).

    At each decision UAV u takes the first task of its planned sequence that is still open
    and that it still contributes to (``view.mask``); a task rolled back by CCT stays open,
    so u returns to it. When its sequence has nothing left, u goes home if it may; the online
    rule forbids going home while a legal task exists, and then ``fallback`` (greedy) decides.
    """

    kind = "online"

    def __init__(self, planner: "OfflinePlanner", fallback: OnlinePlanner | None = None,
                 cache_dir: str | None = None):
        if planner.kind != "offline":
            raise InputError("teacher", planner.name, "PlanTeacher wraps an offline planner")
        self.planner = planner
        self.cache_dir = cache_dir
        """Plans are stored here by (instance, planner settings, seed) and reused: runs that
        imitate the same teacher on the same episodes (ablations) plan each episode once."""
        self.name = f"online:{planner.name}"
        if fallback is None:
            from .simple import GreedyPlanner
            fallback = GreedyPlanner()
        self.fallback = fallback
        self.plan: Plan | None = None

    def settings(self) -> dict[str, Any]:
        return {"planner": self.planner.name, **self.planner.settings()}

    def reset(self, instance: Instance, seed: int) -> None:
        self.plan = cached_plan(self.planner, instance, seed, cache_dir=self.cache_dir)
        self.plan.check(instance)
        self.fallback.reset(instance, seed)

    def following(self, plan: Plan) -> "PlanTeacher":
        """A teacher of the same planner and fallback that follows ``plan`` (made elsewhere)."""
        other = PlanTeacher(self.planner, fallback=self.fallback, cache_dir=self.cache_dir)
        other.plan = plan
        return other

    def decide(self, view: UavView) -> int:
        assert self.plan is not None, "reset first"
        return follow_online(self.plan, view, self.fallback)


def follow_online(plan: Plan, view: UavView, fallback: OnlinePlanner) -> int:
    """``plan`` under the online rules, for the UAV of ``view``: the first task of its sequence
    it may still take (``view.mask``), else home if it may, else what ``fallback`` decides."""
    mask = view.mask
    for j in plan.sequences[view.uav]:
        if mask[j + 1]:
            return j + 1
    return 0 if mask[0] else fallback.decide(view)


def start_key(start: StartState | None) -> list | None:
    """``start`` as plain lists (exact floats), for a plan's cache key; None: the nominal problem."""
    if start is None:
        return None
    return [float(start.t), np.asarray(start.uav_pos, dtype=np.float64).tolist(),
            np.asarray(start.uav_ready, dtype=np.float64).tolist(), np.asarray(start.alive, dtype=bool).tolist(),
            np.asarray(start.task_open, dtype=bool).tolist()]


def cached_plan(planner: OfflinePlanner, instance: Instance, seed: int, start: StartState | None = None,
                cache_dir: str | None = None, memo: dict[str, Plan] | None = None) -> Plan:
    """``planner.plan(instance, seed, start=start)``, kept by (instance, planner settings, seed,
    start) in ``memo`` (a dict, one process) and in ``cache_dir`` (files, the processes of one
    host): the plan a caller gets is the one it would have made itself. Processes that want the
    same plan at once (the UAV nodes of one host at the start) take turns on a lock file: the
    first plans, the others read its plan."""
    key = json.dumps([instance_digest(instance), planner.name, planner.settings(), int(seed), start_key(start)],
                     sort_keys=True, default=str)
    digest = hashlib.sha256(key.encode()).hexdigest()[:32]
    if memo is not None and digest in memo:
        return memo[digest]
    if not cache_dir:
        plan = _plan(planner, instance, seed, start)
    else:
        plan = _plan_through_files(planner, instance, seed, start, Path(cache_dir) / f"{digest}.json", key)
    if memo is not None:
        memo[digest] = plan
    return plan


def _plan(planner: OfflinePlanner, instance: Instance, seed: int, start: StartState | None) -> Plan:
    """``planner.plan``; the nominal problem without ``start`` (planners that know no residual
    problem still plan it)."""
    return planner.plan(instance, seed) if start is None else planner.plan(instance, seed, start=start)


def _plan_through_files(planner: OfflinePlanner, instance: Instance, seed: int, start: StartState | None,
                        path: Path, key: str) -> Plan:
    def stored() -> Plan | None:
        try:  # the bounded reader: a FIFO, a device or an oversized file is refused at once
            found = read_json(path, "cache")
            if isinstance(found, dict) and found.get("key") == key:
                return Plan([[int(j) for j in seq] for seq in found["sequences"]])
        except (OSError, ValueError, KeyError, TypeError):
            pass  # absent, unreadable, corrupt or stale: plan again (and overwrite it whole)
        return None

    plan = stored()
    if plan is not None:
        return plan
    lock_path = path.with_suffix(".lock")
    for where in (path, lock_path):  # a FIFO, device, socket or folder there: refused before planning
        check_output(where, "plan cache")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        plan = stored()
        if plan is None:
            plan = _plan(planner, instance, seed, start)
            write_text_atomic(path, json.dumps({"key": key, "sequences": plan.sequences}))
    return plan


@dataclass(frozen=True)
class PlanOutcome:
    makespan: float
    """End time of the mission (t_limit on deadlock or timeout)."""
    tasks_done: int
    tasks_missing: int
    """Tasks of the (residual) mission not done."""
    deadlock: bool
    timeout: bool
    t_limit: float

    @property
    def cost(self) -> float:
        """Fitness for search: makespan, plus t_limit per task not done (lower is better)."""
        return self.makespan + self.t_limit * self.tasks_missing


def online_end_time(instance: Instance, plan: Plan, fallback: OnlinePlanner, seed: int = 0,
                    start: StartState | None = None) -> float:
    """End time of ``plan`` followed under the online rules (the paper's: CCT on, online
    legality; ``follow_online`` with ``fallback``), nominal parameters, ``t_limit`` on a
    deadlock or time-out: how much of a plan survives being followed by the UAVs themselves.
    ``start``: the plan is of that residual mission (``Simulator``'s ``start``)."""
    sim = Simulator(instance, SimConfig(), seed=seed, start=start)
    fallback.reset(instance, seed)
    while not sim.done:
        sim.act(follow_online(plan, sim.view(), fallback))
    return sim.t_limit if (sim.deadlock or sim.timeout) else float(sim.end_time)


def evaluate_plan(instance: Instance, plan: Plan, start: StartState | None = None,
                  seed: int = 0) -> PlanOutcome:
    """Simulate ``plan`` (plan mode, no CCT, nominal parameters) with the one simulator and
    return its outcome, without building a schedule: the fitness of GA, PSO and friends."""
    sim = Simulator(instance, SimConfig(cct=False, plan_mode=True), seed=seed, start=start)
    follower = PlanFollower(plan)
    while not sim.done:
        sim.act(follower.next_action(sim.deciding, sim.task_status))
    done = int(np.sum(sim.task_status == DONE)) - (0 if start is None else int(np.sum(~np.asarray(start.task_open))))
    failed = sim.deadlock or sim.timeout
    makespan = sim.t_limit if failed else float(sim.end_time)
    missing = int(np.sum(sim.task_status != DONE))
    return PlanOutcome(makespan, done, missing, sim.deadlock, sim.timeout, sim.t_limit)
