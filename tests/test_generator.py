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
from hetuav_ros.core.generator import (
    FLEETS, GENERATOR_ID, PAPER_SCENARIOS, SCENARIOS, ScenarioSpec, generate, generate_scenario,
)
from hetuav_ros.core.instance_io import instance_digest, instance_from_dict, instance_to_dict, instance_to_json
from hetuav_ros.core.model import Instance, coverable
from hetuav_ros.core import testsets as ts  # a module: its testset_* functions are not tests

SCHEMA = jsonschema.Draft202012Validator(
    json.loads((Path(__file__).resolve().parents[1] / "msg_schemas" / "instance.schema.json").read_text())
)


PAPER_TESTSETS_SHA256 = "fe636d7d95a243405f52d6fa180b65328be42fc95021287e15246658e20d085c"
"""sha256 of the 200 S1-S4 files, S1-000 .. S4-049 concatenated: the bytes of the paper's test sets,
pinned (regenerating them together with a changed generator would pass the seed check below)."""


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
    assert inst.meta["params"].get("fleet", "paper") == spec.fleet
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


# ---- fleet families -----------------------------------------------------------------------
def unit_index(skills: tuple[int, ...]) -> int:
    """The skill of a one-skill vector."""
    assert sorted(skills) == [0] * (len(skills) - 1) + [1], skills
    return skills.index(1)


@settings(max_examples=100, deadline=None)
@given(d=st.integers(1, 8), per_type=st.integers(1, 4), p=st.integers(1, 40), seed=st.integers(0, 2**63))
def test_specialists_one_skill_per_type_binary_coverable_requirements(d, per_type, p, seed):
    inst = generate(d * per_type, d, p, d, seed, fleet="specialists")
    assert [unit_index(t.skills) for t in inst.uav_types] == list(range(d))  # type k has skill k alone
    for t in inst.tasks:
        assert set(t.requirement) <= {0, 1} and 1 <= sum(t.requirement) <= d
        assert coverable(t.requirement, inst.uav_skills)
    assert inst.meta["params"]["fleet"] == "specialists"
    check_generated(inst)
    assert generate(d * per_type, d, p, d, seed, fleet="specialists") == inst


def test_specialists_number_of_skills_is_uniform_and_the_subset_too():
    """5000 tasks, d = 5: each count 1..5 about 1/5 of them; each skill in about 3/5 (mean count / d)."""
    inst = generate(5, 5, 5000, 5, 1, fleet="specialists")
    reqs = np.array([t.requirement for t in inst.tasks])  # (5000, 5)
    freq = np.bincount(reqs.sum(axis=1), minlength=6)[1:] / 5000
    assert np.all(np.abs(freq - 0.2) < 0.025), freq
    assert np.all(np.abs(reqs.mean(axis=0) - 0.6) < 0.03), reqs.mean(axis=0)


@settings(max_examples=100, deadline=None)
@given(d=st.integers(2, 6), data=st.data(), per_type=st.integers(1, 3), p=st.integers(1, 30),
       seed=st.integers(0, 2**63), r_max=st.integers(1, 3))
def test_mixed_half_specialists_half_multi_skill(d, data, per_type, p, seed, r_max):
    m = data.draw(st.integers(1, min(2 * d, 8)), label="m")
    s = -(-m // 2)
    if m - s > 2**d - 1 - d:
        return
    inst = generate(m * per_type, m, p, d, seed, fleet="mixed", r_max=r_max)
    skills = [t.skills for t in inst.uav_types]
    assert len({unit_index(k) for k in skills[:s]}) == s          # ceil(m/2) specialists, distinct skills
    assert all(sum(k) >= 2 for k in skills[s:])                   # the others: two skills or more
    assert inst.meta["params"]["fleet"] == "mixed"
    check_generated(inst, r_max=r_max)                            # distinct, coverable, within r_max
    assert generate(m * per_type, m, p, d, seed, fleet="mixed", r_max=r_max) == inst


def test_paper_is_the_default_family_and_is_not_recorded():
    for name in PAPER_SCENARIOS:
        a = generate_scenario(name, 17)
        assert generate_scenario(name, 17, fleet="paper") == a and "fleet" not in a.meta["params"]
    assert generate(9, 3, 20, 3, 4, fleet="paper") == generate(9, 3, 20, 3, 4)


def test_families_differ_on_the_same_seed():
    digests = {instance_digest(generate_scenario("S2", 8, fleet=f)) for f in FLEETS}
    assert len(digests) == len(FLEETS)


@pytest.mark.parametrize("kwargs, field", [
    (dict(fleet="foo"), "fleet"),
    (dict(fleet="specialists", m=3, n=6, d=4), "m"),              # one type per skill: m = d
    (dict(fleet="specialists", r_max=2), "r_max"),                # binary requirements
    (dict(fleet="mixed", m=7, n=7, d=3), "m"),                    # 4 specialists > 3 skills
    (dict(fleet="mixed", m=4, n=4, d=2), "m"),                    # 2 multi-skill types, only (1, 1) exists
])
def test_bad_family_arguments(kwargs, field):
    with pytest.raises(InputError) as info:
        generate(**{**dict(n=6, m=3, p=3, d=3, seed=0), **kwargs})
    assert info.value.field == field and str(info.value).startswith(f"generator: {field} = ")
    assert generate(3, 3, 3, 2, 0, fleet="mixed").uav_types[2].skills == (1, 1)  # the limit case fits


# ---- the fixed test sets ------------------------------------------------------------------
def test_testset_seeds():
    assert ts.testset_seed("S2", 7) == 2_000_007
    seeds = {ts.testset_seed(s, k) for s in SCENARIOS for k in range(ts.TESTSET_SIZE)}
    assert len(seeds) == len(SCENARIOS) * ts.TESTSET_SIZE
    assert min(seeds) >= ts.TRAINING_SEED_LIMIT
    sp = {ts.testset_seed("SP", k) for k in range(ts.TESTSET_SIZE)}
    assert sp == set(range(5_000_000, 5_000_050))                 # its own range, above training's
    assert not sp & {ts.testset_seed(s, k) for s in PAPER_SCENARIOS for k in range(ts.TESTSET_SIZE)}


def test_paper_testset_bytes_are_pinned():
    import hashlib

    h = hashlib.sha256()
    for s in PAPER_SCENARIOS:
        for k in range(ts.TESTSET_SIZE):
            h.update(ts.testset_path(s, k).read_bytes())
    assert h.hexdigest() == PAPER_TESTSETS_SHA256


def test_sp_testset_is_specialists():
    for inst in ts.load_testset("SP"):
        assert (inst.n, inst.m, inst.p, inst.d) == (15, 5, 20, 5)
        assert [unit_index(t.skills) for t in inst.uav_types] == list(range(5))
        assert all(t.count == 3 and t.speed == 0.2 for t in inst.uav_types)
        assert all(set(t.requirement) <= {0, 1} and 1 <= sum(t.requirement) <= 5 for t in inst.tasks)
        assert inst.meta["params"]["fleet"] == "specialists" and inst.meta["scenario"] == "SP"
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
