"""Can the network learn the rollout teacher's labels, and do they carry over to fresh
states? (``scripts/diagnose_rollout_fit.py`` is the entry point.)

Collects sets of decisions labelled by the rollout teacher from a policy (training seeds,
S1-S3), fits the policy's network to some of them by the imitation loss, and prints after
1, 2, 4, ... passes how often the network's greedy choice equals the label, for the labels
the teacher changed and for the others, on the fitted and on the held-out set.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from ..planners.policy import limit_blas_threads
from ..policy.checkpoint import load_checkpoint
from ..policy.network import model_from_checkpoint
from . import ppo
from .rollout import RolloutWorker

BOOST = 5.0  # marks a changed label (weight > 1)


def collect(ckpt, seed: int, decisions: int):
    w = RolloutWorker(ckpt.model, ["S1", "S2", "S3"], [1, 1, 1], seed, envs=8,
                      teacher=f"rollout:k=3,min_prob=0.02,boost={BOOST}")
    w.set_weights(ckpt.weights)
    return w.collect(decisions, -0.5)


def _collect_job(job):
    path, seed, decisions = job
    limit_blas_threads(1)
    return collect(load_checkpoint(path), seed, decisions)


def collect_sets(path: str, ckpt, jobs: list[tuple[int, int]], workers: int):
    """One list of episodes per (seed, decisions) job, ``workers`` processes at a time."""
    if workers <= 1:
        return [collect(ckpt, seed, n) for seed, n in jobs]
    import multiprocessing as mp
    with mp.get_context("spawn").Pool(workers) as pool:
        return pool.map(_collect_job, [(path, seed, n) for seed, n in jobs])


def chunks(eps):
    return ppo.make_chunks(ppo.compute_gae(eps, 0.99, 1.0, 0.1, use_values=False), 32)


def agreement(model, eps) -> tuple[float, int, float, int]:
    """(share of changed labels predicted, how many, share of other labels predicted, how many)."""
    by: dict[str, list] = {}
    for c in chunks(eps):
        by.setdefault(c[0], []).append(c)
    hit_c = n_c = hit_u = n_u = 0
    with torch.no_grad():
        for group in by.values():
            for k in range(0, len(group), 16):
                mb = ppo.collate_chunks(group[k:k + 16])
                logits, _, _ = model(mb["inputs"], (mb["h0"], mb["c0"]), mb["valid"])
                ok = logits.argmax(-1) == mb["actions"]
                changed = mb["weight"] > 1
                hit_c, n_c = hit_c + int(ok[changed].sum()), n_c + int(changed.sum())
                hit_u, n_u = hit_u + int(ok[~changed].sum()), n_u + int((~changed).sum())
    return hit_c / max(n_c, 1), n_c, hit_u / max(n_u, 1), n_u


def fit_diagnostic(path: str, ckpt, train_decisions: int, held_decisions: int, epochs: int,
                   learning_rate: float, seed: int, train_sets: int, workers: int) -> None:
    """Collect one held-out set and ``train_sets`` sets to fit (seeds ``seed`` + 1 and
    ``seed``, ``seed`` + 2, ...), fit for ``epochs`` passes, print the agreement table."""
    t0 = time.time()
    jobs = [(seed + 1, held_decisions)] + [(seed + 2 * i, train_decisions) for i in range(train_sets)]
    sets = collect_sets(path, ckpt, jobs, workers)
    held, train = sets[0], [e for eps in sets[1:] for e in eps]
    print(f"collected {sum(e.decisions for e in train)} + {sum(e.decisions for e in held)} decisions "
          f"in {time.time() - t0:.0f} s", flush=True)
    cfg = ppo.parse_args(["--learning-rate", str(learning_rate)])
    model = model_from_checkpoint(ckpt)
    opt = torch.optim.Adam(model.parameters(), lr=learning_rate, eps=1e-5)
    rng = np.random.default_rng(0)
    fit = chunks(train)
    print("| passes | CE | fitted set: changed labels | fitted set: other labels | held out: changed labels | held out: other labels |")
    print("|---|---|---|---|---|---|")

    def row(e: int, ce: float | None) -> None:
        tc, ntc, tu, ntu = agreement(model, train)
        hc, nhc, hu, nhu = agreement(model, held)
        print(f"| {e} | {'-' if ce is None else f'{ce:.3f}'} | {tc:.3f} of {ntc} | {tu:.3f} of {ntu} | "
              f"{hc:.3f} of {nhc} | {hu:.3f} of {nhu} |", flush=True)

    row(0, None)
    for e in range(1, epochs + 1):
        st = ppo.optimise(model, opt, fit, cfg, rng, ppo.bc_loss, 1)
        if e & (e - 1) == 0 or e == epochs:
            row(e, st["losses/bc_ce"])
