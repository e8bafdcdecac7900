"""`python -m sim [options]`: run the SITL vehicle (the options: sim/command.py, or `python -m sim --help`)."""

import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as `autopilot`: set before numpy is imported

from sim.command import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
