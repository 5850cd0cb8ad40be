"""The actor-critic network of paper section 4.3 (torch). ``numpy_policy.py`` is its twin.

Shapes: B = batch, T = decisions in a sequence, P = p+1 task rows (row 0 = the deciding
UAV's base = action 0, row k = task k-1 = action k), N = n UAV rows, d = ``d_model``.

Forward pass of one decision (``ActorCritic.forward``; features: ``features.py``)::

    h_T   = Linear(task rows)                                   (B, P, d)
    h'_T  = GatedBlock(h_T, h_T | task_valid)   x n_layers      (B, P, d)   task encoder
    hbar_T = masked mean of h'_T over valid rows                (B, d)      task overview
    h_U   = Linear(UAV rows)                                    (B, N, d)
    h'_U  = GatedBlock(h_U, h_U | uav_valid)    x n_layers      (B, N, d)   UAV encoder
    hbar_U = masked mean of h'_U over valid rows                (B, d)      UAV overview
    h'_UT = GatedBlock(h'_U, h'_T | task_valid)                 (B, N, d)   UAV -> task
    h'_TU = GatedBlock(h'_T, h'_U | uav_valid)                  (B, P, d)   task -> UAV
    x_i   = h'_UT[me]                                           (B, d)      deciding UAV
    h_t, (h, c) = LSTM(x_i, (h, c))                             (B, d)      own hidden state
    h_ai  = MLP(concat(x_i, hbar_U, hbar_T))                    (B, d)
    h'_ai = MHA(h_ai + h_t, h'_TU, h'_TU | legal)               (B, d)      masked glimpse
    logits = C tanh(<W_q h'_ai, W_k h'_TU_j> / sqrt(d)), -inf where not legal   (B, P)
    V     = MLP_critic(concat(h'_ai, h_t))                      (B,)

GatedBlock (4.3.1): ``h = LN(q + MHA(q, kv, kv | mask)); out = LN(h + W_o(GLU(h)))`` with
``GLU(h) = (W_a h) * sigmoid(W_b h)``. Attention scores are scaled by sqrt(d / heads).
The pointer logits are clipped with ``C tanh(.)`` (C = ``tanh_clip``, Kool et al.).
"Combined with the LSTM output" (4.3.4) is read as the sum ``h_ai + h_t``.

The observation window (L frames, 4.1.1). Each UAV's LSTM runs once per decision of
that UAV, on the newest frame, from the hidden state it kept since its previous
decision: over a UAV's decisions it is an LSTM over the sequence of its frames, the
same frames the window stacks, with no frame counted twice and no memory cut at L.
So the network encodes only the newest frame; the older frames of a window were the
newest frames of the UAV's previous decisions. In training (``ppo.py``) a UAV's whole
sequence of decisions is re-run through the LSTM from its stored initial state.

Ablations (section 5.4), by ``ModelConfig`` flags: ``use_lstm=False`` (w/o LSTM): h_t =
ReLU(Linear(x_i)), no recurrent state; ``use_attention=False`` (w/o Attention): the
self-attention and cross-attention blocks become row-wise GLU blocks and the fusions
linear projections (``h'_UT = Linear(concat(h'_U, hbar_T))``, ``h'_TU = Linear(concat(h'_T,
hbar_U))``, ``h'_ai = Linear(concat(q, mean of h'_TU over legal rows))``); the pointer
output stays. w/o CCT is a simulator setting (``SimConfig(cct=False)``), not a network.

Masks: every masked score is set to -inf before its softmax; a forward pass whose
probabilities or values are not finite raises ``FloatingPointError`` (the NaN check).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .spec import ModelConfig


class MHA(nn.Module):
    """Multi-head attention, Equations 6-7, with a key mask (True = may attend)."""

    def __init__(self, d: int, heads: int):
        super().__init__()
        self.h, self.dh = heads, d // heads
        self.wq = nn.Linear(d, d, bias=False)
        self.wk = nn.Linear(d, d, bias=False)
        self.wv = nn.Linear(d, d, bias=False)
        self.wo = nn.Linear(d, d)

    def forward(self, q_in: torch.Tensor, kv_in: torch.Tensor, kv_valid: torch.Tensor) -> torch.Tensor:
        B, Q, d = q_in.shape
        K = kv_in.shape[1]
        q = self.wq(q_in).view(B, Q, self.h, self.dh).transpose(1, 2)    # (B, H, Q, dh)
        k = self.wk(kv_in).view(B, K, self.h, self.dh).transpose(1, 2)   # (B, H, K, dh)
        v = self.wv(kv_in).view(B, K, self.h, self.dh).transpose(1, 2)   # (B, H, K, dh)
        # softmax(q k^T / sqrt(dh), -inf where not kv_valid) v, fused (same maths, faster backward)
        a = F.scaled_dot_product_attention(q, k, v, attn_mask=kv_valid[:, None, None, :])  # (B, H, Q, dh)
        return self.wo(a.transpose(1, 2).reshape(B, Q, d))               # (B, Q, d)


class GatedBlock(nn.Module):
    """LN(q + MHA) then LN(h + GLU feed-forward); ``attention=False``: the feed-forward half only."""

    def __init__(self, d: int, heads: int, ff: int, attention: bool = True):
        super().__init__()
        self.attn = MHA(d, heads) if attention else None
        self.ln1 = nn.LayerNorm(d)
        self.ff_a = nn.Linear(d, ff)
        self.ff_b = nn.Linear(d, ff)
        self.ff_out = nn.Linear(ff, d)
        self.ln2 = nn.LayerNorm(d)

    def forward(self, q: torch.Tensor, kv: torch.Tensor | None = None,
                kv_valid: torch.Tensor | None = None) -> torch.Tensor:
        h = self.ln1(q + self.attn(q, kv, kv_valid)) if self.attn is not None else self.ln1(q)
        g = self.ff_a(h) * torch.sigmoid(self.ff_b(h))                   # (B, *, ff) GLU
        return self.ln2(h + self.ff_out(g))


def masked_mean(x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """(B, K, d), (B, K) bool -> (B, d): mean over valid rows (0 where none)."""
    w = valid.to(x.dtype).unsqueeze(-1)                                   # (B, K, 1)
    return (x * w).sum(1) / w.sum(1).clamp_min(1.0)


class ActorCritic(nn.Module):
    """Section 4.3 network. Shared by all UAVs; each UAV keeps its own (h, c)."""

    def __init__(self, cfg: ModelConfig = ModelConfig()):
        super().__init__()
        self.cfg = cfg
        d, H, ff, att = cfg.d_model, cfg.n_heads, cfg.ff_hidden, cfg.use_attention
        self.task_embed = nn.Linear(cfg.task_in, d)
        self.uav_embed = nn.Linear(cfg.uav_in, d)
        self.task_enc = nn.ModuleList([GatedBlock(d, H, ff, att) for _ in range(cfg.n_layers)])
        self.uav_enc = nn.ModuleList([GatedBlock(d, H, ff, att) for _ in range(cfg.n_layers)])
        if att:
            self.cross_ut = GatedBlock(d, H, ff)
            self.cross_tu = GatedBlock(d, H, ff)
            self.glimpse = MHA(d, H)
        else:
            self.fuse_ut = nn.Linear(2 * d, d)
            self.fuse_tu = nn.Linear(2 * d, d)
            self.fuse_glimpse = nn.Linear(2 * d, d)
        if cfg.use_lstm:
            self.lstm = nn.LSTM(d, d, batch_first=True)
        else:
            self.temporal = nn.Linear(d, d)
        self.actor_mlp = nn.Sequential(nn.Linear(3 * d, d), nn.ReLU(), nn.Linear(d, d))
        self.ptr_q = nn.Linear(d, d, bias=False)
        self.ptr_k = nn.Linear(d, d, bias=False)
        self.critic = nn.Sequential(nn.Linear(2 * d, d), nn.ReLU(), nn.Linear(d, 1))

    def initial_state(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Zero (h, c), each (batch, d): a UAV's state at the start of an episode."""
        z = torch.zeros(batch, self.cfg.d_model)
        return z, z.clone()

    def encode(self, tasks, uavs, task_valid, uav_valid, me):
        """Encoder of one frame per row. (M, P, Ft), (M, N, Fu), masks, (M,) -> x_i, hbar_U, hbar_T, h'_TU."""
        M = tasks.shape[0]
        hT = self.task_embed(tasks)                                       # (M, P, d)
        for blk in self.task_enc:
            hT = blk(hT, hT, task_valid)
        hU = self.uav_embed(uavs)                                         # (M, N, d)
        for blk in self.uav_enc:
            hU = blk(hU, hU, uav_valid)
        hbar_T = masked_mean(hT, task_valid)                              # (M, d)
        hbar_U = masked_mean(hU, uav_valid)                               # (M, d)
        rows = torch.arange(M)
        if self.cfg.use_attention:
            hU_me = hU[rows, me].unsqueeze(1)                             # (M, 1, d) only the deciding row is used
            x_i = self.cross_ut(hU_me, hT, task_valid)[:, 0]              # (M, d)
            hTU = self.cross_tu(hT, hU, uav_valid)                        # (M, P, d)
        else:
            x_i = self.fuse_ut(torch.cat([hU[rows, me], hbar_T], -1))     # (M, d)
            hTU = self.fuse_tu(torch.cat([hT, hbar_U[:, None].expand_as(hT)], -1))  # (M, P, d)
        return x_i, hbar_U, hbar_T, hTU

    def forward(self, inputs: dict[str, torch.Tensor], state: tuple[torch.Tensor, torch.Tensor] | None = None,
                valid: torch.Tensor | None = None):
        """B UAV sequences of T decisions each, from LSTM state ``state`` ((h, c), each (B, d); None = zeros).

        Without ``valid``: inputs have a (B, T) prefix (``tasks`` (B, T, P, Ft) ... ``me``
        (B, T)); returns logits (B, T, P) (-inf where not legal), values (B, T), and the
        state after the T decisions. T = 1: one decision of each of B UAVs.

        With ``valid`` (B, T) bool (sequences of different lengths, padded at the end):
        inputs are flat, (M, ...) with M = valid.sum() frames in (b, t) order; only those
        are encoded; returns logits (M, P) and values (M,) (and the state after step T).
        """
        if valid is None:
            B, T = inputs["tasks"].shape[:2]
            flat = lambda x: x.reshape(B * T, *x.shape[2:])  # noqa: E731
        else:
            B, T = valid.shape
            flat = lambda x: x  # noqa: E731
        legal = flat(inputs["legal"])                                     # (M, P)
        x_i, hbar_U, hbar_T, hTU = self.encode(flat(inputs["tasks"]), flat(inputs["uavs"]),
                                               flat(inputs["task_valid"]), flat(inputs["uav_valid"]),
                                               flat(inputs["me"]))        # (M, d) ... (M, P, d)
        if self.cfg.use_lstm:
            if state is None:
                state = self.initial_state(B)
            h0, c0 = state
            if valid is None:
                x_seq = x_i.view(B, T, -1)                                # (B, T, d)
            else:
                x_seq = x_i.new_zeros(B, T, x_i.shape[-1])
                x_seq[valid] = x_i
            h_seq, (h1, c1) = self.lstm(x_seq, (h0.unsqueeze(0), c0.unsqueeze(0)))  # (B, T, d)
            h_t = h_seq.reshape(B * T, -1) if valid is None else h_seq[valid]       # (M, d)
            new_state = (h1[0], c1[0])
        else:
            h_t = torch.relu(self.temporal(x_i))                          # (M, d)
            new_state = state if state is not None else self.initial_state(B)
        h_ai = self.actor_mlp(torch.cat([x_i, hbar_U, hbar_T], -1))       # (M, d)
        q = (h_ai + h_t).unsqueeze(1)                                     # (M, 1, d)
        if self.cfg.use_attention:
            h_ai2 = self.glimpse(q, hTU, legal)[:, 0]                     # (M, d)
        else:
            h_ai2 = self.fuse_glimpse(torch.cat([q[:, 0], masked_mean(hTU, legal)], -1))
        d = self.cfg.d_model
        scores = (self.ptr_k(hTU) @ self.ptr_q(h_ai2).unsqueeze(-1)).squeeze(-1) / math.sqrt(d)  # (M, P)
        logits = self.cfg.tanh_clip * torch.tanh(scores)
        logits = logits.masked_fill(~legal, float("-inf"))
        values = self.critic(torch.cat([h_ai2, h_t], -1)).squeeze(-1)     # (M,)
        check_finite(logits, values)
        if valid is None:
            return logits.view(B, T, -1), values.view(B, T), new_state
        return logits, values, new_state


def check_finite(logits: torch.Tensor, values: torch.Tensor) -> None:
    """The NaN check: every row has a finite best logit, no logit is NaN, every value is finite."""
    if torch.isnan(logits).any() or not torch.isfinite(logits.max(-1).values).all() or not torch.isfinite(values).all():
        raise FloatingPointError("policy network produced NaN/inf (a decision with no legal action, or diverged "
                                 "weights)")


def to_torch(batch: dict[str, Any], add_time: bool = True) -> dict[str, torch.Tensor]:
    """numpy arrays of ``features.collate`` (B, ...) -> tensors with a (B, 1) prefix (``add_time``)."""
    out = {}
    for k, v in batch.items():
        t = torch.as_tensor(v)
        out[k] = t.unsqueeze(1) if add_time else t
    return out


def model_weights(model: ActorCritic) -> dict[str, "np.ndarray"]:
    """The parameters as float32 numpy arrays (``checkpoint.Checkpoint.weights``)."""
    return {k: v.detach().cpu().float().numpy().copy() for k, v in model.state_dict().items()}


def model_from_checkpoint(ckpt) -> ActorCritic:
    """An ``ActorCritic`` with the checkpoint's dimensions and weights."""
    model = ActorCritic(ckpt.model)
    model.load_state_dict({k: torch.from_numpy(v.copy()) for k, v in ckpt.weights.items()})
    return model
