"""What a sweep writes besides ``results.csv``: ``summary.md`` (mean and std of every metric
and the solve time, per configuration, scenario and planner), makespan box plots, one Gantt
chart per scenario and planner, and the robustness tables and plots.

Statistics are over the runs that produced a valid schedule (``valid`` True, no error);
std is the sample standard deviation (ddof = 1; 0 for a single run). Boolean metrics
(timeout, deadlock) show the fraction of runs. Every figure is drawn with matplotlib's
object API on an Agg canvas and written atomically.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

from ..core.metrics import METRICS
from ..core.atomic import replacing
from .results import typed, write_text_atomic

PERTURBATION_COLUMNS = ("failure_prob", "param_variation", "dynamic_rate")
EXTRA_STATS: list[tuple[str, str]] = [
    ("solve_time", "planner time per run (planning, re-planning and decisions), seconds"),
    ("replans", "re-plans after invalidating events (offline planners under perturbations)"),
    ("lower_bound", "CP-SAT's proven lower bound on the makespan"),
    ("gap_to_best", "makespan / best known makespan of the instance - 1 (instances with a CP-SAT run)"),
    ("gap_to_lb", "makespan / CP-SAT lower bound - 1"),
]


# ---- rows ---------------------------------------------------------------------------------
def ok(row: dict[str, str]) -> bool:
    """A run with a valid schedule (its metrics count)."""
    return row.get("valid") == "True" and not row.get("error")


def planner_label(row: dict[str, str]) -> str:
    """The planner spec of a row (``ga:n_gen=50``): how tables and plots name a planner."""
    return row["planner"]


def file_label(spec: str) -> str:
    """A planner spec as part of a file name: ``online:ga:n_gen=10`` -> ``online-ga-n_gen=10``."""
    return re.sub(r"[^A-Za-z0-9_.=+-]+", "-", spec).strip("-")


@dataclass(frozen=True, order=True)
class Config:
    """A sweep configuration: perturbation levels and CCT."""

    failure_prob: float = 0.0
    param_variation: float = 0.0
    dynamic_rate: float = 0.0
    cct: bool = True

    @classmethod
    def of(cls, row: dict[str, str]) -> "Config":
        return cls(*(float(typed(c, row.get(c, "")) or 0.0) for c in PERTURBATION_COLUMNS),
                   cct=row.get("cct", "True") != "False")

    @property
    def nominal(self) -> bool:
        return not (self.failure_prob or self.param_variation or self.dynamic_rate)

    def sort_key(self) -> tuple:
        """Nominal first, CCT on first, then by the first perturbed factor and its levels."""
        levels = [getattr(self, c) for c in PERTURBATION_COLUMNS]
        first = next((i for i, x in enumerate(levels) if x), -1)
        return (not self.nominal, not self.cct, first, *levels)

    def title(self) -> str:
        pert = "no perturbation" if self.nominal else ", ".join(
            f"{c} {getattr(self, c):g}" for c in PERTURBATION_COLUMNS if getattr(self, c))
        return f"{pert}, CCT {'on' if self.cct else 'off'}"


def values(rows: Iterable[dict[str, str]], column: str) -> list[float]:
    out = []
    for r in rows:
        v = typed(column, r.get(column, ""))
        if isinstance(v, bool):
            out.append(1.0 if v else 0.0)
        elif isinstance(v, (int, float)) and math.isfinite(v):
            out.append(float(v))
    return out


def mean_std(xs: Sequence[float]) -> tuple[float, float] | None:
    if not xs:
        return None
    m = sum(xs) / len(xs)
    s = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1)) if len(xs) > 1 else 0.0
    return m, s


def fmt(x: float) -> str:
    if abs(x) >= 1000:
        return f"{x:.1f}"
    if x != 0 and abs(x) < 0.001:
        return f"{x:.2e}"
    return f"{x:.3f}"


def fmt_mean_std(xs: Sequence[float]) -> str:
    ms = mean_std(xs)
    return "-" if ms is None else f"{fmt(ms[0])} ± {fmt(ms[1])}"


def ordered(labels: Iterable[str], first: Sequence[str] = ()) -> list[str]:
    """Labels in the order of ``first`` (planner names or labels), then the rest sorted."""
    labels = list(dict.fromkeys(labels))
    def rank(label: str) -> tuple[int, str]:
        name = label.split(" ", 1)[0]
        return (first.index(label) if label in first else first.index(name) if name in first else len(first), label)
    return sorted(labels, key=rank)


# ---- summary.md -----------------------------------------------------------------------------
def summary_markdown(rows: list[dict[str, str]], machine: str, command: str, planners: Sequence[str] = (),
                     scenarios: Sequence[str] = (), sweep_note: str = "", history: str = "") -> str:
    """The markdown report of every row of results.csv (all sweeps into this directory)."""
    lines = ["# Benchmark summary", "",
             f"- machine: {machine}",
             f"- command: `{command}`"]
    if sweep_note:
        lines.append(f"- last sweep: {sweep_note}")
    lines += [f"- runs in results.csv: {len(rows)} ({sum(ok(r) for r in rows)} valid, "
              f"{sum(bool(r.get('error')) for r in rows)} errors, "
              f"{sum(r.get('valid') == 'False' for r in rows)} invalid schedules)",
              "- cells: mean ± sample std over the runs with a valid schedule; booleans as the fraction of runs.",
              "- definitions: docs/METRICS.md; harness and columns: docs/BENCHMARKS.md.", ""]
    if history.strip():
        lines += ["Sweeps into this directory (machine, command, runs, wall time):", "", history.rstrip(), ""]
    bad = [r for r in rows if r.get("error") or r.get("valid") == "False"]
    if bad:
        lines += ["## FAILURES", "",
                  f"{len(bad)} run(s) failed: an error (the planner raised) or an INVALID schedule "
                  "(a planner or simulator bug; the schedule is saved under invalid/).", "",
                  "| scenario | instance | planner | seed | config | what |", "|---|---|---|---|---|---|"]
        for r in bad[:50]:
            what = f"ERROR {r['error']}" if r.get("error") else f"INVALID ({r.get('problems')}): {r.get('first_problem')}"
            lines.append(f"| {r['scenario']} | {r['instance']} | {planner_label(r)} | {r['seed']} | "
                         f"{Config.of(r).title()} | {_md(what)} |")
        if len(bad) > 50:
            lines.append(f"| ... | | | | | and {len(bad) - 50} more (see results.csv) |")
        lines.append("")
    by_config: dict[Config, list[dict[str, str]]] = {}
    for r in rows:
        by_config.setdefault(Config.of(r), []).append(r)
    for cfg in sorted(by_config, key=Config.sort_key):
        crows = by_config[cfg]
        lines += [f"## {cfg.title()}", ""]
        for scen in ordered((r["scenario"] for r in crows), scenarios):
            srows = [r for r in crows if r["scenario"] == scen]
            labels = ordered((planner_label(r) for r in srows), planners)
            n_inst = len({r["instance"] for r in srows})
            n_seed = len({r["seed"] for r in srows})
            lines += [f"### {scen}: {n_inst} instance(s) x {n_seed} seed(s)", ""]
            lines += _metric_table(srows, labels)
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def _metric_table(rows: list[dict[str, str]], labels: list[str]) -> list[str]:
    by_label = {lab: [r for r in rows if planner_label(r) == lab] for lab in labels}
    good = {lab: [r for r in rs if ok(r)] for lab, rs in by_label.items()}
    head = "| metric | " + " | ".join(_md(lab) for lab in labels) + " |"
    out = [head, "|---" * (len(labels) + 1) + "|"]
    out.append("| runs (valid / all) | " + " | ".join(f"{len(good[lab])} / {len(by_label[lab])}" for lab in labels)
               + " |")
    bad = [sum(bool(r.get("error")) for r in by_label[lab]) for lab in labels]
    inv = [sum(r.get("valid") == "False" for r in by_label[lab]) for lab in labels]
    if any(bad):
        out.append("| **errors** | " + " | ".join(str(b) for b in bad) + " |")
    if any(inv):
        out.append("| **INVALID schedules** | " + " | ".join(str(b) for b in inv) + " |")
    for key, _ in METRICS + EXTRA_STATS:
        cells = [fmt_mean_std(values(good[lab], key)) for lab in labels]
        if key in dict(EXTRA_STATS) and all(c == "-" for c in cells):
            continue  # e.g. no gaps without a CP-SAT run
        out.append(f"| {key} | " + " | ".join(cells) + " |")
    return out


def _md(text: Any) -> str:
    return str(text).replace("|", "\\|")


# ---- figures --------------------------------------------------------------------------------
def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | os.PathLike) -> Path:
    out = Path(path)
    with replacing(out) as tmp_path:
        tmp = str(tmp_path)
        fig.savefig(tmp, format="png", bbox_inches="tight")
    return out


def plot_makespan_boxes(rows: list[dict[str, str]], labels: Sequence[str], path: str | os.PathLike,
                        title: str) -> Path:
    """Box plot of makespan per planner (valid runs; a timeout or deadlock counts as t_limit)."""
    data = [values([r for r in rows if planner_label(r) == lab and ok(r)], "makespan") for lab in labels]
    fig = _figure(max(5.0, 1.1 * len(labels) + 2), 4.5)
    ax = fig.add_subplot()
    ax.boxplot([d if d else [math.nan] for d in data], showmeans=True)
    ax.set_xticks(range(1, len(labels) + 1))
    # "ga {options}": the options on a line of their own, so that neighbouring labels never overlap
    ax.set_xticklabels([f"{lab.replace(' {', chr(10) + '{')}\n(n={len(d)})" for lab, d in zip(labels, data)],
                       fontsize=8)
    ax.set_ylabel("makespan")
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", color="#eeeeee")
    return _save(fig, path)


def plot_robustness(points: dict[str, list[tuple[float, list[float], list[float]]]], factor: str,
                    path: str | os.PathLike, title: str) -> Path:
    """Success rate and makespan (mean, std bars) against the level of ``factor``, one line
    per planner. ``points[label]`` = [(level, success rates, makespans), ...]."""
    fig = _figure(11.0, 4.2)
    axes = fig.subplots(1, 2)
    span = max((lv for pts in points.values() for lv, _, _ in pts), default=1.0) or 1.0
    for i, (label, pts) in enumerate(points.items()):
        dodge = (i - (len(points) - 1) / 2) * 0.006 * span  # side by side, so error bars stay apart
        levels = [lv + dodge for lv, _, _ in pts]
        for ax, idx in ((axes[0], 1), (axes[1], 2)):
            ms = [mean_std(p[idx]) for p in pts]
            ax.errorbar(levels, [m[0] if m else math.nan for m in ms], yerr=[m[1] if m else 0.0 for m in ms],
                        marker="o", capsize=3, label=label)
    axes[0].set_ylabel("success rate")
    axes[0].set_ylim(-0.02, 1.02)
    axes[1].set_ylabel("makespan")
    for ax in axes:
        ax.set_xlabel(factor.replace("_", " "))
        ax.grid(color="#eeeeee")
    axes[1].legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    write_text_atomic(path, text)
    return Path(path)


def robustness_markdown(rows: list[dict[str, str]], scenario: str, labels: Sequence[str], levels: Sequence[float],
                        factorial: bool, machine: str, command: str, cct: bool = True) -> tuple[str, dict[str, dict]]:
    """The robustness report (section 5.5) and, per factor, the points of its plot."""
    srows = [r for r in rows if r["scenario"] == scenario and Config.of(r).cct == cct]
    lines = [f"# Robustness on {scenario}", "", f"- machine: {machine}", f"- command: `{command}`",
             "- one factor at a time (the others at 0), like the paper's Figures 12-14; cells: success rate / "
             "makespan, mean over the valid runs (runs in brackets when some failed).", ""]
    plots: dict[str, dict] = {}
    for factor in PERTURBATION_COLUMNS:
        lines += [f"## {factor}", "", "| planner | " + " | ".join(f"{lv:g}" for lv in levels) + " |",
                  "|---" * (len(levels) + 1) + "|"]
        pts: dict[str, list] = {}
        for lab in labels:
            cells, series = [], []
            for lv in levels:
                cfg = Config(**{factor: float(lv)}, cct=cct)
                sel = [r for r in srows if planner_label(r) == lab and Config.of(r) == cfg]
                good = [r for r in sel if ok(r)]
                sr, ms = values(good, "success_rate"), values(good, "makespan")
                series.append((float(lv), sr, ms))
                cells.append(_cell(sr, ms, len(good), len(sel)))
            pts[lab] = series
            lines.append(f"| {_md(lab)} | " + " | ".join(cells) + " |")
        plots[factor] = pts
        lines.append("")
    if factorial:
        lines += ["## Full factorial", "", "| failure_prob | param_variation | dynamic_rate | "
                  + " | ".join(_md(lab) for lab in labels) + " |", "|---" * (len(labels) + 3) + "|"]
        for f in levels:
            for v in levels:
                for r_ in levels:
                    cfg = Config(float(f), float(v), float(r_), cct)
                    cells = []
                    for lab in labels:
                        sel = [r for r in srows if planner_label(r) == lab and Config.of(r) == cfg]
                        good = [r for r in sel if ok(r)]
                        cells.append(_cell(values(good, "success_rate"), values(good, "makespan"), len(good), len(sel)))
                    lines.append(f"| {f:g} | {v:g} | {r_:g} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n", plots


def _cell(sr: list[float], ms: list[float], n_good: int, n_all: int) -> str:
    if not n_all:
        return "-"
    a, b = mean_std(sr), mean_std(ms)
    text = f"{a[0]:.3f} / {b[0]:.2f}" if a and b else "-"
    return text if n_good == n_all else f"{text} [{n_good}/{n_all}]"
