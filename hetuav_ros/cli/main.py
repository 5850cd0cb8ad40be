"""The ``hetuav`` parser (one module of this package per sub-command) and ``main``."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from .. import __version__
from ..core.errors import HetuavError, InputError, printable
from . import gen, planners, service, show, simulate, train, validate
from .common import _FORMATTER, EXIT_INVALID, EXIT_USAGE, PROG, CliError, _Parser


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG, formatter_class=_FORMATTER,
        description="hetuav: decentralised task allocation for heterogeneous UAV fleets.",
        epilog="run 'hetuav COMMAND --help' for the options and examples of each command.\n"
               "exit status: 0 ok, 1 invalid schedule, 2 bad input.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    for module in (gen, simulate, validate, show, planners):
        module.add_parser(sub)
    from ..bench.cli import add_bench_parser
    add_bench_parser(sub)
    train.add_parser(sub)
    service.add_parser(sub)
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
            args, extra = argparse.Namespace(func=train.cmd_train, train_args=argv[1:], command="train"), []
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
