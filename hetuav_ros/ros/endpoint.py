"""Where a served swarm can be reached: the endpoint file ``launch_swarm.py --serve`` writes.

The tools (``hetuav task``, ``hetuav fleet``) read it to join the running mission with the
project's own loopback configuration: the run id, the transport, the DDS domain (and the
discovery server, if any) or the Zenoh endpoints, and the mission's sizes. Its default
place is ``default_path()``: ``$HETUAV_ENDPOINT`` if set, else
``$XDG_RUNTIME_DIR/hetuav/endpoint.json``, else ``~/.cache/hetuav/endpoint.json``; both
sides take ``--endpoint FILE`` instead. The launcher writes it (all or nothing) once every
process is started and removes it when the swarm stops, if it is still its own.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..core.atomic import write_text_atomic
from ..core.errors import InputError
from ..core.files import read_json

ENDPOINT_FORMAT = "hetuav.endpoint"
ENDPOINT_VERSION = 1
TRANSPORTS = ("ros2", "zenoh")


def default_path() -> Path:
    """The endpoint file's default place (module docstring)."""
    env = os.environ.get("HETUAV_ENDPOINT")
    if env:
        return Path(env)
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime and Path(runtime).is_dir():
        return Path(runtime) / "hetuav" / "endpoint.json"
    return Path.home() / ".cache" / "hetuav" / "endpoint.json"


@dataclass(frozen=True)
class Endpoint:
    run_id: str
    transport: str
    """How a tool joins: ``ros2`` (DDS domain ``domain_id``) or ``zenoh`` (``zenoh_mode``
    session connected to ``zenoh_connect``); a mixed swarm is joined over Zenoh, where its
    world is."""
    n: int
    p: int
    d: int
    dim: int
    domain_id: int | None = None
    discovery_server: str | None = None
    zenoh_mode: str = "peer"
    zenoh_connect: list[str] = field(default_factory=list)
    pid: int = 0
    """The launcher's process id."""
    output_dir: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"format": ENDPOINT_FORMAT, "version": ENDPOINT_VERSION, **asdict(self)}

    def save(self, path: str | os.PathLike) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Endpoint":
        """Read and check an endpoint file; ``InputError`` naming the field and value otherwise."""
        path = Path(path)
        if not path.exists():
            raise InputError("--endpoint", str(path), "no endpoint file: is a swarm running with "
                                                      "launch_swarm.py --serve (or give --endpoint FILE)?")
        d = read_json(path, "config")
        where = str(path)
        if not isinstance(d, dict) or d.get("format") != ENDPOINT_FORMAT:
            raise InputError(f"{where}: format", d.get("format") if isinstance(d, dict) else d,
                             f"expected {ENDPOINT_FORMAT!r}")
        if d.get("version") != ENDPOINT_VERSION:
            raise InputError(f"{where}: version", d.get("version"), f"only version {ENDPOINT_VERSION} is known")
        known = set(cls.__dataclass_fields__)
        values = {k: v for k, v in d.items() if k in known}
        for key in ("run_id", "transport", "n", "p", "d", "dim"):
            if key not in values:
                raise InputError(f"{where}: {key}", None, "required field missing")
        if not isinstance(values["run_id"], str) or not values["run_id"]:
            raise InputError(f"{where}: run_id", values["run_id"], "a non-empty string")
        if values["transport"] not in TRANSPORTS:
            raise InputError(f"{where}: transport", values["transport"], f"one of {', '.join(TRANSPORTS)}")
        for key in ("n", "p", "d"):
            if not isinstance(values[key], int) or isinstance(values[key], bool) or values[key] < 1:
                raise InputError(f"{where}: {key}", values[key], "an integer >= 1")
        if values["dim"] not in (2, 3):
            raise InputError(f"{where}: dim", values["dim"], "2 or 3")
        dom = values.get("domain_id")
        if values["transport"] == "ros2" and (not isinstance(dom, int) or not 0 <= dom <= 232):
            raise InputError(f"{where}: domain_id", dom, "an integer in 0..232 for a ROS 2 swarm")
        conn = values.get("zenoh_connect", [])
        if values["transport"] == "zenoh" and (not isinstance(conn, list) or not conn
                                               or not all(isinstance(c, str) for c in conn)):
            raise InputError(f"{where}: zenoh_connect", conn, "a non-empty list of Zenoh endpoints")
        if values.get("zenoh_mode", "peer") not in ("peer", "client"):
            raise InputError(f"{where}: zenoh_mode", values.get("zenoh_mode"), "peer or client")
        return cls(**values)
