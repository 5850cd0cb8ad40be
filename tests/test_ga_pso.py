"""GA and PSO (pymoo) over the shared priority-order decoder: feasibility, seeds, residual
problems, option checks, and the decoder's no-deadlock property. Budgets are tiny here;
``scripts/bench_metaheuristics.py`` measures the default ones."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hetuav_ros.core.errors import InputError
from hetuav_ros.core.generator import generate
from hetuav_ros.core.model import Instance, Task, UavType
from hetuav_ros.core.simulator import StartState
from hetuav_ros.core.testsets import load_testset
from hetuav_ros.core.validate import validate_schedule
from hetuav_ros.planners import get_planner, run_episode
from hetuav_ros.planners.base import Plan
from hetuav_ros.planners.follow import evaluate_plan
from hetuav_ros.planners.decoding import Decoder, keys_from_order, order_from_keys

SMALL = {"pop_size": 8, "n_gen": 4}
METAHEURISTICS = ["ga", "pso"]


@pytest.fixture(scope="module")
def s1():
    return load_testset("S1", limit=3)


@pytest.mark.parametrize("name", METAHEURISTICS)
def test_schedules_validate_and_every_task_is_done(name, s1):
    for inst in s1:
        s = run_episode(inst, get_planner(name, **SMALL), seed=0)
        assert validate_schedule(inst, s) == []
        assert s.metrics["success_rate"] == 1.0
        assert not s.outcome["deadlock"] and not s.outcome["timeout"]
        info = s.planner["info"]
        assert info["evaluations"] >= info["simulations"] >= 1
        assert info["generations"] == SMALL["n_gen"]
        # the run's makespan is the best fitness found, which is never worse than the seed
        assert s.metrics["makespan"] == pytest.approx(info["best_cost"])
        assert info["best_cost"] <= info["decoder_cost"] + 1e-9


@pytest.mark.parametrize("name", METAHEURISTICS)
def test_same_seed_same_plan(name, s1):
    inst = s1[1]
    a = get_planner(name, **SMALL).plan(inst, 7)
    b = get_planner(name, **SMALL).plan(inst, 7)
    assert a.sequences == b.sequences
    assert a.info["best_cost"] == b.info["best_cost"]


def test_search_improves_on_the_decoder_alone(s1):
    inst = s1[0]
    floor = run_episode(inst, get_planner("dispatch")).metrics["makespan"]
    for name in METAHEURISTICS:
        plan = get_planner(name, pop_size=20, n_gen=10).plan(inst, 0)
        assert plan.info["best_cost"] < floor


def test_mutation_rate_is_the_documented_one():
    from pymoo.core.population import Population
    from pymoo.core.problem import Problem

    from hetuav_ros.planners.ga import inversion_mutation
    problem = Problem(n_var=20, n_obj=1, xl=0, xu=19, vtype=int)
    X = np.tile(np.arange(20), (4000, 1))
    out = inversion_mutation(0.5).do(problem, Population.new(X=X), random_state=np.random.default_rng(0))
    changed = (out.get("X") != X).any(axis=1).mean()  # segments are >= 2 long: an inversion always changes X
    assert 0.44 < changed < 0.53


def test_random_keys_round_trip():
    order = [3, 0, 4, 1, 2]
    assert order_from_keys(keys_from_order(order, 5)).tolist() == order


@st.composite
def small_instances(draw):
    per_type = draw(st.integers(1, 3))
    d = draw(st.integers(2, 4))
    m = draw(st.integers(1, min(3, 2 ** d - 1)))
    p = draw(st.integers(1, 7))
    inst = generate(per_type * m, m, p, d, draw(st.integers(0, 10_000)), r_max=draw(st.sampled_from([1, 2])),
                    dim=draw(st.sampled_from([2, 3])), t_limit=10_000.0)
    return inst, draw(st.permutations(range(p)))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_instances())
def test_decoded_plans_never_deadlock_and_the_simulator_agrees(case):
    inst, order = case
    decoder = Decoder(inst)
    decoded = decoder.decode(order)
    out = evaluate_plan(inst, Plan(decoded.sequences))
    assert not out.deadlock and not out.timeout
    assert out.tasks_done == inst.p
    assert out.cost == pytest.approx(decoded.makespan, abs=1e-9)
    for j, members in decoded.coalitions.items():
        cover = inst.uav_skills[members].sum(axis=0)
        assert np.all(cover >= inst.task_req[j])
        for u in members:  # minimal: no member can be dropped
            rest = [w for w in members if w != u]
            assert not np.all(inst.uav_skills[rest].sum(axis=0) >= inst.task_req[j])


def tiny() -> Instance:
    return Instance(
        uav_types=(UavType((1, 0), (0.0, 0.0), count=2), UavType((0, 1), (1.0, 0.0), count=1)),
        tasks=(Task((0.5, 0.5), (1, 1), 1.0), Task((0.2, 0.8), (1, 0), 2.0), Task((0.9, 0.1), (0, 1), 0.5),
               Task((0.1, 0.1), (1, 0), 1.5)),
    )


@pytest.mark.parametrize("name", METAHEURISTICS)
def test_tiny_problems_are_solved_exactly(name):
    inst = tiny()
    decoder = Decoder(inst)
    best = min(evaluate_plan(inst, Plan(decoder.decode(o).sequences)).cost
               for o in itertools.permutations(range(inst.p)))
    plan = get_planner(name).plan(inst, 0)
    assert plan.info["best_cost"] == pytest.approx(best)
    assert plan.info["generations"] == 0


def residual_start(inst: Instance) -> StartState:
    """Mid-mission: UAV 0 dead, tasks 0-9 done, the others scattered and busy a while."""
    rng = np.random.default_rng(3)
    alive = np.ones(inst.n, dtype=bool)
    alive[0] = False
    task_open = np.ones(inst.p, dtype=bool)
    task_open[:10] = False
    return StartState(t=8.0, uav_pos=rng.random((inst.n, inst.dim)), uav_ready=8.0 + 2.0 * rng.random(inst.n),
                      alive=alive, task_open=task_open)


@pytest.mark.parametrize("name", METAHEURISTICS + ["dispatch"])
def test_residual_problem(name, s1):
    inst = s1[0]
    start = residual_start(inst)
    plan = get_planner(name, **({} if name == "dispatch" else SMALL)).plan(inst, 0, start=start)
    plan.check(inst)
    assert plan.sequences[0] == []
    planned = sorted(j for seq in plan.sequences for j in set(seq))
    assert set(planned) == set(range(10, inst.p))
    out = evaluate_plan(inst, plan, start)
    assert not out.deadlock and not out.timeout
    assert out.tasks_done == inst.p - 10
    assert out.makespan > start.t
    if name != "dispatch":
        assert out.cost == pytest.approx(plan.info["best_cost"])


def test_residual_leaves_out_tasks_the_survivors_cannot_cover():
    inst = tiny()
    start = StartState(t=1.0, uav_pos=np.asarray(inst.uav_base), uav_ready=np.ones(3),
                       alive=np.array([True, True, False]), task_open=np.ones(4, dtype=bool))
    decoder = Decoder(inst, start)
    assert decoder.tasks == [1, 3]  # tasks 0 and 2 need skill 1, only UAV 2 had it
    plan = get_planner("ga").plan(inst, 0, start=start)
    assert plan.sequences[2] == [] and sorted(plan.sequences[0] + plan.sequences[1]) == [1, 3]


@pytest.mark.parametrize("name", METAHEURISTICS)
@pytest.mark.parametrize("options", [
    {"pop_size": 0}, {"pop_size": 2.5}, {"n_gen": 0}, {"n_gen": True}, {"time_limit": -1.0},
    {"time_limit": math.inf}, {"time_limit": "10"}, {"colour": "red"},
])
def test_bad_options_are_refused(name, options):
    with pytest.raises(InputError):
        get_planner(name, **options)


def test_bad_probabilities_are_refused():
    for options in ({"mutation_prob": 1.5}, {"crossover_prob": -0.1}):
        with pytest.raises(InputError):
            get_planner("ga", **options)
    for options in ({"max_velocity_rate": 0.0}, {"max_velocity_rate": 2.0}):
        with pytest.raises(InputError):
            get_planner("pso", **options)


@pytest.mark.parametrize("name", METAHEURISTICS)
def test_bad_seed_and_start_are_refused(name, s1):
    inst = s1[0]
    planner = get_planner(name, **SMALL)
    with pytest.raises(InputError):
        planner.plan(inst, -1)
    with pytest.raises(InputError):
        planner.plan(inst, 0, start="mid-mission")
    bad = StartState(t=0.0, uav_pos=np.zeros((2, 2)), uav_ready=np.zeros(inst.n),
                     alive=np.ones(inst.n, dtype=bool), task_open=np.ones(inst.p, dtype=bool))
    with pytest.raises(InputError, match="uav_pos"):
        planner.plan(inst, 0, start=bad)


def test_time_limit_stops_the_search(s1):
    plan = get_planner("ga", pop_size=20, n_gen=10_000, time_limit=0.3).plan(s1[0], 0)
    assert 1 <= plan.info["generations"] < 10_000
    assert plan.info["plan_time"] < 5.0


def test_online_top_picks_the_plan_the_uavs_follow_best():
    """``online_top``: of the K best plans, the one that ends first under the online rules.
    On S1 #3 (5 x 20 GA, seed 0) the GA's best plan (plan-mode 24.84) ends at 25.51 when the
    UAVs follow it with CCT on; another plan of the same plan-mode cost ends at 24.84. The
    pick never ends later online than the GA's best and never has a better plan-mode cost."""
    from hetuav_ros.core.generator import generate_scenario
    from hetuav_ros.planners.follow import online_end_time
    from hetuav_ros.planners.ga import GaPlanner
    from hetuav_ros.planners.simple import EarliestStartPlanner

    for k in (3, 5, 6):
        inst = generate_scenario("S1", k)
        best = GaPlanner(n_gen=5, pop_size=20).plan(inst, 0)
        pick = GaPlanner(n_gen=5, pop_size=20, online_top=30).plan(inst, 0)
        online_best = online_end_time(inst, best, EarliestStartPlanner())
        assert pick.info["online_end_time"] == online_end_time(inst, pick, EarliestStartPlanner())
        assert pick.info["online_end_time"] <= online_best
        assert pick.info["plan_cost"] >= best.info["best_cost"] == evaluate_plan(inst, best).cost
        assert validate_schedule(inst, run_episode(inst, _Fixed(pick))) == []
        if k == 3:
            assert online_best == pytest.approx(25.512, abs=1e-3)
            assert pick.info["online_end_time"] == pytest.approx(24.840, abs=1e-3)
            assert pick.sequences != best.sequences
    with pytest.raises(InputError, match="online_top"):
        GaPlanner(online_top=-1)


def test_online_top_on_a_residual_mission_picks_by_the_online_end_from_that_state():
    """With a ``StartState`` (a re-plan after an event) the pick is scored from that state: its
    online end time is the one ``online_end_time`` gives from the same start, never later than
    the GA's best plan's, and the plan covers the residual mission only."""
    from hetuav_ros.core.generator import generate_scenario
    from hetuav_ros.core.simulator import StartState
    from hetuav_ros.planners.follow import online_end_time
    from hetuav_ros.planners.ga import GaPlanner
    from hetuav_ros.planners.simple import EarliestStartPlanner

    inst = generate_scenario("S2", 1)
    n, p = inst.n, inst.p
    rng = np.random.default_rng(7)
    alive = np.ones(n, dtype=bool)
    alive[[2, 9]] = False  # two UAVs failed
    task_open = rng.random(p) < 0.6
    pos = inst.task_pos[rng.integers(0, p, n)].astype(float)
    ready = 6.0 + np.where(rng.random(n) < 0.3, rng.random(n) * 3, 0.0)  # some finish a task first
    start = StartState(t=6.0, uav_pos=pos, uav_ready=ready, alive=alive, task_open=task_open)
    best = GaPlanner(n_gen=5, pop_size=20).plan(inst, 0, start=start)
    pick = GaPlanner(n_gen=5, pop_size=20, online_top=30).plan(inst, 0, start=start)
    online = online_end_time(inst, pick, EarliestStartPlanner(), start=start)
    assert pick.info["online_end_time"] == online
    assert online <= online_end_time(inst, best, EarliestStartPlanner(), start=start)
    assert pick.info["plan_cost"] >= best.info["best_cost"]
    planned = sorted(j for seq in pick.sequences for j in seq)
    assert set(planned) <= set(np.flatnonzero(task_open).tolist())
    assert all(not pick.sequences[u] for u in (2, 9))


class _Fixed:
    """An offline planner that returns a plan made before (run_episode executes it in plan mode)."""

    kind, name = "offline", "fixed"

    def __init__(self, plan: Plan):
        self.fixed = plan

    def settings(self) -> dict:
        return {}

    def plan(self, instance, seed, start=None) -> Plan:
        return self.fixed
