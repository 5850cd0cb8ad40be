"""The real deployment: scripts/launch_swarm.py with one OS process per node.

A UAV is SIGKILLed mid-mission: it is noticed within 1 s, the mission completes, the
schedule validates, the recording verifies; Ctrl-C stops everything. Every test checks
that no process and no new Fast DDS shared-memory file is left behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed: bash scripts/setup_env.sh ros")

from conftest import check_killed_mission, processes_mentioning, start_mission  # noqa: E402

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "scripts" / "launch_swarm.py"


def _has_rerun() -> bool:
    try:
        import rerun  # noqa: F401
    except ImportError:
        return False
    return True


def test_kill_a_uav_mid_mission_it_is_noticed_and_the_mission_completes(clean_machine):
    out = clean_machine / "run"
    cmd = [sys.executable, str(LAUNCH), "--scenario", "S1", "--seed", "2", "--planner", "greedy",
           "--time-mode", "free", "--time-scale", "4", "--kill", "uav_2@4.0", "-o", str(out), "--timeout", "150"]
    record = _has_rerun()
    if record:
        cmd += ["--record", str(out / "mission.rrd")]
    env = {**os.environ, "XDG_CONFIG_HOME": str(clean_machine / "xdg"), "XDG_DATA_HOME": str(clean_machine / "xdg")}
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=200, env=env)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert "mission COMPLETE" in r.stdout
    summary, inst, sched = check_killed_mission(out, victim=2, notice_within_s=1.0)
    assert summary["transport"]["dds_discovery"] == "simple"  # the default
    assert any(e.kind == "failure" and e.uav == 2 for e in sched.events)
    assert all(t.status == "done" for t in sched.tasks)  # the survivors covered everything
    assert summary["deployment"]["cct"]["mismatch"] == 0
    if record:
        from hetuav_ros.viz.recording import verify_recording

        info = verify_recording(out / "mission.rrd")
        assert info["n_uavs"] == inst.n and info["n_tasks"] == inst.p
        assert info["events_by_kind"].get("failure") == 1 and info["events_by_kind"].get("uav_lost") == 1
        dep = summary["deployment"]  # the UAVs log each answer, refused ones (free mode) included
        logged = sum(info["decisions"].values())
        assert sched.outcome["decisions"] <= logged <= dep["decisions"] + dep["rejected_decisions"] + 1


@pytest.mark.parametrize("spec", ["lookahead:budget=4,base=earliest", "lookahead:budget=4,base=plan,plan_gens=5"])
def test_lockstep_lookahead_reproduces_run_episode_and_reports_decision_times(clean_machine, spec):
    """Over ROS 2, one process per node, lockstep: the look-ahead swarm's schedule is exactly
    ``run_episode``'s, and metrics.json carries every UAV's decision wall / CPU time."""
    from hetuav_ros.core.instance_io import load_instance
    from hetuav_ros.core.schedule import load_schedule
    from hetuav_ros.core.validate import validate_schedule
    from hetuav_ros.planners import run_episode
    from hetuav_ros.planners.spec import planner_from_spec

    out = clean_machine / "run"
    cmd = [sys.executable, str(LAUNCH), "--scenario", "S1", "--seed", "0", "--planner", spec,
           "--time-mode", "lockstep", "-o", str(out), "--timeout", "120"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    inst, sched = load_instance(out / "instance.json"), load_schedule(out / "schedule.json")
    assert validate_schedule(inst, sched) == []
    ref = run_episode(inst, planner_from_spec(spec), seed=0)

    def without_planner(s) -> dict:
        d = s.to_dict()
        d.pop("planner")
        return d

    summary = json.loads((out / "metrics.json").read_text())
    dep = summary["deployment"]
    assert without_planner(sched) == without_planner(ref), (
        "lockstep schedule differs from run_episode's: makespan "
        f"{sched.metrics['makespan']} vs {ref.metrics['makespan']}; failures noticed {dep['failures_noticed']}, "
        f"unresponsive {dep['unresponsive']}, liveliness flaps {dep['liveliness_flaps']}, "
        f"refused answers {dep['rejected_decisions']}")
    assert summary["mission_complete"] and summary["deployment"]["cct"]["mismatch"] == 0
    timing = summary["decision_timing_ms"]
    assert timing["uavs_reporting"] == inst.n and timing["uavs_missing"] == []
    assert timing["decisions"] == ref.outcome["decisions"] == summary["deployment"]["decisions"]
    for what in ("wall", "cpu"):
        x = timing[what]
        assert 0 < x["median"] <= x["p95"] <= x["max"], (what, x)
    assert timing["cpu"]["max"] <= timing["wall"]["max"] + 1.0  # thread CPU cannot outrun the wall clock
    assert "decision in the UAV, wall, median / p95 / max" in r.stdout
    if "base=plan" in spec:  # the launcher made the plan; the nodes read it (one plan, one lock file)
        assert len(list((out / "plans").glob("*.json"))) == 1
        assert summary["processes"]["plan_cpu_s"] > 0 and "the common plan, made before the nodes" in r.stdout
    else:
        assert summary["processes"]["plan_cpu_s"] is None and not (out / "plans").exists()


def test_ctrl_c_stops_every_process(clean_machine):
    out = clean_machine / "run"
    cmd = [sys.executable, str(LAUNCH), "--scenario", "S1", "--seed", "0", "--planner", "greedy",
           "--time-mode", "free", "--time-scale", "0.5", "-o", str(out)]
    p = start_mission(cmd, out, 90)
    assert len(processes_mentioning(str(out))) >= 10  # the launcher, world_sim and 9 UAVs
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=30)
    assert p.returncode == 130, stderr[-2000:]
    assert "interrupted" in stderr
    assert not processes_mentioning(str(out))


def test_discovery_server_binds_loopback_only_and_refuses_other_hosts(tmp_path):
    from hetuav_ros.transport import dds

    with pytest.raises(ValueError, match="loopback only"):
        dds.dds_environment(discovery_server="10.0.0.1:11811", base={})
    with pytest.raises(ValueError, match="expected 1..65535"):
        dds.discovery_server_profile(0)
    env = dds.dds_environment(discovery_server="127.0.0.1:11811", base={})
    assert env["ROS_DISCOVERY_SERVER"] == "127.0.0.1:11811"
    assert "ROS_DISCOVERY_SERVER" not in dds.dds_environment(base={"ROS_DISCOVERY_SERVER": "10.0.0.1:1"})
    port = dds.free_udp_port()
    proc = subprocess.Popen([sys.executable, "-m", "hetuav_ros.transport.discovery_server", "--port", str(port),
                             "--profile-dir", str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == f"READY {port}"
        hexes = dds.udp_sockets_of(proc.pid)
        assert hexes and all(a.startswith("0100007F:") for a in hexes), hexes  # 127.0.0.1 only
        assert any(a == f"0100007F:{port:04X}" for a in hexes)
        assert "multicast" not in (tmp_path / f"fastdds_discovery_server_{port}.xml").read_text().lower()
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0



def test_a_mission_through_the_discovery_server_completes(clean_machine):
    out = clean_machine / "run"
    cmd = [sys.executable, str(LAUNCH), "--scenario", "S1", "--seed", "0", "--planner", "greedy",
           "--dds-discovery", "server", "-o", str(out), "--timeout", "150"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=200)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["mission_complete"] and summary["transport"]["dds_discovery"].startswith("127.0.0.1:")
    assert (out / "logs" / "discovery_server.log").is_file()


def test_a_hung_clean_up_ends_the_process_with_its_status():
    """``run_node_main`` guards rclpy's clean-up with ``exit_if_stuck``: a step that hangs
    (here a sleep standing for a stuck ``EventsExecutor.shutdown``) ends the process with the
    status it would have had, after the timeout, and says why; a cancelled guard does nothing."""
    hung = ("import time; from hetuav_ros.transport.ros2 import exit_if_stuck; "
            "exit_if_stuck('probe', 0.5, 7); time.sleep(60)")
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", hung], capture_output=True, text=True, timeout=60)
    assert r.returncode == 7 and time.monotonic() - t0 < 30
    assert "probe: rclpy clean-up still running after 0.5 s: exiting without it" in r.stderr
    fine = ("import time; from hetuav_ros.transport.ros2 import exit_if_stuck; "
            "t = exit_if_stuck('probe', 0.5, 7); t.cancel(); time.sleep(2.0); print('done')")
    r = subprocess.run([sys.executable, "-c", fine], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "done"  # both watchdogs cancelled


def test_a_clean_up_hung_holding_the_gil_is_ended_by_the_backstop_with_its_stack():
    """A clean-up step that hangs in a C call holding the GIL (here a regular expression that
    backtracks for ever) starves ``exit_if_stuck``'s Python timer; the C watchdog ends the
    process ``STUCK_BACKSTOP_S`` later with status 1 and writes where it hung."""
    hung = ("import re; from hetuav_ros.transport.ros2 import exit_if_stuck; "
            "exit_if_stuck('probe', 0.3, 7); re.match(r'(a+)+$', 'a' * 40 + 'b')")
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", hung], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and time.monotonic() - t0 < 30
    assert "Timeout" in r.stderr and 'File "<string>", line 1' in r.stderr


NODE_MAIN = """
import sys
from rclpy.node import Node
from hetuav_ros.core.errors import HetuavError
from hetuav_ros.transport import ros2

class Role:
    def run(self, spin_once):
        spin_once(0.01)
        if sys.argv[1] == "bug":
            raise RuntimeError("a bug in the role")
        if sys.argv[1] == "bad":
            raise HetuavError("parameter uav is required")
        return 7

    def finish(self):
        print("finished", flush=True)

class Probe(Node):
    def __init__(self, context=None, executor=None):
        super().__init__("probe", context=context, start_parameter_services=False, enable_rosout=False)
        self.role = Role()

ros2.run_node_main(Probe, "probe", [], usage_exit=2)
print("not reached")
"""


@pytest.mark.parametrize("case, status", [("ok", 7), ("bug", 1), ("bad", 2)])
def test_a_node_process_ends_with_its_role_s_status_after_closing_its_outputs(case, status, clean_machine):
    """``run_node_main`` ends the process itself (no rclpy clean-up): with the role's status,
    1 and the traceback for a bug, ``usage_exit`` and one line for bad input; the role's
    outputs are closed (``finish``) in every case, and nothing runs after it; the launcher's
    ``fastdds shm clean`` (here the fixture's) removes the shared-memory files it leaves."""
    r = subprocess.run([sys.executable, "-c", NODE_MAIN, case], capture_output=True, text=True, timeout=120,
                       cwd=ROOT)
    assert r.returncode == status, r.stderr[-2000:]
    assert r.stdout.split() == ["finished"]
    if case == "bug":
        assert "RuntimeError: a bug in the role" in r.stderr
    if case == "bad":
        assert "probe: error: parameter uav is required" in r.stderr


def test_tear_down_shuts_the_executor_down_before_it_destroys_anything(monkeypatch):
    """``ros2.tear_down``: the executor lets go of the node's entities first, then the
    transports destroy theirs, then the node and the context go (the order that avoids the
    hang in ``EventsExecutor.shutdown``); with no executor or node it skips them."""
    from hetuav_ros.transport import ros2

    calls = []

    class Fake:
        def __init__(self, name):
            self.name = name

        def shutdown(self):
            calls.append(f"{self.name}.shutdown")

        def destroy_node(self):
            calls.append(f"{self.name}.destroy_node")

    monkeypatch.setattr(ros2.rclpy, "try_shutdown", lambda context: calls.append(f"try_shutdown({context})"))
    ros2.tear_down("ctx", Fake("executor"), Fake("node"),
                   closers=(lambda: calls.append("transport.close"), lambda: calls.append("bridge.close")))
    assert calls == ["executor.shutdown", "transport.close", "bridge.close", "node.destroy_node", "try_shutdown(ctx)"]
    calls.clear()
    ros2.tear_down("ctx")
    assert calls == ["try_shutdown(ctx)"]


def test_uavs_leave_by_themselves_when_the_world_is_killed(clean_machine):
    """SIGKILL the world mid-mission: every UAV stops by its own rule (the world's liveliness
    lost, then world-lost grace seconds of silence), each with its own log line; the launcher
    waits long enough to see it, stops none of them, and exits 3."""
    from hetuav_ros.ros.launch import uav_leave_s

    out = clean_machine / "run"
    cmd = [sys.executable, str(LAUNCH), "--scenario", "S1", "--seed", "0", "--planner", "greedy",
           "--time-mode", "free", "--time-scale", "0.5", "-o", str(out), "--timeout", "300"]
    p = start_mission(cmd, out, 120)
    world = [pid for pid in processes_mentioning(str(out))
             if b"hetuav_ros.ros.world_sim" in Path(f"/proc/{pid}/cmdline").read_bytes()]
    assert len(world) == 1, world
    os.kill(world[0], signal.SIGKILL)
    killed = time.monotonic()
    stdout, stderr = p.communicate(timeout=uav_leave_s() + 60)
    assert p.returncode == 3, stderr[-2000:]
    assert "world_sim exited -9" in stderr and "still running" not in stderr, stderr[-2000:]
    assert time.monotonic() - killed < uav_leave_s() + 30
    n = len(list((out / "logs").glob("uav_*.log")))
    assert n == 9
    for u in range(n):
        text = (out / "logs" / f"uav_{u}.log").read_text()
        assert "the world simulator is gone" in text and "done (world lost)" in text, (u, text[-1500:])
    assert not processes_mentioning(str(out))


# ---------------------------------------------------------------- SIGSTOP fault injection
FAULT_INJECTION = ROOT / "tests" / "fault_injection"  # its sitecustomize holds the world's start on request


def _world_status(out: Path) -> dict:
    """The world's latest ``HETUAV_STATUS`` line ({} before the first)."""
    from hetuav_ros.ros.common import STATUS_PREFIX

    path = out / "logs" / "world_sim.stdout"
    lines = path.read_text(errors="replace").splitlines() if path.is_file() else []
    for line in reversed(lines):
        if line.startswith(STATUS_PREFIX):
            try:
                return json.loads(line[len(STATUS_PREFIX):])
            except json.JSONDecodeError:
                continue  # a line being written
    return {}


def _wait_status(out: Path, proc, ok, timeout: float, what: str) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        st = _world_status(out)
        if ok(st):
            return st
        assert proc.poll() is None, f"the launcher exited {proc.returncode} while waiting for {what}"
        time.sleep(0.01)
    raise AssertionError(f"not within {timeout:.0f} s: {what} (last status {_world_status(out)})")


def _node_pid(out: Path, name: str) -> int:
    """The PID of node ``name`` (``uav_3``) of the run in ``out``."""
    pids = [pid for pid in processes_mentioning(str(out))
            if f"__node:={name}\0".encode() in Path(f"/proc/{pid}/cmdline").read_bytes()]
    assert len(pids) == 1, (name, pids)
    return pids[0]


@contextlib.contextmanager
def _launched(cmd: list[str], folder: Path, env: dict | None = None):
    """The launcher, its output in files (nobody reads pipes meanwhile); Ctrl-C'd (which
    stops every process of the run) if still running when the block ends."""
    with open(folder / "launcher.stdout", "w") as out, open(folder / "launcher.stderr", "w") as err:
        p = subprocess.Popen(cmd, stdout=out, stderr=err, text=True, env=env)
    try:
        yield p
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            p.wait(timeout=60)


@contextlib.contextmanager
def _sigstopped(pid: int):
    """Process ``pid`` stopped (SIGSTOP) for the block, continued (SIGCONT) after it, always."""
    os.kill(pid, signal.SIGSTOP)
    try:
        yield time.monotonic()
    finally:
        os.kill(pid, signal.SIGCONT)


def _mission_over(p, folder: Path, out: Path, timeout: float) -> dict:
    """Wait for the launcher; it must exit 0; metrics.json."""
    p.wait(timeout=timeout)
    assert p.returncode == 0, ((folder / "launcher.stdout").read_text()[-2000:]
                               + (folder / "launcher.stderr").read_text()[-3000:])
    return json.loads((out / "metrics.json").read_text())


def test_a_uav_stopped_in_discovery_is_admitted_and_lockstep_stays_exact(clean_machine):
    """A healthy UAV starved in discovery (here: SIGSTOPped for 3 s, its liveliness lapsed, its
    hellos still fresh when the mission starts) is not failed: a liveliness loss that began
    before the mission is judged by silence, the mission waits for its answer, and the
    lockstep schedule is exactly ``run_episode``'s. (The old rule gave such a UAV the grace
    from the start and failed it at t = 0: issue 15, S4 over ROS 2 on a loaded machine.)"""
    from hetuav_ros.core.instance_io import load_instance
    from hetuav_ros.core.schedule import load_schedule
    from hetuav_ros.planners import get_planner, run_episode

    out, go, victim, n = clean_machine / "run", clean_machine / "go", "uav_3", 9
    env = {**os.environ, "HETUAV_HOLD_START": str(go),
           "PYTHONPATH": os.pathsep.join([str(FAULT_INJECTION), *filter(None, [os.environ.get("PYTHONPATH")])])}
    cmd = [sys.executable, str(LAUNCH), "--scenario", "S1", "--seed", "0", "--planner", "greedy",
           "--time-mode", "lockstep", "-o", str(out), "--timeout", "150"]
    with _launched(cmd, clean_machine, env) as p:
        _wait_status(out, p, lambda s: s.get("phase") == "discovery" and s.get("hello") == n
                     and s.get("hears_min") == n - 1 and s.get("alive") == n, 90,
                     "discovery complete (held), every liveliness up")
        with _sigstopped(_node_pid(out, victim)) as stopped:
            _wait_status(out, p, lambda s: s.get("alive", n) < n, 2.0, f"{victim}'s liveliness lapsed")
            go.touch()  # the world may start now: it does at once, by the stopped UAV's fresh hellos
            _wait_status(out, p, lambda s: s.get("phase") not in (None, "discovery"), 2.0, "the mission's start")
            assert time.monotonic() - stopped < 3.0, "the mission did not start while the UAV was stopped"
            time.sleep(max(0.0, stopped + 3.0 - time.monotonic()))
        summary = _mission_over(p, clean_machine, out, 60)
    dep = summary["deployment"]
    inst, sched = load_instance(out / "instance.json"), load_schedule(out / "schedule.json")
    ref = run_episode(inst, get_planner("greedy"), seed=0)
    assert _without_planner(sched) == _without_planner(ref), (
        f"makespan {sched.metrics['makespan']} vs run_episode's {ref.metrics['makespan']}; failures noticed "
        f"{dep['failures_noticed']}, unresponsive {dep['unresponsive']}")
    assert dep["failures_noticed"] == {} and dep["liveliness_lapsed_at_start"] == [victim]
    assert summary["mission_complete"] and summary["processes"]["uav_exit_codes"][victim] == 0


def test_a_uav_stopped_mid_mission_past_the_lease_is_failed_and_the_mission_completes(clean_machine):
    """The same 3 s SIGSTOP once the mission runs (t >= 2, after the t = 0 decisions) is a
    death by liveliness, as a SIGKILL is: the UAV is failed within lease + grace of the stop,
    the survivors cover every task, and the continued process sees itself failed and exits 0."""
    from hetuav_ros.core.instance_io import load_instance
    from hetuav_ros.core.schedule import load_schedule
    from hetuav_ros.core.validate import validate_schedule

    out, victim = clean_machine / "run", 2
    cmd = [sys.executable, str(LAUNCH), "--scenario", "S1", "--seed", "2", "--planner", "greedy",
           "--time-mode", "free", "--time-scale", "4", "-o", str(out), "--timeout", "150"]
    with _launched(cmd, clean_machine) as p:
        _wait_status(out, p, lambda s: s.get("phase") == "running" and s.get("t", 0) >= 2.0, 120, "t >= 2")
        stop_wall = time.time()
        with _sigstopped(_node_pid(out, f"uav_{victim}")):
            time.sleep(3.0)
        summary = _mission_over(p, clean_machine, out, 90)
    dep = summary["deployment"]
    assert list(dep["failures_noticed"]) == [f"uav_{victim}"], dep["failures_noticed"]
    assert 0.4 < dep["failures_noticed"][f"uav_{victim}"]["wall"] - stop_wall < 2.0  # lease + grace: 0.95 s
    assert dep.get("liveliness_lapsed_at_start", []) == [] and dep["unresponsive"] == []
    inst, sched = load_instance(out / "instance.json"), load_schedule(out / "schedule.json")
    assert summary["mission_complete"] and validate_schedule(inst, sched) == []
    assert sched.uavs[victim].segments[-1].kind == "failed"
    assert all(t.status == "done" for t in sched.tasks)  # the survivors covered everything
    assert all(c == 0 for c in summary["processes"]["uav_exit_codes"].values())


def _without_planner(s) -> dict:
    d = s.to_dict()
    d.pop("planner")
    return d
