"""A finished ``Schedule`` recorded after the fact: ``record_schedule``."""

from __future__ import annotations

import os
from bisect import bisect_right
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import numpy as np

from ...core.atomic import replacing
from ...core.errors import InputError
from ...core.view import NO_TARGET
from .common import APP_ID, EVENT_KINDS, EVENT_LEVELS, _rerun
from .recorder import MissionRecorder

if TYPE_CHECKING:  # pragma: no cover
    from ...core.model import Instance
    from ...core.schedule import Schedule


# ---- post hoc ---------------------------------------------------------------------------------
_KIND_STATE = {"fly": "flying", "wait": "waiting", "execute": "executing", "base": "at_base", "failed": "failed"}


def record_schedule(instance: Instance, schedule: Schedule, path: str | os.PathLike, recording_id: str | None = None,
                    *, flight_samples: int = 3, extra_events: Iterable[tuple] = (), app_id: str = APP_ID) -> Path:
    """Write the recording of a finished ``schedule`` to ``path`` (atomically) and return it.

    The world is logged at every instant something happens (segment boundaries, task runs,
    events, appearances) and at ``flight_samples`` evenly spaced instants inside each flight,
    positions interpolated along the fly segments; then the schedule's events and metrics.
    Time runs from 0 to ``schedule.outcome["end_time"]``. ``extra_events``: more events the
    schedule does not hold, as ``(t, kind, uav, task, text)`` (text may be None), e.g. a
    launcher's ``kill`` or the world node's ``uav_lost``.
    """
    if not isinstance(flight_samples, int) or flight_samples < 0:
        raise InputError("flight_samples", flight_samples, "an integer >= 0")
    if len(schedule.uavs) != instance.n or len(schedule.tasks) != instance.p:
        raise InputError("schedule", f"{len(schedule.uavs)} UAVs, {len(schedule.tasks)} tasks",
                         f"does not fit the instance ({instance.n} UAVs, {instance.p} tasks)")
    _rerun()
    end = float(schedule.outcome.get("end_time") or 0.0)
    times = {0.0, end}
    for tl in schedule.uavs:
        for s in tl.segments:
            times.update((float(s.start), float(s.end)))
            if s.kind == "fly" and s.end > s.start:
                times.update(float(s.start + (s.end - s.start) * k / (flight_samples + 1))
                             for k in range(1, flight_samples + 1))
    for tr in schedule.tasks:
        times.add(float(tr.appear))
        for r in tr.runs:
            times.update((float(r.start), float(r.end)))
    events_at: dict[float, list] = {}
    for e in schedule.events:
        times.add(float(e.t))
        events_at.setdefault(float(e.t), []).append(e)
    for k, x in enumerate(extra_events):
        if len(x) != 5 or x[1] not in EVENT_LEVELS or not isinstance(x[0], (int, float)) or not 0.0 <= x[0] <= end:
            raise InputError(f"extra_events[{k}]", x, f"(t, kind, uav, task, text) with 0 <= t <= {end:g} "
                             f"and kind one of {', '.join(EVENT_KINDS)}")
        times.add(float(x[0]))
        events_at.setdefault(float(x[0]), []).append(tuple(x))
    failed_at = {e.task: float(e.t) for e in schedule.events if e.kind == "task_failed" and e.task is not None}
    times = sorted(t for t in times if 0.0 <= t <= end)

    out = Path(path)
    with replacing(out, suffix=".rrd") as tmp_path:
        tmp = str(tmp_path)
        with MissionRecorder(tmp, recording_id=recording_id, app_id=app_id, role="world", flush_each=False,
                             batch_all=True) as rec:
            rec.log_instance(instance)
            starts = [[float(s.start) for s in tl.segments] for tl in schedule.uavs]
            for t in times:
                pos, states, targets = [], [], []
                for u, tl in enumerate(schedule.uavs):
                    p_u, s_u, j_u = _uav_at(tl.segments, starts[u], t, instance.uav_base[u])
                    pos.append(p_u)
                    states.append(s_u)
                    targets.append(j_u)
                tstates = [_task_at(tr, t, failed_at.get(tr.id)) for tr in schedule.tasks]
                rec.log_world(t, pos, states, targets, tstates)
                for e in events_at.get(t, ()):
                    if isinstance(e, tuple):
                        rec.log_event(*e)
                    else:
                        rec.log_event(e.t, e.kind, e.uav, e.task)
            rec.log_metrics(schedule.metrics)
    return out


def _uav_at(segments, starts: list[float], t: float, base) -> tuple[list[float], str, int]:
    """(position, state name, target) of a UAV timeline at ``t``; at a segment boundary the
    segment that begins there counts. After its last segment a UAV is at its ``base``, or in
    the state the episode's end (timeout, deadlock) caught it in."""
    k = bisect_right(starts, t) - 1
    if k < 0:  # pragma: no cover - timelines start at 0
        s = segments[0]
        return list(s.start_pos), "at_base", NO_TARGET
    s = segments[k]
    target = NO_TARGET if s.target is None else int(s.target)
    if s.kind == "failed":
        return list(s.start_pos), "failed", NO_TARGET
    if t < s.end:
        if s.kind == "fly":
            f = (t - s.start) / (s.end - s.start)
            a, b = np.asarray(s.start_pos), np.asarray(s.end_pos)
            return (a + (b - a) * f).tolist(), "flying", target
        return list(s.start_pos), _KIND_STATE[s.kind], target
    if k == len(segments) - 1 and s.kind in ("base", "fly") and np.allclose(s.end_pos, base, rtol=0, atol=1e-9):
        return list(s.end_pos), "at_base", NO_TARGET
    return list(s.end_pos), _KIND_STATE[s.kind], target


def _task_at(tr, t: float, failed_t: float | None) -> str:
    if tr.appear > 0 and t < tr.appear:
        return "hidden"
    for r in tr.runs:
        if r.start <= t < r.end:
            return "executing"
    done = tr.done_run
    if done is not None and t >= done.end:
        return "done"
    if failed_t is not None and t >= failed_t:
        return "failed"
    return "open"
