"""Planar disk meshes generated for tests and benchmarks."""

import numpy as np
from scipy.spatial import Delaunay


def planar_disk(faces=8000, seed=0, jitter=0.25):
    """A Delaunay triangulation of the unit disk with about `faces` triangles.

    Concentric rings of points (ring j has about 6j points), jittered inside the disk,
    the outer ring exactly on the circle.

    Returns
    -------
    uv : (n,2) float64
    F : (m,3) int64
        Positively oriented.
    """
    rng = np.random.default_rng(seed)
    R = max(2, int(round(np.sqrt(faces / 6.0))))
    pts = [np.zeros((1, 2))]
    for j in range(1, R + 1):
        k = 6 * j
        th = 2 * np.pi * (np.arange(k) + rng.uniform(-jitter, jitter, k) * (j < R)) / k + rng.uniform(0, 2 * np.pi)
        r = np.full(k, j / R)
        if j < R:
            r = r + rng.uniform(-jitter, jitter, k) / R
        pts.append(np.column_stack([r * np.cos(th), r * np.sin(th)]))
    uv = np.concatenate(pts)
    F = Delaunay(uv).simplices.astype(np.int64)
    Z = uv[F]
    area = np.cross(Z[:, 1] - Z[:, 0], Z[:, 2] - Z[:, 0])
    F[area < 0] = F[area < 0][:, [0, 2, 1]]
    return uv, F
