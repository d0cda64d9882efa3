"""One BLAS thread for the extremal dual's many small dense products (docs/math.md section 6).

Each Newton step of the dual makes a few dozen products of a (J, m) matrix with a vector
and factors a (J, J) matrix: calls of a few milliseconds, where a second BLAS thread buys
little and costs a hand-over per call. On a machine whose cores are busy those hand-overs
wait for a time slice: measured on the project's 2-core machine at load 4-5, 150
landmarks on a 2.4K-face disk took 16.5 s in the convex step with OpenBLAS's two threads
and 3.1 s with one. ``threadpoolctl`` sets the count for the block and restores it; where
it is not installed nothing changes.
"""

import sys
from contextlib import nullcontext


#: The controller of the BLAS libraries loaded, made at the first use (by then numpy's and
#: scipy.linalg's are; a ``threadpool_limits`` block finds them afresh each time, 11 ms
#: with the solver's libraries loaded: 0.45 s of the 39 rounds of 50 landmarks).
_CONTROLLER = []


def single_blas_thread():
    """A context manager that limits the BLAS libraries loaded to one thread (a no-op
    without ``threadpoolctl``, and in a command whose BLAS started with one thread:
    :data:`solver.entry.ONE_BLAS_THREAD`, which spares the controller's 13-19 ms)."""
    entry = sys.modules.get(__package__ + ".entry")
    if entry is not None and entry.ONE_BLAS_THREAD:
        return nullcontext()
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        return nullcontext()
    if not _CONTROLLER:
        import scipy.linalg  # noqa: F401  (its BLAS, loaded before the controller looks)

        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0].limit(limits=1, user_api="blas")
