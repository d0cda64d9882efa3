"""Read an OBJ or PLY file into a triangle mesh, keeping the file's vertex order.

Landmark files name vertices by their 0-based position in the mesh file, so the vertex
array must be exactly the file's vertex list: no merging of coincident vertices, no
splitting at UV seams, no dropping of unreferenced vertices. OBJ files are read by
:mod:`.read_obj` (every broken line refused with its line number). PLY files go through
trimesh's format layer one level down (its element reader, ``load_ply``'s raw elements:
trimesh's public loaders split vertices at UV seams); trimesh is pinned (5.2.5) in
requirements.txt because that helper is not public API. Binary PLY files whose faces mix
polygon sizes (trimesh cannot read those) are read by :mod:`.read_ply`. Polygons are
split into fans; UVs stay per face corner.
"""

import io
import warnings
from pathlib import Path
from typing import NamedTuple, Optional

import numpy as np

from ..errors import MeshError
from .read_file import read_file
from .read_obj import read_obj
from .read_ply import binary_ply_elements


class Mesh(NamedTuple):
    """A triangle mesh as read from a file.

    Attributes
    ----------
    V : (n,3) float64
        Vertex positions, in the file's order (row i is the file's vertex i, 0-based).
    F : (m,3) int64
        Triangles; polygons of the file are split into fans.
    uv : (m,3,2) float64 or None
        Texture coordinates per face corner (OBJ ``vt`` referenced by ``f v/vt``, PLY
        per-face ``texcoord`` or per-vertex ``s,t``/``u,v``), or None when the file has none.
    face_polygon : (m,) int64
        For each triangle, the index of the file polygon (face line / face element) it
        comes from.
    """

    V: np.ndarray
    F: np.ndarray
    uv: Optional[np.ndarray]
    face_polygon: np.ndarray


def read_mesh(path):
    """Read an OBJ or PLY file.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.obj`` or ``.ply`` file (ASCII or binary PLY).

    Returns
    -------
    mesh : Mesh
        ``V`` (n,3) float64 with exactly the file's vertices in the file's order,
        ``F`` (m,3) int64 (polygons fan-triangulated), ``uv`` (m,3,2) float64 or None,
        ``face_polygon`` (m,) int64. Faces are not validated here (see
        :func:`solver.validate.validate_mesh`), except that every index must name a
        vertex of the file.

    Raises
    ------
    MeshError
        If the file is missing, empty, of an unsupported format, unreadable, or has no
        vertices or no faces. The message names the path.
    """
    path = Path(path)
    data = read_file(path, MeshError)
    ext = path.suffix.lower()
    try:
        if ext == ".obj":
            V, corners, counts, corner_uv = read_obj(data)
        elif ext == ".ply":
            V, corners, counts, corner_uv = _read_ply(data)
        else:
            raise MeshError(f"unsupported mesh format '{path.suffix}' (expected .obj or .ply)")
    except MeshError as e:
        raise MeshError(f"{path}: {e}") from None
    except Exception as e:  # the format layer raises anything on garbage input
        raise MeshError(f"{path}: cannot parse {ext[1:].upper()} file ({type(e).__name__}: {e})") from None

    n = len(V)
    if n == 0:
        raise MeshError(f"{path}: file has no vertices")
    if len(counts) == 0:
        raise MeshError(f"{path}: file has no faces")
    small = np.flatnonzero(counts < 3)
    if len(small):
        raise MeshError(
            f"{path}: polygon {int(small[0])} has {int(counts[small[0]])} vertices (at least 3 needed)"
        )
    bad = np.flatnonzero((corners < 0) | (corners >= n))
    if len(bad):
        p = int(np.searchsorted(np.cumsum(counts), bad[0], side="right"))
        raise MeshError(
            f"{path}: polygon {p} refers to vertex {int(corners[bad[0]])}, out of range "
            f"(the file has {n} vertices, 0-based)"
        )

    F, face_polygon, take = _fan_triangulate(corners, counts)
    uv = None if corner_uv is None else np.take(corner_uv, take, axis=0)  # (row gathers: 5x indexing's speed)
    return Mesh(np.ascontiguousarray(V, dtype=np.float64), F, uv, face_polygon)


def _fan_triangulate(corners, counts):
    """Split polygons into fans ``(c0, ci, ci+1)``.

    Returns the triangles (t,3) int64, the source polygon of each (t,) and the
    (t,3) positions in the flat corner array each triangle corner came from.
    """
    counts = np.asarray(counts, dtype=np.int64)
    starts = np.cumsum(counts) - counts
    ntri = counts - 2
    face_polygon = np.repeat(np.arange(len(counts), dtype=np.int64), ntri)
    first_tri = np.cumsum(ntri) - ntri
    j = np.arange(len(face_polygon), dtype=np.int64) - first_tri[face_polygon] + 1
    a = starts[face_polygon]
    take = np.stack([a, a + j, a + j + 1], axis=1)
    F = np.take(np.asarray(corners, dtype=np.int64), take)
    return F, face_polygon, take


# --------------------------------------------------------------------------- PLY


def _ply_elements(data):
    """A PLY file's raw elements: trimesh's reader, or :mod:`.read_ply`'s for a binary
    file whose faces mix polygon sizes (trimesh refuses those)."""
    try:
        from trimesh.exchange.ply import load_ply
    except ImportError as e:
        raise MeshError(_missing_module(e, "reading PLY files")) from None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            kwargs = load_ply(io.BytesIO(data), fix_texture=False, skip_materials=True)
    except ValueError as e:
        if "unexpected length" not in str(e):
            raise
        return binary_ply_elements(data)
    return kwargs.get("metadata", {}).get("_ply_raw", {})


def _missing_module(e, what):
    package = (e.name or "trimesh").split(".")[0]
    return (f"{what} needs the Python package '{package}', which this Python lacks: run the "
            "project's environment (.venv/bin/python, made by `make demo`) or install the "
            "dependencies (pip install -r requirements.txt)")


def _read_ply(data):
    """Flat polygon corners of a PLY file, per-corner UVs or None."""
    elements = _ply_elements(data)
    if "vertex" not in elements or not elements["vertex"]["length"]:
        raise MeshError("file has no 'vertex' element")
    vdata = elements["vertex"]["data"]
    V = np.column_stack([np.asarray(vdata[k], dtype=np.float64).ravel() for k in "xyz"])
    if "face" not in elements or not elements["face"]["length"]:
        return V, np.zeros(0, np.int64), np.zeros(0, np.int64), None
    fdata = elements["face"]["data"]
    names = _names(fdata)
    name = next((k for k in ("vertex_indices", "vertex_index") if k in names), None)
    if name is None:
        raise MeshError(f"face element has no 'vertex_indices' property (has {sorted(names)})")
    corners, counts = _flat_lists(fdata[name], np.int64)
    corner_uv = None
    if "texcoord" in names:
        flat, tcounts = _flat_lists(fdata["texcoord"], np.float64)
        if np.array_equal(tcounts, 2 * counts):
            corner_uv = flat.reshape(-1, 2)
    if corner_uv is None:
        vnames = _names(vdata)
        for a, b in (("texture_u", "texture_v"), ("u", "v"), ("s", "t")):
            if a in vnames and b in vnames:
                vuv = np.column_stack(
                    [np.asarray(vdata[k], dtype=np.float64).ravel() for k in (a, b)]
                )
                ok = (corners >= 0) & (corners < len(V))
                corner_uv = np.zeros((len(corners), 2))
                corner_uv[ok] = vuv[corners[ok]]
                break
    return V, corners, counts, corner_uv


def _names(data):
    if isinstance(data, dict):
        return set(data.keys())
    return set(data.dtype.names or ())


def _flat_lists(col, dtype):
    """A PLY list property as (flat values, count per element)."""
    col = np.asarray(col)
    if col.dtype.names is not None and "f1" in col.dtype.names:  # binary: (count, values)
        col = col["f1"]
    if col.dtype == object:
        parts = [np.asarray(p, dtype=dtype).ravel() for p in col]
        counts = np.fromiter((len(p) for p in parts), dtype=np.int64, count=len(parts))
        flat = np.concatenate(parts) if parts else np.zeros(0, dtype)
        return flat, counts
    col = col.reshape(len(col), -1)
    return col.astype(dtype).ravel(), np.full(len(col), col.shape[1], dtype=np.int64)
