"""``results.csv``: one row per run (scenario, planner spec, instance, seed, perturbation,
CCT), the journal that makes a sweep resumable, and the gap columns.

The file is appended to row by row while a sweep runs, so a sweep that is killed keeps every
finished run (a half-written last line is dropped on the next read). At the end of a sweep
it is rewritten once, atomically, sorted and with the gap columns recomputed.

Cells are text: floats as ``repr`` (round-trip exact), booleans ``True``/``False``, None
as an empty cell; ``planner`` is the canonical planner spec (``ga:n_gen=50``, see
``planners/spec.py``); ``planner_info`` is compact JSON. A file written when the options
had a column of their own (``planner`` = ``ga``, ``planner_options`` = ``{"n_gen":50}``)
reads as the same spec.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any, Iterable

from ..core.atomic import write_text_atomic
from ..core.errors import InputError
from ..core.files import open_text, read_text
from ..core.metrics import METRIC_KEYS
from ..planners.spec import format_spec, parse_spec

KEY_COLUMNS: tuple[str, ...] = ("scenario", "instance", "planner", "seed", "failure_prob", "param_variation",
                                "dynamic_rate", "cct")
"""A run's identity: a row with the same key is not run again on resume."""

INFO_COLUMNS: tuple[str, ...] = ("lower_bound", "objective", "replans")
"""Planner info lifted into columns (from ``schedule.planner["info"]``)."""

GAP_COLUMNS: tuple[str, ...] = ("gap_to_best", "gap_to_lb")

COLUMNS: tuple[str, ...] = (
    KEY_COLUMNS + ("instance_digest", "valid", "error", "problems", "first_problem")
    + METRIC_KEYS + ("solve_time", "wall_time") + INFO_COLUMNS + GAP_COLUMNS + ("planner_info",)
)

LOWER_BOUND_KEY = "lower_bound"
"""Key of the proven lower bound on the makespan in CP-SAT's ``Plan.info``."""
OBJECTIVE_KEY = "objective"
"""Key of CP-SAT's best objective (a makespan in the simulator's time units) in its ``Plan.info``."""
EXACT_PLANNER = "cpsat"
"""Gaps are filled for an instance only when this planner has a row for it."""

_BOOL_COLUMNS = {"valid", "cct", "timeout", "deadlock"}
_INT_COLUMNS = {"seed", "problems", "tasks_done", "tasks_failed", "rollbacks", "decisions", "replans"}
LEGACY_OPTIONS_COLUMN = "planner_options"
"""The planner's options as JSON, in files written before ``planner`` held the whole spec."""

_STR_COLUMNS = {"scenario", "instance", "planner", "instance_digest", "error",
                "first_problem", "planner_info"}


# ---- cells --------------------------------------------------------------------------------
def cell(value: Any) -> str:
    """One CSV cell (see the module docstring); strings are made one line."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, float):
        return "" if not math.isfinite(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if hasattr(value, "item"):  # numpy scalar
        return cell(value.item())
    return " ".join(str(value).split())


def typed(column: str, text: str) -> Any:
    """The value of a cell read back: bool, int, float, str or None (empty)."""
    if text == "" or text is None:
        return None
    if column in _STR_COLUMNS:
        return text
    if column in _BOOL_COLUMNS:
        return text == "True"
    if column in _INT_COLUMNS:
        try:
            return int(text)
        except ValueError:
            return float(text)
    try:
        return float(text)
    except ValueError:
        return text


def text_row(row: dict[str, Any]) -> dict[str, str]:
    """A row of typed values as text cells, one per column of ``COLUMNS``."""
    return {c: (row[c] if isinstance(row.get(c), str) else cell(row.get(c))) for c in COLUMNS}


def row_key(row: dict[str, str]) -> tuple[str, ...]:
    """The key of a row of text cells."""
    return tuple(row.get(c, "") for c in KEY_COLUMNS)


# ---- the file -----------------------------------------------------------------------------
def read_results(path: str | os.PathLike, source: str | None = None) -> list[dict[str, str]]:
    """The rows of a results CSV as text cells; a half-written last line is dropped.
    A file that is not a results CSV (no key columns) is an ``InputError``."""
    p = Path(path)
    source = source or str(p)
    try:
        text = read_text(p, "results", field="results")
    except InputError as e:
        raise InputError("results", str(p), e.reason, source) from None
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # the run being written when the sweep was killed
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None:
        return []
    missing = [c for c in KEY_COLUMNS + ("makespan",) if c not in reader.fieldnames]
    if missing:
        raise InputError("header", ",".join(reader.fieldnames)[:60], f"not a results CSV: no column {missing[0]!r}",
                         source)
    rows = [{k: (v if v is not None else "") for k, v in row.items() if k is not None} for row in reader]
    for row in rows:
        legacy = row.pop(LEGACY_OPTIONS_COLUMN, "")
        if legacy:
            try:
                row["planner"] = format_spec(parse_spec(row["planner"]).with_innermost_options(json.loads(legacy)))
            except (ValueError, TypeError) as e:
                raise InputError(LEGACY_OPTIONS_COLUMN, legacy, f"not planner options: {e}", source) from None
    return rows


def planner_name(row: dict[str, str]) -> str:
    """The outermost planner name of a row's spec (``cpsat`` for ``cpsat:time_limit=15``)."""
    try:
        return parse_spec(row.get("planner", "")).name
    except InputError:
        return ""


def write_results(path: str | os.PathLike, rows: Iterable[dict[str, Any]]) -> None:
    """Write every row with the current ``COLUMNS``, atomically."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow(text_row(row))
    write_text_atomic(path, buf.getvalue())


class Journal:
    """Appends finished runs to ``results.csv`` (header first when the file is new), one
    flushed line each, so that a killed sweep loses at most the run being written."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.exists() or self.path.stat().st_size == 0:
            write_results(self.path, [])

    def append(self, row: dict[str, Any]) -> None:
        buf = io.StringIO()
        csv.DictWriter(buf, fieldnames=list(COLUMNS), extrasaction="ignore", lineterminator="\n").writerow(
            text_row(row))
        with open(self.path, "a") as f:
            f.write(buf.getvalue())
            f.flush()
            os.fsync(f.fileno())


def header_of(path: str | os.PathLike) -> list[str] | None:
    try:
        with open_text(path, "results") as f:
            return next(csv.reader(f), None)
    except (OSError, InputError, UnicodeDecodeError):
        return None


# ---- gaps ---------------------------------------------------------------------------------
def nominal(row: dict[str, str]) -> bool:
    """No perturbation: the gaps to the nominal optimum are meaningful only then."""
    return all(not typed(c, row.get(c, "")) for c in ("failure_prob", "param_variation", "dynamic_rate"))


def _complete(row: dict[str, str]) -> bool:
    """A valid run that did every task and ended normally: its makespan is a feasible one."""
    return (typed("valid", row.get("valid", "")) is True and not row.get("error")
            and typed("success_rate", row.get("success_rate", "")) == 1.0
            and not typed("timeout", row.get("timeout", "")) and not typed("deadlock", row.get("deadlock", "")))


def compute_gaps(rows: list[dict[str, str]], reference: list[dict[str, str]] = ()) -> list[dict[str, str]]:
    """Rows with ``gap_to_best`` and ``gap_to_lb`` filled in (text cells; others cleared).

    For each instance (name and digest) that has a row of ``EXACT_PLANNER`` (here or in
    ``reference``), on nominal rows only:

    - best known = min over every complete run's makespan (all planners, seeds and CCT
      settings, this file and the reference) and CP-SAT's ``objective``;
    - lower bound = max of CP-SAT's ``lower_bound``;
    - gap_to_best = makespan / best - 1, gap_to_lb = makespan / lower bound - 1, for every
      complete run (a run that failed a task has makespan t_limit or misses work: no gap).
    """
    best: dict[tuple[str, str], float] = {}
    bound: dict[tuple[str, str], float] = {}
    exact: set[tuple[str, str]] = set()
    for row in list(rows) + list(reference):
        if not nominal(row):
            continue
        inst = (row.get("instance", ""), row.get("instance_digest", ""))
        if planner_name(row) == EXACT_PLANNER and not row.get("error"):
            exact.add(inst)
            lb = typed("lower_bound", row.get("lower_bound", ""))
            if isinstance(lb, float) and lb > 0:
                bound[inst] = max(bound.get(inst, 0.0), lb)
            obj = typed("objective", row.get("objective", ""))
            if isinstance(obj, float) and obj > 0 and typed("valid", row.get("valid", "")):
                best[inst] = min(best.get(inst, math.inf), obj)
        if _complete(row):
            best[inst] = min(best.get(inst, math.inf), float(row["makespan"]))
    out = []
    for row in rows:
        row = dict(row)
        row["gap_to_best"] = row["gap_to_lb"] = ""
        inst = (row.get("instance", ""), row.get("instance_digest", ""))
        if inst in exact and nominal(row) and _complete(row):
            ms = float(row["makespan"])
            if inst in best and best[inst] > 0:
                row["gap_to_best"] = cell(ms / best[inst] - 1.0)
            if inst in bound:
                row["gap_to_lb"] = cell(ms / bound[inst] - 1.0)
        out.append(row)
    return out
