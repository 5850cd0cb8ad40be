"""The one decoder of the metaheuristics: a task priority order -> an offline plan.

GA searches over permutations, PSO over random keys (``order_from_keys``); both decode
with ``decode`` and score the plan with the one simulator (``evaluate_plan``).

Decoding is list scheduling. Each UAV has an availability: the time it is free and where
(at t = 0 its base; on a residual problem the ``StartState``'s ``uav_ready``/``uav_pos``).
The tasks are taken one by one in priority order; for task j:

1. every alive UAV that still adds a skill j needs gets an arrival time: its free time plus
   the flight from where it is to j at nominal speed;
2. the common start T is the earliest instant at which the UAVs arrived by then cover r_j
   (sort by arrival, take the shortest covering prefix). Every coalition drawn from that
   prefix starts at exactly T: no other choice starts j earlier;
3. among those UAVs a coalition is chosen by greedy set cover that prefers UAVs whose
   time it consumes least (T - free time: a UAV already busy until shortly before T loses
   little, an idle one loses its chance to do something else), then redundant members are
   dropped, so the coalition is minimal: a task starts only when all its members are there,
   which is exactly what the decoder assumed;
4. the members are busy until T + q_j at j's position; j is appended to their sequences.

A decoded plan cannot deadlock in the simulator: every sequence follows the one global
order, so the earliest unfinished task of that order always has all its members either
there or on their way. With nominal parameters the simulator reproduces the decoder's
times exactly (``Decoded.makespan`` agrees with ``evaluate_plan`` up to rounding); the
fitness is nevertheless always the simulator's, never the decoder's estimate.

``priority_order`` is the constructive seed: repeatedly the task that could start earliest
(the decoder's own rule applied to every task left), so decoding it gives an
earliest-start dispatching plan, the natural "nearest first" order of this decoder.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from pymoo.core.termination import Termination
from pymoo.termination.collection import TerminationCollection
from pymoo.termination.max_gen import MaximumGenerationTermination
from pymoo.termination.max_time import TimeBasedTermination

from ..core.errors import InputError
from ..core.model import Instance
from ..core.simulator import StartState
from .base import OfflinePlanner, Plan, evaluate_plan, register


def member_score(gain: int, start: float, ready: float) -> float:
    """Greedy set-cover score of a UAV for a coalition starting at ``start``: skills still
    needed that it adds, per unit of its time the task consumes (``start - ready``; the
    epsilon ranks UAVs that lose no time at all first, by gain). Alternatives tried on
    training seeds (idle time ``start - arrival``, first come first served, +1 in the
    denominator, most gain then latest ready) made no difference beyond noise after GA."""
    return gain / (start - ready + 1e-6)


@dataclass(frozen=True)
class Decoded:
    """A decoded plan with the decoder's own timing (nominal parameters)."""

    sequences: list[list[int]]
    """(n) task ids per UAV, in visiting order."""
    coalitions: dict[int, list[int]]
    """task id -> its members (minimal: no member can be dropped)."""
    start_times: dict[int, float]
    """task id -> common start T."""
    makespan: float
    """Last return to base, as the decoder times it (the simulator's is the one to trust)."""


class Decoder:
    """Decodes priority orders of one (possibly residual) problem; build once, decode often.

    ``tasks`` are the tasks to plan: the open ones (all at t = 0) that the alive fleet can
    cover; an uncoverable task is failed by the simulator at once, so it is left out.
    A priority order is a permutation of ``range(len(tasks))`` (positions in ``tasks``).
    """

    def __init__(self, instance: Instance, start: StartState | None = None):
        inst = instance
        self.inst = inst
        n, p = inst.n, inst.p
        if start is None:
            ready = np.zeros(n)
            pos = np.asarray(inst.uav_base, dtype=np.float64)
            alive = np.ones(n, dtype=bool)
            open_ = np.ones(p, dtype=bool)
            t0 = 0.0
        else:
            t0 = float(start.t)
            ready = np.maximum(np.asarray(start.uav_ready, dtype=np.float64), t0)
            pos = np.asarray(start.uav_pos, dtype=np.float64).reshape(n, inst.dim)
            alive = np.asarray(start.alive, dtype=bool)
            open_ = np.asarray(start.task_open, dtype=bool)
        skills = inst.uav_skills
        fleet = skills[alive].sum(axis=0)
        coverable = np.all(inst.task_req <= fleet, axis=1)
        self.tasks: list[int] = [int(j) for j in np.flatnonzero(open_ & coverable)]
        self.uavs: list[int] = [int(u) for u in np.flatnonzero(alive)]
        self.t0 = t0
        self.ready0: list[float] = [float(x) for x in ready]
        speed = inst.uav_speed
        tp = inst.task_pos
        # Flight times at nominal speed, computed as the simulator does (norm / speed).
        # loc p = the UAV's starting point; loc j < p = task j.
        self.fly = [[[0.0] * p for _ in range(p + 1)] for _ in range(n)]   # (n, p+1, p)
        self.home = [[0.0] * (p + 1) for _ in range(n)]                    # (n, p+1)
        for u in self.uavs:
            base = inst.uav_base[u]
            for j in range(p):
                self.fly[u][p][j] = float(np.linalg.norm(tp[j] - pos[u])) / speed[u]
                self.home[u][j] = float(np.linalg.norm(base - tp[j])) / speed[u]
                for k in range(p):
                    self.fly[u][k][j] = float(np.linalg.norm(tp[j] - tp[k])) / speed[u]
            self.home[u][p] = float(np.linalg.norm(base - pos[u])) / speed[u]
        self.skills: list[tuple[int, ...]] = [tuple(int(x) for x in row) for row in skills]
        self.req: list[tuple[int, ...]] = [tuple(int(x) for x in row) for row in inst.task_req]
        self.dur: list[float] = [float(x) for x in inst.task_dur]
        self.d = inst.d

    @property
    def size(self) -> int:
        """Length of a priority order."""
        return len(self.tasks)

    # ------------------------------------------------------------------ one task
    def _coalition(self, j: int, ready: list[float], loc: list[int]) -> tuple[float, list[int]]:
        """(common start T, minimal coalition) for task j given each UAV's availability."""
        req = self.req[j]
        cand = []
        for u in self.uavs:
            s = self.skills[u]
            if any(s[k] and req[k] for k in range(self.d)):
                cand.append((ready[u] + self.fly[u][loc[u]][j], u))
        cand.sort()
        # shortest covering prefix -> T
        rem = list(req)
        need = sum(rem)
        cut = 0
        for cut, (arr, u) in enumerate(cand, start=1):
            s = self.skills[u]
            for k in range(self.d):
                if s[k] and rem[k]:
                    rem[k] -= 1
                    need -= 1
            if need == 0:
                break
        T = cand[cut - 1][0]
        eligible = cand[:cut]
        while cut < len(cand) and cand[cut][0] <= T:  # arrival ties at T are eligible too
            eligible.append(cand[cut])
            cut += 1
        if len(eligible) == 1:
            return T, [eligible[0][1]]
        # greedy weighted set cover: most skills still needed per unit of time consumed
        rem = list(req)
        need = sum(rem)
        members: list[int] = []
        pool = [u for _, u in eligible]
        while need:
            best, best_score = -1, -math.inf
            for u in pool:
                s = self.skills[u]
                gain = sum(1 for k in range(self.d) if s[k] and rem[k])
                if gain == 0:
                    continue
                score = member_score(gain, T, ready[u])
                if score > best_score:
                    best, best_score = u, score
            members.append(best)
            pool.remove(best)
            s = self.skills[best]
            for k in range(self.d):
                if s[k] and rem[k]:
                    rem[k] -= 1
                    need -= 1
        # drop redundant members, most time consumed first
        if len(members) > 1:
            for u in sorted(members, key=lambda w: ready[w]):
                rest = [w for w in members if w != u]
                if self._covers(rest, req):
                    members = rest
        return T, sorted(members)

    def _covers(self, members: list[int], req: tuple[int, ...]) -> bool:
        for k in range(self.d):
            if req[k] and sum(self.skills[u][k] for u in members) < req[k]:
                return False
        return True

    # ------------------------------------------------------------------ whole plans
    def decode(self, order) -> Decoded:
        """Decode a priority order (a permutation of ``range(self.size)``)."""
        inst = self.inst
        p = inst.p
        ready = list(self.ready0)
        loc = [p] * inst.n
        sequences: list[list[int]] = [[] for _ in range(inst.n)]
        coalitions: dict[int, list[int]] = {}
        starts: dict[int, float] = {}
        for i in order:
            j = self.tasks[int(i)]
            T, members = self._coalition(j, ready, loc)
            end = T + self.dur[j]
            for u in members:
                ready[u] = end
                loc[u] = j
                sequences[u].append(j)
            coalitions[j] = members
            starts[j] = T
        # every alive UAV ends at its base, flying home from where it last is
        makespan = max((ready[u] + self.home[u][loc[u]] for u in self.uavs), default=self.t0)
        return Decoded(sequences, coalitions, starts, makespan)

    def nearest_order(self) -> list[int]:
        """Tasks by the earliest arrival of any UAV that can contribute (ties: lowest id)."""
        p = self.inst.p
        def first_arrival(i: int) -> float:
            j = self.tasks[i]
            req = self.req[j]
            return min(self.ready0[u] + self.fly[u][p][j] for u in self.uavs
                       if any(self.skills[u][k] and req[k] for k in range(self.d)))
        return sorted(range(self.size), key=lambda i: (first_arrival(i), self.tasks[i]))

    def priority_order(self) -> list[int]:
        """The earliest-start dispatching order: repeatedly the task that can start first
        (ties: the one that finishes first, then the lowest id)."""
        p = self.inst.p
        ready = list(self.ready0)
        loc = [p] * self.inst.n
        left = list(range(self.size))
        order: list[int] = []
        while left:
            best = None
            for i in left:
                j = self.tasks[i]
                T, members = self._coalition(j, ready, loc)
                key = (T, T + self.dur[j], j)
                if best is None or key < best[0]:
                    best = (key, i, members)
            (T, end, j), i, members = best
            for u in members:
                ready[u] = end
                loc[u] = j
            order.append(i)
            left.remove(i)
        return order


def order_from_keys(keys: np.ndarray) -> np.ndarray:
    """Random-key decoding: the priority order is the stable argsort of the keys (lowest first)."""
    return np.argsort(np.asarray(keys), kind="stable")


def keys_from_order(order, size: int) -> np.ndarray:
    """Random keys in [0, 1) whose ``order_from_keys`` is ``order``."""
    keys = np.empty(size)
    keys[np.asarray(order, dtype=np.int64)] = (np.arange(size) + 0.5) / size
    return keys


@register("dispatch")
class DispatchPlanner(OfflinePlanner):
    """Decoder only, no search: the plan of the earliest-start dispatching order
    (``Decoder.priority_order``). The constructive seed of GA and PSO, and their floor."""

    name = "dispatch"

    def plan(self, instance: Instance, seed: int = 0, start: StartState | None = None) -> Plan:
        check_budget_int("seed", seed, 0)
        check_start(instance, start)
        decoder = Decoder(instance, start)
        decoded = decoder.decode(decoder.priority_order())
        return Plan(decoded.sequences, {"decoder_makespan": decoded.makespan, "tasks_planned": decoder.size})


# ---------------------------------------------------------------------- shared by GA and PSO
EXACT_SIZE = 4
"""Up to this many tasks to plan, every priority order is tried (at most 24) instead of a search."""


def seed_orders(decoder: Decoder) -> list[list[int]]:
    """Constructive starting points of a search: the earliest-start dispatching order, then
    nearest first, without duplicates."""
    out: list[list[int]] = []
    for order in (decoder.priority_order(), decoder.nearest_order()):
        if order not in out:
            out.append(order)
    return out


def solve_exactly(fitness: "OrderFitness", size: int) -> None:
    """Score every order of a tiny problem (the best ends up in ``fitness.best_order``)."""
    for order in itertools.permutations(range(size)):
        fitness(order)


def budget_termination(n_gen: int, time_limit: float | None) -> Termination:
    """pymoo termination: after ``n_gen`` generations, or ``time_limit`` seconds if given."""
    parts: list[Termination] = [MaximumGenerationTermination(n_gen)]
    if time_limit is not None:
        parts.append(TimeBasedTermination(time_limit))
    return TerminationCollection(*parts)


def check_start(instance: Instance, start: StartState | None) -> None:
    """Shapes and values of a residual start state; raises ``InputError`` naming the field."""
    if start is None:
        return
    if not isinstance(start, StartState):
        raise InputError("start", type(start).__name__, "expected a StartState or None")
    if isinstance(start.t, bool) or not isinstance(start.t, (int, float, np.integer, np.floating)) \
            or not math.isfinite(start.t) or start.t < 0:
        raise InputError("start.t", start.t, "must be a finite number >= 0")
    n, p = instance.n, instance.p
    for name, shape in (("uav_pos", (n, instance.dim)), ("uav_ready", (n,)), ("alive", (n,)), ("task_open", (p,))):
        a = np.asarray(getattr(start, name))
        if a.shape != shape:
            raise InputError(f"start.{name}", a.shape, f"expected shape {shape}")
    alive = np.asarray(start.alive, dtype=bool)
    for name in ("uav_pos", "uav_ready"):
        a = np.asarray(getattr(start, name), dtype=np.float64)[alive]
        if not np.all(np.isfinite(a)):
            raise InputError(f"start.{name}", a.tolist(), "values of alive UAVs must be finite")


def check_prob(name: str, value) -> float:
    """Option check: a probability in [0, 1]."""
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, (bool, np.bool_)) \
            or not 0.0 <= float(value) <= 1.0:
        raise InputError(name, value, "must be a probability in [0, 1]")
    return float(value)


def check_budget_int(name: str, value, lo: int):
    """Option check: an integer >= lo (bools refused)."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)) or value < lo:
        raise InputError(name, value, f"must be an integer >= {lo}")
    return int(value)


def check_time_limit(value):
    """Option check: None or a finite number of seconds > 0."""
    if value is None:
        return None
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, (bool, np.bool_)) \
            or not math.isfinite(value) or value <= 0:
        raise InputError("time_limit", value, "must be None or a finite number of seconds > 0")
    return float(value)


class OrderFitness:
    """The fitness of a priority order: ``evaluate_plan(decoded plan).cost`` (the one simulator).

    Different orders often decode to the same plan; the simulated cost is memoised by plan,
    so ``evaluations`` (orders scored) can exceed ``simulations`` (plans simulated). The best
    order ever scored is kept (lowest cost; the first found on ties).
    """

    def __init__(self, decoder: Decoder, start: StartState | None = None):
        self.decoder = decoder
        self.start = start
        self.evaluations = 0
        self._cost: dict[tuple, float] = {}
        self.best_cost = math.inf
        self.best_order: list[int] | None = None

    @property
    def simulations(self) -> int:
        return len(self._cost)

    def __call__(self, order) -> float:
        order = [int(i) for i in order]
        decoded = self.decoder.decode(order)
        key = tuple(tuple(s) for s in decoded.sequences)
        cost = self._cost.get(key)
        if cost is None:
            cost = evaluate_plan(self.decoder.inst, Plan(decoded.sequences), self.start).cost
            self._cost[key] = cost
        self.evaluations += 1
        if cost < self.best_cost:
            self.best_cost, self.best_order = cost, order
        return cost

    def plan(self, order=None):
        """The ``Plan`` of ``order`` (default: the best order scored)."""
        order = self.best_order if order is None else order
        return Plan(self.decoder.decode(order).sequences)
