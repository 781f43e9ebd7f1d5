"""`python -m kuka_mjx.evaluate`: kept for the commands in README; the code is kuka_mjx.runs.evaluate."""

import sys

if __name__ == "__main__":
    from kuka_mjx.stop import STOP

    STOP.early()  # before the heavy imports below: an early Ctrl-C or SIGTERM is seen, never dropped

from kuka_mjx.runs.evaluate import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
