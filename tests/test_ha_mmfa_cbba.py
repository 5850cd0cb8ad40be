"""HA, MMFA and CBBA: feasible complete plans on the test sets, known optima on tiny instances,
CBBA's consensus properties (full, ring and random graphs), residual problems, option checks.
``scripts/bench_baselines_simple.py`` measures them on S1..S4."""

from __future__ import annotations

import numpy as np
import pytest

from hetuav_ros.core.errors import InputError
from hetuav_ros.core.model import Instance, Task, UavType
from hetuav_ros.core.simulator import StartState
from hetuav_ros.core.testsets import load_testset
from hetuav_ros.core.validate import validate_schedule
from hetuav_ros.planners import get_planner, run_episode
from hetuav_ros.planners.follow import evaluate_plan
from hetuav_ros.planners.cbba import (_LEAVE as LEAVE, _NONE as NONE, _RESET as RESET, _SAME as SAME,
                                      _SELF as SELF, _TABLE1, _THIRD as THIRD, _UPDATE as UPDATE, _YOU as YOU,
                                      NO_WINNER, CbbaPlanner, commit_paths, communication_graph,
                                      graph_diameter, run_auction, table1)
from hetuav_ros.planners.hungarian import CoalitionTimeline

PLANNERS = ["ha", "mmfa", "cbba"]
A, B, AB = (1, 0), (0, 1), (1, 1)


@pytest.fixture(scope="module")
def testsets():
    return {"S1": load_testset("S1", limit=5), "S2": load_testset("S2", limit=3)}


def inst(types, tasks, name="hand"):
    """types: (skills, base, speed, count); tasks: (position, requirement, duration)."""
    return Instance(tuple(UavType(s, b, v, c) for s, b, v, c in types),
                    tuple(Task(p, r, q) for p, r, q in tasks), name=name)


def precedence_is_acyclic(sequences: list[list[int]]) -> bool:
    """Whether one global task order contains every sequence (no coalition cycle can deadlock)."""
    edges = {(a, b) for seq in sequences for a, b in zip(seq, seq[1:])}
    nodes = {j for seq in sequences for j in seq}
    indeg = {j: 0 for j in nodes}
    for _, b in edges:
        indeg[b] += 1
    ready = [j for j in nodes if indeg[j] == 0]
    seen = 0
    while ready:
        a = ready.pop()
        seen += 1
        for x, b in edges:
            if x == a:
                indeg[b] -= 1
                if indeg[b] == 0:
                    ready.append(b)
    return seen == len(nodes)


def is_minimal(instance: Instance, j: int, coalition: list[int]) -> bool:
    r = instance.task_req[j]
    total = instance.uav_skills[coalition].sum(axis=0)
    return all(not np.all(total - instance.uav_skills[u] >= r) for u in coalition)


# ---------------------------------------------------------------- test sets
@pytest.mark.parametrize("name", PLANNERS)
def test_schedules_validate_and_every_task_is_done(name, testsets):
    for scenario, instances in testsets.items():
        for instance in instances:
            s = run_episode(instance, get_planner(name), seed=0)
            assert validate_schedule(instance, s) == [], (scenario, instance.name)
            assert s.metrics["success_rate"] == 1.0, instance.name
            assert not s.outcome["deadlock"] and not s.outcome["timeout"]
            info = s.planner["info"]
            # the planner's timing is the simulator's: the planned makespan is the simulated one
            assert s.metrics["makespan"] == pytest.approx(info["planned_makespan"], abs=1e-9)
            assert info["unplanned"] == [] and info["uncoverable"] == []
            for t in s.tasks:  # executed coalitions are minimal: nobody waits for a UAV it does not need
                assert is_minimal(instance, t.id, t.runs[0].coalition)


@pytest.mark.parametrize("name", PLANNERS)
def test_sequences_follow_one_global_order(name, testsets):
    for instance in testsets["S1"][:3]:
        plan = get_planner(name).plan(instance, 0)
        assert precedence_is_acyclic(plan.sequences)
        assert all(len(seq) == len(set(seq)) for seq in plan.sequences)  # a UAV visits a task once
        assert {j for seq in plan.sequences for j in seq} == set(range(instance.p))


# ---------------------------------------------------------------- known optima
def three_corners() -> Instance:
    # A at (0,0), B at (1,0), AB at (0.5,1); speed 0.5. T0 (needs A+B) sits 0.1 from AB's base,
    # T1 (A) 0.1 from A's base, T2 (B) 0.1 from B's base, each 1.0 long. Best: every UAV does
    # the task next to it, all in parallel: 0.2 + 1.0 + 0.2 = 1.4. Anything else sends a UAV
    # across the map (at least 1.0 away, 2.0 time units each way).
    return inst([(A, (0.0, 0.0), 0.5, 1), (B, (1.0, 0.0), 0.5, 1), (AB, (0.5, 1.0), 0.5, 1)],
                [((0.5, 0.9), AB, 1.0), ((0.1, 0.0), A, 1.0), ((0.9, 0.0), B, 1.0)])


@pytest.mark.parametrize("name", PLANNERS)
def test_tiny_instance_gets_its_known_best_assignment(name):
    i = three_corners()
    plan = get_planner(name).plan(i, 0)
    assert plan.sequences == [[1], [2], [0]]
    assert plan.info["planned_makespan"] == pytest.approx(1.4)
    assert evaluate_plan(i, plan).makespan == pytest.approx(1.4)


@pytest.mark.parametrize("name", PLANNERS)
def test_coalition_task_and_one_uav_covering_two_slots(name):
    # T0 at (0.5,0) needs A+B: uav0 (A, base (0,0)) and uav1 (B, base (1,0)) meet there at 1.0
    # (0.5 at speed 0.5), run 1.0, fly home 1.0: makespan 3.0. T1 at (0.5,1) needs A+B too, and
    # uav2 (AB, base (0.5,1)) covers both of its slots alone, on the spot: 0 + 2.0 + 0 = 2.0.
    i = inst([(A, (0.0, 0.0), 0.5, 1), (B, (1.0, 0.0), 0.5, 1), (AB, (0.5, 1.0), 0.5, 1)],
             [((0.5, 0.0), AB, 1.0), ((0.5, 1.0), AB, 2.0)])
    plan = get_planner(name).plan(i, 0)
    assert plan.sequences == [[0], [0], [1]]
    assert evaluate_plan(i, plan).makespan == pytest.approx(3.0)


def test_mmfa_balances_finishing_times():
    # Two A UAVs at (0,0), four unit tasks on the x axis. Doing them in two pairs balances the
    # finishing times; MMFA must not give three to one UAV.
    i = inst([(A, (0.0, 0.0), 0.5, 2)], [((x, 0.0), A, 1.0) for x in (0.1, 0.2, 0.3, 0.4)])
    plan = get_planner("mmfa").plan(i, 0)
    assert sorted(len(s) for s in plan.sequences) == [2, 2]


# ---------------------------------------------------------------- CBBA consensus
def check_consensus(result) -> None:
    agents, slots = result.agents, result.slots
    assert result.converged
    assert 1 <= result.rounds <= result.round_bound
    a0 = agents[0]
    for a in agents[1:]:  # everyone agrees on winners and winning bids
        assert np.array_equal(a.winners, a0.winners)
        assert np.array_equal(a.bids, a0.bids)
    holders = np.full(len(slots), NO_WINNER)
    for a in agents:
        for s in a.bundle:  # no slot double-booked, and the bundle is what everyone thinks
            assert holders[s] == NO_WINNER
            holders[s] = a.uav
        tasks = [int(slots.task[s]) for s in a.bundle]
        assert len(tasks) == len(set(tasks)) and sorted(tasks) == sorted(a.path)  # one slot per task
        assert all(a.can_fill[s] for s in a.bundle)
        assert all(x >= y for x, y in zip(a.bundle_bids, a.bundle_bids[1:]))  # warped bids never rise
    assert np.array_equal(holders, a0.winners)
    instance = a0.inst
    for s in np.flatnonzero(holders == NO_WINNER):  # unwon only if every UAV that could fill it holds
        j = slots.task[s]                            # another slot of the task (and brings the skill)
        assert all(j in a.path for a in agents if a.can_fill[s])
    for j in set(slots.task.tolist()):  # never more UAVs than slots on a task, and the winners cover it
        winners = sorted(set(holders[slots.task == j].tolist()) - {NO_WINNER})
        assert len(winners) <= int(instance.task_req[j].sum())
        assert np.all(instance.uav_skills[winners].sum(axis=0) >= instance.task_req[j])


@pytest.mark.parametrize("graph", ["full", "ring", "random"])
def test_cbba_reaches_consensus(graph, testsets):
    for instance in testsets["S1"][:3] + testsets["S2"][:1]:
        result = run_auction(CoalitionTimeline(instance), graph=graph, seed=4)
        check_consensus(result)
        degree = sum(len(v) for v in result.neighbours.values())
        assert result.messages == result.rounds * degree


def test_cbba_plan_reports_the_auction(testsets):
    instance = testsets["S2"][0]
    planner = CbbaPlanner(graph="ring")
    plan = planner.plan(instance, 0)
    info = plan.info
    assert info["graph"] == "ring" and info["agents"] == instance.n
    assert info["diameter"] == instance.n // 2
    assert info["converged"] and info["rounds"] <= info["round_bound"]
    assert info["messages"] == info["rounds"] * 2 * instance.n
    assert info["repaired"] == 0 and info["unwon"] == 0
    assert evaluate_plan(instance, plan).tasks_done == instance.p


def test_communication_graphs():
    uavs = list(range(7))
    assert graph_diameter(communication_graph(uavs, "full")) == 1
    ring = communication_graph(uavs, "ring")
    assert all(len(v) == 2 for v in ring.values()) and graph_diameter(ring) == 3
    for seed in range(5):  # random graphs are connected (a spanning tree underneath) and seeded
        g = communication_graph(uavs, "random", seed=seed, edge_prob=0.0)
        assert sum(len(v) for v in g.values()) == 2 * (len(uavs) - 1)
        graph_diameter(g)
        assert g == communication_graph(uavs, "random", seed=seed, edge_prob=0.0)


def test_rule_table_matches_choi_table_1():
    # spot checks of Choi, Brunet and How 2009, Table 1; views as in cbba: sender k / receiver i
    assert table1(SELF, SELF, False, False, False, True) == UPDATE   # k claims it, outbids i
    assert table1(SELF, SELF, True, True, True, False) == LEAVE      # k claims it, i's bid is higher
    assert table1(SELF, THIRD, False, False, True, False) == UPDATE  # k has newer news of i's winner n
    assert table1(YOU, YOU, False, False, False, False) == RESET     # k says i, i says k
    assert table1(YOU, SELF, True, True, True, True) == LEAVE
    assert table1(THIRD, YOU, False, False, False, False) == RESET   # k says m (news not newer), i says k
    assert table1(THIRD, SAME, True, False, False, False) == UPDATE  # both say m, k's news newer
    assert table1(THIRD, THIRD, False, True, True, False) == RESET   # newer on n, older on m
    assert table1(THIRD, THIRD, True, False, False, True) == UPDATE  # newer on m, higher bid
    assert table1(NONE, YOU, False, False, False, False) == UPDATE   # k gave it up: i learns that
    assert table1(NONE, SELF, True, False, True, True) == LEAVE      # nobody vs i
    assert _TABLE1.shape == (5, 5, 16)


def test_cbba_bundle_limit_and_round_cap_still_give_complete_plans(testsets):
    instance = testsets["S1"][0]
    for options in ({"bundle_limit": 1}, {"max_rounds": 1}):
        s = run_episode(instance, get_planner("cbba", **options), seed=0)
        assert validate_schedule(instance, s) == []
        assert s.metrics["success_rate"] == 1.0
        info = s.planner["info"]
        assert info["repaired"] + info["unwon"] > 0  # incomplete slots were completed by the repair step
    assert get_planner("cbba", max_rounds=1).plan(instance, 0).info["converged"] is False


def test_cbba_conversion_breaks_a_cycle_between_paths():
    # uav0 plans T0 then T1, uav1 plans T1 then T0; both tasks need both UAVs. Followed as they
    # are, each UAV would wait at a different task for ever; the conversion commits one first.
    i = inst([(A, (0.0, 0.0), 0.5, 1), (B, (1.0, 0.0), 0.5, 1)], [((0.4, 0.5), AB, 1.0), ((0.6, 0.5), AB, 1.0)])
    tl = CoalitionTimeline(i)
    stats = commit_paths(tl, {0: [0, 1], 1: [1, 0]})
    assert stats["cycles_broken"] == 1
    plan = tl.plan({})
    assert plan.sequences[0] == plan.sequences[1]
    out = evaluate_plan(i, plan)
    assert not out.deadlock and out.tasks_done == 2


# ---------------------------------------------------------------- residual problems
def residual_start(instance: Instance) -> StartState:
    """Mid-mission: UAV 0 dead, tasks 0-9 done, the others scattered and busy a while."""
    rng = np.random.default_rng(3)
    alive = np.ones(instance.n, dtype=bool)
    alive[0] = False
    task_open = np.ones(instance.p, dtype=bool)
    task_open[:10] = False
    return StartState(t=8.0, uav_pos=rng.random((instance.n, instance.dim)),
                      uav_ready=8.0 + 2.0 * rng.random(instance.n), alive=alive, task_open=task_open)


@pytest.mark.parametrize("name", PLANNERS)
def test_residual_problem(name, testsets):
    instance = testsets["S1"][0]
    start = residual_start(instance)
    plan = get_planner(name).plan(instance, 0, start=start)
    plan.check(instance)
    assert plan.sequences[0] == []
    assert {j for seq in plan.sequences for j in seq} == set(range(10, instance.p))
    assert precedence_is_acyclic(plan.sequences)
    out = evaluate_plan(instance, plan, start)
    assert not out.deadlock and not out.timeout
    assert out.tasks_done == instance.p - 10
    assert out.makespan == pytest.approx(plan.info["planned_makespan"])
    assert out.makespan > start.t


@pytest.mark.parametrize("name", PLANNERS)
def test_residual_leaves_out_tasks_the_survivors_cannot_cover(name):
    i = three_corners()
    # only the A UAV is alive: T1 (A) can still be done, T0 (A+B) and T2 (B) cannot
    start = StartState(t=1.0, uav_pos=np.asarray(i.uav_base), uav_ready=np.ones(3),
                       alive=np.array([True, False, False]), task_open=np.ones(3, dtype=bool))
    plan = get_planner(name).plan(i, 0, start=start)
    assert plan.sequences == [[1], [], []]
    assert plan.info["uncoverable"] == [0, 2]


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("name, options", [
    ("ha", {"cost": "distance"}), ("ha", {"rounds": 3}), ("mmfa", {"fairness": "max"}),
    ("cbba", {"graph": "star"}), ("cbba", {"discount": 1.0}), ("cbba", {"discount": 0}),
    ("cbba", {"discount": "0.9"}), ("cbba", {"bundle_limit": 0}), ("cbba", {"bundle_limit": 2.5}),
    ("cbba", {"max_rounds": -1}), ("cbba", {"max_rounds": True}), ("cbba", {"edge_prob": 1.5}),
])
def test_bad_options_are_refused(name, options):
    with pytest.raises(InputError):
        get_planner(name, **options)


@pytest.mark.parametrize("name", PLANNERS)
def test_bad_seed_and_start_are_refused(name, testsets):
    instance = testsets["S1"][0]
    planner = get_planner(name)
    for seed in (-1, 1.5, "0", True):
        with pytest.raises(InputError, match="seed"):
            planner.plan(instance, seed)
    with pytest.raises(InputError):
        planner.plan(instance, 0, start="mid-mission")
    bad = StartState(t=0.0, uav_pos=np.zeros((2, 2)), uav_ready=np.zeros(instance.n),
                     alive=np.ones(instance.n, dtype=bool), task_open=np.ones(instance.p, dtype=bool))
    with pytest.raises(InputError, match="uav_pos"):
        planner.plan(instance, 0, start=bad)
    bad = StartState(t=-1.0, uav_pos=np.zeros((instance.n, 2)), uav_ready=np.zeros(instance.n),
                     alive=np.ones(instance.n, dtype=bool), task_open=np.ones(instance.p, dtype=bool))
    with pytest.raises(InputError, match="start.t"):
        planner.plan(instance, 0, start=bad)
