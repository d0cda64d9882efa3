"""The least-squares similarity between matched point sets (solver.similarity)."""

import numpy as np
import pytest

from solver.similarity import similarity


def rotation(rng):
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_similarity_recovers_a_similarity():
    rng = np.random.default_rng(3)
    P = rng.standard_normal((7, 3))
    R = rotation(rng)
    Q = 2.5 * P @ R.T + np.array([1.0, -2.0, 0.5])
    s, R2, t = similarity(P, Q)
    assert s == pytest.approx(2.5) and np.allclose(R2, R) and np.allclose(t, [1.0, -2.0, 0.5])
    assert np.linalg.det(R2) == pytest.approx(1.0)


def test_a_mirror_image_is_fitted_by_a_reflection_only_when_asked():
    rng = np.random.default_rng(4)
    P = rng.standard_normal((9, 3))
    M = rotation(rng) @ np.diag([1.0, 1.0, -1.0])  # a reflection
    Q = 0.5 * P @ M.T + 3.0
    s, R, t = similarity(P, Q, mirror=True)
    assert np.linalg.det(R) == pytest.approx(-1.0) and np.allclose(R, M) and s == pytest.approx(0.5)
    assert np.abs(s * P @ R.T + t - Q).max() < 1e-12
    s, R, t = similarity(P, Q)  # a rotation cannot: it leaves a visible misfit
    assert np.linalg.det(R) == pytest.approx(1.0) and np.abs(s * P @ R.T + t - Q).max() > 0.1


def test_least_squares_under_noise_and_no_scale_from_one_point():
    rng = np.random.default_rng(5)
    P = rng.standard_normal((40, 3))
    R = rotation(rng)
    Q = 1.7 * P @ R.T - 1.0 + 0.01 * rng.standard_normal((40, 3))
    s, R2, t = similarity(P, Q)
    best = np.linalg.norm(s * P @ R2.T + t - Q)
    for _ in range(20):  # nearby similarities fit worse
        dR, _r = np.linalg.qr(np.eye(3) + 1e-3 * rng.standard_normal((3, 3)))
        dR = dR * np.sign(np.diag(_r))  # the rotation near the identity
        ds, dt = 1 + 1e-3 * rng.standard_normal(), 1e-3 * rng.standard_normal(3)
        assert np.linalg.norm(s * ds * P @ (dR @ R2).T + t + dt - Q) > best
    s, R, t = similarity(np.ones((3, 3)), np.zeros((3, 3)))
    assert s == 1.0 and np.allclose(t, -1.0)
