"""``ga``: a genetic algorithm (pymoo) over task priority orders, decoded by ``decoding.Decoder``.

Chromosome: a permutation of the tasks to plan (their priority order). Decoding: list
scheduling with earliest-start minimal coalitions (see ``decoding``); the decoded plan is
deadlock-free by construction. Fitness: ``evaluate_plan(...).cost``, the simulated
makespan plus ``t_limit`` per task not done (the one simulator, nominal parameters).

pymoo operators: ``PermutationRandomSampling`` (the initial population, whose first
members are the decoder's earliest-start dispatching order and a nearest-first order),
binary tournament selection, ``OrderCrossover``, ``InversionMutation``, duplicate
elimination, elitist survival of the best ``pop_size``.

Budget: ``n_gen`` generations of ``pop_size`` offspring (reproducible: the same seed gives
the same plan); ``time_limit`` (seconds) stops earlier, at a generation boundary, and then
the result depends on the machine's speed. The defaults take about 10-20 s per S1 instance
on the project's 2-core machines (see ``scripts/bench_metaheuristics.py``).

Problems with at most ``EXACT_SIZE`` tasks to plan are solved by trying every order.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymoo.algorithms.soo.nonconvex.ga import GA
from pymoo.core.problem import Problem
from pymoo.core.sampling import Sampling
from pymoo.operators.crossover.ox import OrderCrossover
from pymoo.operators.mutation.inversion import InversionMutation
from pymoo.operators.sampling.rnd import PermutationRandomSampling

from ..core.model import Instance
from ..core.simulator import StartState
from .base import OfflinePlanner, Plan, register
from .decoding import OrderFitness, check_budget_int, check_prob, check_time_limit, search_plan


class OrderProblem(Problem):
    """pymoo problem: minimise the fitness of a priority order (one objective, no constraints)."""

    def __init__(self, fitness: OrderFitness, size: int):
        super().__init__(n_var=size, n_obj=1, xl=0, xu=size - 1, vtype=int)
        self.fitness = fitness

    def _evaluate(self, X, out, *args, **kwargs):
        out["F"] = np.array([[self.fitness(x)] for x in X])  # (pop, 1)


class SeededPermutationSampling(Sampling):
    """``PermutationRandomSampling`` with its first rows replaced by given orders."""

    def __init__(self, seeds: list[list[int]]):
        super().__init__()
        self.seeds = seeds

    def _do(self, problem, n_samples, *args, random_state=None, **kwargs):
        X = PermutationRandomSampling()._do(problem, n_samples, random_state=random_state)
        for i, order in enumerate(self.seeds[:n_samples]):
            X[i] = order
        return X


def inversion_mutation(prob: float) -> InversionMutation:
    """pymoo's inversion mutation applied to an offspring with probability ``prob``.

    pymoo 0.6.2 draws the probability twice (``InversionMutation._do`` per row, then again
    in ``Mutation.do``), so its ``prob`` acts as prob**2; the square root undoes that
    (``tests/test_ga_pso.py`` measures the rate, and fails if pymoo changes this)."""
    return InversionMutation(prob=math.sqrt(prob))


@register("ga")
class GaPlanner(OfflinePlanner):
    """Genetic algorithm over priority orders (module docstring). Options:

    - ``pop_size``: individuals per generation (>= 4), also offspring per generation;
    - ``n_gen``: generations (>= 1), counting the initial population as the first;
    - ``time_limit``: seconds (None: no limit; set it and runs are no longer reproducible);
    - ``crossover_prob``: probability that a mating applies OX (else the parents are copied);
    - ``mutation_prob``: probability that an offspring gets an inversion;
    - ``online_top``: K > 0: of the K best plans found, the one the UAVs' own following under
      the online rules ends first (``decoding.search_plan``; 0, the default: the best plan).
    The run's seed is ``plan(..., seed)``. Budget and probabilities were compared on training
    seeds of S1 and S2 at about 5000 evaluations: pop_size 25-100 and mutation_prob
    0.04-0.81 all landed within noise of each other (about 1% on the mean makespan).
    """

    name = "ga"

    def __init__(self, pop_size: int = 100, n_gen: int = 100, time_limit: float | None = None,
                 crossover_prob: float = 0.9, mutation_prob: float = 0.25, online_top: int = 0):
        self.online_top = check_budget_int("online_top", online_top, 0)
        self.pop_size = check_budget_int("pop_size", pop_size, 4)
        self.n_gen = check_budget_int("n_gen", n_gen, 1)
        self.time_limit = check_time_limit(time_limit)
        self.crossover_prob = check_prob("crossover_prob", crossover_prob)
        self.mutation_prob = check_prob("mutation_prob", mutation_prob)

    def settings(self) -> dict[str, Any]:
        s = {"pop_size": self.pop_size, "n_gen": self.n_gen, "time_limit": self.time_limit,
             "crossover_prob": self.crossover_prob, "mutation_prob": self.mutation_prob}
        if self.online_top:
            s["online_top"] = self.online_top
        return s

    def plan(self, instance: Instance, seed: int, start: StartState | None = None) -> Plan:
        def make_search(fitness, size, seeds):
            return OrderProblem(fitness, size), GA(
                pop_size=self.pop_size,
                sampling=SeededPermutationSampling(seeds),
                crossover=OrderCrossover(prob=self.crossover_prob),
                mutation=inversion_mutation(self.mutation_prob),
                eliminate_duplicates=True,
            )

        return search_plan(instance, seed, start, make_search, self.n_gen, self.time_limit, self.online_top)

