"""What the recorder, the replay and the rrd tools share: the application id, the timeline,
the colours and event levels, the recording error, rerun's lazy import, recording ids and
the parts' paths."""

from __future__ import annotations

import os
import re
import uuid
from pathlib import Path

from ...core.errors import InputError

APP_ID = "hetuav"
TIMELINE = "sim_time"
"""The one named timeline: simulation time, logged as a duration (1 time unit = 1 s)."""

VIZ_REQUIREMENTS = "requirements/viz.txt"

UAV_STATE_COLOURS = {  # the Gantt chart's colours (viz/gantt.py), so both pictures read alike
    "flying": 0x6BAED6FF,
    "waiting": 0xFD8D3CFF,
    "executing": 0x31A354FF,
    "at_base": 0xBDBDBDFF,
    "failed": 0xD62728FF,
}
TASK_STATE_COLOURS = {
    "hidden": 0xBDBDBD50,
    "open": 0xFF7F0EFF,
    "executing": 0x31A354FF,
    "done": 0x525252FF,
    "failed": 0xD62728FF,
    "cancelled": 0x9E9E9E80,
}
TYPE_COLOURS = (0x1F77B4FF, 0x9467BDFF, 0x8C564BFF, 0xE377C2FF, 0x17BECFFF, 0xBCBD22FF, 0x7F7F7FFF, 0x393B79FF)

EVENT_LEVELS = {
    # kind -> Rerun text-log level. The first seven are the simulator's (schedule.Event.kind).
    "rollback": "WARN",
    "failure": "ERROR",
    "appear": "INFO",
    "interrupt": "WARN",
    "abandon": "INFO",
    "task_failed": "ERROR",
    "cancel": "WARN",       # a task cancelled by a run-time request
    "request": "INFO",      # a task requested at run time (the world's service)
    "task_start": "INFO",   # derived by log_world from task state changes
    "task_done": "INFO",
    "kill": "ERROR",        # a UAV process killed on purpose (launch script --kill)
    "uav_lost": "ERROR",    # the world noticed a dead UAV node (liveliness)
    "note": "INFO",         # free text
}
EVENT_KINDS: tuple[str, ...] = tuple(EVENT_LEVELS)

NONE_ID = -1
"""``uav`` / ``task`` value stored with an event that has none."""

UAV_RADIUS, TASK_RADIUS, BASE_HALF_SIZE = 0.010, 0.018, 0.015  # area units
PATH_RADIUS, COALITION_RADIUS = 0.002, 0.003

_ROLE = re.compile(r"^(world|uav_(\d+))$")


class RecordingError(RuntimeError):
    """A recording cannot be written, merged or read; the message names the file and the cause."""


def _rerun():
    """rerun and rerun.blueprint, imported on first use."""
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError as e:
        raise ImportError(f"Rerun recordings need rerun-sdk ({e}): pip install -r {VIZ_REQUIREMENTS}") from None
    return rr, rrb


def new_recording_id() -> str:
    """A fresh recording id (UUID4 text): pick one per mission and give it to every process."""
    return str(uuid.uuid4())


def part_path(out: str | os.PathLike, role: str) -> Path:
    """Where process ``role`` writes its part of the recording ``out``: ``<out>.parts/<role>.rrd``."""
    _check_role(role)
    out = Path(out)
    return out.with_name(out.name + ".parts") / f"{role}.rrd"


def _check_role(role: str) -> int | None:
    """The UAV id of a ``uav_<u>`` role, None for ``world``; anything else is refused."""
    m = _ROLE.match(role) if isinstance(role, str) else None
    if m is None:
        raise InputError("role", role, "expected 'world' or 'uav_<id>' (e.g. 'uav_3')")
    return None if m.group(2) is None else int(m.group(2))
