"""Writing output files all-or-nothing."""

import os
import tempfile
from pathlib import Path


def write_outputs(outputs):
    """Write files whole or not at all: each to a temporary file beside it (synced), then
    all renamed into place. Nothing is left behind when a write fails.

    Parameters
    ----------
    outputs : dict
        ``{path: bytes}``.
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
        for tmp, path in temps:
            os.replace(tmp, path)
        temps = []
    finally:
        for tmp, _path in temps:
            try:
                os.unlink(tmp)
            except OSError:
                pass
