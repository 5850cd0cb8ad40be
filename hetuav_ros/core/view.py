"""What one UAV knows when it decides.

The simulator builds a ``UavView`` from its ground truth; a UAV node builds the same from
the broadcasts it received. Planners and the observation builder read only a ``UavView``.
The state codes (``core.states``) and the rule of which actions are legal
(``legal_actions``, in ``core.rules``) are re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import Instance
from .rules import contributes, flight_times, legal_actions, remaining_requirement  # noqa: F401 (re-exported)
from .states import (AT_BASE, CANCELLED, DONE, EXECUTING, FAILED, FLYING, HIDDEN, NO_TARGET,  # noqa: F401 (re-exported)
                     OPEN, OUT_OF_MISSION, RUNNING, TASK_FAILED, TASK_STATE_NAMES, UAV_STATE_NAMES, WAITING)


@dataclass(frozen=True)
class StartState:
    """A mid-mission state to simulate from (re-planning on a residual problem, plan evaluation).

    UAV u is at ``uav_pos[u]`` and becomes free at ``uav_ready[u]`` (>= ``t``); UAVs not
    ``alive`` are out; only tasks in ``task_open`` remain to be done (the others count as done).
    A schedule simulated from a StartState covers only the residual mission.
    """

    t: float
    uav_pos: np.ndarray
    uav_ready: np.ndarray
    alive: np.ndarray
    task_open: np.ndarray


@dataclass
class UavView:
    """One UAV's knowledge at decision time ``t``. Arrays are owned by the caller; don't mutate.

    Nominal instance data (positions, requirements, nominal durations and speeds) come from
    ``instance``; everything dynamic is in the arrays below.
    """

    instance: Instance
    t: float
    uav: int
    """The deciding UAV."""
    mask: np.ndarray
    """(p+1,) bool: legal actions (0 = base, k = task k-1); see ``legal_actions``."""
    uav_pos: np.ndarray
    """(n, dim) float: each UAV's position (last known)."""
    uav_state: np.ndarray
    """(n,) int: FLYING, WAITING, EXECUTING, AT_BASE or FAILED. A UAV freed at this instant and
    about to decide keeps its last physical state with target NO_TARGET (e.g. EXECUTING at a
    task just finished, or a zero-length FLYING where a rollback caught it mid-air)."""
    uav_target: np.ndarray
    """(n,) int: task each UAV heads to / waits at / executes, NO_TARGET for the base."""
    uav_rem_exec: np.ndarray
    """(n,) float: remaining execution time of its task (0 unless executing)."""
    uav_rem_flight: np.ndarray
    """(n,) float: remaining flight time at nominal speed (0 unless flying)."""
    uav_waiting: np.ndarray
    """(n,) float: time waited so far at its task (0 unless waiting)."""
    task_status: np.ndarray
    """(p,) int: HIDDEN, OPEN, RUNNING, DONE, TASK_FAILED or CANCELLED. ``p`` is the task
    count of ``instance``, which grows when tasks are requested at run time."""
    task_remaining: np.ndarray
    """(p, d) int: an open task's requirement minus the skills of the UAVs pre-locked on it,
    floored at 0; 0 for tasks that are not open."""
    task_rem_exec: np.ndarray
    """(p,) float: remaining execution time of a running task (0 otherwise)."""
    t_hist: float
    """Running average gathering time (CCT, Equation 5)."""
    uav_deadline: np.ndarray | None = None
    """(n,) float: simulation time at which each UAV's CCT countdown expires (inf: no live
    countdown); None where the source does not know them. The simulator knows them; a UAV
    node hears them in the others' pre-lock broadcasts."""
    replan_start: StartState | None = None
    """The residual mission (``residual_start``) at the first decision after the world's
    latest re-plan point (``SimConfig.replan_on_events``), the same for every UAV, also for
    one that was executing then and decides later; None before any re-plan point. The
    simulator takes it from its own state; a UAV node from the first world state after the
    re-plan point, which the world sends to every UAV."""

    @property
    def pos(self) -> np.ndarray:
        return self.uav_pos[self.uav]

    @property
    def skills(self) -> np.ndarray:
        return self.instance.uav_skills[self.uav]

    def flight_times(self) -> np.ndarray:
        """(p+1,) estimated flight time (nominal speed) from own position to base (0) and each
        task (``rules.flight_times``)."""
        return flight_times(self.instance, self.uav, self.pos)


def residual_start(view: UavView) -> StartState:
    """The residual problem seen from ``view``: alive UAVs at their current positions, free
    now (an executing UAV: when its execution ends), and the tasks open now."""
    return residual_start_of(view.t, view.uav_pos, view.uav_state, view.uav_rem_exec, view.task_status)


def residual_start_of(t, uav_pos, uav_state, uav_rem_exec, task_status) -> StartState:
    """``residual_start`` of a view's fields at time ``t``: ``uav_pos`` (n, dim), ``uav_state``
    and ``uav_rem_exec`` (n,), ``task_status`` (p,)."""
    t = float(t)
    uav_state, uav_rem_exec = np.asarray(uav_state), np.asarray(uav_rem_exec, dtype=np.float64)
    alive = uav_state != FAILED
    busy = alive & (uav_state == EXECUTING) & (uav_rem_exec > 0)
    ready = np.where(busy, t + uav_rem_exec, t)
    return StartState(t=t, uav_pos=np.array(uav_pos, dtype=np.float64), uav_ready=ready,
                      alive=alive, task_open=np.asarray(task_status) == OPEN)
