"""The rule-based online planners: ``random`` (uniform over legal actions), ``greedy``
(nearest contributable task) and ``earliest`` (earliest expected coalition start)."""

from __future__ import annotations

import numpy as np

from ..core.model import Instance
from ..core.view import EXECUTING, FAILED, NO_TARGET, UavView
from .base import OnlinePlanner, register


@register("random")
class RandomPlanner(OnlinePlanner):
    """Uniformly random legal action, from its own seeded generator."""

    name = "random"

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)

    def reset(self, instance: Instance, seed: int) -> None:
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 101]))

    def decide(self, view: UavView) -> int:
        return int(self.rng.choice(np.flatnonzero(view.mask)))


@register("greedy")
class GreedyPlanner(OnlinePlanner):
    """Nearest (by estimated flight time) task the UAV still contributes to; base when none.

    With ``join_first`` (default) a task whose coalition is already forming (another UAV
    pre-locked it) is preferred over an untouched one: plain nearest-first sends UAVs of
    different types to different tasks, where each waits for a partner that went
    elsewhere, and CCT then rolls them back over and over. Ties break on the lowest task id.
    """

    name = "greedy"

    def __init__(self, join_first: bool = True):
        self.join_first = bool(join_first)

    def settings(self) -> dict:
        return {"join_first": self.join_first}

    def decide(self, view: UavView) -> int:
        legal = view.mask
        if not legal[1:].any():
            return 0
        ft = view.flight_times()
        ft[~legal] = np.inf
        ft[0] = np.inf
        if self.join_first:
            forming = np.zeros_like(legal)
            forming[1:] = (view.task_remaining != view.instance.task_req).any(axis=1)
            if (forming & legal).any():
                ft[~forming] = np.inf
        return int(np.argmin(ft))


@register("earliest")
class EarliestStartPlanner(OnlinePlanner):
    """The task whose coalition the UAV expects to start earliest; base when none is legal.

    The online form of the decoder's earliest-start rule (``decoding``), from the view alone.
    For each legal task j: the UAV's own arrival, the arrivals of the UAVs pre-locked on j
    (remaining flight), and, if the UAV does not complete j's remaining requirement itself,
    the earliest arrivals of uncommitted UAVs that could supply what is still missing (free
    now where they are, or once their execution ends, at their task) taken greedily. The
    estimated start is the latest of these; the smallest wins (ties: earlier finish, then
    shorter flight, then the lower task id). No search, O(n p) per decision.
    """

    name = "earliest"

    def decide(self, view: UavView) -> int:
        legal = view.mask
        if not legal[1:].any():
            return 0
        inst, u, t = view.instance, int(view.uav), float(view.t)
        tasks = np.flatnonzero(legal[1:])                              # (T,) legal task ids
        own = t + view.flight_times()[1:][tasks]                       # (T,) own arrival
        # the pre-locked UAVs' arrivals: the latest remaining flight of those heading to j
        alive = view.uav_state != FAILED
        heading = alive & (view.uav_target != NO_TARGET)
        heading[u] = False
        latest = np.full(inst.p, -np.inf)
        np.maximum.at(latest, view.uav_target[heading], view.uav_rem_flight[heading])
        start = np.maximum(own, t + latest[tasks])
        # what the UAV leaves missing, covered by uncommitted UAVs in arrival order: skill k's
        # r-th unit comes with the r-th earliest arrival among the UAVs that have k
        missing = np.maximum(view.task_remaining[tasks] - inst.uav_skills[u], 0)   # (T, d)
        if missing.any():
            executing = view.uav_state == EXECUTING
            free = alive & ((view.uav_target == NO_TARGET) | executing)
            free[u] = False
            cand = np.flatnonzero(free)
            if cand.size:
                ready = t + np.where(executing[cand], view.uav_rem_exec[cand], 0.0)           # (C,)
                dist = np.linalg.norm(inst.task_pos[tasks][:, None, :] - view.uav_pos[cand][None, :, :], axis=2)
                arrive = ready[None, :] + dist / inst.uav_speed[cand][None, :]                # (T, C)
                has = inst.uav_skills[cand].astype(bool)                                     # (C, d)
                by_skill = np.sort(np.where(has[None], arrive[:, :, None], np.inf), axis=1)  # (T, C, d)
                r = np.clip(missing - 1, 0, cand.size - 1)
                kth = np.take_along_axis(by_skill, r[:, None, :], axis=1)[:, 0, :]            # (T, d)
                kth = np.where(missing > cand.size, np.inf, kth)
            else:
                kth = np.full(missing.shape, np.inf)
            cover = np.where(missing > 0, kth, -np.inf).max(axis=1)
            start = np.maximum(start, cover)
        # smallest start, then earliest finish, then shortest flight, then lowest id
        order = np.lexsort((tasks, own, start + inst.task_dur[tasks], start))
        return int(tasks[order[0]]) + 1
