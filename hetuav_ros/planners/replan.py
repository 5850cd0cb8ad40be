"""Re-planning under perturbations: an offline planner re-plans the residual problem whenever
an event invalidates its plan.

Offline plans are executed in the simulator's plan mode (CCT off, any open task legal, idle
UAVs are not woken: an idle UAV's plan is over). Under perturbations that is not enough: a
UAV that fails leaves its partners waiting at tasks it will never reach (a deadlock), and a
task that appears mid-mission is never visited. So, when a perturbation is active:

- **Events.** A UAV failure (which may also interrupt its running task, re-opening it) and a
  task appearance invalidate the plan. Parameter variation does not (the plan runs on with
  the actual speeds and durations; a UAV skips a task another coalition already started).
- **Re-plan points** (``SimConfig.replan_on_events``, a rule of the simulator). At such an event every alive UAV that is not
  executing a task drops its pre-lock (no rollback is counted) and decides again, from where
  it is at that instant: waiting at a task, mid-flight, or at base. UAVs executing a task
  finish it and decide when it ends, as always.
- **Re-planning** (``ReplanningFollower``). At the first decision after an event the
  follower sees it in the UAV view (a UAV newly FAILED, a task no longer HIDDEN, a task
  RUNNING at the last decision and OPEN now), builds the residual problem as a
  ``StartState`` (t = now; alive = not failed; each UAV at its current position, free now,
  or, when executing, at its task and free when the execution ends; open tasks = those
  OPEN now) and calls ``planner.plan(instance, seed, start=...)``. All UAVs then follow the
  new sequences. At t = 0 a plan is made only for the tasks visible then.

``run_episode_replanning`` runs one such episode. The benchmark harness runs it for an
offline planner whenever ``perturbation.any``, and ``run_episode`` (``planners/episode.py``)
is meant to delegate to it in the same case. With no perturbation the episode is exactly
``run_episode``'s (one plan, no re-plan point ever fires).
Solve time covers every plan; ``schedule.planner["info"]`` holds the first plan's info
plus ``replans`` (how many) and ``replan_events`` (time and reasons of each).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..core.config import Perturbation, SimConfig
from ..core.model import Instance
from ..core.schedule import Schedule
from ..core.simulator import Simulator
from ..core.view import EXECUTING, FAILED, HIDDEN, OPEN, RUNNING, UavView, residual_start
from .base import OfflinePlanner, OnlinePlanner, Plan
from .follow import PlanFollower


class ReplanningFollower(OnlinePlanner):
    """Follows an offline planner's plan and re-plans the residual problem after each
    invalidating event seen in the UAV views (see the module docstring)."""

    kind = "online"

    def __init__(self, planner: OfflinePlanner):
        if getattr(planner, "kind", None) != "offline":
            raise TypeError(f"ReplanningFollower wraps an offline planner, not {planner!r}")
        self.planner = planner
        self.name = planner.name
        self.instance: Instance | None = None
        self.seed = 0
        self.follower: PlanFollower | None = None
        self.plan_info: dict[str, Any] = {}
        """Plan.info of the first plan."""
        self.replan_events: list[dict[str, Any]] = []
        """One entry per re-plan: {"t", "failed", "appeared", "reopened"} (UAV / task ids)."""
        self._failed: np.ndarray | None = None    # (n,) bool: failed at the last decision
        self._hidden: np.ndarray | None = None    # (p,) bool: hidden at the last decision
        self._running: np.ndarray | None = None   # (p,) bool: running at the last decision

    def settings(self) -> dict[str, Any]:
        return self.planner.settings()

    def reset(self, instance: Instance, seed: int) -> None:
        self.instance, self.seed = instance, int(seed)
        self.follower = None
        self.plan_info = {}
        self.replan_events = []
        self._failed = self._hidden = self._running = None

    def decide(self, view: UavView) -> int:
        failed = view.uav_state == FAILED
        hidden = view.task_status == HIDDEN
        running = view.task_status == RUNNING
        if self.follower is None:
            plan = self._plan(view, initial=True)
            self.plan_info = dict(plan.info)
            self.follower = PlanFollower(plan)
        else:
            event = {
                "t": float(view.t),
                "failed": np.flatnonzero(failed & ~self._failed).tolist(),
                "appeared": np.flatnonzero(self._hidden & ~hidden).tolist(),
                "reopened": np.flatnonzero(self._running & (view.task_status == OPEN)).tolist(),
            }
            if event["failed"] or event["appeared"] or event["reopened"]:
                self.follower = PlanFollower(self._plan(view, initial=False))
                self.replan_events.append(event)
        self._failed, self._hidden, self._running = failed, hidden, running
        return self.follower.decide(view)

    def _plan(self, view: UavView, initial: bool) -> Plan:
        inst = self.instance if self.instance is not None else view.instance
        start = residual_start(view)
        if initial and start.alive.all() and start.task_open.all() and view.t == 0:
            start = None  # the nominal problem: exactly the plan run_episode would make
        plan = self.planner.plan(inst, self.seed, start=start)
        plan.check(inst)
        return plan



def run_episode_replanning(instance: Instance, planner: OfflinePlanner, seed: int = 0,
                           config: SimConfig | None = None, perturbation: Perturbation | None = None,
                           failures: dict[int, float] | None = None) -> Schedule:
    """One episode of offline ``planner`` that re-plans the residual problem after every
    invalidating event (module docstring). Plan mode, CCT off, as in ``run_episode``.
    ``failures``: explicit failure times {uav: t} on top of the drawn ones (tests)."""
    config = config or SimConfig()
    config = SimConfig(**{**config.to_dict(), "cct": False, "plan_mode": True, "replan_on_events": True})
    t_start = time.perf_counter()
    actor = ReplanningFollower(planner)
    actor.reset(instance, seed)
    sim = Simulator(instance, config, perturbation, seed=seed, failures=failures)
    while not sim.done:
        sim.act(actor.decide(sim.view()))
    solve_time = time.perf_counter() - t_start
    info = {**actor.plan_info, "replans": len(actor.replan_events), "replan_events": actor.replan_events}
    return sim.schedule(planner={"name": planner.name, "kind": planner.kind, "settings": planner.settings(),
                                 "seed": seed, "solve_time": solve_time, "info": info})
