"""``hetuav simulate``: run a planner on an instance."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..core.errors import InputError
from ..options import add_perturbation_args, missing_dependency, perturbation_from_args
from .common import (_FORMATTER, EXIT_INVALID, EXIT_OK, PROG, CliError, PlannerFailed, _check_outputs, _load_instance,
                     _write_schedule_outputs)
from .output import _print_metric_definitions, _print_run_header, print_metrics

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
    from ..planners import planner_from_spec

    try:
        return planner_from_spec(spec)
    except ImportError as e:  # a planner whose optional dependency (torch, ortools...) is missing
        raise missing_dependency("--planner", spec, e) from None


def _instance_from_args(args: argparse.Namespace):
    from ..core.generator import generate_scenario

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
    from ..core.config import SimConfig
    from ..core.validate import validate_schedule
    from ..planners import run_episode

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
        from ..viz.recording import record_schedule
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


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``simulate`` to the ``hetuav`` sub-commands."""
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
    return p
