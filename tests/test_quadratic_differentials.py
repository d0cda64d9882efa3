"""Admissible quadratic differentials of the punctured disk and their exact triangle
integrals (docs/math.md section 5), each claim checked independently."""

import numpy as np
import pytest

from disk_meshes import planar_disk
from solver.errors import LandmarkError
from solver.quadratic_differentials import (
    admissible_basis,
    evaluate_differential,
    quadratic_differential_rows,
    triangle_pole_integrals,
)

P = np.array([0.3 + 0.2j, -0.4 + 0.1j, 0.1 - 0.5j, 0.5 - 0.3j, -0.2 - 0.6j])


def _duffy(a, b, c, p):
    """integral over triangle (a,b,c) of dA/(z-p), independently of Green's formula: the
    signed fan of triangles (p, s, t) over the edges s -> t sums to the triangle wherever p
    lies, and on each the Duffy map z = p + u (s - p) + u v (t - s) (Jacobian u * 2 area)
    cancels the 1/r singularity, leaving area2 * integral_0^1 dv / ((s - p) + v (t - s)),
    done by adaptive quadrature."""
    from scipy.integrate import quad

    total = 0j
    for s, t in [(a, b), (b, c), (c, a)]:
        area2 = np.imag(np.conj(s - p) * (t - p))
        if abs(area2) < 1e-300:
            continue
        g = lambda v: 1 / ((s - p) + v * (t - s))  # noqa: E731
        re = quad(lambda v: g(v).real, 0, 1, epsabs=1e-14, epsrel=1e-12, limit=400)[0]
        im = quad(lambda v: g(v).imag, 0, 1, epsabs=1e-14, epsrel=1e-12, limit=400)[0]
        total += area2 * (re + 1j * im)
    return total


TRI = (0.0 + 0.0j, 1.0 + 0.1j, 0.3 + 0.9j)


@pytest.mark.parametrize("where,p", [
    ("inside", 0.4 + 0.3j),
    ("outside", 1.5 + 1.0j),
    ("near outside", 0.65 + 0.55j),
    ("corner", TRI[1]),
    ("edge", (TRI[0] + TRI[2]) / 2),
])
def test_exact_integral_matches_fine_quadrature(where, p):
    exact = triangle_pole_integrals(np.array([TRI]), p)[0]
    assert exact == pytest.approx(_duffy(*TRI, p), abs=1e-12)


def test_basis_has_dimension_2n_minus_3_and_is_admissible():
    for n in range(2, 6):
        C = admissible_basis(P[:n])
        assert C.shape == (2 * n - 3, n)
        zb = np.exp(1j * np.linspace(0, 2 * np.pi, 50))
        big = 1e4 * np.exp(0.3j)
        for c in C:
            phi_b = evaluate_differential(c, P[:n], zb)
            # real on the boundary: z^2 phi(z) real for |z| = 1
            assert np.abs(np.imag(zb ** 2 * phi_b)).max() < 1e-12 * max(1, np.abs(phi_b).max())
            # holomorphic at infinity (the mirror of 0): decays like z^-4
            assert abs(evaluate_differential(c, P[:n], big)) * abs(big) ** 4 < 1e3
        # linearly independent over the reals
        X = np.hstack([C.real, C.imag])
        assert np.linalg.matrix_rank(X) == 2 * n - 3


def test_rows_are_the_integrals_of_the_basis():
    uv, F = planar_disk(600, seed=4)
    A = quadratic_differential_rows(uv, F, P)
    C = admissible_basis(P)
    Z = uv[F, 0] + 1j * uv[F, 1]
    # faces away from every pole, where the integrand is smooth: Gauss-Legendre on the
    # triangle against the rows' exact integrals
    far = np.min(np.abs(Z.mean(axis=1)[:, None] - P[None, :]), axis=1) > 0.3
    t = np.flatnonzero(far)[:20]
    for j in range(len(C)):
        ref = np.array([_smooth_integral(Z[i], C[j]) for i in t])
        assert np.allclose(A[j, t], ref, rtol=1e-9, atol=1e-14)


def _smooth_integral(tri, c):
    x, wq = np.polynomial.legendre.leggauss(12)
    x, wq = (x + 1) / 2, wq / 2
    U, Vv = np.meshgrid(x, x, indexing="ij")
    a, b, cc = tri
    area2 = np.imag(np.conj(b - a) * (cc - a))
    z = a + U * (b - a) + U * Vv * (cc - b)
    return np.sum(np.outer(wq, wq) * U * area2 * evaluate_differential(c, P, z))


def test_landmark_at_the_centre_is_the_limit():
    uv, F = planar_disk(400, seed=5)
    p0 = P.copy()
    p0[0] = 0.0
    pe = P.copy()
    pe[0] = 1e-7
    A0 = quadratic_differential_rows(uv, F, p0)
    Ae = quadratic_differential_rows(uv, F, pe)
    assert np.all(np.isfinite(A0))
    # the bases may differ by an orthogonal change; compare the spanned row spaces
    X0 = np.hstack([A0.real, A0.imag])
    Xe = np.hstack([Ae.real, Ae.imag])
    proj = Xe @ np.linalg.pinv(X0) @ X0
    assert np.abs(proj - Xe).max() < 1e-5 * np.abs(Xe).max()


def test_pole_outside_the_disk_is_rejected():
    uv, F = planar_disk(200)
    with pytest.raises(LandmarkError, match="not inside the unit disk"):
        quadratic_differential_rows(uv, F, np.array([0.2, 1.0 + 0.1j]))
