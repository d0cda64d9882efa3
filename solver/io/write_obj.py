"""Writing a triangle mesh as an OBJ file, whole or not at all."""

import io

import numpy as np

from .write_outputs import write_outputs


def write_obj(path, V, F, uv=None):
    """Write an OBJ file: 1-based faces and, with `uv`, one `vt` per distinct UV.

    Written whole or not at all (:func:`solver.io.write_outputs.write_outputs`).

    Parameters
    ----------
    path : str or Path
    V : (n,3) float64
    F : (m,3) int64
    uv : (m,3,2) float64, optional
        Per-corner texture coordinates. Corners with exactly equal UVs share one `vt`
        line, as in files from modelling tools; corners across a seam keep their own.
    """
    write_outputs({path: obj_bytes(V, F, uv)})


def obj_bytes(V, F, uv=None):
    """The text of :func:`write_obj`'s file, encoded (for writing with other outputs at once)."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    buf = io.StringIO()
    np.savetxt(buf, V, fmt="v %.10g %.10g %.10g")
    if uv is None:
        np.savetxt(buf, F + 1, fmt="f %d %d %d")
    else:
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        # one complex key per corner: equal UVs exactly when equal keys
        _, first, inv = np.unique(uv[:, 0] + 1j * uv[:, 1], return_index=True, return_inverse=True)
        np.savetxt(buf, uv[first], fmt="vt %.10g %.10g")
        t = inv.reshape(-1, 3) + 1
        np.savetxt(buf, np.c_[F[:, 0] + 1, t[:, 0], F[:, 1] + 1, t[:, 1], F[:, 2] + 1, t[:, 2]],
                   fmt="f %d/%d %d/%d %d/%d")
    return buf.getvalue().encode()


def obj_with_positions(data, V):
    """An OBJ file's text with its vertex positions replaced, everything else kept.

    For writing a shape of a mesh read from an OBJ file: polygons, UVs, groups and
    materials stay exactly as in the file, so the result imports as the same mesh (e.g.
    joined as a shape key in Blender).

    Parameters
    ----------
    data : bytes
        The original file.
    V : (n,3) float64
        New positions, one per ``v`` line, in the file's order.

    Returns
    -------
    bytes or None
        None when the file's ``v`` lines are not exactly ``n`` plain lines (then write the
        triangles with :func:`obj_bytes` instead).
    """
    V = np.asarray(V, dtype=np.float64)
    lines = data.decode("utf-8", errors="surrogateescape").split("\n")
    rows = [i for i, line in enumerate(lines) if line.startswith(("v ", "v\t"))]
    if len(rows) != len(V) or any(line.endswith("\\") for line in lines):
        return None
    for i, p in zip(rows, V):
        line = lines[i]
        end = "\r" if line.endswith("\r") else ""
        extra = line.split()[4:]
        lines[i] = f"v {p[0]:.10g} {p[1]:.10g} {p[2]:.10g}" + "".join(" " + t for t in extra) + end
    return "\n".join(lines).encode("utf-8", errors="surrogateescape")
