"""``pso``: particle swarm optimisation (pymoo) over random keys, decoded by ``decoding.Decoder``.

A particle is a vector of task priorities in [0, 1]^k (k = tasks to plan); its priority
order is the argsort of the keys (``order_from_keys``), decoded exactly as GA's
permutations are (list scheduling with earliest-start minimal coalitions; deadlock-free).
Fitness: ``evaluate_plan(...).cost``, the simulated makespan plus ``t_limit`` per task
not done (the one simulator, nominal parameters).

pymoo's ``PSO``: adaptive inertia and acceleration (Zhan et al.'s fuzzy strategy), velocity
clamped to ``max_velocity_rate`` of the key range, the global best perturbed by polynomial
mutation every iteration. The initial swarm is ``FloatRandomSampling`` with its first
particles set to the keys of the decoder's earliest-start and nearest-first orders.

Budget: ``n_gen`` iterations of ``pop_size`` particles (reproducible: the same seed gives
the same plan); ``time_limit`` (seconds) stops earlier, at an iteration boundary, and then
the result depends on the machine's speed. The defaults take about 10-20 s per S1 instance
on the project's 2-core machines (see ``scripts/bench_metaheuristics.py``).

Problems with at most ``EXACT_SIZE`` tasks to plan are solved by trying every order.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pymoo.algorithms.soo.nonconvex.pso import PSO
from pymoo.core.problem import Problem
from pymoo.core.sampling import Sampling
from pymoo.operators.sampling.rnd import FloatRandomSampling

from ..core.model import Instance
from ..core.simulator import StartState
from .base import OfflinePlanner, Plan, register
from .decoding import (OrderFitness, check_budget_int, check_prob, check_time_limit, keys_from_order, order_from_keys,
                       search_plan)


class KeyProblem(Problem):
    """pymoo problem: minimise the fitness of the priority order of a random-key vector."""

    def __init__(self, fitness: OrderFitness, size: int):
        super().__init__(n_var=size, n_obj=1, xl=0.0, xu=1.0)
        self.fitness = fitness

    def _evaluate(self, X, out, *args, **kwargs):
        out["F"] = np.array([[self.fitness(order_from_keys(x))] for x in X])  # (swarm, 1)


class SeededKeySampling(Sampling):
    """``FloatRandomSampling`` with its first rows set to the keys of given orders."""

    def __init__(self, seeds: list[list[int]]):
        super().__init__()
        self.seeds = seeds

    def _do(self, problem, n_samples, *args, random_state=None, **kwargs):
        X = FloatRandomSampling()._do(problem, n_samples, random_state=random_state)
        for i, order in enumerate(self.seeds[:n_samples]):
            X[i] = keys_from_order(order, problem.n_var)
        return X


@register("pso")
class PsoPlanner(OfflinePlanner):
    """Particle swarm over random keys (module docstring). Options:

    - ``pop_size``: particles (>= 2);
    - ``n_gen``: iterations (>= 1), counting the initial swarm as the first;
    - ``time_limit``: seconds (None: no limit; set it and runs are no longer reproducible);
    - ``max_velocity_rate``: velocity clamp, a fraction of the key range (0, 1].
    The run's seed is ``plan(..., seed)``. Compared on training seeds of S1 and S2 at about
    5000 evaluations: swarms of 25-100 and a clamp of 0.2 or 0.5 landed within noise of each
    other (about 1% on the mean makespan).
    """

    name = "pso"

    def __init__(self, pop_size: int = 50, n_gen: int = 200, time_limit: float | None = None,
                 max_velocity_rate: float = 0.2):
        self.pop_size = check_budget_int("pop_size", pop_size, 2)
        self.n_gen = check_budget_int("n_gen", n_gen, 1)
        self.time_limit = check_time_limit(time_limit)
        self.max_velocity_rate = check_prob("max_velocity_rate", max_velocity_rate)
        if self.max_velocity_rate == 0.0:
            from ..core.errors import InputError
            raise InputError("max_velocity_rate", max_velocity_rate, "must be in (0, 1]: particles must move")

    def settings(self) -> dict[str, Any]:
        return {"pop_size": self.pop_size, "n_gen": self.n_gen, "time_limit": self.time_limit,
                "max_velocity_rate": self.max_velocity_rate}

    def plan(self, instance: Instance, seed: int, start: StartState | None = None) -> Plan:
        def make_search(fitness, size, seeds):
            return KeyProblem(fitness, size), PSO(pop_size=self.pop_size, sampling=SeededKeySampling(seeds),
                                                  max_velocity_rate=self.max_velocity_rate)

        return search_plan(instance, seed, start, make_search, self.n_gen, self.time_limit)
