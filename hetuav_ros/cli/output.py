"""The ``hetuav`` command line's printing: numbers, tables (rich on a terminal, plain text
otherwise), metrics, a schedule's header line."""

from __future__ import annotations

import sys
from typing import Any, Sequence

from ..core.errors import printable
from .common import EXIT_OK

USE_RICH = True
"""Print tables with rich when it is installed and stdout is a terminal; False: always plain."""


def format_number(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return f"{x:.4g}" if abs(x) >= 1e4 or (x != 0 and abs(x) < 1e-3) else f"{x:.3f}".rstrip("0").rstrip(".")
    return str(x)


def _vec(v: Sequence[float]) -> str:
    return "(" + ", ".join(f"{float(x):.3f}" for x in v) + ")"


def _bits(v: Sequence[int]) -> str:
    return "".join(str(int(x)) for x in v) if all(0 <= int(x) <= 9 for x in v) else str(list(v))


def print_metrics(metrics: dict[str, Any]) -> None:
    from ..core.metrics import METRICS

    known = {k for k, _ in METRICS}
    rows = [[k, format_number(metrics.get(k)), definition] for k, definition in METRICS if k in metrics]
    rows += [[k, format_number(v), ""] for k, v in metrics.items() if k not in known]
    print_table("metrics", ["metric", "value", "definition"], rows, right=(1,))


def _print_metric_definitions() -> int:
    from ..core.metrics import METRICS

    print_table("metrics (docs/METRICS.md)", ["metric", "definition"], [[k, d] for k, d in METRICS])
    return EXIT_OK


def print_table(title: str, columns: list[str], rows: list[list[str]], right: Sequence[int] = ()) -> None:
    """Print a table with rich when available, else as aligned plain text."""
    rich = _rich()
    if rich is not None:
        Console, Table, Text = rich
        table = Table(title=title, title_justify="left", show_edge=False, pad_edge=False)
        for i, c in enumerate(columns):  # only the last (widest, wordy) column wraps
            table.add_column(c, justify="right" if i in right else "left", no_wrap=i < len(columns) - 1)
        for row in rows:
            table.add_row(*(Text(cell) for cell in row))  # Text: no markup in cells ("[0, 1]")
        Console(file=sys.stdout, soft_wrap=False).print(table)
        return
    widths = [max([len(c)] + [len(r[i]) for r in rows]) for i, c in enumerate(columns)]

    def line(cells: Sequence[str]) -> str:
        parts = [cell.rjust(w) if i in right else cell.ljust(w) for i, (cell, w) in enumerate(zip(cells, widths))]
        return "  ".join(parts).rstrip()

    print(f"{title}:")
    print(line(columns))
    print(line(["-" * w for w in widths]))
    for row in rows:
        print(line(row))


def _rich():
    """rich's classes when tables should use them: on a terminal, rich installed, not switched off.

    Piped or captured output stays plain text, one row per line, for grep and diff.
    """
    if not USE_RICH or not sys.stdout.isatty():
        return None
    try:
        from rich.console import Console
        from rich.table import Table
        from rich.text import Text
    except ImportError:
        return None
    return Console, Table, Text


def _print_run_header(instance, schedule) -> None:
    planner = schedule.planner if isinstance(schedule.planner, dict) else {}
    pert = {k: v for k, v in (schedule.perturbation or {}).items()
            if k in ("failure_prob", "param_variation", "dynamic_rate") and v}
    outcome = schedule.outcome or {}
    flags = [k for k in ("timeout", "deadlock") if outcome.get(k)]
    solve = planner.get("solve_time")
    print(f"schedule of {printable(schedule.instance_name or instance.name or '(unnamed)')}: "
          f"planner {printable(planner.get('name', '?'))}"
          f" (seed {planner.get('seed', '?')}"
          + (f", solve time {solve:.3f} s" if isinstance(solve, (int, float)) else "") + ")"
          + f", CCT {'on' if (schedule.sim or {}).get('cct', True) else 'off'}"
          + (", perturbation " + " ".join(f"{k}={format_number(v)}" for k, v in pert.items()) if pert else "")
          + f", ended at t={format_number(outcome.get('end_time'))}" + (f" ({', '.join(flags)})" if flags else ""))
