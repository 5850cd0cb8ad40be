"""The Zenoh transport: the seam of ``base.Transport`` over one eclipse-zenoh session.

Key expressions mirror the ROS 2 topic names (``ros2.TOPICS``), without the leading slash:

=========================== ==================================== ==============================
key expression              payload                              ROS 2 counterpart
=========================== ==================================== ==============================
``hetuav/broadcast``        the codec's JSON ``hetuav.uav_broadcast/2`` ``/hetuav/broadcast``
``hetuav/world``            the codec's JSON ``hetuav.world_state/4``   ``/hetuav/world``
``hetuav/task_requests``,   the service's JSON (docs/SERVE.md)   ``/hetuav/task_requests``,
``hetuav/task_states``,                                          ``/hetuav/task_states``,
``hetuav/fleet``                                                 ``/hetuav/fleet``
``hetuav/clock``            JSON ``{"sec": s, "nanosec": ns}``   ``/clock`` (rosgraph_msgs/Clock)
``hetuav/alive/<name>``     a liveliness token, no payload       ``/hetuav/alive/<name>``
=========================== ==================================== ==============================

The payload bytes are exactly those of the ROS 2 ``std_msgs/String`` (UTF-8 JSON), so the
bridge (``bridge.py``) relays them unchanged. Publications are reliable with congestion
control BLOCK (a burst of 50 hellos is never dropped; DDS: reliable, keep last 500) and
``express`` (sent at once, not batched).

Liveliness: ``declare_alive`` declares a token; a watcher sees it disappear when its
session closes or its TCP links break, which for a SIGKILLed process is within tens of ms
(the kernel closes its sockets). A hung process keeps its token until the link lease
(10 s); the world's ``decision_timeout`` covers that case.

Threads: Zenoh calls back on its own threads. Every arrival (message, liveliness change)
is queued and handed to the agent's callbacks inside ``spin_once``, on the agent's thread,
in arrival order; the agents are not thread-safe and need not be.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
from typing import Any, Callable

import zenoh

from .base import TOPICS, OnAlive, OnMessage, Transport, matching
from .zenoh_config import zenoh_config

KEYS = {topic: f"hetuav/{topic}" for topic in TOPICS}
CLOCK_KEY = "hetuav/clock"
ALIVE_PREFIX = "hetuav/alive"
DRAIN_LIMIT = 1000
"""At most this many arrivals per ``spin_once`` (the agents tick in between)."""

log = logging.getLogger("hetuav.zenoh")


def alive_key(name: str) -> str:
    if not name or "/" in name or any(c in name for c in "*$?#"):
        raise ValueError(f"liveliness name {name!r}: one key chunk expected (e.g. uav_3)")
    return f"{ALIVE_PREFIX}/{name}"


def encode_clock(t: float) -> bytes:
    """``rosgraph_msgs/Clock``'s fields as JSON (nanoseconds, as ``/clock`` carries them)."""
    ns = int(round(float(t) * 1e9))
    return json.dumps({"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}).encode()


def decode_clock(data: bytes) -> float:
    d = json.loads(data)
    sec, nanosec = d["sec"], d["nanosec"]
    if not (isinstance(sec, int) and isinstance(nanosec, int) and 0 <= nanosec < 1_000_000_000):
        raise ValueError(f"clock {d!r}: expected integer sec and nanosec in [0, 1e9)")
    return (sec * 1_000_000_000 + nanosec) / 1e9


class ZenohTransport(Transport):
    """``Transport`` over one Zenoh session (module docstring).

    ``local_echo`` False: this session does not hear its own publications (the bridge,
    which must not relay back what it relayed); agents keep the default, like on DDS.
    """

    def __init__(self, session: zenoh.Session, *, owns_session: bool = False, local_echo: bool = True,
                 name: str = ""):
        self.session = session
        self.name = name
        self._owns = owns_session
        self._origin = zenoh.Locality.ANY if local_echo else zenoh.Locality.REMOTE
        self._inbox: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._subs: list[Any] = []
        self._tokens: dict[str, zenoh.LivelinessToken] = {}
        self._lock = threading.Lock()
        self._watchers: dict[str, list[OnAlive]] = {}
        self._present: set[str] = set()   # names with a live token, as last heard
        self._alive_sub = None
        self._clock: float | None = None
        self._clock_pub = None
        self._closed = False
        self.bad_clock = 0
        self._subs.append(session.declare_subscriber(CLOCK_KEY, self._on_clock, allowed_origin=self._origin))

    @classmethod
    def open(cls, mode: str = "peer", listen=None, connect=(), *, name: str = "", local_echo: bool = True,
             connect_timeout_s: float | None = None) -> "ZenohTransport":
        """A transport on a new session built by ``zenoh_config`` (closed with the transport)."""
        session = zenoh.open(zenoh_config(mode, listen, connect, connect_timeout_s=connect_timeout_s))
        try:
            return cls(session, owns_session=True, local_echo=local_echo, name=name)
        except BaseException:
            session.close()
            raise

    # ---------------------------------------------------------------- messages
    def _key(self, topic: str) -> str:
        try:
            return KEYS[topic]
        except KeyError:
            raise ValueError(f"unknown topic {topic!r}; known: {', '.join(KEYS)}") from None

    def _publisher(self, key: str) -> zenoh.Publisher:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(
                key, encoding=zenoh.Encoding.APPLICATION_JSON, reliability=zenoh.Reliability.RELIABLE,
                congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        return pub

    def publish(self, topic: str, payload: bytes) -> None:
        self._publisher(self._key(topic)).put(payload)

    def advertise(self, topic: str) -> None:
        self._publisher(self._key(topic))

    def subscribers(self, topic: str) -> int | None:
        return int(bool(self._publisher(self._key(topic)).matching_status.matching))

    def subscribe(self, topic: str, on_message: OnMessage, match: str | None = None) -> None:
        inbox = self._inbox
        deliver = matching(on_message, match)   # filtered on the loop thread, like every callback

        def on_sample(sample: zenoh.Sample) -> None:  # a Zenoh thread
            data = sample.payload.to_bytes()
            inbox.put(lambda: deliver(data))

        self._subs.append(self.session.declare_subscriber(self._key(topic), on_sample,
                                                          allowed_origin=self._origin))

    # ---------------------------------------------------------------- liveliness
    def declare_alive(self, name: str) -> None:
        key = alive_key(name)
        if name not in self._tokens:
            self._tokens[name] = self.session.liveliness().declare_token(key)

    def withdraw_alive(self, name: str) -> None:
        """Undeclare the token of ``name`` (the bridge, when the agent it stands for is gone)."""
        token = self._tokens.pop(name, None)
        if token is not None:
            token.undeclare()

    def watch_alive(self, name: str, on_change: OnAlive) -> None:
        alive_key(name)
        with self._lock:
            self._watchers.setdefault(name, []).append(on_change)
            if name in self._present:
                self._inbox.put(lambda: on_change(name, True))
        if self._alive_sub is None:
            # One subscriber for every name; history: tokens already there are reported.
            # Declared outside the lock: its history may be delivered before it returns.
            self._alive_sub = self.session.liveliness().declare_subscriber(
                f"{ALIVE_PREFIX}/*", self._on_liveliness, history=True)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:  # a Zenoh thread
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            if alive:
                self._present.add(name)
            else:
                self._present.discard(name)
            for cb in self._watchers.get(name, ()):
                self._inbox.put(lambda cb=cb: cb(name, alive))

    # ---------------------------------------------------------------- clock
    def _on_clock(self, sample: zenoh.Sample) -> None:  # a Zenoh thread; the latest value wins
        try:
            self._clock = decode_clock(sample.payload.to_bytes())
        except (ValueError, KeyError, TypeError) as e:
            self.bad_clock += 1
            if self.bad_clock <= 5:
                log.warning("dropped a malformed clock message on %s: %s", CLOCK_KEY, e)

    def publish_clock(self, t: float) -> None:
        if self._clock_pub is None:
            self._clock_pub = self._publisher(CLOCK_KEY)
        self._clock_pub.put(encode_clock(t))

    def sim_time(self) -> float | None:
        return self._clock

    # ---------------------------------------------------------------- the crank
    def spin_once(self, timeout: float) -> None:
        try:
            deliver = self._inbox.get(timeout=timeout) if timeout > 0 else self._inbox.get_nowait()
        except queue.Empty:
            return
        deliver()
        for _ in range(DRAIN_LIMIT - 1):
            try:
                deliver = self._inbox.get_nowait()
            except queue.Empty:
                return
            deliver()

    def peers(self) -> int:
        """How many Zenoh sessions this one is linked to (peers and routers)."""
        info = self.session.info
        return len(list(info.peers_zid())) + len(list(info.routers_zid()))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for entity in [*self._tokens.values(), *self._subs, *([self._alive_sub] if self._alive_sub else []),
                       *self._pubs.values()]:
            try:
                entity.undeclare()
            except Exception:  # the session is already closed
                pass
        self._tokens.clear()
        self._subs.clear()
        self._pubs.clear()
        if self._owns:
            self.session.close()
