"""One UAV's logic, independent of the middleware (``hetuav_ros.transport.base``).

It knows only what it received (``Belief``): the world's sensed states and the other UAVs'
broadcasts. It holds its own planner (with the policy: its own LSTM state and observation
window, inside the planner) and its own CCT countdown, and it broadcasts on the ONE shared
topic: ``hello`` during discovery; ``prelock`` (target, the task's remaining requirement
after its own contribution, countdown deadline) or ``base`` when it is free and has a
ticket; ``commit`` when its coalition starts with it; ``rollback`` when its countdown
expires first. Its sequence number grows by one per broadcast.

CCT countdown: on a pre-lock of task j at time t the UAV computes tau with
``rules.cct_countdown`` (Equation 5) from its own position and the mean gathering time it
was told, and keeps the deadline t + tau on the simulation clock. Each world state is
judged by ``rules.countdown_status``, the rule the simulator applies to its ground truth:
committed (j started with it: it broadcasts ``commit``), void (j started without it, or
stopped being open), expired (a world state stamped at or after the deadline still shows
j open and not started: it broadcasts ``rollback`` and is free again), or still ticking.
The world simulator applies the same rule to its ground truth and checks that the two
agree (docs/ROS.md, "CCT").
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.config import SimConfig
from ..core.instance_io import instance_digest
from ..core.errors import HetuavError
from ..core.model import Instance, Task
from ..core.rules import COMMITTED, EXPIRED, VOID, after_prelock, cct_countdown, countdown_status
from ..core.view import FAILED
from ..planners.base import OnlinePlanner
from ..transport.base import TOPIC_BROADCAST, TOPIC_WORLD, Transport
from .belief import Belief
from .messages import Codec, Decider, MessageRejected, MessageStats, UavBroadcast, WorldState, mission_digest


@dataclass
class Countdown:
    task: int
    task_runs: int
    """The task's start count when the pre-lock was taken."""
    deadline: float | None
    """None with CCT off: the pre-lock never expires."""
    replans: int = 0
    """The world's re-plan points when it was taken: a later one releases it (no rollback)."""


class DecisionTiming:
    """Where the wall time of this UAV's decisions goes inside its process (``stats()``,
    logged when the node ends; docs/ROS.md "Measurements"). Per decision: ``free_to_decided``
    (the UAV learnt it was free -> its planner answered: barrier wait, view, decide),
    ``view`` (building the view from the belief) and ``decide`` (``planner.decide``: with the
    policy, observation frame + forward pass), each as wall and as this thread's CPU time
    (wall minus CPU = time spent waiting for a core); per broadcast in the mission,
    ``publish`` (encode + the transport's publish call)."""

    NAMES = ("free_to_decided", "view_wall", "view_cpu", "decide_wall", "decide_cpu", "publish_wall", "publish_cpu")

    def __init__(self) -> None:
        self.samples: dict[str, list[float]] = {name: [] for name in self.NAMES}

    def add(self, **seconds: float) -> None:
        for name, x in seconds.items():
            self.samples[name].append(x)

    def to_dict(self) -> dict[str, dict[str, float]]:
        """Milliseconds: median, p95 and max of each measure that has samples."""
        return {name: summary_ms(xs) for name, xs in self.samples.items() if xs}


def summary_ms(xs: list[float]) -> dict[str, float]:
    """Seconds in, milliseconds out: median, p95 and max (``xs`` not empty)."""
    return {"median": round(1e3 * float(np.median(xs)), 3), "p95": round(1e3 * float(np.percentile(xs, 95)), 3),
            "max": round(1e3 * max(xs), 3)}


def fleet_decision_timing(samples: dict[str, dict[str, list[float]]], expected: list[str]) -> dict[str, Any]:
    """``metrics.json``'s ``decision_timing_ms``: per decision over every UAV that reported
    (``samples``: UAV name -> its ``DecisionTiming.samples``, seconds), the decision's own
    wall and CPU time in the UAV's process (``view`` + ``planner.decide``, this thread's CPU:
    no barrier wait, no transport), median, p95 and max; then the parts and, for comparison,
    ``free_to_decided`` (with the barrier wait) and ``publish``. ``expected``: the UAVs that
    should have reported (a SIGKILLed one cannot; listed in ``uavs_missing``)."""
    pooled: dict[str, list[float]] = {name: [] for name in DecisionTiming.NAMES}
    wall: list[float] = []
    cpu: list[float] = []
    for s in samples.values():
        for name in DecisionTiming.NAMES:
            pooled[name].extend(s.get(name, []))
        wall.extend(a + b for a, b in zip(s.get("view_wall", []), s.get("decide_wall", [])))
        cpu.extend(a + b for a, b in zip(s.get("view_cpu", []), s.get("decide_cpu", [])))
    out: dict[str, Any] = {"decisions": len(wall), "uavs_reporting": len(samples),
                           "uavs_missing": [u for u in expected if u not in samples],
                           "wall": summary_ms(wall) if wall else None, "cpu": summary_ms(cpu) if cpu else None}
    out.update({name: summary_ms(xs) if xs else None for name, xs in pooled.items()})
    return out


TASKS_AHEAD = 1024
"""A peer's broadcast may name up to this many task ids past the tasks this UAV knows: tasks
requested at run time that the peer has heard of first (``Codec``'s ``tasks_ahead``)."""

WORLD_LOST_GRACE_S = 5.0
"""A UAV stops by itself ("the world simulator is gone") once the world's liveliness is
lost and the world has also been silent for this many seconds (``world_lost_grace``)."""


class UavAgent:
    """UAV ``uav`` of one mission. Drive it with ``tick()`` (and the transport's
    ``spin_once``) until ``finished``."""

    def __init__(self, transport: Transport, instance: Instance, uav: int, planner: OnlinePlanner, *, run: str,
                 seed: int = 0, config: SimConfig | None = None, logger: logging.Logger | None = None,
                 recorder: Any = None, hello_period: float = 1.0, barrier_timeout: float = 3.0,
                 world_timeout: float = 30.0, world_lost_grace: float = WORLD_LOST_GRACE_S):
        if not 0 <= uav < instance.n:
            raise ValueError(f"uav = {uav}: this instance has UAVs 0..{instance.n - 1}")
        if planner.kind != "online":
            raise ValueError(f"planner {planner.name!r} is {planner.kind}: a UAV node needs an online planner")
        self.tr, self.inst, self.uav, self.planner, self.run = transport, instance, uav, planner, run
        self.cfg = config or SimConfig()
        self.log = logger or logging.getLogger(f"hetuav.uav_{uav}")
        self.recorder = recorder
        self.hello_period, self.barrier_timeout, self.world_timeout = hello_period, barrier_timeout, world_timeout
        self.world_lost_grace = world_lost_grace
        self.world_lost_wall: float | None = None
        self.codec = Codec(run, instance.n, instance.p, instance.d, instance.dim, tasks_ahead=TASKS_AHEAD)
        self.base_inst = instance
        self.digest = mission_digest(instance_digest(instance), self.cfg.to_dict())
        self.belief = Belief(instance, uav, self.cfg)
        self.msgs = MessageStats(self.log)
        self.seq = 0
        self.world_seq = 0
        self.world_seen = False
        self.running = False
        self.finished = False
        self.outcome = ""
        self.answered = 0                     # highest ticket answered
        self.request: Decider | None = None   # a ticket waiting for the barrier
        self.request_wall = 0.0
        self.free_wall = 0.0
        self.countdown: Countdown | None = None
        self.decisions = self.rollbacks = self.commits = self.barrier_timeouts = self.own_illegal = 0
        self.last_hello = -1e9
        self.last_world_wall = transport.wall_time()
        self.timing = DecisionTiming()
        self.cpu_at_start: float | None = None  # process CPU seconds when the mission started
        planner.reset(instance, int(seed))
        transport.subscribe(TOPIC_BROADCAST, self.on_broadcast)
        # only the world states that concern this UAV (the world addresses them: ``WorldAgent._to``)
        transport.subscribe(TOPIC_WORLD, self.on_world, match=self.codec.world_filter(uav))
        transport.watch_alive("world", self.on_world_alive)
        transport.declare_alive(f"uav_{uav}")

    # ================================================================== inputs
    def on_broadcast(self, data: bytes) -> None:
        try:
            msg = self.codec.decode_broadcast(data)
            if msg.uav == self.uav:
                if msg.seq <= self.seq:
                    return  # its own echo
                raise MessageRejected("inconsistent", f"a broadcast under this UAV's own id (seq {msg.seq})")
            self.belief.hear(msg)
        except MessageRejected as e:
            self.msgs.reject(e, TOPIC_BROADCAST)
            return
        self.msgs.accept(msg.kind)
        if self.request is not None:
            self._try_decide()

    def on_world(self, data: bytes) -> None:
        try:
            msg = self.codec.decode_world(data)
            if msg.seq <= self.world_seq:
                raise MessageRejected("duplicate" if msg.seq == self.world_seq else "reordered",
                                      f"world seq {msg.seq} after seq {self.world_seq}")
            if msg.digest != self.digest:
                raise MessageRejected("inconsistent", f"world mission digest {msg.digest}, this UAV's {self.digest}")
            grown = self._grown(msg)
            self.belief.sense(msg)
        except MessageRejected as e:
            self.msgs.reject(e, TOPIC_WORLD)
            return
        self.msgs.accept("world")
        if grown is not None:
            self.inst = grown
            self.belief.grow(grown)
            self.codec.set_tasks(grown.p)
            self.log.info("%d task(s) requested at run time: %d tasks now", grown.p - self.base_inst.p, grown.p)
        self.world_seq = msg.seq
        if not self.world_seen:
            self.last_hello = -1e9  # say hello again at once: now it can say it sees the world
        self.world_seen = True
        self.last_world_wall = self.tr.wall_time()
        if msg.phase == "discovery":
            return
        if not self.running:
            self.cpu_at_start = time.process_time()
        self.running = True
        if msg.phase == "done":
            self.finished = True
            self.outcome = msg.outcome
            return
        self._sense(msg)

    def on_world_alive(self, name: str, alive: bool) -> None:
        # Lost liveliness alone can be a moment of CPU starvation: stop only if the world
        # also stays silent for world_lost_grace seconds (tick()).
        self.world_lost_wall = None if alive else self.tr.wall_time()

    def _grown(self, msg: WorldState) -> Instance | None:
        """The instance with the tasks of ``msg.tasks_added`` this UAV does not know yet, or None."""
        known = self.inst.p - self.base_inst.p
        if msg.phase == "discovery" or len(msg.tasks_added) <= known:
            return None
        new = [Task(tuple(td.position), tuple(td.requirement), float(td.duration)) for td in msg.tasks_added[known:]]
        try:
            return self.inst.with_tasks(new)
        except HetuavError as e:
            raise MessageRejected("out_of_range", f"tasks_added: {e}") from None

    # ================================================================== behaviour
    def _sense(self, ws: WorldState) -> None:
        me = self.uav
        if ws.uav_state[me] == FAILED:
            self.countdown = None
            self.request = None
            return
        cd = self.countdown
        if cd is not None and ws.replans > cd.replans:
            cd = self.countdown = None  # released by a re-plan point: not a rollback, nothing to say
        if cd is not None:
            j = cd.task
            runs = ws.task_runs[j]
            status = countdown_status(cd.task_runs, cd.deadline, ws.task_status[j], runs, ws.uav_state[me], ws.t)
            if status == COMMITTED:
                self.countdown = None
                self._broadcast(kind="commit", t=ws.t, target=j, task_runs=runs)
                self.commits += 1
            elif status == VOID:
                self.countdown = None  # started without it, or no longer open
            elif status == EXPIRED:
                self.countdown = None
                self.rollbacks += 1
                self._broadcast(kind="rollback", t=cd.deadline, target=j, task_runs=runs)
                if self.recorder is not None:
                    self.recorder.log_rollback(cd.deadline, j)
        mine = [d for d in ws.deciders if d.uav == me]
        if mine and mine[0].ticket > self.answered:
            if self.request is None or self.request.ticket != mine[0].ticket:
                self.request = mine[0]
                self.request_wall = self.free_wall = self.tr.wall_time()
            self._try_decide()
        elif self.request is not None and not mine:
            self.request = None  # withdrawn (e.g. the world failed this UAV's task)

    def _try_decide(self) -> None:
        req, ws = self.request, self.belief.world
        if req is None or ws is None:
            return
        if req.sync and not self.belief.has_heard(ws.applied):
            if self.tr.wall_time() - self.request_wall < self.barrier_timeout:
                return  # some broadcast the world acted on has not arrived yet
            self.barrier_timeouts += 1
            missing = [f"uav_{w}" for w in np.flatnonzero(self.belief.last_seq < np.asarray(ws.applied))]
            self.log.warning("deciding without having heard %s (barrier timeout)", ", ".join(missing))
        self.request = None
        self.answered = req.ticket
        # With sync: only what the world has acted on (peers' answers still queued behind
        # this one in the simulator's order are not in the simulator's view either).
        w0, c0 = time.perf_counter(), time.thread_time()
        view = self.belief.view(upto=ws.applied if req.sync else None)
        w1, c1 = time.perf_counter(), time.thread_time()
        action = self.planner.decide(view)
        self.timing.add(free_to_decided=self.tr.wall_time() - self.free_wall, view_wall=w1 - w0, view_cpu=c1 - c0,
                        decide_wall=time.perf_counter() - w1, decide_cpu=time.thread_time() - c1)
        if not isinstance(action, (int, np.integer)) or not 0 <= action < view.mask.shape[0] or not view.mask[action]:
            self.own_illegal += 1
            self.log.error("planner %s returned %r, not legal here: taking the first legal action",
                           self.planner.name, action)
            action = int(np.flatnonzero(view.mask)[0])
        action = int(action)
        self.decisions += 1
        if action == 0:
            self.countdown = None
            self._broadcast(kind="base", t=view.t, ticket=req.ticket, free_wall=self.free_wall)
        else:
            j = action - 1
            deadline = None
            if self.cfg.cct:
                deadline = view.t + cct_countdown(self.cfg, self.inst, self.uav, j, view.pos, view.t_hist)
            remaining = after_prelock(view.task_remaining, j, view.skills)[j]
            runs = ws.task_runs[j]
            self.countdown = Countdown(j, runs, deadline, ws.replans)
            self._broadcast(kind="prelock", t=view.t, target=j, remaining=remaining.tolist(), deadline=deadline,
                            task_runs=runs, ticket=req.ticket, free_wall=self.free_wall, replans=ws.replans)
        if self.recorder is not None:
            self.recorder.log_decision(view.t, action, mask=view.mask)

    def _broadcast(self, **fields: Any) -> None:
        self.seq += 1
        msg = UavBroadcast(run=self.run, uav=self.uav, seq=self.seq, **fields)
        self.belief.hear(msg)
        w0, c0 = time.perf_counter(), time.thread_time()
        self.tr.publish(TOPIC_BROADCAST, self.codec.encode(msg))
        if self.running:
            self.timing.add(publish_wall=time.perf_counter() - w0, publish_cpu=time.thread_time() - c0)

    # ================================================================== the crank
    def tick(self) -> None:
        """Call every few tens of ms: hellos during discovery, barrier timeouts, world watchdog."""
        if self.finished:
            return
        now = self.tr.wall_time()
        if not self.running:
            if now - self.last_hello >= self.hello_period:
                self.last_hello = now
                peers = [int(w) for w in np.flatnonzero(self.belief.heard) if w != self.uav]
                self._broadcast(kind="hello", peers=peers,
                                world_seen=self.world_seen, digest=self.digest)
        elif self.request is not None:
            self._try_decide()
        lost = self.world_lost_wall
        if lost is not None and self.world_seen and min(now - lost, now - self.last_world_wall) > self.world_lost_grace:
            self.log.error("the world simulator is gone (liveliness lost, silent for %.0f s): stopping",
                           now - self.last_world_wall)
            self.finished = True
            self.outcome = "world lost"
        elif self.world_seen and now - self.last_world_wall > self.world_timeout:
            self.log.error("no world state for %.0f s: stopping", now - self.last_world_wall)
            self.finished = True
            self.outcome = "world silent"

    def stats(self) -> dict[str, Any]:
        return {"uav": self.uav, "decisions": self.decisions, "rollbacks": self.rollbacks, "commits": self.commits,
                "barrier_timeouts": self.barrier_timeouts, "own_illegal": self.own_illegal,
                "timing_ms": self.timing.to_dict(),
                "mission_cpu_s": None if self.cpu_at_start is None else round(time.process_time() - self.cpu_at_start, 3),
                "messages": self.msgs.to_dict()}
