"""`python -m sweeps.dose {evaluate,report} RESULTS_DIR`: a dose-response grid's evaluation and DOSE.md;
`python -m sweeps.dose budgets SHORT LONG`: two budgets' verdicts on the same cells, compared;
`python -m sweeps.dose archive RESULTS DEST`: what the report reads, copied (e.g. into docs/).

Usage: --help; code: kuka_mjx/study/dose.py.
"""

import sys

if __name__ == "__main__":
    from kuka_mjx.stop import STOP

    STOP.early()  # before the heavy imports below: an early Ctrl-C or SIGTERM is seen, never dropped

from kuka_mjx.study.dose import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
