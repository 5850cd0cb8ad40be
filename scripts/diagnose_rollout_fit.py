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
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from hetuav_ros.core.errors import InputError  # noqa: E402
from hetuav_ros.planners.policy import limit_blas_threads  # noqa: E402
from hetuav_ros.policy.checkpoint import load_checkpoint  # noqa: E402
from hetuav_ros.training.fit_diagnostic import fit_diagnostic  # noqa: E402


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
    fit_diagnostic(a.policy, ckpt, a.train_decisions, a.held_decisions, a.epochs, a.learning_rate, a.seed,
                   a.train_sets, a.workers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
