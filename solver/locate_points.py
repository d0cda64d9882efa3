"""Point location in a planar triangulation (the dense correspondence of a registration)."""

import numpy as np
from scipy.spatial import cKDTree

from .boundary_loop import boundary_edges
from .errors import MeshError

# Barycentric slack accepted as "inside" (points on an edge or at a vertex land in
# either neighbour; the clamped coordinates then agree to rounding).
_INSIDE_TOL = 1e-10


def locate_points(uv, F, P, *, k=8):
    """Face and barycentric coordinates of every query point in a planar triangulation.

    A point inside the triangulation gets the face that contains it. A point outside it
    (a disk map's point on the unit circle lies slightly outside the inscribed boundary
    polygon) is snapped to the closest point of the boundary: its face is the boundary
    face owning the closest boundary edge and its barycentric coordinates are those of
    that closest point (clamped, so all are >= 0).

    Vectorised: candidate faces come from a uniform grid of about ``m`` cells holding every
    face whose bounding box meets the cell; points in crowded cells and points not found
    there get candidates from a k-d tree over the face centroids (the ``k`` nearest, then
    more); points outside every face are snapped to the boundary (a point inside the
    boundary polygon that all of this missed is checked against every face).

    Parameters
    ----------
    uv : (n,2) float64
        Vertex positions of the planar triangulation (e.g. a disk map), positively
        oriented.
    F : (m,3) int64
        Faces.
    P : (p,2) float64
        Query points.
    k : int, optional
        Candidate faces tried first per point.

    Returns
    -------
    face : (p,) int64
        Face containing (or closest to) each point.
    bary : (p,3) float64
        Barycentric coordinates in that face: every entry >= 0, rows sum to 1.
    distance : (p,) float64
        Distance from each point to its located position (0 inside the triangulation).
    """
    uv = np.asarray(uv, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    P = np.asarray(P, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise MeshError(f"uv must be (n,2) float, got shape {uv.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise MeshError(f"F must be (m,3) int with m >= 1, got shape {F.shape}")
    if P.ndim != 2 or P.shape[1] != 2:
        raise MeshError(f"query points must be (p,2) float, got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        bad = int(np.argmax(~np.all(np.isfinite(P), axis=1)))
        raise MeshError(f"query point {bad} is not finite: {P[bad].tolist()}")

    m = len(F)
    p = len(P)
    face = np.full(p, -1, dtype=np.int64)
    bary = np.zeros((p, 3))
    dist = np.zeros(p)
    if p == 0:
        return face, bary, dist

    # Per-face affine inverse: bary_1,2 = Minv @ (x - a); bary_0 = 1 - bary_1 - bary_2.
    A = uv[F[:, 0]]
    E1 = uv[F[:, 1]] - A
    E2 = uv[F[:, 2]] - A
    det = E1[:, 0] * E2[:, 1] - E1[:, 1] * E2[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
    inv[~np.isfinite(inv)] = 0.0
    Minv = np.empty((m, 2, 2))
    Minv[:, 0, 0] = E2[:, 1] * inv
    Minv[:, 0, 1] = -E2[:, 0] * inv
    Minv[:, 1, 0] = -E1[:, 1] * inv
    Minv[:, 1, 1] = E1[:, 0] * inv
    centroid = (A + uv[F[:, 1]] + uv[F[:, 2]]) / 3.0

    def bary_of(pts, faces):
        d = pts - A[faces]
        M = Minv[faces]
        b1 = M[..., 0, 0] * d[..., 0] + M[..., 0, 1] * d[..., 1]
        b2 = M[..., 1, 0] * d[..., 0] + M[..., 1, 1] * d[..., 1]
        return np.stack([1.0 - b1 - b2, b1, b2], axis=-1)

    def try_candidates(idx, cand):
        # idx (q,) point ids, cand (q,c) face ids; keeps the candidate with the largest
        # smallest barycentric coordinate, accepts it if that is >= -tol.
        B = bary_of(P[idx][:, None, :], cand)
        score = B.min(axis=2)
        best = np.argmax(score, axis=1)
        rows = np.arange(len(idx))
        ok = score[rows, best] >= -_INSIDE_TOL
        face[idx[ok]] = cand[rows, best][ok]
        bary[idx[ok]] = B[rows, best][ok]
        return idx[~ok]

    todo = _grid_candidates(uv, F, P, bary_of, face, bary)
    tree = None
    if len(todo):
        tree = cKDTree(centroid)
        _, cand = tree.query(P[todo], k=min(k, m))
        todo = try_candidates(todo, np.asarray(cand).reshape(len(todo), -1))
    if len(todo):
        E = boundary_edges(F)
        if len(E) == 0:
            raise MeshError(
                f"{len(todo)} points lie outside a triangulation without boundary, e.g. point "
                f"{int(todo[0])} at {P[todo[0]].tolist()}")
        # Points inside the boundary polygon that the first candidates missed (rare): more
        # candidates, then every face. Points outside it: the closest boundary point.
        fo, bo, do, outward = _snap_to_boundary(uv, F, E, P[todo])
        inner = todo[(do > 0) & ~outward]
        for kk in sorted({min(64, m), min(512, m)}):
            if len(inner):
                _, cand = tree.query(P[inner], k=kk)
                inner = try_candidates(inner, np.asarray(cand).reshape(len(inner), -1))
        chunk = max(1, 2_000_000 // m)
        for s in range(0, len(inner), chunk):
            try_candidates(inner[s:s + chunk], np.broadcast_to(np.arange(m), (len(inner[s:s + chunk]), m)))
        left = face[todo] < 0
        todo, fo, bo, do = todo[left], fo[left], bo[left], do[left]
        face[todo] = fo
        bary[todo] = bo
        dist[todo] = do

    bary = np.clip(bary, 0.0, None)
    bary /= bary.sum(axis=1, keepdims=True)
    return face, bary, dist


_GRID_CAP = 48  # points in a cell listing more faces than this go to the k-d tree


def _grid_candidates(uv, F, P, bary_of, face, bary):
    """Locate points with a uniform grid; fills face/bary, returns the unresolved ids."""
    m = len(F)
    lo = uv.min(axis=0)
    span = np.maximum(uv.max(axis=0) - lo, 1e-300)
    h = float(np.sqrt(span[0] * span[1] / max(m, 1)))
    if not h > 0:
        h = float(span.max()) / max(np.sqrt(m), 1.0)
    g = np.maximum(np.ceil(span / h).astype(np.int64), 1)
    T = uv[F]
    cmin = np.clip(np.floor((T.min(axis=1) - lo) / h).astype(np.int64), 0, g - 1)
    cmax = np.clip(np.floor((T.max(axis=1) - lo) / h).astype(np.int64), 0, g - 1)
    nx = cmax[:, 0] - cmin[:, 0] + 1
    ny = cmax[:, 1] - cmin[:, 1] + 1
    ncell = nx * ny
    ef = np.repeat(np.arange(m), ncell)
    start = np.cumsum(ncell) - ncell
    loc = np.arange(len(ef)) - np.repeat(start, ncell)
    ci = cmin[ef, 0] + loc % nx[ef]
    cj = cmin[ef, 1] + loc // nx[ef]
    cell = ci * g[1] + cj
    order = np.argsort(cell, kind="stable")
    cell_faces = ef[order]
    counts = np.bincount(cell, minlength=int(g[0] * g[1]))
    cstart = np.cumsum(counts) - counts

    pc = np.floor((P - lo) / h).astype(np.int64)
    outside_grid = np.any((pc < 0) | (pc >= g), axis=1)
    pc = np.clip(pc, 0, g - 1)
    pcell = pc[:, 0] * g[1] + pc[:, 1]
    cnt = counts[pcell]
    use = (cnt > 0) & (cnt <= _GRID_CAP) & ~outside_grid
    pid = np.flatnonzero(use)
    c = cnt[pid]
    pair_pt = np.repeat(pid, c)
    pstart = np.cumsum(c) - c
    off = np.arange(len(pair_pt)) - np.repeat(pstart, c)
    pair_face = cell_faces[np.repeat(cstart[pcell[pid]], c) + off]
    B = bary_of(P[pair_pt], pair_face)
    ok = B.min(axis=1) >= -_INSIDE_TOL
    hit = np.flatnonzero(ok)
    if len(hit):
        pts = pair_pt[hit]
        first = hit[np.r_[True, pts[1:] != pts[:-1]]]
        face[pair_pt[first]] = pair_face[first]
        bary[pair_pt[first]] = B[first]
    return np.flatnonzero(face < 0)


def _snap_to_boundary(uv, F, E, Q):
    """Closest point on the boundary edges E (mesh on their left) for every point of Q.

    Returns (face, bary, distance, outward): ``outward`` tells whether the point lies on the
    outer side of the boundary there (sign against the edge normal, or at a corner against
    the sum of the two edge normals), i.e. outside the triangulation.
    """
    # Face owning each directed boundary edge, and the corners of the edge in it.
    m = len(F)
    n = int(F.max()) + 1
    ekey = np.concatenate([F[:, 0] * n + F[:, 1], F[:, 1] * n + F[:, 2], F[:, 2] * n + F[:, 0]])
    order = np.argsort(ekey)
    pos = order[np.searchsorted(ekey, E[:, 0] * n + E[:, 1], sorter=order)]
    efaces = pos % m
    ecorner = pos // m  # edge (c, c+1 mod 3) of the face
    a = uv[E[:, 0]]
    d = uv[E[:, 1]] - a
    L2 = np.einsum("ij,ij->i", d, d)
    L2[L2 == 0] = 1.0
    # Candidate edges: nearest by midpoint, exact segment distance; enough candidates that
    # an edge whose midpoint is farther than (best distance + half the longest edge) cannot win.
    mid = a + 0.5 * d
    half = 0.5 * float(np.sqrt(L2.max()))
    tree = cKDTree(mid)
    k = min(8, len(E))
    todo = np.arange(len(Q))
    best_e = np.zeros(len(Q), dtype=np.int64)
    best_t = np.zeros(len(Q))
    best_d = np.full(len(Q), np.inf)
    while len(todo):
        dk, cand = tree.query(Q[todo], k=k)
        dk = np.asarray(dk).reshape(len(todo), -1)
        cand = np.asarray(cand).reshape(len(todo), -1)
        t = np.einsum("qcj,qcj->qc", Q[todo][:, None, :] - a[cand], d[cand]) / L2[cand]
        t = np.clip(t, 0.0, 1.0)
        cp = a[cand] + t[..., None] * d[cand]
        dd = np.linalg.norm(Q[todo][:, None, :] - cp, axis=2)
        j = np.argmin(dd, axis=1)
        rows = np.arange(len(todo))
        best_e[todo] = cand[rows, j]
        best_t[todo] = t[rows, j]
        best_d[todo] = dd[rows, j]
        if k >= len(E):
            break
        unsure = dk[:, -1] <= best_d[todo] + half
        todo = todo[unsure]
        k = min(k * 4, len(E))
    face = efaces[best_e]
    c = ecorner[best_e]
    bary = np.zeros((len(Q), 3))
    rows = np.arange(len(Q))
    bary[rows, c] = 1.0 - best_t
    bary[rows, (c + 1) % 3] = best_t
    # Outward normals (the mesh is on the left of each edge), summed at corners.
    nrm = np.c_[d[:, 1], -d[:, 0]] / np.sqrt(L2)[:, None]
    by_end = np.full(n, -1, dtype=np.int64)
    by_end[E[:, 1]] = np.arange(len(E))
    by_start = np.full(n, -1, dtype=np.int64)
    by_start[E[:, 0]] = np.arange(len(E))
    N = nrm[best_e].copy()
    at0 = best_t <= 0.0
    at1 = best_t >= 1.0
    prev = by_end[E[best_e[at0], 0]]
    N[at0] += np.where((prev >= 0)[:, None], nrm[np.maximum(prev, 0)], 0.0)
    nxt = by_start[E[best_e[at1], 1]]
    N[at1] += np.where((nxt >= 0)[:, None], nrm[np.maximum(nxt, 0)], 0.0)
    cp = a[best_e] + best_t[:, None] * d[best_e]
    outward = np.einsum("ij,ij->i", Q - cp, N) > 0
    return face, bary, best_d, outward
