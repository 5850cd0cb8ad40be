"""Command-line option helpers shared by ``hetuav simulate``, ``hetuav bench``,
``scripts/launch_swarm.py`` and the trainer: the perturbation options, one option per field
of a settings dataclass, and the one message for a planner whose optional dependency is
missing. (Planner specs themselves: ``planners/spec.py``.)"""

from __future__ import annotations

import argparse

from .core.errors import InputError


def add_dataclass_options(ap: argparse.ArgumentParser, cls) -> None:
    """One ``--field-name`` option per field of dataclass ``cls`` (booleans: ``--x`` / ``--no-x``),
    its default the field's, its help the field's ``metadata["help"]``; fields whose metadata
    says ``derived`` are left out (the trainer's settings, ``training/ppo.py``)."""
    from dataclasses import fields

    for f in fields(cls):
        if f.metadata.get("derived"):
            continue
        flag = "--" + f.name.replace("_", "-")
        if f.type in ("bool", bool):
            ap.add_argument(flag, default=f.default, action=argparse.BooleanOptionalAction, help=f.metadata["help"])
        else:
            typ = {"int": int, "float": float, "str": str}[f.type if isinstance(f.type, str) else f.type.__name__]
            ap.add_argument(flag, type=typ, default=f.default, help=f.metadata["help"])


def add_perturbation_args(p: argparse.ArgumentParser) -> None:
    """The perturbation options of paper section 5.5 (``hetuav simulate``, ``hetuav bench``,
    ``scripts/launch_swarm.py``); ``perturbation_from_args`` reads them back."""
    p.add_argument("--failure-prob", type=float, default=0.0, metavar="P",
                   help="each UAV fails with this probability, in [0, 1] (default 0)")
    p.add_argument("--param-variation", type=float, default=0.0, metavar="V",
                   help="speeds and durations vary in [1-V, 1+V] x nominal, V in [0, 1] (default 0)")
    p.add_argument("--dynamic-rate", type=float, default=0.0, metavar="R",
                   help="share of tasks that appear during the episode, in [0, 1] (default 0)")


def perturbation_from_args(args: argparse.Namespace):
    """The ``Perturbation`` of ``add_perturbation_args``'s options; its errors are reported
    against the option names (``InputError`` with field ``--failure-prob`` etc.)."""
    from .core.config import Perturbation

    values = {"failure_prob": args.failure_prob, "param_variation": args.param_variation,
              "dynamic_rate": args.dynamic_rate}
    try:
        return Perturbation(**values)
    except InputError as e:
        option = "--" + e.field.rsplit(".", 1)[-1].replace("_", "-")
        raise InputError(option, e.value, e.reason) from None


def missing_dependency(option: str, spec: str, error: ImportError, cls: type[InputError] = InputError) -> InputError:
    """The error (a ``cls``) for ``option``'s planner ``spec`` when building it raised ``error``:
    a planner whose optional dependency (torch, ortools...) is not installed."""
    return cls(option, spec, f"needs {error.name or error}, which is not installed "
               "(see requirements/ and scripts/setup_env.sh)")
