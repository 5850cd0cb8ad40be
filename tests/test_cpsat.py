"""The CP-SAT planner: hand-solved optima, simulator re-timing, bounds, residual mode, options."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

pytest.importorskip("ortools")

from hetuav_ros.core.errors import InputError
from hetuav_ros.core.generator import generate
from hetuav_ros.core.model import Instance, Task, UavType
from hetuav_ros.core.simulator import StartState
from hetuav_ros.core.testsets import load_testset
from hetuav_ros.core.validate import validate_schedule
from hetuav_ros.planners import Plan, get_planner, run_episode
from hetuav_ros.planners.follow import evaluate_plan
from schedule_builders import tiny_instance

TIME_LIMIT = 10.0
TOL = 1e-9


def slack(inst: Instance, scale: int = 1000) -> float:
    """How far above the continuous optimum an OPTIMAL integer objective may be: 2p + 2 ticks."""
    return (2 * inst.p + 2) / scale


def bottleneck_instance() -> Instance:
    """Two types on one base; two identical A UAVs (interchangeable: symmetry breaking).

    A: skills (1, 0), speed 0.5, two UAVs (uav_0, uav_1); B: skills (0, 1), speed 0.25, uav_2;
    both bases at (0, 0). Tasks: t0 at (0.25, 0) r (1, 1) q 1; t1 at (0.75, 0) r (0, 1) q 2;
    t2 at (0, 0.5) r (2, 0) q 1.

    Only B has skill 2, so B visits t0 and t1: its tour along the x axis is at least
    0.75 out and 0.75 back = 1.5 / 0.25 = 6 time units, plus q0 + q1 = 3: makespan >= 9.
    9 is reached: B at t0 at 1 (uav_0 there at 0.5), runs [1, 2], to t1 (+2) runs [4, 6],
    home (+3) at 9; uav_0 then to t2 (+0.559/0.5 = 1.118) at 3.118, where uav_1 waits since
    1, runs [3.118, 4.118], both home (+1) by 5.118 < 9. Optimum: 9.
    """
    return Instance(
        uav_types=(UavType(skills=(1, 0), base=(0.0, 0.0), speed=0.5, count=2),
                   UavType(skills=(0, 1), base=(0.0, 0.0), speed=0.25, count=1)),
        tasks=(Task(position=(0.25, 0.0), requirement=(1, 1), duration=1.0),
               Task(position=(0.75, 0.0), requirement=(0, 1), duration=2.0),
               Task(position=(0.0, 0.5), requirement=(2, 0), duration=1.0)),
        name="bottleneck",
    )


def rendezvous_instance() -> Instance:
    """Every task needs both UAVs, which come from different bases at different speeds.

    A: skills (1, 0), base (0, 0), speed 0.25 (uav_0); B: skills (0, 1), base (1, 0), speed
    0.125 (uav_1). t0 at (0.5, 0) r (1, 1) q 1; t1 at (0.5, 0.375) r (1, 1) q 2. Distances:
    base_A-t0 = base_B-t0 = 0.5, t0-t1 = 0.375, base_A-t1 = base_B-t1 = 0.625 (3-4-5 x 0.125).

    Both visit both tasks in the same order (each needs both at once).
    t0 first: A at t0 at 2, B at 4 (A waits 2), runs [4, 5]; to t1: B +3 -> 8 (A at 6.5),
              runs [8, 10]; home: A +2.5 -> 12.5, B +5 -> 15.
    t1 first: A at t1 at 2.5, B at 5, runs [5, 7]; to t0: B +3 -> 10, runs [10, 11];
              home: A +2 -> 13, B +4 -> 15.
    Optimum: 15 (also B's tour alone: 1.5 / 0.125 = 12 plus q0 + q1 = 3).
    """
    return Instance(
        uav_types=(UavType(skills=(1, 0), base=(0.0, 0.0), speed=0.25, count=1),
                   UavType(skills=(0, 1), base=(1.0, 0.0), speed=0.125, count=1)),
        tasks=(Task(position=(0.5, 0.0), requirement=(1, 1), duration=1.0),
               Task(position=(0.5, 0.375), requirement=(1, 1), duration=2.0)),
        name="rendezvous",
    )


# tiny_instance (tests/schedule_builders.py): uav_0 skills (1, 0) at (0, 0) speed 0.25;
# uav_1 skills (1, 1) at (0.75, 0) speed 0.5; t0 at (0.75, 1) r (1, 1) q 2; t1 at (0.75, 0.5)
# r (0, 1) q 1.5. Only uav_1 has skill 2, so it does both: its tour up the line x = 0.75 to
# y = 1 and back is 2.0 / 0.5 = 4, plus q0 + q1 = 3.5: 7.5, either order (t1 first: at 1,
# runs [1, 2.5], t0 at 3.5, runs [3.5, 5.5], home +2 -> 7.5). uav_0 could supply skill 1 to t0
# but needs 5 to get there, after t0 has started in either order: it should stay home.
HAND_OPTIMA = [(tiny_instance, 7.5), (bottleneck_instance, 9.0), (rendezvous_instance, 15.0)]


@pytest.fixture(scope="module")
def planner():
    return get_planner("cpsat", time_limit=TIME_LIMIT)


@pytest.mark.parametrize("make, optimum", HAND_OPTIMA, ids=["tiny", "bottleneck", "rendezvous"])
def test_hand_optimum(planner, make, optimum):
    inst = make()
    plan = planner.plan(inst, seed=0)
    info = plan.info
    assert info["status"] == "OPTIMAL"
    assert info["objective"] == pytest.approx(optimum, abs=TOL)  # exact: every time is a whole tick
    assert info["lower_bound"] <= info["objective"]
    assert optimum - slack(inst) - TOL <= info["lower_bound"] <= optimum + TOL
    assert info["retimed_makespan"] == pytest.approx(optimum, abs=1e-6)
    assert info["num_workers"] == 8 and info["wall_time"] >= 0
    sched = run_episode(inst, planner, seed=0)
    assert validate_schedule(inst, sched) == []
    assert not sched.outcome["deadlock"] and not sched.outcome["timeout"]
    assert sched.outcome["end_time"] == pytest.approx(optimum, abs=1e-6)
    assert sched.planner["info"]["status"] == "OPTIMAL"
    json.dumps(sched.planner)  # the info travels in schedule files


def test_tiny_keeps_the_useless_helper_home(planner):
    plan = planner.plan(tiny_instance(), seed=0)
    assert plan.sequences[0] == []
    assert sorted(plan.sequences[1]) == [0, 1]
    assert plan.info["coalitions"] == [[1], [1]]  # coalition of each task


@pytest.mark.parametrize("options", [{"symmetry_breaking": False}, {"minimal_coalitions": True}, {"hint": False}])
def test_model_variants_agree(options):
    inst = bottleneck_instance()
    plan = get_planner("cpsat", time_limit=TIME_LIMIT, **options).plan(inst, seed=0)
    assert plan.info["status"] == "OPTIMAL"
    assert plan.info["objective"] == pytest.approx(9.0, abs=TOL)
    for j, members in enumerate(plan.info["coalitions"]):  # coalitions are minimal either way
        supply = inst.uav_skills[members].sum(axis=0)
        for u in members:
            assert not np.all(supply - inst.uav_skills[u] >= inst.task_req[j])


# ---------------------------------------------------------------------- brute force
def brute_force_makespan(inst: Instance) -> float:
    """Continuous optimum by enumeration: every route (ordered subset of tasks) per UAV, the
    coverage check, then the earliest-start schedule of those routes (cyclic orders fail)."""
    n, p = inst.n, inst.p
    routes = [r for k in range(p + 1) for r in itertools.permutations(range(p), k)]
    pos = inst.task_pos

    def tt(u, a, b):
        return float(np.linalg.norm(np.asarray(b) - np.asarray(a))) / inst.uav_speed[u]

    best = math.inf
    for combo in itertools.product(routes, repeat=n):
        members = [[u for u in range(n) if j in combo[u]] for j in range(p)]
        if any(not np.all(inst.uav_skills[m].sum(axis=0) >= inst.task_req[j]) for j, m in enumerate(members)):
            continue
        nxt, free, where = [0] * n, [0.0] * n, [inst.uav_base[u] for u in range(n)]
        done: set[int] = set()
        while len(done) < p:
            ready = [j for j in range(p) if j not in done and all(combo[u][nxt[u]] == j for u in members[j])]
            if not ready:
                break  # cyclic orders: no schedule
            j = ready[0]
            s = max(free[u] + tt(u, where[u], pos[j]) for u in members[j])
            for u in members[j]:
                nxt[u] += 1
                free[u] = s + inst.task_dur[j]
                where[u] = pos[j]
            done.add(j)
        if len(done) < p:
            continue
        best = min(best, max(free[u] + tt(u, where[u], inst.uav_base[u]) for u in range(n)))
    return best


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_matches_brute_force(planner, seed):
    inst = generate(3, 2, 3, 2, seed, counts=(2, 1), r_max=2)
    opt = brute_force_makespan(inst)
    info = planner.plan(inst, seed=0).info
    assert info["status"] == "OPTIMAL"
    assert info["lower_bound"] <= opt + TOL
    assert opt - 1e-6 <= info["retimed_makespan"] <= info["objective"] + 1e-6
    assert info["objective"] <= opt + slack(inst) + TOL


def test_generated_instance_beats_or_ties_greedy(planner):
    inst = generate(6, 3, 6, 3, 5)
    greedy = run_episode(inst, get_planner("greedy"), seed=0)
    sched = run_episode(inst, planner, seed=0)
    info = sched.planner["info"]
    assert validate_schedule(inst, sched) == []
    assert info["status"] == "OPTIMAL"
    assert info["lower_bound"] <= sched.outcome["end_time"] + TOL
    assert sched.outcome["end_time"] <= info["objective"] + 1e-6
    assert info["objective"] <= info["hint_objective"] + TOL
    assert sched.outcome["end_time"] <= greedy.outcome["end_time"] + 1e-6


def test_seeded_reproducibility():
    inst = generate(6, 2, 6, 2, 7)
    a = get_planner("cpsat", time_limit=TIME_LIMIT).plan(inst, seed=3).info
    b = get_planner("cpsat", time_limit=TIME_LIMIT).plan(inst, seed=3).info
    assert a["status"] == b["status"] == "OPTIMAL"
    assert a["objective"] == b["objective"]  # the plans may differ where several are optimal


# ---------------------------------------------------------------------- residual mode
def test_residual_from_start_state(planner):
    """tiny_instance at t = 2.5: task 1 is done, uav_0 is dead, uav_1 is at task 1's place
    (0.75, 0.5) and free at 3.0. Left: t0 at (0.75, 1): +0.5 / 0.5 = 1 -> 4.0, runs [4, 6],
    home to (0.75, 0): +1.0 / 0.5 = 2 -> 8.0."""
    inst = tiny_instance()
    start = StartState(t=2.5, uav_pos=np.array([[0.0, 0.0], [0.75, 0.5]]), uav_ready=np.array([2.5, 3.0]),
                       alive=np.array([False, True]), task_open=np.array([True, False]))
    plan = planner.plan(inst, seed=0, start=start)
    assert plan.info["status"] == "OPTIMAL"
    assert plan.sequences == [[], [0]]
    assert plan.info["objective"] == pytest.approx(8.0, abs=TOL)
    assert plan.info["lower_bound"] <= 8.0
    assert evaluate_plan(inst, plan, start=start).makespan == pytest.approx(8.0, abs=1e-9)
    # uav_0 alive at its base: it could supply skill 1 to t0 but is not needed; its mission is over.
    start = StartState(t=2.5, uav_pos=np.array([[0.0, 0.0], [0.75, 0.5]]), uav_ready=np.array([2.5, 3.0]),
                       alive=np.array([True, True]), task_open=np.array([True, False]))
    plan = planner.plan(inst, seed=0, start=start)
    assert plan.sequences == [[], [0]]
    assert plan.info["objective"] == pytest.approx(8.0, abs=TOL)


def test_residual_with_uncoverable_task(planner):
    """With uav_1 (the only skill-2 UAV) dead, both tasks are out of reach: nothing to plan."""
    inst = tiny_instance()
    start = StartState(t=1.0, uav_pos=np.array([[0.25, 0.0], [0.75, 0.5]]), uav_ready=np.array([1.0, 1.0]),
                       alive=np.array([True, False]), task_open=np.array([True, True]))
    plan = planner.plan(inst, seed=0, start=start)
    assert plan.sequences == [[], []]
    assert plan.info["uncoverable_tasks"] == [0, 1]
    assert plan.info["objective"] == pytest.approx(1.0 + 0.25 / 0.25, abs=1e-3)  # uav_0 flies home
    assert plan.info["retimed_makespan"] is None  # the simulator leaves both tasks open
    assert plan.info["retimed_cost"] > inst.t_limit


# ---------------------------------------------------------------------- options
@pytest.mark.parametrize("options, field", [
    ({"time_limit": -1.0}, "cpsat.time_limit"),
    ({"time_limit": float("nan")}, "cpsat.time_limit"),
    ({"num_workers": 0}, "cpsat.num_workers"),
    ({"scale": 0}, "cpsat.scale"),
    ({"hint": "yes"}, "cpsat.hint"),
    ({"lns_focus": 1}, "cpsat.lns_focus"),
    ({"hint_planners": ["greedy", "cpsat"]}, "cpsat.hint_planners"),
    ({"hint_planners": "greedy"}, "cpsat.hint_planners"),
    ({"ga_share": 0.9}, "cpsat.ga_share"),
    ({"ga_share": -0.1}, "cpsat.ga_share"),
    ({"pso_share": 0.5}, "cpsat.pso_share"),
])
def test_bad_options(options, field):
    with pytest.raises(InputError) as err:
        get_planner("cpsat", **options)
    assert err.value.field == field
    assert field in str(err.value)


def test_unknown_option():
    with pytest.raises(InputError, match="time_limt"):
        get_planner("cpsat", time_limt=5)


def test_plan_is_a_plan(planner):
    plan = planner.plan(rendezvous_instance(), seed=0)
    assert isinstance(plan, Plan)
    plan.check(rendezvous_instance())
    assert plan.sequences[0] == plan.sequences[1]  # both visit both tasks, in the same order


def test_short_time_limit_still_gives_a_plan():
    """Out of time before a first solution: the greedy hint is the plan (either way: valid)."""
    inst = load_testset("S2", 1)[0]
    sched = run_episode(inst, get_planner("cpsat", time_limit=0.05), seed=0)
    info = sched.planner["info"]
    assert info["status"] in ("UNKNOWN", "FEASIBLE", "OPTIMAL")
    if info["status"] == "UNKNOWN":
        assert info["fallback"] == info["hint_source"] == info["source"]
    assert validate_schedule(inst, sched) == []
    assert info["lower_bound"] <= sched.outcome["end_time"] <= info["objective"] + 1e-6
    assert info["objective"] <= info["hint_objective"] + TOL


# ---------------------------------------------------------------------- hints, budget, polish
def check_integer_solution(inst: Instance, res, sol) -> None:
    """An integer solution is feasible in the model: coverage, every leg of every route in
    ticks (start position -> tasks -> base), and one common start per task."""
    from hetuav_ros.planners.cpsat_residual import _tt

    members = sol.coalitions()
    assert sorted(members) == sorted(res.tasks)
    for j, us in members.items():
        assert np.all(inst.uav_skills[us].sum(axis=0) >= inst.task_req[j])
    for u, seq in sol.routes.items():
        t, prev = res.ready[u], None
        for j in seq:
            t += res.tt_start[u][j] if prev is None else _tt(inst, res, u, prev, j)
            assert sol.start[j] >= t
            t, prev = sol.start[j] + res.dur[j], j
        assert sol.makespan >= t + (res.tt_direct[u] if prev is None else res.tt_home[u][prev])


@pytest.mark.parametrize("name", ["greedy", "dispatch", "mmfa", "ha", "cbba", "ga", "pso"])
def test_hint_solutions_are_feasible_and_retime_no_later(name):
    """Every hint planner's plan becomes a feasible integer solution whose re-timing (the
    simulator's makespan of its routes) is no later than its integer makespan, and no later
    than the planner's own plan by more than the rounding (the coalitions are only leaner)."""
    from hetuav_ros.planners.cpsat_hints import _greedy_solution, _plan_solution
    from hetuav_ros.planners.cpsat_residual import _residual

    inst = load_testset("S1", 1)[0]
    res = _residual(inst, None, 1000, True)
    if name == "greedy":
        sol = _greedy_solution(inst, None, 0, res)
        own = run_episode(inst, get_planner("greedy"), seed=0).outcome["end_time"]
    else:
        planner = get_planner(name, **({"n_gen": 5} if name in ("ga", "pso") else {}))
        plan = planner.plan(inst, 0)
        sol = _plan_solution(inst, None, res, plan.sequences)
        own = evaluate_plan(inst, plan).makespan
    assert sol is not None
    check_integer_solution(inst, res, sol)
    retimed = evaluate_plan(inst, Plan([sol.routes[u] for u in range(inst.n)])).makespan
    assert retimed <= sol.makespan / 1000 + 1e-6
    assert sol.makespan / 1000 <= own + slack(inst) + 1e-6


def test_hints_budget_and_polish():
    """An 8 s run on S1-000 (shares 0.3: GA and PSO about 2.4 s each): every hint planner
    gives a hint, the best is hinted, the whole call stays within its limit (a little over on
    a loaded machine), and the plan returned is the best re-timed candidate."""
    inst = load_testset("S1", 1)[0]
    limit = 8.0
    sched = run_episode(inst, get_planner("cpsat", time_limit=limit, ga_share=0.3, pso_share=0.3), seed=0)
    info = sched.planner["info"]
    assert validate_schedule(inst, sched) == []
    assert set(info["hints"]) == {"greedy", "dispatch", "mmfa", "ha", "cbba", "ga", "pso"}
    assert all(v is not None for v in info["hints"].values()), info.get("hint_errors")
    assert info["hint_objective"] == min(info["hints"].values())
    assert info["hints"][info["hint_source"]] == info["hint_objective"]
    assert info["objective"] <= info["hint_objective"] + TOL
    if "cpsat_objective" in info:
        assert info["cpsat_objective"] <= info["hint_objective"] + TOL
    assert info["hint_time"] + info["solve_limit"] <= limit
    assert info["plan_time"] <= limit + 3.0  # CP-SAT may stop late when the machine is busy
    costs = info["retimed_costs"]
    assert info["source"] in costs and set(costs) >= set(info["hints"])
    assert info["retimed_makespan"] == pytest.approx(min(costs.values()), abs=1e-9)
    assert costs[info["source"]] == pytest.approx(min(costs.values()), abs=1e-9)
    assert info["lower_bound"] <= info["retimed_makespan"] + TOL
    assert sched.outcome["end_time"] == pytest.approx(info["retimed_makespan"], abs=1e-9)


def test_short_limit_skips_the_search_hints():
    inst = generate(6, 3, 6, 3, 5)
    info = get_planner("cpsat", time_limit=2.0).plan(inst, seed=0).info
    assert "ga" not in info["hints"] and "pso" not in info["hints"]  # 0.3 s, 0.6 s: below GA_MIN_BUDGET
    info = get_planner("cpsat", time_limit=2.0, hint_planners=["dispatch"]).plan(inst, seed=0).info
    assert list(info["hints"]) == ["dispatch"] and info["hint_source"] == "dispatch"


def test_a_failing_hint_planner_is_skipped(monkeypatch):
    import hetuav_ros.planners.cpsat as cpsat

    real = cpsat.get_planner

    def broken(name, **options):
        if name == "mmfa":
            raise RuntimeError("mmfa is being refactored")
        return real(name, **options)

    monkeypatch.setattr(cpsat, "get_planner", broken)
    inst = bottleneck_instance()
    info = get_planner("cpsat", time_limit=TIME_LIMIT).plan(inst, seed=0).info
    assert info["hints"]["mmfa"] is None
    assert "mmfa is being refactored" in info["hint_errors"]["mmfa"]
    assert info["status"] == "OPTIMAL" and info["objective"] == pytest.approx(9.0, abs=TOL)
