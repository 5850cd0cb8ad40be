"""Property-based fuzz of the message codec (``hetuav_ros.ros.messages``) with hypothesis.

Each case is one payload, built from a valid ``UavBroadcast`` or ``WorldState`` by a few
mutations (a field set to a hostile value, removed, added; the ``to`` addressing field set
to anything from ``"*"`` to a digit run past Python's int-conversion limit; the JSON text
cut or its bytes flipped), or plain noise. Both decoders read it; the property is that each
either returns a message of its own kind that re-encodes, or raises ``MessageRejected``
with a reason from ``REJECT_REASONS``. Anything else is a failure of the codec.

``run_fuzz`` is the loop (``scripts/fuzz_codec.py`` prints its result; ``tests/test_messages.py``
runs a few hundred cases).
"""

from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import dataclass, field

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ..ros.messages import (MAX_MESSAGE_BYTES, REJECT_REASONS, Codec, Decider, MessageRejected, Rejection,
                             UavBroadcast, WorldState)

N, P, D, DIM = 4, 5, 3, 2
RUN = "fuzz-run"


def _good_messages() -> list[dict]:
    enc = Codec.encode
    msgs = [
        UavBroadcast(run=RUN, uav=1, seq=7, kind="prelock", t=2.5, target=3, remaining=[0, 1, 0], deadline=4.0,
                     task_runs=0, ticket=2, free_wall=1.7e9),
        UavBroadcast(run=RUN, uav=2, seq=1, kind="hello", peers=[0, 1], world_seen=True, digest="d"),
        UavBroadcast(run=RUN, uav=0, seq=9, kind="base", ticket=3),
        WorldState(to="|1|3|", run=RUN, seq=3, phase="running", t=1.25, digest="d",
                   uav_pos=[[0.1, 0.2]] * N, uav_state=[0, 1, 2, 3], uav_rem_exec=[0.0, 0, 1.5, 0],
                   uav_rem_flight=[0.3, 0, 0, 0], uav_waiting=[0, 0.2, 0, 0], task_status=[1, 1, 2, 3, 0],
                   task_rem_exec=[0, 0, 1.5, 0, 0], task_runs=[0, 0, 1, 1, 0], t_hist=1.0,
                   deciders=[Decider(uav=3, ticket=1)], applied=[0, 7, 2, 0], rejected=[Rejection(0, 1, "x")]),
        WorldState(run=RUN, seq=1, phase="discovery", t=0.0, digest="d"),
    ]
    return [json.loads(enc(m)) for m in msgs]


GOOD = _good_messages()

# the addressing field: everything from valid addresses to digit runs past int()'s limit
_digits = st.one_of(st.text(alphabet="0123456789", max_size=8),
                    st.one_of(st.integers(0, 6000), st.sampled_from([4299, 4300, 4301, 6000])).map(lambda k: "7" * k))
# (4300 digits: int()'s default conversion limit)
addresses = st.one_of(
    st.just("*"),
    st.lists(st.integers(-3, 2 * N), max_size=6).map(lambda ids: "|" + "".join(f"{u}|" for u in ids)),
    st.lists(_digits, max_size=4).map(lambda parts: "|" + "".join(f"{x}|" for x in parts)),
    _digits.map(lambda x: f"|1|{x}|"),
    st.text(alphabet="|*0123456789a \"\\", max_size=40),
)

_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-(2 ** 200), 2 ** 200),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=300),
    st.sampled_from(["hetuav.world_state/3", "hetuav.world_state/4", "hetuav.uav_broadcast/2",
                     "hetuav.uav_broadcast/9", "*", RUN, "prelock", "discovery", "done"]),
)
junk = st.recursive(_scalars, lambda inner: st.one_of(st.lists(inner, max_size=6),
                                                      st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                    max_leaves=12)


@st.composite
def payloads(draw) -> bytes:
    """One payload that may or may not be valid."""
    how = draw(st.integers(0, 9))
    if how == 0:
        return draw(st.binary(max_size=300))
    obj = dict(draw(st.sampled_from(GOOD)))
    for _ in range(draw(st.integers(0 if how > 4 else 1, 3))):
        op = draw(st.integers(0, 4))
        key = draw(st.sampled_from(sorted(obj))) if obj else "schema"
        if op == 0:
            obj[key] = draw(junk)
        elif op == 1:
            obj.pop(key, None)
        elif op == 2:
            obj[draw(st.sampled_from(["zz", "Schema", key.upper(), "to"]))] = draw(junk)
        else:  # the addressing field, on either kind
            obj["to"] = draw(addresses)
    text = json.dumps(obj).encode()
    if how == 1 and text:
        return text[:draw(st.integers(0, len(text) - 1))]
    if how == 2 and text:
        data = bytearray(text)
        for _ in range(draw(st.integers(1, 5))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        return bytes(data)
    if how == 3:
        return text + b" " * (MAX_MESSAGE_BYTES - len(text) + draw(st.integers(-1, 1)))
    return text


@dataclass
class FuzzResult:
    cases: int = 0
    decodes: int = 0
    accepted: Counter = field(default_factory=Counter)
    refused: Counter = field(default_factory=Counter)
    unexpected: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {"cases": self.cases, "decodes": self.decodes, "accepted": dict(self.accepted),
                "refused": dict(sorted(self.refused.items())), "unexpected": self.unexpected[:20],
                "seconds": round(self.seconds, 3),
                "cases_per_s": round(self.cases / self.seconds, 1) if self.seconds else None}


def check_one(codec: Codec, data: bytes, result: FuzzResult) -> None:
    """Decode ``data`` with both decoders; record the outcome; an exception other than a
    refusal, or an accepted message of the wrong kind, is recorded as unexpected."""
    for decode, cls in ((codec.decode_broadcast, UavBroadcast), (codec.decode_world, WorldState)):
        result.decodes += 1
        try:
            msg = decode(data)
        except MessageRejected as e:
            if e.reason not in REJECT_REASONS:
                result.unexpected.append(f"unknown reason {e.reason!r}")
            result.refused[e.reason] += 1
        except Exception as e:  # noqa: BLE001 - the property under test
            result.unexpected.append(f"{cls.__name__}: {type(e).__name__}: {str(e)[:200]}")
        else:
            if not isinstance(msg, cls):
                result.unexpected.append(f"{cls.__name__} decoder returned {type(msg).__name__}")
            else:
                result.accepted[cls.__name__] += 1
                Codec.encode(msg)


def run_fuzz(cases: int, seed: int = 0) -> FuzzResult:
    """Run ``cases`` generated payloads through both decoders (deterministic for a seed)."""
    from hypothesis import seed as hseed

    codec = Codec(RUN, N, P, D, DIM)
    result = FuzzResult()

    @hseed(seed)
    @settings(max_examples=cases, deadline=None, database=None, derandomize=False,
              suppress_health_check=list(HealthCheck), phases=("generate",))
    @given(payloads())
    def one(data: bytes) -> None:
        result.cases += 1
        check_one(codec, data, result)

    start = time.perf_counter()
    one()
    result.seconds = time.perf_counter() - start
    return result
