"""Gantt chart of a schedule: one row per UAV, bars coloured by segment kind.

Drawn with matplotlib's object API on an Agg canvas (no pyplot, no display, no global
backend switch), so it is safe in tests, scripts and headless nodes.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..core.atomic import replacing
from ..core.metrics import compute_metrics
from ..core.model import Instance
from ..core.schedule import Schedule

KIND_COLOURS = {
    "fly": "#6baed6",
    "wait": "#fd8d3c",
    "execute": "#31a354",
    "base": "#d9d9d9",
}
FAILED_COLOUR = "#d62728"
ROLLBACK_COLOUR = "#000000"
MAKESPAN_COLOUR = "#7b3294"

ROW_INCHES = 0.3
"""Figure height per UAV row; the figure grows with n."""
WIDTH_INCHES = 12.0
DPI = 100


def plot_gantt(instance: Instance, schedule: Schedule, path: str | os.PathLike, title: str | None = None) -> Path:
    """Save a PNG Gantt chart of ``schedule`` to ``path`` (written atomically) and return the path.

    Rows: ``uav_<u> (type <t>)``. Bars: fly, wait, execute (task id written inside when the
    bar is wide enough), base idling; a cross where a UAV failed, a triangle at each CCT
    rollback, a vertical line at the makespan.
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("plot_gantt needs matplotlib: pip install matplotlib") from e

    n = len(schedule.uavs)
    metrics = schedule.metrics if "makespan" in schedule.metrics else compute_metrics(instance, schedule)
    makespan = float(metrics["makespan"])
    horizon = max(
        [float(schedule.outcome.get("end_time") or 0.0), makespan]
        + [float(s.end) for u in schedule.uavs for s in u.segments]
    )
    horizon = horizon if horizon > 0 else 1.0

    height = max(3.0, 1.5 + ROW_INCHES * n)
    fig = Figure(figsize=(WIDTH_INCHES, height), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    bar_h = 0.7
    font = 8 if n <= 20 else 6

    bars: dict[str, tuple[list[float], list[float], list[float]]] = {k: ([], [], []) for k in KIND_COLOURS}
    execute_labels: list[tuple[float, float, float, str]] = []  # (left, width, row, text)
    failures: list[tuple[float, int]] = []
    for row, tl in enumerate(schedule.uavs):
        for s in tl.segments:
            if s.kind == "failed":
                failures.append((float(s.start), row))
                continue
            if s.kind not in bars:
                continue
            ys, lefts, widths = bars[s.kind]
            ys.append(row)
            lefts.append(float(s.start))
            widths.append(float(s.end) - float(s.start))
            if s.kind == "execute":
                execute_labels.append((float(s.start), float(s.end) - float(s.start), row, f"t{s.target}"))
    for kind, (ys, lefts, widths) in bars.items():
        if ys:
            ax.barh(ys, widths, left=lefts, height=bar_h, color=KIND_COLOURS[kind],
                    edgecolor="white", linewidth=0.3, zorder=2)

    ax.set_xlim(0.0, horizon * 1.02)
    ax.set_ylim(n - 0.5, -0.5)  # uav_0 on top
    # Points per time unit, from the axes' share of the figure: decides which labels fit.
    ax_width_pt = ax.get_position().width * WIDTH_INCHES * 72.0
    pt_per_unit = ax_width_pt / (horizon * 1.02)
    for left, width, row, text in execute_labels:
        if width * pt_per_unit >= 0.65 * font * len(text) + 2:
            ax.text(left + width / 2, row, text, ha="center", va="center", fontsize=font, color="white", zorder=3)

    if failures:
        ax.scatter([t for t, _ in failures], [r for _, r in failures], marker="X", s=50,
                   color=FAILED_COLOUR, zorder=4)
    rollbacks = [e for e in schedule.events if e.kind == "rollback"]
    on_row = [e for e in rollbacks if e.uav is not None and 0 <= e.uav < n]
    if on_row:
        ax.scatter([e.t for e in on_row], [e.uav - bar_h / 2 for e in on_row], marker="v", s=22,
                   color=ROLLBACK_COLOUR, zorder=5)
    for e in rollbacks:
        if e.uav is None:
            ax.axvline(e.t, color=ROLLBACK_COLOUR, linestyle=":", linewidth=0.8, zorder=1)
    ax.axvline(makespan, color=MAKESPAN_COLOUR, linestyle="--", linewidth=1.2, zorder=6)

    ax.set_yticks(range(n))
    ax.set_yticklabels([f"{instance.uav_label(u)} (type {tl.type})" for u, tl in enumerate(schedule.uavs)], fontsize=font)
    ax.set_xlabel("time")
    ax.grid(axis="x", color="#eeeeee", zorder=0)
    if title is None:
        planner = schedule.planner.get("name", "") if isinstance(schedule.planner, dict) else ""
        name = schedule.instance_name or instance.name
        status = " (timeout)" if metrics.get("timeout") else " (deadlock)" if metrics.get("deadlock") else ""
        title = f"{name} {planner}".strip() + f": makespan {makespan:.2f}{status}, success {float(metrics['success_rate']):.0%}"
    ax.set_title(title, fontsize=10)

    handles = [Patch(color=c, label=k) for k, c in KIND_COLOURS.items()]
    handles += [
        Line2D([], [], marker="X", color=FAILED_COLOUR, linestyle="", label="failed"),
        Line2D([], [], marker="v", color=ROLLBACK_COLOUR, linestyle="", label="rollback"),
        Line2D([], [], color=MAKESPAN_COLOUR, linestyle="--", label=f"makespan {makespan:.2f}"),
    ]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)

    out = Path(path)
    with replacing(out) as tmp_path:
        tmp = str(tmp_path)
        fig.savefig(tmp, format="png", bbox_inches="tight")
    return out
