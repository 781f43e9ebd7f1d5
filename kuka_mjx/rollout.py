"""`python -m kuka_mjx.rollout`: kept for the commands in README; the code is kuka_mjx.deploy.rollout."""

import sys

from kuka_mjx.deploy.rollout import main

if __name__ == "__main__":
    sys.exit(main())
