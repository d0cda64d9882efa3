"""Point location for millions of points in a planar triangulation (docs/math.md section 13).

:class:`~solver.locate_points.PointLocator` is built for one query per mesh vertex; a
texture bake asks for one per texture sample (16 million for a 2048 x 2048 bake with 2 x 2
samples). :class:`RasterLocator` rasterises the triangulation once into a face-id grid
(:func:`solver.rasterize.rasterize_ids`: each cell holds the face containing its centre),
so a query is a cell lookup and one barycentric test; a point whose cell's face does not
contain it (near an edge, or where faces are smaller than cells, as near the rim of a
conformal disk map) walks to the neighbour across the edge of its most negative barycentric
coordinate, a few steps at most; the few points left (outside the triangulation, or walks
that did not arrive) go to :class:`~solver.locate_points.PointLocator`, which also snaps
points outside onto the boundary.
"""

import numpy as np

from .errors import MeshError
from .locate_points import PointLocator
from .rasterize import rasterize_ids
from .tolerances import INSIDE_SAMPLE

#: Walking steps tried before a point goes to the exact locator.
WALK_STEPS = 12


def face_adjacency(F):
    """The face across each edge.

    Parameters
    ----------
    F : (m,3) int64
        Consistently oriented faces.

    Returns
    -------
    adj : (m,3) int64
        ``adj[f, k]`` is the face sharing the edge opposite corner ``k`` of face ``f``
        (the edge ``F[f, k+1], F[f, k+2]``), or -1 on the boundary.
    """
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    n = int(F.max()) + 1 if m else 0
    a = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    b = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    key = a * n + b
    rev = b * n + a
    order = np.argsort(key)
    pos = np.searchsorted(key, rev, sorter=order)
    pos = np.minimum(pos, len(key) - 1)
    hit = key[order[pos]] == rev
    other = np.where(hit, order[pos] % max(m, 1), -1)
    return other.reshape(3, m).T.copy()


class RasterLocator:
    """Face and barycentric coordinates of many points in a planar triangulation.

    Parameters
    ----------
    uv : (n,2) float64
        Vertex positions of the triangulation (e.g. a disk map), positively oriented.
    F : (m,3) int64
        Faces.
    resolution : int, optional
        Cells along the longer side of the grid; default ``clip(16 sqrt(m), 512, 4096)``
        (about 16 cells per face edge where faces are evenly spread, so a face near the
        rim of a disk map, thousands of times smaller, is a short walk away).
    """

    def __init__(self, uv, F, resolution=None):
        uv = np.asarray(uv, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64)
        if uv.ndim != 2 or uv.shape[1] != 2:
            raise MeshError(f"uv must be (n,2) float, got shape {uv.shape}")
        if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
            raise MeshError(f"F must be (m,3) int with m >= 1, got shape {F.shape}")
        self.uv, self.F = uv, F
        m = len(F)
        if resolution is None:
            resolution = int(np.clip(16 * np.sqrt(m), 512, 4096))
        lo = uv[F].min(axis=(0, 1))
        span = np.maximum(uv[F].max(axis=(0, 1)) - lo, 1e-300)
        self._h = float(span.max()) / int(resolution)
        # One empty cell all round: a point off the grid is clamped into a border cell,
        # which no face contains whole, so it is always checked.
        self._lo = lo - self._h
        self._shape = (int(np.ceil(span[1] / self._h)) + 2, int(np.ceil(span[0] / self._h)) + 2)
        # Cell (i, j) holds f >= 0 when all four of its corners lie in face f (then so does
        # the whole cell: faces are convex), else -2 - f for the face f containing its
        # centre (to be checked), else -1 (centre outside the triangulation).
        T = (uv[F] - self._lo) / self._h
        gy, gx = self._shape
        centre = rasterize_ids(T, gx, gy)
        corner = rasterize_ids(T, gx + 1, gy + 1, offset=(0.0, 0.0))
        c = corner[:-1, :-1]
        inside = (c >= 0) & (c == corner[1:, :-1]) & (c == corner[:-1, 1:]) & (c == corner[1:, 1:])
        self._grid = np.where(inside, c, np.where(centre >= 0, -2 - centre, -1)).astype(np.int32)
        self.interior_share = float(np.count_nonzero(inside)) / max(np.count_nonzero(centre >= 0), 1)
        # Per face, as columns (1-D takes are several times faster than row gathers):
        # corner 0, then the inverse of the edge matrix (b1, b2 from x - corner 0).
        A = uv[F[:, 0]]
        E1, E2 = uv[F[:, 1]] - A, uv[F[:, 2]] - A
        det = E1[:, 0] * E2[:, 1] - E1[:, 1] * E2[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(det != 0, 1.0 / det, 0.0)
        self._aff = [np.ascontiguousarray(c) for c in
                     (A[:, 0], A[:, 1], E2[:, 1] * inv, -E2[:, 0] * inv, -E1[:, 1] * inv, E1[:, 0] * inv)]
        self._adj = face_adjacency(F)
        self._exact = None

    def bary(self, P, face):
        """Barycentric coordinates of points P (p,2) in faces face (p,): (p,3), unclamped."""
        b1, b2 = self._b12(P[:, 0], P[:, 1], face)
        return np.stack([1.0 - b1 - b2, b1, b2], axis=1)

    def _b12(self, x, y, face):
        ax, ay, m0, m1, m2, m3 = (c.take(face) for c in self._aff)
        dx = x - ax
        dy = y - ay
        return m0 * dx + m1 * dy, m2 * dx + m3 * dy

    def locate_faces(self, x, y, defer=False):
        """Face of every point; barycentric coordinates only where they are not exact.

        Parameters
        ----------
        x, y : (p,) float64
            Point coordinates.
        defer : bool
            Leave the points the grid and the walk did not place with face -1 (and return
            no snapped points) instead of handing them to the exact locator; a caller with
            many small batches collects them and locates them in one call (each call of the
            exact locator on points outside the triangulation indexes its boundary anew).

        Returns
        -------
        face : (p,) int64
            The face containing each point (within ``INSIDE_SAMPLE`` in barycentric
            coordinates), or for a point outside the triangulation the boundary face it
            was snapped to.
        snapped : (k,) int64
            Points outside the triangulation (snapped onto its boundary).
        snapped_bary : (k,3) float64
            Their barycentric coordinates (of the snapped position) in ``face``.
        """
        gy, gx = self._shape
        inv = 1.0 / self._h
        cu = np.clip(((x - self._lo[0]) * inv).astype(np.int64), 0, gx - 1)
        cv = np.clip(((y - self._lo[1]) * inv).astype(np.int64), 0, gy - 1)
        face = self._grid.take(cv * gx + cu).astype(np.int64)
        check = np.flatnonzero(face < 0)
        if not len(check):
            return face, np.zeros(0, np.int64), np.zeros((0, 3))
        f = -2 - face[check]
        todo = check[f >= 0]
        face[check] = f             # -1 where there is no candidate
        for _step in range(WALK_STEPS):
            if not len(todo):
                break
            f = face[todo]
            b1, b2 = self._b12(x.take(todo), y.take(todo), f)
            b0 = 1.0 - b1 - b2
            ok = (b0 >= -INSIDE_SAMPLE) & (b1 >= -INSIDE_SAMPLE) & (b2 >= -INSIDE_SAMPLE)
            todo, f, b0, b1, b2 = todo[~ok], f[~ok], b0[~ok], b1[~ok], b2[~ok]
            # across the edge opposite the most negative coordinate
            worst = np.where(b0 <= b1, np.where(b0 <= b2, 0, 2), np.where(b1 <= b2, 1, 2))
            nxt = self._adj.take(3 * f + worst)
            face[todo] = nxt
            todo = todo[nxt >= 0]
        # Not placed: no candidate, walked off the boundary, or a walk too long.
        face[todo] = -1
        rest = np.flatnonzero(face < 0)
        if defer or not len(rest):
            return face, np.zeros(0, np.int64), np.zeros((0, 3))
        if self._exact is None:
            self._exact = PointLocator(self.uv, self.F)
        fr, br, dist = self._exact.locate(np.stack([x[rest], y[rest]], axis=1))
        face[rest] = fr
        out = dist > 0
        return face, rest[out], br[out]

    def locate(self, P):
        """Face and barycentric coordinates of every point.

        Parameters
        ----------
        P : (p,2) float64

        Returns
        -------
        face : (p,) int64
        bary : (p,3) float64
            Every entry >= 0, rows sum to 1 (points outside are snapped to the boundary,
            as :meth:`solver.locate_points.PointLocator.locate` does).
        n_outside : int
            Points that lay outside the triangulation and were snapped.
        """
        P = np.asarray(P, dtype=np.float64)
        face, snapped, sb = self.locate_faces(np.ascontiguousarray(P[:, 0]), np.ascontiguousarray(P[:, 1]))
        bary = self.bary(P, face)
        bary[snapped] = sb
        bary = np.clip(bary, 0.0, None)
        bary /= bary.sum(axis=1, keepdims=True)
        return face, bary, len(snapped)
