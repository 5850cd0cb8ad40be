"""Measurements of the look-ahead planner: decision cost, makespan against budget, ablation.

``scripts/bench_lookahead.py`` is the entry point. Every figure is measured side by side in
one run on one machine (absolute times on these machines vary several-fold between days):

- ``cost``: the CPU time of each decision (``time.process_time``: every thread of the
  process; the planner starts no other process) of each planner spec on the same episodes,
  mean and p95, and the ratio of each to the first spec (the policy's greedy decision).
- ``budget``: mean makespan of ``lookahead:budget=B`` for each B, per scenario, and a plot.
- ``ablation``: the same episodes under several specs (policy prior and base against a
  uniform prior and a heuristic base at the same budget).
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ..core.testsets import make_testset_instance, testset_name
from ..planners.episode import run_episode
from ..planners.spec import parse_spec, planner_from_spec
from .episodes import TimedPlanner


@dataclass
class SpecRuns:
    spec: str
    makespan: list[float] = field(default_factory=list)
    success: list[float] = field(default_factory=list)
    decision_cpu: list[float] = field(default_factory=list)
    """CPU seconds of every decision, all episodes."""
    start_cpu: list[float] = field(default_factory=list)
    """CPU seconds of the planner's work at each episode's start (``reset``: base=plan's GA)."""
    uavs: list[int] = field(default_factory=list)
    """UAVs of each episode."""

    def row(self) -> dict:
        cpu = np.asarray(self.decision_cpu) * 1e3
        start = np.asarray(self.start_cpu) * 1e3
        # the start's work charged to the decisions: once per mission (one process, or the
        # UAVs of one host sharing a plan cache) and once per UAV (every UAV makes it)
        once = (cpu.sum() + start.sum()) / cpu.size
        each = (cpu.sum() + (start * np.asarray(self.uavs)).sum()) / cpu.size
        return {"spec": self.spec, "episodes": len(self.makespan), "makespan": float(np.mean(self.makespan)),
                "success": float(np.mean(self.success)), "decisions": int(cpu.size),
                "cpu_ms_mean": float(cpu.mean()), "cpu_ms_p95": float(np.percentile(cpu, 95)),
                "start_cpu_s_mean": float(start.mean() / 1e3), "cpu_ms_mean_start_once": float(once),
                "cpu_ms_mean_start_per_uav": float(each)}


def run_specs(scenario: str, instances: Sequence[int], specs: Sequence[str], seed: int = 0,
              progress=None) -> list[SpecRuns]:
    """Each spec on each instance of ``scenario``'s test set (episode seed ``seed``), the
    specs alternating instance by instance so that machine load hits them alike."""
    out = [SpecRuns(s) for s in specs]
    for k in instances:
        inst = make_testset_instance(scenario, k)
        for runs in out:
            timed = TimedPlanner(planner_from_spec(runs.spec))
            s = run_episode(inst, timed, seed=seed)
            runs.makespan.append(float(s.metrics["makespan"]))
            runs.success.append(float(s.metrics["success_rate"]))
            runs.decision_cpu.extend(timed.cpu)
            runs.start_cpu.append(sum(timed.reset_cpu))
            runs.uavs.append(inst.n)
            if progress is not None:
                progress(f"{testset_name(scenario, k)} {runs.spec}: makespan {s.metrics['makespan']:.2f}")
    return out


def cost_table(rows: list[dict]) -> str:
    """Markdown: per spec, episodes, mean makespan, decisions, CPU per decision (mean, p95)
    and both as a ratio to the first row's."""
    ref = rows[0]
    lines = ["| spec | episodes | mean makespan | decisions | CPU/decision mean [ms] | p95 [ms] | "
             "mean / first | p95 / first | start CPU per mission [s] | mean with the start once / per UAV [ms] "
             "| / first |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        once, each = r.get("cpu_ms_mean_start_once", r["cpu_ms_mean"]), r.get("cpu_ms_mean_start_per_uav",
                                                                               r["cpu_ms_mean"])
        lines.append(f"| `{r['spec']}` | {r['episodes']} | {r['makespan']:.2f} | {r['decisions']} | "
                     f"{r['cpu_ms_mean']:.2f} | {r['cpu_ms_p95']:.2f} | "
                     f"{r['cpu_ms_mean'] / ref['cpu_ms_mean']:.1f}x | {r['cpu_ms_p95'] / ref['cpu_ms_p95']:.1f}x | "
                     f"{r.get('start_cpu_s_mean', 0.0):.2f} | {once:.2f} / {each:.2f} | "
                     f"{once / ref['cpu_ms_mean']:.1f}x / {each / ref['cpu_ms_mean']:.1f}x |")
    return "\n".join(lines)


def plot_budget(results: dict[str, dict[int, float]], path: Path, default: int | None = None) -> None:
    """Mean makespan against budget (log x), one line per scenario; ``default``: the default
    budget, marked by a dashed line."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4))
    for scenario, by_budget in sorted(results.items()):
        b = sorted(by_budget)
        ax.plot(b, [by_budget[x] for x in b], marker="o", label=scenario)
    if default is not None:
        ax.axvline(default, color="grey", linestyle="--", linewidth=1, label=f"default ({default})")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("budget (play-outs per decision)")
    ax.set_ylabel("mean makespan")
    ax.set_title("lookahead: mean makespan against budget")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def budget_means(rows: Sequence[dict]) -> dict[str, dict[int, float]]:
    """{scenario: {budget: mean makespan}} of ``budget`` rows (``results.json``; each row's
    spec names its ``budget=K``; rows of other specs, the reference's, are left out)."""
    out: dict[str, dict[int, float]] = {}
    for r in rows:
        options = parse_spec(r["spec"]).options
        if "budget" in options:
            out.setdefault(r["scenario"], {})[int(options["budget"])] = float(r["makespan"])
    return out


def write_json(path: Path, data) -> None:
    from ..core.atomic import write_text_atomic
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(data, indent=1))


def plot_comparison(csvs: Sequence[Path], planners: Sequence[str], out: Path,
                    scenarios: Sequence[str] = ("S1", "S2", "S3", "S4")) -> list[Path]:
    """One box plot per scenario of ``planners`` (results.csv labels, first one first) read
    from several ``hetuav bench`` results files: ``makespan_box_<S>.png`` in ``out``. A run
    (planner, scenario, instance, seed) found in several files is taken from the first."""
    from .report import plot_makespan_boxes, planner_label
    from .results import read_results

    rows, seen = [], set()
    for f in csvs:
        for r in read_results(f):
            key = (planner_label(r), r["scenario"], r["instance"], r["seed"])
            if key[0] in planners and key not in seen:
                seen.add(key)
                rows.append(r)
    written = []
    for s in scenarios:
        rs = [r for r in rows if r["scenario"] == s]
        labels = [p for p in planners if any(planner_label(r) == p for r in rs)]
        if labels:
            n = len({r["instance"] for r in rs})
            written.append(plot_makespan_boxes(rs, labels, out / f"makespan_box_{s}.png",
                                               title=f"{s}: makespan, {n} instances"))
    return written


def others_state_cost(scenario: str, instances: Sequence[int], budget: int = 4, seed: int = 0,
                      progress=None) -> dict[str, list[float]]:
    """What not knowing the others' LSTM states costs ``base=policy``: the same episodes with
    the others starting fresh in every play-out (what a UAV node can do) and with their true
    states (possible only here, where one planner object holds every UAV's state)."""
    from ..planners.lookahead import LookaheadPlanner

    class TrueStates(LookaheadPlanner):
        def _playout_actor(self, u: int):
            other = copy.copy(self.policy)
            other.h, other.c = self.policy.h.copy(), self.policy.c.copy()
            other.builders = [copy.copy(b) for b in self.policy.builders]
            return other

    out: dict[str, list[float]] = {"fresh": [], "true": []}
    for k in instances:
        inst = make_testset_instance(scenario, k)
        for name, cls in (("fresh", LookaheadPlanner), ("true", TrueStates)):
            s = run_episode(inst, cls(budget=budget, base="policy", prior="policy"), seed=seed)
            out[name].append(float(s.metrics["makespan"]))
            if progress is not None:
                progress(f"{testset_name(scenario, k)} others {name}: makespan {s.metrics['makespan']:.2f}")
    return out
