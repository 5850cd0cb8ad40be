#!/usr/bin/env python3
"""The served swarm's request path: ``hetuav task add --wait`` against a ``--serve`` swarm.

    .venv/bin/python scripts/bench_serve.py                                  # S2, ROS 2 and Zenoh, 10 requests
    .venv/bin/python scripts/bench_serve.py --scenario S4 --transports ros2 --requests 5

Per transport (one after the other, same machine): the tool's wall time from its start to
the world's answer and to the task's done, and request -> done in simulation time (the
loops: ``hetuav_ros/bench/serve.py``). Writes --json (default out/bench_serve.json).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hetuav_ros.bench.serve import serve_requests  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="S2")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--transports", default="ros2,zenoh")
    ap.add_argument("--requests", type=int, default=10)
    ap.add_argument("--planner", default="greedy")
    ap.add_argument("--json", default=str(ROOT / "out" / "bench_serve.json"))
    args = ap.parse_args(argv)
    results = []
    for transport in args.transports.split(","):
        r = serve_requests(args.scenario, args.seed, transport, args.requests, args.planner)
        results.append(r)
        print(f"{transport:6s} done {r['done']}/{r['requests']}, valid {r['schedule_valid']}, discovery "
              f"{r['discovery_s']:.2f} s; tool -> answer {r['to_answer_s']}, tool -> done {r['to_done_s']} (wall s); "
              f"request -> done {r['request_to_done_sim']} (sim)", flush=True)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    return 0 if all(r["done"] == r["requests"] and r["schedule_valid"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
