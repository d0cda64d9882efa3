"""The command's entry points (``lcd``, ``python -m solver``): the signal handlers first,
then the command line (:mod:`solver.cli`), whose imports come after them.

Imports only ``gc``, ``os``, ``signal`` and ``sys`` (loaded by the interpreter's start),
so a signal while Python loads numpy, scipy and the solver ends the process with 128 +
the signal's number and one line, not the default way (SIGTERM) or a traceback (Ctrl-C).
"""

import gc
import os
import signal
import sys

#: The signals that stop a command (SIGHUP: the terminal closed).
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


def console(argv=None, prog="lcd"):
    """The ``lcd`` command (``pip install .``'s entry point; ``python -m solver`` with
    ``prog='python -m solver'``): :func:`stop_while_starting`, then
    :func:`solver.cli.console`. Exits with the command's status."""
    stop_while_starting()
    one_blas_thread_by_default(os.environ)
    hold_collections()
    from .cli import console as run

    run(argv, prog)


#: The environment variables that set numpy's and scipy's BLAS threads (OpenBLAS first).
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

#: Whether numpy's and scipy's OpenBLAS start with one thread in this process
#: (:func:`one_blas_thread_by_default` saw ``OPENBLAS_NUM_THREADS=1`` before numpy loaded):
#: :func:`solver.blas_threads.single_blas_thread` then has nothing to limit.
ONE_BLAS_THREAD = False


def one_blas_thread_by_default(environ):
    """One BLAS thread for the command unless the user chose a number (any of
    :data:`BLAS_THREAD_VARIABLES` set): before numpy loads, so its BLAS starts no pool.

    The solver's dense products already run on one thread (:mod:`solver.blas_threads`) and
    its sparse factorisations do not use numpy's BLAS, so the pool's threads only spin:
    measured on the ICT pair (18.6K faces, 2 cores, medians of 3) the Teichmueller command
    takes 1.78 s CPU with one thread against 2.6 s with the pool (wall 1.63 against 1.76 s),
    the fit 3.17 against 4.7 s CPU, the disk map of a 34K-face scan 0.51 against 0.9 s CPU
    (``benchmarks/bench_register.py``, ``benchmarks/bench_disk_conformal_map.py``). On large
    meshes the pool gains a little wall time (the 298K-face ICT pair's Teichmueller command
    20.6 / 21.4 s with one thread, 20.0 / 19.4 s with two, the same CPU time): a user who
    sets the count keeps it.

    Parameters
    ----------
    environ : MutableMapping[str, str]
        The process's environment (``os.environ``); changed in place.
    """
    global ONE_BLAS_THREAD
    if not any(environ.get(name) for name in BLAS_THREAD_VARIABLES):
        environ["OPENBLAS_NUM_THREADS"] = "1"
    if environ is os.environ and "numpy" not in sys.modules:
        ONE_BLAS_THREAD = environ.get("OPENBLAS_NUM_THREADS") == "1"


#: Whether :func:`hold_collections` turned the cyclic garbage collector off.
_HELD = []


def hold_collections():
    """Turn Python's cyclic garbage collector off while the command starts: importing
    numpy, scipy and the solver and reading the inputs make hundreds of thousands of
    objects and no garbage worth a pass, yet trigger about 90 collections (20 to 35 ms of
    CPU on the ICT pair's commands, measured with ``gc.callbacks``).
    :func:`collect_again` turns it back on before the computation."""
    if gc.isenabled():
        gc.disable()
        _HELD.append(True)


def collect_again():
    """After :func:`hold_collections`: the objects made so far frozen (later collections
    skip them) and the collector on again; a no-op otherwise (a library caller's
    collector is left as it is)."""
    if _HELD:
        _HELD.clear()
        gc.freeze()
        gc.enable()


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
