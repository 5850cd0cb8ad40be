#!/usr/bin/env python3
"""Micro-benchmark: per-decision cost of the simulator and the observation builder.

Runs the greedy planner (``get_planner("greedy")``) through the simulator on instances of
scenarios S1..S4 (``generator.generate_scenario``), building every decision's observation
with one ``ObservationBuilder`` per UAV (as the training env does), and reports the mean
microseconds per decision split into

- ``sim``: ``sim.view()`` + ``sim.act(a)`` (the simulator's share of a decision),
- ``obs``: ``ObservationBuilder.build(view)``,
- ``plan``: ``planner.decide(view)`` (greedy; not part of the target),

plus decisions per episode, simulator construction and ``sim.schedule()`` (metrics) per
episode, and machine information. Targets (sim + obs per decision): <= 250 us on S2 and
<= 1000 us on S4.

    python3 scripts/bench_sim.py                      # all scenarios, 20 episodes each
    python3 scripts/bench_sim.py -s S4 -e 50 --json out.json
    python3 scripts/bench_sim.py --profile S4         # cProfile of sim + obs on S4
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.bench.sim_cost import bench, machine_info, profile  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-s", "--scenarios", nargs="+", default=["S1", "S2", "S3", "S4"])
    ap.add_argument("-e", "--episodes", type=int, default=20)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--window", type=int, default=6)
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument("--profile", metavar="SCENARIO", help="cProfile this scenario instead of benchmarking")
    ap.add_argument("--top", type=int, default=30)
    args = ap.parse_args(argv)
    info = machine_info()
    print("machine: " + ", ".join(f"{k}={v}" for k, v in info.items()))
    if args.profile:
        profile(args.profile, args.episodes, args.seed0, args.window, args.top)
        return 0
    results = []
    print(f"{'scen':4} {'n,p,d':>9} {'dec/ep':>7} {'sim us':>8} {'obs us':>8} {'sim+obs':>8} {'plan us':>8} "
          f"{'setup ms':>8} {'sched ms':>8} {'target':>7}")
    for name in args.scenarios:
        r = bench(name, args.episodes, args.seed0, args.window)
        results.append(r)
        u, e = r["us_per_decision"], r["ms_per_episode"]
        tgt = "" if "target_us" not in r else f"{'OK' if r['meets_target'] else 'MISS'} {r['target_us']:.0f}"
        print(f"{name:4} {','.join(map(str, r['n_p_d'])):>9} {r['decisions_per_episode']:7.1f} {u['sim']:8.1f} "
              f"{u['obs']:8.1f} {u['sim+obs']:8.1f} {u['plan']:8.1f} {e['setup']:8.2f} {e['schedule']:8.2f} {tgt:>7}")
    if args.json:
        args.json.write_text(json.dumps({"machine": info, "results": results}, indent=2))
    return 0 if all(r.get("meets_target", True) for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
