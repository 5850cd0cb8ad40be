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

The planned times, minimal coalitions, commits and the residual problem of a ``StartState``
are ``coalition.CoalitionTimeline``'s, the timing model every offline planner shares.

Options: ``cost`` ("finish" (default) or "arrival"). "finish" gave the shorter mean
makespan on S1-S3 instances from training seeds and on the first 10 test instances of S2-S4
("arrival" did on those of S1; ``scripts/bench_baselines_simple.py``). Deterministic: the
seed is recorded in ``Plan.info`` only (ties break on the lowest UAV and slot ids).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..core.errors import InputError
from ..core.model import Instance
from ..core.simulator import StartState
from .base import OfflinePlanner, Plan, register
from .coalition import CoalitionTimeline, check_seed

_BIG = 1e12
"""Cost of a UAV-slot pair that is impossible (the UAV lacks the skill): more than any sum of
real costs (times are at most a few thousand units), so the matching avoids it whenever it can."""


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
                planned.append((tl.start_of(j, members, arr), j, members))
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
