"""Recurrent PPO: GAE, reward credit, one update lowers the loss, a smoke run, resume."""

from __future__ import annotations

import csv

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)  # small tensors: extra threads only contend (2 shared cores)

from hetuav_ros.core.errors import InputError  # noqa: E402
from hetuav_ros.training import ppo  # noqa: E402
from hetuav_ros.policy.checkpoint import load_checkpoint  # noqa: E402
from hetuav_ros.policy.network import ActorCritic, model_weights  # noqa: E402
from hetuav_ros.training.rollout import Decision, Episode, RolloutWorker  # noqa: E402

SMALL = ["--d-model", "32", "--n-heads", "4", "--ff-hidden", "48"]


def small_cfg(*extra):
    return ppo.parse_args(SMALL + list(extra))


def collect(cfg, decisions=200, seed=0, teacher=None):
    torch.manual_seed(seed)
    m = ActorCritic(cfg.model_config())
    w = RolloutWorker(m.cfg, list(cfg.scenario_list), list(cfg.weight_list), seed, envs=4, teacher=teacher)
    w.set_weights(model_weights(m))
    return m, w.collect(decisions, -0.5)


def test_gae_by_hand():
    f = None
    seq = [Decision(f, None, None, 0, 0.0, v, r) for v, r in ((1.0, 0.0), (2.0, -0.5), (0.5, -20.0))]
    (sc, _, adv, ret), = ppo.compute_gae([Episode("S1", 0, [seq])], gamma=0.9, lam=0.8, reward_scale=0.1)
    r = np.array([0.0, -0.05, -2.0])
    v = np.array([1.0, 2.0, 0.5])
    d2 = r[2] - v[2]
    d1 = r[1] + 0.9 * v[2] - v[1]
    d0 = r[0] + 0.9 * v[1] - v[0]
    want = np.array([d0 + 0.72 * (d1 + 0.72 * d2), d1 + 0.72 * d2, d2])
    np.testing.assert_allclose(adv, want)
    np.testing.assert_allclose(ret, want + v)


def test_rewards_credit_the_episode_reward_and_the_penalties():
    cfg = small_cfg("--scenarios", "S1")
    _, eps = collect(cfg, 150)
    assert eps and all(e.seed < 1_000_000 for e in eps)
    for e in eps:
        R = -e.metrics["makespan"] - e.metrics["ability_wastage"]
        n = len(e.sequences)
        total = sum(d.reward for s in e.sequences for d in s)
        np.testing.assert_allclose(total, n * R - 0.5 * e.metrics["rollbacks"], rtol=1e-9, atol=1e-9)
        for s in e.sequences:
            assert s, "every UAV decides at t = 0"
            assert s[-1].reward <= R + 1e-9     # R (and maybe penalties) on the last decision
            assert np.allclose(s[0].h, 0) and np.allclose(s[0].c, 0)  # fresh state at the episode start
        assert e.decisions == e.metrics["decisions"]


def test_test_set_seeds_are_refused():
    cfg = small_cfg()
    m = ActorCritic(cfg.model_config())
    w = RolloutWorker(m.cfg, ["S1"], [1.0], 0, envs=1)
    w.set_weights(model_weights(m))
    with pytest.raises(ValueError, match="test-set"):
        w.collect(0, 0.0, greedy=True, episodes=[("S1", 1_000_003)])


def test_sp_test_set_seeds_are_refused():
    from hetuav_ros.core.testsets import testset_seed

    cfg = small_cfg("--scenarios", "SP")
    m = ActorCritic(cfg.model_config())
    w = RolloutWorker(m.cfg, ["SP"], [1.0], 0, envs=1)
    w.set_weights(model_weights(m))
    for k in (0, 49):
        with pytest.raises(ValueError, match="test-set"):
            w.collect(0, 0.0, greedy=True, episodes=[("SP", testset_seed("SP", k))])


@pytest.mark.parametrize("scenario, fleet, one_skill", [
    ("S1", "specialists", [True, True, True]), ("S2", "mixed", [True] * 3 + [False] * 2), ("SP", None, [True] * 5),
])
def test_training_instances_follow_the_fleet_family(scenario, fleet, one_skill):
    cfg = small_cfg("--scenarios", scenario, *(["--fleet", fleet] if fleet else []))
    assert cfg.fleet == (fleet or "")
    m = ActorCritic(cfg.model_config())
    w = RolloutWorker(m.cfg, [scenario], [1.0], 0, envs=1, fleet=cfg.fleet or None)
    w.set_weights(model_weights(m))
    (ep,) = w.collect(0, 0.0, greedy=True, episodes=[(scenario, 123)])
    (env,) = w._envs.values()
    assert ep.seed == 123 and env.instance.meta["seed"] == 123
    assert [sum(t.skills) == 1 for t in env.instance.uav_types] == one_skill
    assert env.instance.meta["params"]["fleet"] == (fleet or "specialists")


def test_fleet_option_is_checked():
    with pytest.raises(InputError, match="--fleet = 'foo': unknown fleet family; known: paper, specialists, mixed"):
        ppo.parse_args(["--fleet", "foo"])
    assert ppo.parse_args(["--fleet", "mixed", "--scenarios", "S1,SP"]).fleet == "mixed"
    assert ppo.main(["--fleet", "foo"]) == 2


def test_one_update_lowers_the_loss_on_a_fixed_batch():
    cfg = small_cfg("--scenarios", "S1", "--learning-rate", "1e-3", "--minibatch-size", "100000")
    model, eps = collect(cfg, 150)
    chunks = ppo.make_chunks(ppo.compute_gae(eps, cfg.gamma, cfg.gae_lambda, cfg.reward_scale), cfg.seq_len)
    mb = ppo.collate_chunks(chunks)
    with torch.no_grad():
        before, st = ppo.ppo_loss(model, mb, cfg)
    assert abs(st["losses/approx_kl"]) < 1e-5   # numpy rollout log-probs = torch log-probs
    opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate, eps=1e-5)
    ppo.optimise(model, opt, chunks, cfg, np.random.default_rng(0), ppo.ppo_loss, epochs=4)
    with torch.no_grad():
        after, _ = ppo.ppo_loss(model, mb, cfg)
    assert after.item() < before.item()


def test_imitation_lowers_cross_entropy():
    cfg = small_cfg("--scenarios", "S1", "--learning-rate", "1e-3", "--minibatch-size", "100000")
    model, eps = collect(cfg, 150, teacher="greedy")
    chunks = ppo.make_chunks(ppo.compute_gae(eps, cfg.gamma, 1.0, cfg.reward_scale, use_values=False), cfg.seq_len)
    mb = ppo.collate_chunks(chunks)
    with torch.no_grad():
        before = ppo.bc_loss(model, mb, cfg)[1]["losses/bc_ce"]
    opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    ppo.optimise(model, opt, chunks, cfg, np.random.default_rng(0), ppo.bc_loss, epochs=8)
    with torch.no_grad():
        after = ppo.bc_loss(model, mb, cfg)[1]["losses/bc_ce"]
    assert after < before


def test_a_plan_teacher_per_episode_slot():
    """Four episodes run in lockstep, each with its own plan: every recorded episode is exactly
    the teacher's own run of that instance (one shared teacher would mix up the plans)."""
    from hetuav_ros.core.generator import generate_scenario
    from hetuav_ros.planners import run_episode
    from hetuav_ros.planners.follow import PlanTeacher
    from hetuav_ros.planners.decoding import DispatchPlanner

    cfg = small_cfg("--scenarios", "S1,S2")
    _, eps = collect(cfg, 200, teacher="online:dispatch")
    assert len(eps) >= 4
    for e in eps:
        ref = run_episode(generate_scenario(e.scenario, e.seed), PlanTeacher(DispatchPlanner()), seed=e.seed)
        assert e.metrics["makespan"] == pytest.approx(ref.metrics["makespan"])
        assert e.decisions == ref.metrics["decisions"]


def test_dagger_executes_the_policy_and_records_the_teacher(monkeypatch):
    """--bc-beta 0: every executed action is the policy's own (the episodes are exactly the
    policy's greedy run), and every recorded action is the teacher's label at that state."""
    from hetuav_ros.planners.simple import GreedyPlanner
    from hetuav_ros.training import rollout

    labels: list[int] = []

    class Recording(GreedyPlanner):
        def decide(self, view):
            a = super().decide(view)
            labels.append(a)
            return a

    monkeypatch.setattr(rollout, "planner_teacher", lambda spec: Recording())
    cfg = small_cfg("--scenarios", "S1")
    torch.manual_seed(3)
    m = ActorCritic(cfg.model_config())
    episodes = [("S1", 11), ("S1", 12)]
    own = RolloutWorker(m.cfg, ["S1"], [1.0], 0, envs=2)
    own.set_weights(model_weights(m))
    ref = own.collect(0, -0.5, greedy=True, episodes=episodes)
    dag = RolloutWorker(m.cfg, ["S1"], [1.0], 0, envs=2, teacher="greedy")
    dag.set_weights(model_weights(m))
    got = dag.collect(0, -0.5, greedy=True, episodes=episodes, teacher_p=0.0)
    by_seed = {e.seed: e for e in ref}
    recorded = []
    for e in got:
        r = by_seed[e.seed]
        assert e.metrics["makespan"] == pytest.approx(r.metrics["makespan"])
        assert [len(s) for s in e.sequences] == [len(s) for s in r.sequences]
        recorded += [d.action for s in e.sequences for d in s]
    assert sorted(recorded) == sorted(labels) and len(labels) == sum(e.decisions for e in got)
    own_actions = [d.action for e in ref for s in e.sequences for d in s]
    assert sorted(recorded) != sorted(own_actions), "an untrained policy and greedy should disagree somewhere"


def test_rollout_teacher_labels_and_executes_the_improved_policy():
    """--bc-teacher rollout: with k=1 the teacher is greedy inference (same episode, same labels);
    with k=2 the executed episode is never worse than greedy (cost improvement), and every
    label is legal at its state."""
    cfg = small_cfg("--scenarios", "S1")
    torch.manual_seed(5)
    m = ActorCritic(cfg.model_config())
    episodes = [("S1", 21)]

    def run(teacher):
        w = RolloutWorker(m.cfg, ["S1"], [1.0], 0, envs=1, teacher=teacher)
        w.set_weights(model_weights(m))
        return w.collect(0, -0.5, greedy=True, episodes=episodes)[0]

    ref, k1, k2 = run(None), run("rollout:k=1"), run("rollout:k=2,boost=4")
    acts = lambda e: [d.action for s in e.sequences for d in s]  # noqa: E731
    assert k1.metrics["makespan"] == ref.metrics["makespan"] and acts(k1) == acts(ref)
    assert k2.metrics["reward"] >= ref.metrics["reward"] - 1e-9
    assert all(d.frame.legal[d.action] for s in k2.sequences for d in s)
    # a changed label (and only one) carries the boost; with a better mission some label changed
    weights = [d.weight for s in k2.sequences for d in s]
    assert set(weights) <= {1.0, 4.0} and all(d.weight == 1.0 for s in k1.sequences for d in s)
    if k2.metrics["reward"] > ref.metrics["reward"] + 1e-9:
        assert 4.0 in weights


def test_imitation_loss_weights_each_label():
    cfg = small_cfg("--scenarios", "S1")
    m, eps = collect(cfg, 60)
    chunks = ppo.make_chunks(ppo.compute_gae(eps, 0.99, 1.0, 0.1, use_values=False), 32)
    mb = ppo.collate_chunks([c for c in chunks if c[0] == "S1"][:4])
    logp, _, _ = ppo.policy_terms(m, mb)
    w = torch.ones_like(logp)
    w[0] = 5.0
    mb["weight"] = w
    _, st = ppo.bc_loss(m, mb, cfg)
    want = float(-(w * logp).sum() / w.sum())
    assert st["losses/bc_ce"] == pytest.approx(want, rel=1e-5) and want != pytest.approx(float(-logp.mean()))


def test_minibatches_are_whole_chunks_of_one_scenario():
    cfg = small_cfg("--scenarios", "S1,S2", "--seq-len", "2")
    _, eps = collect(cfg, 200)
    chunks = ppo.make_chunks(ppo.compute_gae(eps, 0.99, 0.95, 0.1), 2)
    assert all(1 <= len(c[1]) <= 2 for c in chunks)
    mbs = ppo.make_minibatches(chunks, 64, np.random.default_rng(0))
    assert sum(len(mb) for mb in mbs) == len(chunks)
    assert all(len({c[0] for c in mb}) == 1 for mb in mbs)


def test_rollback_penalty_decays_from_start_to_end():
    cfg = small_cfg()
    vals = [ppo.rollback_penalty(cfg, u) for u in (0, 10, 100, 10_000)]
    assert vals[0] == pytest.approx(-0.5) and vals[-1] == pytest.approx(-0.1, abs=1e-6)
    assert vals == sorted(vals)


def test_config_parsing():
    cfg = ppo.parse_args(["--scenarios", "S1,S3", "--no-cct", "--buffer-size", "512", "--total-steps", "2048"])
    assert cfg.scenario_list == ("S1", "S3") and not cfg.cct and cfg.num_updates == 4
    assert {"scenarios", "cct", "buffer_size", "total_steps"} == set(cfg.given)
    d = ppo.TrainConfig().to_dict()
    assert d["gamma"] == 0.99 and d["gae_lambda"] == 0.95 and d["clip_coef"] == 0.2 and d["buffer_size"] == 2048
    assert d["update_epochs"] == 4 and d["minibatch_size"] == 64 and d["vf_coef"] == 0.5 and d["ent_coef"] == 0.01
    assert d["max_grad_norm"] == 100 and d["learning_rate"] == 3e-4
    assert d["penalty_start"] == -0.5 and d["penalty_end"] == -0.1
    with pytest.raises(InputError):
        ppo.parse_args(["--scenarios", "S9"])
    with pytest.raises(InputError, match="--bc-teacher.*n_gen = 0"):
        ppo.parse_args(["--bc-updates", "1", "--bc-teacher", "online:ga:n_gen=0"])
    with pytest.raises(InputError, match="--bc-teacher.*online:ga"):  # an offline planner teaches through online:
        ppo.parse_args(["--bc-updates", "1", "--bc-teacher", "ga"])
    with pytest.raises(InputError, match="--bc-teacher.*k must be"):
        ppo.parse_args(["--bc-updates", "1", "--bc-teacher", "rollout:k=0"])
    assert ppo.parse_args(["--bc-updates", "1", "--bc-teacher", "rollout:k=3,min_prob=0.02"]).bc_teacher.startswith("rollout")
    with pytest.raises(InputError, match="--bc-beta"):
        ppo.parse_args(["--bc-beta", "1.5"])
    with pytest.raises(InputError, match="--obs-version"):
        ppo.parse_args(["--obs-version", "3"])
    with pytest.raises(InputError, match="--n-heads"):
        ppo.parse_args(["--d-model", "30", "--n-heads", "8"])
    assert ppo.main(["--scenarios", "S9"]) == 2
    for f in ppo.fields(ppo.TrainConfig):
        assert f.metadata.get("help"), f.name


def test_smoke_run_and_resume(tmp_path):
    """A few hundred decisions: imitation round, PPO updates, logs, curve, checkpoints; then resume."""
    args = SMALL + ["--run-dir", str(tmp_path), "--exp-name", "smoke", "--scenarios", "S1", "--total-steps", "300",
                    "--buffer-size", "150", "--bc-updates", "1", "--bc-epochs", "1", "--eval-every", "1",
                    "--eval-episodes", "1", "--save-every", "1", "--envs-per-worker", "2", "--no-progress"]
    assert ppo.main(args) == 0
    run = tmp_path / "smoke"
    for name in ("checkpoint.npz", "policy.npz", "best.npz", "progress.csv", "learning_curve.png", "config.json"):
        assert (run / name).is_file(), name
    rows = list(csv.DictReader(open(run / "progress.csv")))
    assert [r["phase"] for r in rows] == ["bc1", "ppo", "ppo"]
    for key in ("charts/episodic_return", "charts/makespan", "charts/success", "losses/policy", "losses/value",
                "losses/entropy", "losses/approx_kl"):
        assert rows[-1][key] != "", key
    ck = load_checkpoint(run / "checkpoint.npz")
    assert ck.state["update"] == 2 and ck.optimizer is not None and ck.train["scenarios"] == "S1"
    assert ck.model.d_model == 32
    step = ck.optimizer["step"]
    assert load_checkpoint(run / "policy.npz").optimizer is None
    # resume: one more update, same run folder, log appended, optimizer state carried on
    assert ppo.main(["--resume", str(run / "checkpoint.npz"), "--total-steps", "450", "--no-progress"]) == 0
    ck2 = load_checkpoint(run / "checkpoint.npz")
    assert ck2.state["update"] == 3 and ck2.optimizer["step"] > step
    rows = list(csv.DictReader(open(run / "progress.csv")))
    assert [r["update"] for r in rows] == ["0", "1", "2", "3"]


def test_worker_processes_feed_the_learner():
    cfg = small_cfg("--scenarios", "S1", "--num-workers", "1", "--envs-per-worker", "2")
    m = ActorCritic(cfg.model_config())
    pool = ppo.WorkerPool(cfg, m.cfg)
    try:
        eps = pool.collect(model_weights(m), 50, -0.5)
    finally:
        pool.close()
    assert sum(e.decisions for e in eps) >= 50 and all(e.metrics["success_rate"] >= 0 for e in eps)


def test_eta_reaches_every_episode_of_the_run():
    """--eta (Equation 4, the wastage of a task not done) is the simulator's eta in the
    training episodes and the validation episodes; the paper's 10 by default."""
    assert ppo.TrainConfig().eta == 10.0 and ppo.TrainConfig().sim_config().eta == 10.0
    cfg = small_cfg("--scenarios", "S1", "--eta", "5", "--envs-per-worker", "2", "--eval-episodes", "1")
    assert cfg.eta == 5.0 and "eta" in cfg.given
    m = ActorCritic(cfg.model_config())
    pool = ppo.WorkerPool(cfg, m.cfg)
    eps = pool.collect(model_weights(m), 20, -0.5)
    pool.evaluate(model_weights(m), ppo.validation_episodes(cfg))
    assert pool.local[None].sim_config.eta == 5.0 and pool.local["eval"].sim_config.eta == 5.0
    for e in eps:  # the reward is -T - W with this W
        n = len(e.sequences)
        total = sum(d.reward for s in e.sequences for d in s)
        R = -e.metrics["makespan"] - e.metrics["ability_wastage"]
        np.testing.assert_allclose(total, n * R - 0.5 * e.metrics["rollbacks"], rtol=1e-9, atol=1e-9)
    with pytest.raises(InputError, match="--eta"):
        ppo.parse_args(["--eta", "-1"])


@pytest.mark.parametrize("flags", [["--no-use-lstm"], ["--no-use-attention"], ["--no-cct"]])
def test_ablations_train_from_the_same_command(flags):
    cfg = small_cfg("--scenarios", "S1", "--envs-per-worker", "2", *flags)
    mc = cfg.model_config()
    assert mc.use_lstm == ("--no-use-lstm" not in flags) and mc.use_attention == ("--no-use-attention" not in flags)
    m = ActorCritic(mc)
    pool = ppo.WorkerPool(cfg, mc)
    eps = pool.collect(model_weights(m), 40, -0.5)
    if "--no-cct" in flags:
        assert pool.local[None].sim_config.cct is False
    chunks = ppo.make_chunks(ppo.compute_gae(eps, cfg.gamma, cfg.gae_lambda, cfg.reward_scale), cfg.seq_len)
    opt = torch.optim.Adam(m.parameters(), lr=cfg.learning_rate)
    st = ppo.optimise(m, opt, chunks, cfg, np.random.default_rng(0), ppo.ppo_loss, epochs=1)
    assert np.isfinite(st["losses/total"])


def test_init_from_loads_the_weights_and_refuses_another_model(tmp_path):
    """``--init-from`` (training/checkpoints.py): the run starts from the file's weights; a
    file of another model size is refused with InputError naming --init-from."""
    import torch

    from hetuav_ros.training import checkpoints

    cfg = small_cfg()
    src = ActorCritic(cfg.model_config())
    checkpoints.save_run(tmp_path, src, torch.optim.Adam(src.parameters()), cfg, {"update": 0})
    init = small_cfg("--init-from", str(tmp_path / "policy.npz"))
    model = ActorCritic(init.model_config())
    checkpoints.load_weights(init, model, torch.optim.Adam(model.parameters()), None)
    for k, v in model_weights(src).items():
        np.testing.assert_array_equal(model_weights(model)[k], v)
    other = ppo.parse_args(["--d-model", "16", "--n-heads", "4", "--ff-hidden", "48",
                            "--init-from", str(tmp_path / "policy.npz")])
    bigger = ActorCritic(other.model_config())
    with pytest.raises(InputError, match="init-from"):
        checkpoints.load_weights(other, bigger, torch.optim.Adam(bigger.parameters()), None)
