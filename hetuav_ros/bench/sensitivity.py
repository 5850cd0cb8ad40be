"""Parameter sensitivity (paper section 5.2): the policy's greedy makespan, task success rate,
CCT rollbacks and waiting time per value of one parameter, on the fixed test sets
(``scripts/bench_sensitivity.py`` is the entry point, ``scripts/train_sensitivity.sh`` the
training recipe).

Three kinds of parameter:

- a simulator setting (``SimConfig``: CCT alpha, beta), varied at inference with ONE policy
  (``sim_cells``): same weights, same instances, only the rule changes;
- the observation window L (``ModelConfig.window``), varied at inference with one policy
  (``window_cells``): the network encodes only the newest frame and its LSTM carries the
  rest (docs/POLICY.md, "The L-frame window"), so L is expected to change nothing, and the
  cells show whether it does;
- a training setting (PPO clip epsilon, initial CCT penalty, eta), one trained policy per
  value (``policy_cells``), each scored under the default simulator.

A result file (JSON) holds every instance's metrics per (value, scenario[, training seed]),
so the paired differences below can be recomputed; cells already in the file are not run
again (a sweep resumes). ``summary_rows`` gives per cell the mean and std over instances and
the paired difference of the mean makespan to the reference value's cell on the same
instances (mean and 95 % half-width 1.96 s.e., in % of the reference mean). Every schedule is
validated; an invalid one is kept, flagged and counted.
"""

from __future__ import annotations

import json
import math
import sys
import textwrap
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..core.atomic import write_text_atomic
from ..core.config import SimConfig
from ..core.testsets import load_testset
from ..planners import get_planner, run_episode
from .episodes import InvalidSchedule, validated_episode

METRICS = ("makespan", "success_rate", "rollbacks", "waiting_time")
"""Per-instance metrics kept (``core/metrics.py``); waiting_time is per UAV."""

SIM_PARAMS = ("alpha", "beta")
"""Simulator settings a sweep may vary at inference (``SimConfig`` fields)."""


def _episode_metrics(instance, planner, seed: int, config: SimConfig, label: str) -> dict[str, Any]:
    """The metrics of one validated episode; an invalid schedule is kept and flagged
    (``invalid``: the validator's line), so a cell reports how many it had."""
    try:
        sched, _ = validated_episode(instance, planner, seed, label, config=config)
        invalid = None
    except InvalidSchedule as e:
        sched = run_episode(instance, planner, seed=seed, config=config)
        invalid = str(e)
        print(invalid, file=sys.stderr, flush=True)
    return {**{k: float(sched.metrics[k]) for k in METRICS}, "invalid": invalid}


def _load(path: Path, head: dict[str, Any]) -> dict[str, Any]:
    """The result file at ``path`` if it is a sweep of the same kind (same head), else a new one."""
    if path.is_file():
        old = json.loads(path.read_text())
        if {k: old.get(k) for k in head} == head:
            return old
    return {**head, "cells": []}


def _save(path: Path, res: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(res, indent=1) + "\n")


def _has(res: dict[str, Any], **key) -> bool:
    return any(all(c.get(k) == v for k, v in key.items()) for c in res["cells"])


def _run_cells(path: Path, head: dict[str, Any], todo: Sequence[dict[str, Any]],
               run: Callable[[dict[str, Any]], list[dict[str, float]]]) -> dict[str, Any]:
    """Run each cell key of ``todo`` not yet in the file; save after each (resumable)."""
    res = _load(path, head)
    for key in todo:
        if _has(res, **key):
            continue
        metrics = run(key)
        res["cells"].append({**key, "metrics": metrics})
        _save(path, res)
        ms = [m["makespan"] for m in metrics]
        where = f"{key['scenario']} {key['policy']}" if "policy" in key else key["scenario"]
        print(f"{head['param']} = {key['value']} {where}: makespan {np.mean(ms):.2f} ± {np.std(ms):.2f}",
              file=sys.stderr, flush=True)
    _save(path, res)
    return res


def sim_cells(path: str | Path, param: str, values: Sequence[float], scenarios: Sequence[str], instances: int,
              policy: str | None = None, seed: int = 0) -> dict[str, Any]:
    """``param`` (alpha or beta) of the simulator at each value, the other settings at their
    defaults, greedy inference of ``policy`` (default: the shipped one)."""
    if param not in SIM_PARAMS:
        raise SystemExit(f"--param {param}: not a simulator setting this sweep varies; known: {', '.join(SIM_PARAMS)}")
    reference = getattr(SimConfig(), param)
    head = {"param": param, "kind": "inference", "reference": reference, "instances": instances, "seed": seed,
            "policy": policy or "policies/hetuav_policy.npz"}
    opts = {"path": policy} if policy else {}

    def run(key):
        planner = get_planner("policy", strategy="greedy", **opts)
        config = SimConfig(**{param: key["value"]})
        return [_episode_metrics(inst, planner, seed, config, f"{param}={key['value']}")
                for inst in load_testset(key["scenario"], instances)]

    todo = [{"value": float(v), "scenario": sc} for sc in scenarios for v in values]  # a scenario at a time
    return _run_cells(Path(path), head, todo, run)


def window_cells(path: str | Path, values: Sequence[int], scenarios: Sequence[str], instances: int,
                 policy: str | None = None, seed: int = 0) -> dict[str, Any]:
    """The observation window L at each value (the policy's weights unchanged), greedy inference."""
    opts = {"path": policy} if policy else {}
    reference = get_planner("policy", **opts).cfg.window
    head = {"param": "window", "kind": "inference", "reference": reference, "instances": instances, "seed": seed,
            "policy": policy or "policies/hetuav_policy.npz"}

    def run(key):
        planner = get_planner("policy", strategy="greedy", **opts)
        planner.cfg = replace(planner.cfg, window=int(key["value"]))  # the builders' window, nothing else
        return [_episode_metrics(inst, planner, seed, SimConfig(), f"window={key['value']}")
                for inst in load_testset(key["scenario"], instances)]

    todo = [{"value": int(v), "scenario": sc} for sc in scenarios for v in values]
    return _run_cells(Path(path), head, todo, run)


def policy_cells(path: str | Path, param: str, reference: float, runs: Sequence[tuple[float, str]],
                 scenario: str, instances: int, seed: int = 0) -> dict[str, Any]:
    """One trained policy file per (value, training seed); greedy inference under the default
    simulator. ``runs``: (value, policy file); the training seed is read from the file. A file
    that does not exist yet is left out (reported), so the sweep can be re-run as runs finish."""
    from ..policy.checkpoint import load_checkpoint

    head = {"param": param, "kind": "trained", "reference": float(reference), "instances": instances, "seed": seed}
    todo = []
    for value, file in runs:
        if not Path(file).is_file():
            print(f"{param} = {value}: {file} not trained yet, left out", file=sys.stderr)
            continue
        train = load_checkpoint(file).train or {}
        todo.append({"value": float(value), "scenario": scenario, "policy": str(file),
                     "train_seed": int(train.get("seed", 0))})

    def run(key):
        planner = get_planner("policy", strategy="greedy", path=key["policy"])
        return [_episode_metrics(inst, planner, seed, SimConfig(), f"{param}={key['value']}")
                for inst in load_testset(key["scenario"], instances)]

    return _run_cells(Path(path), head, todo, run)


# ---------------------------------------------------------------------- summaries
def summary_rows(res: dict[str, Any]) -> list[dict[str, Any]]:
    """Per cell: means and stds over instances, and the paired makespan difference to the
    reference value's cell of the same scenario (and training seed, else the first one)."""
    cells = sorted(res["cells"], key=lambda c: (c["scenario"], c["value"], c.get("train_seed", 0)))
    rows = []
    for c in cells:
        m = {k: np.array([x[k] for x in c["metrics"]]) for k in METRICS}
        refs = [r for r in cells if r["scenario"] == c["scenario"] and math.isclose(r["value"], res["reference"])]
        if c in refs:  # a reference cell of another training seed: against the first one (the seed spread)
            ref = refs[0]
        else:
            ref = next((r for r in refs if r.get("train_seed") == c.get("train_seed")), refs[0] if refs else None)
        row = {"scenario": c["scenario"], "value": c["value"], "train_seed": c.get("train_seed"),
               "instances": len(c["metrics"]), "invalid": sum(1 for x in c["metrics"] if x.get("invalid")),
               **{f"{k}_mean": float(v.mean()) for k, v in m.items()},
               **{f"{k}_std": float(v.std()) for k, v in m.items()}, "diff_pct": None, "diff_ci_pct": None,
               "reference_seed": None}
        if ref is not None and ref is not c and len(ref["metrics"]) == len(c["metrics"]):
            r = np.array([x["makespan"] for x in ref["metrics"]])
            d = (m["makespan"] - r) / r.mean() * 100.0
            row["diff_pct"] = float(d.mean())
            row["diff_ci_pct"] = float(1.96 * d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else None
            row["reference_seed"] = ref.get("train_seed")
        rows.append(row)
    return rows


def markdown(res: dict[str, Any], label: str | None = None) -> str:
    """The table of ``summary_rows``: one line per (scenario, value[, training seed])."""
    label = label or res["param"]
    seeds = res["kind"] == "trained"
    head = (f"| scenario | {label} |" + (" training seed |" if seeds else "") +
            " makespan (mean ± std) | vs reference (paired, ± 95 %) | success | rollbacks | waiting time per UAV |"
            + (" invalid schedules |" if any(x.get("invalid") for c in res["cells"] for x in c["metrics"]) else ""))
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in summary_rows(res):
        is_ref = math.isclose(r["value"], res["reference"])
        if r["diff_pct"] is None:
            diff = "reference" if is_ref else "-"
        else:
            se = f" ± {r['diff_ci_pct']:.1f}" if r["diff_ci_pct"] is not None else ""
            diff = f"{r['diff_pct']:+.1f} %{se}"
            if is_ref:
                diff += f" (vs seed {r['reference_seed']})"
        value = f"**{r['value']:g}**" if is_ref else f"{r['value']:g}"
        lines.append(f"| {r['scenario']} | {value} |" + (f" {r['train_seed']} |" if seeds else "") +
                     f" {r['makespan_mean']:.2f} ± {r['makespan_std']:.2f} | {diff} | {r['success_rate_mean']:.3f} |"
                     f" {r['rollbacks_mean']:.2f} | {r['waiting_time_mean']:.2f} |"
                     + (f" {r['invalid']} |" if "invalid schedules" in head else ""))
    return "\n".join(lines) + "\n"


def wide_markdown(res: dict[str, Any], label: str | None = None) -> str:
    """One line per value (and training seed), one column per scenario: mean makespan, the
    paired difference to the reference in % ± 95 %, mean rollbacks per episode, and the
    number of invalid schedules when there are any."""
    rows = summary_rows(res)
    scenarios = sorted({r["scenario"] for r in rows})
    seeds = res["kind"] == "trained"
    keys = sorted({(r["value"], r["train_seed"]) for r in rows}, key=lambda k: (k[0], k[1] is None, k[1]))
    head = f"| {label or res['param']} |" + (" training seed |" if seeds else "") + "".join(
        f" {sc}: makespan (vs default, paired ± 95 %), rollbacks |" for sc in scenarios)
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for value, seed in keys:
        is_ref = math.isclose(value, res["reference"])
        cells = []
        for sc in scenarios:
            r = next((x for x in rows if x["scenario"] == sc and x["value"] == value and x["train_seed"] == seed), None)
            if r is None:
                cells.append(" not run |")
                continue
            if r["diff_pct"] is None:
                diff = "default" if is_ref else "-"
            else:
                diff = f"{r['diff_pct']:+.1f} % ± {r['diff_ci_pct']:.1f}" if r["diff_ci_pct"] is not None \
                    else f"{r['diff_pct']:+.1f} %"
            bad = f"; {r['invalid']} invalid" if r["invalid"] else ""
            cells.append(f" {r['makespan_mean']:.2f} ({diff}), {r['rollbacks_mean']:.1f}{bad} |")
        v = f"**{value:g}**" if is_ref else f"{value:g}"
        lines.append(f"| {v} |" + (f" {seed} |" if seeds else "") + "".join(cells))
    return "\n".join(lines) + "\n"


def plot(res: dict[str, Any], png: str | Path, label: str | None = None, title: str = "") -> None:
    """One column per scenario. Top: mean makespan against the value, error bars the std over
    instances (wide, light) and the standard error of the mean (capped). Bottom: the paired
    difference to the reference value on the same instances, in %, ± 95 %. Training seeds side
    by side."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..core.atomic import replacing

    rows = summary_rows(res)
    scenarios = sorted({r["scenario"] for r in rows})
    fig, axes = plt.subplots(2, len(scenarios), figsize=(4.2 * len(scenarios), 6.2), squeeze=False,
                             sharex="col", gridspec_kw={"height_ratios": [3, 2]})
    values = sorted({r["value"] for r in rows})
    span = (max(values) - min(values)) or 1.0
    for col, sc in enumerate(scenarios):
        top, bottom = axes[0][col], axes[1][col]
        rs = [r for r in rows if r["scenario"] == sc]
        seeds = sorted({r["train_seed"] for r in rs}, key=lambda s: (s is None, s))
        for j, s in enumerate(seeds):
            pts = sorted((r for r in rs if r["train_seed"] == s), key=lambda r: r["value"])
            off = (j - (len(seeds) - 1) / 2) * 0.03 * span
            x = np.array([r["value"] for r in pts]) + off
            y = np.array([r["makespan_mean"] for r in pts])
            sd = np.array([r["makespan_std"] for r in pts])
            se = sd / np.sqrt([r["instances"] for r in pts])
            name = f"training seed {s}" if s is not None else None
            top.errorbar(x, y, yerr=sd, fmt="none", ecolor=f"C{j}", alpha=0.25, elinewidth=6)
            top.errorbar(x, y, yerr=se, fmt="o-", color=f"C{j}", capsize=4, label=name)
            dx = [(xv, r) for xv, r in zip(x, pts) if r["diff_pct"] is not None]
            if dx:
                bottom.errorbar([a for a, _ in dx], [r["diff_pct"] for _, r in dx],
                                yerr=[r["diff_ci_pct"] or 0.0 for _, r in dx], fmt="o", color=f"C{j}", capsize=4)
        for ax in (top, bottom):
            ax.axvline(res["reference"], color="gray", linestyle="--", linewidth=0.8)
            ax.grid(alpha=0.3)
        bottom.axhline(0.0, color="black", linewidth=0.8)
        top.set_title(f"{sc} ({rs[0]['instances']} test instances)")
        top.set_ylabel("makespan")
        bottom.set_ylabel("vs reference, paired (%)")
        bottom.set_xlabel(label or res["param"])
        if len(seeds) > 1:
            top.legend(fontsize=8)
    text = title or (f"{label or res['param']} (dashed: the default). Top: mean makespan, bars std over "
                     f"instances, capped s.e.; bottom: paired difference ± 95 %")
    fig.suptitle("\n".join(textwrap.wrap(text, 50 + 45 * (len(scenarios) - 1))), fontsize=9)
    fig.tight_layout()
    try:
        with replacing(Path(png), suffix=".png") as tmp:
            fig.savefig(tmp, dpi=90)
    finally:
        plt.close(fig)


def load(path: str | Path) -> dict[str, Any]:
    """A result file written by one of the sweeps."""
    return json.loads(Path(path).read_text())


def write_report(res: dict[str, Any], stem: str | Path, label: str | None = None, note: str = "") -> None:
    """``<stem>.md`` (the table, and ``note`` under it) and ``<stem>.png``; the JSON is ``<stem>.json``."""
    stem = Path(stem)
    write_text_atomic(stem.with_suffix(".md"), wide_markdown(res, label) + "\n" + markdown(res, label)
                      + (f"\n{note}\n" if note else ""))
    if res["cells"]:
        plot(res, stem.with_suffix(".png"), label)
