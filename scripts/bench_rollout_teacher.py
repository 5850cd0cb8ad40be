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
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from compare_policies import add_episode_args, episode_args, paired  # noqa: E402

from hetuav_ros.core.errors import InputError  # noqa: E402
from hetuav_ros.core.generator import generate_scenario  # noqa: E402
from hetuav_ros.planners import get_planner, run_episode  # noqa: E402
from hetuav_ros.training.improve import RolloutTeacher, rollout_episode  # noqa: E402
from hetuav_ros.policy.numpy_policy import load_policy  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("policy")
    add_episode_args(ap, 16)
    ap.add_argument("--k", type=int, default=3)
    ap.add_argument("--min-prob", type=float, default=0.02)
    a = ap.parse_args(argv)
    scenarios, seeds = episode_args(ap, a)
    try:
        teacher = RolloutTeacher(a.k, a.min_prob)
        net = load_policy(a.policy)
        planner = get_planner("policy", path=a.policy, strategy="greedy")
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{a.policy}, {a.episodes} episodes per scenario (seeds {seeds[0]}-{seeds[-1]}), teacher k={a.k} "
          f"min_prob={a.min_prob}")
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
    if a.json:
        from hetuav_ros.core.atomic import write_text_atomic
        write_text_atomic(Path(a.json), json.dumps({"policy": a.policy, "k": a.k, "min_prob": a.min_prob,
                                                    "seeds": list(seeds), "results": out}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
