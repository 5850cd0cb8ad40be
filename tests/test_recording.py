"""Rerun recordings (hetuav_ros/viz/recording/): written, merged, then opened and checked.

Needs rerun-sdk (requirements/viz.txt); skipped without it. Rerun's CLI writes analytics
settings on first use, so every test runs with XDG_CONFIG_HOME / XDG_DATA_HOME in tmp.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("rerun", reason="rerun-sdk not installed (pip install -r requirements/viz.txt)")

from hetuav_ros.core.config import Perturbation  # noqa: E402
from hetuav_ros.core.errors import InputError  # noqa: E402
from hetuav_ros.core.generator import generate_scenario  # noqa: E402
from hetuav_ros.core.simulator import Simulator  # noqa: E402
from hetuav_ros.planners import get_planner, run_episode  # noqa: E402
from hetuav_ros.viz import recording as rec_mod  # noqa: E402
from hetuav_ros.viz.recording import (MissionRecorder, RecordingError, merge_recordings, new_recording_id,  # noqa: E402
                                      part_path, record_schedule, verify_recording)

pytestmark = pytest.mark.timeout(120)

_STATE = {"fly": "flying", "wait": "waiting", "execute": "executing", "base": "at_base", "failed": "failed"}


@pytest.fixture(autouse=True)
def rerun_home(tmp_path, monkeypatch):
    """Keep Rerun's config and data (analytics settings) out of the user's home; strict mode,
    so a bad log call raises instead of warning."""
    import rerun as rr
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg_config"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg_data"))
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(False)


@pytest.fixture(scope="module")
def s1():
    return generate_scenario("S1", 0)


@pytest.fixture(scope="module")
def missions(s1):
    """A plain S1 mission and one with failures, both with CCT rollbacks."""
    plain = run_episode(s1, get_planner("greedy"), seed=0)
    failing = run_episode(s1, get_planner("greedy"), seed=0, perturbation=Perturbation(failure_prob=0.3))
    return {"plain": plain, "failing": failing}


def expected_lane(segments, base) -> list[str]:
    """A UAV's state sequence from its schedule timeline: one entry per change of state;
    a UAV whose last flight took it home ends at base."""
    lane: list[str] = []
    for s in segments:
        if s.end > s.start or s.kind == "failed":
            state = _STATE[s.kind]
            if not lane or lane[-1] != state:
                lane.append(state)
    if not lane or (lane[-1] == "flying" and list(segments[-1].end_pos) == list(base)):
        lane.append("at_base")  # home for good (or never left)
    return lane


@pytest.mark.parametrize("which", ["plain", "failing"])
def test_record_schedule_contents(tmp_path, s1, missions, which):
    sched = missions[which]
    out = record_schedule(s1, sched, tmp_path / "mission.rrd", recording_id="test-mission")
    assert out == tmp_path / "mission.rrd"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp file left
    v = verify_recording(out)

    assert v["application_id"] == "hetuav" and v["recording_id"] == "test-mission"
    assert v["blueprints"] == 1
    ents = set(v["entity_paths"])
    assert v["uavs"] == list(range(s1.n)) and v["tasks"] == list(range(s1.p))
    for u in range(s1.n):
        assert {f"world/uav/{u}", f"world/uav/{u}/path", f"schedule/uav/{u}"} <= ents
    for j in range(s1.p):
        assert {f"world/task/{j}", f"world/task/{j}/coalition", f"schedule/task/{j}"} <= ents
    assert {"events", "mission/instance", "mission/metrics", "metrics/rollbacks", "world/base/0"} <= ents
    assert not any(e.startswith("/") for e in ents)

    # time range = the schedule's
    t0, t1 = v["time_range"]
    assert t0 == 0.0
    assert t1 == pytest.approx(sched.outcome["end_time"], abs=1e-6)

    # one state lane per UAV, entry for entry the schedule's timeline
    assert sorted(v["uav_states"]) == list(range(s1.n))
    for tl in sched.uavs:
        lane = v["uav_states"][tl.id]
        assert [s for _, s in lane] == expected_lane(tl.segments, s1.uav_base[tl.id]), f"uav_{tl.id}"
        assert lane[0][0] == 0.0
    # task lanes end in the task's final status
    final = {"done": "done", "failed": "failed", "open": "open"}
    for tr in sched.tasks:
        assert v["task_states"][tr.id][-1][1] == final[tr.status]

    # events: every schedule event, plus a start for each run and a done for each done task
    kinds = v["events_by_kind"]
    for kind in {e.kind for e in sched.events}:
        assert kinds.get(kind, 0) == sum(e.kind == kind for e in sched.events), kind
    assert kinds.get("task_start", 0) == sum(len(t.runs) for t in sched.tasks)
    assert kinds.get("task_done", 0) == sum(t.done_run is not None for t in sched.tasks)
    assert kinds["rollback"] > 0
    rollbacks = sorted((round(e.t, 6), e.uav, e.task) for e in sched.events if e.kind == "rollback")
    assert sorted((round(t, 6), u, j) for t, k, u, j in v["event_list"] if k == "rollback") == rollbacks

    assert v["instance"]["n"] == s1.n and v["instance"]["p"] == s1.p
    assert v["metrics"]["makespan"] == pytest.approx(sched.metrics["makespan"])


def test_failure_is_recorded(tmp_path, s1, missions):
    sched = missions["failing"]
    failures = [e for e in sched.events if e.kind == "failure"]
    assert failures, "failure_prob 0.3 on S1 seed 0 should fail some UAV"
    kill = (failures[0].t, "kill", failures[0].uav, None, "launcher: SIGKILL uav process")
    v = verify_recording(record_schedule(s1, sched, tmp_path / "f.rrd", extra_events=[kill]))
    assert v["events_by_kind"]["failure"] == len(failures)
    assert v["events_by_kind"]["kill"] == 1
    for e in failures:
        lane = v["uav_states"][e.uav]
        assert lane[-1] == (pytest.approx(e.t, abs=1e-6), "failed")
        assert ("failure", e.uav) in {(k, u) for _, k, u, _ in v["event_list"]}


def test_two_processes_merge_into_one_recording(tmp_path, s1):
    """A world part (live, from the simulator) and a UAV part (its decisions), one recording id."""
    rid = new_recording_id()
    out = tmp_path / "mission.rrd"
    world_part, uav_part = part_path(out, "world"), part_path(out, "uav_3")
    assert world_part.parent == uav_part.parent == tmp_path / "mission.rrd.parts"
    planner = get_planner("greedy")
    planner.reset(s1, 0)
    sim = Simulator(s1, seed=0)
    decided = 0
    with MissionRecorder(world_part, recording_id=rid, role="world") as world, \
            MissionRecorder(uav_part, recording_id=rid, role="uav_3") as uav3:
        world.log_instance(s1)
        uav3.log_instance(s1)
        seen = 0
        while not sim.done:
            world.log_world_from_simulator(sim)
            world.log_events(sim.events[seen:])
            seen = len(sim.events)
            view = sim.view()
            action = planner.decide(view)
            if view.uav == 3:
                probs = view.mask / view.mask.sum()
                uav3.log_decision(sim.t, action, mask=view.mask, probabilities=probs)
                decided += 1
            sim.act(action)
        world.log_world_from_simulator(sim)
        world.log_events(sim.events[seen:])
        uav3.log_rollback(sim.t, 0)
        world.log_metrics(sim.schedule().metrics)
    assert decided > 0

    merged = merge_recordings([world_part, uav_part], out)
    assert merged == out
    assert not world_part.exists() and not uav_part.exists() and not world_part.parent.exists()
    v = verify_recording(out)
    assert v["recording_id"] == rid and v["blueprints"] == 1
    assert v["n_uavs"] == s1.n and v["n_tasks"] == s1.p
    assert {"decision/uav/3", "decision/uav/3/probabilities", "world/uav/3", "schedule/uav/3"} <= set(v["entity_paths"])
    assert v["decisions"] == {3: decided}
    assert v["events_by_kind"].get("rollback", 0) == sum(e.kind == "rollback" for e in sim.events)
    assert v["time_range"][1] == pytest.approx(sim.t, abs=1e-6)
    assert all(lane[-1][1] == "at_base" for lane in v["uav_states"].values())


def test_killed_process_part_still_merges(tmp_path):
    """A UAV node SIGKILLed mid-mission leaves a part without footer; what it logged survives."""
    rid = new_recording_id()
    out = tmp_path / "m.rrd"
    script = textwrap.dedent(f"""
        import os, signal
        from hetuav_ros.viz.recording import MissionRecorder
        rec = MissionRecorder({str(part_path(out, "uav_5"))!r}, recording_id={rid!r}, role="uav_5")
        for k in range(7):
            rec.log_decision(0.5 * k, 1 + k % 3)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], env=os.environ.copy(), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    with pytest.raises(RecordingError):  # a part is not a finished recording
        verify_recording(part_path(out, "uav_5"))
    with MissionRecorder(part_path(out, "world"), recording_id=rid) as world:
        world.log_event(1.0, "kill", uav=5)
    merge_recordings([part_path(out, "world"), part_path(out, "uav_5")], out)
    v = verify_recording(out)
    assert v["decisions"] == {5: 7}
    assert v["events_by_kind"] == {"kill": 1}
    assert v["time_range"] == (0.0, 3.0)


def test_cut_short_and_empty_parts_merge(tmp_path):
    """A process killed while writing can leave its last message cut short, or nothing at all."""
    rid = new_recording_id()
    full = tmp_path / "full.rrd"
    with MissionRecorder(full, recording_id=rid, role="uav_2") as r:
        for k in range(20):
            r.log_decision(float(k), 0, text=f"decision {k} " + "x" * 200)
    data = full.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: len(data) * 2 // 3])
    empty = tmp_path / "empty.rrd"
    empty.write_bytes(b"")
    out = merge_recordings([cut, empty], tmp_path / "all.rrd")
    v = verify_recording(out)
    assert v["recording_id"] == rid
    assert 1 <= v["decisions"][2] < 20


def test_merge_refuses_parts_of_different_recordings(tmp_path):
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    for path in (a, b):
        with MissionRecorder(path, recording_id=new_recording_id(), role="uav_1") as r:
            r.log_decision(0.0, 0)
    with pytest.raises(RecordingError, match="different recordings"):
        merge_recordings([a, b], tmp_path / "all.rrd")
    assert a.exists() and b.exists() and not (tmp_path / "all.rrd").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_bad_input_is_refused(tmp_path, s1):
    with pytest.raises(InputError, match="role"):
        MissionRecorder(tmp_path / "x.rrd", role="uav3")
    with MissionRecorder(tmp_path / "w.rrd") as w:
        with pytest.raises(RecordingError, match="log_instance"):
            w.log_world(0.0, [[0, 0]] * s1.n, [0] * s1.n)
        w.log_instance(s1)
        with pytest.raises(InputError, match="positions"):
            w.log_world(0.0, [[0, 0]], [0])
        with pytest.raises(InputError, match="uav_states"):
            w.log_world(0.0, [[0, 0]] * s1.n, ["cruising"] * s1.n)
        with pytest.raises(InputError, match="event kind"):
            w.log_event(1.0, "explosion")
        with pytest.raises(InputError, match="simulation time"):
            w.log_event(-1.0, "note")
        with pytest.raises(InputError, match="uav"):
            w.log_decision(1.0, 0)  # the world role has no UAV of its own
    sched = run_episode(s1, get_planner("greedy"), seed=0)
    with pytest.raises(InputError, match="extra_events"):
        record_schedule(s1, sched, tmp_path / "e.rrd", extra_events=[(1e9, "kill", 0, None, None)])
    assert not (tmp_path / "e.rrd").exists()
    junk = tmp_path / "junk.rrd"
    junk.write_bytes(b"not a recording")
    with pytest.raises(RecordingError):
        verify_recording(junk)


def test_without_rerun_the_module_still_imports(monkeypatch, tmp_path):
    """The core never needs rerun: the module imports, and using it says what to install."""
    monkeypatch.setitem(sys.modules, "rerun", None)
    monkeypatch.setitem(sys.modules, "rerun.blueprint", None)
    assert part_path("out.rrd", "uav_2").name == "uav_2.rrd"
    with pytest.raises(ImportError, match="requirements/viz.txt"):
        rec_mod.MissionRecorder(tmp_path / "x.rrd")
    with pytest.raises(ImportError, match="requirements/viz.txt"):
        rec_mod.blueprint()
