"""Parts of one surface with no counterpart on the other (register's ``unmatched``;
docs/math.md section 9).

Two kinds: source faces far from the target once a similarity fit on the landmarks has
put the two surfaces on top of each other (a neck or ears the target face lacks), and the
fans that close eye and mouth holes (one centre vertex joined to every hole edge), which
are no surface either.
"""

import numpy as np

from .similarity import similarity
from .vertex_faces import faces_at, vertex_faces

#: A source vertex is unmatched when farther from the target than this fraction of the
#: RMS distance of the target's landmarks from their centroid.
UNMATCHED_DISTANCE = 0.25

#: A hub (the centre of a fan closing a hole) has a valence above this: three times
#: that of a regular mesh vertex. (A bound relative to the median valence would change
#: with refinement; the Surrey face's eye corners have 14 and 16, its mouth hub 48.)
HUB_VALENCE = 18


def unmatched_faces(V_s, F_s, V_t, F_t, P, Q, fans=True):
    """Source faces with a vertex far from the target once the landmarks are fitted.

    ``P``, ``Q`` (k,3) are the landmark positions. When there are such faces, the hole
    fans (:func:`hole_fans`) are added (unless ``fans`` is False). Alone, with nothing
    else free, they would soak up the whole mismatch, so they are not freed then
    (measured when this was chosen, before register could invert: Surrey face onto ICT
    4.4x the closest-point error with them, 2.4x without; ICT onto the Surrey face 1.18x
    with them, 1.48x without).

    Returns an (m_s,) bool mask; all False when fewer than three landmarks, or landmarks
    on a line, make the fit meaningless.
    """
    from scipy.spatial import cKDTree

    if len(P) < 3 or np.linalg.matrix_rank(Q - Q.mean(axis=0), tol=1e-9 * np.abs(Q).max()) < 2:
        return np.zeros(len(F_s), dtype=bool)
    s, R, t = similarity(P, Q)
    radius = float(np.sqrt(((Q - Q.mean(axis=0)) ** 2).sum(axis=1).mean()))
    limit = UNMATCHED_DISTANCE * radius
    # The target sampled at its vertices, and at the centroids of faces coarse enough
    # (an edge over a quarter of the limit) for a point near them to be far from their
    # corners. Only whether a distance exceeds the limit matters, which bounds the search.
    A, B, C = V_t[F_t[:, 0]], V_t[F_t[:, 1]], V_t[F_t[:, 2]]
    edge = np.maximum(np.maximum(_lengths(A - C), _lengths(B - A)), _lengths(C - B))
    coarse = edge > 0.25 * limit
    samples = np.concatenate([V_t, (A[coarse] + B[coarse] + C[coarse]) / 3.0])
    tree = cKDTree(samples, balanced_tree=False, compact_nodes=False)
    dist = _distances_within(tree, s * V_s @ R.T + t, limit)
    far = dist > limit
    faces = far[F_s].any(axis=1)
    if fans and faces.any():
        faces |= hole_fans(V_s, F_s)
    return faces


def _lengths(D):
    """Euclidean lengths of the rows of D (k,3), as ``np.linalg.norm(D, axis=1)`` sums them."""
    return np.sqrt(D[:, 0] * D[:, 0] + D[:, 1] * D[:, 1] + D[:, 2] * D[:, 2])


#: Tolerance of the approximate first pass of :func:`_distances_within`.
_FIRST_PASS_EPS = 2.0


def _distances_within(tree, X, limit):
    """For every point of X (p,3): its distance to the nearest point of ``tree`` where that
    is at most ``limit`` (inf beyond it), or a distance to some point of the tree that is
    at most ``limit`` itself; so ``result > limit`` tells exactly which points are farther
    than ``limit`` from the tree. A first pass with approximate neighbours (cheap, and
    exact in what it finds: the distances returned are to real points) settles most points
    near the tree; only the rest are searched exactly (298K-face ICT pair: 0.55 -> 0.24 s)."""
    bound = limit * (1 + 1e-9)
    dist, _ = tree.query(X, eps=_FIRST_PASS_EPS, distance_upper_bound=limit)
    rest = np.flatnonzero(~(dist <= limit))
    if len(rest):
        dist[rest] = tree.query(X[rest], distance_upper_bound=bound)[0]
    return dist


def hole_fans(V, F):
    """Faces of the fans that close holes: an (m,) bool mask.

    A fan is a hub of high valence (above ``HUB_VALENCE``) joined by
    straight spokes to a hole's rim. The spokes are followed through collinear edges, so
    that a refined mesh (each fan triangle split into many) gives the same region as the
    mesh the fan was made in: the faces reached from the hub whose centroids lie in the
    fan's triangles (hub, rim, rim).
    """
    V = np.asarray(V, dtype=np.float64)
    n, m = len(V), len(F)
    valence = np.bincount(F.ravel(), minlength=n)
    hubs = np.flatnonzero(valence > HUB_VALENCE)
    fan = np.zeros(m, dtype=bool)
    if not len(hubs):
        return fan
    # vertex -> faces (CSR) is all the walks and the flood need
    vert_faces, vf_start = vertex_faces(F, n)
    scale = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    # every hub's faces, and each face's two other corners (in the face's order)
    cnt = vf_start[hubs + 1] - vf_start[hubs]
    owner = np.repeat(hubs, cnt)
    own_all = faces_at(vert_faces, vf_start, hubs)
    Fo = F[own_all]
    ends = _rims(V, F, vert_faces, vf_start, np.repeat(owner, 2), Fo[Fo != owner[:, None]])
    ends = ends.reshape(-1, 2)
    centroids = None
    for h in hubs:
        at = owner == h
        own = own_all[at]
        T = np.stack([np.broadcast_to(V[h], (len(own), 3)), V[ends[at, 0]], V[ends[at, 1]]], axis=1)
        fan[own] = True
        # the faces within the fan's reach whose centroids lie in its triangles
        reach = np.linalg.norm(T[:, 1:] - V[h], axis=2).max()
        if centroids is None:
            centroids = (V[F[:, 0]] + V[F[:, 1]] + V[F[:, 2]]) / 3.0  # as V[F].mean(axis=1) sums
        cand = np.flatnonzero(np.linalg.norm(centroids - V[h], axis=1) <= reach * (1 + 1e-9))
        cand = cand[~fan[cand]]
        fan[cand[_inside(centroids[cand], T, 1e-6 * scale)]] = True
    return fan


def _rims(V, F, vert_faces, vf_start, hub, start):
    """Where each spoke ``hub -> start`` (s,) ends: followed while an edge continues it in
    a straight line (at most 64 edges; of several such edges, the one to the lowest vertex
    id), all spokes a step at a time. Returns (s,) int64 vertices."""
    prev, cur = hub.astype(np.int64), start.astype(np.int64)
    walking = np.arange(len(cur))
    for _ in range(64):
        if not len(walking):
            break
        c, p = cur[walking], prev[walking]
        d = V[c] - V[p]
        cnt = 3 * (vf_start[c + 1] - vf_start[c])
        who = np.repeat(np.arange(len(c)), cnt)
        cand = F[faces_at(vert_faces, vf_start, c)].ravel()
        e = V[cand] - V[c[who]]
        dw = d[who]
        dot = e[:, 0] * dw[:, 0] + e[:, 1] * dw[:, 1] + e[:, 2] * dw[:, 2]
        cos = dot / np.maximum(np.sqrt(np.einsum("ij,ij->i", e, e)) * np.sqrt(np.einsum("ij,ij->i", dw, dw)), 1e-300)
        nxt = np.full(len(c), np.iinfo(np.int64).max)
        hit = cos > 1 - 1e-9
        np.minimum.at(nxt, who[hit], cand[hit])
        going = nxt < np.iinfo(np.int64).max
        walking = walking[going]
        prev[walking], cur[walking] = c[going], nxt[going]
    return cur


def _inside(c, T, tol):
    """Which points c (p,3) lie in one of the triangles T (k,3,3), within tol of its plane."""
    a, b, d = T[:, 0], T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    nrm = np.cross(b, d)
    area2 = np.maximum(np.einsum("ij,ij->i", nrm, nrm), 1e-300)
    # with x = c - a: height x.n, and the barycentrics of x's projection are
    # (x x d).n / |n|^2 = x.(d x n) / |n|^2 and (b x x).n / |n|^2 = x.(n x b) / |n|^2
    def along(vec):
        return c @ vec.T - np.einsum("ij,ij->i", a, vec)[None, :]  # (p,k)
    height = along(nrm)
    s = along(np.cross(d, nrm)) / area2
    t = along(np.cross(nrm, b)) / area2
    ok = np.abs(height) <= tol * np.sqrt(area2)
    return np.any(ok & (s >= -1e-9) & (t >= -1e-9) & (s + t <= 1 + 1e-9), axis=1)
