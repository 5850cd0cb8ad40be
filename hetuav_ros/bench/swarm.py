"""The deployment benchmarks' measuring loops (``scripts/bench_swarm.py``,
``scripts/bench_transports.py``): one world_sim + N UAV processes per mission, measured.

``run_one`` runs one mission through ``launch.Swarm`` and reports discovery (launcher start
-> the world saw every UAV with a full mesh; and the world's own count from its start), the
peak RSS and PSS of each UAV process (sampled every 0.5 s), whether torch was loaded in any
UAV process, the latency from a UAV learning it is free to the world receiving its answer,
mission wall time and the results. ``free_vs_lockstep`` pairs the two modes per seed;
``transport_table`` puts several transports side by side.
"""

from __future__ import annotations

import os
import time
import uuid
from pathlib import Path

from ..core.generator import generate_scenario
from ..core.instance_io import save_instance
from ..ros.launch import Swarm
from .fast_start import memory_kb, run_sampled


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
    t_launch = time.monotonic()
    load_before = os.getloadavg()[0]
    t_running: list[float] = []

    with Swarm(out, out / "instance.json", inst.n, run_id=uuid.uuid4().hex[:12], seed=seed, planner=planner,
               time_mode=mode, time_scale=time_scale, log_level="warning", discovery_timeout=180,
               **(swarm_options or {})) as swarm:
        def sample() -> None:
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

        result = run_sampled(swarm, sample, 900)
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


def free_vs_lockstep(rows: list[dict]) -> list[dict]:
    """Per seed with both modes: the makespans and the relative difference of free to lockstep."""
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
    return comparison


TRANSPORTS = {
    "zenoh": {"transport": "zenoh"},
    "zenoh-router": {"transport": "zenoh", "zenoh_router": True},
    "ros2": {"transport": "ros2"},
    "ros2-server": {"transport": "ros2", "dds_discovery": "server"},
    "mixed": {"transport": "mixed"},
}


def _fmt(x) -> str:
    if isinstance(x, bool):
        return "yes" if x else "no"
    return "-" if x is None else f"{x:g}" if isinstance(x, (int, float)) else str(x)


def _round(x, digits: int = 2):
    return None if x is None else round(x, digits)


def _pair(d: dict | None, a: str = "median", b: str = "p99") -> str:
    """``"a / b"`` of a measurement dict (``-`` when it is missing)."""
    return "-" if not d else f"{_fmt(d.get(a))} / {_fmt(d.get(b))}"


def transport_table(rows: list[dict], transports: list[str]) -> str:
    """One markdown table per (mode, seed): a line per measure, a column per transport."""
    out = []
    keys = sorted({(r["mode"], r["seed"]) for r in rows})
    for mode, seed in keys:
        by = {r["label"]: r for r in rows if r["mode"] == mode and r["seed"] == seed}
        cols = [t for t in transports if t in by]
        n = next(iter(by.values()))["n"]
        out.append(f"\n**{next(iter(by.values()))['scenario']} seed {seed}, {n} UAV processes, {mode}**\n")
        out.append("| measure | " + " | ".join(cols) + " |")
        out.append("|---|" + "---|" * len(cols))

        def line(label: str, get) -> None:
            out.append(f"| {label} | " + " | ".join(get(by[c]) for c in cols) + " |")

        line("mission complete", lambda r: _fmt(r["mission_complete"]))
        line("discovery, launcher start -> full mesh (s)", lambda r: _fmt(r["discovery_from_launch_s"]))
        line("discovery, world's count (s)", lambda r: _fmt(_round(r["discovery_world_s"])))
        line("RSS per UAV process, median / max (MB)", lambda r: _pair(r["uav_rss_mb"], "median", "max"))
        line("PSS per UAV process, median / max (MB)", lambda r: _pair(r["uav_pss_mb"], "median", "max"))
        line("free -> world received, p50 / p99 (ms)", lambda r: _pair(r["latency_free_to_received_ms"]))
        line("  the same after t = 0, p50 / p99 (ms)",
             lambda r: _pair((r["latency_free_to_received_ms"] or {}).get("after_start")))
        line("ticket round trip, p50 / p99 (ms)", lambda r: _pair(r.get("ticket_round_trip_ms")))
        line("mission wall time (s)", lambda r: _fmt(_round(r["mission_wall_s"])))
        line("makespan", lambda r: _fmt(_round(r["makespan"], 3)))
        line("load average before / after", lambda r: f"{r['load_average_1min']['before']} / "
                                                     f"{r['load_average_1min']['after']}")
    return "\n".join(out)
