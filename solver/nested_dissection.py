"""Geometric nested dissection: a fill-reducing elimination order for mesh matrices.

SuperLU's minimum-degree orderings are fine on well-shaped planar meshes but can produce
elimination trees with very large fronts on meshes whose disk maps crowd triangles (a
298K-face face: 41 s to factor, against 5 s in this order). Nested dissection splits the
unknowns by the median of their coordinate of largest spread, orders each half first and the
separator (the unknowns of one half with a neighbour in the other) last, recursively; on
2D meshes it keeps every front of size O(sqrt(n)).
"""

import numpy as np
import scipy.sparse as sp

def nested_dissection(A, xy, leaf=64):
    """Elimination order for a sparse symmetric matrix whose unknowns have positions.

    Parameters
    ----------
    A : (N,N) sparse matrix
        Only its pattern is used (symmetrised).
    xy : (N,d) float64
        A position per unknown (unknowns of one vertex share it), in 2D or 3D.
    leaf : int
        Parts this small are not split further.

    Returns
    -------
    perm : (N,) int64
        `A[perm][:, perm]` is the matrix to factor with no further column ordering.
    """
    A = sp.coo_matrix(A)
    keep = A.row != A.col
    i, j = A.row[keep].astype(np.int64), A.col[keep].astype(np.int64)
    N = A.shape[0]
    xy = np.asarray(xy, dtype=np.float64)
    part = np.zeros(N, dtype=np.int64)      # current part of every still-active unknown
    active = np.ones(N, dtype=bool)
    key = np.zeros(N, dtype=np.int64)       # base-3 path: 0 left, 1 right, 2 separator
    ndig = np.zeros(N, dtype=np.int64)      # digits in each key
    depth = 0
    max_depth = 38                          # 3**39 overflows int64
    while depth < max_depth:
        act = np.flatnonzero(active)
        if not act.size:
            break
        counts = np.bincount(part[act])
        big = counts[part[act]] > leaf
        if not big.any():
            break
        idx = act[big]
        p = part[idx]
        # each part is split across its axis of largest spread, at the median: one sort
        # of part + a squashed coordinate (monotone, inside (0, 1)) orders every part
        w = np.maximum(counts, 1).astype(np.float64)
        X = xy[idx]
        mean = np.stack([np.bincount(p, X[:, d], counts.size) for d in range(X.shape[1])], axis=1) / w[:, None]
        var = np.stack([np.bincount(p, X[:, d] ** 2, counts.size) for d in range(X.shape[1])], axis=1) / w[:, None]
        var = np.maximum(var - mean ** 2, 0)
        axis = np.argmax(var, axis=1)
        ax = axis[p]
        c = (X[np.arange(len(idx)), ax] - mean[p, ax]) / np.sqrt(var[p, ax] + 1e-300)
        order = np.argsort(p + 0.5 + np.arctan(c) / np.pi, kind="stable")
        idx, p = idx[order], p[order]
        start = np.searchsorted(p, p, side="left")
        right = (np.arange(len(idx)) - start) >= counts[p] // 2
        side = np.full(N, -1, dtype=np.int8)
        side[idx] = right
        # separator: left unknowns with a neighbour on the right of the same part
        cross = (side[i] == 0) & (side[j] == 1) & (part[i] == part[j])
        sep = np.zeros(N, dtype=bool)
        sep[i[cross]] = True
        digit = np.zeros(N, dtype=np.int64)  # parts not split take digit 0
        digit[idx] = np.where(sep[idx], 2, right)
        key[act] = key[act] * 3 + digit[act]
        ndig[act] += 1
        part[idx] = part[idx] * 2 + right
        active[idx[sep[idx]]] = False
        act = np.flatnonzero(active)
        present = np.zeros(part[act].max() + 1 if act.size else 1, dtype=np.int64)
        present[part[act]] = 1
        part[act] = (np.cumsum(present) - 1)[part[act]]
        depth += 1
    # equal key lengths, so that a separator (digit 2) sorts after everything that was
    # split below it with the same prefix
    key = key * 3 ** (ndig.max() - ndig)
    return np.argsort(key, kind="stable").astype(np.int64)
