"""The rollout teacher (policy improvement by look-ahead) and the simulator fork it relies on."""

from __future__ import annotations

import numpy as np
import pytest

from hetuav_ros.core.config import SimConfig
from hetuav_ros.core.errors import InputError
from hetuav_ros.core.generator import generate_scenario
from hetuav_ros.core.observation import ObservationBuilder
from hetuav_ros.core.simulator import Simulator
from hetuav_ros.planners import get_planner, run_episode
from hetuav_ros.training.improve import (RolloutTeacher, greedy_finish, greedy_step, rollout_teacher,
                                       rollout_episode)
from hetuav_ros.policy.numpy_policy import load_policy

def small(seed: int, scenario: str = "S1"):
    """A scenario's types and skills with 8 tasks: every play-out is short (a random network
    wanders, and the teacher plays out up to k missions per decision)."""
    return generate_scenario(scenario, seed, p=8)


@pytest.fixture(scope="module")
def net_file(policy_file):
    """The conftest's random policy, as a NumpyPolicy and as the file the ``policy`` planner loads."""
    return load_policy(policy_file), policy_file


def test_fork_is_independent_and_replays_identically():
    inst = generate_scenario("S1", 4)
    sim = Simulator(inst, SimConfig(), seed=4)
    greedy = get_planner("greedy")
    greedy.reset(inst, 4)
    for _ in range(5):
        sim.act(greedy.decide(sim.view()))
    before = (sim.t, sim.deciding, sim.decisions, sim.task_status.copy(), sim.target.copy())
    fork = sim.fork()
    assert fork.inst is sim.inst
    actions = []
    while not fork.done:
        actions.append(greedy.decide(fork.view()))
        fork.act(actions[-1])
    # the original did not move
    assert (sim.t, sim.deciding, sim.decisions) == before[:3]
    assert np.array_equal(sim.task_status, before[3]) and np.array_equal(sim.target, before[4])
    # and replaying the same actions on it gives the fork's schedule exactly
    for a in actions:
        sim.act(a)
    assert sim.schedule().metrics == fork.schedule().metrics


@pytest.mark.parametrize("scenario,seed", [("S1", 1), ("S1", 2), ("S2", 3)])
def test_greedy_finish_is_greedy_inference(net_file, scenario, seed):
    """The teacher's play-outs are exactly what the ``policy`` planner does (same frames, states)."""
    net, path = net_file
    inst = generate_scenario(scenario, seed)
    ref = run_episode(inst, get_planner("policy", path=path), seed=seed).metrics
    builders = [ObservationBuilder(inst, net.cfg.window, net.cfg.time_scale) for _ in range(inst.n)]
    h, c = net.initial_state(inst.n)
    got = greedy_finish(Simulator(inst, SimConfig(), seed=seed), builders, h, c, net)
    assert got["makespan"] == ref["makespan"] and got["decisions"] == ref["decisions"]


@pytest.mark.parametrize("seed", range(6))
def test_following_the_teacher_is_never_worse_than_greedy(net_file, seed):
    """Cost improvement property of the rollout algorithm: the greedy action is always a candidate
    and its play-out is greedy inference from there, so the return can only improve."""
    net, path = net_file
    inst = small(100 + seed, ("S1", "S2")[seed % 2])
    greedy = run_episode(inst, get_planner("policy", path=path), seed=seed).metrics
    got, stats = rollout_episode(inst, net, seed, RolloutTeacher(k=3))
    assert got["reward"] >= greedy["reward"] - 1e-9
    assert got["success_rate"] == 1.0
    assert stats["rollouts"] > 0 and stats["decisions"] == got["decisions"]


def test_the_teacher_finds_better_missions_than_greedy_somewhere(net_file):
    """Not vacuous: over a few episodes, looking ahead changes some labels and improves some returns."""
    net, path = net_file
    gains, changed = [], 0
    for seed in range(4):
        inst = small(200 + seed)
        greedy = run_episode(inst, get_planner("policy", path=path), seed=seed).metrics["reward"]
        got, stats = rollout_episode(inst, net, seed, RolloutTeacher(k=3))
        gains.append(got["reward"] - greedy)
        changed += stats["changed"]
    assert changed > 0 and max(gains) > 0


def test_k1_is_greedy_inference(net_file):
    net, path = net_file
    inst = small(7)
    greedy = run_episode(inst, get_planner("policy", path=path), seed=7).metrics
    got, stats = rollout_episode(inst, net, 7, RolloutTeacher(k=1))
    assert got["makespan"] == greedy["makespan"] and stats["rollouts"] == 0 and stats["changed"] == 0


def test_candidates_are_the_most_probable_legal_actions():
    t = RolloutTeacher(k=3, min_prob=0.1)
    logits = np.array([5.0, 4.0, 9.0, 4.9, 0.0], dtype=np.float32)
    mask = np.array([True, True, False, True, True])
    # legal by probability: 0 (5.0), 3 (4.9), 1 (4.0), 4 (0.0); 9.0 is illegal
    assert t.candidates(logits, mask) == [0, 3, 1]
    assert RolloutTeacher(k=3, min_prob=0.3).candidates(logits, mask) == [0, 3]
    # ties keep the lower index first, as argmax does
    assert RolloutTeacher(k=2).candidates(np.zeros(3, dtype=np.float32), np.ones(3, bool)) == [0, 1]


def test_greedy_step_leaves_the_simulator_alone(net_file):
    net, _ = net_file
    inst = generate_scenario("S1", 9)
    sim = Simulator(inst, SimConfig(), seed=9)
    builders = [ObservationBuilder(inst, net.cfg.window, net.cfg.time_scale) for _ in range(inst.n)]
    h, c = net.initial_state(inst.n)
    u, d = sim.deciding, sim.decisions
    a, logits = greedy_step(sim, builders, h, c, net)
    assert sim.deciding == u and sim.decisions == d and sim.mask(u)[a]
    assert not np.allclose(h[u], 0.0) and np.allclose(np.delete(h, u, 0), 0.0)
    assert logits.shape == (inst.p + 1,) and a == int(np.argmax(logits))


@pytest.mark.parametrize("spec,field,msg", [("rollout:k=0", "k", "k must be"), ("rollout:min_prob=1.5", "min_prob", "min_prob"),
                                            ("rollout:depth=3", "depth", "unknown option of the rollout teacher"),
                                            ("rollout:k=x", "k", "integer"), ("rollout:k=2.5", "k", "integer"),
                                            ("rollout:boost=0.5", "boost", "boost must"),
                                            ("rollout:k=3,k=4", "k", "twice"),
                                            ("rollout:greedy", "planner", "wraps nothing")])
def test_bad_rollout_teacher_specs_name_the_key(spec, field, msg):
    with pytest.raises(InputError, match=msg) as e:
        rollout_teacher(spec)
    assert e.value.field == field and "\n" not in str(e.value)


def test_rollout_teacher_spec():
    assert rollout_teacher("rollout") == RolloutTeacher()
    assert rollout_teacher("rollout:k=5,min_prob=0.02") == RolloutTeacher(5, 0.02)
    assert rollout_teacher("rollout:boost=5").boost == 5.0
    assert rollout_teacher("greedy") is None and rollout_teacher("online:ga:n_gen=10") is None
