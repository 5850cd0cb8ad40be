"""The live recorder: ``MissionRecorder`` (one process's part of a mission recording) and
the viewer's layout (``blueprint``)."""

from __future__ import annotations

import math
import os
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Mapping, Sequence

import numpy as np

from ...core.errors import InputError
from ...core.view import NO_TARGET, TASK_STATE_NAMES, UAV_STATE_NAMES
from .common import (APP_ID, BASE_HALF_SIZE, COALITION_RADIUS, EVENT_KINDS, EVENT_LEVELS, NONE_ID, PATH_RADIUS, TASK_RADIUS,
                     TASK_STATE_COLOURS, TIMELINE, TYPE_COLOURS, UAV_RADIUS, UAV_STATE_COLOURS, RecordingError, _check_role,
                     _rerun, new_recording_id)

if TYPE_CHECKING:  # pragma: no cover
    from ...core.model import Instance
    from ...core.schedule import Event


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
        if self.instance is not None and sim.inst.p > self.instance.p:
            self.grow(sim.inst)
        self.log_world(sim.t, sim.positions(), sim.state, sim.target, sim.task_status)

    def grow(self, instance: Instance) -> None:
        """Tasks were requested at run time (``instance`` extends the logged one): their state
        lanes join the recording; each task appears in the world view when its state is
        first logged (its request time)."""
        if not instance.extends(self._need_instance("grow")):
            raise InputError("instance", instance.name, "not the recorded instance with tasks appended")
        old = self.instance.p
        self.instance = instance
        self._task_last.extend([None] * (instance.p - old))
        if self.role != "world":
            return
        task_cfg = self.rr.StateConfiguration(values=list(TASK_STATE_NAMES),
                                              colors=[TASK_STATE_COLOURS[s] for s in TASK_STATE_NAMES])
        for j in range(old, instance.p):
            self.rec.log(f"schedule/task/{j}", task_cfg, static=True)
        self._done()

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
        "cancel": f"{tj} cancelled",
        "request": f"{tj} requested",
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
