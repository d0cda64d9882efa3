"""Closest points on a triangle mesh (the fit method's correspondences, docs/math.md section 11)."""

import numpy as np

from .errors import MeshError
from .vertex_faces import faces_at, vertex_faces


def closest_point_barycentric(P, A, B, C):
    """Barycentric coordinates of the closest point of triangle (A, B, C) to each point P.

    The closest point of the plane is clamped into the triangle by the region it falls in
    (Ericson, Real-Time Collision Detection, 5.1.5).

    Parameters
    ----------
    P, A, B, C : (p,3) float64

    Returns
    -------
    bary : (p,3) float64
        Non-negative, rows sum to 1.
    """
    ab, ac, ap = B - A, C - A, P - A
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = P - B
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = P - C
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        v = np.where(den != 0, vb / den, 1 / 3)
        w = np.where(den != 0, vc / den, 1 / 3)
        t_ab = np.clip(d1 / (d1 - d3), 0, 1)
        t_ac = np.clip(d2 / (d2 - d6), 0, 1)
        t_bc = np.clip((d4 - d3) / ((d4 - d3) + (d5 - d6)), 0, 1)
    bary = np.column_stack([1 - v - w, v, w])
    # From the least to the most specific region: later assignments win.
    regions = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), lambda s: np.column_stack([0 * s, 1 - t_bc[s], t_bc[s]])),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), lambda s: np.column_stack([1 - t_ac[s], 0 * s, t_ac[s]])),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), lambda s: np.column_stack([1 - t_ab[s], t_ab[s], 0 * s])),
        ((d6 >= 0) & (d5 <= d6), lambda s: np.tile([0.0, 0.0, 1.0], (len(s), 1))),
        ((d3 >= 0) & (d4 <= d3), lambda s: np.tile([0.0, 1.0, 0.0], (len(s), 1))),
        ((d1 <= 0) & (d2 <= 0), lambda s: np.tile([1.0, 0.0, 0.0], (len(s), 1))),
    ]
    for mask, value in regions:
        s = np.flatnonzero(mask)
        if len(s):
            bary[s] = value(s)
    bary = np.clip(np.nan_to_num(bary, nan=1 / 3), 0, None)
    return bary / bary.sum(axis=1, keepdims=True)


class ClosestPoints:
    """Closest points on a triangle mesh for points near it, built once and queried often.

    Candidates of a query point are the faces around its ``k`` nearest mesh vertices, which
    holds the closest point whenever the point is nearer the surface than about an edge
    length (the fit's templates are; a point far away gets a near, not always the nearest,
    surface point).

    Parameters
    ----------
    V : (n,3) float64
    F : (m,3) int64
        All of the mesh's faces, or some of them (then only their vertices are searched).
    k : int
        Nearest vertices whose faces are tried.
    """

    def __init__(self, V, F, k=2):
        from scipy.spatial import cKDTree  # slow to import; only the fit and the carry need it

        self.V = np.asarray(V, dtype=np.float64)
        self.F = np.asarray(F, dtype=np.int64)
        if self.V.ndim != 2 or self.V.shape[1] != 3 or self.F.ndim != 2 or self.F.shape[1] != 3:
            raise MeshError(f"need V (n,3) and F (m,3), got shapes {self.V.shape} and {self.F.shape}")
        corners = self.F.ravel()
        # the tree holds the vertices of F only (F may be some of a mesh's faces)
        used = np.unique(corners)
        self._used = None if len(used) == len(self.V) else used
        self.k = min(int(k), len(used))
        self.tree = cKDTree(self.V if self._used is None else self.V[used])
        self._vf, self._start = vertex_faces(self.F, len(self.V))

    def query(self, Q):
        """Face, barycentric coordinates and distance of the closest point of every query point.

        Parameters
        ----------
        Q : (q,3) float64

        Returns
        -------
        face : (q,) int64
        bary : (q,3) float64
        dist : (q,) float64
        """
        Q = np.asarray(Q, dtype=np.float64)
        if len(Q) == 0:
            return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0)
        _, near = self.tree.query(Q, k=self.k)
        near = np.asarray(near).reshape(len(Q), -1).ravel()
        if self._used is not None:
            near = self._used[near]
        count = self._start[near + 1] - self._start[near]
        owner = np.repeat(np.repeat(np.arange(len(Q)), self.k), count)
        cand = faces_at(self._vf, self._start, near)
        T = self.V[self.F[cand]]
        bary = closest_point_barycentric(Q[owner], T[:, 0], T[:, 1], T[:, 2])
        dist = np.linalg.norm(np.einsum("ij,ijk->ik", bary, T) - Q[owner], axis=1)
        order = np.lexsort((dist, owner))
        first = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
        return cand[first], bary[first], dist[first]


class ClosestLoopPoints:
    """Closest points on a closed polygon (a mesh's boundary loop), built once, queried often.

    Every edge is sampled at spacing at most the median edge length ``h``; a query point's
    candidate edges are those of its ``k`` nearest samples, and of every sample within
    ``d + h / 2`` when those do not reach that far (``d`` the distance found): the edge
    holding the closest point has a sample within ``h / 2`` of it, so the answer is exact.

    Parameters
    ----------
    V : (n,3) float64
    loop : (l,) int64
        The polygon's vertices in order (edge ``i`` joins ``loop[i]`` and ``loop[i + 1]``,
        the last the first).
    k : int
        Nearest samples tried first.
    """

    def __init__(self, V, loop, k=6):
        from scipy.spatial import cKDTree

        V = np.asarray(V, dtype=np.float64)
        self.loop = np.asarray(loop, dtype=np.int64)
        if len(self.loop) < 2:
            raise MeshError(f"a loop needs at least 2 vertices, got {len(self.loop)}")
        self.A, self.B = V[self.loop], V[np.roll(self.loop, -1)]
        length = np.linalg.norm(self.B - self.A, axis=1)
        self.h = float(np.median(length)) or float(length.max()) or 1.0
        pieces = np.maximum(np.ceil(length / self.h).astype(np.int64), 1)
        self.owner = np.repeat(np.arange(len(length)), pieces)
        t = (np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces) + 0.5) / pieces[self.owner]
        self.tree = cKDTree(self.A[self.owner] + t[:, None] * (self.B - self.A)[self.owner])
        self.k = min(int(k), len(self.owner))

    def _best(self, Q, qi, edges):
        """For query rows ``qi`` and candidate edges ``edges`` (pairs), the best per row."""
        A, AB = self.A[edges], self.B[edges] - self.A[edges]
        s = np.clip(np.einsum("ij,ij->i", Q[qi] - A, AB) / np.maximum((AB ** 2).sum(axis=1), 1e-300), 0, 1)
        P = A + s[:, None] * AB
        d = np.linalg.norm(P - Q[qi], axis=1)
        order = np.lexsort((d, qi))
        first = order[np.r_[True, qi[order][1:] != qi[order][:-1]]]
        return qi[first], edges[first], s[first], P[first], d[first]

    def query(self, Q):
        """Edge, position along it and the closest point of every query point.

        Parameters
        ----------
        Q : (q,3) float64

        Returns
        -------
        edge : (q,) int64
            Index into ``loop`` of the edge's first vertex.
        s : (q,) float64
            In [0, 1]: the closest point is ``(1 - s) V[loop[edge]] + s V[loop[edge + 1]]``.
        point : (q,3) float64
        """
        Q = np.asarray(Q, dtype=np.float64)
        dk, j = self.tree.query(Q, k=self.k)
        dk, j = np.asarray(dk).reshape(len(Q), -1), np.asarray(j).reshape(len(Q), -1)
        qi = np.repeat(np.arange(len(Q)), j.shape[1])
        _, edge, s, P, d = self._best(Q, qi, self.owner[j.ravel()])
        short = np.flatnonzero(dk[:, -1] < d + self.h / 2)  # a nearer edge may lie beyond the k samples
        if len(short):
            near = self.tree.query_ball_point(Q[short], d[short] + self.h / 2)
            rows = np.repeat(short, [len(x) for x in near])
            cand = self.owner[np.concatenate([np.asarray(x, dtype=np.int64) for x in near])]
            r, e2, s2, P2, _ = self._best(Q, np.r_[rows, short], np.r_[cand, edge[short]])
            edge[r], s[r], P[r] = e2, s2, P2
        return edge, s, P
