"""Micro-benchmark: per-decision cost of the simulator and the observation builder
(``scripts/bench_sim.py`` is the entry point and describes the columns).
"""

from __future__ import annotations

import cProfile
import datetime
import os
import platform
import pstats
import time

import numpy as np

from ..core.generator import generate_scenario
from ..core.observation import ObservationBuilder
from ..core.simulator import Simulator
from ..planners import get_planner
from .machine import cpu_model

TARGETS_US = {"S2": 250.0, "S4": 1000.0}


def make_instance(name: str, seed: int):
    return generate_scenario(name, seed)


def machine_info() -> dict:
    return {
        "cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
        "platform": platform.platform(), "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
    }


def sim_episode(inst, seed: int, window: int) -> dict:
    """One greedy episode, each decision's simulator, observation and planner shares timed."""
    pc = time.perf_counter
    planner = get_planner("greedy")
    planner.reset(inst, seed)
    t0 = pc()
    sim = Simulator(inst, seed=seed)
    builders = [ObservationBuilder(inst, window) for _ in range(inst.n)]
    t_setup = pc() - t0
    t_sim = t_obs = t_plan = 0.0
    while not sim.done:
        a0 = pc()
        view = sim.view()
        a1 = pc()
        builders[view.uav].build(view)
        a2 = pc()
        action = planner.decide(view)
        a3 = pc()
        sim.act(action)
        a4 = pc()
        t_sim += (a1 - a0) + (a4 - a3)
        t_obs += a2 - a1
        t_plan += a3 - a2
    a0 = pc()
    sched = sim.schedule(planner={"name": "greedy"})
    t_sched = pc() - a0
    return {"decisions": sim.decisions, "sim": t_sim, "obs": t_obs, "plan": t_plan, "setup": t_setup,
            "schedule": t_sched, "makespan": sched.metrics["makespan"], "rollbacks": int(sim.rollbacks.sum())}


def bench(name: str, episodes: int, seed0: int, window: int) -> dict:
    """The summary of ``episodes`` episodes of scenario ``name`` (after one warm-up)."""
    insts = [make_instance(name, seed0 + k) for k in range(episodes)]
    sim_episode(insts[0], seed0, window)  # warm-up (imports, caches)
    rows = [sim_episode(inst, seed0 + k, window) for k, inst in enumerate(insts)]
    dec = sum(r["decisions"] for r in rows)
    us = lambda key: 1e6 * sum(r[key] for r in rows) / dec  # noqa: E731
    per_ep = lambda key: 1e3 * sum(r[key] for r in rows) / len(rows)  # noqa: E731
    out = {
        "scenario": name, "n_p_d": [insts[0].n, insts[0].p, insts[0].d], "episodes": episodes,
        "decisions_per_episode": dec / len(rows),
        "us_per_decision": {"sim": us("sim"), "obs": us("obs"), "sim+obs": us("sim") + us("obs"), "plan": us("plan")},
        "ms_per_episode": {"setup": per_ep("setup"), "schedule": per_ep("schedule")},
        "rollbacks_per_episode": sum(r["rollbacks"] for r in rows) / len(rows),
        "mean_makespan": float(np.mean([r["makespan"] for r in rows])),
    }
    if name in TARGETS_US:
        out["target_us"] = TARGETS_US[name]
        out["meets_target"] = out["us_per_decision"]["sim+obs"] <= TARGETS_US[name]
    return out


def profile(name: str, episodes: int, seed0: int, window: int, top: int) -> None:
    """cProfile of the same episodes, the ``top`` entries by own and by cumulative time."""
    insts = [make_instance(name, seed0 + k) for k in range(episodes)]
    sim_episode(insts[0], seed0, window)
    prof = cProfile.Profile()
    prof.enable()
    for k, inst in enumerate(insts):
        sim_episode(inst, seed0 + k, window)
    prof.disable()
    st = pstats.Stats(prof)
    st.sort_stats("tottime").print_stats(top)
    st.sort_stats("cumulative").print_stats(top)
