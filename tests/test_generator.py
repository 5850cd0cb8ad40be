"""The seeded generator and the fixed test sets."""

from __future__ import annotations

import json
import random
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hetuav_ros.core.errors import InputError
from hetuav_ros.core.generator import GENERATOR_ID, SCENARIOS, ScenarioSpec, generate, generate_scenario
from hetuav_ros.core.instance_io import instance_digest, instance_from_dict, instance_to_dict, instance_to_json
from hetuav_ros.core.model import Instance, coverable
from hetuav_ros.core import testsets as ts  # a module: its testset_* functions are not tests

SCHEMA = jsonschema.Draft202012Validator(
    json.loads((Path(__file__).resolve().parents[1] / "msg_schemas" / "instance.schema.json").read_text())
)


def check_generated(inst: Instance, duration_max: float = 5.0, r_max: int = 1) -> None:
    """What every generated instance satisfies beyond ``model.check_instance``."""
    skills = [t.skills for t in inst.uav_types]
    assert len(set(skills)) == len(skills) and all(sum(s) > 0 for s in skills)
    assert all(set(s) <= {0, 1} for s in skills)
    for t in inst.tasks:
        assert sum(t.requirement) > 0
        assert max(t.requirement) <= r_max
        assert coverable(t.requirement, inst.uav_skills)
        assert 0.0 < t.duration < duration_max
        assert all(0.0 <= x < 1.0 for x in t.position)
    assert all(0.0 <= x < 1.0 for t in inst.uav_types for x in t.base)
    assert SCHEMA.is_valid(instance_to_dict(inst))


# ---- scenarios ----------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_scenario_sizes(name):
    spec = SCENARIOS[name]
    inst = generate_scenario(name, 123)
    assert (inst.n, inst.m, inst.p, inst.d, inst.dim) == (spec.n, spec.m, spec.p, spec.d, 2)
    assert all(t.count == spec.n // spec.m for t in inst.uav_types)
    assert all(t.speed == 0.2 for t in inst.uav_types) and inst.t_limit == 100.0
    assert inst.name == f"{name}-seed123"
    assert inst.meta["scenario"] == name and inst.meta["seed"] == 123 and inst.meta["generator"] == GENERATOR_ID
    check_generated(inst)


def test_scenario_table():
    assert SCENARIOS == {
        "S1": ScenarioSpec(9, 3, 20, 3), "S2": ScenarioSpec(15, 5, 20, 5),
        "S3": ScenarioSpec(25, 5, 20, 5), "S4": ScenarioSpec(50, 5, 50, 5),
        "SP": ScenarioSpec(15, 5, 20, 5, "specialists"),
    }
    with pytest.raises(AttributeError):
        SCENARIOS["S1"].n = 3  # frozen


def test_same_seed_same_instance():
    a, b = generate_scenario("S2", 42), generate_scenario("S2", 42)
    assert a == b and a.meta == b.meta
    assert instance_to_json(a) == instance_to_json(b)
    assert instance_digest(a) == instance_digest(b)


def test_different_seeds_differ():
    digests = {instance_digest(generate_scenario("S1", s)) for s in range(30)}
    assert len(digests) == 30


def test_no_global_random_state_is_used():
    np.random.seed(5)
    random.seed(5)
    np_state, py_state = np.random.get_state()[1].copy(), random.getstate()
    a = generate_scenario("S3", 9)
    assert np.array_equal(np.random.get_state()[1], np_state) and random.getstate() == py_state
    np.random.seed(6)
    assert generate_scenario("S3", 9) == a


def test_overrides():
    inst = generate_scenario("S1", 3, p=7, name="mine", dim=3, duration_max=2.0, t_limit=60.0)
    assert inst.p == 7 and inst.name == "mine" and inst.dim == 3 and inst.t_limit == 60.0
    check_generated(inst, duration_max=2.0)
    inst = generate(6, 3, 5, 3, 1, counts=[1, 2, 3], per_type_speeds=[0.1, 0.2, 0.3])
    assert [t.count for t in inst.uav_types] == [1, 2, 3]
    assert [t.speed for t in inst.uav_types] == [0.1, 0.2, 0.3]
    assert inst.meta["params"]["counts"] == [1, 2, 3]


def test_r_max_above_one_stays_coverable():
    inst = generate(2, 1, 40, 6, 11, r_max=3)  # one type of 2 UAVs: no entry can exceed 2
    check_generated(inst, r_max=3)
    assert max(max(t.requirement) for t in inst.tasks) == 2
    skills = inst.uav_types[0].skills
    assert all(r == 0 for t in inst.tasks for r, s in zip(t.requirement, skills) if s == 0)
    inst = generate(30, 3, 60, 3, 11, r_max=4)
    check_generated(inst, r_max=4)
    assert max(max(t.requirement) for t in inst.tasks) == 4


def test_all_skill_vectors_when_m_is_maximal():
    inst = generate(7, 7, 3, 3, 0)
    assert sorted(t.skills for t in inst.uav_types) == sorted(
        tuple((k >> j) & 1 for j in range(3)) for k in range(1, 8))


@pytest.mark.parametrize("kwargs, field", [
    (dict(n=8, m=8, p=3, d=3, seed=0), "m"),          # only 7 non-zero vectors
    (dict(n=10, m=3, p=3, d=3, seed=0), "n"),         # not divisible
    (dict(n=6, m=3, p=3, d=3, seed=0, counts=[1, 2]), "counts"),
    (dict(n=6, m=3, p=3, d=3, seed=0, counts=[1, 2, 4]), "counts"),
    (dict(n=6, m=3, p=3, d=3, seed=0, counts=[0, 3, 3]), "counts"),
    (dict(n=6, m=3, p=3, d=3, seed=0, per_type_speeds=[0.2]), "per_type_speeds"),
    (dict(n=6, m=3, p=3, d=3, seed=0, per_type_speeds=[0.2, 0, 0.2]), "per_type_speeds"),
    (dict(n=6, m=3, p=0, d=3, seed=0), "p"),
    (dict(n=6, m=3, p=3, d=3, seed=-1), "seed"),
    (dict(n=6, m=3, p=3, d=3, seed=1.5), "seed"),
    (dict(n=6, m=3, p=3, d=3, seed=0, dim=1), "dim"),
    (dict(n=6, m=3, p=3, d=3, seed=0, dim=4), "dim"),
    (dict(n=6, m=3, p=3, d=3, seed=0, dim=2.0), "dim"),
    (dict(n=6, m=3, p=3, d=3, seed=0, r_max=0), "r_max"),
    (dict(n=6, m=3, p=3, d=3, seed=0, duration_max=0.0), "duration_max"),
    (dict(n=6, m=3, p=3, d=3, seed=0, speed=float("nan")), "speed"),
])
def test_bad_arguments(kwargs, field):
    with pytest.raises(InputError) as info:
        generate(**kwargs)
    assert info.value.field == field
    assert str(info.value).startswith(f"generator: {field} = ")


def test_unknown_scenario():
    with pytest.raises(InputError, match="unknown scenario; known: S1, S2, S3, S4, SP"):
        generate_scenario("S9", 0)


@settings(max_examples=150, deadline=None)
@given(
    d=st.integers(1, 6),
    data=st.data(),
    per_type=st.integers(1, 5),
    p=st.integers(1, 40),
    seed=st.integers(0, 2**63),
    r_max=st.integers(1, 4),
    dim=st.sampled_from([2, 3]),
)
def test_generation_always_valid(d, data, per_type, p, seed, r_max, dim):
    m = data.draw(st.integers(1, min(2**d - 1, 8)), label="m")
    inst = generate(m * per_type, m, p, d, seed, r_max=r_max, dim=dim)
    assert (inst.n, inst.m, inst.p, inst.d, inst.dim) == (m * per_type, m, p, d, dim)
    check_generated(inst, r_max=r_max)
    again = instance_from_dict(instance_to_dict(inst))
    assert again == inst and instance_digest(again) == instance_digest(inst)


# ---- the fixed test sets ------------------------------------------------------------------
def test_testset_seeds():
    assert ts.testset_seed("S2", 7) == 2_000_007
    seeds = {ts.testset_seed(s, k) for s in SCENARIOS for k in range(ts.TESTSET_SIZE)}
    assert len(seeds) == len(SCENARIOS) * ts.TESTSET_SIZE
    assert min(seeds) >= ts.TRAINING_SEED_LIMIT
    with pytest.raises(InputError):
        ts.testset_seed("S1", ts.TESTSET_SIZE)


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_testset_files_load_validate_and_match_their_seed(scenario):
    """Every committed file loads, fits the schema, and is exactly what its seed generates."""
    paths = ts.testset_paths(scenario)
    assert len(paths) == ts.TESTSET_SIZE
    assert sorted(p.name for p in (ts.TESTSET_DIR / scenario).glob("*.json")) == [p.name for p in paths]
    spec = SCENARIOS[scenario]
    for k, (path, inst) in enumerate(zip(paths, ts.load_testset(scenario))):
        text = path.read_text()
        assert path.stat().st_size < 16_000
        assert SCHEMA.is_valid(json.loads(text)), path
        assert (inst.n, inst.m, inst.p, inst.d) == (spec.n, spec.m, spec.p, spec.d)
        assert inst.name == f"{scenario}-{k:03d}" and inst.meta["seed"] == ts.testset_seed(scenario, k)
        regenerated = ts.make_testset_instance(scenario, k)
        assert text == instance_to_json(regenerated) + "\n", f"{path} drifted from its seed"
        assert inst == regenerated and inst.meta == regenerated.meta
        check_generated(inst)


def test_load_testset_limit():
    assert [i.name for i in ts.load_testset("S1", limit=3)] == ["S1-000", "S1-001", "S1-002"]
    with pytest.raises(InputError):
        ts.testset_paths("S7")
