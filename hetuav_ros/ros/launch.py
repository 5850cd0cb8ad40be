"""Start, watch and always clean up the processes of one decentralised mission.

``Swarm`` starts one world-simulator process and one UAV process per UAV (``python -m``,
so no install step is needed), with their output in ``<out>/logs/``, over one of three
transports:

- ``ros2``: ``world_sim`` and ``uav_node`` (ROS 2), confined to loopback by the project's
  Fast DDS profile on a domain id of its own. ``dds_discovery="simple"`` (default): Fast
  DDS's simple discovery (every participant meets every other); ``"server"``
  (experimental): the launcher first starts a Fast DDS discovery server for the mission
  (``transport.discovery_server``, on ``127.0.0.1:<free UDP port>``) and every DDS process
  is its client (at 50 processes not faster than simple discovery; docs/ROS.md, "Design
  decisions");
- ``zenoh``: the same roles over Zenoh (``zenoh_nodes world|uav``). Peer mode by default:
  the world listens on ``tcp/127.0.0.1:<free port>``, every UAV listens on
  ``tcp/127.0.0.1:0`` and connects to it (then meets the others by gossip); multicast
  scouting off. With ``zenoh_router`` the launcher also starts a Zenoh router and every
  node is its client; with ``zenoh_connect`` the nodes are clients of routers started
  elsewhere (by hand, on other hosts);
- ``mixed``: the world and the UAVs not in ``ros2_uavs`` on Zenoh, the UAVs in
  ``ros2_uavs`` (default: the even ids) on ROS 2, and one bridge process
  (``ros/bridge_node.py``) that relays the shared topics and liveliness between the two.

``place`` (optional) says where each process runs (a command prefix such as ``ip netns
exec NS``, and its own Zenoh endpoints): the multi-host test puts the processes in network
namespaces with it. It follows the world's progress lines, SIGKILLs the UAVs of the kill
plan when the simulation clock passes their time, and at the end (or on any error, Ctrl-C
or SIGTERM) stops every process it started (SIGTERM, then SIGKILL), waits for them, and
runs ``fastdds shm clean`` when DDS was used. Children also get SIGTERM if the launcher
itself dies (Linux ``PR_SET_PDEATHSIG``).

``spawn="fork"`` (the default; ``"exec"``: ``python -m`` each): the UAV processes are forked
from the mission's fork server
(``ros/forkserver.py``: numpy, rclpy and the planners imported once) instead of exec'd; each
is still its own process, node and DDS participant, with its real PID, its command line and
its exit status. The server is one more helper (``fork_server``): its death ends the mission
as the router's does.

No rclpy or zenoh import here: the launcher is neither a DDS participant nor a Zenoh
session. Parameters files are JSON (which ROS 2 reads as YAML), so no PyYAML is needed.
"""

from __future__ import annotations

import ctypes
import json
import logging
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

from ..core.atomic import write_text_atomic
from ..core.config import SimConfig
from ..core.errors import HetuavError, InputError
from ..core.files import read_json
from ..core.instance_io import load_instance
from ..core.model import MAX_T_LIMIT
from ..planners.base import rules_for
from ..planners.lookahead import makes_a_plan
from ..planners.spec import format_spec, parse_spec, planner_from_spec
from ..transport.dds import DEATH_GRACE_S, clean_shm, dds_environment, free_udp_port, pick_domain_id
from ..transport.zenoh_config import free_tcp_port
from .common import STATUS_PREFIX, STOP_SIGNAL
from .endpoint import Endpoint
from .endpoint import default_path as default_endpoint_path
from .forkserver import ForkServer, preload_for

TRANSPORTS = ("ros2", "zenoh", "mixed")
DDS_DISCOVERY = ("server", "simple")
SPAWN = ("exec", "fork")
"""How UAV processes start: ``fork`` (default: from the mission's fork server,
``ros/forkserver.py``) or ``exec`` (``python -m ...`` each); the world and the helpers are
exec'd either way. docs/ROS.md, "Fast start", has the measurements behind the default."""
WORLD, ROUTER, BRIDGE, DISCOVERY = "world_sim", "zenoh_router", "bridge", "discovery_server"
FORK_SERVER = "fork_server"
"""Process names besides ``uav_<id>`` (log files ``logs/<name>.log``)."""

log = logging.getLogger("hetuav.launch")


def with_plan_cache(planner: str, folder: Path) -> str:
    """``lookahead`` with ``base=plan`` and no ``plan_cache``: the spec with ``folder`` as its
    plan cache, so the UAV processes of one host make the mission's plan once (each would
    make the same one) instead of once each. Any other spec is returned as it is."""
    spec = parse_spec(planner)
    if makes_a_plan(spec) and "plan_cache" not in spec.options:
        return format_spec(replace(spec, options={**spec.options, "plan_cache": str(folder)}))
    return planner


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


class DeploymentError(HetuavError):
    """A process the mission needs (the Zenoh router, the bridge) stopped before the mission ended."""


@dataclass(frozen=True)
class Placement:
    """Where one process runs: a command prefix, and Zenoh settings that replace the mission's.

    E.g. ``Placement(("ip", "netns", "exec", "ns1"), zenoh_mode="client",
    zenoh_connect=("tcp/10.99.1.1:7447",))``. ``None`` keeps the mission's setting.
    """

    prefix: tuple[str, ...] = ()
    zenoh_mode: str | None = None
    zenoh_listen: tuple[str, ...] | None = None
    zenoh_connect: tuple[str, ...] | None = None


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
    uav_stats: dict[int, dict[str, Any]] = field(default_factory=dict)
    """The stats files the UAVs wrote at the end (``roles.UavRole.write_stats``), by UAV id."""


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


OPTION_RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "--timeout": (lambda v: _finite(v) and v > 0, "a finite number of seconds > 0"),
    "--discovery-timeout": (lambda v: _finite(v) and v > 0, "a finite number of seconds > 0"),
    "--decision-timeout": (lambda v: _finite(v) and v > 0, "a finite number of seconds > 0"),
    "--death-grace": (lambda v: v is None or (_finite(v) and v >= 0), "a finite number of seconds >= 0"),
    "--time-scale": (lambda v: _finite(v) and v > 0, "a finite number > 0"),
    "--domain-id": (lambda v: v is None or (isinstance(v, int) and 0 <= v <= 232), "a ROS domain id in 0..232"),
    "--seed": (lambda v: isinstance(v, int) and v >= 0, "an integer >= 0"),
    "--instance-seed": (lambda v: v is None or (isinstance(v, int) and v >= 0), "an integer >= 0"),
    "--kill-seed": (lambda v: v is None or (isinstance(v, int) and v >= 0), "an integer >= 0"),
}
"""What each of the launcher's numeric options accepts (``check_options``)."""


def check_options(**values: Any) -> None:
    """Raise ``InputError`` naming the first option whose value ``OPTION_RULES`` refuses; keyword
    names are the options' without the dashes (``discovery_timeout=...``). Called before any
    process starts."""
    for key, v in values.items():
        option = "--" + key.replace("_", "-")
        ok, expected = OPTION_RULES[option]
        if not ok(v):
            raise InputError(option, v, f"expected {expected}")


def uav_leave_s() -> float:
    """How long after the world's exit the launcher waits for the UAVs to leave by themselves:
    a UAV's own rule when the world is gone (its liveliness lease runs out, then
    ``WORLD_LOST_GRACE_S`` of silence) plus the bound on its clean-up (``CLEANUP_TIMEOUT_S`` and
    the backstop's ``STUCK_BACKSTOP_S``).
    Those that heard the end leave at once."""
    from ..transport.dds import CLEANUP_TIMEOUT_S, LIVELINESS_LEASE_S, STUCK_BACKSTOP_S
    from .uav_agent import WORLD_LOST_GRACE_S  # no rclpy

    return LIVELINESS_LEASE_S + WORLD_LOST_GRACE_S + CLEANUP_TIMEOUT_S + STUCK_BACKSTOP_S


def _pdeathsig() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def output_files(out_dir: str | os.PathLike, n: int) -> list[Path]:
    """The files a mission of ``n`` UAVs writes in its output folder (the launcher's, the
    world's and its processes' logs), for the launcher's output checks (``atomic.check_output``)."""
    out = Path(out_dir)
    logs = out / "logs"
    names = [WORLD, ROUTER, BRIDGE, DISCOVERY, FORK_SERVER, *(f"uav_{u}" for u in range(n))]
    return ([out / "instance.json", out / "schedule.json", out / "metrics.json", logs / f"{WORLD}.stdout",
             logs / f"{WORLD}.params.json", logs / "uav.params.json"]
            + [logs / f"{name}.log" for name in names] + [logs / f"uav_{u}.stats.json" for u in range(n)])


class Swarm:
    """One mission's processes. Use as a context manager: leaving it always cleans up."""

    def __init__(self, out_dir: str | os.PathLike, instance_path: str | os.PathLike, n: int, *, run_id: str,
                 seed: int = 0, planner: str = "greedy",
                 sim_config: dict | None = None, perturbation: dict | None = None, time_mode: str = "lockstep",
                 time_scale: float = 10.0, kills: list[Kill] = (), record: str | None = None,
                 recording_id: str = "", domain_id: int | None = None, log_level: str = "info",
                 discovery_timeout: float = 120.0, decision_timeout: float = 10.0, death_grace: float | None = None,
                 python: str = sys.executable, echo_status: bool = False, transport: str = "ros2",
                 zenoh_router: bool = False, zenoh_connect: list[str] = (), ros2_uavs: list[int] | None = None,
                 place: Callable[[str], Placement] | None = None, dds_discovery: str = "simple",
                 spawn: str = "fork", serve: bool = False, endpoint: str | os.PathLike | None = None):
        if transport not in TRANSPORTS:
            raise InputError("--transport", transport, f"expected one of {', '.join(TRANSPORTS)}")
        if spawn not in SPAWN:
            raise InputError("--spawn", spawn, f"expected one of {', '.join(SPAWN)}")
        self.spawn = spawn
        self.forks: ForkServer | None = None
        """The fork server (``spawn="fork"``), once started; its process is ``helpers[FORK_SERVER]``."""
        check_options(seed=seed, time_scale=time_scale, domain_id=domain_id, discovery_timeout=discovery_timeout,
                      decision_timeout=decision_timeout, death_grace=death_grace)
        if dds_discovery not in DDS_DISCOVERY:
            raise InputError("--dds-discovery", dds_discovery, f"expected one of {', '.join(DDS_DISCOVERY)}")
        self.dds_discovery = dds_discovery
        self.discovery_server: str | None = None
        """``127.0.0.1:<port>`` of the mission's discovery server, once started."""
        if transport == "ros2" and (zenoh_router or zenoh_connect):
            raise InputError("--zenoh-router / --zenoh-connect", transport, "need --transport zenoh or mixed")
        if zenoh_router and zenoh_connect:
            raise InputError("--zenoh-connect", list(zenoh_connect), "give it or --zenoh-router, not both")
        self.transport = transport
        self.ros2_uavs = set(range(0, n, 2) if ros2_uavs is None else ros2_uavs) if transport == "mixed" else (
            set(range(n)) if transport == "ros2" else set())
        self.zenoh_router, self.zenoh_connect = zenoh_router, list(zenoh_connect)
        self.place = place or (lambda name: Placement())
        self.zenoh_port = 0
        if death_grace is None:
            # A lost DDS lease can be a starved process that recovers; a Zenoh token is lost
            # only when the process's links close (it died), so no grace is needed there.
            death_grace = 0.0 if transport == "zenoh" else DEATH_GRACE_S
        self.out = Path(out_dir)
        self.logs = self.out / "logs"
        self.instance_path = Path(instance_path).resolve()
        self.n, self.run_id, self.seed = n, run_id, seed
        self.kills = sorted(kills, key=lambda k: k.t)
        self.domain_id = pick_domain_id() if domain_id is None else domain_id
        self.python = python
        self.record, self.recording_id = record, recording_id
        self.echo_status = echo_status
        self.serve = bool(serve)
        self.endpoint_path = Path(endpoint) if endpoint else None
        """Serve mode: where the endpoint file goes (``endpoint.default_path()`` when None)."""
        self.endpoint_written: Path | None = None
        if self.serve:  # no mission time limit (docs/SERVE.md); every node must agree (the digest)
            sim_config = {**(sim_config or {}), "t_limit": MAX_T_LIMIT}
        # the rules the planner decides by (re-plan points), the same in the world and every UAV
        sim_config = rules_for(planner_from_spec(planner), SimConfig(**(sim_config or {}))).to_dict()
        common = {"run_id": run_id, "instance": str(self.instance_path), "seed": int(seed),
                  "planner": with_plan_cache(planner, self.out.resolve() / "plans"),
                  "sim_config": json.dumps(sim_config or {}), "recording_id": recording_id or "",
                  "log_level": log_level}
        self.uav_params = common
        self.world_params = {**common, "perturbation": json.dumps(perturbation or {}), "time_mode": time_mode,
                             "time_scale": float(time_scale), "output_dir": str(self.out.resolve()),
                             "discovery_timeout": float(discovery_timeout),
                             "decision_timeout": float(decision_timeout), "death_grace": float(death_grace),
                             "status": True, "serve": self.serve}
        self.world: subprocess.Popen | None = None
        self.uavs: dict[int, subprocess.Popen] = {}
        self.helpers: dict[str, subprocess.Popen] = {}
        """The Zenoh router and the bridge, when started."""
        self._files: list[Any] = []
        self.status: dict[str, Any] = {}
        self._status_lock = threading.Lock()
        self._reader: threading.Thread | None = None
        self.kill_log: list[dict[str, Any]] = []
        self.started_s = 0.0
        self.plan_cpu_s: float | None = None
        """CPU seconds the launcher spent making ``lookahead``'s common plan (None: no plan)."""
        self._closed = False

    # ---------------------------------------------------------------- processes
    def __enter__(self) -> "Swarm":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _params_file(self, name: str, params: dict[str, Any]) -> Path:
        path = self.logs / f"{name}.params.json"  # JSON is YAML: rclpy reads it too
        write_text_atomic(path, json.dumps({"/**": {"ros__parameters": params}}, indent=1, sort_keys=True) + "\n")
        return path

    def uses_dds(self) -> bool:
        return self.transport != "zenoh"

    def on_zenoh(self, name: str) -> bool:
        """Whether process ``name`` (world_sim, uav_<id>) runs on Zenoh."""
        if name == WORLD:
            return self.transport != "ros2"
        return int(name.rsplit("_", 1)[1]) not in self.ros2_uavs

    def zenoh_endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.zenoh_port}"

    def zenoh_params(self, name: str) -> list[str]:
        """``-p`` arguments of a Zenoh process: mode and endpoints (module docstring), then ``place``'s."""
        if self.zenoh_router or self.zenoh_connect:
            mode, listen = "client", []
            connect = self.zenoh_connect or [self.zenoh_endpoint()]
        elif name == WORLD:
            mode, listen, connect = "peer", [self.zenoh_endpoint()], []
        else:
            mode, listen, connect = "peer", [], [self.zenoh_endpoint()]
        where = self.place(name)
        mode = where.zenoh_mode or mode
        listen = list(where.zenoh_listen) if where.zenoh_listen is not None else listen
        connect = list(where.zenoh_connect) if where.zenoh_connect is not None else connect
        return ["-p", f"zenoh_mode:={mode}", "-p", f"zenoh_listen:={','.join(listen)}",
                "-p", f"zenoh_connect:={','.join(connect)}"]

    def _env(self, dds: bool) -> dict[str, str]:
        if dds:
            return dds_environment(self.domain_id, log_dir=self.logs / "ros", base=os.environ.copy(),
                                   discovery_server=self.discovery_server)
        return {**os.environ, "PYTHONUNBUFFERED": "1"}

    def _spawn(self, name: str, args: list[str], stdout=None, dds: bool = True) -> subprocess.Popen:
        cmd = [*self.place(name).prefix, self.python, "-m", *args]
        env = self._env(dds)
        if self.forks is not None and name.startswith("uav_") and stdout is None and not self.place(name).prefix:
            return self.forks.spawn(name, cmd, env, self.logs / f"{name}.log")  # a ForkedProcess, Popen-like
        err = open(self.logs / f"{name}.log", "wb")
        self._files.append(err)
        return subprocess.Popen(cmd, stdout=stdout if stdout is not None else err, stderr=err, stdin=subprocess.DEVNULL,
                                env=env, start_new_session=True, preexec_fn=_pdeathsig)

    def _spawn_node(self, name: str, role: str, params_file: Path, extra: list[str], stdout=None) -> subprocess.Popen:
        """``world_sim`` / ``uav_node`` (ROS 2) or ``zenoh_nodes world|uav``, by the mission's transport."""
        if self.on_zenoh(name):
            args = ["hetuav_ros.ros.zenoh_nodes", role, "--params-file", str(params_file), *extra,
                    *self.zenoh_params(name)]
            return self._spawn(name, args, stdout, dds=False)
        module = "hetuav_ros.ros.world_sim" if role == "world" else "hetuav_ros.ros.uav_node"
        args = [module, "--ros-args", "-r", f"__node:={name}", "--params-file", str(params_file), *extra]
        return self._spawn(name, args, stdout)

    def _start_discovery_server(self, timeout: float = 30.0) -> None:
        """The mission's Fast DDS discovery server; returns once it says READY."""
        port = free_udp_port()
        err = open(self.logs / f"{DISCOVERY}.log", "wb")
        self._files.append(err)
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        cmd = [*self.place(DISCOVERY).prefix, self.python, "-m", "hetuav_ros.transport.discovery_server",
               "--port", str(port), "--profile-dir", str(self.logs / "ros")]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL, env=env,
                                start_new_session=True, preexec_fn=_pdeathsig)
        self.helpers[DISCOVERY] = proc
        ready: list[str] = []
        reader = threading.Thread(target=lambda: ready.append(proc.stdout.readline().decode("utf-8", "replace")),
                                  daemon=True)
        reader.start()
        reader.join(timeout)
        if not ready or not ready[0].startswith("READY"):
            raise HetuavError(f"the DDS discovery server did not start within {timeout:.0f} s "
                              f"(exit {proc.poll()}; see {self.logs / (DISCOVERY + '.log')})")
        self.discovery_server = f"127.0.0.1:{port}"

    def _start_helpers(self) -> None:
        """The DDS discovery server, the Zenoh router (``zenoh_router``) and the ROS 2 <-> Zenoh
        bridge (mixed), before the nodes."""
        if self.uses_dds() and self.dds_discovery == "server":
            self._start_discovery_server()
        if self.transport == "ros2":
            return
        if not self.zenoh_connect:
            self.zenoh_port = free_tcp_port()
        if self.zenoh_router:
            listen = self.place(ROUTER).zenoh_listen or (self.zenoh_endpoint(),)
            self.helpers[ROUTER] = self._spawn(ROUTER, ["hetuav_ros.ros.zenoh_nodes", "router", "--listen",
                                                        ",".join(listen)], dds=False)
        if self.transport == "mixed":
            names = ["world"] + [f"uav_{u}" for u in range(self.n)]  # the agents' liveliness names
            ros2_names = [f"uav_{u}" for u in sorted(self.ros2_uavs)]
            args = ["hetuav_ros.ros.bridge_node", "-p", f"names:={','.join(names)}",
                    "-p", f"ros2_names:={','.join(ros2_names)}", *self.zenoh_params(BRIDGE)]
            self.helpers[BRIDGE] = self._spawn(BRIDGE, args)

    def stats_path(self, u: int) -> Path:
        """Where UAV ``u`` writes its stats and decision timings when the mission ends."""
        return (self.logs / f"uav_{u}.stats.json").resolve()

    def read_uav_stats(self) -> dict[int, dict[str, Any]]:
        """The stats files of this run (``run_id``) that the UAVs wrote; a killed or stuck UAV has none."""
        found = {}
        for u in range(self.n):
            try:
                data = read_json(self.stats_path(u), "results")  # the bounded reader: a FIFO is refused
            except (OSError, ValueError):
                continue
            if isinstance(data, dict) and data.get("run_id") == self.run_id and data.get("uav") == u:
                found[u] = data
        return found

    def part(self, role: str) -> str:
        from ..viz.recording import part_path

        return str(part_path(self.record, role))

    def start(self) -> None:
        """Start the world, then every UAV node."""
        t0 = time.monotonic()
        self.logs.mkdir(parents=True, exist_ok=True)
        self._make_plan()
        world_params = dict(self.world_params)
        if self.record:
            world_params["record"] = self.part("world")
        self._start_helpers()
        if self.spawn == "fork" and any(not self.place(f"uav_{u}").prefix for u in range(self.n)):
            # After the discovery server (its address is in the DDS environment), before the UAVs.
            # A UAV placed with a command prefix (a network namespace) is exec'd under it.
            self.forks = ForkServer(self.python, self.logs, preload_for(self.transport), self._env(self.uses_dds()),
                                    preexec_fn=_pdeathsig).start()
            self.helpers[FORK_SERVER] = self.forks.process
        self.world = self._spawn_node(WORLD, "world", self._params_file(WORLD, world_params), [], subprocess.PIPE)
        common = self._params_file("uav", self.uav_params)
        for u in range(self.n):
            self.stats_path(u).unlink(missing_ok=True)  # a previous run's, in a reused folder
            extra = ["-p", f"uav:={u}", "-p", f"stats_file:={self.stats_path(u)}"]
            if self.record:
                extra += ["-p", f"record:={self.part(f'uav_{u}')}"]
            self.uavs[u] = self._spawn_node(f"uav_{u}", "uav", common, extra)
        self.started_s = time.monotonic() - t0
        if self.serve:
            self._write_endpoint()
        self._reader = threading.Thread(target=self._read_world, name="world-status", daemon=True)
        self._reader.start()
        zenoh = (f"Zenoh {'clients of ' if self.zenoh_router or self.zenoh_connect else 'peers, seed '}"
                 f"{', '.join(self.zenoh_connect) or self.zenoh_endpoint()}")
        dds = f"ROS domain {self.domain_id}" + (f", discovery server {self.discovery_server}"
                                                 if self.discovery_server else ", simple discovery")
        where = {"ros2": dds, "zenoh": zenoh,
                 "mixed": f"{dds} + {zenoh}, bridged"}[self.transport]
        log.info("started the world and %d UAV processes in %.2f s (%s)", self.n, self.started_s, where)

    def endpoint(self) -> Endpoint:
        """How a tool joins this swarm (``hetuav task``, ``hetuav fleet``): over ROS 2 unless the
        world is on Zenoh (``mixed`` and ``zenoh``); a mixed swarm has both."""
        world_on_zenoh = self.on_zenoh(WORLD)
        connect, mode = [], "peer"
        if world_on_zenoh:
            connect = self.zenoh_connect or [self.zenoh_endpoint()]
            mode = "client" if (self.zenoh_router or self.zenoh_connect) else "peer"
        inst = load_instance(self.instance_path)
        return Endpoint(run_id=self.run_id, transport="zenoh" if world_on_zenoh else "ros2", n=inst.n, p=inst.p,
                        d=inst.d, dim=inst.dim, domain_id=self.domain_id if self.uses_dds() else None,
                        discovery_server=self.discovery_server, zenoh_mode=mode, zenoh_connect=connect,
                        pid=os.getpid(), output_dir=str(self.out.resolve()))

    def _make_plan(self) -> None:
        """``lookahead`` with ``base=plan``: make the mission's plan into the plan cache before
        the nodes start, by the nodes' own code (``LookaheadPlanner.prepare``), so each node reads
        the plan it would have made instead of making it while its peers discover one another."""
        spec = self.uav_params["planner"]
        if not makes_a_plan(parse_spec(spec)):
            return
        t0 = time.process_time()
        planner = planner_from_spec(spec)
        planner.reset(load_instance(self.instance_path), self.seed)
        planner.prepare()
        self.plan_cpu_s = time.process_time() - t0
        log.info("made the mission's plan (%s) in %.1f s of CPU", spec, self.plan_cpu_s)

    def _write_endpoint(self) -> None:
        path = self.endpoint_path or default_endpoint_path()
        self.endpoint().save(path)
        self.endpoint_written = path
        log.info("serving: endpoint file %s (run %s)", path, self.run_id)

    def _remove_endpoint(self) -> None:
        """Remove the endpoint file if it is still this swarm's (another may have replaced it)."""
        path, self.endpoint_written = self.endpoint_written, None
        if path is None:
            return
        try:
            if Endpoint.load(path).run_id == self.run_id:
                path.unlink()
        except Exception as e:  # never in the way of stopping the processes
            log.warning("could not remove the endpoint file %s: %s", path, e)

    def request_stop(self) -> None:
        """Serve mode: ask the world to end the mission and write its results (``roles.STOP_SIGNAL``)."""
        if self.world is not None and self.world.poll() is None:
            self.world.send_signal(STOP_SIGNAL)

    def _read_world(self) -> None:
        assert self.world is not None and self.world.stdout is not None
        last = None
        with open(self.logs / "world_sim.stdout", "wb", buffering=0) as copy:  # readers follow it live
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
        """Follow the mission to its end (kills on the way); ``timeout`` wall seconds in all
        (None: no limit, serve mode's default)."""
        assert self.world is not None, "start() first"
        if timeout is not None:
            check_options(timeout=timeout)
        t0 = time.monotonic()
        todo = list(self.kills)
        while self.world.poll() is None:
            if timeout is not None and time.monotonic() - t0 > timeout:
                raise TimeoutError(f"mission not over after {timeout:.0f} s wall (last status {self.latest_status()})")
            for name, helper in self.helpers.items():
                if helper.poll() is not None:
                    raise DeploymentError(f"{name} exited with status {helper.returncode} before the mission ended; "
                                          f"see {self.logs / (name + '.log')}")
            st = self.latest_status()
            if st.get("phase") == "running":
                while todo and float(st.get("t", 0.0)) >= todo[0].t:
                    k = todo.pop(0)
                    self.kill_uav(k.uav, float(st.get("t", 0.0)), planned=k.t)
            time.sleep(0.005)
        if self._reader is not None:
            self._reader.join(timeout=5)
        code = self.world.returncode
        # The UAVs leave by themselves once they heard the end, or by their own rule once the
        # world is gone (it crashed, or was killed): wait long enough to see it.
        wait_s = uav_leave_s()
        deadline = time.monotonic() + wait_s
        for p in self.uavs.values():
            while p.poll() is None and time.monotonic() < deadline:
                time.sleep(0.02)
        stayed = [u for u, p in self.uavs.items() if p.poll() is None]
        if stayed:
            log.warning("%d UAV process(es) still running %.1f s after the world exited (%s): stopping them",
                        len(stayed), wait_s, ", ".join(f"uav_{u}" for u in stayed[:10]))
        elif code not in (0, 1):
            log.info("the world exited %s: every UAV process left by itself", code)
        summary = None
        metrics = self.out / "metrics.json"
        if metrics.is_file():
            summary = read_json(metrics, "results")
        uav_stats = self.read_uav_stats()
        if summary is not None:
            from .uav_agent import fleet_decision_timing  # numpy only: still no rclpy here

            summary["decision_timing_ms"] = fleet_decision_timing(
                {f"uav_{u}": d.get("samples_s", {}) for u, d in uav_stats.items()},
                [f"uav_{u}" for u in range(self.n)])
        for k in todo:
            log.warning("kill of uav_%d at t=%.3f not done: the mission ended first", k.uav, k.t)
        return SwarmResult(code, summary, list(self.kill_log), self.started_s, time.monotonic() - t0,
                           {u: p.poll() for u, p in self.uavs.items()}, uav_stats=uav_stats)

    def kill_uav(self, u: int, t_now: float, planned: float | None = None) -> None:
        p = self.uavs[u]
        if p.poll() is not None:
            return
        p.send_signal(signal.SIGKILL)  # a forked UAV's by its pidfd
        self.kill_log.append({"uav": u, "planned_t": planned, "t": t_now, "wall": time.time()})
        log.info("SIGKILL uav_%d (pid %d) at t=%.3f", u, p.pid, t_now)

    # ---------------------------------------------------------------- clean-up
    def close(self) -> None:
        """Stop every process started (SIGTERM, then SIGKILL after 3 s), then clean /dev/shm."""
        if self._closed:
            return
        self._closed = True
        procs = [p for p in [self.world, *self.uavs.values(), *self.helpers.values()] if p is not None]
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 3.0
        for p in procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if self.forks is not None:
            self.forks.close()  # reaps what a dead server left (the launcher is their subreaper)
        for p in [self.world, *self.helpers.values()]:
            if p is not None and p.stdout is not None:
                p.stdout.close()
        if self._reader is not None:
            self._reader.join(timeout=2)
        for f in self._files:
            f.close()
        self._remove_endpoint()
        if self.uses_dds():
            clean_shm()
