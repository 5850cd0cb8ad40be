"""The UAV and world-simulator processes over Zenoh, and a Zenoh router. No rclpy.

The same roles (``roles.UavRole``, ``roles.WorldRole``) as the ROS 2 nodes ``uav_node`` and
``world_sim``, with the same parameters, given the same way (``--ros-args`` is accepted and
ignored, so a launcher builds one command line for both)::

    python -m hetuav_ros.ros.zenoh_nodes world --params-file world.json -p zenoh_listen:=tcp/127.0.0.1:7447
    python -m hetuav_ros.ros.zenoh_nodes uav --params-file uav.json -p uav:=3 -p zenoh_connect:=tcp/127.0.0.1:7447
    python -m hetuav_ros.ros.zenoh_nodes router --listen tcp/127.0.0.1:7447

A params file is ROS 2's (``{"/**": {"ros__parameters": {...}}}`` or a node name for
``/**``), in JSON, or in YAML when PyYAML is installed. ``-p name:=value`` overrides it.
Values take the type of the parameter's default, as ROS 2 requires; an unknown name or a
value of the wrong type is refused with one line (exit 2).

Zenoh parameters, on top of the role's (``roles.UAV_PARAMETERS``, ``WORLD_PARAMETERS``):

============== ====== ===================================================================
name           type   meaning
============== ====== ===================================================================
zenoh_mode     string ``peer`` (default) or ``client`` (through a router)
zenoh_listen   string endpoints to listen on, comma-separated (peer default: tcp/127.0.0.1:0)
zenoh_connect  string endpoints to connect to: the world's (peer) or routers' (client)
============== ====== ===================================================================

Exit status: as ``uav_node`` / ``world_sim``; 130 on SIGINT or SIGTERM. The router runs
until SIGINT or SIGTERM (exit 0).
"""

from __future__ import annotations

import json
import signal
import sys
import threading
from typing import Any

from ..core.errors import HetuavError, InputError
from ..core.files import loads_json, read_text
from .roles import EXIT_USAGE, UAV_PARAMETERS, WORLD_PARAMETERS, UavRole, WorldRole

ZENOH_PARAMETERS: dict[str, Any] = {"zenoh_mode": "peer", "zenoh_listen": "", "zenoh_connect": ""}
EXIT_INTERRUPTED = 130


def _scalar(text: str) -> Any:
    """A ``-p name:=value`` value as ROS 2 reads it (YAML scalars; JSON covers the ones used here)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _read_params_file(path: str) -> dict[str, Any]:
    text = read_text(path, "config", field="--params-file")
    try:
        data = loads_json(text, path)
    except InputError as e:
        if not e.field.startswith("line "):  # JSON, but nested too deep
            raise InputError("--params-file", path, e.reason) from None
        try:
            import yaml
        except ImportError:
            raise InputError("--params-file", path, "not JSON (YAML needs PyYAML, not installed)") from None
        try:
            data = yaml.safe_load(text)
        except (yaml.YAMLError, RecursionError) as e:
            raise InputError("--params-file", path, f"neither JSON nor YAML: {type(e).__name__}") from None
    if not isinstance(data, dict):
        raise InputError("--params-file", path, 'expected {"/**": {"ros__parameters": {...}}}')
    params: dict[str, Any] = {}
    for node, section in data.items():
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise InputError("--params-file", path, f"section {node!r}: expected a ros__parameters mapping")
        params.update(section["ros__parameters"])
    return params


def _typed(name: str, value: Any, default: Any) -> Any:
    """``value`` as the type of ``default`` (ROS 2's rule: a parameter keeps its declared type)."""
    kind = type(default)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if kind is str and not isinstance(value, str):
        return json.dumps(value) if isinstance(value, (dict, list)) else str(value)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise InputError(f"parameter {name}", value, f"expected a {kind.__name__}")
    return value


def parse_node_args(argv: list[str], declared: dict[str, Any]) -> dict[str, Any]:
    """``[--ros-args] [-r __node:=NAME] [--params-file F]... [-p name:=value]...`` -> parameters."""
    values: dict[str, Any] = {}
    overrides: dict[str, Any] = {}
    it = iter(argv)
    for arg in it:
        if arg in ("--ros-args", "--"):
            continue
        if arg in ("--params-file", "-p", "--param", "-r", "--remap"):
            value = next(it, None)
            if value is None:
                raise InputError(arg, None, "expected a value after it")
            if arg == "--params-file":
                values.update(_read_params_file(value))
            elif arg in ("-p", "--param"):
                name, sep, raw = value.partition(":=")
                if not sep:
                    raise InputError(arg, value, "expected name:=value")
                overrides[name] = _scalar(raw)
            continue  # -r: the node name is the role's own (uav_<id>, world)
        raise InputError("argument", arg, "expected --params-file FILE or -p name:=value")
    values.update(overrides)
    unknown = sorted(set(values) - set(declared) - {"use_sim_time"})
    if unknown:
        raise InputError("parameter", unknown[0], f"unknown; known: {', '.join(declared)}")
    return {name: _typed(name, values[name], default) if name in values else default
            for name, default in declared.items()}


def open_zenoh_transport(p: dict[str, Any], name: str, local_echo: bool = True):
    """A ``ZenohTransport`` from the ``ZENOH_PARAMETERS`` in ``p``; bad ones or no router: one line."""
    from ..transport.zenoh import ZenohTransport
    from ..transport.zenoh_config import parse_endpoints

    try:
        listen = parse_endpoints(p["zenoh_listen"]) or None
        connect = parse_endpoints(p["zenoh_connect"])
        return ZenohTransport.open(p["zenoh_mode"], listen, connect, name=name, local_echo=local_echo)
    except ValueError as e:
        raise InputError("zenoh parameters", {k: p[k] for k in ZENOH_PARAMETERS}, str(e)) from None
    except Exception as e:  # zenoh.ZError: a client found no router, an endpoint already taken
        raise HetuavError(f"Zenoh session ({p['zenoh_mode']}, connect {p['zenoh_connect'] or '-'}, listen "
                          f"{p['zenoh_listen'] or 'default'}): {e}") from None


def _sigterm_is_interrupt() -> None:
    def on_term(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)


def _run_role(prog: str, role_class, declared: dict[str, Any], argv: list[str]) -> int:
    _sigterm_is_interrupt()
    transport = role = None
    try:
        p = parse_node_args(argv, {**declared, **ZENOH_PARAMETERS})
        name = f"uav_{p['uav']}" if "uav" in p else "world"
        transport = open_zenoh_transport(p, name)
        role = role_class({k: p[k] for k in declared}, transport)
        return role.run(transport.spin_once)
    except HetuavError as e:
        sys.stderr.write(f"{prog}: error: {e}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    finally:
        if role is not None:
            role.close()
        elif transport is not None:
            transport.close()


def uav_main(argv: list[str] | None = None) -> int:
    """One UAV over Zenoh (``roles.UavRole``)."""
    return _run_role("zenoh uav", UavRole, UAV_PARAMETERS, sys.argv[2:] if argv is None else argv)


def world_main(argv: list[str] | None = None) -> int:
    """The world simulator over Zenoh (``roles.WorldRole``)."""
    return _run_role("zenoh world", WorldRole, WORLD_PARAMETERS, sys.argv[2:] if argv is None else argv)


def router_main(argv: list[str] | None = None) -> int:
    """A Zenoh router: a session in mode ``router`` (there is no zenohd on PyPI), until SIGINT/SIGTERM."""
    import argparse

    import zenoh

    from ..transport.zenoh_config import parse_endpoints, zenoh_config

    ap = argparse.ArgumentParser(prog="python -m hetuav_ros.ros.zenoh_nodes router",
                                 description=router_main.__doc__)
    ap.add_argument("--listen", action="append", required=True, metavar="ENDPOINT",
                    help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable, or comma-separated)")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                    help="other routers to link to (a router per site)")
    args = ap.parse_args(sys.argv[2:] if argv is None else argv)
    listen = [e for item in args.listen for e in parse_endpoints(item)]
    connect = [e for item in args.connect for e in parse_endpoints(item)]
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.set())
    try:
        session = zenoh.open(zenoh_config("router", listen, connect))
    except Exception as e:
        sys.stderr.write(f"zenoh router: error: cannot listen on {', '.join(listen)}: {e}\n")
        return EXIT_USAGE
    with session:
        sys.stderr.write(f"zenoh router {session.info.zid()} listening on {', '.join(listen)}\n")
        sys.stderr.flush()
        while not stop.wait(0.5):
            pass
    return 0


ROLES = {"uav": uav_main, "world": world_main, "router": router_main}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in ROLES:
        sys.stderr.write(f"usage: python -m hetuav_ros.ros.zenoh_nodes {{{'|'.join(ROLES)}}} ...\n\n{__doc__}")
        return EXIT_USAGE
    return ROLES[argv[0]](argv[1:])


if __name__ == "__main__":
    sys.exit(main())
