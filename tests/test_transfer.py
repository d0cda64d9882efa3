"""Transfers through a dense correspondence (solver.transfer): positions and per-corner UVs,
which keep to the target's UV charts, and the correspondence checked."""

import numpy as np
import pytest

from solver.errors import MeshError
from solver.locate_points import locate_points
from solver.transfer import transfer_corner_uvs, transfer_positions


def test_positions_are_the_barycentric_combinations_of_the_face_corners():
    rng = np.random.default_rng(0)
    V_t = rng.normal(size=(10, 3))
    F_t = np.array([[0, 1, 2], [2, 3, 4], [5, 6, 7], [7, 8, 9]])
    face = rng.integers(0, len(F_t), 50)
    bary = rng.dirichlet(np.ones(3), 50)
    X = transfer_positions(V_t, F_t, face, bary)
    expected = np.array([b @ V_t[F_t[f]] for f, b in zip(face, bary)])
    assert X.shape == (50, 3) and np.abs(X - expected).max() < 1e-15
    corner = transfer_positions(V_t, F_t, np.array([1]), np.array([[0.0, 0.0, 1.0]]))
    assert np.array_equal(corner[0], V_t[4])  # a corner's weight 1 gives that vertex
    assert transfer_positions(V_t[:, :2], F_t, face, bary).shape == (50, 2)  # any dimension


def test_corner_uvs_respect_target_seams():
    # Target: a square split into two triangles whose UVs live in two separate charts.
    V_t = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    F_t = np.array([[0, 1, 2], [0, 2, 3]])
    uv_t = np.array([[[0, 0], [0.4, 0], [0.4, 0.4]], [[0.6, 0.6], [1.0, 1.0], [0.6, 1.0]]])
    P = np.array([[0.7, 0.2], [0.2, 0.7], [0.5, 0.5]])
    face, bary, _ = locate_points(V_t, F_t, P)
    F_s = np.array([[0, 1, 2]])
    uv = transfer_corner_uvs(uv_t, F_s, face, bary)
    assert uv.shape == (1, 3, 2)
    assert np.allclose(uv[0, 0], 0.4 * np.array([0.7, 0.2]))              # chart A: uv = 0.4 * xy
    assert np.allclose(uv[0, 1], [0.6, 0.6] + 0.4 * np.array([0.2, 0.7]))  # chart B: offset
    # A point on the seam takes one face's chart, not an average of the two.
    ok_a = np.allclose(uv[0, 2], [0.2, 0.2])
    ok_b = np.allclose(uv[0, 2], [0.8, 0.8])
    assert ok_a or ok_b


def test_transfer_rejects_out_of_range_faces():
    with pytest.raises(MeshError, match="out of range"):
        transfer_positions(np.zeros((3, 3)), np.array([[0, 1, 2]]), np.array([1]), np.ones((1, 3)) / 3)
