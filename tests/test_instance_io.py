"""Instance files: round trip, digest, and one clear line for every kind of bad file."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import jsonschema
import pytest

from hetuav_ros.core.errors import InstanceError
from hetuav_ros.core.instance_io import (
    instance_digest,
    instance_from_dict,
    instance_to_dict,
    instance_to_json,
    load_instance,
    save_instance,
)
from hetuav_ros.core.model import Instance, Task, UavType

SCHEMA_PATH = Path(__file__).resolve().parents[1] / "msg_schemas" / "instance.schema.json"
SCHEMA = jsonschema.Draft202012Validator(json.loads(SCHEMA_PATH.read_text()))


def valid_doc() -> dict:
    return {
        "format": "hetuav.instance",
        "version": 1,
        "name": "tiny",
        "t_limit": 50.0,
        "uav_types": [
            {"skills": [1, 0, 1], "base": [0.1, 0.2], "speed": 0.2, "count": 2},
            {"skills": [0, 1, 0], "base": [0.9, 0.8], "count": 1},
        ],
        "tasks": [
            {"position": [0.5, 0.5], "requirement": [1, 0, 1], "duration": 2.5},
            {"position": [0.25, 1.0], "requirement": [2, 1, 0], "duration": 1.0},
        ],
        "meta": {"scenario": "test", "seed": 7},
    }


def tiny_instance() -> Instance:
    return instance_from_dict(valid_doc())


def _set(path: list, value):
    """A mutation that sets doc[path...] = value."""
    def mutate(d):
        obj = d
        for k in path[:-1]:
            obj = obj[k]
        obj[path[-1]] = value
    return mutate


def _drop(path: list):
    def mutate(d):
        obj = d
        for k in path[:-1]:
            obj = obj[k]
        del obj[path[-1]]
    return mutate


RAW = "__RAW__"
"""A string value replaced in the file text by a raw JSON token (NaN, 1e999, a duplicate key...)."""

# (id, mutation or whole text, raw token or None, field in message, value in message, schema rejects it too)
# The last column: True = the schema also refuses the file; False = a rule the schema cannot
# express (cross-field rules, 1.0 as an integer); None = not JSON, nothing to validate.
BAD = [
    ("not_json", '{"format": "hetuav.instance", "version": 1,\n  "tasks": [}', None, "line 2 column 13", "[}", None),
    ("not_json_trailing_comma", '{"format": "hetuav.instance",}', None, "line 1 column", "", None),
    ("not_an_object", "[1, 2, 3]", None, "$", "a list", True),
    ("wrong_format", _set(["format"], "hetuav.schedule"), None, "format", "'hetuav.schedule'", True),
    ("missing_format", _drop(["format"]), None, "format", "None", True),
    ("unknown_version", _set(["version"], 2), None, "version", "2", True),
    ("version_string", _set(["version"], "1"), None, "version", "'1'", True),
    ("version_bool", _set(["version"], True), None, "version", "True", True),
    ("missing_version", _drop(["version"]), None, "version", "None", True),
    ("missing_tasks", _drop(["tasks"]), None, "tasks", "None", True),
    ("missing_uav_types", _drop(["uav_types"]), None, "uav_types", "None", True),
    ("missing_duration", _drop(["tasks", 1, "duration"]), None, "tasks[1].duration", "None", True),
    ("missing_position", _drop(["tasks", 0, "position"]), None, "tasks[0].position", "None", True),
    ("missing_count", _drop(["uav_types", 1, "count"]), None, "uav_types[1].count", "None", True),
    ("missing_skills", _drop(["uav_types", 0, "skills"]), None, "uav_types[0].skills", "None", True),
    ("unknown_top_key", _set(["comment"], "hi"), None, "comment", "'hi'", True),
    ("unknown_task_key", _set(["tasks", 1, "durration"], 3.0), None, "tasks[1].durration", "3.0", True),
    ("unknown_type_key", _set(["uav_types", 0, "range"], 2.0), None, "uav_types[0].range", "2.0", True),
    ("duplicate_json_key", _set(["tasks", 0, "duration"], RAW), '2.5, "duration": 3.5', "tasks[0].duration", "3.5", False),
    ("t_limit_string", _set(["t_limit"], "100"), None, "t_limit", "'100'", True),
    ("t_limit_zero", _set(["t_limit"], 0), None, "t_limit", "0.0", True),
    ("name_number", _set(["name"], 7), None, "name", "7", True),
    ("meta_list", _set(["meta"], [1]), None, "meta", "[1]", True),
    ("meta_nan", _set(["meta", "x"], RAW), "NaN", "meta.x", "NaN", False),
    ("uav_types_object", _set(["uav_types"], {"skills": [1, 0, 1]}), None, "uav_types", "{'skills'", True),
    ("task_not_object", _set(["tasks", 1], [0.5, 0.5]), None, "tasks[1]", "[0.5, 0.5]", True),
    ("skills_string", _set(["uav_types", 0, "skills"], "101"), None, "uav_types[0].skills", "'101'", True),
    ("position_string_entry", _set(["tasks", 0, "position", 1], "0.5"), None, "tasks[0].position[1]", "'0.5'", True),
    ("position_null_entry", _set(["tasks", 0, "position", 0], None), None, "tasks[0].position[0]", "None", True),
    ("duration_string", _set(["tasks", 1, "duration"], "2"), None, "tasks[1].duration", "'2'", True),
    ("duration_nan_string", _set(["tasks", 1, "duration"], "NaN"), None, "tasks[1].duration", "'NaN'", True),
    ("duration_bool", _set(["tasks", 0, "duration"], True), None, "tasks[0].duration", "True", True),
    ("speed_bool", _set(["uav_types", 0, "speed"], False), None, "uav_types[0].speed", "False", True),
    ("base_bool_entry", _set(["uav_types", 1, "base", 0], True), None, "uav_types[1].base[0]", "True", True),
    ("count_float", _set(["uav_types", 0, "count"], 2.0), None, "uav_types[0].count", "2.0", False),
    ("count_bool", _set(["uav_types", 0, "count"], True), None, "uav_types[0].count", "True", True),
    ("count_zero", _set(["uav_types", 0, "count"], 0), None, "uav_types[0].count", "0", True),
    ("count_huge", _set(["uav_types", 0, "count"], 10**30), None, "uav_types[0].count", str(10**30), True),
    ("requirement_float", _set(["tasks", 0, "requirement", 0], 1.0), None, "tasks[0].requirement[0]", "1.0", False),
    ("requirement_fraction", _set(["tasks", 0, "requirement", 2], 0.5), None, "tasks[0].requirement[2]", "0.5", True),
    ("requirement_bool", _set(["tasks", 0, "requirement", 0], True), None, "tasks[0].requirement[0]", "True", True),
    ("skills_float", _set(["uav_types", 0, "skills", 0], 1.0), None, "uav_types[0].skills[0]", "1.0", False),
    ("skills_not_binary", _set(["uav_types", 0, "skills"], [2, 0, 1]), None, "uav_types[0].skills", "[2, 0, 1]", True),
    ("skills_negative", _set(["uav_types", 0, "skills"], [1, -1, 1]), None, "uav_types[0].skills", "[1, -1, 1]", True),
    ("skills_zero", _set(["uav_types", 1, "skills"], [0, 0, 0]), None, "uav_types[1].skills", "[0, 0, 0]", True),
    ("skills_empty", _set(["uav_types", 0, "skills"], []), None, "uav_types[0].skills", "[]", True),
    ("skills_wrong_length", _set(["uav_types", 1, "skills"], [0, 1]), None, "uav_types[1].skills", "[0, 1]", False),
    ("duplicate_type_skills", _set(["uav_types", 1, "skills"], [1, 0, 1]), None, "uav_types[1].skills", "[1, 0, 1]", False),
    ("requirement_zero", _set(["tasks", 1, "requirement"], [0, 0, 0]), None, "tasks[1].requirement", "[0, 0, 0]", True),
    ("requirement_negative", _set(["tasks", 1, "requirement"], [1, -1, 0]), None, "tasks[1].requirement", "[1, -1, 0]", True),
    ("requirement_wrong_length", _set(["tasks", 0, "requirement"], [1, 0]), None, "tasks[0].requirement", "[1, 0]", False),
    ("uncoverable", _set(["tasks", 1, "requirement"], [0, 2, 0]), None, "tasks[1].requirement", "[0, 2, 0]", False),
    ("duration_negative", _set(["tasks", 0, "duration"], -1.0), None, "tasks[0].duration", "-1.0", True),
    ("duration_zero", _set(["tasks", 0, "duration"], 0), None, "tasks[0].duration", "0.0", True),
    ("duration_nan", _set(["tasks", 0, "duration"], RAW), "NaN", "tasks[0].duration", "NaN", False),
    ("duration_infinity", _set(["tasks", 0, "duration"], RAW), "Infinity", "tasks[0].duration", "Infinity", True),
    ("duration_overflow", _set(["tasks", 0, "duration"], RAW), "1e999", "tasks[0].duration", "inf", True),
    ("speed_zero", _set(["uav_types", 0, "speed"], 0.0), None, "uav_types[0].speed", "0.0", True),
    ("position_outside", _set(["tasks", 1, "position"], [0.5, 1.5]), None, "tasks[1].position", "[0.5, 1.5]", True),
    ("position_negative", _set(["tasks", 0, "position"], [-0.1, 0.5]), None, "tasks[0].position", "[-0.1, 0.5]", True),
    ("base_outside", _set(["uav_types", 1, "base"], [1.01, 0.0]), None, "uav_types[1].base", "[1.01, 0.0]", True),
    ("position_wrong_dim", _set(["tasks", 0, "position"], [0.5, 0.5, 0.5]), None, "tasks[0].position", "[0.5, 0.5, 0.5]", False),
    ("base_wrong_dim", _set(["uav_types", 1, "base"], [0.5, 0.5, 0.5]), None, "uav_types[1].base", "[0.5, 0.5, 0.5]", False),
    ("base_one_coordinate", _set(["uav_types", 0, "base"], [0.5]), None, "uav_types[0].base", "[0.5]", True),
    ("empty_uav_types", _set(["uav_types"], []), None, "uav_types", "[]", True),
    ("empty_tasks", _set(["tasks"], []), None, "tasks", "[]", True),
]


def _bad_text(case) -> str:
    _, mutation, raw, *_ = case
    if isinstance(mutation, str):
        return mutation
    d = valid_doc()
    mutation(d)
    text = json.dumps(d, indent=1)
    if raw is not None:
        assert text.count(f'"{RAW}"') == 1
        text = text.replace(f'"{RAW}"', raw)
    return text


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_bad_file_gives_one_clear_line(tmp_path, case):
    _, _, _, field, value, _ = case
    path = tmp_path / "bad.json"
    path.write_text(_bad_text(case))
    with pytest.raises(InstanceError) as info:
        load_instance(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: "), msg
    assert info.value.source == str(path)
    assert info.value.field == field or msg.startswith(f"{path}: {field}"), msg
    assert value in msg, msg


@pytest.mark.parametrize("case", [c for c in BAD if c[5] is not None], ids=[c[0] for c in BAD if c[5] is not None])
def test_schema_agrees_where_it_can(case):
    """The schema refuses what it can express; the rest is documented in its description."""
    doc = json.loads(_bad_text(case))
    assert (not SCHEMA.is_valid(doc)) == case[5]


def test_bad_dict_names_field_and_value():
    d = valid_doc()
    d["tasks"][1]["duration"] = -2.0
    with pytest.raises(InstanceError, match=r"^<instance>: tasks\[1\]\.duration = -2\.0: "):
        instance_from_dict(d)
    with pytest.raises(InstanceError, match=r"^here: \$ = \[\]: an instance is a JSON object, not a list"):
        instance_from_dict([], source="here")


def test_unknown_key_suggests_the_near_one(tmp_path):
    d = valid_doc()
    d["tasks"][0]["durtion"] = d["tasks"][0].pop("duration")
    with pytest.raises(InstanceError, match="did you mean 'duration'"):
        instance_from_dict(d)


def test_float_requirement_says_write_integer():
    d = valid_doc()
    d["uav_types"][0]["count"] = 2.0
    with pytest.raises(InstanceError, match=r"not a float \(write 2\)"):
        instance_from_dict(d)


def test_unreadable_file(tmp_path):
    path = tmp_path / "missing.json"
    with pytest.raises(InstanceError, match=f"^{path}: "):
        load_instance(path)
    path.write_bytes(b'{"name": "\xff"}')
    with pytest.raises(InstanceError, match="not UTF-8"):
        load_instance(path)


def test_valid_doc_matches_schema():
    assert SCHEMA.is_valid(valid_doc())
    assert SCHEMA.is_valid(instance_to_dict(tiny_instance()))


# ---- round trip and digest ------------------------------------------------------------------
def test_round_trip(tmp_path):
    inst = tiny_instance()
    path = tmp_path / "a" / "tiny.json"
    save_instance(inst, path)
    back = load_instance(path)
    assert back == inst
    assert back.meta == inst.meta
    assert back.name == "tiny"
    assert instance_digest(back) == instance_digest(inst)
    assert instance_to_dict(back) == instance_to_dict(inst)
    text = path.read_text()
    save_instance(back, path)
    assert path.read_text() == text  # same instance, same bytes


def test_defaults_and_number_conversion():
    d = valid_doc()
    for k in ("name", "t_limit", "meta"):
        del d[k]
    del d["uav_types"][0]["speed"]
    d["tasks"][0]["position"] = [0, 1]  # JSON integers where floats are meant
    inst = instance_from_dict(d)
    assert inst.name == "" and inst.t_limit == 100.0 and inst.meta == {}
    assert inst.uav_types[0].speed == 0.2
    assert inst.tasks[0].position == (0.0, 1.0)
    assert all(type(x) is float for x in inst.tasks[0].position)
    assert all(type(x) is int for x in inst.tasks[0].requirement)
    assert type(inst.uav_types[0].count) is int


def test_digest_is_of_content_only():
    inst = tiny_instance()
    h = instance_digest(inst)
    assert len(h) == 64 and int(h, 16) >= 0
    assert instance_digest(dataclasses.replace(inst, name="other", meta={"x": 1})) == h
    # The same content written with integers where floats are meant: same digest.
    d = valid_doc()
    d["t_limit"] = 50
    d["tasks"][1]["duration"] = 1
    assert instance_digest(instance_from_dict(d)) == h
    changed = dataclasses.replace(inst, tasks=(inst.tasks[0], Task((0.25, 1.0), (2, 1, 0), 1.5)))
    assert instance_digest(changed) != h
    fewer = dataclasses.replace(inst, uav_types=(inst.uav_types[0], UavType((0, 1, 0), (0.9, 0.8), 0.2, 2)))
    assert instance_digest(fewer) != h


def test_digest_is_stable_across_runs():
    """A fixed value: the digest depends on nothing but the content (no hash seed, no dict order)."""
    assert instance_digest(tiny_instance()) == GOLDEN_DIGEST


GOLDEN_DIGEST = "bb51b1f4fe11408021e5822d462ed470987b60b84dd7d4cfe69afb2fb7a28dd6"


# ---- saving never leaves a half-written file --------------------------------------------------
def test_failed_save_leaves_old_file(tmp_path, monkeypatch):
    path = tmp_path / "inst.json"
    save_instance(tiny_instance(), path)
    before = path.read_bytes()
    other = dataclasses.replace(tiny_instance(), name="new")

    def boom(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        save_instance(other, path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["inst.json"]  # no temporary left


def test_unserialisable_meta_is_refused_before_writing(tmp_path):
    path = tmp_path / "inst.json"
    save_instance(tiny_instance(), path)
    before = path.read_bytes()
    bad = dataclasses.replace(tiny_instance(), meta={"when": object()})
    with pytest.raises(InstanceError, match="meta.when"):
        save_instance(bad, path)
    bad = dataclasses.replace(tiny_instance(), meta={"x": float("nan")})
    with pytest.raises(InstanceError, match="meta.x"):
        save_instance(bad, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["inst.json"]


def test_json_text_is_one_line_per_item():
    text = instance_to_json(tiny_instance())
    assert json.loads(text) == instance_to_dict(tiny_instance())
    lines = text.splitlines()
    d = instance_to_dict(tiny_instance())
    for item in d["uav_types"] + d["tasks"]:
        assert sum(json.loads(line.strip().rstrip(",")) == item for line in lines if line.startswith("  {")) == 1
