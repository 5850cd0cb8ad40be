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

Steps 1, 2 and 4 are the timing model every offline planner shares
(``coalition.CoalitionTimeline``: ``earliest_start``, ``book``); step 3 is the decoder's own.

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
from typing import TYPE_CHECKING

import numpy as np

from ..core.errors import InputError
from ..core.model import Instance
from ..core.simulator import StartState
from .base import OfflinePlanner, Plan, register
from .follow import evaluate_plan, online_end_time
from .coalition import CoalitionTimeline, check_seed

if TYPE_CHECKING:
    from pymoo.core.termination import Termination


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
    The timing (availability, arrivals, common starts, commits) is ``CoalitionTimeline``'s.
    """

    def __init__(self, instance: Instance, start: StartState | None = None):
        self.inst = instance
        self.timeline = CoalitionTimeline(instance, start)
        """The fleet's availability before any task is decoded."""
        self.tasks: list[int] = list(self.timeline.todo)

    @property
    def size(self) -> int:
        """Length of a priority order."""
        return len(self.tasks)

    # ------------------------------------------------------------------ one task
    def _coalition(self, tl: CoalitionTimeline, j: int) -> tuple[float, list[int]]:
        """(common start T, minimal coalition, sorted) for task j given the availability in ``tl``."""
        T, eligible = tl.earliest_start(j)
        if len(eligible) == 1:
            return T, eligible
        # greedy weighted set cover: most skills still needed per unit of time consumed
        ready = tl.ready.tolist()
        skills = tl.skill_rows
        rem = list(tl.req_rows[j])
        need = sum(rem)
        members: list[int] = []
        pool = list(eligible)
        while need:
            best, best_score = -1, -math.inf
            for u in pool:
                s = skills[u]
                gain = sum(1 for k, r in enumerate(rem) if s[k] and r)
                if gain == 0:
                    continue
                score = member_score(gain, T, ready[u])
                if score > best_score:
                    best, best_score = u, score
            members.append(best)
            pool.remove(best)
            s = skills[best]
            for k, r in enumerate(rem):
                if s[k] and r:
                    rem[k] -= 1
                    need -= 1
        # drop redundant members, most time consumed first
        return T, tl.drop_redundant(j, sorted(members, key=lambda w: ready[w]))

    # ------------------------------------------------------------------ whole plans
    def decode(self, order) -> Decoded:
        """Decode a priority order (a permutation of ``range(self.size)``)."""
        tl = self.timeline.copy()
        coalitions: dict[int, list[int]] = {}
        starts: dict[int, float] = {}
        for i in order:
            j = self.tasks[int(i)]
            T, members = self._coalition(tl, j)
            tl.book(j, members, T)
            coalitions[j] = members
            starts[j] = T
        # every alive UAV ends at its base, flying home from where it last is
        return Decoded(tl.sequences, coalitions, starts, tl.makespan())

    def nearest_order(self) -> list[int]:
        """Tasks by the earliest arrival of any UAV that can contribute (ties: lowest id)."""
        tl = self.timeline
        def first_arrival(i: int) -> float:
            j = self.tasks[i]
            return float(tl.arrivals(j)[tl.contributors[j]].min())
        return sorted(range(self.size), key=lambda i: (first_arrival(i), self.tasks[i]))

    def priority_order(self) -> list[int]:
        """The earliest-start dispatching order: repeatedly the task that can start first
        (ties: the one that finishes first, then the lowest id)."""
        tl = self.timeline.copy()
        dur = self.inst.task_dur
        left = list(range(self.size))
        order: list[int] = []
        while left:
            best = None
            for i in left:
                j = self.tasks[i]
                T, members = self._coalition(tl, j)
                key = (T, T + float(dur[j]), j)
                if best is None or key < best[0]:
                    best = (key, i, members)
            (T, _, j), i, members = best
            tl.book(j, members, T)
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
        check_seed(seed)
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
    # pymoo is imported here, not with the module: the decoder and ``dispatch`` do without it
    from pymoo.termination.collection import TerminationCollection
    from pymoo.termination.max_gen import MaximumGenerationTermination
    from pymoo.termination.max_time import TimeBasedTermination

    parts: list[Termination] = [MaximumGenerationTermination(n_gen)]
    if time_limit is not None:
        parts.append(TimeBasedTermination(time_limit))
    return TerminationCollection(*parts)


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

    def pick_online(self, k: int) -> tuple[Plan, float, float]:
        """Of the ``k`` best distinct plans scored (by cost, then the order scored), the one
        with the earliest ``online_end_time``: (plan, that time, its plan-mode cost)
        (search_plan's ``online_top``)."""
        from .simple import EarliestStartPlanner

        best = sorted(self._cost.items(), key=lambda kv: kv[1])[:k]  # stable: ties in the order scored
        fallback = EarliestStartPlanner()
        plans = [Plan([list(seq) for seq in seqs]) for seqs, _ in best]
        online, cost, i = min((online_end_time(self.decoder.inst, plan, fallback, start=self.start), cost, i)
                              for i, (plan, (_, cost)) in enumerate(zip(plans, best)))
        return plans[i], float(online), float(cost)


def search_plan(instance, seed: int, start, make_search, n_gen: int, time_limit: float | None,
                online_top: int = 0) -> "Plan":
    """The body of a search planner's ``plan`` (GA, PSO): decode, seed the search with the
    heuristic orders, run it (or solve exactly when there are at most ``EXACT_SIZE`` tasks),
    and return the best plan found with its info.

    ``make_search(fitness, size, seeds) -> (pymoo problem, pymoo algorithm)``.
    ``online_top`` K > 0: of the K best distinct plans scored, the one that ends first when
    the UAVs follow it under the online rules (from ``start`` when given)
    (``follow.online_end_time``, earliest-start fallback; ties to the better plan-mode cost,
    then to the one scored first). Plans of equal plan-mode cost can differ a lot there (a
    CCT countdown that expires while a partner is still on its way).
    """
    import time

    from pymoo.optimize import minimize

    from .coalition import check_seed

    seed = check_seed(seed)
    t0 = time.perf_counter()
    decoder = Decoder(instance, start)
    fitness = OrderFitness(decoder, start)
    size = decoder.size
    seeds = seed_orders(decoder)
    seed_cost = fitness(seeds[0])
    generations = 0
    if size <= EXACT_SIZE:
        solve_exactly(fitness, size)
    else:
        problem, algorithm = make_search(fitness, size, seeds)
        res = minimize(problem, algorithm, budget_termination(n_gen, time_limit), seed=seed, verbose=False)
        generations = int(res.algorithm.n_iter) - 1
    plan = fitness.plan()
    info = {"evaluations": fitness.evaluations, "simulations": fitness.simulations,
            "generations": generations, "best_cost": float(fitness.best_cost),
            "decoder_cost": float(seed_cost), "tasks_planned": size}
    if online_top:
        plan, online, cost = fitness.pick_online(online_top)
        info.update(online_top=int(online_top), online_end_time=online, plan_cost=cost)
    plan.info = {**info, "plan_time": time.perf_counter() - t0}
    return plan
