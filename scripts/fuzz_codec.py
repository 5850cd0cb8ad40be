#!/usr/bin/env python3
"""Property-based fuzz of the message codec: cases, refusals by reason, throughput.

    .venv/bin/python scripts/fuzz_codec.py --cases 10000 --seed 0

The loop and the strategies are ``hetuav_ros.bench.fuzz``; exit 1 if any payload made a
decoder raise anything but ``MessageRejected``. docs/ROS.md ("Messages") has the results.
"""

from __future__ import annotations

import argparse
import json
import sys

from hetuav_ros.bench.fuzz import run_fuzz
from hetuav_ros.bench.machine import machine_line


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000, help="payloads to generate (default 10000)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.cases < 1:
        ap.error(f"--cases = {args.cases}: expected >= 1")
    res = run_fuzz(args.cases, args.seed).to_dict()
    res["machine"] = machine_line()
    print(json.dumps(res, indent=1))
    return 1 if res["unexpected"] else 0


if __name__ == "__main__":
    sys.exit(main())
