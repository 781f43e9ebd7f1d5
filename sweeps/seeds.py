"""`python -m sweeps.seeds SPEC.toml --out REPORT.md`: the docs' seed tables (per-seed success, means,
differences with p, BH and Holm) rendered from the evaluations the spec names.

Usage: --help; code: kuka_mjx/study/seed_tables.py.
"""

import sys

if __name__ == "__main__":
    from kuka_mjx.stop import STOP

    STOP.early()  # before the heavy imports below: an early Ctrl-C or SIGTERM is seen, never dropped

from kuka_mjx.study.seed_tables import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
