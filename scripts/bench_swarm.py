#!/usr/bin/env python3
"""Measure the decentralised deployment: one world_sim + N uav_node processes per mission.

    .venv/bin/python scripts/bench_swarm.py --scenario S4 --seeds 0 --modes lockstep,free
    .venv/bin/python scripts/bench_swarm.py --scenario S2 --seeds 0,1,2 --modes lockstep,free --time-scale 5

For each mission it reports: discovery (launcher start -> the world saw every UAV with a
full mesh; and the world's own count from its start), memory of each UAV process (RSS and
PSS, the peak of samples taken every 0.5 s during the mission), whether torch was loaded
in any UAV process, the latency from a UAV learning it is free to the world receiving its
answer (median, p99, max), mission wall time, and the results (success, makespan). With
both modes, the relative difference of free-running to lockstep, per instance.
Writes everything to --json (default out/bench_swarm.json). Needs rclpy (requirements/ros.txt).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hetuav_ros.core.generator import generate_scenario  # noqa: E402
from hetuav_ros.core.instance_io import save_instance  # noqa: E402
from hetuav_ros.ros.launch import Swarm  # noqa: E402


def memory_kb(pid: int) -> tuple[int, int] | None:
    """(RSS, PSS) of a process in kB, None if it is gone."""
    try:
        rss = pss = 0
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Rss:"):
                rss = int(line.split()[1])
            elif line.startswith("Pss:"):
                pss = int(line.split()[1])
        return rss, pss
    except OSError:
        return None


def loads_torch(pid: int) -> bool:
    try:
        return "libtorch" in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def run_one(out: Path, scenario: str, seed: int, mode: str, time_scale: float, planner: str,
            swarm_options: dict | None = None) -> dict:
    """One mission, measured; ``planner``: a planner spec. ``swarm_options``: more ``Swarm``
    arguments (``transport="zenoh"``, ...)."""
    inst = generate_scenario(scenario, seed)
    out.mkdir(parents=True, exist_ok=True)
    save_instance(inst, out / "instance.json")
    peaks: dict[int, list[int]] = {}
    torch_seen = set()
    stop = threading.Event()
    t_launch = time.monotonic()
    load_before = os.getloadavg()[0]
    t_running: list[float] = []

    with Swarm(out, out / "instance.json", inst.n, run_id=uuid.uuid4().hex[:12], seed=seed, planner=planner,
               time_mode=mode, time_scale=time_scale, log_level="warning", discovery_timeout=180,
               **(swarm_options or {})) as swarm:
        def sample() -> None:
            while not stop.is_set():
                st = swarm.latest_status()
                if st.get("phase") in ("running", "done") and not t_running:
                    t_running.append(time.monotonic())
                for u, p in list(swarm.uavs.items()):
                    m = memory_kb(p.pid)
                    if m is not None:
                        old = peaks.get(u, [0, 0])
                        peaks[u] = [max(old[0], m[0]), max(old[1], m[1])]
                        if u not in torch_seen and loads_torch(p.pid):
                            torch_seen.add(u)
                stop.wait(0.5)

        swarm.start()
        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        result = swarm.wait(900)
        stop.set()
        sampler.join()
    s = result.summary or {}
    dep = s.get("deployment", {})
    rss = sorted(v[0] for v in peaks.values())
    pss = sorted(v[1] for v in peaks.values())
    m = s.get("metrics", {})
    return {
        "scenario": scenario, "seed": seed, "n": inst.n, "mode": mode, "transport": swarm.transport,
        "time_scale": time_scale if mode == "free" else None, "planner": planner,
        "exit_code": result.exit_code, "mission_complete": s.get("mission_complete"),
        "discovery_from_launch_s": round(t_running[0] - t_launch, 2) if t_running else None,
        "discovery_world_s": dep.get("discovery_s"), "start_processes_s": round(result.started_s, 2),
        "mission_wall_s": dep.get("wall_s"),
        "uav_rss_mb": {"max": round(rss[-1] / 1024, 1), "median": round(rss[len(rss) // 2] / 1024, 1)} if rss else None,
        "uav_pss_mb": {"max": round(pss[-1] / 1024, 1), "median": round(pss[len(pss) // 2] / 1024, 1)} if pss else None,
        "torch_in_uav_processes": len(torch_seen),
        "latency_free_to_received_ms": dep.get("latency_free_to_received_ms"),
        "ticket_round_trip_ms": dep.get("ticket_round_trip_ms"),
        "failures_noticed": dep.get("failures_noticed"), "not_discovered": dep.get("not_discovered"),
        "decisions": dep.get("decisions"), "rejected_decisions": dep.get("rejected_decisions"),
        "cct_mismatch": dep.get("cct", {}).get("mismatch"),
        "success_rate": m.get("success_rate"), "makespan": m.get("makespan"),
        "messages_dropped": s.get("messages", {}).get("rejected_total"),
        "load_average_1min": {"before": round(load_before, 1), "after": round(os.getloadavg()[0], 1)},
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="S4")
    ap.add_argument("--seeds", default="0", help="comma-separated episode/instance seeds")
    ap.add_argument("--modes", default="lockstep,free")
    ap.add_argument("--time-scale", type=float, default=5.0, help="free mode: sim units per wall second")
    ap.add_argument("--planner", default="greedy", metavar="SPEC",
                    help="the UAVs' planner spec, e.g. policy:path=policies/x.npz (default greedy)")
    ap.add_argument("--out", default=str(ROOT / "out" / "bench_swarm"))
    ap.add_argument("--json", default=str(ROOT / "out" / "bench_swarm.json"))
    args = ap.parse_args()
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        for mode in args.modes.split(","):
            print(f"[bench_swarm] {args.scenario} seed {seed} {mode} ...", file=sys.stderr, flush=True)
            row = run_one(Path(args.out) / f"{args.scenario}-{seed}-{mode}", args.scenario, seed, mode,
                          args.time_scale, args.planner)
            rows.append(row)
            print(json.dumps(row), flush=True)
    pairs = {}
    for r in rows:
        pairs.setdefault(r["seed"], {})[r["mode"]] = r
    comparison = []
    for seed, d in sorted(pairs.items()):
        if "lockstep" in d and "free" in d and d["lockstep"]["makespan"] and d["free"]["makespan"]:
            a, b = d["lockstep"]["makespan"], d["free"]["makespan"]
            comparison.append({"seed": seed, "makespan_lockstep": a, "makespan_free": b,
                               "relative_difference": round((b - a) / a, 4),
                               "success_lockstep": d["lockstep"]["success_rate"],
                               "success_free": d["free"]["success_rate"]})
    report = {"host": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}, "runs": rows,
              "free_vs_lockstep": comparison}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    for c in comparison:
        print(f"seed {c['seed']}: makespan lockstep {c['makespan_lockstep']:.3f}, free {c['makespan_free']:.3f} "
              f"({100 * c['relative_difference']:+.2f}%), success {c['success_lockstep']} / {c['success_free']}")
    print(f"wrote {args.json}")
    return 0 if all(r["mission_complete"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
