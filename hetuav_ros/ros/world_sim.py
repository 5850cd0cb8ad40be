"""``world_sim``: the world simulator as a ROS 2 process (``WorldAgent`` on a ``RosTransport``).

Run (``scripts/launch_swarm.py`` starts it)::

    world_sim --ros-args -p run_id:=m1 -p scenario:=S2 -p instance_seed:=0 -p seed:=0 \\
              -p time_mode:=lockstep -p output_dir:=out/swarm

Parameters (``--ros-args -p name:=value`` or ``--params-file``):

================== ======== ===============================================================
name               type     meaning
================== ======== ===============================================================
run_id             string   mission id (required; the UAV nodes get the same)
instance           string   instance file (or ``scenario`` + ``instance_seed``)
scenario           string   S1..S4: generate the instance instead
instance_seed      int      seed of the generated instance (default 0)
seed               int      episode seed: perturbation draws, the deciding order
sim_config         string   JSON object of SimConfig fields that differ from the defaults
perturbation       string   JSON object of Perturbation fields (failure_prob, ...)
time_mode          string   ``lockstep`` (deterministic) or ``free`` (paced by wall time)
time_scale         double   free mode: simulation time units per wall second (default 10)
planner            string   the UAVs' planner name, recorded in the schedule (default greedy)
planner_options    string   JSON object, recorded in the schedule
output_dir         string   where schedule.json and metrics.json go ("" = nowhere)
record             string   Rerun part file of the world ("" = none)
recording_id       string   the mission's recording id
discovery_timeout  double   seconds to wait for every UAV (default 120)
decision_timeout   double   seconds before a silent decider is taken as failed (default 10)
death_grace        double   seconds a lost liveliness must last before the UAV is failed (0.45)
status             bool     print ``HETUAV_STATUS {json}`` progress lines on stdout
log_level          string   debug, info, warning, error (default info)
================== ======== ===============================================================

Exit status: 0 the mission is complete (every task done or failed as uncoverable after
failures) and its schedule validates; 1 incomplete (timeout, deadlock, open tasks) or an
invalid schedule; 2 bad parameters; 3 aborted (discovery failed).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from rclpy.node import Node

from ..core.errors import HetuavError
from ..core.schedule import write_atomic
from ..core.validate import validate_schedule
from ..transport import ros2
from .common import STATUS_PREFIX, MissionSpec, parse_json_param, perturbation_from, run_loop, setup_logging
from .world_agent import FREE, LOCKSTEP, WorldAgent

SPIN_PERIOD = 0.002
"""Seconds the loop waits for a message before ticking (clock pacing needs a fine grain)."""
EXIT_COMPLETE, EXIT_INCOMPLETE, EXIT_USAGE, EXIT_ABORTED = 0, 1, 2, 3


class WorldSimNode(Node):
    """The ROS 2 node of the world simulator: parameters in, ``WorldAgent`` inside."""

    def __init__(self, context=None, executor=None):
        super().__init__("world_sim", context=context, start_parameter_services=False, enable_rosout=False)
        p = self._declare_all()
        self.params = p
        self.log = setup_logging("world", p["log_level"])
        spec = MissionSpec(run_id=p["run_id"], instance_path=p["instance"], scenario=p["scenario"],
                           instance_seed=p["instance_seed"], seed=p["seed"],
                           sim=parse_json_param("sim_config", p["sim_config"]))
        if not spec.run_id:
            raise HetuavError("parameter run_id is required")
        if p["time_mode"] not in (LOCKSTEP, FREE):
            raise HetuavError(f"parameter time_mode = {p['time_mode']!r}: expected lockstep or free")
        self.instance = spec.instance()
        self.recorder = None
        if p["record"]:
            from ..viz.recording import MissionRecorder

            self.recorder = MissionRecorder(p["record"], recording_id=p["recording_id"] or None, role="world")
        planner_info = {"name": p["planner"], "kind": "online",
                        "settings": parse_json_param("planner_options", p["planner_options"])}
        self.transport = ros2.RosTransport(self, executor)
        self.last_status = 0.0
        self.agent = WorldAgent(
            self.transport, self.instance, run=spec.run_id, seed=spec.seed, config=spec.sim_config(),
            perturbation=perturbation_from(parse_json_param("perturbation", p["perturbation"])),
            mode=p["time_mode"], time_scale=float(p["time_scale"]), planner_info=planner_info, logger=self.log,
            recorder=self.recorder, discovery_timeout=float(p["discovery_timeout"]),
            decision_timeout=float(p["decision_timeout"]), death_grace=float(p["death_grace"]))

    def _declare_all(self) -> dict:
        spec = {"run_id": "", "instance": "", "scenario": "", "instance_seed": 0, "seed": 0, "sim_config": "{}",
                "perturbation": "{}", "time_mode": LOCKSTEP, "time_scale": 10.0, "planner": "greedy",
                "planner_options": "{}", "output_dir": "", "record": "", "recording_id": "",
                "discovery_timeout": 120.0, "decision_timeout": 10.0, "death_grace": 0.45, "status": False,
                "log_level": "info"}
        return {name: self.declare_parameter(name, default).value for name, default in spec.items()}

    # ---- progress and results
    def status(self, force: bool = False) -> None:
        if not self.params["status"]:
            return
        now = time.monotonic()
        if not force and now - self.last_status < 0.02:
            return
        self.last_status = now
        a = self.agent
        line = {"phase": "done" if a.finished else a.phase, "t": round(float(a.clock_t), 6),
                "alive": int(a.alive.sum()), "ready": int((a.alive & a.hello_ok).sum()),
                "decisions": int(a.sim.decisions), "dead": sorted(int(u) for u in a.dead)}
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

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
        self.transport.close()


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
                  "open": statuses.count("open")},
        "schedule_valid": not problems, "schedule_problems": problems[:20],
        "metrics": s.metrics,
        "deployment": agent.stats.to_dict(),
        "messages": agent.msgs.to_dict(),
    }


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``world_sim`` console script."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    context = ros2.init(args=sys.argv if args is None else args)
    node = None
    executor = None
    try:
        executor = ros2.new_executor(context=context)
        node = WorldSimNode(context=context, executor=executor)
        executor.add_node(node)
        agent = node.agent

        def tick() -> None:
            agent.tick()
            node.status()

        run_loop(lambda timeout: executor.spin_once(timeout_sec=timeout), tick, lambda: agent.finished,
                 SPIN_PERIOD)
        for _ in range(5):  # the final state again, for UAVs that were busy
            agent.announce_end()
            executor.spin_once(timeout_sec=0.02)
        code = node.write_results()
        node.status(force=True)
        return code
    except HetuavError as e:
        sys.stderr.write(f"world_sim: error: {e}\n")
        return EXIT_USAGE
    except (KeyboardInterrupt, ExternalShutdownException):  # Ctrl-C, SIGTERM (rclpy's handler)
        return 130
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown(context=context)


if __name__ == "__main__":
    sys.exit(main())
