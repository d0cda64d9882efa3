"""What a user gets for shape keys without LCD: nearest-point offset transfer.

Blender's Data Transfer (nearest face interpolated) or Surface Deform after lining the two
meshes up: a similarity fit of the source landmarks onto the target's, then each source
vertex takes the offsets interpolated at its closest point on the target surface. Used by
benchmarks/bench_transfer.py and tests/test_shape_transfer.py as the bar. Not part of the
solver.
"""

import numpy as np

from register_baseline import closest_points, umeyama


def barycentric(P, A, B, C):
    """Barycentric coordinates (p,3) of points P in triangles (A, B, C), each (p,3)."""
    v0, v1, v2 = B - A, C - A, P - A
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    b = (d11 * d20 - d01 * d21) / den
    c = (d00 * d21 - d01 * d20) / den
    return np.stack([1 - b - c, b, c], axis=1)


def closest_point_offsets(V_s, V_t, F_t, lm_s, lm_t, D_t):
    """Offsets of the target at the closest target point of every fitted source vertex.

    Parameters
    ----------
    V_s : (n_s,3) float64
    V_t : (n_t,3) float64, F_t : (m_t,3) int64
    lm_s, lm_t : (k,3) float64
        Landmark positions on source and target.
    D_t : (n_t,3) or (k,n_t,3) float64
        Offsets per target vertex.

    Returns
    -------
    (n_s,3) or (k,n_s,3) float64
        The offsets as they are (in the target's frame: the fit's rotation of about a
        degree and scale of 0.95 between the ICT faces only add error if undone).
    """
    s, R, t = umeyama(lm_s, lm_t)
    P, face, _ = closest_points(V_t, F_t, s * np.asarray(V_s) @ R.T + t)
    T = V_t[F_t[face]]
    bary = barycentric(P, T[:, 0], T[:, 1], T[:, 2])
    D = np.asarray(D_t, dtype=np.float64)
    return np.einsum("ij,...ijk->...ik", bary, D[..., F_t[face], :])
