"""The one feasibility check for a finished schedule, whoever produced it.

``validate_schedule`` re-derives every rule of the world from the instance and the
schedule's own perturbation record, trusting none of the schedule's labels (statuses,
stored metrics) or the simulator's bookkeeping. Each problem is one line naming the UAV
(``uav_<u>``) or task (``task <j>``) concerned. ``check_schedule`` raises on problems.

Rules checked (see ``hetuav_ros/core/schedule.py`` for the format):
- sizes and ids match the instance (and its digest, when ``instance_io`` provides one);
- perturbation: one actual speed / duration / failure time / appearance time per UAV or
  task, nominal speeds and durations when ``param_variation == 0``;
- per UAV: known segment kinds, finite times, no negative durations, starts at its base at
  t = 0, contiguous in time and position, flights take distance / actual speed along the
  straight line to their destination, waits and executes at their task, base idling at
  its own base, a ``failed`` segment only as the zero-length last segment at that UAV's
  failure time, ends at its base unless it failed or the episode timed out / deadlocked;
- per task: every run's coalition executes it for exactly the run's interval, covers the
  requirement, a completing run lasts the actual duration, an interrupted run ends at a
  member's failure with the survivors no longer covering, runs never overlap, at most one
  completing run and none after it, no run (and no flight towards it) before it appears,
  status ``done`` iff it has a completing run; every execute segment belongs to a run;
- outcome consistent with the timelines and events; stored metrics equal ``compute_metrics``;
- the perturbation's draws: ``uav_speed``, ``task_duration``, ``failure_time`` and
  ``appear_time`` are what ``simulator.draw_perturbation`` draws from ``perturbation.seed``
  and its levels, a failure time earlier than the drawn one only where ``injected.failures``
  declares it (a kill from outside);
- CCT (``sim``): with ``sim.cct`` false there is no rollback event; with it on, each
  rollback is of a task its UAV is flying to or waiting at then, and comes ``cct_min`` or
  more after that approach began. Where the UAV's timeline ends its flight to / wait at the
  task at the rollback (as the simulator records every rollback), the pre-lock is read from
  it (the start of that flight, or of the wait when the UAV was already there) and the
  rollback time must be the pre-lock time plus ``cct_countdown`` from the UAV's position
  then, with the t_hist of that time re-derived from the task runs and the waits before
  them (a gathering is the stretch of time some UAV waits at the task before its start).
  Not checked: that a UAV which waited past its countdown did roll back (a commit's
  pre-lock time is not recorded), and a rollback whose release the timeline does not show
  is checked only against the bounds above. At an instant where a gathering's waits touch
  (one wait ends as another begins) or a task starts as the UAV pre-locks, either reading
  of t_hist is accepted.

Two conventions of the simulator are accepted as valid:
- a member that fails mid-run while the others still cover the requirement leaves the
  coalition: its execute segment runs from the run's start to its failure, and the run
  lists only the members left;
- in a timeout or deadlock episode a run still going at ``outcome.end_time`` is recorded
  as interrupted there, with no failure.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from .errors import HetuavError
from .instance_io import instance_digest
from .config import Perturbation, SimConfig
from .metrics import METRIC_KEYS, compute_metrics
from .model import Instance
from .rules import cct_countdown
from .schedule import SEGMENT_KINDS, TASK_STATUSES, Schedule, Segment
from .simulator import draw_perturbation, requested_duration

MAX_LISTED = 10
"""How many problems ``ScheduleInvalid`` spells out in its message."""


class ScheduleInvalid(HetuavError):
    """A schedule breaks the rules of the world. ``problems`` lists every one found."""

    def __init__(self, problems: Sequence[str], source: str | None = None):
        self.problems = list(problems)
        self.source = source
        head = f"{source}: " if source else ""
        shown = "; ".join(self.problems[:MAX_LISTED])
        more = len(self.problems) - MAX_LISTED
        tail = f"; and {more} more" if more > 0 else ""
        super().__init__(f"{head}schedule invalid ({len(self.problems)} problems): {shown}{tail}")


def check_schedule(instance: Instance, schedule: Schedule, source: str | None = None) -> None:
    """Raise ``ScheduleInvalid`` if ``validate_schedule`` finds any problem."""
    problems = validate_schedule(instance, schedule)
    if problems:
        raise ScheduleInvalid(problems, source)


def validate_schedule(instance: Instance, schedule: Schedule, tol: float = 1e-6, check_metrics: bool = True) -> list[str]:
    """Every rule the schedule breaks, one line each; empty when valid.

    Times and positions compare with tolerance ``tol`` (relative above magnitude 1).
    ``check_metrics=False`` skips the comparison with the stored metrics.
    """
    return _Validator(instance, schedule, tol).run(check_metrics)


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return f"{x:.6g}"
    if isinstance(x, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(float(v) if isinstance(v, (float, np.floating)) else v) for v in x) + "]"
    return repr(x)


def _is_index(x: Any, size: int) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool) and 0 <= x < size


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and math.isfinite(x)


class _Validator:
    def __init__(self, instance: Instance, schedule: Schedule, tol: float):
        self.base_inst = instance
        self.s = schedule
        self.problems: list[str] = []
        self.inst = self.requested_instance(instance)
        self.tol = tol
        # Executes seen on timelines: (uav, segment index, segment); matched against runs.
        self.executes: list[tuple[int, int, Segment]] = []
        self.claimed: set[tuple[int, int]] = set()
        self.broken: set[int] = set()  # UAVs whose timeline is too malformed to read further
        self.runs_seen: dict[int, list[tuple[float, float, list[int]]]] = {}  # task -> (start, end, coalition)

    # ---- helpers ----------------------------------------------------------------------
    def bad(self, msg: str) -> None:
        self.problems.append(msg)

    def close(self, a: float, b: float) -> bool:
        return abs(a - b) <= self.tol * max(1.0, abs(a), abs(b))

    def same_pos(self, a: Any, b: Any) -> bool:
        return float(np.linalg.norm(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))) <= self.tol

    # ---- top level ---------------------------------------------------------------------
    def run(self, check_metrics: bool) -> list[str]:
        inst = self.inst
        self.check_identity()
        self.read_perturbation()
        self.read_injected()
        self.check_draws()
        self.read_outcome()
        shape_ok = self.check_shapes()
        if not shape_ok:
            return self.problems
        for u in range(inst.n):
            self.check_uav(u)
        for j in range(inst.p):
            self.check_task(j)
        for u, k, seg in self.executes:
            if (u, k) not in self.claimed and not self.dropped_out(u, k, seg):
                self.bad(f"{self.seg_name(u, k, seg)}: executes task {seg.target} but is part of no run of task {seg.target}")
        self.check_events()
        self.check_cct()
        if check_metrics:
            self.check_metrics()
        return self.problems

    def requested_instance(self, instance: Instance) -> Instance:
        """The task table the mission ran on: ``instance`` and the requested tasks, in order
        (``Schedule.requested``); the instance alone when they are unreadable (reported)."""
        req = self.s.requested if isinstance(self.s.requested, list) else None
        if req is None:
            self.bad(f"requested = {self.s.requested!r} is not a list")
            return instance
        for k, r in enumerate(req):
            if not isinstance(r, dict) or r.get("task") != instance.p + k:
                got = r.get("task") if isinstance(r, dict) else r
                self.bad(f"requested[{k}]: task {got!r}, expected {instance.p + k} (requested tasks follow the "
                         f"instance's, in order)")
                return instance
        try:
            return self.s.instance_with_requests(instance)
        except (HetuavError, KeyError, TypeError, ValueError) as e:
            self.bad(f"requested: not tasks of this instance ({e})")
            return instance

    def check_identity(self) -> None:
        want = instance_digest(self.base_inst)
        if self.s.instance_digest != want:
            self.bad(f"instance_digest {self.s.instance_digest!r} is not the instance's {want!r}")

    def check_shapes(self) -> bool:
        inst, s = self.inst, self.s
        ok = True
        if len(s.uavs) != inst.n:
            self.bad(f"schedule has {len(s.uavs)} UAV timelines, the instance has n = {inst.n} UAVs")
            ok = False
        if len(s.tasks) != inst.p:
            self.bad(f"schedule has {len(s.tasks)} task records, the instance has p = {inst.p} tasks")
            ok = False
        if not ok:
            return False
        for u, tl in enumerate(s.uavs):
            if tl.id != u:
                self.bad(f"uavs[{u}] has id {tl.id!r}, expected {u}")
                ok = False
            if tl.type != int(inst.uav_type[u]):
                self.bad(f"uav_{u}: type {tl.type!r} but the instance makes it type {int(inst.uav_type[u])}")
            if not _finite(tl.speed) or tl.speed <= 0:
                self.bad(f"uav_{u}: speed {tl.speed!r} is not a finite number > 0")
                ok = False
            elif not self.close(float(tl.speed), self.speed[u]):
                self.bad(f"uav_{u}: timeline speed {_fmt(float(tl.speed))} differs from perturbation.uav_speed {_fmt(self.speed[u])}")
        for j, rec in enumerate(s.tasks):
            if rec.id != j:
                self.bad(f"tasks[{j}] has id {rec.id!r}, expected {j}")
                ok = False
            if rec.status not in TASK_STATUSES:
                self.bad(f"task {j}: status {rec.status!r} is not one of {TASK_STATUSES}")
            if not _finite(rec.appear) or not self.close(float(rec.appear), self.appear[j]):
                self.bad(f"task {j}: appear {rec.appear!r} differs from perturbation.appear_time {_fmt(self.appear[j])}")
        return ok

    def read_perturbation(self) -> None:
        """Actual speeds, durations, failure and appearance times, falling back to nominal values."""
        inst = self.inst
        pert = self.s.perturbation if isinstance(self.s.perturbation, dict) else {}
        if not isinstance(self.s.perturbation, dict):
            self.bad("perturbation is not a mapping")

        def vector(key: str, size: int, default: list, allow_none: bool = False) -> list:
            v = pert.get(key)
            if v is None:
                self.bad(f"perturbation.{key} is missing")
                return list(default)
            if not isinstance(v, (list, tuple, np.ndarray)) or len(v) != size:
                self.bad(f"perturbation.{key} must have {size} entries, got {_fmt(v) if isinstance(v, (list, tuple)) else repr(v)}")
                return list(default)
            out = []
            for i, x in enumerate(v):
                if x is None and allow_none:
                    out.append(None)
                elif _finite(x):
                    out.append(float(x))
                else:
                    self.bad(f"perturbation.{key}[{i}] = {x!r} is not a finite number")
                    out.append(default[i])
            return out

        self.speed = vector("uav_speed", inst.n, inst.uav_speed.tolist())
        self.duration = vector("task_duration", inst.p, inst.task_dur.tolist())
        self.failure = vector("failure_time", inst.n, [None] * inst.n, allow_none=True)
        self.appear = vector("appear_time", inst.p, [0.0] * inst.p)
        for u, v in enumerate(self.speed):
            if v <= 0:
                self.bad(f"uav_{u}: perturbation.uav_speed {_fmt(v)} is not > 0")
                self.speed[u] = float(inst.uav_speed[u])
        for j, q in enumerate(self.duration):
            if q <= 0:
                self.bad(f"task {j}: perturbation.task_duration {_fmt(q)} is not > 0")
                self.duration[j] = float(inst.task_dur[j])
        for j, a in enumerate(self.appear):
            if a < 0:
                self.bad(f"task {j}: perturbation.appear_time {_fmt(a)} is negative")
        if pert.get("param_variation", 0) == 0:
            for u, v in enumerate(self.speed):
                if not self.close(v, float(inst.uav_speed[u])):
                    self.bad(f"uav_{u}: actual speed {_fmt(v)} but param_variation is 0 and the nominal speed is {_fmt(float(inst.uav_speed[u]))}")
            for j, q in enumerate(self.duration):
                if not self.close(q, float(inst.task_dur[j])):
                    self.bad(f"task {j}: actual duration {_fmt(q)} but param_variation is 0 and the nominal duration is {_fmt(float(inst.task_dur[j]))}")

    def read_injected(self) -> None:
        """``injected.failures``: failures from outside the draws, {uav: t}."""
        self.injected: dict[int, float] = {}
        inj = getattr(self.s, "injected", None)
        if inj is None:
            return
        if not isinstance(inj, dict):
            self.bad(f"injected = {inj!r} is not a mapping")
            return
        fails = inj.get("failures", [])
        if not isinstance(fails, (list, tuple)):
            self.bad(f"injected.failures = {fails!r} is not a list")
            return
        for i, f in enumerate(fails):
            u, t = (f.get("uav"), f.get("t")) if isinstance(f, dict) else (None, None)
            if not _is_index(u, self.inst.n) or not _finite(t) or t < 0:
                self.bad(f"injected.failures[{i}] = {f!r}: expected {{\"uav\": a UAV id (0..{self.inst.n - 1}), "
                         f"\"t\": a time >= 0}}")
            elif u in self.injected:
                self.bad(f"injected.failures[{i}]: uav_{u} is injected a failure twice")
            else:
                self.injected[int(u)] = float(t)

    def check_draws(self) -> None:
        """The recorded draws against what ``draw_perturbation`` draws from the seed and levels."""
        pert = self.s.perturbation if isinstance(self.s.perturbation, dict) else {}
        seed = pert.get("seed")
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
            self.bad(f"perturbation.seed = {seed!r} is not an integer: the draws cannot be re-derived")
            return
        levels = {k: pert[k] for k in Perturbation().to_dict() if k in pert}
        try:
            drawn = draw_perturbation(self.inst, Perturbation(**levels), int(seed))
        except HetuavError as e:
            self.bad(f"perturbation: {e}")
            return
        why = f"seed {int(seed)} draws"
        for u in range(self.inst.n):
            if not self.close(self.speed[u], float(drawn.speed[u])):
                self.bad(f"uav_{u}: perturbation.uav_speed {_fmt(self.speed[u])} but {why} {_fmt(float(drawn.speed[u]))}")
            want = min(float(drawn.failure_time[u]), self.injected.get(u, math.inf))
            got = self.failure[u]
            same = (got is None and math.isinf(want)) or (got is not None and math.isfinite(want) and self.close(got, want))
            if not same:
                src = f"injected {_fmt(self.injected[u])}" if u in self.injected else "none injected"
                self.bad(f"uav_{u}: perturbation.failure_time {_fmt(got)} but {why} "
                         f"{'never' if math.isinf(drawn.failure_time[u]) else _fmt(float(drawn.failure_time[u]))} ({src})")
        p0 = self.base_inst.p
        for j in range(p0):
            if not self.close(self.duration[j], float(drawn.duration[j])):
                self.bad(f"task {j}: perturbation.task_duration {_fmt(self.duration[j])} but {why} "
                         f"{_fmt(float(drawn.duration[j]))}")
            if not self.close(self.appear[j], float(drawn.appear_time[j])):
                self.bad(f"task {j}: perturbation.appear_time {_fmt(self.appear[j])} but {why} "
                         f"{_fmt(float(drawn.appear_time[j]))}")
        levels_p = Perturbation(**levels)
        for k, r in enumerate(self.s.requested if self.inst.p > p0 else []):
            j = p0 + k
            want = requested_duration(float(self.inst.task_dur[j]), levels_p, int(seed), j)
            if not self.close(self.duration[j], want):
                self.bad(f"task {j}: perturbation.task_duration {_fmt(self.duration[j])} but {why} {_fmt(want)} "
                         f"(requested)")
            t = r.get("t")
            if not _finite(t) or not self.close(self.appear[j], max(float(t), 1e-9)):
                self.bad(f"task {j}: perturbation.appear_time {_fmt(self.appear[j])} but it was requested at "
                         f"{_fmt(t)}")
            c = r.get("cancelled")
            status = self.s.tasks[j].status if j < len(self.s.tasks) else None
            if (c is None) != (status != "cancelled"):
                self.bad(f"task {j}: requested[{k}].cancelled = {_fmt(c)} but its status is {status!r}")
            elif c is not None and (not _finite(c) or c < 0):
                self.bad(f"task {j}: requested[{k}].cancelled = {_fmt(c)}: not a time >= 0")

    def read_outcome(self) -> None:
        out = self.s.outcome if isinstance(self.s.outcome, dict) else {}
        end = out.get("end_time")
        if not _finite(end):
            self.bad(f"outcome.end_time = {end!r} is not a finite number")
            end = math.inf
        self.end_time = float(end)
        self.timeout = bool(out.get("timeout", False))
        self.deadlock = bool(out.get("deadlock", False))
        for key in ("decisions", "rollbacks"):
            v = out.get(key)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
                self.bad(f"outcome.{key} = {v!r} is not an integer >= 0")
        t_limit = self.s.sim.get("t_limit", self.inst.t_limit) if isinstance(self.s.sim, dict) else self.inst.t_limit
        if _finite(t_limit) and not self.timeout and self.end_time > float(t_limit) + self.tol * max(1.0, float(t_limit)):
            self.bad(f"outcome.end_time {_fmt(self.end_time)} is past t_limit {_fmt(float(t_limit))} but outcome.timeout is false")

    # ---- per UAV -----------------------------------------------------------------------
    def seg_name(self, u: int, k: int, seg: Segment) -> str:
        return f"uav_{u} segment {k} ({seg.kind} [{_fmt(float(seg.start))}, {_fmt(float(seg.end))}])"

    def check_uav(self, u: int) -> None:
        inst = self.inst
        segs = self.s.uavs[u].segments
        base = inst.uav_base[u]
        speed = self.speed[u]
        fail_t = self.failure[u]
        if not segs:
            if fail_t is not None and fail_t < self.end_time - self.tol:
                self.bad(f"uav_{u}: failure_time {_fmt(fail_t)} but the timeline is empty (no failed segment)")
            return
        # Structure first: a segment with bad times or positions is reported and not used further.
        for k, seg in enumerate(segs):
            name = f"uav_{u} segment {k}"
            if seg.kind not in SEGMENT_KINDS:
                self.bad(f"{name}: kind {seg.kind!r} is not one of {SEGMENT_KINDS}")
                self.broken.add(u)
                return
            if not (_finite(seg.start) and _finite(seg.end)):
                self.bad(f"{name} ({seg.kind}): start {seg.start!r} / end {seg.end!r} are not finite numbers")
                self.broken.add(u)
                return
            for label, pos in (("start_pos", seg.start_pos), ("end_pos", seg.end_pos)):
                if not isinstance(pos, (list, tuple, np.ndarray)) or len(pos) != inst.dim or not all(_finite(x) for x in pos):
                    self.bad(f"{name} ({seg.kind}): {label} {pos!r} is not {inst.dim} finite coordinates")
                    self.broken.add(u)
                    return
            if seg.end < seg.start - self.tol:
                self.bad(f"{self.seg_name(u, k, seg)}: ends before it starts")
        first = segs[0]
        if not self.close(float(first.start), 0.0):
            self.bad(f"{self.seg_name(u, 0, first)}: the timeline starts at {_fmt(float(first.start))}, not at t = 0")
        if not self.same_pos(first.start_pos, base):
            self.bad(f"{self.seg_name(u, 0, first)}: starts at {_fmt(list(first.start_pos))}, not at its base {_fmt(base.tolist())}")
        for k in range(len(segs) - 1):
            a, b = segs[k], segs[k + 1]
            if not self.close(float(a.end), float(b.start)):
                gap = "gap" if b.start > a.end else "overlap"
                self.bad(f"uav_{u}: {gap} between segment {k} ({a.kind} ends {_fmt(float(a.end))}) and segment {k + 1} ({b.kind} starts {_fmt(float(b.start))})")
            if not self.same_pos(a.end_pos, b.start_pos):
                self.bad(f"uav_{u}: jump between segment {k} ({a.kind} ends at {_fmt(list(a.end_pos))}) and segment {k + 1} ({b.kind} starts at {_fmt(list(b.start_pos))})")
        for k, seg in enumerate(segs):
            self.check_segment(u, k, seg, base, speed, last=(k == len(segs) - 1))
        last = segs[-1]
        failed = last.kind == "failed"
        active_until = max((float(sg.end) for sg in segs if sg.kind != "base"), default=0.0)
        if fail_t is not None and not failed and fail_t < active_until - self.tol:
            self.bad(f"uav_{u}: failure_time {_fmt(fail_t)} but the timeline goes on until {_fmt(active_until)} with no failed segment")
        if not failed and not (self.timeout or self.deadlock) and not self.same_pos(last.end_pos, base):
            self.bad(f"uav_{u}: not back at base: the timeline ends at {_fmt(list(last.end_pos))} (t = {_fmt(float(last.end))}), its base is {_fmt(base.tolist())}")
        if (self.timeout or self.deadlock) and not failed and not self.same_pos(last.end_pos, base) \
                and not self.close(float(last.end), self.end_time):
            self.bad(f"uav_{u}: away from base, its timeline stops at {_fmt(float(last.end))} before outcome.end_time {_fmt(self.end_time)}")
        if last.end > self.end_time + self.tol * max(1.0, self.end_time):
            self.bad(f"uav_{u}: the timeline ends at {_fmt(float(last.end))}, after outcome.end_time {_fmt(self.end_time)}")

    def check_segment(self, u: int, k: int, seg: Segment, base: np.ndarray, speed: float, last: bool) -> None:
        inst = self.inst
        name = self.seg_name(u, k, seg)
        dur = float(seg.end) - float(seg.start)
        tgt = seg.target
        if seg.kind in ("wait", "execute"):
            if not _is_index(tgt, inst.p):
                self.bad(f"{name}: target {tgt!r} is not a task id (0..{inst.p - 1})")
                return
            where = inst.task_pos[tgt]
            if not (self.same_pos(seg.start_pos, where) and self.same_pos(seg.end_pos, where)):
                self.bad(f"{name}: at {_fmt(list(seg.start_pos))}..{_fmt(list(seg.end_pos))}, not at task {tgt} {_fmt(where.tolist())}")
            if seg.start < self.appear[tgt] - self.tol:
                self.bad(f"{name}: at task {tgt} before it appears at {_fmt(self.appear[tgt])}")
            if seg.kind == "execute":
                self.executes.append((u, k, seg))
        elif seg.kind == "fly":
            if tgt is None:
                dest = base
            elif _is_index(tgt, inst.p):
                dest = inst.task_pos[tgt]
                if seg.start < self.appear[tgt] - self.tol:
                    self.bad(f"{name}: flies to task {tgt} before it appears at {_fmt(self.appear[tgt])}")
            else:
                self.bad(f"{name}: target {tgt!r} is neither None (base) nor a task id (0..{inst.p - 1})")
                return
            a = np.asarray(seg.start_pos, dtype=float)
            b = np.asarray(seg.end_pos, dtype=float)
            flown = float(np.linalg.norm(b - a))
            want = flown / speed
            if not self.close(dur, want):
                self.bad(f"{name}: flight time {_fmt(dur)} but distance {_fmt(flown)} at speed {_fmt(speed)} takes {_fmt(want)}")
            # A flight, even one cut short, stays on the straight line towards its destination.
            detour = flown + float(np.linalg.norm(dest - b)) - float(np.linalg.norm(dest - a))
            if detour > self.tol * max(1.0, flown):
                where = "its base" if tgt is None else f"task {tgt}"
                self.bad(f"{name}: ends at {_fmt(b.tolist())}, off the straight line from {_fmt(a.tolist())} to {where} {_fmt(dest.tolist())}")
        elif seg.kind == "base":
            if not (self.same_pos(seg.start_pos, base) and self.same_pos(seg.end_pos, base)):
                self.bad(f"{name}: at {_fmt(list(seg.start_pos))}, not at its base {_fmt(base.tolist())}")
        elif seg.kind == "failed":
            if not last:
                self.bad(f"{name}: a failed segment must be the last one")
            if not self.close(dur, 0.0):
                self.bad(f"{name}: a failed segment has zero length, this one lasts {_fmt(dur)}")
            if not self.same_pos(seg.start_pos, seg.end_pos):
                self.bad(f"{name}: a failed UAV does not move")
            fail_t = self.failure[u]
            if fail_t is None:
                self.bad(f"{name}: uav_{u} fails but perturbation.failure_time[{u}] is None")
            elif not self.close(float(seg.start), fail_t):
                self.bad(f"{name}: uav_{u} fails at {_fmt(float(seg.start))} but its failure_time is {_fmt(fail_t)}")

    def failed_at(self, u: int) -> float | None:
        """When UAV u failed according to its timeline, or None."""
        segs = self.s.uavs[u].segments
        if u not in self.broken and segs and segs[-1].kind == "failed":
            return float(segs[-1].start)
        return None

    # ---- per task ----------------------------------------------------------------------
    def check_task(self, j: int) -> None:
        inst = self.inst
        rec = self.s.tasks[j]
        req = inst.task_req[j]
        q = self.duration[j]
        completing = 0
        prev_end: float | None = None
        prev_completing = False
        for i, run in enumerate(rec.runs):
            name = f"task {j} run {i} [{_fmt(float(run.start))}, {_fmt(float(run.end))}]"
            if not (_finite(run.start) and _finite(run.end)) or run.end < run.start - self.tol:
                self.bad(f"task {j} run {i}: start {run.start!r} / end {run.end!r} are not an interval")
                continue
            start, end = float(run.start), float(run.end)
            if start < self.appear[j] - self.tol:
                self.bad(f"{name}: starts before task {j} appears at {_fmt(self.appear[j])}")
            if prev_end is not None and start < prev_end - self.tol:
                self.bad(f"{name}: starts before the previous run ends at {_fmt(prev_end)}")
            if prev_completing:
                self.bad(f"{name}: task {j} was already done by an earlier run")
            prev_end = end
            members = list(run.coalition)
            if not members:
                self.bad(f"{name}: empty coalition")
                continue
            if not all(_is_index(m, inst.n) for m in members):
                self.bad(f"{name}: coalition {members!r} holds ids that are not UAVs (0..{inst.n - 1})")
                continue
            if len(set(members)) != len(members):
                self.bad(f"{name}: coalition {members!r} lists a UAV twice")
                members = sorted(set(members))
            self.runs_seen.setdefault(j, []).append((start, end, members))
            who = ", ".join(f"uav_{m}" for m in members)
            supply = inst.uav_skills[members].sum(axis=0)
            if not np.all(supply >= req):
                self.bad(f"{name}: coalition [{who}] supplies {supply.tolist()}, less than the requirement {req.tolist()}")
            for m in members:
                self.check_member(j, name, m, start, end)
            if run.interrupted:
                self.check_interruption(j, name, members, start, end, q)
            else:
                completing += 1
                prev_completing = True
                if not self.close(end - start, q):
                    self.bad(f"{name}: lasts {_fmt(end - start)} but task {j} takes {_fmt(q)}")
        if completing > 1:
            self.bad(f"task {j}: done {completing} times (a task is executed once)")
        if (rec.status == "done") != (completing >= 1):
            self.bad(f"task {j}: status {rec.status!r} but it has {completing} completing run(s)")

    def check_member(self, j: int, name: str, m: int, start: float, end: float) -> None:
        """Coalition member m executes task j over exactly [start, end]."""
        if m in self.broken:
            self.bad(f"{name}: coalition member uav_{m} has a malformed timeline")
            return
        segs = self.s.uavs[m].segments
        for k, seg in enumerate(segs):
            if seg.kind == "execute" and seg.target == j and self.close(float(seg.start), start) \
                    and self.close(float(seg.end), end):
                self.claimed.add((m, k))
                return
        overlapping = [(k, sg) for k, sg in enumerate(segs) if sg.kind == "execute" and sg.target == j
                       and sg.start < end - self.tol and sg.end > start + self.tol]
        if overlapping:
            k, sg = overlapping[0]
            late = " (arrived late)" if sg.start > start + self.tol else ""
            self.bad(f"{name}: coalition member uav_{m} executes task {j} over [{_fmt(float(sg.start))}, {_fmt(float(sg.end))}] instead{late}")
            return
        at = [(k, sg) for k, sg in enumerate(segs) if sg.start <= start + self.tol and sg.end > start + self.tol]
        doing = f"is in segment {at[0][0]} ({at[0][1].kind} [{_fmt(float(at[0][1].start))}, {_fmt(float(at[0][1].end))}])" \
            if at else "has no segment"
        self.bad(f"{name}: coalition member uav_{m} is not executing task {j}: at t = {_fmt(start)} it {doing}")

    def dropped_out(self, u: int, k: int, seg: Segment) -> bool:
        """u executed task j from a run's start until u failed, and the survivors carried on.

        Such a member is not in the run's coalition (the coalition that completed, or was
        interrupted, is the one left); its execute segment ends with its failure.
        """
        t_fail = self.failed_at(u)
        if t_fail is None or k != len(self.s.uavs[u].segments) - 2 or not self.close(float(seg.end), t_fail):
            return False
        for start, end, members in self.runs_seen.get(seg.target, []):
            if u not in members and self.close(float(seg.start), start) and t_fail <= end + self.tol * max(1.0, end):
                return True
        return False

    def check_interruption(self, j: int, name: str, members: list[int], start: float, end: float, q: float) -> None:
        if end - start > q + self.tol * max(1.0, q):
            self.bad(f"{name}: interrupted after {_fmt(end - start)}, longer than task {j} takes ({_fmt(q)})")
        fell = [m for m in members if (t := self.failed_at(m)) is not None and self.close(t, end)]
        if not fell and (self.timeout or self.deadlock) and self.close(end, self.end_time):
            return  # cut by the end of a failed episode
        if not fell:
            self.bad(f"{name}: marked interrupted but no coalition member fails at {_fmt(end)}")
            return
        survivors = [m for m in members if m not in fell]
        if survivors and np.all(self.inst.uav_skills[survivors].sum(axis=0) >= self.inst.task_req[j]):
            who = ", ".join(f"uav_{m}" for m in survivors)
            self.bad(f"{name}: interrupted, but the survivors [{who}] still cover the requirement {self.inst.task_req[j].tolist()}")

    # ---- events, metrics -----------------------------------------------------------------
    def check_events(self) -> None:
        inst = self.inst
        for i, ev in enumerate(self.s.events):
            if not _finite(ev.t) or ev.t < -self.tol or ev.t > self.end_time + self.tol * max(1.0, self.end_time):
                self.bad(f"events[{i}] ({ev.kind}): time {ev.t!r} is outside [0, outcome.end_time]")
            if ev.uav is not None and not _is_index(ev.uav, inst.n):
                self.bad(f"events[{i}] ({ev.kind}): uav {ev.uav!r} is not a UAV id")
            if ev.task is not None and not _is_index(ev.task, inst.p):
                self.bad(f"events[{i}] ({ev.kind}): task {ev.task!r} is not a task id")
        rollbacks = sum(1 for ev in self.s.events if ev.kind == "rollback")
        stated = self.s.outcome.get("rollbacks") if isinstance(self.s.outcome, dict) else None
        if isinstance(stated, (int, np.integer)) and stated != rollbacks:
            self.bad(f"outcome.rollbacks = {stated} but the events hold {rollbacks} rollback(s)")

    def sim_config(self) -> SimConfig | None:
        """The CCT parameters of ``sim`` as a SimConfig, or None (a problem is reported)."""
        sim = self.s.sim if isinstance(self.s.sim, dict) else {}
        params = {}
        for key in ("alpha", "beta", "t_hist0", "cct_min"):
            v = sim.get(key, getattr(SimConfig, key))
            if not _finite(v) or v < 0:
                self.bad(f"sim.{key} = {v!r}: expected a finite number >= 0")
                return None
            params[key] = float(v)
        # cct=False: only the countdown's parameters are wanted here (its cct_min > 0 rule is the simulator's).
        return SimConfig(cct=False, **params)

    def check_cct(self) -> None:
        """Rollbacks against ``sim.cct`` and Equation 5 (see the module docstring)."""
        sim = self.s.sim if isinstance(self.s.sim, dict) else {}
        cct = sim.get("cct", True)
        rollbacks = [(i, ev) for i, ev in enumerate(self.s.events) if ev.kind == "rollback"]
        if not isinstance(cct, bool):
            self.bad(f"sim.cct = {cct!r}: expected true or false")
            return
        if not cct:
            if rollbacks:
                i, ev = rollbacks[0]
                self.bad(f"sim.cct is false but the events hold {len(rollbacks)} rollback(s) "
                         f"(events[{i}] at t = {_fmt(ev.t)}): without CCT no countdown expires")
            return
        cfg = self.sim_config()
        if cfg is None or not rollbacks:
            return
        hist = self.gatherings()
        for i, ev in rollbacks:
            u, j = ev.uav, ev.task
            if not (_is_index(u, self.inst.n) and _is_index(j, self.inst.p) and _finite(ev.t)) or u in self.broken:
                continue  # reported by check_events / check_uav
            self.check_rollback(i, u, j, float(ev.t), cfg, hist)

    def gatherings(self) -> list[tuple[float, tuple[float, float]]]:
        """Every task start (a run) in time order: (start, (gathering time with touching
        waits joined, with them apart)); a gathering runs from the first arrival of the waits
        that lead without a break to the start."""
        waits: dict[int, list[tuple[float, float]]] = {}
        for u, tl in enumerate(self.s.uavs):
            if u in self.broken:
                continue
            for seg in tl.segments:
                if seg.kind == "wait" and _is_index(seg.target, self.inst.p):
                    waits.setdefault(int(seg.target), []).append((float(seg.start), float(seg.end)))
        out = []
        for j, rec in enumerate(self.s.tasks):
            for run in rec.runs:
                if not _finite(run.start):
                    continue
                s = float(run.start)
                ws = [(a, e) for a, e in waits.get(j, []) if a <= s + self.tol]
                out.append((s, tuple(s - self.first_arrival(ws, s, joined) for joined in (True, False))))
        out.sort(key=lambda x: x[0])
        return out

    def first_arrival(self, waits: list[tuple[float, float]], s: float, joined: bool) -> float:
        """Where the waits leading to a start at ``s`` began (``s`` if none did)."""
        first = s
        for a, e in waits:
            if self.close(e, s) and a < first:
                first = a
        grown = True
        while grown:
            grown = False
            for a, e in waits:
                reaches = e >= first - self.tol if joined else e > first + self.tol
                if a < first - self.tol and reaches and e <= s + self.tol:
                    first, grown = a, True
        return first

    def t_hists(self, t: float, hist: list[tuple[float, tuple[float, float]]], t_hist0: float) -> set[float]:
        """The t_hist a pre-lock at time ``t`` saw (``t_hist0`` before any start): every
        reading the records allow."""
        out = set()
        for with_now in (False, True):
            before = [g for s, g in hist if s < t - self.tol or (with_now and s <= t + self.tol)]
            for k in (0, 1):
                out.add(sum(g[k] for g in before) / len(before) if before else t_hist0)
        return out

    def check_rollback(self, i: int, u: int, j: int, t: float, cfg: SimConfig,
                       hist: list[tuple[float, tuple[float, float]]]) -> None:
        segs = self.s.uavs[u].segments
        name = f"events[{i}] (rollback of uav_{u} from task {j} at t = {_fmt(t)})"
        approach = [k for k, sg in enumerate(segs) if sg.kind in ("fly", "wait") and sg.target == j
                    and sg.start <= t + self.tol and sg.end >= t - self.tol]
        if not approach:
            self.bad(f"{name}: uav_{u} is neither flying to nor waiting at task {j} then")
            return
        # the segment the rollback ends: one begun before t (a pre-lock taken at t itself, after
        # the rollback, cannot expire at t: its countdown is at least cct_min)
        k = next((k for k in reversed(approach) if segs[k].start < t - self.tol), approach[-1])
        first = k
        while first > 0 and segs[first - 1].kind in ("fly", "wait") and segs[first - 1].target == j:
            first -= 1
        began = float(segs[first].start)
        if t < began + cfg.cct_min - self.tol * max(1.0, t):
            self.bad(f"{name}: {_fmt(t - began)} after uav_{u} set off for task {j} at {_fmt(began)}, "
                     f"less than sim.cct_min {_fmt(cfg.cct_min)}")
            return
        seg = segs[k]
        if not self.close(float(seg.end), t):
            return  # the timeline does not show the release: only the bounds above
        # The pre-lock: the start of the flight to the task, or of the wait when the UAV was
        # there already. A wait after such a flight is its own pre-lock only when the UAV was
        # released on arrival: by a re-plan point (a failure or appearance,
        # sim.replan_on_events), or by the flight's own countdown expiring at the instant it
        # arrived (a rollback then, and the UAV took the task again where it was).
        prelocks = [(float(seg.start), seg.start_pos)]
        if seg.kind == "wait" and k > 0 and segs[k - 1].kind == "fly" and segs[k - 1].target == j:
            flight = (float(segs[k - 1].start), segs[k - 1].start_pos)
            released = self.replan_at(float(seg.start)) or self.rolled_back_at(u, j, float(seg.start), before=i)
            prelocks = [flight, *prelocks] if released else [flight]
        want = sorted({t0 + cct_countdown(cfg, self.inst, u, j, np.asarray(pos, dtype=float), th)
                       for t0, pos in prelocks for th in self.t_hists(t0, hist, cfg.t_hist0)})
        if not any(self.close(t, w) for w in want):
            t0, pos = prelocks[0]
            self.bad(f"{name}: with sim.alpha {_fmt(cfg.alpha)}, beta {_fmt(cfg.beta)}, cct_min {_fmt(cfg.cct_min)} "
                     f"the countdown of its pre-lock at t = {_fmt(t0)} from {_fmt(list(pos))} expires at "
                     f"{' or '.join(_fmt(w) for w in want)}")

    def rolled_back_at(self, u: int, j: int, t: float, before: int) -> bool:
        """Whether an event before ``events[before]`` rolls uav ``u`` back from task ``j`` at ``t``."""
        return any(ev.kind == "rollback" and ev.uav == u and ev.task == j and _finite(ev.t)
                   and self.close(float(ev.t), t) for ev in self.s.events[:before])

    def replan_at(self, t: float) -> bool:
        """Whether every UAV not executing was released at ``t`` (a re-plan point)."""
        sim = self.s.sim if isinstance(self.s.sim, dict) else {}
        return bool(sim.get("replan_on_events")) and any(
            ev.kind in ("failure", "appear") and _finite(ev.t) and self.close(float(ev.t), t) for ev in self.s.events)

    def check_metrics(self) -> None:
        stored = self.s.metrics
        if not stored:
            self.bad("metrics: none stored")
            return
        try:
            want = compute_metrics(self.inst, self.s)
        except Exception as e:  # a malformed schedule already reported above
            self.bad(f"metrics: cannot be recomputed ({type(e).__name__}: {e})")
            return
        for key in METRIC_KEYS:
            if key not in stored:
                self.bad(f"metrics.{key}: missing (computed {_fmt(want[key])})")
                continue
            got, exp = stored[key], want[key]
            if exp is None or got is None or isinstance(exp, bool) or isinstance(got, bool):
                same = got is exp or got == exp and type(got) is type(exp)
            else:
                same = _finite(got) and self.close(float(got), float(exp))
            if not same:
                self.bad(f"metrics.{key}: stored {_fmt(got)} but the schedule gives {_fmt(exp)}")
