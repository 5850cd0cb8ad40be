"""``hetuav validate``: check a schedule against its instance."""

from __future__ import annotations

import argparse

from ..core.errors import HetuavError, InputError
from .common import _FORMATTER, EXIT_INVALID, EXIT_OK, _load_instance, _load_schedule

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
    from ..core.validate import validate_schedule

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


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``validate`` to the ``hetuav`` sub-commands."""
    p = sub.add_parser("validate", help="check a schedule against its instance", formatter_class=_FORMATTER,
                       description=VALIDATE_HELP, epilog=VALIDATE_EXAMPLES)
    p.add_argument("instance", metavar="INSTANCE", help="instance file")
    p.add_argument("schedule", metavar="SCHEDULE", help="schedule file")
    p.set_defaults(func=cmd_validate)
    return p
