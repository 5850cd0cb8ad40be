"""``hetuav bench``: the benchmark harness on the command line.

``add_bench_parser(subparsers)`` adds the sub-command to the ``hetuav`` parser and
``run_bench(args)`` runs it (exit status 0 all runs valid, 1 some run raised or gave an
invalid schedule, 2 bad input as one line ``hetuav: error: ...``).
"""

from __future__ import annotations

import argparse
import itertools
import os
import shlex
import sys
from pathlib import Path
from typing import Any, Sequence

from ..core.atomic import check_output
from ..core.errors import InputError
from ..core.files import read_text
from ..options import add_perturbation_args, missing_dependency, perturbation_from_args
from ..planners.spec import WRAPPERS, format_spec, parse_spec, planner_from_spec
from . import report
from .results import compute_gaps, read_results, row_key, write_results
from .sweep import RESULTS_CSV as RESULTS_CSV_NAME
from .sweep import ERRORS_LOG, RunSpec, run_sweep

PROG = "hetuav"
DEFAULT_LEVELS = (0.0, 0.1, 0.3, 0.5)
SWEEPS_LOG = "sweeps.md"
"""One line per sweep that ran something: machine, command, runs and wall time."""
ROBUSTNESS_SCENARIO = "S2"
PLANNER_ORDER = ("random", "greedy", "ha", "mmfa", "cbba", "ga", "pso", "cpsat", "policy")
"""Order of the planners when all are run: the floor first, the exact solver and the policy last."""

BENCH_HELP = """\
Run planners over the fixed test sets (data/testsets/) in parallel, validate every schedule,
and write into --out: results.csv (one row per scenario/planner/instance/seed with every
metric, solve time, validity, errors, planner info and gaps to CP-SAT's best known and lower
bound), summary.md (mean and std per scenario and planner), makespan_box_<S>.png,
gantt_<S>_<planner>.png (first instance, first seed) and, with --save-schedules, every schedule.

--planners takes planner specs, NAME[:KEY=VALUE,...] (e.g. ga:n_gen=50, online:ga:n_gen=10,
policy:strategy=sample): each spec is one planner of the sweep, and results.csv's planner
column holds its canonical text, so one planner with two option sets is two planners.

Resumable: a run whose key (scenario, instance, planner spec, seed, perturbation levels,
CCT) is already in <out>/results.csv is skipped, so re-running the same command
after an interruption only does what is missing (delete results.csv to start over;
--retry-errors runs the error rows again). The reports cover every row of results.csv.

Under a perturbation an offline planner re-plans the residual problem after each UAV failure
or task appearance (docs/BENCHMARKS.md, "Perturbations and re-planning").
--robustness runs the grid of section 5.5 on S2 (each factor at --levels with the others at 0,
or every combination with --factorial) and writes robustness.md and robustness_<factor>.png.

exit status: 0 every run valid, 1 some run raised or gave an invalid schedule, 2 bad input."""

BENCH_EXAMPLES = """\
examples:
  hetuav bench --scenarios S1 --planners greedy random --instances 10 --out out/bench-smoke
  hetuav bench --scenarios S1 S2 S3 S4 --instances 50 --out out/bench-full      # every planner
  hetuav bench --scenarios S1 --planners ga:n_gen=50 cpsat:time_limit=30 online:ga:n_gen=10
  hetuav bench --scenarios S2 --planners greedy ga --failure-prob 0.3 --seeds 5 --out out/fail
  hetuav bench --robustness --planners greedy ga --instances 10 --out out/robustness
  hetuav bench --scenarios S1 --planners greedy --reference out/bench-full/results.csv"""


class BenchInputError(InputError):
    """A bad option of ``hetuav bench``."""


def add_bench_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``bench`` to the ``hetuav`` sub-commands (``subparsers`` of ``add_subparsers``)."""
    p = subparsers.add_parser("bench", help="benchmark planners over the test sets",
                              formatter_class=argparse.RawDescriptionHelpFormatter,
                              description=BENCH_HELP, epilog=BENCH_EXAMPLES)
    p.add_argument("--scenarios", nargs="+", metavar="S",
                   help=f"test sets to run: S1..S4, SP (default S1 S2 S3 S4; {ROBUSTNESS_SCENARIO} with --robustness)")
    p.add_argument("--planners", nargs="+", metavar="SPEC",
                   help="planner specs NAME[:KEY=VALUE,...], or 'all' (default: every planner available with "
                        "its default options, see 'hetuav planners')")
    p.add_argument("--instances", type=int, default=50, metavar="N",
                   help="the first N instances of each test set, 1..50 (default 50)")
    p.add_argument("--seeds", type=int, default=1, metavar="K", help="episode seeds 0..K-1 per instance (default 1)")
    p.add_argument("--jobs", type=int, default=None, metavar="J",
                   help=f"worker processes (default: the number of cores, {os.cpu_count()}); 1 = in this process")
    p.add_argument("--out", default="out/bench", metavar="DIR", help="output directory (default out/bench)")
    add_perturbation_args(p)
    p.add_argument("--no-cct", action="store_true", help="online planners without CCT (offline plans never use it)")
    p.add_argument("--reference", nargs="+", action="extend", default=[], metavar="CSV",
                   help="results.csv of other sweeps whose runs (CP-SAT's above all) count for the gaps")
    p.add_argument("--save-schedules", action="store_true", help="write every schedule under DIR/schedules/")
    p.add_argument("--retry-errors", action="store_true", help="on resume, run the error rows of results.csv again")
    p.add_argument("--robustness", action="store_true",
                   help=f"the perturbation grid of section 5.5 on {ROBUSTNESS_SCENARIO} (one factor at a time)")
    p.add_argument("--factorial", action="store_true", help="with --robustness: every combination of the levels")
    p.add_argument("--levels", nargs="+", type=float, metavar="X",
                   help="with --robustness: the levels of each factor (default 0 0.1 0.3 0.5)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_bench)
    return p


def run_bench(args: argparse.Namespace) -> int:
    """Run ``hetuav bench`` (see ``BENCH_HELP``); return the exit status."""
    try:
        plan = _check(args)
        _check_outputs(args, plan)
    except InputError as e:
        sys.stderr.write(f"{PROG}: error: {' '.join(str(e).split())}\n")
        return 2
    return _run(args, plan)


# ---- checking the options -------------------------------------------------------------------
def _error(option: str, value: Any, reason: str) -> BenchInputError:
    return BenchInputError(option, value, reason)


def _check(args: argparse.Namespace) -> dict[str, Any]:
    from ..core.config import Perturbation
    from ..core.generator import PAPER_SCENARIOS, SCENARIOS
    from ..core.testsets import TESTSET_SIZE, testset_paths

    scenarios = args.scenarios or ([ROBUSTNESS_SCENARIO] if args.robustness else list(PAPER_SCENARIOS))
    for s in scenarios:
        if s not in SCENARIOS:
            raise _error("--scenarios", s, f"unknown scenario; known: {', '.join(SCENARIOS)}")
    scenarios = list(dict.fromkeys(scenarios))
    if not 1 <= args.instances <= TESTSET_SIZE:
        raise _error("--instances", args.instances, f"must be an integer in [1, {TESTSET_SIZE}]")
    if args.seeds < 1:
        raise _error("--seeds", args.seeds, "must be an integer >= 1")
    jobs = (os.cpu_count() or 1) if args.jobs is None else args.jobs
    if jobs < 1:
        raise _error("--jobs", jobs, "must be an integer >= 1")
    pert_given = any((args.failure_prob, args.param_variation, args.dynamic_rate))
    if args.robustness and pert_given:
        raise _error("--robustness", True, "sets the perturbation levels itself; drop --failure-prob, "
                     "--param-variation and --dynamic-rate")
    if (args.factorial or args.levels) and not args.robustness:
        raise _error("--factorial" if args.factorial else "--levels", True, "goes with --robustness")
    try:
        perturbation_from_args(args)
    except InputError as e:
        raise _error(e.field, e.value, e.reason) from None
    levels = [float(x) for x in (args.levels or DEFAULT_LEVELS)]
    for x in levels:
        if not 0.0 <= x <= 1.0:
            raise _error("--levels", x, "must be numbers in [0, 1]")
    levels = sorted(dict.fromkeys(levels))
    if args.robustness:
        if args.factorial:
            configs = list(itertools.product(levels, levels, levels))
        else:
            configs = [(0.0, 0.0, 0.0)] + [tuple(lv if i == f else 0.0 for i in range(3))
                                           for f in range(3) for lv in levels if lv]
        configs = list(dict.fromkeys(configs))
    else:
        configs = [(float(args.failure_prob), float(args.param_variation), float(args.dynamic_rate))]
    for c in configs:
        Perturbation(*c)

    planners = _planners(args.planners)
    unavailable: dict[str, str] = {}
    for name in planners:
        try:
            _build(name)
        except InputError as e:
            if args.planners and args.planners != ["all"]:
                raise
            # "every planner": those that cannot run here are left out, said loudly
            unavailable[name] = e.reason.removeprefix("cannot run here: ")
    planners = [p for p in planners if p not in unavailable]
    if not planners:
        raise _error("--planners", "all", "no planner can run here")
    paths = {s: testset_paths(s)[: args.instances] for s in scenarios}
    reference: list[dict[str, str]] = []
    for ref in args.reference:
        if not Path(ref).is_file():
            raise _error("--reference", ref, "no such file")
        reference += read_results(ref)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise _error("--out", args.out, "is a file; give a directory")
    return {"scenarios": scenarios, "planners": planners, "unavailable": unavailable,
            "jobs": jobs, "configs": configs,
            "levels": levels, "paths": paths, "reference": reference, "out": out}


def output_files(args: argparse.Namespace, plan: dict[str, Any]) -> list[Path]:
    """The files a sweep writes in ``--out`` (the schedules too), for ``_check_outputs``."""
    out: Path = plan["out"]
    paths = [out / RESULTS_CSV_NAME, out / SWEEPS_LOG, out / ERRORS_LOG, out / "summary.md"]
    for scen in plan["scenarios"]:
        if args.robustness:
            suffix = "" if len(plan["scenarios"]) == 1 else f"_{scen}"
            paths += [out / f"robustness{suffix}.md"]
            paths += [out / f"robustness{suffix}_{factor}.png" for factor in report.PERTURBATION_COLUMNS]
        else:
            paths += [out / f"makespan_box_{scen}.png"]
            paths += [out / f"gantt_{scen}_{report.file_label(name)}.png" for name in plan["planners"]]
    paths += [s.schedule_path() for s in _specs(args, plan) if s.save_schedule]
    return paths


def _check_outputs(args: argparse.Namespace, plan: dict[str, Any]) -> None:
    """Before any run: refuse an output that is an existing FIFO, device, socket or folder,
    or one of the ``--reference`` files (``core.atomic.check_output``). results.csv is read
    and rewritten by design (a resumed sweep keeps its rows)."""
    for path in output_files(args, plan):
        check_output(path, "--out", () if path.name == RESULTS_CSV_NAME else args.reference)


def _planners(names: Sequence[str] | None) -> list[str]:
    from ..planners import planner_names

    available = planner_names()
    if not names or list(names) == ["all"]:
        return sorted(available, key=lambda n: (PLANNER_ORDER.index(n) if n in PLANNER_ORDER else len(PLANNER_ORDER), n))
    specs = []
    for text in names:
        if text == "all":
            raise _error("--planners", text, "'all' stands alone")
        spec = parse_spec(text)
        while spec is not None:
            n = spec.name
            if n not in WRAPPERS and n not in available and not _registered(n):
                known = ", ".join(available)
                raise _error("--planners", text, f"{n}: unknown or not available in this checkout; available: {known}")
            spec = spec.inner
        specs.append(format_spec(text))
    return list(dict.fromkeys(specs))


def _registered(name: str) -> bool:
    """A planner registered at run time (``planners.register``), not one of the built-in names."""
    from ..planners import get_planner

    try:
        get_planner(name)
    except InputError as e:
        return e.field != "planner"  # it exists; its default options are another matter
    except ImportError:
        return True
    return True


def _build(spec: str):
    """Build the planner once here, so that a bad option fails before any run."""
    try:
        return planner_from_spec(spec)
    except ImportError as e:
        raise missing_dependency("--planners", spec, e, BenchInputError) from None
    except InputError as e:
        if spec != parse_spec(spec).name:
            raise  # a bad option (its key is the field) or wrapper: as it is
        raise _error("--planners", spec, f"cannot run here: {e}") from None


# ---- running --------------------------------------------------------------------------------
def _specs(args: argparse.Namespace, plan: dict[str, Any]) -> list[RunSpec]:
    specs = []
    first_seed = 0
    for config in plan["configs"]:
        for scen in plan["scenarios"]:
            for k, path in enumerate(plan["paths"][scen]):
                for seed in range(args.seeds):
                    for name in plan["planners"]:
                        gantt = not args.robustness and k == 0 and seed == first_seed
                        specs.append(RunSpec(
                            scenario=scen, k=k, planner=name, seed=seed, perturbation=tuple(config),
                            cct=not args.no_cct, instance_path=str(path), out_dir=str(plan["out"]),
                            save_schedule=args.save_schedules or gantt))
    return specs


def _run(args: argparse.Namespace, plan: dict[str, Any]) -> int:
    from .machine import machine_line

    out: Path = plan["out"]
    for name, reason in plan["unavailable"].items():
        print(f"{PROG} bench: NOTE: planner {name!r} left out: {reason}", file=sys.stderr)
    specs = _specs(args, plan)
    outcome = run_sweep(specs, out, jobs=plan["jobs"], progress=not args.quiet, retry_errors=args.retry_errors)
    rows = compute_gaps(outcome.rows, plan["reference"])
    rows.sort(key=_sort_key(plan))
    write_results(out / RESULTS_CSV_NAME, rows)

    machine = machine_line()
    command = _command(args)
    wanted = {s.key() for s in specs}
    mine = [r for r in rows if row_key(r) in wanted]
    note = (f"{len(specs)} runs ({len(outcome.new)} run now, {outcome.skipped} already in results.csv) in "
            f"{outcome.wall_time:.1f} s wall with {plan['jobs']} worker(s){_load_note()}"
            + "".join(f"; planner {n} left out: {r}" for n, r in plan["unavailable"].items()))
    if outcome.new:  # the sweeps that ran something, with their times (a resume alone adds nothing)
        with open(out / SWEEPS_LOG, "a") as f:
            f.write(f"- {machine}: `{command}`: {note}\n")
    history = read_text(out / SWEEPS_LOG, "results") if (out / SWEEPS_LOG).exists() else ""
    written = [out / RESULTS_CSV_NAME]
    written.append(report.write_text(out / "summary.md", report.summary_markdown(
        rows, machine, command, plan["planners"], plan["scenarios"], note, history)))
    if args.robustness:
        written += _robustness_outputs(args, plan, rows, machine, command)
    else:
        written += _plots(plan, mine)
    _print_console(plan, mine, args.robustness)
    for path in written:
        print(f"wrote {path}")
    print(f"bench: {note}")
    bad = [r for r in mine if r.get("error") or r.get("valid") == "False"]
    if bad:
        invalid = sum(r.get("valid") == "False" for r in bad)
        sys.stderr.write(f"{PROG} bench: FAILED RUNS: {len(bad) - invalid} error(s), {invalid} INVALID schedule(s); "
                         f"see the FAILURES section of {out / 'summary.md'} and {out / 'errors.log'}\n")
        return 1
    return 0


def _load_note() -> str:
    """The machine's load while the sweep ran: timings on a shared machine need it."""
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:
        return ""
    return f", load average {one:.1f} / {five:.1f} / {fifteen:.1f} (1 / 5 / 15 min) at the end"


def _sort_key(plan: dict[str, Any]):
    scen = {s: i for i, s in enumerate(plan["scenarios"])}
    pl = {p: i for i, p in enumerate(plan["planners"])}

    def key(r: dict[str, str]):
        return (r["failure_prob"], r["param_variation"], r["dynamic_rate"], r["cct"] != "True",
                scen.get(r["scenario"], len(scen)), r["scenario"], pl.get(r["planner"], len(pl)), r["planner"],
                r["instance"], int(r["seed"] or 0))
    return key


def _plots(plan: dict[str, Any], rows: list[dict[str, str]]) -> list[Path]:
    """Box plots and Gantt charts of this sweep's configuration."""
    from ..core.instance_io import load_instance
    from ..core.schedule import load_schedule
    from ..viz.gantt import plot_gantt

    out: Path = plan["out"]
    written = []
    config = report.Config.of(rows[0]) if rows else report.Config()
    for scen in plan["scenarios"]:
        srows = [r for r in rows if r["scenario"] == scen]
        labels = report.ordered((report.planner_label(r) for r in srows), plan["planners"])
        n_inst = len({r["instance"] for r in srows})
        written.append(report.plot_makespan_boxes(
            srows, labels, out / f"makespan_box_{scen}.png",
            f"{scen}: makespan per planner, {n_inst} instance(s), {config.title()}"))
        instance = load_instance(plan["paths"][scen][0])
        for name in plan["planners"]:
            spec = RunSpec(scenario=scen, k=0, planner=name, seed=0, perturbation=(config.failure_prob,
                           config.param_variation, config.dynamic_rate), cct=config.cct, out_dir=str(out))
            path = spec.schedule_path()
            if not path.is_file():
                print(f"bench: no schedule of {scen}/{spec.instance} {name} seed 0 (the run failed?): no Gantt chart",
                      file=sys.stderr)
                continue
            png = plot_gantt(instance, load_schedule(path), out / f"gantt_{scen}_{report.file_label(name)}.png")
            written.append(png)
    return written


def _robustness_outputs(args, plan, rows, machine, command) -> list[Path]:
    out: Path = plan["out"]
    written = []
    for scen in plan["scenarios"]:
        srows = [r for r in rows if r["scenario"] == scen]
        labels = report.ordered((report.planner_label(r) for r in srows if r["planner"] in plan["planners"]),
                                plan["planners"])
        text, plots = report.robustness_markdown(rows, scen, labels, plan["levels"], args.factorial, machine,
                                                 command, cct=not args.no_cct)
        suffix = "" if len(plan["scenarios"]) == 1 else f"_{scen}"
        written.append(report.write_text(out / f"robustness{suffix}.md", text))
        for factor, pts in plots.items():
            written.append(report.plot_robustness(pts, factor, out / f"robustness{suffix}_{factor}.png",
                                                  f"{scen}: {factor.replace('_', ' ')} (others 0), "
                                                  f"{args.instances} instance(s) x {args.seeds} seed(s)"))
    return written


def _print_console(plan: dict[str, Any], rows: list[dict[str, str]], robustness: bool) -> None:
    """A short table per scenario of this sweep: runs, makespan, success rate, solve time."""
    by_config: dict[report.Config, list] = {}
    for r in rows:
        by_config.setdefault(report.Config.of(r), []).append(r)
    for config in sorted(by_config, key=report.Config.sort_key):
        for scen in plan["scenarios"]:
            srows = [r for r in by_config[config] if r["scenario"] == scen]
            if not srows:
                continue
            print(f"{scen}, {config.title()}:")
            table = [["planner", "valid/runs", "makespan", "success", "solve time [s]"]]
            for lab in report.ordered((report.planner_label(r) for r in srows), plan["planners"]):
                lr = [r for r in srows if report.planner_label(r) == lab]
                good = [r for r in lr if report.ok(r)]
                table.append([lab, f"{len(good)}/{len(lr)}", report.fmt_mean_std(report.values(good, "makespan")),
                              report.fmt_mean_std(report.values(good, "success_rate")),
                              report.fmt_mean_std(report.values(good, "solve_time"))])
            widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
            for row in table:
                print("  " + "  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())


def _command(args: argparse.Namespace) -> str:
    """The canonical command line of this sweep (for the reports)."""
    parts = ["hetuav", "bench"]
    if args.robustness:
        parts.append("--robustness")
        if args.factorial:
            parts.append("--factorial")
        if args.levels:
            parts += ["--levels"] + [f"{x:g}" for x in args.levels]
    if args.scenarios:
        parts += ["--scenarios"] + list(args.scenarios)
    if args.planners:
        parts += ["--planners"] + list(args.planners)
    parts += ["--instances", str(args.instances)]
    if args.seeds != 1:
        parts += ["--seeds", str(args.seeds)]
    if args.jobs is not None:
        parts += ["--jobs", str(args.jobs)]
    parts += ["--out", args.out]
    for option in ("failure_prob", "param_variation", "dynamic_rate"):
        if getattr(args, option):
            parts += [f"--{option.replace('_', '-')}", f"{getattr(args, option):g}"]
    if args.no_cct:
        parts.append("--no-cct")
    if args.reference:
        parts += ["--reference"] + list(args.reference)
    if args.save_schedules:
        parts.append("--save-schedules")
    return " ".join(shlex.quote(p) for p in parts)
