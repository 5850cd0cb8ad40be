"""The network of ``network.py`` in plain numpy: inference without torch (UAV processes).

Same operations, same order, float32; outputs match ``ActorCritic`` to 1e-5 (tests check
it on random sizes and all variants). Only one decision per row (T = 1): the batch
axis B holds different UAVs (or different candidate evaluations).

    pol = load_policy("policies/hetuav_policy.npz")
    logits, value, state = pol.forward(features.collate([frame]), pol.initial_state(1))
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .checkpoint import Checkpoint, load_checkpoint
from .spec import ModelConfig

_NEG_INF = np.float32(-np.inf)
_HALF = np.float32(0.5)


def expit(x: np.ndarray) -> np.ndarray:
    """The logistic sigmoid, as 0.5 + 0.5 tanh(x / 2): exact in float32 for any x (no overflow),
    and numpy only. ``scipy.special.expit`` cost every UAV process 0.19 s of imports (scipy),
    9.5 s of CPU for a 50-UAV swarm starting on 2 cores (docs/ROS.md, "Design decisions")."""
    return _HALF + _HALF * np.tanh(_HALF * x)


def load_policy(path: str | Path) -> "NumpyPolicy":
    """The policy in ``path`` (see ``checkpoint.py``); ``InputError`` on a bad file."""
    return NumpyPolicy.from_checkpoint(load_checkpoint(path))


class NumpyPolicy:
    def __init__(self, cfg: ModelConfig, weights: dict[str, np.ndarray], info: dict | None = None,
                 train: dict | None = None):
        self.cfg = cfg
        self.info = info or {}
        self.train = train
        # Transposed, contiguous copies: x @ W.T is x @ self.W[name].
        self.W = {k: np.ascontiguousarray(np.asarray(v, dtype=np.float32).T) for k, v in weights.items()
                  if k.endswith("weight") and v.ndim == 2 or k.startswith("lstm.weight")}
        self.b = {k: np.asarray(v, dtype=np.float32) for k, v in weights.items() if v.ndim == 1}
        if cfg.use_lstm:  # the two LSTM biases always add: fold them
            self.b["lstm.bias"] = self.b["lstm.bias_ih_l0"] + self.b["lstm.bias_hh_l0"]
        # Fused matrices (fewer, larger matmuls; same sums): [wq|wk|wv], [wk|wv], [ff_a|ff_b].
        for k in list(self.W):
            if k.endswith(".wq.weight"):
                base = k[:-len(".wq.weight")]
                wq, wk, wv = (self.W[f"{base}.{w}.weight"] for w in ("wq", "wk", "wv"))
                self.W[f"{base}.wqkv"] = np.ascontiguousarray(np.concatenate([wq, wk, wv], 1))
                self.W[f"{base}.wkv"] = np.ascontiguousarray(np.concatenate([wk, wv], 1))
            if k.endswith(".ff_a.weight"):
                base = k[:-len(".ff_a.weight")]
                self.W[f"{base}.ff_ab"] = np.ascontiguousarray(np.concatenate([self.W[k], self.W[f"{base}.ff_b.weight"]], 1))
                self.b[f"{base}.ff_ab"] = np.concatenate([self.b[f"{base}.ff_a.bias"], self.b[f"{base}.ff_b.bias"]])

    @classmethod
    def from_checkpoint(cls, ckpt: Checkpoint) -> "NumpyPolicy":
        return cls(ckpt.model, ckpt.weights, ckpt.info, ckpt.train)

    def initial_state(self, batch: int) -> tuple[np.ndarray, np.ndarray]:
        z = np.zeros((batch, self.cfg.d_model), dtype=np.float32)
        return z, z.copy()

    # ------------------------------------------------------------------ layers
    def _lin(self, name: str, x: np.ndarray) -> np.ndarray:
        y = x @ self.W[f"{name}.weight"]
        b = self.b.get(f"{name}.bias")
        return y + b if b is not None else y

    def _ln(self, name: str, x: np.ndarray) -> np.ndarray:
        mu = x.mean(-1, keepdims=True)
        xc = x - mu
        var = (xc * xc).mean(-1, keepdims=True)
        return xc / np.sqrt(var + np.float32(1e-5)) * self.b[f"{name}.weight"] + self.b[f"{name}.bias"]

    def _mha(self, name: str, q_in: np.ndarray, kv_in: np.ndarray, kv_valid: np.ndarray) -> np.ndarray:
        B, Q, d = q_in.shape
        K = kv_in.shape[1]
        H = self.cfg.n_heads
        dh = d // H
        if q_in is kv_in:  # self-attention: one matmul for q, k, v
            qkv = q_in @ self.W[f"{name}.wqkv"]                                               # (B, K, 3d)
            q, k, v = qkv[..., :d], qkv[..., d:2 * d], qkv[..., 2 * d:]
        else:
            q = q_in @ self.W[f"{name}.wq.weight"]
            kv = kv_in @ self.W[f"{name}.wkv"]                                                # (B, K, 2d)
            k, v = kv[..., :d], kv[..., d:]
        q = q.reshape(B, Q, H, dh).transpose(0, 2, 1, 3)                                      # (B, H, Q, dh)
        k = k.reshape(B, K, H, dh).transpose(0, 2, 3, 1)                                      # (B, H, dh, K)
        v = v.reshape(B, K, H, dh).transpose(0, 2, 1, 3)                                      # (B, H, K, dh)
        s = (q @ k) / np.float32(math.sqrt(dh))                                               # (B, H, Q, K)
        s = np.where(kv_valid[:, None, None, :], s, _NEG_INF)
        s = np.exp(s - s.max(-1, keepdims=True))
        s /= s.sum(-1, keepdims=True)
        a = (s @ v).transpose(0, 2, 1, 3).reshape(B, Q, d)                                    # (B, Q, d)
        return self._lin(f"{name}.wo", a)

    def _block(self, name: str, q: np.ndarray, kv: np.ndarray | None, kv_valid: np.ndarray | None,
               attention: bool) -> np.ndarray:
        h = self._ln(f"{name}.ln1", q + self._mha(f"{name}.attn", q, kv, kv_valid) if attention else q)
        ab = h @ self.W[f"{name}.ff_ab"] + self.b[f"{name}.ff_ab"]                            # (B, *, 2 ff)
        ff = ab.shape[-1] // 2
        g = ab[..., :ff] * expit(ab[..., ff:])                                                # GLU
        return self._ln(f"{name}.ln2", h + self._lin(f"{name}.ff_out", g))

    @staticmethod
    def _mean(x: np.ndarray, valid: np.ndarray) -> np.ndarray:
        w = valid.astype(np.float32)[..., None]                                               # (B, K, 1)
        return (x * w).sum(1) / np.maximum(w.sum(1), np.float32(1.0))

    # ------------------------------------------------------------------ forward
    def forward(self, batch: dict[str, np.ndarray], state: tuple[np.ndarray, np.ndarray] | None = None):
        """One decision for each of B rows (``features.collate`` output).

        Returns logits (B, P) float32 (-inf where not legal), values (B,), new state (h, c).
        """
        cfg = self.cfg
        att = cfg.use_attention
        tasks, uavs = batch["tasks"], batch["uavs"]
        tv, uv, legal, me = batch["task_valid"], batch["uav_valid"], batch["legal"], batch["me"]
        B = tasks.shape[0]
        rows = np.arange(B)
        hT = self._lin("task_embed", tasks)                                                   # (B, P, d)
        for k in range(cfg.n_layers):
            hT = self._block(f"task_enc.{k}", hT, hT, tv, att)
        hU = self._lin("uav_embed", uavs)                                                     # (B, N, d)
        for k in range(cfg.n_layers):
            hU = self._block(f"uav_enc.{k}", hU, hU, uv, att)
        hbar_T = self._mean(hT, tv)                                                           # (B, d)
        hbar_U = self._mean(hU, uv)
        if att:
            x_i = self._block("cross_ut", hU[rows, me][:, None], hT, tv, True)[:, 0]          # (B, d)
            hTU = self._block("cross_tu", hT, hU, uv, True)                                   # (B, P, d)
        else:
            x_i = self._lin("fuse_ut", np.concatenate([hU[rows, me], hbar_T], -1))
            hTU = self._lin("fuse_tu", np.concatenate([hT, np.broadcast_to(hbar_U[:, None], hT.shape)], -1))
        if state is None:
            state = self.initial_state(B)
        if cfg.use_lstm:
            h0, c0 = state
            gates = x_i @ self.W["lstm.weight_ih_l0"] + h0 @ self.W["lstm.weight_hh_l0"] + self.b["lstm.bias"]
            i, f, g, o = np.split(gates, 4, axis=-1)                                          # torch order i, f, g, o
            c1 = expit(f) * c0 + expit(i) * np.tanh(g)
            h_t = expit(o) * np.tanh(c1)                                                      # (B, d)
            new_state = (h_t.astype(np.float32), c1.astype(np.float32))
        else:
            h_t = np.maximum(self._lin("temporal", x_i), 0)
            new_state = state
        h_ai = self._lin("actor_mlp.2", np.maximum(self._lin("actor_mlp.0", np.concatenate([x_i, hbar_U, hbar_T], -1)), 0))
        q = h_ai + h_t                                                                        # (B, d)
        if att:
            h_ai2 = self._mha("glimpse", q[:, None], hTU, legal)[:, 0]
        else:
            h_ai2 = self._lin("fuse_glimpse", np.concatenate([q, self._mean(hTU, legal)], -1))
        kp = hTU @ self.W["ptr_k.weight"]                                                     # (B, P, d)
        qp = h_ai2 @ self.W["ptr_q.weight"]                                                   # (B, d)
        scores = np.einsum("bpd,bd->bp", kp, qp) / np.float32(math.sqrt(cfg.d_model))
        logits = np.float32(cfg.tanh_clip) * np.tanh(scores)
        logits = np.where(legal, logits, _NEG_INF).astype(np.float32)
        hid = np.maximum(self._lin("critic.0", np.concatenate([h_ai2, h_t], -1)), 0)
        values = self._lin("critic.2", hid)[:, 0]
        if np.isnan(logits).any() or not np.isfinite(logits.max(-1)).all() or not np.isfinite(values).all():
            raise FloatingPointError("policy network produced NaN/inf (a decision with no legal action?)")
        return logits, values.astype(np.float32), new_state


def softmax(logits: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    """Row-wise softmax of masked logits (-inf -> probability 0)."""
    z = logits / np.float32(temperature)
    z = np.exp(z - z.max(-1, keepdims=True))
    return z / z.sum(-1, keepdims=True)
