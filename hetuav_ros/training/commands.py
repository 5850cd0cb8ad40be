"""The trainer's command line: PPO (``ppo.main``) or, by a first word, expert iteration.

``scripts/train.py [PPO options]`` and ``hetuav train ...`` train with PPO;
``scripts/train.py expert-label ...`` labels missions with the look-ahead
(``expert_label.main``), ``scripts/train.py expert-fit ...`` fits the policy on the labels
(``expert_fit.main``); docs/POLICY.md, "Expert iteration".
"""

from __future__ import annotations

import sys

SUBCOMMANDS = ("expert-label", "expert-fit")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "expert-label":
        from .expert_label import main as label_main
        return label_main(argv[1:])
    if argv and argv[0] == "expert-fit":
        from .expert_fit import main as fit_main
        return fit_main(argv[1:])
    from .ppo import main as ppo_main
    return ppo_main(argv)
