"""Writing a triangle mesh as an OBJ file, whole or not at all."""

import io
import os
from pathlib import Path

import numpy as np


def write_obj(path, V, F, uv=None):
    """Write an OBJ file: 1-based faces and, with `uv`, one `vt` per face corner.

    The file is written to a temporary name beside `path`, then renamed, so a reader
    never sees a partial file.

    Parameters
    ----------
    path : str or Path
    V : (n,3) float64
    F : (m,3) int64
    uv : (m,3,2) float64, optional
        Per-corner texture coordinates (kept per corner: seams survive).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    buf = io.StringIO()
    np.savetxt(buf, V, fmt="v %.10g %.10g %.10g")
    if uv is None:
        np.savetxt(buf, F + 1, fmt="f %d %d %d")
    else:
        np.savetxt(buf, np.asarray(uv, dtype=np.float64).reshape(-1, 2), fmt="vt %.10g %.10g")
        t = np.arange(3 * len(F)).reshape(-1, 3) + 1
        np.savetxt(buf, np.c_[F[:, 0] + 1, t[:, 0], F[:, 1] + 1, t[:, 1], F[:, 2] + 1, t[:, 2]],
                   fmt="f %d/%d %d/%d %d/%d")
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(buf.getvalue())
    os.replace(tmp, path)
