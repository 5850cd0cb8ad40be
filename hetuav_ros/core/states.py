"""The state codes of UAVs and tasks, shared by the view, the rules and the simulator.

``hetuav_ros.core.view`` re-exports them; most code imports them from there.
"""

# UAV states
FLYING, WAITING, EXECUTING, AT_BASE, FAILED = 0, 1, 2, 3, 4
UAV_STATE_NAMES = ("flying", "waiting", "executing", "at_base", "failed")

# Task states
HIDDEN, OPEN, RUNNING, DONE, TASK_FAILED = 0, 1, 2, 3, 4
TASK_STATE_NAMES = ("hidden", "open", "executing", "done", "failed")

NO_TARGET = -1
"""``uav_target`` value for "the base" (or no target)."""
