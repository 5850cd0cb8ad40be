"""Per-decision latency and quality of the ``policy`` planner, per strategy and scenario
(``scripts/bench_policy.py`` is the entry point).

Latency = wall time of ``planner.decide`` (observation build + forward pass + action
choice), per decision: median, p95 and mean, in milliseconds; and the CPU time of the same
calls (``time.thread_time``), which a loaded machine does not inflate. Also the mean
makespan and task success rate; every schedule validated.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from ..core.config import SimConfig
from ..core.testsets import load_testset
from ..planners import get_planner
from .episodes import InvalidSchedule, TimedPlanner, validated_episode

STRATEGIES = {
    "greedy": {"strategy": "greedy"},
    "sample1": {"strategy": "sample", "n_samples": 1},
    "sample5": {"strategy": "sample", "n_samples": 5},
    "sample10": {"strategy": "sample", "n_samples": 10},
    "sample20": {"strategy": "sample", "n_samples": 20},
    "boltzmann": {"strategy": "boltzmann", "temperature": 1.0},
}


def policy_cct(policy: str | None) -> bool:
    """CCT as the policy (default: the shipped one) was trained, from its config."""
    from ..planners.policy import DEFAULT_POLICY
    from ..policy.checkpoint import load_checkpoint
    return bool((load_checkpoint(policy or DEFAULT_POLICY).train or {}).get("cct", True))


def policy_latency(policy: str | None, scenarios: Sequence[str], strategies: Sequence[str], instances: int,
                   seed: int, cct: bool) -> list[dict]:
    """One row per (scenario, strategy); progress lines on stderr. An invalid schedule
    raises ``SystemExit`` with its line."""
    rows = []
    for sc in scenarios:
        insts = load_testset(sc, instances)
        for name in strategies:
            opts = dict(STRATEGIES[name])
            if policy:
                opts["path"] = policy
            planner = TimedPlanner(get_planner("policy", **opts), clock=time.thread_time)
            ms, succ = [], []
            for inst in insts:
                try:
                    sched, _ = validated_episode(inst, planner, seed, f"{sc} {name}", config=SimConfig(cct=cct))
                except InvalidSchedule as e:
                    raise SystemExit(str(e)) from None
                ms.append(sched.metrics["makespan"])
                succ.append(sched.metrics["success_rate"])
            t = np.array(planner.wall[1:]) * 1e3  # the very first call pays one-off set-up
            cpu = np.array(planner.cpu[1:]) * 1e3
            rows.append({"scenario": sc, "strategy": name, "instances": len(insts), "decisions": len(planner.wall),
                         "latency_ms_median": float(np.median(t)), "latency_ms_p95": float(np.percentile(t, 95)),
                         "latency_ms_mean": float(t.mean()), "cpu_ms_median": float(np.median(cpu)),
                         "cpu_ms_mean": float(cpu.mean()), "makespan": float(np.mean(ms)),
                         "success": float(np.mean(succ)), "makespans": [float(x) for x in ms]})
            print(f"{sc} {name:10s} median {rows[-1]['latency_ms_median']:.2f} ms  p95 {rows[-1]['latency_ms_p95']:.2f} ms"
                  f"  makespan {rows[-1]['makespan']:.2f}  success {rows[-1]['success']:.3f}", file=sys.stderr, flush=True)
    return rows


def print_latency(rows: list[dict], json_path: str | None = None) -> None:
    """The Markdown table of ``policy_latency``'s rows, and the JSON file when asked."""
    print(f"\ntorch imported: {'torch' in sys.modules}\n")
    print("| scenario | strategy | decisions | wall median (ms) | wall p95 (ms) | wall mean (ms) | CPU median (ms) | "
          "CPU mean (ms) | makespan | success |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scenario']} | {r['strategy']} | {r['decisions']} | {r['latency_ms_median']:.2f} | "
              f"{r['latency_ms_p95']:.2f} | {r['latency_ms_mean']:.2f} | {r['cpu_ms_median']:.2f} | {r['cpu_ms_mean']:.2f} | "
              f"{r['makespan']:.2f} | {r['success']:.3f} |")
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps({"rows": rows, "torch_imported": "torch" in sys.modules}, indent=2))
