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
