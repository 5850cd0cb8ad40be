"""The rules of the coalition protocol, one pure function each.

The simulator applies them to its ground truth; a UAV node's belief (``ros/belief.py``) and
its agent (``ros/uav_agent.py``) apply them to what they heard; the planners, the
observation builder and the policy planner's post-decision view read them. Nothing here
keeps state: every function takes what it judges and returns a new value.

Stamps and start counts. A task's *start count* is how many times it has started (a start
after an interruption counts again). A pre-lock is stamped with its task's start count at
the moment it was made; so a pre-lock whose task has started since is recognised by its
stamp, without being told.

- ``prelock_live``: a pre-lock is live while its UAV has not failed, its task is open and
  has not started since (start count = stamp). A start consumes every pre-lock on it (the
  UAVs present become its coalition, the others are released); a task failed as
  uncoverable releases them too.
- ``target``: a UAV's target is the task of its latest pre-lock while that pre-lock is
  live, or while it executes the start it joined (start count = stamp + 1); otherwise (it
  chose base, rolled back, was not needed, its task is done or was interrupted, it failed)
  it has none.
- ``remaining_requirement``: an open task's requirement minus the summed skills of the live
  pre-locks on it (``prelock_supply``), floored at 0; 0 for a task that is not open.
  ``after_prelock``: the same after one more pre-lock.
- ``legal_actions``: the decision mask (online: an open task the UAV contributes to, base
  only when no task is legal; plan mode: every open task and the base).
- ``post_decision_view``: a UAV's view with its own choice applied, as the simulator
  applies it at once.
- ``cct_countdown``: the CCT countdown tau of a pre-lock (Equation 5); ``countdown_status``:
  whether a countdown is still ticking, expired, void or ended in a commit.
- ``travel_time``: flight time between two points at a speed (the simulator's flights);
  ``flight_times``: the table of flight times at nominal speed from a position to a UAV's
  base and to each task (what a UAV estimates).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .config import SimConfig
from .model import Instance, coalition_size_estimate, travel_time
from .states import EXECUTING, FAILED, FLYING, NO_TARGET, OPEN, RUNNING, WAITING

__all__ = ["prelock_live", "target", "prelock_supply", "remaining_requirement", "after_prelock", "contributes",
           "legal_actions", "post_decision_view", "cct_countdown", "countdown_status", "COMMITTED", "VOID",
           "EXPIRED", "TICKING", "travel_time", "flight_times"]


# ---------------------------------------------------------------- pre-locks and targets
def prelock_live(stamp: int, task_status: int, task_starts: int, failed: bool) -> bool:
    """Whether a pre-lock stamped ``stamp`` (its task's start count when it was made) is live,
    given its task's status and start count now and whether its UAV has failed: the UAV
    has not failed, the task is open and has not started since (start count = stamp)."""
    return not failed and task_status == OPEN and task_starts == stamp


def target(task: int, stamp: int, task_status: np.ndarray, task_starts: np.ndarray, uav_state: int) -> int:
    """A UAV's target, judged on its latest pre-lock (``task``, stamped ``stamp``; ``task`` =
    NO_TARGET when its latest intention is the base or a rollback, or it has none) and the
    world now (``task_status``, ``task_starts``: (p,) per task; ``uav_state``: the UAV's).

    The task while the pre-lock is live (``prelock_live``), or while the UAV executes the
    start it joined (the task running with start count stamp + 1); NO_TARGET otherwise."""
    if task == NO_TARGET or uav_state == FAILED:
        return NO_TARGET
    status, starts = task_status[task], task_starts[task]
    if prelock_live(stamp, status, starts, False):
        return int(task)
    if status == RUNNING and starts == stamp + 1 and uav_state == EXECUTING:
        return int(task)
    return NO_TARGET


def prelock_supply(instance: Instance, prelocks) -> np.ndarray:
    """(p, d) per task the summed skills of the UAVs holding a live pre-lock on it;
    ``prelocks``: (n,) per UAV the task of its live pre-lock, or NO_TARGET."""
    supply = np.zeros((instance.p, instance.d), dtype=np.int64)
    for w, j in enumerate(prelocks):
        if j != NO_TARGET:
            supply[j] += instance.uav_skills[w]
    return supply


def remaining_requirement(task_req: np.ndarray, supply: np.ndarray, task_status: np.ndarray) -> np.ndarray:
    """(p, d) the remaining requirement: an open task's requirement minus ``supply`` (the summed
    skills of the UAVs pre-locked on it, ``prelock_supply``), floored at 0; 0 for tasks that
    are not open (running or done: covered; hidden: not known; failed: out of the mission)."""
    rem = np.maximum(task_req - supply, 0)
    rem[task_status != OPEN] = 0
    return rem


def after_prelock(task_remaining: np.ndarray, j: int, skills: np.ndarray) -> np.ndarray:
    """(p, d) ``task_remaining`` (a ``remaining_requirement``) after one more pre-lock of task j
    by a UAV with ``skills``: row j lowered by the skills, floored at 0. A new array."""
    rem = task_remaining.copy()
    rem[j] = np.maximum(rem[j] - skills, 0)
    return rem


# ---------------------------------------------------------------- decisions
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


def post_decision_view(view, a: int, plan_mode: bool | None = None):
    """``view`` (a ``UavView``) with UAV ``view.uav``'s action ``a`` applied, as the simulator
    applies it at once: task a-1 pre-locked (``after_prelock``) and the UAV on its way there
    (or home for a = 0) with its flight time at nominal speed as remaining flight (FLYING, or
    WAITING when it is already there), no execution or waiting time; its mask is
    ``legal_actions`` in ``plan_mode``. Other fields are those of ``view``; ``view`` is not
    changed.

    ``plan_mode`` None: read from the view's mask. A mask with the base and a task both legal
    is a plan-mode mask (online, the base is legal only when no task is); with either alone,
    the online and the plan-mode masks after the decision are the same."""
    u, inst = view.uav, view.instance
    if plan_mode is None:
        plan_mode = bool(view.mask[0] and view.mask[1:].any())
    state, target_ = view.uav_state.copy(), view.uav_target.copy()
    rem_flight, waiting, rem_exec = view.uav_rem_flight.copy(), view.uav_waiting.copy(), view.uav_rem_exec.copy()
    ft = flight_times(inst, u, view.uav_pos[u])[a]
    rem_exec[u] = 0.0
    waiting[u] = 0.0
    if a == 0:
        rem = view.task_remaining.copy()
        target_[u] = NO_TARGET
    else:
        rem = after_prelock(view.task_remaining, a - 1, inst.uav_skills[u])
        target_[u] = a - 1
    state[u] = FLYING if ft > 0 else WAITING
    rem_flight[u] = ft
    mask = legal_actions(view.task_status, rem, inst.uav_skills[u], plan_mode)
    return dataclasses.replace(view, mask=mask, uav_state=state, uav_target=target_, uav_rem_exec=rem_exec,
                               uav_rem_flight=rem_flight, uav_waiting=waiting, task_remaining=rem)


# ---------------------------------------------------------------- CCT countdowns
COMMITTED, VOID, EXPIRED, TICKING = "committed", "void", "expired", "ticking"
"""``countdown_status`` values."""


def cct_countdown(cfg: SimConfig, instance: Instance, u: int, j: int, pos: np.ndarray, t_hist: float) -> float:
    """CCT countdown tau of UAV u choosing task j from ``pos`` (Equation 5, floored at cct_min):
    tau = alpha*d + beta*(k-1)*t_hist, d = flight time at nominal speed (``travel_time``),
    k = coalition size estimate. The countdown expires at (decision time) + tau."""
    d_est = travel_time(pos, instance.task_pos[j], instance.uav_speed[u])
    k = coalition_size_estimate(instance.task_req[j], instance.type_skills)
    return max(cfg.cct_min, cfg.alpha * d_est + cfg.beta * (k - 1) * t_hist)


def countdown_status(stamp: int, deadline: float | None, task_status: int, task_starts: int, uav_state: int,
                     t: float) -> str:
    """What became of the countdown of a pre-lock stamped ``stamp`` with expiry ``deadline``
    (None or inf: CCT off, it never expires), judged at time ``t`` on its task's status and
    start count and its UAV's state:

    - ``VOID``: the UAV failed; or the task started without it (start count moved, the UAV
      not executing that start) or stopped being open;
    - ``COMMITTED``: the task runs the start it joined (start count stamp + 1) and the UAV
      executes it;
    - ``EXPIRED``: the pre-lock is live (``prelock_live``) and ``t`` >= ``deadline``: the UAV
      rolls back (pre-lock released, a rollback counted) and decides again;
    - ``TICKING``: live, before its deadline."""
    if uav_state == FAILED:
        return VOID
    if task_starts == stamp + 1 and task_status == RUNNING and uav_state == EXECUTING:
        return COMMITTED
    if not prelock_live(stamp, task_status, task_starts, False):
        return VOID
    if deadline is not None and math.isfinite(deadline) and t >= deadline:
        return EXPIRED
    return TICKING


# ---------------------------------------------------------------- travel
def flight_times(instance: Instance, u: int, pos) -> np.ndarray:
    """(p+1,) flight time of UAV u at its nominal speed from ``pos`` (dim,) to its base
    (index 0) and to each task (index k = task k-1); for ``pos`` (m, dim), (m, p+1), one row
    per position. Distances are computed row-wise over the table (they can differ from
    ``travel_time``'s in the last bit)."""
    pts = np.vstack([instance.uav_base[u][None, :], instance.task_pos])
    pos = np.asarray(pos, dtype=np.float64)
    return np.linalg.norm(pts - pos[..., None, :], axis=-1) / instance.uav_speed[u]
