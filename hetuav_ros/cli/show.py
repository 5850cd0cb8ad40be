"""``hetuav show``: summarise an instance (and a schedule)."""

from __future__ import annotations

import argparse
import math
from typing import Any

from ..core.errors import printable
from .common import _FORMATTER, EXIT_OK, CliError, _check_outputs, _load_instance, _load_schedule, _write_schedule_outputs
from .output import _bits, _print_run_header, _vec, format_number, print_metrics, print_table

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
    from ..core.instance_io import instance_digest
    from ..core.validate import validate_schedule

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
    from ..core.metrics import compute_metrics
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


def _print_timelines(instance, schedule, segments: bool) -> None:
    from ..core.metrics import total_time, uav_failed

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


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``show`` to the ``hetuav`` sub-commands."""
    p = sub.add_parser("show", help="summarise an instance (and a schedule)", formatter_class=_FORMATTER,
                       description=SHOW_HELP, epilog=SHOW_EXAMPLES)
    p.add_argument("instance", metavar="INSTANCE", help="instance file")
    p.add_argument("schedule", nargs="?", metavar="SCHEDULE", help="schedule file (optional)")
    p.add_argument("--segments", action="store_true", help="also list every segment of every UAV")
    p.add_argument("--gantt", metavar="PNG", help="write a Gantt chart of the schedule here")
    p.set_defaults(func=cmd_show)
    return p
