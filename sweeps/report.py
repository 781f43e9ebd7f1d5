"""`python -m sweeps.report RESULTS_DIR`: a sweep's REPORT.md (usage: --help; code: kuka_mjx/study/report.py)."""

import sys

from kuka_mjx.study.report import main

if __name__ == "__main__":
    sys.exit(main())
