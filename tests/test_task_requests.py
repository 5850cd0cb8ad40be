"""Tasks requested at run time in the core (``Simulator.add_task`` / ``cancel_task``), on
small hand-made instances whose answers were worked out by hand, and a property test.

Speeds are 0.2, so a flight of distance x takes 5x time units.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hetuav_ros.core.config import Perturbation, SimConfig
from hetuav_ros.core.errors import InputError, InstanceError
from hetuav_ros.core.model import Instance, Task, UavType
from hetuav_ros.core.observation import ObservationBuilder
from hetuav_ros.core.schedule import Schedule
from hetuav_ros.core.simulator import Simulator, requested_duration
from hetuav_ros.core.validate import validate_schedule
from hetuav_ros.core.view import CANCELLED, HIDDEN, OPEN, TASK_FAILED
from hetuav_ros.planners import get_planner
from hetuav_ros.planners.spec import planner_from_spec

A, B = (1, 0), (0, 1)


def inst(types, tasks) -> Instance:
    return Instance(uav_types=tuple(UavType(*t) for t in types), tasks=tuple(Task(*t) for t in tasks))


def finish(sim, planner):
    while not sim.done:
        sim.act(planner.decide(sim.view()))
    return sim.schedule(planner={"name": planner.name})


def greedy(instance):
    g = get_planner("greedy")
    g.reset(instance, 0)
    return g


def segs(sched, u):
    return [(s.kind, round(s.start, 9), round(s.end, 9), s.target) for s in sched.uavs[u].segments]


ONE = inst([(A, (0.0, 0.0), 0.2, 1)], [((0.5, 0.0), A, 1.0)])
"""One UAV at the origin; T0 at (0.5, 0), 1.0 long: out 2.5, execute to 3.5, home at 6.0."""


def test_request_after_the_end_reopens_the_mission():
    sim = Simulator(ONE)
    g = greedy(ONE)
    while not sim.done:
        sim.act(g.decide(sim.view()))
    assert sim.end_time == pytest.approx(6.0)
    # T1 at (0, 0.3), 2.0 long, requested at t = 10: out 1.5 (11.5), execute to 13.5, home at 15.0
    j = sim.add_task(Task((0.0, 0.3), A, 2.0), t=10.0, request="r-1")
    assert j == 1 and not sim.done and sim.pending == (0,)
    sched = finish(sim, g)
    assert sched.metrics["makespan"] == pytest.approx(15.0)
    assert sched.outcome["busy_periods"] == [[0.0, pytest.approx(6.0)], [10.0, pytest.approx(15.0)]]
    # the stay at base between the two busy periods is one segment: the timeline stays contiguous
    assert segs(sched, 0) == [("fly", 0.0, 2.5, 0), ("execute", 2.5, 3.5, 0), ("fly", 3.5, 6.0, None),
                              ("base", 6.0, 10.0, None), ("fly", 10.0, 11.5, 1), ("execute", 11.5, 13.5, 1),
                              ("fly", 13.5, 15.0, None)]
    assert sched.requested == [{"task": 1, "request": "r-1", "t": 10.0, "position": [0.0, 0.3], "requirement": [1, 0],
                                "duration": 2.0, "cancelled": None}]
    assert sched.tasks[1].appear == 10.0
    assert validate_schedule(ONE, sched) == []
    again = Schedule.from_dict(sched.to_dict())
    assert validate_schedule(ONE, again) == []


def test_request_mid_mission_wakes_the_uav_flying_home():
    sim = Simulator(ONE)
    g = greedy(ONE)
    sim.act(g.decide(sim.view()))                      # t = 0: to T0
    assert sim.t == pytest.approx(3.5)                 # free at T0 when it is done
    # requested now: it appears at this instant, after the pending UAV decided (base, the only
    # legal action); the appearance wakes it on its way home: (0.5, 0) -> (0.5, 0.4) is 2.0
    j = sim.add_task(Task((0.5, 0.4), A, 1.0))
    assert sim.task_status[j] == HIDDEN and sim.view().mask.tolist() == [True, False, False]
    sim.act(0)
    assert sim.task_status[j] == OPEN and sim.deciding == 0 and sim.t == pytest.approx(3.5)
    sched = finish(sim, g)
    # 3.5 + 2.0 = 5.5 at T1, execute to 6.5, home over sqrt(0.41) = 0.6403: 3.2016 more
    assert sched.metrics["makespan"] == pytest.approx(6.5 + 5 * math.sqrt(0.41))
    assert sched.metrics["success_rate"] == 1.0 and sched.metrics["tasks_done"] == 2
    assert validate_schedule(ONE, sched) == []


TWO = inst([(A, (0.0, 0.0), 0.2, 1), (B, (1.0, 0.0), 0.2, 1)], [((0.5, 0.0), (1, 1), 1.0)])


def test_cancel_releases_the_prelocks_and_the_task_leaves_the_mission():
    sim = Simulator(TWO)
    first = sim.deciding
    sim.act(1)                                          # the first UAV pre-locks T0
    assert sim.prelock[first] == 0
    sim.cancel_task(0)
    assert sim.task_status[0] == CANCELLED and sim.prelock[first] == -1
    assert set(sim.pending) == {0, 1}                   # the released UAV decides again
    sched = finish(sim, greedy(TWO))
    kinds = [(e.kind, e.uav, e.task) for e in sched.events]
    assert ("abandon", first, 0) in kinds and ("cancel", None, 0) in kinds
    assert sched.tasks[0].status == "cancelled" and sched.metrics["makespan"] == 0.0
    assert sched.metrics["success_rate"] == 1.0        # nothing is left to do: p = 0
    assert validate_schedule(TWO, sched) == []


def test_cancel_refuses_a_running_or_unknown_task():
    sim = Simulator(ONE)
    sim.act(1)
    assert sim.task_status[0] == 3                      # done by the time the UAV decides again
    with pytest.raises(InputError, match="done: only a task not started"):
        sim.cancel_task(0)
    with pytest.raises(InputError, match=r"task = 7"):
        sim.cancel_task(7)


def test_requests_the_fleet_cannot_cover():
    sim = Simulator(TWO)
    with pytest.raises(InstanceError, match="not coverable"):
        sim.add_task(Task((0.2, 0.2), (2, 0), 1.0))     # the whole fleet has one A
    assert sim.inst.p == 1                               # nothing half-added
    sim.fail_now(1)                                      # B is gone: (0, 1) fails when it appears
    j = sim.add_task(Task((0.2, 0.2), B, 1.0))
    finish(sim, greedy(TWO))
    assert sim.task_status[j] == TASK_FAILED


def test_request_times_in_the_past_are_refused():
    sim = Simulator(ONE)
    sim.act(1)
    with pytest.raises(InputError, match="now or later"):
        sim.add_task(Task((0.1, 0.1), A, 1.0), t=1.0)


def test_requested_durations_follow_the_perturbation_and_the_validator_rederives_them():
    pert = Perturbation(param_variation=0.3)
    sim = Simulator(ONE, perturbation=pert, seed=5)
    g = greedy(ONE)
    sim.act(g.decide(sim.view()))
    j = sim.add_task(Task((0.3, 0.3), A, 2.0), request="x")
    assert sim.duration[j] == requested_duration(2.0, pert, 5, j) != 2.0
    sched = finish(sim, g)
    assert validate_schedule(ONE, sched) == []
    bad = Schedule.from_dict(sched.to_dict())
    bad.requested[0]["t"] += 1.0
    assert any("requested at" in p for p in validate_schedule(ONE, bad))
    bad = Schedule.from_dict(sched.to_dict())
    bad.perturbation["task_duration"][j] *= 1.1
    assert any("(requested)" in p for p in validate_schedule(ONE, bad))
    bad = Schedule.from_dict(sched.to_dict())
    bad.requested[0]["task"] = 5
    assert any("requested tasks follow" in p for p in validate_schedule(ONE, bad))


def test_observation_builder_grows_and_keeps_its_history():
    sim = Simulator(TWO)
    g = greedy(TWO)
    b = ObservationBuilder(TWO)
    u = sim.deciding
    first = b.build(sim.view())
    sim.act(g.decide(sim.view()))
    sim.add_task(Task((0.2, 0.2), A, 1.0))
    while sim.deciding != u:
        sim.act(g.decide(sim.view()))
    grown = b.build(sim.view())
    assert grown.tasks.shape[1] == 3 and first.tasks.shape[1] == 2
    np.testing.assert_array_equal(grown.tasks[-2, :2], first.tasks[-1])  # the old frame, shifted
    assert not grown.tasks[-2, 2].any() and not grown.task_visible[-2, 2] and not grown.mask[-2, 2]
    assert grown.task_visible[-1, 2] and grown.mask[-1, 2]


@pytest.mark.parametrize("name", ["greedy", "earliest", "policy", "lookahead:budget=2,base=earliest",
                                  "lookahead:budget=2,plan_gens=2"])
def test_online_planners_take_requested_tasks(name):
    from hetuav_ros.core.testsets import load_testset
    base = load_testset("S1")[0]
    planner = planner_from_spec(name)
    planner.reset(base, 0)
    sim = Simulator(base, seed=0)
    plan = [(1.0, Task((0.5, 0.5), (1,) + (0,) * (base.d - 1), 1.0)), (4.0, Task((0.9, 0.1), (1,) * base.d, 2.0))]
    while not sim.done or plan:
        while plan and (sim.done or sim.t >= plan[0][0]):
            t, task = plan.pop(0)
            sim.add_task(task, t=max(t, sim.t))
        if not sim.done:
            sim.act(planner.decide(sim.view()))
    sched = sim.schedule(planner={"name": name})
    assert sched.metrics["success_rate"] == 1.0 and sched.metrics["tasks_done"] == base.p + 2
    assert validate_schedule(base, sched) == []


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), data=st.data())
def test_random_requests_and_cancels_give_valid_schedules(seed, data):
    rng = np.random.default_rng(seed)
    types = [(A, (0.0, 0.0), 0.2, 2), (B, (1.0, 1.0), 0.2, 2), ((1, 1), (0.0, 1.0), 0.2, 1)]
    base = inst(types, [(tuple(rng.uniform(0, 1, 2)), (1, 1), 1.0)])
    sim = Simulator(base, SimConfig(), Perturbation(param_variation=0.2), seed=seed)
    planner = get_planner("earliest")
    planner.reset(base, seed)
    steps = data.draw(st.lists(st.tuples(st.sampled_from(["add", "cancel", "act"]), st.floats(0, 3)),
                               min_size=5, max_size=40))
    requested = 0
    for kind, dt in steps:
        if kind == "add":
            req = tuple(int(x) for x in rng.integers(0, 2, 2))
            req = req if any(req) else (1, 0)
            sim.add_task(Task(tuple(rng.uniform(0, 1, 2)), req, float(rng.uniform(0.5, 2))), t=sim.t + dt)
            requested += 1
        elif kind == "cancel":
            cand = np.flatnonzero((sim.task_status == OPEN) | (sim.task_status == HIDDEN))
            if cand.size:
                sim.cancel_task(int(cand[0]))
        elif not sim.done:
            sim.act(planner.decide(sim.view()))
    sched = finish(sim, planner)
    assert len(sched.requested) == requested and len(sched.tasks) == 1 + requested
    assert all(t.status in ("done", "cancelled") for t in sched.tasks)
    assert validate_schedule(base, sched) == []
