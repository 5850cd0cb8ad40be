"""``cpsat``: an exact CP-SAT (OR-Tools) model of the whole problem, minimising the makespan.

The model is the problem of paper section 3 as the simulator states it (one coalition per
task covering its requirement, all members present at one common start time, each UAV's
route from its start back to its base, makespan = last UAV back), solved up to a time limit.
The planner returns each UAV's tasks in start-time order; the simulator re-times the plan.

Data. U = UAVs in the model (all, or ``start.alive``), J = tasks in the model (all, or the
open ones of ``start.task_open``; open tasks the UAVs in U cannot cover are left out and
listed in ``info["uncoverable_tasks"]``). UAV u *contributes* to task j when it has a skill
j requires (``skills_u . [r_j > 0] > 0``); only contributors are candidate members (a
non-contributor in a coalition never shortens a schedule: dropping it only removes a stop
from its route, and by the triangle inequality a route with a stop less is no longer).

Integer time (scaling). Every time is in ticks of 1/``scale`` time units, rounded UP: ready
times, travel times ceil(scale * distance / speed) and durations ceil(scale * q). So every
integer schedule of the model is feasible in continuous time (each UAV only ever waits a
little longer), and its makespan in ticks / scale is an upper bound on what that plan takes.

Variables.
- ``S[j]`` (ticks): common start time of task j; ``makespan`` (ticks), the objective.
- ``x[u, j]`` (bool, contributors only): u is in the coalition of j.
- per UAV a circuit over node 0 (its depot: leaving its start position at its ready time,
  coming home to its base) and its candidate tasks: ``arc[u, i, j]`` (bool) = u flies
  from i straight to j; the self-loop of task j is ``not x[u, j]``, the depot's self-loop
  ``idle[u]`` means u does no task.

Constraints.
- coverage: for each task j and skill k, sum_u x[u, j] * skills[u, k] >= r[j, k];
- route: ``AddCircuit`` per UAV (one tour through its depot and the tasks it joins);
- travel and waiting, per chosen arc: depot -> j: S[j] >= ready_u + tt(start_u, j);
  i -> j: S[j] >= S[i] + q_i + tt_u(i, j); j -> depot: makespan >= S[j] + q_j + tt_u(j, base_u).
  As all members of j share S[j], they all wait for the last arrival; as q > 0 the starts
  along a route increase, so a UAV's tasks never overlap;
- every UAV goes home: makespan >= ready_u + tt(start_u, base_u);
- redundant, for propagation and the LP: x[u, j] => S[j] >= ready_u + tt(start_u, j) and
  makespan >= S[j] + q_j + tt_u(j, base_u); per UAV, makespan >= ready_u + (travel of its
  chosen arcs) + (durations of its tasks); per task j and required skill k, S[j] is at
  least the r[j, k]-th earliest arrival of a UAV with skill k, and makespan >= S[j] + q_j +
  the r[j, k]-th shortest flight home of those UAVs;
- symmetry: UAVs that are interchangeable (same type, start position and ready time: at
  t = 0 every UAV of a type) have their membership rows x[u, .] in lexicographically
  decreasing order (``symmetry_breaking``);
- optional (``minimal_coalitions``): every member is needed, i.e. it has a skill that the
  coalition supplies exactly as much as required. Off by default: instead, members whose
  removal keeps the requirement covered are dropped from the plan after solving (which keeps
  the integer schedule feasible, with the same start times).

Hints (warm start). Before the solve, the plans of fast constructions and two short
searches are turned into complete feasible integer solutions of the model: the
``hint_planners`` (default: greedy's episode, CCT on, as ``run_episode`` runs it; the plans
of ``dispatch`` (the decoder's earliest-start dispatching), ``mmfa``, ``ha``, ``cbba``, and
short ``ga`` and ``pso`` runs), all through the public planner API
(``get_planner(name).plan(instance, seed, start)``), with the same seed and from ``start``
too. Each plan is executed by the one simulator (plan mode, nominal parameters, as
``evaluate_plan`` does); the coalitions and the order in which its tasks started give each
UAV's route, members that bring no needed skill are left out (they are not in the model)
and redundant members dropped, the start times are recomputed in ticks (earliest start
along those routes: a feasible integer schedule, see Integer time), and interchangeable
UAVs' routes are sorted to obey the symmetry breaking. A plan that deadlocks or leaves a
task undone gives no hint; a hint planner that raises is skipped (``info["hint_errors"]``).
The solution of least integer makespan (the first listed on ties) is the CP-SAT hint, and
its makespan caps the horizon (a tight horizon matters: the LP relaxes every enforced
precedence with it as big-M; CP-SAT then only looks for solutions at least as good). If
CP-SAT found the capped model infeasible (it cannot: the hint is feasible), it is solved
again with the safe horizon. When CP-SAT finds no solution in time, the best hint is the
plan (``info["fallback"]``: its planner). Why two searches: CP-SAT's neighbourhood search
improves the schedule it starts from but stays near it. On S1-003, hinted with GA's plan
(25.63 in ticks) it ended at 25.62 after 48 s, hinted with PSO's (25.22) at 24.88; on S1-001
the GA-only hint did better (14.78 against 14.93 with both), but over S1 the two starting
points paid off more than the 9 s they take from CP-SAT. On a quiet machine both searches
finish their default generation budgets within their shares, so the hints are then the very
plans of the ``ga`` and ``pso`` baselines (same seed) and CP-SAT's result is never worse
than either; ``info["hint_generations"]`` says how far each got.

Time budget. ``time_limit`` (wall clock) bounds the whole ``plan`` call, not only CP-SAT:
1. the constructions greedy, dispatch, mmfa, ha and cbba (a few tenths of a second on
   S1/S2 in all);
2. the searches, GA then PSO (their default operators, population and seed, cut by their own
   ``time_limit``): GA until ``ga_share`` x ``time_limit`` after the hints began, PSO until
   (``ga_share`` + ``pso_share``) x ``time_limit`` (defaults 0.15 and 0.15: with 60 s about
   9 s each, with 30 s 4.5 s each; what the constructions took is taken from GA, a GA that
   overran from PSO). Each stops at a generation boundary after its limit (at most its
   default number of generations); one left with less than ``GA_MIN_BUDGET`` = 1 s is not
   run (so neither runs with ``time_limit`` below about 6.7 s, or with its share 0);
3. building the model, then CP-SAT with ``max_time_in_seconds`` = what is left minus a
   reserve of min(3 s, 5 % of ``time_limit``) for extracting the solution, the polish and
   the re-timing (CP-SAT on a loaded machine may take a moment past its limit to stop).
``info["hint_time"]`` and ``info["solve_limit"]`` record the split, ``plan_time`` the total.
With 60 s on the shared 2-core machine, the call took about 57 s of wall clock.

Search. ``num_workers`` CP-SAT threads (default 8). With ``lns_focus`` (default on, and at
least 4 workers) only 3 of them run full-problem searches, those that found the solutions
or raised the bound in CP-SAT's logs of S1 runs:
``max_lp`` and ``reduced_costs`` (they raise the lower bound: the LP with circuit cuts) and
``quick_restart_no_lp`` (fast restarts from the hint); the other threads run CP-SAT's large
neighbourhood search (random, graph, routing-path and RINS neighbourhoods) and its local
search around the incumbent, which improve the hinted schedule. CP-SAT's default portfolio
(``lns_focus`` off) runs 7 full searches on 8 workers and leaves LNS one thread: on the
2-core machine the LNS workers then got about 8 neighbourhoods each in 60 s.

Polish. After the solve, CP-SAT's best solution and every hint solution (all of them valid
plans of the same model) are re-timed by the simulator (``evaluate_plan``), and the plan
returned is the one of least re-timed cost (CP-SAT's on ties, then the least integer
makespan). ``info["source"]`` says whose plan it is ("cpsat" or the hint planner's name);
``info["status"]`` stays CP-SAT's (OPTIMAL means the integer model is solved whatever the
source; a hint can still re-time a little below CP-SAT's optimum: re-timing starts tasks as
soon as they are covered and drops the rounding); ``objective`` and ``gap`` are those of the
plan returned, ``cpsat_objective`` that of CP-SAT's own best.

Re-timing. The simulator starts a task the moment the members present cover it; a planned
member arriving later is no longer needed and moves on. Every event of the re-timed plan is
therefore no later than in the integer schedule, and the re-timed makespan is at most
``info["objective"]`` (checked by the tests against a brute-force optimum too).

Lower bound. ``info["model_bound"]`` is CP-SAT's proven bound on the integer model
(best_objective_bound / scale). Rounding up lengthens every chain of the schedule
(ready time, then legs and durations along the tasks it passes, then the flight home) by
less than 2 |J| + 2 ticks, so the integer optimum is below scale * OPT + 2 |J| + 2 and
``info["lower_bound"]`` = (bound - 2 |J| - 2) / scale, floored at the trivial bound
max_u ready_u + |start_u - base_u| / speed_u, is a proven lower bound on the continuous
optimum OPT: no plan, whoever made it, re-times below it. Status OPTIMAL means the integer
model is solved to optimality; OPT is then within (2 |J| + 2) / scale of the objective.

``Plan.info``: ``status`` (OPTIMAL / FEASIBLE / UNKNOWN), ``objective`` (makespan of the
integer schedule, time units), ``lower_bound``, ``model_bound``, ``gap`` ((objective -
lower_bound) / objective), ``wall_time`` (CP-SAT's, s), ``plan_time`` (everything, s),
``num_workers``, ``time_limit``, ``scale``, ``hints`` (each hint planner's integer
makespan in time units, None: no hint), ``hint_source`` and ``hint_objective`` (the hinted
one), ``hint_time`` (s, building the hints), ``solve_limit`` (s, CP-SAT's time limit),
``hint_generations`` (GA's and PSO's, as their ``Plan.info`` says),
``cpsat_objective`` (CP-SAT's best, when it found one), ``source`` and ``retimed_costs``
(the polish: each candidate's re-timed cost), ``coalitions`` (members of each task, by task
id), ``uncoverable_tasks``, ``num_conflicts``, ``retimed_makespan`` (``evaluate_plan``: the
simulator's makespan of the plan; None unless every open task got done), ``retimed_cost``
(evaluate_plan's cost: makespan plus t_limit per open task not done), ``fallback`` and
``hint_errors`` (only when used).

Options (constructor keywords, ``get_planner("cpsat", ...)``): ``time_limit`` (s, wall
clock, the whole call, default 30), ``num_workers`` (default 8; with 2 workers CP-SAT runs
no bound-proving workers), ``lns_focus`` (default on, see Search), ``hint`` (warm start,
default on), ``hint_planners`` (default ``HINT_PLANNERS``: greedy, dispatch, mmfa, ha,
cbba, ga, pso; any subset), ``ga_share`` and ``pso_share`` (fractions of ``time_limit`` for
the GA and PSO hints, each in [0, 0.4], default 0.15 each), ``scale`` (ticks per time unit,
default 1000), ``symmetry_breaking`` (default on), ``minimal_coalitions`` (default off), ``log`` (CP-SAT
search log to stdout). ``plan(instance, seed)`` passes ``seed`` to CP-SAT's
``random_seed`` and to the hint planners. With several workers and a wall-clock limit, a
run that stops on the limit may return a different plan each time (the GA and PSO hints,
cut by time, too); proven optima are stable.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.model import Instance
from ..core.simulator import StartState
from .base import OfflinePlanner, Plan, get_planner, register
from .cpsat_hints import _greedy_solution, _plan_solution
from .cpsat_model import _Model
from .cpsat_residual import _drop_redundant, _no_task_makespan, _residual, _Residual, _Solution, _ticks_to_time
from .follow import evaluate_plan


HINT_PLANNERS = ("greedy", "dispatch", "mmfa", "ha", "cbba", "ga", "pso")
"""Planners whose plans are turned into warm-start hints (the best one is hinted)."""
SEARCH_HINTS = ("ga", "pso")
"""Hint planners that search under a time limit (``ga_share``, ``pso_share``); they run last."""
GA_MIN_BUDGET = 1.0
"""Seconds: a GA or PSO hint with less time than this is not run."""
RESERVE_MAX, RESERVE_SHARE = 3.0, 0.05
"""CP-SAT stops min(RESERVE_MAX, RESERVE_SHARE x time_limit) seconds before the deadline."""
FULL_SUBSOLVERS = ("max_lp", "reduced_costs", "quick_restart_no_lp")
"""With ``lns_focus``: CP-SAT's full-problem workers; every other thread runs LNS / local search."""


@register("cpsat")
class CpSatPlanner(OfflinePlanner):
    """Exact CP-SAT model of the coalition-routing problem (see the module docstring)."""

    name = "cpsat"

    def __init__(self, time_limit: float = 30.0, num_workers: int = 8, hint: bool = True,
                 scale: int = 1000, symmetry_breaking: bool = True, minimal_coalitions: bool = False,
                 log: bool = False, hint_planners: tuple[str, ...] | list[str] = HINT_PLANNERS,
                 ga_share: float = 0.15, pso_share: float = 0.15, lns_focus: bool = True):
        if not isinstance(time_limit, (int, float)) or isinstance(time_limit, bool) \
                or not math.isfinite(time_limit) or time_limit <= 0:
            raise InputError("cpsat.time_limit", time_limit, "must be a finite number of seconds > 0")
        if not isinstance(num_workers, (int, np.integer)) or isinstance(num_workers, bool) or num_workers < 1:
            raise InputError("cpsat.num_workers", num_workers, "must be an integer >= 1")
        if not isinstance(scale, (int, np.integer)) or isinstance(scale, bool) or not 1 <= scale <= 10**6:
            raise InputError("cpsat.scale", scale, "must be an integer in [1, 1000000] (ticks per time unit)")
        for key, v in (("hint", hint), ("symmetry_breaking", symmetry_breaking),
                       ("minimal_coalitions", minimal_coalitions), ("log", log), ("lns_focus", lns_focus)):
            if not isinstance(v, (bool, np.bool_)):
                raise InputError(f"cpsat.{key}", v, "must be true or false")
        if isinstance(hint_planners, str) or not isinstance(hint_planners, (tuple, list)) \
                or not all(isinstance(h, str) for h in hint_planners):
            raise InputError("cpsat.hint_planners", hint_planners, "must be a list of planner names")
        bad = [h for h in hint_planners if h not in HINT_PLANNERS]
        if bad:
            raise InputError("cpsat.hint_planners", hint_planners,
                             f"unknown hint planner {bad[0]!r}; known: {', '.join(HINT_PLANNERS)}")
        for key, v in (("ga_share", ga_share), ("pso_share", pso_share)):
            if not isinstance(v, (int, float, np.integer, np.floating)) or isinstance(v, (bool, np.bool_)) \
                    or not 0.0 <= float(v) <= 0.4:
                raise InputError(f"cpsat.{key}", v, "must be a fraction of the time limit in [0, 0.4]")
        self.time_limit = float(time_limit)
        self.num_workers = int(num_workers)
        self.hint = bool(hint)
        self.scale = int(scale)
        self.symmetry_breaking = bool(symmetry_breaking)
        self.minimal_coalitions = bool(minimal_coalitions)
        self.log = bool(log)
        self.hint_planners = tuple(dict.fromkeys(hint_planners))
        self.ga_share = float(ga_share)
        self.pso_share = float(pso_share)
        self.lns_focus = bool(lns_focus)

    def settings(self) -> dict[str, Any]:
        return {"time_limit": self.time_limit, "num_workers": self.num_workers, "hint": self.hint,
                "scale": self.scale, "symmetry_breaking": self.symmetry_breaking,
                "minimal_coalitions": self.minimal_coalitions, "hint_planners": list(self.hint_planners),
                "ga_share": self.ga_share, "pso_share": self.pso_share, "lns_focus": self.lns_focus}

    # ------------------------------------------------------------------ plan
    def plan(self, instance: Instance, seed: int = 0, start: StartState | None = None) -> Plan:
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
            raise InputError("seed", seed, "must be an integer")
        t_begin = time.perf_counter()
        deadline = t_begin + self.time_limit
        res = _residual(instance, start, self.scale, self.symmetry_breaking)
        sequences: list[list[int]] = [[] for _ in range(instance.n)]
        info: dict[str, Any] = {"num_workers": self.num_workers, "time_limit": self.time_limit,
                                "scale": self.scale, "uncoverable_tasks": res.uncoverable}
        if not res.tasks:
            lb = res.trivial_bound
            info.update(status="OPTIMAL", objective=_ticks_to_time(_no_task_makespan(res), self.scale),
                        lower_bound=lb, model_bound=lb, gap=0.0, wall_time=0.0, source="cpsat")
            return self._finish(instance, Plan(sequences, info), start, t_begin, res)

        hints: list[tuple[str, _Solution]] = []
        if self.hint:
            hints = self._hints(instance, start, int(seed), res, info)
        hint, hint_name = None, None
        for name, sol in hints:  # least integer makespan, the first listed on ties
            if hint is None or sol.makespan < hint.makespan:
                hint, hint_name = sol, name
        upper = None
        if hint is not None:
            info["hint_objective"] = _ticks_to_time(hint.makespan, self.scale)
            info["hint_source"] = hint_name
            upper = hint.makespan
        model = _Model(instance, res, self.minimal_coalitions, upper)
        if hint is not None:
            model.add_hint(hint)

        reserve = min(RESERVE_MAX, RESERVE_SHARE * self.time_limit)  # extraction, polish, re-timing
        solver = self._solver(seed, deadline - time.perf_counter() - reserve)
        prm = solver.parameters
        info["solve_limit"] = prm.max_time_in_seconds
        name = solver.StatusName(solver.Solve(model.m))
        wall = solver.WallTime()
        if name == "INFEASIBLE" and upper is not None:
            # Only if the hint were not feasible after all: solve again with the safe horizon.
            info["hint_rejected"] = True
            model = _Model(instance, res, self.minimal_coalitions)
            prm.max_time_in_seconds = max(0.01, deadline - time.perf_counter() - reserve)
            name = solver.StatusName(solver.Solve(model.m))
            wall += solver.WallTime()
            hints, hint, hint_name = [], None, None
        if name in ("MODEL_INVALID", "INFEASIBLE"):
            # The model is feasible by construction (every task in it is coverable): a bug.
            raise RuntimeError(f"cpsat: CP-SAT says {name} on {instance.name or 'the instance'}: "
                               f"{model.m.Validate() or 'no validation message'}")
        info["wall_time"] = wall
        info["status"] = name
        slack = 2 * len(res.tasks) + 2  # ticks of rounding along one chain, see the docstring
        bound = model.static_bound
        if name in ("OPTIMAL", "FEASIBLE"):
            bound = max(bound, int(math.floor(solver.BestObjectiveBound() + 1e-9)))
        info["model_bound"] = _ticks_to_time(bound, self.scale)
        info["lower_bound"] = max(res.trivial_bound, _ticks_to_time(bound - slack, self.scale))
        candidates: list[tuple[str, _Solution]] = []
        if name in ("OPTIMAL", "FEASIBLE"):
            candidates.append(("cpsat", _drop_redundant(model.extract(solver), instance, res)))
            info["cpsat_objective"] = _ticks_to_time(candidates[0][1].makespan, self.scale)
        else:  # UNKNOWN: no solution within the time limit
            info["fallback"] = hint_name if hint is not None else "none"
        solution, source = self._polish(instance, start, candidates + hints, info)
        info["source"] = source
        if solution is not None:
            for u, seq in solution.routes.items():
                sequences[u] = list(seq)
            objective = info["objective"] = _ticks_to_time(solution.makespan, self.scale)
            info["gap"] = (objective - info["lower_bound"]) / objective if objective > 0 else 0.0
            chosen = solution.coalitions()
            info["coalitions"] = [sorted(chosen.get(j, [])) for j in range(instance.p)]
        else:
            info["objective"] = None
            info["gap"] = None
        info["num_conflicts"] = int(solver.NumConflicts())
        return self._finish(instance, Plan(sequences, info), start, t_begin, res)

    def _solver(self, seed: int, limit: float):
        from ortools.sat.python import cp_model

        solver = cp_model.CpSolver()
        prm = solver.parameters
        prm.max_time_in_seconds = max(0.01, limit)
        prm.num_workers = self.num_workers
        prm.random_seed = int(seed) % (2**31 - 1)
        prm.log_search_progress = self.log
        if self.lns_focus and self.num_workers >= 4:
            prm.num_full_subsolvers = len(FULL_SUBSOLVERS)
            prm.subsolvers.extend(FULL_SUBSOLVERS)
        return solver

    def _hints(self, instance: Instance, start: StartState | None, seed: int, res: _Residual,
               info: dict[str, Any]) -> list[tuple[str, _Solution]]:
        """Every hint planner's plan as an integer solution of the model (module docstring,
        Hints); ``info["hints"]``: each one's integer makespan in time units (None: no hint)."""
        out: list[tuple[str, _Solution]] = []
        made: dict[str, float | None] = {}
        errors: dict[str, str] = {}
        generations: dict[str, Any] = {}
        t0 = time.perf_counter()
        # GA and PSO run last: together they end by (ga_share + pso_share) x time_limit after
        # the start of the hints (what the constructions took, or a search overran, is theirs)
        share = {"ga": self.ga_share, "pso": self.pso_share}
        shares_done = 0.0
        for name in sorted(self.hint_planners, key=lambda h: h in SEARCH_HINTS):
            sol = None
            try:
                if name == "greedy":
                    sol = _greedy_solution(instance, start, seed, res)
                elif name in SEARCH_HINTS:
                    shares_done += share[name]
                    budget = shares_done * self.time_limit - (time.perf_counter() - t0)
                    if share[name] <= 0 or budget < GA_MIN_BUDGET:
                        continue
                    plan = get_planner(name, time_limit=budget).plan(instance, seed, start=start)
                    generations[name] = plan.info.get("generations")
                    sol = _plan_solution(instance, start, res, plan.sequences)
                else:
                    plan = get_planner(name).plan(instance, seed, start=start)
                    sol = _plan_solution(instance, start, res, plan.sequences)
            except Exception as e:  # a hint is optional: record why it is missing and go on
                errors[name] = f"{type(e).__name__}: {e}"
            made[name] = None if sol is None else _ticks_to_time(sol.makespan, self.scale)
            if sol is not None:
                out.append((name, sol))
        info["hints"] = made
        info["hint_time"] = time.perf_counter() - t0
        if generations:
            info["hint_generations"] = generations
        if errors:
            info["hint_errors"] = errors
        order = {h: k for k, h in enumerate(self.hint_planners)}
        return sorted(out, key=lambda c: order[c[0]])

    def _polish(self, instance: Instance, start: StartState | None, candidates: list[tuple[str, _Solution]],
                info: dict[str, Any]) -> tuple[_Solution | None, str]:
        """Of CP-SAT's solution and the hint solutions (all feasible integer solutions of the
        model), the one the simulator re-times to the least cost; the first listed (CP-SAT's)
        on ties, then the least integer makespan."""
        best, best_key, best_name = None, None, "none"
        costs: dict[str, float] = {}
        for rank, (name, sol) in enumerate(candidates):
            plan = Plan([list(sol.routes.get(u, [])) for u in range(instance.n)])
            cost = costs[name] = evaluate_plan(instance, plan, start=start).cost
            key = (round(cost, 9), sol.makespan, rank)
            if best_key is None or key < best_key:
                best, best_key, best_name = sol, key, name
        info["retimed_costs"] = costs
        return best, best_name

    def _finish(self, instance: Instance, plan: Plan, start: StartState | None, t_begin: float,
                res: _Residual) -> Plan:
        outcome = evaluate_plan(instance, plan, start=start)
        n_open = len(res.tasks) + len(res.uncoverable)
        complete = outcome.tasks_done == n_open and not (outcome.deadlock or outcome.timeout)
        plan.info["retimed_makespan"] = outcome.makespan if complete else None
        plan.info["retimed_cost"] = outcome.cost
        plan.info["plan_time"] = time.perf_counter() - t_begin
        return plan
