"""The problem model: UAV types, tasks, instances (paper section 3).

This module holds the static rules of the world: what an instance is and what makes it
valid. The dynamics (flights, coalitions, CCT) live in ``simulator.py``.

Conventions used everywhere in the project:
- UAVs are numbered 0..n-1, type by type in the order of ``Instance.uav_types``.
- Tasks are numbered 0..p-1 in files and schedules. In the action space action 0 is
  "return to base" and action k (1 <= k <= p) is "go to task k-1".
- Positions are in [0, 1]^dim with dim 2 (default) or 3. Times are in the instance's
  time unit; travel time = Euclidean distance / speed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Sequence

import numpy as np

from .errors import InstanceError

DEFAULT_SPEED = 0.2
"""Area units per time unit (paper section 5.1 uses one uniform speed)."""

DEFAULT_T_LIMIT = 100.0
"""Episode time limit T_limit (paper section 4.1.3): an unfinished episode is a failure."""

# Physical sanity limits (msg_schemas/instance.schema.json states them too): what the
# simulator and the planners can run. A value outside is refused when the instance is built.
MAX_UAVS = 10_000
"""Most UAVs an instance may have (sum of the types' counts; the scenarios have 5..50)."""
MAX_TASKS = 10_000
MAX_SKILLS = 64
SPEED_RANGE = (1e-4, 1e4)
"""Area units per time unit: a UAV crosses the unit square in 1.4e4 .. 1.4e-4 time units."""
DURATION_RANGE = (1e-6, 1e6)
MAX_T_LIMIT = 1e7
MAX_NAME = 256
"""Characters of an instance's name."""

ACTION_BASE = 0
"""Action 0: return to base. Action k >= 1: go to task k-1."""


def _finite(x: float) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_)) and math.isfinite(x)


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


@dataclass(frozen=True)
class UavType:
    """A UAV type i: skill vector v_i in {0,1}^d, base b_i, speed, and n_i UAVs."""

    skills: tuple[int, ...]
    base: tuple[float, ...]
    speed: float = DEFAULT_SPEED
    count: int = 1


@dataclass(frozen=True)
class Task:
    """A task: position, requirement vector r (non-negative integers, non-zero), duration q > 0."""

    position: tuple[float, ...]
    requirement: tuple[int, ...]
    duration: float


@dataclass(frozen=True)
class Instance:
    """A problem instance. Construction validates every rule; bad values raise ``InstanceError``.

    Array views (``uav_skills``, ``task_pos``...) are read-only numpy arrays computed once.
    """

    uav_types: tuple[UavType, ...]
    tasks: tuple[Task, ...]
    name: str = ""
    t_limit: float = DEFAULT_T_LIMIT
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "uav_types", tuple(_as_tuples(t) for t in self.uav_types))
        object.__setattr__(self, "tasks", tuple(_as_tuples(t) for t in self.tasks))
        if not isinstance(self.name, str):
            raise InstanceError("name", self.name, "must be a string")
        if len(self.name) > MAX_NAME:
            raise InstanceError("name", self.name, f"{len(self.name)} characters: at most {MAX_NAME}")
        check_instance(self)

    # ---- sizes -------------------------------------------------------------------
    @property
    def m(self) -> int:
        """Number of UAV types."""
        return len(self.uav_types)

    @cached_property
    def n(self) -> int:
        """Number of UAVs."""
        return sum(t.count for t in self.uav_types)

    @property
    def p(self) -> int:
        """Number of tasks."""
        return len(self.tasks)

    @property
    def d(self) -> int:
        """Number of skills."""
        return len(self.uav_types[0].skills)

    @property
    def dim(self) -> int:
        """Spatial dimension (2 or 3)."""
        return len(self.uav_types[0].base)

    # ---- per-UAV arrays -------------------------------------------------------------
    @cached_property
    def uav_type(self) -> np.ndarray:
        """(n,) int: the type index of each UAV."""
        return _ro(np.repeat(np.arange(self.m), [t.count for t in self.uav_types]))

    @cached_property
    def type_skills(self) -> np.ndarray:
        """(m, d) int: skill vector of each type."""
        return _ro(np.array([t.skills for t in self.uav_types], dtype=np.int64))

    @cached_property
    def uav_skills(self) -> np.ndarray:
        """(n, d) int: skill vector of each UAV."""
        return _ro(self.type_skills[self.uav_type])

    @cached_property
    def uav_base(self) -> np.ndarray:
        """(n, dim) float: base position of each UAV."""
        bases = np.array([t.base for t in self.uav_types], dtype=np.float64)
        return _ro(bases[self.uav_type])

    @cached_property
    def uav_speed(self) -> np.ndarray:
        """(n,) float: nominal speed of each UAV."""
        speeds = np.array([t.speed for t in self.uav_types], dtype=np.float64)
        return _ro(speeds[self.uav_type])

    # ---- per-task arrays ------------------------------------------------------------
    @cached_property
    def task_pos(self) -> np.ndarray:
        """(p, dim) float."""
        return _ro(np.array([t.position for t in self.tasks], dtype=np.float64).reshape(self.p, self.dim))

    @cached_property
    def task_req(self) -> np.ndarray:
        """(p, d) int."""
        return _ro(np.array([t.requirement for t in self.tasks], dtype=np.int64).reshape(self.p, self.d))

    @cached_property
    def task_dur(self) -> np.ndarray:
        """(p,) float: nominal durations."""
        return _ro(np.array([t.duration for t in self.tasks], dtype=np.float64))

    def with_tasks(self, tasks: Sequence[Task]) -> "Instance":
        """This instance with ``tasks`` appended (ids p, p+1, ...): the task set of a mission
        that grows at run time (``Simulator.add_task``). Checked like any instance."""
        return dataclasses.replace(self, tasks=self.tasks + tuple(tasks), meta=dict(self.meta))

    def extends(self, other: "Instance") -> bool:
        """Whether this instance is ``other`` with zero or more tasks appended."""
        return (self.uav_types == other.uav_types and self.t_limit == other.t_limit
                and self.tasks[:other.p] == other.tasks and self.p >= other.p)

    def uav_label(self, u: int) -> str:
        """Human and ROS name of UAV u: ``uav_<u>``."""
        return f"uav_{u}"


def _as_tuples(x):
    """The same UavType/Task with list fields as tuples (so instances compare and hash by value)."""
    changes = {k: tuple(v) for k, v in vars(x).items() if isinstance(v, (list, np.ndarray))}
    return dataclasses.replace(x, **changes) if changes else x


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def coverable(requirement: Sequence[int] | np.ndarray, skills: np.ndarray, alive: np.ndarray | None = None) -> bool:
    """Whether the UAVs (``skills`` (n, d), optionally only those ``alive``) together cover ``requirement``."""
    s = skills if alive is None else skills[alive]
    return bool(np.all(s.sum(axis=0) >= np.asarray(requirement)))


def check_instance(inst: Instance) -> None:
    """Every rule an instance must satisfy. Raises ``InstanceError`` naming field and value."""
    if len(inst.uav_types) == 0:
        raise InstanceError("uav_types", [], "at least one UAV type is needed")
    d = len(inst.uav_types[0].skills)
    dim = len(inst.uav_types[0].base)
    if d == 0:
        raise InstanceError("uav_types[0].skills", [], "at least one skill is needed")
    if d > MAX_SKILLS:
        raise InstanceError("uav_types[0].skills", f"{d} entries", f"at most {MAX_SKILLS} skills")
    if len(inst.tasks) > MAX_TASKS:
        raise InstanceError("tasks", f"{len(inst.tasks)} tasks", f"at most {MAX_TASKS} tasks")
    n = 0
    if dim not in (2, 3):
        raise InstanceError("uav_types[0].base", list(inst.uav_types[0].base), "positions must have 2 or 3 coordinates")
    seen: dict[tuple[int, ...], int] = {}
    for i, t in enumerate(inst.uav_types):
        f = f"uav_types[{i}]"
        if len(t.skills) != d:
            raise InstanceError(f"{f}.skills", list(t.skills), f"expected {d} entries like uav_types[0]")
        if any(not _is_int(s) or s not in (0, 1) for s in t.skills):
            raise InstanceError(f"{f}.skills", list(t.skills), "skills must be binary (0 or 1)")
        if sum(t.skills) == 0:
            raise InstanceError(f"{f}.skills", list(t.skills), "a type needs at least one skill")
        if tuple(t.skills) in seen:
            raise InstanceError(f"{f}.skills", list(t.skills), f"same skills as uav_types[{seen[tuple(t.skills)]}]; types must differ")
        seen[tuple(t.skills)] = i
        _check_position(f"{f}.base", t.base, dim)
        if not _finite(t.speed) or t.speed <= 0:
            raise InstanceError(f"{f}.speed", t.speed, "speed must be a finite number > 0")
        if not SPEED_RANGE[0] <= t.speed <= SPEED_RANGE[1]:
            raise InstanceError(f"{f}.speed", t.speed, f"speed must be in [{SPEED_RANGE[0]:g}, {SPEED_RANGE[1]:g}]")
        if not _is_int(t.count) or t.count < 1:
            raise InstanceError(f"{f}.count", t.count, "count must be an integer >= 1")
        n += int(t.count)
        if n > MAX_UAVS:
            raise InstanceError(f"{f}.count", t.count, f"the fleet would have {n} UAVs: at most {MAX_UAVS}")
    if len(inst.tasks) == 0:
        raise InstanceError("tasks", [], "at least one task is needed")
    fleet = np.zeros(d, dtype=np.int64)
    for t in inst.uav_types:
        fleet += np.asarray(t.skills, dtype=np.int64) * t.count
    for j, t in enumerate(inst.tasks):
        f = f"tasks[{j}]"
        _check_position(f"{f}.position", t.position, dim)
        r = t.requirement
        if len(r) != d:
            raise InstanceError(f"{f}.requirement", list(r), f"expected {d} entries (one per skill)")
        if any(not _is_int(x) or x < 0 for x in r):
            raise InstanceError(f"{f}.requirement", list(r), "entries must be non-negative integers")
        if sum(r) == 0:
            raise InstanceError(f"{f}.requirement", list(r), "requirement must be non-zero")
        if not _finite(t.duration) or t.duration <= 0:
            raise InstanceError(f"{f}.duration", t.duration, "duration must be a finite number > 0")
        if not DURATION_RANGE[0] <= t.duration <= DURATION_RANGE[1]:
            raise InstanceError(f"{f}.duration", t.duration,
                                f"duration must be in [{DURATION_RANGE[0]:g}, {DURATION_RANGE[1]:g}]")
        if np.any(np.asarray(r) > fleet):
            raise InstanceError(f"{f}.requirement", list(r), f"the whole fleet supplies only {fleet.tolist()}: not coverable")
    if not _finite(inst.t_limit) or inst.t_limit <= 0:
        raise InstanceError("t_limit", inst.t_limit, "t_limit must be a finite number > 0")
    if inst.t_limit > MAX_T_LIMIT:
        raise InstanceError("t_limit", inst.t_limit, f"t_limit must be at most {MAX_T_LIMIT:g}")


def _check_position(field_name: str, pos: Sequence[float], dim: int) -> None:
    if len(pos) != dim:
        raise InstanceError(field_name, list(pos), f"expected {dim} coordinates")
    for x in pos:
        if not _finite(x) or not 0.0 <= x <= 1.0:
            raise InstanceError(field_name, list(pos), "coordinates must be finite numbers in [0, 1]")


def travel_time(a: np.ndarray, b: np.ndarray, speed: float) -> float:
    """Flight time from a to b at ``speed``: Euclidean distance / speed."""
    return float(np.linalg.norm(np.asarray(b) - np.asarray(a))) / speed


def coalition_size_estimate(requirement: np.ndarray, type_skills: np.ndarray) -> int:
    """k of Equation 5: a lower bound on how many UAVs a requirement needs.

    k = max(max_j r_j, ceil(sum_j r_j / s_max)), s_max = most skills any one type has.
    Each UAV adds at most 1 to any one skill, and at most s_max to the sum.
    """
    r = np.asarray(requirement)
    s_max = int(type_skills.sum(axis=1).max())
    return max(1, int(r.max()), int(math.ceil(int(r.sum()) / s_max)))
