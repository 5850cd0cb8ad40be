"""The floor: ``random`` (uniform over legal actions) and ``greedy`` (nearest contributable task)."""

from __future__ import annotations

import numpy as np

from ..core.model import Instance
from ..core.view import UavView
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
