"""Policies compared on fresh validation episodes (training seeds, never test sets): the
episodes' options, the paired difference, and the comparison table.

``scripts/compare_policies.py`` and ``scripts/bench_rollout_teacher.py`` are the entry points.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from ..core.generator import generate_scenario
from ..core.testsets import SCENARIOS, TRAINING_SEED_LIMIT
from ..planners.episode import run_episode


def ci95_half_width(a: np.ndarray) -> float:
    """The 95 % half-width (Student t) of the mean of ``a``; NaN for fewer than 2 values."""
    from scipy import stats

    return float(stats.t.ppf(0.975, len(a) - 1) * a.std(ddof=1) / np.sqrt(len(a))) if len(a) > 1 else float("nan")


def paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean of (b - a) / mean(a) in percent, and its 95 % half-width."""
    rel = (b - a) / a.mean() * 100.0
    return float(rel.mean()), ci95_half_width(rel)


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


def write_json(path: str | None, data) -> None:
    if path:
        from ..core.atomic import write_text_atomic
        write_text_atomic(Path(path), json.dumps(data, indent=1))


def compare_policies(paths: Sequence[str], planners: Sequence, scenarios: Sequence[str], seeds: range,
                     json_path: str | None = None) -> int:
    """Greedy inference of each policy (``planners``, one per path) on ``seeds`` of each
    scenario; prints the Markdown table, the difference paired to the first policy."""
    out: dict[str, dict[str, list[float]]] = {}
    print(f"{len(seeds)} episodes per scenario, seeds {seeds[0]}-{seeds[-1]}, greedy inference; "
          f"difference: paired, to {paths[0]}")
    print("| policy | " + " | ".join(scenarios) + " | mean | " + " | ".join(f"{s} vs first" for s in scenarios) + " |")
    print("|---" * (2 + 2 * len(scenarios)) + "|")
    for path, planner in zip(paths, planners):
        t0 = time.perf_counter()
        ms, ok = {}, []
        for sc in scenarios:
            runs = [run_episode(generate_scenario(sc, s), planner, seed=s).metrics for s in seeds]
            ms[sc] = np.array([m["makespan"] for m in runs])
            ok += [m["success_rate"] for m in runs]
        out[path] = {sc: v.tolist() for sc, v in ms.items()}
        ref = {sc: np.array(v) for sc, v in out[paths[0]].items()}
        diffs = ["-" if path == paths[0] else "{:+.1f} % ± {:.1f}".format(*paired(ref[sc], ms[sc])) for sc in scenarios]
        print(f"| {path} | " + " | ".join(f"{ms[sc].mean():.2f}" for sc in scenarios)
              + f" | {np.mean([ms[sc].mean() for sc in scenarios]):.2f} | " + " | ".join(diffs) + " |", flush=True)
        if min(ok) < 1.0:
            print(f"  {path}: success below 1 on {sum(1 for x in ok if x < 1)} episodes", flush=True)
        print(f"  ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    write_json(json_path, {"seeds": list(seeds), "makespan": out})
    return 0


def rollout_teacher_table(policy: str, k: int, min_prob: float, scenarios: Sequence[str], seeds: range,
                          json_path: str | None = None) -> int:
    """Greedy inference of ``policy`` against missions whose every decision follows
    ``training.improve.RolloutTeacher(k, min_prob)``; prints the Markdown table."""
    from ..core.errors import InputError
    from ..planners import get_planner
    from ..policy.numpy_policy import load_policy
    from ..training.improve import RolloutTeacher, rollout_episode

    try:
        teacher = RolloutTeacher(k, min_prob)
        net = load_policy(policy)
        planner = get_planner("policy", path=policy, strategy="greedy")
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{policy}, {len(seeds)} episodes per scenario (seeds {seeds[0]}-{seeds[-1]}), teacher k={k} "
          f"min_prob={min_prob}")
    print("| scenario | greedy | teacher | difference | success (teacher) | decisions changed | s per mission |")
    print("|---|---|---|---|---|---|---|")
    out = {}
    for sc in scenarios:
        g, r, ok, changed, decisions, secs = [], [], [], 0, 0, []
        for s in seeds:
            inst = generate_scenario(sc, s)
            g.append(run_episode(inst, planner, seed=s).metrics["makespan"])
            t0 = time.perf_counter()
            m, st = rollout_episode(inst, net, s, teacher)
            secs.append(time.perf_counter() - t0)
            r.append(m["makespan"])
            ok.append(m["success_rate"])
            changed += st["changed"]
            decisions += st["decisions"]
        g, r = np.array(g), np.array(r)
        d, half = paired(g, r)
        out[sc] = {"greedy": g.tolist(), "teacher": r.tolist(), "changed": changed, "decisions": decisions}
        print(f"| {sc} | {g.mean():.2f} | {r.mean():.2f} | {d:+.1f} % ± {half:.1f} | {np.mean(ok):.3f} | "
              f"{changed}/{decisions} | {np.mean(secs):.1f} |", flush=True)
    write_json(json_path, {"policy": policy, "k": k, "min_prob": min_prob, "seeds": list(seeds), "results": out})
    return 0
