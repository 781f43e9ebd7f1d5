"""`python -m kuka_mjx.evaluate`: kept for the commands in README; the code is kuka_mjx.runs.evaluate."""

import sys

from kuka_mjx.runs.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
