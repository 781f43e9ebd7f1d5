"""`python -m sweeps.run`: the paper's study, scenarios x seeds (usage: --help; code: kuka_mjx/study/sweep.py)."""

import sys

if __name__ == "__main__":
    from kuka_mjx.stop import STOP

    STOP.early()  # before the heavy imports below: an early Ctrl-C or SIGTERM is seen, never dropped

from kuka_mjx.study.sweep import main, parse_args  # noqa: E402

__all__ = ["main", "parse_args"]

if __name__ == "__main__":
    sys.exit(main())
