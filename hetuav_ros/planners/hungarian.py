"""Hungarian Algorithm baseline ``ha``: coalitions from repeated one-to-one assignments (paper 5.3).

The Hungarian method solves one-to-one assignment; the tasks here need coalitions. The
rule that turns the one into the other, round by round:

1. Slots. Every uncommitted task j is expanded into skill slots: one column per unit of
   its requirement (r_jk columns of skill k). Every alive UAV is a row, available at its
   planned ready time and position (base at t = 0, or the task it last committed to).
2. Costs. With ``cost="arrival"``, cost(u, slot) = u's earliest arrival time at the slot's
   task (ready time + flight time at nominal speed); with ``cost="finish"`` (default), that
   arrival + the task's duration + the flight home from the task, which also weighs how far
   a task leads a UAV from its base. A UAV lacking the slot's skill costs ``_BIG`` (more
   than any sum of real costs, so the matching first maximises the number of slots filled,
   then minimises the summed cost). ``scipy.optimize.linear_sum_assignment`` matches.
3. Coalitions. A UAV matched to a slot of task j brings its whole skill vector: one UAV
   with two of j's skills covers both slots, so a task counts as covered when its matched
   UAVs' summed skills cover r_j. Members made redundant are dropped, latest arrival first
   (``CoalitionTimeline.minimal_coalition``), so the task starts at its last member's arrival.
4. Commit. The covered tasks of the round are committed (in order of planned start): each
   starts when its last member arrives, and its members become ready at the task's end,
   at the task. A task matched only partly is dropped from the round, its UAVs unadvanced,
   and matched again next round. If no task is covered in a round, the task with the
   largest covered share of its requirement (ties: lowest id) is matched on its own, with
   every alive UAV as a row; a matching that fills the most slots of one task always covers
   it (a slot left empty means every UAV with that skill is already matched to the task),
   so every round commits at least one task and there are at most p rounds.
5. Rounds repeat until every task is committed.

Deadlock freedom: tasks are committed in one global order (round by round, by planned start
inside a round) and appended to their members' sequences in that order, so every UAV's
sequence is a sub-sequence of the global order and its planned start times increase. In
the simulator's plan mode the earliest uncommitted task then always has all its members
on their way: no cycle of coalitions can wait on each other.

The planned times use the simulator's rules at nominal speeds and durations, so
``info["planned_makespan"]`` equals the simulated makespan of an unperturbed run.

This module also holds the coalition book-keeping that ``mmfa`` and ``cbba`` share
(``CoalitionTimeline``, ``check_start``): planned ready times and positions, minimal
coalitions, commits, the residual problem of a ``StartState``.

Options: ``cost`` ("finish" (default) or "arrival"). "finish" gave the shorter mean
makespan on S1-S3 instances from training seeds and on the first 10 test instances of S2-S4
("arrival" did on those of S1; ``scripts/bench_baselines_simple.py``). Deterministic: the
seed is recorded in ``Plan.info`` only (ties break on the lowest UAV and slot ids).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..core.errors import InputError
from ..core.model import Instance
from ..core.simulator import StartState
from .base import OfflinePlanner, Plan, register

_BIG = 1e12
"""Cost of a UAV-slot pair that is impossible (the UAV lacks the skill): more than any sum of
real costs (times are at most a few thousand units), so the matching avoids it whenever it can."""


# ---------------------------------------------------------------- shared by ha, mmfa, cbba
def check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError("seed", seed, "must be an integer >= 0")
    return int(seed)


def check_start(instance: Instance, start: StartState) -> None:
    """Shapes and values of a residual start state; raises ``InputError`` naming the field."""
    n, p, dim = instance.n, instance.p, instance.dim
    if not isinstance(start, StartState):
        raise InputError("start", type(start).__name__, "expected a StartState or None")
    if isinstance(start.t, bool) or not isinstance(start.t, (int, float, np.integer, np.floating)) \
            or not math.isfinite(start.t) or start.t < 0:
        raise InputError("start.t", start.t, "must be a finite number >= 0")
    for name, shape in (("uav_pos", (n, dim)), ("uav_ready", (n,)), ("alive", (n,)), ("task_open", (p,))):
        a = np.asarray(getattr(start, name))
        if a.shape != shape:
            raise InputError(f"start.{name}", a.shape, f"expected shape {shape}")
    alive = np.asarray(start.alive, dtype=bool)
    if not np.all(np.isfinite(np.asarray(start.uav_pos, dtype=np.float64)[alive])):
        raise InputError("start.uav_pos", "non-finite", "positions of alive UAVs must be finite")
    if not np.all(np.isfinite(np.asarray(start.uav_ready, dtype=np.float64)[alive])):
        raise InputError("start.uav_ready", "non-finite", "ready times of alive UAVs must be finite")


@dataclass(frozen=True)
class Commit:
    """One task committed to a coalition, with its planned times."""

    task: int
    members: tuple[int, ...]
    start: float
    end: float


class CoalitionTimeline:
    """Planned state of a fleet that commits whole coalitions, one task at a time.

    The simulator's rules at nominal speeds and durations: a committed task starts when its
    last member arrives and ends ``duration`` later; its members are then ready at the
    task's position. Commits append the task to each member's sequence, so the sequences
    are sub-sequences of the commit order (deadlock-free in plan mode) and, per UAV, in
    increasing planned start time.

    With a ``StartState`` the fleet starts from ``uav_pos`` at max(``uav_ready``, ``t``),
    dead UAVs take nothing, and only the open tasks the alive fleet can cover are to do
    (the others are listed in ``uncoverable``).
    """

    def __init__(self, instance: Instance, start: StartState | None = None):
        self.inst = instance
        n, p = instance.n, instance.p
        if start is None:
            self.t0 = 0.0
            self.pos = instance.uav_base.copy()          # (n, dim) where each UAV will be ready
            self.ready = np.zeros(n)                     # (n,) planned ready time
            self.alive = np.ones(n, dtype=bool)
            open_ = np.ones(p, dtype=bool)
        else:
            check_start(instance, start)
            self.t0 = float(start.t)
            self.pos = np.array(start.uav_pos, dtype=np.float64)
            self.ready = np.maximum(np.asarray(start.uav_ready, dtype=np.float64), self.t0)
            self.alive = np.array(start.alive, dtype=bool)
            open_ = np.array(start.task_open, dtype=bool)
        self.skills = instance.uav_skills
        fleet = self.skills[self.alive].sum(axis=0)
        coverable = np.all(instance.task_req <= fleet, axis=1)
        self.todo: list[int] = [int(j) for j in np.flatnonzero(open_ & coverable)]
        """Tasks to commit: open and coverable by the alive fleet, in id order."""
        self.uncoverable: list[int] = [int(j) for j in np.flatnonzero(open_ & ~coverable)]
        self.sequences: list[list[int]] = [[] for _ in range(n)]
        self.commits: list[Commit] = []

    # ---- times ------------------------------------------------------------------
    def arrivals(self, j: int) -> np.ndarray:
        """(n,) earliest arrival time of each UAV at task j; inf for dead UAVs."""
        d = np.linalg.norm(self.inst.task_pos[j] - self.pos, axis=1)
        return np.where(self.alive, self.ready + d / self.inst.uav_speed, np.inf)

    def return_times(self, j: int) -> np.ndarray:
        """(n,) flight time of each UAV from task j back to its base."""
        return np.linalg.norm(self.inst.uav_base - self.inst.task_pos[j], axis=1) / self.inst.uav_speed

    def finish_times(self) -> np.ndarray:
        """(n,) planned time each alive UAV is home if it takes nothing more; nan for dead UAVs."""
        home = np.linalg.norm(self.inst.uav_base - self.pos, axis=1) / self.inst.uav_speed
        return np.where(self.alive, self.ready + home, np.nan)

    def makespan(self) -> float:
        """Planned makespan: the last alive UAV home (``t0`` when none is alive)."""
        f = self.finish_times()[self.alive]
        return float(max(self.t0, f.max())) if f.size else self.t0

    # ---- coalitions ---------------------------------------------------------------
    def covers(self, j: int, members) -> bool:
        members = list(members)
        return bool(members) and bool(np.all(self.skills[members].sum(axis=0) >= self.inst.task_req[j]))

    def minimal_coalition(self, j: int, members, arrivals: np.ndarray | None = None) -> list[int]:
        """``members`` without the UAVs the others make redundant, latest arrival first.

        The result is inclusion-minimal (no member can leave and the rest still cover r_j),
        so in the simulator the task cannot start before its last member is there.
        """
        arr = self.arrivals(j) if arrivals is None else arrivals
        keep = sorted(set(int(u) for u in members), key=lambda u: (-arr[u], -u))
        r = self.inst.task_req[j]
        supply = self.skills[keep].sum(axis=0)
        for u in list(keep):  # latest arrival first
            if np.all(supply - self.skills[u] >= r):
                supply = supply - self.skills[u]
                keep.remove(u)
        return sorted(keep)

    def greedy_coalition(self, j: int, key: np.ndarray, members=()) -> list[int]:
        """A minimal coalition for task j: ``members``, then alive UAVs in increasing ``key``
        (ties: id) while they still add a missing skill unit. Always covers a coverable task."""
        members = sorted(set(int(u) for u in members))
        missing = self.inst.task_req[j] - self.skills[members].sum(axis=0)
        for u in np.lexsort((np.arange(self.inst.n), key)):
            if np.all(missing <= 0):
                break
            if not self.alive[u] or u in members:
                continue
            if np.any((self.skills[u] > 0) & (missing > 0)):
                members.append(int(u))
                missing = missing - self.skills[u]
        return self.minimal_coalition(j, members)

    def commit(self, j: int, members) -> Commit:
        """Commit task j to ``members`` (must cover r_j; redundant ones are dropped)."""
        arr = self.arrivals(j)
        members = self.minimal_coalition(j, members, arr)
        if not self.covers(j, members):
            raise ValueError(f"task {j}: coalition {members} does not cover {self.inst.task_req[j].tolist()}")
        start = float(arr[members].max())
        end = start + float(self.inst.task_dur[j])
        for u in members:
            self.sequences[u].append(j)
            self.ready[u] = end
            self.pos[u] = self.inst.task_pos[j]
        c = Commit(j, tuple(members), start, end)
        self.commits.append(c)
        self.todo.remove(j)
        return c

    def plan(self, info: dict) -> Plan:
        """The sequences, with the planned makespan and the left-out tasks recorded in ``info``."""
        info = {"planned_makespan": self.makespan(), "uncoverable": list(self.uncoverable),
                "unplanned": list(self.todo), **info}
        return Plan([list(s) for s in self.sequences], info)


# ---------------------------------------------------------------- the HA planner
_COSTS = ("arrival", "finish")


@register("ha")
class HungarianPlanner(OfflinePlanner):
    """Repeated Hungarian assignment of UAVs to skill slots (rule in the module docstring)."""

    name = "ha"

    def __init__(self, cost: str = "finish"):
        if cost not in _COSTS:
            raise InputError("ha.cost", cost, f"expected one of {', '.join(_COSTS)}")
        self.cost = cost

    def settings(self) -> dict:
        return {"cost": self.cost}

    def plan(self, instance: Instance, seed: int = 0, start: StartState | None = None) -> Plan:
        seed = check_seed(seed)
        t_begin = time.perf_counter()
        tl = CoalitionTimeline(instance, start)
        rounds = forced = assignments = 0
        while tl.todo:
            rounds += 1
            matched = self._match(tl, list(tl.todo))
            assignments += 1
            covered = [j for j in tl.todo if tl.covers(j, matched.get(j, ()))]
            if not covered:
                j = max(tl.todo, key=lambda j: (self._covered_share(tl, j, matched.get(j, ())), -j))
                matched = self._match(tl, [j])
                assignments += 1
                forced += 1
                covered = [j]
            planned = []
            for j in covered:
                arr = tl.arrivals(j)
                members = tl.minimal_coalition(j, matched[j], arr)
                planned.append((float(arr[members].max()), j, members))
            for _, j, members in sorted(planned):
                tl.commit(j, members)
        return tl.plan({"planner": "ha", "seed": seed, "rounds": rounds, "assignments": assignments,
                        "forced_rounds": forced, "solve_time": time.perf_counter() - t_begin})

    def _match(self, tl: CoalitionTimeline, tasks: list[int]) -> dict[int, list[int]]:
        """One Hungarian assignment of alive UAVs to the skill slots of ``tasks``: task -> matched UAVs."""
        inst = tl.inst
        rows = np.flatnonzero(tl.alive)
        slot_task, slot_skill = [], []
        for j in tasks:
            for k, r in enumerate(inst.task_req[j]):
                slot_task += [j] * int(r)
                slot_skill += [k] * int(r)
        slot_task_a = np.asarray(slot_task)
        col_of_task = {j: i for i, j in enumerate(tasks)}
        # (rows, tasks) cost of each UAV at each task
        per_task = np.stack([self._task_cost(tl, j)[rows] for j in tasks], axis=1)
        cost = per_task[:, [col_of_task[j] for j in slot_task]]           # (rows, slots)
        has_skill = inst.uav_skills[rows][:, slot_skill] > 0              # (rows, slots)
        cost = np.where(has_skill, cost, _BIG)
        r_idx, c_idx = linear_sum_assignment(cost)
        matched: dict[int, list[int]] = {}
        for r, c in zip(r_idx, c_idx):
            if cost[r, c] < _BIG:
                matched.setdefault(int(slot_task_a[c]), []).append(int(rows[r]))
        return matched

    def _task_cost(self, tl: CoalitionTimeline, j: int) -> np.ndarray:
        arr = tl.arrivals(j)
        if self.cost == "finish":
            return arr + float(tl.inst.task_dur[j]) + tl.return_times(j)
        return arr

    @staticmethod
    def _covered_share(tl: CoalitionTimeline, j: int, members) -> float:
        r = tl.inst.task_req[j]
        supply = tl.skills[list(members)].sum(axis=0) if members else np.zeros_like(r)
        return float(np.minimum(supply, r).sum()) / float(r.sum())
