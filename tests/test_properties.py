"""Property tests over random instances, planners and perturbations (hypothesis)."""

from __future__ import annotations

import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hetuav_ros.core.config import Perturbation, SimConfig
from hetuav_ros.core.generator import generate
from hetuav_ros.core.metrics import compute_metrics
from hetuav_ros.core.validate import validate_schedule
from hetuav_ros.planners import get_planner, run_episode

sizes = st.tuples(st.integers(1, 4), st.integers(1, 3), st.integers(1, 8), st.integers(2, 4)).filter(
    lambda t: t[1] <= 2 ** t[3] - 1)


@st.composite
def cases(draw):
    per_type, m, p, d = draw(sizes)
    seed = draw(st.integers(0, 10_000))
    inst = generate(per_type * m, m, p, d, seed, r_max=draw(st.sampled_from([1, 2])), dim=draw(st.sampled_from([2, 3])))
    planner = draw(st.sampled_from(["random", "greedy"]))
    pert = Perturbation(
        failure_prob=draw(st.sampled_from([0.0, 0.0, 0.3, 0.7])),
        param_variation=draw(st.sampled_from([0.0, 0.0, 0.2, 0.5, 1.0])),
        dynamic_rate=draw(st.sampled_from([0.0, 0.0, 0.3, 0.6])),
    )
    cct = draw(st.sampled_from([True, True, False]))
    return inst, planner, pert, SimConfig(cct=cct), draw(st.integers(0, 1000))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cases())
def test_every_schedule_validates_and_metrics_agree(case):
    inst, planner, pert, cfg, seed = case
    s = run_episode(inst, get_planner(planner), seed=seed, config=cfg, perturbation=pert)
    assert validate_schedule(inst, s) == []
    assert compute_metrics(inst, s) == s.metrics
    # the online rule never strands an open coverable task with every UAV idle
    if cfg.cct and not s.outcome["timeout"]:
        assert all(t.status in ("done", "failed") for t in s.tasks)
        if pert.failure_prob == 0:
            assert s.metrics["success_rate"] == 1.0
    # JSON round trip keeps everything
    from hetuav_ros.core.schedule import Schedule
    again = Schedule.from_dict(json.loads(s.to_json()))
    assert again.to_dict() == s.to_dict()


@settings(max_examples=40, deadline=None)
@given(cases())
def test_a_seed_reproduces_a_run_exactly(case):
    inst, planner, pert, cfg, seed = case
    a = run_episode(inst, get_planner(planner), seed=seed, config=cfg, perturbation=pert).to_dict()
    b = run_episode(inst, get_planner(planner), seed=seed, config=cfg, perturbation=pert).to_dict()
    for x in (a, b):
        x["planner"].pop("solve_time")
    assert a == b
