"""The one schedule type every planner returns (through the simulator) and the validator checks.

A schedule records, per UAV, a contiguous timeline of segments from t = 0 to the UAV's
end (back at base for good, or failed), and per task its start, end and coalition.

Segment kinds (``Segment.kind``):
- ``fly``: from ``start_pos`` to ``end_pos``; ``target`` is the task id flown to, or None
  for the base. A flight cut short (CCT rollback mid-flight, task no longer needing the
  UAV, failure) ends at the point reached; its duration is still distance / speed.
- ``wait``: at ``start_pos`` (= ``end_pos``), task ``target``, for the coalition.
- ``execute``: at the task, task ``target``.
- ``base``: idle at the UAV's own base (between returns and later departures).
- ``failed``: the UAV failed at ``start_pos``; it is the last segment and has zero length.

What the perturbation drew (``perturbation``: speeds, durations, failure and appearance
times, a pure function of its seed and levels) is kept apart from what was injected from
outside (``injected``: kills by a launcher), so the validator can re-derive the draws.

File format: JSON, ``{"format": "hetuav.schedule", "version": 1, ...}``; the schema is
``msg_schemas/schedule.schema.json``.
"""

from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .atomic import write_text_atomic
from .errors import ScheduleError
from .files import read_json
from .model import Instance, Task

SCHEDULE_FORMAT = "hetuav.schedule"
SCHEDULE_VERSION = 1
SEGMENT_KINDS = ("fly", "wait", "execute", "base", "failed")
TASK_STATUSES = ("done", "failed", "open", "cancelled")


@dataclass
class Segment:
    kind: str
    start: float
    end: float
    start_pos: list[float]
    end_pos: list[float]
    target: int | None = None


@dataclass
class TaskRun:
    """One execution of a task by a coalition. ``interrupted`` when a member failed mid-way."""

    start: float
    end: float
    coalition: list[int]
    interrupted: bool = False


@dataclass
class TaskRecord:
    id: int
    status: str  # done | failed | open | cancelled
    appear: float = 0.0
    runs: list[TaskRun] = field(default_factory=list)

    @property
    def done_run(self) -> TaskRun | None:
        """The run that completed the task, if any."""
        for r in self.runs:
            if not r.interrupted:
                return r
        return None


@dataclass
class UavTimeline:
    id: int
    type: int
    speed: float  # the actual speed it flew at (perturbed or nominal)
    segments: list[Segment] = field(default_factory=list)


@dataclass
class Event:
    """A notable event: ``rollback`` (CCT timeout), ``failure``, ``appear``, ``interrupt``, ``abandon``
    (pre-locked UAV no longer needed), ``task_failed`` (no surviving coalition can cover it)."""

    t: float
    kind: str
    uav: int | None = None
    task: int | None = None


@dataclass
class Schedule:
    instance_name: str
    instance_digest: str
    planner: dict[str, Any]
    sim: dict[str, Any]
    perturbation: dict[str, Any]
    uavs: list[UavTimeline]
    tasks: list[TaskRecord]
    events: list[Event]
    outcome: dict[str, Any]  # end_time, timeout, deadlock, decisions, rollbacks
    metrics: dict[str, Any] = field(default_factory=dict)
    injected: dict[str, Any] = field(default_factory=lambda: {"failures": []})
    """Events injected from outside the perturbation's draws, kept apart from them so the
    validator can re-derive the draws from the seed: ``failures``, [{"uav": u, "t": t}] (a
    launcher's kill, a failure given to the simulator), each the UAV's failure time when it
    is earlier than its drawn one (``perturbation.failure_time[u]`` = the earlier of the two)."""
    requested: list[dict[str, Any]] = field(default_factory=list)
    """Tasks requested at run time, in the order applied (``simulator.TaskRequest.to_dict``:
    task id, request id, time applied, position, requirement, nominal duration, cancelled
    time or None). Their task ids follow the instance's; the validator appends them to it
    (``instance_with_requests``). Written only when there are some."""

    def instance_with_requests(self, instance: Instance) -> Instance:
        """``instance`` with the requested tasks appended (the task table the mission ran on)."""
        if not self.requested:
            return instance
        return instance.with_tasks([Task(tuple(r["position"]), tuple(r["requirement"]), float(r["duration"]))
                                    for r in self.requested])

    # ---- serialisation ----------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if not d["requested"]:
            del d["requested"]
        return {"format": SCHEDULE_FORMAT, "version": SCHEDULE_VERSION, **_clean(d)}

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "<schedule>") -> "Schedule":
        if not isinstance(d, dict):
            raise ScheduleError("$", type(d).__name__, "a schedule is a JSON object", source)
        if d.get("format") != SCHEDULE_FORMAT:
            raise ScheduleError("format", d.get("format"), f"expected {SCHEDULE_FORMAT!r}", source)
        if d.get("version") != SCHEDULE_VERSION:
            raise ScheduleError("version", d.get("version"), f"only version {SCHEDULE_VERSION} is known", source)
        _check_against_schema(d, source)
        try:
            uavs = [
                UavTimeline(
                    id=u["id"], type=u["type"], speed=u["speed"],
                    segments=[Segment(**s) for s in u["segments"]],
                )
                for u in d["uavs"]
            ]
            tasks = [
                TaskRecord(id=t["id"], status=t["status"], appear=t.get("appear", 0.0),
                           runs=[TaskRun(**r) for r in t["runs"]])
                for t in d["tasks"]
            ]
            events = [Event(**e) for e in d["events"]]
            sched = cls(
                instance_name=d["instance_name"], instance_digest=d["instance_digest"],
                planner=d["planner"], sim=d["sim"], perturbation=d["perturbation"],
                uavs=uavs, tasks=tasks, events=events, outcome=d["outcome"],
                metrics=d.get("metrics", {}), injected=d.get("injected", {"failures": []}),
                requested=list(d.get("requested", [])),
            )
        except KeyError as e:
            raise ScheduleError(str(e.args[0]), None, "required field missing", source) from None
        except TypeError as e:
            raise ScheduleError("$", None, f"unexpected structure: {e}", source) from None
        for u in sched.uavs:
            for k, s in enumerate(u.segments):
                if s.kind not in SEGMENT_KINDS:
                    raise ScheduleError(f"uavs[{u.id}].segments[{k}].kind", s.kind, f"one of {SEGMENT_KINDS}", source)
        for t in sched.tasks:
            if t.status not in TASK_STATUSES:
                raise ScheduleError(f"tasks[{t.id}].status", t.status, f"one of {TASK_STATUSES}", source)
        return sched

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, allow_nan=False)

    def save(self, path: str | os.PathLike) -> None:
        """Write atomically: a failure leaves no half-written file."""
        write_atomic(path, self.to_json())


SCHEMA_PATH = Path(__file__).resolve().parents[2] / "msg_schemas" / "schedule.schema.json"


@functools.lru_cache(maxsize=1)
def _schema_validator():
    import jsonschema
    return jsonschema.Draft202012Validator(json.loads(SCHEMA_PATH.read_text()))


def _check_against_schema(d: dict[str, Any], source: str) -> None:
    """Structure and types from msg_schemas/schedule.schema.json; the first error names its path."""
    err = next(iter(sorted(_schema_validator().iter_errors(d), key=lambda e: list(e.absolute_path))), None)
    if err is not None:
        where = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err.absolute_path).lstrip(".") or "$"
        raise ScheduleError(where, err.instance if not isinstance(err.instance, (dict, list)) else type(err.instance).__name__,
                            err.message if len(err.message) < 160 else err.message[:157] + "...", source)


def load_schedule(path: str | os.PathLike) -> Schedule:
    p = Path(path)
    return Schedule.from_dict(read_json(p, "schedule", error=ScheduleError), str(p))


def _clean(x: Any) -> Any:
    """JSON-safe copy: numpy scalars to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` and a final newline to ``path``, all or nothing (``core.atomic``)."""
    write_text_atomic(path, text + "\n")
