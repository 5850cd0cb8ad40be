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
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hetuav_ros.core.testsets import load_testset  # noqa: E402
from hetuav_ros.core.validate import validate_schedule  # noqa: E402
from hetuav_ros.core.config import SimConfig  # noqa: E402
from hetuav_ros.planners import get_planner, run_episode  # noqa: E402

STRATEGIES = {
    "greedy": {"strategy": "greedy"},
    "sample1": {"strategy": "sample", "n_samples": 1},
    "sample5": {"strategy": "sample", "n_samples": 5},
    "sample10": {"strategy": "sample", "n_samples": 10},
    "sample20": {"strategy": "sample", "n_samples": 20},
    "boltzmann": {"strategy": "boltzmann", "temperature": 1.0},
}


class Timed:
    """Wraps a planner and records the wall time of each ``decide``."""

    def __init__(self, planner):
        self.p = planner
        self.name, self.kind = planner.name, planner.kind
        self.times: list[float] = []
        self.cpu: list[float] = []

    def reset(self, instance, seed):
        self.p.reset(instance, seed)

    def settings(self):
        return self.p.settings()

    def decide(self, view):
        c0, t0 = time.thread_time(), time.perf_counter()
        a = self.p.decide(view)
        self.times.append(time.perf_counter() - t0)
        self.cpu.append(time.thread_time() - c0)
        return a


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
    cct = args.cct
    if cct is None:
        from hetuav_ros.policy.checkpoint import load_checkpoint
        from hetuav_ros.planners.policy import DEFAULT_POLICY
        cct = bool((load_checkpoint(args.policy or DEFAULT_POLICY).train or {}).get("cct", True))
    rows = []
    for sc in args.scenarios.split(","):
        insts = load_testset(sc, args.instances)
        for name in args.strategies.split(","):
            opts = dict(STRATEGIES[name])
            if args.policy:
                opts["path"] = args.policy
            planner = Timed(get_planner("policy", **opts))
            ms, succ = [], []
            for inst in insts:
                sched = run_episode(inst, planner, seed=args.seed, config=SimConfig(cct=cct))
                errs = validate_schedule(inst, sched)
                if errs:
                    raise SystemExit(f"{sc} {name} {inst.name}: invalid schedule: {errs[0]}")
                ms.append(sched.metrics["makespan"])
                succ.append(sched.metrics["success_rate"])
            t = np.array(planner.times[1:]) * 1e3  # the very first call pays one-off set-up
            cpu = np.array(planner.cpu[1:]) * 1e3
            rows.append({"scenario": sc, "strategy": name, "instances": len(insts), "decisions": len(planner.times),
                         "latency_ms_median": float(np.median(t)), "latency_ms_p95": float(np.percentile(t, 95)),
                         "latency_ms_mean": float(t.mean()), "cpu_ms_median": float(np.median(cpu)),
                         "cpu_ms_mean": float(cpu.mean()), "makespan": float(np.mean(ms)),
                         "success": float(np.mean(succ)), "makespans": [float(x) for x in ms]})
            print(f"{sc} {name:10s} median {rows[-1]['latency_ms_median']:.2f} ms  p95 {rows[-1]['latency_ms_p95']:.2f} ms"
                  f"  makespan {rows[-1]['makespan']:.2f}  success {rows[-1]['success']:.3f}", file=sys.stderr, flush=True)
    print(f"\ntorch imported: {'torch' in sys.modules}\n")
    print("| scenario | strategy | decisions | wall median (ms) | wall p95 (ms) | wall mean (ms) | CPU median (ms) | "
          "CPU mean (ms) | makespan | success |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scenario']} | {r['strategy']} | {r['decisions']} | {r['latency_ms_median']:.2f} | "
              f"{r['latency_ms_p95']:.2f} | {r['latency_ms_mean']:.2f} | {r['cpu_ms_median']:.2f} | {r['cpu_ms_mean']:.2f} | "
              f"{r['makespan']:.2f} | {r['success']:.3f} |")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"rows": rows, "torch_imported": "torch" in sys.modules}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
