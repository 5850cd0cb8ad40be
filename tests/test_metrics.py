"""Metrics against hand computations on the tiny instance (see tests/schedule_builders.py)."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from hetuav_ros.core.metrics import METRIC_KEYS, METRICS, compute_metrics
from hetuav_ros.core.schedule import Event, Schedule, Segment, TaskRecord, TaskRun, UavTimeline
from schedule_builders import (
    failure_schedule,
    no_wait_schedule,
    reference_schedule,
    timeout_schedule,
    tiny_instance,
)

EXACT = dict(rel=1e-12, abs=1e-12)


def test_reference_schedule_by_hand():
    inst = tiny_instance()
    m = compute_metrics(inst, reference_schedule(inst))
    # Both tasks done.
    assert m["success_rate"] == 1.0 and m["tasks_done"] == 2 and m["tasks_failed"] == 0
    # uav_0 back at base at 12, uav_1 at 10.5: makespan = max = 12.
    assert m["makespan"] == pytest.approx(12.0, **EXACT)
    # Flights: uav_0 5 + 5, uav_1 2 + 1 + 1 = 14.
    assert m["flight_time"] == pytest.approx(14.0, **EXACT)
    # Waiting: uav_1 waits at task 0 over [2, 5] = 3.
    assert m["waiting_total"] == pytest.approx(3.0, **EXACT)
    # Execution: uav_0 2 (task 0), uav_1 2 (task 0) + 1.5 (task 1) = 5.5.
    assert m["execution_total"] == pytest.approx(5.5, **EXACT)
    # Time cost: (14 + 3 + 5.5) / n = 22.5 / 2.
    assert m["time_cost"] == pytest.approx(11.25, **EXACT)
    # Waiting time per UAV: 3 / 2.
    assert m["waiting_time"] == pytest.approx(1.5, **EXACT)
    # Distance: uav_0 1.25 + 1.25, uav_1 1.0 + 0.5 + 0.5 = 4.5.
    assert m["travel_distance"] == pytest.approx(4.5, **EXACT)
    # Efficiency: execution / waiting = 5.5 / 3.
    assert m["waiting_efficiency"] == pytest.approx(5.5 / 3.0, **EXACT)
    # W: task 0 by {uav_0 (1,0), uav_1 (1,1)}: v_c = (2,1), r = (1,1): (|2-1| + |1-1|) / 2 = 0.5;
    #    task 1 by {uav_1}: v_c = (1,1), r = (0,1): (1 + 0) / 1 = 1.0.  W = (0.5 + 1.0) / 2.
    assert m["ability_wastage"] == pytest.approx(0.75, **EXACT)
    # Reward (Equation 2): -12 - 0.75.
    assert m["reward"] == pytest.approx(-12.75, **EXACT)
    assert m["decisions"] == 5 and m["rollbacks"] == 0
    assert m["timeout"] is False and m["deadlock"] is False


def test_no_waiting_gives_no_efficiency():
    inst = tiny_instance()
    m = compute_metrics(inst, no_wait_schedule(inst))
    # uav_0 never leaves its base (TotalTime 0); uav_1 is back at 7.5.
    assert m["makespan"] == pytest.approx(7.5, **EXACT)
    assert m["waiting_total"] == 0.0 and m["waiting_time"] == 0.0
    assert m["waiting_efficiency"] is None
    # Busy time 2 + 2 + 1 + 1.5 + 1 = 7.5 over n = 2 UAVs; base idling does not count.
    assert m["time_cost"] == pytest.approx(3.75, **EXACT)
    # Task 0 by uav_1 alone: v_c = r = (1,1) -> 0; task 1 as before -> 1.  W = 0.5.
    assert m["ability_wastage"] == pytest.approx(0.5, **EXACT)
    assert m["reward"] == pytest.approx(-8.0, **EXACT)


def test_failed_uav_does_not_count_for_makespan():
    inst = tiny_instance()
    m = compute_metrics(inst, failure_schedule(inst))
    # uav_0 fails at 9 (at its base); the last non-failed UAV, uav_1, is back at 7.5.
    assert m["makespan"] == pytest.approx(7.5, **EXACT)
    assert m["success_rate"] == 1.0


def test_timeout_makespan_is_t_limit_and_undone_tasks_cost_eta():
    inst = tiny_instance()
    sched = timeout_schedule(inst)
    m = compute_metrics(inst, sched)
    assert m["timeout"] is True
    assert m["makespan"] == pytest.approx(100.0, **EXACT)  # t_limit
    assert m["success_rate"] == 0.0 and m["tasks_failed"] == 2
    # Neither task done: w_0 = w_1 = eta = 10.
    assert m["ability_wastage"] == pytest.approx(10.0, **EXACT)
    assert m["reward"] == pytest.approx(-110.0, **EXACT)
    # uav_0 flies 5 and waits 95; nothing executes.
    assert m["waiting_total"] == pytest.approx(95.0, **EXACT)
    assert m["waiting_efficiency"] == 0.0
    assert m["time_cost"] == pytest.approx(50.0, **EXACT)
    assert m["rollbacks"] == 1
    # eta given explicitly overrides sim.eta.
    assert compute_metrics(inst, sched, eta=5.0)["ability_wastage"] == pytest.approx(5.0, **EXACT)


def test_deadlock_makespan_is_t_limit():
    inst = tiny_instance()
    sched = timeout_schedule(inst)
    sched.outcome.update(timeout=False, deadlock=True, end_time=50.0)
    sched.sim["t_limit"] = 80.0
    m = compute_metrics(inst, sched)
    assert m["deadlock"] is True and m["makespan"] == 80.0


def test_interrupted_run_is_not_done():
    inst = tiny_instance()
    sched = reference_schedule(inst)
    sched.tasks[1].runs[0].interrupted = True
    m = compute_metrics(inst, sched)
    assert m["tasks_done"] == 1 and m["success_rate"] == 0.5
    assert m["ability_wastage"] == pytest.approx((0.5 + 10.0) / 2, **EXACT)


def test_metric_list_and_keys_agree():
    inst = tiny_instance()
    m = compute_metrics(inst, reference_schedule(inst))
    assert tuple(m) == METRIC_KEYS == tuple(k for k, _ in METRICS)
    assert all(isinstance(d, str) and d for _, d in METRICS)


def test_docs_define_every_metric():
    doc = (Path(__file__).resolve().parents[1] / "docs" / "METRICS.md").read_text()
    for key in METRIC_KEYS:
        assert f"`{key}`" in doc, key


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_plot_gantt_writes_png(tmp_path):
    pytest.importorskip("matplotlib")
    from hetuav_ros.viz import plot_gantt

    inst = tiny_instance()
    out = plot_gantt(inst, timeout_schedule(inst), tmp_path / "sub" / "d.png")
    assert out.stat().st_size > 0
    out = plot_gantt(inst, failure_schedule(inst), tmp_path / "c.png", title="failure")
    assert out.stat().st_size > 0
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temp files left


def test_plot_gantt_scales_to_50_uavs(tmp_path):
    pytest.importorskip("matplotlib")
    from hetuav_ros.core.model import Instance, Task, UavType
    from hetuav_ros.viz import plot_gantt

    # 5 types x 10 UAVs, 50 tasks; a synthetic (not necessarily feasible) schedule to draw.
    types = tuple(UavType(skills=tuple(int(i == k) for k in range(5)), base=(0.1 * i, 0.0), count=10) for i in range(5))
    tasks = tuple(Task(position=(j / 50, 0.5), requirement=(1, 0, 0, 0, 0), duration=1.0) for j in range(50))
    inst = Instance(uav_types=types, tasks=tasks, name="big")
    uavs, runs = [], []
    for u in range(inst.n):
        pos = [float(x) for x in inst.uav_base[u]]
        tp = [float(x) for x in inst.task_pos[u]]
        segs = [Segment("fly", 0.0, 2.0, pos, tp, u), Segment("wait", 2.0, 3.0, tp, tp, u),
                Segment("execute", 3.0, 4.0, tp, tp, u)]
        if u % 7 == 0:
            segs.append(Segment("failed", 4.0, 4.0, tp, tp, None))
        else:
            segs += [Segment("fly", 4.0, 6.0, tp, pos, None), Segment("base", 6.0, 8.0, pos, pos, None)]
        uavs.append(UavTimeline(id=u, type=int(inst.uav_type[u]), speed=0.2, segments=segs))
        runs.append(TaskRecord(id=u, status="done", runs=[TaskRun(3.0, 4.0, [u])]))
    sched = Schedule(
        instance_name="big", instance_digest="", planner={"name": "synthetic"}, sim={"t_limit": 100.0},
        perturbation={}, uavs=uavs, tasks=runs,
        events=[Event(t=1.5, kind="rollback", uav=u) for u in range(0, 50, 5)] + [Event(t=2.5, kind="rollback")],
        outcome={"end_time": 8.0, "timeout": False, "deadlock": False, "decisions": 100, "rollbacks": 11},
    )
    small = plot_gantt(tiny_instance(), reference_schedule(), tmp_path / "small.png")
    big = plot_gantt(inst, sched, tmp_path / "big.png")
    assert big.stat().st_size > 0
    assert _png_size(big)[1] > 3 * _png_size(small)[1]  # the figure grows with n
