"""PlanTeacher: an offline plan followed under the online rules (the policy's imitation teacher)."""

from __future__ import annotations

import numpy as np
import pytest

from hetuav_ros.core.config import SimConfig
from hetuav_ros.core.errors import InputError
from hetuav_ros.core.generator import generate_scenario
from hetuav_ros.core.model import Instance, Task, UavType
from hetuav_ros.core.simulator import Simulator
from hetuav_ros.core.validate import validate_schedule
from hetuav_ros.core.view import DONE
from hetuav_ros.planners import get_planner, run_episode
from hetuav_ros.planners.base import OfflinePlanner, Plan
from hetuav_ros.planners.follow import PlanTeacher
from hetuav_ros.planners.spec import planner_from_spec
from hetuav_ros.training.improve import planner_teacher


class Fixed(OfflinePlanner):
    """An offline planner that always returns the plan it was given."""

    name = "fixed"

    def __init__(self, sequences):
        self.sequences = sequences

    def plan(self, instance, seed, start=None):
        return Plan([list(s) for s in self.sequences])


def decisions(inst: Instance, teacher: PlanTeacher, cfg: SimConfig | None = None):
    """Run the teacher in the online simulator; return [(uav, action)] and the simulator."""
    sim = Simulator(inst, cfg or SimConfig(), seed=0)
    teacher.reset(inst, 0)
    out = []
    while not sim.done:
        view = sim.view()
        a = teacher.decide(view)
        assert view.mask[a], (view.uav, a, view.mask)
        out.append((view.uav, a))
        sim.act(a)
    return out, sim


def one_uav() -> Instance:
    # tasks A (id 0) and B (id 1) equally far from the base: greedy (lowest id on ties) takes A first
    return Instance(uav_types=(UavType((1,), (0.0, 0.0)),),
                    tasks=(Task((1.0, 0.0), (1,), 1.0), Task((0.0, 1.0), (1,), 1.0)))


def test_the_plan_order_is_followed_then_home():
    acts, sim = decisions(one_uav(), PlanTeacher(Fixed([[1, 0]])))
    assert acts == [(0, 2), (0, 1), (0, 0)]   # B, then A, then the base
    assert np.all(sim.task_status == DONE)


def test_when_the_plan_is_over_but_a_task_still_needs_the_uav_greedy_decides():
    # the online rule forbids going home while a legal task exists: the fallback (greedy) takes A
    acts, sim = decisions(one_uav(), PlanTeacher(Fixed([[]])))
    assert acts == [(0, 1), (0, 2), (0, 0)]
    assert np.all(sim.task_status == DONE)


def test_a_rolled_back_uav_returns_to_its_planned_task():
    # task 0 needs both types; UAV 1 is planned on a long task 1 first, so UAV 0 waits at task 0
    # until CCT rolls it back, then the teacher sends it to task 0 again (still open, still legal)
    inst = Instance(uav_types=(UavType((1, 0), (0.0, 0.0)), UavType((0, 1), (0.0, 0.0))),
                    tasks=(Task((0.3, 0.0), (1, 1), 1.0), Task((0.0, 0.3), (0, 1), 40.0)))
    acts, sim = decisions(inst, PlanTeacher(Fixed([[0], [1, 0]])))
    assert sim.rollbacks[0] >= 1 and sim.rollbacks[1] == 0
    mine = [a for u, a in acts if u == 0]
    assert mine[:-1] == [1] * (len(mine) - 1) and mine[-1] == 0 and len(mine) >= 3
    assert [a for u, a in acts if u == 1] == [2, 1, 0]
    assert np.all(sim.task_status == DONE)


def test_teacher_specs():
    t = planner_teacher("online:ga:n_gen=3,pop_size=8")
    assert isinstance(t, PlanTeacher) and t.planner.n_gen == 3 and t.name == "online:ga"
    assert planner_teacher("greedy").name == "greedy"    # online planners are their own teacher
    for bad, field in (("online:ga:n_gen", "planner"), ("nope", "planner"), ("online:ga:n_gen=x", "n_gen"),
                       ("ga:n_gen=3", "planner")):    # an offline planner teaches through online:
        with pytest.raises(InputError) as e:
            planner_teacher(bad)
        assert e.value.field == field
    with pytest.raises(InputError):
        PlanTeacher(get_planner("greedy"))


@pytest.mark.parametrize("spec", ["online:dispatch", "online:ga:n_gen=2"])
def test_the_teachers_schedules_validate(spec):
    inst = generate_scenario("S1", 17)
    sched = run_episode(inst, planner_teacher(spec), seed=17)
    validate_schedule(inst, sched)
    assert sched.metrics["success_rate"] == 1.0


def test_the_plan_cache_plans_each_episode_once(tmp_path):
    calls = []

    class Counting(Fixed):
        def plan(self, instance, seed, start=None):
            calls.append(seed)
            return super().plan(instance, seed)

    inst = one_uav()
    for _ in range(3):
        acts, _ = decisions(inst, PlanTeacher(Counting([[1, 0]]), cache_dir=str(tmp_path)))
        assert acts == [(0, 2), (0, 1), (0, 0)]
    assert calls == [0] and len(list(tmp_path.glob("*.json"))) == 1
    next(tmp_path.glob("*.json")).write_text("{half a fi")      # a broken cache file is planned again
    decisions(inst, PlanTeacher(Counting([[1, 0]]), cache_dir=str(tmp_path)))
    assert calls == [0, 0]
    t = planner_teacher(f"online:cache={tmp_path}/plans:dispatch")
    assert isinstance(t, PlanTeacher) and t.cache_dir == f"{tmp_path}/plans"
    for bad, field in ((f"greedy:cache={tmp_path}", "cache"),            # not a wrapper's option
                       (f"online:dispatch:cache={tmp_path}", "cache"),    # cache=... belongs to dispatch there
                       ("online:cache=[1]:dispatch", "cache")):
        with pytest.raises(InputError) as e:
            planner_teacher(bad)
        assert e.value.field == field, e.value


def test_processes_that_want_the_same_plan_at_once_plan_it_once(tmp_path):
    """The UAV nodes of one host start together: the first to take the cache's lock plans,
    the others wait and read its plan (flock: separate opens conflict, threads or processes)."""
    import threading
    import time

    calls = []

    class Slow(Fixed):
        def plan(self, instance, seed, start=None):
            calls.append(seed)
            time.sleep(0.3)
            return super().plan(instance, seed)

    inst = one_uav()
    got = []
    threads = [threading.Thread(target=lambda: got.append(decisions(
        inst, PlanTeacher(Slow([[1, 0]]), cache_dir=str(tmp_path)))[0])) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert calls == [0] and got == [[(0, 2), (0, 1), (0, 0)]] * 4


def test_online_prefix_scores_an_offline_planner_under_the_online_rules():
    """``online:NAME`` is NAME's plan followed by a PlanTeacher (the policy's rules), not plan
    mode: its episode is exactly the teacher's, and the schedule is valid."""
    inst = generate_scenario("S1", 5005)
    p = planner_from_spec("online:dispatch")
    assert p.kind == "online" and p.name == "online:dispatch"
    online = run_episode(inst, p, seed=0)
    ref = run_episode(inst, PlanTeacher(get_planner("dispatch")), seed=0)
    assert online.metrics["makespan"] == pytest.approx(ref.metrics["makespan"])
    assert online.metrics["decisions"] == ref.metrics["decisions"]
    validate_schedule(inst, online)
    with pytest.raises(InputError, match="online:greedy"):
        planner_from_spec("online:greedy")
    with pytest.raises(InputError, match="n_gen"):
        planner_from_spec("online:ga:n_gen=0")
    with pytest.raises(InputError, match="unknown planner"):
        get_planner("online:dispatch")  # get_planner takes a name; specs: planner_from_spec
