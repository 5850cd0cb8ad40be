"""What every ``hetuav`` sub-command shares: the exit statuses, the one-line errors, the
parser class, loading the input files, checking and writing the outputs."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from pathlib import Path

from ..core.atomic import check_output, replacing
from ..core.errors import HetuavError

PROG = "hetuav"

EXIT_OK = 0

EXIT_INVALID = 1
"""The schedule breaks a rule (validate, simulate)."""

EXIT_USAGE = 2
"""Bad input: options, files, names. The same status argparse uses."""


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


def _load_instance(path: str):
    from ..core.instance_io import load_instance
    return load_instance(path)


def _load_schedule(path: str):
    from ..core.schedule import load_schedule
    return load_schedule(path)


def _check_outputs(schedule_path: str | None, gantt_path: str | None, inputs=(), record: str | None = None) -> None:
    """Refuse output paths that cannot work, before any time is spent: a folder, an existing
    FIFO, device or socket, or one of the command's ``inputs`` (``core.atomic.check_output``)."""
    from ..core.atomic import check_output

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
        from ..viz.gantt import plot_gantt
        plot_gantt(instance, schedule, path)
    except ImportError as e:
        raise CliError(f"--gantt needs matplotlib ({e}); run scripts/setup_env.sh") from None
