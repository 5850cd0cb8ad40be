"""``hetuav train``: hand over to the trainer's own command line."""

from __future__ import annotations

import argparse

from .common import EXIT_USAGE, CliError


def cmd_train(args: argparse.Namespace) -> int:
    """Hand over to the trainer's own command line (hetuav_ros/training/commands.py: PPO, expert-label, expert-fit)."""
    import importlib.util
    if importlib.util.find_spec("torch") is None:
        raise CliError("train needs torch; run: bash scripts/setup_env.sh policy")
    from ..training.commands import main as train_main
    try:
        return train_main(args.train_args)
    except SystemExit as e:  # the trainer's argparse: --help, usage errors
        return e.code if isinstance(e.code, int) else EXIT_USAGE


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``train`` to the ``hetuav`` sub-commands (its options are the trainer's)."""
    p = sub.add_parser("train", help="train the policy: PPO, or expert iteration (hetuav train expert-label / "
                                     "expert-fit; see --help)", add_help=False)
    p.add_argument("train_args", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_train)
    return p
