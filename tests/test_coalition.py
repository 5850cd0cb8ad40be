"""The planners' shared timing model (``planners.coalition``) on hand-checked cases: a
coalition of two types meeting at a task, a member dropped when not needed, start-state
ready times, dead UAVs and uncoverable tasks; flight times as the simulator computes them."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from hetuav_ros.core.errors import InputError
from hetuav_ros.core.generator import generate
from hetuav_ros.core.model import Instance, Task, UavType, travel_time
from hetuav_ros.core.simulator import StartState
from hetuav_ros.planners.follow import evaluate_plan
from hetuav_ros.planners.coalition import CoalitionTimeline, Commit, check_seed, check_start

A, B, AB = (1, 0), (0, 1), (1, 1)


def inst(types, tasks) -> Instance:
    """types: (skills, base, speed, count); tasks: (position, requirement, duration)."""
    return Instance(tuple(UavType(s, b, v, c) for s, b, v, c in types),
                    tuple(Task(p, r, q) for p, r, q in tasks), name="hand")


def meeting() -> Instance:
    # uav 0 (A) at (0, 0), speed 0.5: 0.5 away from the task, 1.0 s; uav 1 (B) at (1, 0),
    # speed 0.25: 0.5 away, 2.0 s. The task needs both skills and lasts 1.5 s.
    return inst([(A, (0.0, 0.0), 0.5, 1), (B, (1.0, 0.0), 0.25, 1)], [((0.5, 0.0), AB, 1.5)])


def test_two_types_meet_at_a_task():
    i = meeting()
    tl = CoalitionTimeline(i)
    assert tl.todo == [0] and tl.uncoverable == []
    assert tl.arrivals(0).tolist() == [1.0, 2.0]
    assert tl.earliest_start(0) == (2.0, [0, 1])          # A waits 1.0 s for B
    assert tl.makespan() == 0.0                           # nothing committed: everyone stays home
    c = tl.commit(0, [0, 1])
    assert c == Commit(0, (0, 1), 2.0, 3.5)
    assert tl.ready.tolist() == [3.5, 3.5]
    assert tl.pos.tolist() == [[0.5, 0.0], [0.5, 0.0]]
    assert tl.finish_times().tolist() == [4.5, 5.5]      # home: A 1.0 s, B 2.0 s
    plan = tl.plan({})
    assert plan.sequences == [[0], [0]] and plan.info["planned_makespan"] == 5.5
    assert evaluate_plan(i, plan).makespan == 5.5        # the simulator agrees


def test_member_dropped_when_not_needed():
    # uav 0 (A) arrives at 0.25, uav 1 (AB) at 0.75; t0 needs A and B, t1 only A
    i = inst([(A, (0.0, 0.0), 1.0, 1), (AB, (1.0, 0.0), 1.0, 1)],
             [((0.25, 0.0), AB, 1.0), ((0.25, 0.0), A, 1.0)])
    tl = CoalitionTimeline(i)
    assert tl.arrivals(0).tolist() == [0.25, 0.75]
    # latest arrival first: AB is tried first; for t0 it cannot go (only it has B), then A can
    assert tl.minimal_coalition(0, [0, 1]) == [1]
    # for t1 AB is redundant next to A, so the task starts at A's arrival
    assert tl.minimal_coalition(1, [0, 1]) == [0]
    assert tl.earliest_start(1) == (0.25, [0])
    # the order to try matters: A first, and A is the one to go
    assert tl.drop_redundant(1, [0, 1]) == [1]
    assert tl.greedy_coalition(0, tl.arrivals(0)) == [1]
    c = tl.commit(0, [0, 1])
    assert c == Commit(0, (1,), 0.75, 1.75)
    assert tl.sequences == [[], [0]] and tl.ready.tolist() == [0.0, 1.75]
    with pytest.raises(ValueError, match="does not cover"):
        tl.commit(1, [])


def test_start_state_ready_times_dead_uavs_and_uncoverable_tasks():
    # two A UAVs and one B; t0 needs both A, t1 A and B, t2 is already done
    i = inst([(A, (0.0, 0.0), 0.5, 2), (B, (1.0, 0.0), 0.25, 1)],
             [((0.0, 0.5), (2, 0), 1.0), ((0.5, 0.0), AB, 1.0), ((0.5, 0.5), A, 1.0)])
    start = StartState(t=2.0, uav_pos=np.array([[0.25, 0.0], [np.nan, np.nan], [1.0, 0.0]]),
                       uav_ready=np.array([1.0, np.nan, 3.0]), alive=np.array([True, False, True]),
                       task_open=np.array([True, True, False]))
    tl = CoalitionTimeline(i, start)
    assert tl.t0 == 2.0
    assert tl.ready[[0, 2]].tolist() == [2.0, 3.0]       # free at max(uav_ready, t)
    assert tl.todo == [1] and tl.uncoverable == [0]      # t0 needs the dead A
    assert tl.arrivals(1).tolist() == [2.5, np.inf, 5.0]
    assert tl.makespan() == 3.0                          # uav 0 home at 2.5, uav 2 already there at 3.0
    with pytest.raises(ValueError, match="does not cover"):
        tl.earliest_start(0)
    assert tl.earliest_start(1) == (5.0, [0, 2])
    tl.commit(1, [0, 2])
    plan = tl.plan({})
    assert plan.sequences == [[1], [], [1]]
    assert plan.info["planned_makespan"] == 8.0          # end 6.0, then home: 1.0 s and 2.0 s
    assert plan.info["uncoverable"] == [0] and plan.info["unplanned"] == []
    assert evaluate_plan(i, plan, start).makespan == 8.0


def test_copies_are_independent():
    tl = CoalitionTimeline(meeting())
    other = tl.copy()
    other.commit(0, [0, 1])
    assert tl.todo == [0] and tl.sequences == [[], []] and tl.ready.tolist() == [0.0, 0.0]
    assert other.flight is tl.flight


def test_exact_flight_times_are_the_simulators():
    i = generate(6, 2, 5, 2, 3)
    rng = np.random.default_rng(0)
    start = StartState(t=1.0, uav_pos=rng.random((i.n, 2)), uav_ready=np.ones(i.n),
                       alive=np.ones(i.n, dtype=bool), task_open=np.ones(i.p, dtype=bool))
    for tl, pos in ((CoalitionTimeline(i), i.uav_base), (CoalitionTimeline(i, start), start.uav_pos)):
        tp, base, v = i.task_pos, i.uav_base, i.uav_speed
        for u in range(i.n):
            for b in range(i.p):
                assert tl.flight[u, i.p, b] == travel_time(pos[u], tp[b], v[u])
                assert tl.home[u, b] == travel_time(tp[b], base[u], v[u])
                for a in range(i.p):
                    assert tl.flight[u, a, b] == travel_time(tp[a], tp[b], v[u])
            assert tl.home[u, i.p] == travel_time(pos[u], base[u], v[u])


def test_argument_checks():
    i = meeting()
    assert check_seed(np.int64(3)) == 3
    for seed in (-1, 1.5, "0", True):
        with pytest.raises(InputError, match="seed"):
            check_seed(seed)
    check_start(i, None)
    ok = {"t": 0.0, "uav_pos": np.zeros((2, 2)), "uav_ready": np.zeros(2), "alive": np.ones(2, dtype=bool),
          "task_open": np.ones(1, dtype=bool)}
    check_start(i, StartState(**ok))
    with pytest.raises(InputError, match="start"):
        check_start(i, "mid-mission")
    for field, value in (("t", -1.0), ("t", True), ("uav_pos", np.zeros((3, 2))),
                         ("uav_ready", np.array([0.0, np.inf])), ("task_open", np.ones(2, dtype=bool))):
        with pytest.raises(InputError, match=f"start.{field}"):
            CoalitionTimeline(i, StartState(**{**ok, field: value}))
    # a dead UAV's position and ready time may be unknown
    check_start(i, StartState(**{**ok, "alive": np.array([True, False]),
                                 "uav_pos": np.array([[0.0, 0.0], [np.nan, np.nan]])}))


def test_decoder_and_timing_model_import_no_pymoo():
    code = ("import sys; import hetuav_ros.planners.decoding, hetuav_ros.planners.coalition; "
            "sys.exit('pymoo' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
