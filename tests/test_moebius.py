"""Disk Moebius maps and the least-squares alignment of two landmark sets."""

import numpy as np
import pytest

from solver.moebius import DiskMoebius, fit_disk_moebius

P = np.array([0.1 + 0.1j, -0.3 + 0.0j, 0.5j, 0.2 - 0.4j, -0.5 - 0.2j])


def test_maps_the_disk_onto_itself_and_inverts():
    M = DiskMoebius(0.3 + 0.2j, 0.7)
    circle = np.exp(1j * np.linspace(0, 2 * np.pi, 40))
    assert np.allclose(np.abs(M(circle)), 1)
    assert np.all(np.abs(M(P)) < 1)
    assert np.allclose(M.inverse()(M(P)), P)
    pts = np.c_[P.real, P.imag]
    assert np.allclose(M(pts), np.c_[M(P).real, M(P).imag])


def test_fit_recovers_an_exact_moebius_map():
    M = DiskMoebius(-0.4 + 0.25j, -2.0)
    F = fit_disk_moebius(P, M(P))
    assert np.abs(F(P) - M(P)).max() < 1e-10
    assert F.a == pytest.approx(M.a, abs=1e-8)


@pytest.mark.parametrize("q", [0.0, -0.5 + 0.3j, 0.9j])
def test_one_landmark_is_hit_exactly(q):
    F = fit_disk_moebius(P[:1], np.array([q]))
    assert abs(F(P[:1])[0] - q) < 1e-14


def test_fit_is_least_squares():
    rng = np.random.default_rng(0)
    Q = DiskMoebius(0.2, 0.3)(P) + 0.02 * (rng.standard_normal(5) + 1j * rng.standard_normal(5))
    F = fit_disk_moebius(P, Q)
    cost = np.sum(np.abs(F(P) - Q) ** 2)
    for _ in range(50):
        G = DiskMoebius(F.a + 0.01 * complex(*rng.standard_normal(2)), F.theta + 0.01 * rng.standard_normal())
        assert np.sum(np.abs(G(P) - Q) ** 2) >= cost - 1e-15
