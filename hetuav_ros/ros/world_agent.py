"""The world simulator's logic, independent of the middleware (``hetuav_ros.transport.base``).

It runs THE core simulator (``hetuav_ros.core.simulator``), with the decisions taken by the
UAV agents and received as broadcasts; it publishes what sensors see (``WorldState``) and
the simulation clock, notices dead UAVs (liveliness) and fails them in the simulator, and
at the end returns the schedule and the deployment statistics. It decides nothing for a
UAV and never tells one about another's intentions.

Protocol (docs/ROS.md has the diagrams):

- Discovery: the world publishes ``discovery`` states; every UAV says ``hello`` with the
  peers it hears and its mission digest. The mission starts when every UAV is up (alive by
  liveliness, or said hello within ``HELLO_FRESH_S``: fifty processes starting on two cores
  miss their liveliness leases again and again, and waiting until all fifty leases
  hold at one instant cost most of the discovery time; and Fast DDS now and then never
  reports one UAV's liveliness at all), hears every other UAV and has the same digest.
  Liveliness fails a UAV only for a loss that begins in the mission: a UAV up only by its
  hellos when the mission starts (its liveliness lapsed in discovery: a process starved or
  stopped; or never seen) is judged by silence (``decision_timeout`` on its tickets) until
  its liveliness comes back, and from then on by lease + ``death_grace`` like every UAV; it
  is listed in ``liveliness_lapsed_at_start`` or ``liveliness_unseen``. If that has not happened
  after ``discovery_timeout``, it starts with the largest group found that hears itself
  completely, and the others are failed at t = 0 (reported as ``not_discovered``).
- Whenever the simulator has UAVs that must decide (``pending``, in its seeded order), the
  world gives each a ticket and lists it in ``deciders``. A UAV answers its ticket with a
  ``prelock`` or ``base`` broadcast. The world applies answers in the simulator's order;
  an answer that is no longer legal is refused (``rejected``) and the UAV gets a new ticket.
- ``applied`` tells, per UAV, the last broadcast the world acted on; a decider with
  ``sync`` waits until it has heard all of them, so its view is the simulator's.
- Lockstep: one decider at a time, always with ``sync``, and before it a UAV whose
  countdown the simulator expired must have broadcast its rollback: the run reproduces
  ``run_episode`` exactly. Free-running: the clock runs at ``time_scale`` simulation units
  per wall second between instants; at an instant all deciders are listed at once and
  decide concurrently on what they know (a refused answer is retaken with ``sync``).
- Addressing: a running state names in ``to`` the UAVs it concerns (``_addressees``): the
  deciders, the UAVs whose rollback it waits for, those whose physical state changed since
  the last state, and those whose target task started, ended or failed since then; every
  ``address_all_every`` seconds (and in discovery, at the end and in the first state after a
  re-plan point, whose residual mission every UAV plans from: ``UavView.replan_start``) it
  is for everyone. A UAV
  subscribes to its own (``Codec.world_filter``), so it is not woken by the states of the
  other 49: it needs the world's state only when it must decide, commit or roll back, and
  each state names everyone to whom it says something new.
- CCT: each UAV times its own countdown (Equation 5, ``rules.cct_countdown``)
  and sends the deadline with its pre-lock; the world checks it against the simulator's
  and counts agreements (``cct``) — they must all agree.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..core.config import Perturbation, SimConfig
from ..core.instance_io import instance_digest
from ..core.model import Instance
from ..core.schedule import Schedule
from ..core.rules import cct_countdown
from ..core.simulator import Simulator
from ..core.view import FAILED
from ..transport.base import TOPIC_BROADCAST, TOPIC_WORLD, Transport
from ..transport.dds import DEATH_GRACE_S
from .messages import (Codec, Decider, MessageRejected, MessageStats, Rejection, UavBroadcast, WorldState,
                       address, mission_digest)
from .world_discovery import WorldDiscovery
from .world_service import WorldService

LOCKSTEP, FREE = "lockstep", "free"


@dataclass
class DeploymentStats:
    """What the deployment measured, beyond the schedule's metrics (``to_dict`` for metrics.json)."""

    discovery_s: float | None = None
    """Wall seconds from the world's start to every UAV discovered (full mesh)."""
    wall_s: float | None = None
    """Wall seconds from the mission start to its end."""
    decisions: int = 0
    rejected_decisions: int = 0
    free_to_received_s: list[float] = field(default_factory=list)
    """Per decision: the UAV learnt it was free -> the world received its answer (wall s)."""
    free_to_received_t: list[float] = field(default_factory=list)
    """The simulation time of each of those decisions (t = 0: the whole fleet at once)."""
    ticket_round_trip_s: list[float] = field(default_factory=list)
    """Per decision: the world issued the ticket -> received its answer (wall s)."""
    cct_agree: int = 0
    cct_mismatch: int = 0
    rollbacks_heard: int = 0
    rollbacks_missing: int = 0
    rollbacks_unexpected: int = 0
    commits_heard: int = 0
    failures_noticed: dict[int, dict[str, float]] = field(default_factory=dict)
    """uav -> {"t": simulation time failed, "wall": wall time noticed}."""
    unresponsive: list[int] = field(default_factory=list)
    not_discovered: list[int] = field(default_factory=list)
    liveliness_flaps: list[float] = field(default_factory=list)
    """Seconds a UAV's liveliness was lost before it came back (a starved, not a dead, process)."""
    liveliness_unseen: list[int] = field(default_factory=list)
    """UAVs up by their hellos whose liveliness the world had never seen when the mission
    started (Fast DDS sometimes never reports one); their death shows as silence instead."""
    liveliness_lapsed: list[int] = field(default_factory=list)
    """UAVs up by their hellos whose liveliness had lapsed when the mission started (starved
    or stopped in discovery); judged by silence until their liveliness is up again."""

    def to_dict(self) -> dict[str, Any]:
        def pct(xs: list[float], q: float) -> float | None:
            return float(np.percentile(xs, q)) if xs else None

        lat, rtt = self.free_to_received_s, self.ticket_round_trip_s
        later = [x for x, t in zip(lat, self.free_to_received_t) if t > 0]
        return {
            "discovery_s": self.discovery_s, "wall_s": self.wall_s, "decisions": self.decisions,
            "rejected_decisions": self.rejected_decisions,
            "latency_free_to_received_ms": {"n": len(lat), "median": _ms(pct(lat, 50)), "p99": _ms(pct(lat, 99)),
                                            "max": _ms(max(lat) if lat else None),
                                            "after_start": {"n": len(later), "median": _ms(pct(later, 50)),
                                                            "p99": _ms(pct(later, 99))}},
            "ticket_round_trip_ms": {"n": len(rtt), "median": _ms(pct(rtt, 50)), "p99": _ms(pct(rtt, 99))},
            "cct": {"agree": self.cct_agree, "mismatch": self.cct_mismatch, "rollbacks_heard": self.rollbacks_heard,
                    "rollbacks_missing": self.rollbacks_missing, "rollbacks_unexpected": self.rollbacks_unexpected},
            "commits_heard": self.commits_heard,
            "failures_noticed": {f"uav_{u}": v for u, v in sorted(self.failures_noticed.items())},
            "unresponsive": [f"uav_{u}" for u in self.unresponsive],
            "not_discovered": [f"uav_{u}" for u in self.not_discovered],
            "liveliness_flaps": {"n": len(self.liveliness_flaps),
                                 "max_s": max(self.liveliness_flaps) if self.liveliness_flaps else None},
            "liveliness_unseen_at_start": [f"uav_{u}" for u in self.liveliness_unseen],
            "liveliness_lapsed_at_start": [f"uav_{u}" for u in self.liveliness_lapsed],
        }


def _ms(x: float | None) -> float | None:
    return None if x is None else round(1000.0 * x, 3)


class WorldAgent(WorldDiscovery, WorldService):
    """The world simulator of one mission. Drive it with ``tick()`` (and the transport's
    ``spin_once``) until ``finished``; then ``schedule`` and ``stats`` hold the results."""

    def __init__(self, transport: Transport, instance: Instance, *, run: str, seed: int = 0,
                 config: SimConfig | None = None, perturbation: Perturbation | None = None,
                 mode: str = LOCKSTEP, time_scale: float = 10.0, planner_info: dict[str, Any] | None = None,
                 logger: logging.Logger | None = None, recorder: Any = None,
                 discovery_timeout: float = 120.0, decision_timeout: float = 10.0, repeat_after: float = 1.0,
                 clock_hz: float = 20.0, death_grace: float = DEATH_GRACE_S, address_all_every: float = 1.0,
                 on_instant: Callable[[float], None] | None = None, serve: bool = False):
        if mode not in (LOCKSTEP, FREE):
            raise ValueError(f"mode = {mode!r}: expected {LOCKSTEP!r} or {FREE!r}")
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise ValueError(f"time_scale = {time_scale!r}: expected a finite number > 0")
        self.tr, self.inst, self.run, self.seed = transport, instance, run, int(seed)
        self.cfg = config or SimConfig()
        self.pert = perturbation or Perturbation()
        self.mode, self.time_scale = mode, float(time_scale)
        self.planner_info = dict(planner_info or {})
        self.log = logger or logging.getLogger("hetuav.world")
        self.recorder = recorder
        self.discovery_timeout, self.decision_timeout = discovery_timeout, decision_timeout
        self.repeat_after, self.clock_period = repeat_after, 1.0 / clock_hz
        self.address_all_every = address_all_every
        self.on_instant = on_instant
        self.death_grace = death_grace
        self.lost_since: dict[int, float] = {}  # liveliness lost, not yet taken as dead (grace)
        self.awaited: dict[int, float] = {}  # not alive at the start: judged by silence until back (since)
        n = instance.n
        self.sim = Simulator(instance, self.cfg, self.pert, seed=self.seed)
        self.digest = mission_digest(instance_digest(instance), self.cfg.to_dict())
        self.codec = Codec(run, n, instance.p, instance.d, instance.dim)
        self.msgs = MessageStats(self.log)
        self.stats = DeploymentStats()
        self._init_discovery(n)
        # protocol state
        self.seq = 0
        self.last_seq = np.zeros(n, dtype=np.int64)      # highest seq heard per UAV
        self.applied = np.zeros(n, dtype=np.int64)       # highest seq acted on per UAV
        self.ticket_no = np.zeros(n, dtype=np.int64)
        self.open_ticket: dict[int, tuple[int, bool, float]] = {}  # uav -> (ticket, sync, wall issued)
        self.buffer: dict[int, UavBroadcast] = {}        # answers waiting for their turn (free mode)
        self.replans_seen = 0  # the simulator's re-plan points the tickets were issued after
        self.rejections: list[Rejection] = []
        self.expect_rollback: dict[int, tuple[int, float, float]] = {}  # uav -> (task, t, wall)
        self.events_seen = 0
        self.dead: set[int] = set()
        self.finished = False
        self.outcome = ""
        self.schedule: Schedule | None = None
        self.error: str | None = None
        # timing
        self.wall_start = transport.wall_time()
        self.wall_mission = None
        self.clock_t = 0.0                                # the published simulation time
        self.anchor = (0.0, self.wall_start)              # free mode: (sim t, wall) the clock runs from
        self.last_publish_wall = -math.inf
        self.last_clock_wall = -math.inf
        self.published_instant: tuple | None = None
        self.last_all_wall = -math.inf                    # last state addressed to everyone
        self.sent: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (uav_state, task_status, runs) last sent
        self.sent_replans = 0  # the simulator's re-plan points when the last state was sent
        transport.subscribe(TOPIC_BROADCAST, self.on_broadcast)
        self._init_service(serve)
        transport.declare_alive("world")
        for u in range(n):
            transport.watch_alive(f"uav_{u}", self.on_alive)

    # ================================================================== inputs
    def on_broadcast(self, data: bytes) -> None:
        try:
            msg = self.codec.decode_broadcast(data)
            u = msg.uav
            if msg.seq <= self.last_seq[u]:
                raise MessageRejected("duplicate" if msg.seq == self.last_seq[u] else "reordered",
                                      f"uav_{u} seq {msg.seq} after seq {self.last_seq[u]}")
        except MessageRejected as e:
            self.msgs.reject(e, TOPIC_BROADCAST)
            return
        self.last_seq[u] = msg.seq
        self.msgs.accept(msg.kind)
        if u in self.dead:
            return
        if msg.kind == "hello":
            self._hello(msg)
        elif self.phase != "running":
            return
        elif msg.kind in ("prelock", "base"):
            self._answer(msg)
        elif msg.kind == "rollback":
            self._rollback_heard(msg)
        elif msg.kind == "commit":
            self.stats.commits_heard += 1
        self._progress()

    def _answer(self, msg: UavBroadcast) -> None:
        u = msg.uav
        open_ = self.open_ticket.get(u)
        if open_ is None or msg.ticket != open_[0]:
            self.msgs.reject(MessageRejected("inconsistent", f"uav_{u} answered ticket {msg.ticket}, open: "
                                                             f"{None if open_ is None else open_[0]}"), "decision")
            return
        now = self.tr.wall_time()
        self.stats.ticket_round_trip_s.append(now - open_[2])
        if msg.free_wall > 0:
            self.stats.free_to_received_s.append(now - msg.free_wall)
            self.stats.free_to_received_t.append(float(self.sim.t))
        self.buffer[u] = msg

    def _rollback_heard(self, msg: UavBroadcast) -> None:
        u = msg.uav
        exp = self.expect_rollback.pop(u, None)
        if exp is None or exp[0] != msg.target:
            self.stats.rollbacks_unexpected += 1
            self.log.error("uav_%d broadcast a rollback of task %d at t=%.6f the simulator did not make (expected %s)",
                           u, msg.target, msg.t, exp)
        else:
            self.stats.rollbacks_heard += 1
            if abs(msg.t - exp[1]) > 1e-9 * max(1.0, abs(exp[1])):
                self.stats.cct_mismatch += 1
                self.log.error("uav_%d rolled back at t=%.9f, the simulator at t=%.9f", u, msg.t, exp[1])
        self.applied[u] = max(self.applied[u], msg.seq)

    def _uav_lost(self, u: int, why: str, progress: bool = True) -> None:
        sim = self.sim
        self.dead.add(u)
        self.open_ticket.pop(u, None)
        self.buffer.pop(u, None)
        self.expect_rollback.pop(u, None)
        if sim.done or sim.state[u] == FAILED:
            return
        sim.fail_now(u)  # a re-plan point voids the open tickets in the next _progress, before any is applied
        self.stats.failures_noticed[u] = {"t": float(sim.t), "wall": self.tr.wall_time()}
        self.log.warning("uav_%d lost (%s): failed at t=%.3f", u, why, sim.t)
        if self.recorder is not None:
            self.recorder.log_event(float(sim.t), "uav_lost", uav=u, text=f"uav_{u} lost ({why})")
        if progress:
            self._progress()

    # ================================================================== the crank
    def tick(self) -> None:
        """Call often (every few ms): discovery, clock pacing, repeats and timeouts."""
        if self.finished:
            return
        now = self.tr.wall_time()
        if self.phase == "discovery":
            self._discover(now)
            if self.phase == "discovery" and not self.finished:
                self._publish_fleet(now)  # tools see the swarm starting
            return
        for u, since in list(self.lost_since.items()):
            if now - since >= self.death_grace:
                del self.lost_since[u]
                self._uav_lost(u, "liveliness lost")
        if self.mode == FREE:
            self._pace(now)
        self._progress()
        self._timeouts(now)
        if not self.finished:
            self._publish_fleet(now)

    def _pace(self, now: float) -> None:
        """Free mode: move the published clock towards the simulator's time at time_scale (in
        serve mode's idle time, on and on)."""
        t0, w0 = self.anchor
        target = t0 + self.time_scale * (now - w0)
        if not self.idle:
            target = min(self.sim.t, target)
        reached = not self.idle and target >= self.sim.t  # an instant: publish at once, the deciders wait for it
        if target > self.clock_t and (reached or now - self.last_clock_wall >= self.clock_period):
            self.clock_t = target
            self.tr.publish_clock(target)
            self.last_clock_wall = now

    def _progress(self) -> None:
        """Advance the protocol as far as the answers received allow."""
        if self.phase != "running" or self.finished:
            return
        if self.queued:
            self._apply_queued()
        sim = self.sim
        while True:
            self._take_events()
            self._withdraw_if_replanned()
            now = self.tr.wall_time()
            if self.mode == LOCKSTEP or self.clock_t >= sim.t:  # free mode: once the clock is there
                self._announce_tasks(now)
            if sim.done and self.serve and not self.stop_requested:
                if not self.idle:
                    self._enter_idle(now)
                self._publish_if_new(now, [])
                self._publish_fleet(now)
                return
            if sim.done:
                self._announce_tasks(now)
                self._finish()
                return
            if self.mode == FREE and self.clock_t < sim.t:
                return  # the clock has not reached the next instant yet
            if self.clock_t < sim.t:
                self.clock_t = sim.t
                self.tr.publish_clock(sim.t)
            for u in [u for u in self.expect_rollback if sim.state[u] == FAILED]:
                del self.expect_rollback[u]  # failed at the instant of its rollback: it says nothing
            waiting_rollbacks = self.mode == LOCKSTEP and bool(self.expect_rollback)
            if waiting_rollbacks:
                self._publish_if_new(now, [])
                return
            pending = sim.pending
            wanted = pending[:1] if self.mode == LOCKSTEP else pending
            for u in wanted:
                if u not in self.open_ticket and u not in self.buffer:
                    self._issue(u, sync=self.mode == LOCKSTEP, now=now)
            head = sim.deciding
            if head is not None and head in self.buffer:
                self._apply(head, self.buffer.pop(head), now)
                continue  # the simulator moved: look again
            self._publish_if_new(now, wanted)
            return

    def _withdraw_if_replanned(self) -> None:
        """After a re-plan point (``SimConfig.replan_on_events``) the open tickets and the answers
        not yet applied are void: they were decided before it, and the UAVs that hold them
        decide again on new tickets (a UAV drops a pre-lock stamped before it, the others'
        beliefs no longer count it: ``Belief.released``). A late answer to a void ticket is
        refused as inconsistent."""
        if self.sim.replan_points == self.replans_seen:
            return
        self.replans_seen = self.sim.replan_points
        self.open_ticket.clear()
        self.buffer.clear()

    def _issue(self, u: int, sync: bool, now: float) -> None:
        self.ticket_no[u] += 1
        self.open_ticket[u] = (int(self.ticket_no[u]), sync, now)

    def _apply(self, u: int, msg: UavBroadcast, now: float) -> None:
        sim = self.sim
        inst = sim.inst  # the instance and the tasks requested so far
        action = 0 if msg.kind == "base" else msg.target + 1
        if not sim.mask(u)[action]:
            self.stats.rejected_decisions += 1
            why = "base not legal: a task needs it" if action == 0 else f"task {msg.target} not legal now"
            self.rejections.append(Rejection(uav=u, ticket=msg.ticket, reason=why))
            self.log.info("refused uav_%d's answer (%s) at t=%.4f: retake with sync", u, why, sim.t)
            self.open_ticket.pop(u, None)
            self._issue(u, sync=True, now=now)
            self.published_instant = None  # the refusal must go out
            return
        if msg.kind == "prelock" and self.cfg.cct:
            j = msg.target
            expected = sim.t + cct_countdown(self.cfg, inst, u, j, sim.positions()[u], sim.t_hist)
            if msg.deadline is not None and abs(msg.deadline - expected) <= 1e-9 * max(1.0, abs(expected)):
                self.stats.cct_agree += 1
            else:
                self.stats.cct_mismatch += 1
                self.log.error("uav_%d's countdown deadline %s for task %d differs from the simulator's %.9f",
                               u, msg.deadline, j, expected)
        self.open_ticket.pop(u, None)
        self.applied[u] = max(self.applied[u], msg.seq)
        self.stats.decisions += 1
        t_before = sim.t
        sim.act(action)
        if self.recorder is not None:
            self.recorder.log_world_from_simulator(sim)
        if sim.t > t_before:
            self.anchor = (t_before, now)  # free mode: the clock runs on from this instant
            if self.on_instant is not None:
                self.on_instant(sim.t)

    def _take_events(self) -> None:
        """Look at what the simulator did since last time (rollbacks to expect, for the recording)."""
        events = self.sim.events
        for e in events[self.events_seen:]:
            if e.kind == "rollback" and e.uav not in self.dead and self.sim.state[e.uav] != FAILED:
                self.expect_rollback[e.uav] = (int(e.task), float(e.t), self.tr.wall_time())
                self.open_ticket.pop(e.uav, None)
                self.buffer.pop(e.uav, None)
            if self.recorder is not None:
                self.recorder.log_event(e.t, e.kind, e.uav, e.task)
        self.events_seen = len(events)

    def _timeouts(self, now: float) -> None:
        for u, (ticket, sync, issued) in list(self.open_ticket.items()):
            if now - issued > self.decision_timeout:
                self.log.error("uav_%d has not answered ticket %d for %.1f s: taken as failed", u, ticket,
                               now - issued)
                self.stats.unresponsive.append(u)
                self._uav_lost(u, "unresponsive")
                return
        for u, (j, t, since) in list(self.expect_rollback.items()):
            if now - since > self.decision_timeout:
                self.stats.rollbacks_missing += 1
                self.log.error("uav_%d has not broadcast its rollback of task %d (t=%.4f) for %.1f s",
                               u, j, t, now - since)
                del self.expect_rollback[u]
                self._progress()
                return
        if now - self.last_publish_wall > self.repeat_after:
            self._publish_state(now, self._listed())  # in case a state was lost

    def _listed(self) -> tuple[int, ...]:
        return tuple(u for u in self.sim.pending if u in self.open_ticket)

    # ================================================================== output
    def _publish_if_new(self, now: float, deciders) -> None:
        key = (self.sim.t, self.sim.decisions, tuple(sorted(self.open_ticket.items())), len(self.rejections),
               tuple(sorted(self.expect_rollback)))
        if key != self.published_instant:
            self.published_instant = key
            self._publish_state(now, deciders)

    def _addressees(self, now: float, deciders, runs: np.ndarray) -> list[int] | None:
        """The UAVs a running state concerns (module docstring, "Addressing"); None: everyone."""
        sim = self.sim
        status = sim.task_status
        sent, self.sent = self.sent, (sim.state.copy(), status.copy(), runs)
        replanned, self.sent_replans = sim.replan_points != self.sent_replans, sim.replan_points
        if sent is None or self.finished or replanned or now - self.last_all_wall >= self.address_all_every:
            # (the first state after a re-plan point: every UAV's UavView.replan_start)
            self.last_all_wall = now
            return None
        state0, status0, runs0 = sent
        task_moved = (status != status0) | (runs != runs0)
        to = set(int(u) for u in deciders) | set(self.open_ticket) | set(self.expect_rollback)
        to.update(int(u) for u in np.flatnonzero(sim.state != state0))
        targets = np.asarray(sim.target)
        aimed = np.flatnonzero(targets >= 0)
        to.update(int(u) for u in aimed[task_moved[targets[aimed]]])
        return sorted(to)

    def _publish_state(self, now: float, deciders) -> None:
        sim, self.seq = self.sim, self.seq + 1
        if self.phase == "discovery" and not self.finished:
            msg = WorldState(run=self.run, seq=self.seq, phase="discovery", t=0.0, digest=self.digest)
        else:
            v = sim.view(0)
            runs = sim.task_starts.copy()
            msg = WorldState(
                to=address(self._addressees(now, deciders, runs)), run=self.run, seq=self.seq, phase="done" if self.finished else "running", t=float(sim.t),
                digest=self.digest, uav_pos=v.uav_pos.tolist(), uav_state=v.uav_state.tolist(),
                uav_rem_exec=v.uav_rem_exec.tolist(), uav_rem_flight=v.uav_rem_flight.tolist(),
                uav_waiting=v.uav_waiting.tolist(), task_status=v.task_status.tolist(),
                task_rem_exec=v.task_rem_exec.tolist(), task_runs=runs.tolist(), t_hist=float(v.t_hist),
                replans=int(sim.replan_points),
                deciders=[Decider(uav=u, ticket=self.open_ticket[u][0], sync=self.open_ticket[u][1])
                          for u in deciders if u in self.open_ticket],
                applied=self.applied.tolist(), rejected=self.rejections[-32:], outcome=self.outcome,
                tasks_added=self.tasks_added)
        self.tr.publish(TOPIC_WORLD, self.codec.encode(msg))
        self.last_publish_wall = now

    def _finish(self) -> None:
        sim = self.sim
        now = self.tr.wall_time()
        self.stats.wall_s = now - (self.wall_mission or now)
        info = {**self.planner_info, "seed": self.seed,
                "deployment": {"mode": self.mode, "time_scale": self.time_scale if self.mode == FREE else None}}
        self.schedule = sim.schedule(planner=info)
        if sim.timeout:
            self.outcome = "timeout"
        elif sim.deadlock:
            self.outcome = "deadlock"
        else:
            self.outcome = "success"
        self.finished = True
        self.clock_t = float(sim.t)
        self.tr.publish_clock(self.clock_t)
        self._publish_state(now, [])
        self._publish_fleet(now, force=True)
        if self.recorder is not None:
            self.recorder.log_metrics(self.schedule.metrics)
        self.log.info("mission over at t=%.3f: %s, %d decisions, %.2f s wall", sim.t, self.outcome,
                      sim.decisions, self.stats.wall_s)

    def _abort(self, why: str) -> None:
        self.error = why
        self.outcome = "aborted"
        self.finished = True
        self.log.error("mission aborted: %s", why)
        self._publish_state(self.tr.wall_time(), [])

    def announce_end(self) -> None:
        """Publish the final state again (late or slow receivers); call a few times at the end."""
        self._publish_state(self.tr.wall_time(), [])
