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
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.config import SimConfig
from ..core.errors import InputError
from ..core.model import Instance
from ..core.rules import flight_times, travel_time
from ..core.simulator import Simulator, StartState
from .base import OfflinePlanner, Plan, get_planner, register
from .follow import PlanFollower, evaluate_plan

@dataclass
class _Residual:
    """The problem CP-SAT sees, in ticks. Index lists map model positions to instance ids."""

    uavs: list[int]                 # UAV ids in the model
    tasks: list[int]                # task ids in the model
    uncoverable: list[int]          # open tasks the UAVs in the model cannot cover
    ready: dict[int, int]           # u -> ticks at which u is free
    tt_start: dict[int, dict[int, int]]  # u -> j -> ticks from u's start position to task j
    tt_home: dict[int, dict[int, int]]   # u -> j -> ticks from task j to u's base
    tt_direct: dict[int, int]       # u -> ticks from its start position to its base
    tt_tasks: dict[float, np.ndarray]  # speed -> (p, p) ticks between task positions
    dur: dict[int, int]             # j -> ticks
    cand: dict[int, list[int]]      # u -> tasks it contributes to (in model task order)
    groups: list[list[int]]         # interchangeable UAVs (2 or more each)
    trivial_bound: float            # max_u ready_u + direct flight home (continuous time units)


def _ceil_ticks(x: float, scale: int) -> int:
    return int(math.ceil(x * scale))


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


# ---------------------------------------------------------------------- data
def _ticks_to_time(ticks: int, scale: int) -> float:
    return ticks / scale


def _no_task_makespan(res: _Residual) -> int:
    return max((res.ready[u] + res.tt_direct[u] for u in res.uavs), default=0)


def _residual(inst: Instance, start: StartState | None, scale: int, symmetry: bool) -> _Residual:
    """The residual problem in ticks: UAVs, tasks, travel times, candidate members, symmetries."""
    n, p = inst.n, inst.p
    if start is None:
        alive = np.ones(n, dtype=bool)
        task_open = np.ones(p, dtype=bool)
        pos = np.asarray(inst.uav_base, dtype=np.float64)
        ready_t = np.zeros(n)
    else:
        alive = np.asarray(start.alive, dtype=bool)
        task_open = np.asarray(start.task_open, dtype=bool)
        pos = np.asarray(start.uav_pos, dtype=np.float64)
        ready_t = np.maximum(np.asarray(start.uav_ready, dtype=np.float64), float(start.t))
        if alive.shape != (n,) or task_open.shape != (p,) or pos.shape != (n, inst.dim) or ready_t.shape != (n,):
            raise InputError("start", "StartState", f"arrays must have shapes alive ({n},), task_open ({p},), "
                                                    f"uav_pos ({n}, {inst.dim}), uav_ready ({n},)")
    uavs = [int(u) for u in np.flatnonzero(alive)]
    skills = inst.uav_skills
    fleet = skills[uavs].sum(axis=0) if uavs else np.zeros(inst.d, dtype=np.int64)
    open_ids = [int(j) for j in np.flatnonzero(task_open)]
    tasks = [j for j in open_ids if np.all(inst.task_req[j] <= fleet)]
    uncoverable = [j for j in open_ids if j not in tasks]
    needs = (inst.task_req > 0).astype(np.int64)  # (p, d)
    tpos = inst.task_pos
    speed = inst.uav_speed
    tt_tasks: dict[float, np.ndarray] = {}
    ready, tt_start, tt_home, tt_direct, cand = {}, {}, {}, {}, {}
    trivial = 0.0
    for u in uavs:
        v = float(speed[u])
        if v not in tt_tasks:
            tt_tasks[v] = np.ceil(flight_times(inst, u, tpos)[:, 1:] * scale).astype(np.int64)
        base = inst.uav_base[u]
        ready[u] = _ceil_ticks(float(ready_t[u]), scale)
        d_start = flight_times(inst, u, pos[u])[1:]
        d_home = flight_times(inst, u, base)[1:]
        direct = travel_time(pos[u], base, v)
        tt_direct[u] = _ceil_ticks(direct, scale)
        trivial = max(trivial, float(ready_t[u]) + direct)
        cand[u] = [j for j in tasks if int(needs[j] @ skills[u]) > 0]
        tt_start[u] = {j: _ceil_ticks(float(d_start[j]), scale) for j in cand[u]}
        tt_home[u] = {j: _ceil_ticks(float(d_home[j]), scale) for j in cand[u]}
    dur = {j: _ceil_ticks(float(inst.task_dur[j]), scale) for j in tasks}
    groups: list[list[int]] = []
    if symmetry:
        keyed: dict[tuple, list[int]] = {}
        for u in uavs:
            key = (int(inst.uav_type[u]), tuple(pos[u].tolist()), float(ready_t[u]))
            keyed.setdefault(key, []).append(u)
        groups = [g for g in keyed.values() if len(g) > 1]
    return _Residual(uavs, tasks, uncoverable, ready, tt_start, tt_home, tt_direct, tt_tasks, dur, cand,
                     groups, trivial)


# ---------------------------------------------------------------------- solutions
@dataclass
class _Solution:
    """An integer schedule: each UAV's route (task ids in order) and each task's start (ticks)."""

    routes: dict[int, list[int]]
    start: dict[int, int]
    makespan: int

    def coalitions(self) -> dict[int, list[int]]:
        out: dict[int, list[int]] = {}
        for u, seq in self.routes.items():
            for j in seq:
                out.setdefault(j, []).append(u)
        return out


def _tt(inst: Instance, res: _Residual, u: int, i: int, j: int) -> int:
    return int(res.tt_tasks[float(inst.uav_speed[u])][i, j])


def _earliest(inst: Instance, res: _Residual, routes: dict[int, list[int]], order: list[int]) -> _Solution | None:
    """Integer earliest-start schedule of ``routes``, tasks started in ``order``; None if the
    routes are not consistent with that order (a UAV would have to be at two tasks at once)."""
    nxt = {u: 0 for u in res.uavs}
    free = {u: res.ready[u] for u in res.uavs}     # ticks at which u leaves its last stop
    where: dict[int, int | None] = {u: None for u in res.uavs}  # last task, None = start position
    members = {j: [] for j in order}
    for u, seq in routes.items():
        for j in seq:
            members[j].append(u)
    start: dict[int, int] = {}
    for j in order:
        arrive = []
        for u in members[j]:
            seq = routes[u]
            if nxt[u] >= len(seq) or seq[nxt[u]] != j:
                return None
            i = where[u]
            arrive.append(free[u] + (res.tt_start[u][j] if i is None else _tt(inst, res, u, i, j)))
        s = max(arrive)
        start[j] = s
        for u in members[j]:
            nxt[u] += 1
            free[u] = s + res.dur[j]
            where[u] = j
    makespan = 0
    for u in res.uavs:
        i = where[u]
        makespan = max(makespan, free[u] + (res.tt_direct[u] if i is None else res.tt_home[u][i]))
    return _Solution({u: list(routes.get(u, [])) for u in res.uavs}, start, makespan)


def _drop_redundant(sol: _Solution, inst: Instance, res: _Residual) -> _Solution:
    """Drop members whose removal keeps the requirement covered, latest arrival first.

    The start times stay feasible (a route with a stop less is no longer), so the makespan
    of the solution stands; the plan gets leaner coalitions.
    """
    skills, req = inst.uav_skills, inst.task_req
    arrival: dict[tuple[int, int], int] = {}
    for u, seq in sol.routes.items():
        free, i = res.ready[u], None
        for j in seq:
            arrival[(u, j)] = free + (res.tt_start[u][j] if i is None else _tt(inst, res, u, i, j))
            free, i = sol.start[j] + res.dur[j], j
    keep = {u: set(seq) for u, seq in sol.routes.items()}
    for j, members in sol.coalitions().items():
        supply = skills[members].sum(axis=0)
        for u in sorted(members, key=lambda w: (-arrival[(w, j)], -w)):
            if np.all(supply - skills[u] >= req[j]):
                supply = supply - skills[u]
                keep[u].discard(j)
    routes = {u: [j for j in seq if j in keep[u]] for u, seq in sol.routes.items()}
    return _Solution(routes, sol.start, sol.makespan)


def _greedy_solution(inst: Instance, start: StartState | None, seed: int, res: _Residual) -> _Solution | None:
    """The greedy planner's episode (CCT on, as ``run_episode`` runs it; from ``start`` too) as
    a feasible integer solution of the model, or None when greedy does not finish every task."""
    greedy = get_planner("greedy")
    sim = Simulator(inst, SimConfig(), seed=seed, start=start)
    greedy.reset(inst, seed)
    while not sim.done:
        sim.act(greedy.decide(sim.view()))
    return _schedule_solution(inst, res, sim.schedule())


def _plan_solution(inst: Instance, start: StartState | None, res: _Residual,
                   sequences: list[list[int]]) -> _Solution | None:
    """An offline plan, executed by the simulator as ``evaluate_plan`` does (plan mode, no CCT,
    nominal parameters), as a feasible integer solution of the model; None when the plan does
    not finish every task of the model (deadlock, timeout)."""
    sim = Simulator(inst, SimConfig(cct=False, plan_mode=True), seed=0, start=start)
    follower = PlanFollower(Plan([list(s) for s in sequences]))
    while not sim.done:
        sim.act(follower.next_action(sim.deciding, sim.task_status))
    if sim.deadlock or sim.timeout:
        return None
    return _schedule_solution(inst, res, sim.schedule())


def _schedule_solution(inst: Instance, res: _Residual, sched) -> _Solution | None:
    """The coalitions and start order of an executed schedule as an integer solution: routes in
    the order the tasks started, redundant members dropped, earliest start times in ticks,
    interchangeable UAVs' routes sorted for the symmetry breaking."""
    runs: dict[int, tuple[float, list[int]]] = {}
    for j in res.tasks:
        done = [r for r in sched.tasks[j].runs if not r.interrupted]
        if not done:
            return None
        runs[j] = (float(done[0].start), [int(u) for u in done[0].coalition])
    order = sorted(res.tasks, key=lambda j: (runs[j][0], j))
    cand = {u: set(res.cand[u]) for u in res.uavs}
    routes: dict[int, list[int]] = {u: [] for u in res.uavs}
    for j in order:
        for u in runs[j][1]:
            if u not in cand:
                return None  # a member outside the model (cannot happen: dead UAVs do nothing)
            if j in cand[u]:  # a member that brings no needed skill is not in the model: skip it
                routes[u].append(j)
    sol = _earliest(inst, res, routes, order)
    if sol is None:
        return None
    sol = _drop_redundant(sol, inst, res)
    sol = _earliest(inst, res, sol.routes, order)  # re-time the leaner coalitions
    if sol is None:
        return None
    return _sort_interchangeable(sol, res)


def _sort_interchangeable(sol: _Solution, res: _Residual) -> _Solution:
    """Give interchangeable UAVs their routes in the order the symmetry breaking demands:
    membership rows (in model task order) lexicographically decreasing."""
    routes = dict(sol.routes)
    for group in res.groups:
        rows = sorted((tuple(int(j in routes[u]) for j in res.tasks), routes[u]) for u in group)
        rows.reverse()
        for u, (_, seq) in zip(sorted(group), rows):
            routes[u] = list(seq)
    return _Solution(routes, sol.start, sol.makespan)


# ---------------------------------------------------------------------- model
class _Model:
    """The CP-SAT model of the module docstring, with handles for hints and extraction."""

    def __init__(self, inst: Instance, res: _Residual, minimal_coalitions: bool, upper: int | None = None):
        """``upper``: a makespan known to be feasible (the hint's), the horizon if smaller."""
        from ortools.sat.python import cp_model

        self.inst = inst
        self.res = res
        self.lex: dict[tuple[int, int], list[tuple[int, Any]]] = {}  # (u, v) -> [(task, prefix-equal literal)]
        m = self.m = cp_model.CpModel()
        uavs, tasks, dur = res.uavs, res.tasks, res.dur
        lb = _no_task_makespan(res)
        tt_max = max([int(a.max()) for a in res.tt_tasks.values()]
                     + [v for u in uavs for v in res.tt_start[u].values()]
                     + [v for u in uavs for v in res.tt_home[u].values()] + [0])
        # A feasible makespan: the whole fleet doing every task one after another. A tight
        # horizon matters: the LP relaxes each enforced precedence with it as big-M.
        horizon = max(res.ready.values()) + sum(dur.values()) + (len(tasks) + 1) * tt_max + lb
        if upper is not None:
            horizon = max(lb, min(horizon, int(upper)))
        self.horizon = horizon
        self.makespan = m.NewIntVar(lb, horizon, "makespan")
        self.static_bound = lb  # ticks: the bound known before search (with the per-task bounds below)
        self.S = {}
        for j in tasks:
            # For each skill k, r[j, k] UAVs with skill k arrive before S[j] and fly home after
            # the task: the r-th earliest arrival and the r-th shortest flight home bound S[j].
            earliest, home = 0, 0
            for k, r in enumerate(inst.task_req[j]):
                if r > 0:
                    have = [u for u in uavs if j in res.tt_start[u] and inst.uav_skills[u, k]]
                    earliest = max(earliest, sorted(res.ready[u] + res.tt_start[u][j] for u in have)[r - 1])
                    home = max(home, sorted(res.tt_home[u][j] for u in have)[r - 1])
            latest = horizon - dur[j] - home
            self.S[j] = m.NewIntVar(earliest, max(earliest, latest), f"S{j}")
            m.Add(self.makespan >= self.S[j] + dur[j] + home)
            self.static_bound = max(self.static_bound, earliest + dur[j] + home)
        self.x: dict[tuple[int, int], Any] = {}
        self.arc: dict[tuple[int, int, int], Any] = {}  # (u, i, j), -1 = depot
        self.idle: dict[int, Any] = {}
        for u in uavs:
            self._route(u)
        # coverage
        for j in tasks:
            for k, r in enumerate(inst.task_req[j]):
                if r > 0:
                    m.Add(sum(self.x[(u, j)] for u in uavs if (u, j) in self.x and inst.uav_skills[u, k]) >= int(r))
        if minimal_coalitions:
            self._minimal()
        self._symmetry()
        m.Minimize(self.makespan)

    def _route(self, u: int) -> None:
        res, m = self.res, self.m
        cand = res.cand[u]
        node = {j: k + 1 for k, j in enumerate(cand)}
        arcs = []
        idle = m.NewBoolVar(f"idle{u}")
        self.idle[u] = idle
        arcs.append((0, 0, idle))
        load_terms = []
        tt = res.tt_tasks[float(self.inst.uav_speed[u])]
        for j in cand:
            x = m.NewBoolVar(f"x{u}_{j}")
            self.x[(u, j)] = x
            arcs.append((node[j], node[j], x.Not()))
            m.AddImplication(x, idle.Not())
            q = res.dur[j]
            a = m.NewBoolVar(f"a{u}_d_{j}")
            self.arc[(u, -1, j)] = a
            arcs.append((0, node[j], a))
            m.Add(self.S[j] >= res.ready[u] + res.tt_start[u][j]).OnlyEnforceIf(a)
            b = m.NewBoolVar(f"a{u}_{j}_d")
            self.arc[(u, j, -1)] = b
            arcs.append((node[j], 0, b))
            m.Add(self.makespan >= self.S[j] + q + res.tt_home[u][j]).OnlyEnforceIf(b)
            # redundant (triangle inequality): a member is there after flying straight, and gets home
            m.Add(self.S[j] >= res.ready[u] + res.tt_start[u][j]).OnlyEnforceIf(x)
            m.Add(self.makespan >= self.S[j] + q + res.tt_home[u][j]).OnlyEnforceIf(x)
            load_terms += [res.tt_start[u][j] * a, res.tt_home[u][j] * b, q * x]
        for i in cand:
            for j in cand:
                if i == j:
                    continue
                c = m.NewBoolVar(f"a{u}_{i}_{j}")
                self.arc[(u, i, j)] = c
                arcs.append((node[i], node[j], c))
                w = res.dur[i] + int(tt[i, j])
                m.Add(self.S[j] >= self.S[i] + w).OnlyEnforceIf(c)
                load_terms.append(int(tt[i, j]) * c)
        m.AddCircuit(arcs)
        # a UAV's mission time is at least its flights plus its tasks; unconditional (an idle
        # UAV has no arcs and no tasks), so the LP sees it without a big-M
        m.Add(self.makespan >= res.ready[u] + sum(load_terms))

    def _minimal(self) -> None:
        res, m, skills = self.res, self.m, self.inst.uav_skills
        for j in res.tasks:
            tight = {}  # skill k -> the coalition supplies exactly r[j, k] of it
            for k, r in enumerate(self.inst.task_req[j]):
                if r > 0:
                    t = m.NewBoolVar(f"tight{j}_{k}")
                    tight[k] = t
                    m.Add(sum(self.x[(u, j)] for u in res.uavs if (u, j) in self.x and skills[u, k])
                          <= int(r)).OnlyEnforceIf(t)
            for u in res.uavs:
                if (u, j) in self.x:
                    m.AddBoolOr([tight[k] for k in tight if skills[u, k]]).OnlyEnforceIf(self.x[(u, j)])

    def _symmetry(self) -> None:
        """x[u, .] >=_lex x[v, .] for consecutive interchangeable UAVs u < v."""
        res, m = self.res, self.m
        for group in res.groups:
            group = sorted(group)
            for u, v in zip(group, group[1:]):
                cols = [j for j in res.tasks if (u, j) in self.x]  # same candidates: same type
                eq = None  # the rows are equal on the columns before this one (None = True)
                lits = self.lex[(u, v)] = []
                for j in cols:
                    xu, xv = self.x[(u, j)], self.x[(v, j)]
                    if eq is None:
                        m.Add(xu >= xv)
                    else:
                        m.Add(xu >= xv).OnlyEnforceIf(eq)
                    nxt = m.NewBoolVar(f"lex{u}_{v}_{j}")
                    # nxt <=> eq and xu == xv. Under eq, xu >= xv: equal means not xu, or xv.
                    not_eq = [] if eq is None else [eq.Not()]
                    m.AddBoolOr(not_eq + [xu, nxt])
                    m.AddBoolOr(not_eq + [xv.Not(), nxt])
                    m.AddBoolOr([nxt.Not(), xu.Not(), xv])
                    if eq is not None:
                        m.AddImplication(nxt, eq)
                    lits.append((j, nxt))
                    eq = nxt

    # ------------------------------------------------------------------ hint / extract
    def add_hint(self, sol: _Solution) -> None:
        m = self.m
        m.ClearHints()
        for (u, j), x in self.x.items():
            m.AddHint(x, int(j in sol.routes.get(u, [])))
        used_arcs = set()
        for u, seq in sol.routes.items():
            stops = [-1] + list(seq) + [-1]
            if seq:
                used_arcs.update((u, a, b) for a, b in zip(stops, stops[1:]))
        for key, lit in self.arc.items():
            m.AddHint(lit, int(key in used_arcs))
        for u, lit in self.idle.items():
            m.AddHint(lit, int(not sol.routes.get(u)))
        for j, s in self.S.items():
            m.AddHint(s, int(sol.start[j]))
        m.AddHint(self.makespan, int(sol.makespan))
        self._hint_lex(sol)

    def _hint_lex(self, sol: _Solution) -> None:
        """Hint the auxiliary prefix-equality literals of the symmetry breaking too."""
        for (u, v), lits in self.lex.items():
            eq = True
            for j, lit in lits:
                eq = eq and ((j in sol.routes[u]) == (j in sol.routes[v]))
                self.m.AddHint(lit, int(eq))

    def extract(self, solver) -> _Solution:
        res = self.res
        start = {j: int(solver.Value(s)) for j, s in self.S.items()}
        routes = {}
        for u in res.uavs:
            seq = [j for j in res.cand[u] if solver.BooleanValue(self.x[(u, j)])]
            routes[u] = sorted(seq, key=lambda j: (start[j], j))
        return _Solution(routes, start, int(solver.Value(self.makespan)))
