"""The state codes of UAVs and tasks, shared by the view, the rules and the simulator.

``hetuav_ros.core.view`` re-exports them; most code imports them from there.
"""

# UAV states
FLYING, WAITING, EXECUTING, AT_BASE, FAILED = 0, 1, 2, 3, 4
UAV_STATE_NAMES = ("flying", "waiting", "executing", "at_base", "failed")

# Task states
HIDDEN, OPEN, RUNNING, DONE, TASK_FAILED, CANCELLED = 0, 1, 2, 3, 4, 5
TASK_STATE_NAMES = ("hidden", "open", "executing", "done", "failed", "cancelled")
"""``CANCELLED``: withdrawn by a run-time request before it started (``Simulator.cancel_task``);
like ``TASK_FAILED``, out of the mission."""
OUT_OF_MISSION = (TASK_FAILED, CANCELLED)
"""Task states that need no more work and are not done."""

NO_TARGET = -1
"""``uav_target`` value for "the base" (or no target)."""
