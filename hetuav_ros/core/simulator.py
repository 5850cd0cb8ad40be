"""The one event simulator: kinematics, coalitions, CCT, perturbations (paper 3, 4.1, 4.2, 5.5).

Used by planners, training, benchmarks and the ROS 2 world-simulator node. It is a
coroutine over decisions: it advances time until some UAV must decide, exposes that UAV
(``deciding``) and its ``view()``, and continues when ``act(action)`` is called::

    sim = Simulator(instance, seed=0)
    while not sim.done:
        sim.act(planner.decide(sim.view()))
    schedule = sim.schedule(planner={"name": "greedy"})

Rules (the rules of the world, in one place; the functions of ``core.rules`` that state
them are named in brackets):
- Every UAV starts at its base at t = 0 and decides at t = 0.
- Choosing task j pre-locks a place in j's coalition (j's remaining requirement drops by
  the UAV's skills: ``remaining_requirement``, ``after_prelock``) and, with CCT on, starts
  the UAV's countdown tau = max(cct_min, alpha*d + beta*(k-1)*t_hist) (Equation 5,
  ``cct_countdown``): d = flight time estimate at nominal speed (``travel_time``),
  k = ``coalition_size_estimate``, t_hist = mean gathering time (start time minus first
  arrival) of the tasks started so far in the episode, ``t_hist0`` before any. The
  pre-lock is stamped with j's start count (``task_starts``: how many times j started).
- Task j starts the moment the UAVs present at j and pre-locked on it cover r_j. They all
  execute for j's (actual) duration, then are free at j's location. Pre-locked UAVs not yet
  present are no longer needed: they are free at once, from where they are. (A start
  consumes every pre-lock on it: ``prelock_live``; a UAV's target: ``target``.)
- A countdown that expires before its task started rolls the UAV back: pre-lock released,
  a rollback recorded (the CCT penalty), and the UAV decides again from where it is
  (``countdown_status``).
- Legal actions: ``legal_actions``; flights take distance / actual speed (``travel_time``).
- UAVs that become free at the same instant decide one after another in a seeded random
  order, each seeing the choices made before it.
- Wake-up: an idle UAV (at base, or flying home) decides again whenever a task opens or a
  pre-lock is released and it then has a legal task (see ``view.legal_actions``).
- Failures: a failed UAV stops where it is, releases its pre-lock or leaves its coalition;
  a running task whose survivors no longer cover it is interrupted and re-opens. Open tasks
  the surviving fleet cannot cover are failed at once; their pre-locks are released.
- The episode ends when nothing can happen any more: success when every task is done (or
  failed as uncoverable, or cancelled) and every surviving UAV is back at base; a deadlock
  when UAVs wait with no countdown and nothing else pending (CCT off, or an offline plan's
  cycle); a timeout at t_limit.
- Tasks requested at run time (``add_task``) join the task table with the next id and
  appear at their request time through the same appearance event as the perturbation's
  dynamic tasks: from then on the two are one kind of task. A request after the end
  re-opens the mission (a new busy period, ``busy_periods``). A task not yet started can
  be cancelled (``cancel_task``): its pre-locks are released, as for a task failed as
  uncoverable.
"""

from __future__ import annotations

import copy
import dataclasses
import heapq
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import Perturbation, SimConfig
from .errors import InputError
from .model import Instance, Task
from .rules import EXPIRED, cct_countdown, countdown_status, legal_actions, remaining_requirement, travel_time
from .schedule import Event, Schedule, Segment, TaskRecord, TaskRun, UavTimeline
from .view import (AT_BASE, CANCELLED, DONE, EXECUTING, FAILED, FLYING, HIDDEN, NO_TARGET, OPEN, RUNNING,
                   TASK_FAILED, TASK_STATE_NAMES, WAITING, StartState, UavView, residual_start)

# Event kinds, in the order events of one instant are processed.
_APPEAR, _TASK_DONE, _ARRIVE, _READY, _EXPIRE, _FAIL = 0, 1, 2, 3, 4, 5
_INF = math.inf


def _stream(seed: int, name: int) -> np.random.Generator:
    """Independent random streams per purpose, so a perturbation does not shift the order draws."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), name]))


@dataclass(frozen=True)
class PerturbationDraw:
    """What a perturbation draws for one episode: actual speed per UAV, actual duration per
    task, failure time per UAV (inf = never) and appearance time per task (0 = visible)."""

    speed: np.ndarray
    duration: np.ndarray
    failure_time: np.ndarray
    appear_time: np.ndarray


def draw_perturbation(instance: Instance, pert: Perturbation, seed: int) -> PerturbationDraw:
    """The perturbation's draws for ``seed`` (``Perturbation`` has the rules): a pure
    function of its arguments, the one place they are drawn (the simulator, the validator)."""
    n, p = instance.n, instance.p
    v = pert.param_variation
    rng = _stream(seed, 1)
    if v > 0:
        fs = np.maximum(rng.uniform(1 - v, 1 + v, n), pert.min_factor)
        fd = np.maximum(rng.uniform(1 - v, 1 + v, p), pert.min_factor)
    else:
        fs, fd = np.ones(n), np.ones(p)
    rng = _stream(seed, 2)
    fails = rng.random(n) < pert.failure_prob
    times = rng.uniform(0.0, pert.failure_horizon, n)
    rng = _stream(seed, 3)
    k = int(round(pert.dynamic_rate * p))
    hidden = rng.choice(p, size=k, replace=False) if k else np.zeros(0, dtype=np.int64)
    appear = np.zeros(p)
    appear[hidden] = rng.uniform(0.0, pert.appear_horizon, k)
    # A task appearing exactly at 0 would not be hidden; keep it strictly positive.
    appear[hidden] = np.maximum(appear[hidden], 1e-9)
    return PerturbationDraw(instance.uav_speed * fs, instance.task_dur * fd, np.where(fails, times, _INF), appear)


def requested_duration(nominal: float, pert: Perturbation, seed: int, task: int) -> float:
    """The actual duration of task ``task`` requested at run time (``Simulator.add_task``):
    its nominal duration times a factor drawn like the instance's tasks' (``draw_perturbation``)
    from a stream of its own per task id, so the draws of the instance are unchanged."""
    v = pert.param_variation
    if v <= 0:
        return float(nominal)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 4, int(task)]))
    return float(nominal) * max(float(rng.uniform(1 - v, 1 + v)), pert.min_factor)


@dataclass(frozen=True)
class TaskRequest:
    """A task requested at run time, as the schedule records it (``Schedule.requested``)."""

    task: int
    """The id it got (the instance's tasks are 0..p-1; requested ones follow)."""
    request: str
    """The requester's id of the request."""
    t: float
    """Simulation time at which the world applied it: the task appears then."""
    position: tuple[float, ...]
    requirement: tuple[int, ...]
    duration: float
    """Nominal duration."""
    cancelled: float | None = None
    """Simulation time it was cancelled at, if it was."""

    def spec(self) -> Task:
        return Task(tuple(self.position), tuple(self.requirement), float(self.duration))

    def to_dict(self) -> dict[str, Any]:
        return {"task": self.task, "request": self.request, "t": self.t, "position": list(self.position),
                "requirement": list(self.requirement), "duration": self.duration, "cancelled": self.cancelled}


class Simulator:
    def __init__(self, instance: Instance, config: SimConfig | None = None,
                 perturbation: Perturbation | None = None, seed: int = 0,
                 failures: dict[int, float] | None = None, start: StartState | None = None,
                 view: UavView | None = None):
        """``failures``: explicit failure times {uav: t} (kills, tests), on top of the drawn ones.
        ``start``: simulate the residual mission from a mid-mission state instead of t = 0.
        ``view``: the model of the world that view implies (``from_view``)."""
        self.inst = instance
        self.base_inst = instance
        """The instance the mission started with; ``inst`` grows with requested tasks."""
        self._start_state = start
        self._from_view = view
        self._explicit_failures = dict(failures or {})
        for u, tf in self._explicit_failures.items():
            if not isinstance(u, (int, np.integer)) or not 0 <= u < instance.n:
                raise InputError("failures", u, f"UAV ids are integers in [0, {instance.n})")
            if not isinstance(tf, (int, float)) or not math.isfinite(tf) or tf < 0:
                raise InputError(f"failures[{u}]", tf, "failure time must be a finite number >= 0")
        self.cfg = config or SimConfig()
        self.pert = perturbation or Perturbation()
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
            raise InputError("seed", seed, "must be an integer")
        self.seed = int(seed)
        self.t_limit = self.cfg.t_limit if self.cfg.t_limit is not None else instance.t_limit
        self._reset()

    # ------------------------------------------------------------------ set-up
    def _reset(self) -> None:
        inst, n, p, d = self.inst, self.inst.n, self.inst.p, self.inst.d
        self._rng_order = _stream(self.seed, 0)
        self._draw_perturbations()
        self.t = 0.0
        # UAV state
        self.state = np.full(n, AT_BASE, dtype=np.int64)
        self.target = np.full(n, NO_TARGET, dtype=np.int64)
        self.from_pos = inst.uav_base.copy()     # (n, dim) where the current segment started
        self.to_pos = inst.uav_base.copy()       # (n, dim) where a flight goes
        self.t0 = np.zeros(n)                    # current segment start time
        self.t1 = np.zeros(n)                    # arrival time of a flight / end of an execution
        self.deadline = np.full(n, _INF)         # CCT countdown expiry
        self.fly_epoch = np.zeros(n, dtype=np.int64)  # invalidates stale ARRIVE events
        self.prelock = np.full(n, NO_TARGET, dtype=np.int64)
        self.prelock_stamp = np.zeros(n, dtype=np.int64)  # task_starts of the pre-locked task when taken
        # Task state
        self.task_status = np.full(p, OPEN, dtype=np.int64)
        self.task_status[self.appear_time > 0] = HIDDEN
        self.supply = np.zeros((p, d), dtype=np.int64)   # summed skills of pre-locked UAVs
        self.present: list[set[int]] = [set() for _ in range(p)]
        self.first_arrival = np.full(p, _INF)
        self.run_start = np.full(p, _INF)
        self.run_end = np.full(p, _INF)
        self.coalition: list[list[int]] = [[] for _ in range(p)]
        self.task_epoch = np.zeros(p, dtype=np.int64)
        self.task_starts = np.zeros(p, dtype=np.int64)  # start count of each task (rules: stamps)
        self.gather_sum, self.gather_count = 0.0, 0
        self.requests: list[TaskRequest] = []
        self.busy_periods: list[list[float]] = [[0.0, _INF]]
        """[start, end] of each busy period: from the first task of an idle fleet (t = 0, or a
        request after the end) to the end of the mission it started."""
        # Records
        self.segments: list[list[Segment]] = [[] for _ in range(n)]
        self.runs: list[list[TaskRun]] = [[] for _ in range(p)]
        self.events: list[Event] = []
        self.decisions = 0
        self.replan_points = 0
        self.replan_start: StartState | None = None
        """The residual mission at the first decision after the latest re-plan point (``UavView.replan_start``)."""
        self._replan_unseen = False
        self.rollbacks = np.zeros(n, dtype=np.int64)
        self._last_rollbacks = np.zeros(n, dtype=np.int64)
        self.timeout = self.deadlock = False
        self.end_time: float | None = None
        self.done = False
        # Event queue and decision queue
        self._queue: list[tuple[float, int, int, int, int]] = []  # (t, kind, seq, who, epoch)
        self._seq = 0
        self._pending: list[int] = []
        self._wake_check = False
        self._to_check: set[int] = set()  # tasks with new arrivals this instant
        self._open_kind: list[str | None] = [None] * n   # kind of each UAV's open segment
        self._open_target = [NO_TARGET] * n
        for j in np.flatnonzero(self.appear_time > 0):
            self._announce(int(j))
        for u in range(n):
            if math.isfinite(self.failure_time[u]):
                self._push(self.failure_time[u], _FAIL, u, 0)
        st = self._start_state
        if self._from_view is not None:
            self._restore_view(self._from_view)
            return
        if st is None:
            self._free(list(range(n)))
        else:
            self.t = float(st.t)
            self.task_status[~np.asarray(st.task_open, dtype=bool)] = DONE
            for u in range(n):
                self.from_pos[u] = self.to_pos[u] = np.asarray(st.uav_pos[u], dtype=np.float64)
                self.t0[u] = self.t1[u] = self.t
                if not st.alive[u]:
                    self.state[u] = FAILED
                elif st.uav_ready[u] > self.t:
                    self.state[u] = EXECUTING  # busy (finishing a task) until it is ready
                    self._push(float(st.uav_ready[u]), _READY, u, 0)
            self._fail_uncoverable([])  # tasks the survivors cannot cover are out of the mission
            self._free([u for u in range(n) if st.alive[u] and st.uav_ready[u] <= self.t])
        self._advance()

    @classmethod
    def from_view(cls, view: UavView, config: SimConfig | None = None, seed: int = 0) -> "Simulator":
        """A model of the world as UAV ``view.uav`` knows it, to search on (the look-ahead planner).

        Built from the view alone: every UAV where the view places it, in its state, with its
        target and pre-lock (flying UAVs arrive after their remaining flight time at nominal
        speed; waiting ones have waited ``uav_waiting``; executing ones are busy for
        ``uav_rem_exec``), running tasks ending after ``task_rem_exec``, open tasks with the
        pre-locks on them, and the gathering history behind ``t_hist``. Countdowns expire at
        ``view.uav_deadline`` where the view carries them, else as if the UAV pre-locked now
        from where it is. Speeds and durations are nominal; nothing is perturbed; tasks the
        view does not see (hidden) are not in the model. ``deciding`` is ``view.uav``; the
        other UAVs freed at this instant (no target, nothing left of their segment) decide
        after it, by id. The model's rules are the simulator's: it IS the simulator."""
        return cls(view.instance, config, seed=seed, view=view)

    def _restore_view(self, view: UavView) -> None:
        """Set the state of ``from_view`` (see there); the queue holds what the view implies."""
        inst, t = self.inst, float(view.t)
        self.replan_start = view.replan_start
        self.t = t
        status = np.asarray(view.task_status, dtype=np.int64)
        self.task_status = np.where(status == HIDDEN, DONE, status)
        started = int(np.sum((status == RUNNING) | (status == DONE)))
        self.gather_count = started
        self.gather_sum = float(view.t_hist) * started
        deadlines = view.uav_deadline
        pending: list[int] = []
        for w in range(inst.n):
            st, j, pos = int(view.uav_state[w]), int(view.uav_target[w]), np.asarray(view.uav_pos[w], dtype=np.float64)
            self.t0[w] = self.t1[w] = t
            self.from_pos[w] = self.to_pos[w] = pos
            if st == FAILED:
                self.state[w] = FAILED
                self._open_kind[w] = None
                continue
            live = j != NO_TARGET and st in (FLYING, WAITING) and self.task_status[j] == OPEN
            if live:
                self.prelock[w] = self.target[w] = j
                self.supply[j] += inst.uav_skills[w]
                if self.cfg.cct:
                    known = deadlines is not None and math.isfinite(float(deadlines[w]))
                    dl = float(deadlines[w]) if known else t + cct_countdown(self.cfg, inst, w, j, pos, self.t_hist)
                    self.deadline[w] = max(dl, t)
                    self._push(self.deadline[w], _EXPIRE, w, 0)  # judged by countdown_status
                if st == FLYING and float(view.uav_rem_flight[w]) > 0:
                    self._fly(w, pos, inst.task_pos[j], j)
                else:
                    self._begin(w, WAITING, "wait", inst.task_pos[j], j)
                    self.t0[w] = t - float(view.uav_waiting[w])
                    self.present[j].add(w)
                    self.first_arrival[j] = min(self.first_arrival[j], self.t0[w])
                    self._to_check.add(j)
            elif st == EXECUTING and j != NO_TARGET and self.task_status[j] == RUNNING:
                self._begin(w, EXECUTING, "execute", inst.task_pos[j], j)
                self.target[w] = j
                self.coalition[j].append(w)
            elif st == FLYING and j == NO_TARGET and float(view.uav_rem_flight[w]) > 0:
                self._fly(w, pos, inst.uav_base[w], NO_TARGET)
            elif st == AT_BASE:
                self._begin(w, AT_BASE, "base", pos, NO_TARGET)
            else:  # freed at this instant, about to decide (like ``_stop_here``)
                self._begin(w, st, "idle", pos, NO_TARGET)
                pending.append(w)
        for j in np.flatnonzero(self.task_status == RUNNING):
            j = int(j)
            end = t + float(view.task_rem_exec[j])
            self.run_start[j] = end - float(inst.task_dur[j])
            self.run_end[j] = end
            for w in self.coalition[j]:
                self.t1[w] = end
            self._push(end, _TASK_DONE, j, int(self.task_epoch[j]))
        u = int(view.uav)
        self._pending = [u] + [w for w in pending if w != u]
        self._wake_check = True
        self._from_view = None  # forks need not copy it

    def _draw_perturbations(self) -> None:
        """The seed's draws (``draw_perturbation``); explicit failures (kills, tests) on top,
        kept apart in ``drawn_failure_time`` so the schedule can tell them from the drawn ones."""
        drawn = draw_perturbation(self.inst, self.pert, self.seed)
        self.speed, self.duration, self.appear_time = drawn.speed, drawn.duration, drawn.appear_time
        self.drawn_failure_time = drawn.failure_time
        self.failure_time = drawn.failure_time.copy()
        for u, tf in self._explicit_failures.items():
            self.failure_time[u] = min(self.failure_time[u], float(tf))

    # ------------------------------------------------------------------ public API
    @property
    def deciding(self) -> int | None:
        """The UAV that must decide now, or None when the episode is over."""
        return self._pending[0] if self._pending else None

    @property
    def pending(self) -> tuple[int, ...]:
        """Every UAV that must decide now, in the seeded order (``deciding`` first)."""
        return tuple(self._pending)

    def fork(self) -> "Simulator":
        """An independent copy of the whole state (events, random streams, records): what-if
        simulation. The instance, config and perturbation, never changed, are shared."""
        memo = {id(self.inst): self.inst, id(self.cfg): self.cfg, id(self.pert): self.pert}
        return copy.deepcopy(self, memo)

    @property
    def t_hist(self) -> float:
        return self.gather_sum / self.gather_count if self.gather_count else self.cfg.t_hist0

    def positions(self, t: float | None = None) -> np.ndarray:
        """(n, dim) positions at time t (default now), interpolating flights."""
        t = self.t if t is None else t
        pos = self.from_pos.copy()
        fly = self.state == FLYING
        if fly.any():
            span = self.t1[fly] - self.t0[fly]
            frac = np.clip((t - self.t0[fly]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
            pos[fly] += (self.to_pos[fly] - self.from_pos[fly]) * frac[:, None]
        return pos

    def task_remaining(self) -> np.ndarray:
        """(p, d) remaining requirement after the pre-locks (``rules.remaining_requirement``)."""
        return remaining_requirement(self.inst.task_req, self.supply, self.task_status)

    def mask(self, u: int | None = None) -> np.ndarray:
        u = self.deciding if u is None else u
        return legal_actions(self.task_status, self.task_remaining(), self.inst.uav_skills[u], self.cfg.plan_mode)

    def view(self, u: int | None = None) -> UavView:
        """The deciding UAV's (or UAV u's) view of the world now."""
        u = self.deciding if u is None else u
        if u is None:
            raise RuntimeError("the episode is over: no UAV is deciding")
        t, st = self.t, self.state
        remaining = self.task_remaining()
        pos = self.positions()
        nominal = self.inst.uav_speed
        rem_flight = np.where(st == FLYING, np.linalg.norm(self.to_pos - pos, axis=1) / nominal, 0.0)
        rem_exec = np.where(st == EXECUTING, np.maximum(self.t1 - t, 0.0), 0.0)
        waiting = np.where(st == WAITING, t - self.t0, 0.0)
        task_rem_exec = np.where(self.task_status == RUNNING, np.maximum(self.run_end - t, 0.0), 0.0)
        task_rem_exec = np.where(np.isfinite(task_rem_exec), task_rem_exec, 0.0)
        return UavView(
            instance=self.inst, t=t, uav=u,
            mask=legal_actions(self.task_status, remaining, self.inst.uav_skills[u], self.cfg.plan_mode),
            uav_pos=pos, uav_state=st.copy(), uav_target=self.target.copy(),
            uav_rem_exec=rem_exec, uav_rem_flight=rem_flight, uav_waiting=waiting,
            task_status=self.task_status.copy(), task_remaining=remaining,
            task_rem_exec=task_rem_exec, t_hist=self.t_hist, uav_deadline=self.deadline.copy(),
            replan_start=self.replan_start,
        )

    def act(self, action: int) -> None:
        """Apply the deciding UAV's action (0 = base, k = task k-1), then advance."""
        if self.done or not self._pending:
            raise RuntimeError("the episode is over: no UAV is deciding")
        u = self._pending[0]
        p = self.inst.p
        if not isinstance(action, (int, np.integer)) or isinstance(action, bool) or not 0 <= action <= p:
            raise InputError("action", action, f"must be an integer in [0, {p}] (0 = base, k = task k-1)")
        action = int(action)
        if not self.mask(u)[action]:
            raise InputError("action", action, f"not legal for {self.inst.uav_label(u)} at t={self.t:.4f}")
        self._pending.pop(0)
        self.decisions += 1
        if self.decisions > self.cfg.max_decisions:
            raise RuntimeError(f"more than {self.cfg.max_decisions} decisions in one episode: livelock")
        if action == 0:
            self._go_base(u)
        else:
            self._go_task(u, action - 1)
        self._advance()

    def inject_failure(self, u: int, t: float | None = None) -> None:
        """Make UAV u fail at time t (default now); t must not be in the past."""
        t = self.t if t is None else float(t)
        if not 0 <= u < self.inst.n:
            raise InputError("uav", u, f"UAV ids are integers in [0, {self.inst.n})")
        if t < self.t:
            raise InputError("failure time", t, f"is in the past (now t={self.t})")
        if self.state[u] == FAILED or self.done:
            return
        self.failure_time[u] = min(self.failure_time[u], t)
        self._push(t, _FAIL, u, 0)

    def fail_now(self, u: int) -> None:
        """UAV u fails at the current time, at once (a live kill): unlike ``inject_failure(u, t)``,
        an event processed once no UAV is deciding, it leaves ``pending`` immediately, so a
        dead UAV that was due to decide cannot stall the mission."""
        if not 0 <= u < self.inst.n:
            raise InputError("uav", u, f"UAV ids are integers in [0, {self.inst.n})")
        if self.done or self.state[u] == FAILED:
            return
        self.failure_time[u] = min(self.failure_time[u], self.t)
        freed: list[int] = []
        self._fail(u, freed)
        if self.cfg.replan_on_events:
            self._replan_point(freed)
        self._start_ready(freed)
        self._free(freed)
        self._advance()

    def add_task(self, task: Task, t: float | None = None, request: str = "") -> int:
        """A task requested at run time: it joins the task table with the next id and appears
        at simulation time ``t`` (default now; not in the past) through the appearance event
        of the perturbation's dynamic tasks (``_announce``). After the end, the mission
        re-opens at ``t`` (a new busy period). Returns the task's id. The instance's own
        rules apply (``Instance.with_tasks``: a task the whole fleet cannot cover is refused
        with ``InstanceError``); one the surviving fleet cannot cover fails when it appears.
        Its actual duration is ``requested_duration``'s."""
        t = self.t if t is None else float(t)
        if not math.isfinite(t) or t < self.t:
            raise InputError("t", t, f"a task is requested now or later (now t={self.t})")
        if t > self.t_limit:
            raise InputError("t", t, f"after the mission's time limit {self.t_limit:g}")
        if self.done and (self.timeout or self.deadlock or self._start_state is not None):
            raise InputError("t", t, "the mission ended in a timeout or a deadlock, or simulates a residual "
                                     "problem: it takes no new task")
        inst = self.inst.with_tasks([task])
        j = self.inst.p
        self.inst = inst
        dur = requested_duration(inst.task_dur[j], self.pert, self.seed, j)
        self.duration = np.append(self.duration, dur)
        self.appear_time = np.append(self.appear_time, max(t, 1e-9))
        self.task_status = np.append(self.task_status, HIDDEN)
        self.supply = np.vstack([self.supply, np.zeros((1, inst.d), dtype=np.int64)])
        self.present.append(set())
        for name in ("first_arrival", "run_start", "run_end"):
            setattr(self, name, np.append(getattr(self, name), _INF))
        self.task_epoch = np.append(self.task_epoch, 0)
        self.task_starts = np.append(self.task_starts, 0)
        self.coalition.append([])
        self.runs.append([])
        self.requests.append(TaskRequest(j, str(request), t, tuple(task.position), tuple(task.requirement),
                                         float(task.duration)))
        if self.done:
            self._reopen(t)
        self._announce(j)
        if not self._pending:
            self._advance()
        return j

    def cancel_task(self, j: int) -> None:
        """Withdraw task ``j`` before it starts (open, or not appeared yet): it leaves the
        mission as ``CANCELLED``; the UAVs pre-locked on it are released (no rollback) and
        decide again. Raises ``InputError`` naming why when it cannot be cancelled."""
        if not isinstance(j, (int, np.integer)) or isinstance(j, bool) or not 0 <= j < self.inst.p:
            raise InputError("task", j, f"task ids are integers in [0, {self.inst.p})")
        st = int(self.task_status[j])
        if st not in (OPEN, HIDDEN):
            raise InputError("task", j, f"is {TASK_STATE_NAMES[st]}: only a task not started can be cancelled")
        freed: list[int] = []
        self._drop_task(int(j), CANCELLED, "cancel", freed)
        for k, r in enumerate(self.requests):
            if r.task == j:
                self.requests[k] = dataclasses.replace(r, cancelled=float(self.t))
        self._start_ready(freed)
        self._free(freed)
        if not self._pending:
            self._advance()

    def stop(self) -> None:
        """End the mission now (a served mission stopped while busy): it is cut like a time
        limit at the current time (``timeout``; the schedule's ``t_limit`` is now)."""
        if self.done:
            return
        self.t_limit = self.t
        self.timeout = True
        self._end(self.t)

    def take_rollbacks(self) -> np.ndarray:
        """(n,) rollbacks per UAV since the last call (for per-step CCT penalties)."""
        out = self.rollbacks - self._last_rollbacks
        self._last_rollbacks = self.rollbacks.copy()
        return out

    # ------------------------------------------------------------------ decisions
    def _go_base(self, u: int) -> None:
        base = self.inst.uav_base[u]
        pos = self._here(u)
        if self._open_kind[u] == "fly" and self.target[u] == NO_TARGET:
            return  # already on the way home: keep the flight as it is
        self._close(u, pos)
        self.target[u] = NO_TARGET
        if np.array_equal(pos, base):
            self._begin(u, AT_BASE, "base", base, NO_TARGET)
        else:
            self._fly(u, pos, base, NO_TARGET)

    def _go_task(self, u: int, j: int) -> None:
        pos = self._here(u)
        self._close(u, pos)
        self.target[u] = j
        self.prelock[u] = j
        self.prelock_stamp[u] = self.task_starts[j]
        self.supply[j] += self.inst.uav_skills[u]
        if self.cfg.cct:
            tau = cct_countdown(self.cfg, self.inst, u, j, pos, self.t_hist)
            self.deadline[u] = self.t + tau
            self._push(self.t + tau, _EXPIRE, u, 0)
        if np.array_equal(pos, self.inst.task_pos[j]):
            freed: list[int] = []
            self._arrive_task(u, j, freed)
            self._start_ready(freed)
            self._free(freed)
        else:
            self._fly(u, pos, self.inst.task_pos[j], j)

    # ------------------------------------------------------------------ time
    def _advance(self) -> None:
        """Process events until some UAV must decide or the episode ends."""
        self._process_events()
        if self._replan_unseen and self._pending and not self.done:
            self._replan_unseen = False
            self.replan_start = residual_start(self.view())

    def _process_events(self) -> None:
        while not self._pending and not self.done:
            if self._wake_check:
                self._wake_idle()
                if self._pending:
                    return
            nxt = self._next_live_event()
            if nxt is None or (nxt[1] == _FAIL and not self._anything_can_happen()):
                self._finish_quiet()
                return
            t_next = nxt[0]
            if t_next > self.t_limit:
                self.t = self.t_limit
                self.timeout = True
                self._end(self.t_limit)
                return
            self.t = t_next
            freed: list[int] = []
            while self._queue and self._queue[0][0] == t_next:
                _, kind, _, who, ep = heapq.heappop(self._queue)
                if kind > _ARRIVE:
                    self._start_ready(freed)  # all arrivals of this instant are in
                self._handle(kind, who, ep, freed)
            self._start_ready(freed)
            self._free(freed)
        if not self.done and self._wake_check and not self._pending:
            self._wake_idle()

    def _next_live_event(self):
        q = self._queue
        while q:
            t, kind, _, who, ep = q[0]
            if self._is_live(kind, who, ep, t):
                return q[0]
            heapq.heappop(q)
        return None

    def _is_live(self, kind: int, who: int, ep: int, t: float) -> bool:
        """Whether an event of time ``t`` still applies (stale flights, countdowns and task ends do not)."""
        if kind == _ARRIVE:
            return ep == self.fly_epoch[who] and self.state[who] == FLYING
        if kind == _EXPIRE:
            j = int(self.prelock[who])
            return j != NO_TARGET and countdown_status(
                self.prelock_stamp[who], self.deadline[who], self.task_status[j], self.task_starts[j],
                self.state[who], t) == EXPIRED
        if kind == _TASK_DONE:
            return ep == self.task_epoch[who] and self.task_status[who] == RUNNING
        if kind == _FAIL:
            return self.state[who] != FAILED
        if kind == _APPEAR:
            return self.task_status[who] == HIDDEN  # not cancelled (or failed) before it appeared
        return True

    def _anything_can_happen(self) -> bool:
        """False when only failures of idle UAVs remain: the mission is over."""
        for t, kind, _, who, ep in self._queue:
            if kind != _FAIL and self._is_live(kind, who, ep, t):
                return True
        return False

    def _handle(self, kind: int, who: int, ep: int, freed: list[int]) -> None:
        if not self._is_live(kind, who, ep, self.t):
            return
        self._handle_live(kind, who, freed)
        if self.cfg.replan_on_events and kind in (_APPEAR, _FAIL):
            self._replan_point(freed)

    def _replan_point(self, freed: list[int]) -> None:
        """Every alive UAV not executing a task drops its pre-lock and decides again."""
        self.replan_points += 1
        self._replan_unseen = True  # replan_start: taken at the next decision (``_advance``)
        for u in range(self.inst.n):
            state = self.state[u]
            if state == FAILED or (state == EXECUTING and self._open_kind[u] == "execute"):
                continue  # out, or busy until its task ends (it decides then)
            if state in (WAITING, FLYING):
                self._release(u)
                self._stop_here(u)
            freed.append(u)

    def _handle_live(self, kind: int, who: int, freed: list[int]) -> None:
        if kind == _APPEAR:
            self.task_status[who] = OPEN
            self.events.append(Event(self.t, "appear", None, who))
            self._fail_uncoverable(freed)
            self._wake_check = True
        elif kind == _TASK_DONE:
            self._complete(who, freed)
        elif kind == _ARRIVE:
            j = int(self.target[who])
            self._close(who, self.to_pos[who].copy())
            if j == NO_TARGET:
                self._begin(who, AT_BASE, "base", self.inst.uav_base[who], NO_TARGET)
            else:
                self._arrive_task(who, j, freed)
        elif kind == _READY:
            freed.append(who)
        elif kind == _EXPIRE:
            self._rollback(who, freed)
        elif kind == _FAIL:
            self._fail(who, freed)

    def _free(self, uavs: list[int]) -> None:
        """UAVs free at this instant decide in a seeded random order."""
        uavs = [u for u in dict.fromkeys(uavs) if self.state[u] != FAILED and u not in self._pending]
        if uavs:
            order = self._rng_order.permutation(len(uavs))
            self._pending.extend(uavs[i] for i in order)

    def _wake_idle(self) -> None:
        self._wake_check = False
        remaining = self.task_remaining()
        open_ = self.task_status == OPEN
        if not open_.any():
            return
        if self.cfg.plan_mode:
            return  # an offline plan decides when its UAVs move; idle means its plan is over
        idle = np.flatnonzero((self.state == AT_BASE) | ((self.state == FLYING) & (self.target == NO_TARGET)))
        if idle.size == 0:
            return
        # (p, k): open task j needs a skill idle UAV k has -- legal_actions for all idle UAVs at once
        needed = ((remaining @ self.inst.uav_skills[idle].T) > 0) & open_[:, None]
        self._free([int(u) for u in idle[needed.any(axis=0)] if u not in self._pending])

    # ------------------------------------------------------------------ task rules
    def _arrive_task(self, u: int, j: int, freed: list[int]) -> None:
        """u is at task j. The start check runs once all arrivals of the instant are in, so
        UAVs arriving at the same instant all join the coalition."""
        pos = self.inst.task_pos[j]
        self.present[j].add(u)
        self.first_arrival[j] = min(self.first_arrival[j], self.t)
        self._begin(u, WAITING, "wait", pos, j)
        self._to_check.add(j)

    def _start_ready(self, freed: list[int]) -> None:
        """Start every task whose present UAVs now cover its requirement."""
        while self._to_check:
            j = self._to_check.pop()
            if self.task_status[j] != OPEN or not self.present[j]:
                continue
            members = sorted(self.present[j])
            if np.all(self.inst.uav_skills[members].sum(axis=0) >= self.inst.task_req[j]):
                self._start(j, members, freed)

    def _start(self, j: int, members: list[int], freed: list[int]) -> None:
        t = self.t
        self.task_status[j] = RUNNING
        self.task_starts[j] += 1
        self.run_start[j] = t
        self.run_end[j] = t + self.duration[j]
        self.coalition[j] = members
        self.gather_sum += t - self.first_arrival[j]
        self.gather_count += 1
        for u in members:
            self._close(u, self.inst.task_pos[j])
            self._begin(u, EXECUTING, "execute", self.inst.task_pos[j], j)
            self.t1[u] = self.run_end[j]
            self.deadline[u] = _INF
            self.prelock[u] = NO_TARGET
        # pre-locked UAVs not present: no longer needed
        for u in np.flatnonzero(self.prelock == j):
            u = int(u)
            self._release(u)
            self._stop_here(u)
            self.events.append(Event(t, "abandon", u, j))
            freed.append(u)
        self.supply[j] = 0
        self.present[j] = set()
        self._push(self.run_end[j], _TASK_DONE, j, int(self.task_epoch[j]))

    def _complete(self, j: int, freed: list[int]) -> None:
        members = self.coalition[j]
        self.runs[j].append(TaskRun(float(self.run_start[j]), float(self.t), list(members), False))
        self.task_status[j] = DONE
        for u in members:
            self._close(u, self.inst.task_pos[j])
            self._begin(u, EXECUTING, "idle", self.inst.task_pos[j], NO_TARGET)  # free, at the task
            self.target[u] = NO_TARGET
        freed.extend(members)

    def _stop_here(self, u: int) -> None:
        """A UAV freed before reaching or starting its task: it stays where it is, about to decide."""
        here = self._here(u)
        self._close(u, here)
        self._begin(u, int(self.state[u]), "idle", here, NO_TARGET)
        self.target[u] = NO_TARGET

    def _release(self, u: int) -> None:
        """Drop u's pre-lock (rollback, abandon, failure); ends its countdown."""
        j = int(self.prelock[u])
        if j == NO_TARGET:
            return
        self.supply[j] -= self.inst.uav_skills[u]
        self.present[j].discard(u)
        if not self.present[j]:
            self.first_arrival[j] = _INF  # gathering restarts with the next arrival
        self.prelock[u] = NO_TARGET
        self.deadline[u] = _INF
        self._wake_check = True

    def _rollback(self, u: int, freed: list[int]) -> None:
        j = int(self.prelock[u])
        self._release(u)
        self.rollbacks[u] += 1
        self.events.append(Event(self.t, "rollback", u, j))
        self._stop_here(u)
        freed.append(u)

    def _fail(self, u: int, freed: list[int]) -> None:
        t = self.t
        pos = self._here(u)
        j_run = int(self.target[u]) if self.state[u] == EXECUTING else NO_TARGET
        self._release(u)
        self._close(u, pos)
        self.segments[u].append(Segment("failed", t, t, pos.tolist(), pos.tolist(), None))
        self.state[u] = FAILED
        self.from_pos[u] = pos
        self.target[u] = NO_TARGET
        if u in self._pending:
            self._pending.remove(u)
        if u in freed:
            freed.remove(u)
        self.events.append(Event(t, "failure", u, j_run if j_run != NO_TARGET else None))
        if j_run != NO_TARGET and self.task_status[j_run] == RUNNING:
            members = [w for w in self.coalition[j_run] if w != u]
            self.coalition[j_run] = members
            if not np.all(self.inst.uav_skills[members].sum(axis=0) >= self.inst.task_req[j_run]):
                self._interrupt(j_run, u, freed)
        self._fail_uncoverable(freed)
        self._wake_check = True

    def _interrupt(self, j: int, failed_uav: int, freed: list[int]) -> None:
        members = self.coalition[j]
        self.runs[j].append(TaskRun(float(self.run_start[j]), float(self.t), sorted(members + [failed_uav]), True))
        self.events.append(Event(self.t, "interrupt", failed_uav, j))
        self.task_status[j] = OPEN
        self.task_epoch[j] += 1
        self.run_start[j] = self.run_end[j] = _INF
        self.first_arrival[j] = _INF
        self.coalition[j] = []
        for w in members:
            self._close(w, self.inst.task_pos[j])
            self._begin(w, EXECUTING, "idle", self.inst.task_pos[j], NO_TARGET)
            self.target[w] = NO_TARGET
        freed.extend(members)

    def _fail_uncoverable(self, freed: list[int]) -> None:
        alive = self.state != FAILED
        fleet = self.inst.uav_skills[alive].sum(axis=0)
        cand = np.flatnonzero((self.task_status == OPEN) | (self.task_status == HIDDEN))
        for j in cand:
            if np.any(self.inst.task_req[j] > fleet):
                self._drop_task(int(j), TASK_FAILED, "task_failed", freed)

    def _drop_task(self, j: int, status: int, event: str, freed: list[int]) -> None:
        """Task j leaves the mission before it started (uncoverable, cancelled): the UAVs
        pre-locked on it are released and free where they are."""
        if self.task_status[j] == OPEN:
            for u in np.flatnonzero(self.prelock == j):
                u = int(u)
                self._release(u)
                self._stop_here(u)
                self.events.append(Event(self.t, "abandon", u, j))
                freed.append(u)
        self.task_status[j] = status
        self.events.append(Event(self.t, event, None, j))

    def _announce(self, j: int) -> None:
        """Task j, hidden, appears at ``appear_time[j]`` (a dynamic task of the perturbation,
        or one requested at run time: the one path of both)."""
        self._push(self.appear_time[j], _APPEAR, j, 0)

    def _reopen(self, t: float) -> None:
        """The mission was over; a request at ``t`` starts a new busy period. Each UAV's stay
        at base goes on (its closed last ``base`` segment is re-opened) until it leaves."""
        self.done = False
        self.deadlock = False
        self.end_time = None
        self.busy_periods.append([t, _INF])
        for u in range(self.inst.n):
            if self.state[u] == FAILED:
                continue
            segs = self.segments[u]
            base = self.inst.uav_base[u]
            if segs and segs[-1].kind == "base":
                start = segs.pop().start
            else:
                start = self.t
            self._begin(u, AT_BASE, "base", base, NO_TARGET)
            self.t0[u] = start

    # ------------------------------------------------------------------ segments
    def _here(self, u: int) -> np.ndarray:
        if self.state[u] != FLYING:
            return self.from_pos[u].copy()
        span = self.t1[u] - self.t0[u]
        frac = 1.0 if span <= 0 else min(1.0, max(0.0, (self.t - self.t0[u]) / span))
        if frac >= 1.0:
            return self.to_pos[u].copy()
        return self.from_pos[u] + (self.to_pos[u] - self.from_pos[u]) * frac

    def _begin(self, u: int, state: int, kind: str, pos: np.ndarray, target: int) -> None:
        """Open a segment (``idle`` = a zero-length placeholder until the UAV decides)."""
        self.fly_epoch[u] += 1  # a new segment voids the arrival event of any earlier flight
        self.state[u] = state
        self.from_pos[u] = pos
        self.to_pos[u] = pos
        self.t0[u] = self.t
        self.t1[u] = self.t
        self._open_kind[u] = kind
        self._open_target[u] = target

    def _fly(self, u: int, a: np.ndarray, b: np.ndarray, target: int) -> None:
        self._begin(u, FLYING, "fly", a, target)
        self.to_pos[u] = b
        self.t1[u] = self.t + travel_time(a, b, self.speed[u])
        self._push(self.t1[u], _ARRIVE, u, int(self.fly_epoch[u]))

    def _close(self, u: int, end_pos: np.ndarray) -> None:
        """Close u's open segment at the current time (zero-length segments are dropped)."""
        kind = self._open_kind[u]
        if kind is None or kind == "idle":
            self._open_kind[u] = None
            return
        t0, t = float(self.t0[u]), self.t
        if t > t0:
            target = self._open_target[u]
            self.segments[u].append(Segment(kind, t0, t, self.from_pos[u].tolist(), np.asarray(end_pos).tolist(),
                                            None if target == NO_TARGET else int(target)))
        self._open_kind[u] = None

    def _push(self, t: float, kind: int, who: int, ep: int) -> None:
        self._seq += 1
        heapq.heappush(self._queue, (float(t), kind, self._seq, who, ep))

    # ------------------------------------------------------------------ end
    def _finish_quiet(self) -> None:
        """No event can happen any more: classify the ending."""
        waiting = bool(np.any(self.state == WAITING))
        if waiting:
            self.deadlock = True
        self._end(self.t)

    def _end(self, t: float) -> None:
        self.t = t
        for u in range(self.inst.n):
            if self.state[u] == FAILED:
                continue
            self._close(u, self._here(u))
        self._pending = []
        self.end_time = t
        self.busy_periods[-1][1] = t
        self.done = True

    # ------------------------------------------------------------------ output
    def schedule(self, planner: dict[str, Any] | None = None) -> Schedule:
        """The episode's schedule, with its metrics. Call when ``done``."""
        if not self.done:
            raise RuntimeError("the episode is not over")
        from .instance_io import instance_digest
        from .metrics import compute_metrics

        inst = self.inst
        uavs = []
        for u in range(inst.n):
            segs = [s for s in self.segments[u]]
            # a trailing idle stay at base is not part of the UAV's mission time
            while len(segs) > 1 and segs[-1].kind == "base":
                segs.pop()
            if not segs:
                b = inst.uav_base[u].tolist()
                segs = [Segment("base", 0.0, 0.0, b, b, None)]
            uavs.append(UavTimeline(u, int(inst.uav_type[u]), float(self.speed[u]), segs))
        tasks = []
        for j in range(inst.p):
            st = self.task_status[j]
            status = {DONE: "done", TASK_FAILED: "failed", CANCELLED: "cancelled"}.get(int(st), "open")
            if st == RUNNING:  # cut by a timeout
                self.runs[j].append(TaskRun(float(self.run_start[j]), float(self.t), list(self.coalition[j]), True))
            tasks.append(TaskRecord(j, status, float(self.appear_time[j]), list(self.runs[j])))
        pert = self.pert.to_dict()
        pert.update(seed=self.seed, uav_speed=self.speed.tolist(), task_duration=self.duration.tolist(),
                    failure_time=[None if not math.isfinite(x) else float(x) for x in self.failure_time],
                    appear_time=self.appear_time.tolist())
        sim = self.cfg.to_dict()
        sim["t_limit"] = self.t_limit
        sched = Schedule(
            instance_name=inst.name, instance_digest=instance_digest(self.base_inst),
            planner=dict(planner or {}), sim=sim, perturbation=pert, uavs=uavs, tasks=tasks,
            events=list(self.events),
            outcome={"end_time": float(self.end_time), "timeout": self.timeout, "deadlock": self.deadlock,
                     "decisions": int(self.decisions), "rollbacks": int(self.rollbacks.sum()),
                     **({"busy_periods": [[float(a), float(b)] for a, b in self.busy_periods]} if self.requests else {})},
            injected={"failures": [{"uav": u, "t": float(self.failure_time[u])} for u in range(inst.n)
                                   if self.failure_time[u] < self.drawn_failure_time[u]]},
            requested=[r.to_dict() for r in self.requests],
        )
        sched.metrics = compute_metrics(inst, sched, eta=self.cfg.eta)
        return sched
