"""Warm-start hints for the CP-SAT model: the greedy episode, an offline plan or an executed
schedule turned into an integer solution of the residual problem (``cpsat_residual``)."""

from __future__ import annotations

from ..core.config import SimConfig
from ..core.model import Instance
from ..core.simulator import Simulator, StartState
from .base import Plan, get_planner
from .cpsat_residual import _drop_redundant, _earliest, _Residual, _Solution, _sort_interchangeable
from .follow import PlanFollower


def _greedy_solution(inst: Instance, start: StartState | None, seed: int, res: _Residual) -> _Solution | None:
    """The greedy planner's episode (CCT on, as ``run_episode`` runs it; from ``start`` too) as
    a feasible integer solution of the model, or None when greedy does not finish every task."""
    greedy = get_planner("greedy")
    sim = Simulator(inst, SimConfig(), seed=seed, start=start)
    greedy.reset(inst, seed)
    while not sim.done:
        sim.act(greedy.decide(sim.view()))
    return _schedule_solution(inst, res, sim.schedule())


def _plan_solution(inst: Instance, start: StartState | None, res: _Residual,
                   sequences: list[list[int]]) -> _Solution | None:
    """An offline plan, executed by the simulator as ``evaluate_plan`` does (plan mode, no CCT,
    nominal parameters), as a feasible integer solution of the model; None when the plan does
    not finish every task of the model (deadlock, timeout)."""
    sim = Simulator(inst, SimConfig(cct=False, plan_mode=True), seed=0, start=start)
    follower = PlanFollower(Plan([list(s) for s in sequences]))
    while not sim.done:
        sim.act(follower.next_action(sim.deciding, sim.task_status))
    if sim.deadlock or sim.timeout:
        return None
    return _schedule_solution(inst, res, sim.schedule())


def _schedule_solution(inst: Instance, res: _Residual, sched) -> _Solution | None:
    """The coalitions and start order of an executed schedule as an integer solution: routes in
    the order the tasks started, redundant members dropped, earliest start times in ticks,
    interchangeable UAVs' routes sorted for the symmetry breaking."""
    runs: dict[int, tuple[float, list[int]]] = {}
    for j in res.tasks:
        done = [r for r in sched.tasks[j].runs if not r.interrupted]
        if not done:
            return None
        runs[j] = (float(done[0].start), [int(u) for u in done[0].coalition])
    order = sorted(res.tasks, key=lambda j: (runs[j][0], j))
    cand = {u: set(res.cand[u]) for u in res.uavs}
    routes: dict[int, list[int]] = {u: [] for u in res.uavs}
    for j in order:
        for u in runs[j][1]:
            if u not in cand:
                return None  # a member outside the model (cannot happen: dead UAVs do nothing)
            if j in cand[u]:  # a member that brings no needed skill is not in the model: skip it
                routes[u].append(j)
    sol = _earliest(inst, res, routes, order)
    if sol is None:
        return None
    sol = _drop_redundant(sol, inst, res)
    sol = _earliest(inst, res, sol.routes, order)  # re-time the leaner coalitions
    if sol is None:
        return None
    return _sort_interchangeable(sol, res)
