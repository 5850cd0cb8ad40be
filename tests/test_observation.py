"""The observation builder (paper 4.1.1): shapes, row contents, history window, and that it
reads only a UavView (a hand-built view, as a ROS node makes, gives the same output)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hetuav_ros.core.config import Perturbation, SimConfig
from hetuav_ros.core.errors import InputError
from hetuav_ros.core.generator import generate
from hetuav_ros.core.model import Instance, Task, UavType
from hetuav_ros.core.observation import ObservationBuilder, feature_spec
from hetuav_ros.core.simulator import Simulator
from hetuav_ros.core.view import (DONE, EXECUTING, FAILED, FLYING, HIDDEN, NO_TARGET, OPEN, RUNNING, TASK_FAILED,
                                  WAITING, UavView, legal_actions)


def two_type_instance() -> Instance:
    """uav_0: skills (1, 0), base (0.1, 0.2); uav_1: skills (0, 1), base (0.9, 0.9); speed 0.2.

    task 0 at (0.5, 0.2), requirement (1, 1), duration 2.0
    task 1 at (0.1, 0.8), requirement (1, 0), duration 3.0
    """
    return Instance(
        uav_types=(UavType(skills=(1, 0), base=(0.1, 0.2), speed=0.2, count=1),
                   UavType(skills=(0, 1), base=(0.9, 0.9), speed=0.2, count=1)),
        tasks=(Task(position=(0.5, 0.2), requirement=(1, 1), duration=2.0),
               Task(position=(0.1, 0.8), requirement=(1, 0), duration=3.0)),
        name="two-type",
    )


def run_random(sim: Simulator, rng: np.random.Generator, builders: list[ObservationBuilder] | None = None,
               on_obs=None, max_steps: int = 100_000) -> None:
    """Random legal actions to the end; build each decision's observation if builders are given."""
    for _ in range(max_steps):
        if sim.done:
            return
        view = sim.view()
        if builders is not None:
            obs = builders[view.uav].build(view)
            if on_obs is not None:
                on_obs(view, obs)
        sim.act(int(rng.choice(np.flatnonzero(view.mask))))
    raise AssertionError("episode did not end")


def assert_finite(obs) -> None:
    assert np.all(np.isfinite(obs.tasks)) and np.all(np.isfinite(obs.uavs))


# ---------------------------------------------------------------- shapes and spec
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", range(4))
def test_shapes_random_sizes(dim, seed):
    rng = np.random.default_rng([seed, dim])
    d = int(rng.integers(1, 6))
    m = int(rng.integers(1, min(2**d - 1, 4) + 1))
    n = m * int(rng.integers(1, 4))
    p = int(rng.integers(1, 12))
    window = int(rng.integers(1, 8))
    inst = generate(n, m, p, d, seed, dim=dim)
    spec = feature_spec(inst)
    assert spec.task_width == 2 * d + dim + 4 == len(spec.task_columns)
    assert spec.uav_width == d + 4 + 2 * dim == len(spec.uav_columns)
    assert (spec.task_rows, spec.uav_rows) == (p + 1, n)
    sim = Simulator(inst, seed=seed)
    b = ObservationBuilder(inst, window=window)
    obs = b.build(sim.view())
    for name, shape in spec.shapes(window).items():
        arr = getattr(obs, name)
        assert arr.shape == shape, name
    assert obs.tasks.dtype == np.float32 and obs.uavs.dtype == np.float32
    for name in ("mask", "task_visible", "uav_visible", "frame_valid"):
        assert getattr(obs, name).dtype == bool
    empty = b.empty()
    for name in obs.FIELDS:
        assert getattr(empty, name).shape == getattr(obs, name).shape
        assert not np.any(getattr(empty, name))


def test_feature_spec_columns():
    spec = feature_spec(two_type_instance())
    assert spec.task_columns == ("req_0", "req_1", "rem_0", "rem_1", "dx", "dy", "t_exec", "t_flight", "done",
                                 "t_gather")
    assert spec.uav_columns == ("skill_0", "skill_1", "rem_exec", "rem_flight", "waiting", "dx", "dy", "executing",
                                "tdx", "tdy")
    spec3 = feature_spec(generate(2, 1, 3, 2, 0, dim=3))
    assert spec3.task_columns[4:7] == ("dx", "dy", "dz") and spec3.task_width == 11
    assert spec3.uav_columns[-3:] == ("tdx", "tdy", "tdz") and spec3.uav_width == 12


# ---------------------------------------------------------------- row contents
def test_relative_coordinates_by_hand():
    inst = two_type_instance()
    sim = Simulator(inst, seed=0)
    u = sim.deciding
    obs = ObservationBuilder(inst).build(sim.view())
    f, g = obs.tasks[-1], obs.uavs[-1]
    spec = feature_spec(inst)
    dx, tf, te, done = (spec.task_col(c) for c in ("dx", "t_flight", "t_exec", "done"))
    if u == 0:   # at base (0.1, 0.2)
        exp_task = [(0.4, 0.0, 2.0), (0.0, 0.6, 3.0)]
        exp_other = (0.8, 0.7)
    else:        # at base (0.9, 0.9)
        exp_task = [(-0.4, -0.7, math.hypot(0.4, 0.7) / 0.2), (-0.8, -0.1, math.hypot(0.8, 0.1) / 0.2)]
        exp_other = (-0.8, -0.7)
    # base row: the UAV is at its base at t = 0
    np.testing.assert_allclose(f[0], 0.0, atol=1e-7)
    for k, (ex, ey, eflight) in enumerate(exp_task, start=1):
        np.testing.assert_allclose(f[k, dx:dx + 2], (ex, ey), atol=1e-6)
        np.testing.assert_allclose(f[k, tf], eflight, rtol=1e-6)
        assert f[k, done] == 0.0
    np.testing.assert_allclose(f[1:, te], (2.0, 3.0), rtol=1e-6)
    np.testing.assert_array_equal(f[1:, 0:2], [(1, 1), (1, 0)])
    sdx = spec.uav_col("dx")
    np.testing.assert_allclose(g[u, sdx:sdx + 2], 0.0)
    np.testing.assert_allclose(g[1 - u, sdx:sdx + 2], exp_other, atol=1e-6)
    np.testing.assert_array_equal(g[:, 0:2], [(1, 0), (0, 1)])


def hand_view(inst: Instance, u: int, pos: np.ndarray, **over) -> UavView:
    """A UavView made field by field, the way a UAV node makes one from broadcasts."""
    n, p = inst.n, inst.p
    fields = dict(
        instance=inst, t=1.0, uav=u,
        uav_pos=np.array(pos, dtype=float), uav_state=np.full(n, FLYING), uav_target=np.full(n, NO_TARGET),
        uav_rem_exec=np.zeros(n), uav_rem_flight=np.zeros(n), uav_waiting=np.zeros(n),
        task_status=np.full(p, OPEN), task_remaining=np.array(inst.task_req), task_rem_exec=np.zeros(p),
        t_hist=1.0,
    )
    fields.update(over)
    fields["mask"] = legal_actions(fields["task_status"], fields["task_remaining"], inst.uav_skills[u])
    return UavView(**fields)


def test_base_row_and_coordinates_away_from_base():
    inst = two_type_instance()
    pos = np.array([[0.3, 0.25], [0.6, 0.75]])
    view = hand_view(inst, 0, pos)
    obs = ObservationBuilder(inst).build(view)
    spec = feature_spec(inst)
    f = obs.tasks[-1]
    dx, tf = spec.task_col("dx"), spec.task_col("t_flight")
    expected_base = np.zeros(spec.task_width)
    expected_base[dx:dx + 2] = (0.1 - 0.3, 0.2 - 0.25)
    expected_base[tf] = math.hypot(0.2, 0.05) / 0.2
    np.testing.assert_allclose(f[0], expected_base, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(f[1, dx:dx + 2], (0.2, -0.05), atol=1e-6)
    np.testing.assert_allclose(f[2, dx:dx + 2], (-0.2, 0.55), atol=1e-6)
    np.testing.assert_allclose(f[2, tf], math.hypot(0.2, 0.55) / 0.2, rtol=1e-6)
    g = obs.uavs[-1]
    sdx = spec.uav_col("dx")
    np.testing.assert_allclose(g[1, sdx:sdx + 2], (0.3, 0.5), atol=1e-6)
    assert obs.task_visible[-1].all() and obs.uav_visible[-1].all()


def test_running_done_and_uav_state_columns():
    inst = two_type_instance()
    spec = feature_spec(inst)
    pos = np.array([[0.5, 0.2], [0.5, 0.2]])
    view = hand_view(
        inst, 0, pos,
        uav_state=np.array([EXECUTING, WAITING]), uav_target=np.array([0, 1]),
        uav_rem_exec=np.array([1.25, 0.0]), uav_waiting=np.array([0.0, 0.5]),
        task_status=np.array([RUNNING, DONE]), task_remaining=np.array([[1, 1], [1, 0]]),
        task_rem_exec=np.array([1.25, 0.0]))
    obs = ObservationBuilder(inst).build(view)
    f, g = obs.tasks[-1], obs.uavs[-1]
    # running task: remaining requirement 0, t_exec = remaining execution time
    np.testing.assert_array_equal(f[1, spec.task_col("rem_0"):spec.task_col("rem_1") + 1], 0.0)
    assert f[1, spec.task_col("t_exec")] == pytest.approx(1.25)
    assert f[1, spec.task_col("done")] == 0.0
    # done task: done flag, t_exec and remaining 0, requirement kept
    assert f[2, spec.task_col("done")] == 1.0
    assert f[2, spec.task_col("t_exec")] == 0.0
    np.testing.assert_array_equal(f[2, 0:2], (1, 0))
    np.testing.assert_array_equal(f[2, 2:4], 0.0)
    assert g[0, spec.uav_col("executing")] == 1.0 and g[1, spec.uav_col("executing")] == 0.0
    assert g[0, spec.uav_col("rem_exec")] == pytest.approx(1.25)
    assert g[1, spec.uav_col("waiting")] == pytest.approx(0.5)
    # a UAV just freed at a finished task (EXECUTING, no target) is not executing
    view2 = hand_view(inst, 0, pos, uav_state=np.array([EXECUTING, EXECUTING]),
                      uav_target=np.array([NO_TARGET, 0]), uav_rem_exec=np.array([0.0, 2.0]))
    g2 = ObservationBuilder(inst).build(view2).uavs[-1]
    assert g2[0, spec.uav_col("executing")] == 0.0 and g2[1, spec.uav_col("executing")] == 1.0


def test_targets_and_gathering_time_by_hand():
    """Three UAVs of a 2-task instance seen by UAV 0 at (0.5, 0.5): UAV 1 flies to task 0 with
    1.5 left, UAV 2 waits at task 0, so task 0 gathers in 1.5 (0.15 at time scale 10); nobody
    targets task 1 (0). Targets: UAVs 1 and 2 -> task 0; UAV 0 (no target) -> its base."""
    inst = generate(3, 1, 2, 2, seed=0)
    spec = feature_spec(inst)
    pos = np.array([[0.5, 0.5], [0.3, 0.2], [0.5, 0.2]])
    view = hand_view(inst, 0, pos, uav_state=np.array([FLYING, FLYING, WAITING]),
                     uav_target=np.array([NO_TARGET, 0, 0]), uav_rem_flight=np.array([0.0, 1.5, 0.0]),
                     uav_waiting=np.array([0.0, 0.0, 0.7]))
    obs = ObservationBuilder(inst, time_scale=10.0).build(view)
    f, g = obs.tasks[-1], obs.uavs[-1]
    tg, tdx = spec.task_col("t_gather"), spec.uav_col("tdx")
    tp, base = np.asarray(inst.task_pos), np.asarray(inst.uav_base)
    assert f[1, tg] == pytest.approx(0.15) and f[2, tg] == 0.0 and f[0, tg] == 0.0
    np.testing.assert_allclose(g[1, tdx:tdx + 2], tp[0] - pos[0], atol=1e-6)
    np.testing.assert_allclose(g[2, tdx:tdx + 2], tp[0] - pos[0], atol=1e-6)
    np.testing.assert_allclose(g[0, tdx:tdx + 2], base[0] - pos[0], atol=1e-6)
    # a failed UAV targeting task 1 counts for nothing, and its row stays all zero
    view2 = hand_view(inst, 0, pos, uav_state=np.array([FLYING, FAILED, FLYING]),
                      uav_target=np.array([NO_TARGET, 1, 1]), uav_rem_flight=np.array([0.0, 9.0, 0.4]))
    obs2 = ObservationBuilder(inst).build(view2)
    assert obs2.tasks[-1, 2, tg] == pytest.approx(0.4)
    np.testing.assert_array_equal(obs2.uavs[-1, 1], 0.0)
    # a task no longer open has no gathering time
    view3 = hand_view(inst, 0, pos, uav_state=np.array([FLYING, EXECUTING, EXECUTING]),
                      uav_target=np.array([NO_TARGET, 0, 0]), uav_rem_exec=np.array([0.0, 1.0, 1.0]),
                      task_status=np.array([RUNNING, OPEN]), task_rem_exec=np.array([1.0, 0.0]))
    assert ObservationBuilder(inst).build(view3).tasks[-1, 1, tg] == 0.0


def test_failed_uav_and_hidden_task_rows_are_zero_and_invisible():
    inst = two_type_instance()
    view = hand_view(inst, 0, np.array([[0.3, 0.3], [0.7, 0.7]]),
                     uav_state=np.array([FLYING, FAILED]), task_status=np.array([OPEN, HIDDEN]))
    obs = ObservationBuilder(inst).build(view)
    assert not obs.uav_visible[-1, 1] and obs.uav_visible[-1, 0]
    np.testing.assert_array_equal(obs.uavs[-1, 1], 0.0)
    assert not obs.task_visible[-1, 2] and obs.task_visible[-1, 0] and obs.task_visible[-1, 1]
    np.testing.assert_array_equal(obs.tasks[-1, 2], 0.0)
    assert not obs.mask[-1, 2]


def test_time_scale_divides_time_columns_only():
    inst = two_type_instance()
    view = hand_view(inst, 0, np.array([[0.3, 0.3], [0.7, 0.7]]), uav_rem_flight=np.array([2.0, 4.0]))
    a = ObservationBuilder(inst).build(view)
    b = ObservationBuilder(inst, time_scale=10.0).build(view)
    spec = feature_spec(inst)
    tcols = [spec.task_col(c) for c in ("t_exec", "t_flight", "t_gather")]
    ucols = [spec.uav_col(c) for c in ("rem_exec", "rem_flight", "waiting")]
    np.testing.assert_allclose(b.tasks[..., tcols], a.tasks[..., tcols] / 10, rtol=1e-6)
    np.testing.assert_allclose(b.uavs[..., ucols], a.uavs[..., ucols] / 10, rtol=1e-6)
    other_t = [c for c in range(spec.task_width) if c not in tcols]
    other_u = [c for c in range(spec.uav_width) if c not in ucols]
    np.testing.assert_array_equal(b.tasks[..., other_t], a.tasks[..., other_t])
    np.testing.assert_array_equal(b.uavs[..., other_u], a.uavs[..., other_u])
    with pytest.raises(InputError):
        ObservationBuilder(inst, time_scale=0.0)
    with pytest.raises(InputError):
        ObservationBuilder(inst, window=0)


def test_remaining_requirement_reflects_same_instant_prelock():
    inst = two_type_instance()
    sim = Simulator(inst, seed=3)
    first = sim.deciding
    sim.act(1)  # pre-lock task 0 (requirement (1, 1))
    second = sim.deciding
    assert second is not None and second != first and sim.t == 0.0
    obs = ObservationBuilder(inst).build(sim.view())
    spec = feature_spec(inst)
    rem = obs.tasks[-1, 1, spec.task_col("rem_0"):spec.task_col("rem_1") + 1]
    expected = np.maximum(np.array([1, 1]) - inst.uav_skills[first], 0)
    np.testing.assert_array_equal(rem, expected)
    np.testing.assert_array_equal(obs.tasks[-1, 1, 0:2], (1, 1))  # the initial requirement is unchanged


# ---------------------------------------------------------------- window
def test_window_stacking_and_validity():
    inst = generate(6, 3, 10, 3, seed=5)
    sim = Simulator(inst, seed=5)
    L = 4
    builders = [ObservationBuilder(inst, window=L) for _ in range(inst.n)]
    history: dict[int, list] = {u: [] for u in range(inst.n)}
    snapshots: dict[int, list] = {u: [] for u in range(inst.n)}
    rng = np.random.default_rng(5)

    def record(view, obs):
        history[view.uav].append(obs)
        snapshots[view.uav].append((obs.tasks.copy(), obs.uavs.copy(), obs.mask.copy()))
        np.testing.assert_array_equal(obs.mask[-1], view.mask)

    run_random(sim, rng, builders, record)
    checked = 0
    for u, obs_list in history.items():
        for k, obs in enumerate(obs_list):
            valid = min(k + 1, L)
            np.testing.assert_array_equal(obs.frame_valid, [False] * (L - valid) + [True] * valid)
            # invalid (missing) frames are all zero
            for i in range(L - valid):
                assert not obs.tasks[i].any() and not obs.uavs[i].any() and not obs.mask[i].any()
                assert not obs.task_visible[i].any() and not obs.uav_visible[i].any()
            # frame L-1-j is the newest frame of the decision j steps before
            for j in range(valid):
                older = obs_list[k - j]
                np.testing.assert_array_equal(obs.tasks[L - 1 - j], older.tasks[-1])
                np.testing.assert_array_equal(obs.uavs[L - 1 - j], older.uavs[-1])
                np.testing.assert_array_equal(obs.mask[L - 1 - j], older.mask[-1])
                np.testing.assert_array_equal(obs.task_visible[L - 1 - j], older.task_visible[-1])
                checked += 1
            # a later build never changed an earlier observation
            t0, u0, m0 = snapshots[u][k]
            np.testing.assert_array_equal(obs.tasks, t0)
            np.testing.assert_array_equal(obs.uavs, u0)
            np.testing.assert_array_equal(obs.mask, m0)
    assert checked > inst.n * 3
    assert max(len(v) for v in history.values()) > L  # the window did fill and roll


def test_reset_and_one_uav_per_builder():
    inst = two_type_instance()
    sim = Simulator(inst, seed=0)
    b = ObservationBuilder(inst)
    b.build(sim.view())
    first = sim.deciding
    sim.act(int(np.flatnonzero(sim.view().mask)[0]))
    if sim.deciding is not None and sim.deciding != first:
        with pytest.raises(InputError, match="one builder per UAV"):
            b.build(sim.view())
    b.reset()
    assert b.frames == 0 and not b.last.frame_valid.any()
    if sim.deciding is not None:
        obs = b.build(sim.view())
        np.testing.assert_array_equal(obs.frame_valid, [False] * 5 + [True])


def test_other_instance_is_refused():
    a = generate(3, 3, 4, 2, seed=1)
    b = generate(3, 3, 4, 2, seed=2)
    sim = Simulator(b, seed=0)
    with pytest.raises(InputError):
        ObservationBuilder(a).build(sim.view())
    c = generate(3, 3, 5, 2, seed=2)
    with pytest.raises(InputError):
        ObservationBuilder(c).build(sim.view())


# ---------------------------------------------------------------- perturbations
def test_hidden_tasks_invisible_under_dynamic_rate():
    inst = generate(6, 3, 12, 3, seed=2)
    pert = Perturbation(dynamic_rate=0.5)
    sim = Simulator(inst, perturbation=pert, seed=2)
    builders = [ObservationBuilder(inst) for _ in range(inst.n)]
    seen_hidden = seen_appeared = 0
    hidden_at_start = set(np.flatnonzero(sim.task_status == HIDDEN))
    assert len(hidden_at_start) == 6

    def check(view, obs):
        nonlocal seen_hidden, seen_appeared
        hidden = view.task_status == HIDDEN
        np.testing.assert_array_equal(obs.task_visible[-1, 1:], ~hidden & (view.task_status != TASK_FAILED))
        assert obs.task_visible[-1, 0]
        assert not obs.tasks[-1, 1:][hidden].any()
        assert not obs.mask[-1, 1:][hidden].any()
        seen_hidden += int(hidden.sum())
        seen_appeared += sum(1 for j in hidden_at_start if view.task_status[j] != HIDDEN)
        assert_finite(obs)

    run_random(sim, np.random.default_rng(2), builders, check)
    assert seen_hidden > 0 and seen_appeared > 0


@pytest.mark.parametrize("dim", [2, 3])
def test_no_nan_or_inf_under_perturbations(dim):
    pert = Perturbation(failure_prob=0.3, param_variation=0.5, dynamic_rate=0.3)
    failed_seen = 0
    for seed in range(6):
        inst = generate(8, 4, 10, 3, seed=seed, dim=dim)
        for cfg in (SimConfig(), SimConfig(cct=False, t_limit=60.0)):
            sim = Simulator(inst, cfg, pert, seed=seed)
            builders = [ObservationBuilder(inst) for _ in range(inst.n)]

            def check(view, obs):
                nonlocal failed_seen
                assert_finite(obs)
                failed = view.uav_state == FAILED
                np.testing.assert_array_equal(obs.uav_visible[-1], ~failed)
                assert not obs.uavs[-1][failed].any()
                failed_seen += int(failed.sum())

            run_random(sim, np.random.default_rng(seed), builders, check)
    assert failed_seen > 0


# ---------------------------------------------------------------- hand-built view == sim.view()
def view_like_a_uav_node(sim: Simulator, u: int) -> UavView:
    """Rebuild the deciding UAV's knowledge from per-UAV and per-task 'broadcast' records,
    element by element, without calling sim.view()."""
    inst, t = sim.inst, sim.t
    n, p = inst.n, inst.p
    pos = np.zeros((n, inst.dim))
    rem_exec, rem_flight, waiting = np.zeros(n), np.zeros(n), np.zeros(n)
    for w in range(n):
        st = int(sim.state[w])
        start, end = np.array(sim.from_pos[w]), np.array(sim.to_pos[w])
        if st == FLYING and sim.t1[w] > sim.t0[w]:
            frac = min(1.0, max(0.0, (t - sim.t0[w]) / (sim.t1[w] - sim.t0[w])))
            pos[w] = start + (end - start) * frac
        else:
            pos[w] = start
        if st == FLYING:
            rem_flight[w] = float(np.linalg.norm(end - pos[w])) / inst.uav_speed[w]
        elif st == EXECUTING:
            rem_exec[w] = max(sim.t1[w] - t, 0.0)
        elif st == WAITING:
            waiting[w] = t - sim.t0[w]
    status = np.array([int(s) for s in sim.task_status])
    remaining = np.zeros((p, inst.d), dtype=np.int64)
    task_rem_exec = np.zeros(p)
    for j in range(p):
        supply = sum((inst.uav_skills[w] for w in range(n) if sim.prelock[w] == j), np.zeros(inst.d, dtype=np.int64))
        remaining[j] = np.maximum(inst.task_req[j] - supply, 0)
        if status[j] == RUNNING:
            task_rem_exec[j] = max(sim.run_end[j] - t, 0.0)
    return UavView(
        instance=inst, t=t, uav=u, mask=legal_actions(status, remaining, inst.uav_skills[u]),
        uav_pos=pos, uav_state=np.array(sim.state), uav_target=np.array(sim.target),
        uav_rem_exec=rem_exec, uav_rem_flight=rem_flight, uav_waiting=waiting,
        task_status=status, task_remaining=remaining, task_rem_exec=task_rem_exec, t_hist=sim.t_hist,
    )


@pytest.mark.parametrize("pert", [Perturbation(), Perturbation(failure_prob=0.3, dynamic_rate=0.3)])
def test_hand_built_view_gives_the_same_observation(pert):
    inst = generate(9, 3, 12, 3, seed=11)
    sim = Simulator(inst, perturbation=pert, seed=11)
    from_sim = [ObservationBuilder(inst) for _ in range(inst.n)]
    by_hand = [ObservationBuilder(inst) for _ in range(inst.n)]
    rng = np.random.default_rng(11)
    steps = 0
    while not sim.done:
        u = sim.deciding
        view = sim.view()
        a = from_sim[u].build(view)
        b = by_hand[u].build(view_like_a_uav_node(sim, u))
        np.testing.assert_allclose(b.tasks, a.tasks, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(b.uavs, a.uavs, rtol=1e-6, atol=1e-6)
        for name in ("mask", "task_visible", "uav_visible", "frame_valid"):
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name))
        sim.act(int(rng.choice(np.flatnonzero(view.mask))))
        steps += 1
    assert steps > inst.n


def test_builder_reads_only_the_view():
    """Building twice from one view gives the same frame, whatever the simulator did since."""
    inst = generate(6, 3, 8, 3, seed=4)
    sim = Simulator(inst, seed=4)
    view = sim.view()
    a = ObservationBuilder(inst).build(view)
    while not sim.done:
        sim.act(int(np.flatnonzero(sim.view().mask)[-1]))
    b = ObservationBuilder(inst).build(view)
    np.testing.assert_array_equal(a.tasks, b.tasks)
    np.testing.assert_array_equal(a.uavs, b.uavs)
