"""Start, watch and always clean up the processes of one decentralised mission.

``Swarm`` starts one ``world_sim`` process and one ``uav_node`` process per UAV (``python -m``,
so no install step is needed), each confined to loopback by the project's Fast DDS profile
on a domain id of its own, with its output in ``<out>/logs/``. It follows the world's
progress lines, SIGKILLs the UAVs of the kill plan when the simulation clock passes their
time, and at the end (or on any error, Ctrl-C or SIGTERM) stops every process it started
(SIGTERM, then SIGKILL), waits for them, and runs ``fastdds shm clean``.
Children also get SIGTERM if the launcher itself dies (Linux ``PR_SET_PDEATHSIG``).

No rclpy import here: the launcher is not a DDS participant.
"""

from __future__ import annotations

import ctypes
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.errors import InputError
from ..transport.dds import clean_shm, dds_environment, pick_domain_id
from .common import STATUS_PREFIX

log = logging.getLogger("hetuav.launch")


@dataclass(frozen=True)
class Kill:
    """SIGKILL UAV ``uav``'s process once the simulation clock reaches ``t``."""

    uav: int
    t: float

    @staticmethod
    def parse(text: str, n: int | None = None) -> "Kill":
        """``uav_3@5.0`` (or ``3@5.0``)."""
        who, sep, when = text.partition("@")
        try:
            if not sep:
                raise ValueError
            u = int(who[4:] if who.startswith("uav_") else who)
            t = float(when)
        except ValueError:
            raise InputError("--kill", text, "expected UAV@TIME, e.g. uav_3@5.0") from None
        if u < 0 or (n is not None and u >= n):
            raise InputError("--kill", text, f"UAV ids are 0..{'n-1' if n is None else n - 1}")
        if not (t >= 0 and t < float("inf")):
            raise InputError("--kill", text, "the time must be a finite number >= 0")
        return Kill(u, t)


@dataclass
class SwarmResult:
    exit_code: int
    """The world's: 0 complete, 1 incomplete, 2 bad input, 3 aborted; -N killed by signal N."""
    summary: dict[str, Any] | None
    """metrics.json, when the world wrote it."""
    kills: list[dict[str, Any]] = field(default_factory=list)
    started_s: float = 0.0
    """Wall seconds to start every process."""
    wall_s: float = 0.0
    uav_exit_codes: dict[int, int | None] = field(default_factory=dict)
    leftover_shm: list[str] = field(default_factory=list)


def _pdeathsig() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class Swarm:
    """One mission's processes. Use as a context manager: leaving it always cleans up."""

    def __init__(self, out_dir: str | os.PathLike, instance_path: str | os.PathLike, n: int, *, run_id: str,
                 seed: int = 0, planner: str = "greedy", planner_options: dict | None = None,
                 sim_config: dict | None = None, perturbation: dict | None = None, time_mode: str = "lockstep",
                 time_scale: float = 10.0, kills: list[Kill] = (), record: str | None = None,
                 recording_id: str = "", domain_id: int | None = None, log_level: str = "info",
                 discovery_timeout: float = 120.0, decision_timeout: float = 10.0, death_grace: float = 0.45,
                 python: str = sys.executable,
                 echo_status: bool = False):
        self.out = Path(out_dir)
        self.logs = self.out / "logs"
        self.instance_path = Path(instance_path).resolve()
        self.n, self.run_id, self.seed = n, run_id, seed
        self.kills = sorted(kills, key=lambda k: k.t)
        self.domain_id = pick_domain_id() if domain_id is None else domain_id
        self.python = python
        self.record, self.recording_id = record, recording_id
        self.echo_status = echo_status
        common = {"run_id": run_id, "instance": str(self.instance_path), "seed": int(seed),
                  "planner": planner, "planner_options": json.dumps(planner_options or {}),
                  "sim_config": json.dumps(sim_config or {}), "recording_id": recording_id or "",
                  "log_level": log_level}
        self.uav_params = common
        self.world_params = {**common, "perturbation": json.dumps(perturbation or {}), "time_mode": time_mode,
                             "time_scale": float(time_scale), "output_dir": str(self.out.resolve()),
                             "discovery_timeout": float(discovery_timeout),
                             "decision_timeout": float(decision_timeout), "death_grace": float(death_grace),
                             "status": True}
        self.world: subprocess.Popen | None = None
        self.uavs: dict[int, subprocess.Popen] = {}
        self._files: list[Any] = []
        self.status: dict[str, Any] = {}
        self._status_lock = threading.Lock()
        self._reader: threading.Thread | None = None
        self.kill_log: list[dict[str, Any]] = []
        self.started_s = 0.0
        self._closed = False

    # ---------------------------------------------------------------- processes
    def __enter__(self) -> "Swarm":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _params_file(self, name: str, params: dict[str, Any]) -> Path:
        import yaml  # PyYAML comes with the ROS wheels

        path = self.logs / f"{name}.params.yaml"
        path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}, sort_keys=True))
        return path

    def _spawn(self, module: str, name: str, params_file: Path, extra: list[str], stdout) -> subprocess.Popen:
        err = open(self.logs / f"{name}.log", "wb")
        self._files.append(err)
        cmd = [self.python, "-m", module, "--ros-args", "-r", f"__node:={name}", "--params-file", str(params_file),
               *extra]
        env = dds_environment(self.domain_id, log_dir=self.logs / "ros", base=os.environ.copy())
        return subprocess.Popen(cmd, stdout=stdout if stdout is not None else err, stderr=err, stdin=subprocess.DEVNULL,
                                env=env, start_new_session=True, preexec_fn=_pdeathsig)

    def part(self, role: str) -> str:
        from ..viz.recording import part_path

        return str(part_path(self.record, role))

    def start(self) -> None:
        """Start the world, then every UAV node."""
        t0 = time.monotonic()
        self.logs.mkdir(parents=True, exist_ok=True)
        world_params = dict(self.world_params)
        if self.record:
            world_params["record"] = self.part("world")
        self.world = self._spawn("hetuav_ros.ros.world_sim", "world_sim", self._params_file("world_sim", world_params),
                                 [], subprocess.PIPE)
        common = self._params_file("uav", self.uav_params)
        for u in range(self.n):
            extra = ["-p", f"uav:={u}"]
            if self.record:
                extra += ["-p", f"record:={self.part(f'uav_{u}')}"]
            self.uavs[u] = self._spawn("hetuav_ros.ros.uav_node", f"uav_{u}", common, extra, None)
        self.started_s = time.monotonic() - t0
        self._reader = threading.Thread(target=self._read_world, name="world-status", daemon=True)
        self._reader.start()
        log.info("started world_sim and %d uav_node processes in %.2f s (ROS domain %d)", self.n, self.started_s,
                 self.domain_id)

    def _read_world(self) -> None:
        assert self.world is not None and self.world.stdout is not None
        last = None
        with open(self.logs / "world_sim.stdout", "wb") as copy:
            for raw in self.world.stdout:
                copy.write(raw)
                line = raw.decode("utf-8", "replace")
                if line.startswith(STATUS_PREFIX):
                    try:
                        st = json.loads(line[len(STATUS_PREFIX):])
                    except json.JSONDecodeError:
                        continue
                    with self._status_lock:
                        self.status = st
                    if self.echo_status and (st.get("phase"), st.get("ready"), round(st.get("t", 0))) != last:
                        last = (st.get("phase"), st.get("ready"), round(st.get("t", 0)))
                        sys.stderr.write(f"\r[swarm] {st.get('phase')} t={st.get('t', 0):8.3f} "
                                         f"decisions={st.get('decisions', 0)} ready={st.get('ready')}/{self.n}  ")

    def latest_status(self) -> dict[str, Any]:
        with self._status_lock:
            return dict(self.status)

    def wait(self, timeout: float) -> SwarmResult:
        """Follow the mission to its end (kills on the way); ``timeout`` wall seconds in all."""
        assert self.world is not None, "start() first"
        t0 = time.monotonic()
        todo = list(self.kills)
        while self.world.poll() is None:
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"mission not over after {timeout:.0f} s wall (last status {self.latest_status()})")
            st = self.latest_status()
            if st.get("phase") == "running":
                while todo and float(st.get("t", 0.0)) >= todo[0].t:
                    k = todo.pop(0)
                    self.kill_uav(k.uav, float(st.get("t", 0.0)), planned=k.t)
            time.sleep(0.005)
        if self._reader is not None:
            self._reader.join(timeout=5)
        code = self.world.returncode
        # The UAVs leave by themselves once they heard the end; give them a moment.
        deadline = time.monotonic() + 5.0
        for p in self.uavs.values():
            while p.poll() is None and time.monotonic() < deadline:
                time.sleep(0.02)
        summary = None
        metrics = self.out / "metrics.json"
        if metrics.is_file():
            summary = json.loads(metrics.read_text())
        for k in todo:
            log.warning("kill of uav_%d at t=%.3f not done: the mission ended first", k.uav, k.t)
        return SwarmResult(code, summary, list(self.kill_log), self.started_s, time.monotonic() - t0,
                           {u: p.poll() for u, p in self.uavs.items()})

    def kill_uav(self, u: int, t_now: float, planned: float | None = None) -> None:
        p = self.uavs[u]
        if p.poll() is not None:
            return
        os.kill(p.pid, signal.SIGKILL)
        self.kill_log.append({"uav": u, "planned_t": planned, "t": t_now, "wall": time.time()})
        log.info("SIGKILL uav_%d (pid %d) at t=%.3f", u, p.pid, t_now)

    # ---------------------------------------------------------------- clean-up
    def close(self) -> None:
        """Stop every process started (SIGTERM, then SIGKILL after 3 s), then clean /dev/shm."""
        if self._closed:
            return
        self._closed = True
        procs = [p for p in [self.world, *self.uavs.values()] if p is not None]
        for p in procs:
            if p.poll() is None:
                try:
                    os.kill(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 3.0
        for p in procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.kill(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
        if self.world is not None and self.world.stdout is not None:
            self.world.stdout.close()
        if self._reader is not None:
            self._reader.join(timeout=2)
        for f in self._files:
            f.close()
        clean_shm()
