"""Linear Beltrami solver: the cotangent Laplacian at mu = 0, exact reproduction of PL maps
from their own coefficient, the free boundary on the circle, and the factor-once reuse."""

import numpy as np
import pytest
import scipy.sparse as sp

from disk_meshes import planar_disk
from solver.beltrami_coefficient import affine_coefficients, beltrami_coefficient, triangle_coordinates
from solver.boundary_loop import boundary_loop
from solver.linear_beltrami_solver import LinearBeltramiSolver, linear_beltrami_solve
from solver.moebius import DiskMoebius
from tolerances import CIRCLE, FLOAT, SOLVE


def _cot_laplacian(uv, F):
    # independent reference: K_ij = -(cot a + cot b)/2 over the angles opposite edge ij
    n = len(uv)
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, o = F[:, (k + 1) % 3], F[:, (k + 2) % 3], F[:, k]
        u, v = uv[i] - uv[o], uv[j] - uv[o]
        cot = np.einsum("ij,ij->i", u, v) / np.abs(np.cross(u, v))
        rows += [i, j, i, j]
        cols += [j, i, i, j]
        vals += [-cot / 2, -cot / 2, cot / 2, cot / 2]
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))


@pytest.fixture(scope="module")
def disk():
    uv, F = planar_disk(3000, seed=2)
    return uv, F, boundary_loop(F)


def test_zero_mu_is_the_cotangent_laplacian(disk):
    uv, F, _ = disk
    S = LinearBeltramiSolver(uv, F)
    K = S.stiffness(np.zeros(len(F), complex))
    L = _cot_laplacian(uv, F)
    assert abs(K - L).max() < FLOAT * abs(L).max() * 10


def test_stiffness_is_symmetric_semidefinite_with_one_pattern(disk):
    uv, F, _ = disk
    S = LinearBeltramiSolver(uv, F)
    rng = np.random.default_rng(0)
    mu = 0.6 * rng.uniform(size=len(F)) * np.exp(2j * np.pi * rng.uniform(size=len(F)))
    K1 = S.stiffness(mu)
    K2 = S.stiffness(0.5 * mu)
    assert abs(K1 - K1.T).max() < FLOAT
    assert np.abs(K1 @ np.ones(len(uv))).max() < 1e-9
    x = rng.standard_normal(len(uv))
    assert x @ (K1 @ x) > 0
    assert np.array_equal(K1.indices, K2.indices) and np.array_equal(K1.indptr, K2.indptr)


def test_mu_zero_with_dirichlet_boundary_is_harmonic(disk):
    uv, F, bnd = disk
    th = np.angle(uv[bnd, 0] + 1j * uv[bnd, 1])
    target = np.c_[np.cos(th) * 2, np.sin(th) + 0.3 * np.cos(2 * th)]
    w = linear_beltrami_solve(uv, F, np.zeros(len(F)), bnd, target)
    L = _cot_laplacian(uv, F)
    interior = np.setdiff1d(np.arange(len(uv)), bnd)
    assert np.abs((L @ w)[interior]).max() < 1e-9
    assert np.allclose(w[bnd], target)


def test_reproduces_a_known_map_from_its_coefficient(disk):
    uv, F, bnd = disk
    z = uv[:, 0] + 1j * uv[:, 1]
    f = z + 0.15 * z * np.conj(z) + 0.1 * z ** 2 - 0.05j * np.conj(z) ** 2
    W = np.c_[f.real, f.imag]
    mu = beltrami_coefficient(uv, F, W)
    assert 0.1 < np.abs(mu).max() < 0.9
    w = LinearBeltramiSolver(uv, F).solve(mu, bnd, W[bnd])
    assert np.abs(w - W).max() < 1e-10


def test_free_boundary_recovers_a_disk_map_from_two_points(disk):
    # A PL map of the disk onto itself (Moebius at the vertices, then pulled by a
    # quasiconformal twist) has E_mu - 2 Area = 0 with its own mu: with two interior
    # points fixed and the boundary sliding it is the unique minimiser.
    uv, F, bnd = disk
    z = uv[:, 0] + 1j * uv[:, 1]
    r = np.abs(z)
    f = DiskMoebius(0.25 - 0.1j, 0.4)(z * np.exp(0.4j * (1 - r ** 2)))
    W = np.c_[f.real, f.imag]
    mu = beltrami_coefficient(uv, F, W)
    b = np.array([int(np.argmin(np.abs(z - 0.3))), int(np.argmin(np.abs(z + 0.2 - 0.3j)))])
    S = LinearBeltramiSolver(uv, F)
    w = S.solve_disk(mu, b, W[b], uv)
    assert np.abs(np.linalg.norm(w[bnd], axis=1) - 1).max() < CIRCLE
    assert np.abs(w - W).max() < SOLVE


def test_energy_minus_twice_area_measures_the_beltrami_residual(disk):
    # u^T K u + v^T K v - 2 Area(w) = 4 sum_t area_t |f_zbar - mu f_z|^2 / (1 - |mu|^2)
    uv, F, bnd = disk
    rng = np.random.default_rng(5)
    S = LinearBeltramiSolver(uv, F)
    mu = 0.5 * rng.uniform(size=len(F)) * np.exp(2j * np.pi * rng.uniform(size=len(F)))
    w = uv + 0.05 * rng.standard_normal(uv.shape)
    w[bnd] = uv[bnd] * 1.1
    K = S.stiffness(mu)
    E = w[:, 0] @ (K @ w[:, 0]) + w[:, 1] @ (K @ w[:, 1])
    i, j = bnd, np.roll(bnd, -1)
    area = 0.5 * np.sum(w[i, 0] * w[j, 1] - w[j, 0] * w[i, 1])
    a, b = affine_coefficients(triangle_coordinates(uv, F), triangle_coordinates(w, F))
    At = S.area
    rhs = 4 * np.sum(At * np.abs(b - mu * a) ** 2 / (1 - np.abs(mu) ** 2))
    assert E - 2 * area == pytest.approx(rhs, rel=1e-9)


def test_reused_factorisation_matches_a_fresh_solve(disk):
    uv, F, bnd = disk
    rng = np.random.default_rng(1)
    mu1 = 0.3 * np.exp(2j * np.pi * rng.uniform(size=len(F)))
    mu2 = mu1 * 1.05 + 0.01
    b = np.array([10, 200, 700])
    S = LinearBeltramiSolver(uv, F)
    w1 = S.solve_disk(mu1, b, uv[b] * 0.9, uv)
    f0 = S.factorizations
    w2 = S.solve_disk(mu2, b, uv[b] * 0.9, w1)
    assert S.factorizations == f0, "the second solve should reuse the stored factorisation"
    fresh = LinearBeltramiSolver(uv, F).solve_disk(mu2, b, uv[b] * 0.9, w1)
    assert np.abs(w2 - fresh).max() < SOLVE


def test_nested_dissection_order_of_large_systems_gives_the_same_map(disk, monkeypatch):
    # Large systems are factored in a block nested-dissection order (u, v, then the
    # sliding unknowns); lower the threshold so that this small disk takes that path.
    import solver.spd_factor as spd_factor

    monkeypatch.setattr(spd_factor, "DEFAULT_BACKEND", spd_factor.SuperLU)  # CHOLMOD orders itself
    uv, F, bnd = disk
    rng = np.random.default_rng(3)
    mu = 0.4 * rng.uniform(size=len(F)) * np.exp(2j * np.pi * rng.uniform(size=len(F)))
    b = np.array([10, 200, 700])
    ref = LinearBeltramiSolver(uv, F)
    w_ref = ref.slide_step(mu, b, uv[b] * 0.9, uv, bnd)[0]
    assert ref._pre[1].order is None  # minimum degree below the threshold
    monkeypatch.setattr(spd_factor, "MIN_UNKNOWNS", 100)
    S = LinearBeltramiSolver(uv, F)
    w = S.slide_step(mu, b, uv[b] * 0.9, uv, bnd)[0]
    perm = S._pre[1].order
    assert perm is not None and np.array_equal(np.sort(perm), np.arange(len(perm)))
    n_free = len(uv) - len(b) - len(bnd)
    assert np.array_equal(perm[n_free:2 * n_free], perm[:n_free] + n_free)  # v ordered like u
    assert np.array_equal(perm[2 * n_free:], np.arange(2 * n_free, len(perm)))  # sliding last
    assert np.abs(w - w_ref).max() < SOLVE


def test_rejects_inverted_domain_and_bad_mu(disk):
    from solver.errors import MeshError, SolveError

    uv, F, bnd = disk
    with pytest.raises(MeshError, match="positively oriented"):
        LinearBeltramiSolver(uv, F[:, [0, 2, 1]])
    S = LinearBeltramiSolver(uv, F)
    mu = np.zeros(len(F), complex)
    mu[7] = 1.2
    with pytest.raises(SolveError, match="face 7"):
        S.stiffness(mu)


def test_options_given_at_construction_take_effect(disk):
    uv, F, bnd = disk
    rng = np.random.default_rng(4)
    mu = 0.3 * np.exp(2j * np.pi * rng.uniform(size=len(F)))
    b = np.array([10, 200, 700])
    runs = {}
    for opts in ({}, {"rtol": 1e-3}, {"max_cg": 1}):
        S = LinearBeltramiSolver(uv, F, **opts)
        w = S.solve_disk(mu, b, uv[b] * 0.9, uv, iterations=4, tol=0.0)
        runs[tuple(opts)] = (S, w)
    (S0, w0), (S1, w1), (S2, w2) = runs.values()
    assert S1.rtol == 1e-3 and S2.max_cg == 1
    assert S1.cg_iterations < S0.cg_iterations  # a looser tolerance stops sooner
    assert S2.factorizations > S0.factorizations  # one CG step is never enough: refactor
    assert np.abs(w1 - w0).max() < 0.05 and np.abs(w2 - w0).max() < SOLVE
