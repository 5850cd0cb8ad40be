"""The ROS 2 <-> Zenoh bridge as a process (console script ``hetuav_bridge``): the relay
``hetuav_ros.transport.bridge.Bridge`` between a ROS 2 node and a Zenoh session.

    python -m hetuav_ros.ros.bridge_node -p names:=world,uav_0,uav_1 -p ros2_names:=uav_0 \\
        -p zenoh_connect:=tcp/127.0.0.1:7447

(``scripts/launch_swarm.py --transport mixed`` starts it.)
"""

from __future__ import annotations

import logging
import sys

from ..core.errors import HetuavError
from ..transport.bridge import Bridge

log = logging.getLogger("hetuav.bridge")


BRIDGE_PARAMETERS = {"names": "", "ros2_names": "", "log_level": "info"}


def main(argv: list[str] | None = None) -> int:
    """``python -m hetuav_ros.ros.bridge_node -p names:=... -p ros2_names:=... -p zenoh_connect:=...``."""
    import signal

    from rclpy.executors import ExternalShutdownException

    from ..transport import ros2
    from .common import setup_logging
    from .zenoh_nodes import ZENOH_PARAMETERS, open_zenoh_transport, parse_node_args

    argv = sys.argv[1:] if argv is None else argv
    try:
        p = parse_node_args(argv, {**BRIDGE_PARAMETERS, **ZENOH_PARAMETERS})
        names = [x for x in p["names"].split(",") if x]
        ros2_names = [x for x in p["ros2_names"].split(",") if x]
        if not names:
            raise HetuavError("parameter names is required (e.g. -p names:=world,uav_0,uav_1)")
        setup_logging("bridge", p["log_level"])
    except HetuavError as e:
        sys.stderr.write(f"bridge: error: {e}\n")
        return 2
    context = ros2.init(args=[])
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # after rclpy's handlers: SIGTERM = Ctrl-C
    node = executor = ros = zen = bridge = None
    try:
        executor = ros2.new_executor(context=context)
        node = ros2.make_node("hetuav_bridge", context=context, use_sim_time=True)
        executor.add_node(node)
        ros = ros2.RosTransport(node, executor)
        zen = open_zenoh_transport(p, "bridge", local_echo=False)  # it must not hear (and relay) itself
        bridge = Bridge(ros, zen, names, ros2_names)
        log.info("bridging %s; on ROS 2: %s", ", ".join(names), ", ".join(ros2_names) or "-")
        while True:
            bridge.spin_once()
    except HetuavError as e:
        sys.stderr.write(f"bridge: error: {e}\n")
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        if bridge is not None:
            log.info("stopped: %s", bridge.relayed)
        return 0
    finally:
        ros2.tear_down(context, executor, node, closers=[x.close for x in (bridge, zen, ros) if x is not None])


if __name__ == "__main__":
    sys.exit(main())
