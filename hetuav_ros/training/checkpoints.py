"""The trainer's checkpoints, in one place: resuming a run (its stored config, progress and
Adam state), initialising from a policy file (``--init-from``, an older input layout widened
with zero weights), and saving ``checkpoint.npz``, ``policy.npz`` and ``best.npz``.

File format: ``policy/checkpoint.py``. ``ppo.train`` calls these; the config object is its
``TrainConfig`` (not imported here: ``ppo`` imports this module).
"""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..core.errors import InputError
from ..policy.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from ..policy.features import widen_input_weights
from ..policy.network import ActorCritic, model_weights

TRAINED_WITH = "hetuav_ros.training.ppo"


def resume(cfg) -> tuple[Any, Checkpoint | None, int, int, int]:
    """(config, checkpoint, start update, global step, imitation updates done) of ``cfg``:
    with ``--resume``, the stored config wins except the fields given on this command line
    (e.g. a new scenario mix for a curriculum stage, more total_steps) and the few that steer
    this process; the model fields must not change (``load_weights`` checks)."""
    if not cfg.resume:
        return cfg, None, 0, 0, 0
    ckpt = load_checkpoint(cfg.resume)
    if ckpt.optimizer is None or ckpt.train is None:
        raise InputError("--resume", cfg.resume, "not a training checkpoint (no optimizer state or config)")
    config_class = type(cfg)
    keep = {k: getattr(cfg, k) for k in set(cfg.given) | {"resume", "progress"}}
    stored = {k: v for k, v in ckpt.train.items() if k in {f.name for f in fields(config_class)}
              and not next(f for f in fields(config_class) if f.name == k).metadata.get("derived")}
    stored.setdefault("obs_version", ckpt.model.obs_version)  # runs from before the field
    cfg = config_class(**{**stored, **keep}).finish()
    return (cfg, ckpt, int(ckpt.state.get("update", 0)), int(ckpt.state.get("global_step", 0)),
            int(ckpt.state.get("bc_done", 0)))


def load_weights(cfg, model: ActorCritic, optimizer: torch.optim.Adam, ckpt: Checkpoint | None) -> None:
    """The starting weights: the resumed checkpoint's (and its Adam state), else
    ``--init-from``'s (an older input layout widened: the added inputs start with zero
    weights, same outputs), else the fresh initialisation is left as it is."""
    mcfg = model.cfg
    if ckpt is None and cfg.init_from:
        init = load_checkpoint(cfg.init_from)
        weights = init.weights
        if init.model.obs_version < mcfg.obs_version and replace(init.model, obs_version=mcfg.obs_version) == mcfg:
            weights = widen_input_weights(weights, mcfg.d_max, mcfg.dim_max, init.model.obs_version, mcfg.obs_version)
        elif init.model != mcfg:
            raise InputError("--init-from", cfg.init_from, f"model {init.model} differs from this run's {mcfg}")
        model.load_state_dict({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in weights.items()})
    if ckpt is not None:
        if ckpt.model != mcfg:
            raise InputError("--resume", cfg.resume, "model dimensions differ from the stored config")
        model.load_state_dict({k: torch.from_numpy(v.copy()) for k, v in ckpt.weights.items()})
        load_optimizer_state(model, optimizer, ckpt.optimizer, cfg.resume)


def optimizer_state(model: ActorCritic, optimizer: torch.optim.Adam) -> dict[str, Any] | None:
    st = optimizer.state
    params = list(model.parameters())
    if not all(p in st and "exp_avg" in st[p] for p in params):
        return None
    return {"step": int(st[params[0]]["step"]), "exp_avg": [st[p]["exp_avg"].numpy().copy() for p in params],
            "exp_avg_sq": [st[p]["exp_avg_sq"].numpy().copy() for p in params]}


def load_optimizer_state(model: ActorCritic, optimizer: torch.optim.Adam, state: dict[str, Any], src: str) -> None:
    params = list(model.parameters())
    if len(state["exp_avg"]) != len(params):
        raise InputError("optimizer", len(state["exp_avg"]), f"expected state for {len(params)} parameters", src)
    for p, m, v in zip(params, state["exp_avg"], state["exp_avg_sq"]):
        if m.shape != tuple(p.shape):
            raise InputError("optimizer", m.shape, f"expected {tuple(p.shape)}", src)
        optimizer.state[p] = {"step": torch.tensor(float(state["step"])), "exp_avg": torch.from_numpy(m.copy()),
                              "exp_avg_sq": torch.from_numpy(v.copy())}


def save_run(run: Path, model, optimizer, cfg, progress: dict[str, Any]) -> None:
    """``checkpoint.npz`` (resumable: + Adam state) and ``policy.npz`` (weights only)."""
    w = model_weights(model)
    info = {"trained_with": TRAINED_WITH, "torch": torch.__version__}
    save_checkpoint(run / "checkpoint.npz", Checkpoint(model.cfg, w, cfg.to_dict(), progress,
                                                       optimizer_state(model, optimizer), info))
    save_checkpoint(run / "policy.npz", Checkpoint(model.cfg, w, cfg.to_dict(), progress, None, info))


def save_best(run: Path, model, cfg, progress: dict[str, Any]) -> None:
    """``best.npz``: the weights with the best validation score so far (no Adam state)."""
    save_checkpoint(run / "best.npz", Checkpoint(model.cfg, model_weights(model), cfg.to_dict(), progress, None,
                                                 {"trained_with": TRAINED_WITH, "selected_by": "validation_score"}))
