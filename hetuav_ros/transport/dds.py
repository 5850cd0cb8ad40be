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


def profile_path() -> Path:
    p = Path(os.environ.get(PROFILE_ENV, PROFILE))
    if not p.is_file():
        raise FileNotFoundError(f"Fast DDS profile {p} not found (set {PROFILE_ENV} or restore config/)")
    return p


def pick_domain_id() -> int:
    """A domain id for one mission, so concurrent missions (tests, users) do not meet."""
    return random.SystemRandom().randint(DOMAIN_MIN, DOMAIN_MAX)


def dds_environment(domain_id: int | None = None, log_dir: str | os.PathLike | None = None,
                    base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment for a ROS 2 process of hetuav (a copy of ``base``, default os.environ)."""
    env = dict(os.environ if base is None else base)
    env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile_path())
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY",
                "FASTDDS_ENVIRONMENT_FILE", "ROS_DISCOVERY_SERVER", "FASTDDS_BUILTIN_TRANSPORTS"):
        env.pop(key, None)  # each would override or fight the profile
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
