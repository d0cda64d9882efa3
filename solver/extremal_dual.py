"""The dual of the extremal step, solved by a Newton method that stays cheap per step
(docs/math.md section 6).

The dual minimises `g(lambda) = sum_t |psi_t|`, `psi = lambda^T A`, on the hyperplane
`lambda . beta = 1`: `J = 2n - 3` unknowns against `m` triangles. It is smoothed,
`sum_t sqrt(|psi_t|^2 + eps^2)`, with `eps` lowered along a ladder from a cold start.
Each Newton step is primal-dual (a dual variable per triangle, as in Chan, Golub and Mulet
1999; docs/math.md section 6). Forming its matrix costs `2 J^2 m`; a product with it
`4 J m`. So each Newton direction is found by conjugate gradients on the matrix,
preconditioned by the Cholesky factor of one formed earlier (in this solve or the last one,
whose multipliers start this one); a matrix is formed afresh only when that preconditioner
has gone stale.
"""

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.sparse.linalg import LinearOperator

from .linear_beltrami_solver import pcg

#: Smoothing of the dual at the end, relative to the mean |psi|: the recovered
#: coefficient is exactly feasible and its max exceeds the dual bound by about 1e-6
#: relative (measured on the ICT pair; 1e-3 left 2e-5).
SMOOTHING = 1e-4

#: The smoothings before it from a cold start, each Newton's start the last one's end
#: (the last rung alone took 78 Newton steps with 584 line-search halvings for 150
#: landmarks on 18.6K faces; the ladder 54 in all).
SMOOTHING_LADDER = (1e-1, 1e-2, 1e-3)

#: Newton steps at most per smoothing, and in the unsmoothed polish.
NEWTON_STEPS = 60
POLISH_STEPS = 6

#: Conjugate-gradient steps per Newton direction before the preconditioner (a Hessian
#: formed earlier) counts as stale and the Hessian is formed afresh; their relative
#: residual.
MAX_CG = 8
CG_RTOL = 1e-3

#: Solves remembered for warm starts: a warm solve starts from the remembered multipliers
#: whose right-hand side is most nearly parallel to its own. A stage's first round (from
#: the warp) is like the last stage's first, not like the round just before it: 150
#: landmarks on 18.6K faces, the last stage's first two rounds 17 and 24 Newton steps from
#: the round before, 9 and 9 from the like one (84 -> 61 steps, 49 -> 31 Hessians in all).
RECALL = 2

#: While the last Newton decrement was above this share of the value (far from the
#: optimum, where the Newton matrix changes from step to step), the matrix is formed afresh
#: without trying the conjugate gradients first: there they ran out of ``MAX_CG`` steps on
#: 40 of 45 directions that formed one (150 landmarks on 18.6K faces), eight products
#: (half a Hessian's cost) wasted each time.
FRESH_ABOVE = 1e-3


def check_weights(weights, m):
    """``weights`` as an (m,) float64 array, or None; ValueError unless positive and finite."""
    if weights is None:
        return None
    c = np.asarray(weights, dtype=np.float64)
    if c.shape != (m,) or not np.all(np.isfinite(c)) or not np.all(c > 0):
        raise ValueError(f"weights must be ({m},) positive and finite")
    return c


class DualRows:
    """The rows of the extremal step's dual, split into real parts and weighted once.

    Parameters
    ----------
    A : (J, m) complex128
    weights : (m,) float64, optional
        Positive allowance per triangle: the rows are ``A diag(weights)`` (see
        :func:`solver.convex_step.teichmuller_step`).
    exact : bool
        Without weights, try a few unsmoothed Newton steps at the end and keep them when
        they converge: the exact Teichmueller form `k conj(psi)/|psi|` (constant modulus).
        The landmark map does without (the smoothed optimum is within 1e-6 of it).

    Attributes
    ----------
    newton_steps, hessians, cg_steps : int
        Work done so far: Newton directions, Hessians formed, conjugate-gradient steps.
    """

    def __init__(self, A, weights=None, exact=True, tol=1e-20):
        A = np.asarray(A, dtype=np.complex128)
        self._base = (np.ascontiguousarray(A.real), np.ascontiguousarray(A.imag))
        self._base32 = np.hstack(self._base).astype(np.float32)  # [Re A | Im A], unweighted
        self.exact = exact and weights is None
        self.tol = float(tol)
        self._H = None  # the last Hessian formed, (J,J): the preconditioner
        self._solved = []  # (unit beta, lam) of the last RECALL solves
        self.newton_steps = self.hessians = self.cg_steps = 0
        self.reweight(weights)

    def reweight(self, weights):
        """Weight the rows afresh: ``A diag(weights)`` (None: unweighted), from the split
        rows kept, without splitting ``A`` again; the last Hessian stays the
        preconditioner (it goes stale only as far as the weights moved)."""
        br, bi = self._base
        self.c = check_weights(weights, br.shape[1])
        self.exact = self.exact and self.c is None
        m = br.shape[1]
        if self.c is None:
            self.Ar, self.Ai, self._A32 = br, bi, self._base32
        else:
            self.Ar, self.Ai = br * self.c[None, :], bi * self.c[None, :]
            c32 = self.c.astype(np.float32)
            self._A32 = np.empty_like(self._base32)
            np.multiply(self._base32[:, :m], c32[None, :], out=self._A32[:, :m])
            np.multiply(self._base32[:, m:], c32[None, :], out=self._A32[:, m:])
        # Single-precision copies for what only steers the Newton direction (the Hessian
        # and its products in the conjugate gradients, to a relative 1e-3): half the
        # memory traffic. Values, gradients and the recovery stay in double.
        # (side by side, ``[Re A | Im A]``, so that a product with both is one pass)
        self._Ar32, self._Ai32 = self._A32[:, :m], self._A32[:, m:]
        self._scale = 1.0 / max(float(np.abs(self._A32).max()), 1e-300)  # keeps squares within single precision

    def psi(self, lam):
        """``(Re psi, Im psi)`` (m,) of the multipliers ``lam`` (J,)."""
        return lam @ self.Ar, lam @ self.Ai

    def solve(self, beta, start=None, smoothing=SMOOTHING):
        """The optimum ``(mu, lam)``: ``mu`` (m,) complex128, exactly feasible, and the
        multipliers ``lam`` (J,) with `lam . beta = 1`, for right-hand sides ``beta``;
        ``smoothing``: the last `eps` relative to the mean |psi| (the ladder stops above it).
        With a ``start`` (a warm solve), the start is the remembered solve's multipliers
        whose ``beta`` is most nearly parallel to this one (see ``RECALL``), ``start`` when
        none is remembered."""
        J, m = self.Ar.shape
        beta = np.asarray(beta, dtype=np.float64)
        nb = np.linalg.norm(beta)
        if nb == 0:
            return np.zeros(m, dtype=np.complex128), np.zeros(J)
        if start is not None and self._solved:
            start = max(self._solved, key=lambda s: float(s[0] @ beta))[1]
        warm = start is not None and start @ beta > 0
        lam = start / (start @ beta) if warm else self._cold_start(beta)
        eps = 0.0
        if J > 1:
            plane = _Hyperplane(beta)
            ladder = tuple(e for e in SMOOTHING_LADDER if e > smoothing and not warm)
            for rel in ladder + (smoothing,):
                eps = rel * float(np.mean(np.hypot(*self.psi(lam))))
                lam = self._newton(plane, lam, eps, NEWTON_STEPS)[0]
            if self.exact:
                polished, ok = self._newton(plane, lam, 0.0, POLISH_STEPS)
                if ok:
                    lam, eps = polished, 0.0
        self._solved = (self._solved + [(beta / nb, lam)])[-RECALL:]
        return self._recover(lam, eps), lam

    def _cold_start(self, beta):
        """The multipliers of least `sum_t |psi_t|^2` on `lambda . beta = 1` (the L2 proxy of
        the dual's L1 norm): `G^-1 beta` scaled, `G = Re A A^H` the rows' Gram matrix."""
        G = (self._A32 @ self._A32.T).astype(np.float64)  # (single precision: a start)
        self._H = G  # a first preconditioner, of the right scale
        x = cho_solve(_factor(G), beta)
        return x / (x @ beta)

    def _recover(self, lam, eps):
        """The primal optimum from the multipliers (docs/math.md section 6)."""
        pr, pi = self.psi(lam)
        psi = pr + 1j * pi
        a = np.hypot(pr, pi)
        if eps > 0:
            r = np.sqrt(a * a + eps * eps)
            nu = np.conj(psi) / (r * ((a * a / r).sum()))
        else:
            nu = np.conj(psi) / (a.sum() * np.maximum(a, 1e-300))
        return nu if self.c is None else self.c * nu

    def _curvature(self, pr, pi, r, wr, wi):
        """The Newton matrix's 2x2 block per triangle, as its entries (d11, d12, d22) (m,):
        `(I - (w v^T + v w^T) / 2) / r` with `v = psi_t / r`, `w` the dual variable (the
        symmetrised primal-dual Newton matrix of Chan, Golub and Mulet, "A nonlinear
        primal-dual method for total variation-based image restoration", 1999). With
        `w = v` it is the Hessian of `sqrt(|psi_t|^2 + eps^2)`, `(r^2 I - psi psi^T) / r^3`;
        positive semidefinite whenever `|w| <= 1`."""
        vr, vi = pr / r, pi / r
        return (1 - wr * vr) / r, -0.5 * (wr * vi + wi * vr) / r, (1 - wi * vi) / r

    def _hessian(self, d):
        """The Newton matrix (J,J) `sum_t [a_t] D_t [a_t]^T`, ``d`` the blocks `D_t`: the
        rows times each block's Cholesky factor (two columns per triangle) side by side,
        one single-precision product."""
        self.hessians += 1
        m = len(d[0])
        l11 = np.sqrt(np.maximum(d[0], 1e-300))
        l21 = d[1] / l11
        l22 = np.sqrt(np.maximum(d[2] - l21 * l21, 0.0))
        sc = self._scale
        S = np.empty((self._A32.shape[0], 2 * m), dtype=np.float32)
        first, second = S[:, :m], S[:, m:]
        np.multiply(self._Ar32, (l11 * sc).astype(np.float32), out=first)
        first += self._Ai32 * (l21 * sc).astype(np.float32)
        np.multiply(self._Ai32, (l22 * sc).astype(np.float32), out=second)
        return (S @ S.T).astype(np.float64) / sc ** 2

    def _hessian_times(self, d, u):
        """The Newton matrix (blocks ``d`` per triangle) times ``u`` (J,)."""
        m = len(d[0])
        scale = float(np.abs(u).max()) or 1.0
        x = ((u / scale).astype(np.float32) @ self._A32).astype(np.float64)
        xr, xi = x[:m], x[m:]
        y = np.concatenate([d[0] * xr + d[1] * xi, d[1] * xr + d[2] * xi])
        s2 = float(np.abs(y).max()) or 1.0
        return (self._A32 @ (y / s2).astype(np.float32)).astype(np.float64) * (scale * s2)

    def _direction(self, plane, gn, d, fresh=False):
        """The Newton direction (J,) in the hyperplane: conjugate gradients preconditioned
        by the last Newton matrix formed, or one formed afresh when that goes stale (at
        once when ``fresh``)."""
        if self._H is not None and not fresh:
            pre = plane.factor(self._H, self.hessians)
            n = len(gn)
            newton = LinearOperator((n, n), matvec=lambda x: plane.restrict(self._hessian_times(d, plane.expand(x))))
            y, steps = pcg(newton, -gn, lambda x: cho_solve(pre, x), None, CG_RTOL, MAX_CG)
            self.cg_steps += steps
            if steps < MAX_CG:
                return plane.expand(y)
        self._H = self._hessian(d)
        return plane.expand(-cho_solve(plane.factor(self._H, self.hessians), gn))

    def _newton(self, plane, lam, eps, max_steps):
        """Primal-dual Newton for the dual smoothed by ``eps`` on the hyperplane from
        ``lam``: with the dual variable `w_t` (`|w_t| <= 1`, at the optimum
        `psi_t / r_t`), each step solves the linearised `r_t w_t = psi_t`, `sum_t a_t w_t = 0`
        for the multipliers (a line search on the value keeps it a descent method), then
        moves `w` by its full linearised step, put back into the unit disk (Chan, Golub
        and Mulet 1999: Newton on the value alone takes steps of 1/30 to 1/1000 where
        `psi` turns, 150 against 85 directions for 150 landmarks on 18.6K faces).
        Returns the multipliers and whether the decrement fell below the tolerance
        (relative 1e-24 of the value; 1e-20 when smoothed)."""
        tol = self.tol if eps > 0 else 1e-24
        e2 = eps * eps
        pr, pi = self.psi(lam)
        r = np.maximum(np.sqrt(pr * pr + pi * pi + e2), 1e-300)
        f = float(r.sum())
        wr, wi = pr / r, pi / r
        far = False  # whether the last decrement was above FRESH_ABOVE of the value
        for _ in range(max_steps):
            g = self.Ar @ (pr / r) + self.Ai @ (pi / r)
            step = self._direction(plane, plane.restrict(g), self._curvature(pr, pi, r, wr, wi), far)
            self.newton_steps += 1
            dec = -g @ step
            far = dec > FRESH_ABOVE * f
            if dec <= tol * max(f, 1e-300):
                return lam, True
            if dec <= 1e-13 * f:
                # below the rounding of f the line search cannot see the decrease: take
                # the (tiny) full step, which polishes the gradient, and stop
                return lam + step, True
            sr, si = self.psi(step)  # psi is linear: the line search costs no more products
            t = 1.0
            while True:
                pr_n, pi_n = pr + t * sr, pi + t * si
                r_n = np.maximum(np.sqrt(pr_n * pr_n + pi_n * pi_n + e2), 1e-300)
                f_n = float(r_n.sum())
                if f_n <= f - 0.25 * t * dec or t < 1e-12:
                    break
                t *= 0.5
            if f_n > f:
                return lam, False
            # w's linearised step, at the multipliers the direction was found at
            along = (pr * sr + pi * si) / r
            wr, wi = wr + (sr - wr * along) / r - (wr - pr / r), wi + (si - wi * along) / r - (wi - pi / r)
            size = np.maximum(np.hypot(wr, wi), 1.0)
            wr, wi = wr / size, wi / size
            lam, pr, pi, r, f = lam + t * step, pr_n, pi_n, r_n, f_n
        return lam, False


class _Hyperplane:
    """Coordinates of the directions `d` with `beta . d = 0`: ``d = Q [0; y]`` with the
    Householder reflection `Q` taking `e_1` to a multiple of `beta`. (Without weights the
    dual's value is homogeneous in `lambda`, so its Hessian is singular along `lambda`;
    a bordered solve would cancel digits.)"""

    def __init__(self, beta):
        v = beta.astype(np.float64).copy()
        v[0] += np.copysign(np.linalg.norm(beta), beta[0] if beta[0] != 0 else 1.0)
        self.v = v / np.linalg.norm(v)
        self._factor = (None, None)

    def factor(self, H, key):
        """The Cholesky factor of ``reduce(H)``, kept for as long as ``key`` stays the same
        (the number of Hessians formed: one factor serves every step it preconditions)."""
        if self._factor[0] != key:
            self._factor = (key, _factor(self.reduce(H)))
        return self._factor[1]

    def reduce(self, H):
        """`(Q H Q)[1:, 1:]`, (J-1,J-1)."""
        v = self.v
        Hv = H @ v
        QHQ = H - 2 * np.outer(v, Hv) - 2 * np.outer(Hv, v) + 4 * (v @ Hv) * np.outer(v, v)
        return QHQ[1:, 1:]

    def restrict(self, g):
        """`(Q g)[1:]`, (J-1,)."""
        return (g - 2 * self.v * (self.v @ g))[1:]

    def expand(self, y):
        """`Q [0; y]`, (J,)."""
        d = np.r_[0.0, y]
        return d - 2 * self.v * (self.v @ d)


def _factor(Hn):
    """Cholesky factor of ``Hn`` with a small ridge (relative 1e-10 of its largest diagonal
    entry; 1e-6 if that is not enough: the Hessian is summed in single precision)."""
    scale = max(float(np.abs(np.diag(Hn)).max()), 1e-300)
    for ridge in (1e-10, 1e-6, 1e-3):
        try:
            return cho_factor(Hn + ridge * scale * np.eye(len(Hn)), lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            continue
    raise np.linalg.LinAlgError("the dual's Hessian is not positive definite")

