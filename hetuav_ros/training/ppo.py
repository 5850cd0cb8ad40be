"""Recurrent multi-agent PPO for the section 4.3 network (paper 4.4, hyper-parameters of 5.1).

CleanRL-style, one file, top to bottom: config -> seeding -> workers -> (imitation warm
start) -> loop {rollout, GAE, minibatch epochs, logging, checkpoint}.

- Shared parameters: every UAV of every episode is one agent of ONE network; each UAV
  keeps its own LSTM state (h, c), reset at the episode start.
- Rollouts (``rollout.py``, torch-free numpy forward, batched over the UAVs deciding in
  ``envs_per_worker`` lockstep episodes) run in ``num_workers`` worker processes
  (multiprocessing, synchronous: all collect with the same weights, then one update),
  or in the learner process when ``num_workers = 0``. Whole episodes: a buffer holds at
  least ``buffer_size`` decisions.
- Reward (per UAV decision): the episode reward R = -T - W (Equation 2) on each UAV's
  LAST decision, plus the CCT rollback penalty on the decision that chose the task it
  rolled back from; the penalty decays exponentially from ``penalty_start`` to
  ``penalty_end`` (time constant ``penalty_decay_updates`` updates). Rewards are
  multiplied by ``reward_scale`` before GAE (values live in that scale).
- GAE per UAV sequence (gamma, lambda), terminal after the UAV's last decision (a
  timeout is terminal too: R already charges it).
- Recurrent PPO: each UAV sequence is cut into chunks of at most ``seq_len`` decisions;
  the LSTM state stored at each decision gives each chunk its initial state, and the
  update re-runs the LSTM over the whole chunk from it. Minibatches are whole chunks of
  one scenario (same sizes, no padding of rows), about ``minibatch_size`` decisions each.
- Loss (Equation 19): clipped surrogate + vf_coef * value MSE - ent_coef * entropy
  (entropy over the legal actions); gradient norm clipped at ``max_grad_norm``; Adam.
- Logs (``runs/<exp_name>/progress.csv``, stable names): charts/episodic_return,
  charts/makespan, charts/success, charts/makespan_<S>, charts/eval_makespan_<S>,
  losses/policy, losses/value, losses/entropy, losses/approx_kl, losses/clipfrac, ...;
  ``learning_curve.png`` redrawn at each checkpoint.
- Checkpoints (``checkpoint.py`` format: weights + model dims + this config + Adam
  state + progress; resuming, ``--init-from`` and saving live in ``checkpoints.py``)
  every ``save_every`` updates to ``runs/<exp_name>/checkpoint.npz``
  (and ``policy.npz``, the weights alone); ``--resume`` continues from one.
- Imitation warm start (optional, ``bc_updates`` > 0): behaviour cloning of the greedy
  planner's decisions (cross-entropy) with the critic fitted to the discounted returns
  of those episodes, before PPO; the policy is then trained with this PPO.

Scaling past one machine: see docs/POLICY.md (Ray actors wrapping ``RolloutWorker``,
or torch.distributed with gloo); the worker protocol here is already "weights in,
episodes out", so either engine replaces ``WorkerPool`` without touching the update.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import multiprocessing as mp
import sys
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..core.config import SimConfig
from ..core.errors import InputError
from ..core.generator import FLEETS, SCENARIOS, generate_scenario
from ..core.testsets import TRAINING_SEED_LIMIT
from ..options import add_dataclass_options
from ..policy.network import ActorCritic, model_weights
from ..policy.spec import ModelConfig
from . import checkpoints
from .improve import check_teacher
from .rollout import Episode, RolloutWorker, worker_main


def _f(default, help: str, **kw):
    return field(default=default, metadata={"help": help, **kw})


@dataclass
class TrainConfig:
    """Everything a training run depends on; stored in every checkpoint."""

    exp_name: str = _f("ppo", "run name: outputs go to <run_dir>/<exp_name>/")
    run_dir: str = _f("runs", "parent folder of the runs")
    seed: int = _f(1, "seed of torch, the episode draws and the sampling")
    scenarios: str = _f("S1,S2", "training scenario mix, comma separated (S1..S4, SP)")
    fleet: str = _f("", "fleet family of every training instance: paper, specialists or mixed (docs/INSTANCES.md); "
                        "empty = each scenario's own (paper for S1..S4, specialists for SP)")
    scenario_weights: str = _f("", "relative weights of the scenarios, comma separated (default: equal)")
    total_steps: int = _f(2_000_000, "PPO decisions to collect in all (imitation not counted)")
    buffer_size: int = _f(2048, "decisions per update (whole episodes: at least this many)")
    update_epochs: int = _f(4, "passes over the buffer per update (K)")
    minibatch_size: int = _f(64, "decisions per minibatch (whole sequence chunks)")
    seq_len: int = _f(32, "longest sequence chunk re-run through the LSTM in the update")
    learning_rate: float = _f(3e-4, "Adam learning rate")
    anneal_lr: bool = _f(False, "anneal the learning rate linearly to 0")
    gamma: float = _f(0.99, "discount per decision")
    gae_lambda: float = _f(0.95, "GAE lambda")
    clip_coef: float = _f(0.2, "PPO clip epsilon")
    clip_vloss: bool = _f(False, "clip the value loss like the policy ratio")
    norm_adv: bool = _f(True, "normalise advantages per minibatch")
    ent_coef: float = _f(0.01, "entropy weight c_H")
    vf_coef: float = _f(0.5, "value loss weight c_V")
    max_grad_norm: float = _f(100.0, "gradient clipping norm")
    target_kl: float = _f(0.0, "stop the epochs of an update early above this approx KL (0 = never)")
    reward_scale: float = _f(0.1, "rewards are multiplied by this before GAE (values are in this scale)")
    penalty_start: float = _f(-0.5, "CCT rollback penalty at the start")
    penalty_end: float = _f(-0.1, "CCT rollback penalty it decays to")
    penalty_decay_updates: float = _f(200.0, "time constant of the exponential penalty decay, in updates")
    cct: bool = _f(True, "CCT on; False = the w/o CCT ablation")
    eta: float = _f(10.0, "wastage of a task not done, in the reward's W (Equation 4; the simulator's SimConfig.eta)")
    use_lstm: bool = _f(True, "False = the w/o LSTM ablation")
    use_attention: bool = _f(True, "False = the w/o Attention ablation")
    d_model: int = _f(128, "embedding size d")
    n_heads: int = _f(8, "attention heads")
    ff_hidden: int = _f(256, "gated feed-forward width")
    n_layers: int = _f(1, "self-attention blocks per encoder")
    d_max: int = _f(8, "most skills the policy handles (padding)")
    obs_version: int = _f(2, "network input layout (policy/features.py): 2 = with the UAVs' targets and the "
                             "tasks' gathering times, 1 = the layout of the policies trained before them")
    num_workers: int = _f(0, "rollout worker processes (0 = collect in the learner process)")
    envs_per_worker: int = _f(8, "episodes each collector runs in lockstep (batched forward)")
    torch_threads: int = _f(1, "torch intra-op threads of the learner")
    save_every: int = _f(10, "checkpoint (and redraw the curve) every this many updates")
    eval_every: int = _f(5, "greedy evaluation on fixed validation seeds every this many updates (0 = never)")
    eval_episodes: int = _f(16, "validation episodes per scenario (training seeds 900000+k, never test seeds)")
    bc_updates: int = _f(0, "imitation warm start: rounds of teacher data (buffer_size decisions each)")
    bc_epochs: int = _f(4, "passes over each imitation round")
    bc_teacher: str = _f("greedy", "teacher imitated in the warm start, a planner spec NAME[:KEY=VALUE,...]: an "
                                   "online planner (greedy, policy:...), an offline planner's plan followed under "
                                   "the online rules (online:ga:n_gen=10; online:cache=DIR:ga:n_gen=10 keeps its "
                                   "plans in DIR), or rollout:k=K,min_prob=P,boost=B: the current policy improved "
                                   "by playing out its top-k actions greedily (training.improve)")
    bc_beta: float = _f(1.0, "imitation rounds: probability that a decision executes the teacher's action; "
                             "otherwise the policy's own sampled action is executed and the teacher's is still "
                             "the label (DAgger); 1 = plain behaviour cloning")
    init_from: str = _f("", "start from the weights of this policy file (no optimizer state)")
    resume: str = _f("", "resume this checkpoint (weights, optimizer, progress, config)")
    progress: bool = _f(True, "tqdm progress bar")

    # derived (filled by finish())
    scenario_list: tuple = _f((), "derived: parsed scenarios", derived=True)
    weight_list: tuple = _f((), "derived: parsed weights", derived=True)
    num_updates: int = _f(0, "derived: total_steps // buffer_size", derived=True)
    given: tuple = _f((), "derived: fields given on the command line (they override a resumed config)", derived=True)

    def finish(self) -> "TrainConfig":
        sc = tuple(s.strip() for s in self.scenarios.split(",") if s.strip())
        for s in sc:
            if s not in SCENARIOS:
                raise InputError("--scenarios", s, f"unknown scenario; known: {', '.join(SCENARIOS)}")
        if not sc:
            raise InputError("--scenarios", self.scenarios, "give at least one scenario")
        if self.fleet:
            if self.fleet not in FLEETS:
                raise InputError("--fleet", self.fleet, f"unknown fleet family; known: {', '.join(FLEETS)}")
            for s in sc:  # a family that does not fit a scenario's sizes fails here, not in a worker
                try:
                    generate_scenario(s, 0, fleet=self.fleet)
                except InputError as e:
                    raise InputError("--fleet", self.fleet, f"does not fit scenario {s}: {e.reason}") from None
        if self.scenario_weights:
            w = tuple(float(x) for x in self.scenario_weights.split(","))
            if len(w) != len(sc) or min(w) < 0 or sum(w) <= 0:
                raise InputError("--scenario-weights", self.scenario_weights, f"need {len(sc)} weights >= 0, not all 0")
        else:
            w = (1.0,) * len(sc)
        for name in ("buffer_size", "update_epochs", "minibatch_size", "seq_len", "envs_per_worker", "save_every"):
            if getattr(self, name) < 1:
                raise InputError(f"--{name.replace('_', '-')}", getattr(self, name), "must be >= 1")
        try:  # a bad simulator setting fails here, not in a worker
            self.sim_config()
        except InputError as e:
            raise InputError("--" + e.field.removeprefix("sim."), e.value, e.reason) from None
        if not 0.0 <= self.bc_beta <= 1.0:
            raise InputError("--bc-beta", self.bc_beta, "a probability: must be in [0, 1]")
        if self.bc_updates > 0:
            try:  # a bad teacher fails here, not after the first rollout
                check_teacher(self.bc_teacher)
            except InputError as e:
                raise InputError("--bc-teacher", self.bc_teacher, str(e)) from None
        try:  # bad model dimensions fail here, before the run folder is made
            self.model_config()
        except InputError as e:
            flag = "--" + e.field.removeprefix("model.").replace("_", "-")
            raise InputError(flag, e.value, e.reason) from None
        self.scenario_list, self.weight_list = sc, w
        self.num_updates = max(1, self.total_steps // self.buffer_size)
        return self

    def sim_config(self) -> SimConfig:
        """The simulator's rules of every training and validation episode."""
        return SimConfig(cct=self.cct, eta=self.eta)

    def model_config(self) -> ModelConfig:
        return ModelConfig(d_model=self.d_model, n_heads=self.n_heads, ff_hidden=self.ff_hidden,
                           n_layers=self.n_layers, d_max=self.d_max, use_lstm=self.use_lstm,
                           use_attention=self.use_attention, obs_version=self.obs_version)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self) if not f.metadata.get("derived")}


def parse_args(argv: list[str] | None = None) -> TrainConfig:
    """Command line -> TrainConfig: one ``--field-name`` per field (booleans: --x / --no-x)."""
    ap = argparse.ArgumentParser(prog="hetuav train", description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_dataclass_options(ap, TrainConfig)
    ns = ap.parse_args(argv)
    # Which fields were given explicitly (a second parse with every default suppressed).
    probe = argparse.ArgumentParser(add_help=False, argument_default=argparse.SUPPRESS)
    for a in ap._actions:
        if a.option_strings and a.dest != "help":
            kw = {"action": argparse.BooleanOptionalAction} if isinstance(a, argparse.BooleanOptionalAction) else {"type": a.type}
            probe.add_argument(*a.option_strings, dest=a.dest, **kw)
    given = tuple(sorted(vars(probe.parse_known_args(argv)[0])))
    return TrainConfig(**vars(ns), given=given).finish()


def rollback_penalty(cfg: TrainConfig, update: int) -> float:
    """CCT penalty at ``update``: penalty_end + (start - end) * exp(-update / decay)."""
    return cfg.penalty_end + (cfg.penalty_start - cfg.penalty_end) * math.exp(-update / cfg.penalty_decay_updates)


# ---------------------------------------------------------------------- rollout workers
class WorkerPool:
    """``num_workers`` processes (spawned: no torch in them) or one in-process collector."""

    def __init__(self, cfg: TrainConfig, model: ModelConfig):
        self.cfg, self.model = cfg, model
        self.local: dict[Any, RolloutWorker] = {}
        self.procs, self.conns = [], []
        if cfg.num_workers > 0:
            ctx = mp.get_context("spawn")
            for k in range(cfg.num_workers):
                parent, child = ctx.Pipe()
                p = ctx.Process(target=worker_main, daemon=True,
                                args=(child, model.to_dict(), list(cfg.scenario_list), list(cfg.weight_list),
                                      cfg.seed * 1000 + k + 1, cfg.envs_per_worker, cfg.cct, cfg.fleet or None,
                                      cfg.eta))
                p.start()
                self.procs.append(p)
                self.conns.append(parent)

    def collect(self, weights: dict[str, np.ndarray], min_decisions: int, penalty: float,
                teacher: str | None = None, teacher_p: float = 1.0) -> list[Episode]:
        if not self.procs:
            if teacher not in self.local:
                self.local[teacher] = RolloutWorker(self.model, self.cfg.scenario_list, self.cfg.weight_list,
                                                    self.cfg.seed * 1000 + 7 * len(self.local), self.cfg.envs_per_worker,
                                                    self.cfg.cct, teacher, self.cfg.fleet or None,
                                                    self.cfg.eta)
            w = self.local[teacher]
            w.set_weights(weights)
            return w.collect(min_decisions, penalty, teacher_p=teacher_p)
        share = -(-min_decisions // len(self.conns))
        for c in self.conns:
            c.send(("collect", (weights, share, penalty, teacher, teacher_p)))
        out: list[Episode] = []
        for c in self.conns:
            got = c.recv()
            if isinstance(got, Exception):
                raise got
            out.extend(got)
        return out

    def evaluate(self, weights, episodes: list[tuple[str, int]]) -> list[Episode]:
        w = self.local.get("eval")
        if w is None:
            w = self.local["eval"] = RolloutWorker(self.model, self.cfg.scenario_list, self.cfg.weight_list, 0,
                                                   self.cfg.envs_per_worker, self.cfg.cct,
                                                   fleet=self.cfg.fleet or None, eta=self.cfg.eta)
        w.set_weights(weights)
        return w.collect(0, 0.0, greedy=True, episodes=episodes)

    def close(self) -> None:
        for c in self.conns:
            try:
                c.send(("close", None))
            except OSError:
                pass
        for p in self.procs:
            p.join(timeout=5)


# ---------------------------------------------------------------------- advantages and batches
def compute_gae(episodes: list[Episode], gamma: float, lam: float, reward_scale: float,
                use_values: bool = True) -> list[tuple[str, list, np.ndarray, np.ndarray]]:
    """Per UAV sequence: (scenario, decisions, advantages, returns). Terminal after the last decision.

    ``use_values=False`` with lam = 1 gives plain discounted returns (imitation targets).
    """
    out = []
    for ep in episodes:
        for seq in ep.sequences:
            if not seq:
                continue
            T = len(seq)
            r = np.array([d.reward for d in seq], dtype=np.float64) * reward_scale
            v = np.array([d.value for d in seq], dtype=np.float64) if use_values else np.zeros(T)
            adv = np.zeros(T)
            gae = 0.0
            for t in reversed(range(T)):
                nv = v[t + 1] if t + 1 < T else 0.0
                delta = r[t] + gamma * nv - v[t]
                gae = delta + gamma * lam * gae
                adv[t] = gae
            out.append((ep.scenario, seq, adv, adv + v))
    return out


def make_chunks(seqs, seq_len: int):
    """Cut sequences into chunks of <= seq_len decisions: (scenario, decisions, adv, ret)."""
    chunks = []
    for sc, seq, adv, ret in seqs:
        for s in range(0, len(seq), seq_len):
            chunks.append((sc, seq[s:s + seq_len], adv[s:s + seq_len], ret[s:s + seq_len]))
    return chunks


def make_minibatches(chunks, minibatch_size: int, rng: np.random.Generator):
    """Shuffled minibatches of whole chunks of one scenario, ~minibatch_size decisions each."""
    by_sc: dict[str, list] = {}
    for k in rng.permutation(len(chunks)):
        by_sc.setdefault(chunks[k][0], []).append(chunks[k])
    mbs = []
    for group in by_sc.values():
        cur, n = [], 0
        for ch in group:
            cur.append(ch)
            n += len(ch[1])
            if n >= minibatch_size:
                mbs.append(cur)
                cur, n = [], 0
        if cur:
            mbs.append(cur)
    return [mbs[k] for k in rng.permutation(len(mbs))]


def collate_chunks(chunks) -> dict[str, torch.Tensor]:
    """Chunks (one scenario) -> flat frames (M, ...) in (b, t) order + valid (B, T) + stored states."""
    B = len(chunks)
    T = max(len(c[1]) for c in chunks)
    decs = [d for c in chunks for d in c[1]]
    fr = [d.frame for d in decs]
    P = max(f.tasks.shape[0] for f in fr)
    N = max(f.uavs.shape[0] for f in fr)
    M = len(fr)
    tasks = np.zeros((M, P, fr[0].tasks.shape[1]), dtype=np.float32)
    uavs = np.zeros((M, N, fr[0].uavs.shape[1]), dtype=np.float32)
    tv = np.zeros((M, P), dtype=bool)
    uv = np.zeros((M, N), dtype=bool)
    legal = np.zeros((M, P), dtype=bool)
    for k, f in enumerate(fr):
        p1, n = f.tasks.shape[0], f.uavs.shape[0]
        tasks[k, :p1], uavs[k, :n] = f.tasks, f.uavs
        tv[k, :p1], uv[k, :n], legal[k, :p1] = f.task_valid, f.uav_valid, f.legal
    valid = np.zeros((B, T), dtype=bool)
    for b, c in enumerate(chunks):
        valid[b, :len(c[1])] = True
    t = torch.from_numpy
    return {
        "inputs": {"tasks": t(tasks), "uavs": t(uavs), "task_valid": t(tv), "uav_valid": t(uv), "legal": t(legal),
                   "me": torch.tensor([f.me for f in fr], dtype=torch.long)},
        "valid": t(valid),
        "h0": t(np.stack([c[1][0].h for c in chunks])), "c0": t(np.stack([c[1][0].c for c in chunks])),
        "actions": torch.tensor([d.action for d in decs], dtype=torch.long),
        "logp": torch.tensor([d.logp for d in decs], dtype=torch.float32),
        "values": torch.tensor([d.value for d in decs], dtype=torch.float32),
        "adv": t(np.concatenate([c[2] for c in chunks]).astype(np.float32)),
        "ret": t(np.concatenate([c[3] for c in chunks]).astype(np.float32)),
        "weight": torch.tensor([d.weight for d in decs], dtype=torch.float32),
    }


def policy_terms(model: ActorCritic, mb: dict[str, torch.Tensor]):
    """Re-run the minibatch from its stored initial states: (logp of the taken actions, entropy, values)."""
    logits, values, _ = model(mb["inputs"], (mb["h0"], mb["c0"]), mb["valid"])   # (M, P), (M,)
    logp_all = torch.log_softmax(logits, -1)
    legal = mb["inputs"]["legal"]
    p = logp_all.exp()
    entropy = -(p * logp_all.masked_fill(~legal, 0.0)).sum(-1)                     # (M,)
    newlogp = logp_all.gather(1, mb["actions"][:, None])[:, 0]                      # (M,)
    return newlogp, entropy, values


def ppo_loss(model: ActorCritic, mb: dict[str, torch.Tensor], cfg: TrainConfig):
    """Equation 19 on one minibatch; returns (loss, stats dict)."""
    newlogp, entropy, newvalue = policy_terms(model, mb)
    logratio = newlogp - mb["logp"]
    ratio = logratio.exp()
    with torch.no_grad():
        approx_kl = ((ratio - 1) - logratio).mean()
        clipfrac = ((ratio - 1.0).abs() > cfg.clip_coef).float().mean()
    adv = mb["adv"]
    if cfg.norm_adv and adv.numel() > 1:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg_loss = torch.max(-adv * ratio, -adv * torch.clamp(ratio, 1 - cfg.clip_coef, 1 + cfg.clip_coef)).mean()
    if cfg.clip_vloss:
        v_clipped = mb["values"] + torch.clamp(newvalue - mb["values"], -cfg.clip_coef, cfg.clip_coef)
        v_loss = 0.5 * torch.max((newvalue - mb["ret"]) ** 2, (v_clipped - mb["ret"]) ** 2).mean()
    else:
        v_loss = 0.5 * ((newvalue - mb["ret"]) ** 2).mean()
    ent = entropy.mean()
    loss = pg_loss - cfg.ent_coef * ent + cfg.vf_coef * v_loss
    return loss, {"losses/policy": pg_loss.item(), "losses/value": v_loss.item(), "losses/entropy": ent.item(),
                  "losses/approx_kl": approx_kl.item(), "losses/clipfrac": clipfrac.item(), "losses/total": loss.item()}


def bc_loss(model: ActorCritic, mb: dict[str, torch.Tensor], cfg: TrainConfig):
    """Imitation: cross-entropy on the teacher's actions (weighted by each decision's label
    weight) + vf_coef * value MSE to the returns."""
    newlogp, entropy, newvalue = policy_terms(model, mb)
    w = mb["weight"]
    ce = -(w * newlogp).sum() / w.sum()
    v_loss = 0.5 * ((newvalue - mb["ret"]) ** 2).mean()
    loss = ce + cfg.vf_coef * v_loss
    return loss, {"losses/bc_ce": ce.item(), "losses/value": v_loss.item(), "losses/entropy": entropy.mean().item()}


def optimise(model, optimizer, chunks, cfg: TrainConfig, rng, loss_fn, epochs: int) -> dict[str, float]:
    """``epochs`` passes of minibatch gradient steps; mean stats of the last epoch."""
    stats: dict[str, list[float]] = {}
    for epoch in range(epochs):
        stats = {}
        for mb_chunks in make_minibatches(chunks, cfg.minibatch_size, rng):
            mb = collate_chunks(mb_chunks)
            loss, st = loss_fn(model, mb, cfg)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm)
            optimizer.step()
            for k, v in st.items():
                stats.setdefault(k, []).append(v)
        if cfg.target_kl > 0 and "losses/approx_kl" in stats and np.mean(stats["losses/approx_kl"]) > cfg.target_kl:
            break
    return {k: float(np.mean(v)) for k, v in stats.items()}


# ---------------------------------------------------------------------- model selection
def validation_score(row: dict[str, Any], scenarios) -> float:
    """Model selection: mean over scenarios of the greedy validation makespan, + 100 per missed task share."""
    return float(np.mean([row[f"charts/eval_makespan_{s}"] + 100.0 * (1.0 - row[f"charts/eval_success_{s}"])
                          for s in scenarios]))


# ---------------------------------------------------------------------- logging
class CsvLog:
    """Append-only CSV with a fixed header (columns added later are refused: fixed metric names)."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = path, columns
        new = not path.exists()
        self.f = open(path, "a", newline="")
        self.w = csv.DictWriter(self.f, fieldnames=columns, extrasaction="ignore")
        if new:
            self.w.writeheader()

    def write(self, row: dict[str, Any]) -> None:
        self.w.writerow({k: row.get(k, "") for k in self.columns})
        self.f.flush()

    def close(self) -> None:
        self.f.close()


def plot_curve(csv_path: Path, png_path: Path) -> None:
    """Learning curve: training return and makespan (per scenario) and greedy validation makespan."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..core.files import open_text

    with open_text(csv_path, "results", field="progress.csv") as f:  # the bounded reader: regular files only
        rows = list(csv.DictReader(f))
    if not rows:
        return
    # x: PPO update; imitation rounds at -K..-1 (they collect no PPO decisions)
    nbc = sum(1 for r in rows if r["phase"].startswith("bc"))
    k = iter(range(-nbc, 0))
    x = np.array([float(next(k)) if r["phase"].startswith("bc") else float(r["update"]) for r in rows])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))

    def series(key):
        v = np.array([float(r[key]) if r.get(key) not in (None, "") else np.nan for r in rows])
        return v

    axes[0].plot(x, series("charts/episodic_return"), label="episodic return (per UAV, unscaled)")
    axes[0].set_title("training return")
    for k in rows[0]:
        if k.startswith("charts/makespan_"):
            axes[1].plot(x, series(k), label=k.split("_")[-1])
        if k.startswith("charts/eval_makespan_"):
            s = series(k)
            m = ~np.isnan(s)
            axes[2].plot(x[m], s[m], marker="o", label=k.split("_")[-1])
        if k.startswith("charts/greedy_baseline_"):
            s = series(k)
            m = ~np.isnan(s)
            if m.any():
                axes[2].axhline(s[m][-1], linestyle="--", color="gray", linewidth=0.8)
    axes[1].set_title("training makespan (executed: sampled, or the teacher's)")
    axes[2].set_title("validation makespan (greedy; dashed: greedy planner)")
    for ax in axes:
        ax.set_xlabel("update (negative: imitation rounds)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    from ..core.atomic import replacing

    try:
        with replacing(png_path, suffix=".png") as tmp:  # all or nothing; an existing chart keeps its mode
            fig.savefig(tmp, dpi=80)
    finally:
        plt.close(fig)


def _episode_stats(episodes: list[Episode], scenarios) -> dict[str, float]:
    out: dict[str, float] = {}
    if not episodes:
        return out
    # per-UAV return = sum of the rewards of its decisions (unscaled), averaged over UAVs and episodes
    out["charts/episodic_return"] = float(np.mean([np.mean([sum(d.reward for d in s) for s in e.sequences if s])
                                                   for e in episodes]))
    out["charts/makespan"] = float(np.mean([e.metrics["makespan"] for e in episodes]))
    out["charts/success"] = float(np.mean([e.metrics["success_rate"] for e in episodes]))
    out["charts/rollbacks"] = float(np.mean([e.metrics["rollbacks"] for e in episodes]))
    out["charts/episodes"] = len(episodes)
    for sc in scenarios:
        ms = [e.metrics["makespan"] for e in episodes if e.scenario == sc]
        if ms:
            out[f"charts/makespan_{sc}"] = float(np.mean(ms))
    return out


def validation_episodes(cfg: TrainConfig) -> list[tuple[str, int]]:
    """Fixed validation episodes: training-range seeds 900000+k (never the test sets' >= 1e6)."""
    eps = [(sc, 900_000 + k) for sc in cfg.scenario_list for k in range(cfg.eval_episodes)]
    assert all(s < TRAINING_SEED_LIMIT for _, s in eps)
    return eps


def greedy_baseline(cfg: TrainConfig) -> dict[str, float]:
    """Mean makespan of the greedy planner on the validation episodes (the bar to beat)."""
    from ..planners import get_planner, run_episode
    out: dict[str, list[float]] = {}
    family = {"fleet": cfg.fleet} if cfg.fleet else {}
    for sc, seed in validation_episodes(cfg):
        sch = run_episode(generate_scenario(sc, seed, **family), get_planner("greedy"), seed=seed)
        out.setdefault(sc, []).append(sch.metrics["makespan"])
    return {f"charts/greedy_baseline_{sc}": float(np.mean(v)) for sc, v in out.items()}


# ---------------------------------------------------------------------- main
RUN_FILES = ("config.json", "progress.csv", "checkpoint.npz", "policy.npz", "best.npz", "learning_curve.png")
"""What a run writes in ``<run_dir>/<exp_name>/``."""


def train(cfg: TrainConfig) -> Path:
    """Run (or resume) training; returns the run folder."""
    # ---- resume: the stored config wins (except the few fields that steer this process)
    cfg, ckpt, start_update, global_step, bc_done = checkpoints.resume(cfg)

    run = Path(cfg.run_dir) / cfg.exp_name
    from ..core.atomic import check_output, write_text_atomic

    for name in RUN_FILES:  # a FIFO, device or socket there is refused before any work (the log's open would block)
        check_output(run / name, "--exp-name")
    run.mkdir(parents=True, exist_ok=True)
    write_text_atomic(run / "config.json", json.dumps(cfg.to_dict(), indent=2) + "\n")

    # ---- seeding
    torch.set_num_threads(cfg.torch_threads)
    try:
        from threadpoolctl import threadpool_limits
        threadpool_limits(cfg.torch_threads, user_api="blas")
    except ImportError:
        pass
    torch.manual_seed(cfg.seed + start_update)
    rng = np.random.default_rng([cfg.seed, start_update])

    # ---- model and optimizer
    mcfg = cfg.model_config()
    model = ActorCritic(mcfg)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate, eps=1e-5, foreach=True)
    checkpoints.load_weights(cfg, model, optimizer, ckpt)  # resumed, or --init-from (widened), or fresh

    metric_cols = (["update", "global_step", "wall_time", "phase", "charts/rollback_penalty", "charts/learning_rate",
                    "charts/sps", "charts/episodic_return", "charts/makespan", "charts/success", "charts/rollbacks",
                    "charts/episodes"]
                   + [f"charts/makespan_{s}" for s in cfg.scenario_list]
                   + [f"charts/eval_makespan_{s}" for s in cfg.scenario_list]
                   + [f"charts/eval_success_{s}" for s in cfg.scenario_list]
                   + [f"charts/greedy_baseline_{s}" for s in cfg.scenario_list] + ["charts/validation_score"]
                   + ["losses/policy", "losses/value", "losses/entropy", "losses/approx_kl", "losses/clipfrac",
                      "losses/bc_ce", "time/rollout_s", "time/update_s"])
    log = CsvLog(run / "progress.csv", metric_cols)
    pool = WorkerPool(cfg, mcfg)
    t_start = time.time() - float(ckpt.state.get("wall_time", 0.0) if ckpt else 0.0)
    baseline = greedy_baseline(cfg) if cfg.eval_every > 0 else {}
    print(f"[train] run {run}  model {mcfg}  updates {start_update}/{cfg.num_updates}  "
          f"greedy planner on validation: {baseline}", flush=True)

    def evaluate() -> dict[str, float]:
        out: dict[str, float] = dict(baseline)
        eps = pool.evaluate(model_weights(model), validation_episodes(cfg))
        for sc in cfg.scenario_list:
            e = [x for x in eps if x.scenario == sc]
            out[f"charts/eval_makespan_{sc}"] = float(np.mean([x.metrics["makespan"] for x in e]))
            out[f"charts/eval_success_{sc}"] = float(np.mean([x.metrics["success_rate"] for x in e]))
        return out

    best = float(ckpt.state.get("best_score", math.inf)) if ckpt else math.inf

    def progress_state(update: int) -> dict[str, Any]:
        return {"update": update, "global_step": global_step, "bc_done": bc_done, "wall_time": time.time() - t_start,
                "best_score": best}

    def keep_best(row: dict[str, Any], update: int) -> None:
        """``best.npz``: the weights with the best validation score so far (paper 5.6: "optimal weights")."""
        nonlocal best
        score = validation_score(row, cfg.scenario_list)
        row["charts/validation_score"] = score
        if score < best:
            best = score
            checkpoints.save_best(run, model, cfg, {**progress_state(update), "best_score": score})

    try:
        # ---- imitation warm start (behaviour cloning of the teacher), before PPO
        if bc_done < cfg.bc_updates:
            for r in range(bc_done, cfg.bc_updates):
                t0 = time.time()
                eps = pool.collect(model_weights(model), cfg.buffer_size, rollback_penalty(cfg, 0), cfg.bc_teacher,
                                   cfg.bc_beta)
                t1 = time.time()
                seqs = compute_gae(eps, cfg.gamma, 1.0, cfg.reward_scale, use_values=False)
                st = optimise(model, optimizer, make_chunks(seqs, cfg.seq_len), cfg, rng, bc_loss, cfg.bc_epochs)
                bc_done = r + 1
                row = {"update": 0, "global_step": 0, "wall_time": time.time() - t_start, "phase": f"bc{bc_done}",
                       **_episode_stats(eps, cfg.scenario_list), **st,
                       "time/rollout_s": t1 - t0, "time/update_s": time.time() - t1}
                if cfg.eval_every > 0 and (bc_done % cfg.eval_every == 0 or bc_done == cfg.bc_updates):
                    row.update(evaluate())
                    keep_best(row, start_update)
                log.write(row)
                print(f"[train] imitation {bc_done}/{cfg.bc_updates}: ce {st.get('losses/bc_ce', 0):.3f} "
                      f"value {st.get('losses/value', 0):.3f} eval {[round(row.get(f'charts/eval_makespan_{s}', float('nan')), 2) for s in cfg.scenario_list]}",
                      flush=True)
                if bc_done % cfg.save_every == 0 or bc_done == cfg.bc_updates:
                    checkpoints.save_run(run, model, optimizer, cfg, progress_state(start_update))
                    plot_curve(run / "progress.csv", run / "learning_curve.png")
            optimizer = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate, eps=1e-5, foreach=True)  # fresh for PPO

        # ---- PPO
        bar = None
        if cfg.progress:
            from tqdm import tqdm
            bar = tqdm(total=cfg.num_updates, initial=start_update, desc="ppo", unit="upd", dynamic_ncols=True,
                       file=sys.stderr)
        for update in range(start_update + 1, cfg.num_updates + 1):
            if cfg.anneal_lr:
                optimizer.param_groups[0]["lr"] = cfg.learning_rate * (1.0 - (update - 1.0) / cfg.num_updates)
            penalty = rollback_penalty(cfg, update - 1)
            # rollout
            t0 = time.time()
            eps = pool.collect(model_weights(model), cfg.buffer_size, penalty)
            t1 = time.time()
            steps = sum(e.decisions for e in eps)
            global_step += steps
            # GAE per UAV sequence, then K epochs of minibatches over sequence chunks
            seqs = compute_gae(eps, cfg.gamma, cfg.gae_lambda, cfg.reward_scale)
            st = optimise(model, optimizer, make_chunks(seqs, cfg.seq_len), cfg, rng, ppo_loss, cfg.update_epochs)
            t2 = time.time()
            row = {"update": update, "global_step": global_step, "wall_time": t2 - t_start, "phase": "ppo",
                   "charts/rollback_penalty": penalty, "charts/learning_rate": optimizer.param_groups[0]["lr"],
                   "charts/sps": steps / (t2 - t0), **_episode_stats(eps, cfg.scenario_list), **st,
                   "time/rollout_s": t1 - t0, "time/update_s": t2 - t1}
            if cfg.eval_every > 0 and update % cfg.eval_every == 0:
                row.update(evaluate())
                keep_best(row, update)
            log.write(row)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(ret=f"{row.get('charts/episodic_return', 0):.2f}", ms=f"{row.get('charts/makespan', 0):.2f}",
                                kl=f"{st.get('losses/approx_kl', 0):.4f}")
            if update % cfg.save_every == 0 or update == cfg.num_updates:
                checkpoints.save_run(run, model, optimizer, cfg, progress_state(update))
                plot_curve(run / "progress.csv", run / "learning_curve.png")
        if bar is not None:
            bar.close()
    finally:
        pool.close()
        log.close()
    plot_curve(run / "progress.csv", run / "learning_curve.png")
    return run


def main(argv: list[str] | None = None) -> int:
    """Entry point for ``scripts/train.py`` and ``hetuav train``: 0 on success, 2 on bad input."""
    try:
        cfg = parse_args(argv)
        run = train(cfg)
    except InputError as e:
        print(f"hetuav train: error: {e}", file=sys.stderr)
        return 2
    print(f"[train] done: {run}")
    return 0
