"""The fixed test sets: 50 instances per scenario in ``data/testsets/<S>/<S>-<kkk>.json``.

Instance k of scenario S (index i = 1..5 for S1, S2, S3, S4, SP: its place in
``SCENARIOS``) is ``generate_scenario(S, seed)`` with seed = 1_000_000 * i + k, named
``<S>-<kkk>``; SP's seeds are 5_000_000..5_000_049. Training must draw its seeds below
``TRAINING_SEED_LIMIT`` so that it never sees a test instance. ``scripts/make_testsets.py``
writes (or checks) the files.
"""

from __future__ import annotations

from pathlib import Path

from .errors import InputError
from .generator import SCENARIOS, generate_scenario
from .instance_io import load_instance
from .model import Instance

TESTSET_DIR = Path(__file__).resolve().parents[2] / "data" / "testsets"
TESTSET_SIZE = 50
TRAINING_SEED_LIMIT = 1_000_000
"""Training seeds are in [0, TRAINING_SEED_LIMIT); test-set seeds start at 1_000_000."""


def _index(scenario: str) -> int:
    if scenario not in SCENARIOS:
        raise InputError("scenario", scenario, f"unknown scenario; known: {', '.join(SCENARIOS)}", "testsets")
    return list(SCENARIOS).index(scenario) + 1


def testset_seed(scenario: str, k: int) -> int:
    """Seed of instance k (0 <= k < TESTSET_SIZE) of ``scenario``: 1_000_000 * (1..5) + k."""
    if not 0 <= k < TESTSET_SIZE:
        raise InputError("k", k, f"test-set instances are numbered 0..{TESTSET_SIZE - 1}", "testsets")
    return TRAINING_SEED_LIMIT * _index(scenario) + k


def testset_name(scenario: str, k: int) -> str:
    """``S2``, 7 -> ``S2-007``."""
    return f"{scenario}-{k:03d}"


def make_testset_instance(scenario: str, k: int) -> Instance:
    """Instance k of the test set of ``scenario``, generated from its seed (what the file holds)."""
    return generate_scenario(scenario, testset_seed(scenario, k), name=testset_name(scenario, k))


def testset_path(scenario: str, k: int, root: Path = TESTSET_DIR) -> Path:
    return root / scenario / f"{testset_name(scenario, k)}.json"


def testset_paths(scenario: str) -> list[Path]:
    """The files of the test set of ``scenario``, in order k = 0..49; all must exist."""
    paths = [testset_path(scenario, k) for k in range(TESTSET_SIZE)]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise InputError("testset", str(missing[0]), f"{len(missing)} file(s) missing; run scripts/make_testsets.py", "testsets")
    return paths


def load_testset(scenario: str, limit: int | None = None) -> list[Instance]:
    """The instances of the test set of ``scenario`` (the first ``limit`` if given)."""
    paths = testset_paths(scenario)
    return [load_instance(p) for p in (paths if limit is None else paths[:limit])]
