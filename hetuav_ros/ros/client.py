"""A tool's connection to a served swarm (``hetuav task``, ``hetuav fleet``): it joins the
mission named by an endpoint file (``endpoint.Endpoint``) as one more participant, with the
project's loopback configuration, sends task requests and hears task states and the fleet
status. No UAV and no world: it never decides and is never waited for.
"""

from __future__ import annotations

import os
import time
from typing import Callable

from ..core.errors import HetuavError
from ..transport.base import TOPIC_FLEET, TOPIC_REQUESTS, TOPIC_TASK_STATES, Transport
from .endpoint import Endpoint
from .messages import Codec, FleetStatus, MessageRejected, TaskRequest, TaskState

JOIN_TIMEOUT_S = 20.0
"""Seconds to wait until the world's request reader is matched (DDS discovery or Zenoh)."""
RESEND_S = 1.0
"""A request not answered yet is sent again this often (the world answers a retry with what it told)."""
SILENCE_S = 15.0
"""The world publishes its fleet status every second: this long without a word from it, it is gone."""


class NoSwarm(HetuavError):
    """No world simulator answered on the endpoint's transport."""


class SwarmClient:
    """Use as a context manager: ``with SwarmClient(endpoint) as c: c.send(...)``."""

    def __init__(self, endpoint: Endpoint):
        self.ep = endpoint
        self.codec = Codec(endpoint.run_id, endpoint.n, endpoint.p, endpoint.d, endpoint.dim)
        self.states: list[TaskState] = []
        self.fleet: FleetStatus | None = None
        self.refused = 0
        self.heard = time.monotonic()
        """When the world last said anything (a task state or a fleet status), monotonic seconds."""
        self._close: Callable[[], None] = lambda: None
        self.tr: Transport = self._open()
        self.tr.subscribe(TOPIC_TASK_STATES, self._on_state)
        self.tr.subscribe(TOPIC_FLEET, self._on_fleet)
        self.tr.advertise(TOPIC_REQUESTS)

    def _open(self) -> Transport:
        ep = self.ep
        if ep.transport == "zenoh":
            from ..transport.zenoh import ZenohTransport

            listen = ["tcp/127.0.0.1:0"] if ep.zenoh_mode == "peer" else []
            tr = ZenohTransport.open(ep.zenoh_mode, listen, ep.zenoh_connect, name=f"client_{os.getpid()}")
            self._close = tr.close
            return tr
        from ..transport import ros2
        from ..transport.dds import dds_environment

        os.environ.update(dds_environment(ep.domain_id, discovery_server=ep.discovery_server))
        context = ros2.init(args=[], domain_id=ep.domain_id)
        node = ros2.make_node(f"hetuav_client_{os.getpid()}", context=context)
        executor = ros2.new_executor(context=context)
        executor.add_node(node)
        tr = ros2.RosTransport(node, executor)

        self._close = lambda: ros2.tear_down(context, executor, node, closers=(tr.close,))
        return tr

    def __enter__(self) -> "SwarmClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        close, self._close = self._close, (lambda: None)
        close()

    # ------------------------------------------------------------------ inputs
    def _on_state(self, data: bytes) -> None:
        try:
            self.states.append(self.codec.decode_task_state(data))
        except MessageRejected:
            self.refused += 1
            return
        self.heard = time.monotonic()

    def _on_fleet(self, data: bytes) -> None:
        try:
            msg = self.codec.decode_fleet(data)
        except MessageRejected:
            self.refused += 1
            return
        self.heard = time.monotonic()
        if self.fleet is None or msg.seq > self.fleet.seq:
            self.fleet = msg

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            self.tr.spin_once(min(0.05, left))

    # ------------------------------------------------------------------ actions
    def join(self, timeout: float = JOIN_TIMEOUT_S) -> None:
        """Wait until the world's request reader is matched; ``NoSwarm`` after ``timeout``."""
        end = time.monotonic() + timeout
        while (self.tr.subscribers(TOPIC_REQUESTS) or 0) < 1:
            if time.monotonic() > end:
                raise NoSwarm(f"no world simulator of run {self.ep.run_id} on {self.ep.transport} answered within "
                              f"{timeout:g} s (is the swarm still up?)")
            self.tr.spin_once(0.05)
        self.spin(0.2)  # the world's answer writers match this reader too

    def send(self, request: TaskRequest) -> None:
        self.tr.publish(TOPIC_REQUESTS, Codec.encode(request))

    def answers(self, request: str) -> list[TaskState]:
        """What was heard of ``request``, in order, each state once (a retry's answers repeat
        them): the world's answer, then, once accepted, its task's states (an add's new task,
        or the task a cancel names). A rejection after the acceptance is another sender's
        reuse of the id (``duplicate``), not this request's."""
        seen: set[tuple] = set()
        out: list[TaskState] = []
        task = after = None
        for s in self.states:
            if task is None:
                if s.request != request:
                    continue
                if s.state == "accepted":
                    task, after = s.task, s.seq
            elif s.state == "rejected" or not (s.request == request or (s.task == task and s.seq > after)):
                continue
            key = (s.state, s.task, s.t, s.reason)
            if key not in seen:
                seen.add(key)
                out.append(s)
        return out

    def silent_for(self) -> float:
        """Seconds since the world last said anything."""
        return time.monotonic() - self.heard

    def fleet_state(self, task: int) -> str | None:
        """The task's state in the latest fleet status (``None`` before one names it)."""
        if self.fleet is None or not 0 <= task < len(self.fleet.tasks):
            return None
        return self.fleet.tasks[task].state

    def wait_fleet(self, timeout: float) -> FleetStatus | None:
        end = time.monotonic() + timeout
        while self.fleet is None and time.monotonic() < end:
            self.tr.spin_once(0.05)
        return self.fleet
