"""One call in a second process, with the serial call as the fallback.

The registration's two disk maps, and the command line's two mesh reads, are independent
and each takes seconds on large meshes; on a machine with two cores one of them runs in a
worker process while the caller does the other. Processes, not threads: Blender's Python
must not run solver threads, and the work holds the interpreter lock. A generator can run
in a worker too (:func:`start_iter`, :func:`results`), its items read as they come (the
fit's template layers, each projected while the worker makes the next).

A worker never outlives its caller: :func:`close` (an error, an interrupt, a result no
longer wanted) ends it at once, and on Linux the kernel ends it when the caller dies
without closing it (killed with SIGKILL). Ctrl-C is the caller's to handle: the worker
ignores SIGINT, and the caller's clean-up ends it.
"""

import itertools
import os
import signal
import sys

#: Seconds a worker is given to exit after SIGTERM before it is killed.
TERMINATE_WAIT = 2.0


def can_fork():
    """Whether forking a worker here is safe and may pay: Linux, two cores or more, no
    other thread running (a fork copies locks other threads hold), not inside Blender."""
    import threading

    return (sys.platform.startswith("linux") and (os.cpu_count() or 1) >= 2
            and "bpy" not in sys.modules and threading.active_count() == 1)


class Job:
    """A call running in a worker process (:func:`start`)."""

    def __init__(self, process, conn, fn, args):
        self.process, self.conn, self.fn, self.args = process, conn, fn, args

    def done(self):
        """Whether the worker has ended (finished, failed or been closed)."""
        return not self.process.is_alive()


def start(fn, *args):
    """Start ``fn(*args)`` in a worker process; returns a :class:`Job` for :func:`finish`,
    or None when no process can be started (``finish`` then calls ``fn`` here).

    ``fn`` must be a module-level function. Linux forks (cheap, and the worker sees the
    caller's modules as they are); elsewhere a fresh interpreter is started, which costs
    about half a second.
    """
    return _start(_run, fn, args)


def start_iter(fn, *args):
    """Start iterating the generator ``fn(*args)`` in a worker process, each item sent back
    as soon as it is made (by a thread of the worker's, so the work never waits for a
    caller busy elsewhere); returns a :class:`Job` for :func:`results`, or None when no
    process can be started (the caller then iterates ``fn(*args)`` itself). ``fn`` as for
    :func:`start`."""
    return _start(_run_iter, fn, args)


def _start(body, fn, args):
    import multiprocessing

    ctx = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    try:
        parent, child = ctx.Pipe(duplex=False)
        process = ctx.Process(target=body, args=(child, fn, args, os.getpid()), daemon=True)
        process.start()
    except (OSError, RuntimeError, ValueError):  # no process to be had
        return None
    child.close()
    return Job(process, parent, fn, args)


def finish(job):
    """The result of a :func:`start` job (its exception, if it raised one); computed here
    when the worker died. Ends the worker."""
    if job is None:
        raise ValueError("no job")
    try:
        try:
            kind, value = job.conn.recv()
        except (EOFError, OSError):  # the worker died without an answer
            return job.fn(*job.args)
    finally:
        close(job)
    if kind == "error":
        raise value
    return value


def results(job):
    """Generator: the items of a :func:`start_iter` job as they arrive, then the
    generator's exception if it raised one; when the worker dies, the rest are made here
    (the generator run again, the items already had skipped). Ends the worker when done,
    failed or closed."""
    if job is None:
        raise ValueError("no job")
    got = 0
    try:
        while True:
            try:
                kind, value = job.conn.recv()
            except (EOFError, OSError):  # the worker died: the rest here
                yield from itertools.islice(job.fn(*job.args), got, None)
                return
            if kind == "done":
                return
            if kind == "error":
                raise value
            got += 1
            yield value
    finally:
        close(job)


def close(job):
    """End a :func:`start` job at once (its result, if any, is dropped); None is ignored."""
    if job is None:
        return
    p = job.process
    if p.is_alive():
        p.terminate()
        p.join(TERMINATE_WAIT)
        if p.is_alive():
            p.kill()
    p.join()
    job.conn.close()


def _run(conn, fn, args, parent):
    """The worker's body: ``fn(*args)`` and its result or exception sent back."""
    _as_worker(parent)
    try:
        out = ("value", fn(*args))
    except BaseException as e:  # sent back to be raised there
        out = ("error", e)
    try:
        conn.send(out)
    except Exception as e:  # an unpicklable result or exception
        conn.send(("error", RuntimeError(f"worker result could not be sent back: {e!r}")))
    conn.close()


def _run_iter(conn, fn, args, parent):
    """The body of a :func:`start_iter` worker: the items of ``fn(*args)``, then 'done' or
    the exception, queued here and sent back by a second thread as the caller reads them."""
    import queue
    import threading

    _as_worker(parent)
    out = queue.SimpleQueue()
    sender = threading.Thread(target=_send_all, args=(conn, out))
    sender.start()
    try:
        for item in fn(*args):
            out.put(("item", item))
        out.put(("done", None))
    except BaseException as e:  # sent back to be raised there
        out.put(("error", e))
    out.put(None)
    sender.join()
    conn.close()


def _send_all(conn, out):
    """Send what ``out`` holds until None (or an item that cannot be sent: an error then)."""
    while (msg := out.get()) is not None:
        try:
            conn.send(msg)
        except Exception as e:  # an unpicklable item or exception
            conn.send(("error", RuntimeError(f"worker result could not be sent back: {e!r}")))
            return


def _as_worker(parent):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the caller handles Ctrl-C and closes us
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the caller's handler (forked)
    _die_with_parent(parent)


def _die_with_parent(parent):
    """On Linux, have the kernel end this process when its parent dies (prctl
    PR_SET_PDEATHSIG), so no worker outlives a caller killed without clean-up."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before the call
        os._exit(1)
