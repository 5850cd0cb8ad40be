"""The one loop that runs a planner through the simulator: ``run_episode``."""

from __future__ import annotations

import time
from typing import Any

from ..core.config import Perturbation, SimConfig
from ..core.model import Instance
from ..core.schedule import Schedule
from ..core.simulator import Simulator
from .base import OfflinePlanner, OnlinePlanner, rules_for
from .follow import PlanFollower
from .replan import run_episode_replanning


def run_episode(instance: Instance, planner: OnlinePlanner | OfflinePlanner, seed: int = 0,
                config: SimConfig | None = None, perturbation: Perturbation | None = None) -> Schedule:
    """Run one episode of ``planner`` on ``instance`` through the simulator; return the schedule.

    Offline planners are executed in plan mode without CCT (a plan does not roll back).
    Solve time (planning + decisions, seconds) is recorded in ``schedule.planner``.
    """
    config = config or SimConfig()
    if planner.kind == "offline" and perturbation is not None and perturbation.any:  # re-plan after each event
        return run_episode_replanning(instance, planner, seed, config, perturbation)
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
        config = rules_for(planner, config)
        planner.reset(instance, seed)
    sim = Simulator(instance, config, perturbation, seed=seed)
    while not sim.done:
        sim.act(actor.decide(sim.view()))
    solve_time = time.perf_counter() - t_start
    return sim.schedule(planner={"name": planner.name, "kind": planner.kind, "settings": planner.settings(),
                                 "seed": seed, "solve_time": solve_time, **({"info": info} if info else {})})
