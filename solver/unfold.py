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
#: The target vertices nearest to a vertex's image are tried too (where a crease runs), up
#: to this many within this share of the distance to its farthest neighbour in the disk.
NEAR_TARGET_VERTICES = 24
NEAR_REACH = 0.6
#: Candidates at a target vertex stop this share of the way short of it.
VERTEX_SHORT = 1e-3
#: Candidate faces the point locator tries for a point its grid leaves (hole fans).
NEAR_FACES = 96
#: Target faces a point is walked across from a face near it before the locator is asked.
WALK_STEPS = 16
#: Rings of target faces known around where the source's known rings land (the walks'
#: faces; a walk that leaves them asks the locator).
TARGET_MARGIN = 2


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
    landmark) never move. A round visits its vertices in batches of vertices sharing no
    face, each after its neighbours of smaller id (:func:`_batches`), every batch
    vectorised: the moves are those of visiting them one at a time in increasing order.
    Only the rings around the folds are read (:class:`_Rings`), so the cost beyond one
    pass over the mesh follows the number of folds, not the mesh's size.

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
    mu = beltrami_coefficient(V_s, F_s, P)
    if not before:
        return Relaxed(W, face, bary, P, folded, 0, np.zeros(len(V_s), dtype=bool), dist, mu)
    ctx = _Context(V_s, F_s, V_t, F_t, uv_t, n_t, locator, W, face, bary, P, dist, mu)
    ctx._grow(np.unique(F_s[folded]), margin=PASSES[-1][0] + 1)
    moved = np.zeros(len(V_s), dtype=bool)
    for grow, capped in PASSES:
        for _ in range(RELAX_ROUNDS):
            todo = np.unique(F_s[folded])
            for _ in range(grow):
                todo = np.unique(F_s[ctx.faces_of(todo)])
            changed = np.zeros(len(V_s), dtype=bool)
            _slide_chains(ctx, folded, fixed, changed, capped)  # marks the vertices it moves
            for batch in _batches(ctx, todo[~fixed[todo]]):
                changed[batch] |= ctx.visit(batch, capped)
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


def _batches(ctx, vs):
    """The vertices ``vs`` (sorted) in batches, no two of one sharing a face, each vertex
    after every neighbour of a smaller id: visiting batch after batch does what visiting
    them one at a time in increasing order does (a visit reads and moves one ring)."""
    if not len(vs):
        return []
    ctx.faces_of(vs)
    pos = np.full(len(ctx.V_s), -1, dtype=np.int64)
    pos[vs] = np.arange(len(vs))
    child = np.repeat(np.arange(len(vs)), 3 * ctx.src.counts(vs))
    parent = pos[ctx.F_s[ctx.src.at(vs)].ravel()]
    keep = (parent >= 0) & (parent < child)
    child, parent = _unique_pairs(child[keep], parent[keep], len(vs))
    level = np.zeros(len(vs), dtype=np.int64)
    while len(child):  # the longest chain of smaller neighbours below each
        new = level.copy()
        np.maximum.at(new, child, level[parent] + 1)
        if np.array_equal(new, level):
            break
        level = new
    return [vs[level == k] for k in range(int(level.max()) + 1)]


def _slide_chains(ctx, folded, fixed, moved, capped):
    """:meth:`_Context.improve_chain` for every folded face with all three corners on the
    boundary; True when one moved (``moved`` marks its vertices)."""
    changed = False
    faces = np.flatnonzero(folded)
    ears = ctx.on_boundary(ctx.F_s[faces].ravel()).reshape(-1, 3).all(axis=1)
    for f in faces[ears].tolist():
        vs = ctx.improve_chain(f, fixed, capped)
        if len(vs):
            moved[vs] = True
            changed = True
    return changed


def _smooth(ctx, moved, fixed):
    """Rounds of moves that only lower the largest ``|mu|`` around a vertex (never folding
    a face there), over the moved vertices of the faces the unfolding left above the map's
    own largest ``|mu|`` (the last pass may force a few triangles so far; only faces
    around moved vertices changed). Returns (n_s,) bool: the vertices it moved (``ctx.mu``
    kept up to date)."""
    smoothed = np.zeros(len(moved), dtype=bool)
    near = ctx.faces_of(np.flatnonzero(moved))
    for _ in range(SMOOTH_ROUNDS):
        todo = np.unique(ctx.F_s[near[np.abs(ctx.mu[near]) > ctx.mu_cap]])
        todo = todo[moved[todo] & ~fixed[todo]]
        changed = np.zeros(len(moved), dtype=bool)
        for batch in _batches(ctx, todo):
            changed[batch] = ctx.visit(batch, capped=False)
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


class _Rings:
    """The faces at each vertex of a growing set of vertices of ``F`` (m,3): one pass over
    ``F`` per growth instead of sorting every corner of a large mesh (the unfold reads the
    rings of a few hundred vertices). Rings list their faces in increasing order, as
    :func:`vertex_faces` does."""

    def __init__(self, F, n):
        self.F, self.n = F, n
        self.known = np.zeros(n, dtype=bool)
        self.ids = np.zeros(0, dtype=np.int64)  # the faces at the known vertices, sorted
        self._faces, self._start = vertex_faces(self.F[:0], n)
        self._adj = None

    def grow(self, vs, margin=0):
        """Make the rings of the vertices ``vs`` known (and of ``margin`` rings of
        neighbours around the new ones); returns the faces new to ``ids``."""
        vs = np.asarray(vs, dtype=np.int64)
        new = vs[~self.known[vs]]
        if not len(new):
            return new
        F, mark, added = self.F, np.zeros(self.n, dtype=bool), []
        for _ in range(margin + 1):
            mark[new] = True
            self.known[new] = True
            hit = np.flatnonzero(mark[F[:, 0]] | mark[F[:, 1]] | mark[F[:, 2]])
            added.append(hit)
            new = np.unique(F[hit])
            new = new[~self.known[new]]
        hit = np.unique(np.concatenate(added))
        added = np.setdiff1d(hit, self.ids, assume_unique=True)
        self.ids = np.union1d(self.ids, hit)
        self._faces, self._start = vertex_faces(F[self.ids], self.n)
        self._adj = None
        return added

    def across(self, f, j):
        """(p,) the face across the edge of each face ``f`` (p,) (known) opposite its
        corner ``j`` (p,), -1 where none is known (or the edge is on the boundary)."""
        if self._adj is None:  # each known face's neighbours among the known faces
            k = len(self.ids)
            Fl = self.F[self.ids]
            a = np.concatenate([Fl[:, (j + 1) % 3] for j in range(3)])
            b = np.concatenate([Fl[:, (j + 2) % 3] for j in range(3)])
            key = np.minimum(a, b) * self.n + np.maximum(a, b)
            order = np.argsort(key, kind="stable")
            pair = np.flatnonzero(key[order][1:] == key[order][:-1])
            x, y = order[pair], order[pair + 1]  # slot = corner * k + local face
            self._adj = np.full(3 * k, -1, dtype=np.int64)
            self._adj[x], self._adj[y] = self.ids[y % k], self.ids[x % k]
            self._pos = np.full(len(self.F), -1, dtype=np.int64)
            self._pos[self.ids] = np.arange(k)
        pos = self._pos[f]
        return np.where(pos >= 0, self._adj[np.asarray(j) * len(self.ids) + pos], -1)

    def at(self, vs):
        """(k,) the faces at each of the vertices ``vs`` in turn (:func:`faces_at`)."""
        vs = np.asarray(vs, dtype=np.int64)
        if not self.known[vs].all():
            self.grow(vs)
        return self.ids[faces_at(self._faces, self._start, vs)]

    def counts(self, vs):
        """(k,) how many faces each of the vertices ``vs`` (known) has."""
        return self._start[vs + 1] - self._start[vs]


def _segments(owner, n):
    """(n,) start of each owner's rows in rows sorted by ``owner`` (p,), and (n,) counts."""
    cnt = np.bincount(owner, minlength=n)
    return np.cumsum(cnt) - cnt, cnt


def _unique_pairs(owner, value, width):
    """Distinct (owner, value) pairs sorted by owner then value (value < ``width``)."""
    key = np.unique(owner * width + value)
    return key // width, key % width


def _first_per(row, n):
    """(n,) index of the first entry of each row in ``row`` (sorted), -1 where none."""
    first = np.full(n, -1, dtype=np.int64)
    u, i = np.unique(row, return_index=True)
    first[u] = i
    return first


def _target_boundary(uv_t, F_t):
    """The target's boundary vertices in the disk: (sorted angles, radius of the disk
    inside their polygon). A vertex is on the boundary where the fan of its faces does not
    close (the sum of next minus previous neighbour over its faces is not 0); the disk map
    lays them once around the circle in angle order."""
    s = np.zeros(len(uv_t))
    for j in range(3):
        s += np.bincount(F_t[:, j], F_t[:, (j + 1) % 3] - F_t[:, (j + 2) % 3], minlength=len(uv_t))
    b = np.flatnonzero(s != 0)
    ang = np.sort(np.arctan2(uv_t[b, 1], uv_t[b, 0]))
    step = np.diff(np.r_[ang, ang[0] + 2 * np.pi]).max()
    return ang, float(np.cos(step / 2) * np.linalg.norm(uv_t[b], axis=1).min())


class _NearVertices:
    """The target vertices within given distances of points of the disk: a k-d tree over
    the target vertices in the grid cells asked about so far (grown as needed), instead of
    one over the whole target."""

    def __init__(self, uv):
        self.uv, self.h, self.tree = uv, 0.0, None

    def query(self, w, r, k):
        """For points ``w`` (q,2), up to ``k`` target vertices nearer than ``r`` (q,) each,
        nearest first: (pairs' point (p,), vertex (p,)), points in increasing order."""
        if not len(w):
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        self._cover(w, float(r.max()))
        dist, near = self.tree.query(w, k=min(k, len(self.ids)), distance_upper_bound=float(r.max()))
        dist, near = dist.reshape(len(w), -1), near.reshape(len(w), -1)
        row, col = np.nonzero(dist < r[:, None])
        return row, self.ids[near[row, col]]

    def _cover(self, w, r):
        """Make the tree hold every target vertex within ``r`` of the points ``w``."""
        from scipy.spatial import cKDTree

        if r > self.h:  # cells of twice the largest radius asked for
            self.h = 2 * r
            self.lo = self.uv.min(axis=0) - self.h
            g = np.ceil((self.uv.max(axis=0) - self.lo) / self.h).astype(np.int64) + 2
            self.marked = np.zeros(tuple(g), dtype=bool)
            self.cell = np.floor((self.uv - self.lo) / self.h).astype(np.int64)
            self.tree = None
        c = np.floor((w - self.lo) / self.h).astype(np.int64)
        c = np.clip(c, 1, np.array(self.marked.shape) - 2)
        blocks = (c[:, None, :] + np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)])[None]).reshape(-1, 2)
        if self.tree is not None and self.marked[blocks[:, 0], blocks[:, 1]].all():
            return
        self.marked[blocks[:, 0], blocks[:, 1]] = True
        self.ids = np.flatnonzero(self.marked[self.cell[:, 0], self.cell[:, 1]])
        self.tree = cKDTree(self.uv[self.ids], balanced_tree=False, compact_nodes=False)


class _Context:
    """The state :func:`relax_folds` moves vertices in: the correspondence, and the rings of
    source and target faces around where it works (grown as it goes)."""

    def __init__(self, V_s, F_s, V_t, F_t, uv_t, n_t, locator, W, face, bary, P, dist, mu):
        self.V_s, self.F_s, self.V_t, self.F_t, self.uv_t = V_s, F_s, V_t, F_t, uv_t
        self.n_t, self.locator = n_t, locator
        self.W, self.face, self.bary, self.P, self.dist = W, face, bary, P, dist
        self.W0 = W.copy()  # the areas a move keeps a share of are those of the start
        n, m = len(V_s), len(F_s)
        self.S = np.zeros((n, 2))  # where W lands (snapped onto the polygon), at the rings' corners
        self.area0 = np.zeros(m)  # the faces' disk areas at the start, on the rings' faces
        self.src, self.tgt = _Rings(F_s, n), _Rings(F_t, len(uv_t))
        self.mu = mu  # kept up to date by update_mu
        self.mu_cap = float(np.abs(mu).max())
        self._Z = np.empty((m, 3), dtype=np.complex128)  # _flat's, filled as visited
        self._has_flat = np.zeros(m, dtype=bool)
        self._near = _NearVertices(uv_t)
        self._boundary_t = None  # _target_boundary, when first asked for
        self._loop = None  # the source's boundary loop, when a chain asks for it
        self._moved_at = np.full(n, -1, dtype=np.int64)  # the batch that last moved it
        self._idle_at = np.full(n, -1, dtype=np.int64)  # the batch where it last stayed
        self._idle_capped = np.zeros(n, dtype=bool)
        self._clock = 0
        self._affine_of = None  # the known target faces _known_affine was built for
        self._ends = np.full((2, n), -2, dtype=np.int64)  # ends' (prev, next), -2: not found yet

    def faces_of(self, vs):
        """(h,) sorted source faces with a corner among the vertices ``vs`` (k,)."""
        if not len(vs):
            return np.zeros(0, dtype=np.int64)
        self._grow(vs)
        return np.unique(self.src.at(vs))

    def _grow(self, vs, margin=0):
        """Know the rings of ``vs``, with the landing points and start areas of their faces
        and the target rings around where their corners land."""
        added = self.src.grow(vs, margin)
        if not len(added):
            return
        self.area0[added] = signed_areas(self.W0, self.F_s[added])
        corners = np.unique(self.F_s[added])
        self.S[corners] = np.einsum("ij,ijk->ik", self.bary[corners], self.uv_t[self.F_t[self.face[corners]]])
        self.tgt.grow(np.unique(self.F_t[self.face[corners]]), margin=TARGET_MARGIN)

    def ring(self, v):
        return self.src.at(np.array([v]))

    def update_mu(self, vs):
        """Recompute ``mu`` on the faces around the vertices ``vs`` (moved)."""
        near = self.faces_of(vs)
        self.mu[near] = beltrami_coefficient(self.V_s, self.F_s[near], self.P)

    @property
    def target_boundary(self):
        if self._boundary_t is None:
            self._boundary_t = _target_boundary(self.uv_t, self.F_t)
        return self._boundary_t

    @property
    def loop_s(self):
        if self._loop is None:
            self._loop = boundary_loop(self.F_s)
            self._loop_pos = np.full(len(self.V_s), -1, dtype=np.int64)
            self._loop_pos[self._loop] = np.arange(len(self._loop))
        return self._loop

    @property
    def loop_pos(self):
        self.loop_s
        return self._loop_pos

    def ends(self, vs):
        """Each vertex's neighbours along the source's boundary: (prev, next), (k,) each, -1
        where inside. From its ring: in a face (v, b, c) (positive order) the edge v-b is on
        the boundary when no face has c = b, and then b is next (the disk's boundary runs
        anticlockwise with the faces on its left). Kept once found (the mesh's, not the
        map's)."""
        vs = np.asarray(vs, dtype=np.int64)
        new = np.unique(vs[self._ends[1, vs] == -2])
        if len(new):
            self._grow(new)
            cnt = self.src.counts(new)
            owner = np.repeat(np.arange(len(new)), cnt)
            Fr = self.F_s[self.src.at(new)]
            j = np.argmax(Fr == new[owner][:, None], axis=1)
            r = np.arange(len(Fr))
            b, c = Fr[r, (j + 1) % 3], Fr[r, (j + 2) % 3]
            n = len(self.V_s)
            nxt = ~np.isin(owner * n + b, owner * n + c)
            prv = ~np.isin(owner * n + c, owner * n + b)
            self._ends[:, new] = -1
            self._ends[1, new[owner[nxt]]], self._ends[0, new[owner[prv]]] = b[nxt], c[prv]
        return self._ends[0, vs], self._ends[1, vs]

    def on_boundary(self, vs):
        return self.ends(vs)[1] >= 0

    def _flat(self, faces):
        """(k,3) complex: the source faces ``faces`` laid flat (:func:`triangle_coordinates`),
        each computed once, when first asked for."""
        miss = np.unique(faces[~self._has_flat[faces]])
        if len(miss):
            self._Z[miss] = triangle_coordinates(self.V_s, self.F_s[miss])
            self._has_flat[miss] = True
        return self._Z[faces]

    def locate_from(self, Q, start):
        """Face, barycentric coordinates and snap distance of points ``Q`` (p,2) near the
        target faces ``start`` (p,): found by walking from there across the edge each
        point lies beyond (a few faces), else by the locator, with enough k-d candidates
        for the faces of a long hole fan (which its grid leaves to slower searches)."""
        face, bary = self._walk(Q, np.asarray(start, dtype=np.int64))
        rest = np.flatnonzero(face < 0)
        dist = np.zeros(len(Q))
        if len(rest):
            face[rest], bary[rest], dist[rest] = self.locator.locate(Q[rest], k=NEAR_FACES)
        bary = np.clip(bary, 0.0, None)
        return face, bary / bary.sum(axis=1, keepdims=True), dist

    def _walk(self, Q, f):
        """Walk each point ``Q`` (p,2) from its target face ``f`` (p,) to the one holding it,
        at most ``WALK_STEPS`` faces among the known ones: (face (p,), -1 where the walk
        left them or did not arrive; barycentric coordinates (p,3))."""
        face, bary = np.full(len(Q), -1, dtype=np.int64), np.zeros((len(Q), 3))
        M, pos = self._known_affine()
        act = np.flatnonzero(pos[f] >= 0)
        f = f[act]
        for _ in range(WALK_STEPS):
            if not len(act):
                break
            m = M[:, pos[f]]
            dx, dy = Q[act, 0] - m[0], Q[act, 1] - m[1]
            B = np.stack([np.zeros(len(act)), m[2] * dx + m[3] * dy, m[4] * dx + m[5] * dy], axis=1)
            B[:, 0] = 1 - B[:, 1] - B[:, 2]
            done = B.min(axis=1) >= -INSIDE
            face[act[done]], bary[act[done]] = f[done], B[done]
            act, f, B = act[~done], f[~done], B[~done]
            f = self.tgt.across(f, np.argmin(B, axis=1))
            act, f = act[f >= 0], f[f >= 0]
        return face, bary

    def _known_affine(self):
        """(6,k) corner 0 and inverse edge matrix of the known target faces, and (m_t,)
        each face's column (-1: not known), rebuilt when the target's rings grow."""
        if self._affine_of is not self.tgt.ids:
            T = self.uv_t[self.F_t[self.tgt.ids]]
            e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
            det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
            with np.errstate(divide="ignore", invalid="ignore"):
                inv = np.where(det != 0, 1.0 / det, 0.0)
            self._affine = np.stack([T[:, 0, 0], T[:, 0, 1], e2[:, 1] * inv, -e2[:, 0] * inv,
                                     -e1[:, 1] * inv, e1[:, 0] * inv])
            self._affine_pos = np.full(len(self.F_t), -1, dtype=np.int64)
            self._affine_pos[self.tgt.ids] = np.arange(len(self.tgt.ids))
            self._affine_of = self.tgt.ids
        return self._affine, self._affine_pos

    def visit(self, vs, capped):
        """:meth:`improve` for the vertices ``vs`` (no two sharing a face), but for those
        where it would do what it did last time: each that stayed put at its last visit
        (with the same ``capped``) while no vertex of its ring has moved since (a visit
        reads only its ring; the result is the same). Returns (k,) bool: moved."""
        vs = np.asarray(vs, dtype=np.int64)
        self._grow(vs)
        cnt = self.src.counts(vs)
        owner = np.repeat(np.arange(len(vs)), cnt)
        last = np.full(len(vs), -1, dtype=np.int64)
        np.maximum.at(last, owner, self._moved_at[self.F_s[self.src.at(vs)]].max(axis=1))
        again = (self._idle_at[vs] < 0) | (self._idle_capped[vs] != capped) | (last >= self._idle_at[vs])
        moved = np.zeros(len(vs), dtype=bool)
        go = vs[again]
        if not len(go):
            return moved
        self._clock += 1
        done = self.improve(go, capped)
        self._moved_at[go[done]] = self._clock
        self._idle_at[go[~done]] = self._clock
        self._idle_capped[go[~done]] = capped
        self._idle_at[go[done]] = -1
        moved[again] = done
        return moved

    def candidates(self, vs):
        """Places tried for the vertices ``vs`` (k,): (owner into ``vs`` (c,), points (c,2)),
        owners in increasing order. Inside: steps towards and away from each neighbour, and
        a hair short of the target vertices within reach (where a crease runs), within the
        disk inside the target's boundary polygon; on the boundary, those of
        :meth:`boundary_candidates`."""
        prev, next_ = self.ends(vs)
        inner = np.flatnonzero(next_ < 0)
        owner, C = self._inner_candidates(vs[inner])
        owner = inner[owner]
        keep = np.einsum("ij,ij->i", C, C) < self.target_boundary[1] ** 2
        owner, C = [owner[keep]], [C[keep]]
        for i in np.flatnonzero(next_ >= 0).tolist():
            B = self.boundary_candidates(vs[i], prev[i], next_[i])
            owner.append(np.full(len(B), i, dtype=np.int64))
            C.append(B)
        owner, C = np.concatenate(owner), np.concatenate(C)
        order = np.argsort(owner, kind="stable")
        return owner[order], C[order]

    def _inner_candidates(self, vs):
        """:meth:`candidates` of inner vertices ``vs``: (owner (c,), points (c,2))."""
        n = len(self.V_s)
        cnt = self.src.counts(vs)
        owner = np.repeat(np.arange(len(vs)), cnt)
        no, nb = _unique_pairs(np.repeat(owner, 3), self.F_s[self.src.at(vs)].ravel(), n)
        keep = nb != vs[no]
        no, nb = no[keep], nb[keep]  # each vertex's neighbours, in increasing order
        start, k = _segments(no, len(vs))
        d = self.W[nb] - self.W[vs[no]]
        reach = np.zeros(len(vs))
        np.maximum.at(reach, no, np.hypot(d[:, 0], d[:, 1]))
        steps = np.asarray(STEPS)
        per = len(steps) * k
        o1 = np.repeat(np.arange(len(vs)), per)
        i = np.arange(len(o1)) - np.repeat(np.cumsum(per) - per, per)
        pair = start[o1] + i % k[o1]
        C1 = self.W[vs[o1]] + steps[i // k[o1]][:, None] * d[pair]
        # a hair short of each (exactly at a target vertex, the face it lands in, and with it
        # the judgement of the triangles around, would be a tie between the vertex's faces)
        o2, tv = self._near.query(self.W[vs], NEAR_REACH * reach, NEAR_TARGET_VERTICES)
        at = self.uv_t[tv]
        C2 = at + VERTEX_SHORT * (self.W[vs[o2]] - at)
        owner = np.r_[o1, o2]
        order = np.argsort(owner, kind="stable")
        return owner[order], np.concatenate([C1, C2])[order]

    def boundary_candidates(self, v, prev, next_):
        """(c,2) points on the circle through ``W[v]`` strictly between the boundary
        neighbours ``prev`` and ``next_`` of boundary vertex ``v``: steps towards each, and
        the angles of the target's boundary vertices between them (where the target's
        boundary turns)."""
        w = self.W[v]
        r, a = float(np.hypot(w[0], w[1])), float(np.arctan2(w[1], w[0]))
        lo = _turn(np.arctan2(self.W[prev, 1], self.W[prev, 0]) - a)  # < 0
        hi = _turn(np.arctan2(self.W[next_, 1], self.W[next_, 0]) - a)  # > 0
        steps = np.asarray(BOUNDARY_STEPS)
        d = _turn(self.target_boundary[0] - a)
        d = d[(d > 0.9 * lo) & (d < 0.9 * hi) & (d != 0)]
        t = a + np.concatenate([steps * lo, steps * hi, (1 - VERTEX_SHORT) * d])
        return r * np.stack([np.cos(t), np.sin(t)], axis=1)

    def improve(self, vs, capped=True):
        """Move each of the vertices ``vs`` (no two sharing a face) to its best candidate:
        the one that folds the fewest faces around it, then the one with the least angle
        distortion ``max |mu|`` there (the current place wins ties). Returns (k,) bool:
        moved."""
        n = len(vs)
        owner, C = self.candidates(vs)
        ok = self._keeps_orientation(vs, owner, C)  # one-to-one
        owner, C = owner[ok], C[ok]
        moved = np.zeros(n, dtype=bool)
        if not len(C):
            return moved
        Fr = self.F_s[self.src.at(vs)]
        cnt = self.src.counts(vs)
        cf, cb, dist = self.locate_from(C, self.face[vs[owner]])
        bnd = np.zeros(n, dtype=bool)
        bnd[self.ends(vs)[1] >= 0] = True
        keep = bnd[owner] | (dist == 0)
        has = np.unique(owner[keep])  # vertices with a candidate left; row 0 of each: where it is
        rows = np.r_[has, owner[keep]]
        order = np.argsort(rows, kind="stable")
        o = rows[order]
        C = np.concatenate([self.W[vs[has]], C[keep]])[order]
        cf = np.r_[self.face[vs[has]], cf[keep]][order]
        cb = np.concatenate([self.bary[vs[has]], cb[keep]])[order]
        cd = np.r_[self.dist[vs[has]], dist[keep]][order]
        folds, mu, Pc, Sc = self._scores_rows(vs, o, cf, cb)
        start, _ = _segments(o, n)
        if capped:  # never above the map's own largest distortion (or the ring's, if above it already)
            folds = np.where(mu <= np.maximum(self.mu_cap, mu[start[o]]), folds, cnt[o] + 1)
        # fewest folds, then least distortion; the current position (each owner's first row) wins ties
        best = np.lexsort((np.arange(len(o)), np.round(mu, 6), folds, o))
        best = best[_first_per(o[best], n)[has]]
        go = best != start[has]
        b, v = best[go], vs[has[go]]
        self.W[v], self.face[v], self.bary[v], self.dist[v] = C[b], cf[b], cb[b], cd[b]
        self.P[v], self.S[v] = Pc[b], Sc[b]
        moved[has[go]] = True
        return moved

    def _scores_rows(self, vs, o, cf, cb):
        """For rows of candidate places (owner ``o`` (c,) into ``vs``, target faces ``cf``
        (c,), barycentric coordinates ``cb`` (c,3)): the folded faces of the owner's ring
        and their ``max |mu|`` with the owner there, and where it lands on the target and in
        the disk: folds (c,), mu (c,), P (c,3), S (c,2)."""
        n, c = len(vs), len(o)
        Pc = np.einsum("ij,ijk->ik", cb, self.V_t[self.F_t[cf]])
        Sc = np.einsum("ij,ijk->ik", cb, self.uv_t[self.F_t[cf]])
        cnt = self.src.counts(vs)
        lo, ring = _segments(np.repeat(np.arange(n), cnt), n)[0], self.src.at(vs)
        row = np.repeat(np.arange(c), cnt[o])  # (row, ring face) pairs
        f = ring[np.repeat(lo[o], cnt[o]) + np.arange(len(row)) - np.repeat(np.cumsum(cnt[o]) - cnt[o], cnt[o])]
        Fr = self.F_s[f]
        at_v = (Fr == vs[o[row]][:, None])[..., None]  # (q,3,1): the corner that moves
        P = np.where(at_v, Pc[row][:, None], self.P[Fr])  # (q,3,3)
        Wc = np.where(at_v, Sc[row][:, None], self.S[Fr])  # where the corners land in the disk
        faces = np.where(at_v[..., 0], cf[row][:, None], self.face[Fr])  # (q,3)
        n_s = _edge_cross(P[:, 0], P[:, 1], P[:, 2])
        dots = np.einsum("qtj,qj->qt", self.n_t[faces], n_s)
        folded = np.zeros(len(row), dtype=bool)
        unsure = np.flatnonzero(np.any(dots < 0, axis=1))
        if len(unsure):
            # the centroid of where the corners land (inside the convex disk polygon)
            tf, _, _ = self.locate_from(Wc[unsure].mean(axis=1), faces[unsure, 0])
            folded[unsure] = np.einsum("ij,ij->i", self.n_t[tf], n_s[unsure]) < 0
        a, b = affine_coefficients(self._flat(f), _laid_flat(P))
        with np.errstate(divide="ignore", invalid="ignore"):
            mu = np.abs(b / a)
        mu = np.where(np.isfinite(mu), mu, 1.0)
        worst = np.zeros(c)
        np.maximum.at(worst, row, mu)
        return np.bincount(row, folded, minlength=c).astype(np.int64), worst, Pc, Sc

    def _keeps_orientation(self, vs, owner, C):
        """(c,) bool: candidates ``C`` (c,2) of the vertices ``vs[owner]`` keeping every face
        of the ring oriented, with at least ``MIN_AREA_SHARE`` of the area it had."""
        n = len(vs)
        cnt = self.src.counts(vs)
        lo, ring = _segments(np.repeat(np.arange(n), cnt), n)[0], self.src.at(vs)
        row = np.repeat(np.arange(len(C)), cnt[owner])
        f = ring[np.repeat(lo[owner], cnt[owner]) + np.arange(len(row)) - np.repeat(np.cumsum(cnt[owner]) - cnt[owner], cnt[owner])]
        Fr = self.F_s[f]
        j = np.argmax(Fr == vs[owner[row]][:, None], axis=1)
        r = np.arange(len(row))
        p, q = self.W[Fr[r, (j + 1) % 3]], self.W[Fr[r, (j + 2) % 3]]  # the other two corners, in order
        x = C[row]
        area = 0.5 * ((p[:, 0] - x[:, 0]) * (q[:, 1] - x[:, 1]) - (p[:, 1] - x[:, 1]) * (q[:, 0] - x[:, 0]))
        bad = ~(area > MIN_AREA_SHARE * self.area0[f])
        return np.bincount(row, bad, minlength=len(C)) == 0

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
            tf, _, _ = self.locate_from(Wc[ci, ki].mean(axis=1), faces[ci, ki, 0])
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
        t = self.target_boundary[0]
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
        cf, cb, cd = self.locate_from(C.reshape(-1, 2), np.tile(self.face[vs], c))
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
