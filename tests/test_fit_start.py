"""The fit template's start (solver.fit_start; docs/math.md section 11): the landmark
similarity, or the landmark affine map when it predicts left-out landmarks better."""

import numpy as np
import pytest

from helpers import shared_landmarks, shared_mesh

from solver.fit_start import start_positions
from solver.similarity import similarity

#: Seven face-like landmarks (subject's right is -x, +y up, +z out of the face): outer and
#: inner eye corners, the nose tip, the mouth corners.
FACE = np.array([[-1.0, 0.0, 0.0], [-0.4, 0.0, 0.05], [0.4, 0.0, 0.05], [1.0, 0.0, 0.0],
                 [0.0, -0.5, 0.6], [-0.55, -1.2, 0.1], [0.55, -1.2, 0.1]])


def _rotation(axis, degrees):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = np.radians(degrees)
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def _source(n=200, seed=0):
    return np.random.default_rng(seed).normal(size=(n, 3))


def test_proportions_changed_take_the_affine_map_exactly():
    """A longer, narrower, flatter face (an affine change of proportions) turned and moved:
    without a rim the start is that affine map on every vertex, not only the landmarks."""
    A = _rotation((1, 0.3, -0.2), 12) @ np.diag([0.92, 1.08, 0.85]) * 1.7
    u = np.array([3.0, -1.0, 0.5])
    V = _source()
    X, kind = start_positions(V, FACE, FACE @ A.T + u)
    assert kind == "affine"
    np.testing.assert_allclose(X, V @ A.T + u, atol=1e-9)


def test_the_affine_map_is_not_carried_to_the_rim():
    """With a rim, its vertices start where the similarity puts them, vertices as far from
    it as the landmarks' median distance or farther where the affine map does, and those
    between part of the way, in order of their distance."""
    A, u = np.diag([0.92, 1.08, 0.85]), np.zeros(3)
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    ring = np.column_stack([2.5 * np.cos(t), 2.5 * np.sin(t) - 0.5, np.zeros_like(t)])
    inner = _source(100, seed=3) * 0.4 + [0.0, -0.5, 0.2]
    V = np.r_[ring, inner]
    rim = np.arange(len(ring))
    Q = FACE @ A.T + u
    X, kind = start_positions(V, FACE, Q, rim)
    assert kind == "affine"
    s, R, t0 = similarity(FACE, Q)
    S, Aff = s * V @ R.T + t0, V @ A.T + u
    np.testing.assert_allclose(X[rim], S[rim], atol=1e-12)
    d = np.linalg.norm(V[:, None] - ring[None], axis=2).min(axis=1)
    d_L = np.median(np.linalg.norm(FACE[:, None] - ring[None], axis=2).min(axis=1))
    far = d >= d_L
    assert far.any() and (~far[len(ring):]).any()
    np.testing.assert_allclose(X[far], Aff[far], atol=1e-12)
    share = np.linalg.norm(X - S, axis=1) / np.maximum(np.linalg.norm(Aff - S, axis=1), 1e-300)
    np.testing.assert_allclose(share[~far], d[~far] / d_L, atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_noisy_landmarks_keep_the_similarity(seed):
    """Landmarks off a similarity by independent noise: the affine map, fitted to the noise,
    predicts left-out landmarks worse; the start is the similarity, as it was."""
    R, s, t = _rotation((0.2, 1, 0.1), 20), 2.5, np.array([1.0, 2.0, -3.0])
    Q = s * (FACE + np.random.default_rng(seed).normal(scale=0.05, size=FACE.shape)) @ R.T + t
    V = _source()
    X, kind = start_positions(V, FACE, Q, np.arange(10))
    assert kind == "similarity"
    s1, R1, t1 = similarity(FACE, Q)
    np.testing.assert_array_equal(X, s1 * V @ R1.T + t1)


@pytest.mark.parametrize("source, target, kind", [
    ("ict/ict_neutral_face.obj", "ict/ict_random00_seed2024_smile.obj", "similarity"),
    ("sfm/sfm_random00_seed2024.obj", "sfm/sfm_mean.obj", "affine")])
def test_shared_faces(source, target, kind):
    """ICT neutral onto a smiling identity: the affine map of the seven landmarks predicts a
    left-out one worse than the similarity (0.108 against 0.054 outer-eye distances), the
    similarity is kept; SFM random00 onto the SFM mean, a change of proportions: better
    (0.029 against 0.037), the affine map taken."""
    L_s, L_t = shared_landmarks(source), shared_landmarks(target)
    names = sorted(set(L_s) & set(L_t))
    P = shared_mesh(source).V[[L_s[n] for n in names]]
    Q = shared_mesh(target).V[[L_t[n] for n in names]]
    assert start_positions(P, P, Q)[1] == kind


@pytest.mark.parametrize("case", ["five landmarks", "in a plane", "mirrored"])
def test_the_affine_map_needs_enough_points_out_of_a_plane_and_no_mirror(case):
    """Each exactly affine-related, yet the start is the similarity: too few landmarks for
    left-out fits, landmarks in a plane (the affine map's depth undetermined), or an
    affine map that mirrors the face."""
    P = FACE.copy()
    A = np.diag([0.9, 1.1, 0.8])
    if case == "five landmarks":
        P = P[:5]
    elif case == "in a plane":
        P[:, 2] = 0.0
    else:
        A = np.diag([-0.9, 1.1, 0.8])
    _, kind = start_positions(_source(), P, P @ A.T)
    assert kind == "similarity"
