"""``hetuav gen``: generate instance files."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..core.atomic import check_output
from .common import _FORMATTER, EXIT_OK, CliError

GEN_HELP = """\
Generate random problem instances (paper section 5.1) and write them as instance files.

Either name a scenario (its sizes and fleet family; any size option or --fleet given too
overrides it) or give all of --n, --m, --p and --d. The same options and seed always give
the same instance. With --count K, seeds seed..seed+K-1 are written into the directory -o,
one <name>.json each.

Fleet families (--fleet; docs/INSTANCES.md): paper (the paper's: distinct random skill
vectors), specialists (m = d types, type k has skill k alone; each task needs a uniform
number 1..d of skills, a uniform subset), mixed (ceil(m/2) specialist types, the others two
skills or more; requirements as paper's).

Scenarios: {scenarios}.
The fixed evaluation instances are in data/testsets/ (never generate with seeds >= 1_000_000
for training; see data/testsets/README.md)."""

GEN_EXAMPLES = """\
examples:
  hetuav gen --scenario S1 --seed 7 -o inst.json
  hetuav gen --n 9 --m 3 --p 20 --d 3 --r-max 2 --dim 3 --seed 1 -o big.json
  hetuav gen --scenario S2 --seed 100 --count 10 -o instances/
  hetuav gen --scenario S2 --fleet specialists --seed 3 -o spec.json
  hetuav gen --scenario SP --seed 12 -o sp.json                          # specialists, SP sizes"""


def cmd_gen(args: argparse.Namespace) -> int:
    from ..core.generator import FLEETS, generate, generate_scenario
    from ..core.instance_io import save_instance

    if args.count < 1:
        raise CliError(f"--count = {args.count}: must be an integer >= 1")
    if args.fleet is not None and args.fleet not in FLEETS:
        raise CliError(f"--fleet = {args.fleet!r}: unknown fleet family; known: {', '.join(FLEETS)}")
    sizes = {k: getattr(args, k) for k in ("n", "m", "p", "d") if getattr(args, k) is not None}
    options: dict[str, Any] = {k: getattr(args, k) for k in ("r_max", "speed", "dim", "duration_max", "fleet")
                               if getattr(args, k) is not None}
    if args.scenario is None:
        missing = [f"--{k}" for k in ("n", "m", "p", "d") if k not in sizes]
        if missing:
            raise CliError(f"give --scenario, or all of --n --m --p --d (missing: {' '.join(missing)})")

    def make(seed: int):
        if args.scenario is not None:
            return generate_scenario(args.scenario, seed, **sizes, **options)
        s = sizes
        family = "" if options.get("fleet", "paper") == "paper" else f"-{options['fleet']}"
        return generate(s["n"], s["m"], s["p"], s["d"], seed,
                        name=f"n{s['n']}m{s['m']}p{s['p']}d{s['d']}{family}-seed{seed}", **options)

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


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``gen`` to the ``hetuav`` sub-commands."""
    from ..core.generator import SCENARIOS

    scenarios = ", ".join(f"{k} (n={s.n} m={s.m} p={s.p} d={s.d}{'' if s.fleet == 'paper' else ' ' + s.fleet})"
                          for k, s in SCENARIOS.items())
    p = sub.add_parser("gen", help="generate instance files", formatter_class=_FORMATTER,
                       description=GEN_HELP.format(scenarios=scenarios), epilog=GEN_EXAMPLES)
    p.add_argument("--scenario", help="scenario name: S1..S4, SP (sets n, m, p, d and the fleet family)")
    p.add_argument("--fleet", metavar="FAMILY",
                   help="fleet family: paper, specialists or mixed (default: the scenario's; paper without one)")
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
    return p
