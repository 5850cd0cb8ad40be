"""``policy``: the trained LSTM + attention policy (paper section 4), as an online planner.

Each UAV decides for itself, as its own process would: the planner keeps, per UAV, one
``ObservationBuilder`` (its window of frames) and one LSTM state (h, c), both reset at
the episode start; a UAV's state advances only at its own decisions. Inference runs on
the torch-free ``numpy_policy`` unless ``backend="torch"``.

Options (``get_planner("policy", ...)``, the spec ``policy:strategy=sample,n_samples=5``):

- ``path``: policy file (``hetuav_ros.policy.checkpoint`` format); default the shipped
  ``policies/hetuav_policy.npz``.
- ``strategy`` (section 5.6):

  - ``greedy``: the most probable legal action.
  - ``sample``: draw ``n_samples`` actions (N in 1, 5, 10, 20) from the policy's
    distribution; with one distinct candidate, take it; otherwise score each distinct
    candidate a by the critic's value of the POST-DECISION state, V(s'_a): the UAV's
    own view with its choice applied as the simulator would apply it at once
    (``rules.post_decision_view``: task a's remaining requirement lowered by the UAV's
    skills, the UAV flying to a, or home for a = 0, with its remaining flight time; the
    mask in the view's plan mode), fed to the network as the UAV's next frame
    from the LSTM state this decision produced. The candidate with the highest value is
    taken (ties: the more probable). All candidates are scored in one batched forward
    pass. Only the UAV's own knowledge is used, so the choice stays decentralised. N = 1
    is plain stochastic sampling.
  - ``boltzmann``: sample from softmax(logits / ``temperature``).

- ``n_samples``: N for ``sample`` (default 10). ``temperature``: for ``boltzmann``
  (default 1.0). ``seed``: extra seed for the sampling strategies (mixed with the
  episode seed). ``backend``: ``numpy`` (default) or ``torch``. ``blas_threads``: BLAS
  threads for numpy inference (default 1, set process-wide when threadpoolctl is
  installed; one decision's matrices are small, and extra threads only contend with
  other processes; None leaves them as they are).

Unknown options and bad values are refused (``InputError``).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.model import Instance
from ..core.observation import ObservationBuilder
from ..core.rules import post_decision_view
from ..core.view import UavView
from ..policy.checkpoint import load_checkpoint
from ..policy.features import collate
from ..policy.numpy_policy import NumpyPolicy, softmax
from .base import OnlinePlanner, register

DEFAULT_POLICY = Path(__file__).resolve().parents[2] / "policies" / "hetuav_policy.npz"
STRATEGIES = ("greedy", "sample", "boltzmann")


@register("policy")
class PolicyPlanner(OnlinePlanner):
    name = "policy"

    def __init__(self, path: str | Path | None = None, strategy: str = "greedy", n_samples: int = 10,
                 temperature: float = 1.0, seed: int = 0, backend: str = "numpy", blas_threads: int | None = 1):
        if strategy not in STRATEGIES:
            raise InputError("strategy", strategy, f"must be one of {', '.join(STRATEGIES)}")
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
            raise InputError("n_samples", n_samples, "must be an integer >= 1")
        if isinstance(temperature, bool) or not isinstance(temperature, (int, float)) or not temperature > 0 \
                or not np.isfinite(temperature):
            raise InputError("temperature", temperature, "must be a finite number > 0")
        if backend not in ("numpy", "torch"):
            raise InputError("backend", backend, "must be 'numpy' or 'torch'")
        self.path = Path(path) if path is not None else DEFAULT_POLICY
        if path is None and not self.path.is_file():
            raise InputError("path", str(self.path), "no shipped policy in policies/ yet: train one "
                             "(scripts/train.py) or give path=")
        self.strategy, self.n_samples, self.temperature = strategy, int(n_samples), float(temperature)
        self.seed, self.backend = int(seed), backend
        ckpt = load_checkpoint(self.path)
        self.cfg = ckpt.model
        self.net = NumpyPolicy.from_checkpoint(ckpt)
        self._torch_model = None
        if backend == "torch":
            from ..policy.network import model_from_checkpoint
            self._torch_model = model_from_checkpoint(ckpt).eval()
        if blas_threads is not None:
            limit_blas_threads(int(blas_threads))
        self.instance: Instance | None = None
        self.rng = np.random.default_rng(0)

    def settings(self) -> dict[str, Any]:
        s: dict[str, Any] = {"path": str(self.path), "strategy": self.strategy, "backend": self.backend}
        if self.strategy == "sample":
            s["n_samples"] = self.n_samples
        if self.strategy == "boltzmann":
            s["temperature"] = self.temperature
        if self.strategy != "greedy":
            s["seed"] = self.seed
        return s

    def reset(self, instance: Instance, seed: int) -> None:
        cfg = self.cfg
        if instance.d > cfg.d_max or instance.dim > cfg.dim_max:
            raise InputError("instance", f"d={instance.d}, dim={instance.dim}",
                             f"this policy handles d <= {cfg.d_max}, dim <= {cfg.dim_max}")
        self.instance = instance
        self.builders = [ObservationBuilder(instance, cfg.window, cfg.time_scale) for _ in range(instance.n)]
        h, c = self.net.initial_state(instance.n)
        self.h, self.c = h, c                       # (n, d) each: row u = UAV u's LSTM state
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), self.seed, 7919]))

    # ------------------------------------------------------------------ inference
    def _forward(self, batch: dict[str, np.ndarray], h: np.ndarray, c: np.ndarray):
        if self._torch_model is None:
            return self.net.forward(batch, (h, c))
        import torch
        from ..policy.network import to_torch
        with torch.no_grad():
            lg, v, (h1, c1) = self._torch_model(to_torch(batch), (torch.from_numpy(h), torch.from_numpy(c)))
        return lg[:, 0].numpy(), v[:, 0].numpy(), (h1.numpy(), c1.numpy())

    def _step(self, view: UavView) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One decision's forward pass for UAV ``view.uav``: advances its window and LSTM state;
        returns (logits (p+1,), h1 (1, d), c1 (1, d))."""
        if view.instance is not self.instance:
            if self.instance is not None and view.instance.p > self.instance.p and view.instance.extends(self.instance):
                self.instance = view.instance  # tasks requested at run time: the builders grow at build()
            else:  # decide() without reset(): a new episode
                self.reset(view.instance, 0)
        u = int(view.uav)
        obs = self.builders[u].build(view)
        frame = self.cfg.frame(obs, u, self.instance)
        logits, _, (h1, c1) = self._forward(collate([frame]), self.h[u:u + 1], self.c[u:u + 1])
        self.h[u], self.c[u] = h1[0], c1[0]
        return logits[0], h1, c1

    def step(self, view: UavView) -> np.ndarray:
        """UAV ``view.uav``'s action probabilities (p+1,) at this decision (0 where illegal);
        advances its state as ``decide`` does (a caller that decides otherwise, e.g. the
        look-ahead, keeps the UAV's memory of what it saw)."""
        logits, _, _ = self._step(view)
        return _p(softmax(logits[None])[0])

    def fork_for(self, u: int) -> "PolicyPlanner":
        """A copy that decides for every UAV of a play-out: UAV ``u`` continues from its own
        window and LSTM state; every other UAV, whose state ``u`` cannot know, starts fresh."""
        other = copy.copy(self)
        h, c = self.net.initial_state(self.instance.n)
        h[u], c[u] = self.h[u], self.c[u]
        other.h, other.c = h, c
        other.builders = [copy.copy(self.builders[u]) if w == u else
                          ObservationBuilder(self.instance, self.cfg.window, self.cfg.time_scale)
                          for w in range(self.instance.n)]
        return other

    def decide(self, view: UavView) -> int:
        logits, h1, c1 = self._step(view)
        u = int(view.uav)
        if self.strategy == "greedy":
            a = int(np.argmax(logits))
        elif self.strategy == "boltzmann":
            a = int(self.rng.choice(logits.shape[0], p=_p(softmax(logits[None], self.temperature)[0])))
        else:
            probs = _p(softmax(logits[None])[0])
            draws = self.rng.choice(logits.shape[0], size=self.n_samples, p=probs)
            cands = np.unique(draws)
            if cands.shape[0] == 1:
                a = int(cands[0])
            else:
                a = self._best_by_critic(view, u, cands, probs, h1, c1)
        if not view.mask[a]:  # cannot happen: illegal logits are -inf
            raise RuntimeError(f"policy chose illegal action {a} for uav_{u}")
        return a

    def _best_by_critic(self, view: UavView, u: int, cands: np.ndarray, probs: np.ndarray,
                        h1: np.ndarray, c1: np.ndarray) -> int:
        inst = self.instance
        frames = []
        for a in cands:
            nxt = post_decision_view(view, int(a))
            b = copy.copy(self.builders[u])  # build() replaces, never mutates, the builder's arrays
            frames.append(self.cfg.frame(b.build(nxt), u, inst))
        k = len(frames)
        _, values, _ = self._forward(collate(frames), np.repeat(h1, k, 0), np.repeat(c1, k, 0))
        order = np.lexsort((-probs[cands], -values))  # highest value first, then most probable
        return int(cands[order[0]])


def limit_blas_threads(n: int) -> None:
    """Cap numpy's BLAS threads process-wide (no-op without threadpoolctl)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return
    threadpool_limits(limits=n, user_api="blas")


def _p(probs: np.ndarray) -> np.ndarray:
    """float64 probabilities summing to 1 (numpy's choice is strict about the sum)."""
    p = probs.astype(np.float64)
    return p / p.sum()
