"""The fit of expert iteration: the policy network trained on the whole look-ahead dataset.
Entry point: ``scripts/train.py expert-fit`` (= ``hetuav train expert-fit``).

Data (``expert_data``): every stored decision, grouped into UAV sequences (one UAV's
decisions of one mission, in order). Each sequence is re-run through the network from the
zero LSTM state, so every state is the one the current weights give (truncated BPTT is not
needed: sequences have 4-40 decisions).

Targets, per decision:

- **policy**: ``choice_weight`` (lambda) on the search's choice, plus (1 - lambda) times
  softmax(-(cost - min cost) / ``temperature``) over the candidates the search played out
  (costs in the instance's time unit: makespan + t_limit per undone task); 0 on actions
  not searched. The choice is always the target's most probable action (it has the
  lowest cost, or ties it and wins the tie-break). A decision with one candidate or none
  (one legal action, or none allowed by the model) is the choice alone.
- **value**: the PPO trainer's imitation target (``ppo.compute_gae`` with lambda = 1, no
  values): the discounted return of the UAV's sequence, rewards x ``reward_scale``: the
  mission's R = -T - W on the UAV's last decision and ``rollback_penalty`` per CCT rollback
  credited to a decision, discount ``gamma`` per decision.

Loss: cross-entropy to the policy target (mean over decisions with at least two legal
actions) + ``vf_coef`` x 0.5 (value - target)^2 (mean over all); Adam, gradient norm clipped.
Minibatches are whole sequences of one instance size, about ``minibatch_size`` decisions.

Held-out split by seed: missions whose seed % ``held_out_every`` == ``held_out_every`` - 1
are never fitted. Reported per epoch (``progress.csv``, the learning curve PNG): training
losses, held-out cross-entropy and value loss, and held-out top-1 agreement with the
search's choice (over decisions with a choice; and over those where the search changed
the prior's most probable action). Epoch 0 is the starting weights.

Outputs in ``runs/<exp_name>/``: ``config.json``, ``progress.csv``, ``learning_curve.png``,
``checkpoint.npz`` (resumable, Adam state) and ``policy.npz`` every epoch, ``best.npz``
(lowest held-out cross-entropy): policy files of ``policy/checkpoint.py``, read by the
numpy inference and by ``--policy`` of the next labelling round.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..core.errors import InputError
from ..planners.policy import DEFAULT_POLICY
from ..policy.checkpoint import load_checkpoint
from ..policy.network import ActorCritic
from ..policy.spec import ModelConfig
from . import checkpoints
from .expert_data import open_dataset
from .expert_label import parse_config
from .ppo import CsvLog


def _f(default, help: str):
    return field(default=default, metadata={"help": help})


@dataclass
class FitConfig:
    """Everything one fit depends on (``--help`` lists them); stored in its checkpoints."""

    dataset: str = _f("runs/expert/main", "the expert dataset folder")
    exp_name: str = _f("expert", "run name: outputs go to <run_dir>/<exp_name>/")
    run_dir: str = _f("runs", "parent folder of the runs")
    init_from: str = _f("", "start from this policy file (default the shipped policy; see --from-scratch)")
    from_scratch: bool = _f(False, "fresh weights of the dimensions below instead of --init-from")
    resume: str = _f("", "continue this fit's checkpoint.npz (weights, Adam state, epoch)")
    epochs: int = _f(8, "passes over the training split")
    learning_rate: float = _f(1e-4, "Adam learning rate")
    minibatch_size: int = _f(256, "decisions per minibatch (whole UAV sequences)")
    temperature: float = _f(1.0, "policy target: softmax(-cost / temperature) over the searched candidates "
                                 "(instance time units)")
    choice_weight: float = _f(0.5, "policy target: weight of the search's choice (the rest is the softmax)")
    vf_coef: float = _f(0.5, "value loss weight")
    gamma: float = _f(0.99, "value target: discount per decision (as the PPO trainer)")
    reward_scale: float = _f(0.1, "value target: rewards x this (as the PPO trainer)")
    rollback_penalty: float = _f(-0.5, "value target: reward per CCT rollback (the trainer's starting penalty)")
    max_grad_norm: float = _f(100.0, "gradient clipping norm")
    held_out_every: int = _f(10, "missions with seed %% N == N-1 are held out (never fitted)")
    max_decisions: int = _f(0, "fit on the first this many training decisions (whole missions, manifest "
                               "order; 0 = all): the dataset-size curve")
    generations: str = _f("", "fit on these generations only, comma separated (default all)")
    d_model: int = _f(128, "--from-scratch: embedding size d")
    n_heads: int = _f(8, "--from-scratch: attention heads")
    ff_hidden: int = _f(256, "--from-scratch: gated feed-forward width")
    n_layers: int = _f(1, "--from-scratch: self-attention blocks per encoder")
    seed: int = _f(1, "seed of torch and the minibatch order")
    torch_threads: int = _f(1, "torch intra-op threads")
    progress: bool = _f(True, "tqdm progress bar")

    def check(self) -> "FitConfig":
        for name in ("epochs", "minibatch_size", "held_out_every"):
            if getattr(self, name) < 1:
                raise InputError(f"--{name.replace('_', '-')}", getattr(self, name), "must be >= 1")
        if not self.temperature > 0:
            raise InputError("--temperature", self.temperature, "must be > 0")
        if not 0.0 <= self.choice_weight <= 1.0:
            raise InputError("--choice-weight", self.choice_weight, "must be in [0, 1]")
        if self.from_scratch and self.init_from:
            raise InputError("--init-from", self.init_from, "not with --from-scratch")
        return self

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# ---------------------------------------------------------------------- data
@dataclass
class Group:
    """All frames of the UAV sequences of one instance size (P task rows, N UAV rows), sequence
    after sequence; arrays (M, ...) with M the group's decisions."""

    tasks: np.ndarray
    uavs: np.ndarray
    task_valid: np.ndarray
    uav_valid: np.ndarray
    legal: np.ndarray
    me: np.ndarray
    action: np.ndarray
    target: np.ndarray
    """(M, P) the policy target."""
    ret: np.ndarray
    """(M,) the value target."""
    changed: np.ndarray
    """(M,) bool: the search's choice is not the prior's most probable action."""
    seq_start: np.ndarray
    seq_len: np.ndarray

    @property
    def decisions(self) -> int:
        return len(self.action)


def policy_target(cands: np.ndarray, costs: np.ndarray, action: int, P: int, temperature: float,
                  choice_weight: float) -> np.ndarray:
    """(P,) the search's target distribution (module docstring)."""
    t = np.zeros(P, dtype=np.float64)
    if len(cands) > 1:
        z = -(costs - costs.min()) / temperature
        soft = np.exp(z)
        np.add.at(t, cands, (1.0 - choice_weight) * soft / soft.sum())
        t[action] += choice_weight
    else:
        t[action] = 1.0
    return t.astype(np.float32)


def load_split(cfg: FitConfig) -> tuple[dict, dict, dict[str, Any]]:
    """(training groups, held-out groups, info) keyed by (P, N)."""
    ds = open_dataset(cfg.dataset, tidy=False)
    gens = None if not cfg.generations else [int(g) for g in cfg.generations.split(",")]
    parts: dict[bool, dict[tuple[int, int], dict[str, list]]] = {False: {}, True: {}}
    budget = cfg.max_decisions or math.inf
    fitted = 0
    info = {"missions": [0, 0], "decisions": [0, 0]}
    for z in ds.read(gens):
        for e in range(len(z["ep_seed"])):
            held = int(z["ep_seed"][e]) % cfg.held_out_every == cfg.held_out_every - 1
            first, count = int(z["ep_first"][e]), int(z["ep_decisions"][e])
            if not held:
                if fitted >= budget:
                    continue
                fitted += count
            info["missions"][held] += 1
            info["decisions"][held] += count
            idx = np.arange(first, first + count)
            uav = z["uav"][idx]
            for u in np.unique(uav):
                seq = idx[uav == u]                                 # taken in order: the UAV's sequence
                _add_sequence(parts[held], z, seq, float(z["ep_reward"][e]), cfg)
    groups = tuple({k: _group(v) for k, v in parts[h].items()} for h in (False, True))
    return groups[0], groups[1], {**info, "manifest": ds.manifest["counts"], "layout": ds.manifest["layout"]}


def _add_sequence(groups: dict, z: dict[str, np.ndarray], seq: np.ndarray, reward: float, cfg: FitConfig) -> None:
    to, uo, co = z["task_off"], z["uav_off"], z["cand_off"]
    P, N = int(to[seq[0] + 1] - to[seq[0]]), int(uo[seq[0] + 1] - uo[seq[0]])
    g = groups.setdefault((P, N), {k: [] for k in ("tasks", "uavs", "task_valid", "uav_valid", "legal", "me",
                                                   "action", "target", "ret", "changed", "seq_len")})
    T = len(seq)
    rew = cfg.rollback_penalty * z["rollbacks"][seq].astype(np.float64)
    rew[-1] += reward
    ret = np.zeros(T)
    acc = 0.0
    for t in reversed(range(T)):
        acc = cfg.reward_scale * rew[t] + cfg.gamma * acc
        ret[t] = acc
    for k in seq:
        rows, urows, cands = slice(to[k], to[k + 1]), slice(uo[k], uo[k + 1]), slice(co[k], co[k + 1])
        a = int(z["action"][k])
        g["tasks"].append(z["tasks"][rows])
        g["uavs"].append(z["uavs"][urows])
        g["task_valid"].append(z["task_valid"][rows])
        g["uav_valid"].append(z["uav_valid"][urows])
        g["legal"].append(z["legal"][rows])
        g["me"].append(int(z["me"][k]))
        g["action"].append(a)
        g["target"].append(policy_target(z["cand_action"][cands].astype(np.int64), z["cand_cost"][cands], a, P,
                                         cfg.temperature, cfg.choice_weight))
        g["changed"].append(a != int(np.argmax(z["prior"][rows])))
    g["ret"].append(ret.astype(np.float32))
    g["seq_len"].append(T)


def _group(g: dict[str, list]) -> Group:
    seq_len = np.array(g["seq_len"], dtype=np.int64)
    return Group(tasks=np.stack(g["tasks"]), uavs=np.stack(g["uavs"]), task_valid=np.stack(g["task_valid"]),
                 uav_valid=np.stack(g["uav_valid"]), legal=np.stack(g["legal"]),
                 me=np.array(g["me"], dtype=np.int64), action=np.array(g["action"], dtype=np.int64),
                 target=np.stack(g["target"]), ret=np.concatenate(g["ret"]),
                 changed=np.array(g["changed"], dtype=bool),
                 seq_start=np.concatenate([[0], np.cumsum(seq_len)[:-1]]).astype(np.int64), seq_len=seq_len)


def minibatches(groups: dict, size: int, rng: np.random.Generator | None):
    """(group, sequence ids) lists of about ``size`` decisions; shuffled when ``rng`` is given."""
    out = []
    for g in groups.values():
        order = rng.permutation(len(g.seq_len)) if rng is not None else np.arange(len(g.seq_len))
        cur, n = [], 0
        for s in order:
            cur.append(int(s))
            n += int(g.seq_len[s])
            if n >= size:
                out.append((g, cur))
                cur, n = [], 0
        if cur:
            out.append((g, cur))
    if rng is not None:
        out = [out[k] for k in rng.permutation(len(out))]
    return out


def batch(g: Group, seqs: list[int]) -> dict[str, Any]:
    """Tensors of sequences ``seqs`` of ``g``: flat frames (M, ...) in (b, t) order, valid (B, T)."""
    lens = g.seq_len[seqs]
    idx = np.concatenate([np.arange(g.seq_start[s], g.seq_start[s] + g.seq_len[s]) for s in seqs])
    valid = np.arange(lens.max())[None, :] < lens[:, None]
    t = torch.from_numpy
    return {"inputs": {"tasks": t(g.tasks[idx]), "uavs": t(g.uavs[idx]), "task_valid": t(g.task_valid[idx]),
                       "uav_valid": t(g.uav_valid[idx]), "legal": t(g.legal[idx]), "me": t(g.me[idx])},
            "valid": t(valid), "action": t(g.action[idx]), "target": t(g.target[idx]), "ret": t(g.ret[idx]),
            "changed": t(g.changed[idx])}


def losses(model: ActorCritic, mb: dict[str, Any]) -> dict[str, torch.Tensor]:
    """Cross-entropy to the target (decisions with a choice), value MSE, agreement counts."""
    B = mb["valid"].shape[0]
    logits, values, _ = model(mb["inputs"], model.initial_state(B), mb["valid"])     # (M, P), (M,)
    legal = mb["inputs"]["legal"]
    logp = torch.log_softmax(logits, -1).masked_fill(~legal, 0.0)                   # (M, P)
    choice = legal.sum(-1) > 1                                                       # (M,)
    ce_all = -(mb["target"] * logp).sum(-1)                                          # (M,)
    ce = (ce_all * choice).sum() / choice.sum().clamp_min(1)
    v = 0.5 * ((values - mb["ret"]) ** 2).mean()
    hit = logits.argmax(-1) == mb["action"]
    return {"ce": ce, "value": v, "n_choice": choice.sum(), "hit": (hit & choice).sum(),
            "n_changed": (choice & mb["changed"]).sum(), "hit_changed": (hit & choice & mb["changed"]).sum()}


def evaluate(model: ActorCritic, groups: dict, size: int) -> dict[str, float]:
    """Held-out losses and top-1 agreement with the search's choice."""
    tot = {"ce": 0.0, "value": 0.0, "n_choice": 0, "hit": 0, "n_changed": 0, "hit_changed": 0, "m": 0}
    with torch.no_grad():
        for g, seqs in minibatches(groups, size, None):
            mb = batch(g, seqs)
            r = losses(model, mb)
            m = int(mb["valid"].sum())
            tot["ce"] += float(r["ce"]) * int(r["n_choice"])
            tot["value"] += float(r["value"]) * m
            tot["m"] += m
            for k in ("n_choice", "hit", "n_changed", "hit_changed"):
                tot[k] += int(r[k])
    return {"held/ce": tot["ce"] / max(tot["n_choice"], 1), "held/value": tot["value"] / max(tot["m"], 1),
            "held/agreement": tot["hit"] / max(tot["n_choice"], 1),
            "held/agreement_changed": tot["hit_changed"] / max(tot["n_changed"], 1),
            "held/choices": tot["n_choice"], "held/changed": tot["n_changed"]}


# ---------------------------------------------------------------------- the fit
COLUMNS = ["epoch", "wall_time", "train/decisions", "train/ce", "train/value", "held/ce", "held/value",
           "held/agreement", "held/agreement_changed", "held/choices", "held/changed", "time/epoch_s"]


def fit(cfg: FitConfig) -> tuple[Path, list[dict[str, Any]]]:
    """Fit (or resume); returns the run folder and the rows of ``progress.csv`` written now."""
    cfg.check()
    torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    train_g, held_g, info = load_split(cfg)
    layout = info["layout"]
    if not train_g:
        raise InputError("--dataset", cfg.dataset, "no training decisions (all held out, or an empty dataset)")
    ckpt = load_checkpoint(cfg.resume) if cfg.resume else None
    if ckpt is not None:
        mcfg = ckpt.model
    elif cfg.from_scratch:
        mcfg = ModelConfig(d_model=cfg.d_model, n_heads=cfg.n_heads, ff_hidden=cfg.ff_hidden, n_layers=cfg.n_layers,
                           **layout)
    else:
        cfg.init_from = cfg.init_from or str(DEFAULT_POLICY)
        mcfg = load_checkpoint(cfg.init_from).model
    got = {k: getattr(mcfg, k) for k in layout}
    if got != layout:
        raise InputError("model", got, f"the network's input layout differs from the dataset's {layout}")
    model = ActorCritic(mcfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate, eps=1e-5)
    start = 0
    if ckpt is not None:
        checkpoints.load_weights(cfg, model, opt, ckpt)
        start = int(ckpt.state.get("epoch", 0))
    elif not cfg.from_scratch:
        checkpoints.load_weights(cfg, model, opt, None)  # --init-from (an older layout widened)

    run = Path(cfg.run_dir) / cfg.exp_name
    from ..core.atomic import write_text_atomic
    run.mkdir(parents=True, exist_ok=True)
    write_text_atomic(run / "config.json", json.dumps(cfg.to_dict(), indent=2) + "\n")
    log = CsvLog(run / "progress.csv", COLUMNS)
    ntrain = sum(g.decisions for g in train_g.values())
    print(f"[expert-fit] {info['missions'][0]} missions / {ntrain} decisions fitted, {info['missions'][1]} / "
          f"{info['decisions'][1]} held out; model {mcfg}", flush=True)
    rng = np.random.default_rng([cfg.seed, start])
    rows: list[dict[str, Any]] = []
    best = math.inf
    t0 = time.time()
    if start == 0:
        row = {"epoch": 0, "wall_time": 0.0, "train/decisions": ntrain, **evaluate(model, held_g, 1024)}
        log.write(row)
        rows.append(row)
        best = row["held/ce"]
        _say(row)
    bar = None
    if cfg.progress:
        from tqdm import tqdm
        bar = tqdm(total=cfg.epochs, initial=start, desc="expert-fit", unit="epoch", dynamic_ncols=True,
                   file=sys.stderr)
    try:
        for epoch in range(start + 1, cfg.epochs + 1):
            te = time.time()
            model.train()
            sums = {"ce": 0.0, "value": 0.0, "n": 0}
            for g, seqs in minibatches(train_g, cfg.minibatch_size, rng):
                r = losses(model, batch(g, seqs))
                loss = r["ce"] + cfg.vf_coef * r["value"]
                opt.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm)
                opt.step()
                sums["ce"] += r["ce"].item()
                sums["value"] += r["value"].item()
                sums["n"] += 1
            model.eval()
            row = {"epoch": epoch, "wall_time": time.time() - t0, "train/decisions": ntrain,
                   "train/ce": sums["ce"] / sums["n"], "train/value": sums["value"] / sums["n"],
                   **evaluate(model, held_g, 1024), "time/epoch_s": time.time() - te}
            log.write(row)
            rows.append(row)
            _say(row)
            state = {"epoch": epoch, "held_ce": row["held/ce"], "held_agreement": row["held/agreement"]}
            checkpoints.save_run(run, model, opt, cfg, state)
            if row["held/ce"] < best:
                best = row["held/ce"]
                checkpoints.save_best(run, model, cfg, state)
            plot_curve(run / "progress.csv", run / "learning_curve.png")
            if bar is not None:
                bar.update(1)
                bar.set_postfix(ce=f"{row['train/ce']:.3f}", held_agree=f"{row['held/agreement']:.3f}")
    finally:
        log.close()
        if bar is not None:
            bar.close()
    return run, rows


def _say(row: dict[str, Any]) -> None:
    tr = "" if "train/ce" not in row else f"train ce {row['train/ce']:.4f} value {row['train/value']:.4f}  "
    print(f"[expert-fit] epoch {row['epoch']}: {tr}held-out ce {row['held/ce']:.4f} value {row['held/value']:.4f} "
          f"agreement {row['held/agreement']:.3f} of {row['held/choices']} (changed by the search: "
          f"{row['held/agreement_changed']:.3f} of {row['held/changed']})", flush=True)


def plot_curve(csv_path: Path, png_path: Path) -> None:
    """Losses and held-out agreement per epoch."""
    import csv

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..core.atomic import replacing
    from ..core.files import open_text

    with open_text(csv_path, "results", field="progress.csv") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return

    def col(k):
        return np.array([float(r[k]) if r.get(k) not in (None, "") else np.nan for r in rows])

    x = col("epoch")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for k, lab in (("train/ce", "training"), ("held/ce", "held out")):
        axes[0].plot(x, col(k), marker="o", label=lab)
    axes[0].set_title("cross-entropy to the search's target")
    for k, lab in (("train/value", "training"), ("held/value", "held out")):
        axes[1].plot(x, col(k), marker="o", label=lab)
    axes[1].set_title("value loss (0.5 MSE, scaled returns)")
    axes[2].plot(x, col("held/agreement"), marker="o", label="all decisions with a choice")
    axes[2].plot(x, col("held/agreement_changed"), marker="o", label="where the search changed the prior's choice")
    axes[2].set_title("held-out top-1 agreement with the search")
    for ax in axes:
        ax.set_xlabel("epoch (0 = starting weights)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        with replacing(png_path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=80)
    finally:
        plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """``scripts/train.py expert-fit``: 0 on success, 2 on bad input."""
    try:
        cfg = parse_config(FitConfig, argv, "hetuav train expert-fit", __doc__.split("\n")[0])
        run, _ = fit(cfg)
    except InputError as e:
        print(f"hetuav train expert-fit: error: {e}", file=sys.stderr)
        return 2
    print(f"[expert-fit] done: {run}")
    return 0
