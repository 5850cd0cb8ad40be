"""The ``policy`` planner: strategies, per-UAV state, missions that validate, the shipped policy."""

from __future__ import annotations

import numpy as np
import pytest

from hetuav_ros.core.errors import InputError
from hetuav_ros.core.generator import generate_scenario
from hetuav_ros.core.observation import ObservationBuilder
from hetuav_ros.core.simulator import Simulator
from hetuav_ros.core.validate import validate_schedule
from hetuav_ros.core.view import FLYING
from hetuav_ros.planners import get_planner, run_episode
from hetuav_ros.planners.policy import DEFAULT_POLICY, post_decision_view

@pytest.mark.parametrize("strategy,kw", [("greedy", {}), ("sample", {"n_samples": 1}), ("sample", {"n_samples": 5}),
                                         ("boltzmann", {"temperature": 0.5})])
@pytest.mark.parametrize("scenario", ["S1", "S2"])
def test_mission_completes_and_validates(policy_file, strategy, kw, scenario):
    inst = generate_scenario(scenario, 5)
    sched = run_episode(inst, get_planner("policy", path=policy_file, strategy=strategy, **kw), seed=3)
    assert validate_schedule(inst, sched) == []
    assert sched.planner["name"] == "policy" and sched.planner["settings"]["strategy"] == strategy
    assert not sched.outcome["deadlock"]


def test_greedy_is_deterministic_and_sampling_is_seeded(policy_file):
    inst = generate_scenario("S1", 8)
    runs = [run_episode(inst, get_planner("policy", path=policy_file), seed=s).metrics["makespan"] for s in (0, 0)]
    assert runs[0] == runs[1]
    a = run_episode(inst, get_planner("policy", path=policy_file, strategy="boltzmann"), seed=4).metrics
    b = run_episode(inst, get_planner("policy", path=policy_file, strategy="boltzmann"), seed=4).metrics
    assert a == b


def test_torch_backend_takes_the_same_decisions(policy_file):
    pytest.importorskip("torch")
    inst = generate_scenario("S1", 2)
    a = run_episode(inst, get_planner("policy", path=policy_file), seed=1)
    b = run_episode(inst, get_planner("policy", path=policy_file, backend="torch"), seed=1)
    assert a.metrics == b.metrics


def test_one_lstm_state_and_builder_per_uav(policy_file):
    inst = generate_scenario("S1", 1)
    pl = get_planner("policy", path=policy_file)
    pl.reset(inst, 0)
    sim = Simulator(inst, seed=0)
    first = sim.deciding
    sim.act(pl.decide(sim.view()))
    moved = np.flatnonzero(np.abs(pl.h).sum(1) > 0)
    assert list(moved) == [first]               # only the deciding UAV's state advanced
    assert pl.builders[first].frames == 1 and all(b.frames == 0 for i, b in enumerate(pl.builders) if i != first)


def test_post_decision_view_applies_the_choice():
    inst = generate_scenario("S2", 0)
    sim = Simulator(inst, seed=0)
    v = sim.view()
    a = int(np.flatnonzero(v.mask)[0])
    nv = post_decision_view(v, a)
    u = v.uav
    assert nv.uav_target[u] == a - 1 and nv.uav_state[u] == FLYING
    np.testing.assert_array_equal(nv.task_remaining[a - 1], np.maximum(v.task_remaining[a - 1] - inst.uav_skills[u], 0))
    assert v.uav_target[u] != a - 1 or v.uav_state[u] == FLYING  # the original view is untouched
    ObservationBuilder(inst).build(nv)  # a valid view


@pytest.mark.parametrize("opts", [{"strategy": "beam"}, {"n_samples": 0}, {"temperature": 0}, {"backend": "jax"},
                                  {"bogus": 1}])
def test_bad_options_are_refused(policy_file, opts):
    with pytest.raises(InputError):
        get_planner("policy", path=policy_file, **opts)


def test_bad_policy_file_is_one_line_error(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04garbage")
    with pytest.raises(InputError) as e:
        get_planner("policy", path=bad)
    assert str(bad) in str(e.value) and "\n" not in str(e.value)


@pytest.mark.skipif(not DEFAULT_POLICY.is_file(), reason="no shipped policy yet")
@pytest.mark.parametrize("scenario", ["S1", "S4"])
def test_shipped_policy_loads_and_completes_a_mission(scenario):
    inst = generate_scenario(scenario, 11)
    sched = run_episode(inst, get_planner("policy"), seed=0)
    assert validate_schedule(inst, sched) == []
    assert sched.metrics["success_rate"] == 1.0


@pytest.mark.skipif(not DEFAULT_POLICY.is_file(), reason="no shipped policy yet")
def test_shipped_policy_is_small_and_has_a_model_card():
    assert DEFAULT_POLICY.stat().st_size < 20 * 2**20
    assert (DEFAULT_POLICY.parent / "README.md").is_file()
    from hetuav_ros.policy.checkpoint import load_checkpoint
    ck = load_checkpoint(DEFAULT_POLICY)
    assert ck.optimizer is None and ck.train is not None   # weights + dims + the config that made them
