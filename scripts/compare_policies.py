#!/usr/bin/env python3
"""Policy files compared on the same fresh validation episodes (model selection, never test sets).

    .venv/bin/python scripts/compare_policies.py policies/hetuav_policy.npz runs/x/best.npz \
        --scenarios S1,S2,S3 --episodes 48

Greedy inference of each policy on generated instances with TRAINING seeds
``--first-seed`` + k (default 950 000 + k: the confirmation seeds, apart from the 900 000 + k
that training evaluates on while it selects ``best.npz``). Prints, per scenario, the mean
makespan, the success rate, and the paired per-instance difference to the FIRST policy
(mean +- 95 % half-width, Student t), so a candidate is shipped on evidence rather than on
the validation score that selected it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.core.errors import InputError  # noqa: E402
from hetuav_ros.core.generator import generate_scenario  # noqa: E402
from hetuav_ros.core.testsets import SCENARIOS, TRAINING_SEED_LIMIT  # noqa: E402
from hetuav_ros.planners import get_planner, run_episode  # noqa: E402


def paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean of (b - a) / mean(a) in percent, and its 95 % half-width."""
    rel = (b - a) / a.mean() * 100.0
    half = float(stats.t.ppf(0.975, len(rel) - 1) * rel.std(ddof=1) / np.sqrt(len(rel))) if len(rel) > 1 else float("nan")
    return float(rel.mean()), half


def add_episode_args(ap: argparse.ArgumentParser, episodes: int) -> None:
    """--scenarios, --episodes, --first-seed, --json: which validation episodes to run."""
    ap.add_argument("--scenarios", default="S1,S2,S3")
    ap.add_argument("--episodes", type=int, default=episodes, help="episodes per scenario")
    ap.add_argument("--first-seed", type=int, default=950_000)
    ap.add_argument("--json", help="write the per-episode results here too")


def episode_args(ap: argparse.ArgumentParser, a: argparse.Namespace) -> tuple[list[str], range]:
    """(scenarios, seeds) from ``add_episode_args``' options; a bad one is ``ap.error``."""
    scenarios = [s.strip() for s in a.scenarios.split(",") if s.strip()]
    for s in scenarios:
        if s not in SCENARIOS:
            ap.error(f"--scenarios: unknown scenario {s!r}; known: {', '.join(SCENARIOS)}")
    if a.episodes < 2:
        ap.error(f"--episodes: {a.episodes}: need at least 2 for an interval")
    seeds = range(a.first_seed, a.first_seed + a.episodes)
    if a.first_seed < 0 or seeds[-1] >= TRAINING_SEED_LIMIT:
        ap.error(f"--first-seed/--episodes: seeds must lie in [0, {TRAINING_SEED_LIMIT}) (test-set seeds are never used)")
    return scenarios, seeds


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("policies", nargs="+", help="policy files; the first is the reference")
    add_episode_args(ap, 48)
    a = ap.parse_args(argv)
    scenarios, seeds = episode_args(ap, a)
    try:
        planners = [get_planner("policy", path=p, strategy="greedy") for p in a.policies]
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out: dict[str, dict[str, list[float]]] = {}
    print(f"{a.episodes} episodes per scenario, seeds {seeds[0]}-{seeds[-1]}, greedy inference; "
          f"difference: paired, to {a.policies[0]}")
    print("| policy | " + " | ".join(scenarios) + " | mean | " + " | ".join(f"{s} vs first" for s in scenarios) + " |")
    print("|---" * (2 + 2 * len(scenarios)) + "|")
    for path, planner in zip(a.policies, planners):
        t0 = time.perf_counter()
        ms, ok = {}, []
        for sc in scenarios:
            runs = [run_episode(generate_scenario(sc, s), planner, seed=s).metrics for s in seeds]
            ms[sc] = np.array([m["makespan"] for m in runs])
            ok += [m["success_rate"] for m in runs]
        out[path] = {sc: v.tolist() for sc, v in ms.items()}
        ref = {sc: np.array(v) for sc, v in out[a.policies[0]].items()}
        diffs = ["-" if path == a.policies[0] else "{:+.1f} % ± {:.1f}".format(*paired(ref[sc], ms[sc])) for sc in scenarios]
        print(f"| {path} | " + " | ".join(f"{ms[sc].mean():.2f}" for sc in scenarios)
              + f" | {np.mean([ms[sc].mean() for sc in scenarios]):.2f} | " + " | ".join(diffs) + " |", flush=True)
        if min(ok) < 1.0:
            print(f"  {path}: success below 1 on {sum(1 for x in ok if x < 1)} episodes", flush=True)
        print(f"  ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    if a.json:
        from hetuav_ros.core.atomic import write_text_atomic
        write_text_atomic(Path(a.json), json.dumps({"seeds": list(seeds), "makespan": out}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
