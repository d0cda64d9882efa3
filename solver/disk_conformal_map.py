"""Conformal parameterisation of a disk-topology triangle mesh onto the unit disk.

Method, in two stages:

1. **Conformal energy minimisation with the boundary on the circle.** The discrete
   conformal energy ``E_C = E_D - A`` (Dirichlet energy minus the signed image area,
   ``= 2 sum_t area_t |f_zbar|^2``, the LSCM energy) is minimised over maps whose boundary
   vertices lie on the unit circle in their order, the interior being the cotangent-harmonic
   extension of the boundary. This is the disk case of the conformal energy minimisation
   (CEM) of M.-H. Yueh, W.-W. Lin, C.-T. Wu and S.-T. Yau, "An efficient energy
   minimization for conformal parameterizations", J. Sci. Comput. 73 (2017) 203-227. Our
   boundary update is quasi-Newton (L-BFGS) in the boundary angles, with the Hessian of the
   exact conformal map as the initial Hessian (the Dirichlet-to-Neumann operator of the
   disk: ``|k| - 1`` on Fourier mode ``k`` of the angle perturbation), applied by FFT; one
   factorisation of the interior Laplacian serves every iteration. The modes
   ``k = 0, +-1`` are the disk Moebius maps: they are left out of the steps and fixed by
   keeping the image's area-weighted centroid at 0. Where the surface forces the
   conformal boundary to crowd exponentially (spikes, long fingers), the gap between
   consecutive boundary vertices is kept above 1e-4 of the uniform gap, so that no
   boundary triangle degenerates in floating point.
2. **Beltrami least squares.** With the boundary fixed, a few quasi-Newton steps on
   ``sum_t |mu_t|^2 + 3 |mu_t|^4`` (every face counts the same, as in the mean of ``|mu|``;
   the quartic term holds the largest ``|mu|`` down) move the interior vertices. The initial
   Hessian of the L-BFGS recursion is the Gauss-Newton matrix at ``mu ~ 0``: the cotangent
   stiffness with per-triangle weights ``(1 + 6|mu_t|^2) / (image area)``, factored once.
   Each step is backtracked until no triangle flips, so the result is flip-free whenever
   its starting point is. (The cotangent-harmonic interior of stage 1 minimises the
   image-area weighted ``sum_t area_t |f_zbar|^2`` instead, which lets small image triangles
   keep larger ``|mu|``.) This refinement is ours; it plays the part of the quasi-conformal
   correction of Choi and Lui's fast disk conformal map (P. T. Choi and L. M. Lui, J. Sci.
   Comput. 65 (2015) 1065-1090), whose published code this beats on both ``max |mu|`` and
   ``mean |mu|`` (see benchmarks/bench_disk_conformal_map.py).

The starting interior is flip-free by construction when every cotangent weight is
positive (Tutte / Floater: a convex combination map onto a convex polygon is an
embedding). If the cotangent-harmonic interior flips a triangle (negative weights on a
non-Delaunay mesh), it is recomputed with the weights clamped positive, which is again an
embedding: first on a patch of rings around the folds with the rest held (then twice the
quasi-Newton steps below polish the seam; no guarantee, so the patch must come out
flip-free), else on the whole interior. The final map is checked;
:class:`~solver.errors.SolveError` is raised if a triangle is still flipped or degenerate.
"""

import numpy as np
import scipy.sparse as sp

from .beltrami_coefficient import disk_map_problem, signed_areas
from .boundary_loop import boundary_loop
from .errors import MeshError, SolveError
from .spd_factor import SmallSuperLU, SPDFactor, geometric_order
from .validate import coerce_mesh, require_referenced
from .vertex_faces import faces_at

#: Boundary Newton iterations stop when no angle moves more than this (radians).
_ANGLE_TOL = 1e-7
#: ... or when the conformal energy falls by less than this fraction in one iteration.
_ENERGY_RTOL = 1e-5
#: No boundary gap (angle between consecutive boundary vertices) below this fraction of
#: the uniform gap 2 pi / nb (unless the arc-length start already has a smaller one).
_MIN_GAP = 1e-4
#: Recentre the image (a disk Moebius map) during the iterations once its area-weighted
#: centroid is this far from 0.
_RECENTRE = 1e-2
#: At most this many boundary quasi-Newton iterations.
_MAX_BOUNDARY_ITERATIONS = 30
#: Quasi-Newton steps on sum |mu|^2 + _KAPPA |mu|^4 with the boundary fixed.
_BELTRAMI_STEPS = 5
#: Weight of the quartic term: the interior minimises sum |mu|^2 + _KAPPA |mu|^4.
_KAPPA = 3.0
#: Rings of vertices around folded triangles re-solved with positive weights, tried in
#: turn before the whole interior is.
_REPAIR_RINGS = (4, 8, 16, 32)
#: Relative residual of the whole-interior re-solve with clamped weights by conjugate
#: gradients (the direct solve's to round-off), and its steps at most before it is factored.
_WHOLE_RTOL = 1e-10
_WHOLE_CG_STEPS = 200
#: Rings of vertices around the folds whose edges get positive weights, tried in turn when
#: the patches leave folds, the whole interior re-solved (:func:`_repair_locally`).
_LOCAL_RINGS = (2, 4, 8, 16, 32)
#: Relative residual of those re-solves, and their conjugate-gradient steps at most.
_LOCAL_RTOL = 1e-6
_LOCAL_CG_STEPS = 200
#: Quasi-Newton steps after such a patch, whose start is further from conformal.
_PATCHED_STEPS = 10
#: L-BFGS memory (pairs) of both quasi-Newton loops.
_MEMORY = 6
#: Below this many interior vertices the two factorisations are SuperLU's with small
#: supernodes (:class:`~solver.spd_factor.SmallSuperLU`), faster than CHOLMOD's there
#: though its solves are slower (34K-face scan: 0.21 s -> 0.12 s for both factorisations).
_SMALL_SUPERLU = 50_000
#: Cotangents are clipped to +-this (a 1e-5 rad angle) so that needle triangles stay finite.
_COT_CLIP = 1e5


def disk_conformal_map(V, F):
    """Conformal map of a disk-topology triangle mesh onto the unit disk.

    Parameters
    ----------
    V : (n,3) or (n,2) float64
        Vertex positions.
    F : (m,3) int64
        Triangles, consistently oriented, forming one topological disk (validate with
        :func:`solver.validate.validate_mesh` first). Boundary vertices touching a single
        triangle are fine.

    Returns
    -------
    uv : (n,2) float64
        Image of every vertex. Boundary vertices lie on the unit circle (``|w| = 1`` to
        1e-15) in the order of :func:`solver.boundary_loop.boundary_loop` (counter-clockwise),
        every image triangle is positively oriented, and the area-weighted centroid of the
        image is near 0 (the disk Moebius normalisation).

    Raises
    ------
    MeshError
        If the arrays have the wrong shape or the mesh has not exactly one boundary loop.
    SolveError
        If no flip-free map could be produced (degenerate input triangles).

    Notes
    -----
    See the module docstring for the method (conformal energy minimisation on the circle,
    Yueh et al. 2017, then quasi-Newton on ``sum |mu|^2 + 3 |mu|^4`` over the interior).
    Cost: two sparse factorisations of the interior system and about 10-20 solves.
    """
    V, F = coerce_mesh(V, F)
    require_referenced(F, len(V))
    n = len(V)
    loop = boundary_loop(F)
    if len(loop) < 3:
        raise MeshError(f"boundary loop has {len(loop)} vertices; a disk needs at least 3")
    is_b = np.zeros(n, dtype=bool)
    is_b[loop] = True
    inner = np.flatnonzero(~is_b)
    Z, area = _flat_triangles(V, F)
    if len(inner) == 0:
        uv = _unit(_arc_length_angles(V, loop))
        out = np.zeros((n, 2))
        out[loop] = np.c_[uv.real, uv.imag]
        _check(out, F, loop)
        return out
    cot = _cotangents(Z)
    rank = _rank(n, inner, loop)
    L_ii, L_ib, L_bi, L_bb = _stiffness_blocks(F, cot, rank, len(inner))
    # L_ii is symmetric positive definite (a Dirichlet block of a P1 stiffness matrix):
    # factored once, every boundary iteration reuses the factor.
    lu = SPDFactor(L_ii, geometric_order(L_ii, V[inner]), what="interior system",
                   backend=SmallSuperLU if len(inner) < _SMALL_SUPERLU else None)
    mass = np.bincount(F.ravel(), np.repeat(area / 3.0, 3), minlength=n)

    theta, w_in = _boundary_newton(lu, L_ib, L_bi, L_bb, V, loop, mass[loop], mass[inner])
    w = np.empty(n, dtype=np.complex128)
    w[loop] = _unit(theta)
    w[inner] = w_in
    w, patched = _unfold(w, F, cot, inner, loop, is_b, lu, (L_ii, L_ib, L_bi, L_bb))
    steps = _PATCHED_STEPS if patched else _BELTRAMI_STEPS
    w = _beltrami_least_squares(w, Z, F, cot, rank, inner, steps, lu)
    uv = np.c_[w.real, w.imag]
    _check(uv, F, loop)
    return uv


def _flat_triangles(V, F):
    """Corners of each triangle laid flat, positively oriented, and the areas."""
    P = V[F]
    e1 = P[:, 1] - P[:, 0]
    e2 = P[:, 2] - P[:, 0]
    l1 = np.sqrt(np.einsum("ij,ij->i", e1, e1))
    cr = np.cross(e1, e2)
    area2 = np.sqrt(np.einsum("ij,ij->i", cr, cr))
    bad = np.flatnonzero((l1 <= 0) | (area2 <= 0))
    if len(bad):
        raise MeshError(
            f"{len(bad)} faces have zero area (first: face {int(bad[0])} "
            f"{tuple(F[bad[0]].tolist())}); remove them"
        )
    Z = np.zeros((len(F), 3), dtype=np.complex128)
    Z[:, 1] = l1
    Z[:, 2] = (np.einsum("ij,ij->i", e1, e2) + 1j * area2) / l1
    return Z, 0.5 * area2


def _cotangents(Z):
    """(m,3) cotangent of the angle at each corner of the flat triangles."""
    cot = np.empty(Z.shape)
    for k in range(3):
        a = Z[:, (k + 1) % 3] - Z[:, k]
        b = Z[:, (k + 2) % 3] - Z[:, k]
        p = np.conj(a) * b
        cot[:, k] = p.real / p.imag
    return np.clip(cot, -_COT_CLIP, _COT_CLIP)


def _stiffness(F, cot, n, weight=None, clamp=False):
    """P1 stiffness (cotangent Laplacian) ``K_ij = -(cot a + cot b)/2``, K 1 = 0.

    ``weight`` (m,) scales each triangle's contribution. ``clamp`` makes every off-diagonal
    weight positive (at least 1e-3 of the mean |weight|), for a Tutte embedding.
    """
    c = 0.5 * cot if weight is None else 0.5 * cot * weight[:, None]
    i = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    j = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    c = c.T.ravel()
    K = sp.csr_matrix((-np.concatenate([c, c]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                      shape=(n, n))
    K.sum_duplicates()
    if clamp:
        floor = 1e-3 * np.mean(np.abs(K.data))
        K.data = np.minimum(K.data, -floor)
    K = K - sp.diags(np.asarray(K.sum(axis=1)).ravel())
    return K.tocsr()


def _rank(n, inner, loop):
    """(n,) position of every vertex with the ``inner`` vertices first, then the ``loop``."""
    rank = np.empty(n, dtype=np.int64)
    rank[inner] = np.arange(len(inner))
    rank[loop] = len(inner) + np.arange(len(loop))
    return rank


def _stiffness_blocks(F, cot, rank, ni, weight=None, only_ii=False):
    """The blocks of :func:`_stiffness` assembled directly: ``K_ii`` (CSC), ``K_ib``,
    ``K_bi``, ``K_bb`` (CSR), or ``K_ii`` alone when ``only_ii``.

    Rows and columns are in the order of ``rank`` (n,), whose first ``ni`` are interior.
    """
    c = (0.5 * cot if weight is None else 0.5 * cot * weight[:, None]).ravel()
    a = rank[F[:, [1, 2, 0]]].ravel()  # corner k of a triangle faces the edge (a, b)
    b = rank[F[:, [2, 0, 1]]].ravel()
    n = len(rank)
    diag = np.bincount(a, c, n) + np.bincount(b, c, n)
    a_in, b_in = a < ni, b < ni

    def block(rows_in, cols_in, fmt):
        r0, c0 = (0 if rows_in else ni), (0 if cols_in else ni)
        ra, rb = (a_in, b_in) if rows_in else (~a_in, ~b_in)
        ca, cb = (a_in, b_in) if cols_in else (~a_in, ~b_in)
        ab, ba = ra & cb, rb & ca
        i, j, v = [a[ab] - r0, b[ba] - r0], [b[ab] - c0, a[ba] - c0], [-c[ab], -c[ba]]
        size = (ni if rows_in else n - ni, ni if cols_in else n - ni)
        if rows_in == cols_in:
            k = np.arange(size[0])
            i, j, v = i + [k], j + [k], v + [diag[r0:r0 + size[0]]]
        K = sp.coo_matrix((np.concatenate(v), (np.concatenate(i), np.concatenate(j))), shape=size)
        return K.tocsc() if fmt == "csc" else K.tocsr()

    if only_ii:
        return block(True, True, "csc")
    return (block(True, True, "csc"), block(True, False, "csr"), block(False, True, "csr"),
            block(False, False, "csr"))


def _blocks(K, inner, loop):
    K_i = K[inner]
    K_b = K[loop]
    return K_i[:, inner].tocsc(), K_i[:, loop].tocsr(), K_b[:, inner].tocsr(), K_b[:, loop].tocsr()


def _unfold(w, F, cot, inner, loop, is_b, lu, blocks):
    """The harmonic map ``w`` (n,) complex with its folds repaired; and whether locally.

    Negative cotangent weights (non-Delaunay edges) can fold a harmonic map; positive
    weights cannot (Tutte / Floater, the boundary being a strictly convex polygon). The
    clamped cotangent weights stay close to conformal; uniform weights are the
    best-conditioned embedding when those round a needle triangle to zero area.
    The folds are few and local (ICT's face: 56 of 18.6K triangles, 298 of 298K), so
    the positive weights are first solved on a patch around them, the rest of the map
    held: a small system instead of a second factorisation of the whole one. A patch
    that leaves folds grows around them too. Where every patch keeps folding at its seam
    (the 1.2M-face ICT face: 24, 96, 104, 16 folds left at 4, 8, 16, 32 rings), the
    weights near the folds are made positive and the whole interior is solved again
    (:func:`_repair_locally`); then every weight (:func:`_whole_interior`). ``lu`` is the
    factor of the interior block of the cotangent stiffness ``blocks`` (``K_ii, K_ib,
    K_bi, K_bb`` of :func:`_stiffness_blocks`), which preconditions both re-solves.
    """
    n = len(w)
    patched = False
    for fallback in ("clamped cotangent", "uniform"):
        folded = signed_areas(w, F) <= 0
        if not folded.any():
            break
        c = cot if fallback == "clamped cotangent" else np.ones_like(cot)
        Lp = _stiffness(F, c, n, clamp=True)
        seed, start = np.zeros(n, dtype=bool), folded
        for rings in _REPAIR_RINGS:
            seed[F[folded].ravel()] = True
            patch = patch_solve(w, F, Lp, is_b, seed, rings)
            if patch is None:
                break
            folded = signed_areas(patch, F) <= 0
            if not folded.any():
                w, patched = patch, True
                break
        if folded.any() and fallback == "clamped cotangent":
            local = _repair_locally(w, F, start, inner, loop, lu, blocks, edges=Lp)
            if local is not None:
                w, patched = local, True
                break
        if folded.any():
            w[inner] = _whole_interior(Lp, w, inner, loop, lu, fallback == "clamped cotangent")
    if not np.all(signed_areas(w, F) > 0):
        raise SolveError(
            f"harmonic start map folds {int(np.sum(signed_areas(w, F) <= 0))} of "
            f"{len(F)} triangles even with uniform positive weights (degenerate triangles?)"
        )
    return w, patched


def _repair_locally(w, F, folded, inner, loop, lu, blocks, edges=None):
    """The harmonic map with positive weights on the edges near the ``folded`` (m,) bool
    triangles, or None if no ring count of :data:`_LOCAL_RINGS` gives a fold-free map.

    The stiffness then differs from the cotangent one in a few entries, so conjugate
    gradients preconditioned by its factor ``lu``, started from ``w``, take a few steps
    (1.2M-face ICT face: 5, where a patch solved with the rest held kept folding at its
    seam). The clamp is :func:`_stiffness`'s, ``clamp=True``. ``edges`` (n,n) CSR: the
    mesh's edge pattern for the rings (:func:`grown`; default: made from ``F``).
    """
    K_ii, K_ib, K_bi, K_bb = blocks
    ni, nb = K_ii.shape[0], K_bb.shape[0]
    off = [K_ii.data[K_ii.indices != np.repeat(np.arange(ni), np.diff(K_ii.indptr))],
           K_ib.data, K_bi.data, K_bb.data[K_bb.indices != np.repeat(np.arange(nb), np.diff(K_bb.indptr))]]
    floor = 1e-3 * np.mean(np.abs(np.concatenate(off)))
    by_rank = np.concatenate([inner, loop])
    x0, wb = _columns(w[inner]), w[loop]
    seed = np.zeros(len(w), dtype=bool)
    seed[F[folded].ravel()] = True
    edges = _edge_graph(F, len(w)) if edges is None else edges
    for rings in _LOCAL_RINGS:
        near = grown(seed, edges, rings)
        if near.sum() > 0.2 * len(w):
            return None
        near = near[by_rank]
        D_ii = _clamp_change(K_ii, near[:ni], near[:ni], floor)
        D_ib = _clamp_change(K_ib, near[:ni], near[ni:], floor)
        change = np.asarray(D_ii.sum(axis=1)).ravel() + np.asarray(D_ib.sum(axis=1)).ravel()
        A = (K_ii + D_ii - sp.diags(change)).tocsr()
        x, _ = _block_pcg(A, _columns(-((K_ib + D_ib) @ wb)), x0.copy(), lu.solve, _LOCAL_RTOL, _LOCAL_CG_STEPS)
        out = w.copy()
        out[inner] = x[:, 0] + 1j * x[:, 1]
        if np.all(signed_areas(out, F) > 0):
            return out
    return None


def _clamp_change(K, near_r, near_c, floor):
    """The change (sparse, K's shape) that raises to ``-floor`` every off-diagonal entry of
    ``K`` above it whose row and column are both ``near`` (bool, rows / columns)."""
    C = K.tocoo()
    m = near_r[C.row] & near_c[C.col] & (C.data > -floor)
    if K.shape[0] == K.shape[1]:
        m &= C.row != C.col
    return sp.csr_matrix((-floor - C.data[m], (C.row[m], C.col[m])), shape=K.shape)


def _whole_interior(Lp, w, inner, loop, lu, close):
    """The interior (ni,) complex of the harmonic map of weights ``Lp`` (n,n) with the
    boundary of ``w`` held.

    When ``close`` (the clamped cotangent weights: a quarter of the entries of the ICT
    face's interior block change, yet its factor ``lu`` preconditions them well), by
    conjugate gradients on ``lu`` from ``w`` (1.2M faces: 29 steps to a residual of 1e-10,
    6 s against 12 s for factoring), else, or if they stall, by factoring ``Lp``'s block
    in ``lu``'s order.
    """
    Lp_ii, Lp_ib, _, _ = _blocks(Lp, inner, loop)
    b = -(Lp_ib @ w[loop])
    if close:
        x, done = _block_pcg(Lp_ii, _columns(b), _columns(w[inner]), lu.solve, _WHOLE_RTOL, _WHOLE_CG_STEPS)
        if done:
            return x[:, 0] + 1j * x[:, 1]
    return lu.refactor(Lp_ii).solve(b)


def _columns(z):
    """(N,) complex as (N,2) real: the real and imaginary parts."""
    return np.column_stack([z.real, z.imag])


def _block_pcg(A, b, x, prec, rtol, maxiter):
    """Conjugate gradients for the SPD ``A`` on every column of ``b`` (N,k) at once, from
    ``x`` (N,k) (overwritten), preconditioned by ``prec``: ``(x, whether every column's
    residual fell to ``rtol`` of its right-hand side's norm)`` within ``maxiter`` steps."""
    r = b - A @ x
    nb = np.maximum(np.linalg.norm(b, axis=0), np.finfo(float).tiny)
    z = prec(r)
    p = z.copy()
    rz = np.sum(r * z, axis=0)
    for _ in range(maxiter):
        if np.all(np.linalg.norm(r, axis=0) <= rtol * nb):
            return x, True
        Ap = A @ p
        alpha = rz / np.sum(p * Ap, axis=0)
        x += alpha * p
        r -= alpha * Ap
        z = prec(r)
        rz_new = np.sum(r * z, axis=0)
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x, bool(np.all(np.linalg.norm(r, axis=0) <= rtol * nb))


def grown(near, A, rings):
    """``near`` (n,) bool grown by ``rings`` rings: every vertex joined to a ``near`` one by
    an off-diagonal entry of ``A`` (n,n) CSR, symmetric in pattern (a stiffness matrix
    whose edge weights are all non-zero: the mesh's edges, so that a ring adds the other
    corners of every triangle at the vertices). Each ring reads only the rows of the last
    ring's vertices, not the whole mesh."""
    near = near.copy()
    front = np.flatnonzero(near)
    for _ in range(rings):
        nb = faces_at(A.indices, A.indptr, front)  # the rows of the front, one after the other
        front = np.unique(nb[~near[nb]])
        if not len(front):
            break
        near[front] = True
    return near


def _edge_graph(F, n):
    """(n,n) CSR with a non-zero at both ends of every edge of ``F``, for :func:`grown`."""
    i = F[:, [0, 1, 2]].ravel()
    j = F[:, [1, 2, 0]].ravel()
    return sp.csr_matrix((np.ones(2 * len(i)), (np.r_[i, j], np.r_[j, i])), shape=(n, n))


def patch_solve(w, F, Lp, is_b, seed, rings, what="patch system"):
    """``w`` (n,) complex with the vertices within ``rings`` rings of the ``seed`` vertices,
    but those ``is_b`` (n,) bool, replaced by the harmonic map of the positive weights
    ``Lp`` (n,n) with the rest held; None when the patch would be empty or more than a
    fifth of the mesh. ``what`` names the patch's system in a failure's message. The rings
    are those of the mesh's edges, read from ``Lp``'s pattern (:func:`grown`): a positive
    weight on every edge."""
    Lp = Lp.tocsr()
    R = np.flatnonzero(grown(seed, Lp, rings) & ~is_b)
    if len(R) > 0.2 * len(w) or not len(R):
        return None
    rest = np.ones(len(w), dtype=bool)
    rest[R] = False
    rows = Lp[R]
    out = w.copy()
    # the patch's block of a positive-weight Laplacian: symmetric positive definite
    out[R] = SPDFactor(rows[:, R], what=what).solve(-(rows[:, np.flatnonzero(rest)] @ w[rest]))
    return out


def _unit(theta):
    return np.cos(theta) + 1j * np.sin(theta)


def _arc_length_angles(V, loop):
    d = V[np.roll(loop, -1)] - V[loop]
    el = np.sqrt(np.einsum("ij,ij->i", d, d))
    return 2 * np.pi * np.concatenate([[0.0], np.cumsum(el)[:-1]]) / el.sum()


class _LBFGS:
    """Limited-memory BFGS directions for both quasi-Newton loops: the two-loop recursion
    over the last ``_MEMORY`` curvature pairs on top of an initial inverse Hessian
    (J. Nocedal and S. J. Wright, Numerical Optimization, 2nd ed., Algorithm 7.4).

    ``dot`` is the inner product of the unknowns (real, or complex as vectors of R^2n).
    """

    def __init__(self, dot):
        self.dot = dot
        self.S, self.Y = [], []

    def reset(self):
        """Forget the curvature pairs."""
        self.S, self.Y = [], []

    def remember(self, s, y):
        """Keep the pair (step ``s``, gradient change ``y``) if its curvature is positive."""
        if self.dot(y, s) > 0:
            self.S.append(s)
            self.Y.append(y)
            self.S, self.Y = self.S[-_MEMORY:], self.Y[-_MEMORY:]

    def direction(self, g, h0):
        """A step direction at gradient ``g`` and its slope ``dot(g, d)``.

        ``h0(v)`` applies the initial inverse Hessian. Where the recursion's direction is
        not downhill, the pairs are forgotten and ``-h0(g)`` is taken; the slope is not
        negative only if that is not downhill either.
        """
        d = -self._two_loop(g, h0)
        slope = self.dot(g, d)
        if not slope < 0:
            self.reset()
            d = -h0(g)
            slope = self.dot(g, d)
        return d, slope

    def _two_loop(self, g, h0):
        q = g.copy()
        coef = []
        for s, y in reversed(list(zip(self.S, self.Y))):
            a = self.dot(s, q) / self.dot(y, s)
            coef.append(a)
            q -= a * y
        r = h0(q)
        for (s, y), a in zip(zip(self.S, self.Y), reversed(coef)):
            r += s * (a - self.dot(y, r) / self.dot(y, s))
        return r


class _DiskBoundary:
    """The conformal energy ``E_D - A`` as a function of the boundary angles, the interior
    harmonic; its preconditioner and the Moebius recentring (see the module docstring).

    ``lu`` factors the interior block ``L_ii``; ``mass_b``, ``mass_i`` are the vertex areas
    of the boundary and interior vertices; no boundary gap may fall below ``gap_min``.
    """

    def __init__(self, lu, L_ib, L_bi, L_bb, mass_b, mass_i, gap_min):
        self.lu, self.L_ib, self.L_bi, self.L_bb = lu, L_ib, L_bi, L_bb
        self.mass_b, self.mass_i, self.gap_min = mass_b, mass_i, gap_min
        self.m_tot = mass_b.sum() + mass_i.sum()
        n_grid = 1 << int(np.ceil(np.log2(8 * len(mass_b))))
        self.n_grid = n_grid
        self.grid = np.arange(n_grid) * (2 * np.pi / n_grid)
        k = np.arange(n_grid // 2 + 1)
        self.inv_h = np.zeros(len(k))
        self.inv_h[2:] = 1.0 / (k[2:] - 1.0)

    def evaluate(self, th):
        """``(wb, wi, energy, gradient)`` at the boundary angles ``th``."""
        wb = _unit(th)
        wi = self.lu.solve(-(self.L_ib @ wb))
        gd = self.L_bb @ wb + self.L_bi @ wi
        e_d = 0.5 * np.real(np.vdot(wb, gd))
        nxt, prv = np.roll(wb, -1), np.roll(wb, 1)
        area = 0.5 * np.sum(np.imag(np.conj(wb) * nxt))
        g = gd + 0.5j * (nxt - prv)  # gradient of E_D - A in (x + i y)
        return wb, wi, e_d - area, np.real(np.conj(g) * 1j * wb)

    def precondition(self, th, g):
        """The disk's Newton step for the gradient ``g``: ``1 / (|k| - 1)`` on Fourier mode
        ``k``, by FFT on a uniform grid (``g_b`` ~ L2 gradient density times node spacing)."""
        h = 0.5 * (np.roll(th, -1) - np.roll(th, 1))
        h[0] += np.pi
        h[-1] += np.pi
        r = np.interp(self.grid, th, g / h, period=2 * np.pi)
        r = np.fft.irfft(np.fft.rfft(r) * self.inv_h, self.n_grid)
        return np.interp(th, self.grid, r, period=2 * np.pi)

    def centred(self, th, wb, wi, tol=1e-9):
        """Angles of the boundary after the disk Moebius map that sends the image's
        area-weighted centroid ``c`` to 0 (at most ``|c| = 1/2`` at a time: a folded
        harmonic map can put ``c`` anywhere), or None if ``c`` is within ``tol`` of 0 or a
        gap would fall below the floor."""
        c = (self.mass_b @ wb + self.mass_i @ wi) / self.m_tot
        if not abs(c) >= tol:
            return None
        c *= min(1.0, 0.5 / abs(c))
        wm = (wb - c) / (1 - np.conj(c) * wb)
        gaps = np.mod(np.angle(np.roll(wm, -1) / wm), 2 * np.pi)
        if not (np.min(gaps) > self.gap_min and abs(np.sum(gaps) - 2 * np.pi) < 1e-9):
            return None
        return np.angle(wm[0]) + np.concatenate([[0.0], np.cumsum(gaps[:-1])])

    def line_search(self, th, d, energy, slope):
        """Backtracking (Armijo) along ``d`` keeping every gap above the floor: the step
        ``t``, the angles and :meth:`evaluate` there, or None."""
        t = 1.0
        while t > 1e-6:
            th_new = th + t * d
            if np.min(np.diff(th_new, append=th_new[0] + 2 * np.pi)) > self.gap_min:
                state = self.evaluate(th_new)
                if state[2] <= energy + 1e-4 * t * slope:
                    return t, th_new, state
            t *= 0.5
        return None


def _boundary_newton(lu, L_ib, L_bi, L_bb, V, loop, mass_b, mass_i):
    """Minimise ``E_D - A`` over boundary angles (interior harmonic); see module docstring.

    Quasi-Newton (L-BFGS) in the boundary angles whose initial inverse Hessian is that of
    the exact conformal map, ``1 / (|k| - 1)`` on Fourier mode ``k`` of the angle
    perturbation, applied by FFT on a uniform grid; the modes ``k = 0, +-1`` (disk Moebius
    maps) are left out of every step and fixed by keeping the centroid at 0.

    Returns the boundary angles (nb,) (increasing, span 2 pi) and the interior image.
    """
    theta = _arc_length_angles(V, loop)
    # The conformal boundary can squeeze arcs exponentially (spikes, cortex folds); keep
    # every gap above a floor so that no boundary triangle degenerates in floating point.
    gap_min = min(_MIN_GAP * 2 * np.pi / len(loop), 0.5 * np.min(np.diff(theta, append=2 * np.pi)))
    disk = _DiskBoundary(lu, L_ib, L_bi, L_bb, mass_b, mass_i, gap_min)
    wb, wi, energy, g = disk.evaluate(theta)
    th_c = disk.centred(theta, wb, wi)
    if th_c is not None:
        theta = th_c
        wb, wi, energy, g = disk.evaluate(theta)
    lbfgs = _LBFGS(lambda a, b: a @ b)
    for _ in range(_MAX_BOUNDARY_ITERATIONS):
        d, slope = lbfgs.direction(g, lambda q: disk.precondition(theta, q))
        if not slope < 0:
            break
        found = disk.line_search(theta, d, energy, slope)
        if found is None:
            break
        t, th_new, (wb_n, wi_n, e_n, g_n) = found
        s_, y_ = th_new - theta, g_n - g
        if t < 1.0:
            lbfgs.reset()  # far from the quadratic regime: curvature pairs would mislead
        else:
            lbfgs.remember(s_, y_)
        decrease = energy - e_n
        theta, wb, wi, energy, g = th_new, wb_n, wi_n, e_n, g_n
        # The discrete energy is not exactly Moebius invariant and falls towards the
        # degenerate maps that crowd the mesh at one boundary point: recentre whenever the
        # steps have moved the centroid visibly (and restart the curvature pairs).
        th_c = disk.centred(theta, wb, wi, tol=_RECENTRE)
        if th_c is not None:
            theta = th_c
            wb, wi, energy, g = disk.evaluate(theta)
            lbfgs.reset()
            continue
        if decrease <= _ENERGY_RTOL * energy or np.max(np.abs(s_)) < _ANGLE_TOL:
            break
    th_c = disk.centred(theta, wb, wi, tol=1e-4)  # a last recentring, unless already close
    if th_c is not None:
        theta = th_c
        wb, wi, energy, g = disk.evaluate(theta)
    return theta, wi


def _beltrami_least_squares(w, Z, F, cot, rank, inner, steps, like):
    """L-BFGS on ``sum_t |mu_t|^2 + _KAPPA |mu_t|^4`` over the interior, never flipping.

    ``w`` (n,) complex is a flip-free start; ``rank`` as in :func:`_stiffness_blocks`;
    ``like`` a factor (:class:`~solver.spd_factor.SPDFactor`) whose order is reused.
    """
    e1 = Z[:, 1] - Z[:, 0]
    e2 = Z[:, 2] - Z[:, 0]
    den = e1 * np.conj(e2) - np.conj(e1) * e2
    alpha = np.stack([np.conj(e1) - np.conj(e2), np.conj(e2), -np.conj(e1)], axis=1) / den[:, None]
    beta = np.stack([e2 - e1, -e2, e1], axis=1) / den[:, None]
    alpha_c, beta_c = np.conj(alpha), np.conj(beta)
    flat, n = F.ravel(), len(w)

    def objective(ww, unfolded=False):
        W = ww[F]
        if unfolded and not np.all(np.imag(np.conj(W[:, 1] - W[:, 0]) * (W[:, 2] - W[:, 0])) > 0):
            return None  # a triangle flips or collapses (see signed_areas)
        fz = np.einsum("ij,ij->i", alpha, W)
        fzb = np.einsum("ij,ij->i", beta, W)
        mu = fzb / fz
        a2 = mu.real ** 2 + mu.imag ** 2
        return float(np.sum(a2 + _KAPPA * a2 ** 2)), mu, fz

    def gradient(mu, fz):
        # d|mu|^2 / d(x + i y) = 2 mu conj(dmu/dw), mu holomorphic in w, where
        # dmu/dw = (beta - mu alpha) / fz.
        a2 = mu.real ** 2 + mu.imag ** 2
        coef = 2 * (1 + 2 * _KAPPA * a2) * mu / np.conj(fz)
        gk = (coef[:, None] * (beta_c - np.conj(mu)[:, None] * alpha_c)).ravel()
        return np.bincount(flat, gk.real, n) + 1j * np.bincount(flat, gk.imag, n)

    val, mu, fz = objective(w)
    # Gauss-Newton model at mu ~ 0: sum_t phi'_t |dmu_t . dw|^2 = sum_t phi'_t c_t area_t
    # |dw_zbar|^2 with c_t = 1 / (area_t |f_z|^2) (about 1 / image area) and phi'_t =
    # 1 + 2 kappa |mu_t|^2; for the anti-conformal part that drives the descent,
    # area_t |dw_zbar|^2 is the Dirichlet energy of dw on t, so the model Hessian is the
    # stiffness matrix with per-triangle weights phi'_t c_t (SPD, the pattern of L).
    area = 0.25 * np.abs(den)
    a2 = np.abs(mu) ** 2
    weight = (1 + 2 * _KAPPA * a2) / (area * np.abs(fz) ** 2)
    P_ii = _stiffness_blocks(F, cot, rank, len(inner), weight=weight, only_ii=True)
    lu = like.refactor(P_ii)
    g = gradient(mu, fz)[inner]
    lbfgs = _LBFGS(_rdot)  # the Gauss-Newton matrix as the initial Hessian
    for _ in range(steps):
        d, slope = lbfgs.direction(g, lu.solve)
        if not slope < 0:
            break
        t = 1.0
        while t > 1e-4:
            trial = w.copy()
            trial[inner] += t * d
            found = objective(trial, unfolded=True)
            if found is not None and found[0] <= val + 1e-4 * t * slope:
                v_n, mu_n, fz_n = found
                break
            t *= 0.5
        else:
            break
        g_n = gradient(mu_n, fz_n)[inner]
        lbfgs.remember(t * d, g_n - g)
        w, val, mu, fz, g = trial, v_n, mu_n, fz_n, g_n
    return w


def _rdot(a, b):
    """Real inner product of complex vectors (as vectors of R^2n)."""
    return float(np.real(np.vdot(a, b)))


def _check(uv, F, loop):
    problem = disk_map_problem(uv, F, loop)
    if problem is not None:
        raise SolveError(f"disk map {problem}")
