"""The landmark map of a large disk mesh solved on a coarse mesh of the same disk (docs/math.md
 section 8, "Large meshes").

The iterations of the landmark map (the staged convex steps and Beltrami solves,
docs/math.md sections 6-8) converge to the extremal map of the punctured disk, which does
not depend on the triangulation beyond the discretisation error. On a mesh of many faces
they are run on a coarse triangulation of the same disk instead; the coefficient found
there is carried to the fine faces, and one fine Beltrami solve (docs/math.md section 3,
the boundary sliding on the circle as in section 4) with the landmarks exact gives the
fine map: conjugate gradients preconditioned by the diagonal, started from the coarse
map, so that no fine system is factored. The coarse mesh is made from the fine disk
itself, not from a mesh hierarchy (a scan is not a subdivision): an adaptive quadtree over
the disk's interior vertices keeps one vertex per leaf, so the coarse vertices follow the
fine mesh's density; the boundary keeps every few vertices at the same local spacing,
the landmarks are kept exactly, and the Delaunay triangulation of these points is the
coarse mesh (its outer edges are chords of the circle). If the fine map folds, the solve
is repeated factored, and then the fine iteration runs as before.
"""

import time

import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay

from .beltrami_coefficient import beltrami_coefficient, fold_free, signed_areas
from .boundary_loop import boundary_loop
from .errors import SolveError
from .landmark_map import CG_RTOL, SLIDE_ROUNDS, LandmarkConstraints, LandmarkMap, iter_landmark_map
from .linear_beltrami_solver import LinearBeltramiSolver, pcg, restrict, twice
from .locate_points import PointLocator
from .spd_factor import SPDFactor
from .tolerances import INSIDE

#: Meshes of more faces than this are solved on a coarse mesh (the 18.6K-face ICT pair is not).
MULTILEVEL_ABOVE = 40_000
#: Faces of the coarse mesh, about.
COARSE_FACES = 20_000
#: Tangent-line rounds of the fine Beltrami solve (the boundary starts where the coarse
#: map put it).
FINE_SLIDES = 2
#: Relative residual of the fine solves (conjugate gradients from the coarse map): on the
#: 298K-face ICT pair 112 steps, the map within 1.3e-3 of the factored solve's (the fine
#: iteration's within 1.4e-2), its max and median |mu| within 0.1%.
FINE_RTOL = 1e-5
#: Conjugate-gradient steps of a fine solve at most before it is factored instead.
FINE_CG_STEPS = 2000
#: Fine meshes of more faces than this add the coarse mesh's correction to the diagonal
#: preconditioner (:class:`SmoothingSolver`): measured on the ICT pair's first fine solve,
#: 1.2M faces 155 steps 8.0 s CPU -> 30 steps 2.3 s after a 1.9 s set-up; at 298K
#: 112 steps 0.86 s -> 22 steps 0.46 s after 0.75 s, so not there.
TWO_LEVEL_ABOVE = 600_000


def iter_multilevel_landmark_map(uv, F, b, bc, method="teichmuller", *, weights=None, run=iter_landmark_map,
                                 **options):
    """:func:`solver.landmark_map.iter_landmark_map`, on a coarse mesh when ``F`` is large.

    A generator with the same parameters, states and result (a
    :class:`~solver.landmark_map.LandmarkMap` of the fine mesh, as ``StopIteration.value``).
    Meshes of at most ``MULTILEVEL_ABOVE`` faces (or one landmark) run
    :func:`iter_landmark_map` itself. Larger ones run it on :func:`coarse_disk`'s mesh,
    lift the coarse map's Beltrami coefficient to the fine faces (:func:`lift_coefficient`)
    and solve once on the fine mesh with the landmarks exact (:func:`fine_solve`). If that
    map folds, or the landmarks do not fit the coarse mesh (one between a coarse chord and
    the circle, or a stage that cannot be placed there), the fine iteration runs after
    all. The result's ``seconds`` add 'coarse' (the coarse mesh and the coarse iteration)
    and 'fine' (the fine solve), and its ``history`` is the coarse iteration's; after a
    fine iteration instead, 'coarse_tried' (what the coarse attempt took, if it ran).
    ``run`` is the iteration used on either mesh (:func:`iter_landmark_map`).
    """
    if len(F) <= MULTILEVEL_ABOVE or len(b) < 2:  # one landmark: a Moebius map, no iteration
        return (yield from run(uv, F, b, bc, method=method, weights=weights, **options))
    t0 = time.perf_counter()
    uv = np.asarray(uv, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    bnd = boundary_loop(F)
    L = LandmarkConstraints(uv, F, b, bnd)
    coarse = coarse_disk(uv, F, L.p, bnd, COARSE_FACES)
    seconds = {}
    if coarse is not None:
        w_c = None if weights is None else np.asarray(weights, dtype=np.float64)[coarse.fine_face]
        try:
            lm = yield from run(coarse.uv, coarse.F, coarse.landmarks, bc, method=method,
                                              weights=w_c, **options)
        except SolveError:  # the coarse mesh could not place them: the fine one may
            lm = None
        t1 = time.perf_counter()
        if lm is not None:
            w, ok = fine_solve(uv, F, L, bnd, bc, coarse, lm)
            seconds = {k: float(v) for k, v in lm.seconds.items()}
            seconds.update(coarse=t1 - t0, fine=time.perf_counter() - t1, total=time.perf_counter() - t0)
            if ok:
                return LandmarkMap(w=w, mu=beltrami_coefficient(uv, F, w), k=lm.k, iterations=lm.iterations,
                                   history=lm.history, seconds=seconds, converged=lm.converged)
        seconds = {"coarse_tried": time.perf_counter() - t0}
    fine = yield from run(uv, F, b, bc, method=method, weights=weights, **options)
    fine.seconds.update(seconds)
    fine.seconds["total"] = time.perf_counter() - t0
    return fine


class CoarseDisk:
    """A coarse triangulation of a disk mesh (see :func:`coarse_disk`).

    Attributes
    ----------
    uv : (n_c,2) float64
        Its vertices: kept fine vertices, the landmarks, boundary vertices on the circle.
    F : (m_c,3) int64
        Its triangles, positively oriented.
    landmarks : (k,) int64
        The coarse vertex of every landmark, in order.
    fine_face : (m_c,) int64
        The fine face under every coarse triangle's centroid.
    located : tuple or None
        ``(face, bary, distance)`` of every fine vertex in this mesh (its point locator's).
    """

    def __init__(self, uv, F, landmarks, fine_face, located=None):
        self.uv, self.F, self.landmarks, self.fine_face = uv, F, landmarks, fine_face
        self.located = located


def coarse_disk(uv, F, p, bnd, faces=COARSE_FACES):
    """A coarse triangulation of the disk mesh ``uv, F`` (boundary ``bnd`` on the circle)
    with the landmarks ``p`` (k,) complex128 as vertices, of about ``faces`` triangles.

    Interior points: one fine interior vertex per leaf of an adaptive quadtree of the
    interior vertices (each leaf at most ``len(uv) / (faces / 2)`` of them; the vertex
    nearest the leaf's mean), none closer to a landmark or to the circle than half its
    leaf's size. Boundary: the fine boundary vertices walked in order, one kept whenever
    the arc since the last kept one reaches the local leaf size. Then the Delaunay
    triangulation; a point outside the boundary polygon is dropped. The fine vertices are
    located in it (kept as ``located``, for :func:`fine_solve`), and through them the
    fine faces under the coarse centroids (:func:`_fine_faces_under`): no point locator
    of the fine mesh is built.

    Returns
    -------
    CoarseDisk or None
        None when a landmark lies outside the coarse boundary polygon (within a chord's
        sagitta of the circle).
    """
    n = len(uv)
    is_b = np.zeros(n, dtype=bool)
    is_b[bnd] = True
    inner = np.flatnonzero(~is_b)
    leaf, size = _quadtree_leaves(uv[inner], max(4, int(round(4 * n / faces))))
    reps, rep_size = _representatives(uv[inner], leaf, size)
    z = uv[inner[reps], 0] + 1j * uv[inner[reps], 1]
    # the local spacing at every boundary vertex: the leaf size of the nearest interior vertex
    fine_size = np.zeros(n)
    fine_size[inner] = size
    bsize = _boundary_spacing(uv, F, bnd, fine_size, is_b)
    kept_b = _walk_boundary(uv[bnd], bsize)
    zb = uv[bnd[kept_b], 0] + 1j * uv[bnd[kept_b], 1]
    gap = np.abs(np.angle(np.roll(zb, -1) / zb)).max()
    far = np.min(np.abs(z[:, None] - p[None, :]), axis=1) if len(p) else np.full(len(z), np.inf)
    keep = (far > 0.5 * rep_size) & (np.abs(z) < np.cos(gap / 2) - 0.5 * rep_size)
    pts = np.r_[p, zb, z[keep]]
    tri = Delaunay(np.column_stack([pts.real, pts.imag]))
    Fc = tri.simplices.astype(np.int64)
    P = np.column_stack([pts.real, pts.imag])
    neg = signed_areas(P, Fc) < 0
    Fc[neg] = Fc[neg][:, [0, 2, 1]]
    Fc = Fc[signed_areas(P, Fc) > 1e-14 * np.abs(signed_areas(P, Fc)).max()]
    loop = boundary_loop(Fc)
    if len(loop) != len(zb) or np.any(loop < len(p)) or np.any(loop >= len(p) + len(zb)):
        return None  # a landmark (or a point) outside the coarse boundary polygon
    centroids = P[Fc].mean(axis=1)
    located = PointLocator(P, Fc).locate(uv)
    fine_face = _fine_faces_under(uv, F, centroids, located[0], Fc)
    return CoarseDisk(P, Fc, np.arange(len(p), dtype=np.int64), fine_face, located)


def _fine_faces_under(uv, F, X, face_c, Fc):
    """The fine face (of ``uv, F``) holding each coarse triangle's centroid ``X`` (m_c,2),
    given the coarse face ``face_c`` (n,) holding each fine vertex: tried first among the
    fine faces with a corner in that coarse triangle (the lowest such face id holding it,
    as the point locator's cells list faces; the barycentric test is the locator's), each
    fine face tested against the centroids of its corners' coarse triangles (no list of
    the pairs is sorted), the centroids none holds among the fine faces near them
    (:func:`_faces_near`). ``Fc`` (m_c,3) are the coarse triangles. Returns (m_c,) int64."""
    m, mc = len(F), len(X)
    A = uv[F[:, 0]]
    E1, E2 = uv[F[:, 1]] - A, uv[F[:, 2]] - A
    det = E1[:, 0] * E2[:, 1] - E1[:, 1] * E2[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
    inv[~np.isfinite(inv)] = 0.0
    m0, m1, m2, m3 = E2[:, 1] * inv, -E2[:, 0] * inv, -E1[:, 1] * inv, E1[:, 0] * inv
    out = np.full(mc, m, dtype=np.int64)
    for tri in face_c[F].T:  # the coarse triangle of each fine face's corner k
        dx, dy = X[tri, 0] - A[:, 0], X[tri, 1] - A[:, 1]
        b1 = m0 * dx + m1 * dy
        b2 = m2 * dx + m3 * dy
        hit = np.flatnonzero((1.0 - b1 - b2 >= -INSIDE) & (b1 >= -INSIDE) & (b2 >= -INSIDE))
        np.minimum.at(out, tri[hit], hit)
    miss = np.flatnonzero(out == m)
    if len(miss):
        out[miss] = _faces_near(uv, F, X[miss], face_c, miss, Fc)
    return out


def _faces_near(uv, F, X, face_c, tri, Fc):
    """The fine faces holding the points ``X`` (k,2), the centroids of the coarse triangles
    ``tri`` (k,) of ``Fc`` that no fine face with a corner in them holds (coarse triangles
    smaller than the fine faces around them): located among the fine faces with a corner in
    a coarse triangle that shares a vertex with one of them (a locator of those few
    faces), the points that falls outside of by a locator of the whole fine mesh."""
    near_v = np.zeros(int(Fc.max()) + 1, dtype=bool)
    near_v[Fc[tri].ravel()] = True
    near_t = near_v[Fc].any(axis=1)
    ids = np.flatnonzero(near_t[face_c[F]].any(axis=1))
    face, _, dist = PointLocator(uv, F[ids]).locate(X)
    out = ids[face]
    far = np.flatnonzero(dist > 0)
    if len(far):
        out[far] = PointLocator(uv, F).locate(X[far])[0]
    return out


def _quadtree_leaves(x, cap, depth=20):
    """Leaves of the adaptive quadtree of the points ``x`` (p,2) in [-1,1]^2 holding at most
    ``cap`` points each: (p,) int64 leaf id and (p,) float64 leaf side per point."""
    q = np.clip(((x + 1.0) * 0.5 * (1 << depth)).astype(np.int64), 0, (1 << depth) - 1)
    leaf = np.full(len(x), -1, dtype=np.int64)
    size = np.zeros(len(x))
    next_id = 0
    for d in range(depth + 1):
        todo = np.flatnonzero(leaf < 0)
        if not len(todo):
            break
        cell = (q[todo, 0] >> (depth - d)) * (1 << d) + (q[todo, 1] >> (depth - d))
        u, inv, cnt = np.unique(cell, return_inverse=True, return_counts=True)
        done = (cnt[inv] <= cap) | (d == depth)
        leaf[todo[done]] = next_id + inv[done]
        size[todo[done]] = 2.0 / (1 << d)
        next_id += len(u)
    return np.unique(leaf, return_inverse=True)[1], size


def _representatives(x, leaf, size):
    """Per leaf, the point nearest the mean of its points: (l,) indices and leaf sides."""
    nl = int(leaf.max()) + 1
    cnt = np.bincount(leaf, minlength=nl)
    mean = np.column_stack([np.bincount(leaf, x[:, i], nl) / cnt for i in range(2)])
    d = np.sum((x - mean[leaf]) ** 2, axis=1)
    order = np.lexsort((d, leaf))
    first = order[np.r_[0, np.flatnonzero(np.diff(leaf[order])) + 1]]
    return first, size[first]


def _boundary_spacing(uv, F, bnd, fine_size, is_b):
    """The leaf size of an interior neighbour of every boundary vertex (its largest; the
    mesh's spacing there where none has one)."""
    E = np.r_[F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]
    E = E[is_b[E[:, 0]] & ~is_b[E[:, 1]]]
    s = np.zeros(len(uv))
    np.maximum.at(s, E[:, 0], fine_size[E[:, 1]])
    out = s[bnd]
    if np.any(out == 0):
        out[out == 0] = np.max(out) if np.any(out > 0) else 2 * np.pi / len(bnd)
    return out


def _walk_boundary(ub, spacing):
    """Indices into the boundary ``ub`` (b,2) kept: one wherever the angle since the last
    kept vertex reaches ``spacing`` (and never closing on the first too tightly)."""
    ang = np.unwrap(np.arctan2(ub[:, 1], ub[:, 0]))
    kept = [0]
    last = ang[0]
    for i in range(1, len(ub)):
        if ang[i] - last >= spacing[i] and ang[0] + 2 * np.pi - ang[i] >= 0.5 * spacing[i]:
            kept.append(i)
            last = ang[i]
    if len(kept) < 8:
        kept = np.linspace(0, len(ub), 9)[:-1].astype(np.int64).tolist()
    return np.array(kept, dtype=np.int64)


def lift_coefficient(coarse, mu_c, F, face, bary):
    """The coarse coefficient ``mu_c`` (m_c,) complex128 carried to the fine faces ``F``
    (m,3): its area-weighted averages at the coarse vertices, interpolated linearly at the
    fine vertices (which lie in the coarse faces ``face`` (n,) at ``bary`` (n,3)), then
    averaged over each fine face's corners; (m,) complex128, continuous across the coarse
    edges and inside the disk where ``mu_c`` is."""
    area = np.abs(signed_areas(coarse.uv, coarse.F))
    nc = len(coarse.uv)
    wsum = np.bincount(coarse.F.ravel(), np.repeat(area, 3), minlength=nc)
    vr = np.bincount(coarse.F.ravel(), np.repeat(area * mu_c.real, 3), minlength=nc)
    vi = np.bincount(coarse.F.ravel(), np.repeat(area * mu_c.imag, 3), minlength=nc)
    mu_v = (vr + 1j * vi) / np.maximum(wsum, 1e-300)
    at_fine = np.einsum("ij,ij->i", bary, mu_v[coarse.F[face]])
    return at_fine[F].mean(axis=1)


def fine_solve(uv, F, L, bnd, bc, coarse, lm):
    """The fine map with the coarse map ``lm``'s coefficient lifted (:func:`lift_coefficient`),
    the landmarks ``L`` exactly at ``bc`` and the boundary sliding on the circle from
    where the coarse map puts it. The solves are Jacobi-preconditioned conjugate gradients
    from the coarse map (:class:`SmoothingSolver`); if that map folds, factored solves.
    Returns ``(w (n,2), fold-free)``."""
    face, bary, _ = coarse.located if coarse.located is not None else PointLocator(coarse.uv, coarse.F).locate(uv)
    w0 = np.einsum("ij,ijk->ik", bary, lm.w[coarse.F[face]])
    w0[bnd] /= np.linalg.norm(w0[bnd], axis=1, keepdims=True)
    mu = lift_coefficient(coarse, lm.mu, F, face, bary)
    lbs = SmoothingSolver(uv, F, rtol=CG_RTOL)
    if len(F) > TWO_LEVEL_ABOVE:
        lbs.interpolation = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(len(uv)), 3), coarse.F[face].ravel())),
                                          shape=(len(uv), len(coarse.uv)))
    b_, bc_, ties = L.constraints(np.asarray(bc, dtype=np.float64))
    for exact in (False, True):
        lbs.exact = exact
        w = w0
        for i in range(FINE_SLIDES + SLIDE_ROUNDS):
            w, _ = lbs.slide_step(mu, b_, bc_, w, bnd, ties=ties)
            if i + 1 >= FINE_SLIDES and fold_free(L.pin(w, bc), F, bnd):
                return w, True
    return w, False


class SmoothingSolver(LinearBeltramiSolver):
    """A :class:`~solver.linear_beltrami_solver.LinearBeltramiSolver` whose solves are
    conjugate gradients started from the guess (the coarse map) and preconditioned by the
    diagonal (docs/math.md section 3): from there the error is mostly of the coarse mesh's
    wavelength, which such steps remove, the more slowly the finer the mesh. With an
    ``interpolation`` (n, n_c) (each fine vertex's barycentric weights in the coarse face
    holding it), a correction on the coarse mesh is added (two-level additive Schwarz):
    ``z = D^-1 r + P A_c^-1 P^T r``, ``P`` the coarse maps as the fine reduced unknowns
    and ``A_c = P^T M P`` factored (a coarse-sized system), made only when the guess does
    not already meet the residual. No fine system is factored. Relative residual
    ``FINE_RTOL``; after ``FINE_CG_STEPS`` steps, or with ``exact`` set, the solve is the
    factored one."""

    exact = False
    interpolation = None

    def _settled(self, Q, Pm, c, pulled, rhs, guess):
        # rhs - M x0 = Pm^T (pulled - Q (Pm x0 + c)): the residual of the guess without M
        if self.exact or guess is None:
            return None
        x0 = restrict(Pm, np.r_[guess[:, 0], guess[:, 1]] - c)  # the guess in the reduced unknowns
        if np.linalg.norm(Pm.T @ (pulled - Q @ (Pm @ x0 + c))) <= FINE_RTOL * np.linalg.norm(rhs):
            return x0  # (what pcg would return, without forming M or its preconditioner)
        return None

    def _solve_system(self, M, rhs, key, guess, Pm, c, xy):
        if self.exact or guess is None:
            return super()._solve_system(M, rhs, key, guess, Pm, c, xy)
        x0 = restrict(Pm, np.r_[guess[:, 0], guess[:, 1]] - c)
        x, its = pcg(M, rhs, self._preconditioner(M, Pm), x0, FINE_RTOL, FINE_CG_STEPS)
        self.cg_iterations += its
        if its >= FINE_CG_STEPS:
            return super()._solve_system(M, rhs, key, guess, Pm, c, xy)
        return x

    def _preconditioner(self, M, Pm):
        """``r -> z``, the class's preconditioner of the reduced system ``M``."""
        dinv = 1.0 / M.diagonal()
        if self.interpolation is None:
            return lambda r: dinv * r
        # the coarse maps as reduced unknowns: interpolated to [u; v], then their
        # least-squares coordinates in the range of Pm (as restrict does)
        I = self.interpolation
        P = (sp.diags(1.0 / np.asarray(Pm.multiply(Pm).sum(axis=0)).ravel()) @ (Pm.T @ twice(I))).tocsc()
        P = P[:, np.flatnonzero(np.diff(P.indptr))].tocsr()  # the coarse unknowns that reach a fine one
        try:
            coarse = SPDFactor((P.T @ (M @ P)).tocsc(), what="coarse correction")
        except SolveError:
            return lambda r: dinv * r
        PT = P.T.tocsr()
        return lambda r: dinv * r + P @ coarse.solve(PT @ r)
