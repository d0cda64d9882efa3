"""The convex step of Algorithm 1 of "Modeling the Space of Point Landmark Constrained
Diffeomorphisms": docs/math.md section 6 (the extremal step and its dual) and section 7
(the harmonic step).

Given constraint rows `A` (J, m) (integrals of the admissible quadratic differentials
over the triangles) and the current Beltrami coefficient `mu0`, find the coefficient
infinitesimally Teichmueller-equivalent to `mu0` (`Re A mu = Re A mu0`) that is

- extremal: least `max_t |mu_t|` (a second-order cone program), or
- harmonic: least `sum_t w_t |mu_t|^2` with `|mu_t| <= bound` (a QP with cone bounds).

Three exact solvers are given for each: ``"dual"`` (default, fast) solves the Lagrange
dual, which has only `J = 2n - 3` real unknowns, by Newton's method and recovers the
primal from the optimality conditions (for the extremal step `mu_t = k conj(psi_t)/|psi_t|`
with `psi = lambda^T A`, the Teichmueller form); ``"clarabel"`` calls the interior-point
solver on the primal cone program; ``"cvxpy"`` states the same program in cvxpy, as the
readable reference.
"""

import numpy as np

from .blas_threads import single_blas_thread
from .errors import SolveError
from .extremal_dual import DualRows, check_weights  # noqa: F401  (check_weights: re-exported)


def _constraints(A, mu0):
    """``A`` (J,m) and ``mu0`` (m,) as complex arrays, and the right-hand sides ``Re A mu0``."""
    A = np.asarray(A, dtype=np.complex128)
    mu0 = np.asarray(mu0, dtype=np.complex128)
    return A, mu0, np.real(A @ mu0)


def _newton(fun, x0, tol=1e-24, max_iter=100, value=None):
    """Minimise a smooth convex `fun(x) -> (value, grad, hess)` by damped Newton.

    Stops when the Newton decrement (quadratic in the gradient) falls below `tol`
    relative to the value, i.e. the gradient to about `sqrt(tol)`, or when the line
    search can make no progress. `value(x)`, when given, is the value alone, which the
    line search uses instead of `fun`."""
    x = x0.copy()
    f, g, H = fun(x)
    for _ in range(max_iter):
        scale = max(np.abs(np.diag(H)).max(), 1e-300)
        try:
            step = -np.linalg.solve(H + 1e-14 * scale * np.eye(len(x)), g)
        except np.linalg.LinAlgError:
            step = -g / scale
        dec = -g @ step
        if dec <= tol * max(abs(f), 1e-300):
            break
        if dec <= 1e-13 * abs(f):
            # the decrease is below the rounding of f: the line search cannot see it,
            # so take the (tiny) full step, which polishes the gradient, and stop
            return x + step
        t = 1.0
        while True:
            if value is None:
                fn, gn, Hn = fun(x + t * step)
            else:
                fn = value(x + t * step)
            if fn <= f - 0.25 * t * dec or t < 1e-12:
                break
            t *= 0.5
        if fn > f:
            break
        x = x + t * step
        f, g, H = (fn, gn, Hn) if value is None else fun(x)
    return x


def teichmuller_step(A, mu0, method="dual", start=None, weights=None):
    """Least `max |mu|` (or `max |mu_t| / weights_t`) subject to `Re A mu = Re A mu0`.

    Parameters
    ----------
    A : (J, m) complex128
        Constraint rows.
    mu0 : (m,) complex128
        Current Beltrami coefficient.
    method : {"dual", "clarabel", "cvxpy"}
    start : (J,) float64, optional
        Dual multipliers to start from (``"dual"`` only), e.g. ``mu.dual`` of the
        previous step of an iteration.
    weights : (m,) float64, optional
        Positive allowance per triangle: the step then minimises the weighted norm
        `max_t |mu_t| / weights_t`, so a triangle of weight 8 may take 8 times the
        distortion of one of weight 1 (see :func:`solver.register.register`, ``unmatched``).
        With `mu = weights * nu` this is the plain problem for `nu` with the rows
        `A diag(weights)`, which is how all three methods solve it.

    Returns
    -------
    mu : (m,) complex128
        The optimum; with ``"dual"`` exactly of (weighted) Teichmueller form
        `k weights conj(psi)/|psi|` (:func:`teichmuller_dual` also returns the multipliers).
    """
    A, mu0, beta = _constraints(A, mu0)
    if A.shape[0] == 0:
        return np.zeros_like(mu0)
    if method == "dual":
        return teichmuller_dual(A, beta, start, weights)[0]
    c = check_weights(weights, A.shape[1])
    Ac = A if c is None else A * c[None, :]
    if method == "clarabel":
        nu = _teichmuller_clarabel(Ac, beta)
    elif method == "cvxpy":
        nu = _teichmuller_cvxpy(Ac, beta)
    else:
        raise ValueError(f"unknown method {method!r}; use 'dual', 'clarabel' or 'cvxpy'")
    return nu if c is None else c * nu


def teichmuller_dual(A, beta, start=None, weights=None, rows=None):
    """The extremal step through its dual, with the optimal multipliers.

    Dual: maximise `lambda . beta` subject to `sum_t |psi_t| <= 1`, `psi = lambda^T A`
    (lambda real). Equivalently minimise `g(lambda) = sum_t |psi_t|` on `lambda . beta = 1`,
    then `k = 1/g*` and `mu_t = k conj(psi_t)/|psi_t|` (docs/math.md section 6).

    Parameters
    ----------
    A : (J, m) complex128
    beta : (J,) float64
        Right-hand sides `Re A mu0`.
    start : (J,) float64, optional
        Multipliers to start Newton's method from.
    weights : (m,) float64, optional
        Per-triangle allowance, as in :func:`teichmuller_step`.
    rows : DualRows, optional
        ``DualRows(A, weights)`` made once for many steps with the same rows (as the
        landmark map does); ``A`` and ``weights`` are then not read again.

    Returns
    -------
    mu : (m,) complex128
    lam : (J,) float64
        Optimal multipliers, scaled so that `lam . beta = 1`.
    """
    if rows is None:
        rows = DualRows(A, weights)
    with single_blas_thread():
        return rows.solve(np.asarray(beta, dtype=np.float64), start)


def _teichmuller_clarabel(A, beta):
    import scipy.sparse as sp

    J, m = A.shape
    # x = [k, re mu_1, im mu_1, ..., re mu_m, im mu_m]
    q = np.zeros(1 + 2 * m)
    q[0] = 1.0
    P = sp.csc_matrix((1 + 2 * m, 1 + 2 * m))
    Aeq = np.zeros((J, 1 + 2 * m))
    Aeq[:, 1::2] = A.real
    Aeq[:, 2::2] = -A.imag
    # SOC per triangle: s = (k, re mu, im mu) = -(-I) x
    rows = np.r_[np.arange(0, 3 * m, 3), np.arange(1, 3 * m, 3), np.arange(2, 3 * m, 3)]
    cols = np.r_[np.zeros(m, int), 1 + 2 * np.arange(m), 2 + 2 * np.arange(m)]
    Asoc = sp.csr_matrix((-np.ones(3 * m), (rows, cols)), shape=(3 * m, 1 + 2 * m))
    x = _clarabel(P, q, Aeq, beta, Asoc, np.zeros(3 * m), "extremal")
    return x[1::2] + 1j * x[2::2]


def _clarabel(P, q, Aeq, beta, Asoc, bsoc, what):
    # min 1/2 x^T P x + q^T x  s.t.  Aeq x = beta,  bsoc - Asoc x in (SOC 3)^m
    import clarabel
    import scipy.sparse as sp

    J, m = len(beta), Asoc.shape[0] // 3
    Acon = sp.vstack([sp.csr_matrix(Aeq), Asoc]).tocsc()
    cones = [clarabel.ZeroConeT(J)] + [clarabel.SecondOrderConeT(3)] * m
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = 1e-10
    settings.tol_feas = 1e-10
    sol = clarabel.DefaultSolver(P, q, Acon, np.r_[beta, bsoc], cones, settings).solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        raise SolveError(f"clarabel could not solve the {what} step: {sol.status}")
    return np.asarray(sol.x)


def _teichmuller_cvxpy(A, beta):
    import cvxpy as cp

    J, m = A.shape
    beta_p = cp.Parameter(J, value=beta)
    x = cp.Variable(m)
    y = cp.Variable(m)
    k = cp.Variable()
    cons = [A.real @ x - A.imag @ y == beta_p,
            cp.norm(cp.vstack([x, y]), 2, axis=0) <= k]
    prob = cp.Problem(cp.Minimize(k), cons)
    prob.solve(solver=cp.CLARABEL)
    if prob.status not in ("optimal", "optimal_inaccurate"):
        raise SolveError(f"cvxpy could not solve the extremal step: {prob.status}")
    return x.value + 1j * y.value


def harmonic_step(A, mu0, weights, bound=0.99, method="dual"):
    """Least `sum_t w_t |mu_t|^2` subject to `Re A mu = Re A mu0` and `|mu_t| <= bound`.

    With `w_t = |f_z|_t^2 area_t` from the current map this minimises the harmonic
    energy `sum_t |f_z|^2 (1 + |mu_t|^2) area_t` (section 4.1 of
    "Modeling the Space of Point Landmark Constrained Diffeomorphisms").

    Parameters
    ----------
    A : (J, m) complex128
    mu0 : (m,) complex128
    weights : (m,) float64, positive
    bound : float, `< 1`
    method : {"dual", "clarabel", "cvxpy"}

    Returns
    -------
    mu : (m,) complex128
    """
    A, mu0, beta = _constraints(A, mu0)
    w = np.asarray(weights, dtype=np.float64)
    if A.shape[0] == 0:
        return np.zeros_like(mu0)
    if method == "dual":
        return _harmonic_dual(A, beta, w, bound)
    if method == "clarabel":
        return _harmonic_clarabel(A, beta, w, bound)
    if method == "cvxpy":
        return _harmonic_cvxpy(A, beta, w, bound)
    raise ValueError(f"unknown method {method!r}; use 'dual', 'clarabel' or 'cvxpy'")


def _harmonic_mu(psi, w, bound):
    r = np.abs(psi)
    s = np.minimum(1 / (2 * w), bound / np.maximum(r, 1e-300))
    return np.conj(psi) * s


def _harmonic_dual(A, beta, w, bound):
    # Dual (to be maximised): lambda.beta + sum_t h_t(|psi_t|), where
    # h(s) = -s^2/(4w) for s <= 2 w bound, and w bound^2 - bound s beyond.
    def fun(lam):
        psi = lam @ A
        r = np.maximum(np.abs(psi), 1e-300)
        free = r <= 2 * w * bound
        h = np.where(free, -r * r / (4 * w), w * bound ** 2 - bound * r)
        mu = _harmonic_mu(psi, w, bound)
        grad = beta - np.real(A @ mu)
        u = psi / r
        S = np.imag(np.conj(u) * A)
        Hq = (A * np.where(free, 1 / (2 * w), 0)) @ np.conj(A).T
        H = np.real(Hq) + (S * np.where(free, 0, bound / r)) @ S.T
        return -(lam @ beta + h.sum()), -grad, H

    lam = _newton(fun, np.zeros(len(beta)))
    return _harmonic_mu(lam @ A, w, bound)


def _harmonic_clarabel(A, beta, w, bound):
    import scipy.sparse as sp

    J, m = A.shape
    P = sp.diags(np.repeat(2 * w, 2)).tocsc()
    q = np.zeros(2 * m)
    Aeq = np.zeros((J, 2 * m))
    Aeq[:, 0::2] = A.real
    Aeq[:, 1::2] = -A.imag
    rows = np.r_[np.arange(1, 3 * m, 3), np.arange(2, 3 * m, 3)]
    cols = np.r_[2 * np.arange(m), 1 + 2 * np.arange(m)]
    Asoc = sp.csr_matrix((-np.ones(2 * m), (rows, cols)), shape=(3 * m, 2 * m))
    x = _clarabel(P, q, Aeq, beta, Asoc, np.tile([bound, 0.0, 0.0], m), "harmonic")
    return x[0::2] + 1j * x[1::2]


def _harmonic_cvxpy(A, beta, w, bound):
    import cvxpy as cp

    J, m = A.shape
    beta_p = cp.Parameter(J, value=beta)
    x = cp.Variable(m)
    y = cp.Variable(m)
    sw = np.sqrt(w)
    cons = [A.real @ x - A.imag @ y == beta_p,
            cp.norm(cp.vstack([x, y]), 2, axis=0) <= bound]
    prob = cp.Problem(cp.Minimize(cp.sum_squares(cp.multiply(sw, x)) + cp.sum_squares(cp.multiply(sw, y))), cons)
    prob.solve(solver=cp.CLARABEL)
    if prob.status not in ("optimal", "optimal_inaccurate"):
        raise SolveError(f"cvxpy could not solve the harmonic step: {prob.status}")
    return x.value + 1j * y.value
