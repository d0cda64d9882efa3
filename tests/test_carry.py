"""solver.carry: what is not registered follows what is (harmonic extension, piece
similarity, pieces of one template), and the closest points that give it UVs."""

import numpy as np
import pytest

from helpers import disk_mesh, sphere_mesh
from solver.carry import harmonic_carry, piece_carry, template_pieces
from solver.closest_points import ClosestPoints
from solver.pieces import mesh_pieces


def rotation(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_harmonic_carry_keeps_a_translation_and_stays_within_the_known_values():
    V, F = disk_mesh(6, jitter=0.2, seed=3)
    known = np.linalg.norm(V[:, :2], axis=1) < 0.5
    D = np.zeros_like(V)
    D[known] = [0.3, -0.2, 0.1]
    out, reached = harmonic_carry(F, len(V), known, D)
    assert reached.all()
    assert np.allclose(out, [0.3, -0.2, 0.1])
    # a varying field: the extension obeys the maximum principle
    D[known, 0] = V[known, 0]
    out, _ = harmonic_carry(F, len(V), known, D)
    assert out[:, 0].max() <= V[known, 0].max() + 1e-12 and out[:, 0].min() >= V[known, 0].min() - 1e-12


def test_harmonic_carry_leaves_what_is_not_joined_to_the_known_vertices():
    V1, F1 = disk_mesh(3)
    F = np.vstack([F1, F1 + len(V1)])
    known = np.zeros(2 * len(V1), bool)
    known[:5] = True
    D = np.zeros((2 * len(V1), 3))
    D[:5] = 1.0
    out, reached = harmonic_carry(F, 2 * len(V1), known, D)
    assert reached[:len(V1)].all() and not reached[len(V1):].any()
    assert np.all(out[len(V1):] == 0)


def test_a_piece_follows_the_rigid_motion_of_the_surface_near_it():
    Vs, Fs = disk_mesh(6)
    Ve, _ = sphere_mesh(1, 0.15, (0.2, 0.1, 0.2))
    V = np.vstack([Vs, Ve])
    R, t = rotation(0.3), np.array([0.5, -1.0, 2.0])
    X_reg = 1.2 * Vs @ R.T + t
    X = piece_carry(V, V.copy(), [np.arange(len(Vs), len(V))], Vs, X_reg)
    assert np.allclose(X[len(Vs):], 1.2 * Ve @ R.T + t)
    assert np.array_equal(X[:len(Vs)], Vs)            # only the piece is written


def test_a_piece_follows_the_surface_near_it_not_the_far_one():
    Vs, _ = disk_mesh(8, radius=4.0)
    Ve, _ = sphere_mesh(1, 0.2, (-3.0, 0, 0.3))
    V = np.vstack([Vs, Ve])
    X_reg = Vs.copy()
    X_reg[Vs[:, 0] > 0] += [0, 0, 1.0]                 # the far half moves, the near half not
    X = piece_carry(V, V.copy(), [np.arange(len(Vs), len(V))], Vs, X_reg)
    assert np.abs(X[len(Vs):] - Ve).max() < 0.05


@pytest.mark.parametrize("some", [False, True])
def test_closest_points_match_brute_force_near_the_surface(some):
    """On the whole mesh, and on some of its faces (as the carry asks: the vertices of the
    other faces are never candidates)."""
    V, F = disk_mesh(8, z=lambda x, y: 0.3 * np.sin(2 * x) * y, jitter=0.2, seed=1)
    if some:
        F = F[V[F].mean(axis=1)[:, 0] > 0]
    rng = np.random.default_rng(0)
    near = np.unique(F)
    Q = V[near[rng.integers(len(near), size=300)]] + rng.normal(0, 0.02, (300, 3))
    face, bary, dist = ClosestPoints(V, F, k=1).query(Q)
    assert len(face) == len(Q)
    P = np.einsum("ij,ijk->ik", bary, V[F[face]])
    assert np.allclose(np.linalg.norm(P - Q, axis=1), dist)
    from solver.closest_points import closest_point_barycentric

    T = V[F]
    best = np.array([np.min(np.linalg.norm(np.einsum("ij,ijk->ik", closest_point_barycentric(q, T[:, 0], T[:, 1], T[:, 2]),
                                                      T) - q, axis=1)) for q in Q])
    assert np.allclose(dist, best, atol=1e-12)
    if some:  # points nearest a vertex of the other faces still get a point of these faces
        away = np.setdiff1d(np.arange(len(V)), near)
        face, bary, dist = ClosestPoints(V, F, k=1).query(V[away])
        assert len(face) == len(away)
        nearest = np.linalg.norm(V[away][:, None] - V[near][None], axis=2).min(axis=1)
        assert np.all(dist <= nearest + 1e-12)


def test_template_pieces_pair_mirrored_pieces_without_swapping():
    Vd, Fd = disk_mesh(2)
    Ve, Fe = sphere_mesh(1, 0.1)
    left, right = Ve + [-1, 0, 0], Ve + [1, 0, 0]
    V_t = np.vstack([Vd, left, right])
    F_t = np.vstack([Fd, Fe + len(Vd), Fe + len(Vd) + len(Ve)])
    # the source: the same pieces in the other order, carried 0.6 off towards the middle
    V_s = np.vstack([Vd, right, left])
    F_s = F_t.copy()
    X = V_s.copy()
    X[len(Vd):len(Vd) + len(Ve)] -= [0.6, 0, 0]
    X[len(Vd) + len(Ve):] += [0.6, 0, 0]
    fp_s, _, _ = mesh_pieces(F_s, len(V_s))
    fp_t, _, _ = mesh_pieces(F_t, len(V_t))
    pairs = template_pieces(F_s, fp_s, [1, 2], F_t, fp_t, 0, X, V_t, reach=2.0)
    assert len(pairs) == 2
    for ids_s, ids_t in pairs:
        assert np.allclose(V_s[ids_s], V_t[ids_t])    # right onto right, left onto left
    assert template_pieces(F_s, fp_s, [1, 2], F_t, fp_t, 0, X, V_t, reach=0.1) == []


def test_assignment_of_few_pieces_is_the_least_total_one():
    from scipy.optimize import linear_sum_assignment

    from solver.carry import _assignment

    rng = np.random.default_rng(3)
    for k, n in [(1, 1), (1, 4), (2, 2), (3, 3), (2, 5), (4, 2), (3, 6), (9, 9)]:
        for _ in range(5):
            D = rng.random((k, n))
            rows, cols = _assignment(D)
            want_r, want_c = linear_sum_assignment(D)
            assert len(rows) == min(k, n) and np.all(np.diff(rows) > 0)
            assert len(set(cols.tolist())) == len(cols)
            assert np.isclose(D[rows, cols].sum(), D[want_r, want_c].sum(), rtol=0, atol=1e-12)
