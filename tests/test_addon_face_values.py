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


def _srgb(linear):
    c = np.asarray(linear)[..., :3]
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def test_mu_colors_ramp_scaled_to_the_face_not_the_neck():
    """A face whose |mu| is even (0.06-0.12) with a neck at 0.6-0.7 on 30% of the faces: the
    ramp's top is twice the median, so the face spans over a quarter of the ramp and the neck
    is at its top, where a range up to the preference's 0.5 would put the whole face in its
    bottom quarter."""
    rng = np.random.default_rng(3)
    face = rng.uniform(0.06, 0.12, 700)
    mu_abs = np.r_[face, rng.uniform(0.6, 0.7, 300)]
    top = fv.mu_color_range(mu_abs, 0.5)
    assert abs(top - 2 * np.median(mu_abs)) < 1e-12 and top < 0.5
    c = _srgb(fv.mu_colors(mu_abs, 0.5))
    assert c.shape == (1000, 3)
    lo, hi = c[np.argmin(face)], c[np.argmax(face)]
    assert (face.max() - face.min()) / top > 0.25 and face.max() / top < 0.7
    assert np.abs(hi - lo).max() > 0.25                   # the face's own range is visible
    assert np.allclose(c[700:], c[700])                    # neck: all at the top (yellow)
    assert c[700, 0] > 0.9 and c[700, 1] > 0.85 and c[700, 2] < 0.2
    # viridis runs dark purple -> yellow, brighter all the way (perceptual)
    ramp = _srgb(fv.mu_colors(np.linspace(0, top, 50), 0.5))
    lum = ramp @ [0.2126, 0.7152, 0.0722]
    assert np.all(np.diff(lum) > 0) and ramp[0, 2] > ramp[0, 1]


def test_mu_colors_range_is_capped_and_floored():
    assert fv.mu_color_range([0.4, 0.5, 0.6], 0.5) == 0.5            # the preference caps it
    assert fv.mu_color_range(np.full(10, 1e-4), 0.5) == fv.MIN_RANGE  # identity noise stays dark
    c = _srgb(fv.mu_colors(np.r_[0.0, np.full(9, 1e-4)], 0.5))
    assert np.abs(c - c[0]).max() < 0.01


def test_mu_colors_folded_and_collapsed_faces_are_off_the_ramp():
    mu_abs = np.r_[np.linspace(0.0, 0.3, 20), 0.1, 1.0, 1e3, np.inf]
    folded = np.zeros(len(mu_abs), dtype=bool)
    folded[20] = True                                   # |mu| 0.1, but folded
    c = fv.mu_colors(mu_abs, 0.5, folded)
    red = fv._srgb_to_linear(fv.FOLDED_SRGB)
    assert np.allclose(c[20:, :3], red) and np.all(c[:, 3] == 1)
    ramp = _srgb(fv.mu_colors(np.linspace(0, 0.99, 200), 1.0))
    assert np.linalg.norm(ramp - np.asarray(fv.FOLDED_SRGB), axis=1).min() > 0.5
    # folded and collapsed faces do not set the range
    assert fv.mu_color_range(mu_abs, 0.5, folded) == fv.mu_color_range(mu_abs[:20], 0.5)


def test_polygon_any():
    polygon = np.array([0, 0, 1, 2, 2, 2])
    got = fv.polygon_any(polygon, [False, True, False, False, False, False], 4)
    assert got.tolist() == [True, False, False, False]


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
