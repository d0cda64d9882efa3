"""Parts of one surface with no counterpart on the other (register's ``unmatched``;
docs/math.md section 9).

Two kinds: source faces far from the target once a similarity fit on the landmarks has
put the two surfaces on top of each other (a neck or ears the target face lacks), and the
fans that close eye and mouth holes (one centre vertex joined to every hole edge), which
are no surface either.
"""

import numpy as np

from .similarity import similarity
from .vertex_faces import vertex_faces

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
    if len(P) < 3 or np.linalg.matrix_rank(Q - Q.mean(axis=0), tol=1e-9 * np.abs(Q).max()) < 2:
        return np.zeros(len(F_s), dtype=bool)
    s, R, t = similarity(P, Q)
    radius = float(np.sqrt(((Q - Q.mean(axis=0)) ** 2).sum(axis=1).mean()))
    limit = UNMATCHED_DISTANCE * radius
    # The target sampled at its vertices, and at the centroids of faces coarse enough
    # (an edge over a quarter of the limit) for a point near them to be far from their
    # corners. Only whether a distance exceeds the limit matters, which bounds the search.
    coarse = _longest_edges(V_t, F_t) > 0.25 * limit
    samples = np.concatenate([V_t, V_t[F_t[coarse]].mean(axis=1)])
    far = _far(samples, s * V_s @ R.T + t, limit)
    faces = far[F_s].any(axis=1)
    if fans and faces.any():
        faces |= hole_fans(V_s, F_s)
    return faces


#: :func:`_far` first asks a tree of about this many of the samples.
FIRST_SAMPLES = 4096


def _longest_edges(V, F):
    """(m,) float64: the length of each face's longest edge."""
    V = np.asarray(V, dtype=np.float64)
    P0, P1, P2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return np.sqrt(np.maximum(np.maximum(((P0 - P2) ** 2).sum(axis=1), ((P1 - P0) ** 2).sum(axis=1)),
                              ((P2 - P1) ** 2).sum(axis=1)))


def _far(samples, X, limit):
    """(p,) bool: the points ``X`` (p,3) farther than ``limit`` from every point of
    ``samples`` (s,3).

    Asked of every sample, a point near the surface costs a descent through a tree of all
    of them (298K faces: 0.5 s for the source's 150K vertices); so a tree of every k-th
    sample (about :data:`FIRST_SAMPLES`) is asked first, and what lies within ``limit`` of
    one of those is near (a sample is that near), and only the rest ask the whole tree.
    """
    from scipy.spatial import cKDTree

    bound = limit * (1 + 1e-9)
    step = len(samples) // FIRST_SAMPLES
    rest = np.arange(len(X))
    far = np.zeros(len(X), dtype=bool)
    if step > 1:
        dist, _ = cKDTree(samples[::step], balanced_tree=False, compact_nodes=False).query(
            X, distance_upper_bound=bound)
        rest = np.flatnonzero(dist > limit)
    tree = cKDTree(samples, balanced_tree=False, compact_nodes=False)
    dist, _ = tree.query(X[rest], distance_upper_bound=bound)
    far[rest] = dist > limit
    return far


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

    def faces_at(v):
        return vert_faces[vf_start[v]:vf_start[v + 1]]

    def rim(h, a):
        # follow the spoke h -> a while an edge continues it in a straight line
        prev, cur = h, a
        for _ in range(64):
            d = V[cur] - V[prev]
            cand = np.unique(F[faces_at(cur)])
            e = V[cand] - V[cur]
            cos = (e @ d) / np.maximum(np.linalg.norm(e, axis=1) * np.linalg.norm(d), 1e-300)
            j = np.flatnonzero(cos > 1 - 1e-9)
            if not len(j):
                return cur
            prev, cur = cur, int(cand[j[0]])
        return cur

    centroids = None
    for h in hubs:
        own = faces_at(h)
        ends = {}  # each spoke is in two of the hub's faces: followed once
        spokes = [tuple(int(v) for v in F[f] if v != h) for f in own]
        for a in {v for pair in spokes for v in pair}:
            ends[a] = rim(h, a)
        T = np.array([(V[h], V[ends[a]], V[ends[b]]) for a, b in spokes])
        fan[own] = True
        # the faces within the fan's reach whose centroids lie in its triangles
        reach = np.linalg.norm(T[:, 1:] - V[h], axis=2).max()
        if centroids is None:  # V[F].mean(axis=1), the same sums without the (m,3,3) copy
            centroids = (V[F[:, 0]] + V[F[:, 1]] + V[F[:, 2]]) / 3
        cand = np.flatnonzero(np.linalg.norm(centroids - V[h], axis=1) <= reach * (1 + 1e-9))
        cand = cand[~fan[cand]]
        fan[cand[_inside(centroids[cand], T, 1e-6 * scale)]] = True
    return fan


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
