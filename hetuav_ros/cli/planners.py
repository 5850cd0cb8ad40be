"""``hetuav planners``: list the planner names."""

from __future__ import annotations

import argparse

from .common import _FORMATTER, EXIT_OK


def cmd_planners(args: argparse.Namespace) -> int:
    from ..planners import planner_names

    for name in planner_names():
        print(name)
    return EXIT_OK


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``planners`` to the ``hetuav`` sub-commands."""
    p = sub.add_parser("planners", help="list the planner names", formatter_class=_FORMATTER,
                       description="List the planner names of a planner spec NAME[:KEY=VALUE,...] (hetuav simulate "
                       "--planner, hetuav bench --planners), one per line. The wrapper online:NAME "
                       "follows offline planner NAME's plan under the online rules.",
                       epilog="example:\n  hetuav planners")
    p.set_defaults(func=cmd_planners)
    return p
