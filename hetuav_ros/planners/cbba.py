"""Consensus-Based Bundle Algorithm ``cbba`` (Choi, Brunet and How 2009) for coalition tasks.

CBBA is a decentralised auction: each UAV agent greedily builds a bundle of items it bids
for (phase 1), then agents exchange their winning-bid lists with their neighbours on a
communication graph and resolve conflicts with the CBBA rule table (phase 2), until every
agent holds the same winners. No maintained library implements it; this module does, as a
message-passing auction among ``CbbaAgent`` objects, then turns the agreed winners into a
``Plan``.

Items: skill slots. Task j has r_jk slots of skill k (``SlotTable``). An agent can fill a
slot of a skill it has, and wins at most one slot per task: its path visits a task once,
and a second slot of a task already on its path would cost it nothing, a gain that grows
as the bundle grows. On site a UAV brings its whole skill vector, so a UAV with two of a
task's skills can make the winner of the other slot redundant (the conversion below drops
such members: the documented exception to "no more UAVs than the coalition needs"), and a
slot can stay unwon when every UAV with its skill holds another slot of the task (their
skills then cover it anyway).

Score (time-discounted reward, as in the CBBA papers): the agent's path score is
sum over its path tasks of lambda^(tau_j - t0), tau_j the end of task j on the agent's own
timeline (start = its own arrival; waiting for partners is not known in the auction), and
lambda = ``discount``. The marginal gain of a slot is the best insertion of its task into
the path: lambda^(tau_j - t0) minus what the later tasks lose by being delayed. Insertion
scores are not always diminishing-marginal-gain (DMG: a task added nearby can shorten the
detour to another), which CBBA's convergence proof needs; so bids are warped (Johnson,
Ponda, Choi and How 2012): a new bid never exceeds the agent's previous bid in its bundle.
Among equal bids the agent with the lower UAV id wins (one total order, in both phases).
With DMG scores CBBA reproduces sequential greedy assignment on any connected graph; with
warped bids the outcome can differ between graphs (ring and full do on some instances).

Phase 1 (bundle building): while the bundle is below ``bundle_limit``, add the slot with
the highest warped bid that beats the slot's current winning bid (ties: higher unwarped
gain, then the weaker current winner, then the lowest slot id); insert its task at its best
path position.

Phase 2 (consensus): every agent sends a ``BidMessage`` (winning bids y, winners z,
timestamps s) to each neighbour; a receiver applies the update / reset / leave rules of
Choi et al. 2009, Table 1, message by message, with s the round in which information was
last received from each agent. An agent that lost a slot releases it and every slot it
added after it (their winning entries reset where it was still the winner; information
about other winners is kept).

Convergence: the auction stops after the first round in which no agent changed its
bundle, bids or winners and all agents hold identical bids and winners (an absorbing state:
where two views agree every rule leaves them as they are). Choi et al. bound the rounds
by N_min * D (N_min = min(slots, agents * bundle_limit), D = the graph's diameter) for
DMG scores; one quiet round more detects it: ``round_bound`` = N_min * max(D, 1) + 1, the
default ``max_rounds``. The tests check the bound on test-set instances (full graphs take
about a fifth of it, rings less).

Conversion to a plan (``CoalitionTimeline``, the simulator's rules at nominal values):
each UAV's path gives its order of tasks, the winners of a task's slots its coalition.
Tasks are committed one at a time: a task is ready when it is the next uncommitted task on
the path of every member; among the ready tasks the one with the earliest planned start
goes first. When no task is ready, the paths order two tasks in opposite ways (in the
simulator this would deadlock); the task with the earliest planned start among the
members' next tasks is then committed anyway (``cycles_broken``), moving it forward on the
paths that had it later. Committing drops redundant members (latest arrival first); a
task whose winners do not cover it (only possible with a ``bundle_limit`` or without
convergence) is completed with the UAVs that arrive soonest (``repaired``), and a task
with no winner at all is committed after the others the same way. Every UAV's sequence
is then a sub-sequence of the commit order: deadlock-free.

Options: ``graph`` ("full" (default), "ring", "random": a random connected graph, a random
spanning tree plus each other edge with probability ``edge_prob``, drawn from the seed),
``discount`` in (0, 1), ``bundle_limit`` (None = no limit), ``max_rounds`` (None = the
round bound).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.model import Instance
from ..core.rules import flight_times
from ..core.simulator import StartState
from .base import OfflinePlanner, Plan, register
from .coalition import CoalitionTimeline, check_seed

NO_WINNER = -1
GRAPHS = ("full", "ring", "random")


# ---------------------------------------------------------------- problem and messages
@dataclass(frozen=True)
class SlotTable:
    """The auction's items: slot s needs one unit of skill ``skill[s]`` at task ``task[s]``."""

    task: np.ndarray   # (S,) task id
    skill: np.ndarray  # (S,) skill index

    @classmethod
    def for_tasks(cls, instance: Instance, tasks) -> "SlotTable":
        task, skill = [], []
        for j in tasks:
            for k, r in enumerate(instance.task_req[j]):
                task += [int(j)] * int(r)
                skill += [k] * int(r)
        return cls(np.asarray(task, dtype=np.int64), np.asarray(skill, dtype=np.int64))

    def __len__(self) -> int:
        return int(self.task.shape[0])


@dataclass(frozen=True)
class BidMessage:
    """What an agent sends its neighbours each round (copies of its own arrays)."""

    sender: int
    bids: np.ndarray     # (S,) y: winning bid per slot as the sender knows it (0 = none)
    winners: np.ndarray  # (S,) z: winning UAV per slot, NO_WINNER when none
    stamps: np.ndarray   # (n,) s: round of the sender's latest information from each UAV


def outbids(y1: np.ndarray, z1: np.ndarray, y2: np.ndarray, z2: np.ndarray) -> np.ndarray:
    """Whether bid (y1 by z1) beats bid (y2 by z2): higher bid, or equal bid by a lower UAV id."""
    return (y1 > y2) | ((y1 == y2) & (z1 != NO_WINNER) & ((z2 == NO_WINNER) | (z1 < z2)))


# ---------------------------------------------------------------- the CBBA rule table
# Who a view names as a slot's winner, for receiver i of a message from sender k.
# Sender's view: k itself (_SELF), the receiver i (_YOU), a third UAV m (_THIRD), nobody (_NONE).
# Receiver's view: i itself (_SELF), the sender k (_YOU), the same m as the sender (_SAME),
# another third UAV n (_THIRD), nobody (_NONE).
_SELF, _YOU, _THIRD, _SAME, _NONE = 0, 1, 2, 3, 4
_LEAVE, _UPDATE, _RESET = 0, 1, 2
# Condition bits: s_km > s_im, s_im > s_km (m: the sender's winner), s_kq > s_iq (q: the receiver's
# winner, a third UAV), and the sender's bid outbids the receiver's (``outbids``).
_M_NEWER, _M_OLDER, _Q_NEWER, _K_BETTER = 1, 2, 4, 8


def table1(sender: int, receiver: int, m_newer: bool, m_older: bool, q_newer: bool, k_better: bool) -> int:
    """Action of receiver i on one slot after a message from k: Choi, Brunet and How 2009, Table 1.

    update: copy the sender's bid and winner; reset: no bid, no winner; leave: keep.
    """
    if sender == _SELF:                              # k thinks k wins
        if receiver == _SELF:
            return _UPDATE if k_better else _LEAVE
        if receiver in (_YOU, _NONE):
            return _UPDATE
        if receiver == _THIRD:
            return _UPDATE if q_newer or k_better else _LEAVE
    elif sender == _YOU:                             # k thinks i wins
        if receiver == _YOU:
            return _RESET
        if receiver == _THIRD:
            return _RESET if q_newer else _LEAVE
        return _LEAVE                                # i or nobody: leave
    elif sender == _THIRD:                           # k thinks m wins
        if receiver == _SELF:
            return _UPDATE if m_newer and k_better else _LEAVE
        if receiver == _YOU:
            return _UPDATE if m_newer else _RESET
        if receiver in (_SAME, _NONE):
            return _UPDATE if m_newer else _LEAVE
        if receiver == _THIRD:                       # i thinks n wins
            if m_newer and (q_newer or k_better):
                return _UPDATE
            return _RESET if q_newer and m_older else _LEAVE
    elif sender == _NONE:                            # k thinks nobody wins
        if receiver == _YOU:
            return _UPDATE
        if receiver == _THIRD:
            return _UPDATE if q_newer else _LEAVE
        return _LEAVE                                # i or nobody: leave
    return _LEAVE                                    # combinations that cannot occur


_TABLE1 = np.array([[[table1(s, r, bool(f & _M_NEWER), bool(f & _M_OLDER), bool(f & _Q_NEWER), bool(f & _K_BETTER))
                      for f in range(16)] for r in range(5)] for s in range(5)], dtype=np.int8)
"""(sender view, receiver view, condition bits) -> action: ``table1`` for every case, built once."""


# ---------------------------------------------------------------- the agent
class CbbaAgent:
    """One UAV in the auction: its bundle, path and its view (y, z, s) of every slot."""

    def __init__(self, uav: int, instance: Instance, slots: SlotTable, pos: np.ndarray, ready: float,
                 t0: float, discount: float, bundle_limit: int):
        self.uav = uav
        self.inst = instance
        self.slots = slots
        self.pos0 = np.asarray(pos, dtype=np.float64)
        self.ready0 = float(ready)
        self.t0 = float(t0)
        self.log_discount = float(np.log(discount))
        self.bundle_limit = bundle_limit
        self.can_fill = instance.uav_skills[uav][slots.skill] > 0   # (S,)
        # (p+1, p) flight times at nominal speed: from task a (row a) or from the start (row p) to task b
        self.flight = flight_times(instance, uav, np.vstack([instance.task_pos, self.pos0[None, :]]))[:, 1:]
        self.start_row = instance.p  # row of ``flight`` for the agent's start position
        S = len(slots)
        self.bids = np.zeros(S)                                   # y
        self.winners = np.full(S, NO_WINNER, dtype=np.int64)      # z
        self.stamps = np.zeros(instance.n)                        # s
        self.bundle: list[int] = []        # slots, in the order they were added
        self.bundle_bids: list[float] = []
        self.path: list[int] = []          # tasks, in visiting order

    # ---- scores -----------------------------------------------------------------------
    def _reward(self, t_end):
        """lambda^(t_end - t0), elementwise."""
        return np.exp(self.log_discount * (np.asarray(t_end) - self.t0))

    def path_ends(self) -> np.ndarray:
        """(L,) end time of each path task on the agent's own timeline (no waiting)."""
        froms = [self.start_row] + self.path[:-1]
        legs = self.flight[froms, self.path] + self.inst.task_dur[self.path]
        return self.ready0 + np.cumsum(legs)

    def insertion_gains(self, tasks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each candidate task (J,): the best marginal gain of inserting it into the path and
        the position (0..L) that gives it (first best)."""
        L, dur = len(self.path), self.inst.task_dur[tasks]
        ends = self.path_ends()
        froms = [self.start_row] + self.path                                 # (L+1,) insert after froms[l]
        times = np.concatenate([[self.ready0], ends])                        # (L+1,) ready time there
        fly_in = self.flight[np.ix_(froms, tasks)]                           # (L+1, J)
        gain = self._reward(times[:, None] + fly_in + dur[None, :])          # (L+1, J) if nothing follows
        if L:
            later = np.cumsum(self._reward(ends)[::-1])[::-1]               # (L,) rewards of path[l:]
            fly_out = self.flight[np.ix_(self.path, tasks)]                  # (L, J) j -> path[l] (symmetric)
            skip = self.flight[froms[:L], self.path]                         # (L,) old leg into path[l]
            delay = fly_in[:L] + dur[None, :] + fly_out - skip[:, None]      # (L, J) >= duration
            gain[:L] += (np.exp(self.log_discount * delay) - 1.0) * later[:, None]
        where = np.argmax(gain, axis=0)
        return gain[where, np.arange(len(tasks))], where

    # ---- phase 1 ------------------------------------------------------------------------
    def build_bundle(self) -> int:
        """Add slots while the bundle has room and some bid wins; returns how many were added."""
        added = 0
        slot_task = self.slots.task
        while len(self.bundle) < self.bundle_limit:
            eligible = self.can_fill & ~np.isin(slot_task, self.path)
            if not eligible.any():
                break
            tasks, inverse = np.unique(slot_task[eligible], return_inverse=True)
            gains, where = self.insertion_gains(tasks)
            idx = np.flatnonzero(eligible)
            gain = gains[inverse]                                            # (E,) unwarped
            cap = self.bundle_bids[-1] if self.bundle_bids else np.inf
            bid = np.minimum(gain, cap)                                      # warped
            wins = outbids(bid, np.full(idx.shape, self.uav), self.bids[idx], self.winners[idx])
            if not wins.any():
                break
            w = np.flatnonzero(wins)
            # best: highest warped bid, then highest gain, then weakest current winning bid, then lowest slot
            best = w[np.lexsort((idx[w], self.bids[idx[w]], -gain[w], -bid[w]))[0]]
            s = int(idx[best])
            self.path.insert(int(where[inverse[best]]), int(slot_task[s]))
            self.bundle.append(s)
            self.bundle_bids.append(float(bid[best]))
            self.bids[s] = float(bid[best])
            self.winners[s] = self.uav
            added += 1
        return added

    # ---- phase 2 ------------------------------------------------------------------------
    def message(self, t: int) -> BidMessage:
        self.stamps[self.uav] = t
        return BidMessage(self.uav, self.bids.copy(), self.winners.copy(), self.stamps.copy())

    def receive(self, msg: BidMessage, t: int) -> None:
        """Resolve every slot against one neighbour's message (``table1``), then merge timestamps."""
        i, k = self.uav, msg.sender
        yk, zk, sk = msg.bids, msg.winners, msg.stamps
        yi, zi, si = self.bids, self.winners, self.stamps
        # Where sender and receiver already agree every rule leaves the entry as it is.
        idx = np.flatnonzero((zk != zi) | (yk != yi))
        if idx.size:
            zk_, zi_ = zk[idx], zi[idx]
            sender = np.where(zk_ == k, _SELF, np.where(zk_ == i, _YOU, np.where(zk_ == NO_WINNER, _NONE, _THIRD)))
            receiver = np.where(zi_ == i, _SELF, np.where(zi_ == k, _YOU, np.where(
                zi_ == NO_WINNER, _NONE, np.where(zi_ == zk_, _SAME, _THIRD))))
            m = np.where(zk_ >= 0, zk_, 0)   # the UAV the sender names as winner
            q = np.where(zi_ >= 0, zi_, 0)   # the UAV the receiver names as winner
            flags = ((sk[m] > si[m]) * _M_NEWER + (si[m] > sk[m]) * _M_OLDER + (sk[q] > si[q]) * _Q_NEWER
                     + outbids(yk[idx], zk_, yi[idx], zi_) * _K_BETTER)
            action = _TABLE1[sender, receiver, flags]
            u, r = idx[action == _UPDATE], idx[action == _RESET]
            yi[u], zi[u] = yk[u], zk[u]
            yi[r], zi[r] = 0.0, NO_WINNER
        np.maximum(si, sk, out=si)
        si[k] = t

    def release_outbid(self) -> int:
        """Drop the first slot of the bundle this agent no longer wins and every slot after it."""
        lost = next((n for n, s in enumerate(self.bundle) if self.winners[s] != self.uav), None)
        if lost is None:
            return 0
        for s in self.bundle[lost + 1:]:
            if self.winners[s] == self.uav:
                self.bids[s], self.winners[s] = 0.0, NO_WINNER
        dropped = self.bundle[lost:]
        gone = {int(self.slots.task[s]) for s in dropped}
        self.bundle = self.bundle[:lost]
        self.bundle_bids = self.bundle_bids[:lost]
        self.path = [j for j in self.path if j not in gone]
        return len(dropped)


# ---------------------------------------------------------------- the network and the auction
def communication_graph(uavs: list[int], kind: str = "full", seed: int = 0,
                        edge_prob: float = 0.3) -> dict[int, list[int]]:
    """Neighbours of each agent (undirected): ``full``, ``ring`` (in id order) or ``random``
    (a random spanning tree plus each other edge with probability ``edge_prob``)."""
    if kind not in GRAPHS:
        raise InputError("cbba.graph", kind, f"expected one of {', '.join(GRAPHS)}")
    nb: dict[int, set[int]] = {u: set() for u in uavs}

    def link(a: int, b: int) -> None:
        if a != b:
            nb[a].add(b)
            nb[b].add(a)

    if kind == "full":
        for a in uavs:
            for b in uavs:
                link(a, b)
    elif kind == "ring":
        for i, a in enumerate(uavs):
            link(a, uavs[(i + 1) % len(uavs)])
    else:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xCBBA]))
        order = [uavs[i] for i in rng.permutation(len(uavs))]
        for i in range(1, len(order)):
            link(order[i], order[int(rng.integers(i))])
        for i, a in enumerate(uavs):
            for b in uavs[i + 1:]:
                if rng.random() < edge_prob:
                    link(a, b)
    return {u: sorted(v) for u, v in nb.items()}


def graph_diameter(neighbours: dict[int, list[int]]) -> int:
    """Longest shortest path (hops); raises ValueError on a disconnected graph."""
    best = 0
    for src in neighbours:
        dist = {src: 0}
        queue = deque([src])
        while queue:
            a = queue.popleft()
            for b in neighbours[a]:
                if b not in dist:
                    dist[b] = dist[a] + 1
                    queue.append(b)
        if len(dist) != len(neighbours):
            raise ValueError("communication graph is not connected")
        best = max(best, max(dist.values()))
    return best


@dataclass
class AuctionResult:
    agents: list[CbbaAgent]
    slots: SlotTable
    neighbours: dict[int, list[int]]
    rounds: int
    messages: int
    converged: bool
    round_bound: int
    diameter: int

    def info(self, graph: str) -> dict:
        return {"graph": graph, "agents": len(self.agents), "slots": len(self.slots),
                "diameter": self.diameter, "rounds": self.rounds, "messages": self.messages,
                "converged": self.converged, "round_bound": self.round_bound}


def agents_agree(agents: list[CbbaAgent]) -> bool:
    a0 = agents[0]
    return all(np.array_equal(a.winners, a0.winners) and np.array_equal(a.bids, a0.bids) for a in agents[1:])


def run_auction(timeline: CoalitionTimeline, graph: str = "full", discount: float = 0.95,
                bundle_limit: int | None = None, max_rounds: int | None = None, seed: int = 0,
                edge_prob: float = 0.3) -> AuctionResult:
    """The CBBA auction among the alive UAVs of ``timeline`` for the slots of its tasks to do."""
    inst = timeline.inst
    slots = SlotTable.for_tasks(inst, timeline.todo)
    uavs = [int(u) for u in np.flatnonzero(timeline.alive)]
    limit = len(slots) if bundle_limit is None else int(bundle_limit)
    agents = [CbbaAgent(u, inst, slots, timeline.pos[u], timeline.ready[u], timeline.t0, discount, limit)
              for u in uavs]
    neighbours = communication_graph(uavs, graph, seed, edge_prob) if uavs else {}
    diameter = graph_diameter(neighbours) if uavs else 0
    n_min = min(len(slots), len(uavs) * limit)
    bound = n_min * max(diameter, 1) + 1
    max_rounds = bound if max_rounds is None else int(max_rounds)
    rounds = messages = 0
    converged = not agents or len(slots) == 0
    while not converged and rounds < max_rounds:
        rounds += 1
        changed = sum(a.build_bundle() for a in agents) > 0
        outbox = {a.uav: a.message(rounds) for a in agents}
        for a in agents:
            y, z = a.bids.copy(), a.winners.copy()
            for k in neighbours[a.uav]:
                a.receive(outbox[k], rounds)
                messages += 1
            changed |= a.release_outbid() > 0
            changed |= not (np.array_equal(y, a.bids) and np.array_equal(z, a.winners))
        converged = not changed and agents_agree(agents)
    return AuctionResult(agents, slots, neighbours, rounds, messages, converged, bound, diameter)


# ---------------------------------------------------------------- the planner
@register("cbba")
class CbbaPlanner(OfflinePlanner):
    """CBBA over skill slots, run as a message-passing auction, then made into a deadlock-free plan."""

    name = "cbba"

    def __init__(self, graph: str = "full", discount: float = 0.95, bundle_limit: int | None = None,
                 max_rounds: int | None = None, edge_prob: float = 0.3):
        if graph not in GRAPHS:
            raise InputError("cbba.graph", graph, f"expected one of {', '.join(GRAPHS)}")
        if isinstance(discount, bool) or not isinstance(discount, (int, float)) or not 0.0 < discount < 1.0:
            raise InputError("cbba.discount", discount, "must be a number in (0, 1)")
        for name, v in (("bundle_limit", bundle_limit), ("max_rounds", max_rounds)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1):
                raise InputError(f"cbba.{name}", v, "must be None or an integer >= 1")
        if isinstance(edge_prob, bool) or not isinstance(edge_prob, (int, float)) or not 0.0 <= edge_prob <= 1.0:
            raise InputError("cbba.edge_prob", edge_prob, "must be a number in [0, 1]")
        self.graph = graph
        self.discount = float(discount)
        self.bundle_limit = None if bundle_limit is None else int(bundle_limit)
        self.max_rounds = None if max_rounds is None else int(max_rounds)
        self.edge_prob = float(edge_prob)
        self.last_auction: AuctionResult | None = None
        """The auction of the latest ``plan`` call (agents and their final views), for inspection."""

    def settings(self) -> dict:
        return {"graph": self.graph, "discount": self.discount, "bundle_limit": self.bundle_limit,
                "max_rounds": self.max_rounds, "edge_prob": self.edge_prob}

    def plan(self, instance: Instance, seed: int = 0, start: StartState | None = None) -> Plan:
        seed = check_seed(seed)
        t_begin = time.perf_counter()
        tl = CoalitionTimeline(instance, start)
        auction = run_auction(tl, self.graph, self.discount, self.bundle_limit, self.max_rounds, seed,
                              self.edge_prob)
        self.last_auction = auction
        t_auction = time.perf_counter() - t_begin
        conversion = commit_paths(tl, {a.uav: list(a.path) for a in auction.agents})
        return tl.plan({"planner": "cbba", "seed": seed, **auction.info(self.graph), **conversion,
                        "auction_time": t_auction, "solve_time": time.perf_counter() - t_begin})


def commit_paths(tl: CoalitionTimeline, paths: dict[int, list[int]]) -> dict:
    """Commit every task of ``tl`` following the UAVs' ``paths`` (rules in the module docstring)."""
    remaining = {u: list(p) for u, p in paths.items()}
    members_of: dict[int, set[int]] = {}
    for u, p in remaining.items():
        for j in p:
            members_of.setdefault(j, set()).add(u)
    pending = {j for j in members_of if j in tl.todo}
    stats = {"cycles_broken": 0, "repaired": 0, "unwon": 0, "redundant_dropped": 0}

    def coalition(j: int) -> tuple[float, list[int]]:
        arr = tl.arrivals(j)
        members = sorted(members_of.get(j, ()))
        if not tl.covers(j, members):
            members = tl.greedy_coalition(j, arr, members)
        members = tl.minimal_coalition(j, members, arr)
        return tl.start_of(j, members, arr), members

    def earliest(tasks) -> tuple[int, list[int]]:
        """The task of ``tasks`` with the earliest planned start (ties: lowest id), and its coalition."""
        best = min((coalition(j)[0], j) for j in tasks)[1]
        return best, coalition(best)[1]

    def commit(j: int, members: list[int]) -> None:
        won = members_of.get(j, set())
        if won and not tl.covers(j, won):
            stats["repaired"] += 1
        stats["redundant_dropped"] += len(won - set(members))
        tl.commit(j, members)
        for u in won:
            remaining[u].remove(j)

    while pending:
        heads = {p[0] for p in remaining.values() if p}
        ready = [j for j in heads if all(remaining[u][0] == j for u in members_of[j])]
        if not ready:
            stats["cycles_broken"] += 1
        j, members = earliest(ready or heads)
        commit(j, members)
        pending.remove(j)
    # tasks no agent won: after the others, earliest planned start first
    while tl.todo:
        stats["unwon"] += 1
        j, members = earliest(tl.todo)
        commit(j, members)
    return stats
