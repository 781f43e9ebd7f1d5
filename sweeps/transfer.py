"""`python -m sweeps.transfer RESULTS_DIR --out DIR`: the transfer matrix.

Usage: --help; code: kuka_mjx/study/transfer.py.
"""

import sys

if __name__ == "__main__":
    from kuka_mjx.stop import STOP

    STOP.early()  # before the heavy imports below: an early Ctrl-C or SIGTERM is seen, never dropped

from kuka_mjx.study.transfer import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
