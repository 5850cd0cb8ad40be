#!/usr/bin/env python3
"""How much the rollout teacher improves on a policy: the ceiling of imitating it.

    .venv/bin/python scripts/bench_rollout_teacher.py policies/hetuav_policy.npz \
        --scenarios S1,S2,S3 --episodes 16 --k 3 --min-prob 0.02

On generated instances with TRAINING seeds ``--first-seed`` + k (default 950 000 + k, the
confirmation seeds of ``compare_policies.py``; never test sets), runs greedy inference of
the policy and the mission in which every decision follows ``training.improve.RolloutTeacher``
(centralised look-ahead: the policy's top-k actions each played out greedily). Prints the
mean makespans, the paired difference (mean +- 95 % half-width), how many decisions the
teacher changed, and the seconds per mission.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.bench.validation import add_episode_args, episode_args, rollout_teacher_table  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("policy")
    add_episode_args(ap, 16)
    ap.add_argument("--k", type=int, default=3)
    ap.add_argument("--min-prob", type=float, default=0.02)
    a = ap.parse_args(argv)
    scenarios, seeds = episode_args(ap, a)
    return rollout_teacher_table(a.policy, a.k, a.min_prob, scenarios, seeds, a.json)


if __name__ == "__main__":
    sys.exit(main())
