"""The faces at each vertex of a triangle mesh, as compressed rows (built once, read often).

:func:`vertex_faces` sorts the corners once; :func:`faces_at` reads the faces at many
vertices at a time without a loop. Used by the unfold stage, the closest-point search and
the hole-fan walk.
"""

import numpy as np


def vertex_faces(F, n):
    """The faces at every vertex of ``F`` (m,3), ``n`` vertices: ``(faces, start)``, the
    faces at vertex v being ``faces[start[v]:start[v + 1]]`` in increasing order.

    Returns
    -------
    faces : (3m,) int64
    start : (n+1,) int64
    """
    corners = np.asarray(F).ravel()
    order = np.argsort(corners, kind="stable")
    return order // 3, np.searchsorted(corners[order], np.arange(n + 1))


def faces_at(faces, start, vs):
    """(k,) int64: the faces at each of the vertices ``vs`` one after the other (those of
    ``vs[0]`` first; a face at two of them comes twice), from :func:`vertex_faces`. Any
    compressed rows read the same way: ``faces_at(A.indices, A.indptr, rows)`` gives the
    column indices of a CSR matrix's ``rows``, one row after the other."""
    lo, hi = start[vs], start[vs + 1]
    cnt = hi - lo
    return faces[np.repeat(lo - np.cumsum(cnt) + cnt, cnt) + np.arange(int(cnt.sum()))]
