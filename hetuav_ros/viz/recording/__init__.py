"""Rerun recordings of missions: one recording per mission, shared by every process.

Modules: ``common`` (ids, colours, the timeline, the error, rerun's lazy import, part
paths), ``recorder`` (the live ``MissionRecorder``, the layout), ``replay``
(``record_schedule``), ``rrd`` (``merge_recordings``, ``verify_recording``); every name
below is importable from ``hetuav_ros.viz.recording`` too.

Headless by default: each process writes its own ``.rrd`` part (same application id and
recording id), ``merge_recordings`` joins the parts into one file, and the Rerun viewer
(``rerun out.rrd``) is optional. ``record_schedule`` builds the same recording after the
fact from any finished ``Schedule``, so every planner can be watched without ROS.

rerun-sdk is imported lazily (``requirements/viz.txt``): the core never needs it.

Entity tree (paths without a leading slash; all times on the ``sim_time`` timeline, one
simulation time unit = one second of the timeline):

- ``world/base/<type>``: the base of each UAV type (static box).
- ``world/uav/<u>``: UAV u's position, coloured by type (red once failed), label ``uav_<u>``.
- ``world/uav/<u>/path``: the path flown so far, through every point where it stopped or turned.
- ``world/task/<j>``: task j, coloured by its state (hidden, open, executing, done, failed).
- ``world/task/<j>/coalition``: one line from each UAV pre-locked on or executing task j.
- ``schedule/uav/<u>``: UAV u's state lane (flying, waiting, executing, at_base, failed):
  the schedule (Gantt) view, drawn by the StateTimelineView.
- ``schedule/task/<j>``: task j's state lane.
- ``events``: what the world saw: CCT rollbacks, failures, appearances, task start / done /
  interrupt / failed, abandoned places (text log; ``kind``, ``uav``, ``task`` as values).
- ``decision/uav/<u>``: what UAV u decided, logged by its own node (text log), and
  ``decision/uav/<u>/probabilities``: the policy's action distribution (bar chart).
- ``metrics/uavs/<state>``, ``metrics/tasks/<state>``, ``metrics/rollbacks``: counts over time.
- ``mission/instance`` (static): the instance; ``mission/metrics`` (static): final metrics.

Several processes, one recording::

    rid = new_recording_id()                       # the launcher picks it, passes it on
    with MissionRecorder(part_path("out.rrd", "world"), recording_id=rid, role="world") as rec:
        rec.log_instance(instance)
        rec.log_world(t, positions, states, targets, task_states)   # at each event
        rec.log_event(t, "failure", uav=3)
        rec.log_metrics(schedule.metrics)
    # in uav_3's process: MissionRecorder(part_path("out.rrd", "uav_3"), recording_id=rid, role="uav_3")
    merge_recordings([part_path("out.rrd", r) for r in roles], "out.rrd")
    verify_recording("out.rrd")    # {"n_uavs": ..., "time_range": ..., "events_by_kind": ...}
"""

from __future__ import annotations

from .common import (APP_ID, BASE_HALF_SIZE, COALITION_RADIUS, EVENT_KINDS, EVENT_LEVELS, NONE_ID, PATH_RADIUS, TASK_RADIUS,
                     TASK_STATE_COLOURS, TIMELINE, TYPE_COLOURS, UAV_RADIUS, UAV_STATE_COLOURS, VIZ_REQUIREMENTS,
                     RecordingError, _rerun, new_recording_id, part_path)
from .recorder import MissionRecorder, blueprint
from .replay import record_schedule
from .rrd import merge_recordings, rerun_cli, verify_recording

__all__ = ["APP_ID", "BASE_HALF_SIZE", "COALITION_RADIUS", "EVENT_KINDS", "EVENT_LEVELS", "MissionRecorder", "NONE_ID",
           "PATH_RADIUS", "RecordingError", "TASK_RADIUS", "TASK_STATE_COLOURS", "TIMELINE", "TYPE_COLOURS", "UAV_RADIUS",
           "UAV_STATE_COLOURS", "VIZ_REQUIREMENTS", "blueprint", "merge_recordings", "new_recording_id", "part_path",
           "record_schedule", "rerun_cli", "verify_recording"]
