"""Train one shared PPO policy on 30 Kuka arms, some of them perturbed.

    python train.py --scenario IV25            # the paper's experiment (4M env steps)
    python train.py --scenario base --preset fast
    python train.py --scenario IV25 --describe # which robots are perturbed, and how
    python train.py --resume runs/IV25-s0-...  # continue an interrupted run

Everything lands in --out (default runs/<scenario>-s<seed>-<timestamp>); see
kuka_mjx/runs/loop.py for the layout.
"""

import sys

if __name__ == "__main__":
    from kuka_mjx.stop import STOP

    STOP.__enter__()  # before the heavy imports below: an early Ctrl-C or SIGTERM is seen, never dropped

from kuka_mjx.runs.train import build_config, main, parse_args  # noqa: E402

__all__ = ["build_config", "main", "parse_args"]

if __name__ == "__main__":
    sys.exit(main())
