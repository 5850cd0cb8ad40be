"""The message codec (hetuav_ros/ros/messages.py) and its JSON Schemas (msg_schemas/)."""

from __future__ import annotations

import json
import random
from pathlib import Path

import jsonschema
import msgspec
import pytest

from hetuav_ros.ros.messages import (BROADCAST_SCHEMA, MAX_MESSAGE_BYTES, REJECT_REASONS, WORLD_SCHEMA, Codec, Decider, MessageRejected,
                                      FleetStatus, MessageStats, Rejection, TaskRequest, TaskState,
                                      UavBroadcast, WorldState)

SCHEMAS = Path(__file__).resolve().parents[1] / "msg_schemas"
N, P, D, DIM = 4, 5, 3, 2
codec = Codec("run-1", N, P, D, DIM)


def prelock(**kw) -> UavBroadcast:
    fields = dict(run="run-1", uav=1, seq=7, kind="prelock", t=2.5, target=3, remaining=[0, 1, 0], deadline=4.0,
                  task_runs=0, ticket=2, free_wall=1.7e9)
    fields.update(kw)
    return UavBroadcast(**fields)


def world(**kw) -> WorldState:
    fields = dict(run="run-1", seq=3, phase="running", t=1.25, digest="abc",
                  uav_pos=[[0.1, 0.2]] * N, uav_state=[0, 1, 2, 3], uav_rem_exec=[0.0, 0, 1.5, 0],
                  uav_rem_flight=[0.3, 0, 0, 0], uav_waiting=[0, 0.2, 0, 0], task_status=[1, 1, 2, 3, 0],
                  task_rem_exec=[0, 0, 1.5, 0, 0], task_runs=[0, 0, 1, 1, 0], t_hist=1.0,
                  deciders=[Decider(uav=3, ticket=1)], applied=[0, 7, 2, 0], rejected=[Rejection(0, 1, "x")])
    fields.update(kw)
    return WorldState(**fields)


def schema(name: str) -> dict:
    return json.loads((SCHEMAS / f"{name}.schema.json").read_text())


def _strip(x):
    """A schema without its prose (descriptions, titles, ids), to compare structure."""
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if k not in ("description", "title", "$id", "$schema")}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


@pytest.mark.parametrize("cls,name", [(UavBroadcast, "uav_broadcast"), (WorldState, "world_state"),
                                      (TaskRequest, "task_request"), (TaskState, "task_state"),
                                      (FleetStatus, "fleet")])
def test_schema_files_match_the_codec(cls, name):
    generated = msgspec.json.schema(cls)
    root = generated["$defs"].pop(cls.__name__)
    if generated["$defs"]:
        root["$defs"] = generated["$defs"]
    assert _strip(schema(name)) == _strip(root), f"msg_schemas/{name}.schema.json is out of date with messages.py"
    assert schema(name)["$id"] == cls.__struct_config__.tag
    readme = (SCHEMAS / "README.md").read_text()
    assert f"{name}.schema.json" in readme


def test_round_trip_and_schema_validation():
    for msg, name, decode in ((prelock(), "uav_broadcast", codec.decode_broadcast),
                              (world(), "world_state", codec.decode_world)):
        data = codec.encode(msg)
        jsonschema.validate(json.loads(data), schema(name))
        assert decode(data) == msg
        assert decode(data.decode()) == msg  # str works as well as bytes


def reason(fn, data) -> str:
    with pytest.raises(MessageRejected) as e:
        fn(data)
    return e.value.reason


def test_each_refusal_names_its_reason():
    enc = codec.encode
    b = codec.decode_broadcast
    assert reason(b, b"{not json") == "malformed"
    assert reason(b, b"\xff\xfe\x00") == "malformed"
    other_version = {**json.loads(enc(prelock())), "schema": "hetuav.uav_broadcast/3"}
    assert reason(b, json.dumps(other_version)) == "unknown_version"
    assert reason(b, json.dumps({**json.loads(enc(prelock())), "extra": 1})) == "malformed"
    assert reason(b, json.dumps({**json.loads(enc(prelock())), "seq": "7"})) == "malformed"
    assert reason(b, b" " * (1 << 21)) == "too_large"
    assert reason(b, enc(prelock(run="other"))) == "foreign_run"
    assert reason(b, enc(prelock(uav=N))) == "unknown_uav"
    assert reason(b, enc(prelock(target=P))) == "out_of_range"
    assert reason(b, enc(prelock(remaining=[0, 1]))) == "out_of_range"
    assert reason(b, enc(prelock(deadline=1.0))) == "out_of_range"  # before t
    assert reason(b, enc(prelock(t=-1.0))) == "out_of_range"
    assert reason(b, enc(prelock(kind="base"))) == "out_of_range"  # a base decision has no target
    assert reason(b, enc(prelock(ticket=0))) == "out_of_range"
    assert reason(b, json.dumps({**json.loads(enc(prelock())), "t": 1e400})) == "malformed"
    w = codec.decode_world
    assert reason(w, enc(world(uav_state=[0, 1, 2]))) == "out_of_range"
    assert reason(w, enc(world(uav_pos=[[0.1, 0.2, 0.3]] * N))) == "out_of_range"
    assert reason(w, enc(world(uav_rem_exec=[0, 0, -1.0, 0]))) == "out_of_range"
    assert reason(w, enc(world(deciders=[Decider(uav=9, ticket=1)]))) == "unknown_uav"
    assert reason(w, enc(world(run="x"))) == "foreign_run"
    assert reason(w, enc(prelock())) == "unknown_version"  # a broadcast is not a world state
    assert set(REJECT_REASONS) >= {"malformed", "unknown_version", "out_of_range", "foreign_run", "unknown_uav",
                                   "duplicate", "reordered"}


def test_world_states_are_addressed_and_the_filter_reads_the_address():
    import re

    from hetuav_ros.ros.messages import ADDRESS_ALL, address, addressees

    enc, w = codec.encode, codec.decode_world
    assert address(None) == ADDRESS_ALL and address([3, 1, 3]) == "|1|3|" and address([]) == "|"
    assert addressees("|1|3|", N) == [1, 3] and addressees("*", N) == list(range(N)) and addressees("|", N) == []
    assert reason(w, enc(world(to=f"|1|{N}|"))) == "unknown_uav"
    for bad in ("3", "|a|", "1|", "", "|1||"):
        assert reason(w, enc(world(to=bad))) == "malformed", bad
    assert w(enc(world(to="|0|2|"))).to == "|0|2|"
    # the filter: the whole encoded text matches iff the state names that UAV or everyone
    want = {"*": {0, 1, 2, 3}, "|1|3|": {1, 3}, "|3|": {3}, "|": set(), "|13|": set()}
    for to, members in want.items():
        data = enc(world(to=to))
        got = {u for u in range(N) if re.fullmatch(codec.world_filter(u).encode(), data, re.DOTALL)}
        assert got == members, to
    assert not re.fullmatch(codec.world_filter(1).encode(), enc(prelock()), re.DOTALL)
    assert "'" not in codec.world_filter(12)   # it travels quoted in a DDS filter parameter


def _mutations(rng: random.Random, good: list[bytes]) -> bytes:
    """One message that may or may not be valid: a mutation of a good one, or noise."""
    base = rng.choice(good)
    kind = rng.randrange(8)
    if kind == 0:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
    if kind == 1:
        cut = rng.randrange(len(base))
        return base[:cut]
    if kind == 2:
        data = bytearray(base)
        for _ in range(rng.randrange(1, 6)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        return bytes(data)
    obj = json.loads(base)
    key = rng.choice(list(obj))
    junk = [None, -1, 0, 1, 2**63, -2**70, 1e308, -1e-300, "", "x" * 300, [], {}, [1, "a"], True, 3.5,
            [[0.1]], [[1e300, -1e300]] * 3, "hetuav.world_state/1", "hetuav.uav_broadcast/9", "*", "|1|"]
    if kind in (3, 4, 5):
        obj[key] = rng.choice(junk)
    elif kind == 6:
        del obj[key]
    else:
        obj[rng.choice(["zz", "Schema", key.upper()])] = rng.choice(junk)
    return json.dumps(obj).encode()


def test_fuzz_3000_messages_never_raise_anything_but_a_refusal():
    rng = random.Random(1234)
    good = [codec.encode(prelock()), codec.encode(prelock(kind="hello", target=-1, remaining=[], deadline=None,
                                                          ticket=0, peers=[0, 2])),
            codec.encode(world()), codec.encode(world(phase="discovery"))]
    stats = MessageStats(__import__("logging").getLogger("test.fuzz"))
    accepted = 0
    for _ in range(3000):
        data = _mutations(rng, good)
        for decode in (codec.decode_broadcast, codec.decode_world):
            try:
                msg = decode(data)
            except MessageRejected as e:
                assert e.reason in REJECT_REASONS
                stats.reject(e, "fuzz")
            else:
                accepted += 1
                assert isinstance(msg, (UavBroadcast, WorldState))
                # what was accepted re-encodes and passes its schema
                jsonschema.validate(json.loads(codec.encode(msg)),
                                    schema("uav_broadcast" if isinstance(msg, UavBroadcast) else "world_state"))
    assert sum(stats.rejected.values()) > 4000
    assert len(stats.rejected) >= 4  # several kinds of refusal were exercised
    assert accepted < 3000


def test_a_to_holding_a_digit_run_past_ints_conversion_limit_is_refused():
    # int() refuses more than 4300 digits with ValueError: the codec must refuse it itself
    for digits in (7, 4301, 6000):
        assert reason(codec.decode_world, codec.encode(world(to=f"|1|{'7' * digits}|"))) == "unknown_uav", digits
    assert reason(codec.decode_world, codec.encode(world(to="|0000001|"))) == "unknown_uav"  # 7 digits: no id
    assert codec.decode_world(codec.encode(world(to="|000001|"))).to == "|000001|"


def test_hypothesis_fuzz_of_both_kinds_and_the_address_only_refuses():
    """A few hundred generated payloads (hetuav_ros.bench.fuzz; scripts/fuzz_codec.py runs 10 000+)."""
    from hetuav_ros.bench.fuzz import run_fuzz

    res = run_fuzz(400, seed=1)
    assert res.unexpected == []
    assert res.cases == 400 and sum(res.refused.values()) + sum(res.accepted.values()) == 800
    assert {"malformed", "unknown_version", "too_large", "unknown_uav"} <= set(res.refused)
    assert res.accepted["UavBroadcast"] and res.accepted["WorldState"]


# ------------------------------------------------------------------ run-time tasks
def world_with_tasks(added):
    from hetuav_ros.ros.messages import TaskDef
    p = P + len(added)
    return WorldState(run="run-1", seq=3, phase="running", t=1.0, digest="x", uav_pos=[[0.0, 0.0]] * N,
                      uav_state=[3] * N, uav_rem_exec=[0.0] * N, uav_rem_flight=[0.0] * N, uav_waiting=[0.0] * N,
                      task_status=[1] * p, task_rem_exec=[0.0] * p, task_runs=[0] * p, applied=[0] * N,
                      tasks_added=[TaskDef(task=P + k, position=pos, requirement=req, duration=dur)
                                   for k, (pos, req, dur) in enumerate(added)])


def test_world_states_carry_the_requested_tasks():
    ok = world_with_tasks([([0.5, 0.5], [1, 0, 0], 1.0), ([0.1, 0.2], [0, 1, 1], 2.0)])
    msg = codec.decode_world(Codec.encode(ok))
    assert [t.task for t in msg.tasks_added] == [P, P + 1] and len(msg.task_status) == P + 2
    jsonschema.validate(json.loads(Codec.encode(ok)), schema("world_state"))
    for added, why in (([([0.5, 1.5], [1, 0, 0], 1.0)], "position"), ([([0.5, 0.5], [0, 0, 0], 1.0)], "requirement"),
                       ([([0.5, 0.5], [1, 0], 1.0)], "requirement"), ([([0.5, 0.5], [1, 0, 0], -1.0)], "duration")):
        with pytest.raises(MessageRejected, match=why):
            codec.decode_world(Codec.encode(world_with_tasks(added)))
    bad = json.loads(Codec.encode(ok))
    bad["tasks_added"][1]["task"] = P + 5
    with pytest.raises(MessageRejected, match="expected 6"):
        codec.decode_world(json.dumps(bad))
    short = json.loads(Codec.encode(ok))
    short["task_status"] = short["task_status"][:P]
    with pytest.raises(MessageRejected, match="task_status has 5 entries, expected 7"):
        codec.decode_world(json.dumps(short))


def test_task_requests_are_checked_against_the_mission():
    def req(**kw):
        return Codec.encode(TaskRequest(**{"run": "run-1", "request": "r", "op": "add", "position": [0.5, 0.5],
                                            "requirement": [1, 0, 1], "duration": 1.0, **kw}))
    assert codec.decode_request(req()).requirement == [1, 0, 1]
    assert codec.decode_request(req(op="cancel", position=[], requirement=[], duration=0.0, task=3)).task == 3
    cases = [(req(run="other"), "foreign_run"), (req(position=[0.5]), "out_of_range"),
             (req(position=[0.5, float("nan")]), "malformed"), (req(requirement=[0, 0, 0]), "out_of_range"),
             (req(requirement=[1, 1]), "out_of_range"), (req(duration=0.0), "out_of_range"),
             (req(task=2), "out_of_range"), (req(op="cancel", task=-1, position=[], requirement=[], duration=0.0),
                                             "out_of_range"),
             (req(op="cancel", task=1), "out_of_range"), (b'{"schema": "hetuav.task_request/1"}', "malformed"),
             (b'{"schema": "hetuav.task_request/2", "run": "run-1"}', "unknown_version"),
             (b"x" * (MAX_MESSAGE_BYTES + 1), "too_large")]
    for data, reason in cases:
        with pytest.raises(MessageRejected) as e:
            codec.decode_request(data)
        assert e.value.reason == reason, (data[:80], e.value)


def test_a_uav_codec_accepts_prelocks_of_tasks_it_has_not_heard_of_yet():
    ahead = Codec("run-1", N, P, D, DIM, tasks_ahead=8)
    pre = UavBroadcast(run="run-1", uav=1, seq=1, kind="prelock", target=P + 2, remaining=[0, 0, 0], ticket=1)
    assert ahead.decode_broadcast(Codec.encode(pre)).target == P + 2
    with pytest.raises(MessageRejected, match="out_of_range"):
        codec.decode_broadcast(Codec.encode(pre))
