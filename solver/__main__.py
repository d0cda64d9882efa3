"""``python -m solver``: the command line (see :mod:`solver.cli`; ``lcd`` is the same, :mod:`solver.entry`)."""

from .entry import console  # the signal handlers, then the imports

if __name__ == "__main__":  # not when a spawned worker process imports this module
    console(prog="python -m solver")
