"""`python -m sweeps.transfer RESULTS_DIR --out DIR`: the transfer matrix.

Usage: --help; code: kuka_mjx/study/transfer.py.
"""

import sys

from kuka_mjx.study.transfer import main

if __name__ == "__main__":
    sys.exit(main())
