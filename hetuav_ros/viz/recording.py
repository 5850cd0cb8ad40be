"""Rerun recordings of missions: one recording per mission, shared by every process.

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

import math
import os
import re
import shutil
import subprocess
import uuid
from bisect import bisect_right
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Mapping, Sequence

import numpy as np

from ..core.atomic import replacing
from ..core.errors import InputError
from ..core.view import NO_TARGET, TASK_STATE_NAMES, UAV_STATE_NAMES

if TYPE_CHECKING:  # pragma: no cover
    from ..core.model import Instance
    from ..core.schedule import Event, Schedule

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
}
TYPE_COLOURS = (0x1F77B4FF, 0x9467BDFF, 0x8C564BFF, 0xE377C2FF, 0x17BECFFF, 0xBCBD22FF, 0x7F7F7FFF, 0x393B79FF)

EVENT_LEVELS = {
    # kind -> Rerun text-log level. The first six are the simulator's (schedule.Event.kind).
    "rollback": "WARN",
    "failure": "ERROR",
    "appear": "INFO",
    "interrupt": "WARN",
    "abandon": "INFO",
    "task_failed": "ERROR",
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


# ---- layout ---------------------------------------------------------------------------------
def blueprint(dim: int = 2):
    """The viewer layout, built in code: the plane (2D, or 3D when ``dim`` is 3) over the
    fleet/task counts on the left; UAV and task state lanes (the schedule view) over the
    event log, the UAVs' own decisions and the mission's instance and metrics on the right."""
    rr, rrb = _rerun()
    if dim == 3:
        plane = rrb.Spatial3DView(name="Plane", origin="world")
    else:
        plane = rrb.Spatial2DView(name="Plane", origin="world",
                                  visual_bounds=rrb.VisualBounds2D(x_range=[-0.05, 1.05], y_range=[-0.05, 1.05]))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                plane,
                rrb.TimeSeriesView(name="Fleet and tasks", origin="metrics"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.Tabs(
                    rrb.StateTimelineView(name="UAV states (schedule)", origin="schedule/uav"),
                    rrb.StateTimelineView(name="Task states", origin="schedule/task"),
                ),
                rrb.Tabs(
                    rrb.TextLogView(name="Events", origin="events"),
                    rrb.TextLogView(name="UAV decisions", origin="decision"),
                    rrb.BarChartView(name="Policy", origin="decision"),
                    rrb.TextDocumentView(name="Mission", origin="mission"),
                ),
                row_shares=[3, 2],
            ),
        ),
        rrb.TimePanel(timeline=TIMELINE),
        rrb.SelectionPanel(state="collapsed"),
    )


# ---- live recorder --------------------------------------------------------------------------
def _names(values, names: tuple[str, ...], what: str) -> list[str]:
    """State values as names: accepts the ints of core.view or the names themselves."""
    out = []
    for k, v in enumerate(values):
        if isinstance(v, str):
            if v not in names:
                raise InputError(f"{what}[{k}]", v, f"one of {names}")
            out.append(v)
        else:
            i = int(v)
            if not 0 <= i < len(names):
                raise InputError(f"{what}[{k}]", v, f"a state code in [0, {len(names)})")
            out.append(names[i])
    return out


class MissionRecorder:
    """Writes one process's part of a mission recording (headless ``.rrd``).

    ``role``: ``"world"`` (the world simulator: statics, world state, events, metrics, and the
    blueprint) or ``"uav_<u>"`` (UAV u's node: its decisions). Every process of a mission uses
    the same ``app_id`` and ``recording_id`` and its own ``path``; ``merge_recordings`` joins
    the parts. ``flush_each``: push every call to the file at once, so a process that is
    killed loses nothing it logged (about 0.1 ms a call); default on for UAV roles.
    ``batch_all``: hold everything in memory and write it in large chunks at ``close``
    (post hoc recordings: fewer, larger chunks, a smaller file; nothing reaches the file before).

    World state is logged by difference: ``log_world`` writes only what changed since its
    last call, so calling it at every event (and, for smooth motion, every so often in
    between) costs little.
    """

    def __init__(self, path: str | os.PathLike, *, recording_id: str | None = None, app_id: str = APP_ID,
                 role: str = "world", flush_each: bool | None = None, batch_all: bool = False):
        rr, _ = _rerun()
        self.rr = rr
        self.role = role
        self.uav_id = _check_role(role)
        self.app_id = app_id
        self.recording_id = str(recording_id) if recording_id is not None else new_recording_id()
        self.path = Path(path)
        self.flush_each = (self.uav_id is not None) if flush_each is None else bool(flush_each)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        batcher = rr.ChunkBatcherConfig(flush_tick=1e6, flush_num_bytes=2**30) if batch_all else None
        self.rec = rr.RecordingStream(app_id, recording_id=self.recording_id, batcher_config=batcher)
        self.rec.save(str(self.path))
        # Build (and drop) one of each archetype logged later: their converters import
        # pyarrow modules on first use, ~2 s on this machine, which must not happen in a
        # UAV's first decision of the mission (its loop would stall; docs/ROS.md).
        rr.TextLog("", level="DEBUG"), rr.AnyValues(kind="", action=0), rr.BarChart([0.0])
        self.instance: Instance | None = None
        self._closed = False
        self._rollbacks = 0
        self._uav_last: list[tuple | None] = []
        self._trail: list[list[tuple[float, ...]]] = []
        self._task_last: list[tuple | None] = []
        self._counts_last: dict[str, int] = {}
        self._pending: tuple | None = None  # the instant of log_world not yet written

    # -- lifecycle
    def __enter__(self) -> "MissionRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Flush and finish the file (writes its footer). Idempotent."""
        if not self._closed:
            self.flush()
            self._closed = True
            self.rec.disconnect()

    def _time(self, t: float) -> None:
        if self._closed:
            raise RecordingError(f"{self.path}: the recorder is closed")
        if not isinstance(t, (int, float, np.integer, np.floating)) or not math.isfinite(t) or t < 0:
            raise InputError("t", t, "simulation time must be a finite number >= 0")
        self.rec.set_time(TIMELINE, duration=float(t))

    def _done(self) -> None:
        if self.flush_each:
            self.rec.flush()

    # -- shapes of the plane, 2D or 3D
    def _points(self, pos, **kw):
        rr = self.rr
        return (rr.Points3D if self._dim == 3 else rr.Points2D)(pos, **kw)

    def _strips(self, strips, **kw):
        rr = self.rr
        return (rr.LineStrips3D if self._dim == 3 else rr.LineStrips2D)(strips, **kw)

    @property
    def _dim(self) -> int:
        return self.instance.dim if self.instance is not None else 2

    # -- world role
    def log_instance(self, instance: Instance) -> None:
        """Remember the instance; in the world role also log its statics once (bases, instance
        card, state-lane and series styles) and send the blueprint. A UAV role only keeps it
        (for action names), so the statics are not written twice."""
        rr = self.rr
        self.instance = instance
        n, p = instance.n, instance.p
        self._uav_last = [None] * n
        self._trail = [[] for _ in range(n)]
        self._task_last = [None] * p
        if self.role != "world":
            return
        self.rec.send_blueprint(blueprint(instance.dim), make_active=True, make_default=True)
        for i, ut in enumerate(instance.uav_types):
            label = f"base of type {i} (skills {''.join(map(str, ut.skills))}, {ut.count} UAVs)"
            colour = TYPE_COLOURS[i % len(TYPE_COLOURS)]
            if instance.dim == 3:
                box = rr.Boxes3D(centers=[ut.base], half_sizes=[[BASE_HALF_SIZE] * 3], colors=[colour], labels=[label])
            else:
                box = rr.Boxes2D(centers=[ut.base], half_sizes=[[BASE_HALF_SIZE] * 2], colors=[colour], labels=[label])
            self.rec.log(f"world/base/{i}", box, static=True)
        uav_cfg = rr.StateConfiguration(values=list(UAV_STATE_NAMES),
                                        colors=[UAV_STATE_COLOURS[s] for s in UAV_STATE_NAMES])
        for u in range(n):
            self.rec.log(f"schedule/uav/{u}", uav_cfg, static=True)
        task_cfg = rr.StateConfiguration(values=list(TASK_STATE_NAMES),
                                         colors=[TASK_STATE_COLOURS[s] for s in TASK_STATE_NAMES])
        for j in range(p):
            self.rec.log(f"schedule/task/{j}", task_cfg, static=True)
        for s in UAV_STATE_NAMES:
            self.rec.log(f"metrics/uavs/{s}", rr.SeriesLines(names=[f"UAVs {s}"], colors=[UAV_STATE_COLOURS[s]]),
                         static=True)
        for s in TASK_STATE_NAMES:
            self.rec.log(f"metrics/tasks/{s}", rr.SeriesLines(names=[f"tasks {s}"], colors=[TASK_STATE_COLOURS[s]]),
                         static=True)
        self.rec.log("metrics/rollbacks", rr.SeriesLines(names=["rollbacks (cumulative)"], colors=[0x000000FF]),
                     static=True)
        self.rec.log("mission/instance", rr.TextDocument(_instance_card(instance), media_type="text/markdown"),
                     rr.AnyValues(name=instance.name, n=n, p=p, m=instance.m, d=instance.d, dim=instance.dim,
                                  t_limit=float(instance.t_limit)),
                     static=True)
        self._done()

    def log_world(self, t: float, positions, uav_states, uav_targets=None, task_states=None,
                  coalitions: Mapping[int, Sequence[int]] | None = None) -> None:
        """The world at simulation time ``t``.

        ``positions`` (n, dim); ``uav_states`` (n,) codes of core.view (FLYING...) or names;
        ``uav_targets`` (n,) task id, or NO_TARGET (-1) for the base; ``task_states`` (p,)
        codes (HIDDEN...) or names; ``coalitions`` {task: UAVs pre-locked on or executing it},
        by default the UAVs (not failed) whose target is the task.

        Several calls at the same ``t`` (UAVs deciding one after another at one instant): the
        last one counts. The state of an instant is written when a call for another time
        comes, or at ``flush``/``log_metrics``/``close``; only what changed since the state
        written before is logged. A task going open -> executing or executing -> done adds a
        ``task_start`` / ``task_done`` event.
        """
        inst = self._need_instance("log_world")
        self._time(t)  # checks t
        n, p = inst.n, inst.p
        pos = np.asarray(positions, dtype=np.float64)
        if pos.shape != (n, inst.dim):
            raise InputError("positions", pos.shape, f"expected shape ({n}, {inst.dim})")
        states = _names(uav_states, UAV_STATE_NAMES, "uav_states")
        if len(states) != n:
            raise InputError("uav_states", len(states), f"expected {n} entries")
        targets = [NO_TARGET] * n if uav_targets is None else [int(x) for x in uav_targets]
        if len(targets) != n or any(not (x == NO_TARGET or 0 <= x < p) for x in targets):
            raise InputError("uav_targets", targets, f"{n} task ids in [0, {p}) or {NO_TARGET} (base)")
        tstates = None if task_states is None else _names(task_states, TASK_STATE_NAMES, "task_states")
        if tstates is not None and len(tstates) != p:
            raise InputError("task_states", len(tstates), f"expected {p} entries")
        if coalitions is None:
            members: dict[int, list[int]] = {}
            for u, j in enumerate(targets):
                if j != NO_TARGET and states[u] != "failed":
                    members.setdefault(j, []).append(u)
        else:
            members = {int(j): sorted(int(u) for u in us) for j, us in coalitions.items()}
        if self._pending is not None and self._pending[0] != float(t):
            self._write_world(*self._pending)
        self._pending = (float(t), pos.copy(), states, targets, tstates, members)

    def flush(self) -> None:
        """Write the pending instant of ``log_world`` and push everything to the file."""
        if self._pending is not None:
            self._write_world(*self._pending)
        self.rec.flush()

    def _write_world(self, t, pos, states, targets, tstates, members) -> None:
        inst = self.instance
        n, p = inst.n, inst.p
        self._pending = None
        self.rec.set_time(TIMELINE, duration=t)
        rec = self.rec
        for u in range(n):
            here = tuple(float(x) for x in pos[u])
            now = (here, states[u], targets[u])
            last = self._uav_last[u]
            if now == last:
                continue
            failed = states[u] == "failed"
            colour = UAV_STATE_COLOURS["failed"] if failed else TYPE_COLOURS[int(inst.uav_type[u]) % len(TYPE_COLOURS)]
            label = f"uav_{u}" + (" (failed)" if failed else "")
            rec.log(f"world/uav/{u}", self._points([here], radii=[UAV_RADIUS], colors=[colour], labels=[label]))
            if last is None or last[1] != states[u]:
                rec.log(f"schedule/uav/{u}", self.rr.StateChange(state=states[u]))
            # A path vertex wherever the UAV is not simply flying on towards the same target.
            trail = self._trail[u]
            moving_on = last is not None and states[u] == "flying" and last[1] == "flying" and last[2] == targets[u]
            if not moving_on and (not trail or trail[-1] != here):
                trail.append(here)
                if len(trail) >= 2:
                    half_alpha = (colour & 0xFFFFFF00) | 0x80
                    rec.log(f"world/uav/{u}/path", self._strips([trail], radii=[PATH_RADIUS], colors=[half_alpha]))
            self._uav_last[u] = now

        for j in range(p):
            state = tstates[j] if tstates is not None else (self._task_last[j] or ("open", ()))[0]
            coalition = tuple(members.get(j, ()))
            strip_ends = tuple(tuple(float(x) for x in pos[u]) for u in coalition)
            now = (state, coalition, strip_ends)
            last = self._task_last[j]
            if now == last:
                continue
            where = tuple(float(x) for x in inst.task_pos[j])
            if last is None or last[0] != state:
                req = "".join(map(str, inst.task_req[j]))
                rec.log(f"world/task/{j}", self._points([where], radii=[TASK_RADIUS],
                                                        colors=[TASK_STATE_COLOURS[state]],
                                                        labels=[f"t{j} [{req}] {state}"]))
                rec.log(f"schedule/task/{j}", self.rr.StateChange(state=state))
                if last is not None and last[0] == "open" and state == "executing":
                    self._event("task_start", None, j, f"task {j} started: coalition {_uav_list(coalition)}")
                elif last is not None and last[0] == "executing" and state == "done":
                    self._event("task_done", None, j, f"task {j} done by {_uav_list(last[1] or coalition)}")
            if last is None or last[1:] != now[1:]:
                colour = TASK_STATE_COLOURS[state if state in ("open", "executing") else "open"]
                rec.log(f"world/task/{j}/coalition",
                        self._strips([[e, where] for e in strip_ends], radii=[COALITION_RADIUS], colors=[colour]))
            self._task_last[j] = now

        counts = Counter(states)
        series = {f"uavs/{s}": counts.get(s, 0) for s in UAV_STATE_NAMES}
        if tstates is not None:
            tc = Counter(tstates)
            series.update({f"tasks/{s}": tc.get(s, 0) for s in TASK_STATE_NAMES})
        for key, value in series.items():
            if self._counts_last.get(key) != value:
                rec.log(f"metrics/{key}", self.rr.Scalars(float(value)))
                self._counts_last[key] = value
        if "rollbacks" not in self._counts_last:
            rec.log("metrics/rollbacks", self.rr.Scalars(0.0))
            self._counts_last["rollbacks"] = 0
        self._done()

    def log_world_from_simulator(self, sim) -> None:
        """``log_world`` from a core ``Simulator``'s live state at its current time."""
        self.log_world(sim.t, sim.positions(), sim.state, sim.target, sim.task_status)

    def log_event(self, t: float, kind: str, uav: int | None = None, task: int | None = None,
                  text: str | None = None) -> None:
        """A world event (``EVENT_KINDS``) at ``t`` in the ``events`` log; ``text`` defaults to a
        sentence made from kind, uav and task. Rollbacks also count on ``metrics/rollbacks``."""
        if kind not in EVENT_LEVELS:
            raise InputError("event kind", kind, f"one of {', '.join(EVENT_KINDS)}")
        self._time(t)
        self._event(kind, uav, task, text)
        self._done()

    def log_events(self, events: Iterable[Event]) -> None:
        """``log_event`` for each of the simulator's ``schedule.Event`` records."""
        for e in events:
            self.log_event(e.t, e.kind, e.uav, e.task)

    def _event(self, kind: str, uav: int | None, task: int | None, text: str | None) -> None:
        rr = self.rr
        text = text or _event_text(kind, uav, task)
        self.rec.log("events", rr.TextLog(text, level=EVENT_LEVELS[kind]),
                     rr.AnyValues(kind=kind, uav=NONE_ID if uav is None else int(uav),
                                  task=NONE_ID if task is None else int(task)))
        if kind == "rollback":
            self._rollbacks += 1
            self.rec.log("metrics/rollbacks", rr.Scalars(float(self._rollbacks)))
            self._counts_last["rollbacks"] = self._rollbacks

    def log_metrics(self, metrics: Mapping[str, Any]) -> None:
        """The mission's final metrics (static: shown whatever the time cursor)."""
        rr = self.rr
        if self._closed:
            raise RecordingError(f"{self.path}: the recorder is closed")
        if self._pending is not None:
            self._write_world(*self._pending)
        rows = "\n".join(f"| `{k}` | {_fmt(v)} |" for k, v in metrics.items())
        doc = f"# Metrics\n\n| metric | value |\n|---|---|\n{rows}\n"
        values = {k: (float(v) if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
                      else str(v)) for k, v in metrics.items() if v is not None}
        self.rec.log("mission/metrics", rr.TextDocument(doc, media_type="text/markdown"),
                     rr.AnyValues(**values), static=True)
        self._done()

    # -- UAV role
    def log_decision(self, t: float, action: int, *, uav: int | None = None, mask=None, probabilities=None,
                     text: str | None = None) -> None:
        """UAV ``uav``'s decision at ``t`` (action 0 = base, k = task k-1) in ``decision/uav/<u>``;
        with ``probabilities`` ((p+1,), the policy's distribution) also a bar chart."""
        rr = self.rr
        u = self._uav(uav)
        self._time(t)
        action = int(action)
        what = "return to base" if action == 0 else f"task {action - 1}"
        extra = []
        legal: list[int] = []
        if mask is not None:
            legal = [int(k) for k in np.flatnonzero(np.asarray(mask, dtype=bool))]
            extra.append(f"{len(legal)} legal")
        if probabilities is not None:
            prob = np.asarray(probabilities, dtype=np.float64)
            if prob.ndim != 1 or not 0 <= action < prob.shape[0] or not np.all(np.isfinite(prob)):
                raise InputError("probabilities", prob.shape, "a finite (p+1,) vector that includes the action")
            extra.append(f"p={prob[action]:.3f}")
            self.rec.log(f"decision/uav/{u}/probabilities", rr.BarChart(prob))
        line = text or f"uav_{u} chose {what}" + (f" ({', '.join(extra)})" if extra else "")
        self.rec.log(f"decision/uav/{u}", rr.TextLog(line, level="DEBUG"),
                     rr.AnyValues(kind="decision", action=action, legal=legal or [NONE_ID]))
        self._done()

    def log_rollback(self, t: float, task: int, *, uav: int | None = None, text: str | None = None) -> None:
        """UAV ``uav``'s own CCT countdown expired for ``task`` (its node's view, in
        ``decision/uav/<u>``; the world logs the rollback it learns of with ``log_event``)."""
        rr = self.rr
        u = self._uav(uav)
        self._time(t)
        line = text or f"uav_{u}: countdown for task {task} expired: rolled back"
        self.rec.log(f"decision/uav/{u}", rr.TextLog(line, level="WARN"),
                     rr.AnyValues(kind="rollback", action=NONE_ID, legal=[NONE_ID], task=int(task)))
        self._done()

    def _uav(self, uav: int | None) -> int:
        u = self.uav_id if uav is None else int(uav)
        if u is None:
            raise InputError("uav", uav, "needed in the world role (a UAV role defaults to its own id)")
        return u

    def _need_instance(self, what: str) -> Instance:
        if self.instance is None:
            raise RecordingError(f"{self.path}: call log_instance(instance) before {what}")
        return self.instance


def _uav_list(uavs: Sequence[int]) -> str:
    return ", ".join(f"uav_{u}" for u in uavs) or "(none)"


def _event_text(kind: str, uav: int | None, task: int | None) -> str:
    who = f"uav_{uav}" if uav is not None else "?"
    tj = f"task {task}" if task is not None else "its task"
    return {
        "rollback": f"{who}: CCT countdown for {tj} expired before it started: rolled back",
        "failure": f"{who} failed" + (f" while executing task {task}" if task is not None else ""),
        "appear": f"{tj} appeared",
        "interrupt": f"{tj} interrupted: {who} failed and the rest no longer cover it",
        "abandon": f"{who} released its place at {tj} (not needed any more)",
        "task_failed": f"{tj} failed: the surviving fleet cannot cover it",
        "task_start": f"{tj} started",
        "task_done": f"{tj} done",
        "kill": f"{who} killed",
        "uav_lost": f"{who} lost (its node stopped answering)",
        "note": "note",
    }[kind]


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _instance_card(inst: Instance) -> str:
    lines = [f"# {inst.name or 'instance'}", "",
             f"{inst.n} UAVs of {inst.m} types, {inst.p} tasks, {inst.d} skills, {inst.dim}D, "
             f"t_limit {inst.t_limit:g}", "", "| type | skills | count | speed | base |", "|---|---|---|---|---|"]
    for i, t in enumerate(inst.uav_types):
        lines.append(f"| {i} | {''.join(map(str, t.skills))} | {t.count} | {t.speed:g} | "
                     f"({', '.join(f'{x:.3f}' for x in t.base)}) |")
    return "\n".join(lines) + "\n"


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


# ---- files: merge, verify -----------------------------------------------------------------------
def rerun_cli() -> str:
    """Path of the ``rerun`` command-line tool: $RERUN_CLI_PATH, the one shipped in the
    rerun-sdk wheel, or ``rerun`` on PATH."""
    env = os.environ.get("RERUN_CLI_PATH")
    if env:
        return env
    import importlib.util
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        exe = Path(spec.origin).with_name("rerun")
        if exe.exists():
            return str(exe)
    found = shutil.which("rerun")
    if found:
        return found
    raise RecordingError(f"no rerun command-line tool found: pip install -r {VIZ_REQUIREMENTS}")


def _cli(args: list[str], what: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    proc = subprocess.run([rerun_cli(), *args], capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()
        detail = "; ".join(line for line in tail[-3:] if line.strip())
        raise RecordingError(f"{what}: rerun {' '.join(args[:2])} exited {proc.returncode}: {detail}")
    return proc


def _stores(path: Path) -> tuple[list, list]:
    """(recording stores, blueprint stores) of an .rrd file (also one without a footer)."""
    import warnings

    from rerun.chunk import RrdReader
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer": a part whose process was killed; merging fixes it
        try:
            reader = RrdReader(path)
            return reader.recordings(), reader.blueprints()
        except Exception as e:  # the bindings raise several types for unreadable files
            raise RecordingError(f"{path}: not a readable .rrd file: {e}") from None


def merge_recordings(paths: Sequence[str | os.PathLike], out: str | os.PathLike, *, delete_parts: bool = True) -> Path:
    """Merge the parts of one recording (same application id and recording id) into ``out``
    with ``rerun rrd merge``, verify the result, and only then delete the parts (and their
    folder when it is left empty). A part whose process was killed (no footer, even a last
    message cut short, or an empty file) merges: what reached the file is kept.
    On any failure ``out`` is not written and the parts stay."""
    _rerun()
    parts = [Path(p) for p in paths]
    if not parts:
        raise InputError("paths", [], "at least one part to merge")
    out = Path(out)
    for p in parts:
        if not p.is_file():
            raise InputError("part", str(p), "no such file")
        if p.resolve() == out.resolve():
            raise InputError("out", str(out), "is also one of the parts")
    with replacing(out, suffix=".rrd") as tmp_path:
        tmp = str(tmp_path)
        _cli(["rrd", "merge", *map(str, parts), "-o", tmp], f"merging {len(parts)} parts into {out}")
        _cli(["rrd", "verify", tmp], f"verifying the merged {out}")
        recs, _ = _stores(Path(tmp))
        if len(recs) != 1:
            found = sorted((r.application_id, r.recording_id) for r in recs)
            raise RecordingError(f"parts {', '.join(map(str, parts))} belong to {len(recs)} different recordings "
                                 f"(application id, recording id): {found}; give every process the same ids")
    if delete_parts:
        for p in parts:
            p.unlink()
        for folder in {p.parent for p in parts}:
            if folder.name.endswith(".parts") and not any(folder.iterdir()):
                folder.rmdir()
    return out


def _seconds(column) -> list[float]:
    import pyarrow as pa
    return [None if x is None else x / 1e9 for x in column.cast(pa.int64()).to_pylist()]


def verify_recording(path: str | os.PathLike) -> dict[str, Any]:
    """Check a recording with ``rerun rrd verify`` and summarise it with the Python reader.

    Returns ``path``, ``size_bytes``, ``application_id``, ``recording_id``, ``blueprints``
    (count), ``entity_paths`` (sorted, no leading slash), ``uavs`` / ``tasks`` (ids seen under
    world/uav, world/task), ``n_uavs``, ``n_tasks``, ``time_range`` ((first, last) sim_time in
    time units, None if nothing is timed), ``events`` (count), ``events_by_kind``, ``event_list``
    ([(t, kind, uav, task)] in time order), ``uav_states`` / ``task_states`` ({id: [(t, state)]},
    the state lanes), ``decisions`` ({uav: count}), ``instance`` and ``metrics`` (the static values).
    Raises ``RecordingError`` when the file does not verify or holds other than one recording.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("recording", str(p), "no such file")
    _rerun()
    _cli(["rrd", "verify", str(p)], f"{p}")
    recs, bps = _stores(p)
    if len(recs) != 1:
        raise RecordingError(f"{p}: holds {len(recs)} recordings; a mission recording holds exactly one")
    from rerun.chunk import RrdReader

    entities: set[str] = set()
    t_min, t_max = math.inf, -math.inf
    rows: dict[str, list[tuple]] = {}  # entity -> [(t, row id, record)]
    statics: dict[str, dict[str, Any]] = {}
    for chunk in RrdReader(p).stream(store=recs[0]):
        ent = chunk.entity_path.lstrip("/")
        if ent.startswith("__"):
            continue
        entities.add(ent)
        batch = chunk.to_record_batch()
        cols = batch.schema.names
        if chunk.is_static:
            if ent in ("mission/instance", "mission/metrics"):
                d = statics.setdefault(ent, {})
                for c in cols:
                    if ":" not in c and c != "rerun.controls.RowId":
                        v = batch.column(c).to_pylist()[-1]
                        d[c] = v[0] if isinstance(v, list) and len(v) == 1 else v
            continue
        if TIMELINE not in cols:
            continue
        ts = _seconds(batch.column(TIMELINE))
        valid = [t for t in ts if t is not None]
        if valid:
            t_min, t_max = min(t_min, min(valid)), max(t_max, max(valid))
        if ent == "events" or ent.startswith("schedule/") or re.fullmatch(r"decision/uav/\d+", ent):
            ids = batch.column("rerun.controls.RowId").to_pylist()
            data = {c: batch.column(c).to_pylist() for c in cols
                    if c in ("StateChange:state", "kind", "uav", "task", "action")}
            for i, t in enumerate(ts):
                rec = {c: (v[i][0] if isinstance(v[i], list) and v[i] else None) for c, v in data.items()}
                if any(v is not None for v in rec.values()):
                    rows.setdefault(ent, []).append((t, ids[i], rec))
    for v in rows.values():
        v.sort(key=lambda r: (r[0], r[1]))

    def ids_under(prefix: str) -> list[int]:
        return sorted({int(m.group(1)) for e in entities if (m := re.fullmatch(prefix + r"/(\d+)", e))})

    def lanes(prefix: str) -> dict[int, list[tuple[float, str]]]:
        out = {}
        for e, rs in rows.items():
            m = re.fullmatch(prefix + r"/(\d+)", e)
            if m:
                out[int(m.group(1))] = [(t, r["StateChange:state"]) for t, _, r in rs if r.get("StateChange:state")]
        return dict(sorted(out.items()))

    def opt(x):
        return None if x is None or x == NONE_ID else int(x)

    events = [(t, r["kind"], opt(r.get("uav")), opt(r.get("task")))
              for t, _, r in rows.get("events", []) if r.get("kind")]
    uavs, tasks = ids_under("world/uav"), ids_under("world/task")
    return {
        "path": str(p),
        "size_bytes": p.stat().st_size,
        "application_id": recs[0].application_id,
        "recording_id": recs[0].recording_id,
        "blueprints": len(bps),
        "entity_paths": sorted(entities),
        "uavs": uavs,
        "n_uavs": len(uavs),
        "tasks": tasks,
        "n_tasks": len(tasks),
        "time_range": None if t_min > t_max else (t_min, t_max),
        "events": len(events),
        "events_by_kind": dict(Counter(k for _, k, _, _ in events)),
        "event_list": events,
        "uav_states": lanes("schedule/uav"),
        "task_states": lanes("schedule/task"),
        "decisions": {int(e.rsplit("/", 1)[1]): sum(1 for _, _, r in rs if r.get("kind") == "decision")
                      for e, rs in sorted(rows.items()) if e.startswith("decision/uav/")},
        "instance": statics.get("mission/instance", {}),
        "metrics": statics.get("mission/metrics", {}),
    }
