"""Beltrami coefficients of PL maps: hand-computed affine cases, then 3D surfaces."""

import numpy as np
import pytest

from disk_meshes import planar_disk
from solver.beltrami_coefficient import affine_coefficients, beltrami_coefficient, triangle_coordinates
from tolerances import FLOAT as EXACT


def test_affine_map_hand_computed():
    # w = 2z + 0.5 conj(z) on the unit right triangle: f_z = 2, f_zbar = 0.5, mu = 1/4
    V = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    F = np.array([[0, 1, 2]])
    z = V[:, 0] + 1j * V[:, 1]
    w = 2 * z + 0.5 * np.conj(z)
    a, b = affine_coefficients(triangle_coordinates(V, F), w[F])
    assert a[0] == pytest.approx(2)
    assert b[0] == pytest.approx(0.5)
    assert beltrami_coefficient(V, F, w)[0] == pytest.approx(0.25)


def test_affine_maps_on_a_disk():
    uv, F = planar_disk(500, seed=3)
    z = uv[:, 0] + 1j * uv[:, 1]
    for a, b in [(1.0, 0.0), (1 + 2j, 0.3 - 0.4j), (0.5j, -0.2)]:
        mu = beltrami_coefficient(uv, F, a * z + b * np.conj(z) + 0.7)
        assert np.abs(mu - b / a).max() < EXACT


def test_orientation_reversal_gives_modulus_above_one():
    uv, F = planar_disk(300)
    z = uv[:, 0] + 1j * uv[:, 1]
    mu = beltrami_coefficient(uv, F, np.conj(z) + 0.1 * z)
    assert np.all(np.abs(mu) > 1)


def test_surface_triangles_are_laid_flat_isometrically():
    # A planar mesh rotated into 3D: its identity map and its rotation have mu = 0, and
    # an in-plane affine stretch keeps |mu| whatever the embedding.
    uv, F = planar_disk(400, seed=1)
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    if np.linalg.det(Q) < 0:
        Q[:, 0] *= -1
    V = np.c_[uv, np.zeros(len(uv))] @ Q.T + [1.0, -2.0, 3.0]
    assert np.abs(beltrami_coefficient(V, F, V)).max() < EXACT
    assert np.abs(beltrami_coefficient(V, F, uv)).max() < EXACT
    z = uv[:, 0] + 1j * uv[:, 1]
    w = 1.5 * z + 0.3 * np.conj(z)
    assert np.abs(np.abs(beltrami_coefficient(V, F, w)) - 0.2).max() < EXACT


def test_degenerate_image_triangle_reports_a_fold():
    V = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    F = np.array([[0, 1, 2]])
    W = np.zeros((3, 2))
    assert abs(beltrami_coefficient(V, F, W)[0]) >= 1


def test_signed_areas_are_positive_for_kept_and_negative_for_mirrored_triangles():
    from solver.beltrami_coefficient import signed_areas

    V = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    F = np.array([[0, 1, 2], [0, 2, 1]])
    assert np.allclose(signed_areas(V, F), [1.0, -1.0])
    z = V[:, 0] + 1j * V[:, 1]
    assert np.allclose(signed_areas(z, F), [1.0, -1.0])


def test_disk_map_problem_names_folds_and_a_boundary_out_of_order():
    from helpers import disk_mesh
    from solver.beltrami_coefficient import disk_map_problem
    from solver.boundary_loop import boundary_loop

    V, F = disk_mesh(4)
    uv = V[:, :2] / np.abs(V[:, :2]).max()
    loop = boundary_loop(F)
    uv[loop] /= np.linalg.norm(uv[loop], axis=1, keepdims=True)
    assert disk_map_problem(uv, F, loop) is None
    assert disk_map_problem(uv[:, 0] + 1j * uv[:, 1], F, loop) is None
    folded = uv.copy()
    folded[0] = uv[loop[0]] * 1.5  # the centre pulled out past the circle
    msg = disk_map_problem(folded, F, loop)
    assert msg.startswith("folds or collapses") and "first: face" in msg
    assert disk_map_problem(uv, F, loop[::-1]) == "boundary is not in counter-clockwise order around the circle"
