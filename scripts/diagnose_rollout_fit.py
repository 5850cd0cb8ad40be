#!/usr/bin/env python3
"""Can the network learn the rollout teacher's labels, and do they carry over to fresh states?

    .venv/bin/python scripts/diagnose_rollout_fit.py policies/hetuav_policy.npz \
        --train-decisions 2048 --held-decisions 1024 --epochs 32 --learning-rate 1e-4 \
        [--train-sets 3 --workers 2]

Collects two sets of decisions labelled by ``--bc-teacher rollout:k=3,min_prob=0.02``
from the policy (training seeds: ``--train-sets`` sets to fit, one held out; S1-S3), then fits the
policy's network to the first set by the imitation loss for ``--epochs`` passes, and
prints after 1, 2, 4, ... passes how often the network's greedy choice equals the label,
separately for the labels the teacher CHANGED (looking ahead beat the greedy choice) and
for the others, on both sets. Capacity shows on the fitted set; generalisation on the
held-out one.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from hetuav_ros.core.errors import InputError  # noqa: E402
from hetuav_ros.training import ppo  # noqa: E402
from hetuav_ros.policy.checkpoint import load_checkpoint  # noqa: E402
from hetuav_ros.policy.network import model_from_checkpoint  # noqa: E402
from hetuav_ros.planners.policy import limit_blas_threads  # noqa: E402
from hetuav_ros.training.rollout import RolloutWorker  # noqa: E402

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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("policy")
    ap.add_argument("--train-decisions", type=int, default=2048)
    ap.add_argument("--held-decisions", type=int, default=1024)
    ap.add_argument("--epochs", type=int, default=32)
    ap.add_argument("--learning-rate", type=float, default=1e-4)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--train-sets", type=int, default=1,
                    help="fit on this many sets of --train-decisions (seeds --seed, --seed+2, ...)")
    ap.add_argument("--workers", type=int, default=1, help="processes collecting the sets")
    a = ap.parse_args(argv)
    for flag, v in (("--train-decisions", a.train_decisions), ("--held-decisions", a.held_decisions),
                    ("--epochs", a.epochs), ("--train-sets", a.train_sets), ("--workers", a.workers)):
        if v < 1:
            ap.error(f"{flag}: {v}: must be >= 1")
    if not a.learning_rate > 0:
        ap.error(f"--learning-rate: {a.learning_rate}: must be > 0")
    limit_blas_threads(1)  # small matrices: extra BLAS threads only contend
    torch.set_num_threads(1)
    try:
        ckpt = load_checkpoint(a.policy)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    t0 = time.time()
    jobs = [(a.seed + 1, a.held_decisions)] + [(a.seed + 2 * i, a.train_decisions) for i in range(a.train_sets)]
    sets = collect_sets(a.policy, ckpt, jobs, a.workers)
    held, train = sets[0], [e for eps in sets[1:] for e in eps]
    print(f"collected {sum(e.decisions for e in train)} + {sum(e.decisions for e in held)} decisions "
          f"in {time.time() - t0:.0f} s", flush=True)
    cfg = ppo.parse_args(["--learning-rate", str(a.learning_rate)])
    model = model_from_checkpoint(ckpt)
    opt = torch.optim.Adam(model.parameters(), lr=a.learning_rate, eps=1e-5)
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
    for e in range(1, a.epochs + 1):
        st = ppo.optimise(model, opt, fit, cfg, rng, ppo.bc_loss, 1)
        if e & (e - 1) == 0 or e == a.epochs:
            row(e, st["losses/bc_ce"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
