"""The Zenoh transport in one process (and one child process for the SIGKILL): config, pub/sub,
liveliness, clock, lockstep missions equal to the in-process simulator, node parameters.

Every session listens on tcp/127.0.0.1 with multicast scouting off (``zenoh_config``).
Skips when eclipse-zenoh is not installed (requirements/zenoh.txt).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed: bash scripts/setup_env.sh zenoh")

from hetuav_ros.core.config import Perturbation  # noqa: E402
from hetuav_ros.core.errors import InputError  # noqa: E402
from hetuav_ros.core.generator import generate_scenario  # noqa: E402
from hetuav_ros.core.validate import validate_schedule  # noqa: E402
from hetuav_ros.planners import get_planner, run_episode  # noqa: E402
from hetuav_ros.ros.in_process import build_agents, drive  # noqa: E402
from hetuav_ros.transport.sockets import sockets_of  # noqa: E402
from hetuav_ros.ros.roles import UAV_PARAMETERS  # noqa: E402
from hetuav_ros.ros.zenoh_nodes import ZENOH_PARAMETERS, parse_node_args  # noqa: E402
from hetuav_ros.transport.zenoh import ZenohTransport, decode_clock, encode_clock  # noqa: E402
from hetuav_ros.transport.zenoh_config import config_dict, free_tcp_port, is_loopback, parse_endpoints  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def spin_until(transports, condition, timeout: float = 5.0) -> bool:
    """Spin every transport until ``condition()`` or the deadline (no fixed sleeps)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for t in transports:
            t.spin_once(0.002)
        if condition():
            return True
    return condition()


@pytest.fixture
def zenoh_net():
    """``make(name)``: a peer transport; the first one listens on a fresh loopback port (the seed)."""
    seed = f"tcp/127.0.0.1:{free_tcp_port()}"
    made: list[ZenohTransport] = []

    def make(name: str, **options) -> ZenohTransport:
        first = not made
        t = ZenohTransport.open("peer", [seed] if first else None, [] if first else [seed], name=name, **options)
        made.append(t)
        return t

    make.seed = seed
    try:
        yield make
    finally:
        for t in made:
            t.close()


def test_config_is_loopback_only_without_multicast():
    c = config_dict()
    assert c["mode"] == "peer" and c["listen/endpoints"] == ["tcp/127.0.0.1:0"] and c["connect/endpoints"] == []
    assert c["scouting/multicast/enabled"] is False
    assert c["transport/shared_memory/enabled"] is False
    assert all(is_loopback(e) for e in c["listen/endpoints"])
    assert config_dict("client", connect=["tcp/127.0.0.1:7447"])["listen/endpoints"] == []
    with pytest.raises(ValueError, match="client mode needs"):
        config_dict("client")
    with pytest.raises(ValueError, match="router needs"):
        config_dict("router")
    with pytest.raises(ValueError, match="PROTO/ADDRESS"):
        parse_endpoints("127.0.0.1:7447")
    assert parse_endpoints("tcp/127.0.0.1:1, tcp/10.0.0.1:2") == ["tcp/127.0.0.1:1", "tcp/10.0.0.1:2"]
    assert not is_loopback("tcp/10.0.0.1:7447") and is_loopback("tcp/[::1]:7447")


def _sockets_of(pid: int) -> dict[str, list[str]]:
    """Local and remote addresses (hex ip:port) of the TCP and UDP sockets process ``pid`` holds."""
    return {table: [a for pair in rows for a in pair] for table, rows in sockets_of(pid).items()}


def test_sessions_use_loopback_tcp_only(zenoh_net):
    a, b = zenoh_net("world"), zenoh_net("uav_0")
    events = []
    b.watch_alive("world", lambda name, alive: events.append(alive))
    a.declare_alive("world")
    assert spin_until([a, b], lambda: events == [True])
    found = _sockets_of(os.getpid())
    assert found.get("tcp"), "no TCP socket found: did Zenoh connect?"
    # local and remote addresses; a listening socket's remote one is 0.0.0.0:0
    assert all(x.startswith("0100007F:") or x == "00000000:0000" for x in found["tcp"]), \
        f"Zenoh sockets off loopback: {found['tcp']}"
    assert all(x.startswith("0100007F:") for x in found["tcp"][::2]), "a local address off loopback"
    assert not found.get("udp") and not found.get("udp6") and not found.get("tcp6"), found  # no scouting


def test_clock_codec_round_trips_like_ros_clock():
    for t in (0.0, 1.5, 24.75, 123456.000000001):
        assert decode_clock(encode_clock(t)) == round(t * 1e9) / 1e9
    assert json.loads(encode_clock(2.25)) == {"sec": 2, "nanosec": 250_000_000}
    with pytest.raises(ValueError):
        decode_clock(b'{"sec": 1, "nanosec": 2000000000}')


def test_publish_subscribe_liveliness_and_clock(zenoh_net):
    a, b = zenoh_net("world"), zenoh_net("uav_0")
    got, events = [], []
    b.subscribe("broadcast", got.append)
    b.watch_alive("world", lambda name, alive: events.append((name, alive)))
    a.declare_alive("world")
    assert spin_until([a, b], lambda: ("world", True) in events), "token not seen"
    # Matched once a probe gets through; then reliable and in order: a burst like 50 hellos at once.
    assert spin_until([a, b], lambda: (a.publish("broadcast", b"probe"), bool(got))[1])
    for i in range(200):
        a.publish("broadcast", f"m{i}".encode())
    burst = lambda: [m for m in got if m != b"probe"]  # noqa: E731
    assert spin_until([a, b], lambda: len(burst()) >= 200)
    assert burst() == [f"m{i}".encode() for i in range(200)]
    a.publish_clock(3.5)
    assert spin_until([a, b], lambda: b.sim_time() == 3.5)
    a.withdraw_alive("world")
    assert spin_until([a, b], lambda: events[-1] == ("world", False))
    # A watcher declared after the token exists is told at once.
    a.declare_alive("world")
    later = []
    assert spin_until([a, b], lambda: events[-1] == ("world", True))
    b.watch_alive("world", lambda name, alive: later.append(alive))
    assert spin_until([a, b], lambda: later == [True])
    with pytest.raises(ValueError, match="unknown topic"):
        a.publish("nope", b"")


def test_a_sigkilled_process_loses_its_token_within_200_ms(zenoh_net):
    watcher = zenoh_net("world")
    events = []
    watcher.watch_alive("uav_7", lambda name, alive: events.append((time.time(), alive)))
    child = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from hetuav_ros.transport.zenoh import ZenohTransport
        t = ZenohTransport.open("peer", None, [{zenoh_net.seed!r}], name="uav_7")
        t.declare_alive("uav_7")
        print("up", flush=True)
        time.sleep(60)
    """)
    p = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "up"
        assert spin_until([watcher], lambda: any(alive for _, alive in events), timeout=10), "token never seen"
        killed = time.time()
        os.kill(p.pid, signal.SIGKILL)
        assert spin_until([watcher], lambda: events[-1][1] is False, timeout=5), "loss never seen"
        delay = events[-1][0] - killed
        assert delay < 0.2, f"a SIGKILLed process's token vanished after {delay:.3f} s"
    finally:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
        p.wait()
        p.stdout.close()


def without_planner(schedule) -> dict:
    d = schedule.to_dict()
    d.pop("planner")
    return d


@pytest.mark.parametrize("scenario,seed,pert,cct", [
    ("S1", 0, Perturbation(), True),
    ("S2", 2, Perturbation(failure_prob=0.3, param_variation=0.2, dynamic_rate=0.3), True),
])
def test_lockstep_over_zenoh_reproduces_the_simulator(zenoh_net, scenario, seed, pert, cct):
    from hetuav_ros.core.config import SimConfig

    inst = generate_scenario(scenario, seed)
    config = SimConfig(cct=cct)
    ref = run_episode(inst, get_planner("greedy"), seed=seed, perturbation=pert, config=config)
    made = []

    def make(name):
        made.append(zenoh_net(name))
        return made[-1]

    world, uavs = build_agents(inst, make, planner="greedy", seed=seed, perturbation=pert, config=config,
                               discovery_timeout=30)

    def spin_once(timeout: float) -> None:
        for t in made:
            t.spin_once(0)
        time.sleep(0.0005)

    drive(world, uavs, spin_once, max_wall=60)
    assert world.outcome == "success", world.error
    assert without_planner(world.schedule) == without_planner(ref)
    assert validate_schedule(inst, world.schedule) == []
    assert world.stats.cct_mismatch == 0 and world.stats.rejected_decisions == 0
    assert all(u.finished for u in uavs)


def test_node_parameters_read_like_ros(tmp_path):
    declared = {**UAV_PARAMETERS, **ZENOH_PARAMETERS}
    f = tmp_path / "uav.params.json"
    f.write_text(json.dumps({"/**": {"ros__parameters": {"run_id": "m1", "scenario": "S1", "seed": 3}}}))
    p = parse_node_args(["--ros-args", "-r", "__node:=uav_2", "--params-file", str(f), "-p", "uav:=2",
                         "-p", "zenoh_connect:=tcp/127.0.0.1:7447", "-p", "seed:=4"], declared)
    assert p["uav"] == 2 and p["seed"] == 4 and p["run_id"] == "m1" and p["planner"] == "greedy"
    assert p["zenoh_connect"] == "tcp/127.0.0.1:7447" and p["zenoh_mode"] == "peer"
    with pytest.raises(InputError, match="unknown"):
        parse_node_args(["-p", "nope:=1"], declared)
    with pytest.raises(InputError, match="expected a int"):
        parse_node_args(["-p", "uav:=three"], declared)
    with pytest.raises(InputError, match="name:=value"):
        parse_node_args(["-p", "uav=3"], declared)


def test_zenoh_node_refuses_bad_parameters_with_one_line():
    r = subprocess.run([sys.executable, "-m", "hetuav_ros.ros.zenoh_nodes", "uav", "-p", "uav:=0",
                        "-p", "zenoh_mode:=client"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "client mode needs" in r.stderr, r.stderr
