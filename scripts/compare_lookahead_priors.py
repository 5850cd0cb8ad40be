#!/usr/bin/env python3
"""The look-ahead (base=earliest, its other defaults) with one policy file as prior against
another, on the same confirmation episodes (training seeds 950 000 + k; never the test sets).

    .venv/bin/python scripts/compare_lookahead_priors.py policies/hetuav_policy.npz runs/x/best.npz \
        --scenarios S1,S2,SP --episodes 12

Prints per scenario the mean makespan of each and the paired per-episode difference of the
second to the first (mean +- 2 standard errors).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.core.generator import generate_scenario  # noqa: E402
from hetuav_ros.planners import get_planner, run_episode  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("reference", help="the first prior's policy file")
    ap.add_argument("candidate", help="the second prior's policy file")
    ap.add_argument("--scenarios", default="S1,S2")
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--first-seed", type=int, default=950_000)
    a = ap.parse_args(argv)
    for sc in a.scenarios.split(","):
        t0 = time.time()
        ms = {p: [] for p in (a.reference, a.candidate)}
        for k in range(a.episodes):
            seed = a.first_seed + k
            inst = generate_scenario(sc, seed)
            for p in ms:
                planner = get_planner("lookahead", base="earliest", path=p)
                ms[p].append(run_episode(inst, planner, seed=seed).metrics["makespan"])
        ref, cand = np.array(ms[a.reference]), np.array(ms[a.candidate])
        d = (cand - ref) / ref * 100
        se = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
        print(f"{sc}: {ref.mean():.2f} (reference) {cand.mean():.2f} (candidate), paired {d.mean():+.1f} % "
              f"+- {2 * se:.1f}, {len(d)} episodes, {time.time() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
