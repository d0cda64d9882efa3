"""Linear Beltrami solver (docs/math.md section 3; Lui, Lam, Wong and Gu, SIAM J. Imaging
Sciences 6(4), 2013).

With `mu = rho + i tau` constant per triangle, the Beltrami equation `f_zbar = mu f_z`
for `f = u + i v` becomes `div(A grad u) = 0`, `div(A grad v) = 0` with a symmetric
positive-definite 2x2 tensor `A(mu)` per triangle; in P1 finite elements both share one
stiffness matrix `K`. The sparsity pattern of `K` depends only on the faces, so it is
built once and only its values are refilled per solve.
"""

import numpy as np
import scipy.sparse as sp

from .beltrami_coefficient import signed_areas, triangle_coordinates
from .boundary_loop import boundary_loop
from .errors import LandmarkError, MeshError, SolveError
from .spd_factor import SPDFactor, geometric_order
from .validate import coerce_mesh


class LinearBeltramiSolver:
    """Solve for the PL map with a given Beltrami coefficient, many times on one mesh.

    Parameters
    ----------
    uv : (n,2) float64
        Planar domain mesh vertices (the source disk).
    F : (m,3) int64
        Faces, positively oriented in `uv`.
    rtol : float, optional
        Relative residual of the conjugate-gradient solves preconditioned by a stored
        factorisation (see :meth:`solve`).
    max_cg : int, optional
        Conjugate-gradient steps at most before the system is factored afresh.

    Notes
    -----
    Build once, then call :meth:`solve` or :meth:`solve_disk` with a new `mu` each time.
    """

    def __init__(self, uv, F, *, rtol=1e-8, max_cg=25):
        uv, F = coerce_mesh(uv, F, planar=True)
        self.uv = uv
        self.F = F
        self.n = len(uv)
        Z = triangle_coordinates(uv, F)
        self.area = signed_areas(uv, F)
        if np.any(self.area <= 0):
            t = int(np.argmax(self.area <= 0))
            raise MeshError(f"domain triangle {t} is not positively oriented (signed area {self.area[t]:.3g})")
        # Gradient of the hat function of corner i: i (z_{i+2} - z_{i+1}) / (2 area).
        G = 1j * (np.roll(Z, -2, axis=1) - np.roll(Z, -1, axis=1)) / (2 * self.area)[:, None]
        self._gx = G.real
        self._gy = G.imag
        self._indices, self._indptr, self._slot = _pattern(F, self.n)
        self._nnz = len(self._indices)
        self._pre = None
        self._other = {}
        self._area = None
        self._energy_of = None  # (mu, sliding, Q) of the last solve (_energy)
        self.rtol = float(rtol)
        self.max_cg = int(max_cg)
        self.factorizations = 0
        self.cg_iterations = 0

    def stiffness(self, mu, faces=None):
        """The stiffness matrix `K(mu)` (n,n), symmetric positive semi-definite.

        Parameters
        ----------
        mu : (m,) complex128
            Beltrami coefficient per face, `|mu| < 1`.
        faces : (k,) int64, optional
            Assemble only these faces (the rows of vertices whose every face is among them
            are those of the whole matrix).

        Returns
        -------
        K : (n,n) scipy.sparse.csr_matrix
        """
        mu = np.asarray(mu, dtype=np.complex128)
        if mu.shape != (len(self.F),):
            raise ValueError(f"mu must be ({len(self.F)},) complex, got shape {mu.shape}")
        if faces is None:
            vals = self._element_matrices(mu, slice(None))
            data = np.bincount(self._slot, weights=vals.ravel(), minlength=self._nnz)
            return sp.csr_matrix((data, self._indices, self._indptr), shape=(self.n, self.n))
        faces = np.asarray(faces, dtype=np.int64)
        vals = self._element_matrices(mu, faces)
        Ff = self.F[faces]
        rows = np.repeat(Ff, 3, axis=1).ravel()
        cols = np.tile(Ff, (1, 3)).ravel()
        return sp.csr_matrix((vals.ravel(), (rows, cols)), shape=(self.n, self.n))

    def _element_matrices(self, mu, idx):
        """(k,3,3) P1 stiffness of the faces ``idx`` for the coefficient ``mu`` (docs/math.md section 3)."""
        r, t = mu.real[idx], mu.imag[idx]
        s = 1.0 - r * r - t * t
        if np.any(s <= 0):
            f = int(np.arange(len(mu))[idx][np.argmax(s <= 0)])
            raise SolveError(f"|mu| >= 1 on face {f} (|mu| = {abs(mu[f]):.4g}): not a diffeomorphism")
        area = self.area[idx]
        a11 = ((r - 1) ** 2 + t * t) / s * area
        a12 = -2 * t / s * area
        a22 = ((1 + r) ** 2 + t * t) / s * area
        gx, gy = self._gx[idx], self._gy[idx]
        return (a11[:, None, None] * gx[:, :, None] * gx[:, None, :]
                + a12[:, None, None] * (gx[:, :, None] * gy[:, None, :] + gy[:, :, None] * gx[:, None, :])
                + a22[:, None, None] * gy[:, :, None] * gy[:, None, :])

    def _area_form(self):
        # Twice the signed image area as a quadratic form in [u; v]: area = 1/2 sum over
        # boundary edges (i -> j) of u_i v_j - u_j v_i = 1/2 [u; v]^T [[0, C], [C^T, 0]] [u; v]
        # with C antisymmetric.
        if self._area is None:
            bnd = boundary_loop(self.F)
            i, j = bnd, np.roll(bnd, -1)
            val = np.full(len(bnd), 0.5)
            C = sp.csr_matrix((np.r_[val, -val], (np.r_[i, j], np.r_[j, i])), shape=(self.n, self.n))
            self._area = sp.bmat([[None, C], [C.T, None]], format="csr")
        return self._area

    def _solve_system(self, M, rhs, key, guess, Pm, c, xy):
        # Refactoring costs far more than a triangular solve, and successive solves of an
        # iteration differ little: so conjugate gradients preconditioned by the last
        # factorisation made for the same constraint pattern, refactoring only when that
        # preconditioner has gone stale (too many CG steps) or none exists yet. The last
        # factorisation of one other pattern is kept too (the fit alternates a pulled solve
        # with a plain one on the same mesh).
        if self._pre is not None and self._pre[0] == key:
            pre = self._pre
        else:
            pre = self._other.get(key)
        if pre is not None:
            x0 = None
            if guess is not None:
                g = np.r_[guess[:, 0], guess[:, 1]] - c
                x0 = restrict(Pm, g)
            x, its = pcg(M, rhs, pre[1].solve, x0, rtol=self.rtol, maxiter=self.max_cg)
            self.cg_iterations += its
            if its < self.max_cg:
                self._make_current(pre)
                return x
        if pre is not None and pre[1].order is not None:
            factor = pre[1].refactor(M)  # same pattern: the nested-dissection order is kept
        else:
            # The unknowns are [u_free, v_free, t_slide]: the u and v blocks are the same
            # matrix and meet only through the sliding unknowns.
            order = geometric_order(M, xy, copies=2)
            factor = SPDFactor(M, order, what="linear Beltrami system")
        self.factorizations += 1
        self._make_current((key, factor))
        return factor.solve(rhs)

    def _settled(self, Q, Pm, c, pulled, rhs, guess):
        """The reduced unknowns of ``guess`` when they already solve the system well enough
        (then the reduced matrix is never formed), else None: here always None; see
        :class:`solver.multilevel.SmoothingSolver`."""
        return None

    def _make_current(self, pre):
        if self._pre is not None and self._pre[0] != pre[0]:
            self._other = {self._pre[0]: self._pre}
        self._pre = pre

    def solve(self, mu, b, bc, slide=None, slide_points=None, slide_dirs=None, guess=None, ties=None, pull=None):
        """Map with Beltrami coefficient `mu`, Dirichlet vertices and sliding vertices.

        Parameters
        ----------
        mu : (m,) complex128
        b : (k,) int
            Vertices with fixed images.
        bc : (k,2) float64
            Their images.
        slide : (s,) int, optional
            Vertices constrained to lines `slide_points + t * slide_dirs` (t free).
        slide_points, slide_dirs : (s,2) float64, optional
        guess : (n,2) float64, optional
            A nearby map (e.g. the previous iterate) to start the iterative solve from.
        ties : tuple (e, o, coef, const), optional
            Points inside faces held fixed: vertex `e[i]` is tied to its two face
            neighbours `o[i]` (t,2) by `w[e] = const[i] + coef[i,0] w[o0] + coef[i,1] w[o1]`
            (`const` (t,2)), so that a barycentric point of the face maps exactly to its
            target. Tied vertices must be otherwise free; `o` must not be tied.
        pull : tuple (c, t), optional
            Least-squares pull towards targets: `c` (n,) float64 >= 0 weights, `t` (n,2)
            float64 targets. The map then minimises the Beltrami energy of `mu` plus
            `sum_i c_i |w_i - t_i|^2` (docs/math.md section 11): with `c = 0` it is the
            map with coefficient `mu`, with large `c` it follows `t`.

        Returns
        -------
        w : (n,2) float64
        """
        b = np.asarray(b, dtype=np.int64).reshape(-1)
        bc = np.asarray(bc, dtype=np.float64).reshape(-1, 2)
        if len(b) != len(bc):
            raise LandmarkError(f"b has {len(b)} entries but bc has {len(bc)} rows")
        slide = np.zeros(0, np.int64) if slide is None else np.asarray(slide, dtype=np.int64)
        P = np.zeros((0, 2)) if slide_points is None else np.asarray(slide_points, dtype=np.float64)
        D = np.zeros((0, 2)) if slide_dirs is None else np.asarray(slide_dirs, dtype=np.float64)
        ties = None if ties is None else tuple(np.asarray(t) for t in ties)
        n = self.n
        free = self._free_vertices(b, slide, ties)
        Pm, c = self._reduction(free, b, bc, slide, P, D, ties)
        Q = self._energy(mu, len(slide) > 0)
        pulled = np.zeros(2 * n)
        if pull is not None:
            pc, pt = np.asarray(pull[0], dtype=np.float64), np.asarray(pull[1], dtype=np.float64)
            if pc.shape != (n,) or pt.shape != (n, 2) or np.any(pc < 0) or not np.all(np.isfinite(pt)):
                raise ValueError(f"pull must be weights (n,) >= 0 and finite targets (n,2) with n = {n}, "
                                 f"got shapes {pc.shape} and {pt.shape}")
            Q = Q + sp.diags(np.r_[pc, pc])
            pulled = np.r_[pc * pt[:, 0], pc * pt[:, 1]]
        rhs = Pm.T @ (pulled - Q @ c)
        x = self._settled(Q, Pm, c, pulled, rhs, guess)
        if x is None:
            M = (Pm.T @ Q @ Pm).tocsr()
            key = (b.tobytes(), slide.tobytes(), None if ties is None else ties[0].tobytes(), pull is not None)
            x = self._solve_system(M, rhs, key, guess, Pm, c, self.uv[free])
        w = Pm @ x + c
        if not np.all(np.isfinite(w)):
            raise SolveError("linear Beltrami system is singular (too few constraints?)")
        return np.column_stack([w[:n], w[n:]])

    def _energy(self, mu, sliding):
        """The quadratic form of the system in ``[u; v]`` (2n,2n): ``K(mu)`` on both blocks,
        less the area form when the boundary slides. Kept for the last ``mu``: the rounds of
        :meth:`solve_disk` and the fit's pulls solve for one coefficient many times."""
        mu = np.asarray(mu, dtype=np.complex128)
        last = self._energy_of
        if last is not None and last[1] == sliding and np.array_equal(last[0], mu):
            return last[2]
        K = self.stiffness(mu)
        Q = twice(K)
        if sliding:
            # Minimise the Beltrami energy E_mu(w) - 2 Area(w) rather than E_mu alone:
            # with the boundary free to move, the area term cancels the resistance of
            # E_mu to tangential motion (E_mu - 2 Area = 4 int |f_zbar - mu f_z|^2/(1-|mu|^2)
            # vanishes on the exact solution), so sliding converges in a few rounds.
            Q = Q - self._area_form()
        self._energy_of = (mu.copy(), sliding, Q)
        return Q

    def _free_vertices(self, b, slide, ties):
        """The vertices neither fixed, sliding nor tied, (f,) int64, in order; checks that
        no vertex has two roles and that no tie leans on a tied vertex."""
        role = np.zeros(self.n, dtype=np.int8)  # 0 free, 1 fixed, 2 sliding, 3 tied
        role[b] = 1
        if np.any(role[slide] != 0):
            raise LandmarkError("a vertex is both fixed and sliding")
        role[slide] = 2
        if ties is not None:
            te, to = ties[0], ties[1]
            if np.any(role[te] != 0):
                raise LandmarkError("a tied vertex is also fixed or sliding")
            role[te] = 3
            if np.any(role[to] == 3):
                raise LandmarkError("a face point's tie leans on another tied vertex")
        return np.flatnonzero(role == 0)

    def _reduction(self, free, b, bc, slide, P, D, ties):
        """The maps meeting the constraints as ``w = Pm x + c``: ``Pm`` (2n, 2f+s) sparse and
        ``c`` (2n,), with ``w = [u; v]`` and ``x = [u_free, v_free, t_slide]``."""
        n = self.n
        nf, ns = len(free), len(slide)
        rows = np.concatenate([free, n + free, slide, n + slide])
        cols = np.concatenate([np.arange(nf), nf + np.arange(nf), 2 * nf + np.arange(ns), 2 * nf + np.arange(ns)])
        vals = np.concatenate([np.ones(2 * nf), D[:, 0], D[:, 1]])
        Pm = sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, 2 * nf + ns))
        c = np.zeros(2 * n)
        c[b], c[n + b] = bc[:, 0], bc[:, 1]
        c[slide], c[n + slide] = P[:, 0], P[:, 1]
        if ties is None:
            return Pm, c
        # rows of a tied vertex are combinations of its neighbours' rows
        te, to, tcoef, tconst = ties
        ri = np.r_[np.arange(2 * n), te, te, n + te, n + te]
        ci = np.r_[np.arange(2 * n), to[:, 0], to[:, 1], n + to[:, 0], n + to[:, 1]]
        vi = np.r_[np.ones(2 * n), tcoef[:, 0], tcoef[:, 1], tcoef[:, 0], tcoef[:, 1]]
        keep = np.ones(len(ri), bool)
        keep[np.r_[te, n + te]] = False  # the identity rows of tied vertices go
        T = sp.csr_matrix((vi[keep], (ri[keep], ci[keep])), shape=(2 * n, 2 * n))
        Pm = (T @ Pm).tocsr()
        c = T @ c
        c[te] += tconst[:, 0]
        c[n + te] += tconst[:, 1]
        return Pm, c

    def solve_disk(self, mu, b, bc, w0, iterations=50, tol=1e-10):
        """Map onto the unit disk whose boundary slides freely along the circle.

        Each round constrains every boundary vertex to the tangent line of the circle at
        its current position, solves, and projects the boundary back onto the circle
        (docs/math.md section 4), until the boundary moves less than `tol`.

        Parameters
        ----------
        mu : (m,) complex128
        b : (k,) int
            Interior vertices with fixed images (at least 2 for a unique answer).
        bc : (k,2) float64
        w0 : (n,2) float64
            Starting map; its boundary positions start the sliding.
        iterations : int
        tol : float

        Returns
        -------
        w : (n,2) float64
            Boundary vertices on `|w| = 1`.
        """
        bnd = boundary_loop(self.F)
        w = np.asarray(w0, dtype=np.float64).copy()
        for _ in range(iterations):
            w, move = self.slide_step(mu, b, bc, w, bnd)
            if move < tol:
                break
        return w

    def slide_step(self, mu, b, bc, w, bnd, ties=None, pull=None):
        """One tangent-line round of :meth:`solve_disk`; returns `(w, boundary_move)`.

        ``pull`` is that of :meth:`solve`.
        """
        nb = w[bnd] / np.linalg.norm(w[bnd], axis=1, keepdims=True)
        dirs = np.column_stack([-nb[:, 1], nb[:, 0]])
        w = self.solve(mu, b, bc, slide=bnd, slide_points=nb, slide_dirs=dirs, guess=w, ties=ties, pull=pull)
        proj = w[bnd] / np.linalg.norm(w[bnd], axis=1, keepdims=True)
        move = float(np.max(np.linalg.norm(proj - nb, axis=1)))
        w[bnd] = proj
        return w, move


def _pattern(F, n):
    """The sparsity pattern of the P1 stiffness matrix of the faces ``F`` (m,3) on ``n``
    vertices: CSR ``indices`` (nnz,) and ``indptr`` (n+1,) int32, columns sorted in each
    row, and the slot (9m,) int64 in ``indices`` of every element entry ``(F[f,i], F[f,j])``
    in the order ``(f, i, j)``. (scipy's duplicate summing and its per-row lookup of the
    entries: half the time of a sort of the 9m keys, 298K faces 0.49 -> 0.21 s; in int32,
    1.2M faces 1.48 -> 1.15 s.)"""
    F32 = np.asarray(F).astype(np.int32)  # (the index arrays scipy works in)
    rows = F32[:, [0, 0, 0, 1, 1, 1, 2, 2, 2]].ravel()
    cols = F32[:, [0, 1, 2, 0, 1, 2, 0, 1, 2]].ravel()
    P = sp.coo_matrix((np.ones(len(rows), dtype=np.int32), (rows, cols)), shape=(n, n)).tocsr()
    P.sum_duplicates()
    P.data = np.arange(P.nnz, dtype=np.int32)
    slot = np.asarray(P[rows, cols]).ravel().astype(np.int64)
    return P.indices.astype(np.int32), P.indptr.astype(np.int32), slot


def twice(K):
    """The block-diagonal ``[[K, 0], [0, K]]`` (2n,2n) csr of the (n,n) csr ``K``, its two
    copies' arrays laid end to end (``scipy.sparse.block_diag`` goes through COO: 1.2M
    faces 0.4 s against 0.05 s)."""
    K = sp.csr_matrix(K)
    n, nnz = K.shape[0], K.indptr[-1]
    idx = np.result_type(K.indices.dtype, np.min_scalar_type(2 * max(nnz, K.shape[1])))
    indptr = np.concatenate([K.indptr, K.indptr[1:] + nnz]).astype(idx)
    indices = np.concatenate([K.indices[:nnz], K.indices[:nnz] + K.shape[1]]).astype(idx)
    data = np.concatenate([K.data[:nnz], K.data[:nnz]])
    return sp.csr_matrix((data, indices, indptr), shape=(2 * n, 2 * K.shape[1]))


def restrict(Pm, g):
    """Least-squares coordinates of ``g`` in the range of ``Pm`` (each column of ``Pm``
    touches the rows of one vertex: a free u, a free v, or a sliding vertex's two rows):
    a map (its stacked u, v less the constant part) as the system's reduced unknowns."""
    num = Pm.T @ g
    den = np.asarray(Pm.multiply(Pm).sum(axis=0)).ravel()
    return num / den


def pcg(A, b, prec, x0, rtol, maxiter):
    """Conjugate gradients for the SPD ``A`` from ``x0`` (None: zero), preconditioned by
    ``prec(r)``, until the residual is at most ``rtol`` of ``b``'s norm: ``(x, steps
    taken)``, ``maxiter`` when it did not get there."""
    x = np.zeros_like(b) if x0 is None else x0.copy()
    r = b.copy() if x0 is None else b - A @ x
    nb = np.linalg.norm(b)
    if nb == 0:
        return np.zeros_like(b), 0
    z = prec(r)
    p = z.copy()
    rz = r @ z
    for k in range(1, maxiter + 1):
        if np.linalg.norm(r) <= rtol * nb:
            return x, k - 1
        Ap = A @ p
        alpha = rz / (p @ Ap)
        x += alpha * p
        r -= alpha * Ap
        z = prec(r)
        rz_new = r @ z
        p = z + (rz_new / rz) * p
        rz = rz_new
    if np.linalg.norm(r) <= rtol * nb:
        return x, maxiter - 1
    return x, maxiter


def linear_beltrami_solve(uv, F, mu, b, bc):
    """One-off Dirichlet solve: see :class:`LinearBeltramiSolver`.

    Parameters
    ----------
    uv : (n,2) float64
    F : (m,3) int64
    mu : (m,) complex128
    b : (k,) int
    bc : (k,2) float64

    Returns
    -------
    w : (n,2) float64
    """
    return LinearBeltramiSolver(uv, F).solve(mu, b, bc)
