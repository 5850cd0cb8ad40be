"""Transports: how the swarm's agents exchange encoded messages, learn of peers' deaths and
share the simulation clock.

``base.Transport`` is the seam the agents (``hetuav_ros.ros.uav_agent``,
``hetuav_ros.ros.world_agent``) are written against; ``base.InProcessBus`` implements it in
memory (tests, one-process runs), ``ros2.RosTransport`` over ROS 2 / Fast DDS,
``zenoh.ZenohTransport`` over eclipse-zenoh (configs from ``zenoh_config``, the one place
they are built). ``bridge`` relays between ROS 2 and Zenoh (its process: ``hetuav_ros.ros.bridge_node``). ``dds`` sets up the
loopback-only DDS environment. Only ``base`` is imported here: rclpy and zenoh are optional.
"""

from .base import TOPIC_BROADCAST, TOPIC_WORLD, InProcessBus, Transport

__all__ = ["TOPIC_BROADCAST", "TOPIC_WORLD", "InProcessBus", "Transport"]
