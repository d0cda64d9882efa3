"""Carry the target's shape keys onto the source through a registration (docs/math.md section 13).

A target shape key is a set of offsets on the target's vertices (the key's positions minus
those of the key it is relative to, usually the basis). Each source vertex lands on the
target at a face and barycentric coordinates (``Registration.target_face``,
``target_bary``); its offset is the same combination of that face's corner offsets, and
the source key is the source's own basis plus that offset (times ``scale``).

Why plain offsets, measured (source ``ict/ict_neutral_face.obj``, target
``ict/ict_random00_seed2024.obj`` with the key ``smile``; the ICT model adds the same
expression offsets to every identity, so the true source key is the neutral face plus the
target's smile offsets at the same vertex ids; errors on the 5782 vertices the smile moves
by more than 5% of its largest offset, relative to their mean offset, 0.436 cm; the
default registration, 2026-12):

=============================================================  ======  =====
method                                                          mean    max
=============================================================  ======  =====
plain interpolated offsets (this module)                        0.050   0.70
offsets turned by the rotation taking the target's normal
at the landing point to the source's vertex normal              0.35    6.4
offsets through the inverse of the registration's local
deformation gradient (rotation and scale, per vertex)           0.71    14.3
deformation transfer (Sumner and Popovic 2004: the source
triangles take the target triangles' key gradients, Poisson)    0.108   1.00
nearest-point offsets after a similarity fit on the landmarks   0.074   0.69
=============================================================  ======  =====

(``benchmarks/bench_transfer.py`` prints this table.) On full heads (``F_s`` and
``carried_by`` given, docs/math.md section 13) the pieces the registration carried by a
similarity take the similarity of the key's offsets near them: ICT head onto an ICT face,
that face's smile carried onto the head, the teeth 7.2 mm from their true (still) place
against 8.7 mm read vertex by vertex at the landing of their nearest registered vertex,
the mouth socket 2.7 against 7.0, the eyeballs 0.56 against 0.31; each piece keeps its
shape (``benchmarks/bench_heads.py``). Expression offsets are a property of
the motion, not of the local shape: frames that follow the two surfaces turn and stretch
them by the difference in shape between two faces (a cheek rounder on one, a lip more
everted), which is exactly what they should not follow; the registration's local frames
are also noisier than its positions. Plain offsets keep the motion as it is, in the units
of the target; ``scale`` converts between units when the two meshes are not at the same
scale (:func:`fit_scale`: from the similarity fit of the landmarks).
"""

import numpy as np

from .carry import PIECE, REGISTERED, piece_offsets
from .errors import MeshError
from .pieces import mesh_pieces
from .similarity import similarity


def transfer_offsets(F_t, target_face, target_bary, D_t):
    """Offsets on the target's vertices carried to the source's vertices.

    Parameters
    ----------
    F_t : (m_t,3) int64
        Target faces.
    target_face : (n_s,) int64
        Target face each source vertex lands in.
    target_bary : (n_s,3) float64
        Its barycentric coordinates there.
    D_t : (n_t,3) or (k,n_t,3) float64
        One or ``k`` sets of offsets per target vertex.

    Returns
    -------
    D_s : (n_s,3) or (k,n_s,3) float64
        ``D_s[i] = sum_j bary[i,j] D_t[F_t[face[i], j]]``.
    """
    F_t = np.asarray(F_t, dtype=np.int64)
    face = np.asarray(target_face, dtype=np.int64)
    bary = np.asarray(target_bary, dtype=np.float64)
    D_t = np.asarray(D_t, dtype=np.float64)
    single = D_t.ndim == 2
    D = D_t[None] if single else D_t
    if D.ndim != 3 or D.shape[2] != 3:
        raise MeshError(f"offsets must be (n_t,3) or (k,n_t,3) float, got shape {D_t.shape}")
    if face.ndim != 1 or bary.shape != (len(face), 3):
        raise MeshError(f"correspondence must be target_face (n_s,) and target_bary (n_s,3), got "
                        f"shapes {face.shape} and {bary.shape}")
    if len(face) and (face.min() < 0 or face.max() >= len(F_t)):
        raise MeshError(f"target_face {int(face.max())} out of range for {len(F_t)} target faces")
    k, n_t = D.shape[0], D.shape[1]
    if F_t.size and F_t.max() >= n_t:
        raise MeshError(f"offsets have {n_t} rows but the target faces use vertex {int(F_t.max())}")
    # All keys at once: (n_t, 3k) columns, one gather of the corners, one contraction.
    cols = np.ascontiguousarray(D.transpose(1, 0, 2).reshape(n_t, 3 * k))
    corners = F_t[face]                                       # (n_s,3)
    out = (bary[:, 0:1] * cols[corners[:, 0]] + bary[:, 1:2] * cols[corners[:, 1]]
           + bary[:, 2:3] * cols[corners[:, 2]])
    out = out.reshape(len(face), k, 3).transpose(1, 0, 2)
    return out[0] if single else np.ascontiguousarray(out)


def transfer_shape_keys(V_s, V_t, F_t, target_face, target_bary, keys, *, scale=1.0,
                        relative=None, F_s=None, carried_by=None):
    """Every target shape key as a source shape key on the source's own basis.

    Parameters
    ----------
    V_s : (n_s,3) float64
        The source's basis (its own vertex positions; not the morph).
    V_t : (n_t,3) float64
        The target's basis.
    F_t : (m_t,3) int64
        Target faces.
    target_face : (n_s,) int64
    target_bary : (n_s,3) float64
        Where each source vertex lands on the target (``Registration``).
    keys : dict of str -> (n_t,3) float64
        Target key positions by name, in the target's vertex order.
    scale : float, optional
        Factor on the offsets (source units per target unit; :func:`fit_scale` gives one
        from the landmarks). Default 1: offsets kept as they are, right when the meshes
        share units and scale (as the ICT measurement above shows).
    relative : dict of str -> str, optional
        ``relative[name]`` is the key that ``name`` is relative to (default: the basis).
        The source key is then the transferred reference key plus the transferred offsets
        ``keys[name] - keys[relative[name]]``, so chains of relative keys stay chains.
    F_s : (m_s,3) int64, optional
    carried_by : (n_s,) int8, optional
        The source's faces and ``Registration.carried_by``: given both, the vertices of a
        piece the registration carried by a similarity (eyeballs, teeth onto a target
        without them) take the similarity that best fits the key's offsets of the
        registered vertices near the piece (:func:`solver.carry.piece_offsets`), as the
        registration moved them: each piece keeps its shape and follows the surface
        around it instead of taking, vertex by vertex, the offsets of whatever surface
        point is nearest (see the module's description).

    Returns
    -------
    dict of str -> (n_s,3) float64
        Source key positions, same names and order.

    Raises
    ------
    MeshError
        A key of the wrong shape or with non-finite values (named), an unknown or cyclic
        relative key.
    """
    V_s = np.asarray(V_s, dtype=np.float64)
    V_t = np.asarray(V_t, dtype=np.float64)
    if V_s.ndim != 2 or V_s.shape[1] != 3 or V_t.ndim != 2 or V_t.shape[1] != 3:
        raise MeshError(f"V_s and V_t must be (n,3) float, got shapes {V_s.shape} and {V_t.shape}")
    if len(np.asarray(target_face)) != len(V_s):
        raise MeshError(f"the correspondence has {len(np.asarray(target_face))} source vertices, "
                        f"the source basis {len(V_s)}")
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0:
        raise MeshError(f"scale must be a positive number, got {scale}")
    relative = dict(relative or {})
    names = list(keys)
    order = relative_order(names, relative)
    D = np.empty((len(names), len(V_t), 3))
    for i, name in enumerate(names):
        X = np.asarray(keys[name], dtype=np.float64)
        if X.shape != V_t.shape:
            raise MeshError(f"target key '{name}' has shape {X.shape}; the target has "
                            f"{len(V_t)} vertices ({V_t.shape})")
        if not np.all(np.isfinite(X)):
            raise MeshError(f"target key '{name}' has non-finite positions (first at vertex "
                            f"{int(np.argmax(~np.isfinite(X).all(axis=1)))})")
        ref = relative.get(name)
        D[i] = X - (V_t if ref is None else np.asarray(keys[ref], dtype=np.float64))
    D_s = scale * transfer_offsets(F_t, target_face, target_bary, D)
    if carried_by is not None and F_s is not None:
        _pieces_follow(V_s, F_s, carried_by, D_s)
    out = {}
    index = {name: i for i, name in enumerate(names)}
    for name in order:
        ref = relative.get(name)
        out[name] = (V_s if ref is None else out[ref]) + D_s[index[name]]
    return {name: out[name] for name in names}


def _pieces_follow(V_s, F_s, carried_by, D_s):
    """Replace, in place in ``D_s`` (k,n_s,3), the offsets of the vertices on pieces carried
    by a similarity with those of :func:`solver.carry.piece_offsets`."""
    how = np.asarray(carried_by)
    if how.shape != (len(V_s),):
        raise MeshError(f"carried_by must be (n_s,) = ({len(V_s)},), got shape {how.shape}")
    moved = np.flatnonzero(how == PIECE)
    reg = np.flatnonzero(how == REGISTERED)
    if not len(moved) or not len(reg):
        return
    _, vp, _ = mesh_pieces(np.asarray(F_s, dtype=np.int64), len(V_s))
    order = moved[np.argsort(vp[moved], kind="stable")]
    _, starts = np.unique(vp[order], return_index=True)
    groups = np.split(order, starts[1:])
    for ids, off in zip(groups, piece_offsets(V_s, groups, V_s[reg], D_s[:, reg])):
        D_s[:, ids] = off


def fit_scale(P_s, P_t):
    """Scale of the least-squares similarity taking points ``P_s`` onto ``P_t``
    (:func:`solver.similarity.similarity`, Umeyama 1991).

    The ``scale`` to give :func:`transfer_shape_keys` when the two meshes are in different
    units: ``1 / fit_scale(landmarks_s, landmarks_t)`` source units per target unit.

    Parameters
    ----------
    P_s, P_t : (k,3) float64
        Matching points (e.g. landmark positions), k >= 2, not all coincident.

    Returns
    -------
    float
    """
    P_s = np.asarray(P_s, dtype=np.float64)
    P_t = np.asarray(P_t, dtype=np.float64)
    if P_s.shape != P_t.shape or P_s.ndim != 2 or P_s.shape[1] != 3 or len(P_s) < 2:
        raise MeshError(f"matching points must be two (k,3) arrays with k >= 2, got shapes "
                        f"{P_s.shape} and {P_t.shape}")
    if not np.any(P_s != P_s[0]):
        raise MeshError("the matching points all coincide; no scale can be fitted")
    return similarity(P_s, P_t)[0]


def relative_order(names, relative):
    """``names`` ordered so that every key comes after the key it is relative to (the order
    to compute, or to create, relative shape keys in).

    Parameters
    ----------
    names : sequence of str
    relative : dict of str -> str or None
        ``relative[name]``: the key ``name`` is relative to (None or absent: the basis).

    Returns
    -------
    list of str

    Raises
    ------
    MeshError
        A relative key for an unknown name, to an unknown key, or a cycle.
    """
    known = set(names)
    for name, ref in relative.items():
        if name not in known:
            raise MeshError(f"relative key given for '{name}', which is not among the keys")
        if ref is not None and ref not in known:
            raise MeshError(f"key '{name}' is relative to '{ref}', which is not among the keys "
                            f"(give the basis as None)")
    order, state = [], {}
    for start in names:
        chain = []
        node = start
        while node is not None and state.get(node) is None:
            state[node] = "open"
            chain.append(node)
            node = relative.get(node)
        if node is not None and state[node] == "open":
            raise MeshError(f"relative keys form a cycle through '{node}'")
        for n in reversed(chain):
            state[n] = "done"
            order.append(n)
    return order
