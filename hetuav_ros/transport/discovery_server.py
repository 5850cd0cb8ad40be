"""A Fast DDS discovery server for one mission, on ``127.0.0.1:<port>`` (loopback only).

Run by the launcher (``launch.Swarm``, ``--dds-discovery server``; experimental, not the default) before the
nodes, which it makes clients of this server (``ROS_DISCOVERY_SERVER``)::

    python -m hetuav_ros.transport.discovery_server --port 17811 --profile-dir out/logs

It writes its profile (``dds.discovery_server_profile``) into ``--profile-dir``, creates one
DDS participant (an rclpy context with a lean node, no topics), prints ``READY <port>`` on
stdout and serves until SIGTERM or SIGINT (exit 0). Exit 2 on a bad option (one line).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

from .dds import discovery_server_profile


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="discovery_server", description=__doc__.split("\n\n")[0])
    ap.add_argument("--port", type=int, required=True, help="UDP port on 127.0.0.1")
    ap.add_argument("--profile-dir", required=True, help="folder for the server's Fast DDS profile")
    a = ap.parse_args(argv)
    try:
        xml = discovery_server_profile(a.port)
    except ValueError as e:
        ap.error(str(e))
    folder = Path(a.profile_dir)
    folder.mkdir(parents=True, exist_ok=True)
    profile = folder / f"fastdds_discovery_server_{a.port}.xml"
    profile.write_text(xml)
    os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)
    os.environ["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    for key in ("ROS_DISCOVERY_SERVER", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS",
                "FASTDDS_ENVIRONMENT_FILE", "FASTDDS_BUILTIN_TRANSPORTS"):
        os.environ.pop(key, None)

    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    import rclpy

    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("hetuav_discovery_server", context=context, start_parameter_services=False,
                             enable_rosout=False)
    try:
        sys.stdout.write(f"READY {a.port}\n")
        sys.stdout.flush()
        stop.wait()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return 0


if __name__ == "__main__":
    sys.exit(main())
