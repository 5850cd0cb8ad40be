"""The planner spec (``planners/spec.py``): one syntax for a planner with options."""

from __future__ import annotations

import pytest

from hetuav_ros.core.errors import InputError
from hetuav_ros.planners.follow import PlanTeacher
from hetuav_ros.planners.spec import PlannerSpec, format_spec, parse_spec, planner_from_spec


@pytest.mark.parametrize("text, spec", [
    ("greedy", PlannerSpec("greedy")),
    ("ga:n_gen=10,pop_size=50", PlannerSpec("ga", {"n_gen": 10, "pop_size": 50})),
    ("online:ga:n_gen=10,pop_size=50", PlannerSpec("online", {}, PlannerSpec("ga", {"n_gen": 10, "pop_size": 50}))),
    ("online:cache=runs/plans:ga:n_gen=10",
     PlannerSpec("online", {"cache": "runs/plans"}, PlannerSpec("ga", {"n_gen": 10}))),
    ("x:weights=[1,2,1],seed=3", PlannerSpec("x", {"weights": [1, 2, 1], "seed": 3})),
    ('x:d={"a":[1,2],"b":"c,d"},e=true', PlannerSpec("x", {"d": {"a": [1, 2], "b": "c,d"}, "e": True})),
    ('x:s="a:b,c",t="10"', PlannerSpec("x", {"s": "a:b,c", "t": "10"})),
    ("policy:path=policies/x.npz,strategy=sample", PlannerSpec("policy", {"path": "policies/x.npz",
                                                                           "strategy": "sample"})),
    ("a:k=1:b:c:k=2.5", PlannerSpec("a", {"k": 1}, PlannerSpec("b", {}, PlannerSpec("c", {"k": 2.5})))),
])
def test_parse_and_round_trip(text, spec):
    assert parse_spec(text) == spec
    canonical = format_spec(spec)
    assert parse_spec(canonical) == spec and format_spec(parse_spec(canonical)) == canonical
    assert str(spec) == canonical


def test_canonical_text_sorts_keys_and_quotes_only_what_needs_it():
    assert format_spec("ga:pop_size=5,n_gen=3") == "ga:n_gen=3,pop_size=5"
    assert format_spec('p:s="plain",t="10",u="a b",w=[1, 2]') == 'p:s=plain,t="10",u="a b",w=[1,2]'
    assert parse_spec("online:cache=d:ga:n_gen=5").names == "online:ga"
    assert parse_spec("online:ga").with_innermost_options({"n_gen": 2}) == parse_spec("online:ga:n_gen=2")


@pytest.mark.parametrize("text, field, reason", [
    ("", "planner", "empty planner name"),
    (":ga", "planner", "empty planner name"),
    ("ga:", "planner", "empty planner name"),
    ("ga::n_gen=1", "planner", "empty planner name"),
    ("ga:=3", "planner", "needs a key"),
    ("ga:n_gen=1,=3", "planner", "needs a key"),
    ("ga:n_gen=1,n_gen=2", "n_gen", "given twice"),
    ("ga:n_gen=", "n_gen", "needs a value"),
    ("ga:n_gen=1,fast", "planner", "expected KEY=VALUE"),
    ("ga:weights=[1,2", "weights", "without its closing bracket"),
    ("ga:seed=3,weights=[1,[2,3]", "weights", "without its closing bracket"),
    ("ga:weights=1]", "weights", "does not close"),
    ('ga:name="abc', "name", "closing quote"),
    ("ga:w=[x]", "w", "not valid JSON"),
    ("ga:n-gen=1", "n-gen", "not an option key"),
    ("n_gen=3", "planner", "starts with options"),
    ("g[a]", "planner", "not a planner name"),
    ("online:ga:n_gen=10:cache=d", "planner", "two option lists after 'ga'"),
])
def test_bad_specs_fail_with_one_line_naming_the_key(text, field, reason):
    refused(parse_spec, text, field, reason)


def refused(build, text: str, field: str, reason: str) -> None:
    with pytest.raises(InputError) as e:
        build(text)
    assert e.value.field == field and reason in e.value.reason
    assert "\n" not in str(e.value) and str(e.value).startswith(f"{field} = ")


@pytest.mark.parametrize("text, field, reason", [
    ("greedy:no_such_key=1", "no_such_key", "unknown option of planner greedy; known: join_first"),
    ("nope", "planner", "unknown planner"),
    ("ga:n_gen=0", "n_gen", ""),
    ("online", "planner", "online wraps an offline planner"),
    ("online:greedy", "planner", "greedy is online"),
    ("online:depth=2:ga", "depth", "unknown option of the online wrapper"),
    ("greedy:ga", "planner", "greedy is no wrapper"),
])
def test_building_refuses_what_the_planner_does_not_take(text, field, reason):
    refused(planner_from_spec, text, field, reason)


def test_built_planners_get_their_options():
    g = planner_from_spec("greedy:join_first=false")
    assert g.name == "greedy" and g.join_first is False
    t = planner_from_spec("online:cache=runs/x:ga:n_gen=3,pop_size=8")
    assert isinstance(t, PlanTeacher) and t.cache_dir == "runs/x" and t.name == "online:ga"
    assert (t.planner.n_gen, t.planner.pop_size) == (3, 8)
    assert planner_from_spec(parse_spec("ga:n_gen=2")).n_gen == 2


def test_the_nodes_take_a_spec_as_their_planner_parameter():
    """``roles.UavRole`` / ``WorldRole`` (the ROS 2 and Zenoh nodes) read the ``planner``
    parameter as a planner spec; there is no separate options parameter."""
    from hetuav_ros.ros.roles import UAV_PARAMETERS, WORLD_PARAMETERS, UavRole, WorldRole
    from hetuav_ros.transport.base import InProcessBus

    assert "planner_options" not in UAV_PARAMETERS and "planner_options" not in WORLD_PARAMETERS
    bus = InProcessBus()
    mission = {"run_id": "spec", "scenario": "S1", "planner": "greedy:join_first=false"}
    uav = UavRole({**UAV_PARAMETERS, **mission, "uav": 0}, bus.transport("uav_0"))
    assert uav.agent.planner.name == "greedy" and uav.agent.planner.join_first is False
    world = WorldRole({**WORLD_PARAMETERS, **mission}, bus.transport("world"))
    assert world.agent.planner_info == {"name": "greedy", "kind": "online", "spec": "greedy:join_first=false",
                                        "settings": {"join_first": False}}
    for role, params in ((UavRole, UAV_PARAMETERS), (WorldRole, WORLD_PARAMETERS)):
        with pytest.raises(InputError) as e:
            role({**params, **mission, "uav": 0, "planner": "greedy:join_first=false,join_first=true"},
                 bus.transport("x"))
        assert e.value.field == "join_first"
    with pytest.raises(InputError) as e:
        UavRole({**UAV_PARAMETERS, **mission, "uav": 0, "planner": "greedy:nosuch=1"}, bus.transport("y"))
    assert e.value.field == "nosuch"
