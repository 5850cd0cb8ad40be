"""The ``hetuav`` command line: generate instances, run planners, check and show schedules.

A thin adapter over ``hetuav_ros.core`` and ``hetuav_ros.planners``: it parses options,
calls the core, prints, and writes files. Exit status:

- 0: success (``validate``: the schedule is valid);
- 1: a schedule breaks the rules of the world (``validate``, ``simulate``);
- 2: bad input: a bad option value, a missing or malformed file, an unknown planner or
  scenario. Reported as one line ``hetuav: error: <message>`` on stderr, never a traceback.

Outputs are written only once everything they depend on has succeeded, each atomically,
so a failed command leaves no half-written file behind.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from . import __version__
from .core.atomic import check_output, replacing
from .core.errors import HetuavError, InputError, printable
from .options import add_perturbation_args, missing_dependency, perturbation_from_args

PROG = "hetuav"

EXIT_OK = 0
EXIT_INVALID = 1
"""The schedule breaks a rule (validate, simulate)."""
EXIT_USAGE = 2
"""Bad input: options, files, names. The same status argparse uses."""

USE_RICH = True
"""Print tables with rich when it is installed and stdout is a terminal; False: always plain."""


class CliError(Exception):
    """A user error found by the CLI itself (not by the core); printed as one line, exit 2."""


class PlannerFailed(HetuavError):
    """A planner broke a rule of the simulator (an illegal action): exit 1, not a usage error."""


class _Parser(argparse.ArgumentParser):
    """argparse, but every usage error is one line ``hetuav: error: ...`` (exit 2), like the rest."""

    def error(self, message: str):  # type: ignore[override]
        sys.stderr.write(f"{PROG}: error: {message} (see '{self.prog} --help')\n")
        sys.exit(EXIT_USAGE)


_FORMATTER = argparse.RawDescriptionHelpFormatter


# ---- gen ----------------------------------------------------------------------------------
GEN_HELP = """\
Generate random problem instances (paper section 5.1) and write them as instance files.

Either name a scenario (its sizes; any size option given too overrides it) or give all of
--n, --m, --p and --d. The same options and seed always give the same instance. With
--count K, seeds seed..seed+K-1 are written into the directory -o, one <name>.json each.

Scenarios: {scenarios}.
The fixed evaluation instances are in data/testsets/ (never generate with seeds >= 1_000_000
for training; see data/testsets/README.md)."""

GEN_EXAMPLES = """\
examples:
  hetuav gen --scenario S1 --seed 7 -o inst.json
  hetuav gen --n 9 --m 3 --p 20 --d 3 --r-max 2 --dim 3 --seed 1 -o big.json
  hetuav gen --scenario S2 --seed 100 --count 10 -o instances/"""


def cmd_gen(args: argparse.Namespace) -> int:
    from .core.generator import generate, generate_scenario
    from .core.instance_io import save_instance

    if args.count < 1:
        raise CliError(f"--count = {args.count}: must be an integer >= 1")
    sizes = {k: getattr(args, k) for k in ("n", "m", "p", "d") if getattr(args, k) is not None}
    options: dict[str, Any] = {k: getattr(args, k) for k in ("r_max", "speed", "dim", "duration_max")
                               if getattr(args, k) is not None}
    if args.scenario is None:
        missing = [f"--{k}" for k in ("n", "m", "p", "d") if k not in sizes]
        if missing:
            raise CliError(f"give --scenario, or all of --n --m --p --d (missing: {' '.join(missing)})")

    def make(seed: int):
        if args.scenario is not None:
            return generate_scenario(args.scenario, seed, **sizes, **options)
        s = sizes
        return generate(s["n"], s["m"], s["p"], s["d"], seed, name=f"n{s['n']}m{s['m']}p{s['p']}d{s['d']}-seed{seed}",
                        **options)

    # Generate everything first: a bad option fails before any file is written.
    instances = [make(seed) for seed in range(args.seed, args.seed + args.count)]
    out = Path(args.output)
    if args.count > 1 or out.is_dir():
        if out.exists() and not out.is_dir():
            raise CliError(f"-o = {str(out)!r}: with --count, -o is a directory, and this is a file")
        paths = [out / f"{inst.name}.json" for inst in instances]
    else:
        paths = [out]
    for path in paths:  # every output checked before any is written: a FIFO, device or socket is refused
        check_output(path, "-o")
    for inst, path in zip(instances, paths):
        save_instance(inst, path)
    for inst, path in zip(instances, paths):
        print(f"wrote {path} ({inst.name}: n={inst.n} m={inst.m} p={inst.p} d={inst.d} dim={inst.dim})")
    return EXIT_OK


# ---- simulate -----------------------------------------------------------------------------
SIMULATE_HELP = """\
Run one episode of a planner on an instance through the simulator, check the schedule with
the validator, print its metrics, and optionally write the schedule and a Gantt chart.

The instance is a file, or generated from --scenario and --instance-seed (default: --seed).
--seed seeds the episode: perturbation draws and the planner's own randomness.
--planner takes a planner spec, NAME[:KEY=VALUE,...]: options are the planner's constructor
arguments, values JSON or a bare string; a wrapper prefixes a spec (online:ga:n_gen=10), and
its own options follow its name (online:cache=DIR:ga). Syntax: hetuav_ros/planners/spec.py.
An invalid schedule (a planner or simulator bug) is listed and exits 1; nothing is written.
Outputs (-o, --gantt, --record) are written all or nothing and keep the mode of a file they
replace; a symlink is followed (its target is replaced, the link stays); an output that is
the INSTANCE or an existing FIFO, device or socket is refused, exit 2 (docs/SECURITY.md).
Metric definitions: docs/METRICS.md (or `hetuav simulate --help-metrics`)."""

SIMULATE_EXAMPLES = """\
examples:
  hetuav simulate --scenario S2 --seed 0 --planner greedy
  hetuav simulate inst.json --planner random --seed 3 -o schedule.json --gantt gantt.png
  hetuav simulate --scenario S2 --planner policy:strategy=sample,n_samples=10
  hetuav simulate --scenario S2 --planner online:ga:n_gen=10,pop_size=50  # GA's plan under online rules
  hetuav simulate data/testsets/S1/S1-000.json --failure-prob 0.2 --param-variation 0.1 --json
  hetuav simulate inst.json --no-cct       # the "w/o CCT" ablation"""


def _planner(spec: str):
    from .planners import planner_from_spec

    try:
        return planner_from_spec(spec)
    except ImportError as e:  # a planner whose optional dependency (torch, ortools...) is missing
        raise missing_dependency("--planner", spec, e) from None


def _instance_from_args(args: argparse.Namespace):
    from .core.generator import generate_scenario

    if args.instance is not None and args.scenario is not None:
        raise CliError("give an INSTANCE file or --scenario, not both")
    if args.instance is not None:
        if args.instance_seed is not None:
            raise CliError("--instance-seed goes with --scenario (an instance file has its own seed)")
        return _load_instance(args.instance)
    if args.scenario is None:
        raise CliError("give an INSTANCE file or --scenario (e.g. --scenario S2 --seed 0)")
    seed = args.seed if args.instance_seed is None else args.instance_seed
    return generate_scenario(args.scenario, seed)


def cmd_simulate(args: argparse.Namespace) -> int:
    from .core.config import SimConfig
    from .core.validate import validate_schedule
    from .planners import run_episode

    if args.help_metrics:
        return _print_metric_definitions()
    if args.seed < 0:
        raise CliError(f"--seed = {args.seed}: must be an integer >= 0")
    _check_outputs(args.output, args.gantt, inputs=[args.instance], record=args.record)
    if args.record is not None:
        import importlib.util
        if importlib.util.find_spec("rerun") is None:
            raise CliError("--record needs rerun-sdk; run: bash scripts/setup_env.sh viz")
        if Path(args.record).is_dir():
            raise CliError(f"--record = {args.record!r}: is a directory; give a file name")
    instance = _instance_from_args(args)
    perturbation = perturbation_from_args(args)
    config = SimConfig(cct=not args.no_cct)
    planner = _planner(args.planner)

    try:
        schedule = run_episode(instance, planner, seed=args.seed, config=config, perturbation=perturbation)
    except InputError as e:  # every input was checked above: this is the planner breaking a rule
        raise PlannerFailed(f"planner {args.planner!r} failed on {instance.name or 'the instance'}: {e}") from None
    problems = validate_schedule(instance, schedule)
    if problems:
        sys.stderr.write(f"{PROG}: error: planner {args.planner!r} on {instance.name or 'the instance'} "
                         f"gave an invalid schedule ({len(problems)} problems); nothing written:\n")
        for line in problems:
            sys.stderr.write(f"  {line}\n")
        return EXIT_INVALID

    written = _write_schedule_outputs(instance, schedule, args.output, args.gantt)
    if args.record is not None:
        from .viz.recording import record_schedule
        written.append(Path(record_schedule(instance, schedule, args.record)))
    info = sys.stderr if args.json else sys.stdout
    if args.json:
        print(json.dumps(schedule.metrics, allow_nan=False))
    else:
        _print_run_header(instance, schedule)
        print_metrics(schedule.metrics)
    for path in written:
        print(f"wrote {path}", file=info)
    return EXIT_OK


def cmd_train(args: argparse.Namespace) -> int:
    """Hand over to the trainer's own command line (hetuav_ros/training/ppo.py)."""
    import importlib.util
    if importlib.util.find_spec("torch") is None:
        raise CliError("train needs torch; run: bash scripts/setup_env.sh policy")
    from .training.ppo import main as train_main
    try:
        return train_main(args.train_args)
    except SystemExit as e:  # the trainer's argparse: --help, usage errors
        return e.code if isinstance(e.code, int) else EXIT_USAGE


def _check_outputs(schedule_path: str | None, gantt_path: str | None, inputs=(), record: str | None = None) -> None:
    """Refuse output paths that cannot work, before any time is spent: a folder, an existing
    FIFO, device or socket, or one of the command's ``inputs`` (``core.atomic.check_output``)."""
    from .core.atomic import check_output

    for option, p in (("-o", schedule_path), ("--gantt", gantt_path), ("--record", record)):
        if p is not None and Path(p).is_dir():
            raise CliError(f"{option} = {p!r}: is a directory; give a file name")
        if p is not None:
            check_output(p, option, inputs)
    if schedule_path and gantt_path and Path(schedule_path).resolve() == Path(gantt_path).resolve():
        raise CliError(f"-o and --gantt name the same file {schedule_path!r}")


def _write_schedule_outputs(instance, schedule, schedule_path: str | None, gantt_path: str | None) -> list[Path]:
    """Write the Gantt chart and the schedule; on any failure neither is left behind.

    The chart (the step most likely to fail: matplotlib) is drawn to a temporary file next
    to its target first (``core.atomic.replacing``), then the schedule is saved, then the
    chart is renamed into place: it keeps the mode of a chart it replaces, and a symlink is
    followed (its target is replaced, the link stays).
    """
    written: list[Path] = []
    with contextlib.ExitStack() as stack:
        if gantt_path is not None:
            tmp_png = stack.enter_context(replacing(gantt_path, suffix=".png"))
            _plot(instance, schedule, tmp_png)
        if schedule_path is not None:
            schedule.save(schedule_path)
            written.append(Path(schedule_path))
    if gantt_path is not None:
        written.append(Path(gantt_path))
    return written


def _plot(instance, schedule, path: str | os.PathLike) -> None:
    try:
        from .viz.gantt import plot_gantt
        plot_gantt(instance, schedule, path)
    except ImportError as e:
        raise CliError(f"--gantt needs matplotlib ({e}); run scripts/setup_env.sh") from None


# ---- validate -----------------------------------------------------------------------------
VALIDATE_HELP = """\
Check a schedule file against its instance with the one validator
(hetuav_ros/core/validate.py): timelines, coalitions, durations, perturbation record,
outcome and stored metrics. Prints OK, or one line per problem.

exit status: 0 valid, 1 invalid, 2 a file cannot be read."""

VALIDATE_EXAMPLES = """\
examples:
  hetuav validate inst.json schedule.json
  hetuav gen --scenario S2 --seed 0 -o inst.json && hetuav validate inst.json out/mission/schedule.json"""


def cmd_validate(args: argparse.Namespace) -> int:
    from .core.validate import validate_schedule

    instance = _load_instance(args.instance)
    schedule = _load_schedule(args.schedule)
    try:
        problems = validate_schedule(instance, schedule)
    except HetuavError:
        raise
    except Exception as e:  # a structurally odd file the schedule reader let through
        raise InputError("$", args.schedule, f"cannot be checked: {type(e).__name__}: {e}", args.schedule) from None
    if not problems:
        print(f"OK: {args.schedule} is a valid schedule of {args.instance}")
        return EXIT_OK
    print(f"INVALID: {args.schedule}: {len(problems)} problem{'s' if len(problems) != 1 else ''}")
    for line in problems:
        print(f"  {line}")
    return EXIT_INVALID


# ---- show ---------------------------------------------------------------------------------
SHOW_HELP = """\
Summarise an instance: sizes, UAV types (skills, base, speed, count, UAV ids) and tasks.
With a schedule too: task outcomes, the per-UAV timeline, metrics and the validator's
verdict; --gantt renders the schedule as a PNG."""

SHOW_EXAMPLES = """\
examples:
  hetuav show data/testsets/S1/S1-000.json
  hetuav show inst.json schedule.json
  hetuav show inst.json schedule.json --segments --gantt gantt.png"""


def cmd_show(args: argparse.Namespace) -> int:
    from .core.instance_io import instance_digest
    from .core.validate import validate_schedule

    if args.gantt is not None and args.schedule is None:
        raise CliError("--gantt needs a SCHEDULE to draw")
    if args.segments and args.schedule is None:
        raise CliError("--segments needs a SCHEDULE")
    _check_outputs(None, args.gantt, inputs=[args.instance, args.schedule])
    instance = _load_instance(args.instance)
    schedule = _load_schedule(args.schedule) if args.schedule is not None else None

    _print_instance(instance, schedule)
    if schedule is None:
        return EXIT_OK
    if schedule.instance_digest != instance_digest(instance):
        print(f"note: the schedule was made for {schedule.instance_name!r}, whose digest differs from this instance's")
    _print_run_header(instance, schedule)
    _print_timelines(instance, schedule, args.segments)
    metrics = schedule.metrics or _computed_metrics(instance, schedule)
    print_metrics(metrics)
    try:
        problems = validate_schedule(instance, schedule)
    except Exception as e:  # shown, not fatal: show is for looking at odd files too
        problems = [f"cannot be checked: {type(e).__name__}: {e}"]
    if problems:
        print(f"validation: INVALID, {len(problems)} problems (first: {problems[0]}); see `hetuav validate`")
    else:
        print("validation: OK")
    if args.gantt is not None:
        _write_schedule_outputs(instance, schedule, None, args.gantt)
        print(f"wrote {args.gantt}")
    return EXIT_OK


def _computed_metrics(instance, schedule) -> dict[str, Any]:
    from .core.metrics import compute_metrics
    return compute_metrics(instance, schedule)


def _print_instance(instance, schedule) -> None:
    meta = instance.meta or {}
    origin = ", ".join(f"{k} {meta[k]}" for k in ("scenario", "seed", "generator") if meta.get(k) is not None)
    print(f"instance {printable(instance.name or '(unnamed)')}: n={instance.n} UAVs, m={instance.m} types, "
          f"p={instance.p} tasks, d={instance.d} skills, dim={instance.dim}, t_limit={format_number(instance.t_limit)}"
          + (f" ({printable(origin)})" if origin else ""))
    rows = []
    first = 0
    for i, t in enumerate(instance.uav_types):
        ids = f"uav_{first}" if t.count == 1 else f"uav_{first}..uav_{first + t.count - 1}"
        rows.append([str(i), _bits(t.skills), _vec(t.base), format_number(t.speed), str(t.count), ids])
        first += t.count
    print_table("UAV types", ["type", "skills", "base", "speed", "count", "UAVs"], rows)

    columns = ["task", "position", "requirement", "duration"]
    if schedule is not None:
        columns += ["status", "done at", "coalition"]
    rows = []
    for j, t in enumerate(instance.tasks):
        row = [str(j), _vec(t.position), _bits(t.requirement), format_number(t.duration)]
        if schedule is not None:
            rec = schedule.tasks[j] if j < len(schedule.tasks) else None
            run = rec.done_run if rec is not None else None
            row += [rec.status if rec is not None else "-",
                    f"{format_number(run.start)}..{format_number(run.end)}" if run is not None else "-",
                    " ".join(f"uav_{u}" for u in run.coalition) if run is not None else "-"]
        rows.append(row)
    print_table("tasks", columns, rows)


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


def _print_timelines(instance, schedule, segments: bool) -> None:
    from .core.metrics import total_time, uav_failed

    rows = []
    for tl in schedule.uavs:
        segs = tl.segments
        busy = {"fly": 0.0, "wait": 0.0, "execute": 0.0}
        executed = []
        for s in segs:
            if s.kind in busy:
                busy[s.kind] += float(s.end) - float(s.start)
            if s.kind == "execute":
                executed.append(f"t{s.target}@{format_number(s.start)}")
        if uav_failed(segs):
            end = f"failed {format_number(segs[-1].start)}"
        elif segs and _same_point(segs[-1].end_pos, instance.uav_base[tl.id]):
            end = f"home {format_number(total_time(segs))}"
        else:
            end = f"away {format_number(segs[-1].end) if segs else '-'}"
        rows.append([f"uav_{tl.id}", str(tl.type), " ".join(executed) or "-", format_number(busy["fly"]),
                     format_number(busy["wait"]), format_number(busy["execute"]), end])
    print_table("per-UAV timeline", ["UAV", "type", "executes (task@start)", "fly", "wait", "execute", "end"], rows)
    if not segments:
        return
    for tl in schedule.uavs:
        print(f"uav_{tl.id} (type {tl.type}, speed {format_number(tl.speed)}):")
        for k, s in enumerate(tl.segments):
            where = "base" if s.target is None else f"task {s.target}"
            what = {"fly": f"fly to {where}", "wait": f"wait at {where}", "execute": f"execute {where}",
                    "base": "at base", "failed": "failed"}.get(s.kind, s.kind)
            print(f"  {k:3d}  {format_number(s.start):>8} .. {format_number(s.end):>8}  {what}  "
                  f"{_vec(s.start_pos)} -> {_vec(s.end_pos)}")


def _same_point(a, b, tol: float = 1e-6) -> bool:
    return len(a) == len(b) and math.dist(a, b) <= tol


# ---- planners -----------------------------------------------------------------------------
def cmd_planners(args: argparse.Namespace) -> int:
    from .planners import planner_names

    for name in planner_names():
        print(name)
    return EXIT_OK


# ---- shared: loading, printing ---------------------------------------------------------------
def _load_instance(path: str):
    from .core.instance_io import load_instance
    return load_instance(path)


def _load_schedule(path: str):
    from .core.schedule import load_schedule
    return load_schedule(path)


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
    from .core.metrics import METRICS

    known = {k for k, _ in METRICS}
    rows = [[k, format_number(metrics.get(k)), definition] for k, definition in METRICS if k in metrics]
    rows += [[k, format_number(v), ""] for k, v in metrics.items() if k not in known]
    print_table("metrics", ["metric", "value", "definition"], rows, right=(1,))


def _print_metric_definitions() -> int:
    from .core.metrics import METRICS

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


# ---- the parser ---------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from .core.generator import SCENARIOS

    scenarios = ", ".join(f"{k} (n={s.n} m={s.m} p={s.p} d={s.d})" for k, s in SCENARIOS.items())
    parser = _Parser(
        prog=PROG, formatter_class=_FORMATTER,
        description="hetuav: decentralised task allocation for heterogeneous UAV fleets.",
        epilog="run 'hetuav COMMAND --help' for the options and examples of each command.\n"
               "exit status: 0 ok, 1 invalid schedule, 2 bad input.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("gen", help="generate instance files", formatter_class=_FORMATTER,
                       description=GEN_HELP.format(scenarios=scenarios), epilog=GEN_EXAMPLES)
    p.add_argument("--scenario", help="scenario name: S1..S4 (sets n, m, p, d)")
    p.add_argument("--n", type=int, help="number of UAVs (divisible by --m)")
    p.add_argument("--m", type=int, help="number of UAV types")
    p.add_argument("--p", type=int, help="number of tasks")
    p.add_argument("--d", type=int, help="number of skills")
    p.add_argument("--r-max", type=int, help="largest entry of a task requirement (default 1)")
    p.add_argument("--dim", type=int, help="spatial dimension, 2 or 3 (default 2)")
    p.add_argument("--speed", type=float, help="UAV speed in area units per time unit (default 0.2)")
    p.add_argument("--duration-max", type=float, help="task durations are uniform in (0, this) (default 5)")
    p.add_argument("--seed", type=int, default=0, help="generator seed, >= 0 (default 0)")
    p.add_argument("--count", type=int, default=1, help="write this many instances, seeds seed..seed+K-1 (default 1)")
    p.add_argument("-o", "--output", required=True, metavar="PATH",
                   help="instance file; with --count (or an existing directory) a directory of <name>.json "
                        "(a symlink is followed; a FIFO or device is refused: docs/SECURITY.md)")
    p.set_defaults(func=cmd_gen)

    p = sub.add_parser("simulate", help="run a planner on an instance", formatter_class=_FORMATTER,
                       description=SIMULATE_HELP, epilog=SIMULATE_EXAMPLES)
    p.add_argument("instance", nargs="?", metavar="INSTANCE", help="instance file (or use --scenario)")
    p.add_argument("--scenario", help="generate the instance of this scenario (S1..S4) instead")
    p.add_argument("--instance-seed", type=int, help="seed of the generated instance (default: --seed)")
    p.add_argument("--planner", default="greedy", metavar="SPEC",
                   help="planner spec NAME[:KEY=VALUE,...], e.g. policy:strategy=sample,n_samples=5 or "
                        "online:ga:n_gen=10 (names: 'hetuav planners'; default greedy)")
    p.add_argument("--seed", type=int, default=0, help="episode seed: perturbations, planner randomness (default 0)")
    p.add_argument("--no-cct", action="store_true", help="switch the Cascaded Commitment Timeout off (ablation)")
    add_perturbation_args(p)
    p.add_argument("-o", "--output", metavar="SCHEDULE", help="write the schedule (JSON) here")
    p.add_argument("--gantt", metavar="PNG", help="write a Gantt chart of the schedule here")
    p.add_argument("--record", metavar="RRD", help="write a Rerun recording of the mission here (needs rerun-sdk)")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object instead of a table")
    p.add_argument("--help-metrics", action="store_true", help="print every metric's definition and exit")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("validate", help="check a schedule against its instance", formatter_class=_FORMATTER,
                       description=VALIDATE_HELP, epilog=VALIDATE_EXAMPLES)
    p.add_argument("instance", metavar="INSTANCE", help="instance file")
    p.add_argument("schedule", metavar="SCHEDULE", help="schedule file")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("show", help="summarise an instance (and a schedule)", formatter_class=_FORMATTER,
                       description=SHOW_HELP, epilog=SHOW_EXAMPLES)
    p.add_argument("instance", metavar="INSTANCE", help="instance file")
    p.add_argument("schedule", nargs="?", metavar="SCHEDULE", help="schedule file (optional)")
    p.add_argument("--segments", action="store_true", help="also list every segment of every UAV")
    p.add_argument("--gantt", metavar="PNG", help="write a Gantt chart of the schedule here")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("planners", help="list the planner names", formatter_class=_FORMATTER,
                       description="List the planner names of a planner spec NAME[:KEY=VALUE,...] (hetuav simulate "
                       "--planner, hetuav bench --planners), one per line. The wrapper online:NAME "
                       "follows offline planner NAME's plan under the online rules.",
                       epilog="example:\n  hetuav planners")
    p.set_defaults(func=cmd_planners)
    from .bench.cli import add_bench_parser
    add_bench_parser(sub)
    p = sub.add_parser("train", help="train the policy with PPO (see 'hetuav train --help')", add_help=False)
    p.add_argument("train_args", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_train)
    parser.commands = dict(sub.choices)  # type: ignore[attr-defined]
    return parser


def _one_line(text: str) -> str:
    return printable(" ".join(str(text).split()), limit=2000)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``hetuav`` command line; return the exit status."""
    parser = build_parser()
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        if argv[:1] == ["train"]:  # the trainer parses its own options (and --help)
            args, extra = argparse.Namespace(func=cmd_train, train_args=argv[1:], command="train"), []
        else:
            args, extra = parser.parse_known_args(argv)
        if extra:  # reported by the subcommand's parser, so the hint names its --help
            parser.commands[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as e:  # --help, --version, usage errors: argparse exits; main returns
        return e.code if isinstance(e.code, int) else EXIT_USAGE
    try:
        return args.func(args)
    except (InputError, CliError) as e:
        message = str(e)
    except HetuavError as e:  # a rule broken on purpose-checked data, e.g. a simulator safety net
        sys.stderr.write(f"{PROG}: error: {_one_line(e)}\n")
        return EXIT_INVALID
    except OSError as e:  # writing an output or reading an input outside the loaders
        where = f"{e.filename}: " if e.filename else ""
        message = f"{where}{e.strerror or e}"
    except KeyboardInterrupt:
        sys.stderr.write(f"{PROG}: interrupted\n")
        return 130
    sys.stderr.write(f"{PROG}: error: {_one_line(message)}\n")
    return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
