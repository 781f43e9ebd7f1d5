"""`python -m kuka_mjx.bench`: kept for the commands in README; the code is kuka_mjx.tools.bench."""

import sys

from kuka_mjx.tools.bench import main

if __name__ == "__main__":
    sys.exit(main())
