"""Meshes as they come: connected pieces, boundary loops, openings and closed meshes
(docs/math.md section 12).

The solver computes on one disk (:func:`solver.validate.validate_mesh`). A user's mesh is
often not one: a head has eyeballs, teeth and lashes as separate pieces, its skin has eye
and mouth openings, a scan is closed. This module turns a mesh as it comes into the disk
the solver computes on, a :class:`Surface`:

- the *registered piece* is the connected piece that holds the landmarks (landmarks on
  two pieces are an error naming both);
- of its boundary loops one is the *outer* loop, which becomes the circle of the disk map:
  the longest in 3D, or the one the caller names by any vertex on it; every other loop is
  an *opening*, closed for the computation by fill triangles (:func:`fill_opening`: rings
  shrinking to a centre vertex, relaxed to a membrane, so no long thin fan);
- a closed piece (genus 0) is opened far from the landmarks: a cap around the vertex
  farthest from them along the surface is cut away;
- a piece with handles, or one that is not a manifold, is refused with the reason.

Every vertex and face of a :class:`Surface` remembers where it comes from (``vert``,
``face``: an index into the user's mesh, -1 for what a fill added), which is how every
output goes back onto the user's mesh and how no added vertex or face ever reaches one.
What the disk leaves out (the other pieces, a cap cut away) is carried along by
:mod:`solver.carry`.
"""

import hashlib
import re
from collections import OrderedDict
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.sparse.csgraph import connected_components, dijkstra

from .boundary_loop import boundary_loops, remember_loops
from .errors import LandmarkError, MeshError
from .landmarks import FacePoint, face_and_bary, is_face_point, landmark_corners
from .validate import validate_mesh

#: Rings of a fill at most (a loop of k vertices gets about k / 2 pi of them): bounds the
#: size of the fill of a very long loop.
FILL_RINGS = 32

#: A closed piece is opened by cutting away the faces within this share of the
#: largest surface distance from the landmarks, around the vertex where it is reached.
OPEN_RADIUS = 0.25


class PieceInfo(NamedTuple):
    """What one connected piece of a mesh is (:func:`describe`).

    Attributes
    ----------
    index : int
        Pieces are numbered by their first face in the file (the first piece is 0).
    faces, vertices : int
    loops : list of (int, float)
        Boundary loops as (vertices, length in 3D), longest first; empty when closed.
    genus : int or None
        Handles (0 for a disk, a disk with openings, or a sphere); None when the piece is
        not a manifold with consistent orientation.
    """

    index: int
    faces: int
    vertices: int
    loops: list
    genus: object


class Surface(NamedTuple):
    """The disk the solver computes on, and where each of its parts comes from.

    Attributes
    ----------
    V : (n_c,3) float64
    F : (m_c,3) int64
        The computation disk: one piece, one boundary loop, Euler characteristic 1.
    vert : (n_c,) int64
        The user's vertex id of each disk vertex; -1 for a vertex added by a fill.
    face : (m_c,) int64
        The user's face id of each disk face; -1 for a fill triangle.
    landmarks : dict of str -> int or FacePoint
        The landmarks on the disk (disk vertex and face ids), in the caller's order.
    n, m : int
        Vertex and face counts of the user's mesh.
    piece : int
        The registered piece (see :class:`PieceInfo`).
    report : dict
        What was done: ``pieces``, ``piece``, ``piece_faces``, ``outer`` (vertices and 3D
        length of the loop that is the circle, or the cut that opened a closed piece),
        ``openings`` (each filled loop's vertices), ``fill_faces``, ``opened_faces`` (cut
        away to open a closed piece), ``carried`` (the other pieces: index and faces).
    """

    V: np.ndarray
    F: np.ndarray
    vert: np.ndarray
    face: np.ndarray
    landmarks: list
    n: int
    m: int
    piece: int
    report: dict

    @property
    def fill(self):
        """(m_c,) bool: the fill triangles (no face of the user's mesh)."""
        return self.face < 0


# --------------------------------------------------------------------------- pieces


def mesh_pieces(F, n):
    """Connected pieces of a mesh: faces joined through shared vertices.

    Parameters
    ----------
    F : (m,3) int64
    n : int
        Vertex count.

    Returns
    -------
    face_piece : (m,) int64
        Piece of every face, pieces numbered by their first face.
    vertex_piece : (n,) int64
        Piece of every vertex; -1 for a vertex in no face.
    count : int
    """
    F = np.ascontiguousarray(F, dtype=np.int64)
    key = (F.shape, int(n), hashlib.sha256(F).digest())
    if key not in _PIECES:  # (prepare, then the carry, ask for the same two meshes' pieces)
        _PIECES[key] = _mesh_pieces(F, n)
        while len(_PIECES) > 4:
            _PIECES.popitem(last=False)
    face_piece, vertex_piece, count = _PIECES[key]
    return face_piece.copy(), vertex_piece.copy(), count


_PIECES = OrderedDict()


def _mesh_pieces(F, n):
    m = len(F)
    rows = np.repeat(np.arange(m), 3)
    A = sp.csr_matrix((np.ones(3 * m, dtype=np.int8), (rows, F.ravel() + m)), shape=(m + n, m + n))
    _, lab = connected_components(A, directed=False)
    used, first = np.unique(lab[:m], return_index=True)
    rank = np.full(lab.max() + 1, -1, dtype=np.int64)
    rank[used[np.argsort(first)]] = np.arange(len(used))
    return rank[lab[:m]], rank[lab[m:]], len(used)


def loop_length(V, loop):
    """Length in 3D of a closed loop of vertex ids."""
    P = V[loop]
    return float(np.linalg.norm(P - np.roll(P, -1, axis=0), axis=1).sum())


def describe(V, F):
    """What each connected piece of a mesh is: faces, vertices, boundary loops, handles.

    For the add-on's panel and the command line's report before a run; checks nothing
    and raises nothing (a piece that is no oriented manifold has ``genus`` None).

    Returns
    -------
    list of PieceInfo
        In piece order (:func:`mesh_pieces`).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    fp, vp, count = mesh_pieces(F, len(V))
    order = np.argsort(fp, kind="stable")
    starts = np.searchsorted(fp[order], np.arange(count + 1))
    out = []
    for p in range(count):
        faces = order[starts[p]:starts[p + 1]]
        out.append(_piece_info(V, F, p, faces))
    return out


def what_it_is(V, F, landmark_vertices=(), outer=None):
    """What :func:`prepare` will do with a mesh, told before a run (the add-on's panel).

    Parameters
    ----------
    V, F : the mesh
    landmark_vertices : sequence of int
        Vertices of the landmarks (the piece holding the first is the one registered;
        none given: the largest piece).
    outer : int, optional
        A vertex naming the outer loop.

    Returns
    -------
    dict
        ``pieces`` (count), ``piece`` (the one to register), ``faces`` (its faces),
        ``loops`` (its loops as (vertices, length), longest first), ``outer`` (index of the
        loop that becomes the circle in ``loops``, None when closed: a cut opens it),
        ``genus`` (None: not a manifold), ``carried`` (other pieces), ``carried_faces``.
    """
    info = describe(V, F)
    F = np.asarray(F, dtype=np.int64)
    fp, vp, _ = mesh_pieces(F, len(V))
    ids = [int(v) for v in landmark_vertices if 0 <= int(v) < len(V) and vp[int(v)] >= 0]
    p = int(vp[ids[0]]) if ids else int(np.argmax([i.faces for i in info]))
    me = info[p]
    k = None
    if me.loops:
        k = 0
        if outer is not None and 0 <= int(outer) < len(V) and vp[int(outer)] == p:
            loops = sorted(boundary_loops(F[fp == p]), key=lambda l: -loop_length(V, l))
            k = next((i for i, l in enumerate(loops) if int(outer) in set(l.tolist())), 0)
    return {"pieces": len(info), "piece": p, "faces": me.faces, "loops": me.loops, "outer": k,
            "genus": me.genus, "carried": len(info) - 1,
            "carried_faces": int(sum(i.faces for i in info if i.index != p))}


def _piece_info(V, F, p, faces):
    Fp = F[faces]
    nv = len(np.unique(Fp))
    E = np.sort(np.concatenate([Fp[:, [0, 1]], Fp[:, [1, 2]], Fp[:, [2, 0]]]), axis=1)
    ne = len(np.unique(E[:, 0] * (int(Fp.max()) + 1) + E[:, 1]))
    try:
        _check_manifold(F, faces, "")
        loops = boundary_loops(Fp)
    except MeshError:
        return PieceInfo(p, len(faces), nv, [], None)
    twice = 2 - (nv - ne + len(faces)) - len(loops)
    genus = twice // 2 if twice >= 0 and twice % 2 == 0 else None
    info = sorted(((len(l), loop_length(V, l)) for l in loops), key=lambda x: -x[1])
    return PieceInfo(p, len(faces), nv, info, genus)


def _rows(A, rows):
    """``A[rows]`` (the same rows, gathered by ``np.take``: a fifth of the time)."""
    return np.take(A, rows, axis=0)


def _check_manifold(F, faces, what):
    """Raise MeshError (user's ids) on an edge of ``F[faces]`` shared by three or more faces,
    or used twice in one direction (inconsistent orientation); else return how many edges
    the faces have."""
    Fp = _rows(F, faces)
    tail, head = Fp.ravel(), Fp[:, [1, 2, 0]].ravel()
    n = int(Fp.max()) + 1
    key = np.minimum(tail, head) * n + np.maximum(tail, head)
    order = np.argsort(key, kind="stable")
    sk = key[order]
    bad = np.flatnonzero(sk[2:] == sk[:-2])
    if len(bad):
        k = int(sk[bad[0]])
        raise MeshError(f"{what}edge ({k // n}, {k % n}) is shared by {int(np.sum(sk == k))} faces "
                        f"(non-manifold edge; {len(np.unique(sk[bad]))} such edges)")
    pair = np.flatnonzero(sk[1:] == sk[:-1])
    h1, h2 = order[pair], order[pair + 1]
    bad = np.flatnonzero(tail[h1] == tail[h2])
    if len(bad):
        a, b = sorted((int(h1[bad[0]]), int(h2[bad[0]])))
        raise MeshError(
            f"{what}faces {int(faces[a // 3])} and {int(faces[b // 3])} both use edge "
            f"({int(tail[a])}, {int(head[a])}) in the same direction (inconsistent orientation; "
            f"flip one of them; {len(bad)} such edges)")
    return len(key) - len(pair)  # each edge once, twice when two faces share it


# --------------------------------------------------------------------------- the disk


#: The last disks made (see :func:`prepare`): the command line checks each mesh before it
#: registers them, and the registration reuses that work.
_MADE = OrderedDict()


def prepare(V, F, landmarks, outer=None, which="source"):
    """The disk the solver computes on, made from a mesh as it comes (the last few made are
    kept by their inputs' digest, so asking again costs nothing).

    Parameters
    ----------
    V : (n,3) float64
    F : (m,3) int64
        The user's mesh, coerced (:func:`solver.validate.coerce_mesh`): any number of
        pieces, openings, closed pieces.
    landmarks : dict of str -> int or FacePoint
        Checked against the mesh for range and duplicates (not for the boundary), as
        :func:`solver.landmarks.validate_landmarks` with ``boundary=()`` does.
    outer : int, optional
        A vertex on the boundary loop to make the circle (default: the longest loop in 3D).
    which : str
        'source' or 'target', for messages.

    Returns
    -------
    Surface

    Raises
    ------
    MeshError
        The registered piece has handles, is not a manifold, or ``outer`` is on none of
        its loops; any problem :func:`~solver.validate.validate_mesh` finds in the disk
        (named with the user's vertex and face ids).
    LandmarkError
        Landmarks on several pieces, or on the outer loop.
    """
    key = _digest(V, F, landmarks, outer, which)
    if key not in _MADE:
        _keep(key, _prepare(V, F, landmarks, outer, which))
    return _MADE[key]


def keep_prepared(surface, V, F, landmarks, outer=None, which="source"):
    """Have :func:`prepare` answer ``surface`` for these inputs: the disk ``prepare`` made
    of them in another process (the command line's worker, which reads and checks the
    target while the source is read)."""
    _keep(_digest(V, F, landmarks, outer, which), surface)


def _keep(key, surface):
    _MADE[key] = surface
    while len(_MADE) > 4:
        _MADE.popitem(last=False)


def _digest(V, F, landmarks, outer, which):
    h = hashlib.sha256()  # (a third of blake2b's time: 10 ms for a 298K-face mesh)
    for a in (np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int64)):
        h.update(str(a.shape).encode())
        h.update(a)
    items = [(k, (int(v.face), tuple(map(float, v.bary))) if is_face_point(v) and hasattr(v, "face")
              else v) for k, v in landmarks.items()]
    h.update(repr((items, outer, which)).encode())
    return h.hexdigest()


def _prepare(V, F, landmarks, outer, which):
    fp, vp, count = mesh_pieces(F, len(V))
    piece = _landmark_piece(landmarks, fp, vp, count, which)
    faces = np.flatnonzero(fp == piece)
    where = f"{which} mesh: piece {piece} ({len(faces)} faces): " if count > 1 else f"{which} mesh: "
    edges = _check_manifold(F, faces, where)
    try:
        loops = boundary_loops(_rows(F, faces))
    except MeshError as e:
        raise MeshError(where + str(e)) from None
    _check_genus(F, faces, edges, loops, where)
    ids = np.arange(len(V))
    lm_vertices = landmark_corners(landmarks.values(), F)
    opened = np.zeros(0, dtype=np.int64)
    if not loops:  # closed: open it far from the landmarks
        keep = _open_closed(V, F, faces, lm_vertices)
        opened = np.setdiff1d(faces, keep)
        faces = keep
        loops = boundary_loops(_rows(F, faces))
    loops = sorted(loops, key=lambda l: -loop_length(V, l))
    k = _outer_index(loops, outer, where) if len(opened) == 0 else 0
    _check_off_outer(landmarks, loops[k], F, which)
    disk = _disk(V, F, ids, np.arange(len(F)), faces, loops, k, where)
    report = {"pieces": count, "piece": int(piece), "piece_faces": int(np.count_nonzero(fp == piece)),
              "outer": {"vertices": len(loops[k]), "length": loop_length(V, loops[k]),
                        "cut": bool(len(opened))},
              "openings": [len(l) for i, l in enumerate(loops) if i != k],
              "fill_faces": int(np.count_nonzero(disk[3] < 0)), "opened_faces": int(len(opened)),
              "carried": _carried_pieces(fp, count, piece)}
    return _surface(disk, landmarks, (len(V), len(F)), int(piece), report)


def restrict(surface, keep, which="source"):
    """The part ``keep`` (m_c,) bool of a computation disk, made a disk again.

    The faces kept that hold the landmarks form the new disk (faces at vertices where the
    new boundary would touch itself are left out); the longest new boundary loop in 3D is
    the circle and any other is filled. Used to compute on less than the whole piece
    (:mod:`solver.focus`); what is left out is carried (:mod:`solver.carry`).

    Returns
    -------
    Surface
        With ``vert`` and ``face`` still indices into the user's mesh.
    """
    S = surface
    lm_vertices = landmark_corners(S.landmarks.values(), S.F)
    faces = _landmarks_joined(S.F, np.asarray(keep, dtype=bool), lm_vertices, which)
    loops = sorted(boundary_loops(_rows(S.F, faces)), key=lambda l: -loop_length(S.V, l))
    where = f"{which} mesh: "
    disk = _disk(S.V, S.F, S.vert, S.face, faces, loops, 0, where)
    report = dict(S.report)
    report["focus_faces"] = int(np.count_nonzero(disk[3] >= 0))
    report["fill_faces"] = int(np.count_nonzero(disk[3] < 0))
    return _surface(disk, S.landmarks, (S.n, S.m), S.piece, report)


def _landmarks_joined(F, keep, lm_vertices, which):
    """:func:`_disk_region` of the faces ``keep`` (m,) bool, grown by rings around the
    landmarks it would leave out until every landmark is in (a mouth corner on the rim of a
    cavity that was cut away can hang on to the rest by a vertex only)."""
    keep = keep.copy()
    for rings in (0, 1, 2, 4, 8, 16):
        if rings:
            keep |= _rings(F, lost, rings)
        faces = _disk_region(F, np.flatnonzero(keep), lm_vertices)
        lost = np.setdiff1d(lm_vertices, F[faces])
        if not len(lost):
            return faces
    raise MeshError(f"{which} mesh: the part that corresponds to the other surface does not reach "
                    f"every landmark (vertices {lost.tolist()} of the disk are cut off from the others)")


def _rings(F, vertices, rings):
    """(m,) bool: the faces within ``rings`` rings of ``vertices``."""
    mark = np.zeros(int(F.max()) + 1, dtype=bool)
    mark[vertices] = True
    for _ in range(rings):
        faces = mark[F].any(axis=1)
        mark[F[faces]] = True
    return mark[F].any(axis=1)


def _surface(disk, landmarks, sizes, piece, report):
    """A Surface from ``_disk``'s arrays, the landmarks (on the mesh ``_disk`` cut the disk
    from) moved onto it; ``sizes``: the user's mesh's vertex and face counts."""
    Vc, Fc, vert, face, src_vert, src_face = disk
    inv_v = np.full(int(src_vert.max()) + 1, -1, dtype=np.int64)
    kv = src_vert >= 0
    inv_v[src_vert[kv]] = np.flatnonzero(kv)
    inv_f = np.full(int(src_face.max()) + 1, -1, dtype=np.int64)
    kf = src_face >= 0
    inv_f[src_face[kf]] = np.flatnonzero(kf)
    moved = {}
    for name, lm in landmarks.items():
        if is_face_point(lm):
            f, b = face_and_bary(lm)
            moved[name] = FacePoint(int(inv_f[int(f)]), tuple(float(x) for x in b))
        else:
            moved[name] = int(inv_v[int(lm)])
        if (moved[name].face if hasattr(moved[name], "face") else moved[name]) < 0:
            raise MeshError(f"landmark '{name}' is not on the part computed on")
    return Surface(Vc, Fc, vert, face, moved, int(sizes[0]), int(sizes[1]), piece, report)


def _disk(V, F, vert, face, faces, loops, k, where):
    """The disk of faces ``faces`` of (V, F) with every loop but ``loops[k]`` filled.

    ``vert``, ``face`` map (V, F) to the user's mesh. Returns ``(Vc, Fc, vert_c, face_c,
    src_vert, src_face)``: the disk, its maps to the user's mesh, and to (V, F) (-1 for
    what a fill added); checked by validate_mesh, problems named with the user's ids.
    """
    used = np.flatnonzero(np.bincount(_rows(F, faces).ravel(), minlength=len(V)))  # np.unique's, sooner
    local = np.full(len(V), -1, dtype=np.int64)
    local[used] = np.arange(len(used))
    Vs, Fs = [_rows(V, used)], [np.take(local, _rows(F, faces))]
    n_c = len(used)
    for i, loop in enumerate(loops):
        if i == k:
            continue
        X, T = fill_opening(V[loop])
        ids = np.concatenate([local[loop], n_c + np.arange(len(X))])
        Vs.append(X)
        Fs.append(ids[T])
        n_c += len(X)
    Vc, Fc = np.vstack(Vs), np.vstack(Fs)
    added_v, added_f = n_c - len(used), len(Fc) - len(faces)
    src_vert = np.concatenate([used, np.full(added_v, -1, dtype=np.int64)])
    src_face = np.concatenate([faces, np.full(added_f, -1, dtype=np.int64)])
    vert_c = np.where(src_vert >= 0, vert[np.maximum(src_vert, 0)], -1)
    face_c = np.where(src_face >= 0, face[np.maximum(src_face, 0)], -1)
    try:
        Vc, Fc = validate_mesh(Vc, Fc)
    except MeshError as e:
        raise MeshError(where + renamed(str(e), vert_c, face_c)) from None
    # The disk's one loop is loops[k]: the fills add faces after the piece's, none with an
    # edge on the boundary, so the walk over Fc's boundary edges starts where it started
    # on the piece's (the disk map and every later stage ask for it).
    remember_loops(Fc, [local[loops[k]]])
    return Vc, Fc, vert_c, face_c, src_vert, src_face


_NUMBERS = re.compile(r"(faces? |vertex |vertices |edge |vertex index )?\((\d+), (\d+)(?:, (\d+))?\)"
                      r"|(faces? )(\d+)(?: and (\d+))?|(vertex |first: vertex )(\d+)")


def renamed(message, vert, face):
    """A message of :func:`~solver.validate.validate_mesh` on a computation disk, with the
    disk's vertex and face ids replaced by the user's (``vert``, ``face``; -1: added)."""

    def v(s):
        i = int(s)
        return str(vert[i]) if i < len(vert) and vert[i] >= 0 else f"{i} (added by a fill)"

    def f(s):
        i = int(s)
        return str(face[i]) if i < len(face) and face[i] >= 0 else f"{i} (a fill triangle)"

    def sub(mt):
        if mt.group(2) is not None:  # a tuple of vertex ids
            ids = [v(x) for x in mt.group(2, 3, 4) if x is not None]
            return (mt.group(1) or "") + "(" + ", ".join(ids) + ")"
        if mt.group(6) is not None:
            out = mt.group(5) + f(mt.group(6))
            return out + (f" and {f(mt.group(7))}" if mt.group(7) else "")
        return mt.group(8) + v(mt.group(9))

    return _NUMBERS.sub(sub, message)


# --------------------------------------------------------------------------- checks


def _landmark_piece(landmarks, fp, vp, count, which):
    """The piece holding every landmark; LandmarkError naming the pieces if several."""
    pieces = [int(fp[int(face_and_bary(lm)[0])]) if is_face_point(lm)
              else int(vp[int(lm)]) for lm in landmarks.values()]
    labels = list(landmarks)
    if -1 in pieces:
        j = pieces.index(-1)
        raise LandmarkError(f"{which} landmark '{labels[j]}' is vertex {int(landmarks[labels[j]])}, "
                            "which belongs to no face")
    found = sorted(set(pieces))
    if len(found) == 1:
        return found[0]
    sizes = np.bincount(fp, minlength=count)
    parts = []
    for p in found:
        names = [f"'{labels[j]}'" for j, q in enumerate(pieces) if q == p]
        parts.append(f"piece {p} ({int(sizes[p])} faces): landmark{'s' if len(names) > 1 else ''} "
                     + ", ".join(names))
    raise LandmarkError(f"{which} landmarks are on {len(found)} pieces of the mesh ("
                        + "; ".join(parts) + "); all landmarks must be on the piece to register")


def _check_genus(F, faces, ne, loops, where):
    """MeshError unless the faces ``faces`` (with ``ne`` edges and the boundary ``loops``)
    are a sphere with openings."""
    nv = int(np.count_nonzero(np.bincount(_rows(F, faces).ravel())))
    chi = nv - ne + len(faces)
    twice = 2 - chi - len(loops)
    if twice == 0:
        return
    if twice > 0 and twice % 2 == 0:
        raise MeshError(f"{where}it has {twice // 2} handle(s) (Euler characteristic {chi} with "
                        f"{len(loops)} boundary loop(s)); cut them open to a disk or a sphere")
    raise MeshError(f"{where}it is not a manifold (Euler characteristic {chi} with {len(loops)} "
                    "boundary loop(s)): some vertex joins separate fans of faces")


def _outer_index(loops, outer, where):
    if outer is None:
        return 0
    for i, loop in enumerate(loops):
        if int(outer) in set(loop.tolist()):
            return i
    sizes = ", ".join(str(len(l)) for l in loops)
    raise MeshError(f"{where}the outer boundary was named by vertex {int(outer)}, which is on none of "
                    f"its boundary loops (it has {len(loops)}: {sizes} vertices); name a vertex on "
                    "the loop that should become the circle")


def _check_off_outer(landmarks, loop, F, which):
    """LandmarkError for a landmark on the outer loop (the circle of the disk map)."""
    on = set(loop.tolist())
    for j, lm in ((f"'{k}'", v) for k, v in landmarks.items()):
        if is_face_point(lm):
            f, b = face_and_bary(lm)
            corners = [int(c) for c, w in zip(F[int(f)], b) if w > 1e-12]
            if len(corners) == 2 and set(corners) <= on and _adjacent(loop, *corners):
                raise LandmarkError(f"{which} landmark {j} (face {int(f)}) is on an edge of the outer "
                                    f"boundary loop ({len(loop)} vertices); landmarks must be inside "
                                    "the mesh")
        elif int(lm) in on:
            raise LandmarkError(
                f"{which} landmark {j} is vertex {int(lm)}, which is on the outer boundary loop "
                f"({len(loop)} vertices), the circle of the disk map; landmarks must be inside the "
                "mesh (on the rim of an opening is fine: name another loop as the outer one)")


def _adjacent(loop, a, b):
    i = int(np.flatnonzero(loop == a)[0])
    return b in (int(loop[i - 1]), int(loop[(i + 1) % len(loop)]))


def _carried_pieces(fp, count, piece):
    sizes = np.bincount(fp, minlength=count)
    return [{"piece": p, "faces": int(sizes[p])} for p in range(count) if p != piece]


# --------------------------------------------------------------------------- regions


def edge_graph(V, F, n=None):
    """(n,n) sparse matrix of the edge lengths of F (symmetric)."""
    n = len(V) if n is None else n
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    G = sp.csr_matrix((np.maximum(w, 1e-300), (E[:, 0], E[:, 1])), shape=(n, n))
    return G.maximum(G.T)


def _open_closed(V, F, faces, lm_vertices):
    """The faces of a closed piece to keep: all but a cap around the vertex farthest (along
    the surface) from the landmarks, of radius ``OPEN_RADIUS`` of that distance."""
    G = edge_graph(V, F[faces])
    d = dijkstra(G, directed=False, indices=lm_vertices, min_only=True)
    d[~np.isfinite(d)] = -1
    far = int(np.argmax(d))
    e = dijkstra(G, directed=False, indices=far, limit=OPEN_RADIUS * d[far] * 1.0001)
    inside = np.isfinite(e)
    cap = inside[F[faces]].all(axis=1) | (F[faces] == far).any(axis=1)
    return _disk_region(F, faces[~cap], lm_vertices)


def _disk_region(F, faces, lm_vertices):
    """Of the faces ``faces``, those joined through edges to the landmarks' faces, less
    the faces at vertices where the boundary would touch itself (repeated until none)."""
    for _ in range(64):
        faces = _component(F, faces, lm_vertices)
        Fp = F[faces]
        tail, head = Fp.ravel(), Fp[:, [1, 2, 0]].ravel()
        n = int(Fp.max()) + 1
        key = tail * n + head
        lone = ~np.isin(key, head * n + tail)
        starts = np.bincount(tail[lone], minlength=n)
        pinch = np.flatnonzero(starts > 1)
        if not len(pinch):
            return faces
        hit = np.isin(Fp, pinch).any(axis=1) & ~np.isin(Fp, lm_vertices).any(axis=1)
        if not hit.any():
            return faces
        faces = faces[~hit]
    return faces


def _component(F, faces, lm_vertices):
    """The faces of ``faces`` connected through shared edges to the first landmark's."""
    Fp = F[faces]
    m = len(Fp)
    tail, head = Fp.ravel(), Fp[:, [1, 2, 0]].ravel()
    n = int(Fp.max()) + 1
    key = np.minimum(tail, head) * n + np.maximum(tail, head)
    order = np.argsort(key, kind="stable")
    sk = key[order]
    pair = np.flatnonzero(sk[1:] == sk[:-1])
    a, b = order[pair] // 3, order[pair + 1] // 3
    A = sp.csr_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(m, m))
    _, lab = connected_components(A, directed=False)
    at = np.flatnonzero(np.isin(Fp, lm_vertices).any(axis=1))
    if not len(at):
        raise MeshError("no face left around the landmarks")
    return faces[lab == lab[at[0]]]


# --------------------------------------------------------------------------- fills


def fill_opening(P):
    """Fill triangles closing one opening: rings shrinking to a centre vertex.

    A loop of k vertices gets about k / 2 pi rings (at most ``FILL_RINGS``), ring j with
    about k (1 - j/R) vertices, neighbouring rings zipped together by their arc-length
    parameter, and the new vertices placed as the discrete harmonic (uniform Laplacian)
    membrane spanning the rim. Triangles are close to equilateral where the rim is
    round, and no vertex has a large valence (the rims of a fan, docs/math.md section 12).

    Parameters
    ----------
    P : (k,3) float64
        The rim, in loop order with the mesh on its left (as
        :func:`solver.boundary_loop.boundary_loops` gives it).

    Returns
    -------
    X : (q,3) float64
        The new vertices.
    T : (t,3) int64
        Triangles on the rim (ids 0..k-1) and the new vertices (k..k+q-1), oriented with
        the mesh: rim edge (i, i+1) is used as (i+1, i).
    """
    P = np.asarray(P, dtype=np.float64)
    k = len(P)
    if k == 3:
        return np.zeros((0, 3)), np.array([[2, 1, 0]], dtype=np.int64)
    R = int(min(FILL_RINGS, max(1, round(k / (2 * np.pi)))))
    seg = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    s_rim = np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / max(seg.sum(), 1e-300)
    rings, params, X = [np.arange(k)], [s_rim], []
    c = P.mean(axis=0)
    nxt = k
    for j in range(1, R):
        nj = max(3, int(round(k * (1 - j / R))))
        s = np.arange(nj) / nj
        X.append(c + (1 - j / R) * (_on_loop(P, s_rim, seg, s) - c))
        rings.append(nxt + np.arange(nj))
        params.append(s)
        nxt += nj
    X.append(c[None])
    T = [_zip(rings[j], params[j], rings[j + 1], params[j + 1]) for j in range(len(rings) - 1)]
    last = rings[-1]
    T.append(np.column_stack([np.roll(last, -1), last, np.full(len(last), nxt)]))
    X = np.vstack(X)
    T = np.vstack(T).astype(np.int64)
    return _membrane(P, X, T), T


def _on_loop(P, s_rim, seg, s):
    """Points of the closed polyline P at arc-length fractions s."""
    k = len(P)
    i = np.searchsorted(s_rim, s, side="right") - 1
    t = (s - s_rim[i]) * seg.sum() / np.maximum(seg[i], 1e-300)
    return P[i] + np.clip(t, 0, 1)[:, None] * (P[(i + 1) % k] - P[i])


def _zip(A, sa, B, sb):
    """Triangles between ring A (outer) and ring B (inner), both in loop order from
    parameter 0: each A edge used backwards, each B edge forwards."""
    na, nb = len(A), len(B)
    i = j = 0
    tris = []
    while i < na or j < nb:
        ta = sa[i + 1] if i + 1 < na else 1.0 + sa[0]
        tb = sb[j + 1] if j + 1 < nb else 1.0 + sb[0]
        if j >= nb or (i < na and ta <= tb):
            tris.append((A[(i + 1) % na], A[i % na], B[j % nb]))
            i += 1
        else:
            tris.append((A[i % na], B[j % nb], B[(j + 1) % nb]))
            j += 1
    return np.array(tris, dtype=np.int64)


def _membrane(P, X, T):
    """The new vertices X of a fill moved to the uniform-Laplacian harmonic membrane over
    the rim P (each the mean of its neighbours)."""
    k, q = len(P), len(X)
    if q <= 1:
        return X if q == 0 else P.mean(axis=0)[None]
    E = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
    A = sp.csr_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(k + q, k + q))
    A = ((A + A.T) > 0).astype(np.float64)
    L = sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A
    L = L.tocsr()
    inner = np.arange(k, k + q)
    rhs = -(L[inner][:, :k] @ P)
    return np.column_stack([sla.spsolve(L[inner][:, inner].tocsc(), rhs[:, d]) for d in range(3)])
