"""The residual problem CP-SAT sees (``_Residual``: the UAVs and tasks in the model, ready
times, travel times and durations in integer ticks) and integer solutions of it
(``_Solution``: routes, earliest start times, redundant members dropped, interchangeable
UAVs' routes in symmetry order). The scaling and the data are described in
``planners/cpsat.py``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.model import Instance
from ..core.rules import flight_times, travel_time
from ..core.simulator import StartState


@dataclass
class _Residual:
    """The problem CP-SAT sees, in ticks. Index lists map model positions to instance ids."""

    uavs: list[int]                 # UAV ids in the model
    tasks: list[int]                # task ids in the model
    uncoverable: list[int]          # open tasks the UAVs in the model cannot cover
    ready: dict[int, int]           # u -> ticks at which u is free
    tt_start: dict[int, dict[int, int]]  # u -> j -> ticks from u's start position to task j
    tt_home: dict[int, dict[int, int]]   # u -> j -> ticks from task j to u's base
    tt_direct: dict[int, int]       # u -> ticks from its start position to its base
    tt_tasks: dict[float, np.ndarray]  # speed -> (p, p) ticks between task positions
    dur: dict[int, int]             # j -> ticks
    cand: dict[int, list[int]]      # u -> tasks it contributes to (in model task order)
    groups: list[list[int]]         # interchangeable UAVs (2 or more each)
    trivial_bound: float            # max_u ready_u + direct flight home (continuous time units)


def _ceil_ticks(x: float, scale: int) -> int:
    return int(math.ceil(x * scale))


# ---------------------------------------------------------------------- data
def _ticks_to_time(ticks: int, scale: int) -> float:
    return ticks / scale


def _no_task_makespan(res: _Residual) -> int:
    return max((res.ready[u] + res.tt_direct[u] for u in res.uavs), default=0)


def _residual(inst: Instance, start: StartState | None, scale: int, symmetry: bool) -> _Residual:
    """The residual problem in ticks: UAVs, tasks, travel times, candidate members, symmetries."""
    n, p = inst.n, inst.p
    if start is None:
        alive = np.ones(n, dtype=bool)
        task_open = np.ones(p, dtype=bool)
        pos = np.asarray(inst.uav_base, dtype=np.float64)
        ready_t = np.zeros(n)
    else:
        alive = np.asarray(start.alive, dtype=bool)
        task_open = np.asarray(start.task_open, dtype=bool)
        pos = np.asarray(start.uav_pos, dtype=np.float64)
        ready_t = np.maximum(np.asarray(start.uav_ready, dtype=np.float64), float(start.t))
        if alive.shape != (n,) or task_open.shape != (p,) or pos.shape != (n, inst.dim) or ready_t.shape != (n,):
            raise InputError("start", "StartState", f"arrays must have shapes alive ({n},), task_open ({p},), "
                                                    f"uav_pos ({n}, {inst.dim}), uav_ready ({n},)")
    uavs = [int(u) for u in np.flatnonzero(alive)]
    skills = inst.uav_skills
    fleet = skills[uavs].sum(axis=0) if uavs else np.zeros(inst.d, dtype=np.int64)
    open_ids = [int(j) for j in np.flatnonzero(task_open)]
    tasks = [j for j in open_ids if np.all(inst.task_req[j] <= fleet)]
    uncoverable = [j for j in open_ids if j not in tasks]
    needs = (inst.task_req > 0).astype(np.int64)  # (p, d)
    tpos = inst.task_pos
    speed = inst.uav_speed
    tt_tasks: dict[float, np.ndarray] = {}
    ready, tt_start, tt_home, tt_direct, cand = {}, {}, {}, {}, {}
    trivial = 0.0
    for u in uavs:
        v = float(speed[u])
        if v not in tt_tasks:
            tt_tasks[v] = np.ceil(flight_times(inst, u, tpos)[:, 1:] * scale).astype(np.int64)
        base = inst.uav_base[u]
        ready[u] = _ceil_ticks(float(ready_t[u]), scale)
        d_start = flight_times(inst, u, pos[u])[1:]
        d_home = flight_times(inst, u, base)[1:]
        direct = travel_time(pos[u], base, v)
        tt_direct[u] = _ceil_ticks(direct, scale)
        trivial = max(trivial, float(ready_t[u]) + direct)
        cand[u] = [j for j in tasks if int(needs[j] @ skills[u]) > 0]
        tt_start[u] = {j: _ceil_ticks(float(d_start[j]), scale) for j in cand[u]}
        tt_home[u] = {j: _ceil_ticks(float(d_home[j]), scale) for j in cand[u]}
    dur = {j: _ceil_ticks(float(inst.task_dur[j]), scale) for j in tasks}
    groups: list[list[int]] = []
    if symmetry:
        keyed: dict[tuple, list[int]] = {}
        for u in uavs:
            key = (int(inst.uav_type[u]), tuple(pos[u].tolist()), float(ready_t[u]))
            keyed.setdefault(key, []).append(u)
        groups = [g for g in keyed.values() if len(g) > 1]
    return _Residual(uavs, tasks, uncoverable, ready, tt_start, tt_home, tt_direct, tt_tasks, dur, cand,
                     groups, trivial)


# ---------------------------------------------------------------------- solutions
@dataclass
class _Solution:
    """An integer schedule: each UAV's route (task ids in order) and each task's start (ticks)."""

    routes: dict[int, list[int]]
    start: dict[int, int]
    makespan: int

    def coalitions(self) -> dict[int, list[int]]:
        out: dict[int, list[int]] = {}
        for u, seq in self.routes.items():
            for j in seq:
                out.setdefault(j, []).append(u)
        return out


def _tt(inst: Instance, res: _Residual, u: int, i: int, j: int) -> int:
    return int(res.tt_tasks[float(inst.uav_speed[u])][i, j])


def _earliest(inst: Instance, res: _Residual, routes: dict[int, list[int]], order: list[int]) -> _Solution | None:
    """Integer earliest-start schedule of ``routes``, tasks started in ``order``; None if the
    routes are not consistent with that order (a UAV would have to be at two tasks at once)."""
    nxt = {u: 0 for u in res.uavs}
    free = {u: res.ready[u] for u in res.uavs}     # ticks at which u leaves its last stop
    where: dict[int, int | None] = {u: None for u in res.uavs}  # last task, None = start position
    members = {j: [] for j in order}
    for u, seq in routes.items():
        for j in seq:
            members[j].append(u)
    start: dict[int, int] = {}
    for j in order:
        arrive = []
        for u in members[j]:
            seq = routes[u]
            if nxt[u] >= len(seq) or seq[nxt[u]] != j:
                return None
            i = where[u]
            arrive.append(free[u] + (res.tt_start[u][j] if i is None else _tt(inst, res, u, i, j)))
        s = max(arrive)
        start[j] = s
        for u in members[j]:
            nxt[u] += 1
            free[u] = s + res.dur[j]
            where[u] = j
    makespan = 0
    for u in res.uavs:
        i = where[u]
        makespan = max(makespan, free[u] + (res.tt_direct[u] if i is None else res.tt_home[u][i]))
    return _Solution({u: list(routes.get(u, [])) for u in res.uavs}, start, makespan)


def _drop_redundant(sol: _Solution, inst: Instance, res: _Residual) -> _Solution:
    """Drop members whose removal keeps the requirement covered, latest arrival first.

    The start times stay feasible (a route with a stop less is no longer), so the makespan
    of the solution stands; the plan gets leaner coalitions.
    """
    skills, req = inst.uav_skills, inst.task_req
    arrival: dict[tuple[int, int], int] = {}
    for u, seq in sol.routes.items():
        free, i = res.ready[u], None
        for j in seq:
            arrival[(u, j)] = free + (res.tt_start[u][j] if i is None else _tt(inst, res, u, i, j))
            free, i = sol.start[j] + res.dur[j], j
    keep = {u: set(seq) for u, seq in sol.routes.items()}
    for j, members in sol.coalitions().items():
        supply = skills[members].sum(axis=0)
        for u in sorted(members, key=lambda w: (-arrival[(w, j)], -w)):
            if np.all(supply - skills[u] >= req[j]):
                supply = supply - skills[u]
                keep[u].discard(j)
    routes = {u: [j for j in seq if j in keep[u]] for u, seq in sol.routes.items()}
    return _Solution(routes, sol.start, sol.makespan)


def _sort_interchangeable(sol: _Solution, res: _Residual) -> _Solution:
    """Give interchangeable UAVs their routes in the order the symmetry breaking demands:
    membership rows (in model task order) lexicographically decreasing."""
    routes = dict(sol.routes)
    for group in res.groups:
        rows = sorted((tuple(int(j in routes[u]) for j in res.tasks), routes[u]) for u in group)
        rows.reverse()
        for u, (_, seq) in zip(sorted(group), rows):
            routes[u] = list(seq)
    return _Solution(routes, sol.start, sol.makespan)
