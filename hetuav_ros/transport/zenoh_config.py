"""THE function that builds every Zenoh configuration of hetuav (nodes, bridge, router, tests).

No zenoh import at module level: the launcher and tests read the defaults without it.

What every configuration says, whatever the mode:

- explicit endpoints only (``listen`` / ``connect``), by default on ``tcp/127.0.0.1``;
  Zenoh's own default would listen on every interface (``tcp/[::]:0``);
- multicast scouting off: nothing is sent to 224.0.0.224 and no peer is found by chance;
  peers learn one another by gossip through the endpoint they connect to;
- shared memory off: every byte goes through the endpoints (no ``/dev/shm`` files left by
  killed processes, and the same path on one machine as across several);
- peers mesh by gossip, and of two peers only the one with the greater id dials the other;
- peers retry their ``connect`` endpoints in the background (fast, from 50 ms), so a node
  may start before the one it connects to; a client waits for its router up to
  ``CLIENT_CONNECT_TIMEOUT_S`` and then fails with the endpoint in the message.

Modes: ``peer`` (default; every node listens on ``tcp/127.0.0.1:0`` and connects to the
world simulator's endpoint, then meets the others by gossip: a full mesh), ``client``
(connects to a router, listens nowhere), ``router`` (a relay: ``python -m
hetuav_ros.ros.zenoh_nodes router``).
"""

from __future__ import annotations

import ipaddress
import json
import socket
from typing import Any, Iterable, Sequence

MODES = ("peer", "client", "router")
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
"""A peer's default listen endpoint: loopback, a port of the kernel's choosing."""
CLIENT_CONNECT_TIMEOUT_S = 60.0
"""How long a client waits for its router before failing."""
RETRY = {"period_init_ms": 50, "period_max_ms": 1000, "period_increase_factor": 1.5}
"""Background retry of ``connect`` endpoints not up yet (Zenoh's default starts at 1 s)."""


def parse_endpoints(text: str | Sequence[str] | None) -> list[str]:
    """``"tcp/127.0.0.1:7447,tcp/10.0.0.2:7447"`` (or a list) -> a checked list of endpoints."""
    if text is None:
        return []
    items = text.split(",") if isinstance(text, str) else list(text)
    out = []
    for raw in items:
        e = raw.strip()
        if not e:
            continue
        proto, sep, rest = e.partition("/")
        if not sep or proto not in ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream") or not rest:
            raise ValueError(f"Zenoh endpoint {e!r}: expected PROTO/ADDRESS, e.g. tcp/127.0.0.1:7447")
        out.append(e)
    return out


def is_loopback(endpoint: str) -> bool:
    """True for ``tcp/127.x.y.z:port`` and ``tcp/[::1]:port`` (False for names and other hosts)."""
    host = endpoint.partition("/")[2].split("#")[0].rsplit(":", 1)[0].strip("[]")
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now (for the endpoint a mission's seed listens on)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def config_dict(mode: str = "peer", listen: Iterable[str] | None = None, connect: Iterable[str] = (),
                *, connect_timeout_s: float | None = None) -> dict[str, Any]:
    """The settings of ``zenoh_config`` as ``{json5 key: value}`` (what tests and docs show)."""
    if mode not in MODES:
        raise ValueError(f"Zenoh mode {mode!r}: expected one of {', '.join(MODES)}")
    connect = parse_endpoints(list(connect))
    if listen is None:
        listen = [LOOPBACK_ANY_PORT] if mode == "peer" else []
    listen = parse_endpoints(list(listen))
    if mode == "client" and not connect:
        raise ValueError("Zenoh client mode needs at least one connect endpoint (a router's)")
    if mode == "router" and not listen:
        raise ValueError("a Zenoh router needs at least one listen endpoint, e.g. tcp/127.0.0.1:7447")
    if mode == "client":
        timeout_ms = int(1000 * (CLIENT_CONNECT_TIMEOUT_S if connect_timeout_s is None else connect_timeout_s))
        exit_on_failure = True
    else:
        timeout_ms, exit_on_failure = -1, False  # keep retrying in the background; open() does not wait
    return {
        "mode": mode,
        "listen/endpoints": listen,
        "connect/endpoints": connect,
        "connect/timeout_ms": timeout_ms,
        "connect/exit_on_failure": exit_on_failure,
        "connect/retry": dict(RETRY),
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": True,
        # Of two peers that learn of each other, only one dials (Zenoh's default: both do, and one
        # link is dropped): about a fifth less CPU for a 50-peer mesh on 2 cores.
        "scouting/gossip/autoconnect_strategy": {"peer": {"to_router": "always", "to_peer": "greater-zid"}},
        "scouting/delay": 0,
        "transport/shared_memory/enabled": False,
        "adminspace/enabled": False,
    }


def zenoh_config(mode: str = "peer", listen: Iterable[str] | None = None, connect: Iterable[str] = (),
                 *, connect_timeout_s: float | None = None):
    """A ``zenoh.Config`` for one hetuav session (module docstring).

    ``listen`` None: ``tcp/127.0.0.1:0`` for a peer, nothing for a client; a router must be
    given its endpoints. ``connect``: the endpoints to reach (the seed peer, or routers).
    """
    import zenoh

    cfg = zenoh.Config()
    for key, value in config_dict(mode, listen, connect, connect_timeout_s=connect_timeout_s).items():
        cfg.insert_json5(key, json.dumps(value))
    return cfg
