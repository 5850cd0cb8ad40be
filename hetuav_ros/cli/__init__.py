"""The ``hetuav`` command line: generate instances, run planners, check and show schedules.

A thin adapter over ``hetuav_ros.core`` and ``hetuav_ros.planners``: it parses options,
calls the core, prints, and writes files; one module per sub-command (``gen``,
``simulate``, ``validate``, ``show``, ``planners``, ``train``; ``bench`` is
``hetuav_ros.bench.cli``), ``common`` and ``output`` shared, ``main`` the parser. Exit status:

- 0: success (``validate``: the schedule is valid);
- 1: a schedule breaks the rules of the world (``validate``, ``simulate``);
- 2: bad input: a bad option value, a missing or malformed file, an unknown planner or
  scenario. Reported as one line ``hetuav: error: <message>`` on stderr, never a traceback.

Outputs are written only once everything they depend on has succeeded, each atomically,
so a failed command leaves no half-written file behind.
"""

from __future__ import annotations

from . import output
from .common import EXIT_INVALID, EXIT_OK, EXIT_USAGE, PROG, CliError, PlannerFailed, _Parser
from .main import build_parser, main
from .output import format_number, print_metrics, print_table

__all__ = ["EXIT_INVALID", "EXIT_OK", "EXIT_USAGE", "PROG", "CliError", "PlannerFailed", "build_parser", "format_number",
           "main", "output", "print_metrics", "print_table"]
