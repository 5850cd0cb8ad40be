"""The two roles of a mission process, whatever the middleware: a UAV and the world simulator.

A role takes its parameters (a dict, names and defaults below) and a ``Transport``, builds
its agent, runs the loop and says how the process exits. The ROS 2 nodes
(``uav_node.UavNode``, ``world_sim.WorldSimNode``) declare these parameters the ROS 2 way
and hand a ``RosTransport`` in; the Zenoh nodes (``zenoh_nodes``) read the same parameters
from the same command line and hand a ``ZenohTransport`` in. No rclpy, no zenoh import.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import time
from pathlib import Path
from typing import Any, Callable

from ..core.errors import HetuavError
from ..core.model import MAX_T_LIMIT
from ..core.schedule import write_atomic
from ..core.validate import validate_schedule
from ..planners.spec import format_spec, parse_spec, planner_from_spec
from ..transport.base import TOPIC_WORLD, Transport
from ..transport.dds import DEATH_GRACE_S
from .common import STATUS_PREFIX, STOP_SIGNAL, MissionSpec, parse_json_param, perturbation_from, run_loop, setup_logging
from .uav_agent import UavAgent
from .world_agent import FREE, LOCKSTEP, WorldAgent

UAV_PARAMETERS: dict[str, Any] = {
    "uav": -1, "run_id": "", "instance": "", "scenario": "", "instance_seed": 0, "seed": 0, "planner": "greedy",
    "sim_config": "{}", "record": "", "recording_id": "", "log_level": "info", "stats_file": ""}
"""A UAV process's parameters and their defaults (meanings: ``uav_node``'s docstring)."""
WORLD_PARAMETERS: dict[str, Any] = {
    "run_id": "", "instance": "", "scenario": "", "instance_seed": 0, "seed": 0, "sim_config": "{}",
    "perturbation": "{}", "time_mode": LOCKSTEP, "time_scale": 10.0, "planner": "greedy",
    "output_dir": "", "record": "", "recording_id": "", "discovery_timeout": 120.0, "decision_timeout": 10.0,
    "death_grace": DEATH_GRACE_S, "status": False, "log_level": "info", "serve": False}
"""The world process's parameters and their defaults (meanings: ``world_sim``'s docstring)."""

UAV_SPIN_PERIOD = 0.05
"""Seconds a UAV waits for a message before ticking (hellos, barrier timeouts, the world
watchdog: none needs a finer grain; every message also ends the wait). Fifty UAV processes
waking 50 times a second cost about a tenth of this 2-core machine for nothing."""
WORLD_SPIN_PERIOD = {FREE: 0.002, LOCKSTEP: 0.01}
"""Seconds the world waits for a message before ticking, by time mode (free mode's clock
pacing needs a fine grain; lockstep is driven by the answers, ticks only time out)."""
END_WAIT_S = 5.0
"""Seconds the world waits at the end for every live UAV to leave (each leaves once it heard
the final state, which the world repeats meanwhile): a UAV's departure is its receipt."""
END_REPEAT_S = 0.1
"""Seconds between repeats of the final state while the world waits for the UAVs to leave."""
END_FLUSH_S = 2.0
"""Seconds the world then waits for the acknowledgements of those still there."""
EXIT_COMPLETE, EXIT_INCOMPLETE, EXIT_USAGE, EXIT_ABORTED = 0, 1, 2, 3
UAV_STATS_FORMAT = "hetuav.uav_stats"
"""The ``stats_file`` a UAV writes when its mission ends (``UavRole.write_stats``)."""

SpinOnce = Callable[[float], None]


def _spec(p: dict[str, Any]) -> MissionSpec:
    spec = MissionSpec(run_id=p["run_id"], instance_path=p["instance"], scenario=p["scenario"],
                       instance_seed=p["instance_seed"], seed=p["seed"],
                       sim=parse_json_param("sim_config", p["sim_config"]))
    if not spec.run_id:
        raise HetuavError("parameter run_id is required")
    return spec


class _Role:
    """What the two roles share at the end: ``finish`` closes the outputs that are not the
    transport (the recording), ``close`` the transport too."""

    recorder: Any = None
    transport: Transport

    def finish(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None

    def close(self) -> None:
        self.finish()
        self.transport.close()


class UavRole(_Role):
    """One UAV: ``UavAgent`` on ``transport``, built from ``UAV_PARAMETERS``-shaped ``params``."""

    def __init__(self, params: dict[str, Any], transport: Transport):
        p = params
        if p["uav"] < 0:
            raise HetuavError("parameter uav is required (e.g. -p uav:=3)")
        self.log = setup_logging(f"uav_{p['uav']}", p["log_level"])
        spec = _spec(p)
        instance = spec.instance()
        planner = planner_from_spec(p["planner"])  # a planner spec: policy:strategy=sample
        self.recorder = None
        if p["record"]:
            from ..viz.recording import MissionRecorder

            self.recorder = MissionRecorder(p["record"], recording_id=p["recording_id"] or None,
                                            role=f"uav_{p['uav']}")
        self.transport = transport
        self.run_id, self.stats_file = spec.run_id, p["stats_file"]
        self.agent = UavAgent(transport, instance, p["uav"], planner, run=spec.run_id, seed=spec.seed,
                              config=spec.sim_config(), logger=self.log, recorder=self.recorder)
        self.log.info("up: %s, planner %s, %d UAVs, %d tasks", instance.name or "instance", planner.name,
                      instance.n, instance.p)

    def run(self, spin_once: SpinOnce) -> int:
        """Until the mission ends: 0, or 1 when the world simulator was lost."""
        agent = self.agent
        run_loop(spin_once, agent.tick, lambda: agent.finished, UAV_SPIN_PERIOD)
        self.log.info("done (%s): %s", agent.outcome, agent.stats())
        if self.stats_file:
            self.write_stats(self.stats_file)
        return 0 if agent.outcome not in ("world lost", "world silent") else 1

    def write_stats(self, path: str) -> None:
        """This UAV's ``stats()`` and every per-decision timing sample (seconds) as JSON, for
        the launcher's ``decision_timing_ms`` in metrics.json (``launch.Swarm.wait``)."""
        agent = self.agent
        data = {"format": UAV_STATS_FORMAT, "version": 1, "run_id": self.run_id, "uav": agent.uav,
                "stats": agent.stats(), "samples_s": agent.timing.samples}
        try:
            write_atomic(path, json.dumps(data, allow_nan=False))
        except (OSError, ValueError) as e:
            self.log.error("could not write the stats file %s: %s", path, e)


class WorldRole(_Role):
    """The world simulator: ``WorldAgent`` on ``transport``, built from ``WORLD_PARAMETERS``-shaped ``params``."""

    def __init__(self, params: dict[str, Any], transport: Transport):
        p = self.params = params
        self.log = setup_logging("world", p["log_level"])
        spec = _spec(p)
        if p["time_mode"] not in (LOCKSTEP, FREE):
            raise HetuavError(f"parameter time_mode = {p['time_mode']!r}: expected lockstep or free")
        self.instance = spec.instance()
        self.recorder = None
        if p["record"]:
            from ..viz.recording import MissionRecorder

            self.recorder = MissionRecorder(p["record"], recording_id=p["recording_id"] or None, role="world")
        planner = parse_spec(p["planner"])  # the UAVs' planner spec, recorded in the schedule
        planner_info = {"name": planner.names, "kind": "online", "spec": format_spec(planner),
                        "settings": dict(planner.innermost.options)}
        self.transport = transport
        self.last_status = 0.0
        self.agent = WorldAgent(
            transport, self.instance, run=spec.run_id, seed=spec.seed, config=spec.sim_config(),
            perturbation=perturbation_from(parse_json_param("perturbation", p["perturbation"])),
            mode=p["time_mode"], time_scale=float(p["time_scale"]), planner_info=planner_info, logger=self.log,
            recorder=self.recorder, discovery_timeout=float(p["discovery_timeout"]),
            decision_timeout=float(p["decision_timeout"]), death_grace=float(p["death_grace"]),
            serve=bool(p["serve"]))
        self.stop_signalled = False
        if p["serve"]:
            cfg = spec.sim_config()
            if cfg.t_limit is None or cfg.t_limit < MAX_T_LIMIT:
                self.log.warning("serve mode with a time limit of %s: the mission ends there (the launcher sets "
                                 "sim_config t_limit to %g)", cfg.t_limit or self.instance.t_limit, MAX_T_LIMIT)
            signal.signal(STOP_SIGNAL, self._on_stop_signal)

    def _on_stop_signal(self, signum, frame) -> None:
        self.stop_signalled = True  # acted on in the loop (``run``), not inside the handler

    def run(self, spin_once: SpinOnce) -> int:
        """Until the mission ends; then the results. The exit status of ``world_sim``."""
        agent = self.agent

        def tick() -> None:
            if self.stop_signalled and not agent.finished:
                self.log.info("stop signal: ending the served mission")
                agent.stop()
            agent.tick()
            self.status()

        run_loop(spin_once, tick, lambda: agent.finished, WORLD_SPIN_PERIOD[agent.mode])
        self.wait_for_departures(spin_once)
        code = self.write_results()
        self.status(force=True)
        return code

    def wait_for_departures(self, spin_once: SpinOnce) -> None:
        """Repeat the final state until every UAV that is alive left (``END_WAIT_S`` at most),
        then wait for the acknowledgements of any still there. A UAV leaves once it heard the
        end, so its departure is the receipt the transport's own acks cannot give: a reliable
        writer also waits for the acks of a killed UAV's reader until its lease runs out
        (``flush`` then always times out), and a UAV that never heard the end would take the
        world for lost and exit 1."""
        agent = self.agent
        deadline = time.monotonic() + END_WAIT_S
        last = -math.inf
        while True:
            now = time.monotonic()
            if now - last >= END_REPEAT_S:
                agent.announce_end()
                last = now
            spin_once(0.02)
            if not agent.alive.any() or time.monotonic() >= deadline:
                break
        staying = [u for u in range(len(agent.alive)) if agent.alive[u]]
        if not staying:
            return
        names = ", ".join(f"uav_{u}" for u in staying[:10]) + (" ..." if len(staying) > 10 else "")
        self.log.warning("%d UAV(s) still there %.1f s after the end (%s): waiting %.1f s for their acknowledgements",
                         len(staying), END_WAIT_S, names, END_FLUSH_S)
        if not self.transport.flush(TOPIC_WORLD, END_FLUSH_S):
            self.log.warning("not every UAV acknowledged the final state within %.1f s", END_FLUSH_S)

    # ---- progress and results
    def status(self, force: bool = False) -> None:
        if not self.params["status"]:
            return
        now = time.monotonic()
        if not force and now - self.last_status < 0.02:
            return
        self.last_status = now
        a = self.agent
        line = {"phase": "done" if a.finished else "idle" if a.idle else a.phase, "t": round(float(a.clock_t), 6),
                "alive": int(a.alive.sum()), "ready": int((a.alive & a.hello_ok).sum()),
                "decisions": int(a.sim.decisions), "dead": sorted(int(u) for u in a.dead)}
        if a.phase == "discovery":  # what the start waits for: hellos seen, and the fewest peers a UAV hears
            line.update(hello=int(a.hello_ok.sum()), hears_min=min(len(h) for h in a.hears),
                        wall=round(a.tr.wall_time() - a.wall_start, 3))
        if a.finished:
            line.update(outcome=a.outcome, error=a.error)
        sys.stdout.write(STATUS_PREFIX + json.dumps(line) + "\n")
        sys.stdout.flush()

    def write_results(self) -> int:
        """Write schedule.json and metrics.json; return the exit status of the mission."""
        a = self.agent
        if a.schedule is None:
            if self.params["output_dir"]:
                folder = Path(self.params["output_dir"])
                folder.mkdir(parents=True, exist_ok=True)
                aborted = {"format": "hetuav.swarm_metrics", "version": 1, "run_id": a.run, "outcome": "aborted",
                           "error": a.error, "mission_complete": False, "deployment": a.stats.to_dict(),
                           "messages": a.msgs.to_dict()}
                write_atomic(folder / "metrics.json", json.dumps(aborted, indent=2, allow_nan=False) + "\n")
            return EXIT_ABORTED
        problems = validate_schedule(self.instance, a.schedule)
        summary = mission_summary(a, problems)
        out = self.params["output_dir"]
        if out:
            folder = Path(out)
            folder.mkdir(parents=True, exist_ok=True)
            a.schedule.save(folder / "schedule.json")
            write_atomic(folder / "metrics.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
        for line in problems:
            self.log.error("schedule invalid: %s", line)
        return EXIT_COMPLETE if summary["mission_complete"] else EXIT_INCOMPLETE


def mission_summary(agent: WorldAgent, problems: list[str]) -> dict[str, Any]:
    """metrics.json: the schedule's metrics, the mission's verdict, what the deployment measured."""
    s = agent.schedule
    statuses = [t.status for t in s.tasks]
    complete = agent.outcome == "success" and "open" not in statuses and not problems
    return {
        "format": "hetuav.swarm_metrics", "version": 1,
        "instance": s.instance_name, "run_id": agent.run, "outcome": agent.outcome,
        "mission_complete": complete,
        "tasks": {"done": statuses.count("done"), "uncoverable": statuses.count("failed"),
                  "open": statuses.count("open"), "cancelled": statuses.count("cancelled"),
                  "requested": len(s.requested)},
        "schedule_valid": not problems, "schedule_problems": problems[:20],
        "metrics": s.metrics,
        "deployment": agent.stats.to_dict(),
        "messages": agent.msgs.to_dict(),
        "service": agent.service_summary(),
    }
