#!/usr/bin/env python3
"""Write (or check) the fixed test sets: data/testsets/<S>/<S>-000.json .. <S>-049.json.

Seeds: instance k of scenario S1, S2, S3, S4, SP has seed 1_000_000 * (1..5) + k (see
hetuav_ros/core/testsets.py and data/testsets/README.md).

    python3 scripts/make_testsets.py           # (re)write every file
    python3 scripts/make_testsets.py --check   # exit 1 if any file differs from its seed
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hetuav_ros.core.errors import InputError  # noqa: E402
from hetuav_ros.core.files import read_text  # noqa: E402
from hetuav_ros.core.generator import SCENARIOS  # noqa: E402
from hetuav_ros.core.instance_io import instance_to_json, save_instance  # noqa: E402
from hetuav_ros.core.testsets import TESTSET_DIR, TESTSET_SIZE, make_testset_instance, testset_path  # noqa: E402


def _read(path: Path) -> str | None:
    """The file's text through the bounded reader; None when it cannot be read (it differs)."""
    try:
        return read_text(path, "instance")
    except InputError:
        return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="write nothing; report files that differ from their seed")
    ap.add_argument("--root", type=Path, default=TESTSET_DIR, help=f"output folder (default {TESTSET_DIR})")
    args = ap.parse_args(argv)
    bad = 0
    total = 0
    for scenario in SCENARIOS:
        for k in range(TESTSET_SIZE):
            inst = make_testset_instance(scenario, k)
            path = testset_path(scenario, k, args.root)
            if args.check:
                expected = instance_to_json(inst) + "\n"
                if not path.is_file() or _read(path) != expected:
                    print(f"{path}: differs from seed {inst.meta['seed']}", file=sys.stderr)
                    bad += 1
            else:
                save_instance(inst, path)
                total += path.stat().st_size
    if args.check:
        print(f"{TESTSET_SIZE * len(SCENARIOS) - bad} files match, {bad} differ")
        return 1 if bad else 0
    print(f"wrote {TESTSET_SIZE * len(SCENARIOS)} files under {args.root}, {total / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
