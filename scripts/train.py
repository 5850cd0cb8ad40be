#!/usr/bin/env python3
"""Train the policy with recurrent PPO: ``python scripts/train.py --help`` (same as ``hetuav train``);
expert iteration: ``scripts/train.py expert-label --help``, ``scripts/train.py expert-fit --help``.

Example (S1/S2 mix, imitation warm start, checkpoints in runs/s12/):

    .venv/bin/python scripts/train.py --exp-name s12 --scenarios S1,S2 --bc-updates 20
    .venv/bin/python scripts/train.py --resume runs/s12/checkpoint.npz   # continue it
"""

import sys

from hetuav_ros.training.commands import main

if __name__ == "__main__":
    sys.exit(main())
