"""Read an OBJ or PLY file into a triangle mesh, keeping the file's vertex order.

Landmark files name vertices by their 0-based position in the mesh file, so the vertex
array must be exactly the file's vertex list: no merging of coincident vertices, no
splitting at UV seams, no dropping of unreferenced vertices. trimesh's public loaders do
split vertices at UV seams (``unmerge_faces``), so this module uses trimesh's format layer
one level down: its OBJ text scanners (``_parse_vertices``, ``_preprocess_faces``,
``_parse_faces_vectorized``) and its PLY element reader (``load_ply``'s raw elements), then
triangulates polygons (fan) and keeps UVs per face corner. trimesh is pinned (5.2.5) in
requirements.txt because these helpers are not public API. Binary PLY files whose faces mix
polygon sizes (trimesh cannot read those) go through meshio's PLY reader when meshio is
installed.
"""

import io
import re
import warnings
from pathlib import Path
from typing import NamedTuple, Optional

import numpy as np

from ..errors import MeshError
from .read_file import read_file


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
            V, corners, counts, corner_uv = _read_obj(data)
        elif ext == ".ply":
            try:
                V, corners, counts, corner_uv = _read_ply(data)
            except ValueError as e:
                # trimesh cannot read binary PLY whose faces mix polygon sizes (e.g.
                # triangles and quads, as Blender writes them); meshio can.
                if "unexpected length" not in str(e):
                    raise
                V, corners, counts, corner_uv = _read_ply_meshio(data, e)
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
    uv = None if corner_uv is None else corner_uv[take]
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
    F = np.asarray(corners, dtype=np.int64)[take]
    return F, face_polygon, take


# --------------------------------------------------------------------------- OBJ


def _read_obj(data):
    """Flat polygon corners of an OBJ file (0-based), per-corner UVs or None."""
    from trimesh import util
    from trimesh.exchange import obj as tobj

    # The same text clean-up trimesh's load_obj does before scanning.
    text = util.decode_text(data)
    text = "\n{}\n".format(text.strip().replace("\r\n", "\n").replace("\r", "\n"))
    text = text.replace("\\\n", "")

    v, _vn, vt, _vc = tobj._parse_vertices(text=text)
    if v is None:
        raise MeshError("file has no vertices ('v' lines)")
    n_lines = text.count("\nv ") + text.count("\nv\t")
    if len(v) != n_lines:
        raise MeshError(f"read {len(v)} vertices but the file has {n_lines} 'v' lines")

    # Face chunks in file order (split only at 'usemtl'; not regrouped by material,
    # so the face order of the file is kept).
    lines = []
    for _mtl, _obj, _grp, chunk in tobj._preprocess_faces(text):
        lines.extend(
            s.split("\n", 1)[0].strip() for s in re.split("^f", chunk, flags=re.MULTILINE)[1:]
        )
    if not lines:
        return v, np.zeros(0, np.int64), np.zeros(0, np.int64), None

    n = len(v)
    counts = np.fromiter((len(s.split()) for s in lines), dtype=np.int64, count=len(lines))
    total = int(counts.sum())
    corners = np.empty(total, dtype=np.int64)
    corners_vt = np.full(total, -1, dtype=np.int64)
    has_vt = True
    starts = np.cumsum(counts) - counts
    # Lines with the same number of corners and the same corner format ('v', 'v/vt',
    # 'v//vn', 'v/vt/vn') are parsed together, vectorised, as in trimesh's load_obj.
    for rows in _groups_by_format(lines, counts):
        sel = [lines[i] for i in rows.tolist()]
        c = int(counts[rows[0]])
        columns = len(sel[0].replace("/", " ").split())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            array = np.fromstring(" ".join(sel).replace("/", " "), sep=" ", dtype=np.int64)
        if array.size != len(sel) * columns:
            raise MeshError(f"cannot parse face line 'f {sel[0]}'")
        zero = np.flatnonzero((array.reshape(len(sel), -1) == 0).any(axis=1))
        if len(zero):
            raise MeshError(f"face line 'f {sel[zero[0]]}' has index 0 (OBJ indices start at 1)")
        faces, faces_tex, _faces_norm = tobj._parse_faces_vectorized(
            array=array, columns=columns, sample_line=sel[0]
        )
        pos = (starts[rows][:, None] + np.arange(c)).ravel()
        corners[pos] = _obj_index(faces.ravel(), n)
        if faces_tex is None:
            has_vt = False
        else:
            corners_vt[pos] = faces_tex.ravel()

    corner_uv = None
    if has_vt and vt is not None and len(vt):
        # positive indices were made 0-based; negative ones count from the end
        idx = np.where(corners_vt > 0, corners_vt - 1, corners_vt + len(vt))
        bad = np.flatnonzero((idx < 0) | (idx >= len(vt)))
        if len(bad):
            p = int(np.searchsorted(np.cumsum(counts), bad[0], side="right"))
            raise MeshError(
                f"face line {p} ('f {lines[p]}') refers to texture coordinate "
                f"{int(corners_vt[bad[0]])} but the file has {len(vt)} 'vt' lines"
            )
        corner_uv = np.asarray(vt, dtype=np.float64)[idx][:, :2]
    return v, corners, counts, corner_uv


def _groups_by_format(lines, counts):
    """Row groups of face lines sharing corner count and corner format.

    A line's format is told by its number of '/' and '//' (with the corner count that
    fixes 'v', 'v/vt', 'v//vn' or 'v/vt/vn'); str.count keeps this cheap.
    """
    slashes = np.fromiter((s.count("/") for s in lines), dtype=np.int64, count=len(lines))
    doubles = np.fromiter((s.count("//") for s in lines), dtype=np.int64, count=len(lines))
    key = (counts * 4096 + slashes) * 4096 + doubles
    uniq, inv = np.unique(key, return_inverse=True)
    if len(uniq) == 1:
        yield np.arange(len(lines))
        return
    order = np.argsort(inv, kind="stable")
    bounds = np.searchsorted(inv[order], np.arange(len(uniq) + 1))
    for g in range(len(uniq)):
        yield order[bounds[g] : bounds[g + 1]]


def _obj_index(raw, n):
    """1-based OBJ vertex indices to 0-based; negative ones are relative to the end."""
    raw = np.asarray(raw, dtype=np.int64)
    return np.where(raw > 0, raw - 1, raw + n)


# --------------------------------------------------------------------------- PLY


def _read_ply(data):
    """Flat polygon corners of a PLY file, per-corner UVs or None."""
    from trimesh.exchange.ply import load_ply

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        kwargs = load_ply(io.BytesIO(data), fix_texture=False, skip_materials=True)
    elements = kwargs.get("metadata", {}).get("_ply_raw", {})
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


def _read_ply_meshio(data, first_error):
    """Binary PLY with mixed polygon sizes through meshio (faces stay in file order)."""
    try:
        from meshio.ply._ply import read_buffer
    except ImportError:
        raise MeshError(
            f"cannot read this binary PLY ({first_error}); if its faces mix polygon sizes, "
            "install meshio or save it as OBJ"
        ) from None
    m = read_buffer(io.BytesIO(data))
    V = np.asarray(m.points, dtype=np.float64)[:, :3]
    blocks = [np.asarray(c.data, dtype=np.int64) for c in m.cells]
    blocks = [b.reshape(len(b), -1) for b in blocks]
    corners = np.concatenate([b.ravel() for b in blocks]) if blocks else np.zeros(0, np.int64)
    counts = (
        np.concatenate([np.full(len(b), b.shape[1], dtype=np.int64) for b in blocks])
        if blocks
        else np.zeros(0, np.int64)
    )
    corner_uv = None
    names = set(m.point_data)
    for a, b in (("texture_u", "texture_v"), ("u", "v"), ("s", "t")):
        if a in names and b in names:
            vuv = np.column_stack([np.asarray(m.point_data[k], dtype=np.float64).ravel() for k in (a, b)])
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
