"""The swarm's agents (world simulator, UAVs) over the in-memory bus: no ROS needed.

Correctness: in lockstep the decentralised mission reproduces the in-process simulator's
schedule exactly, every UAV's view (built from messages only) equals the simulator's view
at every decision, CCT deadlines agree; robustness: bad messages change nothing; a UAV
that dies is failed and the survivors complete the mission.
"""

from __future__ import annotations

import json
import logging
import random
import time

import numpy as np
import pytest

from hetuav_ros.core.config import Perturbation, SimConfig
from hetuav_ros.core.generator import generate_scenario
from hetuav_ros.ros.messages import Codec, UavBroadcast
from hetuav_ros.core.validate import validate_schedule
from hetuav_ros.core.view import UAV_STATE_NAMES
from hetuav_ros.planners import get_planner, run_episode
from hetuav_ros.planners.base import OnlinePlanner
from hetuav_ros.planners.spec import PlannerSpec, format_spec
from hetuav_ros.ros.in_process import run_mission
from hetuav_ros.transport.base import TOPIC_BROADCAST, TOPIC_WORLD, InProcessBus

PERTURBED = Perturbation(failure_prob=0.3, param_variation=0.2, dynamic_rate=0.3)


def run_mission_hooked(inst, after_build, **options):
    """``run_mission`` with ``after_build(world, uavs, bus)`` called once the agents exist
    (before any message moves): to reach into the world or the bus from a test."""
    from hetuav_ros.ros import in_process

    bus = options.pop("bus", None) or InProcessBus()
    real_build = in_process.build_agents

    def build(*a, **kw):
        world, uavs = real_build(*a, **kw)
        after_build(world, uavs, bus)
        return world, uavs

    in_process.build_agents = build
    try:
        return run_mission(inst, bus=bus, **options)
    finally:
        in_process.build_agents = real_build


def without_planner(schedule) -> dict:
    d = schedule.to_dict()
    d.pop("planner")
    return d


@pytest.mark.parametrize("scenario,seed,pert,cfg", [
    ("S1", 0, Perturbation(), SimConfig()),
    ("S1", 1, PERTURBED, SimConfig()),
    ("S2", 0, Perturbation(), SimConfig()),
    ("S2", 2, PERTURBED, SimConfig()),
    ("S3", 1, PERTURBED, SimConfig()),
    ("S1", 3, Perturbation(), SimConfig(cct=False)),
])
def test_lockstep_reproduces_the_in_process_schedule(scenario, seed, pert, cfg):
    inst = generate_scenario(scenario, seed)
    ref = run_episode(inst, get_planner("greedy"), seed=seed, perturbation=pert, config=cfg)
    res = run_mission(inst, planner="greedy", seed=seed, perturbation=pert, config=cfg)
    assert res.outcome == "success" or res.outcome == ("deadlock" if ref.outcome["deadlock"] else "timeout")
    assert without_planner(res.schedule) == without_planner(ref)
    assert validate_schedule(inst, res.schedule) == []
    st = res.world.stats
    assert st.cct_mismatch == 0 and st.rollbacks_unexpected == 0 and st.rollbacks_missing == 0
    assert st.rollbacks_heard == ref.outcome["rollbacks"]
    assert st.rejected_decisions == 0
    assert sum(u.barrier_timeouts for u in res.uavs) == 0
    assert res.world.msgs.rejected == {} and all(u.msgs.rejected == {} for u in res.uavs)
    for u in res.uavs:  # each UAV timed each of its own decisions (one sample per decision)
        timing = u.timing.samples
        assert len(timing["decide_wall"]) == len(timing["free_to_decided"]) == u.decisions
        assert all(0 <= cpu <= wall + 1e-3 for cpu, wall in zip(timing["view_cpu"], timing["view_wall"]))
        assert u.stats()["mission_cpu_s"] >= 0


def test_the_uavs_decision_times_reach_the_launcher_pooled_over_every_decision(tmp_path):
    """Each UAV writes its per-decision timing samples (``UavRole.write_stats``); the launcher
    reads this run's files only (``Swarm.read_uav_stats``) and pools them, per decision, into
    metrics.json's ``decision_timing_ms`` (view + decide, wall and CPU: median, p95, max)."""
    import types

    from hetuav_ros.ros.launch import Swarm
    from hetuav_ros.ros.roles import UavRole
    from hetuav_ros.ros.uav_agent import fleet_decision_timing

    inst = generate_scenario("S1", 0)
    res = run_mission(inst, planner="greedy", seed=0)
    swarm = Swarm(tmp_path, tmp_path / "instance.json", inst.n, run_id="r1", domain_id=150)
    swarm.logs.mkdir(parents=True)
    for a in res.uavs[1:]:  # uav_0 "was killed": no file
        UavRole.write_stats(types.SimpleNamespace(agent=a, run_id="r1", log=logging.getLogger("t")),
                            str(swarm.stats_path(a.uav)))
    other = json.loads(swarm.stats_path(1).read_text())
    swarm.stats_path(0).write_text(json.dumps({**other, "uav": 0, "run_id": "an-older-run"}))
    found = swarm.read_uav_stats()
    assert sorted(found) == list(range(1, inst.n)) and found[2]["stats"]["decisions"] == res.uavs[2].decisions
    timing = fleet_decision_timing({f"uav_{u}": d["samples_s"] for u, d in found.items()},
                                   [f"uav_{u}" for u in range(inst.n)])
    assert timing["uavs_missing"] == ["uav_0"] and timing["uavs_reporting"] == inst.n - 1
    wall = [v + d for a in res.uavs[1:] for v, d in zip(a.timing.samples["view_wall"], a.timing.samples["decide_wall"])]
    cpu = [v + d for a in res.uavs[1:] for v, d in zip(a.timing.samples["view_cpu"], a.timing.samples["decide_cpu"])]
    assert timing["decisions"] == len(wall) == sum(a.decisions for a in res.uavs[1:]) > 0
    for key, xs in (("wall", wall), ("cpu", cpu)):
        assert timing[key] == {"median": round(1e3 * float(np.median(xs)), 3),
                               "p95": round(1e3 * float(np.percentile(xs, 95)), 3), "max": round(1e3 * max(xs), 3)}
    assert set(res.uavs[0].stats()["timing_ms"]["decide_wall"]) == {"median", "p95", "max"}
    assert fleet_decision_timing({}, ["uav_0"])["wall"] is None


def test_uavs_hear_only_the_world_states_that_concern_them():
    """Addressed world states: on S4 each UAV receives a small part of what the world
    publishes, and the mission is still exactly the in-process simulator's."""
    inst = generate_scenario("S4", 0)
    ref = run_episode(inst, get_planner("greedy"), seed=0)
    res = run_mission(inst, planner="greedy", seed=0)
    assert without_planner(res.schedule) == without_planner(ref)
    heard = [u.msgs.accepted.get("world", 0) for u in res.uavs]
    assert max(heard) < res.world.seq / 4, (max(heard), res.world.seq)
    assert min(heard) >= 2  # at least the first state and the final one


class ViewChecker(OnlinePlanner):
    """Greedy, but first checks the view from messages against the simulator's ground truth."""

    name = "greedy"

    def __init__(self, sims: list, checked: list):
        self.inner, self.sims, self.checked = get_planner("greedy"), sims, checked

    def decide(self, view):
        truth = self.sims[0].view(view.uav)
        for f in ("mask", "uav_pos", "uav_state", "uav_target", "uav_rem_exec", "uav_rem_flight", "uav_waiting",
                  "task_status", "task_remaining", "task_rem_exec"):
            np.testing.assert_array_equal(getattr(view, f), getattr(truth, f), err_msg=f"uav_{view.uav}: {f}")
        assert view.t == truth.t and view.t_hist == truth.t_hist
        self.checked.append(view.uav)
        return self.inner.decide(view)


def test_every_uav_view_equals_the_simulators_view(monkeypatch):
    from hetuav_ros.ros import in_process

    inst = generate_scenario("S2", 1)
    sims, checked = [], []
    real = in_process.planner_from_spec
    monkeypatch.setattr(in_process, "planner_from_spec", lambda spec: ViewChecker(sims, checked) if spec == "check"
                        else real(spec))
    from hetuav_ros.ros import world_agent
    real_sim = world_agent.Simulator

    class Recording(real_sim):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            sims.append(self)

    monkeypatch.setattr(world_agent, "Simulator", Recording)
    res = run_mission(inst, planner="check", seed=1, perturbation=PERTURBED)
    assert res.outcome == "success"
    assert len(checked) == res.schedule.outcome["decisions"] > 50


def test_free_running_completes_close_to_lockstep():
    inst = generate_scenario("S1", 0)
    lock = run_mission(inst, planner="greedy", seed=0)
    free = run_mission(inst, planner="greedy", seed=0, mode="free", time_scale=400.0)
    assert free.outcome == "success"
    assert validate_schedule(inst, free.schedule) == []
    m0, m1 = lock.schedule.metrics, free.schedule.metrics
    assert m1["success_rate"] == m0["success_rate"] == 1.0
    assert abs(m1["makespan"] - m0["makespan"]) <= 0.1 * m0["makespan"]
    assert free.world.stats.cct_mismatch == 0


@pytest.mark.parametrize("planner", ["greedy", "lookahead:budget=2,plan_gens=2,replan_gens=2"])
def test_a_dead_uav_is_failed_and_the_survivors_complete_the_mission(planner):
    """A UAV killed mid-mission; with the look-ahead its failure is a re-plan point (the open
    ticket is voided, the survivors not executing decide again on new tickets)."""
    inst = generate_scenario("S2", 0)
    bus = InProcessBus()
    state = {"killed": False}

    def kill_when_due():
        world = res_world[0]
        if not state["killed"] and world.sim.t >= 5.0:
            bus.kill("uav_3")
            state["killed"] = True

    res_world = []
    res = run_mission_hooked(inst, lambda w, u, b: res_world.append(w), bus=bus, planner=planner, seed=0,
                             on_round=kill_when_due)
    assert state["killed"]
    assert res.world.sim.replan_points == (0 if planner == "greedy" else 1)
    sched = res.schedule
    assert res.outcome == "success"
    assert validate_schedule(inst, sched) == []
    assert sched.uavs[3].segments[-1].kind == "failed"
    assert any(e.kind == "failure" and e.uav == 3 for e in sched.events)
    assert 3 in res.world.stats.failures_noticed
    statuses = {t.status for t in sched.tasks}
    assert "open" not in statuses


# ---------------------------------------------------------------------------------- fuzzing
def bad_messages(rng: random.Random, topic: str, payload: bytes, codec: Codec, old: list[bytes]) -> list[bytes]:
    """Messages that must all be refused, made from a real one: every kind of fault."""
    obj = json.loads(payload)
    out = []
    k = rng.randrange(9)
    if k == 0:
        out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80))))  # noise
    elif k == 1:
        out.append(payload[: rng.randrange(1, len(payload) - 1)])  # truncated
    elif k == 2:
        out.append(json.dumps({**obj, "schema": obj["schema"][:-1] + "9"}).encode())  # unknown version
    elif k == 3:
        out.append(json.dumps({**obj, "run": "another-mission"}).encode())  # foreign run
    elif k == 4 and topic == TOPIC_BROADCAST:
        out.append(json.dumps({**obj, "uav": 10_000}).encode())  # unknown UAV id
    elif k == 5 and topic == TOPIC_BROADCAST:
        out.append(json.dumps({**obj, "target": 999, "kind": "prelock"}).encode())  # out of range
    elif k == 5:
        out.append(json.dumps({**obj, "uav_state": obj.get("uav_state", [])[:-1] or [9]}).encode())
    elif k == 6:
        out.append(payload)  # duplicate
    elif k == 7 and old:
        out.append(rng.choice(old))  # replayed: older than what its sender sent since
    else:
        out.append(json.dumps({**obj, "seq": "7"}).encode())  # wrong type
    return out


def test_fuzz_1000s_of_bad_messages_change_nothing():
    inst = generate_scenario("S1", 4)
    ref = run_episode(inst, get_planner("greedy"), seed=4)
    bus = InProcessBus()
    rng = random.Random(7)
    codec = Codec("in-process", inst.n, inst.p, inst.d, inst.dim)
    sent = {"bad": 0}
    old: dict[str, list[bytes]] = {TOPIC_BROADCAST: [], TOPIC_WORLD: []}

    def intercept(topic: str, payload: bytes) -> list[bytes]:
        out = [payload]
        if topic not in old:
            return out  # the service topics: tests/test_serve.py has their hostile requests
        for _ in range(rng.randrange(4, 20)):
            bad = bad_messages(rng, topic, payload, codec, old[topic])
            sent["bad"] += len(bad)
            out += bad
        old[topic].append(payload)
        return out

    bus.intercept = intercept
    logging.getLogger("hetuav").setLevel(logging.ERROR)
    try:
        res = run_mission(inst, bus=bus, planner="greedy", seed=4)
    finally:
        logging.getLogger("hetuav").setLevel(logging.NOTSET)
    assert sent["bad"] >= 1000
    assert without_planner(res.schedule) == without_planner(ref)
    refused = sum(res.world.msgs.rejected.values()) + sum(sum(u.msgs.rejected.values()) for u in res.uavs)
    assert refused >= sent["bad"]  # every bad copy was refused by everyone who received it
    reasons = set(res.world.msgs.rejected) | {r for u in res.uavs for r in u.msgs.rejected}
    assert {"malformed", "unknown_version", "foreign_run", "duplicate", "reordered", "unknown_uav"} <= reasons


def test_a_world_state_addressed_past_ints_conversion_limit_is_refused_and_the_mission_goes_on():
    """A world state whose ``to`` holds a digit run int() refuses (> 4300 digits) once crashed
    the UAV agent (ValueError); now each copy is a counted refusal and nothing else changes."""
    inst = generate_scenario("S1", 4)
    ref = run_episode(inst, get_planner("greedy"), seed=4)
    bus = InProcessBus()
    sent = {"bad": 0}

    def intercept(topic: str, payload: bytes) -> list[bytes]:
        if topic != TOPIC_WORLD:
            return [payload]
        obj = json.loads(payload)
        obj["to"] = "|0|1|2|3|" + "7" * 5000 + "|"  # delivered to UAVs 0..3 by the content filter
        sent["bad"] += 1
        return [json.dumps(obj, separators=(",", ":")).encode(), payload]

    bus.intercept = intercept
    res = run_mission(inst, bus=bus, planner="greedy", seed=4)
    assert res.outcome == "success"
    assert without_planner(res.schedule) == without_planner(ref)
    assert sent["bad"] > 10
    assert all(res.uavs[u].msgs.rejected.get("unknown_uav", 0) >= 1 for u in range(4))


def test_world_state_names_no_intentions():
    """The world publishes what sensors see; pre-locks and targets come only from UAVs."""
    from hetuav_ros.ros.messages import WorldState
    assert not {"uav_target", "task_remaining", "prelock", "supply"} & set(WorldState.__struct_fields__)
    assert "remaining" in UavBroadcast.__struct_fields__ and "target" in UavBroadcast.__struct_fields__
    assert len(UAV_STATE_NAMES) == 5


def test_a_uav_that_never_comes_up_is_failed_at_start_after_the_discovery_timeout():
    inst = generate_scenario("S1", 0)
    bus = InProcessBus()
    res = run_mission_hooked(inst, lambda w, u, b: b.kill("uav_4"),  # dead before it said hello
                             bus=bus, planner="greedy", seed=0, discovery_timeout=1.5)
    assert res.outcome == "success"
    assert res.world.stats.not_discovered == [4]
    sched = res.schedule
    assert validate_schedule(inst, sched) == []
    assert [s.kind for s in sched.uavs[4].segments] == ["failed"] and sched.uavs[4].segments[0].start == 0.0


@pytest.mark.parametrize("comes_back", [True, False])
def test_a_liveliness_lapse_during_discovery_does_not_hold_the_start(comes_back, monkeypatch):
    """uav_2's liveliness lapses in discovery and it keeps saying hello: the mission starts
    (it is up by its hellos). The world then stalls 0.3 s, longer than the 0.1 s grace given
    here and than what the hellos vouch for (HELLO_FRESH_S, shortened here to 0.2 s). A loss
    that began before the mission is not a death: whether the liveliness comes back after
    that or never, the UAV answers, is not failed, and the mission is run_episode's."""
    from hetuav_ros.ros import world_discovery

    inst = generate_scenario("S1", 0)
    ref = run_episode(inst, get_planner("greedy"), seed=0)
    seen = {"lapsed": False, "stalled": False, "restored": False}
    holder = {}
    monkeypatch.setattr(world_discovery, "HELLO_FRESH_S", 0.2)

    def on_round():
        w = holder["world"]
        if w.phase == "discovery" and w.alive[2] and not seen["lapsed"]:
            w.on_alive("uav_2", False)
            seen["lapsed"] = True
        elif w.phase == "running" and not seen["stalled"]:
            time.sleep(0.3)  # the world ticks again 0.3 s into the mission (a mission here takes ~0.04 s)
            seen["stalled"] = True
        elif w.phase == "running" and comes_back and not seen["restored"]:
            w.on_alive("uav_2", True)
            seen["restored"] = True

    res = run_mission_hooked(inst, lambda w, u, b: holder.update(world=w), planner="greedy", seed=0,
                             on_round=on_round, discovery_timeout=30.0, death_grace=0.1)
    st = res.world.stats
    assert seen["lapsed"] and res.outcome == "success"
    assert st.not_discovered == [] and st.discovery_s < 5.0
    assert not st.failures_noticed, st.failures_noticed
    assert without_planner(res.schedule) == without_planner(ref)
    assert st.liveliness_lapsed == [2] and (2 in res.world.awaited) is not comes_back


def test_a_uav_dead_before_the_start_with_fresh_hellos_is_failed_at_t0_by_its_silence():
    """uav_2 dies in discovery just after a hello: the mission starts by its fresh hellos, its
    liveliness (lost before the start) does not fail it, its silence does: its t = 0 ticket
    times out and it is failed at t = 0 as unresponsive; the mission completes."""
    inst = generate_scenario("S1", 0)
    seen = {"killed": False}

    def kill_at_start(world, uavs, bus):
        start = world._start

        def killed_first(now, missing=()):  # the mesh is complete: uav_2 dies just before the start
            bus.kill("uav_2")
            world.on_alive("uav_2", False)  # what the bus tells the world next: lost before the start
            seen["killed"] = True
            start(now, missing)

        world._start = killed_first

    res = run_mission_hooked(inst, kill_at_start, planner="greedy", seed=0, discovery_timeout=30.0,
                             decision_timeout=0.5)
    st = res.world.stats
    assert seen["killed"] and res.outcome == "success" and st.not_discovered == []
    assert st.liveliness_lapsed == [2] and st.unresponsive == [2] and st.failures_noticed[2]["t"] == 0.0
    assert validate_schedule(inst, res.schedule) == []
    assert res.schedule.uavs[2].segments[-1].kind == "failed"


def test_a_uav_whose_liveliness_is_never_seen_is_started_by_its_hellos():
    """Fast DDS now and then never reports one UAV's liveliness to the world (seen at 9 and
    at 50 UAVs): the mission starts by its hellos, the UAV flies, and it is listed."""
    inst = generate_scenario("S1", 0)
    ref = run_episode(inst, get_planner("greedy"), seed=0)
    res = run_mission_hooked(inst, lambda w, u, b: b._watchers["uav_3"].clear(),  # never told of uav_3's liveliness
                             planner="greedy", seed=0, discovery_timeout=30.0)
    st = res.world.stats
    assert res.outcome == "success" and st.not_discovered == [] and st.discovery_s < 5.0
    assert st.liveliness_unseen == [3] and not st.failures_noticed
    assert without_planner(res.schedule) == without_planner(ref)


def test_lockstep_with_the_policy_planner_reproduces_the_simulator(tmp_path):
    """Each UAV agent holds its own policy planner (its own LSTM state and observation window)."""
    from conftest import write_random_policy

    path = tmp_path / "random.npz"
    write_random_policy(path)
    inst = generate_scenario("S1", 5)
    ref = run_episode(inst, get_planner("policy", path=path), seed=3, perturbation=PERTURBED)
    res = run_mission(inst, planner=format_spec(PlannerSpec("policy", {"path": str(path)})), seed=3,
                      perturbation=PERTURBED)
    assert without_planner(res.schedule) == without_planner(ref)
    assert res.world.stats.cct_mismatch == 0


def test_a_sync_decider_ignores_a_peers_answer_the_world_has_not_applied():
    """Worked by hand: one task needing skill 0 once, two UAVs that both have it, both free
    at t = 0. UAV 1 has broadcast a pre-lock on the task (seq 1) but the world, serving UAV 0
    first, has not applied it (applied = [0, 0]). To the simulator the task still needs
    UAV 0, so base is illegal for it; a view built on everything heard says the task is
    covered and base legal. A decider with sync must see the simulator's view."""
    from hetuav_ros.ros.messages import WorldState
    from hetuav_ros.core.model import Instance, Task, UavType
    from hetuav_ros.core.view import AT_BASE, OPEN
    from hetuav_ros.ros.belief import Belief

    inst = Instance(uav_types=(UavType(skills=(1,), base=(0.0, 0.0), count=2),),
                    tasks=(Task(position=(1.0, 0.0), requirement=(1,), duration=1.0),))
    b = Belief(inst, 0, SimConfig())
    b.sense(WorldState(run="r", seq=1, phase="running", t=0.0, digest="d", uav_pos=[[0.0, 0.0]] * 2,
                       uav_state=[AT_BASE, AT_BASE], uav_rem_exec=[0.0] * 2, uav_rem_flight=[0.0] * 2,
                       uav_waiting=[0.0] * 2, task_status=[OPEN], task_rem_exec=[1.0], task_runs=[0], t_hist=1.0,
                       applied=[0, 0]))
    b.hear(UavBroadcast(run="r", uav=1, seq=1, kind="prelock", t=0.0, target=0, remaining=[0], task_runs=0,
                        ticket=1))
    everything = b.view()
    assert everything.task_remaining[0].tolist() == [0] and everything.mask.tolist() == [True, False]
    applied = b.view(upto=[0, 0])
    assert applied.task_remaining[0].tolist() == [1] and applied.mask.tolist() == [False, True]
    assert applied.uav_target.tolist() == [-1, -1] and everything.uav_target.tolist() == [-1, 0]
    once_applied = b.view(upto=[0, 1])  # the world applied it: now both agree
    assert once_applied.mask.tolist() == everything.mask.tolist()


def test_free_mode_on_a_crowded_instant_does_not_livelock():
    """S4 test-set instance 6, policy planner, free mode: before the fix above, UAV 43 chose
    base again and again (547 refusals) on a view that counted an unapplied peer's pre-lock,
    and the UAV queued behind it was failed as unresponsive after 10 s."""
    from hetuav_ros.core.testsets import load_testset

    inst = load_testset("S4", 7)[6]
    res = run_mission(inst, planner="policy", seed=0, mode="free", time_scale=1000.0, max_wall=120)
    assert res.outcome == "success" and res.world.stats.unresponsive == []
    assert res.world.stats.rejected_decisions < 100
    assert validate_schedule(inst, res.schedule) == []


def test_the_world_repeats_the_end_until_every_live_uav_left_and_waits_for_acks_only_of_those_still_there(
        monkeypatch, caplog):
    """A UAV's departure is its receipt of the end: the world repeats the final state until
    every live UAV left (a killed one is not alive and is not waited for), and only if one is
    still there at ``END_WAIT_S`` does it wait for the transport's acknowledgements."""
    from types import SimpleNamespace

    from hetuav_ros.ros import roles

    spins, announced, flushed = [0], [], []
    leaves_at = {0: 3, 1: 7}  # uav -> the spin it leaves after; uav 2 is dead (not alive)
    agent = SimpleNamespace(alive=np.array([True, True, False]), announce_end=lambda: announced.append(spins[0]))

    def spin_once(timeout):
        spins[0] += 1
        for u, k in leaves_at.items():
            if spins[0] >= k:
                agent.alive[u] = False

    role = SimpleNamespace(agent=agent, log=logging.getLogger("test.world"),
                           transport=SimpleNamespace(flush=lambda topic, timeout: flushed.append(topic) or True))
    monkeypatch.setattr(roles, "END_REPEAT_S", 0.0)
    roles.WorldRole.wait_for_departures(role, spin_once)
    assert spins[0] == 7 and announced == list(range(7)) and flushed == []

    leaves_at.clear()
    agent.alive[:] = [False, True, False]  # uav_1 never leaves
    monkeypatch.setattr(roles, "END_WAIT_S", 0.05)
    with caplog.at_level(logging.WARNING, logger="test.world"):
        roles.WorldRole.wait_for_departures(role, spin_once)
    assert flushed == [TOPIC_WORLD] and "uav_1" in caplog.text
