"""A disk map moved by a disk automorphism, with the triangles the move turns over repaired
(docs/math.md sections 1 and 3).

A disk automorphism ``M`` is orientation-preserving as a map of the disk, but applied to
the corners of a triangle it preserves the triangle's orientation only when its pole
``1 / conj(a)`` lies outside the triangle's circumcircle. A triangle that a conformal map
squeezes into a sliver by the circle (a part of a cut surface joined to the rest by a
narrow neck, or a deep cavity: ICT's head cut to what corresponds to a face mask has
triangles of area 1e-14 of the mean in its disk) has a circumcircle so large that it can
hold the pole: the moved triangle turns over, and the linear Beltrami system refuses it.
Such triangles are laid out afresh here: the vertices near them, but for the boundary and
the landmarks, are placed by the uniform-weight (Tutte) map with the rest held, on a patch
grown ring by ring until nothing is turned over.
"""

import numpy as np
import scipy.sparse as sp

from .beltrami_coefficient import signed_areas
from .boundary_loop import boundary_loop
from .disk_conformal_map import patch_solve
from .errors import SolveError

#: Patches tried around the turned triangles, in rings of faces (each at most a fifth of
#: the vertices: :func:`solver.disk_conformal_map.patch_solve`).
REPAIR_RINGS = (1, 2, 4, 8, 16)


def moved_disk(M, uv, F, held=()):
    """``uv`` moved by the disk automorphism ``M``, boundary put back on the circle exactly,
    and no triangle turned over or of zero area.

    Parameters
    ----------
    M : callable
        A disk automorphism (:class:`solver.moebius.DiskMoebius`), taking (n,2) to (n,2).
    uv : (n,2) float64
        A fold-free disk map, boundary on the unit circle.
    F : (m,3) int64
        Its triangles.
    held : array_like of int
        Vertices never moved by the repair (the landmarks' vertices).

    Returns
    -------
    (n,2) float64
        Every triangle positively oriented (as :class:`solver.linear_beltrami_solver.LinearBeltramiSolver`
        needs); ``uv`` moved alone when the move turns none over.

    Raises
    ------
    SolveError
        If no patch up to a fifth of the mesh lays them out (naming a vertex of one).
    """
    out = np.asarray(M(uv), dtype=np.float64)
    bnd = boundary_loop(F)
    out[bnd] /= np.linalg.norm(out[bnd], axis=1, keepdims=True)
    fixed = np.zeros(len(out), dtype=bool)
    fixed[bnd] = True
    fixed[np.asarray(held, dtype=np.int64)] = True
    return unturned(out, F, fixed)


def unturned(uv, F, fixed):
    """``uv`` (n,2) with the triangles of zero or negative area laid out afresh by the
    uniform-weight map on a patch around them, the vertices ``fixed`` (n,) bool and those
    outside the patch held (module docstring). Returns ``uv`` itself when none is."""
    bad = _squeezed(uv, F)
    if not bad.any():
        return uv
    w = uv[:, 0] + 1j * uv[:, 1]
    L = _uniform_laplacian(F, len(uv))
    seed = np.zeros(len(uv), dtype=bool)
    seed[F[bad].ravel()] = True
    for rings in REPAIR_RINGS:
        patch = patch_solve(w, F, L, fixed, seed, rings, what="disk repair patch")
        if patch is None:
            break
        out = np.c_[patch.real, patch.imag]
        if not _squeezed(out, F).any():
            return out
    t = int(np.flatnonzero(bad)[0])
    raise SolveError(
        f"the disk map turns {int(np.count_nonzero(bad))} triangles over once aligned "
        f"(triangle {t}, vertices {F[t].tolist()}): the part registered has a piece joined to the rest by a "
        f"narrow neck; cut it off or mark the outer boundary")


def _squeezed(uv, F):
    """(m,) bool: triangles of ``uv`` turned over or of zero area."""
    return signed_areas(uv, F) <= 0


def _uniform_laplacian(F, n):
    """(n,n) csr: the graph Laplacian of the edges of ``F`` (weight 1 per edge)."""
    E = np.r_[F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]
    E = np.unique(np.sort(E, axis=1), axis=0)
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    A = (A + A.T).tocsr()
    return (sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A).tocsr()
