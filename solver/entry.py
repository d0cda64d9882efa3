"""The command's entry points (``lcd``, ``python -m solver``): the signal handlers first,
then the command line (:mod:`solver.cli`), whose imports come after them.

Imports only ``os`` and ``signal`` (loaded by the interpreter's start), so a signal while Python loads numpy, scipy and the solver ends the process with
128 + the signal's number and one line, not the default way (SIGTERM) or a traceback
(Ctrl-C).
"""

import os
import signal

#: The signals that stop a command (SIGHUP: the terminal closed).
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


def console(argv=None, prog="lcd"):
    """The ``lcd`` command (``pip install .``'s entry point; ``python -m solver`` with
    ``prog='python -m solver'``): :func:`stop_while_starting`, then
    :func:`solver.cli.console`. Exits with the command's status."""
    stop_while_starting()
    from .cli import console as run

    run(argv, prog)


def stop_while_starting():
    """Ctrl-C, SIGTERM and SIGHUP end the process at once, status 128 + the signal's number,
    one line on stderr (nothing has been read or written yet). Set before the heavy imports;
    :func:`solver.cli.main` replaces these handlers while it runs a command."""
    try:
        for signum in STOP_SIGNALS:
            signal.signal(signum, stop_now)
    except ValueError:  # not Python's main thread (called from a thread): handlers stay
        pass


def stop_now(signum, _frame):
    """The handler of :func:`stop_while_starting`."""
    os.write(2, f"lcd: error: interrupted ({signal.Signals(signum).name}); nothing written\n".encode())
    os._exit(128 + signum)
