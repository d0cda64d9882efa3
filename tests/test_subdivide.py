"""Midpoint subdivision: vertex ids kept, four oriented children per face that tile it."""

import numpy as np

from disk_meshes import planar_disk
from solver.beltrami_coefficient import signed_areas
from solver.subdivide import subdivide


def test_children_tile_their_parent_with_its_orientation():
    uv, F = planar_disk(300, seed=2)
    V = np.column_stack([uv, np.zeros(len(uv))])
    corner_uv = uv[F]
    V2, F2, uv2 = subdivide(V, F, corner_uv)
    m = len(F)
    assert len(F2) == 4 * m and np.array_equal(V2[:len(V)], V)
    a = signed_areas(uv, F)
    a2 = signed_areas(V2[:, :2], F2)
    assert np.all(a2 > 0)
    assert np.allclose(a2.reshape(4, m).sum(axis=0), a)  # children f, f+m, f+2m, f+3m
    assert np.allclose(a2.reshape(4, m), a / 4)
    # the corner children keep the parent's corners; UVs follow the positions here
    assert np.array_equal(F2[:m, 0], F[:, 0]) and np.array_equal(F2[m:2 * m, 1], F[:, 1])
    assert np.allclose(uv2, V2[F2][:, :, :2])
    # each interior edge's midpoint is made once: V + E new vertices (Euler: E = V + F - 1)
    assert len(V2) == len(V) + (len(V) + m - 1)
