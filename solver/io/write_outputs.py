"""Writing output files all-or-nothing."""

import os
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

#: Signals held back while the finished files are renamed into place, so that an
#: interrupt (Ctrl-C, SIGTERM, a closed terminal) lands before or after, never between.
HELD_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


def write_outputs(outputs, written=None):
    """Write files whole or not at all: each to a temporary file beside it (synced), then
    all renamed into place. Nothing is left behind when a write fails.

    Parameters
    ----------
    outputs : dict
        ``{path: bytes}``.
    written : callable, optional
        Called with no arguments once every file is in place, before a held-back
        interrupt is delivered (so a caller can tell the outputs are whole).

    An interrupt while the files are written removes the temporary files (the exception
    goes on); while they are renamed it is held back until every file is in place.
    """
    temps = []
    umask = os.umask(0)
    os.umask(umask)
    try:
        for path, data in outputs.items():
            path = Path(path)
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
            temps.append((tmp, path))
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual file mode
        with _held_signals():
            for tmp, path in temps:
                os.replace(tmp, path)
            temps = []
            if written is not None:
                written()
    finally:
        for tmp, _path in temps:
            try:
                os.unlink(tmp)
            except OSError:
                pass


@contextmanager
def _held_signals():
    """Hold :data:`HELD_SIGNALS` back for the block: one that arrives is recorded and
    raised again, with the handler it had, when the block ends. (Python-level: a blocked
    signal mask would not do, the process's other threads, e.g. BLAS's, would take it.)
    A no-op outside the main thread, where Python cannot set handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending = []
    # (a handler set outside Python, as Blender's, is left alone: it could not be put back)
    mine = [s for s in HELD_SIGNALS if signal.getsignal(s) is not None]
    old = {s: signal.signal(s, lambda signum, _frame: pending.append(signum)) for s in mine}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        for s in pending:
            signal.raise_signal(s)
