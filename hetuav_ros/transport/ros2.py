"""The ROS 2 transport: the seam of ``base.Transport`` over rclpy and Fast DDS.

Topics: ``/hetuav/broadcast`` and ``/hetuav/world`` carry ``std_msgs/String`` holding the
codec's JSON (one schema per message type in ``msg_schemas/``); ``/clock``
(``rosgraph_msgs/Clock``) carries the simulation time, which nodes follow with
``use_sim_time``. Liveliness: every agent owns ``/hetuav/alive/<name>`` (a publisher that
never publishes) with liveliness AUTOMATIC and a lease of ``dds.LIVELINESS_LEASE_S``; watchers subscribe
with the same lease and are told when the publisher's liveliness is lost, which Fast DDS
notices within the lease after a process is killed. One topic per agent, because a
liveliness event on a shared topic does not say whose publisher died.

QoS: broadcasts and world states are reliable and volatile with a deep history (a burst
of 50 hellos or decisions must not overwrite one another); the clock keeps the last one.
Create nodes with ``make_node`` (lean: no parameter services, no rosout) and spin them
with ``rclpy.experimental.EventsExecutor`` through ``spin_once`` (its ``spin()`` hangs
on these wheels).
"""

from __future__ import annotations

import faulthandler
import logging
import os
import sys
import threading
import time
import traceback
from typing import Any, NoReturn

import rclpy
from builtin_interfaces.msg import Time
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.subscription import ContentFilterOptions
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from .base import OnAlive, OnMessage, Transport, matching
from .dds import CLEANUP_TIMEOUT_S, LIVELINESS_LEASE_S, STUCK_BACKSTOP_S

TOPICS = {"broadcast": "/hetuav/broadcast", "world": "/hetuav/world", "task_requests": "/hetuav/task_requests",
          "task_states": "/hetuav/task_states", "fleet": "/hetuav/fleet"}

MESSAGE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=500, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
ALIVE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE, liveliness=LivelinessPolicy.AUTOMATIC,
                       liveliness_lease_duration=Duration(seconds=LIVELINESS_LEASE_S))
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
ALIVE_POLL_S = 0.05
"""How often (steady time, seconds) a watcher reads the matched count of each watched name."""


def make_node(name: str, *, use_sim_time: bool = False, context: Any = None, node_class: type = Node,
              **kwargs: Any) -> Node:
    """A lean node: no parameter services, no /rosout (cheaper start-up and discovery)."""
    overrides = list(kwargs.pop("parameter_overrides", []))
    if use_sim_time:
        overrides.append(Parameter("use_sim_time", Parameter.Type.BOOL, True))
    return node_class(name, context=context, start_parameter_services=False, enable_rosout=False,
                      parameter_overrides=overrides, **kwargs)


def alive_topic(name: str) -> str:
    return f"/hetuav/alive/{name}"


class RosTransport(Transport):
    """``Transport`` over one rclpy node. ``spin_once`` spins ``executor`` (which may be
    shared by several nodes of one process; then spin it once per round, not per node)."""

    def __init__(self, node: Node, executor: Any = None):
        self.node = node
        self.executor = executor
        self._pubs: dict[str, Any] = {}
        self._keep: list[Any] = []  # subscriptions and liveliness publishers live as long as the transport
        self._clock_pub = None
        self._watches: list[Any] = []  # one matched-count poll per watched name (``watch_alive``)
        self._watch_timer = None
        self._closed = False

    def _topic(self, topic: str) -> str:
        try:
            return TOPICS[topic]
        except KeyError:
            raise ValueError(f"unknown topic {topic!r}; known: {', '.join(TOPICS)}") from None

    def publisher(self, topic: str):
        pub = self._pubs.get(topic)
        if pub is None:
            pub = self._pubs[topic] = self.node.create_publisher(String, self._topic(topic), MESSAGE_QOS)
        return pub

    def publish(self, topic: str, payload: bytes) -> None:
        self.publisher(topic).publish(String(data=payload.decode("utf-8")))

    def advertise(self, topic: str) -> None:
        self.publisher(topic)

    def subscribers(self, topic: str) -> int | None:
        return int(self.publisher(topic).get_subscription_count())

    def flush(self, topic: str, timeout: float) -> bool:
        pub = self._pubs.get(topic)
        if pub is None:
            return True
        # A reliable writer drops what is not yet acknowledged when its node goes: a reader
        # starved of CPU would never hear the last state. Wait for the acks, spinning.
        deadline = time.monotonic() + timeout
        while True:
            if pub.wait_for_all_acked(Duration(seconds=0.05)):
                return True
            if time.monotonic() >= deadline:
                return False
            self.spin_once(0.0)

    def subscribe(self, topic: str, on_message: OnMessage, match: str | None = None) -> None:
        deliver = [on_message]  # the Python filter goes in here if DDS cannot filter

        def callback(msg: String) -> None:
            deliver[0](msg.data.encode("utf-8"))

        name = self._topic(topic)
        if match is not None:
            # A content-filtered topic (DDS MATCH on std_msgs/String's data): samples that do
            # not match never reach this process (DDS drops them before any callback).
            if "'" in match:
                raise ValueError(f"match = {match!r}: a DDS filter parameter cannot contain a quote")
            options = ContentFilterOptions(filter_expression="data MATCH %0", expression_parameters=[f"'{match}'"])
            try:
                sub = self.node.create_subscription(String, name, callback, MESSAGE_QOS, content_filter_options=options)
            except Exception as e:  # an RMW without content filters: filter here instead
                self.node.get_logger().warning(f"no content filter on {name} ({e}); filtering in Python")
                sub = None
            if sub is not None and sub.is_cft_enabled:
                self._keep.append(sub)
                return
            if sub is not None:
                self.node.destroy_subscription(sub)
            deliver[0] = matching(on_message, match)
        self._keep.append(self.node.create_subscription(String, name, callback, MESSAGE_QOS))

    def declare_alive(self, name: str) -> None:
        self._keep.append(self.node.create_publisher(String, alive_topic(name), ALIVE_QOS,
                                                     event_callbacks=PublisherEventCallbacks()))

    def watch_alive(self, name: str, on_change: OnAlive) -> None:
        # Alive = the publisher is matched and its liveliness has not been lost. Matching is
        # what says "there" (Fast DDS reports liveliness only once a sample or assertion
        # arrived, and never within one process); the liveliness event is what says "dead"
        # within the lease (unmatching of a killed process takes the participant lease, ~20 s).
        # The matched count is polled (``Subscription.get_publisher_count``, every
        # ``ALIVE_POLL_S`` of steady time), not taken as a matched event: rmw_fastrtps 9.3.3
        # takes a matched event holding the subscription's event mutex and then asks the
        # DataReader for its status, which waits for the reader's mutex, while a Fast DDS
        # receive thread that delivers a liveliness change holds the reader's mutex and waits
        # for the event mutex. That AB-BA deadlock froze world_sim in discovery in 1 of 8 S1
        # missions on a loaded machine, 0 of 12 after (docs/ROS.md; ros2/rmw_fastrtps#890 fixes
        # it upstream, these wheels predate it). The count is kept under a mutex of its own.
        state = {"alive": False, "matched": 0, "lost": False}

        def update() -> None:
            alive = state["matched"] > 0 and not state["lost"]
            if alive != state["alive"]:
                state["alive"] = alive
                on_change(name, alive)

        def on_liveliness(info) -> None:
            state["lost"] = info.alive_count == 0 and info.not_alive_count > 0
            update()

        sub = self.node.create_subscription(String, alive_topic(name), lambda msg: None, ALIVE_QOS,
                                            event_callbacks=SubscriptionEventCallbacks(liveliness=on_liveliness))
        self._keep.append(sub)

        def poll() -> None:
            matched = int(sub.get_publisher_count())
            if matched != state["matched"]:
                state["matched"] = matched
                update()

        self._watches.append(poll)
        if self._watch_timer is None:
            self._watch_timer = self.node.create_timer(ALIVE_POLL_S, self._poll_watches,
                                                       clock=RosClock(clock_type=ClockType.STEADY_TIME))
        poll()

    def _poll_watches(self) -> None:
        for poll in self._watches:
            poll()

    def publish_clock(self, t: float) -> None:
        if self._clock_pub is None:
            self._clock_pub = self.node.create_publisher(Clock, "/clock", CLOCK_QOS)
        ns = int(round(float(t) * 1e9))
        self._clock_pub.publish(Clock(clock=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)))

    def sim_time(self) -> float | None:
        clock = self.node.get_clock()
        ns = clock.now().nanoseconds
        return ns / 1e9 if getattr(clock, "ros_time_is_active", False) else None

    def spin_once(self, timeout: float) -> None:
        if self.executor is not None:
            self.executor.spin_once(timeout_sec=timeout)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        extra = [e for e in (self._clock_pub, self._watch_timer) if e is not None]
        for entity in self._keep + list(self._pubs.values()) + extra:
            try:
                entity.destroy()
            except Exception:  # already gone with its node
                pass
        self._keep.clear()
        self._pubs.clear()


def new_executor(context: Any = None):
    """The executor the notes recommend: EventsExecutor (driven by ``spin_once``)."""
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def init(args: list[str] | None = None, domain_id: int | None = None):
    """``rclpy.init`` in a new context, confined to loopback first (``dds.confine_this_process``)."""
    from .dds import confine_this_process

    confine_this_process(domain_id)
    context = rclpy.Context()
    rclpy.init(args=args, context=context)
    return context


def tear_down(context, executor=None, node=None, closers=()) -> None:
    """The clean-up order of a process's rclpy objects (rclpy's own examples'): the executor
    first, then ``closers`` (the transports' ``close``: they destroy their subscriptions and
    timers), the node, the context: the CLI's client (its process goes on) and the bridge. A
    node process ends without it (``run_node_main``)."""
    if executor is not None:
        executor.shutdown()
    for close in closers:
        close()
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown(context=context)


class _StuckWatch:
    """``exit_if_stuck``'s two watchdogs; ``cancel()`` stops both."""

    def __init__(self, timer):
        self.timer = timer

    def cancel(self) -> None:
        self.timer.cancel()
        faulthandler.cancel_dump_traceback_later()


def exit_if_stuck(prog: str, timeout_s: float, code: int) -> _StuckWatch:
    """Started watchdogs that end this process after ``timeout_s`` unless cancelled: for
    clean-up steps that can hang. ``rclpy``'s ``EventsExecutor.shutdown`` hung once for
    minutes in a world process whose mission was over and whose outputs were written
    (2026-12-13, S4, load average 60), and the launcher waited on it. A Python timer exits
    with status ``code``; it needs the GIL, and a clean-up that hangs holding it (rclpy's
    destruction of DDS entities did: ``run_node_main``) starves it.
    ``faulthandler``'s watchdog, a C thread, is the backstop ``STUCK_BACKSTOP_S`` later: it
    writes every thread's Python stack to stderr (the log file) and exits with status 1."""

    def stuck() -> None:
        sys.stderr.write(f"{prog}: rclpy clean-up still running after {timeout_s:g} s: exiting without it\n")
        sys.stderr.flush()
        os._exit(code)

    timer = threading.Timer(timeout_s, stuck)
    timer.daemon = True
    timer.start()
    faulthandler.dump_traceback_later(timeout_s + STUCK_BACKSTOP_S, exit=True, file=sys.stderr)
    return _StuckWatch(timer)


def leave_now(status: int) -> NoReturn:
    """End this process with ``status`` at once, without rclpy's clean-up: stdio and the
    logging handlers are flushed, nothing DDS is destroyed. Peers see its participant go by
    its lease; Fast DDS's shared-memory files of the process stay until ``fastdds shm clean``
    (the launcher runs it at the end: ``dds.clean_shm``)."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(status)


def run_node_main(node_factory, prog: str, args: list[str] | None, usage_exit: int = 2) -> NoReturn:
    """The body of a node's console-script ``main`` (Humble/Jazzy/Kilted alike: no
    ``with rclpy.init()``): init a context, build the node with ``node_factory(context=,
    executor=)`` (a node with a ``role``), run its role on a ``spin_once`` loop, close the
    role's outputs that are not the transport (``role.finish``: the recording; at most
    ``CLEANUP_TIMEOUT_S``, ``exit_if_stuck``) and end the process (``leave_now``). Exit
    status: the role's, ``usage_exit`` on bad input (one line on stderr), 130 on Ctrl-C /
    SIGTERM.

    The DDS entities are not destroyed: the process ends with them. Destroying them hung, in
    a C call holding the GIL, in UAV processes whose role was over and whose outputs were
    written: a subscription's ``destroy``, ``destroy_node`` or ``EventsExecutor.shutdown``,
    in either order (with the node destroyed first, 2 of 4 S4 missions had one such UAV; with
    the executor shut down first, 3 of 8; 2026-12-18, the stacks from ``exit_if_stuck``'s
    backstop), and a hung process then ended with status 1 after 11 s. Without them, 0 of 8
    hung; the price is that peers see the process go by its liveliness lease instead of at
    once, and in 2 of those 8 missions the world did not see one UAV go within its 5 s wait
    at the end (``roles.END_WAIT_S``; it then waits 2 s for acknowledgements and leaves)."""
    from rclpy.executors import ExternalShutdownException

    from ..core.errors import HetuavError

    context = init(args=sys.argv if args is None else args)
    node = None
    status = 1
    try:
        executor = new_executor(context=context)
        node = node_factory(context=context, executor=executor)
        executor.add_node(node)
        status = node.role.run(lambda timeout: executor.spin_once(timeout_sec=timeout))
    except HetuavError as e:
        sys.stderr.write(f"{prog}: error: {e}\n")
        status = usage_exit
    except (KeyboardInterrupt, ExternalShutdownException):  # Ctrl-C, SIGTERM (rclpy's handler)
        status = 130
    except BaseException:  # a bug: its traceback in the log, status 1
        traceback.print_exc()
        status = 1
    watchdog = exit_if_stuck(prog, CLEANUP_TIMEOUT_S, status)
    try:
        if node is not None:
            node.role.finish()
    except Exception:
        traceback.print_exc()
    watchdog.cancel()
    leave_now(status)
