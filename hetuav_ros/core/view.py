"""What one UAV knows when it decides, and the one rule of which actions are legal.

The simulator builds a ``UavView`` from its ground truth; a UAV node builds the same from
the broadcasts it received. Planners and the observation builder read only a ``UavView``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import Instance

# UAV states
FLYING, WAITING, EXECUTING, AT_BASE, FAILED = 0, 1, 2, 3, 4
UAV_STATE_NAMES = ("flying", "waiting", "executing", "at_base", "failed")

# Task states
HIDDEN, OPEN, RUNNING, DONE, TASK_FAILED = 0, 1, 2, 3, 4
TASK_STATE_NAMES = ("hidden", "open", "executing", "done", "failed")

NO_TARGET = -1
"""``uav_target`` value for "the base" (or no target)."""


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
    """(p,) int: HIDDEN, OPEN, RUNNING, DONE or TASK_FAILED."""
    task_remaining: np.ndarray
    """(p, d) int: an open task's requirement minus the skills of the UAVs pre-locked on it,
    floored at 0; 0 for tasks that are not open."""
    task_rem_exec: np.ndarray
    """(p,) float: remaining execution time of a running task (0 otherwise)."""
    t_hist: float
    """Running average gathering time (CCT, Equation 5)."""

    @property
    def pos(self) -> np.ndarray:
        return self.uav_pos[self.uav]

    @property
    def skills(self) -> np.ndarray:
        return self.instance.uav_skills[self.uav]

    def flight_times(self) -> np.ndarray:
        """(p+1,) estimated flight time (nominal speed) from own position to base (0) and each task."""
        inst = self.instance
        pts = np.vstack([inst.uav_base[self.uav][None, :], inst.task_pos])
        return np.linalg.norm(pts - self.pos[None, :], axis=1) / inst.uav_speed[self.uav]


def remaining_requirement(task_req: np.ndarray, supply: np.ndarray, task_status: np.ndarray) -> np.ndarray:
    """(p, d) the remaining requirement: an open task's requirement minus ``supply`` (the summed
    skills of the UAVs pre-locked on it), floored at 0; 0 for tasks that are not open
    (running or done: covered; hidden: not known; failed: out of the mission)."""
    rem = np.maximum(task_req - supply, 0)
    rem[task_status != OPEN] = 0
    return rem


def contributes(task_remaining: np.ndarray, skills: np.ndarray) -> np.ndarray:
    """(p,) bool: the UAV's skills still help: remaining requirement > 0 on a skill it has."""
    return (task_remaining @ skills) > 0


def legal_actions(task_status: np.ndarray, task_remaining: np.ndarray, skills: np.ndarray,
                  plan_mode: bool = False) -> np.ndarray:
    """The decision mask (p+1,) bool, index 0 = return to base.

    Online rule: a task is legal when it is open and the UAV still contributes to it.
    Return to base is legal exactly when no task is legal. So a UAV always has a legal
    action, and a UAV goes home only when nothing open needs it; with the wake-up rule of
    the simulator (idle UAVs decide again when a task starts needing them) an episode can
    never end with an open coverable task and every UAV idle.

    Plan mode (executing an offline plan): every open task and the base are legal.
    """
    is_open = task_status == OPEN
    mask = np.empty(task_status.shape[0] + 1, dtype=bool)
    if plan_mode:
        mask[1:] = is_open
        mask[0] = True
    else:
        mask[1:] = is_open & contributes(task_remaining, skills)
        mask[0] = not mask[1:].any()
    return mask
