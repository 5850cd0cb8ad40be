"""The transport seam, and an in-memory implementation of it.

An agent (a UAV, the world simulator) needs exactly four things from a middleware:

- publish an encoded message on a topic, and be called back with every message that
  arrives on a topic it subscribed to (its own included: agents ignore their own echo);
- say "I am alive" under a name, and be told when a watched name appears or disappears
  (a killed process must be noticed within about half a second);
- the simulation clock: the world publishes it, everyone reads the latest value;
- turn the crank: ``spin_once(timeout)`` delivers what has arrived, waiting at most
  ``timeout`` seconds.

Topic names are logical (``TOPIC_BROADCAST``, ``TOPIC_WORLD``); each transport maps them
to its own names (ROS 2: ``/hetuav/broadcast``; Zenoh key expressions ``hetuav/broadcast``).
Payloads are bytes from ``hetuav_ros.ros.messages.Codec``; transports never interpret them.
A subscriber may pass ``match``, a regular expression the codec made (``Codec.world_filter``),
and a transport then need not deliver payloads whose whole text does not match it: ROS 2
filters in DDS (a content-filtered topic, so the process is not even woken), the others
with ``matching`` before the callback. It may still deliver more; receivers must cope.
"""

from __future__ import annotations

import re
import time
from abc import ABC, abstractmethod
from collections import defaultdict, deque
from typing import Callable

TOPIC_BROADCAST = "broadcast"
"""The ONE shared topic every UAV broadcasts on and listens to (the world listens too)."""
TOPIC_WORLD = "world"
"""The world simulator's sensed state and decision tickets."""
TOPIC_REQUESTS = "task_requests"
"""Task requests of clients (``hetuav task add``) to the running mission."""
TOPIC_TASK_STATES = "task_states"
"""The world's answers to task requests, and each task's state changes."""
TOPIC_FLEET = "fleet"
"""The world's fleet status (UAVs and tasks), for tools and dashboards."""
TOPICS = (TOPIC_BROADCAST, TOPIC_WORLD, TOPIC_REQUESTS, TOPIC_TASK_STATES, TOPIC_FLEET)

OnMessage = Callable[[bytes], None]
OnAlive = Callable[[str, bool], None]


class Transport(ABC):
    """What an agent needs from a middleware (see the module docstring)."""

    @abstractmethod
    def publish(self, topic: str, payload: bytes) -> None: ...

    @abstractmethod
    def subscribe(self, topic: str, on_message: OnMessage, match: str | None = None) -> None:
        """Call ``on_message(payload)`` for what arrives on ``topic``; with ``match``, at least
        for every payload whose whole text matches that regular expression."""

    @abstractmethod
    def declare_alive(self, name: str) -> None:
        """Announce this process under ``name`` until it exits (or dies)."""

    @abstractmethod
    def watch_alive(self, name: str, on_change: OnAlive) -> None:
        """Call ``on_change(name, alive)`` when ``name`` appears (True) or is lost (False)."""

    @abstractmethod
    def publish_clock(self, t: float) -> None:
        """World only: the simulation time is now ``t``."""

    @abstractmethod
    def sim_time(self) -> float | None:
        """The latest simulation time received (None before the first)."""

    @abstractmethod
    def spin_once(self, timeout: float) -> None:
        """Deliver pending messages and events, waiting at most ``timeout`` seconds for one."""

    def wall_time(self) -> float:
        """Wall-clock seconds (Unix time: comparable between processes of one machine)."""
        return time.time()

    def advertise(self, topic: str) -> None:
        """Make ready to publish on ``topic`` now (so readers can match before the first message)."""

    def subscribers(self, topic: str) -> int | None:
        """How many readers this process's publisher on ``topic`` is matched with (``advertise``
        first); None where the middleware cannot tell."""
        return None

    def flush(self, topic: str, timeout: float) -> bool:
        """Wait up to ``timeout`` s until every subscriber acknowledged what was published on
        ``topic`` (before a process that published its last word exits). True when it did,
        or when the middleware has nothing to wait for."""
        return True

    def close(self) -> None:
        """Release the middleware's resources. Idempotent."""


def matching(on_message: OnMessage, match: str | None) -> OnMessage:
    """``on_message`` called only for payloads that fully match ``match`` (None: for all)."""
    if match is None:
        return on_message
    rx = re.compile(match.encode("utf-8"), re.DOTALL)

    def filtered(payload: bytes) -> None:
        if rx.fullmatch(payload):
            on_message(payload)

    return filtered


class InProcessBus:
    """Every agent of a mission in one process, exchanging messages through a queue.

    Deterministic: ``pump()`` delivers messages in publication order, each to every
    subscriber of its topic, until none is left. ``intercept`` (tests) sees each
    publication and returns the payloads to deliver instead (none = dropped, two =
    duplicated, changed bytes = corrupted). ``kill(name)`` makes a transport fall silent
    and tells the watchers of its names that it is gone.
    """

    def __init__(self) -> None:
        self._queue: deque[tuple[str, bytes, "InProcessTransport"]] = deque()
        self._subs: dict[str, list[tuple["InProcessTransport", OnMessage]]] = defaultdict(list)
        self._watchers: dict[str, list[OnAlive]] = defaultdict(list)
        self._alive: dict[str, "InProcessTransport"] = {}
        self._events: deque[tuple[str, bool]] = deque()
        self.clock: float | None = None
        self.intercept: Callable[[str, bytes], list[bytes]] | None = None
        self.delivered = 0

    def transport(self, owner: str) -> "InProcessTransport":
        return InProcessTransport(self, owner)

    def kill(self, owner: str) -> None:
        """The agent ``owner`` dies: it sends and receives nothing more; its names are lost."""
        for name, t in list(self._alive.items()):
            if t.owner == owner:
                del self._alive[name]
                self._events.append((name, False))
        for t in {t for subs in self._subs.values() for t, _ in subs if t.owner == owner}:
            t.dead = True

    def pump(self, limit: int = 1_000_000) -> int:
        """Deliver queued messages and liveliness events; return how many were delivered."""
        count = 0
        while (self._queue or self._events) and count < limit:
            while self._events:
                name, alive = self._events.popleft()
                for cb in list(self._watchers.get(name, ())):
                    cb(name, alive)
            if not self._queue:
                break
            topic, payload, sender = self._queue.popleft()
            if sender.dead:
                continue
            for t, cb in list(self._subs.get(topic, ())):
                if not t.dead:
                    cb(payload)
            count += 1
        self.delivered += count
        return count

    # ---- used by InProcessTransport
    def _publish(self, topic: str, payload: bytes, sender: "InProcessTransport") -> None:
        payloads = [payload] if self.intercept is None else self.intercept(topic, payload)
        for p in payloads:
            self._queue.append((topic, p, sender))

    def _declare(self, name: str, t: "InProcessTransport") -> None:
        self._alive[name] = t
        self._events.append((name, True))

    def _watch(self, name: str, cb: OnAlive) -> None:
        self._watchers[name].append(cb)
        if name in self._alive:
            self._events.append((name, True))


class InProcessTransport(Transport):
    def __init__(self, bus: InProcessBus, owner: str):
        self.bus, self.owner, self.dead = bus, owner, False

    def publish(self, topic: str, payload: bytes) -> None:
        if not self.dead:
            self.bus._publish(topic, payload, self)

    def subscribe(self, topic: str, on_message: OnMessage, match: str | None = None) -> None:
        self.bus._subs[topic].append((self, matching(on_message, match)))

    def declare_alive(self, name: str) -> None:
        self.bus._declare(name, self)

    def watch_alive(self, name: str, on_change: OnAlive) -> None:
        self.bus._watch(name, on_change)

    def publish_clock(self, t: float) -> None:
        if not self.dead:
            self.bus.clock = float(t)

    def sim_time(self) -> float | None:
        return self.bus.clock

    def spin_once(self, timeout: float) -> None:
        self.bus.pump()
