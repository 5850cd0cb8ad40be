"""A relay between ROS 2 and Zenoh, so that some agents of a mission run on DDS and others on Zenoh.

What it relays, unchanged (the payloads are the same UTF-8 JSON on both sides):

- ``/hetuav/broadcast`` <-> ``hetuav/broadcast`` and ``/hetuav/world`` <-> ``hetuav/world``,
  both ways. A message the bridge itself published on one side is not relayed back: on Zenoh
  its session does not hear itself (``local_echo=False``); on DDS, where its subscription
  does hear its own publisher, each payload it published is struck off once when it comes
  back. Per-sender order is kept (one relay, one writer per side, reliable both sides).
- liveliness, one way per agent: for each agent named in ``ros2_names`` it watches
  ``/hetuav/alive/<name>`` on DDS and holds the token ``hetuav/alive/<name>`` on Zenoh while
  that agent is alive; for every other name in ``names`` it watches the Zenoh token and holds
  a DDS liveliness publisher. The direction is given, not guessed: the bridge's own DDS
  publisher would otherwise look, on DDS, like the agent it stands for.
- the simulation clock, from the world's side (``world`` in ``ros2_names`` or not) to the other.

A killed agent is noticed by the far side after the near side's detection (DDS lease 0.5 s + grace;
Zenoh: tens of ms) plus one relay. The bridge decides nothing and reads no message: a
malformed one is relayed like any other, and the receivers refuse it as they would.

    python -m hetuav_ros.ros.bridge_node -p names:=world,uav_0,uav_1 -p ros2_names:=uav_0 \\
        -p zenoh_connect:=tcp/127.0.0.1:7447

runs it as a process (``ros/bridge_node.py``; ``scripts/launch_swarm.py --transport mixed``
starts it). ROS 2 side: the loopback DDS
profile and ``ROS_DOMAIN_ID`` of ``dds.py``; Zenoh side: ``zenoh_config``.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from typing import Any

from .base import TOPICS

log = logging.getLogger("hetuav.bridge")

ECHO_MEMORY = 20_000
"""Payloads published on DDS remembered until their echo comes back (bounded: a lost echo is forgotten)."""
SPIN_PERIOD = 0.0005
"""Seconds each side is waited on per round (two sides, one thread: short waits, both ways)."""


class Bridge:
    """Relays between ``ros`` (a ``ros2.RosTransport``) and ``zen`` (a ``zenoh.ZenohTransport``
    opened with ``local_echo=False``). Drive it with ``spin_once``."""

    def __init__(self, ros: Any, zen: Any, names: list[str], ros2_names: list[str]):
        unknown = sorted(set(ros2_names) - set(names))
        if unknown:
            raise ValueError(f"ros2_names {unknown}: not among the bridged names {names}")
        self.ros, self.zen = ros, zen
        self.names, self.ros2_names = list(names), set(ros2_names)
        self._echo: OrderedDict[bytes, int] = OrderedDict()
        self._proxies: dict[str, Any] = {}   # DDS liveliness publishers standing for Zenoh agents
        self._clock: float | None = None
        self.relayed = {"ros2_to_zenoh": 0, "zenoh_to_ros2": 0, "echoes_dropped": 0}
        for topic in TOPICS:
            ros.subscribe(topic, lambda data, topic=topic: self._from_ros(topic, data))
            zen.subscribe(topic, lambda data, topic=topic: self._from_zenoh(topic, data))
        for name in self.names:
            if name in self.ros2_names:
                ros.watch_alive(name, self._ros_alive)
            else:
                zen.watch_alive(name, self._zenoh_alive)
        self.clock_from = ros if "world" in self.ros2_names else zen
        self.clock_to = zen if self.clock_from is ros else ros

    # ---------------------------------------------------------------- messages
    def _from_ros(self, topic: str, data: bytes) -> None:
        key = topic.encode() + b"\0" + data
        pending = self._echo.get(key)
        if pending:
            self.relayed["echoes_dropped"] += 1
            if pending == 1:
                del self._echo[key]
            else:
                self._echo[key] = pending - 1
            return
        self.relayed["ros2_to_zenoh"] += 1
        self.zen.publish(topic, data)

    def _from_zenoh(self, topic: str, data: bytes) -> None:
        key = topic.encode() + b"\0" + data
        self._echo[key] = self._echo.get(key, 0) + 1
        while len(self._echo) > ECHO_MEMORY:
            self._echo.popitem(last=False)
        self.relayed["zenoh_to_ros2"] += 1
        self.ros.publish(topic, data)

    # ---------------------------------------------------------------- liveliness
    def _ros_alive(self, name: str, alive: bool) -> None:
        if alive:
            self.zen.declare_alive(name)
        else:
            self.zen.withdraw_alive(name)
        log.info("%s %s on ROS 2: token %s on Zenoh", name, "alive" if alive else "lost",
                 "declared" if alive else "withdrawn")

    def _zenoh_alive(self, name: str, alive: bool) -> None:
        from std_msgs.msg import String

        from .ros2 import ALIVE_QOS, alive_topic

        node = self.ros.node
        if alive and name not in self._proxies:
            self._proxies[name] = node.create_publisher(String, alive_topic(name), ALIVE_QOS)
        elif not alive and name in self._proxies:
            node.destroy_publisher(self._proxies.pop(name))
        log.info("%s %s on Zenoh: liveliness publisher %s on ROS 2", name, "alive" if alive else "lost",
                 "created" if alive else "destroyed")

    # ---------------------------------------------------------------- the crank
    def spin_once(self, timeout: float = SPIN_PERIOD) -> None:
        self.ros.spin_once(timeout)
        self.zen.spin_once(timeout)
        t = self.clock_from.sim_time()
        if t is not None and t != self._clock:
            self._clock = t
            self.clock_to.publish_clock(t)

    def close(self) -> None:
        for pub in self._proxies.values():
            try:
                self.ros.node.destroy_publisher(pub)
            except Exception:  # the node is already gone
                pass
        self._proxies.clear()
