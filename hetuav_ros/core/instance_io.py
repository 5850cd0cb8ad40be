"""Instance files: a versioned JSON format for ``model.Instance``.

Format version 1 (schema: ``msg_schemas/instance.schema.json``)::

    {"format": "hetuav.instance", "version": 1, "name": "S1-007", "t_limit": 100.0,
     "uav_types": [{"skills": [1, 0, 1], "base": [0.1, 0.2], "speed": 0.2, "count": 3}, ...],
     "tasks": [{"position": [0.5, 0.5], "requirement": [1, 0, 1], "duration": 2.5}, ...],
     "meta": {"scenario": "S1", "seed": 7, "generator": "..."}}

``name``, ``t_limit`` (default 100), ``speed`` (default 0.2) and ``meta`` (a free-form
JSON object) may be left out; every other field is required and no other key is allowed.

Loading checks two layers, each giving one line (``InstanceError``) that names the file,
the field path (``tasks[3].duration``) and the value:
- structure, here: JSON syntax (line and column), format, version, required and unknown
  keys, types (integers vs floats vs strings vs booleans, lists, objects), duplicate keys,
  and the non-standard ``NaN``/``Infinity`` literals;
- the rules of the problem (binary skills, coverable requirements, positions in [0, 1]...),
  in ``model.check_instance`` only; its errors are attributed to the file.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError, InstanceError
from .files import read_json
from .model import DEFAULT_SPEED, DEFAULT_T_LIMIT, Instance, Task, UavType
from .schedule import write_atomic

INSTANCE_FORMAT = "hetuav.instance"
INSTANCE_VERSION = 1

_TOP_KEYS = ("format", "version", "name", "t_limit", "uav_types", "tasks", "meta")
_TOP_REQUIRED = ("format", "version", "uav_types", "tasks")
_TYPE_KEYS = ("skills", "base", "speed", "count")
_TYPE_REQUIRED = ("skills", "base", "count")
_TASK_KEYS = ("position", "requirement", "duration")

_MAX_INT = 2**53
"""Integers beyond this are not exact in most JSON readers (IEEE doubles)."""


# ---- writing ------------------------------------------------------------------------------
def instance_to_dict(inst: Instance) -> dict[str, Any]:
    """The format-v1 dictionary of ``inst`` (plain Python types, JSON-ready)."""
    return {
        "format": INSTANCE_FORMAT,
        "version": INSTANCE_VERSION,
        "name": inst.name,
        **_content(inst),
        "meta": _json_safe(inst.meta, "meta"),
    }


def instance_to_json(inst: Instance) -> str:
    """The file text of ``inst``: one line per UAV type and per task; same instance, same bytes."""
    d = instance_to_dict(inst)

    def dump(x: Any) -> str:
        return json.dumps(x, allow_nan=False)

    lines = ["{"]
    for key in ("format", "version", "name", "t_limit"):
        lines.append(f' "{key}": {dump(d[key])},')
    for key in ("uav_types", "tasks"):
        lines.append(f' "{key}": [')
        lines.append(",\n".join(f"  {dump(item)}" for item in d[key]))
        lines.append(" ],")
    lines.append(f' "meta": {dump(d["meta"])}')
    lines.append("}")
    return "\n".join(lines)


def save_instance(inst: Instance, path: str | os.PathLike) -> None:
    """Write ``inst`` to ``path`` atomically: on any failure the old file stays as it was."""
    write_atomic(path, instance_to_json(inst))


def instance_digest(inst: Instance) -> str:
    """SHA-256 (hex) of the canonical JSON of the content: types, tasks, t_limit.

    ``name`` and ``meta`` are left out, so a renamed copy has the same digest. Canonical:
    sorted keys, no spaces, integers as integers and floats as Python's shortest repr
    (the same on every machine).
    """
    text = json.dumps(_content(inst), sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def _content(inst: Instance) -> dict[str, Any]:
    return {
        "t_limit": _f(inst.t_limit),
        "uav_types": [
            {"skills": [int(s) for s in t.skills], "base": [_f(x) for x in t.base],
             "speed": _f(t.speed), "count": int(t.count)}
            for t in inst.uav_types
        ],
        "tasks": [
            {"position": [_f(x) for x in t.position], "requirement": [int(r) for r in t.requirement],
             "duration": _f(t.duration)}
            for t in inst.tasks
        ],
    }


def _f(x: float) -> float:
    return float(x) + 0.0  # + 0.0 turns -0.0 into 0.0: one spelling per value


def _json_safe(x: Any, path: str) -> Any:
    """A plain-JSON copy of ``x`` (numpy scalars to Python, tuples to lists); refuses the rest."""
    if isinstance(x, dict):
        out = {}
        for k, v in x.items():
            if not isinstance(k, str):
                raise InstanceError(path, k, "object keys must be strings")
            out[k] = _json_safe(v, f"{path}.{k}")
        return out
    if isinstance(x, (list, tuple)):
        return [_json_safe(v, f"{path}[{i}]") for i, v in enumerate(x)]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        raise InstanceError(path, x, "numbers must be finite (JSON has no NaN or Infinity)")
    if x is None or isinstance(x, (str, bool, int, float)):
        return x
    raise InstanceError(path, x, f"a {type(x).__name__} is not a JSON value")


# ---- reading ------------------------------------------------------------------------------
def load_instance(path: str | os.PathLike) -> Instance:
    """Read and check an instance file. Any problem: ``InstanceError`` naming the file."""
    src = str(Path(path))
    d = read_json(src, "instance", error=InstanceError, object_pairs_hook=_Object, parse_constant=_NonFinite)
    _check_json_values(d, "$" if not isinstance(d, dict) else "", src)
    return instance_from_dict(d, src)


def instance_from_dict(d: Any, source: str = "<instance>") -> Instance:
    """Check the structure of a format-v1 dictionary and build the ``Instance``."""
    r = _Reader(source)
    if not isinstance(d, dict):
        raise r.error("$", d, f"an instance is a JSON object, not {_kind(d)}")
    if "format" not in d:
        raise r.error("format", None, f"required field missing; an instance file has \"format\": {INSTANCE_FORMAT!r}")
    if d["format"] != INSTANCE_FORMAT:
        raise r.error("format", d["format"], f"expected {INSTANCE_FORMAT!r}; this is not an instance file")
    if "version" not in d:
        raise r.error("version", None, "required field missing")
    version = d["version"]
    if isinstance(version, bool) or not isinstance(version, int):
        raise r.error("version", version, "version must be an integer")
    if version != INSTANCE_VERSION:
        raise r.error("version", version, f"unknown version; this build reads version {INSTANCE_VERSION} only")
    r.keys(d, "", _TOP_KEYS, _TOP_REQUIRED)

    name = d.get("name", "")
    if not isinstance(name, str):
        raise r.error("name", name, f"name must be a string, not {_kind(name)}")
    t_limit = r.number(d["t_limit"], "t_limit") if "t_limit" in d else DEFAULT_T_LIMIT
    meta = d.get("meta", {})
    if not isinstance(meta, dict):
        raise r.error("meta", meta, f"meta must be an object, not {_kind(meta)}")
    try:
        meta = _json_safe(meta, "meta")
    except InstanceError as e:
        raise _attributed(e, source) from None

    uav_types = []
    for i, item in enumerate(r.items(d["uav_types"], "uav_types")):
        f = f"uav_types[{i}]"
        r.keys(item, f, _TYPE_KEYS, _TYPE_REQUIRED)
        uav_types.append(UavType(
            skills=r.int_list(item["skills"], f"{f}.skills"),
            base=r.number_list(item["base"], f"{f}.base"),
            speed=r.number(item["speed"], f"{f}.speed") if "speed" in item else DEFAULT_SPEED,
            count=r.integer(item["count"], f"{f}.count"),
        ))
    tasks = []
    for j, item in enumerate(r.items(d["tasks"], "tasks")):
        f = f"tasks[{j}]"
        r.keys(item, f, _TASK_KEYS, _TASK_KEYS)
        tasks.append(Task(
            position=r.number_list(item["position"], f"{f}.position"),
            requirement=r.int_list(item["requirement"], f"{f}.requirement"),
            duration=r.number(item["duration"], f"{f}.duration"),
        ))
    try:
        return Instance(uav_types=tuple(uav_types), tasks=tuple(tasks), name=name, t_limit=t_limit, meta=meta)
    except InstanceError as e:
        raise _attributed(e, source) from None


def _attributed(e: InputError, source: str) -> InstanceError:
    err = e.with_source(source)
    if not isinstance(err, InstanceError):  # errors.InputError.with_source drops the subclass
        err = InstanceError(e.field, e.value, e.reason, source)
    return err


class _Reader:
    """Structural checks of one document; every error names ``source`` and the field path."""

    def __init__(self, source: str):
        self.source = source

    def error(self, field: str, value: Any, reason: str) -> InstanceError:
        return InstanceError(field, value, reason, self.source)

    def keys(self, obj: dict, path: str, allowed: tuple[str, ...], required: tuple[str, ...]) -> None:
        for k in obj:
            if k not in allowed:
                near = difflib.get_close_matches(str(k), allowed, n=1)
                hint = f"did you mean {near[0]!r}? " if near else ""
                raise self.error(_join(path, k), obj[k], f"unknown key; {hint}allowed: {', '.join(allowed)}")
        for k in required:
            if k not in obj:
                raise self.error(_join(path, k), None, "required field missing")

    def items(self, x: Any, path: str) -> list[dict]:
        if not isinstance(x, (list, tuple)):
            raise self.error(path, x, f"must be a list of objects, not {_kind(x)}")
        for i, item in enumerate(x):
            if not isinstance(item, dict):
                raise self.error(f"{path}[{i}]", item, f"must be an object, not {_kind(item)}")
        return list(x)

    def number(self, x: Any, path: str) -> float:
        if isinstance(x, _NonFinite):
            raise self.error(path, x, "numbers must be finite (JSON has no NaN or Infinity)")
        if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
            raise self.error(path, x, f"must be a number, not {_kind(x)}")
        return float(x)

    def integer(self, x: Any, path: str) -> int:
        if isinstance(x, (float, np.floating)):
            hint = f" (write {int(x)})" if math.isfinite(x) and float(x).is_integer() else ""
            raise self.error(path, x, f"must be an integer, not a float{hint}")
        if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)):
            raise self.error(path, x, f"must be an integer, not {_kind(x)}")
        if abs(int(x)) > _MAX_INT:
            raise self.error(path, x, "integer too large (limit 2**53)")
        return int(x)

    def _list(self, x: Any, path: str) -> list:
        if not isinstance(x, (list, tuple)):
            raise self.error(path, x, f"must be a list, not {_kind(x)}")
        return list(x)

    def number_list(self, x: Any, path: str) -> tuple[float, ...]:
        return tuple(self.number(v, f"{path}[{k}]") for k, v in enumerate(self._list(x, path)))

    def int_list(self, x: Any, path: str) -> tuple[int, ...]:
        return tuple(self.integer(v, f"{path}[{k}]") for k, v in enumerate(self._list(x, path)))


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else str(key)


def _kind(x: Any) -> str:
    """The JSON name of a value's type, for messages."""
    if isinstance(x, (bool, np.bool_)):
        return "a boolean"
    if x is None:
        return "null"
    if isinstance(x, _NonFinite):
        return "a non-finite number"
    if isinstance(x, str):
        return "a string"
    if isinstance(x, (int, np.integer)):
        return "an integer"
    if isinstance(x, (float, np.floating)):
        return "a float"
    if isinstance(x, (list, tuple)):
        return "a list"
    if isinstance(x, dict):
        return "an object"
    return f"a {type(x).__name__}"


class _Object(dict):
    """A parsed JSON object that remembers keys written twice (``json`` keeps the last silently)."""

    def __init__(self, pairs: list[tuple[str, Any]]):
        super().__init__(pairs)
        keys = [k for k, _ in pairs]
        self.duplicates = [k for i, k in enumerate(keys) if k in keys[:i]] if len(self) < len(keys) else []


class _NonFinite:
    """Stands for a ``NaN``/``Infinity``/``-Infinity`` literal, which is not standard JSON."""

    def __init__(self, literal: str):
        self.literal = literal

    def __repr__(self) -> str:
        return self.literal


def _check_json_values(x: Any, path: str, source: str) -> None:
    """Refuse duplicate keys and NaN/Infinity anywhere in the document (meta included)."""
    if isinstance(x, _Object):
        if x.duplicates:
            k = x.duplicates[0]
            raise InstanceError(_join(path, k), x[k], "key written twice in one JSON object", source)
        for k, v in x.items():
            _check_json_values(v, _join(path, k), source)
    elif isinstance(x, list):
        for i, v in enumerate(x):
            _check_json_values(v, f"{path}[{i}]", source)
    elif isinstance(x, _NonFinite):
        raise InstanceError(path, x, "numbers must be finite (JSON has no NaN or Infinity)", source)

