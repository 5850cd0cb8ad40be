"""The planner interface and the one loop that runs a planner through the simulator."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..core.config import Perturbation, SimConfig
from ..core.errors import InputError
from ..core.model import Instance
from ..core.schedule import Schedule
from ..core.simulator import Simulator
from ..core.view import DONE, OPEN, UavView


class OnlinePlanner:
    """Decides for one UAV at a time from its view. Subclasses set ``name`` and ``decide``."""

    name = "online"
    kind = "online"

    def reset(self, instance: Instance, seed: int) -> None:
        """Called once before each episode."""

    def decide(self, view: UavView) -> int:
        """Return a legal action for ``view.uav`` (``view.mask[action]`` is True)."""
        raise NotImplementedError

    def settings(self) -> dict[str, Any]:
        return {}


@dataclass
class Plan:
    """An offline plan: for each UAV, the tasks (0-based ids) it visits, in order."""

    sequences: list[list[int]]
    info: dict[str, Any] = field(default_factory=dict)

    def check(self, instance: Instance) -> None:
        if len(self.sequences) != instance.n:
            raise InputError("plan.sequences", len(self.sequences), f"expected one sequence per UAV ({instance.n})")
        for u, seq in enumerate(self.sequences):
            for j in seq:
                if not isinstance(j, (int, np.integer)) or not 0 <= j < instance.p:
                    raise InputError(f"plan.sequences[{u}]", j, f"task ids are integers in [0, {instance.p})")


class OfflinePlanner:
    """Plans the whole mission up front. Subclasses set ``name`` and ``plan``."""

    name = "offline"
    kind = "offline"

    def plan(self, instance: Instance, seed: int) -> Plan:
        raise NotImplementedError

    def settings(self) -> dict[str, Any]:
        return {}


class PlanFollower(OnlinePlanner):
    """Executes a ``Plan`` in the simulator's plan mode: each UAV goes to the next task of its
    sequence that is still open (a task started or done without it is skipped), then home."""

    name = "plan"

    def __init__(self, plan: Plan):
        self.plan = plan
        self.next_index: list[int] = [0] * len(plan.sequences)

    def decide(self, view: UavView) -> int:
        u, seq = view.uav, self.plan.sequences[view.uav]
        while self.next_index[u] < len(seq):
            j = seq[self.next_index[u]]
            self.next_index[u] += 1
            if view.task_status[j] == OPEN:
                return j + 1
        return 0


_REGISTRY: dict[str, Callable[..., OnlinePlanner | OfflinePlanner]] = {}


def register(name: str):
    def deco(factory):
        _REGISTRY[name] = factory
        return factory
    return deco


def planner_names() -> list[str]:
    _load_builtin()
    return sorted(_REGISTRY)


def get_planner(name: str, **options) -> OnlinePlanner | OfflinePlanner:
    _load_builtin()
    if name not in _REGISTRY:
        raise InputError("planner", name, f"unknown planner; known: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name](**options)


def _load_builtin() -> None:
    from . import simple  # noqa: F401  (registers random, greedy)


def run_episode(instance: Instance, planner: OnlinePlanner | OfflinePlanner, seed: int = 0,
                config: SimConfig | None = None, perturbation: Perturbation | None = None) -> Schedule:
    """Run one episode of ``planner`` on ``instance`` through the simulator; return the schedule.

    Offline planners are executed in plan mode without CCT (a plan does not roll back).
    Solve time (planning + decisions, seconds) is recorded in ``schedule.planner``.
    """
    config = config or SimConfig()
    t_start = time.perf_counter()
    info: dict[str, Any] = {}
    if planner.kind == "offline":
        plan = planner.plan(instance, seed)
        plan.check(instance)
        info = dict(plan.info)
        actor: OnlinePlanner = PlanFollower(plan)
        config = SimConfig(**{**config.to_dict(), "cct": False, "plan_mode": True})
    else:
        actor = planner
        planner.reset(instance, seed)
    sim = Simulator(instance, config, perturbation, seed=seed)
    while not sim.done:
        sim.act(actor.decide(sim.view()))
    solve_time = time.perf_counter() - t_start
    return sim.schedule(planner={"name": planner.name, "kind": planner.kind, "settings": planner.settings(),
                                 "seed": seed, "solve_time": solve_time, **({"info": info} if info else {})})
