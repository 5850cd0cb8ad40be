"""The DDS environment of every ROS 2 process of hetuav: loopback only, isolated, cleaned up.

No rclpy import: the launch script and the tests call this before any ROS process starts.

- ``dds_environment()``: the variables a node process needs: the project's Fast DDS
  profile (``config/fastdds_loopback.xml``: UDP on ``lo`` only, shared memory, unicast
  discovery on 127.0.0.1 for up to 120 participants, no multicast), Fast DDS as the
  middleware, a ROS domain id, and a ROS log folder.
- ``confine_this_process()``: the same, applied to ``os.environ`` of the running process
  before it creates its first ROS context (the nodes' ``main``, in-process tests).
- ``clean_shm()``: ``fastdds shm clean``, which removes the shared-memory files that killed
  processes leave in ``/dev/shm`` (files of live processes are kept).
- Discovery server (``discovery_server_profile``, ``python -m
  hetuav_ros.transport.discovery_server``): Fast DDS's own alternative to simple discovery.
  With simple discovery every participant announces itself to every other and learns every
  endpoint of every other (traffic and work growing with N squared: 42-57 s to discover 50
  UAV processes on 2 cores, docs/ROS.md); with a server on ``127.0.0.1:<port>`` every
  node is a CLIENT (``ROS_DISCOVERY_SERVER``, set by ``dds_environment(discovery_server=)``)
  that talks to the server only and learns only the endpoints it matches. Data still flows
  directly between the nodes. The launcher starts one server per mission with
  ``--dds-discovery server`` (experimental; simple discovery is the default, docs/ROS.md).

Only the profile decides where traffic goes; ``ROS_LOCALHOST_ONLY`` is ignored by Kilted
and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` caps discovery at 32 participants
(shared/PLATFORM_NOTES.md), so neither is used.
"""

from __future__ import annotations

import logging
import os
import random
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROFILE = ROOT / "config" / "fastdds_loopback.xml"
PROFILE_ENV = "HETUAV_FASTDDS_PROFILE"
"""Set to use another profile file (it must keep traffic on loopback too)."""
DOMAIN_MIN, DOMAIN_MAX = 101, 199
"""Domain ids the launcher draws from when none is given (0..100 are left to users' own ROS)."""

log = logging.getLogger("hetuav.dds")

LIVELINESS_LEASE_S = 0.5
"""The liveliness lease of every agent's ``/hetuav/alive/<name>`` publisher (``ros2.ALIVE_QOS``).
rmw_fastrtps asserts AUTOMATIC liveliness every 2/3 of the lease, and Fast DDS sends each
assertion to every participant of the domain (WLP): 50 x 50 / 0.33 s = 7 500 datagrams/s
for 50 UAVs, about a quarter of this 2-core machine. A longer lease cuts that (0.85 s: p99
decision latency 52 -> 39 ms on S4 with the policy), but a stalled process is then lost
sooner after its last assertion: the worst-case stall it survives is lease / 3 + grace
(0.62 s here, 0.38 s with 0.85 + 0.1), and with 0.85 s two healthy UAVs were failed
mid-mission in 36 S4 missions, against none in 21 at 0.5 s (docs/ROS.md, "Design decisions").
Kept at 0.5 s."""
DEATH_GRACE_S = 0.45
"""How long a lost DDS liveliness must last before the world fails the UAV (``death_grace``).
Lease + grace (0.95 s) bounds the notice of a killed UAV (target <= 1 s)."""
CLEANUP_TIMEOUT_S = 10.0
"""How long a node process's last step, closing its outputs (``ros2.run_node_main``: the
recording), may take before the process exits anyway (``ros2.exit_if_stuck``); the launcher
waits this long on top of a UAV's own leaving rule."""
STUCK_BACKSTOP_S = 1.0
"""Seconds after ``CLEANUP_TIMEOUT_S`` that the GIL-free backstop of ``ros2.exit_if_stuck``
ends a process whose clean-up hung holding the GIL."""


def profile_path() -> Path:
    p = Path(os.environ.get(PROFILE_ENV, PROFILE))
    if not p.is_file():
        raise FileNotFoundError(f"Fast DDS profile {p} not found (set {PROFILE_ENV} or restore config/)")
    return p


def pick_domain_id() -> int:
    """A domain id for one mission, so concurrent missions (tests, users) do not meet."""
    return random.SystemRandom().randint(DOMAIN_MIN, DOMAIN_MAX)


def dds_environment(domain_id: int | None = None, log_dir: str | os.PathLike | None = None,
                    base: dict[str, str] | None = None, discovery_server: str | None = None) -> dict[str, str]:
    """The environment for a ROS 2 process of hetuav (a copy of ``base``, default os.environ).

    ``discovery_server``: ``127.0.0.1:<port>`` of the mission's discovery server; the process
    is then one of its clients (no simple discovery)."""
    env = dict(os.environ if base is None else base)
    env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile_path())
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY",
                "FASTDDS_ENVIRONMENT_FILE", "ROS_DISCOVERY_SERVER", "FASTDDS_BUILTIN_TRANSPORTS"):
        env.pop(key, None)  # each would override or fight the profile
    if discovery_server is not None:
        host, _, port = discovery_server.rpartition(":")
        if host != "127.0.0.1" or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"discovery server {discovery_server!r}: expected 127.0.0.1:<port> (loopback only)")
        env["ROS_DISCOVERY_SERVER"] = discovery_server
    if domain_id is not None:
        if not 0 <= int(domain_id) <= 232:
            raise ValueError(f"domain id {domain_id}: Fast DDS allows 0..232")
        env["ROS_DOMAIN_ID"] = str(int(domain_id))
    if log_dir is not None:
        env["ROS_LOG_DIR"] = str(log_dir)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def confine_this_process(domain_id: int | None = None) -> None:
    """Apply ``dds_environment`` to this process (before its first ``rclpy.init``)."""
    profile = str(profile_path())
    current = os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE")
    if current and Path(current).resolve() != Path(profile).resolve():
        log.warning("FASTDDS_DEFAULT_PROFILES_FILE=%s replaced by hetuav's loopback profile %s", current, profile)
    os.environ.update(dds_environment(domain_id, base={}))
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY",
                "FASTDDS_ENVIRONMENT_FILE", "ROS_DISCOVERY_SERVER", "FASTDDS_BUILTIN_TRANSPORTS"):
        os.environ.pop(key, None)


def fastdds_cli() -> list[str] | None:
    """The command line of the ``fastdds`` tool of this Python environment, if installed."""
    script = Path(sys.prefix) / "tools" / "fastdds" / "fastdds.py"
    return [sys.executable, str(script)] if script.is_file() else None


def clean_shm(timeout: float = 30.0) -> bool:
    """Remove Fast DDS shared-memory files left by dead processes; True when it ran."""
    cmd = fastdds_cli()
    if cmd is None:
        return False
    try:
        r = subprocess.run([*cmd, "shm", "clean"], capture_output=True, text=True, timeout=timeout,
                           env=dds_environment())
    except (OSError, subprocess.TimeoutExpired) as e:
        log.warning("fastdds shm clean failed: %s", e)
        return False
    if r.returncode != 0:
        log.warning("fastdds shm clean exited %d: %s", r.returncode, (r.stderr or r.stdout).strip()[:300])
    return r.returncode == 0


def shm_files() -> set[str]:
    """Names of the Fast DDS files in /dev/shm now (to check what a run leaves behind)."""
    try:
        prefixes = ("fastdds", "fast_datasharing", "sem.fastdds")
        return {p.name for p in Path("/dev/shm").iterdir() if p.name.startswith(prefixes)}
    except OSError:
        return set()


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port free on ``host`` now (for a mission's discovery server)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def discovery_server_profile(port: int) -> str:
    """The Fast DDS XML of a discovery server on ``127.0.0.1:port`` (UDP on ``lo`` only)."""
    if not 0 < int(port) < 65536:
        raise ValueError(f"discovery server port {port}: expected 1..65535")
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- hetuav's Fast DDS discovery server: written by hetuav_ros.transport.dds.discovery_server_profile -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>hetuav_udp_lo</transport_id>
        <type>UDPv4</type>
        <interfaces><allowlist><interface name="lo"/></allowlist></interfaces>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="hetuav_discovery_server" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports><transport_id>hetuav_udp_lo</transport_id></userTransports>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </defaultUnicastLocatorList>
        <builtin>
          <discovery_config><discoveryProtocol>SERVER</discoveryProtocol></discovery_config>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address><port>{int(port)}</port></udpv4></locator>
          </metatrafficUnicastLocatorList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
"""



def udp_sockets_of(pid: int) -> list[str]:
    """Local addresses of the UDP sockets process ``pid`` holds (``sockets.udp_local_addresses``)."""
    from .sockets import udp_local_addresses

    return udp_local_addresses(pid)
