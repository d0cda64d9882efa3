"""``python -m solver``: the command line (see :mod:`solver.cli`)."""

import os
import sys

from .cli import main

if __name__ == "__main__":  # not when a spawned worker process imports this module
    try:
        status = main()
    except SystemExit as e:  # argparse: usage errors and --help
        status = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    sys.stdout.flush()
    sys.stderr.flush()
    # Every output is written, synced and renamed by now; skip the interpreter's teardown
    # of numpy and scipy (about 0.1 s of a one-second command).
    os._exit(status)
