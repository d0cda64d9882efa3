"""Carrying along what is not registered (docs/math.md section 12).

The registration gives a position on the target to every vertex of the computation disk.
The rest of the user's mesh follows it:

- what was cut away from the registered piece (a cap that opened a closed mesh, the parts
  :mod:`solver.focus` left out) is attached to the registered vertices: its displacement
  is the discrete harmonic extension (uniform Laplacian) of theirs (:func:`harmonic_carry`),
  so it moves with the surface around it and meets it without a seam;
- every other piece (eyeballs, teeth, lashes) moves by the similarity that best fits the
  displacement of the registered vertices near it, weighted by their distance to it
  (:func:`piece_carry`): an eyeball keeps its shape and stays in its socket;
- where the target has a piece of the same mesh (same vertices and faces in the same
  order: two heads made from one template), a carried piece is then fitted onto it, vertex
  by vertex, by the best similarity (:func:`template_pieces`): the source's teeth land on
  the target's teeth, which the surface near them (the lips) does not say.

:class:`solver.closest_points.ClosestPoints` finds, for carried vertices and for registered
ones that land in a fill, the nearest point of the target's own faces (their UVs and shape
keys read there).
"""

import itertools
import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla


#: Registered vertices within this many times (gap + piece radius) of a carried piece's
#: centre fit its motion (gap: the piece's distance to the registered surface).
NEAR = 1.5

#: Assignments of pieces of one shape with at most this many candidates are tried one by one.
_EXHAUSTIVE = 720

#: How each source vertex is placed (``Registration.carried_by``): by the map itself ...
REGISTERED = 0
#: ... cut from the registered piece, carried with the surface around it (harmonic);
CUT = 1
#: ... on another piece, moved by the similarity of the registered surface near it;
PIECE = 2
#: ... on another piece fitted onto a target piece of the same mesh (its counterpart);
ONTO_PIECE = 3
#: ... in no face, moved with the nearest registered vertex.
LOOSE = 4


def harmonic_carry(F, n, known, D):
    """Displacements of the vertices joined to ``known`` ones: the uniform-Laplacian harmonic
    extension of ``D`` over the faces ``F``.

    Parameters
    ----------
    F : (m,3) int64
        Faces whose edges join the vertices (the registered piece).
    n : int
    known : (n,) bool
    D : (n,3) float64
        Displacements, read where ``known``.

    Returns
    -------
    D : (n,3) float64
        ``D`` with every vertex joined (through ``F``) to a known one filled in.
    reached : (n,) bool
        ``known`` and those.
    """
    D = np.array(D, dtype=np.float64)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.csr_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    A = ((A + A.T) > 0).astype(np.float64).tocsr()
    deg = np.asarray(A.sum(axis=1)).ravel()
    free = np.flatnonzero(~known & (deg > 0))
    if not len(free):
        return D, known.copy()
    L = (sp.diags(deg) - A).tocsr()
    Lff = L[free][:, free].tocsc()
    # a free vertex not joined to any known one makes Lff singular: keep the joined ones
    from scipy.sparse.csgraph import connected_components

    _, lab = connected_components(A, directed=False)
    joined = np.isin(lab[free], np.unique(lab[known]))
    free = free[joined]
    reached = known.copy()
    if len(free):
        Lff = L[free][:, free].tocsc()
        rhs = -(L[free][:, np.flatnonzero(known)] @ D[known])
        D[free] = sla.splu(Lff).solve(rhs)
        reached[free] = True
    return D, reached


def weighted_similarity(P, Q, w):
    """Weighted least-squares similarity ``Q ~ s R P + t`` (Umeyama 1991 with weights ``w``)."""
    w = np.asarray(w, dtype=np.float64) / np.sum(w)
    mp, mq = w @ P, w @ Q
    X, Y = P - mp, Q - mq
    U, S, Wt = np.linalg.svd((Y * w[:, None]).T @ X)
    d = np.ones(3)
    if np.linalg.det(U) * np.linalg.det(Wt) < 0:
        d[2] = -1.0
    R = (U * d) @ Wt
    var = float(w @ (X ** 2).sum(axis=1))
    s = float((S * d).sum() / var) if var > 0 else 1.0
    return s, R, mq - s * R @ mp


def piece_carry(V, X, pieces, V_reg, X_reg):
    """Positions of carried pieces: each moved by the similarity that best fits the motion
    ``V_reg -> X_reg`` of the registered vertices near it.

    Parameters
    ----------
    V : (n,3) float64
        Vertices before.
    X : (n,3) float64
        Positions so far (those of the pieces are replaced).
    pieces : list of (k_i,) int64
        The vertices of each carried piece.
    V_reg, X_reg : (r,3) float64
        Registered vertices before and after.

    Returns
    -------
    X : (n,3) float64
        ``X`` with every piece's vertices moved. A registered vertex's weight is
        ``exp(-(d / sigma)^2)``, ``d`` its distance to the piece's nearest vertex, ``sigma``
        the piece's gap to the registered surface plus its radius; those farther than
        ``NEAR`` times that from the piece's centre are not used (:func:`piece_neighbours`).
    """
    X = np.array(X, dtype=np.float64)
    for ids, (near, w) in zip(pieces, piece_neighbours(V, pieces, V_reg)):
        s, R, t = weighted_similarity(V_reg[near], X_reg[near], w)
        X[ids] = s * V[ids] @ R.T + t
    return X


def piece_neighbours(V, pieces, V_reg):
    """The registered vertices each carried piece follows, and their weights.

    Parameters
    ----------
    V : (n,3) float64
    pieces : list of (k_i,) int64
        The vertices of each carried piece.
    V_reg : (r,3) float64
        The registered vertices (before the registration moves them).

    Returns
    -------
    list of (near, w)
        Per piece: ``near`` (q,) int64 rows of ``V_reg`` and ``w`` (q,) float64 weights
        ``exp(-(d / sigma)^2)`` (see :func:`piece_carry`; at least 4 rows: the nearest 16
        when fewer are that near).
    """
    from scipy.spatial import cKDTree

    tree = cKDTree(V_reg, balanced_tree=False, compact_nodes=False)
    k = min(16, len(V_reg))
    sizes = np.array([len(ids) for ids in pieces])
    every = np.concatenate(pieces) if len(pieces) else np.zeros(0, dtype=np.int64)
    gaps = np.minimum.reduceat(tree.query(V[every])[0], np.cumsum(sizes) - sizes) if len(every) else []
    out = []
    for ids, gap in zip(pieces, gaps):
        P = V[ids]
        c = P.mean(axis=0)
        radius = float(np.linalg.norm(P - c, axis=1).max())
        sigma = max(float(gap) + radius, 1e-12)
        # the registered vertices within NEAR sigma of the piece: those the ball around its
        # centre holds (a little larger, for rounding), then the distances of those only
        ball = np.sort(np.asarray(tree.query_ball_point(c, (NEAR * sigma + radius) * (1 + 1e-9) + 1e-300),
                                  dtype=np.int64))
        d = np.maximum(np.linalg.norm(V_reg[ball] - c, axis=1) - radius, 0.0)
        near = ball[d <= NEAR * sigma]
        if len(near) < 4:
            near = np.asarray(tree.query(c, k=k)[1]).ravel()
            d = np.maximum(np.linalg.norm(V_reg[near] - c, axis=1) - radius, 0.0)
        else:
            d = d[d <= NEAR * sigma]
        out.append((near, np.exp(-(d / sigma) ** 2) + 1e-12))
    return out


def piece_offsets(V, pieces, V_reg, D_reg):
    """Offsets of carried pieces that follow offsets of the registered surface (shape keys):
    each piece moved by the similarity that best fits ``V_reg -> V_reg + D_reg`` near it,
    as :func:`piece_carry` moves it with the registration, for every key at once.

    Parameters
    ----------
    V : (n,3) float64
    pieces : list of (k_i,) int64
    V_reg : (r,3) float64
    D_reg : (k,r,3) float64
        ``k`` offset sets on the registered vertices.

    Returns
    -------
    list of (k,k_i,3) float64
        Per piece, its vertices' offsets for each key.
    """
    D_reg = np.asarray(D_reg, dtype=np.float64)
    out = []
    for ids, (near, w) in zip(pieces, piece_neighbours(V, pieces, V_reg)):
        P = V_reg[near]
        s, R, t = batched_similarity(P, P[None] + D_reg[:, near], w)
        Y = s[:, None, None] * np.einsum("ij,klj->kil", V[ids], R) + t[:, None, :]
        out.append(Y - V[ids][None])
    return out


def batched_similarity(P, Q, w):
    """:func:`weighted_similarity` of ``P`` (q,3) onto each of ``Q`` (k,q,3): ``s`` (k,),
    ``R`` (k,3,3), ``t`` (k,3)."""
    w = np.asarray(w, dtype=np.float64) / np.sum(w)
    mp, mq = w @ P, np.einsum("j,kjl->kl", w, Q)
    X, Y = P - mp, Q - mq[:, None, :]
    U, S, Wt = np.linalg.svd(np.einsum("kji,jl->kil", Y * w[None, :, None], X))
    d = np.ones((len(Q), 3))
    d[np.linalg.det(U) * np.linalg.det(Wt) < 0, 2] = -1.0
    R = (U * d[:, None, :]) @ Wt
    var = float(w @ (X ** 2).sum(axis=1))
    s = (S * d).sum(axis=1) / var if var > 0 else np.ones(len(Q))
    return s, R, mq - s[:, None] * np.einsum("kij,j->ki", R, mp)


def template_pieces(F_s, fp_s, pieces_s, F_t, fp_t, skip_t, X, V_t, reach):
    """Pairs of a carried source piece and the target piece of the same mesh it corresponds to.

    Parameters
    ----------
    F_s, F_t : (m,3) int64
        The two meshes' faces.
    fp_s, fp_t : (m,) int64
        Piece of every face (:func:`solver.pieces.mesh_pieces`).
    pieces_s : list of int
        The source's carried pieces.
    skip_t : int
        The target's registered piece (never a counterpart).
    X : (n_s,3) float64
        Where the carried pieces are (their carried positions).
    V_t : (n_t,3) float64
    reach : float
        A counterpart's centre is at most this far from the carried piece's.

    Returns
    -------
    list of (src_vertices, tgt_vertices)
        Vertex ids in corresponding order. Pieces of one shape are paired by the assignment
        of least total distance between centres (so two mirrored eyes cannot swap).
    """
    sig_s = _signatures(F_s, fp_s, pieces_s)
    sig_t = _signatures(F_t, fp_t, [p for p in np.unique(fp_t) if p != skip_t])
    out = []
    for key in {k for k, _ in sig_s.values()} & {k for k, _ in sig_t.values()}:
        S = [p for p, (k, _) in sig_s.items() if k == key]
        T = [p for p, (k, _) in sig_t.items() if k == key]
        cs = np.array([X[sig_s[p][1]].mean(axis=0) for p in S])
        ct = np.array([V_t[sig_t[p][1]].mean(axis=0) for p in T])
        D = np.linalg.norm(cs[:, None] - ct[None], axis=2)
        for i, j in zip(*_assignment(D)):
            if D[i, j] <= reach:
                out.append((sig_s[S[i]][1], sig_t[T[j]][1]))
    return out


def _signatures(F, fp, pieces):
    """Each piece's mesh up to where its vertices are numbered: piece -> (key, its vertex
    ids). The faces of all pieces are sorted by piece once (in order within a piece)."""
    order = np.argsort(fp, kind="stable")
    cut = np.searchsorted(fp[order], np.asarray(pieces, dtype=np.int64), side="left")
    end = np.searchsorted(fp[order], np.asarray(pieces, dtype=np.int64), side="right")
    out = {}
    for p, i, j in zip(pieces, cut, end):
        Fp = F[order[i:j]]
        ids, local = np.unique(Fp, return_inverse=True)
        local = local.reshape(Fp.shape)
        out[p] = (len(ids), len(Fp), hash(local.tobytes())), ids
    return out


def _assignment(D):
    """Rows and columns (ascending rows) of the assignment of least total ``D`` (k,l): as
    :func:`scipy.optimize.linear_sum_assignment`, tried exhaustively when there are few
    (pieces of one shape come in ones, pairs and threes, and importing scipy.optimize
    for them cost a third of the carry stage of the ICT head)."""
    k, n = D.shape
    if k > n:
        cols, rows = _assignment(D.T)
        order = np.argsort(rows)
        return rows[order], cols[order]
    if math.perm(n, k) > _EXHAUSTIVE:
        from scipy.optimize import linear_sum_assignment

        return linear_sum_assignment(D)
    rows = np.arange(k)
    best, best_cost = None, np.inf
    for cols in itertools.permutations(range(n), k):
        cost = D[rows, list(cols)].sum()
        if cost < best_cost:
            best, best_cost = cols, cost
    return rows, np.array(best, dtype=np.int64)
