#!/usr/bin/env python3
"""Per-decision latency and quality of the ``policy`` planner, per strategy and scenario.

    .venv/bin/python scripts/bench_policy.py                      # shipped policy, S1-S4, 5 instances
    .venv/bin/python scripts/bench_policy.py --policy runs/x/best.npz --instances 50 --json out/bench.json

Runs the first ``--instances`` instances of each fixed test set (evaluation only; the
test sets are never trained on) with each strategy, numpy inference (no torch), BLAS
limited to one thread. Latency = wall time of ``planner.decide`` (observation build +
forward pass + action choice), per decision: median, p95 and mean, in milliseconds; and
the CPU time of the same calls (``time.thread_time``), which a loaded machine does not
inflate (wall time there includes waiting for a core).
Also reports mean makespan and task success rate. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hetuav_ros.bench.policy_latency import STRATEGIES, policy_cct, policy_latency, print_latency  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", default=None, help="policy file (default: the shipped one)")
    ap.add_argument("--scenarios", default="S1,S2,S3,S4")
    ap.add_argument("--strategies", default=",".join(STRATEGIES), help=f"comma list of {', '.join(STRATEGIES)}")
    ap.add_argument("--instances", type=int, default=5, help="first K instances of each test set")
    ap.add_argument("--seed", type=int, default=0, help="episode seed")
    ap.add_argument("--json", default=None, help="write the results here too")
    ap.add_argument("--cct", default=None, action=argparse.BooleanOptionalAction,
                    help="CCT on or off in the simulator (default: as the policy was trained, from its config)")
    args = ap.parse_args(argv)
    cct = policy_cct(args.policy) if args.cct is None else args.cct
    rows = policy_latency(args.policy, args.scenarios.split(","), args.strategies.split(","), args.instances,
                          args.seed, cct)
    print_latency(rows, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
