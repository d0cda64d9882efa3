"""Point location in a planar triangulation (the dense correspondence of a registration)."""

import numpy as np
import scipy.sparse as sp

from .boundary_loop import boundary_edges
from .errors import MeshError
from .tolerances import INSIDE
from .validate import coerce_mesh

# Points in a grid cell listing more faces than this go to the k-d tree instead.
_GRID_CAP = 48
#: Point-face pairs tested at once for the points of crowded cells.
_CROWDED_PAIRS = 2_000_000
#: A grid cell's faces are tried one at a time for all points at once while more points
#: than this are left (:meth:`PointLocator._cells`), then all at once.
_CELL_LOOP_MIN = 4096


class PointLocator:
    """Point location in a planar triangulation, built once and queried many times.

    A point inside the triangulation gets the face that contains it. A point outside it
    (a disk map's point on the unit circle lies slightly outside the inscribed boundary
    polygon) is snapped to the closest point of the boundary: its face is the boundary
    face owning the closest boundary edge and its barycentric coordinates are those of
    that closest point (so all are >= 0).

    Vectorised throughout: candidate faces come from a uniform grid of about ``m`` cells
    holding every face whose bounding box meets the cell; points in crowded cells or not
    found there get candidates from a k-d tree over the face centroids (the ``k`` nearest);
    the points left are snapped to the boundary, except those on its inner side (never seen
    on sound meshes), which get more k-d candidates and then every face.

    Parameters
    ----------
    uv : (n,2) float64
        Vertex positions of the planar triangulation (e.g. a disk map), positively
        oriented.
    F : (m,3) int64
        Faces.
    """

    def __init__(self, uv, F, _depth=0):
        uv, F = coerce_mesh(uv, F, planar=True)
        self.uv, self.F = uv, F
        m = len(F)
        # Per-face affine inverse: (b1, b2) = Minv @ (x - a); b0 = 1 - b1 - b2.
        A, B, C = uv[F[:, 0]], uv[F[:, 1]], uv[F[:, 2]]
        E1 = B - A
        E2 = C - A
        det = E1[:, 0] * E2[:, 1] - E1[:, 1] * E2[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
        inv[~np.isfinite(inv)] = 0.0
        # Per face, as rows of a (6,m) array (gathered a row at a time, faster than a
        # gather of (m,6) rows): corner 0 and the inverse edge matrix.
        self._aff = np.stack([A[:, 0], A[:, 1], E2[:, 1] * inv, -E2[:, 0] * inv, -E1[:, 1] * inv, E1[:, 0] * inv])
        self._tree = None
        self._edges = None
        self._snapper = None
        # Uniform grid: the faces whose bounding box meets each cell (CSR by cell).
        fmin = np.minimum(np.minimum(A, B), C)  # (m,2) bounding boxes, corner by corner
        fmax = np.maximum(np.maximum(A, B), C)
        lo = fmin.min(axis=0)
        span = np.maximum(fmax.max(axis=0) - lo, 1e-300)
        h = float(np.sqrt(span[0] * span[1] / m))
        if not h > 0:
            h = float(span.max()) / np.sqrt(m)
        g = np.maximum(np.ceil(span / h).astype(np.int64), 1)
        cmin = np.clip(np.floor((fmin - lo) / h).astype(np.int64), 0, g - 1)
        cmax = np.clip(np.floor((fmax - lo) / h).astype(np.int64), 0, g - 1)
        self._cell_faces, self._counts, self._cstart = _cell_lists(cmin, cmax, g)
        self._lo, self._h, self._g = lo, h, g
        # Where the map crowds faces (conformal maps shrink some regions a lot), a finer grid
        # over just the faces of the crowded cells, recursively.
        self._sub = None
        crowded = np.flatnonzero(self._counts > _GRID_CAP)
        if len(crowded) and _depth < 4:
            c = self._counts[crowded]
            rows = np.repeat(self._cstart[crowded], c) + np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
            ids = np.unique(self._cell_faces[rows])
            if len(ids) < 0.5 * m:
                self._sub = PointLocator(uv, F[ids], _depth + 1)
                self._sub_ids = ids

    def _bary(self, x, y, faces):
        """Barycentric coordinates ``(b0, b1, b2)`` of the points ``x, y`` in ``faces`` (any
        shape broadcasting with the points'), unclamped."""
        ax, ay, m0, m1, m2, m3 = self._aff.take(faces, axis=1)
        dx = x - ax
        dy = y - ay
        b1 = m0 * dx + m1 * dy
        b2 = m2 * dx + m3 * dy
        return 1.0 - b1 - b2, b1, b2

    def _try(self, P, idx, cand, face, bary):
        """Best of the candidate faces cand (q,c) for points idx; returns those not inside any."""
        b0, b1, b2 = self._bary(P[idx, 0][:, None], P[idx, 1][:, None], cand)
        score = np.minimum(np.minimum(b0, b1), b2)
        best = np.argmax(score, axis=1)
        rows = np.arange(len(idx))
        ok = score[rows, best] >= -INSIDE
        face[idx[ok]] = cand[rows, best][ok]
        hit = (rows[ok], best[ok])
        bary[idx[ok]] = np.stack([b0[hit], b1[hit], b2[hit]], axis=1)
        return idx[~ok]

    def _grid(self, P, face, bary):
        pc = np.floor((P - self._lo) / self._h).astype(np.int64)
        on_grid = np.all((pc >= 0) & (pc < self._g), axis=1)
        pc = np.clip(pc, 0, self._g - 1)
        pcell = pc[:, 0] * self._g[1] + pc[:, 1]
        cnt = self._counts[pcell]
        if self._sub is not None:
            dense = np.flatnonzero((cnt > _GRID_CAP) & on_grid)
            if len(dense):
                sf = np.full(len(dense), -1, dtype=np.int64)
                sb = np.zeros((len(dense), 3))
                self._sub._grid(P[dense], sf, sb)
                ok = sf >= 0
                face[dense[ok]] = self._sub_ids[sf[ok]]
                bary[dense[ok]] = sb[ok]
        pid = np.flatnonzero((cnt > 0) & (cnt <= _GRID_CAP) & on_grid)
        self._cells(P, pid, pcell, cnt, face, bary)

    def _crowded(self, P, todo, face, bary):
        """Points ``todo`` in crowded grid cells that neither a finer grid nor the k-d
        candidates placed (a large face beside many small ones): every face of their cell,
        in chunks; returns those still not placed. (Else they fell through to a search of
        all faces: the unfold stage at 298K faces, 6K such points, 40 s.)"""
        pc = np.floor((P[todo] - self._lo) / self._h).astype(np.int64)
        on_grid = np.all((pc >= 0) & (pc < self._g), axis=1)
        pc = np.clip(pc, 0, self._g - 1)
        pcell = np.zeros(len(P), dtype=np.int64)
        pcell[todo] = pc[:, 0] * self._g[1] + pc[:, 1]
        cnt = np.zeros(len(P), dtype=np.int64)
        cnt[todo] = np.where(on_grid, self._counts[pcell[todo]], 0)
        dense = todo[cnt[todo] > _GRID_CAP]
        dense = dense[np.argsort(cnt[dense], kind="stable")]
        per = np.cumsum(cnt[dense]) // _CROWDED_PAIRS
        for chunk in np.split(dense, np.flatnonzero(np.diff(per)) + 1) if len(dense) else []:
            self._cells(P, chunk, pcell, cnt, face, bary)
        return todo[face[todo] < 0]

    def _cells(self, P, pid, pcell, cnt, face, bary):
        """Place the points ``pid`` in the first face of their grid cell that holds them.

        While many points are left, the ``j``-th face of every unplaced point's cell is
        tried at once (about half the point-face tests of trying every face: the 298K
        correspondence 0.31 -> 0.24 s); the last few thousand points (and a small query,
        as the unfold stage makes hundreds of) try all their cell's remaining faces in one
        pass."""
        start = self._cstart[pcell[pid]]
        c = cnt[pid]
        todo = np.arange(len(pid))
        j = 0
        while len(todo) > _CELL_LOOP_MIN:
            todo = todo[c[todo] > j]
            if not len(todo):
                return
            f = self._cell_faces[start[todo] + j]
            b0, b1, b2 = self._bary(P[pid[todo], 0], P[pid[todo], 1], f)
            ok = (b0 >= -INSIDE) & (b1 >= -INSIDE) & (b2 >= -INSIDE)
            at = pid[todo[ok]]
            face[at] = f[ok]
            bary[at] = np.stack([b0[ok], b1[ok], b2[ok]], axis=1)
            todo = todo[~ok]
            j += 1
        todo = todo[c[todo] > j]
        if not len(todo):
            return
        n = c[todo] - j  # the faces left in each point's cell, from the j-th on
        pair_pt = np.repeat(pid[todo], n)
        pair_face = self._cell_faces[np.repeat(start[todo] + j - np.cumsum(n) + n, n) + np.arange(len(pair_pt))]
        b0, b1, b2 = self._bary(P[:, 0].take(pair_pt), P[:, 1].take(pair_pt), pair_face)
        hit = np.flatnonzero((b0 >= -INSIDE) & (b1 >= -INSIDE) & (b2 >= -INSIDE))
        if len(hit):
            pts = pair_pt[hit]
            first = hit[np.concatenate(([True], pts[1:] != pts[:-1]))]
            face[pair_pt[first]] = pair_face[first]
            bary[pair_pt[first]] = np.stack([b0[first], b1[first], b2[first]], axis=1)

    def locate(self, P, k=8, hint=None):
        """Face and barycentric coordinates of every query point.

        Parameters
        ----------
        P : (p,2) float64
            Query points.
        k : int, optional
            k-d tree candidates tried for a point the grid did not place.
        hint : (p,c) int64, optional
            Candidate faces to try first for each point (e.g. the faces where the corners
            of a triangle landed, for its centroid).

        Returns
        -------
        face : (p,) int64
            Face containing (or closest to) each point.
        bary : (p,3) float64
            Barycentric coordinates in that face: every entry >= 0, rows sum to 1.
        distance : (p,) float64
            Distance from each point to its located position (0 inside the triangulation).
        """
        P = _query_points(P)
        m, p = len(self.F), len(P)
        face = np.full(p, -1, dtype=np.int64)
        bary = np.zeros((p, 3))
        dist = np.zeros(p)
        if p == 0:
            return face, bary, dist
        if hint is not None:
            self._hinted(P, hint, face, bary)
        else:
            self._grid(P, face, bary)
        todo = np.flatnonzero(face < 0)
        if len(todo):
            if self._tree is None:
                from scipy.spatial import cKDTree  # only when a point misses the grid

                self._tree = cKDTree((self.uv[self.F[:, 0]] + self.uv[self.F[:, 1]] + self.uv[self.F[:, 2]]) / 3.0)
            _, cand = self._tree.query(P[todo], k=min(k, m))
            todo = self._try(P, todo, np.asarray(cand).reshape(len(todo), -1), face, bary)
        if len(todo):
            todo = self._crowded(P, todo, face, bary)
        if len(todo):
            self._outside(P, todo, face, bary, dist)
        bary = np.clip(bary, 0.0, None)
        bary /= bary.sum(axis=1, keepdims=True)
        return face, bary, dist

    def _hinted(self, P, hint, face, bary):
        """Place the points in their hint faces (p,c) where they are inside one, the rest
        by the grid."""
        m, p = len(self.F), len(P)
        hint = np.asarray(hint, dtype=np.int64).reshape(p, -1)
        if hint.size and (hint.min() < 0 or hint.max() >= m):
            raise MeshError(f"hint faces must be in 0..{m - 1}")
        self._try(P, np.arange(p), hint, face, bary)
        rest = np.flatnonzero(face < 0)
        if len(rest):
            sub_f = np.full(len(rest), -1, dtype=np.int64)
            sub_b = np.zeros((len(rest), 3))
            self._grid(P[rest], sub_f, sub_b)
            face[rest], bary[rest] = sub_f, sub_b

    def _outside(self, P, todo, face, bary, dist):
        """Place the points ``todo`` that no candidate face contains: snapped to the closest
        boundary point where they lie outside; those on its inner side (never seen on
        sound meshes) try more k-d candidates, then every face."""
        uv, F = self.uv, self.F
        m = len(F)
        if self._edges is None:
            self._edges = boundary_edges(F)
        E = self._edges
        if len(E) == 0:
            raise MeshError(
                f"{len(todo)} points lie outside a triangulation without boundary, e.g. point "
                f"{int(todo[0])} at {P[todo[0]].tolist()}")
        if self._snapper is None:
            self._snapper = _BoundarySnap(uv, F, E)
        fo, bo, do, outward = self._snapper.snap(P[todo])
        inner = todo[(do > 0) & ~outward]
        for kk in sorted({min(64, m), min(512, m)}):
            if len(inner):
                _, cand = self._tree.query(P[inner], k=kk)
                inner = self._try(P, inner, np.asarray(cand).reshape(len(inner), -1), face, bary)
        chunk = max(1, 2_000_000 // m)
        for s in range(0, len(inner), chunk):
            ids = inner[s:s + chunk]
            self._try(P, ids, np.broadcast_to(np.arange(m), (len(ids), m)), face, bary)
        left = face[todo] < 0
        todo = todo[left]
        face[todo] = fo[left]
        bary[todo] = bo[left]
        dist[todo] = do[left]


def _cell_lists(cmin, cmax, g):
    """The faces meeting each cell of a ``g`` (2,) grid, as CSR by cell: every face spans
    the cells ``cmin..cmax`` (m,2) of its bounding box. Returns ``(faces, counts, starts)``,
    each cell's faces in increasing order (a counting sort: each cell's faces are
    contiguous because the face-cell pairs are made face by face)."""
    m = len(cmin)
    nx = cmax[:, 0] - cmin[:, 0] + 1
    ncell = nx * (cmax[:, 1] - cmin[:, 1] + 1)
    ef = np.repeat(np.arange(m), ncell)
    loc = np.arange(len(ef)) - np.repeat(np.cumsum(ncell) - ncell, ncell)
    nxe = nx[ef]
    cell = (cmin[ef, 0] + loc % nxe) * g[1] + cmin[ef, 1] + loc // nxe
    cells = int(g[0] * g[1])
    # scipy's COO -> CSR conversion is a stable counting sort by row (here: by cell)
    grid = sp.csr_matrix((np.ones(len(ef), dtype=np.int8), (cell, ef)), shape=(cells, m))
    counts = np.diff(grid.indptr).astype(np.int64)
    return grid.indices.astype(np.int64), counts, grid.indptr[:-1].astype(np.int64)


def _query_points(P):
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 2:
        raise MeshError(f"query points must be (p,2) float, got shape {P.shape}")
    finite = np.isfinite(P).all(axis=1)
    if not finite.all():
        bad = int(np.argmax(~finite))
        raise MeshError(f"query point {bad} is not finite: {P[bad].tolist()}")
    return P


def locate_points(uv, F, P, *, k=8):
    """Face and barycentric coordinates of every query point in a planar triangulation.

    One-off wrapper of :class:`PointLocator` (build it once to query several point sets).

    Parameters
    ----------
    uv : (n,2) float64
        Vertex positions of the planar triangulation, positively oriented.
    F : (m,3) int64
        Faces.
    P : (p,2) float64
        Query points.
    k : int, optional
        k-d tree candidates tried for a point the grid did not place.

    Returns
    -------
    face : (p,) int64
    bary : (p,3) float64
        Every entry >= 0, rows sum to 1.
    distance : (p,) float64
        0 inside the triangulation; outside, the distance to the boundary point it was
        snapped to.
    """
    return PointLocator(uv, F).locate(P, k=k)


def _snap_to_boundary(uv, F, E, Q):
    """Closest point on the boundary edges E (mesh on their left) for every point of Q.

    Returns (face, bary, distance, outward): ``outward`` tells whether the point lies on the
    outer side of the boundary there (sign against the edge normal, or at a corner against
    the sum of the two edge normals), i.e. outside the triangulation. One-off form of
    :class:`_BoundarySnap`.
    """
    return _BoundarySnap(uv, F, E).snap(Q)


class _BoundarySnap:
    """The boundary edges E (k,2) of a planar triangulation, ready to snap points to:
    the face and corner owning each edge, a k-d tree of the edge midpoints and the outward
    normals, built once (a locator snaps again and again: the unfold stage calls it
    hundreds of times, each a sort of all 3m face edges when it was built per call)."""

    def __init__(self, uv, F, E):
        n = int(F.max()) + 1
        # the owner of each boundary edge among the faces with two boundary corners
        on_b = np.zeros(n, dtype=bool)
        on_b[E.ravel()] = True
        near = np.flatnonzero(on_b[F].sum(axis=1) >= 2)
        Fb = F[near]
        m = len(Fb)
        ekey = np.concatenate([Fb[:, 0] * n + Fb[:, 1], Fb[:, 1] * n + Fb[:, 2], Fb[:, 2] * n + Fb[:, 0]])
        order = np.argsort(ekey)
        pos = order[np.searchsorted(ekey, E[:, 0] * n + E[:, 1], sorter=order)]
        self.E = E
        self.efaces = near[pos % m]
        self.ecorner = pos // m  # edge (c, c+1 mod 3) of the face
        self.a = uv[E[:, 0]]
        self.d = uv[E[:, 1]] - self.a
        L2 = np.einsum("ij,ij->i", self.d, self.d)
        L2[L2 == 0] = 1.0
        self.L2 = L2
        # Candidate edges: nearest by midpoint, exact segment distance; enough candidates that
        # an edge whose midpoint is farther than (best distance + half the longest edge) cannot win.
        self.half = 0.5 * float(np.sqrt(L2.max()))
        from scipy.spatial import cKDTree  # imported here: scipy.spatial is slow to import

        self.tree = cKDTree(self.a + 0.5 * self.d)
        # Outward normals (the mesh is on the left of each edge), summed at corners.
        self.nrm = np.c_[self.d[:, 1], -self.d[:, 0]] / np.sqrt(L2)[:, None]
        self.by_end = np.full(n, -1, dtype=np.int64)
        self.by_end[E[:, 1]] = np.arange(len(E))
        self.by_start = np.full(n, -1, dtype=np.int64)
        self.by_start[E[:, 0]] = np.arange(len(E))

    def snap(self, Q):
        """(face, bary, distance, outward) of the closest boundary point to each of Q (q,2)."""
        best_e, best_t, best_d = self._closest(Q)
        E, a, d, nrm = self.E, self.a, self.d, self.nrm
        face = self.efaces[best_e]
        c = self.ecorner[best_e]
        bary = np.zeros((len(Q), 3))
        rows = np.arange(len(Q))
        bary[rows, c] = 1.0 - best_t
        bary[rows, (c + 1) % 3] = best_t
        N = nrm[best_e].copy()
        at0 = best_t <= 0.0
        at1 = best_t >= 1.0
        prev = self.by_end[E[best_e[at0], 0]]
        N[at0] += np.where((prev >= 0)[:, None], nrm[np.maximum(prev, 0)], 0.0)
        nxt = self.by_start[E[best_e[at1], 1]]
        N[at1] += np.where((nxt >= 0)[:, None], nrm[np.maximum(nxt, 0)], 0.0)
        cp = a[best_e] + best_t[:, None] * d[best_e]
        outward = np.einsum("ij,ij->i", Q - cp, N) > 0
        return face, bary, best_d, outward

    def _closest(self, Q):
        a, d, L2, nE = self.a, self.d, self.L2, len(self.E)
        k = min(8, nE)
        todo = np.arange(len(Q))
        best_e = np.zeros(len(Q), dtype=np.int64)
        best_t = np.zeros(len(Q))
        best_d = np.full(len(Q), np.inf)
        while len(todo):
            dk, cand = self.tree.query(Q[todo], k=k)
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
            if k >= nE:
                break
            unsure = dk[:, -1] <= best_d[todo] + self.half
            todo = todo[unsure]
            k = min(k * 4, nE)
        return best_e, best_t, best_d
