"""The PettingZoo AEC environment hetuav_v0: API conformance, seeding, rewards, endings."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, seed_test

from hetuav_ros.core.config import Perturbation, SimConfig
from hetuav_ros.training.env import HetuavEnv
from hetuav_ros.core.errors import InputError
from hetuav_ros.core.generator import generate
from hetuav_ros.core.model import Instance, Task, UavType
from hetuav_ros.core.simulator import Simulator


def small(seed: int) -> Instance:
    return generate(6, 3, 8, 3, seed)


def small3d(seed: int) -> Instance:
    return generate(4, 2, 6, 2, seed, dim=3)


def play(env: HetuavEnv, seed: int | None, policy_seed: int = 0, on_step=None):
    """Random legal actions to the end (dead steps included); returns per-agent returns and
    the trajectory [(agent, action)]."""
    env.reset(seed=seed)
    rng = np.random.default_rng(policy_seed)
    returns = {a: 0.0 for a in env.possible_agents}
    traj = []
    for agent in env.agent_iter():
        obs, _, term, trunc, _ = env.last()
        if term or trunc:
            action = None
        else:
            action = int(rng.choice(np.flatnonzero(obs["action_mask"])))
            traj.append((agent, action, float(env.unwrapped.sim.t)))
        env.step(action)
        for a, r in env.rewards.items():
            returns[a] += r
        if on_step is not None:
            on_step(env)
    return returns, traj


# ---------------------------------------------------------------- PettingZoo tests
@pytest.mark.parametrize("kwargs", [
    dict(instance_fn=small),
    dict(instance_fn=small3d, window=3),
    dict(instance_fn=small, perturbation=Perturbation(failure_prob=0.3, param_variation=0.3, dynamic_rate=0.3)),
    dict(instance_fn=small(7)),
])
def test_api_test(kwargs):
    env = HetuavEnv(**kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # dict observations: the expected "not a NumPy array" notes
        api_test(env, num_cycles=300)


@pytest.mark.parametrize("perturbation", [None, Perturbation(failure_prob=0.3, param_variation=0.3, dynamic_rate=0.3)])
def test_seed_test(perturbation):
    # pettingzoo 1.27: seed_test(env_constructor, num_cycles=500)
    seed_test(lambda: HetuavEnv(small, perturbation=perturbation), num_cycles=300)


# ---------------------------------------------------------------- rewards
@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("penalty", [-0.5, -0.1])
def test_returns_are_minus_T_minus_W_plus_rollback_penalties(seed, penalty):
    env = HetuavEnv(small, rollback_penalty=penalty,
                    perturbation=Perturbation(failure_prob=0.2) if seed % 2 else None)
    returns, traj = play(env, seed, policy_seed=seed)
    sim = env.unwrapped.sim
    assert sim.done and env.agents == []
    m = env.schedule().metrics
    r = -m["makespan"] - m["ability_wastage"]
    assert r == pytest.approx(m["reward"])
    for u, a in enumerate(env.possible_agents):
        assert returns[a] == pytest.approx(r + penalty * int(sim.rollbacks[u])), a
    assert len(traj) == sim.decisions


def test_rollback_penalty_is_paid_when_the_rollback_happens():
    env = HetuavEnv(small, rollback_penalty=-0.5)
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    paid = 0
    decayed = False
    while not env.unwrapped.sim.done:
        penalty = env.rollback_penalty
        before = env.unwrapped.sim.rollbacks.copy()
        obs, *_ = env.last()
        env.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
        sim = env.unwrapped.sim
        if sim.done:
            break
        new = sim.rollbacks - before
        for u, a in enumerate(env.possible_agents):
            assert env.rewards[a] == pytest.approx(penalty * new[u])
        paid += int(new.sum())
        if paid >= 1 and not decayed:
            env.rollback_penalty = -0.1  # a trainer decays it
            decayed = True
        elif decayed and new.any():
            assert penalty == -0.1
    assert paid >= 2


def test_single_instance_and_schedule_and_sim():
    inst = small(3)
    env = HetuavEnv(inst)
    play(env, seed=4)
    assert env.unwrapped.sim.inst is inst
    sched = env.schedule()
    assert sched.metrics["makespan"] > 0
    assert env.possible_agents == [f"uav_{u}" for u in range(inst.n)]
    with pytest.raises(RuntimeError):
        env.reset(seed=0)
        env.schedule()


def test_agent_selection_is_the_deciding_uav_and_spaces():
    env = HetuavEnv(small)
    env.reset(seed=2)
    sim = env.unwrapped.sim
    inst = sim.inst
    a = env.agent_selection
    assert a == f"uav_{sim.deciding}"
    obs = env.observe(a)
    assert env.observation_space(a).contains(obs)
    assert env.observation_space(a) is env.observation_space(a)
    assert env.action_space(a).n == inst.p + 1
    assert obs["action_mask"].dtype == np.int8
    np.testing.assert_array_equal(obs["action_mask"], sim.view().mask.astype(np.int8))
    np.testing.assert_array_equal(obs["mask"][-1], sim.view().mask)


def test_illegal_action_raises_input_error_and_changes_nothing():
    env = HetuavEnv(small)
    env.reset(seed=0)
    obs, *_ = env.last()
    illegal = np.flatnonzero(obs["action_mask"] == 0)
    assert illegal.size
    agent, decisions = env.agent_selection, env.unwrapped.sim.decisions
    with pytest.raises(InputError):
        env.step(int(illegal[0]))
    with pytest.raises(InputError):
        env.step(env.unwrapped.sim.inst.p + 1)
    assert env.agent_selection == agent and env.unwrapped.sim.decisions == decisions
    env.step(int(np.flatnonzero(obs["action_mask"])[0]))  # still usable


# ---------------------------------------------------------------- endings
def test_timeout_truncates():
    env = HetuavEnv(small, sim_config=SimConfig(t_limit=3.0))
    ends = []

    def on_step(e):
        if e.agents and (e.truncations[e.agents[0]] or e.terminations[e.agents[0]]) and not ends:
            ends.append((dict(e.terminations), dict(e.truncations)))

    returns, _ = play(env, seed=0, on_step=on_step)
    term, trunc = ends[0]
    assert all(trunc.values()) and not any(term.values())
    m = env.schedule().metrics
    assert m["timeout"] and m["makespan"] == 3.0
    sim = env.unwrapped.sim
    for u, a in enumerate(env.possible_agents):
        assert returns[a] == pytest.approx(-3.0 - m["ability_wastage"] - 0.5 * int(sim.rollbacks[u]))


def deadlock_instance() -> Instance:
    """Two single-skill UAVs, two tasks each needing both: one UAV at each task = deadlock without CCT."""
    return Instance(
        uav_types=(UavType(skills=(1, 0), base=(0.0, 0.0)), UavType(skills=(0, 1), base=(1.0, 0.0))),
        tasks=(Task(position=(0.2, 0.5), requirement=(1, 1), duration=1.0),
               Task(position=(0.8, 0.5), requirement=(1, 1), duration=1.0)),
    )


def test_deadlock_terminates():
    env = HetuavEnv(deadlock_instance(), sim_config=SimConfig(cct=False))
    env.reset(seed=0)
    env.step(1)  # first decider: task 0
    env.step(2)  # second decider: task 1
    assert env.unwrapped.sim.done and env.unwrapped.sim.deadlock
    assert all(env.terminations.values()) and not any(env.truncations.values())
    m = env.schedule().metrics
    for a in env.possible_agents:
        assert env.rewards[a] == pytest.approx(-m["makespan"] - m["ability_wastage"])
        assert env.infos[a]["deadlock"] is True
    # dead-step protocol: each agent steps None once, then no agents remain
    visited = []
    for agent in env.agent_iter():
        obs, cum, term, trunc, info = env.last()
        assert term and cum == pytest.approx(-m["makespan"] - m["ability_wastage"])
        with pytest.raises(ValueError):
            env.step(0)
        visited.append(agent)
        env.step(None)
    assert sorted(visited) == sorted(env.possible_agents) and env.agents == []


# ---------------------------------------------------------------- seeding
def test_same_seed_same_trajectory():
    a = HetuavEnv(small, perturbation=Perturbation(failure_prob=0.2, param_variation=0.2, dynamic_rate=0.2))
    b = HetuavEnv(small, perturbation=Perturbation(failure_prob=0.2, param_variation=0.2, dynamic_rate=0.2))
    obs_a, obs_b = [], []
    ra, ta = play(a, seed=9, policy_seed=1, on_step=lambda e: obs_a.append(_obs_of(e)))
    rb, tb = play(b, seed=9, policy_seed=1, on_step=lambda e: obs_b.append(_obs_of(e)))
    assert ta == tb and ra == rb
    assert len(obs_a) == len(obs_b)
    for x, y in zip(obs_a, obs_b):
        assert (x is None) == (y is None)
        if x is not None:
            for k in x:
                np.testing.assert_array_equal(x[k], y[k])
    # a different seed gives another episode
    _, tc = play(a, seed=10, policy_seed=1)
    assert tc != ta
    # the env seeds itself: reset() after reset(seed) is reproducible too
    a.reset(seed=5)
    a.reset()
    s1 = a.episode_seed
    b.reset(seed=5)
    b.reset()
    assert b.episode_seed == s1


def _obs_of(env):
    if not env.agents or env.terminations.get(env.agent_selection) or env.truncations.get(env.agent_selection):
        return None
    return env.observe(env.agent_selection)


def test_episode_seed_goes_to_instance_fn_and_simulator():
    seen = []

    def fn(seed):
        seen.append(seed)
        return small(seed)

    env = HetuavEnv(fn)
    env.reset(seed=123)
    assert seen[-1] == 123 and env.unwrapped.sim.seed == 123
    assert env.unwrapped.sim.inst == small(123)


def test_instances_of_other_sizes_are_refused():
    def fn(seed):
        return small(seed) if seed == 0 else generate(6, 3, 9, 3, seed)

    env = HetuavEnv(fn)
    env.reset(seed=0)
    with pytest.raises(InputError, match=r"\(n, p, d, dim\)"):
        env.reset(seed=1)
    with pytest.raises(InputError):
        HetuavEnv(lambda seed: "not an instance")


def test_env_matches_plain_simulator_run():
    """The env is a thin layer: the same actions give the same schedule as the simulator alone."""
    env = HetuavEnv(small)
    _, traj = play(env, seed=6, policy_seed=6)
    sim = Simulator(small(6), seed=6)
    for agent, action, t in traj:
        assert f"uav_{sim.deciding}" == agent and sim.t == t
        sim.act(action)
    assert sim.done
    assert sim.schedule().metrics == env.schedule().metrics
