"""`python -m sweeps.run`: the paper's study, scenarios x seeds (usage: --help; code: kuka_mjx/study/sweep.py)."""

import sys

from kuka_mjx.study.sweep import main, parse_args

__all__ = ["main", "parse_args"]

if __name__ == "__main__":
    sys.exit(main())
