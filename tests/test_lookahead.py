"""The look-ahead planner: its model of the world (``Simulator.from_view``), its search, its options."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hetuav_ros.core.config import SimConfig
from hetuav_ros.core.errors import InputError
from hetuav_ros.core.generator import generate_scenario
from hetuav_ros.core.model import Instance, Task, UavType
from hetuav_ros.core.simulator import Simulator
from hetuav_ros.core.validate import validate_schedule
from hetuav_ros.core.view import DONE, FLYING, OPEN
from hetuav_ros.planners import get_planner, run_episode
from hetuav_ros.planners.base import rules_for
from hetuav_ros.planners.lookahead import LookaheadPlanner
from hetuav_ros.planners.spec import planner_from_spec
from hetuav_ros.ros.in_process import run_mission


def line_of_three() -> Instance:
    """One UAV on a line, 1 time unit per 0.1 of distance, at 0 (x = 0.4); unit tasks at
    +1, -2 and +4.5 time units from it (one skill, duration 1).

    Nearest first goes 0 -> 1 -> -2 -> 4.5 -> 0: flights 1 + 3 + 6.5 + 4.5 = 15, makespan 18.
    Starting at -2 (0 -> -2 -> 1 -> 4.5 -> 0: 2 + 3 + 3.5 + 4.5 = 13) or at 4.5
    (4.5 + 3.5 + 3 + 2 = 13) gives 16, the optimum (every tour covers [-2, 4.5] twice)."""
    return Instance((UavType((1,), (0.4, 0.0), 0.1, 1),),
                    (Task((0.5, 0.0), (1,), 1.0), Task((0.2, 0.0), (1,), 1.0), Task((0.85, 0.0), (1,), 1.0)),
                    name="line")


def views_of(inst: Instance, planner: str = "greedy", seed: int = 0):
    """Every view of an episode of ``planner``, with the simulator that produced it."""
    sim = Simulator(inst, seed=seed)
    actor = get_planner(planner)
    actor.reset(inst, seed)
    while not sim.done:
        v = sim.view()
        yield sim, v
        sim.act(actor.decide(v))


def same_view(a, b) -> bool:
    for f in dataclasses.fields(a):
        if f.name == "instance":
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if x is None or y is None or dataclasses.is_dataclass(x):
            if (x is None) != (y is None) or (x is not None and not same_view(x, y)):
                return False
            continue
        if not np.allclose(np.asarray(x, dtype=float), np.asarray(y, dtype=float), atol=1e-9):
            return False
    return True


def without_planner(schedule) -> dict:
    d = schedule.to_dict()
    d.pop("planner")
    return d


# ---------------------------------------------------------------- the model
def test_the_model_of_a_view_shows_the_same_view():
    checked = 0
    for sim, v in views_of(generate_scenario("S2", 3)):
        assert same_view(Simulator.from_view(v).view(), v)
        checked += 1
    assert checked > 40


def test_a_play_out_on_the_model_equals_the_play_out_on_the_world():
    """Exact where the order of the UAVs that decide at the same instant is not a guess
    (the model lets them decide by id; the world in its seeded order)."""
    greedy = get_planner("greedy")

    def play(s):
        while not s.done:
            s.act(greedy.decide(s.view()))
        return s.end_time

    compared = 0
    for sim, v in views_of(generate_scenario("S1", 4)):
        if len(sim.pending) > 1:
            continue
        model = Simulator.from_view(v)
        for a in np.flatnonzero(v.mask):
            w, m = sim.fork(), model.fork()
            w.act(int(a))
            m.act(int(a))
            assert play(m) == pytest.approx(play(w), abs=1e-9)
            compared += 1
    assert compared > 30


def test_the_model_never_touches_the_world():
    sim = Simulator(generate_scenario("S1", 1), seed=0)
    before = sim.fork()
    LookaheadPlanner(budget=8, base="earliest").decide(sim.view())
    assert same_view(sim.view(), before.view()) and sim.decisions == before.decisions


# ---------------------------------------------------------------- the search
@pytest.mark.parametrize("base", ["greedy", "earliest"])
def test_search_finds_the_tour_nearest_first_misses(base):
    inst = line_of_three()
    plain = run_episode(inst, get_planner(base))
    assert plain.metrics["makespan"] == pytest.approx(18.0)
    searched = run_episode(inst, LookaheadPlanner(budget=3, base=base))
    assert searched.metrics["makespan"] == pytest.approx(16.0)
    assert validate_schedule(inst, searched) == []


def test_the_first_decision_is_not_the_nearest_task():
    inst = line_of_three()
    v = Simulator(inst, seed=0).view()
    assert get_planner("greedy").decide(v) == 1            # task 0, at distance 1
    # both far ends first give 16; -2 first finishes the other tasks earlier (3, 7, 11.5)
    assert LookaheadPlanner(budget=3, base="greedy").decide(v) == 2


@pytest.mark.parametrize("budget", [0, 1])
@pytest.mark.parametrize("base", ["greedy", "earliest"])
def test_budget_0_or_1_is_the_base_policy(budget, base):
    inst = generate_scenario("S2", 5)
    ref = run_episode(inst, get_planner(base), seed=2)
    got = run_episode(inst, LookaheadPlanner(budget=budget, base=base), seed=2)
    assert without_planner(got) == without_planner(ref)


def test_budget_1_with_the_policy_base_is_the_policy(policy_file):
    inst = generate_scenario("S1", 2)
    ref = run_episode(inst, get_planner("policy", path=str(policy_file)), seed=1)
    got = run_episode(inst, LookaheadPlanner(budget=1, base="policy", path=str(policy_file)), seed=1)
    assert without_planner(got) == without_planner(ref)


def test_budget_1_with_the_plan_base_follows_the_ga_plan_online():
    """base=plan, no search: the GA plan (the same one every UAV makes from the instance and
    the seed; of its 100 best, the one followed best online) followed under the online rules,
    the earliest-start rule where it has nothing legal."""
    from hetuav_ros.planners.follow import PlanTeacher
    from hetuav_ros.planners.ga import GaPlanner
    from hetuav_ros.planners.simple import EarliestStartPlanner

    inst = generate_scenario("S1", 4)
    ref = run_episode(inst, PlanTeacher(GaPlanner(n_gen=3, online_top=100), fallback=EarliestStartPlanner()), seed=3)
    got = run_episode(inst, LookaheadPlanner(budget=1, base="plan", plan_gens=3), seed=3)
    assert got.sim.pop("replan_on_events") is True and ref.sim.pop("replan_on_events") is False  # its rules
    assert without_planner(got) == without_planner(ref)  # no event, no re-plan point: the same episode
    raw = run_episode(inst, PlanTeacher(GaPlanner(n_gen=3), fallback=EarliestStartPlanner()), seed=3)
    top0 = run_episode(inst, LookaheadPlanner(budget=1, base="plan", plan_gens=3, plan_top=0, replan="never"), seed=3)
    assert without_planner(top0) == without_planner(raw)  # plan_top=0: the GA's best as it is
    other = run_episode(inst, LookaheadPlanner(budget=1, base="plan", plan_gens=3), seed=4)
    assert without_planner(other) != without_planner(ref)  # the seed is the GA's: another plan


def test_the_plan_base_searches_and_its_play_outs_follow_the_plan():
    """With budget the search changes decisions of the plan-following base and the schedule
    still validates; in-process (one planner object for the fleet) = one object per UAV."""
    inst = generate_scenario("S1", 6)
    follow = run_episode(inst, LookaheadPlanner(budget=1, base="plan", plan_gens=3), seed=0)
    searched = run_episode(inst, LookaheadPlanner(budget=8, base="plan", plan_gens=3), seed=0)
    assert validate_schedule(inst, searched) == []
    assert without_planner(searched) != without_planner(follow)
    sim, planners = Simulator(inst, seed=0), {}
    while not sim.done:
        v = sim.view()
        if v.uav not in planners:
            planners[v.uav] = LookaheadPlanner(budget=8, base="plan", plan_gens=3)
            planners[v.uav].reset(inst, 0)
        sim.act(planners[v.uav].decide(v))
    assert sim.end_time == pytest.approx(searched.metrics["makespan"])


def test_never_worse_than_its_base_here_and_better_somewhere():
    diffs = []
    for seed in range(3):
        inst = generate_scenario("S1", 40 + seed)
        base = run_episode(inst, get_planner("earliest")).metrics["makespan"]
        got = run_episode(inst, LookaheadPlanner(budget=16, base="earliest")).metrics["makespan"]
        diffs.append(got - base)
    assert max(diffs) <= 1e-9 and min(diffs) < -0.5


@pytest.mark.parametrize("prior", ["base", "uniform"])
def test_seeds_reproduce(prior):
    inst = generate_scenario("S1", 6)
    a = run_episode(inst, LookaheadPlanner(budget=3, prior=prior, seed=4, plan_gens=2), seed=3)
    b = run_episode(inst, LookaheadPlanner(budget=3, prior=prior, seed=4, plan_gens=2), seed=3)
    assert without_planner(a) == without_planner(b)


def test_the_policy_prior_and_base_run(policy_file):
    inst = generate_scenario("S1", 7)
    s = run_episode(inst, LookaheadPlanner(budget=3, base="policy", prior="policy", path=str(policy_file)))
    assert s.metrics["success_rate"] == 1.0 and validate_schedule(inst, s) == []


def test_a_stale_or_partial_view_still_gets_a_legal_decision():
    rng = np.random.default_rng(0)
    planner = LookaheadPlanner(budget=4, plan_gens=2)
    decided = 0
    for sim, v in views_of(generate_scenario("S2", 8)):
        if decided >= 25:
            break
        stale = dataclasses.replace(
            v, uav_deadline=None,                                   # countdowns not heard
            uav_pos=v.uav_pos + rng.normal(0, 0.3, v.uav_pos.shape),  # old positions
            uav_rem_flight=np.where(v.uav_state == FLYING, v.uav_rem_flight * 2, 0.0))
        # a peer still shown on its way to a task that is done, another to an open one it left
        others = [w for w in range(v.instance.n) if w != v.uav]
        stale.uav_target = v.uav_target.copy()
        done = np.flatnonzero(v.task_status == DONE)
        if done.size:
            stale.uav_target[others[0]] = int(done[0])
        opened = np.flatnonzero(v.task_status == OPEN)
        if opened.size:
            stale.uav_target[others[1]] = int(opened[0])
        a = planner.decide(stale)
        assert stale.mask[a], (a, np.flatnonzero(stale.mask))
        decided += 1
    assert decided == 25


# ---------------------------------------------------------------- decentralised, per-UAV state
@pytest.mark.parametrize("spec", ["lookahead:budget=4,base=earliest",
                                  "lookahead:budget=3,base=earliest,prior=uniform,seed=2",
                                  "lookahead:budget=3,base=plan,plan_gens=2"])
def test_a_lockstep_swarm_decides_as_run_episode(spec):
    """One planner object per UAV agent, each deciding from its belief (broadcasts heard),
    gives exactly the schedule of one object deciding for the fleet from the simulator."""
    inst = generate_scenario("S1", 3)
    ref = run_episode(inst, planner_from_spec(spec), seed=3)
    res = run_mission(inst, planner=spec, seed=3)
    assert res.outcome == "success"
    assert without_planner(res.schedule) == without_planner(ref)


def test_a_lockstep_swarm_with_the_policy_base_decides_as_run_episode(policy_file):
    inst = generate_scenario("S1", 9)
    spec = f"lookahead:budget=2,base=policy,prior=policy,path={policy_file}"
    ref = run_episode(inst, planner_from_spec(spec), seed=0)
    res = run_mission(inst, planner=spec, seed=0)
    assert res.outcome == "success"
    assert without_planner(res.schedule) == without_planner(ref)


# ---------------------------------------------------------------- options
@pytest.mark.parametrize("spec,key", [
    ("lookahead:budget=-1", "budget"), ("lookahead:budget=2.5", "budget"), ("lookahead:budget=true", "budget"),
    ("lookahead:base=ga", "base"), ("lookahead:prior=best", "prior"), ("lookahead:seed=x", "seed"),
    ("lookahead:time_limit=0", "time_limit"), ("lookahead:depth=3", "depth"),
    ("lookahead:base=plan,plan_gens=0", "plan_gens"), ("lookahead:plan_gens=1.5", "plan_gens"),
    ("lookahead:replan=always", "replan"), ("lookahead:replan_gens=0", "replan_gens"),
    ("lookahead:plan_top=-1", "plan_top"), ("lookahead:plan_top=x", "plan_top"),
    ("lookahead:replan_top=-2", "replan_top"), ("lookahead:replan_top=1.5", "replan_top"),
    ("lookahead:rules=offline", "rules"), ("lookahead:rules=plan,base=earliest", "rules"),
    ("lookahead:rules=plan,replan=never", "rules"),
])
def test_bad_options_fail_in_one_line_naming_the_option(spec, key):
    with pytest.raises(InputError) as e:
        planner_from_spec(spec)
    assert key in str(e.value) and "\n" not in str(e.value)


def test_settings_name_what_was_searched():
    s = LookaheadPlanner(budget=4, base="earliest", prior="uniform", seed=3).settings()
    assert s == {"budget": 4, "base": "earliest", "prior": "uniform", "seed": 3}
    d = LookaheadPlanner().settings()
    assert d.pop("path").endswith("hetuav_policy.npz")
    assert d == {"budget": 8, "base": "plan", "prior": "policy", "plan_gens": 50, "plan_top": 100,
                 "replan": "events", "replan_gens": 10, "replan_top": 0}
    p = LookaheadPlanner(base="plan", plan_gens=7, prior="base").settings()
    assert p == {"budget": 8, "base": "plan", "prior": "base", "plan_gens": 7, "plan_top": 100,
                 "replan": "events", "replan_gens": 10, "replan_top": 0}
    q = LookaheadPlanner(replan="never").settings()
    assert q["replan"] == "never" and "replan_gens" not in q and "replan_top" not in q


def test_a_decision_with_one_legal_action_plays_nothing_out():
    inst = line_of_three()
    planner = LookaheadPlanner(budget=16, base="earliest")
    s = run_episode(inst, planner)
    assert s.metrics["makespan"] == pytest.approx(16.0)
    # 4 decisions: 3 legal, 2 legal, then 1 and the way home (1 each): 3 + 2 play-outs
    assert s.outcome["decisions"] == 4 and planner.playouts == 5


@pytest.mark.parametrize("scenario,seed,prior", [("S1", 3, "policy"), ("S2", 11, "policy"), ("S1", 5, "base")])
def test_the_labelling_hook_leaves_every_decision_unchanged(scenario, seed, prior):
    """observer + exact_costs (the expert labeller's settings) give the same schedule, and
    each record's action is the search's argmin of (cost, finish, search order)."""
    inst = generate_scenario(scenario, seed)
    plain = run_episode(inst, LookaheadPlanner(base="earliest", prior=prior), seed=seed)
    hooked = LookaheadPlanner(base="earliest", prior=prior)
    records = []
    hooked.observer = records.append
    hooked.exact_costs = True
    labelled = run_episode(inst, hooked, seed=seed)
    assert without_planner(labelled) == without_planner(plain)
    assert len(records) == labelled.outcome["decisions"]
    searched = [r for r in records if r.candidates]
    assert searched and any(len(set(r.costs)) > 1 for r in searched)
    for r in records:
        assert r.legal[r.action]
        if not r.candidates:
            continue
        assert r.candidates[0] == r.base_action and all(np.isfinite(r.costs))
        best = min(range(len(r.candidates)), key=lambda i: (r.costs[i], r.finishes[i], i))
        assert r.candidates[best] == r.action
    # the pruned search reports inf for the play-outs it cut, and still the same decisions
    pruned = LookaheadPlanner(base="earliest", prior=prior)
    cut = []
    pruned.observer = cut.append
    assert without_planner(run_episode(inst, pruned, seed=seed)) == without_planner(plain)
    assert [r.action for r in cut] == [r.action for r in records]
    assert any(not np.isfinite(c) for r in cut for c in r.costs)


# ---------------------------------------------------------------- base=plan after events
def _run_with(planner_for, inst, seed=0, failures=None):
    """An episode of the simulator with ``planner_for(u)`` deciding for UAV u."""
    sim = Simulator(inst, seed=seed, failures=failures)
    while not sim.done:
        v = sim.view()
        sim.act(planner_for(v.uav).decide(v))
    return sim


def test_after_a_failure_each_uav_replans_the_residual_mission_itself():
    """base=plan, replan=events: the first decision of a UAV after UAV 0 failed re-plans the
    mission that is left (UAV 0 out, only the open tasks); replan=never keeps the common plan."""
    inst = generate_scenario("S1", 4)
    planner = LookaheadPlanner(budget=1, base="plan", plan_gens=3, replan_gens=2)
    planner.reset(inst, 0)
    sim = _run_with(lambda u: planner, inst, failures={0: 2.0})
    assert sim.schedule().metrics["success_rate"] == 1.0
    common = planner.common_plan()
    replanned = {u: f.plan for u, (events, f) in planner.own.items() if events[0] == (0,)}
    assert replanned and 0 not in replanned
    for plan in replanned.values():
        assert plan is not common and plan.sequences[0] == []  # the failed UAV has no task in it
    assert any(common.sequences[0])  # it had some in the common plan
    never = LookaheadPlanner(budget=1, base="plan", plan_gens=3, replan="never")
    never.reset(inst, 0)
    sim2 = _run_with(lambda u: never, inst, failures={0: 2.0})
    assert all(f is never.follower for _, f in never.own.values())  # the first plan, kept
    assert validate_schedule(inst, sim.schedule()) == [] and validate_schedule(inst, sim2.schedule()) == []


def test_with_plan_rules_every_uav_replans_from_the_residual_mission_of_the_re_plan_point():
    """rules=plan: after a failure every UAV, also one that was executing at the re-plan point
    and decides only when its task ends, plans from the same residual mission
    (``UavView.replan_start``: the state of the first decision after the re-plan point), so
    they all hold one plan. The views carry it whatever the rules."""
    from hetuav_ros.core.view import EXECUTING, residual_start

    inst = generate_scenario("S2", 1)
    planner = LookaheadPlanner(budget=1, base="plan", plan_gens=2, replan_gens=2, rules="plan")
    planner.reset(inst, 0)
    sim = Simulator(inst, seed=0, failures={0: 6.0}, config=rules_for(planner, SimConfig()))
    first_after, executing_then = None, set()
    while not sim.done:
        v = sim.view()
        if sim.replan_points == 0:
            assert v.replan_start is None
        elif first_after is None:  # the first decision after the re-plan point
            first_after = residual_start(v)
            executing_then = {int(u) for u in np.flatnonzero(v.uav_state == EXECUTING)}
        if first_after is not None:
            assert same_view(v.replan_start, first_after)  # every later view carries it
        sim.act(planner.decide(v))
    assert sim.replan_points == 1 and executing_then
    after = {u: f.plan for u, (events, f) in planner.own.items() if events[0] == (0,)}
    assert executing_then & set(after)  # UAVs that were executing at the failure re-planned later
    assert len({tuple(map(tuple, plan.sequences)) for plan in after.values()}) == 1  # one plan for all
    assert validate_schedule(inst, sim.schedule()) == []


def test_rules_plan_runs_the_mission_in_plan_mode():
    """``rules=plan``: the world and the model in plan mode (``rules_for``); a UAV the plan
    leaves idle may go home while a task it could help is open."""
    inst = generate_scenario("S1", 4)
    planner = planner_from_spec("lookahead:budget=2,plan_gens=2,replan_gens=2,rules=plan")
    assert rules_for(planner, SimConfig()).plan_mode and planner.config.plan_mode
    assert not rules_for(planner_from_spec("lookahead"), SimConfig()).plan_mode
    from hetuav_ros.core.config import Perturbation

    s = run_episode(inst, planner, seed=1, perturbation=Perturbation(failure_prob=0.5, dynamic_rate=0.3))
    assert s.sim["plan_mode"] is True and s.sim["replan_on_events"] is True
    assert planner.settings()["rules"] == "plan"
    assert validate_schedule(inst, s) == []


def test_a_task_hidden_at_the_start_is_in_no_plan_until_it_appears():
    """Dynamic tasks: the plan of the first decisions covers the tasks visible then (no UAV
    knows the others); a UAV's first decision after they appeared plans them too."""
    from hetuav_ros.core.config import Perturbation
    from hetuav_ros.core.view import HIDDEN

    inst = generate_scenario("S1", 5)
    pert = Perturbation(dynamic_rate=0.5)
    planner = LookaheadPlanner(budget=1, base="plan", plan_gens=3, replan_gens=2)
    planner.reset(inst, 1)
    sim = Simulator(inst, seed=1, perturbation=pert)
    first = sim.view()
    hidden = set(np.flatnonzero(first.task_status == HIDDEN).tolist())
    assert hidden
    sim.act(planner.decide(first))
    planned = {j for seq in planner.own[first.uav][1].plan.sequences for j in seq}
    assert planned and not planned & hidden
    never = LookaheadPlanner(budget=1, base="plan", plan_gens=3, replan="never")
    never.reset(inst, 1)
    never.decide(first)
    assert never.own[first.uav][1].plan.sequences == planner.own[first.uav][1].plan.sequences  # the same first plan
    while not sim.done:
        v = sim.view()
        sim.act(planner.decide(v))
    assert sim.schedule().metrics["success_rate"] == 1.0
    late = [f for events, f in planner.own.values() if not events[1]]  # planned after every task appeared
    assert late
    # the view looks nominal again then, but the common plan (the whole mission from t = 0) is
    # not the residual mission's: every UAV plans what is left instead
    assert all(f is not planner.follower and f.plan is not planner.common_plan() for f in late)
    late = [f.plan for f in late]
    # a plan made once every task had appeared holds some of the tasks hidden at the start
    assert any(hidden & {j for seq in plan.sequences for j in seq} for plan in late)


def test_replanning_in_process_equals_one_planner_per_uav():
    """The plans one object keeps for the fleet (by residual state) are the plans each UAV's
    own object makes: the same episode, failures included."""
    inst = generate_scenario("S1", 4)
    shared = LookaheadPlanner(budget=3, base="plan", plan_gens=2, replan_gens=2)
    shared.reset(inst, 0)
    a = _run_with(lambda u: shared, inst, failures={0: 2.0, 3: 4.0})
    own = {}

    def mine(u):
        if u not in own:
            own[u] = LookaheadPlanner(budget=3, base="plan", plan_gens=2, replan_gens=2)
            own[u].reset(inst, 0)
        return own[u]

    b = _run_with(mine, inst, failures={0: 2.0, 3: 4.0})
    assert without_planner(a.schedule()) == without_planner(b.schedule())


@pytest.mark.parametrize("spec,seed", [("lookahead:budget=2,plan_gens=2,replan_gens=2", 1),
                                       ("lookahead:budget=2,plan_gens=2,replan_gens=2,rules=plan", 1),
                                       ("lookahead:budget=1,plan_gens=2,replan_gens=2,plan_top=0,rules=plan", 0)])
def test_a_lockstep_swarm_with_failures_and_new_tasks_replans_as_run_episode(spec, seed):
    """Re-plan points and re-plans under failures and appearing tasks: one agent per UAV,
    each on its belief (a re-plan point releases the pre-locks made before it; the first
    world state after it, sent to every UAV, is the residual mission they all plan from),
    gives exactly run_episode's schedule, which validates; in plan mode too."""
    from hetuav_ros.core.config import Perturbation

    inst = generate_scenario("S1", 4)  # (the third: a UAV executing at a re-plan point plans later, from replan_start)
    pert = Perturbation(failure_prob=0.5, dynamic_rate=0.3)
    ref = run_episode(inst, planner_from_spec(spec), seed=seed, perturbation=pert)
    assert ref.sim["replan_on_events"] is True  # the planner's rules (planners.base.rules_for)
    kinds = {e.kind for e in ref.events}
    assert {"failure", "appear"} <= kinds
    assert validate_schedule(inst, ref) == []
    # states addressed only to the UAVs they concern (no periodic state for all), so a UAV
    # that was executing at a re-plan point has the state after it only because it is sent to all
    res = run_mission(inst, planner=spec, seed=seed, perturbation=pert, address_all_every=1e9)
    assert without_planner(res.schedule) == without_planner(ref)
    assert res.world.stats.cct_mismatch == 0 and res.world.stats.rejected_decisions == 0
    if "rules=plan" in spec:  # plan mode needs re-plan points (only they wake idle UAVs there)
        with pytest.raises(InputError):
            planner_from_spec(spec + ",replan=never")
        return
    never = run_episode(inst, planner_from_spec(spec + ",replan=never"), seed=seed, perturbation=pert)
    assert never.sim["replan_on_events"] is False and validate_schedule(inst, never) == []
