"""Boundary loops of a triangle mesh.

The stages ask for the loops of the same few faces again and again (the disk maps, the
alignment, the Beltrami solves, the multilevel staging, the unfold: a dozen calls a run on
the two computation disks), so the last few answers are kept by their faces' SHA-256
digest: at 298K faces an answer costs 0.12 s, the digest 5 ms. Every caller gets its own
copy, so nothing it does to the arrays reaches the next one.
"""

import hashlib
from collections import OrderedDict

import numpy as np
import scipy.sparse as sp

from .errors import MeshError

#: How many face arrays' boundary edges and loops are kept (:func:`_remembered`).
REMEMBERED = 8
_KEPT = OrderedDict()


def _remembered(kind, F, compute):
    """``compute(F)`` (an array or a list of arrays), or a copy of the answer kept for faces
    with the same digest, shape and dtype as ``F`` (the last :data:`REMEMBERED` kept).
    Answers that raise are not kept."""
    F = np.ascontiguousarray(F, dtype=np.int64)
    key = _key(kind, F)
    if key in _KEPT:
        _KEPT.move_to_end(key)
    else:
        _keep(key, compute(F))
    out = _KEPT[key]
    return [a.copy() for a in out] if isinstance(out, list) else out.copy()


def _key(kind, F):
    F = np.ascontiguousarray(F, dtype=np.int64)
    return kind, F.shape, hashlib.sha256(F).digest()


def _keep(key, answer):
    _KEPT[key] = answer
    while len(_KEPT) > REMEMBERED:
        _KEPT.popitem(last=False)


def remember_loops(F, loops):
    """Have :func:`boundary_loops` answer ``loops`` for the faces ``F``, without walking them:
    for a mesh made from another whose loops are known (:mod:`solver.pieces` builds each
    computation disk from a piece whose loops it has walked). ``loops`` must be what
    :func:`boundary_loops` would give: in its order, each from the vertex it starts at."""
    _keep(_key("loops", F), [np.array(loop, dtype=np.int64) for loop in loops])


def boundary_edges(F):
    """Directed boundary edges, oriented as in their faces.

    Parameters
    ----------
    F : (m,3) int64
        Faces, consistently oriented; any number of boundary loops (or none).

    Returns
    -------
    E : (k,2) int64
        Each row `(i, j)` is a face edge whose opposite `(j, i)` belongs to no face.
    """
    return _remembered("edges", F, _boundary_edges)


def _boundary_edges(F):
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    if not len(E):
        return E
    n = int(F.max()) + 1
    # Edge (i, j) -> how many faces use it; one lookup per edge of its opposite (j, i):
    # a quarter of the time of np.isin on the keys (34K-face scan: 4 ms against 16 ms).
    A = sp.csr_matrix((np.ones(len(E), np.int32), (E[:, 0], E[:, 1])), shape=(n, n))
    return E[np.asarray(A[E[:, 1], E[:, 0]]).ravel() == 0]


def boundary_loops(F):
    """Every boundary loop, each ordered with the mesh on its left.

    Parameters
    ----------
    F : (m,3) int64
        Faces, consistently oriented.

    Returns
    -------
    loops : list of (k_i,) int64
        Longest first. For a positively oriented planar disk each loop runs
        counter-clockwise.

    Raises
    ------
    MeshError
        If a vertex starts two boundary edges (the boundary touches itself there).
    """
    return _remembered("loops", F, _boundary_loops)


def _boundary_loops(F):
    E = boundary_edges(F)
    if len(E) == 0:
        return []
    starts, counts = np.unique(E[:, 0], return_counts=True)
    if np.any(counts > 1):
        v = int(starts[np.argmax(counts > 1)])
        raise MeshError(f"boundary passes through vertex {v} more than once (non-manifold vertex)")
    nxt = dict(zip(E[:, 0].tolist(), E[:, 1].tolist()))
    loops = []
    seen = set()
    for s in E[:, 0].tolist():
        if s in seen:
            continue
        loop = [s]
        seen.add(s)
        v = nxt[s]
        while v != s:
            if v in seen or v not in nxt:
                raise MeshError(f"boundary is not a simple loop at vertex {v}")
            loop.append(v)
            seen.add(v)
            v = nxt[v]
        loops.append(np.array(loop, dtype=np.int64))
    loops.sort(key=len, reverse=True)
    return loops


def boundary_loop(F):
    """The single boundary loop of a disk-topology mesh.

    Parameters
    ----------
    F : (m,3) int64
        Faces of a disk, consistently oriented.

    Returns
    -------
    loop : (k,) int64
        Boundary vertices in order, mesh on the left (counter-clockwise for a
        positively oriented planar disk).

    Raises
    ------
    MeshError
        If the mesh has no boundary or more than one boundary loop.
    """
    loops = boundary_loops(F)
    if len(loops) == 0:
        raise MeshError("mesh is closed (it has no boundary); cut it open to a disk")
    if len(loops) > 1:
        sizes = ", ".join(str(len(l)) for l in loops)
        raise MeshError(
            f"mesh has {len(loops)} boundary loops (sizes {sizes}); fill the holes or cut it to a disk"
        )
    return loops[0]
