"""One call in a second process, with the serial call as the fallback.

The registration's two disk maps, and the command line's two mesh reads, are independent
and each takes seconds on large meshes; on a machine with two cores one of them runs in a
worker process while the caller does the other. Processes, not threads: Blender's Python
must not run solver threads, and the work holds the interpreter lock.
"""

import os
import sys


def can_fork():
    """Whether forking a worker here is safe and may pay: Linux, two cores or more, no
    other thread running (a fork copies locks other threads hold), not inside Blender."""
    import threading

    return (sys.platform.startswith("linux") and (os.cpu_count() or 1) >= 2
            and "bpy" not in sys.modules and threading.active_count() == 1)


def start(fn, *args):
    """Start ``fn(*args)`` in a worker process; returns a job for :func:`finish`, or None
    when no process can be started (``finish`` then calls ``fn`` here).

    ``fn`` must be a module-level function. Linux forks (cheap, and the worker sees the
    caller's modules as they are); elsewhere a fresh interpreter is started, which costs
    about half a second.
    """
    import concurrent.futures
    import multiprocessing

    method = "fork" if sys.platform.startswith("linux") else "spawn"
    try:
        pool = concurrent.futures.ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context(method))
    except (OSError, RuntimeError, ValueError):
        return None
    try:
        return pool, pool.submit(fn, *args), fn, args
    except (OSError, RuntimeError, ValueError):  # no process to be had
        pool.shutdown(wait=False, cancel_futures=True)
        return None


def finish(job):
    """The result of a :func:`start` job (its exception, if it raised one); computed here
    when the worker died. Closes the worker."""
    from concurrent.futures.process import BrokenProcessPool

    pool, future, fn, args = job
    try:
        return future.result()
    except BrokenProcessPool:
        return fn(*args)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def close(job):
    """Close a :func:`start` job whose result is no longer wanted (waits for a running call)."""
    if job is not None:
        job[0].shutdown(wait=True, cancel_futures=True)
