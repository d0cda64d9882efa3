"""Point location in a planar triangulation (solver.locate_points): points inside land in
the face that contains them, exactly; points outside snap to the closest boundary point;
crowded maps go to the finer grid; hints change nothing; bad queries are named."""

import numpy as np
import pytest
from scipy.spatial import Delaunay

from tolerances import BARY_SUM

from solver.errors import MeshError
from solver.locate_points import locate_points
from solver.transfer import transfer_positions

#: Barycentric coordinates are never below this.
BARY_MIN = -1e-9


def _random_disk(n_interior=3000, n_boundary=200, seed=0):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 2 * np.pi, n_boundary))
    B = np.c_[np.cos(t), np.sin(t)]
    r = np.sqrt(rng.random(n_interior)) * 0.97
    a = rng.uniform(0, 2 * np.pi, n_interior)
    uv = np.r_[B, np.c_[r * np.cos(a), r * np.sin(a)]]
    F = Delaunay(uv).simplices.astype(np.int64)
    e1 = uv[F[:, 1]] - uv[F[:, 0]]
    e2 = uv[F[:, 2]] - uv[F[:, 0]]
    neg = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    F[neg] = F[neg][:, ::-1]
    return uv, F


def _inside(uv, F, face, P, tol=1e-12):
    T = uv[F[face]]
    out = []
    for k in range(3):
        a, b = T[:, k], T[:, (k + 1) % 3]
        out.append((b[:, 0] - a[:, 0]) * (P[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (P[:, 0] - a[:, 0]))
    return np.min(out, axis=0) >= -tol


def test_locate_points_inside_is_exact_and_in_the_returned_face():
    uv, F = _random_disk()
    rng = np.random.default_rng(1)
    r = np.sqrt(rng.random(20000)) * 0.9
    a = rng.uniform(0, 2 * np.pi, 20000)
    P = np.c_[r * np.cos(a), r * np.sin(a)]
    face, bary, dist = locate_points(uv, F, P)
    assert face.dtype == np.int64 and face.shape == (len(P),) and bary.shape == (len(P), 3)
    assert np.all(dist == 0)
    assert bary.min() >= BARY_MIN and np.abs(bary.sum(axis=1) - 1).max() <= BARY_SUM
    assert np.all(_inside(uv, F, face, P))
    rec = transfer_positions(uv, F, face, bary)
    assert np.abs(rec - P).max() < 1e-13


def test_locate_points_at_vertices_gives_the_vertex():
    uv, F = _random_disk(seed=2)
    face, bary, dist = locate_points(uv, F, uv)
    rec = transfer_positions(uv, F, face, bary)
    assert np.abs(rec - uv).max() < 1e-13
    # Each vertex's face has it as a corner, with weight 1 there.
    corner = F[face] == np.arange(len(uv))[:, None]
    assert np.all(corner.any(axis=1))
    assert np.allclose(bary[corner], 1.0, atol=1e-12)


def test_locate_points_snaps_outside_points_to_the_closest_boundary_point():
    uv, F = _random_disk(seed=3)
    rng = np.random.default_rng(4)
    t = rng.uniform(0, 2 * np.pi, 3000)
    rad = rng.uniform(1.0, 1.5, 3000)
    P = np.c_[rad * np.cos(t), rad * np.sin(t)]
    face, bary, dist = locate_points(uv, F, P)
    assert bary.min() >= BARY_MIN and np.abs(bary.sum(axis=1) - 1).max() <= BARY_SUM
    rec = transfer_positions(uv, F, face, bary)
    assert np.allclose(np.linalg.norm(rec - P, axis=1), dist, atol=1e-13)
    # Brute force: the closest point on the boundary polygon.
    from solver.boundary_loop import boundary_loop

    loop = boundary_loop(F)
    a = uv[loop]
    d = uv[np.roll(loop, -1)] - a
    s = np.clip(np.einsum("pej,ej->pe", P[:, None] - a[None], d) / np.einsum("ej,ej->e", d, d), 0, 1)
    cp = a[None] + s[..., None] * d[None]
    best = np.linalg.norm(P[:, None] - cp, axis=2).min(axis=1)
    assert np.abs(dist - best).max() < 1e-12
    # The located point is on the boundary: one barycentric coordinate is zero.
    assert np.all(bary.min(axis=1) == 0)


def test_locate_points_on_a_strongly_graded_mesh():
    # Conformal maps crowd faces (here: density growing ~1000x towards the centre), which
    # sends crowded grid cells to a finer sub-grid.
    from solver.locate_points import PointLocator

    rng = np.random.default_rng(8)
    n = 20000
    r = rng.random(n) ** 4 * 0.97
    a = rng.uniform(0, 2 * np.pi, n)
    t = np.linspace(0, 2 * np.pi, 150, endpoint=False)
    uv = np.r_[np.c_[np.cos(t), np.sin(t)], np.c_[r * np.cos(a), r * np.sin(a)]]
    F = Delaunay(uv).simplices.astype(np.int64)
    e1, e2 = uv[F[:, 1]] - uv[F[:, 0]], uv[F[:, 2]] - uv[F[:, 0]]
    neg = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    F[neg] = F[neg][:, ::-1]
    loc = PointLocator(uv, F)
    assert loc._sub is not None  # the case this test is about
    P = np.r_[uv[F].mean(axis=1), rng.normal(0, 0.01, (5000, 2))]
    face, bary, dist = loc.locate(P)
    assert np.all(dist == 0)
    assert np.all(_inside(uv, F, face, P))
    assert np.abs(transfer_positions(uv, F, face, bary) - P).max() < 1e-13


def test_point_locator_hints_do_not_change_the_answer():
    from solver.locate_points import PointLocator

    uv, F = _random_disk(seed=6)
    loc = PointLocator(uv, F)
    rng = np.random.default_rng(7)
    P = np.r_[uv[F].mean(axis=1), rng.uniform(-1.2, 1.2, (2000, 2))]
    f0, b0, d0 = loc.locate(P)
    hint = rng.integers(0, len(F), (len(P), 3))
    hint[: len(F), 0] = np.arange(len(F))  # the right face among wrong ones
    f1, b1, d1 = loc.locate(P, hint=hint)
    assert np.all(f1[: len(F)] == np.arange(len(F)))
    assert np.abs(transfer_positions(uv, F, f1, b1) - transfer_positions(uv, F, f0, b0)).max() < 1e-13
    assert np.allclose(d0, d1, atol=1e-13)
    with pytest.raises(MeshError, match="hint"):
        loc.locate(P[:2], hint=np.array([[0], [len(F)]]))


def test_locate_points_rejects_bad_shapes():
    uv, F = _random_disk(n_interior=50, n_boundary=20)
    with pytest.raises(MeshError, match="query points"):
        locate_points(uv, F, np.zeros((4, 3)))
    with pytest.raises(MeshError, match="not finite"):
        locate_points(uv, F, np.array([[0.0, np.nan]]))
