#!/usr/bin/env python3
"""Compare two sets of ``scripts/bench_transports.py`` result files, mission by mission.

    .venv/bin/python scripts/compare_transport_runs.py \\
        --new docs/results/swarm-s4-policy/lease085_after_*.json \\
        --old docs/results/swarm-s4-policy/lease085_before_*.json

Each ``--new`` file is paired with the ``--old`` file in the same position (run them
alternately, so that a pair saw the same machine load), and within a pair the missions
are paired by seed and transport. Prints, per set, the median and range of the p99 and
p50 free -> world received latency, the mission wall time and the discovery time, how
many missions had a p99 over the 50 ms target, which were incomplete or lost a UAV; then
the paired p99 differences (new - old).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.core.files import read_json  # noqa: E402

TARGET_P99_MS = 50.0


def load(paths: list[str]) -> list[dict]:
    sets = []
    for p in paths:
        try:
            data = read_json(p, "results")  # the bounded reader: regular files only, a size cap
            runs = data["runs"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            sys.exit(f"compare_transport_runs: {p}: not a bench_transports result file ({e})")
        sets.append({(r["seed"], r.get("label", r["transport"])): r for r in runs})
    return sets


def describe(name: str, sets: list[dict]) -> None:
    runs = [r for s in sets for r in s.values()]
    if not runs:
        print(f"{name}: no missions")
        return

    def col(f):
        xs = [f(r) for r in runs]
        return f"median {statistics.median(xs):.1f} ({min(xs):.1f}-{max(xs):.1f})"

    p99 = lambda r: r["latency_free_to_received_ms"]["p99"]  # noqa: E731
    print(f"{name}: {len(runs)} missions; p99 free -> received {col(p99)} ms, "
          f"over {TARGET_P99_MS:.0f} ms: {sum(p99(r) > TARGET_P99_MS for r in runs)}; "
          f"p50 {col(lambda r: r['latency_free_to_received_ms']['median'])} ms; "
          f"mission wall {col(lambda r: r['mission_wall_s'])} s; "
          f"discovery {col(lambda r: r['discovery_from_launch_s'])} s; "
          f"incomplete: {sum(not r['mission_complete'] for r in runs)}; "
          f"UAVs failed: {[(k[0], list(r['failures_noticed'])) for s in sets for k, r in s.items() if r['failures_noticed']]}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--new", nargs="+", required=True, help="result files of the changed code")
    ap.add_argument("--old", nargs="+", required=True, help="result files of the baseline, in the same order")
    args = ap.parse_args(argv)
    if len(args.new) != len(args.old):
        ap.error(f"--new has {len(args.new)} files, --old {len(args.old)}: they are paired by position")
    new, old = load(args.new), load(args.old)
    describe("new", new)
    describe("old", old)
    diffs = [n[k]["latency_free_to_received_ms"]["p99"] - o[k]["latency_free_to_received_ms"]["p99"]
             for n, o in zip(new, old) for k in n if k in o]
    if diffs:
        print(f"paired p99 difference new - old: mean {statistics.mean(diffs):+.1f} ms, "
              f"{sum(d < 0 for d in diffs)} of {len(diffs)} lower: {[round(d, 1) for d in diffs]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
