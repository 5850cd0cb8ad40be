"""The messages of the decentralised deployment and the ONE codec that reads and writes them.

No ROS here: a transport (``hetuav_ros.transport``) moves the encoded bytes; this module
says what they mean and refuses what is wrong. Two message types, each with a versioned
JSON Schema in ``msg_schemas/`` (``tests/test_messages.py`` checks they agree):

``UavBroadcast`` (``hetuav.uav_broadcast/2``), UAV -> everyone, on the ONE shared topic
    What a UAV says about itself: ``hello`` (up, configured, which peers it hears),
    ``prelock`` (its target task, the task's remaining requirement after its
    contribution, its CCT deadline), ``base`` (going home), ``commit`` (its coalition
    started with it), ``rollback`` (its countdown expired). Each with its id and a
    sequence number, strictly increasing per UAV.

``WorldState`` (``hetuav.world_state/4``), world simulator -> the UAVs it concerns
    ``to`` names the UAVs a state concerns (``address``), or ``"*"`` for all; a transport
    may deliver only those (``Codec.world_filter``: ROS 2 content-filtered topics), so
    fifty UAV processes are not all woken by every state. What sensors see at simulation
    time ``t``: UAV positions and physical states, task states and start counts, the mean
    gathering time; which UAVs are free to decide (``deciders``, each with a ticket);
    decisions it refused (``rejected``); and, per
    UAV, the last broadcast it has applied (``applied``), so a decider can wait until it
    has heard everything the world has acted on. It never carries pre-locks, targets or
    remaining requirements: those a UAV learns only from the other UAVs' broadcasts. Every
    state carries the definitions of the tasks requested at run time (``tasks_added``), so
    each state alone tells a UAV the whole task table.

Three more for the swarm as a service (docs/SERVE.md):

``TaskRequest`` (``hetuav.task_request/1``), any client -> the world, on ``task_requests``
    ``add`` a task (request id, position, requirement, duration) or ``cancel`` one not
    started yet (its task id).

``TaskState`` (``hetuav.task_state/1``), the world -> clients, on ``task_states``
    A request ``accepted`` (with the task's id) or ``rejected`` (with a reason from
    ``REQUEST_REJECT_REASONS``), then each task's ``open`` / ``running`` / ``done`` /
    ``failed`` / ``cancelled`` as it happens.

``FleetStatus`` (``hetuav.fleet/1``), the world -> tools and dashboards, on ``fleet``
    Each UAV's state, position and target, and each task's state, at 1 Hz and on change.

Decoding is two steps, both in ``Codec``: ``msgspec`` checks the JSON and the types
(malformed, unknown version), then ``Codec`` checks the values against the mission (ids in
range, vector lengths, finite times, the run id). Every refusal is a ``MessageRejected``
with a ``reason`` from ``REJECT_REASONS``; ``MessageStats`` counts them and logs the first
few of each reason. Nothing is ever half-applied: a message is either accepted whole or
dropped.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from typing import Annotated, Literal

import msgspec

from ..core.model import DURATION_RANGE

BROADCAST_SCHEMA = "hetuav.uav_broadcast/2"
WORLD_SCHEMA = "hetuav.world_state/4"
"""Version 2 added ``to`` (the addressees) as the first field after the schema id; version 3
``tasks_added`` (the tasks requested at run time)."""
REQUEST_SCHEMA = "hetuav.task_request/1"
TASK_STATE_SCHEMA = "hetuav.task_state/1"
FLEET_SCHEMA = "hetuav.fleet/1"

MAX_MESSAGE_BYTES = 1 << 20
"""Larger payloads are refused before parsing (a world state of 1000 UAVs is ~100 kB)."""
MAX_ID = 100_000
"""Upper bound on UAV and task ids a message may carry before the mission check."""

BROADCAST_KINDS = ("hello", "prelock", "base", "commit", "rollback")
PHASES = ("discovery", "running", "done")

REJECT_REASONS = (
    "too_large",        # payload over MAX_MESSAGE_BYTES
    "malformed",        # not JSON, or a field of the wrong type, missing or unknown
    "unknown_version",  # a schema id this codec does not know (another version)
    "out_of_range",     # a value outside what the mission allows (id, vector length, time)
    "foreign_run",      # a message of another mission (run id) on the same topic
    "unknown_uav",      # a UAV id that is not in this mission
    "duplicate",        # a sequence number already seen from that sender
    "reordered",        # older than the last one seen from that sender
    "inconsistent",     # well-formed but contradicting the protocol (e.g. wrong ticket)
)
REQUEST_REJECT_REASONS = REJECT_REASONS + (
    "uncoverable",      # add: no alive UAV (all of them together) can cover the requirement
    "unknown_task",     # cancel: no such task in this mission
    "not_cancellable",  # cancel: the task has started (or is over)
    "mission_over",     # the mission has ended: it takes no request
)
"""Why the world rejects a task request (``TaskState.reason``): the codec's reasons (a
``malformed`` request, a ``duplicate`` request id, a ``foreign_run``...) and the world's."""
TASK_STATES = ("accepted", "rejected", "open", "running", "done", "failed", "cancelled")

_Id = Annotated[int, msgspec.Meta(ge=-1, le=MAX_ID)]
_Count = Annotated[int, msgspec.Meta(ge=0, le=1 << 53)]
_Str = Annotated[str, msgspec.Meta(max_length=128)]
_List = msgspec.Meta(max_length=MAX_ID)


class UavBroadcast(msgspec.Struct, forbid_unknown_fields=True, tag_field="schema", tag=BROADCAST_SCHEMA):
    """One UAV's broadcast. Fields a kind does not use keep their defaults."""

    run: _Str
    """Mission id: messages of another mission are foreign."""
    uav: _Id
    """Sender id, 0..n-1."""
    seq: Annotated[int, msgspec.Meta(ge=1, le=1 << 53)]
    """Sequence number, strictly increasing per sender (all kinds share it)."""
    kind: Literal["hello", "prelock", "base", "commit", "rollback"]
    t: float = 0.0
    """Simulation time of what it reports (decision, commit, rollback)."""
    target: _Id = -1
    """prelock / commit / rollback: the task (0-based); base: -1."""
    remaining: Annotated[list[Annotated[int, msgspec.Meta(ge=0, le=1 << 31)]], msgspec.Meta(max_length=1024)] = []
    """prelock: the task's remaining requirement after this UAV's contribution (d entries)."""
    deadline: float | None = None
    """prelock with CCT: simulation time its countdown expires (t + tau, Equation 5)."""
    task_runs: _Count = 0
    """prelock: the task's start count it saw; commit: the count after the start it joined."""
    ticket: _Count = 0
    """prelock / base: the world's ticket this decision answers (0 = not an answer)."""
    peers: Annotated[list[_Id], _List] = []
    """hello: ids of the peers heard so far (discovery is complete when everyone hears everyone)."""
    world_seen: bool = False
    """hello: it has received the world simulator's state."""
    digest: _Str = ""
    """hello: digest of its instance and simulation settings (must equal the world's)."""
    free_wall: float = 0.0
    """prelock / base: wall-clock time (Unix seconds) it learnt it was free (latency)."""
    replans: _Count = 0
    """prelock: the world's count of re-plan points it saw (``WorldState.replans``); a re-plan
    point releases every pre-lock made before it (``SimConfig.replan_on_events``)."""


class Decider(msgspec.Struct, forbid_unknown_fields=True):
    uav: _Id
    ticket: Annotated[int, msgspec.Meta(ge=1, le=1 << 53)]
    sync: bool = True
    """Wait until every broadcast in ``WorldState.applied`` has been heard before deciding."""


class Rejection(msgspec.Struct, forbid_unknown_fields=True):
    uav: _Id
    ticket: _Count
    reason: _Str


ADDRESS_ALL = "*"
_ID_DIGITS = len(str(MAX_ID))
_ADDRESS_PATTERN = r"^(\*|\|([0-9]+\|)*)$"


def address(uavs) -> str:
    """The ``to`` of a world state for these UAV ids (``"|3|7|"``, ``"|"`` for none); None: everyone (``"*"``)."""
    if uavs is None:
        return ADDRESS_ALL
    ids = sorted({int(u) for u in uavs})
    return "|" + "".join(f"{u}|" for u in ids)


def addressees(to: str, n: int) -> list[int]:
    """The UAV ids a ``to`` names (every id for ``"*"``)."""
    return list(range(n)) if to == ADDRESS_ALL else [int(x) for x in to.strip("|").split("|") if x]


class WorldState(msgspec.Struct, forbid_unknown_fields=True, tag_field="schema", tag=WORLD_SCHEMA, kw_only=True):
    """The world simulator's sensed state at simulation time ``t`` (arrays: n UAVs, p tasks)."""

    to: Annotated[str, msgspec.Meta(max_length=8 * MAX_ID, pattern=_ADDRESS_PATTERN)] = ADDRESS_ALL
    """The UAVs this state concerns: ``"*"`` (all) or ``"|3|7|"`` (``address``). Encoded first
    after the schema id, so a content filter can read it without parsing (``Codec.world_filter``)."""
    run: _Str
    seq: Annotated[int, msgspec.Meta(ge=1, le=1 << 53)]
    phase: Literal["discovery", "running", "done"]
    t: float
    digest: _Str
    """Digest of the instance and simulation settings (``mission_digest``)."""
    uav_pos: Annotated[list[Annotated[list[float], msgspec.Meta(max_length=3)]], _List] = []
    uav_state: Annotated[list[Annotated[int, msgspec.Meta(ge=0, le=4)]], _List] = []
    uav_rem_exec: Annotated[list[float], _List] = []
    uav_rem_flight: Annotated[list[float], _List] = []
    uav_waiting: Annotated[list[float], _List] = []
    task_status: Annotated[list[Annotated[int, msgspec.Meta(ge=0, le=5)]], _List] = []
    task_rem_exec: Annotated[list[float], _List] = []
    task_runs: Annotated[list[_Count], _List] = []
    t_hist: float = 0.0
    replans: _Count = 0
    """Re-plan points so far (``SimConfig.replan_on_events``): each released every pre-lock."""
    deciders: Annotated[list[Decider], _List] = []
    applied: Annotated[list[_Count], _List] = []
    """Per UAV, the highest broadcast seq the world has applied (0 = none)."""
    rejected: Annotated[list[Rejection], _List] = []
    outcome: Annotated[str, msgspec.Meta(max_length=64)] = ""
    """phase done: "success", "deadlock", "timeout", "incomplete" or "aborted"."""
    tasks_added: Annotated[list["TaskDef"], _List] = []
    """The tasks requested at run time, ids p, p+1, ... after the instance's p tasks: the task
    arrays above have p + len(tasks_added) entries."""


class TaskDef(msgspec.Struct, forbid_unknown_fields=True):
    """A task requested at run time, as the world announces it in ``WorldState.tasks_added``."""

    task: _Id
    position: Annotated[list[float], msgspec.Meta(max_length=3)]
    requirement: Annotated[list[Annotated[int, msgspec.Meta(ge=0, le=1 << 31)]], msgspec.Meta(max_length=1024)]
    duration: float
    """Nominal duration."""


class TaskRequest(msgspec.Struct, forbid_unknown_fields=True, tag_field="schema", tag=REQUEST_SCHEMA, kw_only=True):
    """A client's request to the running mission (``hetuav task add`` / ``cancel``)."""

    run: _Str
    """Mission id (the endpoint file names it): a request for another mission is refused."""
    request: Annotated[str, msgspec.Meta(min_length=1, max_length=128)]
    """The client's id of this request, unique in the mission (answers carry it); the same
    request sent again is a retry, answered with what was told (docs/SERVE.md)."""
    op: Literal["add", "cancel"]
    position: Annotated[list[float], msgspec.Meta(max_length=3)] = []
    """add: the task's position (dim coordinates in [0, 1])."""
    requirement: Annotated[list[Annotated[int, msgspec.Meta(ge=0, le=1 << 31)]], msgspec.Meta(max_length=1024)] = []
    """add: the task's requirement vector (d non-negative integers, not all 0)."""
    duration: float = 0.0
    """add: the task's duration (> 0)."""
    task: _Id = -1
    """cancel: the id of the task to cancel."""


class TaskState(msgspec.Struct, forbid_unknown_fields=True, tag_field="schema", tag=TASK_STATE_SCHEMA, kw_only=True):
    """The world's answer to a request, or a task's new state."""

    run: _Str
    seq: Annotated[int, msgspec.Meta(ge=1, le=1 << 53)]
    """Sequence number of the world's task states, strictly increasing."""
    t: float
    """Simulation time (a request's answer: the time the world applied it)."""
    state: Literal["accepted", "rejected", "open", "running", "done", "failed", "cancelled"]
    request: _Str = ""
    """The request this answers, or that made the task ("" for the instance's own tasks)."""
    task: _Id = -1
    """The task (-1: a rejected add)."""
    reason: Annotated[str, msgspec.Meta(max_length=512)] = ""
    """rejected: one of ``REQUEST_REJECT_REASONS``, a colon, and the detail."""


class FleetUav(msgspec.Struct, forbid_unknown_fields=True):
    id: _Id
    state: Literal["flying", "waiting", "executing", "at_base", "failed"]
    position: Annotated[list[float], msgspec.Meta(max_length=3)]
    target: _Id = -1
    """The task it heads to, waits at or executes; -1: its base."""


class FleetTask(msgspec.Struct, forbid_unknown_fields=True):
    id: _Id
    state: Literal["hidden", "open", "executing", "done", "failed", "cancelled"]
    request: _Str = ""


class FleetStatus(msgspec.Struct, forbid_unknown_fields=True, tag_field="schema", tag=FLEET_SCHEMA, kw_only=True):
    """What the fleet is doing, for tools and dashboards (``hetuav fleet``)."""

    run: _Str
    seq: Annotated[int, msgspec.Meta(ge=1, le=1 << 53)]
    t: float
    phase: Literal["discovery", "running", "idle", "done"]
    """idle: serve mode, every task over and every UAV at its base, waiting for requests."""
    uavs: Annotated[list[FleetUav], _List] = []
    tasks: Annotated[list[FleetTask], _List] = []


class MessageRejected(Exception):
    """A message refused by the codec; ``reason`` is one of ``REJECT_REASONS``."""

    def __init__(self, reason: str, detail: str):
        assert reason in REJECT_REASONS, reason
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")


_broadcast_decoder = msgspec.json.Decoder(UavBroadcast)
_world_decoder = msgspec.json.Decoder(WorldState)
_request_decoder = msgspec.json.Decoder(TaskRequest)
_task_state_decoder = msgspec.json.Decoder(TaskState)
_fleet_decoder = msgspec.json.Decoder(FleetStatus)


def _enc_hook(x):
    item = getattr(x, "item", None)  # numpy scalars (np.float64, np.int64) as Python numbers
    if item is not None and getattr(x, "shape", None) == ():
        return item()
    raise NotImplementedError(f"cannot encode {type(x).__name__}")


_encoder = msgspec.json.Encoder(enc_hook=_enc_hook)


def mission_digest(instance_digest: str, sim_settings: dict) -> str:
    """What every node of one mission must agree on: the instance and the simulation rules."""
    import hashlib
    import json

    text = json.dumps({"instance": instance_digest, "sim": sim_settings}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:32]


class Codec:
    """Encode and validate the messages of one mission (its run id and sizes).

    ``decode_*`` return the message or raise ``MessageRejected``; they never change any
    state, so a caller that drops rejected messages keeps its state intact.
    """

    def __init__(self, run: str, n: int, p: int, d: int, dim: int, tasks_ahead: int = 0):
        """``p``: the instance's tasks. ``tasks_ahead``: how many more task ids than it knows a
        broadcast may name (a UAV: a peer may pre-lock a requested task before this UAV has
        heard of it; the world, which knows every task, 0). ``set_tasks`` grows ``p``."""
        self.run, self.n, self.p0, self.p, self.d, self.dim = run, n, p, p, d, dim
        self.tasks_ahead = int(tasks_ahead)

    def set_tasks(self, p: int) -> None:
        """The mission now has ``p`` tasks (the instance's and the requested ones)."""
        self.p = int(p)

    @staticmethod
    def encode(msg: UavBroadcast | WorldState | TaskRequest | TaskState | FleetStatus) -> bytes:
        return _encoder.encode(msg)

    # ---------------------------------------------------------------- decoding
    def decode_broadcast(self, data: bytes | str) -> UavBroadcast:
        msg = self._parse(data, _broadcast_decoder, BROADCAST_SCHEMA)
        self._check_run(msg.run)
        if not 0 <= msg.uav < self.n:
            raise MessageRejected("unknown_uav", f"uav = {msg.uav}: this mission has UAVs 0..{self.n - 1}")
        _finite_time("t", msg.t)
        _finite("free_wall", msg.free_wall)
        kind = msg.kind
        if kind in ("prelock", "commit", "rollback"):
            if not 0 <= msg.target < self.p + self.tasks_ahead:
                raise MessageRejected("out_of_range", f"{kind}: target = {msg.target}: tasks are "
                                                      f"0..{self.p + self.tasks_ahead - 1}")
        elif msg.target != -1:
            raise MessageRejected("out_of_range", f"{kind}: target = {msg.target}: must be -1")
        if kind == "prelock":
            if len(msg.remaining) != self.d:
                raise MessageRejected("out_of_range", f"prelock: remaining has {len(msg.remaining)} entries, "
                                                      f"expected d = {self.d}")
            if msg.deadline is not None:
                _finite_time("deadline", msg.deadline)
                if msg.deadline < msg.t:
                    raise MessageRejected("out_of_range", f"prelock: deadline = {msg.deadline} < t = {msg.t}")
        elif msg.remaining or msg.deadline is not None:
            raise MessageRejected("out_of_range", f"{kind}: remaining and deadline are only for prelock")
        if kind in ("prelock", "base") and msg.ticket < 1:
            raise MessageRejected("out_of_range", f"{kind}: ticket = {msg.ticket}: a decision answers a ticket >= 1")
        if msg.peers and (kind != "hello" or len(set(msg.peers)) != len(msg.peers)
                          or any(not 0 <= w < self.n or w == msg.uav for w in msg.peers)):
            raise MessageRejected("out_of_range", f"{kind}: peers = {msg.peers[:10]}: distinct other UAV ids, "
                                                  f"hello only")
        return msg

    @staticmethod
    def world_filter(uav: int) -> str:
        """A regular expression (the dialect shared by Python's ``re`` and DDS ``MATCH``) that
        the whole text of an encoded world state matches exactly when its ``to`` names ``uav``
        or everyone. Relies on the encoder writing the schema id, then ``to``, first."""
        return '[{]"schema":"' + WORLD_SCHEMA.replace(".", "[.]") + '","to":"([*]|[^"]*[|]' + str(int(uav)) + '[|]).*'

    def decode_world(self, data: bytes | str) -> WorldState:
        msg = self._parse(data, _world_decoder, WORLD_SCHEMA)
        self._check_run(msg.run)
        if msg.to != ADDRESS_ALL:
            for x in msg.to.strip("|").split("|"):
                # the length first: int() refuses digit runs past Python's conversion limit
                if x and (len(x) > _ID_DIGITS or not 0 <= int(x) < self.n):
                    raise MessageRejected("unknown_uav", f"to: uav = {x[:20]}{'...' if len(x) > 20 else ''}: "
                                                         f"this mission has UAVs 0..{self.n - 1}")
        _finite_time("t", msg.t)
        _finite("t_hist", msg.t_hist)
        if msg.phase == "discovery":
            if msg.tasks_added:
                raise MessageRejected("out_of_range", "discovery: tasks_added must be empty")
            return msg
        for k, td in enumerate(msg.tasks_added):
            if td.task != self.p0 + k:
                raise MessageRejected("out_of_range", f"tasks_added[{k}].task = {td.task}, expected {self.p0 + k}")
            self.check_task(f"tasks_added[{k}]", td.position, td.requirement, td.duration)
        n, p = self.n, self.p0 + len(msg.tasks_added)
        for name, size in (("uav_pos", n), ("uav_state", n), ("uav_rem_exec", n), ("uav_rem_flight", n),
                           ("uav_waiting", n), ("applied", n), ("task_status", p), ("task_rem_exec", p),
                           ("task_runs", p)):
            got = len(getattr(msg, name))
            if got != size:
                raise MessageRejected("out_of_range", f"{name} has {got} entries, expected {size}")
        for i, xy in enumerate(msg.uav_pos):
            if len(xy) != self.dim or not all(math.isfinite(c) for c in xy):
                raise MessageRejected("out_of_range", f"uav_pos[{i}] = {xy}: expected {self.dim} finite numbers")
        for name in ("uav_rem_exec", "uav_rem_flight", "uav_waiting", "task_rem_exec"):
            for i, x in enumerate(getattr(msg, name)):
                if not (math.isfinite(x) and x >= 0):
                    raise MessageRejected("out_of_range", f"{name}[{i}] = {x}: expected a finite number >= 0")
        if msg.t_hist < 0:
            raise MessageRejected("out_of_range", f"t_hist = {msg.t_hist}: expected >= 0")
        for dec in msg.deciders:
            if not 0 <= dec.uav < n:
                raise MessageRejected("unknown_uav", f"deciders: uav = {dec.uav}: this mission has UAVs 0..{n - 1}")
        for rej in msg.rejected:
            if not 0 <= rej.uav < n:
                raise MessageRejected("unknown_uav", f"rejected: uav = {rej.uav}: this mission has UAVs 0..{n - 1}")
        return msg

    def check_task(self, where: str, position: list[float], requirement: list[int], duration: float) -> None:
        """A task's data against the mission's sizes and the instance rules' ranges (the world
        also checks the fleet can cover it)."""
        if len(position) != self.dim or not all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in position):
            raise MessageRejected("out_of_range", f"{where}.position = {position}: expected {self.dim} numbers in [0, 1]")
        if len(requirement) != self.d or not any(requirement):
            raise MessageRejected("out_of_range", f"{where}.requirement = {requirement[:16]}: expected {self.d} "
                                                  f"non-negative integers, not all 0")
        lo, hi = DURATION_RANGE
        if not (math.isfinite(duration) and lo <= duration <= hi):
            raise MessageRejected("out_of_range", f"{where}.duration = {duration}: expected a number in [{lo:g}, {hi:g}]")

    def decode_request(self, data: bytes | str) -> TaskRequest:
        """A task request, checked against the mission (the world checks duplicates, coverage,
        and whether a task to cancel exists and has not started)."""
        msg = self._parse(data, _request_decoder, REQUEST_SCHEMA)
        self._check_run(msg.run)
        if msg.op == "add":
            if msg.task != -1:
                raise MessageRejected("out_of_range", f"add: task = {msg.task}: an added task gets its id from the world")
            self.check_task("add", msg.position, msg.requirement, msg.duration)
        elif msg.position or msg.requirement or msg.duration or msg.task < 0:
            raise MessageRejected("out_of_range", f"cancel: task = {msg.task}: a cancel names a task id >= 0 "
                                                  f"and nothing else")
        return msg

    def decode_task_state(self, data: bytes | str) -> TaskState:
        msg = self._parse(data, _task_state_decoder, TASK_STATE_SCHEMA)
        self._check_run(msg.run)
        _finite_time("t", msg.t)
        return msg

    def decode_fleet(self, data: bytes | str) -> FleetStatus:
        msg = self._parse(data, _fleet_decoder, FLEET_SCHEMA)
        self._check_run(msg.run)
        _finite_time("t", msg.t)
        if len(msg.uavs) != self.n:
            raise MessageRejected("out_of_range", f"uavs has {len(msg.uavs)} entries, expected {self.n}")
        return msg

    def _parse(self, data: bytes | str, decoder: msgspec.json.Decoder, schema: str):
        if len(data) > MAX_MESSAGE_BYTES:
            raise MessageRejected("too_large", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
        try:
            return decoder.decode(data)
        except msgspec.ValidationError as e:
            text = str(e)
            if "`$.schema`" in text or "Missing required field `schema`" in text:
                raise MessageRejected("unknown_version", f"{text} (this codec reads {schema})") from None
            raise MessageRejected("malformed", text) from None
        except (msgspec.DecodeError, UnicodeDecodeError, TypeError, ValueError) as e:
            raise MessageRejected("malformed", str(e)) from None

    def _check_run(self, run: str) -> None:
        if run != self.run:
            raise MessageRejected("foreign_run", f"run = {run!r}, this mission is {self.run!r}")


def _finite(name: str, x: float) -> None:
    if not math.isfinite(x):
        raise MessageRejected("out_of_range", f"{name} = {x}: expected a finite number")


def _finite_time(name: str, x: float) -> None:
    if not (math.isfinite(x) and x >= 0):
        raise MessageRejected("out_of_range", f"{name} = {x}: expected a finite time >= 0")


class MessageStats:
    """Counts accepted and refused messages by reason, and logs the first few of each reason.

    ``log_first`` refusals of each reason are logged at WARNING, later ones every
    ``log_every``-th, so a flood of bad messages cannot flood the log.
    """

    def __init__(self, logger: logging.Logger, log_first: int = 5, log_every: int = 1000):
        self.log = logger
        self.accepted: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.log_first, self.log_every = log_first, log_every

    def accept(self, what: str) -> None:
        self.accepted[what] += 1

    def reject(self, err: MessageRejected, where: str) -> None:
        self.rejected[err.reason] += 1
        k = self.rejected[err.reason]
        if k <= self.log_first or k % self.log_every == 0:
            self.log.warning("dropped message on %s (%s #%d): %s", where, err.reason, k, err.detail[:300])

    def to_dict(self) -> dict:
        return {"accepted": dict(self.accepted), "rejected": dict(self.rejected),
                "rejected_total": sum(self.rejected.values())}
