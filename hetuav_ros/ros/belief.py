"""What one UAV knows, built from the messages it received and nothing else.

Two sources (see ``hetuav_ros.ros.messages``):

- the world simulator's ``WorldState``: what sensors see (positions, physical states,
  flight and execution progress, task states and start counts, the mean gathering time);
- the other UAVs' ``UavBroadcast``: their intentions (pre-locks, going home, commits,
  rollbacks). Pre-locks, targets and remaining requirements come ONLY from here.

``Belief.view()`` turns them into the core's ``UavView``, the same structure the simulator
builds from its ground truth, so the planner and the observation builder cannot tell them
apart. When the belief has heard every broadcast the world has applied, the view equals
the simulator's view exactly. The rules are those of ``core.rules``, applied to each UAV's
latest intention (a pre-lock is stamped with its task's start count, ``task_runs``):

- UAV w's pre-lock on task j is live while it is w's latest intention and
  ``rules.prelock_live`` holds (j open, not started since, w not failed).
- w's target: ``rules.target`` of its latest pre-lock (a commit of start count c counts as
  the pre-lock stamped c - 1 that it joined; base and rollback leave no target).
- the remaining requirement: ``rules.remaining_requirement`` of the live pre-locks.
- a re-plan point (``SimConfig.replan_on_events``) releases every pre-lock made before it:
  a pre-lock stamped with fewer re-plan points than the world's (``replans``) is not live.

``view(upto=applied)`` reads, for each UAV w, its latest intention with a sequence number
at most ``upto[w]``: what the world has acted on, and nothing it has not. A decider with
``sync`` uses it, so that a peer's answer heard but not yet applied (free mode: decided at
the same instant, later in the simulator's order) cannot make its view differ from the
simulator's (it did: a UAV saw a task covered by such a pre-lock, chose base, was refused
because the simulator still needed it, and chose base again, for ever).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ..core.config import SimConfig
from ..core.model import Instance
from ..core.rules import legal_actions, prelock_live, prelock_supply, remaining_requirement, target
from ..core.view import EXECUTING, FAILED, NO_TARGET, UavView, residual_start_of
from .messages import MessageRejected, UavBroadcast, WorldState

_INTENT_KINDS = ("prelock", "base", "commit", "rollback")
HISTORY = 32
"""Intentions kept per UAV for ``view(upto=)`` (a peer is rarely more than one ahead)."""


class Belief:
    def __init__(self, instance: Instance, uav: int, config: SimConfig):
        self.inst, self.uav, self.cfg = instance, uav, config
        n = instance.n
        self.latest: list[UavBroadcast | None] = [None] * n
        """Each UAV's latest intention broadcast (prelock, base, commit or rollback)."""
        self.history: list[deque[UavBroadcast]] = [deque(maxlen=HISTORY) for _ in range(n)]
        """Each UAV's latest intentions, oldest first (for ``view(upto=)``)."""
        self.last_seq = np.zeros(n, dtype=np.int64)
        """Highest sequence number heard from each UAV (any kind)."""
        self.heard = np.zeros(n, dtype=bool)
        self.world: WorldState | None = None
        self.replan_world: WorldState | None = None
        """The first world state after the world's latest re-plan point (the world sends it to
        every UAV): ``UavView.replan_start``."""

    # ---------------------------------------------------------------- updates
    def hear(self, msg: UavBroadcast) -> None:
        """Take in a broadcast (the codec has checked it). Raises ``MessageRejected`` for a
        duplicate or out-of-order one, which changes nothing."""
        w = msg.uav
        if msg.seq == self.last_seq[w]:
            raise MessageRejected("duplicate", f"uav_{w} seq {msg.seq} already heard")
        if msg.seq < self.last_seq[w]:
            raise MessageRejected("reordered", f"uav_{w} seq {msg.seq} after seq {self.last_seq[w]}")
        self.last_seq[w] = msg.seq
        self.heard[w] = True
        if msg.kind in _INTENT_KINDS:
            self.latest[w] = msg
            self.history[w].append(msg)

    def grow(self, instance: Instance) -> None:
        """Tasks were requested at run time: ``instance`` is the old one with them appended."""
        self.inst = instance

    def sense(self, state: WorldState) -> None:
        """Take in a world state (checked by the codec). Older ones than the current are
        refused: sensing never goes back in time."""
        if self.world is not None and state.seq <= self.world.seq:
            reason = "duplicate" if state.seq == self.world.seq else "reordered"
            raise MessageRejected(reason, f"world seq {state.seq} after seq {self.world.seq}")
        if state.phase != "discovery":
            self.world = state
            if state.replans > (0 if self.replan_world is None else self.replan_world.replans):
                self.replan_world = state

    def has_heard(self, applied: list[int]) -> bool:
        """True when every broadcast the world has applied has been heard here."""
        return bool(np.all(self.last_seq >= np.asarray(applied, dtype=np.int64)))

    # ---------------------------------------------------------------- derived knowledge
    def intents(self, upto=None) -> list[UavBroadcast | None]:
        """Each UAV's latest intention; with ``upto``, its latest with seq <= ``upto[w]``."""
        if upto is None:
            return list(self.latest)
        chosen: list[UavBroadcast | None] = []
        for w, hist in enumerate(self.history):
            bound = int(upto[w])
            chosen.append(next((m for m in reversed(hist) if m.seq <= bound), None))
        return chosen

    def live_prelock(self, w: int, msg: UavBroadcast | None) -> int:
        """The task UAV w holds a live pre-lock on, judged on its intention ``msg`` (one of
        ``intents()``; None: it has said nothing), or NO_TARGET."""
        ws = self.world
        if ws is None or msg is None or msg.kind != "prelock" or msg.target >= len(ws.task_status):
            return NO_TARGET  # (a task requested at run time this UAV has not heard of yet)
        j = msg.target
        live = prelock_live(msg.task_runs, ws.task_status[j], ws.task_runs[j], ws.uav_state[w] == FAILED)
        return j if live and not self.released(msg) else NO_TARGET

    def released(self, msg: UavBroadcast) -> bool:
        """Whether pre-lock ``msg`` was released by a re-plan point the world has had since."""
        return msg.kind == "prelock" and msg.replans < self.world.replans

    def target(self, w: int, msg: UavBroadcast | None) -> int:
        """UAV w's target judged on its intention ``msg`` (``rules.target``), or NO_TARGET."""
        ws = self.world
        if ws is None or msg is None or msg.kind not in ("prelock", "commit") or msg.target >= len(ws.task_status):
            return NO_TARGET
        if self.released(msg) and ws.uav_state[w] != EXECUTING:  # executing the task it pre-locked: kept
            return NO_TARGET
        stamp = msg.task_runs if msg.kind == "prelock" else msg.task_runs - 1
        return target(msg.target, stamp, ws.task_status, ws.task_runs, ws.uav_state[w])

    def task_remaining(self, intents: list[UavBroadcast | None] | None = None) -> np.ndarray:
        """(p, d) ``rules.remaining_requirement`` of the live pre-locks."""
        inst = self.inst
        intents = self.intents() if intents is None else intents
        supply = prelock_supply(inst, [self.live_prelock(w, intents[w]) for w in range(inst.n)])
        return remaining_requirement(inst.task_req, supply, np.asarray(self.world.task_status))

    def deadlines(self, intents: list[UavBroadcast | None]) -> np.ndarray:
        """(n,) each UAV's countdown expiry as it broadcast it with its live pre-lock (inf: none)."""
        out = np.full(self.inst.n, np.inf)
        for w, msg in enumerate(intents):
            if msg is not None and msg.deadline is not None and self.live_prelock(w, msg) != NO_TARGET:
                out[w] = float(msg.deadline)
        return out

    def view(self, upto=None) -> UavView:
        """This UAV's view now, in the core's terms (``UavView``); ``upto``: see the module."""
        ws = self.world
        if ws is None:
            raise RuntimeError("no world state received yet")
        inst = self.inst
        intents = self.intents(upto)
        status = np.asarray(ws.task_status, dtype=np.int64)
        remaining = self.task_remaining(intents)
        return UavView(
            instance=inst, t=ws.t, uav=self.uav,
            mask=legal_actions(status, remaining, inst.uav_skills[self.uav], self.cfg.plan_mode),
            uav_pos=np.asarray(ws.uav_pos, dtype=np.float64).reshape(inst.n, inst.dim),
            uav_state=np.asarray(ws.uav_state, dtype=np.int64),
            uav_target=np.array([self.target(w, intents[w]) for w in range(inst.n)], dtype=np.int64),
            uav_rem_exec=np.asarray(ws.uav_rem_exec, dtype=np.float64),
            uav_rem_flight=np.asarray(ws.uav_rem_flight, dtype=np.float64),
            uav_waiting=np.asarray(ws.uav_waiting, dtype=np.float64),
            task_status=status, task_remaining=remaining,
            task_rem_exec=np.asarray(ws.task_rem_exec, dtype=np.float64),
            t_hist=float(ws.t_hist), uav_deadline=self.deadlines(intents), replan_start=self._replan_start(),
        )

    def _replan_start(self):
        """``UavView.replan_start``: the residual mission of the first world state heard after
        the latest re-plan point, or None before any."""
        ws = self.replan_world
        if ws is None:
            return None
        return residual_start_of(ws.t, np.asarray(ws.uav_pos, dtype=np.float64).reshape(-1, self.inst.dim),
                                 ws.uav_state, ws.uav_rem_exec, ws.task_status)
