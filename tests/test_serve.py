"""The swarm as a service, in one process (the in-memory bus): task requests at run time,
task states, fleet status, serve mode's idle time and stop, and 1000 hostile requests."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hetuav_ros.core.config import SimConfig
from hetuav_ros.core.model import MAX_T_LIMIT, Task
from hetuav_ros.core.simulator import Simulator
from hetuav_ros.core.testsets import load_testset
from hetuav_ros.core.validate import validate_schedule
from hetuav_ros.planners import get_planner
from hetuav_ros.ros.in_process import build_agents, drive
from hetuav_ros.ros.messages import MAX_MESSAGE_BYTES, Codec, FleetStatus, TaskRequest
from hetuav_ros.transport.base import TOPIC_FLEET, TOPIC_REQUESTS, TOPIC_TASK_STATES, InProcessBus

RUN = "serve-test"
CFG = SimConfig(t_limit=MAX_T_LIMIT)


class Client:
    """A tool on the bus: sends requests, collects task states and fleet statuses."""

    def __init__(self, bus: InProcessBus, instance, run: str = RUN):
        self.tr = bus.transport("client")
        self.codec = Codec(run, instance.n, instance.p, instance.d, instance.dim)
        self.states: list = []
        self.fleet: list[FleetStatus] = []
        self.tr.subscribe(TOPIC_TASK_STATES, lambda b: self.states.append(self.codec.decode_task_state(b)))
        self.tr.subscribe(TOPIC_FLEET, lambda b: self.fleet.append(self.codec.decode_fleet(b)))

    def send(self, **fields) -> None:
        self.tr.publish(TOPIC_REQUESTS, Codec.encode(TaskRequest(run=fields.pop("run", RUN), **fields)))

    def raw(self, data: bytes) -> None:
        self.tr.publish(TOPIC_REQUESTS, data)

    def answers(self, request: str) -> list[tuple[str, int, str]]:
        return [(s.state, s.task, s.reason.split(":")[0]) for s in self.states if s.request == request]


def mission(instance, **kw):
    bus = InProcessBus()
    world, uavs = build_agents(instance, bus.transport, planner="greedy", config=CFG, run=RUN, serve=True, **kw)
    return bus, world, uavs


def spin(bus, world, limit: int = 64):
    def spin_once(timeout: float) -> None:
        bus.pump(limit=limit)
    return spin_once


def test_requests_after_the_end_and_their_answers():
    inst = load_testset("S1")[0]
    bus, world, uavs = mission(inst)
    client = Client(bus, inst)
    fleet_skills = inst.uav_skills.sum(axis=0)
    sent = []

    def on_round():
        if world.idle and not sent:
            sent.append(world.sim.t)
            client.send(request="a", op="add", position=[0.5, 0.5], requirement=[1] + [0] * (inst.d - 1), duration=1.0)
            client.send(request="b", op="add", position=[0.2, 0.7], requirement=(fleet_skills + 1).tolist(),
                        duration=1.0)                                           # no UAV can cover it
            client.send(request="a", op="add", position=[0.1, 0.1], requirement=[1] * inst.d, duration=1.0)
            client.send(request="c", op="cancel", task=999)
            client.send(request="d", op="cancel", task=0)                       # done long ago
            client.send(request="e", op="add", position=[0.3, 0.3], requirement=[1] * inst.d, duration=1.0,
                        run="another-mission")
            client.raw(b'{"schema": "hetuav.task_request/1", "run": "serve-test", "request": "f", "op": "add"}')
        elif world.idle and len(sent) == 1 and world.sim.inst.p == inst.p + 1:
            sent.append(world.sim.t)
            world.stop()

    drive(world, uavs, spin(bus, world), on_round=on_round, max_wall=120)
    sched = world.schedule
    assert world.outcome == "success" and validate_schedule(inst, sched) == []
    # the second "a" is answered at once; the task's states follow as they happen
    assert client.answers("a") == [("accepted", inst.p, ""), ("open", inst.p, ""), ("rejected", -1, "duplicate"),
                                   ("running", inst.p, ""), ("done", inst.p, "")]
    assert client.answers("b") == [("rejected", -1, "uncoverable")]
    assert client.answers("c") == [("rejected", -1, "unknown_task")]
    assert client.answers("d") == [("rejected", -1, "not_cancellable")]
    assert client.answers("e") == [("rejected", -1, "foreign_run")]
    assert client.answers("f") == [("rejected", -1, "out_of_range")]
    assert [r["request"] for r in sched.requested] == ["a"] and sched.requested[0]["t"] == sent[0]
    # the same mission in the core, with the request applied at the same time, gives the same schedule
    sim = Simulator(inst, CFG, seed=0)
    g = get_planner("greedy")
    g.reset(inst, 0)
    while not sim.done:
        sim.act(g.decide(sim.view()))
    sim.add_task(Task((0.5, 0.5), (1,) + (0,) * (inst.d - 1), 1.0), request="a")
    while not sim.done:
        sim.act(g.decide(sim.view()))
    assert sched.metrics["makespan"] == sim.schedule().metrics["makespan"]
    periods = world.service_summary()["busy_periods"]
    assert len(periods) == 2 and periods[1]["start"] == sent[0]
    req = world.service_summary()["requests"][0]
    assert req["state"] == "done" and req["request_to_done"] > 0
    phases = {f.phase for f in client.fleet}
    assert {"running", "idle", "done"} <= phases and all(len(f.uavs) == inst.n for f in client.fleet)
    # the UAVs learnt the new task: their instances grew
    assert all(a.inst.p == inst.p + 1 for a in uavs)


def test_a_request_mid_mission_and_a_cancel():
    inst = load_testset("S1")[1]
    bus, world, uavs = mission(inst)
    client = Client(bus, inst)
    done = []

    def on_round():
        if not done and world.phase == "running" and world.sim.decisions >= 12:
            done.append("add")
            client.send(request="m1", op="add", position=[0.9, 0.9], requirement=[1] * inst.d, duration=2.0)
            client.send(request="m2", op="add", position=[0.1, 0.9], requirement=[1] * inst.d, duration=2.0)
            client.send(request="m3", op="cancel", task=inst.p + 1)
        elif done == ["add"] and world.idle:
            done.append("stop")
            world.stop()

    drive(world, uavs, spin(bus, world), on_round=on_round, max_wall=120)
    sched = world.schedule
    assert validate_schedule(inst, sched) == []
    assert sched.tasks[inst.p].status == "done" and sched.tasks[inst.p + 1].status == "cancelled"
    assert client.answers("m3")[0][0] == "accepted" and ("cancelled", inst.p + 1, "") in client.answers("m2")
    assert len(world.sim.busy_periods) == 1 and world.outcome == "success"


def test_stop_while_busy_cuts_the_mission():
    inst = load_testset("S1")[2]
    bus, world, uavs = mission(inst)

    def on_round():
        if world.phase == "running" and world.sim.decisions >= 5 and not world.finished:
            world.stop()

    drive(world, uavs, spin(bus, world), on_round=on_round, max_wall=60)
    assert world.outcome == "timeout" and world.schedule.sim["t_limit"] == world.sim.t
    assert validate_schedule(inst, world.schedule) == []


def hostile_requests(inst, n: int, rng: np.random.Generator, accepted: str) -> list[bytes]:
    """``n`` requests that must all be refused: malformed, oversized, foreign, out of range,
    duplicates of an accepted request, cancels of tasks that do not exist or are over,
    requirements no UAV can cover."""
    good = {"schema": "hetuav.task_request/1", "run": RUN, "op": "add", "position": [0.5, 0.5],
            "requirement": [1] + [0] * (inst.d - 1), "duration": 1.0}
    fleet = inst.uav_skills.sum(axis=0)
    out = []
    for i in range(n):
        r = dict(good, request=f"h{i}")
        kind = i % 12
        if kind == 0:
            r["run"] = f"other-{i}"
        elif kind == 1:
            r["position"] = [float(rng.choice([-0.1, 1.5, np.nan, np.inf]))] * inst.dim
        elif kind == 2:
            r["requirement"] = [1] * (inst.d + int(rng.integers(1, 3)))
        elif kind == 3:
            r["requirement"] = [0] * inst.d
        elif kind == 4:
            r["duration"] = float(rng.choice([0.0, -1.0, 1e9]))
        elif kind == 5:
            r["request"] = accepted
        elif kind == 6:
            r = {"schema": "hetuav.task_request/1", "run": RUN, "request": f"h{i}", "op": "cancel",
                 "task": int(rng.integers(inst.p + 1, 50_000))}
        elif kind == 7:
            r = {"schema": "hetuav.task_request/1", "run": RUN, "request": f"h{i}", "op": "cancel", "task": 0}
        elif kind == 8:
            r["requirement"] = (fleet + 1).tolist()
        elif kind == 9:
            r["extra"] = 1
        elif kind == 10:
            r["schema"] = "hetuav.task_request/9"
        if kind == 11:
            data = json.dumps(r).encode()
            cut = int(rng.integers(1, len(data)))
            data = data[:cut] if i % 24 == 11 else data + b" " * (MAX_MESSAGE_BYTES + 1)
        else:
            data = json.dumps(r).encode()
        out.append(data)
    return out


def test_a_retried_request_adds_its_task_once_and_is_told_again():
    """A client that heard no answer sends the same request again (same id, same fields): the
    world adds the task once and repeats, in order, every state it told for the request; the
    id with other fields is a ``duplicate``; a retry of a rejected request gets its rejection."""
    inst = load_testset("S1")[2]
    bus, world, uavs = mission(inst)
    client = Client(bus, inst)
    req = dict(request="r", op="add", position=[0.5, 0.5], requirement=[1] + [0] * (inst.d - 1), duration=1.0)
    bad = dict(request="u", op="add", position=[0.5, 0.5], requirement=(inst.uav_skills.sum(axis=0) + 1).tolist(),
               duration=1.0)
    stage, told = [], []

    def on_round():
        if world.idle and not stage:
            stage.append("sent")
            client.send(**req)
            client.send(**bad)
        elif stage == ["sent"] and world.sim.inst.p == inst.p + 1 and world.idle:  # the task is done
            stage.append("retried")
            told.append([(s.state, s.task, s.t) for s in client.states if s.request == "r"])
            n = len(client.states)
            client.send(**req)
            client.send(**bad)
            client.send(**dict(req, duration=2.0))
            bus.pump()
            told.append([(s.state, s.task, s.t, s.reason.split(":")[0]) for s in client.states[n:]])
            assert world.sim.inst.p == inst.p + 1 and world.idle
            world.stop()

    drive(world, uavs, spin(bus, world), on_round=on_round, max_wall=120)
    first, again = told
    assert [s[0] for s in first] == ["accepted", "open", "running", "done"]
    assert again[:4] == [(*s, "") for s in first]
    assert [(s[0], s[3]) for s in again[4:]] == [("rejected", "uncoverable"), ("rejected", "duplicate")]
    assert [r["request"] for r in world.schedule.requested] == ["r"]
    assert world.service_summary()["requests_rejected"] == {"uncoverable": 1, "duplicate": 1}
    seqs = [s.seq for s in client.states]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # a repeated state is a new message


def test_a_thousand_hostile_requests_change_nothing():
    inst = load_testset("S1")[3]
    bus, world, uavs = mission(inst)
    client = Client(bus, inst)
    rng = np.random.default_rng(7)
    stage = []

    def on_round():
        if world.idle and not stage:
            stage.append("one")
            client.send(request="ok", op="add", position=[0.4, 0.6], requirement=[1] + [0] * (inst.d - 1),
                        duration=1.0)
        elif world.idle and stage == ["one"] and world.sim.inst.p == inst.p + 1:
            stage.append("fuzz")
            before = (world.sim.inst.p, world.sim.decisions, world.sim.t, len(world.sim.events))
            for data in hostile_requests(inst, 1000, rng, accepted="ok"):
                client.raw(data)
            bus.pump()
            after = (world.sim.inst.p, world.sim.decisions, world.sim.t, len(world.sim.events))
            assert after == before and world.idle and not world.finished
            stage.append("stop")
            world.stop()

    drive(world, uavs, spin(bus, world), on_round=on_round, max_wall=120)
    assert stage == ["one", "fuzz", "stop"]
    assert validate_schedule(inst, world.schedule) == [] and len(world.schedule.requested) == 1
    summary = world.service_summary()
    assert summary["requests_accepted"] == 1
    assert sum(summary["requests_rejected"].values()) == 1000
    assert all(a.msgs.rejected.get("foreign_run", 0) == 0 for a in uavs)  # requests never reach the UAVs


def test_a_requested_task_whose_coalition_loses_a_member_reopens():
    """A member killed mid-execution interrupts the requested task (its survivors no longer
    cover it): it is announced ``open`` again, and done later by others. Task k (A+B, 5 long)
    runs from t0+3.54 to t0+8.54; task j (A, far) frees its UAV at t0+5.0, an instant at
    which the world fails a member of k (as when it notices a dead node)."""
    from hetuav_ros.core.model import Instance, UavType

    types = (UavType((1, 0), (0.0, 0.0), 0.2, 3), UavType((0, 1), (1.0, 0.0), 0.2, 2))
    inst = Instance(uav_types=types, tasks=(Task((0.5, 0.1), (1, 0), 1.0),))
    bus, world, uavs = mission(inst)
    client = Client(bus, inst)
    stage = []

    def on_round():
        sim = world.sim
        if world.idle and not stage:
            stage.append("add")
            client.send(request="k", op="add", position=[0.5, 0.5], requirement=[1, 1], duration=5.0)
            client.send(request="j", op="add", position=[0.0, 0.9], requirement=[1, 0], duration=0.5)
        elif stage == ["add"] and sim.inst.p == 3 and sim.task_status[1] == 2:  # k running
            victim = sim.coalition[1][0]
            stage.append(victim)
            bus.kill(f"uav_{victim}")
            world._uav_lost(victim, "killed by the test")
        elif len(stage) == 2 and world.idle:
            stage.append("stop")
            world.stop()

    drive(world, uavs, spin(bus, world, limit=1), on_round=on_round, max_wall=60)  # a look after each message
    assert len(stage) == 3, stage
    states = [a[0] for a in client.answers("k")]
    assert states[:4] == ["accepted", "open", "running", "open"] and states[-2:] == ["running", "done"], states
    sched = world.schedule
    assert validate_schedule(inst, sched) == [] and sched.tasks[1].status == "done"
    assert any(e.kind == "interrupt" and e.task == 1 for e in sched.events)


def test_endpoint_files_are_checked(tmp_path):
    from hetuav_ros.core.errors import InputError
    from hetuav_ros.ros.endpoint import Endpoint

    good = Endpoint(run_id="r1", transport="ros2", n=3, p=4, d=2, dim=2, domain_id=120)
    good.save(tmp_path / "ep.json")
    assert Endpoint.load(tmp_path / "ep.json") == good
    for change, field in (({"transport": "dds"}, "transport"), ({"n": 0}, "n"), ({"domain_id": 999}, "domain_id"),
                          ({"format": "x"}, "format"), ({"dim": 4}, "dim"), ({"run_id": ""}, "run_id")):
        (tmp_path / "bad.json").write_text(json.dumps({**good.to_dict(), **change}))
        with pytest.raises(InputError, match=field):
            Endpoint.load(tmp_path / "bad.json")
    with pytest.raises(InputError, match="no endpoint file"):
        Endpoint.load(tmp_path / "none.json")


@pytest.mark.parametrize("args,message", [
    (["--position", "0.5", "--requirement", "1,0", "--duration", "1"], "--position = [0.5]: expected 2 numbers"),
    (["--position", "0.5,1.5", "--requirement", "1,0", "--duration", "1"], "--position"),
    (["--position", "0.5,0.5", "--requirement", "1,0,1", "--duration", "1"], "--requirement"),
    (["--position", "0.5,0.5", "--requirement", "0,0", "--duration", "1"], "--requirement"),
    (["--position", "0.5,0.5", "--requirement", "1,x", "--duration", "1"], "--requirement = '1,x'"),
    (["--position", "0.5,0.5", "--requirement", "1,0", "--duration", "-2"], "--duration"),
])
def test_the_cli_refuses_malformed_tasks_without_sending(tmp_path, capsys, args, message):
    """Refused before any transport is opened: an endpoint whose swarm does not exist is enough."""
    from hetuav_ros.cli.main import main
    from hetuav_ros.ros.endpoint import Endpoint

    Endpoint(run_id="r1", transport="ros2", n=3, p=4, d=2, dim=2, domain_id=120).save(tmp_path / "ep.json")
    assert main(["task", "add", *args, "--endpoint", str(tmp_path / "ep.json")]) == 2
    assert message in capsys.readouterr().err
