"""The rules of the coalition protocol (``core.rules``): each function on hand-made cases whose
answers were worked out by hand, and the simulator and a UAV's belief side by side.

Speeds are 0.2 in the hand-made instances, so a flight of distance x takes 5x time units.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hetuav_ros.core import rules
from hetuav_ros.core.config import Perturbation, SimConfig
from hetuav_ros.core.generator import generate
from hetuav_ros.core.model import Instance, Task, UavType
from hetuav_ros.core.rules import COMMITTED, EXPIRED, TICKING, VOID
from hetuav_ros.core.simulator import Simulator
from hetuav_ros.core.view import (AT_BASE, DONE, EXECUTING, FAILED, FLYING, HIDDEN, NO_TARGET, OPEN, RUNNING,
                                  TASK_FAILED, WAITING, UavView)
from hetuav_ros.ros.in_process import run_mission

A, B = (1, 0), (0, 1)


def inst(types, tasks) -> Instance:
    return Instance(uav_types=tuple(UavType(*t) for t in types), tasks=tuple(Task(*t) for t in tasks))


# two UAVs (skill A at (0, 0), skill B at (1, 0)); task 0 at (0.5, 0) needs A and B, task 1 at (0, 0.6) needs A
I2 = inst([(A, (0.0, 0.0)), (B, (1.0, 0.0))], [((0.5, 0.0), (1, 1), 2.0), ((0.0, 0.6), (1, 0), 1.0)])


# ---------------------------------------------------------------- pre-locks and targets
@pytest.mark.parametrize("stamp, status, starts, failed, live", [
    (0, OPEN, 0, False, True),          # made now, nothing happened since
    (2, OPEN, 2, False, True),          # made after two starts (interruptions), still the same count
    (0, OPEN, 1, False, False),         # the task started (and was interrupted) since: consumed
    (0, RUNNING, 1, False, False),      # the task runs: consumed
    (0, DONE, 1, False, False),
    (0, TASK_FAILED, 0, False, False),  # failed as uncoverable: released
    (0, HIDDEN, 0, False, False),
    (0, OPEN, 0, True, False),          # its UAV failed
])
def test_prelock_live(stamp, status, starts, failed, live):
    assert rules.prelock_live(stamp, status, starts, failed) is live


def test_target():
    status = np.array([OPEN, RUNNING, DONE, OPEN])
    starts = np.array([0, 3, 1, 1])
    # a live pre-lock: its task, whatever the UAV is doing meanwhile
    assert rules.target(0, 0, status, starts, FLYING) == 0
    assert rules.target(0, 0, status, starts, WAITING) == 0
    # task 1 runs its 3rd start: the UAV that pre-locked it at count 2 and executes it joined it
    assert rules.target(1, 2, status, starts, EXECUTING) == 1
    assert rules.target(1, 2, status, starts, FLYING) == NO_TARGET   # not needed: released
    assert rules.target(1, 1, status, starts, EXECUTING) == NO_TARGET  # an older start, not this one
    assert rules.target(2, 0, status, starts, EXECUTING) == NO_TARGET  # done: free at the task
    assert rules.target(3, 0, status, starts, EXECUTING) == NO_TARGET  # interrupted since
    assert rules.target(0, 0, status, starts, FAILED) == NO_TARGET
    assert rules.target(NO_TARGET, 0, status, starts, AT_BASE) == NO_TARGET  # base or rollback


def test_remaining_requirement_after_prelocks():
    # UAV 0 (A) and UAV 1 (B) both pre-locked task 0 (needs A, B); task 1 (needs A) untouched
    supply = rules.prelock_supply(I2, [0, 0])
    assert supply.tolist() == [[1, 1], [0, 0]]
    rem = rules.remaining_requirement(I2.task_req, supply, np.array([OPEN, OPEN]))
    assert rem.tolist() == [[0, 0], [1, 0]]
    # only UAV 1 (B): task 0 still needs A; task 1 running: 0
    rem = rules.remaining_requirement(I2.task_req, rules.prelock_supply(I2, [NO_TARGET, 0]),
                                      np.array([OPEN, RUNNING]))
    assert rem.tolist() == [[1, 0], [0, 0]]
    # one more pre-lock by UAV 0 (A): row 0 drops to 0, floored; the input is not changed
    after = rules.after_prelock(rem, 0, I2.uav_skills[0])
    assert after.tolist() == [[0, 0], [0, 0]] and rem.tolist() == [[1, 0], [0, 0]]
    # a UAV whose skill is already covered: floored at 0, not negative
    assert rules.after_prelock(after, 0, I2.uav_skills[1]).tolist() == [[0, 0], [0, 0]]


def test_legal_actions_online_and_plan_mode():
    status = np.array([OPEN, OPEN])
    rem = np.array([[0, 1], [1, 0]])  # task 0 needs only B now, task 1 needs A
    assert rules.legal_actions(status, rem, np.array([1, 0])).tolist() == [False, False, True]
    assert rules.legal_actions(status, np.zeros((2, 2), dtype=int), np.array([1, 0])).tolist() == [True, False, False]
    assert rules.legal_actions(status, rem, np.array([1, 0]), plan_mode=True).tolist() == [True, True, True]


# ---------------------------------------------------------------- post-decision view
def _view(plan_mode=False) -> UavView:
    """UAV 0's view at t = 0 after UAV 1 (skill B) pre-locked task 0."""
    sim = next(s for s in (Simulator(I2, SimConfig(plan_mode=plan_mode), seed=k) for k in range(20))
               if s.deciding == 1)  # a seed whose order lets UAV 1 decide first
    sim.act(1)
    assert sim.deciding == 0
    return sim.view()


def test_post_decision_view_applies_the_choice():
    v = _view()
    assert v.uav == 0 and v.task_remaining.tolist() == [[1, 0], [1, 0]]
    nv = rules.post_decision_view(v, 1)  # UAV 0 (A) pre-locks task 0, 0.5 away: 2.5 time units
    assert nv.task_remaining.tolist() == [[0, 0], [1, 0]]
    assert nv.uav_target[0] == 0 and nv.uav_state[0] == FLYING and nv.uav_rem_flight[0] == pytest.approx(2.5)
    assert nv.mask.tolist() == [False, False, True]  # online: only task 1 still needs it
    assert v.task_remaining.tolist() == [[1, 0], [1, 0]] and v.uav_target[0] == NO_TARGET  # unchanged
    home = rules.post_decision_view(v, 0)  # at its base already
    assert home.uav_target[0] == NO_TARGET and home.uav_rem_flight[0] == 0.0
    assert home.task_remaining.tolist() == v.task_remaining.tolist()


def test_post_decision_view_honours_plan_mode():
    v = _view(plan_mode=True)
    assert v.mask.tolist() == [True, True, True]
    nv = rules.post_decision_view(v, 1)
    assert nv.mask.tolist() == [True, True, True]  # plan mode read from the mask: every open task and base
    assert rules.post_decision_view(v, 1, plan_mode=False).mask.tolist() == [False, False, True]
    # an online view: the online mask
    assert rules.post_decision_view(_view(), 1).mask.tolist() == [False, False, True]


# ---------------------------------------------------------------- countdowns
def test_cct_countdown():
    cfg = SimConfig(alpha=1.5, beta=1.2, cct_min=0.5)
    # UAV 0 at its base (0, 0) to task 0 (0.5, 0): d = 2.5; task 0 needs A and B, types have one skill
    # each: k = 2; tau = 1.5 * 2.5 + 1.2 * 1 * 2.0 = 6.15
    assert rules.cct_countdown(cfg, I2, 0, 0, np.array([0.0, 0.0]), 2.0) == pytest.approx(6.15)
    # task 1 (0, 0.6): d = 3, k = 1: tau = 4.5
    assert rules.cct_countdown(cfg, I2, 0, 1, np.array([0.0, 0.0]), 2.0) == pytest.approx(4.5)
    # at the task already: d = 0, k = 1: the floor
    assert rules.cct_countdown(cfg, I2, 0, 1, np.array([0.0, 0.6]), 2.0) == 0.5


@pytest.mark.parametrize("stamp, deadline, status, starts, state, t, out", [
    (0, 5.0, OPEN, 0, FLYING, 4.0, TICKING),
    (0, 5.0, OPEN, 0, WAITING, 5.0, EXPIRED),     # at the deadline, still open and not started
    (0, 5.0, OPEN, 0, WAITING, 7.0, EXPIRED),
    (0, None, OPEN, 0, WAITING, 1e9, TICKING),    # CCT off: never expires
    (0, np.inf, OPEN, 0, WAITING, 1e9, TICKING),
    (0, 5.0, RUNNING, 1, EXECUTING, 6.0, COMMITTED),  # its start, with it
    (0, 5.0, RUNNING, 1, FLYING, 4.0, VOID),      # started without it
    (0, 5.0, OPEN, 1, FLYING, 4.0, VOID),         # started and interrupted since
    (1, 5.0, RUNNING, 3, EXECUTING, 4.0, VOID),   # a later start, not the one it joined
    (0, 5.0, TASK_FAILED, 0, WAITING, 6.0, VOID),
    (0, 5.0, OPEN, 0, FAILED, 6.0, VOID),
])
def test_countdown_status(stamp, deadline, status, starts, state, t, out):
    assert rules.countdown_status(stamp, deadline, status, starts, state, t) == out


# ---------------------------------------------------------------- travel
def test_flight_times():
    # UAV 1 (speed 0.2, base (1, 0)) from (0.5, 0): base 0.5 away, task 0 here, task 1 sqrt(0.61) away
    ft = rules.flight_times(I2, 1, np.array([0.5, 0.0]))
    assert ft == pytest.approx([2.5, 0.0, 5 * np.sqrt(0.61)])
    table = rules.flight_times(I2, 1, np.array([[0.5, 0.0], [1.0, 0.0]]))  # one row per position
    assert table.shape == (2, 3) and np.array_equal(table[0], ft) and table[1] == pytest.approx([0.0, 2.5, 5 * np.sqrt(1.36)])
    assert rules.travel_time(np.array([0.0, 0.0]), np.array([0.3, 0.4]), 0.2) == pytest.approx(2.5)


def test_view_and_observation_use_the_table():
    v = _view()
    assert np.array_equal(v.flight_times(), rules.flight_times(I2, 0, v.pos))


# ---------------------------------------------------------------- simulator and belief side by side
def _assert_views_equal(sv: UavView, bv: UavView, where: str) -> None:
    for f in dataclasses.fields(UavView):
        a, b = getattr(sv, f.name), getattr(bv, f.name)
        if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
            assert a is not None and b is not None, f"{where}: {f.name} {a} vs {b}"
            assert np.asarray(a).shape == np.asarray(b).shape and np.array_equal(a, b), \
                f"{where}: {f.name}\nsimulator {a}\nbelief    {b}"
        else:
            assert a == b or a is b, f"{where}: {f.name} {a} vs {b}"


def side_by_side(instance: Instance, seed: int, config: SimConfig, perturbation: Perturbation) -> dict:
    """A lockstep mission of random legal actions over the in-memory bus (the world agent runs
    the simulator, every UAV agent its belief, fed by the world's states and the agents'
    broadcasts); at every decision the deciding UAV's ``Belief.view()`` must equal the
    simulator's ``view(u)``, and the simulator's own pre-lock and target bookkeeping must be
    what the rules say. Returns counts."""
    counts = {"decisions": 0}
    box = {}

    def check(agent):
        planner = agent.planner
        decide = planner.decide

        def checked(view):
            sim = box["world"].sim
            u = agent.uav
            assert sim.deciding == u
            where = f"t={sim.t:.6f} uav_{u} decision {sim.decisions}"
            _assert_views_equal(sim.view(u), view, where)
            for w in range(instance.n):  # the simulator's bookkeeping is the rules'
                j = int(sim.prelock[w])
                if j != NO_TARGET:
                    assert rules.prelock_live(sim.prelock_stamp[w], sim.task_status[j], sim.task_starts[j],
                                              sim.state[w] == FAILED), where
            counts["decisions"] += 1
            return decide(view)

        planner.decide = checked

    from hetuav_ros.ros import in_process

    build = in_process.build_agents

    def build_and_hook(*a, **kw):
        world, uavs = build(*a, **kw)
        box["world"] = world
        for agent in uavs:
            check(agent)
        return world, uavs

    in_process.build_agents = build_and_hook
    try:
        res = run_mission(instance, planner="random", seed=seed, config=config, perturbation=perturbation,
                          max_wall=60.0)
    finally:
        in_process.build_agents = build
    assert res.outcome in ("success", "timeout"), res.outcome
    sim = res.world.sim
    assert counts["decisions"] == sim.decisions
    counts["rollbacks"] = int(sim.rollbacks.sum())
    counts["failures"] = sum(1 for e in sim.events if e.kind == "failure")
    cct = res.world.stats
    assert cct.cct_mismatch == 0 and cct.rollbacks_unexpected == 0 and cct.rollbacks_missing == 0
    return counts


@st.composite
def missions(draw):
    d = draw(st.integers(1, 3))
    m = draw(st.integers(1, min(3, 2 ** d - 1)))
    counts = draw(st.lists(st.integers(1, 2), min_size=m, max_size=m))
    p = draw(st.integers(1, 6))
    instance = generate(sum(counts), m, p, d, draw(st.integers(0, 10_000)), r_max=draw(st.integers(1, 2)),
                        counts=counts)
    # short countdowns (small alpha) so that many expire: rollbacks
    config = SimConfig(alpha=draw(st.sampled_from([0.6, 1.0, 1.5])), beta=draw(st.sampled_from([0.0, 0.5, 1.2])))
    pert = Perturbation(failure_prob=draw(st.sampled_from([0.0, 0.0, 0.3])),
                        param_variation=draw(st.sampled_from([0.0, 0.3])),
                        dynamic_rate=draw(st.sampled_from([0.0, 0.4])))
    return instance, draw(st.integers(0, 1000)), config, pert


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(missions())
def test_simulator_and_belief_agree_at_every_decision(case):
    instance, seed, config, pert = case
    side_by_side(instance, seed, config, pert)


def test_side_by_side_sees_rollbacks_and_failures():
    """The comparison covers the CCT rollbacks and the failures it is meant to (a fixed case
    that has both), and it can fail: a belief that misjudges a pre-lock is caught."""
    instance = generate(6, 2, 5, 2, 3)
    config = SimConfig(alpha=0.6, beta=0.5)
    pert = Perturbation(failure_prob=0.3)
    seen = [side_by_side(instance, s, config, pert) for s in range(2)]
    assert sum(c["rollbacks"] for c in seen) > 0 and sum(c["failures"] for c in seen) > 0

    from hetuav_ros.ros import belief as belief_module

    real = belief_module.target
    # a belief that forgets that a task's start or end changes its UAVs' targets
    belief_module.target = lambda task, stamp, status, starts, state: NO_TARGET if state == FAILED else task
    try:
        with pytest.raises(AssertionError, match="uav_target"):
            for s in range(2):
                side_by_side(instance, s, config, pert)
    finally:
        belief_module.target = real
