"""`python -m kuka_mjx.export`: kept for the commands in README; the code is kuka_mjx.deploy.export."""

import sys

from kuka_mjx.deploy.export import main

if __name__ == "__main__":
    sys.exit(main())
