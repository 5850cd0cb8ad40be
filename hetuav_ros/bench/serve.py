"""The served swarm's request path, measured (``scripts/bench_serve.py``).

Per transport, one served mission (``launch_swarm.py --serve``, free time) of a scenario:
once the fleet is idle, ``requests`` tasks are sent one after another with the ``hetuav
task add --wait`` tool, each a separate process as a user would run it. Per request: the
tool's wall time to the world's answer (Python start, joining the mission, the answer) and
to the task's ``done``, and, from the world's metrics.json, request -> done in simulation
time. Then SIGINT, and the served mission's schedule is validated.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..core.instance_io import load_instance
from ..core.schedule import load_schedule
from ..core.validate import validate_schedule

ROOT = Path(__file__).resolve().parents[2]


def _request_args(inst, k: int, rng: np.random.Generator) -> list[str]:
    """A task the fleet can cover: one skill some UAV has, at a random place."""
    have = np.flatnonzero(inst.uav_skills.sum(axis=0) > 0)
    req = np.zeros(inst.d, dtype=int)
    req[rng.choice(have)] = 1
    pos = rng.uniform(0.05, 0.95, inst.dim)
    return ["--position", ",".join(f"{x:.4f}" for x in pos), "--requirement", ",".join(map(str, req)),
            "--duration", "1.0", "--id", f"bench-{k}"]


def serve_requests(scenario: str, seed: int, transport: str, requests: int, planner: str = "greedy",
                   time_scale: float = 10.0, out: Path | None = None) -> dict[str, Any]:
    """One served mission over ``transport`` with ``requests`` tool requests (module docstring)."""
    out = Path(out or tempfile.mkdtemp(prefix=f"hetuav-serve-{transport}-"))
    ep = out / "endpoint.json"
    cmd = [sys.executable, str(ROOT / "scripts" / "launch_swarm.py"), "--scenario", scenario, "--seed", str(seed),
           "--serve", "--planner", planner, "--time-scale", str(time_scale), "--transport", transport,
           "--endpoint", str(ep), "-o", str(out / "run")]
    launcher = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    rows: list[dict[str, Any]] = []
    try:
        t0 = time.monotonic()
        while not ep.exists():
            if launcher.poll() is not None or time.monotonic() - t0 > 300:
                raise RuntimeError(f"the served swarm did not come up: {launcher.communicate()[1][-2000:]}")
            time.sleep(0.2)
        inst = load_instance(out / "run" / "instance.json")
        rng = np.random.default_rng(seed)
        time.sleep(2.0)
        for k in range(requests):
            w0 = time.monotonic()
            tool = subprocess.Popen([sys.executable, "-m", "hetuav_ros", "task", "add", *_request_args(inst, k, rng),
                                     "--wait", "--endpoint", str(ep)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True, cwd=ROOT)
            answered = None
            lines = []
            for line in tool.stdout:
                lines.append(line)
                if answered is None and "accepted" in line:
                    answered = time.monotonic() - w0
            tool.wait(timeout=120)
            rows.append({"request": f"bench-{k}", "exit": tool.returncode, "to_answer_s": answered,
                         "to_done_s": time.monotonic() - w0, "output": "".join(lines)[-300:]})
        launcher.send_signal(signal.SIGINT)
        launcher.communicate(timeout=120)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.communicate()
    metrics = json.loads((out / "run" / "metrics.json").read_text())
    sched = load_schedule(out / "run" / "schedule.json")
    problems = validate_schedule(load_instance(out / "run" / "instance.json"), sched)
    sim = {r["request"]: r for r in metrics["service"]["requests"]}
    for r in rows:
        r["request_to_done_sim"] = sim.get(r["request"], {}).get("request_to_done")
    ok = [r for r in rows if r["exit"] == 0]
    return {"scenario": scenario, "seed": seed, "transport": transport, "planner": planner, "requests": requests,
            "done": len(ok), "schedule_valid": not problems, "discovery_s": metrics["deployment"]["discovery_s"],
            "to_answer_s": _summary([r["to_answer_s"] for r in ok]),
            "to_done_s": _summary([r["to_done_s"] for r in ok]),
            "request_to_done_sim": _summary([r["request_to_done_sim"] for r in ok]),
            "busy_periods": len(metrics["service"]["busy_periods"]), "rows": rows, "launcher_exit": launcher.returncode}


def _summary(xs) -> dict[str, float] | None:
    xs = [x for x in xs if x is not None]
    if not xs:
        return None
    return {"median": round(float(np.median(xs)), 3), "p95": round(float(np.percentile(xs, 95)), 3),
            "max": round(float(max(xs)), 3)}
