"""Surface folds of a registration, and the last stage that removes them (docs/math.md
section 10).

The morph lays every source triangle straight between the images of its corners, which lie
on the target surface. Where the target creases sharply (eyelids, lips, nostrils), a
triangle whose corners land on both sides of the crease is a chord across it and can face
away from the surface there: a *surface fold*, a visible defect of the shape key that the
Beltrami coefficient, measured on the triangle laid flat, cannot show.
:func:`surface_folds` finds them; :func:`relax_folds` moves the few free vertices of the
folded triangles along the target surface (in the target's disk, so every vertex stays on
the surface and the disk map stays one-to-one) until none is left, keeping the landmarks
where they are; a boundary vertex moves along the circle, so its image slides along the
target's boundary (a boundary triangle whose straight image cuts across a reflex corner
of the target's boundary folds, and only its boundary corners can undo that). A folded
triangle with all three corners on the boundary (an ear of the computation disk's cut)
is undone only by moving them together: its run of boundary vertices slides along the
circle as one, its boundary neighbours following less and less, until its image spans a
convex corner of the target's boundary instead (docs/math.md section 12). Every
registration method ends with it.
"""

from typing import NamedTuple

import numpy as np

from .boundary_loop import boundary_loop
from .tolerances import INSIDE
from .beltrami_coefficient import affine_coefficients, beltrami_coefficient, signed_areas, triangle_coordinates
from .vertex_faces import faces_at, vertex_faces

#: Rounds of moves over the vertices of the folded faces (each round visits each once).
RELAX_ROUNDS = 12
#: Passes of rounds: (rings of neighbours around the folded faces' corners also moved,
#: whether a move may raise the map's largest |mu|). The last pass trades distortion for
#: the folds that are left.
PASSES = ((0, True), (1, True), (2, False))
#: Rounds of distortion-lowering moves where the unfolding raised |mu| above the map's largest.
SMOOTH_ROUNDS = 6
#: A moved vertex keeps every disk triangle around it at least this share of the area it had.
MIN_AREA_SHARE = 0.05
#: Steps towards (positive) and away from (negative) each neighbour tried for a vertex, as
#: shares of the distance to that neighbour in the disk.
STEPS = (0.1, 0.25, 0.4, 0.55, -0.15, -0.3)
#: Steps of a boundary vertex along the circle towards each of its two boundary neighbours,
#: as shares of the angle to it (farther than inside: a boundary triangle across a reflex
#: corner of the target's boundary may have to reach past the next corner).
BOUNDARY_STEPS = (0.1, 0.25, 0.4, 0.55, 0.7, 0.85)
#: A folded face with every corner on the boundary (an ear, or a face bridging two points of
#: the circle) across a reflex corner of the target's boundary cannot be undone one corner
#: at a time: its run of boundary vertices slides along the circle together, with this many
#: boundary vertices on each side following it less and less (tried in turn).
CHAIN_REACH = (1, 3, 6)
#: Longest run of boundary vertices such a face's corners may span.
CHAIN_SPAN = 6
#: The target vertices nearest to a vertex's image are tried too (where a crease runs).
NEAR_TARGET_VERTICES = 24
#: Candidates at a target vertex stop this share of the way short of it.
VERTEX_SHORT = 1e-3
#: Candidate faces the point locator tries for a point its grid leaves (hole fans).
NEAR_FACES = 96
#: Rings of target faces around a vertex's faces tried for its candidates before the locator.
NEAR_RINGS = 1


def _turn(a):
    """Angles (radians) wrapped into (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=np.float64), 2 * np.pi)


def face_normals(V, F):
    """(m,3) unnormalised normals of the triangles ``V[F]``."""
    V = np.asarray(V, dtype=np.float64)
    return _face_cross(V, F)


def _face_cross(V, F):
    """(m,3) ``(V[b] - V[a]) x (V[c] - V[a])`` for the faces ``F`` (m,3) = (a, b, c): the
    numbers of :func:`_edge_cross` on ``V[F[:, j]]``, gathered one coordinate at a time
    (1-D takes: a fifth of the time of the row gathers on 1.2M faces)."""
    cols = [V[:, k] for k in range(3)] if len(F) < len(V) // 4 else \
        [np.ascontiguousarray(V[:, k]) for k in range(3)]
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    A = [x.take(a) for x in cols]
    e1 = [x.take(b) - y for x, y in zip(cols, A)]
    e2 = [x.take(c) - y for x, y in zip(cols, A)]
    return np.stack([e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                     e1[0] * e2[1] - e1[1] * e2[0]], axis=-1)


def _edge_cross(A, B, C):
    """(..., 3) ``(B - A) x (C - A)`` for arrays of points (..., 3): ``np.cross`` written
    out per component (the same numbers, about twice as fast on these shapes)."""
    e1, e2 = B - A, C - A
    x1, y1, z1 = e1[..., 0], e1[..., 1], e1[..., 2]
    x2, y2, z2 = e2[..., 0], e2[..., 1], e2[..., 2]
    return np.stack([y1 * z2 - z1 * y2, z1 * x2 - x1 * z2, x1 * y2 - y1 * x2], axis=-1)


def _columns(n_t):
    """(3, m) contiguous coordinates of the normals ``n_t`` (m,3), for :func:`_cosines`."""
    return np.ascontiguousarray(np.asarray(n_t, dtype=np.float64).T)


def surface_folds(F_s, V_t, F_t, positions, disk_map, face, locator, n_t=None):
    """Source faces whose morphed triangle faces away from the target surface: (m_s,) bool.

    A morphed triangle (straight between its corners' images) is compared with the target
    surface where it lands: where the normals of the target faces its three corners land in
    all agree with its own (positive dot products), it is not folded; otherwise it is judged
    against the target face that contains the image of its centroid. (Interpolated vertex
    normals, or the corners' faces alone, would flag the identity map itself where the
    target creases sharply, e.g. at the eyelids.) Every triangle is judged, a degenerate
    one too (collapsed, e.g. onto the target's boundary: its normal is rounding noise), and
    a corner on a target edge or vertex in the one face ``face`` gives; the benchmarks'
    count (``benchmarks/pairs.py``, ``flipped_triangles``) leaves the first out and tries
    every face at the second.

    Parameters
    ----------
    F_s : (m_s,3) int64
        Source faces (or a subset of them).
    V_t : (n_t,3) float64, F_t : (m_t,3) int64
        The target.
    positions : (n_s,3) float64
        The morph.
    disk_map : (n_s,2) float64
        Where each source vertex lands in the target's disk.
    face : (n_s,) int64
        The target face each source vertex lands in.
    locator : PointLocator
        Of the target's disk map.
    n_t : (m_t,3) float64, optional
        ``face_normals(V_t, F_t)``, for a caller that asks many times about one target.

    Returns
    -------
    (m_s,) bool
    """
    if n_t is None:
        n_t = face_normals(V_t, F_t)
    return _cosines(F_s, _columns(n_t), positions, disk_map, face, locator) < 0


def _cosines(F_s, n_tc, positions, disk_map, face, locator):
    """Per source face, the cosine between its morphed normal and the target's: 1 (well
    within) where all three corners' target faces agree with it, else the cosine with the
    target face under the image of its centroid (negative: folded). ``n_tc`` (3, m_t): the
    target's face normals by coordinate (:func:`_columns`)."""
    n_s = _face_cross(positions, F_s)
    corner_faces = face[F_s]
    s0, s1, s2 = n_s[:, 0], n_s[:, 1], n_s[:, 2]
    disagree = np.zeros(len(F_s), dtype=bool)
    for j in range(3):
        c = corner_faces[:, j]
        disagree |= n_tc[0].take(c) * s0 + n_tc[1].take(c) * s1 + n_tc[2].take(c) * s2 < 0
    cos = np.ones(len(F_s))
    unsure = np.flatnonzero(disagree)
    if len(unsure):
        # the centroid of where the corners land in the target's disk (a boundary vertex's
        # point on the circle snapped onto the polygon, as its image is)
        cf, cb, _ = locator.locate(disk_map[F_s[unsure]].reshape(-1, 2), hint=corner_faces[unsure].reshape(-1, 1))
        landed = np.einsum("ij,ijk->ik", cb, locator.uv[locator.F[cf]]).reshape(-1, 3, 2)
        tf, _, _ = locator.locate(landed.mean(axis=1), hint=corner_faces[unsure])
        a, b = n_tc[:, tf].T, n_s[unsure]
        norm = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
        cos[unsure] = np.einsum("ij,ij->i", a, b) / np.where(norm > 0, norm, 1.0)
    return cos


class Relaxed(NamedTuple):
    """What :func:`relax_folds` gives back."""

    disk_map: np.ndarray  # (n_s,2)
    face: np.ndarray  # (n_s,)
    bary: np.ndarray  # (n_s,3)
    positions: np.ndarray  # (n_s,3)
    folded: np.ndarray  # (m_s,) bool
    folds_before: int
    moved: np.ndarray  # (n_s,) bool: the vertices moved
    dist: np.ndarray  # (n_s,) distance each vertex was snapped onto the target's disk polygon
    mu: np.ndarray  # (m_s,) complex: the Beltrami coefficient of the morph (``positions``)


def relax_folds(V_s, F_s, V_t, F_t, uv_t, disk_map, face, bary, dist, fixed, locator):
    """Move the free corners of folded faces along the target surface until none folds.

    Each round visits the free corners of the folded faces; for each it tries points of the
    target's disk around its image (steps towards and away from each neighbour, and the
    target vertices within reach) that keep every source triangle around it positively
    oriented in the disk, with at least ``MIN_AREA_SHARE`` of its area, and takes the one
    that folds the fewest faces around it, then the one with the least angle distortion
    ``max |mu|`` there (ties keep the vertex where it is). A boundary vertex is tried only
    on the circle, strictly between its two neighbours along the boundary (steps towards
    each, and the angles of the target's boundary vertices between them); its image is its
    snap onto the target's boundary, as in the correspondence. A folded face with every
    corner on the boundary is first tried as a whole (:meth:`_Context.improve_chain`: its
    run of boundary vertices slid along the circle together). The correspondence stays one
    to one (every triangle positive in the disk, the boundary once around the circle in
    order) and on the surface; fixed vertices (landmarks, the corners of a face holding a
    landmark) never move.

    Parameters
    ----------
    V_s : (n_s,3) float64, F_s : (m_s,3) int64
        The source.
    V_t : (n_t,3) float64, F_t : (m_t,3) int64
        The target.
    uv_t : (n_t,2) float64
        The target's disk map.
    disk_map : (n_s,2) float64
        Where each source vertex lands in the target's disk.
    face : (n_s,) int64, bary : (n_s,3) float64, dist : (n_s,) float64
        Its target face, barycentric coordinates there and snap distance (``locator.locate``).
    fixed : (n_s,) bool
        Vertices that must not move.
    locator : PointLocator
        Of ``uv_t``, ``F_t``.

    Returns
    -------
    Relaxed
    """
    n_t = face_normals(V_t, F_t)
    n_tc = _columns(n_t)
    W = np.array(disk_map, dtype=np.float64)
    face, bary, dist = np.array(face), np.array(bary), np.array(dist, dtype=np.float64)
    P = np.einsum("ij,ijk->ik", bary, V_t[F_t[face]])
    folded = _cosines(F_s, n_tc, P, W, face, locator) < 0
    before = int(np.count_nonzero(folded))
    if not before:
        return Relaxed(W, face, bary, P, folded, 0, np.zeros(len(V_s), dtype=bool), dist,
                       beltrami_coefficient(V_s, F_s, P))
    ctx = _Context(V_s, F_s, V_t, F_t, uv_t, n_t, locator, W, face, bary, P, dist)
    moved = np.zeros(len(V_s), dtype=bool)
    for grow, capped in PASSES:
        for _ in range(RELAX_ROUNDS):
            todo = np.zeros(len(V_s), dtype=bool)
            todo[F_s[np.flatnonzero(folded)]] = True
            for _ in range(grow):
                todo[F_s[ctx.faces_of(np.flatnonzero(todo))]] = True
            changed = np.zeros(len(V_s), dtype=bool)
            _slide_chains(ctx, folded, fixed, changed, capped)  # marks the vertices it moves
            for v in np.flatnonzero(todo & ~fixed).tolist():
                changed[v] |= ctx.visit(v, capped)
            moved |= changed
            near = ctx.faces_of(np.flatnonzero(changed))  # only these faces can change
            folded[near] = _cosines(F_s[near], n_tc, ctx.P, ctx.W, ctx.face, locator) < 0
            if not folded.any() or not changed.any():
                break
        if not folded.any():
            break
    ctx.update_mu(np.flatnonzero(moved))
    near = ctx.faces_of(np.flatnonzero(_smooth(ctx, moved, fixed)))  # the faces smoothing changed
    folded[near] = _cosines(F_s[near], n_tc, ctx.P, ctx.W, ctx.face, locator) < 0
    return Relaxed(ctx.W, ctx.face, ctx.bary, ctx.P, folded, before, moved, ctx.dist, ctx.mu)


def _slide_chains(ctx, folded, fixed, moved, capped):
    """:meth:`_Context.improve_chain` for every folded face with all three corners on the
    boundary; True when one moved (``moved`` marks its vertices)."""
    changed = False
    for f in np.flatnonzero(folded & ctx.all_on_boundary).tolist():
        vs = ctx.improve_chain(f, fixed, capped)
        if len(vs):
            moved[vs] = True
            changed = True
    return changed


def _smooth(ctx, moved, fixed):
    """Rounds of moves that only lower the largest ``|mu|`` around a vertex (never folding
    a face there), over the moved vertices of the faces the unfolding left above the map's
    own largest ``|mu|`` (the last pass may force a few triangles so far). Returns (n_s,)
    bool: the vertices it moved (``ctx.mu`` kept up to date)."""
    smoothed = np.zeros(len(moved), dtype=bool)
    for _ in range(SMOOTH_ROUNDS):
        todo = np.zeros(len(moved), dtype=bool)
        todo[ctx.F_s[np.flatnonzero(np.abs(ctx.mu) > ctx.mu_cap)]] = True
        todo &= moved & ~fixed
        changed = np.zeros(len(moved), dtype=bool)
        for v in np.flatnonzero(todo).tolist():
            changed[v] = ctx.visit(v, capped=False)
        if not changed.any():
            break
        smoothed |= changed
        ctx.update_mu(np.flatnonzero(changed))  # the faces whose |mu| changed
    return smoothed


def _laid_flat(T):
    """(q,3) complex: the triangles ``T`` (q,3,3) laid flat as :func:`triangle_coordinates`
    lays them (the same numbers, without its general checks and ``np.cross``)."""
    e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    l1 = np.sqrt(e1[:, 0] * e1[:, 0] + e1[:, 1] * e1[:, 1] + e1[:, 2] * e1[:, 2])
    n = _edge_cross(T[:, 0], T[:, 1], T[:, 2])
    d = np.where(l1 > 0, l1, 1.0)
    Z = np.zeros((len(T), 3), dtype=np.complex128)
    Z[:, 1] = l1
    Z[:, 2] = np.einsum("ij,ij->i", e1, e2) / d + 1j * (np.sqrt(np.einsum("ij,ij->i", n, n)) / d)
    return Z


def _slots(Fr, vs):
    """(k,3) int64: which of the vertices ``vs`` (h,) each corner of the faces ``Fr`` (k,3)
    is, -1 for none (without an array over every vertex: a visit is local)."""
    eq = Fr[..., None] == vs
    return np.where(eq.any(axis=2), eq.argmax(axis=2), -1)


class _Context:
    """The state :func:`relax_folds` moves vertices in, with the source's vertex-face rings."""

    def __init__(self, V_s, F_s, V_t, F_t, uv_t, n_t, locator, W, face, bary, P, dist):
        self.V_s, self.F_s, self.V_t, self.F_t, self.uv_t = V_s, F_s, V_t, F_t, uv_t
        self.n_t, self.locator = n_t, locator
        self.W, self.face, self.bary, self.P, self.dist = W, face, bary, P, dist
        self.S = np.einsum("ij,ijk->ik", bary, uv_t[F_t[face]])  # where W lands (snapped onto the polygon)
        self._ring_faces, self._ring_start = vertex_faces(F_s, len(V_s))
        self.area0 = signed_areas(W, F_s)
        self.mu = beltrami_coefficient(V_s, F_s, P)  # kept up to date by update_mu
        self.mu_cap = float(np.abs(self.mu).max())
        self._Z = np.empty((len(F_s), 3), dtype=np.complex128)  # _flat's, filled as visited
        self._has_flat = np.zeros(len(F_s), dtype=bool)
        T = uv_t[F_t]
        e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
        det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(det != 0, 1.0 / det, 0.0)
        self._affine = np.stack([T[:, 0, 0], T[:, 0, 1], e2[:, 1] * inv, -e2[:, 0] * inv,
                                 -e1[:, 1] * inv, e1[:, 0] * inv], axis=1)
        # the target's vertex-face rings, for the faces around a few candidate points' faces
        self._t_ring_faces, self._t_ring_start = vertex_faces(F_t, len(uv_t))
        self._tree = None
        self._clock, self._idle = 0, {}  # visits so far; vertex -> (capped, visit) where it stayed
        self._moved_at = np.full(len(V_s), -1, dtype=np.int64)  # the visit that last moved it
        # radius of the disk inside the target's boundary polygon (its vertices on the circle)
        loop = boundary_loop(F_t)
        ang = np.angle(uv_t[loop, 0] + 1j * uv_t[loop, 1])
        step = np.abs(np.angle(np.exp(1j * (np.roll(ang, -1) - ang))))
        self.r_in = float(np.cos(step.max() / 2) * np.linalg.norm(uv_t[loop], axis=1).min())
        self.t_angles = np.sort(ang)
        # the source's boundary: each vertex's neighbours along it (-1: not on it)
        loop_s = boundary_loop(F_s)
        self.prev = np.full(len(V_s), -1, dtype=np.int64)
        self.next = np.full(len(V_s), -1, dtype=np.int64)
        self.prev[loop_s], self.next[loop_s] = np.roll(loop_s, 1), np.roll(loop_s, -1)
        self.loop_s = loop_s
        self.loop_pos = np.full(len(V_s), -1, dtype=np.int64)
        self.loop_pos[loop_s] = np.arange(len(loop_s))
        self.all_on_boundary = np.all(self.loop_pos[F_s] >= 0, axis=1)

    def locate(self, Q, near):
        """:meth:`PointLocator.locate` for a few points near the target faces ``near``: tried
        first in those, then by the locator, with enough k-d candidates for the faces of a
        long hole fan (which its grid leaves to slower searches)."""
        face = np.full(len(Q), -1, dtype=np.int64)
        bary = np.zeros((len(Q), 3))
        near = np.unique(near)
        self._try(Q, np.arange(len(Q)), near, face, bary)
        dist = np.zeros(len(Q))
        rest = np.flatnonzero(face < 0)
        seen = near
        for _ in range(NEAR_RINGS):  # the target faces around those (the candidates stay close)
            if not len(rest):
                break
            around = self._faces_around(seen)
            self._try(Q, rest, np.setdiff1d(around, seen, assume_unique=True), face, bary)
            rest, seen = rest[face[rest] < 0], around
        if len(rest):
            face[rest], bary[rest], dist[rest] = self.locator.locate(Q[rest], k=NEAR_FACES)
        bary = np.clip(bary, 0.0, None)
        return face, bary / bary.sum(axis=1, keepdims=True), dist

    def _flat(self, faces):
        """(k,3) complex: the source faces ``faces`` laid flat (:func:`triangle_coordinates`),
        each computed once, when first asked for."""
        miss = faces[~self._has_flat[faces]]
        if len(miss):
            self._Z[miss] = triangle_coordinates(self.V_s, self.F_s[miss])
            self._has_flat[miss] = True
        return self._Z[faces]

    def faces_of(self, vs):
        """(h,) sorted source faces with a corner among the vertices ``vs`` (k,)."""
        return np.unique(faces_at(self._ring_faces, self._ring_start, vs))

    def update_mu(self, vs):
        """Recompute ``mu`` on the faces around the vertices ``vs`` (moved)."""
        near = self.faces_of(vs)
        self.mu[near] = beltrami_coefficient(self.V_s, self.F_s[near], self.P)

    def _faces_around(self, faces):
        """(h,) sorted target faces sharing a vertex with the target faces ``faces``."""
        vs = np.unique(self.F_t[faces])
        return np.unique(faces_at(self._t_ring_faces, self._t_ring_start, vs))

    def _try(self, Q, ids, cand, face, bary):
        """Place points ``Q[ids]`` in the candidate faces ``cand`` (h,) where one holds them
        (the first that does)."""
        if not len(ids) or not len(cand):
            return
        M = self._affine[cand].T[:, None, :]  # (6,1,h): corner 0 and the inverse edge matrix
        q = Q[ids]
        dx, dy = q[:, 0, None] - M[0], q[:, 1, None] - M[1]  # (p,h)
        b1 = M[2] * dx + M[3] * dy
        b2 = M[4] * dx + M[5] * dy
        b0 = 1 - b1 - b2
        inside = (b0 >= -INSIDE) & (b1 >= -INSIDE) & (b2 >= -INSIDE)
        rows = np.flatnonzero(inside.any(axis=1))
        col = inside[rows].argmax(axis=1)  # the first of several faces wins
        face[ids[rows]] = cand[col]
        bary[ids[rows]] = np.stack([b0[rows, col], b1[rows, col], b2[rows, col]], axis=1)

    def visit(self, v, capped):
        """:meth:`improve`, skipped where it would do what it did last time: when ``v``
        stayed put at its last visit (with the same ``capped``) and no vertex of its ring
        has moved since (a visit reads only ``v``'s ring; the result is the same)."""
        last = self._idle.get(v)
        if last is not None and last[0] == capped and self._moved_at[self.F_s[self.ring(v)]].max() < last[1]:
            return False
        self._clock += 1
        if self.improve(v, capped):
            self._moved_at[v] = self._clock
            self._idle.pop(v, None)
            return True
        self._idle[v] = (capped, self._clock)
        return False

    def ring(self, v):
        return self._ring_faces[self._ring_start[v]:self._ring_start[v + 1]]

    def candidates(self, v, faces):
        nbrs = np.unique(self.F_s[faces])
        nbrs = nbrs[nbrs != v]
        w = self.W[v]
        d = self.W[nbrs] - w
        steps = np.asarray(STEPS)
        C = [w + steps[:, None, None] * d[None]]
        reach = float(np.linalg.norm(d, axis=1).max())
        if self._tree is None:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(self.uv_t)
        dist, near = self._tree.query(w, k=NEAR_TARGET_VERTICES, distance_upper_bound=0.6 * reach)
        # a hair short of each (exactly at a target vertex, the face it lands in, and with it
        # the judgement of the triangles around, would be a tie between the vertex's faces)
        at = self.uv_t[near[np.isfinite(dist)]]
        C.append((at + VERTEX_SHORT * (w - at))[None])
        return np.concatenate([c.reshape(-1, 2) for c in C])

    def boundary_candidates(self, v):
        """(c,2) points on the circle through ``W[v]`` strictly between the boundary
        neighbours of boundary vertex ``v``: steps towards each, and the angles of the
        target's boundary vertices between them (where the target's boundary turns)."""
        w = self.W[v]
        r, a = float(np.hypot(w[0], w[1])), float(np.arctan2(w[1], w[0]))
        lo = _turn(np.arctan2(self.W[self.prev[v], 1], self.W[self.prev[v], 0]) - a)  # < 0
        hi = _turn(np.arctan2(self.W[self.next[v], 1], self.W[self.next[v], 0]) - a)  # > 0
        steps = np.asarray(BOUNDARY_STEPS)
        d = _turn(self.t_angles - a)
        d = d[(d > 0.9 * lo) & (d < 0.9 * hi) & (d != 0)]
        t = a + np.concatenate([steps * lo, steps * hi, (1 - VERTEX_SHORT) * d])
        return r * np.stack([np.cos(t), np.sin(t)], axis=1)

    def improve(self, v, capped=True):
        """Move vertex ``v`` to its best candidate; True when it moved."""
        faces = self.ring(v)
        on_boundary = self.next[v] >= 0
        if on_boundary:
            C = self.boundary_candidates(v)
        else:  # inside the disk polygon for sure (no boundary snapping)
            C = self.candidates(v, faces)
            C = C[np.einsum("ij,ij->i", C, C) < self.r_in ** 2]
        C = C[self._keeps_orientation(v, faces, C)]  # one-to-one
        if not len(C):
            return False
        Fr = self.F_s[faces]
        cf, cb, dist = self.locate(C, self.face[Fr].ravel())
        keep = np.ones(len(C), dtype=bool) if on_boundary else dist == 0
        C = np.vstack([self.W[v][None], C[keep]])
        cf = np.r_[self.face[v], cf[keep]]
        cb = np.vstack([self.bary[v][None], cb[keep]])
        cd = np.r_[self.dist[v], dist[keep]]
        folds, mu = self._scores(np.array([v]), faces, cf[:, None], cb[:, None])
        # never above the map's own largest distortion (or the ring's, if above it already)
        if capped:
            folds = np.where(mu <= max(self.mu_cap, mu[0]), folds, len(Fr) + 1)
        # fewest folds, then least distortion; the current position (row 0) wins ties
        best = int(np.lexsort((np.arange(len(C)), np.round(mu, 6), folds))[0])
        if best == 0:
            return False
        self.W[v], self.face[v], self.bary[v], self.dist[v] = C[best], cf[best], cb[best], cd[best]
        self.P[v] = cb[best] @ self.V_t[self.F_t[cf[best]]]
        self.S[v] = cb[best] @ self.uv_t[self.F_t[cf[best]]]
        return True

    def _scores(self, vs, faces, cf, cb):
        """Folded faces of the ring ``faces`` (k,) and their ``max |mu|`` with the vertices
        ``vs`` (h,) at each of c candidate places (target faces ``cf`` (c,h), barycentric
        coordinates ``cb`` (c,h,3)): two (c,) arrays."""
        Fr, Z = self.F_s[faces], self._flat(faces)
        c, k = cf.shape[0], len(Fr)
        s_of = _slots(Fr, vs)  # (k,3): which of vs each corner is (-1: none)
        at_v = (s_of >= 0)[None, :, :, None]  # (1,k,3,1)
        pick = np.maximum(s_of, 0)
        Pc = np.einsum("chj,chjk->chk", cb, self.V_t[self.F_t[cf]])  # (c,h,3)
        P = np.where(at_v, Pc[:, pick], self.P[Fr][None])  # (c,k,3,3)
        Sc = np.einsum("chj,chjk->chk", cb, self.uv_t[self.F_t[cf]])  # where they land in the disk
        Wc = np.where(at_v, Sc[:, pick], self.S[Fr][None])  # (c,k,3,2)
        faces = np.where(at_v[..., 0], cf[:, pick], self.face[Fr][None])  # (c,k,3)
        n_s = _edge_cross(P[:, :, 0], P[:, :, 1], P[:, :, 2])  # (c,k,3)
        dots = np.einsum("cktj,ckj->ckt", self.n_t[faces], n_s)
        folded = np.zeros((c, k), dtype=bool)
        unsure = np.any(dots < 0, axis=2)
        if unsure.any():
            ci, ki = np.nonzero(unsure)
            # the centroid of where the corners land (inside the convex disk polygon)
            tf, _, _ = self.locate(Wc[ci, ki].mean(axis=1), faces[ci, ki].ravel())
            folded[ci, ki] = np.einsum("ij,ij->i", self.n_t[tf], n_s[ci, ki]) < 0
        Wz = _laid_flat(P.reshape(-1, 3, 3))
        a, b = affine_coefficients(np.tile(Z, (c, 1)), Wz)
        with np.errstate(divide="ignore", invalid="ignore"):
            mu = np.abs(b / a)
        mu = np.where(np.isfinite(mu), mu, 1.0).reshape(c, k)
        return folded.sum(axis=1), mu.max(axis=1)

    def improve_chain(self, f, fixed, capped=True):
        """Slide the run of boundary vertices holding the corners of face ``f`` (all on the
        boundary) along the circle together, so that their images leave the reflex corner
        of the target's boundary they straddle: the run moves by one angle, the
        ``CHAIN_REACH`` boundary vertices on each side by less and less, each keeping its
        order on the circle. The angles tried put a corner of ``f`` a hair to either side
        of a target boundary vertex; the one kept folds the fewest faces around the moved
        vertices (fewer than now), then slides the least, within the largest ``|mu|`` as in
        :meth:`improve`. Returns the vertices moved ((h,) int64, empty if none)."""
        run = self._run(f)
        if run is None:
            return np.zeros(0, dtype=np.int64)
        for reach in CHAIN_REACH:
            vs, theta, w, lo, hi = self._chain(run, reach)
            if vs is None or fixed[vs[w > 0]].any():
                continue
            done = self._slide(vs[w > 0], theta[w > 0], w[w > 0], lo, hi, self.F_s[f], capped)
            if len(done):
                return done
        return np.zeros(0, dtype=np.int64)

    def _run(self, f):
        """(start, length) of the shortest run along the boundary loop holding the corners
        of face ``f``, or None when it is longer than ``CHAIN_SPAN``."""
        L = len(self.loop_s)
        p = np.sort(self.loop_pos[self.F_s[f]])
        gaps = np.diff(np.r_[p, p[0] + L])
        g = int(np.argmax(gaps))
        start, length = int(p[(g + 1) % 3]), L - int(gaps[g]) + 1
        return None if length > CHAIN_SPAN else (start, length)

    def _chain(self, run, reach):
        """The boundary vertices of ``run`` and ``reach`` more on each side: (h,) ids, their
        angles unwrapped upwards (h,), weights (1 on the run, falling to 0 past it), and the
        unwrapped angles of the two fixed vertices just outside, ``lo`` and ``hi``."""
        L = len(self.loop_s)
        start, length = run
        h = length + 2 * reach
        if h + 2 > L:
            return None, None, None, None, None
        ids = self.loop_s[(start - reach - 1 + np.arange(h + 2)) % L]
        a = np.arctan2(self.W[ids, 1], self.W[ids, 0])
        a = a[0] + np.r_[0.0, np.cumsum(np.mod(np.diff(a), 2 * np.pi))]
        d = np.r_[np.arange(reach, 0, -1), np.zeros(length), np.arange(1, reach + 1)]
        w = 1.0 - d / (reach + 1)
        return ids[1:-1], a[1:-1], w, float(a[0]), float(a[-1])

    def _slide(self, vs, theta, w, lo, hi, corners, capped):
        """Try the slides of :meth:`improve_chain` for vertices ``vs`` at angles ``theta``
        with weights ``w`` between the fixed angles ``lo`` < ``hi``; apply the best."""
        core = theta[np.isin(vs, corners)]
        t = self.t_angles
        t = np.concatenate([t - 2 * np.pi, t, t + 2 * np.pi])
        t = t[(t > lo) & (t < hi)]
        eps = VERTEX_SHORT * (hi - lo)
        delta = (t[None, :] - core[:, None]).ravel()
        delta = np.concatenate([delta - eps, delta + eps])
        A = theta[None, :] + delta[:, None] * w[None, :]  # (c,h)
        ok = np.all(np.diff(A, axis=1) > 0, axis=1) & (A[:, 0] > lo) & (A[:, -1] < hi)
        r = np.hypot(self.W[vs, 0], self.W[vs, 1])
        C = r[None, :, None] * np.stack([np.cos(A[ok]), np.sin(A[ok])], axis=2)  # (c,h,2)
        faces = np.unique(np.concatenate([self.ring(v) for v in vs]))
        oriented = self._oriented(vs, faces, C)
        C, motion = C[oriented], np.r_[0.0, np.abs(delta[ok][oriented])]
        if not len(C):
            return np.zeros(0, dtype=np.int64)
        Fr = self.F_s[faces]
        c, h = C.shape[:2]
        cf, cb, cd = self.locate(C.reshape(-1, 2), self.face[Fr].ravel())
        C = np.concatenate([self.W[vs][None], C])
        cf = np.vstack([self.face[vs][None], cf.reshape(c, h)])
        cb = np.concatenate([self.bary[vs][None], cb.reshape(c, h, 3)])
        cd = np.vstack([self.dist[vs][None], cd.reshape(c, h)])
        folds, mu = self._scores(vs, faces, cf, cb)
        if capped:
            folds = np.where(mu <= max(self.mu_cap, mu[0]), folds, len(Fr) + 1)
        # fewest folds, then the least slide (what the boundary's images are moved along the
        # target's boundary, the parts carried from them move with: ICT head onto itself
        # smiling, mean over the skin 1.81 mm against 1.82 mm taking the least |mu|)
        best = int(np.lexsort((np.arange(len(C)), motion, folds))[0])
        if best == 0 or folds[best] >= folds[0]:
            return np.zeros(0, dtype=np.int64)
        self.W[vs], self.face[vs], self.bary[vs], self.dist[vs] = C[best], cf[best], cb[best], cd[best]
        self.P[vs] = np.einsum("hj,hjk->hk", cb[best], self.V_t[self.F_t[cf[best]]])
        self.S[vs] = np.einsum("hj,hjk->hk", cb[best], self.uv_t[self.F_t[cf[best]]])
        self._clock += 1  # for visit: these rings changed
        self._moved_at[vs] = self._clock
        return vs

    def _oriented(self, vs, faces, C):
        """(c,) bool: candidate places ``C`` (c,h,2) of the vertices ``vs`` keeping every face
        ``faces`` oriented, with at least ``MIN_AREA_SHARE`` of its area."""
        Fr = self.F_s[faces]
        s_of = _slots(Fr, vs)
        T = np.where((s_of >= 0)[None, :, :, None], C[:, np.maximum(s_of, 0)], self.W[Fr][None])  # (c,k,3,2)
        e1, e2 = T[:, :, 1] - T[:, :, 0], T[:, :, 2] - T[:, :, 0]
        area = 0.5 * (e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0])
        return np.all(area > MIN_AREA_SHARE * self.area0[faces][None], axis=1)

    def _keeps_orientation(self, v, faces, C):
        """(c,) bool: candidates keeping every face of the ring oriented, with area."""
        T = self.W[self.F_s[faces]]  # (k,3,2)
        corner = self.F_s[faces] == v  # (k,3)
        ok = np.ones(len(C), dtype=bool)
        a0 = self.area0[faces]
        for j in range(3):
            rows = corner[:, j]
            if not rows.any():
                continue
            A = T[rows]
            p, q = A[:, (j + 1) % 3], A[:, (j + 2) % 3]  # the other two corners, in order
            # signed area of (c, p, q) for every candidate c
            area = 0.5 * ((p[None, :, 0] - C[:, None, 0]) * (q[None, :, 1] - C[:, None, 1])
                          - (p[None, :, 1] - C[:, None, 1]) * (q[None, :, 0] - C[:, None, 0]))
            ok &= np.all(area > MIN_AREA_SHARE * a0[rows][None], axis=1)
        return ok
