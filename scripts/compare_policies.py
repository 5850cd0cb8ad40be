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
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.bench.validation import add_episode_args, compare_policies, episode_args  # noqa: E402
from hetuav_ros.core.errors import InputError  # noqa: E402
from hetuav_ros.planners import get_planner  # noqa: E402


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
    return compare_policies(a.policies, planners, scenarios, seeds, a.json)


if __name__ == "__main__":
    sys.exit(main())
