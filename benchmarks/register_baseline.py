"""What a user gets without LCD: a similarity fit on the landmarks, then the closest point.

Used by benchmarks/bench_register.py and tests/test_register.py as the bar the
registration must meet. Not part of the solver, and it imports nothing from it
(benchmarks/bench_peers.py runs it in the peers' environment, which has no solver): its
similarity and closest point on a triangle are its own, and tests/test_closest_points.py
checks the solver's closest point against this one.
"""

import numpy as np
from scipy.spatial import cKDTree


def umeyama(src, dst):
    """Least-squares similarity `dst ~ s R src + t` (Umeyama 1991).

    Parameters
    ----------
    src, dst : (k,3) float64
        Corresponding points.

    Returns
    -------
    s : float
    R : (3,3) float64, a rotation (det +1)
    t : (3,) float64
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - ms, dst - md
    cov = xd.T @ xs / len(src)
    U, S, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    var = (xs ** 2).sum() / len(src)
    s = float(np.trace(np.diag(S) @ D) / var)
    t = md - s * R @ ms
    return s, R, t


def closest_point_on_triangles(Q, A, B, C):
    """Exact closest point of each Q[i] on triangle (A[i], B[i], C[i]) (Ericson 5.1.5).

    Parameters
    ----------
    Q, A, B, C : (..., 3) float64

    Returns
    -------
    P : (..., 3) float64
    """
    ab = B - A
    ac = C - A
    ap = Q - A
    d1 = np.einsum("...j,...j->...", ab, ap)
    d2 = np.einsum("...j,...j->...", ac, ap)
    bp = Q - B
    d3 = np.einsum("...j,...j->...", ab, bp)
    d4 = np.einsum("...j,...j->...", ac, bp)
    cp = Q - C
    d5 = np.einsum("...j,...j->...", ab, cp)
    d6 = np.einsum("...j,...j->...", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        v = vb / den
        w = vc / den
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    P = A + v[..., None] * ab + w[..., None] * ac  # interior by default
    # Order matters: later assignments win, so go from least to most specific region.
    m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    P = np.where(m[..., None], B + t_bc[..., None] * (C - B), P)
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    P = np.where(m[..., None], A + t_ac[..., None] * ac, P)
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    P = np.where(m[..., None], A + t_ab[..., None] * ab, P)
    m = (d6 >= 0) & (d5 <= d6)
    P = np.where(m[..., None], C, P)
    m = (d3 >= 0) & (d4 <= d3)
    P = np.where(m[..., None], B, P)
    m = (d1 <= 0) & (d2 <= 0)
    P = np.where(m[..., None], A, P)
    return P


def closest_points(V, F, Q, k=16):
    """Exact closest point of every query point on a triangle mesh.

    Candidates are the faces with the nearest centroids; a point is re-queried with more
    candidates until no unvisited face could be closer (centroid farther than the best
    distance plus the largest centroid-to-corner radius). The few faces far larger than the
    rest (the fans closing eye and mouth holes), whose radius would make that bound useless,
    are tested against every point instead.

    Returns
    -------
    P : (q,3) float64, face : (q,) int64, dist : (q,) float64
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    Q = np.asarray(Q, dtype=np.float64)
    T = V[F]
    cen = T.mean(axis=1)
    r = np.linalg.norm(T - cen[:, None, :], axis=2).max(axis=1)
    big = r > _BIG_RADIUS * np.median(r)
    if big.sum() > _BIG_MAX:
        big[:] = False
    small = np.flatnonzero(~big)
    P, face, dist = _closest_by_centroids(T[small], cen[small], r[small], Q, k)
    face = small[face]
    for f in np.flatnonzero(big):
        cp = closest_point_on_triangles(Q, T[f, 0], T[f, 1], T[f, 2])
        d = np.linalg.norm(cp - Q, axis=1)
        better = d < dist
        P[better], face[better], dist[better] = cp[better], f, d[better]
    return P, face, dist


#: closest_points: faces of radius above this many times the median are tested against
#: every point (when there are at most _BIG_MAX of them).
_BIG_RADIUS = 4.0
_BIG_MAX = 1024


def _closest_by_centroids(T, cen, r, Q, k):
    """Closest points on faces ``T`` (centroids ``cen``, centroid-to-corner radii ``r``).

    The k nearest centroids give an upper bound ``d`` on each point's distance; a face can
    be closer only if its centroid is within ``d + r`` of the point, and those are tested.
    """
    rad = float(r.max())
    tree = cKDTree(cen)
    _, cand = tree.query(Q, k=min(k, len(T)))
    cand = np.asarray(cand).reshape(len(Q), -1)
    q = np.broadcast_to(Q[:, None, :], cand.shape + (3,))
    d = np.linalg.norm(closest_point_on_triangles(q, T[cand, 0], T[cand, 1], T[cand, 2]) - q, axis=2)
    bound = d.min(axis=1) + rad
    P = np.zeros_like(Q)
    face = np.zeros(len(Q), dtype=np.int64)
    dist = np.full(len(Q), np.inf)
    for chunk in np.array_split(np.arange(len(Q)), max(1, len(Q) // 4096)):
        balls = tree.query_ball_point(Q[chunk], bound[chunk] * (1 + 1e-12))
        n = np.fromiter((len(x) for x in balls), dtype=np.int64, count=len(chunk))
        who = np.repeat(chunk, n)
        f = np.fromiter((j for x in balls for j in x), dtype=np.int64, count=int(n.sum()))
        near = np.linalg.norm(Q[who] - cen[f], axis=1) - r[f] <= bound[who] - rad + 1e-9 * rad
        who, f = who[near], f[near]
        cp = closest_point_on_triangles(Q[who], T[f, 0], T[f, 1], T[f, 2])
        dd = np.linalg.norm(cp - Q[who], axis=1)
        order = np.lexsort((dd, who))  # by point, nearest first
        first = order[np.r_[0, np.flatnonzero(np.diff(who[order])) + 1]]
        P[who[first]], face[who[first]], dist[who[first]] = cp[first], f[first], dd[first]
    return P, face, dist


def closest_point_baseline(V_s, V_t, F_t, lm_s, lm_t):
    """Similarity fit of the source landmarks onto the target's, then closest target point.

    Parameters
    ----------
    V_s : (n_s,3) float64
        Source vertices.
    V_t : (n_t,3) float64, F_t : (m_t,3) int64
        Target mesh.
    lm_s, lm_t : (k,3) float64
        Landmark positions on source and target.

    Returns
    -------
    P : (n_s,3) float64
        Where each source vertex lands on the target surface.
    """
    s, R, t = umeyama(lm_s, lm_t)
    X = s * np.asarray(V_s) @ R.T + t
    P, _, _ = closest_points(V_t, F_t, X)
    return P
