"""ROS 2 in one process: the world node and every UAV node on rclpy, one EventsExecutor.

Lockstep over real DDS (loopback profile, a domain id of its own) reproduces the in-process
simulator's schedule exactly. Skips when rclpy is not installed (requirements/ros.txt).
"""

from __future__ import annotations

import os

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed: bash scripts/setup_env.sh ros")

from hetuav_ros.core.config import Perturbation  # noqa: E402
from hetuav_ros.core.generator import generate_scenario  # noqa: E402
from hetuav_ros.core.validate import validate_schedule  # noqa: E402
from hetuav_ros.planners import get_planner, run_episode  # noqa: E402
from hetuav_ros.ros.in_process import build_agents, drive  # noqa: E402
from hetuav_ros.transport import dds  # noqa: E402


@pytest.fixture
def ros():
    """An rclpy context confined to loopback on a random domain; everything destroyed after."""
    import rclpy

    from hetuav_ros.transport import ros2

    context = ros2.init(args=[], domain_id=dds.pick_domain_id())
    executor = ros2.new_executor(context=context)
    nodes, transports = [], []

    def make_transport(name: str):
        node = ros2.make_node(name, context=context, use_sim_time=name.startswith("uav"))
        executor.add_node(node)
        nodes.append(node)
        t = ros2.RosTransport(node, executor)
        transports.append(t)
        return t

    try:
        yield make_transport, executor
    finally:
        for t in transports:
            t.close()
        for n in nodes:
            executor.remove_node(n)
            n.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
        dds.clean_shm()


def without_planner(schedule) -> dict:
    d = schedule.to_dict()
    d.pop("planner")
    return d


@pytest.mark.parametrize("scenario,seed,pert", [
    ("S1", 0, Perturbation()),
    ("S2", 2, Perturbation(failure_prob=0.3, param_variation=0.2, dynamic_rate=0.3)),
])
def test_lockstep_over_ros_reproduces_the_simulator(ros, scenario, seed, pert):
    make_transport, executor = ros
    inst = generate_scenario(scenario, seed)
    ref = run_episode(inst, get_planner("greedy"), seed=seed, perturbation=pert)
    world, uavs = build_agents(inst, make_transport, planner="greedy", seed=seed, perturbation=pert,
                               discovery_timeout=30)
    drive(world, uavs, lambda timeout: executor.spin_once(timeout_sec=timeout), max_wall=90)
    assert world.outcome == "success", world.error
    assert without_planner(world.schedule) == without_planner(ref)
    assert validate_schedule(inst, world.schedule) == []
    assert world.stats.cct_mismatch == 0 and world.stats.rejected_decisions == 0
    assert all(u.finished for u in uavs)


def test_dds_binds_loopback_only(ros):
    make_transport, executor = ros
    t = make_transport("probe")
    t.publish("broadcast", b"{}")
    executor.spin_once(timeout_sec=0.05)
    addresses = dds.udp_sockets_of(os.getpid())
    assert addresses, "no UDP socket found: did DDS start?"
    loopback = ("0100007F:",)  # 127.0.0.1 in /proc/net/udp's little-endian hex
    assert all(a.startswith(loopback) for a in addresses), f"DDS sockets off loopback: {addresses}"
    assert os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] == str(dds.profile_path())


def test_task_requests_over_ros_in_one_process(ros):
    """The request path over real DDS, every agent and a client on one executor: add (applied
    when the fleet is idle, done), a duplicate and an uncoverable add and a cancel of a task
    over, each rejected with its reason; the schedule validates and records the request."""
    from hetuav_ros.core.config import SimConfig
    from hetuav_ros.core.model import MAX_T_LIMIT
    from hetuav_ros.ros.messages import Codec, TaskRequest
    from hetuav_ros.transport.base import TOPIC_REQUESTS, TOPIC_TASK_STATES

    make_transport, executor = ros
    inst = generate_scenario("S1", 1)
    world, uavs = build_agents(inst, make_transport, planner="greedy", config=SimConfig(t_limit=MAX_T_LIMIT),
                               discovery_timeout=30, serve=True, run="ros-serve")
    client = make_transport("client")
    codec = Codec("ros-serve", inst.n, inst.p, inst.d, inst.dim)
    answers = []
    client.subscribe(TOPIC_TASK_STATES, lambda b: answers.append(codec.decode_task_state(b)))
    client.advertise(TOPIC_REQUESTS)
    sent = []
    fleet = inst.uav_skills.sum(axis=0)

    def on_round():
        if world.idle and not sent and client.subscribers(TOPIC_REQUESTS):
            sent.append(world.sim.t)
            for r in (dict(request="a", op="add", position=[0.3, 0.3], requirement=[1] + [0] * (inst.d - 1),
                           duration=1.0),
                      dict(request="a", op="add", position=[0.6, 0.3], requirement=[1] * inst.d, duration=1.0),
                      dict(request="u", op="add", position=[0.6, 0.3], requirement=(fleet + 1).tolist(), duration=1.0),
                      dict(request="c", op="cancel", task=0)):
                client.publish(TOPIC_REQUESTS, Codec.encode(TaskRequest(run="ros-serve", **r)))
        elif sent and world.idle and world.sim.inst.p == inst.p + 1 and len(sent) == 1:
            sent.append("stop")
            world.stop()

    drive(world, uavs, lambda timeout: executor.spin_once(timeout_sec=timeout), max_wall=90, on_round=on_round)
    executor.spin_once(timeout_sec=0.2)
    got = {(s.request, s.state, s.reason.split(":")[0]) for s in answers if s.request}
    assert {("a", "accepted", ""), ("a", "done", ""), ("a", "rejected", "duplicate"), ("u", "rejected", "uncoverable"),
            ("c", "rejected", "not_cancellable")} <= got, got
    assert world.outcome == "success" and validate_schedule(inst, world.schedule) == []
    assert [r["request"] for r in world.schedule.requested] == ["a"]
