"""The registration computed on the disks, written for every vertex, corner and face of
the user's meshes (docs/math.md section 12).

The solver computes on two :class:`solver.pieces.Surface` disks; their ``vert`` and ``face``
maps say which of the user's vertices and faces each disk vertex and face is, and which
were added by fills. Here the disk results become whole-mesh outputs:

- registered vertices (those of the source disk) keep the disk registration's position;
  one that lands in a fill of the target keeps its position on the fill and reads its
  target face and barycentric coordinates (so its UV) at the closest point of the target's
  registered faces;
- every other vertex is carried (:mod:`solver.carry`); what was cut from the source's
  registered piece reads its target face at the closest point of the target's registered
  piece (on a whole head, the back of the head reads the target's back of the head), a
  vertex of another piece at its counterpart on a target piece of the same mesh, or where
  the registered vertex nearest to its carried position lands;
- faces of the source's other pieces keep their own UVs when the source's are given;
- ``mu`` and the disk maps are NaN off the registered part (``registered`` says where).
"""

from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from . import carry
from .boundary_loop import boundary_loop
from .carry import harmonic_carry, piece_carry, template_pieces, weighted_similarity
from .closest_points import ClosestPoints
from .pieces import mesh_pieces
from .transfer import transfer_corner_uvs


class WholeMesh(NamedTuple):
    """Outputs on the user's meshes (the fields of :class:`solver.register.Registration`)."""

    source_disk: np.ndarray
    target_disk: np.ndarray
    disk_map: np.ndarray
    target_face: np.ndarray
    target_bary: np.ndarray
    positions: np.ndarray
    uv: object
    mu: np.ndarray
    folded: np.ndarray
    registered: np.ndarray
    registered_vertices: np.ndarray
    report: dict
    carried_by: np.ndarray  # (n_s,) int8: solver.carry.REGISTERED, CUT, PIECE, ONTO_PIECE, LOOSE


def whole_mesh(src, tgt, V_s, F_s, V_t, F_t, uv_s, uv_t, disk):
    """Every output on the user's meshes from the registration of the disks.

    Parameters
    ----------
    src, tgt : solver.pieces.Surface
        The disks the registration was made on.
    V_s, F_s, V_t, F_t : arrays
        The user's meshes.
    uv_s : (m_s,3,2) float64 or None
        The source's own UVs (its other pieces keep them).
    uv_t : (m_t,3,2) float64 or None
        The target's UVs.
    disk : object
        The disk registration: ``source_disk``, ``target_disk``, ``disk_map`` (disk
        vertices), ``face``, ``bary`` (target disk face of each source disk vertex),
        ``positions``, ``mu`` and ``folded`` (source disk faces).

    Returns
    -------
    WholeMesh
    """
    n_s, m_s, n_t = len(V_s), len(F_s), len(V_t)
    ears, tips = _folded_ears(src, disk.folded)
    rows = np.setdiff1d(np.flatnonzero(src.vert >= 0), tips)
    reg_v = src.vert[rows]
    known = np.zeros(n_s, dtype=bool)
    known[reg_v] = True
    X = np.array(V_s, dtype=np.float64)
    X[reg_v] = disk.positions[rows]
    fp, vp, _ = mesh_pieces(F_s, n_s)
    in_piece = fp == src.piece
    D, reached = harmonic_carry(F_s[in_piece], n_s, known, X - V_s)
    X[reached] = V_s[reached] + D[reached]
    X, others = _carry_others(V_s, X, vp, reached, known)
    fp_t = mesh_pieces(F_t, n_t)[0]
    pairs = _onto_target_pieces(tgt, V_s, F_s, fp, others, V_t, F_t, fp_t, X)
    tface, tbary, landed = _target_points(tgt, V_t, F_t, fp_t, X, rows, reg_v, disk, known, reached, pairs)
    uv = None
    if uv_t is not None:
        uv = transfer_corner_uvs(uv_t, F_s, tface, tbary)
        if uv_s is not None:
            uv[~in_piece] = np.asarray(uv_s, dtype=np.float64)[~in_piece]
    real = np.flatnonzero((src.face >= 0) & ~ears)
    registered = np.zeros(m_s, dtype=bool)
    registered[src.face[real]] = True
    mu = np.full(m_s, np.nan + 1j * np.nan, dtype=np.complex128)
    mu[src.face[real]] = disk.mu[real]
    folded = np.zeros(m_s, dtype=bool)
    folded[src.face[real]] = disk.folded[real]
    report = {"carried_vertices": int(np.count_nonzero(~known)), "landed_in_fill": landed,
              "cut_faces": int(np.count_nonzero(in_piece & ~registered)),
              "carried_pieces": others, "onto_target_pieces": len(pairs), "folded_ears": int(ears.sum())}
    return WholeMesh(_on(n_s, rows, reg_v, disk.source_disk), _on(n_t, *_rows(tgt), disk.target_disk),
                     _on(n_s, rows, reg_v, disk.disk_map), tface, tbary, X, uv, mu, folded, registered,
                     known, report, _carried_by(known, reached, vp, pairs))


def _carried_by(known, reached, vp, pairs):
    """(n_s,) int8: how each source vertex was placed (the codes of :mod:`solver.carry`)."""
    how = np.full(len(known), carry.PIECE, dtype=np.int8)
    how[vp < 0] = carry.LOOSE
    how[reached] = carry.CUT
    how[known] = carry.REGISTERED
    for ids_s, _ids_t in pairs:
        how[ids_s] = carry.ONTO_PIECE
    return how


def _folded_ears(src, folded):
    """The folded disk faces with every corner on the circle, which the last stage cannot
    lay along the target, freed: for each, its corner in the fewest faces (an ear's tip,
    in no other face), landmarks aside. Returns the faces at the freed corners, (m_c,)
    bool, and the corners, (k,) int64.

    All three corners of such a face (an ear, with two edges on the circle, or a face
    bridging two points of it) land on the target's boundary, and where the chord between
    them crosses a crease the face folds over on the target whatever the last stage does
    along the boundary (docs/math.md section 12). The faces at a freed corner are carried
    like the parts cut away: the corner follows the surface around it."""
    F = src.F
    n = int(F.max()) + 1
    if not folded.any():
        return np.zeros(len(F), dtype=bool), np.zeros(0, dtype=np.int64)
    on_circle = np.zeros(n, dtype=bool)
    on_circle[boundary_loop(F)] = True  # (the disk's one loop, known since solver.pieces made it)
    marked = np.zeros(n, dtype=bool)
    for lm in src.landmarks.values():
        marked[F[int(lm.face)] if hasattr(lm, "face") else int(lm)] = True
    count = np.bincount(F.ravel(), minlength=n)
    stuck = F[folded & on_circle[F].all(axis=1)]
    rank = np.where(marked[stuck], np.iinfo(np.int64).max, count[stuck])
    tips = np.unique(stuck[np.arange(len(stuck)), np.argmin(rank, axis=1)]) if len(stuck) else stuck[:, 0]
    tips = tips[~marked[tips]]
    return np.isin(F, tips).any(axis=1), tips


def _rows(surface):
    rows = np.flatnonzero(surface.vert >= 0)
    return rows, surface.vert[rows]


def _on(n, rows, ids, values):
    """(n,d) NaN but for ``values[rows]`` at the user's vertices ``ids``."""
    out = np.full((n,) + np.shape(values)[1:], np.nan)
    out[ids] = np.asarray(values)[rows]
    return out


def _carry_others(V_s, X, vp, reached, known):
    """Carry the vertices neither registered nor joined to the registered piece: each piece
    by :func:`solver.carry.piece_carry`; loose vertices with the nearest registered one."""
    from scipy.spatial import cKDTree

    rest = np.flatnonzero(~reached)
    if not len(rest):
        return X, []
    V_reg, X_reg = V_s[known], X[known]
    loose = rest[vp[rest] < 0]
    if len(loose):
        j = cKDTree(V_reg).query(V_s[loose])[1]
        X[loose] = V_s[loose] + (X_reg[j] - V_reg[j])
    rest = rest[vp[rest] >= 0]
    order = np.argsort(vp[rest], kind="stable")
    labels, starts = np.unique(vp[rest][order], return_index=True)
    groups = np.split(rest[order], starts[1:]) if len(rest) else []
    X = piece_carry(V_s, X, groups, V_reg, X_reg) if groups else X
    return X, [int(p) for p in labels]


def _onto_target_pieces(tgt, V_s, F_s, fp, others, V_t, F_t, fp_t, X):
    """Carried pieces with a counterpart of the same mesh among the target's pieces, fitted
    onto it (in place in ``X``); returns the pairs of vertex ids."""
    if not others or tgt.report["pieces"] < 2:
        return []
    P = V_t[tgt.vert[tgt.vert >= 0]]
    reach = 2.0 * float(np.sqrt(((P - P.mean(axis=0)) ** 2).sum(axis=1).mean()))
    pairs = template_pieces(F_s, fp, others, F_t, fp_t, tgt.piece, X, V_t, 0.5 * reach)
    for ids_s, ids_t in pairs:
        s, R, t = weighted_similarity(V_s[ids_s], V_t[ids_t], np.ones(len(ids_s)))
        X[ids_s] = s * V_s[ids_s] @ R.T + t
    return pairs


def _target_points(tgt, V_t, F_t, fp_t, X, rows, reg_v, disk, known, reached, pairs):
    """Target face and barycentric coordinates (the user's target ids) of every source
    vertex, and how many registered vertices landed in a fill of the target. A vertex of a
    piece fitted onto the target's (``pairs``) lands on its counterpart vertex."""
    n_s = len(X)
    tface = np.zeros(n_s, dtype=np.int64)
    tbary = np.zeros((n_s, 3))
    user_face = tgt.face[disk.face[rows]]
    ok = user_face >= 0
    tface[reg_v[ok]] = user_face[ok]
    tbary[reg_v[ok]] = disk.bary[rows][ok]
    # in a fill: the closest of the target's registered faces; cut away: of its piece's
    for ids, faces in ((reg_v[~ok], np.unique(tgt.face[tgt.face >= 0])),
                       (np.flatnonzero(reached & ~known), np.flatnonzero(fp_t == tgt.piece))):
        if len(ids):
            f, b, _ = ClosestPoints(V_t, F_t[faces], k=1).query(X[ids])
            tface[ids], tbary[ids] = faces[f], b
    done = np.zeros(n_s, dtype=bool)
    if pairs:
        ids_s = np.concatenate([a for a, _ in pairs])
        ids_t = np.concatenate([b for _, b in pairs])
        corner = np.full(len(V_t), -1, dtype=np.int64)
        corner[F_t.ravel()] = np.arange(F_t.size)
        c = corner[ids_t]
        tface[ids_s] = c // 3
        tbary[ids_s] = 0.0
        tbary[ids_s, c % 3] = 1.0
        done[ids_s] = True
    far = np.flatnonzero(~reached & ~done)
    if len(far):   # other pieces: where the registered vertex nearest to them lands
        j = cKDTree(X[reg_v], balanced_tree=False, compact_nodes=False).query(X[far])[1]
        tface[far], tbary[far] = tface[reg_v[j]], tbary[reg_v[j]]
    return tface, tbary, int(np.count_nonzero(~ok))
