"""A whole mission in ONE process: the world agent and every UAV agent, over any transport.

For tests and quick checks: ``run_mission(...)`` with the in-memory bus (no ROS needed), or
``hetuav_ros.ros.in_process_ros.run_mission_ros(...)`` with every agent on its own rclpy
node in one process. The agents are the same classes the node processes run.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

from ..core.config import Perturbation, SimConfig
from ..core.model import Instance
from ..core.schedule import Schedule
from ..planners.base import rules_for
from ..planners.spec import planner_from_spec
from ..transport.base import InProcessBus, Transport
from .uav_agent import UavAgent
from .world_agent import LOCKSTEP, WorldAgent


@dataclass
class MissionResult:
    schedule: Schedule | None
    outcome: str
    world: WorldAgent
    uavs: list[UavAgent] = field(default_factory=list)
    wall_s: float = 0.0


def build_agents(instance: Instance, make_transport: Callable[[str], Transport], *, planner: str = "greedy",
                 seed: int = 0, config: SimConfig | None = None,
                 perturbation: Perturbation | None = None, mode: str = LOCKSTEP, time_scale: float = 10.0,
                 run: str = "in-process", **world_options) -> tuple[WorldAgent, list[UavAgent]]:
    """The world agent and one UAV agent per UAV, each on its own transport; ``planner``: a
    planner spec (``policy:strategy=sample``)."""
    probe = planner_from_spec(planner)
    config = rules_for(probe, config or SimConfig())
    info = {"name": probe.name, "kind": probe.kind, "settings": probe.settings()}
    world = WorldAgent(make_transport("world"), instance, run=run, seed=seed, config=config,
                       perturbation=perturbation, mode=mode, time_scale=time_scale, planner_info=info,
                       logger=logging.getLogger("hetuav.world"), **world_options)
    uavs = [UavAgent(make_transport(f"uav_{u}"), instance, u,
                     probe if u == 0 else planner_from_spec(planner),
                     run=run, seed=seed, config=config, logger=logging.getLogger(f"hetuav.uav_{u}"))
            for u in range(instance.n)]
    return world, uavs


def drive(world: WorldAgent, uavs: list[UavAgent], spin_once: Callable[[float], None], *, max_wall: float = 120.0,
          on_round: Callable[[], None] | None = None) -> float:
    """Turn the crank until the world is finished (or ``max_wall`` seconds): returns wall seconds."""
    t0 = time.monotonic()
    while not world.finished:
        if time.monotonic() - t0 > max_wall:
            raise TimeoutError(f"mission not finished after {max_wall} s wall (phase {world.phase}, "
                               f"t={world.sim.t:.3f}, pending {world.sim.pending})")
        spin_once(0.001)
        world.tick()
        for a in uavs:
            a.tick()
        if on_round is not None:
            on_round()
    wall = time.monotonic() - t0
    end = time.monotonic() + 3.0  # let the UAVs hear the end
    last = 0.0
    while not all(a.finished for a in uavs) and time.monotonic() < end:
        if time.monotonic() - last > 0.1:
            world.announce_end()
            last = time.monotonic()
        spin_once(0.001)
    return wall


def run_mission(instance: Instance, *, bus: InProcessBus | None = None, max_wall: float = 120.0,
                on_round: Callable[[], None] | None = None, **options) -> MissionResult:
    """One mission over the in-memory bus (``options``: those of ``build_agents``)."""
    bus = bus or InProcessBus()
    world, uavs = build_agents(instance, bus.transport, **options)

    def spin_once(timeout: float) -> None:
        if not bus.pump(limit=64):  # a bounded batch: ticks and ``on_round`` run in between
            time.sleep(timeout) if world.mode != LOCKSTEP else None

    wall = drive(world, uavs, spin_once, max_wall=max_wall, on_round=on_round)
    return MissionResult(world.schedule, world.outcome, world, uavs, wall)
