"""Transfers through a dense correspondence: positions (the morph) and per-corner UVs
(docs/math.md section 13).

A dense correspondence gives, for every source vertex, the target face it lands in and its
barycentric coordinates there (see :func:`solver.locate_points.locate_points`).
"""

import numpy as np

from .errors import MeshError


def _check_correspondence(face, bary, m_t):
    face = np.asarray(face, dtype=np.int64)
    bary = np.asarray(bary, dtype=np.float64)
    if face.ndim != 1 or bary.shape != (len(face), 3):
        raise MeshError(
            f"correspondence must be face (n,) and bary (n,3), got shapes {face.shape} and {bary.shape}")
    if len(face) and (face.min() < 0 or face.max() >= m_t):
        bad = int(face[(face < 0) | (face >= m_t)][0])
        raise MeshError(f"correspondence face index {bad} out of range for {m_t} target faces")
    return face, bary


def transfer_positions(V_t, F_t, face, bary):
    """Points of the target surface given by faces and barycentric coordinates.

    Parameters
    ----------
    V_t : (n_t,d) float64
        Target vertex positions (any dimension: 3D positions, a disk map, ...).
    F_t : (m_t,3) int64
        Target faces.
    face : (n,) int64
    bary : (n,3) float64

    Returns
    -------
    X : (n,d) float64
        `sum_j bary[i,j] * V_t[F_t[face[i], j]]`.
    """
    V_t = np.asarray(V_t, dtype=np.float64)
    F_t = np.asarray(F_t, dtype=np.int64)
    face, bary = _check_correspondence(face, bary, len(F_t))
    return np.einsum("ij,ijk->ik", bary, V_t[F_t[face]])


def transfer_corner_uvs(uv_t, F_s, face, bary):
    """UVs for every source face corner, read from the target's per-corner UV map.

    The corner of source face `f` at vertex `v` gets the UV of the point where `v` lands,
    interpolated with the UVs of the corners of the target face it lands in. Since a target
    face's corners belong to one UV chart, target seams are respected: no UV is ever
    averaged across a seam. (A source face whose corners land in two different charts
    still spans the seam, as on any mesh whose triangles do not follow the target's seams.)

    Parameters
    ----------
    uv_t : (m_t,3,2) float64
        Target UVs per face corner.
    F_s : (m_s,3) int64
        Source faces.
    face : (n_s,) int64
        Target face of every source vertex.
    bary : (n_s,3) float64
        Barycentric coordinates of every source vertex in that face.

    Returns
    -------
    uv : (m_s,3,2) float64
    """
    uv_t = np.asarray(uv_t, dtype=np.float64)
    if uv_t.ndim != 3 or uv_t.shape[1:] != (3, 2):
        raise MeshError(f"target UVs must be (m_t,3,2) float, got shape {uv_t.shape}")
    face, bary = _check_correspondence(face, bary, len(uv_t))
    per_vertex = np.einsum("ij,ijk->ik", bary, uv_t[face])
    return per_vertex[np.asarray(F_s, dtype=np.int64)]
