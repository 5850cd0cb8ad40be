"""The fork server (``ros/forkserver.py``, ``launch_swarm.py --spawn fork``): each UAV is a real
process of its own, killable by its PID; the server's death is noticed; clean-up leaves no
process and no zombie behind; bad options get one line."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from conftest import processes_mentioning

pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed: bash scripts/setup_env.sh zenoh")

from hetuav_ros.core.errors import InputError  # noqa: E402
from hetuav_ros.core.generator import generate_scenario  # noqa: E402
from hetuav_ros.core.instance_io import save_instance  # noqa: E402
from hetuav_ros.ros.forkserver import ForkServer, ForkServerError  # noqa: E402
from hetuav_ros.ros.launch import FORK_SERVER, DeploymentError, Kill, Swarm  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _ppid(pid: int) -> int:
    status = Path(f"/proc/{pid}/status").read_text()
    return int(next(line.split()[1] for line in status.splitlines() if line.startswith("PPid:")))


def _zombies_of_this_process() -> list[int]:
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            continue
        fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
        if fields.get("State", "").strip().startswith("Z") and int(fields["PPid"]) == os.getpid():
            found.append(int(pid))
    return found


def _idle_uav_argv(u: int) -> list[str]:
    """A Zenoh UAV whose world never comes (a peer that connects to nobody): it stays up."""
    return [sys.executable, "-m", "hetuav_ros.ros.zenoh_nodes", "uav", "-p", f"uav:={u}", "-p", "run_id:=fs",
            "-p", "scenario:=S1", "-p", "zenoh_listen:=tcp/127.0.0.1:0", "-p", "zenoh_connect:="]


@pytest.fixture
def server(tmp_path):
    fs = ForkServer(sys.executable, tmp_path, ["zenoh"], {**os.environ, "PYTHONUNBUFFERED": "1"}).start()
    try:
        yield fs
    finally:
        if fs.alive():
            fs.process.send_signal(signal.SIGTERM)
        fs.close()


def _wait_for(cond, timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return False


def test_a_forked_child_is_a_real_process_with_its_command_line_killable_by_pid(server, tmp_path):
    argv = _idle_uav_argv(3)
    child = server.spawn("uav_3", argv, dict(os.environ), tmp_path / "uav_3.log")
    assert _ppid(child.pid) == server.process.pid  # forked by the server, not exec'd by us
    # The child writes its command line right after the fork, before it runs the node.
    assert _wait_for(lambda: Path(f"/proc/{child.pid}/cmdline").read_bytes().split(b"\0")[:len(argv)]
                     == [a.encode() for a in argv], 10), Path(f"/proc/{child.pid}/cmdline").read_bytes()
    assert Path(f"/proc/{child.pid}/comm").read_text().strip() == "uav_3"
    assert child.poll() is None
    os.kill(child.pid, signal.SIGKILL)  # the real PID, as --kill does
    assert child.wait(timeout=10) == -signal.SIGKILL
    assert not Path(f"/proc/{child.pid}").exists()  # reaped by the server


def test_a_childs_exit_status_is_its_mains(server, tmp_path):
    bad = [sys.executable, "-m", "hetuav_ros.ros.zenoh_nodes", "uav", "-p", "uav:=0"]  # no run_id: usage error
    child = server.spawn("uav_0", bad, dict(os.environ), tmp_path / "uav_0.log")
    assert child.wait(timeout=20) == 2
    assert "run_id" in (tmp_path / "uav_0.log").read_text()


def test_the_server_forks_with_no_thread_but_lttngs_listeners(tmp_path):
    fs = ForkServer(sys.executable, tmp_path, ["ros2", "zenoh"], {**os.environ, "PYTHONUNBUFFERED": "1"}).start()
    try:
        assert fs.info["python_threads"] == 1
        lttng = subprocess.run(["grep", "-c", "liblttng-ust-[0-9a-f]*\\.so", f"/proc/{fs.process.pid}/maps"],
                               capture_output=True, text=True).stdout.strip() not in ("", "0")
        assert len(fs.info["native_threads"]) == 1 + (2 if lttng else 0), fs.info
        assert fs.info["lttng_fork_hooks"] == lttng  # the fork goes through LTTng-UST's own hooks
        assert "rclpy" in fs.info["preloaded"] and "zenoh" in fs.info["preloaded"]
    finally:
        fs.close()


def test_sigterm_to_the_server_stops_its_children_and_reports_their_exits(server, tmp_path):
    kids = [server.spawn(f"uav_{u}", _idle_uav_argv(u), dict(os.environ), tmp_path / f"uav_{u}.log") for u in (1, 2)]
    assert _wait_for(lambda: all(Path(f"/proc/{k.pid}/comm").exists() for k in kids))
    server.process.send_signal(signal.SIGTERM)
    assert server.process.wait(timeout=15) == 0
    codes = [k.wait(timeout=5) for k in kids]
    assert all(c in (-signal.SIGTERM, 130) for c in codes), codes


def test_a_dead_server_refuses_to_spawn_and_its_orphans_are_reaped_by_the_launcher(server, tmp_path):
    child = server.spawn("uav_4", _idle_uav_argv(4), dict(os.environ), tmp_path / "uav_4.log")
    server.process.kill()
    server.process.wait()
    # PR_SET_PDEATHSIG's SIGTERM (the node's handler makes it 130); the status read by us, the subreaper
    assert child.wait(timeout=10) in (-signal.SIGTERM, 130)
    with pytest.raises(ForkServerError, match="gone"):
        server.spawn("uav_5", _idle_uav_argv(5), dict(os.environ), tmp_path / "uav_5.log")
    server.close()
    assert not _zombies_of_this_process()


def _mission(tmp_path, spawn: str = "fork", **options) -> Swarm:
    inst = generate_scenario("S1", 2)
    save_instance(inst, tmp_path / "instance.json")
    return Swarm(tmp_path / "run", tmp_path / "instance.json", inst.n, run_id=uuid.uuid4().hex[:8], seed=2,
                 transport="zenoh", spawn=spawn, log_level="warning", **options)


def test_fork_is_the_default_and_exec_still_runs_a_mission_with_a_kill(tmp_path):
    inst = generate_scenario("S1", 2)
    assert Swarm(tmp_path, tmp_path / "i.json", inst.n, run_id="x").spawn == "fork"
    swarm = _mission(tmp_path, spawn="exec", kills=[Kill(1, 3.0)], time_mode="free", time_scale=4.0)
    with swarm:
        swarm.start()
        assert FORK_SERVER not in swarm.helpers
        assert all(_ppid(p.pid) == os.getpid() for p in swarm.uavs.values())  # exec'd by us
        result = swarm.wait(120)
    assert result.exit_code == 0 and result.uav_exit_codes[1] == -signal.SIGKILL
    assert not processes_mentioning(str(tmp_path))


def test_a_forked_swarm_kills_a_uav_by_its_pid_completes_and_leaves_nothing(tmp_path):
    swarm = _mission(tmp_path, kills=[Kill(2, 4.0)], time_mode="free", time_scale=4.0)
    with swarm:
        swarm.start()
        server = swarm.helpers[FORK_SERVER]
        assert all(_ppid(p.pid) == server.pid for p in swarm.uavs.values())
        result = swarm.wait(120)
    assert result.exit_code == 0 and result.summary["mission_complete"]
    assert result.uav_exit_codes[2] == -signal.SIGKILL
    assert all(c == 0 for u, c in result.uav_exit_codes.items() if u != 2), result.uav_exit_codes
    assert [k["uav"] for k in result.kills] == [2]
    assert not processes_mentioning(str(tmp_path))
    assert not _zombies_of_this_process()


def test_a_fork_server_that_dies_mid_mission_ends_it_and_every_uav_is_stopped(tmp_path):
    swarm = _mission(tmp_path, time_mode="free", time_scale=0.2)  # slow: still running when the server dies
    with swarm:
        swarm.start()
        assert _wait_for(lambda: swarm.latest_status().get("phase") == "running", 60)
        swarm.helpers[FORK_SERVER].kill()
        with pytest.raises(DeploymentError, match="fork_server exited"):
            swarm.wait(60)
    assert all(p.returncode is not None for p in swarm.uavs.values())
    assert not processes_mentioning(str(tmp_path))
    assert not _zombies_of_this_process()


def test_a_bad_spawn_option_gets_one_line_naming_it(tmp_path):
    with pytest.raises(InputError) as e:
        Swarm(tmp_path, tmp_path / "i.json", 3, run_id="x", spawn="forky")
    assert str(e.value).count("\n") == 0 and "--spawn" in str(e.value) and "forky" in str(e.value)
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "launch_swarm.py"), "--scenario", "S1", "--spawn",
                        "forky", "-o", str(tmp_path / "o")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "--spawn" in r.stderr.strip().splitlines()[-1] and "forky" in r.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "o").exists()
