"""The world simulator's service side: task requests at run time, task states, fleet status.

A part of ``WorldAgent`` (as ``WorldDiscovery`` is), kept apart because it is its own
protocol (docs/SERVE.md):

- Requests (``TaskRequest`` on ``task_requests``): the codec checks them against the
  mission (``Codec.decode_request``), then the world. Requests are idempotent by their id:
  the same request sent again (a client's retry: same id, same fields) changes nothing and
  is answered with every state told for it so far; the id again with other fields is a
  ``duplicate``. An ``add`` that the alive UAVs together cannot cover is ``uncoverable``; a
  ``cancel`` of a task that does not exist is ``unknown_task``, of one that started or is
  over ``not_cancellable``; after the mission, ``mission_over``. A refused request changes
  nothing. An accepted ``add`` goes into the simulator (``Simulator.add_task``) stamped with
  the simulation time at which the world applies it: now in lockstep, the published clock
  in free mode (never before the simulator's time). Requests that arrive during discovery
  are applied when the mission starts, at t = 0.
- Task states (``TaskState`` on ``task_states``): the answer to each request (``accepted``
  with the task's id, or ``rejected`` with a reason), then every task's state as it changes:
  ``open``, ``running``, ``done``, ``failed``, ``cancelled`` (a running task whose coalition
  loses a member re-opens: ``open`` again).
- Fleet status (``FleetStatus`` on ``fleet``): each UAV's state, position and target and
  each task's state, on change (at most ``FLEET_MAX_HZ``) and every ``FLEET_PERIOD_S``.
- Serve mode (``serve``): when every task is over and every UAV is home the mission does not
  end: the world is ``idle`` (its free-mode clock runs on) until a request re-opens it (a new
  busy period) or ``stop()`` ends it.
"""

from __future__ import annotations

import json
import math
from typing import Any

import msgspec
import numpy as np

from ..core.errors import HetuavError
from ..core.model import Task, coverable
from ..core.view import (CANCELLED, DONE, FAILED, HIDDEN, NO_TARGET, OPEN, RUNNING, TASK_FAILED,
                         TASK_STATE_NAMES, UAV_STATE_NAMES)
from ..transport.base import TOPIC_FLEET, TOPIC_REQUESTS, TOPIC_TASK_STATES
from .messages import (MAX_MESSAGE_BYTES, FleetStatus, FleetTask, FleetUav, MessageRejected, TaskDef, TaskRequest,
                       TaskState)

FLEET_PERIOD_S = 1.0
"""The fleet status goes out at least this often (seconds of wall time)."""
FLEET_MAX_HZ = 10.0
"""... and on change, at most this often."""
_STATE_OF = {OPEN: "open", RUNNING: "running", DONE: "done", TASK_FAILED: "failed", CANCELLED: "cancelled"}


class WorldService:
    """Task requests, task states and fleet status of ``WorldAgent`` (see the module)."""

    def _init_service(self, serve: bool) -> None:
        self.serve = bool(serve)
        self.stop_requested = False
        self.idle = False
        self.requests: dict[str, TaskRequest] = {}     # request id -> the request, as first heard
        self.told: dict[str, list[TaskState]] = {}     # request id -> the states told for it, in order
        self.queued: list[TaskRequest] = []
        self.request_of: dict[int, str] = {}            # task id -> the request that added it
        self.request_log: dict[str, dict[str, Any]] = {}  # request id -> its times (metrics.json)
        self.tasks_added: list[TaskDef] = []
        self.task_seq = 0
        self.fleet_seq = 0
        self.sent_tasks: tuple[np.ndarray, np.ndarray] | None = None  # (status, starts) last announced
        self.fleet_key: tuple | None = None
        self.fleet_wall = -math.inf
        self.service_counts = {"accepted": 0, "rejected": {}}
        self.tr.subscribe(TOPIC_REQUESTS, self.on_request)
        for topic in (TOPIC_TASK_STATES, TOPIC_FLEET):
            self.tr.advertise(topic)  # clients match before the first answer

    # ================================================================== requests
    def on_request(self, data: bytes) -> None:
        try:
            req = self.codec.decode_request(data)
        except MessageRejected as e:
            self.msgs.reject(e, TOPIC_REQUESTS)
            self._reject(_request_id(data), e.reason, e.detail)
            return
        self.msgs.accept(f"request_{req.op}")
        first = self.requests.get(req.request)
        if first is not None:
            if first == req:  # a retry: tell again what was told
                for state in self.told.get(req.request, ()):
                    self._publish_task_state(state)
            else:
                self._reject(req.request, "duplicate", f"request id {req.request!r} was seen before with "
                                                       "other fields")
            return
        if self.finished:
            self._reject(req.request, "mission_over", "the mission has ended")
            return
        self.requests[req.request] = req
        if self.phase != "running":
            self.queued.append(req)  # applied when the mission starts
            return
        self._apply_request(req)
        self._progress()

    def _apply_queued(self) -> None:
        queued, self.queued = self.queued, []
        for req in queued:
            self._apply_request(req)

    def _apply_request(self, req: TaskRequest) -> None:
        sim = self.sim
        now = self.tr.wall_time()
        t = max(float(sim.t), float(self.clock_t))
        if req.op == "cancel":
            j = req.task
            if j >= sim.inst.p:
                self._reject(req.request, "unknown_task", f"task {j}: this mission has tasks 0..{sim.inst.p - 1}")
                return
            status = int(sim.task_status[j])
            if status not in (OPEN, HIDDEN):
                self._reject(req.request, "not_cancellable", f"task {j} is {TASK_STATE_NAMES[status]}")
                return
            sim.cancel_task(j)
            self._tell(req.request, "accepted", j, float(sim.t))
            self.log.info("request %s: task %d cancelled at t=%.3f", req.request, j, sim.t)
            self._after_change(now)
            return
        alive = sim.state != FAILED
        if not coverable(req.requirement, sim.inst.uav_skills, alive):
            self._reject(req.request, "uncoverable", f"requirement {req.requirement}: the alive UAVs supply "
                                                     f"{sim.inst.uav_skills[alive].sum(axis=0).tolist()}")
            return
        task = Task(tuple(req.position), tuple(req.requirement), float(req.duration))
        try:
            j = sim.add_task(task, t=t, request=req.request)
        except HetuavError as e:
            self._reject(req.request, "out_of_range", str(e))
            return
        self.tasks_added.append(TaskDef(task=j, position=list(req.position), requirement=list(req.requirement),
                                        duration=float(req.duration)))
        self.request_of[j] = req.request
        self.request_log[req.request] = {"request": req.request, "task": j, "t_request": t, "wall_request": now,
                                         "t_done": None, "wall_done": None, "state": "accepted"}
        self._tell(req.request, "accepted", j, t)
        if self.recorder is not None:
            self.recorder.log_event(t, "request", None, j, text=f"task {j} requested ({req.request})")
        self.log.info("request %s: task %d at %s needing %s, %.3g long, appears at t=%.3f", req.request, j,
                      req.position, req.requirement, req.duration, t)
        if self.idle:
            self.idle = False
            self.log.info("busy period %d starts at t=%.3f", len(sim.busy_periods), t)
        self._after_change(now)

    def _after_change(self, now: float) -> None:
        """The task table or the fleet changed outside a decision: tell everyone at once."""
        self.codec.set_tasks(self.sim.inst.p)
        self.last_all_wall = -math.inf
        self.published_instant = None

    def _reject(self, request: str, reason: str, detail: str) -> None:
        counts = self.service_counts["rejected"]
        counts[reason] = counts.get(reason, 0) + 1
        self.log.warning("request %s rejected (%s): %s", request or "?", reason, detail[:200])
        if request:
            self._tell(request, "rejected", -1, float(self.clock_t), reason=f"{reason}: {detail[:400]}")

    def _tell(self, request: str, state: str, task: int, t: float, reason: str = "") -> None:
        if state == "accepted":
            self.service_counts["accepted"] += 1
        msg = TaskState(run=self.run, seq=1, t=float(t), state=state, request=request, task=task, reason=reason)
        if request in self.requests:
            self.told.setdefault(request, []).append(msg)
        self._publish_task_state(msg)

    def _publish_task_state(self, msg: TaskState) -> None:
        self.task_seq += 1
        self.tr.publish(TOPIC_TASK_STATES, self.codec.encode(msgspec.structs.replace(msg, seq=self.task_seq)))

    # ================================================================== states out
    def _announce_tasks(self, now: float) -> None:
        """Publish the task states that changed since the last call (``task_states``)."""
        sim = self.sim
        status, starts = sim.task_status, sim.task_starts
        sent = self.sent_tasks
        p_old = 0 if sent is None else len(sent[0])
        changed = np.ones(len(status), dtype=bool)
        if sent is not None:
            changed[:p_old] = (status[:p_old] != sent[0]) | (starts[:p_old] != sent[1])
        changed &= status != HIDDEN
        self.sent_tasks = (status.copy(), starts.copy())
        for j in np.flatnonzero(changed):
            j = int(j)
            state = _STATE_OF.get(int(status[j]))
            if state is None:
                continue
            req = self.request_of.get(j, "")
            t = float(sim.t)
            started = starts[j] > (sent[1][j] if sent is not None and j < p_old else 0)
            if started and state != "running":  # started and ended (or interrupted) between two looks
                run = sim.runs[j][-1]
                self._tell(req, "running", j, run.start)
                t = run.end
            if state == "open":  # appeared, or re-opened when its coalition broke up
                t = float(sim.runs[j][-1].end) if sim.runs[j] else float(sim.appear_time[j])
            elif state == "running":
                t = float(sim.run_start[j])
            if req and state in ("done", "failed", "cancelled"):
                self.request_log[req].update(state=state, t_done=t, wall_done=now)
            self._tell(req, state, j, t)

    def _publish_fleet(self, now: float, force: bool = False) -> None:
        phase = ("done" if self.finished else "idle" if self.idle else self.phase)
        since = now - self.fleet_wall
        new_phase = self.fleet_key is None or phase != self.fleet_key[0]
        if not (force or new_phase) and since < 1.0 / FLEET_MAX_HZ:
            return  # called on every tick: nothing to build before the rate allows a status
        sim = self.sim
        key = (phase, sim.state.tobytes(), sim.target.tobytes(), sim.task_status.tobytes())
        changed = self.fleet_key is None or key != self.fleet_key
        if not (force or changed or since >= FLEET_PERIOD_S):
            return
        self.fleet_key, self.fleet_wall = key, now
        shown = min(float(self.clock_t), float(sim.t))  # the simulator may be an instant ahead of the clock
        t = float(self.clock_t) if self.idle else shown
        pos = sim.positions(shown)
        uavs = [FleetUav(id=u, state=UAV_STATE_NAMES[int(sim.state[u])], position=pos[u].tolist(),
                         target=int(sim.target[u]) if sim.state[u] != FAILED else NO_TARGET) for u in range(sim.inst.n)]
        tasks = [FleetTask(id=j, state=TASK_STATE_NAMES[int(s)], request=self.request_of.get(j, ""))
                 for j, s in enumerate(sim.task_status)]
        self.fleet_seq += 1
        msg = FleetStatus(run=self.run, seq=self.fleet_seq, t=t, phase=phase, uavs=uavs, tasks=tasks)
        self.tr.publish(TOPIC_FLEET, self.codec.encode(msg))

    # ================================================================== serve mode
    def _enter_idle(self, now: float) -> None:
        """Serve mode: every task is over and every UAV home: wait for requests."""
        sim = self.sim
        self.idle = True  # free mode: the clock runs on (``_pace``), past the end
        self.published_instant = None
        self.log.info("busy period %d over at t=%.3f (makespan %.3f): idle, waiting for task requests",
                      len(sim.busy_periods), sim.t, sim.busy_periods[-1][1] - sim.busy_periods[-1][0])

    def stop(self) -> None:
        """End a serve mission now (SIGINT / SIGTERM): a busy period in progress is cut like a
        time limit at the current time (``Simulator.stop``); then the results as usual."""
        if self.finished:
            return
        self.stop_requested = True
        if self.phase != "running":
            self._abort("stopped before the mission started")
            return
        if not self.sim.done:
            self.sim.stop()
        self._progress()

    def service_summary(self) -> dict[str, Any]:
        """metrics.json's ``service``: per requested task, request -> done; per busy period, its makespan."""
        reqs = []
        for entry in self.request_log.values():
            done = entry["t_done"]
            reqs.append({**entry, "request_to_done": None if done is None else done - entry["t_request"],
                         "wall_request_to_done_s": None if entry["wall_done"] is None
                         else round(entry["wall_done"] - entry["wall_request"], 3)})
        periods = [{"start": a, "end": b if math.isfinite(b) else None,
                    "makespan": b - a if math.isfinite(b) else None} for a, b in self.sim.busy_periods]
        return {"serve": self.serve, "requests": reqs, "busy_periods": periods,
                "requests_accepted": self.service_counts["accepted"],
                "requests_rejected": dict(self.service_counts["rejected"])}


def _request_id(data: bytes) -> str:
    """The request id of a request the codec refused, if one can be read (to answer it)."""
    if len(data) > MAX_MESSAGE_BYTES:
        return ""
    try:
        d = json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return ""
    rid = d.get("request") if isinstance(d, dict) else None
    return rid if isinstance(rid, str) and 0 < len(rid) <= 128 else ""
