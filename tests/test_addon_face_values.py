"""Per-triangle results -> polygons and corners (lcd_addon/face_values.py, numpy only, no bpy)."""

import importlib.util

import numpy as np
import pytest

from helpers import REPO
from solver.beltrami_coefficient import beltrami_coefficient

_spec = importlib.util.spec_from_file_location("face_values", REPO / "lcd_addon" / "face_values.py")
fv = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fv)


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _quad_grid(n=5):
    t = np.linspace(0, 1, n)
    X, Y = np.meshgrid(t, t)
    P = np.c_[X.ravel(), Y.ravel()]
    q = np.arange(n * n).reshape(n, n)
    quads = np.c_[q[:-1, :-1].ravel(), q[:-1, 1:].ravel(), q[1:, 1:].ravel(), q[1:, :-1].ravel()]
    return P, quads


@pytest.mark.parametrize("mu0", [0.3 + 0.2j, -0.4j, 0.0])
def test_polygon_mu_is_the_map_mu_in_the_polygon_frame(mu0):
    """An affine map with Beltrami coefficient mu0 in the plane's (x, y) frame, the polygons'
    first edges along x: every polygon reports mu0, however its triangles are cornered."""
    P, quads = _quad_grid()
    rng = np.random.default_rng(1)
    # Triangulate each quad along either diagonal, starting the triangles at varied corners.
    tris, poly = [], []
    for i, (a, b, c, d) in enumerate(quads):
        pair = [(a, b, c), (a, c, d)] if i % 2 else [(a, b, d), (b, c, d)]
        for t in pair:
            s = int(rng.integers(3))
            tris.append(t[s:] + t[:s])
            poly.append(i)
    F = np.array(tris)
    poly = np.array(poly)
    R1 = _rotation([1, 2, 3], 0.7)
    V = np.c_[P, np.zeros(len(P))] @ R1.T + [1.0, -2.0, 0.5]         # the plane in 3D
    z = P[:, 0] + 1j * P[:, 1]
    a = 1.3 * np.exp(0.4j)
    w = a * z + a * mu0 * np.conj(z)                                # f_zbar / f_z = mu0
    R2 = _rotation([-2, 1, 0.5], 1.9)
    W = np.c_[w.real, w.imag, np.zeros(len(w))] @ R2.T              # image in another plane
    mu = beltrami_coefficient(V, F, W)                              # per-triangle frames
    assert np.allclose(np.abs(mu), abs(mu0), atol=1e-12)
    first_edge = quads[:, :2]
    got = fv.polygon_mu(V, F, poly, first_edge, mu, len(quads))
    assert np.allclose(got, mu0, atol=1e-12)


def test_polygon_mu_takes_the_worst_triangle():
    P, quads = _quad_grid(3)
    F = np.r_[quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]
    poly = np.r_[np.arange(len(quads)), np.arange(len(quads))]
    V = np.c_[P, np.zeros(len(P))]
    mu = np.r_[np.full(len(quads), 0.1), np.array([0.5, 0.05, 0.2, 0.3])] + 0j
    got = np.abs(fv.polygon_mu(V, F, poly, quads[:, :2], mu, len(quads)))
    assert np.allclose(got, [0.5, 0.1, 0.2, 0.3])


def test_corner_values_scatter_and_flag_missing_corners():
    loops = np.array([[0, 1, 2], [2, 3, 0]])
    values = np.arange(12, dtype=float).reshape(2, 3, 2)
    out = fv.corner_values(loops, values, 5)
    assert np.array_equal(out[1], values[0, 1]) and np.array_equal(out[3], values[1, 1])
    assert np.array_equal(out[0], values[1, 2])           # shared corner: one of its triangles
    assert np.isnan(out[4]).all()                          # in no triangle


def test_mu_colors_ramp_and_clip():
    c = fv.mu_colors([0.0, 0.25, 0.5, 2.0], 0.5)
    assert c.shape == (4, 4) and np.all(c[:, 3] == 1)
    assert np.allclose(c[2], c[3])                        # clipped above the range
    assert c[0, 2] > c[0, 0] and c[2, 0] > c[2, 2]        # blue at 0, red at the top


def test_polygon_mu_rotates_with_the_first_edge():
    """Each triangle its own polygon, first edge any of its edges at angle theta in the plane:
    mu in that frame is mu0 * exp(-2i theta)."""
    P, quads = _quad_grid(4)
    rng = np.random.default_rng(7)
    P = P + rng.uniform(-0.05, 0.05, P.shape)
    F = np.r_[quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]
    k = rng.integers(3, size=len(F))
    first_edge = np.c_[F[np.arange(len(F)), k], F[np.arange(len(F)), (k + 1) % 3]]
    R1 = _rotation([0.3, -1, 2], 2.2)
    V = np.c_[P, np.zeros(len(P))] @ R1.T
    z = P[:, 0] + 1j * P[:, 1]
    mu0 = 0.35 - 0.25j
    W = 0.8 * z + 0.8 * mu0 * np.conj(z)
    mu = beltrami_coefficient(V, F, np.c_[W.real, W.imag])
    got = fv.polygon_mu(V, F, np.arange(len(F)), first_edge, mu, len(F))
    e = z[first_edge[:, 1]] - z[first_edge[:, 0]]
    assert np.allclose(got, mu0 * np.exp(-2j * np.angle(e)), atol=1e-12)
