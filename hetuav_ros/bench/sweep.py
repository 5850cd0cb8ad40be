"""Running a sweep: one ``RunSpec`` per (scenario, instance, planner, seed, perturbation),
executed in worker processes, each result validated and appended to ``results.csv``.

A run that raises (planner crash, illegal action, simulator safety net) becomes an error
row (``error`` = ``Type: message``, the traceback in ``errors.log``); a schedule the
validator rejects becomes a row with ``valid = False`` and is saved under ``invalid/``.
Neither stops the sweep. A worker process that dies (killed, out of memory) breaks the
pool: the runs then in flight are run again, each alone; one that kills its worker again
is recorded as an error.

Offline planners under an active perturbation run through ``run_episode_replanning``
(re-planning on the residual problem, see ``planners/replan.py``); everything else through
``run_episode``.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from ..core.files import read_text
from ..core.testsets import testset_name
from ..planners.spec import parse_spec
from .results import COLUMNS, KEY_COLUMNS, Journal, cell, header_of, read_results, row_key, text_row, write_results

ERRORS_LOG = "errors.log"
RESULTS_CSV = "results.csv"


@dataclass(frozen=True)
class RunSpec:
    """One run of the sweep. Picklable: it crosses into the worker process."""

    scenario: str
    k: int
    """Index of the instance in the scenario's test set."""
    planner: str
    """The planner spec, canonical (``planners.spec.format_spec``): ``ga:n_gen=50``."""
    seed: int
    """Episode seed: perturbation draws, decision order, the planner's randomness."""
    perturbation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """(failure_prob, param_variation, dynamic_rate)."""
    cct: bool = True
    instance_path: str = ""
    out_dir: str = ""
    save_schedule: bool = False
    """Write the schedule to ``schedules/`` (Gantt instances, ``--save-schedules``)."""

    @property
    def instance(self) -> str:
        return testset_name(self.scenario, self.k)

    @property
    def nominal(self) -> bool:
        return not any(self.perturbation)

    def key(self) -> tuple[str, ...]:
        f, v, r = self.perturbation
        return (self.scenario, self.instance, self.planner, cell(int(self.seed)), cell(float(f)), cell(float(v)),
                cell(float(r)), cell(bool(self.cct)))

    def schedule_name(self) -> str:
        """``<instance>_seed<seed>.json``; runs with a perturbation, CCT off or planner
        options get a short hash of their key too, so that they never overwrite each other."""
        tag = "" if self.nominal and self.cct and self.planner == parse_spec(self.planner).names else \
            "_" + hashlib.sha1("|".join(self.key()).encode()).hexdigest()[:8]
        return f"{self.instance}_seed{self.seed}{tag}.json"

    def schedule_path(self, sub: str = "schedules") -> Path:
        """Under ``<sub>/<scenario>/<planner names>/`` (``online:ga`` for ``online:ga:n_gen=5``)."""
        return Path(self.out_dir) / sub / self.scenario / parse_spec(self.planner).names / self.schedule_name()


def key_row(spec: RunSpec) -> dict[str, str]:
    return dict(zip(KEY_COLUMNS, spec.key()))


def run_one(spec: RunSpec) -> tuple[dict[str, Any], str | None]:
    """Run, validate and record one run (in a worker process). Returns (row, traceback)."""
    from ..core.config import Perturbation, SimConfig
    from ..core.instance_io import instance_digest, load_instance
    from ..core.validate import validate_schedule
    from ..planners import planner_from_spec, run_episode
    from ..planners.replan import run_episode_replanning

    t0 = time.perf_counter()
    row: dict[str, Any] = dict(key_row(spec))
    try:
        instance = load_instance(spec.instance_path)
        row["instance_digest"] = instance_digest(instance)
        planner = planner_from_spec(spec.planner)
        perturbation = Perturbation(*spec.perturbation)
        config = SimConfig(cct=spec.cct)
        if planner.kind == "offline" and perturbation.any:
            schedule = run_episode_replanning(instance, planner, spec.seed, config, perturbation)
        else:
            schedule = run_episode(instance, planner, spec.seed, config, perturbation)
    except Exception as e:  # recorded, never fatal: one planner's crash must not end the sweep
        row["error"] = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
        row["wall_time"] = time.perf_counter() - t0
        return row, traceback.format_exc()
    try:
        problems = validate_schedule(instance, schedule)
    except Exception as e:  # the validator choking is a problem of the schedule too
        problems = [f"the validator raised {type(e).__name__}: {e}"]
    row["valid"] = not problems
    row["problems"] = len(problems)
    row["first_problem"] = problems[0] if problems else None
    row.update({k: schedule.metrics.get(k) for k in schedule.metrics})
    row["solve_time"] = schedule.planner.get("solve_time")
    info = dict(schedule.planner.get("info") or {})
    from .results import LOWER_BOUND_KEY, OBJECTIVE_KEY
    row["lower_bound"] = _number(info.get(LOWER_BOUND_KEY))
    row["objective"] = _number(info.get(OBJECTIVE_KEY))
    row["replans"] = info.get("replans")
    info.pop("replan_events", None)  # in the saved schedule; too long for a CSV cell
    row["planner_info"] = json.dumps(info, sort_keys=True, separators=(",", ":"), default=_jsonable) if info else None
    if spec.save_schedule:
        schedule.save(spec.schedule_path())
    if problems:
        schedule.save(spec.schedule_path("invalid"))
    row["wall_time"] = time.perf_counter() - t0
    return row, None


def _number(x: Any) -> float | None:
    try:
        return None if x is None or isinstance(x, bool) else float(x)
    except (TypeError, ValueError):
        return None


def _jsonable(x: Any) -> Any:
    if hasattr(x, "tolist"):
        return x.tolist()
    if hasattr(x, "item"):
        return x.item()
    return str(x)


def error_row(spec: RunSpec, message: str) -> dict[str, Any]:
    return {**key_row(spec), "error": message}


# ---- the sweep ----------------------------------------------------------------------------
@dataclass
class SweepOutcome:
    rows: list[dict[str, str]]
    """Every row of results.csv after the sweep (text cells), earlier sweeps' included."""
    new: list[dict[str, str]] = field(default_factory=list)
    """The rows run by this sweep."""
    skipped: int = 0
    """Runs found in results.csv already (resume)."""
    wall_time: float = 0.0

    @property
    def errors(self) -> list[dict[str, str]]:
        return [r for r in self.new if r.get("error")]

    @property
    def invalid(self) -> list[dict[str, str]]:
        return [r for r in self.new if r.get("valid") == "False"]


def load_journal(out_dir: Path, retry_errors: bool) -> list[dict[str, str]]:
    """The rows already in ``out_dir/results.csv`` (none when new), rewritten with the
    current columns when its header is older or its last line half-written; with
    ``retry_errors`` the error rows are dropped, so that they run again."""
    path = out_dir / RESULTS_CSV
    if not path.exists():
        return []
    rows = read_results(path)
    keep = [r for r in rows if not (retry_errors and r.get("error"))]
    text = read_text(path, "results")
    if header_of(path) != list(COLUMNS) or not text.endswith("\n") or len(keep) != len(rows):
        write_results(path, keep)
    return keep


def run_sweep(specs: Sequence[RunSpec], out_dir: str | Path, jobs: int = 1, progress: bool = True,
              retry_errors: bool = False, say: Callable[[str], None] | None = None) -> SweepOutcome:
    """Run every spec whose key is not in ``out_dir/results.csv`` yet; append each result.

    ``jobs`` worker processes (1: in this process). ``say`` prints a loud line (default:
    stderr, through the progress bar) for each error and invalid schedule as it happens.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    existing = load_journal(out, retry_errors)
    done = {row_key(r) for r in existing}
    todo, seen = [], set()
    for s in specs:
        if s.key() not in done and s.key() not in seen:
            todo.append(s)
            seen.add(s.key())
    outcome = SweepOutcome(rows=list(existing), skipped=len(specs) - len(todo))
    journal = Journal(out / RESULTS_CSV)
    bar = _progress(len(todo), progress)
    write = say or (lambda line: bar.write(line, file=sys.stderr))

    def record(spec: RunSpec, row: dict[str, Any], tb: str | None) -> None:
        text = text_row(row)
        journal.append(text)
        outcome.new.append(text)
        outcome.rows.append(text)
        where = f"{spec.scenario}/{spec.instance} {spec.planner} seed {spec.seed}"
        if text["error"]:
            write(f"bench: ERROR {where}: {text['error']}")
            with open(out / ERRORS_LOG, "a") as f:
                f.write(f"==== {where} {dict(zip(('failure_prob', 'param_variation', 'dynamic_rate'), spec.perturbation))}"
                        f" cct={spec.cct}\n{tb or text['error']}\n")
        elif text["valid"] != "True":
            write(f"bench: INVALID SCHEDULE {where}: {text['problems']} problem(s), first: {text['first_problem']}"
                  f" (saved under {out / 'invalid'})")
        bar.update(1)
        bar.set_postfix(errors=len(outcome.errors), invalid=len(outcome.invalid), refresh=False)

    try:
        if jobs <= 1:  # in this process: for debugging; a run that kills its process ends the sweep
            for s in todo:
                row, tb = run_one(s)
                record(s, row, tb)
        else:
            _run_pool(todo, jobs, record)
    finally:
        bar.close()
    outcome.wall_time = time.perf_counter() - t0
    return outcome


def _run_pool(todo: list[RunSpec], jobs: int, record) -> None:
    # fork: workers inherit the parent's imported planners (and planners registered at run
    # time, e.g. in tests); nothing in the parent holds threads when the pool starts.
    ctx = multiprocessing.get_context("fork")
    broken: list[RunSpec] = []
    _pool_round(todo, jobs, ctx, record, broken)
    # A dead worker breaks the whole pool: every run then in flight fails with it. Run each
    # of those again alone, so that only the run that kills its worker is an error.
    for s in broken:
        again: list[RunSpec] = []
        _pool_round([s], 1, ctx, record, again)
        for s2 in again:
            record(s2, error_row(s2, "worker process died (killed or crashed), twice"), None)


def _pool_round(specs: list[RunSpec], jobs: int, ctx, record, broken: list[RunSpec]) -> None:
    if not specs:
        return
    ex = ProcessPoolExecutor(max_workers=min(jobs, len(specs)), mp_context=ctx)
    try:
        futures = {ex.submit(run_one, s): s for s in specs}
        for fut in as_completed(futures):
            s = futures[fut]
            try:
                row, tb = fut.result()
            except BrokenProcessPool:
                broken.append(s)
                continue
            record(s, row, tb)
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def _progress(total: int, enabled: bool):
    """A tqdm bar on a terminal; in a log (stderr not a terminal) a plain line every 5 %."""
    if enabled and total and not sys.stderr.isatty():
        return _LineProgress(total)
    from tqdm import tqdm
    tqdm.monitor_interval = 0  # no monitor thread: the worker pool forks this process
    return tqdm(total=total, desc="bench", unit="run", file=sys.stderr, disable=not enabled or total == 0,
                dynamic_ncols=True, smoothing=0.1)


class _LineProgress:
    """The part of tqdm's interface the sweep uses, as plain lines for log files."""

    def __init__(self, total: int):
        self.total, self.n, self.t0 = total, 0, time.perf_counter()
        self.every = max(1, total // 20)
        self.postfix: dict[str, Any] = {}

    def update(self, k: int = 1) -> None:
        self.n += k
        if self.n % self.every == 0 or self.n == self.total:
            extra = "".join(f", {k} {v}" for k, v in self.postfix.items())
            print(f"bench: {self.n}/{self.total} runs ({100 * self.n / self.total:.0f} %), "
                  f"{time.perf_counter() - self.t0:.0f} s{extra}", file=sys.stderr, flush=True)

    def set_postfix(self, refresh: bool = False, **kw: Any) -> None:
        self.postfix = kw

    def write(self, line: str, file=None) -> None:
        print(line, file=file or sys.stderr, flush=True)

    def close(self) -> None:
        pass
