"""1-to-4 midpoint subdivision that keeps the vertex ids (so landmarks stay valid)."""

import numpy as np


def subdivide(V, F, uv=None):
    """1-to-4 midpoint subdivision; vertex ids 0..n-1 kept, edge midpoints appended.

    Every triangle is split at its edge midpoints into four: face ``f``'s children are
    faces ``f``, ``f + m``, ``f + 2m`` (the corner ones) and ``f + 3m`` (the middle one).
    Orientation is kept.

    Parameters
    ----------
    V : (n,3) float64
    F : (m,3) int
    uv : (m,3,2) float64, optional
        Per-corner UVs, interpolated at the midpoints.

    Returns
    -------
    V2 : (n+e,3) float64
        ``V`` followed by the ``e`` edge midpoints.
    F2 : (4m,3) int64
    uv2 : (4m,3,2) float64 or None
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n, m = len(V), len(F)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = np.minimum(E[:, 0], E[:, 1]) * n + np.maximum(E[:, 0], E[:, 1])
    uk, inv = np.unique(key, return_inverse=True)
    a, b = uk // n, uk % n
    V2 = np.concatenate([V, 0.5 * (V[a] + V[b])])
    mid = (n + inv).reshape(3, m).T  # mid[:, 0] on edge (0,1), 1 on (1,2), 2 on (2,0)
    c0, c1, c2 = F[:, 0], F[:, 1], F[:, 2]
    m01, m12, m20 = mid[:, 0], mid[:, 1], mid[:, 2]
    F2 = np.concatenate([np.c_[c0, m01, m20], np.c_[m01, c1, m12], np.c_[m20, m12, c2], np.c_[m01, m12, m20]])
    if uv is None:
        return V2, F2, None
    u0, u1, u2 = uv[:, 0], uv[:, 1], uv[:, 2]
    h01, h12, h20 = 0.5 * (u0 + u1), 0.5 * (u1 + u2), 0.5 * (u2 + u0)
    uv2 = np.concatenate([np.stack([u0, h01, h20], 1), np.stack([h01, u1, h12], 1),
                          np.stack([h20, h12, u2], 1), np.stack([h01, h12, h20], 1)])
    return V2, F2, uv2
