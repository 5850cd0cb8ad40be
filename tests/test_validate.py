"""The validator on hand-built schedules: valid ones pass, each kind of violation is named."""

from __future__ import annotations

import json

import pytest

from hetuav_ros.core.errors import HetuavError
from hetuav_ros.core.schedule import Schedule, TaskRecord, TaskRun
from hetuav_ros.core.validate import ScheduleInvalid, check_schedule, validate_schedule
from schedule_builders import (
    Timeline,
    build_schedule,
    failure_schedule,
    no_wait_schedule,
    reference_schedule,
    refresh_metrics,
    timeout_schedule,
    tiny_instance,
)


@pytest.fixture
def inst():
    return tiny_instance()


def about(problems: list[str], *words: str) -> list[str]:
    """The problems that mention every word."""
    return [p for p in problems if all(w in p for w in words)]


def only_about(inst, sched: Schedule, *words: str) -> list[str]:
    """Validate with fresh metrics; assert some problem mentions all ``words``; return all problems."""
    refresh_metrics(inst, sched)
    problems = validate_schedule(inst, sched)
    assert about(problems, *words), problems
    return problems


# ---- valid schedules ----------------------------------------------------------------------

@pytest.mark.parametrize("make", [reference_schedule, no_wait_schedule, failure_schedule, timeout_schedule])
def test_valid_schedules_pass(inst, make):
    sched = make(inst)
    assert validate_schedule(inst, sched) == []
    check_schedule(inst, sched)


def test_valid_after_json_round_trip(inst):
    sched = reference_schedule(inst)
    again = Schedule.from_dict(json.loads(sched.to_json()))
    assert validate_schedule(inst, again) == []


def test_cut_short_flight_is_valid(inst):
    # uav_0 heads for task 0 and turns back at t = 2, 0.5 area units along the way.
    u0 = Timeline(inst, 0).fly(0, until=2.0).fly(None)
    u1 = Timeline(inst, 1).fly(0).execute(0, 4.0).fly(1).execute(1, 6.5).fly(None)
    sched = build_schedule(inst, [u0, u1])
    assert u0.segments[0].end_pos == pytest.approx([0.3, 0.4])
    assert validate_schedule(inst, sched) == []


def test_interrupted_run_is_valid(inst):
    # uav_1 fails while executing task 1 alone at t = 8.5: nobody left covers (0, 1).
    u0 = Timeline(inst, 0).fly(0).execute(0, 7.0).fly(None)
    u1 = Timeline(inst, 1).fly(0).wait(0, 5.0).execute(0, 7.0).fly(1).execute(1, 8.5).fail()
    tasks = [TaskRecord(0, "done", runs=[TaskRun(5.0, 7.0, [0, 1])]),
             TaskRecord(1, "failed", runs=[TaskRun(8.0, 8.5, [1], interrupted=True)])]
    sched = build_schedule(inst, [u0, u1], tasks=tasks, end_time=12.0,
                           perturbation={"failure_prob": 0.1, "failure_time": [None, 8.5]})
    assert validate_schedule(inst, sched) == []


def test_member_failing_mid_run_while_survivors_cover_is_valid(inst):
    # uav_0 fails at 6 while executing task 0; uav_1 alone still covers (1, 1) and finishes at 7.
    # The run's coalition is the one that completed it: [uav_1].
    u0 = Timeline(inst, 0).fly(0).execute(0, 6.0).fail()
    u1 = Timeline(inst, 1).fly(0).wait(0, 5.0).execute(0, 7.0).fly(1).execute(1, 9.5).fly(None)
    tasks = [TaskRecord(0, "done", runs=[TaskRun(5.0, 7.0, [1])]),
             TaskRecord(1, "done", runs=[TaskRun(8.0, 9.5, [1])])]
    sched = build_schedule(inst, [u0, u1], tasks=tasks,
                           perturbation={"failure_prob": 0.1, "failure_time": [6.0, None]})
    assert validate_schedule(inst, sched) == []
    # Without the failure, uav_0's execute belongs to no run.
    sched.uavs[0].segments[-1:] = []
    sched.perturbation["failure_time"] = [None, None]
    only_about(inst, sched, "uav_0", "part of no run of task 0")


def test_run_cut_by_timeout_is_valid(inst):
    u0 = Timeline(inst, 0).fly(0).wait(0, 99.0).execute(0, 100.0)
    u1 = Timeline(inst, 1).idle(97.0).fly(0).execute(0, 100.0)
    tasks = [TaskRecord(0, "open", runs=[TaskRun(99.0, 100.0, [0, 1], interrupted=True)]),
             TaskRecord(1, "open")]
    sched = build_schedule(inst, [u0, u1], tasks=tasks, outcome={"timeout": True})
    assert validate_schedule(inst, sched) == []
    sched.outcome["timeout"] = False
    only_about(inst, sched, "task 0", "marked interrupted but no coalition member fails")


def test_simulated_episodes_validate():
    # Whatever the simulator and the simple planners produce, under every perturbation, is valid.
    pytest.importorskip("hetuav_ros.core.simulator")
    from hetuav_ros.core.config import Perturbation
    from hetuav_ros.core.generator import generate
    from hetuav_ros.planners import get_planner, run_episode

    for k in range(24):
        n, m, p, d = [(4, 2, 5, 2), (9, 3, 20, 3), (6, 3, 10, 3)][k % 3]
        i = generate(n, m, p, d, seed=k, r_max=1 + k % 2)
        pert = Perturbation(failure_prob=[0.0, 0.3, 0.6, 0.3][k % 4], param_variation=[0.0, 0.3][k % 2],
                            dynamic_rate=[0.0, 0.3][(k // 2) % 2])
        for name in ("greedy", "random"):
            s = run_episode(i, get_planner(name), seed=k, perturbation=pert)
            again = Schedule.from_dict(json.loads(s.to_json()))
            assert validate_schedule(i, again) == [], (k, name)


# ---- violations ----------------------------------------------------------------------------

def test_gap_between_segments(inst):
    sched = reference_schedule(inst)
    sched.uavs[1].segments[1].start = 2.5  # wait starts 0.5 after the flight ended
    only_about(inst, sched, "uav_1", "gap", "segment 0", "segment 1")


def test_overlap_between_segments(inst):
    sched = reference_schedule(inst)
    sched.uavs[1].segments[1].start = 1.5
    only_about(inst, sched, "uav_1", "overlap")


def test_position_jump(inst):
    sched = reference_schedule(inst)
    sched.uavs[0].segments[2].start_pos = [0.5, 1.0]
    only_about(inst, sched, "uav_0", "jump")


def test_wrong_flight_time(inst):
    sched = reference_schedule(inst)
    segs = sched.uavs[1].segments
    segs[0].end = segs[1].start = 1.5  # 1.0 area units at speed 0.5 take 2, not 1.5
    problems = only_about(inst, sched, "uav_1", "segment 0", "flight time", "takes 2")
    assert len(problems) == 1, problems


def test_flight_off_course(inst):
    # uav_0 "heads for task 0" but ends up at (0.5, 0): right duration (0.5 / 0.25 = 2), wrong line.
    u0 = Timeline(inst, 0).add("fly", 2.0, [0.5, 0.0], 0).fly(None)
    u1 = Timeline(inst, 1).fly(0).execute(0, 4.0).fly(1).execute(1, 6.5).fly(None)
    sched = build_schedule(inst, [u0, u1])
    problems = validate_schedule(inst, sched)
    assert about(problems, "uav_0", "segment 0", "off the straight line", "task 0"), problems
    assert len(problems) == 1, problems


def test_execute_not_at_task(inst):
    sched = reference_schedule(inst)
    sched.uavs[0].segments[1].target = 1  # at task 0's position but claims task 1
    only_about(inst, sched, "uav_0", "not at task 1")


def test_task_started_before_member_arrived(inst):
    # The run of task 0 starts at 4.5 but uav_0 only arrives at 5.
    u0 = Timeline(inst, 0).fly(0).execute(0, 6.5).fly(None)
    u1 = Timeline(inst, 1).fly(0).wait(0, 4.5).execute(0, 6.5).fly(1).execute(1, 9.0).fly(None)
    tasks = [TaskRecord(0, "done", runs=[TaskRun(4.5, 6.5, [0, 1])]),
             TaskRecord(1, "done", runs=[TaskRun(7.5, 9.0, [1])])]
    sched = build_schedule(inst, [u0, u1], tasks=tasks)
    problems = validate_schedule(inst, sched)
    assert about(problems, "task 0", "uav_0", "arrived late"), problems


def test_task_started_while_member_still_flying(inst):
    sched = reference_schedule(inst)
    sched.tasks[0].runs[0].start = 4.0
    problems = only_about(inst, sched, "task 0", "uav_0", "arrived late")
    assert about(problems, "task 0", "lasts 3")


def test_member_not_executing_at_all(inst):
    sched = reference_schedule(inst)
    sched.tasks[1].runs[0].coalition = [0, 1]  # uav_0 is flying home then
    only_about(inst, sched, "task 1", "uav_0", "not executing", "fly")


def test_coalition_not_covering(inst):
    # uav_0 (skills (1,0)) executes task 0 (needs (1,1)) alone.
    u0 = Timeline(inst, 0).fly(0).execute(0, 7.0).fly(None)
    u1 = Timeline(inst, 1).fly(1).execute(1, 3.5).fly(None)
    sched = build_schedule(inst, [u0, u1])
    problems = validate_schedule(inst, sched)
    assert about(problems, "task 0", "uav_0", "supplies [1, 0]", "requirement [1, 1]"), problems


def test_execute_shorter_than_duration(inst):
    sched = reference_schedule(inst)
    sched.tasks[1].runs[0].end = 9.0
    segs = sched.uavs[1].segments
    segs[4].end = 9.0  # execute task 1 over [8, 9]
    segs[5].start, segs[5].end = 9.0, 10.0
    problems = only_about(inst, sched, "task 1", "lasts 1", "takes 1.5")
    assert len(problems) == 1, problems


def test_execute_segment_outside_any_run(inst):
    sched = reference_schedule(inst)
    sched.tasks[0].runs[0].coalition = [1]  # uav_0's execute is now part of no run
    only_about(inst, sched, "uav_0", "part of no run of task 0")


def test_not_back_at_base(inst):
    sched = reference_schedule(inst)
    del sched.uavs[1].segments[-1]  # uav_1 stays at task 1
    sched.outcome["end_time"] = 12.0
    only_about(inst, sched, "uav_1", "not back at base")


def test_not_starting_at_base(inst):
    sched = reference_schedule(inst)
    sched.uavs[0].segments[0].start_pos = [0.25, 0.0]
    only_about(inst, sched, "uav_0", "not at its base")


def test_task_done_twice(inst):
    u0 = Timeline(inst, 0).fly(0).execute(0, 7.0).fly(None)
    u1 = Timeline(inst, 1).fly(0).wait(0, 5.0).execute(0, 7.0).fly(1).execute(1, 9.5).execute(1, 11.0).fly(None)
    sched = build_schedule(inst, [u0, u1])
    problems = validate_schedule(inst, sched)
    assert about(problems, "task 1", "done 2 times"), problems
    assert about(problems, "task 1", "already done")


def test_status_inconsistent(inst):
    sched = reference_schedule(inst)
    sched.tasks[0].status = "failed"
    only_about(inst, sched, "task 0", "status 'failed'")
    sched = timeout_schedule(inst)
    sched.tasks[1].status = "done"
    only_about(inst, sched, "task 1", "status 'done'")


def test_wrong_metrics_stored(inst):
    sched = reference_schedule(inst)
    sched.metrics["makespan"] = 11.0
    sched.metrics["waiting_efficiency"] = None
    problems = validate_schedule(inst, sched)
    assert about(problems, "metrics.makespan", "11", "12"), problems
    assert about(problems, "metrics.waiting_efficiency", "None")
    assert len(problems) == 2


def test_metrics_missing(inst):
    sched = reference_schedule(inst)
    del sched.metrics["reward"]
    assert about(validate_schedule(inst, sched), "metrics.reward", "missing")
    sched.metrics = {}
    assert about(validate_schedule(inst, sched), "metrics", "none stored")
    assert validate_schedule(inst, sched, check_metrics=False) == []


def test_none_metric_equals_none(inst):
    sched = no_wait_schedule(inst)
    assert sched.metrics["waiting_efficiency"] is None
    assert validate_schedule(inst, sched) == []
    sched.metrics["waiting_efficiency"] = 0.0
    assert about(validate_schedule(inst, sched), "metrics.waiting_efficiency")


def test_failed_segment_at_wrong_time(inst):
    sched = failure_schedule(inst)
    sched.perturbation["failure_time"] = [8.0, None]
    only_about(inst, sched, "uav_0", "fails at 9", "failure_time is 8")


def test_failed_segment_without_failure_time(inst):
    sched = failure_schedule(inst)
    sched.perturbation["failure_time"] = [None, None]
    only_about(inst, sched, "uav_0", "failure_time[0] is None")


def test_failure_time_but_no_failed_segment(inst):
    sched = reference_schedule(inst)
    sched.perturbation["failure_time"] = [6.0, None]
    only_about(inst, sched, "uav_0", "failure_time 6", "no failed segment")


def test_interruption_with_covering_survivors(inst):
    # uav_0 fails during task 0, but uav_1 alone still covers (1, 1): no reason to stop.
    u0 = Timeline(inst, 0).fly(0).execute(0, 6.0).fail()
    u1 = Timeline(inst, 1).fly(0).wait(0, 5.0).execute(0, 6.0).fly(1).execute(1, 8.5).fly(None)
    tasks = [TaskRecord(0, "failed", runs=[TaskRun(5.0, 6.0, [0, 1], interrupted=True)]),
             TaskRecord(1, "done", runs=[TaskRun(7.0, 8.5, [1])])]
    sched = build_schedule(inst, [u0, u1], tasks=tasks,
                           perturbation={"failure_prob": 0.1, "failure_time": [6.0, None]})
    problems = validate_schedule(inst, sched)
    assert about(problems, "task 0", "survivors [uav_1] still cover"), problems


def test_run_before_task_appears(inst):
    sched = reference_schedule(inst)
    sched.perturbation["appear_time"] = [0.0, 8.5]
    sched.tasks[1].appear = 8.5
    problems = only_about(inst, sched, "task 1", "before", "appears at 8.5")
    assert about(problems, "uav_1", "flies to task 1 before it appears")


def test_speed_must_match_perturbation_and_nominal(inst):
    sched = reference_schedule(inst)
    sched.uavs[0].speed = 0.3
    assert about(validate_schedule(inst, sched), "uav_0", "timeline speed 0.3")
    sched = reference_schedule(inst)
    sched.perturbation["uav_speed"] = [0.3, 0.5]
    sched.uavs[0].speed = 0.3
    problems = only_about(inst, sched, "uav_0", "param_variation is 0", "nominal speed is 0.25")
    assert about(problems, "uav_0", "flight time")  # 1.25 at 0.3 is not 5


def test_durations_must_match_perturbation(inst):
    sched = reference_schedule(inst)
    sched.perturbation.update(param_variation=0.1, task_duration=[2.0, 1.25])
    only_about(inst, sched, "task 1", "lasts 1.5", "takes 1.25")


def test_sizes_must_match_instance(inst):
    sched = reference_schedule(inst)
    del sched.uavs[1]
    problems = validate_schedule(inst, sched)
    assert about(problems, "1 UAV timelines", "n = 2")


def test_digest_checked_when_available(inst):
    pytest.importorskip("hetuav_ros.core.instance_io")
    from hetuav_ros.core import instance_io
    if not hasattr(instance_io, "instance_digest"):
        pytest.skip("instance_io has no instance_digest yet")
    sched = reference_schedule(inst)
    sched.instance_digest = "not-this-one"
    assert about(validate_schedule(inst, sched), "instance_digest")


def test_timeout_flag_required_past_t_limit(inst):
    sched = timeout_schedule(inst)
    sched.outcome.update(timeout=False, end_time=150.0)
    only_about(inst, sched, "past t_limit", "timeout is false")


def test_rollback_count_matches_events(inst):
    sched = timeout_schedule(inst)
    sched.outcome["rollbacks"] = 3
    only_about(inst, sched, "outcome.rollbacks = 3", "1 rollback")


def test_check_schedule_raises_with_problems(inst):
    sched = reference_schedule(inst)
    sched.uavs[1].segments[1].start = 2.5
    refresh_metrics(inst, sched)
    with pytest.raises(ScheduleInvalid) as err:
        check_schedule(inst, sched, source="x.json")
    assert isinstance(err.value, HetuavError)
    assert err.value.problems and "gap" in str(err.value) and str(err.value).startswith("x.json: ")
    many = ScheduleInvalid([f"p{i}" for i in range(25)])
    assert "p9" in str(many) and "p10" not in str(many) and "15 more" in str(many)


def test_malformed_schedule_does_not_crash(inst):
    sched = reference_schedule(inst)
    sched.uavs[0].segments[1].start = None
    sched.uavs[1].segments[2].target = 7
    sched.tasks[1].runs[0].coalition = [5]
    problems = validate_schedule(inst, sched)
    assert about(problems, "uav_0", "not finite")
    assert about(problems, "uav_1", "target 7")
    assert about(problems, "task 1", "[5]")


def test_schedule_files_follow_their_schema_and_bad_ones_name_the_field(tmp_path):
    import json as _json

    import pytest as _pytest

    from hetuav_ros.core.errors import ScheduleError
    from hetuav_ros.core.generator import generate_scenario
    from hetuav_ros.core.schedule import Schedule, load_schedule
    from hetuav_ros.planners import get_planner, run_episode

    inst = generate_scenario("S1", 3)
    s = run_episode(inst, get_planner("greedy"), seed=3)
    path = tmp_path / "s.json"
    s.save(path)
    assert load_schedule(path).to_dict() == s.to_dict()
    d = _json.loads(path.read_text())
    d["uavs"][2]["segments"][1]["start"] = "abc"
    with _pytest.raises(ScheduleError, match=r"uavs\[2\]\.segments\[1\]\.start = 'abc'"):
        Schedule.from_dict(d, "s.json")
    d = _json.loads(path.read_text())
    d["tasks"][0]["status"] = "maybe"
    with _pytest.raises(ScheduleError, match=r"tasks\[0\]\.status"):
        Schedule.from_dict(d, "s.json")


# ---- what the schedule's own metadata claims, re-derived -------------------------------------

def _with_rollbacks():
    from hetuav_ros.core.generator import generate_scenario
    from hetuav_ros.planners import get_planner, run_episode

    inst = generate_scenario("S1", 0)
    s = run_episode(inst, get_planner("greedy"), seed=0)
    assert s.outcome["rollbacks"] > 10 and validate_schedule(inst, s) == []
    return inst, s


def test_rollbacks_without_cct_are_refused():
    inst, s = _with_rollbacks()
    s.sim["cct"] = False
    problems = validate_schedule(inst, s)
    assert about(problems, "sim.cct is false", f"{s.outcome['rollbacks']} rollback(s)"), problems


def test_a_changed_cct_parameter_is_found_in_the_rollback_times():
    inst, s = _with_rollbacks()
    for key, value in (("alpha", 2.0), ("beta", 0.2), ("cct_min", 2.0)):
        changed = Schedule.from_dict(json.loads(s.to_json()))
        changed.sim[key] = value
        problems = validate_schedule(inst, changed)
        assert about(problems, "rollback of uav_", "expires at") or about(problems, "less than sim.cct_min"), (key, problems)
    changed = Schedule.from_dict(json.loads(s.to_json()))
    ev = changed.events[0]
    ev.t += 0.25  # a rollback later than its countdown (and than the UAV's release)
    problems = validate_schedule(inst, changed, check_metrics=False)
    assert about(problems, f"rollback of uav_{ev.uav} from task {ev.task}"), problems


def test_a_rollback_of_a_task_the_uav_is_not_heading_to_is_refused():
    inst, s = _with_rollbacks()
    ev = next(e for e in s.events if e.kind == "rollback")
    ev.task = next(j for j in range(inst.p) if j != ev.task and not any(
        sg.target == j and sg.kind in ("fly", "wait") and sg.start <= ev.t <= sg.end for sg in s.uavs[ev.uav].segments))
    assert about(validate_schedule(inst, s), f"rollback of uav_{ev.uav} from task {ev.task}", "neither flying to nor waiting")


def test_perturbation_draws_must_match_the_seed():
    from hetuav_ros.core.config import Perturbation
    from hetuav_ros.core.generator import generate_scenario
    from hetuav_ros.planners import get_planner, run_episode

    inst = generate_scenario("S1", 1)
    pert = Perturbation(failure_prob=0.3, param_variation=0.3, dynamic_rate=0.3)
    s = run_episode(inst, get_planner("greedy"), seed=4, perturbation=pert)
    assert validate_schedule(inst, s) == []
    wrong_seed = Schedule.from_dict(json.loads(s.to_json()))
    wrong_seed.perturbation["seed"] = 5
    problems = validate_schedule(inst, wrong_seed)
    assert about(problems, "perturbation.uav_speed", "seed 5 draws") and about(problems, "perturbation.appear_time")
    # A failure the seed did not draw and nothing injected, and a level changed after the fact.
    u = next(i for i, t in enumerate(s.perturbation["failure_time"]) if t is None)
    hidden = Schedule.from_dict(json.loads(s.to_json()))
    hidden.perturbation["failure_time"][u] = 1e6
    assert about(validate_schedule(inst, hidden), f"uav_{u}: perturbation.failure_time 1e+06", "never (none injected)")
    level = Schedule.from_dict(json.loads(s.to_json()))
    level.perturbation["param_variation"] = 0.1
    assert about(validate_schedule(inst, level), "perturbation.task_duration", "seed 4 draws")
    no_seed = Schedule.from_dict(json.loads(s.to_json()))
    del no_seed.perturbation["seed"]
    assert about(validate_schedule(inst, no_seed), "perturbation.seed = None", "cannot be re-derived")


def test_injected_failures_are_kept_apart_and_validate():
    from hetuav_ros.core.generator import generate_scenario
    from hetuav_ros.core.simulator import Simulator
    from hetuav_ros.planners import get_planner

    inst = generate_scenario("S1", 2)
    sim, planner = Simulator(inst, seed=0, failures={3: 4.0}), get_planner("greedy")
    while not sim.done:
        sim.act(planner.decide(sim.view()))
    s = sim.schedule(planner={"name": "greedy"})
    assert s.injected == {"failures": [{"uav": 3, "t": 4.0}]} and s.perturbation["failure_time"][3] == 4.0
    again = Schedule.from_dict(json.loads(s.to_json()))
    assert validate_schedule(inst, again) == []
    again.injected = {"failures": []}  # the kill passed off as drawn
    assert about(validate_schedule(inst, again), "uav_3: perturbation.failure_time 4", "never (none injected)")
    again.injected = {"failures": [{"uav": 3, "t": 4.0}, {"uav": 3, "t": 5.0}]}
    assert about(validate_schedule(inst, again), "uav_3 is injected a failure twice")


def test_a_killed_uav_schedule_from_the_in_process_swarm_validates(monkeypatch):
    from hetuav_ros.core.generator import generate_scenario
    from hetuav_ros.ros import in_process
    from hetuav_ros.transport.base import InProcessBus

    inst = generate_scenario("S2", 0)
    bus, worlds, killed = InProcessBus(), [], []
    real = in_process.build_agents

    def build(*a, **kw):
        world, uavs = real(*a, **kw)
        worlds.append(world)
        return world, uavs

    def kill_when_due():
        if not killed and worlds[0].sim.t >= 5.0:
            bus.kill("uav_3")
            killed.append(worlds[0].sim.t)

    monkeypatch.setattr(in_process, "build_agents", build)
    res = in_process.run_mission(inst, bus=bus, planner="greedy", seed=0, on_round=kill_when_due)
    assert killed and res.outcome == "success"
    sched = Schedule.from_dict(json.loads(res.schedule.to_json()))
    assert [f["uav"] for f in sched.injected["failures"]] == [3]
    assert sched.perturbation["failure_time"][3] == sched.injected["failures"][0]["t"] >= 5.0
    assert validate_schedule(inst, sched) == []


def test_a_countdown_that_expires_the_instant_its_uav_arrives_validates():
    """alpha = 1, beta = 0: uav_0 (A) reaches T0 (needs A + B) at 2.5, when its countdown
    (= its flight time) expires: rolled back on arrival, it takes T0 again where it is, and
    when that pre-lock expires at 3.0 (cct_min 0.5) it leaves for T1. The wait [2.5, 3.0] is
    a pre-lock of its own, not the flight's (the validator once expected its expiry at 2.5)."""
    from hetuav_ros.core.config import SimConfig
    from hetuav_ros.core.model import Instance, Task, UavType
    from hetuav_ros.core.simulator import Simulator

    inst = Instance(uav_types=(UavType((1, 0), (0.0, 0.0), 0.2, 1), UavType((0, 1), (1.0, 0.5), 0.2, 1)),
                    tasks=(Task((0.5, 0.0), (1, 1), 1.0), Task((0.5, 0.4), (1, 0), 1.0)))
    sim = Simulator(inst, SimConfig(alpha=1.0, beta=0.0))
    script = {0: [1, 1, 2]}  # uav_0: T0, T0 again, then T1
    while not sim.done:
        u, mask = sim.deciding, sim.mask()
        todo = script.get(u)
        sim.act(todo.pop(0) if todo else int(mask.nonzero()[0][-1]))
    sched = sim.schedule()
    rollbacks = [(e.uav, round(e.t, 6)) for e in sched.events if e.kind == "rollback"]
    assert rollbacks[:2] == [(0, 2.5), (0, 3.0)]
    kinds = [(g.kind, round(g.start, 6), round(g.end, 6), g.target) for g in sched.uavs[0].segments[:3]]
    assert kinds == [("fly", 0.0, 2.5, 0), ("wait", 2.5, 3.0, 0), ("fly", 3.0, 5.0, 1)]
    assert validate_schedule(inst, sched) == []


def test_a_rollback_is_matched_to_the_pre_lock_it_ends_not_one_taken_at_that_instant():
    """S3-036 with beta = 0 and the shipped policy: uav_5 is rolled back at the instant its
    coalition completes and re-takes the task, which starts at once: a wait of (nearly) zero
    length begins at the rollback's time. The rollback ends the wait before it."""
    from hetuav_ros.core.config import SimConfig
    from hetuav_ros.core.testsets import load_testset
    from hetuav_ros.planners import get_planner, run_episode

    inst = load_testset("S3")[36]
    sched = run_episode(inst, get_planner("policy"), seed=0, config=SimConfig(beta=0.0))
    assert validate_schedule(inst, sched) == []
