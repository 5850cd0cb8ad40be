"""The rules of the world on small hand-made instances whose answers were worked out by hand.

Speeds are 0.2 everywhere, so a flight of distance x takes 5x time units.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hetuav_ros.core.config import Perturbation, SimConfig
from hetuav_ros.core.errors import InputError
from hetuav_ros.core.model import Instance, Task, UavType
from hetuav_ros.core.simulator import Simulator
from hetuav_ros.core.view import OPEN
from hetuav_ros.planners import OnlinePlanner, get_planner, run_episode

A, B = (1, 0), (0, 1)


def inst(types, tasks, **kw) -> Instance:
    return Instance(uav_types=tuple(UavType(*t) for t in types), tasks=tuple(Task(*t) for t in tasks), **kw)


def play(instance, planner, seed=0, config=None, perturbation=None, failures=None):
    sim = Simulator(instance, config, perturbation, seed=seed, failures=failures)
    planner.reset(instance, seed)
    while not sim.done:
        sim.act(planner.decide(sim.view()))
    return sim, sim.schedule(planner={"name": planner.name})


def segs(sched, u):
    return [(s.kind, round(s.start, 9), round(s.end, 9), s.target) for s in sched.uavs[u].segments]


class Scripted(OnlinePlanner):
    """Follows a per-UAV list of first choices (task ids), then behaves as greedy."""

    name = "scripted"

    def __init__(self, first: dict[int, list[int]]):
        self.first = {u: list(v) for u, v in first.items()}
        self.greedy = get_planner("greedy")

    def decide(self, view):
        todo = self.first.get(view.uav)
        if todo:
            j = todo.pop(0)
            assert view.mask[j + 1], f"scripted choice task {j} not legal for uav {view.uav}"
            return j + 1
        return self.greedy.decide(view)


# --------------------------------------------------------------------------------------------
def test_two_types_joint_task_then_solo_task():
    # uav0 (A) at (0,0), uav1 (B) at (1,0). T0 at (0.5,0) needs A+B, 2.0 long; T1 at (0,0.6) needs A.
    # Both reach T0 at 2.5, execute until 4.5. uav1 has nothing left: home at 4.5 + 2.5 = 7.0.
    # uav0 flies to T1: sqrt(0.61)/0.2, executes 1.0, flies home 0.6/0.2 = 3.0.
    i = inst([(A, (0.0, 0.0)), (B, (1.0, 0.0))], [((0.5, 0.0), (1, 1), 2.0), ((0.0, 0.6), (1, 0), 1.0)])
    sim, s = play(i, get_planner("greedy"))
    leg = math.sqrt(0.61) / 0.2
    assert s.tasks[0].runs[0].start == pytest.approx(2.5) and s.tasks[0].runs[0].end == pytest.approx(4.5)
    assert s.tasks[0].runs[0].coalition == [0, 1]
    assert s.tasks[1].runs[0].start == pytest.approx(4.5 + leg)
    assert s.tasks[1].runs[0].coalition == [0]
    assert segs(s, 1) == [("fly", 0.0, 2.5, 0), ("execute", 2.5, 4.5, 0), ("fly", 4.5, 7.0, None)]
    assert s.metrics["makespan"] == pytest.approx(4.5 + leg + 1.0 + 3.0)
    assert s.metrics["waiting_total"] == pytest.approx(0.0)
    assert s.metrics["success_rate"] == 1.0
    assert not s.outcome["timeout"] and not s.outcome["deadlock"]


def test_waiting_for_a_slower_partner_with_cct_rollbacks():
    # T0 at (0.2,0) needs A+B. uav0 arrives at 1.0, uav1 (from (1,0)) at 4.0. uav0 waits 3.0.
    # CCT: uav0's tau = 1.5*1.0 + 1.2*(2-1)*t_hist0(1.0) = 2.7 -> rollback at 2.7; it is at T0 and T0
    # still needs A, so it re-locks: tau = max(0.5, 0 + 1.2) = 1.2 -> rollback at 3.9, re-lock, expiry
    # 5.1 > 4.0: the task starts at 4.0 with both, ends 5.0. Homes: 1.0 and 4.0 -> makespan 9.0.
    i = inst([(A, (0.0, 0.0)), (B, (1.0, 0.0))], [((0.2, 0.0), (1, 1), 1.0)])
    sim, s = play(i, get_planner("greedy"))
    assert [(e.kind, round(e.t, 9), e.uav) for e in s.events if e.kind == "rollback"] == [
        ("rollback", 2.7, 0), ("rollback", 3.9, 0)]
    assert s.tasks[0].runs[0].start == pytest.approx(4.0)
    assert s.metrics["makespan"] == pytest.approx(9.0)
    assert s.metrics["waiting_total"] == pytest.approx(3.0)
    assert s.metrics["rollbacks"] == 2
    # the wait is one contiguous stretch split only at the rollbacks
    waits = [(a, b) for k, a, b, _ in segs(s, 0) if k == "wait"]
    assert waits == [(1.0, 2.7), (2.7, 3.9), (3.9, 4.0)]
    # without CCT the same mission has no rollbacks and the same times
    _, s2 = play(i, get_planner("greedy"), config=SimConfig(cct=False))
    assert s2.metrics["rollbacks"] == 0 and s2.metrics["makespan"] == pytest.approx(9.0)


def cross_instance():
    # uav0 (A) at (0,0), uav1 (B) at (1,0). T0 at (0.1,0) and T1 at (0.8,0) both need A+B, 1.0 long.
    return inst([(A, (0.0, 0.0)), (B, (1.0, 0.0))], [((0.1, 0.0), (1, 1), 1.0), ((0.8, 0.0), (1, 1), 1.0)])


def test_cct_breaks_the_cross_deadlock_and_the_cascade_completes_the_mission():
    # uav0 -> T0 (arrives 0.5, tau = 1.5*0.5 + 1.2 = 1.95), uav1 -> T1 (arrives 1.0, tau = 1.5 + 1.2 = 2.7).
    # 1.95: uav0 times out, joins T1 (its coalition is forming): 0.7/0.2 = 3.5 -> arrives 5.45.
    # 2.7: uav1 (cascade) times out; T1 still needs B, so it re-locks at distance 0: tau 1.2 -> 3.9, 5.1,
    # 6.3. uav0 arrives 5.45: T1 runs 5.45..6.45. Both fly to T0 (3.5): 9.95..10.95. Homes: 0.5 and 4.5.
    i = cross_instance()
    sim, s = play(i, Scripted({0: [0], 1: [1]}))
    rb = [(round(e.t, 9), e.uav, e.task) for e in s.events if e.kind == "rollback"]
    assert rb == [(1.95, 0, 0), (2.7, 1, 1), (3.9, 1, 1), (5.1, 1, 1)]
    assert s.tasks[1].runs[0].start == pytest.approx(5.45)
    assert s.tasks[0].runs[0].start == pytest.approx(9.95)
    assert s.metrics["success_rate"] == 1.0
    assert s.metrics["makespan"] == pytest.approx(15.45)
    # uav0's rollback at T0 released its place: T0's remaining requirement is back to [1, 1]
    assert not s.outcome["deadlock"]


def test_without_cct_the_cross_instance_is_reported_as_deadlocked():
    i = cross_instance()
    sim, s = play(i, Scripted({0: [0], 1: [1]}), config=SimConfig(cct=False))
    assert s.outcome["deadlock"] is True and s.outcome["timeout"] is False
    assert s.outcome["end_time"] == pytest.approx(1.0)  # nothing can happen once uav1 is waiting too
    assert s.metrics["success_rate"] == 0.0
    assert s.metrics["makespan"] == pytest.approx(i.t_limit)  # a failed episode counts as t_limit


def test_pre_locked_uav_is_released_when_the_task_starts_without_it():
    # Two A's: uav0 at (0,0), uav1 at (1,0); T0 at (0.1,0) needs one A. Whoever decides first takes T0;
    # the other then has no legal task and stays home. Force both onto T0 through plan mode:
    # uav0 arrives 0.5 and starts it; uav1, en route, is no longer needed and turns home at 0.5.
    i = inst([(A, (0.0, 0.0), 0.2, 1), ((1, 1), (1.0, 0.0))], [((0.1, 0.0), (1, 0), 1.0)])
    from hetuav_ros.planners import OfflinePlanner, Plan

    class Both(OfflinePlanner):
        name = "both"

        def plan(self, instance, seed):
            return Plan([[0], [0]])

    s = run_episode(i, Both())
    assert s.tasks[0].runs[0].coalition == [0]
    k, a, b, tgt = segs(s, 1)[0]
    assert (k, a, b, tgt) == ("fly", 0.0, 0.5, 0)
    assert s.uavs[1].segments[0].end_pos == pytest.approx([0.9, 0.0])
    assert segs(s, 1)[1][:3] == ("fly", 0.5, 1.0)  # from (0.9,0) back to (1,0): 0.1 / 0.2 = 0.5


def test_wake_up_an_idle_uav_when_a_failure_releases_a_place():
    # uav0, uav1: type A at (0,0); uav2: type B at (1,0). T0 at (0.5,0) needs A+B, 1.0 long.
    # At t=0 one A (the first in the seeded order) and uav2 take T0; the other A has nothing to do
    # and stays home. The chosen A fails at t=1.0 (at (0.2,0)): its place is released, the idle A is
    # woken at 1.0, flies 2.5 -> 3.5. uav2 arrived at 2.5 (tau = 1.5*2.5 + 1.2 = 4.95 > 3.5), waits
    # 1.0. T0 runs 3.5..4.5; homes take 2.5: makespan 7.0 (the failed UAV does not count).
    i = inst([(A, (0.0, 0.0), 0.2, 2), (B, (1.0, 0.0))], [((0.5, 0.0), (1, 1), 1.0)])
    _, plain = play(i, get_planner("greedy"), seed=3)
    first_a = [u for u in plain.tasks[0].runs[0].coalition if u in (0, 1)][0]
    other_a = 1 - first_a
    sim, s = play(i, get_planner("greedy"), seed=3, failures={first_a: 1.0})
    assert s.uavs[first_a].segments[-1].kind == "failed"
    assert s.uavs[first_a].segments[-1].start_pos == pytest.approx([0.2, 0.0])
    assert s.tasks[0].runs[0].coalition == sorted([other_a, 2])
    assert s.tasks[0].runs[0].start == pytest.approx(3.5)
    assert segs(s, other_a)[0][:3] == ("base", 0.0, 1.0)
    assert s.metrics["makespan"] == pytest.approx(7.0)
    assert s.metrics["waiting_total"] == pytest.approx(1.0)
    assert s.metrics["success_rate"] == 1.0


def test_failure_mid_execution_interrupts_and_reopens_the_task():
    # uav0 (A) and uav1 (B) reach T0 at 2.5 (5.0 long). uav1 fails at 3.0: the survivors (uav0) no longer
    # cover [1,1]: the run is interrupted, T0 re-opens, and nobody left has skill B: T0 fails, uav0 goes
    # home at 3.0 (arrives 5.5). The episode ends there instead of running to t_limit.
    i = inst([(A, (0.0, 0.0)), (B, (1.0, 0.0))], [((0.5, 0.0), (1, 1), 5.0)])
    sim, s = play(i, get_planner("greedy"), failures={1: 3.0})
    assert [(r.start, r.end, r.interrupted) for r in s.tasks[0].runs] == [(2.5, 3.0, True)]
    assert s.tasks[0].status == "failed"
    assert s.metrics["success_rate"] == 0.0
    assert not s.outcome["timeout"]
    assert s.outcome["end_time"] == pytest.approx(5.5)
    assert s.metrics["makespan"] == pytest.approx(5.5)


def test_a_task_that_survivors_can_still_cover_continues():
    # Two B's: the task needs one B plus A. uav1 and uav2 (B) and uav0 (A) all join; uav2 failing
    # mid-run leaves A+B: the run continues and completes.
    i = inst([(A, (0.0, 0.0)), (B, (1.0, 0.0), 0.2, 2)], [((0.5, 0.0), (1, 1), 5.0)])
    from hetuav_ros.planners import OfflinePlanner, Plan

    class All(OfflinePlanner):
        name = "all"

        def plan(self, instance, seed):
            return Plan([[0], [0], [0]])

    s = run_episode(i, All(), perturbation=None)
    assert s.tasks[0].runs[0].coalition == [0, 1, 2]
    sim = Simulator(i, SimConfig(cct=False, plan_mode=True), seed=0, failures={2: 4.0})
    while not sim.done:
        sim.act(1 if sim.t == 0 else 0)
    s = sim.schedule()
    assert [(r.start, r.end, r.interrupted, r.coalition) for r in s.tasks[0].runs] == [(2.5, 7.5, False, [0, 1])]
    assert s.tasks[0].status == "done"


def test_dynamic_task_wakes_uavs_at_base():
    # One A UAV, T0 visible, T1 hidden until its appearance time. The UAV does T0 (0.5 away: 2.5 + 1.0),
    # flies home, and leaves base again when T1 appears.
    i = inst([(A, (0.0, 0.0))], [((0.5, 0.0), (1, 0), 1.0), ((0.0, 0.5), (1, 0), 1.0)])
    sim = Simulator(i, SimConfig(), Perturbation(dynamic_rate=0.5, appear_horizon=20.0), seed=1)
    g = get_planner("greedy")
    while not sim.done:
        sim.act(g.decide(sim.view()))
    s = sim.schedule()
    hidden = [t for t in s.tasks if t.appear > 0]
    assert len(hidden) == 1
    h = hidden[0]
    assert h.runs[0].start >= h.appear
    assert s.metrics["success_rate"] == 1.0
    if h.appear > 7.0:  # appeared after the UAV was home again: it must have idled at base until then
        assert any(k == "base" and b == pytest.approx(h.appear) for k, a, b, _ in segs(s, 0))


def test_parameter_variation_changes_speeds_and_durations_but_not_what_planners_see():
    i = inst([(A, (0.0, 0.0)), (B, (1.0, 0.0))], [((0.5, 0.0), (1, 1), 2.0), ((0.0, 0.6), (1, 0), 1.0)])
    sim = Simulator(i, SimConfig(), Perturbation(param_variation=0.5), seed=4)
    assert not np.allclose(sim.speed, i.uav_speed)
    assert np.all((sim.speed >= 0.1) & (sim.speed <= 0.3 + 1e-12))
    assert not np.allclose(sim.duration, i.task_dur)
    v = sim.view()
    # the view estimates flight times at nominal speed
    assert v.flight_times()[1] == pytest.approx(0.5 / 0.2)
    g = get_planner("greedy")
    while not sim.done:
        sim.act(g.decide(sim.view()))
    s = sim.schedule()
    run = s.tasks[0].runs[0]
    assert run.end - run.start == pytest.approx(sim.duration[0])
    assert s.uavs[0].speed == pytest.approx(sim.speed[0])


def test_timeout_at_t_limit():
    # T0 needs A+B; uav1 is 4.0 away... with t_limit 3 the episode cannot finish.
    i = inst([(A, (0.0, 0.0)), (B, (1.0, 0.0))], [((0.2, 0.0), (1, 1), 1.0)], t_limit=3.0)
    sim, s = play(i, get_planner("greedy"))
    assert s.outcome["timeout"] is True
    assert s.outcome["end_time"] == pytest.approx(3.0)
    assert s.metrics["makespan"] == pytest.approx(3.0)
    # uav1 stopped mid-flight at t_limit: 3.0 * 0.2 = 0.6 flown from (1,0)
    assert s.uavs[1].segments[-1].end_pos == pytest.approx([0.4, 0.0])


def test_illegal_action_is_refused_with_a_clear_error_and_no_state_change():
    i = cross_instance()
    sim = Simulator(i, seed=0)
    u = sim.deciding
    with pytest.raises(InputError, match="action"):
        sim.act(0)  # base is illegal while a task needs this UAV
    with pytest.raises(InputError, match="action"):
        sim.act(7)
    assert sim.deciding == u and sim.decisions == 0
    assert np.all(sim.task_status == OPEN)


def test_same_instant_decisions_see_earlier_choices():
    # Two A's at the same base, one task needing one A: exactly one of them takes it, the other stays.
    i = inst([(A, (0.0, 0.0), 0.2, 2)], [((0.5, 0.0), (1, 0), 1.0)])
    for seed in range(6):
        sim, s = play(i, get_planner("greedy"), seed=seed)
        assert len(s.tasks[0].runs[0].coalition) == 1
    firsts = {play(i, get_planner("greedy"), seed=k)[1].tasks[0].runs[0].coalition[0] for k in range(12)}
    assert firsts == {0, 1}  # the order is random across seeds


def test_schedules_of_hand_cases_validate():
    from hetuav_ros.core.validate import validate_schedule
    cases = [
        (cross_instance(), Scripted({0: [0], 1: [1]}), {}),
        (inst([(A, (0.0, 0.0), 0.2, 2), (B, (1.0, 0.0))], [((0.5, 0.0), (1, 1), 1.0)]), get_planner("greedy"),
         {"failures": {0: 1.0, 1: 1.5}}),
        (inst([(A, (0.0, 0.0)), (B, (1.0, 0.0))], [((0.5, 0.0), (1, 1), 5.0)]), get_planner("greedy"),
         {"failures": {1: 3.0}}),
    ]
    for i, planner, kw in cases:
        _, s = play(i, planner, **kw)
        assert validate_schedule(i, s) == []


def test_residual_mission_from_a_start_state():
    # From t=10: uav0 (A) at (0.5,0) free at once, uav1 (B) at (1,0) busy until 12. Only T0 left.
    # uav0 reaches T0 at (0.5,0) at once; uav1 flies 2.5 from 12 -> T0 runs 14.5..15.5.
    from hetuav_ros.core.simulator import StartState
    i = inst([(A, (0.0, 0.0)), (B, (1.0, 0.0))], [((0.5, 0.0), (1, 1), 1.0), ((0.0, 0.6), (1, 0), 1.0)])
    st = StartState(t=10.0, uav_pos=np.array([[0.5, 0.0], [1.0, 0.0]]), uav_ready=np.array([10.0, 12.0]),
                    alive=np.array([True, True]), task_open=np.array([True, False]))
    sim = Simulator(i, SimConfig(cct=False), seed=0, start=st)
    g = get_planner("greedy")
    while not sim.done:
        sim.act(g.decide(sim.view()))
    assert sim.run_end[0] == pytest.approx(15.5)
    assert sim.end_time == pytest.approx(15.5 + 2.5)


def test_failure_probability_perturbation_fails_uavs_and_ends_early():
    from hetuav_ros.core.generator import generate_scenario
    i = generate_scenario("S1", 11)
    # every UAV fails within the first time unit: nothing can be done, and the episode ends
    # as soon as nothing feasible remains (not at t_limit)
    _, s = play(i, get_planner("greedy"), perturbation=Perturbation(failure_prob=1.0, failure_horizon=1.0))
    assert all(u.segments[-1].kind == "failed" for u in s.uavs)
    assert s.metrics["success_rate"] == 0.0
    assert not s.outcome["timeout"] and s.outcome["end_time"] <= 1.0
    assert all(t.status == "failed" for t in s.tasks)
    # at 0.3 some UAVs fail; the drawn times are recorded in the schedule and match the failed segments
    _, s = play(i, get_planner("greedy"), seed=2, perturbation=Perturbation(failure_prob=0.3))
    ft = s.perturbation["failure_time"]
    failed = [u.id for u in s.uavs if u.segments[-1].kind == "failed"]
    assert 0 < sum(x is not None for x in ft) < i.n
    for u in failed:
        assert s.uavs[u].segments[-1].start == pytest.approx(ft[u])
