"""Seeded instance generator for the paper's scenarios (paper section 5.1), in three fleet families.

Everything is drawn from ``numpy.random.default_rng(seed)`` (never a global generator), in
the order below, which is part of the generator's version (``GENERATOR_VERSION``).

Family ``paper`` (the default; the paper's section 5.1, the S1-S4 test sets), in this order:

1. skill vectors: m distinct indices k from 1..2^d-1, without replacement (each drawn
   uniformly, drawn again if already taken); skill j of the vector is bit j of k;
2. bases: (m, dim) uniform in [0, 1);
3. task positions: (p, dim) uniform in [0, 1);
4. requirements, task by task: entry j uniform over the integers 0..min(r_max, fleet_j),
   fleet_j being what the whole fleet supplies of skill j; the vector is drawn again until
   it is non-zero. This is exactly the distribution of "uniform in [0, r_max]^d, drawn
   again until non-zero and coverable by the fleet" (the coverable set is a box), without
   the long rejection loops that a small fleet would cause;
5. durations, task by task: duration_max * uniform [0, 1), drawn again while it is 0.

Family ``specialists`` (the SP test set): m = d types, type k has skill k alone (skill
vector e_k, nothing drawn); requirements are binary (r_max must be 1). In this order:

1. bases: (m, dim) uniform in [0, 1);
2. task positions: (p, dim) uniform in [0, 1);
3. requirements, task by task: the number of skills c uniform in 1..d, then a uniform
   c-subset of the d skills (``rng.choice(d, c, replace=False)``) set to 1. Every task is
   coverable: each skill has its own type of at least one UAV;
4. durations as in ``paper``.

Family ``mixed``: the first s = ceil(m / 2) types are specialists, the other m - s have at
least two skills each (needs s <= d and m - s <= 2^d - 1 - d). In this order:

1. skill vectors: the specialists' skills, s distinct indices uniform from 0..d-1
   (``rng.choice(d, s, replace=False)``; type i has skill vector e_{j_i}); then the other
   types: indices k uniform in 1..2^d-1, drawn again if k has fewer than two bits set or is
   already taken; skill j of the vector is bit j of k;
2-5. bases, task positions, requirements (the box rule of ``paper``, so ``r_max`` applies) and
   durations exactly as in ``paper``.

Speeds, counts, ``t_limit`` and the areas are the same in every family. The family is
recorded in ``meta["params"]["fleet"]`` when it is not ``paper`` (so ``paper`` files are
unchanged).

UAVs are split equally between types (``n`` divisible by ``m``) unless ``counts`` is given.
Changing any of this changes the instances of a seed: bump ``GENERATOR_VERSION`` and
regenerate the test sets (``scripts/make_testsets.py``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

from .errors import InputError
from .model import DEFAULT_SPEED, DEFAULT_T_LIMIT, Instance, Task, UavType

GENERATOR_VERSION = 1
GENERATOR_ID = f"hetuav_ros.core.generator/{GENERATOR_VERSION}"


FLEETS = ("paper", "specialists", "mixed")
"""The fleet families (module docstring): how skill vectors, and with them requirements, are drawn."""


@dataclass(frozen=True)
class ScenarioSpec:
    """Sizes of a scenario: n UAVs, m types, p tasks, d skills; and its fleet family."""

    n: int
    m: int
    p: int
    d: int
    fleet: str = "paper"


SCENARIOS: dict[str, ScenarioSpec] = {
    "S1": ScenarioSpec(n=9, m=3, p=20, d=3),
    "S2": ScenarioSpec(n=15, m=5, p=20, d=5),
    "S3": ScenarioSpec(n=25, m=5, p=20, d=5),
    "S4": ScenarioSpec(n=50, m=5, p=50, d=5),
    "SP": ScenarioSpec(n=15, m=5, p=20, d=5, fleet="specialists"),
}
"""The four test scenarios of paper section 5.3 (Figures 5-8), easiest first, then SP: 5
specialist types (one skill each) x 3 UAVs, 20 tasks, 5 skills."""

PAPER_SCENARIOS = ("S1", "S2", "S3", "S4")
"""The paper's scenarios: what a sweep runs when it is not told which."""


def generate(
    n: int,
    m: int,
    p: int,
    d: int,
    seed: int,
    *,
    r_max: int = 1,
    speed: float = DEFAULT_SPEED,
    dim: int = 2,
    duration_max: float = 5.0,
    name: str | None = None,
    per_type_speeds: Sequence[float] | None = None,
    counts: Sequence[int] | None = None,
    t_limit: float = DEFAULT_T_LIMIT,
    scenario: str | None = None,
    fleet: str = "paper",
) -> Instance:
    """A random valid instance: n UAVs of m types, p tasks, d skills, from ``seed``.

    ``counts`` (m integers >= 1 summing to n) replaces the equal split; ``per_type_speeds``
    (m speeds) replaces the one ``speed``; ``fleet`` is the family (``FLEETS``, module
    docstring); ``scenario`` is only recorded in ``meta``.
    """
    if fleet not in FLEETS:
        raise _error("fleet", fleet, f"unknown fleet family; known: {', '.join(FLEETS)}")
    for key, v, lo in (("n", n, 1), ("m", m, 1), ("p", p, 1), ("d", d, 1), ("seed", seed, 0), ("r_max", r_max, 1)):
        _check_int(key, v, lo)
    _check_int("dim", dim, 2)
    if dim > 3:
        raise _error("dim", dim, "dim must be 2 or 3")
    if d > 62:
        raise _error("d", d, "at most 62 skills (skill vectors are drawn as 64-bit integers)")
    if m > 2**d - 1:
        raise _error("m", m, f"only {2**d - 1} distinct non-zero skill vectors exist with d = {d}")
    if fleet == "specialists":
        if m != d:
            raise _error("m", m, f"the specialists family has one type per skill: m must equal d = {d}")
        if r_max != 1:
            raise _error("r_max", r_max, "the specialists family has binary requirements: r_max must be 1")
    if fleet == "mixed":
        if -(-m // 2) > d:
            raise _error("m", m, f"the mixed family has ceil(m/2) specialist types, one per skill: at most {d}")
        if m - (-(-m // 2)) > 2**d - 1 - d:
            raise _error("m", m, f"the mixed family's other types need two skills or more: only {2**d - 1 - d} "
                                 f"such vectors exist with d = {d}")
    for key, v in (("duration_max", duration_max), ("speed", speed), ("t_limit", t_limit)):
        _check_positive(key, v)
    if counts is None:
        if n % m:
            raise _error("n", n, f"n must be divisible by m = {m} for equal types (or give counts)")
        counts = [n // m] * m
    else:
        counts = list(counts)
        if len(counts) != m:
            raise _error("counts", counts, f"expected m = {m} entries")
        for c in counts:
            _check_int("counts", c, 1)
        if sum(counts) != n:
            raise _error("counts", counts, f"counts must sum to n = {n}")
    if per_type_speeds is None:
        speeds = [float(speed)] * m
    else:
        speeds = [float(s) for s in per_type_speeds]
        if len(speeds) != m:
            raise _error("per_type_speeds", list(per_type_speeds), f"expected m = {m} entries")
        for s in speeds:
            _check_positive("per_type_speeds", s)

    rng = np.random.default_rng(seed)
    # 1. skills (none drawn for specialists).
    skills = _draw_skills(rng, fleet, m, d)
    # 2-3. bases (m, dim) and task positions (p, dim).
    bases = rng.random((m, dim))
    positions = rng.random((p, dim))
    # 4. requirements.
    if fleet == "specialists":
        requirements = [_draw_subset(rng, d) for _ in range(p)]
    else:
        requirements = _draw_in_box(rng, skills, counts, r_max, p)
    # 5. durations in (0, duration_max).
    durations = []
    for _ in range(p):
        while True:
            q = float(rng.random()) * duration_max
            if 0.0 < q < duration_max:
                break
        durations.append(q)

    params: dict[str, Any] = dict(n=n, m=m, p=p, d=d, r_max=r_max, dim=dim, duration_max=float(duration_max),
                                  speed=float(speed), t_limit=float(t_limit))
    if per_type_speeds is not None:
        params["per_type_speeds"] = speeds
    if len(set(counts)) > 1:
        params["counts"] = counts
    if fleet != "paper":  # paper files stay as they were before families existed
        params["fleet"] = fleet
    meta = {"scenario": scenario, "seed": int(seed), "generator": GENERATOR_ID, "params": params}
    return Instance(
        uav_types=tuple(
            UavType(skills=skills[i], base=tuple(float(x) for x in bases[i]), speed=speeds[i], count=counts[i])
            for i in range(m)
        ),
        tasks=tuple(
            Task(position=tuple(float(x) for x in positions[j]), requirement=requirements[j], duration=durations[j])
            for j in range(p)
        ),
        name="" if name is None else name,
        t_limit=float(t_limit),
        meta=meta,
    )


def generate_scenario(name: str, seed: int, /, **overrides: Any) -> Instance:
    """``generate`` with the sizes and fleet family of scenario ``name`` (a key of ``SCENARIOS``).

    Any argument of ``generate`` may be overridden, sizes included; ``name=`` among the
    overrides names the instance (default ``<scenario>-seed<seed>``).
    """
    if name not in SCENARIOS:
        raise _error("scenario", name, f"unknown scenario; known: {', '.join(SCENARIOS)}")
    args = {**asdict(SCENARIOS[name]), "name": f"{name}-seed{seed}", "scenario": name, **overrides}
    return generate(seed=seed, **args)


def _draw_skills(rng: np.random.Generator, fleet: str, m: int, d: int) -> list[tuple[int, ...]]:
    """The m skill vectors of ``fleet`` (step 1 of the module docstring)."""
    if fleet == "specialists":
        return [tuple(int(j == k) for j in range(d)) for k in range(m)]
    ks: list[int] = []
    if fleet == "mixed":
        ks = [1 << int(j) for j in rng.choice(d, size=-(-m // 2), replace=False)]
    while len(ks) < m:  # paper: bit j of a non-zero index k in 1..2^d-1
        k = int(rng.integers(1, 2**d))
        if k not in ks and (fleet == "paper" or k.bit_count() >= 2):
            ks.append(k)
    return [tuple((k >> j) & 1 for j in range(d)) for k in ks]


def _draw_in_box(rng: np.random.Generator, skills: list[tuple[int, ...]], counts: Sequence[int], r_max: int,
                 p: int) -> list[tuple[int, ...]]:
    """Requirements inside the box the whole fleet can cover (paper and mixed)."""
    supply = np.sum(np.array(skills, dtype=np.int64) * np.array(counts, dtype=np.int64)[:, None], axis=0)  # (d,)
    caps = np.minimum(supply, r_max)  # (d,)
    requirements = []
    for _ in range(p):
        while True:
            r = rng.integers(0, caps + 1)  # (d,), entry j in 0..caps[j]
            if r.any():
                break
        requirements.append(tuple(int(x) for x in r))
    return requirements


def _draw_subset(rng: np.random.Generator, d: int) -> tuple[int, ...]:
    """A binary requirement: c uniform in 1..d skills, a uniform c-subset of them (specialists)."""
    c = int(rng.integers(1, d + 1))
    chosen = {int(j) for j in rng.choice(d, size=c, replace=False)}
    return tuple(int(j in chosen) for j in range(d))


def _error(field: str, value: Any, reason: str) -> InputError:
    return InputError(field, value, reason, "generator")


def _check_int(key: str, v: Any, lo: int) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise _error(key, v, f"{key} must be an integer >= {lo}")


def _check_positive(key: str, v: Any) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v) or v <= 0:
        raise _error(key, v, f"{key} must be a finite number > 0")
