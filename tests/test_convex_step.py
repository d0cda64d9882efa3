"""The convex step: the fast dual solver returns the optimum that the interior-point solver
(clarabel) and the readable cvxpy reference return."""

import numpy as np
import pytest

from disk_meshes import planar_disk
from solver.convex_step import harmonic_step, teichmuller_dual, teichmuller_step
from solver.quadratic_differentials import quadratic_differential_rows
from tolerances import CONVEX_AGREE

P = np.array([0.3 + 0.2j, -0.4 + 0.1j, 0.1 - 0.5j, 0.5 - 0.3j, -0.2 - 0.6j, 0.05 + 0.6j, -0.6 - 0.1j])


@pytest.fixture(scope="module")
def problem():
    uv, F = planar_disk(1500, seed=7)
    A = quadratic_differential_rows(uv, F, P)
    rng = np.random.default_rng(0)
    mu0 = 0.2 * (rng.standard_normal(len(F)) + 1j * rng.standard_normal(len(F)))
    return A, mu0


@pytest.mark.parametrize("method", ["clarabel", "cvxpy"])
def test_extremal_step_agrees_across_solvers(problem, method):
    A, mu0 = problem
    mu_d = teichmuller_step(A, mu0, "dual")
    mu_r = teichmuller_step(A, mu0, method)
    assert np.abs(mu_r).max() == pytest.approx(np.abs(mu_d).max(), rel=CONVEX_AGREE)
    assert np.abs(mu_r - mu_d).max() < 10 * CONVEX_AGREE


def test_extremal_step_is_feasible_optimal_and_of_teichmueller_form(problem):
    A, mu0 = problem
    beta = np.real(A @ mu0)
    mu, lam = teichmuller_dual(A, beta)
    assert np.abs(np.real(A @ mu) - beta).max() < 1e-9 * np.abs(beta).max()
    k = np.abs(mu).max()
    assert k <= np.abs(mu0).max()
    # constant modulus and argument -arg(psi), psi = lambda^T A
    assert np.ptp(np.abs(mu)) < 1e-12
    psi = lam @ A
    assert np.abs(np.angle(mu * psi)).max() < 1e-9
    # weak duality closes: the dual value lambda.beta / sum |psi| equals k
    assert (lam @ beta) / np.abs(psi).sum() == pytest.approx(k, rel=1e-10)


def test_weighted_extremal_step_is_optimal_in_the_weighted_norm(problem):
    # min max |mu_t| / c_t: feasible, within 1e-5 of the dual bound 1/sum |psi_t| (psi the
    # multipliers' combination of the weighted rows), of weighted Teichmueller form
    # (argument -arg psi, |mu_t| / c_t at the max but where psi_t is near zero), no larger
    # than the plain optimum's weighted norm, and the same across the three solvers.
    A, mu0 = problem
    beta = np.real(A @ mu0)
    c = np.where(np.arange(A.shape[1]) % 5 == 0, 8.0, 1.0)
    mu, lam = teichmuller_dual(A, beta, weights=c)
    assert np.abs(np.real(A @ mu) - beta).max() < 1e-9 * np.abs(beta).max()
    ratio = np.abs(mu) / c
    psi = lam @ (A * c)
    bound = (lam @ beta) / np.abs(psi).sum()
    assert bound <= ratio.max() <= bound * (1 + 1e-5)
    assert np.abs(np.angle(mu * psi)).max() < 1e-9
    assert np.quantile(ratio, 0.99) > 0.99 * ratio.max()
    plain = teichmuller_step(A, mu0)
    assert ratio.max() < (np.abs(plain) / c).max()  # the plain optimum is worse in this norm
    assert np.abs(mu[c == 8]).max() > np.abs(plain).max()  # the allowance is used
    for method in ("clarabel", "cvxpy"):
        other = teichmuller_step(A, mu0, method, weights=c)
        assert (np.abs(other) / c).max() == pytest.approx(ratio.max(), rel=CONVEX_AGREE)
    with pytest.raises(ValueError, match="weights"):
        teichmuller_step(A, mu0, weights=-c)


def test_extremal_step_warm_start_gives_the_same_optimum(problem):
    A, mu0 = problem
    beta = np.real(A @ mu0)
    mu1, lam = teichmuller_dual(A, beta)
    mu2, _ = teichmuller_dual(A, beta * 1.01 + 1e-3, start=lam)
    mu3, _ = teichmuller_dual(A, beta * 1.01 + 1e-3)
    assert np.abs(mu2 - mu3).max() < 1e-8


def test_zero_right_hand_side_gives_zero():
    A = np.ones((3, 10), complex)
    assert np.all(teichmuller_step(A, np.zeros(10, complex)) == 0)


@pytest.mark.parametrize("method", ["clarabel", "cvxpy"])
def test_harmonic_step_agrees_across_solvers(problem, method):
    A, mu0 = problem
    w = np.random.default_rng(3).uniform(0.5, 2.0, A.shape[1])
    d = harmonic_step(A, 3 * mu0, w, bound=0.3, method="dual")
    r = harmonic_step(A, 3 * mu0, w, bound=0.3, method=method)
    assert np.sum(w * np.abs(r) ** 2) == pytest.approx(np.sum(w * np.abs(d) ** 2), rel=CONVEX_AGREE)
    assert np.abs(r - d).max() < 100 * CONVEX_AGREE
    assert np.abs(d).max() <= 0.3 + 1e-12
    assert np.abs(np.real(A @ d) - np.real(A @ (3 * mu0))).max() < 1e-8


def test_unknown_method_is_named():
    with pytest.raises(ValueError, match="'simplex'"):
        teichmuller_step(np.ones((1, 2), complex), np.zeros(2, complex), "simplex")
