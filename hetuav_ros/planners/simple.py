"""The rule-based online planners: ``random`` (uniform over legal actions), ``greedy``
(nearest contributable task) and ``earliest`` (earliest expected coalition start)."""

from __future__ import annotations

import math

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
        ft = view.flight_times()[1:]                                  # (p,)
        tasks = np.flatnonzero(legal[1:])
        targets = view.uav_target
        alive = view.uav_state != FAILED
        # uncommitted UAVs: where and when each is free (executing: at its task, when done)
        free_at = t + np.where(view.uav_state == EXECUTING, view.uav_rem_exec, 0.0)
        uncommitted = alive & (targets == NO_TARGET) | (alive & (view.uav_state == EXECUTING))
        uncommitted[u] = False
        cand = np.flatnonzero(uncommitted)
        dist = np.linalg.norm(inst.task_pos[tasks][:, None, :] - view.uav_pos[cand][None, :, :], axis=2)
        arrive = free_at[cand][None, :] + dist / inst.uav_speed[cand][None, :]   # (tasks, cand)
        best_key, best = None, 0
        skills = inst.uav_skills
        for i, j in enumerate(tasks):
            start = t + ft[j]
            pre = np.flatnonzero((targets == j) & alive)
            pre = pre[pre != u]
            if pre.size:
                start = max(start, t + float(view.uav_rem_flight[pre].max()))
            missing = np.maximum(view.task_remaining[j] - skills[u], 0)
            if missing.any():
                for c in np.argsort(arrive[i], kind="stable"):
                    w = cand[c]
                    if (missing & skills[w]).any():
                        missing = np.maximum(missing - skills[w], 0)
                        start = max(start, float(arrive[i, c]))
                        if not missing.any():
                            break
                if missing.any():
                    start = math.inf
            key = (start, start + float(inst.task_dur[j]), float(ft[j]), int(j))
            if best_key is None or key < best_key:
                best_key, best = key, int(j) + 1
        return best
