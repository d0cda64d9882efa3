"""Where to compute: the part of each surface the registration is made on (docs/math.md
section 12).

A disk conformal map is unique up to a Moebius map, and it places the landmarks where the
surface's shape says: on a face mask they spread over the disk (the largest distance from
their conformal centre is 0.3 to 0.55 on the shared faces), on a whole head, whose neck is
the only boundary, the face is a small cap far (conformally) from that boundary and the
landmarks crowd within 0.03 of each other. The extremal map between a crowded and a
spread disk must stretch the crowded face tenfold and squeeze the rest of the head into
the rim of the face mask: more than a hundred stages of landmark motion, `|mu|` near 1 and
folds on the surface. Between two crowded disks the map is cheap, but its constant `|mu|`
is spread over the back of the head, where it accumulates into centimetres of drift.

Whether a surface wraps around its landmarks that way shows before any disk map, in its
isoperimetric ratio ``L^2 / (4 pi A)`` (``L`` the length of its outer loop, ``A`` its area;
1 for a round flat disk): the shared faces measure 0.72-0.94, the ICT head 0.18, and a
closed mesh opened by a small cap far less. So:

- a side is *enclosing* when its ratio is below ``ENCLOSING``;
- enclosing onto not (a head onto a face): before any disk map, the enclosing side is cut
  down to the part that has a counterpart on the other surface (:func:`matched_faces`: near
  it once a similarity fit on the landmarks puts one on the other, and facing the same way,
  which leaves out the back of the head and the inside of the mouth and the eye sockets as
  well); only that part is mapped to the disk;
- enclosing onto enclosing (a head onto a head): both are mapped, then each is cut down to
  the conformal disk around its landmarks in which they reach ``TRIM_SPREAD`` of its radius
  (:func:`conformal_disk_faces`, from :func:`landmark_spread`), and mapped again;
- otherwise both are computed on whole, as before.

What is cut away is carried (:mod:`solver.carry`).
"""

from typing import NamedTuple, Optional

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph  # noqa: F401 (sp.csgraph)

from .landmarks import landmark_corners, landmark_positions
from .raster_locator import face_adjacency
from .unfold import face_normals
from .unmatched import UNMATCHED_DISTANCE, similarity

#: A side whose isoperimetric ratio (outer loop length^2 / (4 pi area)) is below this
#: encloses its landmarks (faces measure 0.72-0.94, the ICT head 0.18); there, the spread of
#: the landmarks in the disk map is 0.03 against 0.30-0.55 on the faces.
ENCLOSING = 0.4
#: Two crowded sides are each cut to the conformal disk in which the landmarks reach this
#: share of its radius (ICT head onto the smiling head, mean error over the skin: 0.6
#: gives 0.86 cm, 0.8 gives 0.77 cm; the closest-point baseline 0.81 cm).
TRIM_SPREAD = 0.8
#: A face is matched when its vertices' normals, once fitted, are within this angle's
#: cosine of the normal of the nearest point of the other surface (60 degrees).
NORMAL_COS = 0.5
#: A hole left by matched_faces is put back up to this many rings of faces into it (all of
#: a nostril or an eyelid, the rims of the mouth and the eye sockets of a head: ICT's head
#: onto the ICT random00 face, the face area's mean distance to its true partners with the
#: fit, 0 rings 8.0 mm, 1: 7.5, 2: 2.6, 4: 2.7, 8: 2.6, all of every hole 4.8).
HOLE_RINGS = 2
#: Faces within this many rings of a landmark are always kept.
PROTECT_RINGS = 2
#: A face of a cut side is conformally remote when its disk map shrinks its area below
#: this share of the median shrink (whole face masks: 5.3e-4 at the least, on ICT's
#: face; ICT's head cut to what corresponds to the random00 smiling face: 655 faces below
#: 1e-3, down to 1e-12, holding 280 of the 293 faces that collapse in the shape key).
REMOTE_SCALE = 1e-5
#: Rounds of cutting conformally remote faces away and mapping again.
REMOTE_ROUNDS = 4


class Focus(NamedTuple):
    """What :func:`choose` decided: the faces of each computation disk to keep (None: all;
    for the rule 'conformal', decided after the disk maps by :func:`conformal_keep`)."""

    keep_s: Optional[np.ndarray]
    keep_t: Optional[np.ndarray]
    ratio_s: float
    ratio_t: float
    rule: str  # 'whole', 'matched source', 'matched target', 'conformal'


def isoperimetric_ratio(surface):
    """``L^2 / (4 pi A)`` of a computation disk: its boundary loop's length, its area."""
    from .boundary_loop import boundary_loop

    V, F = surface.V, surface.F
    loop = boundary_loop(F)
    L = float(np.linalg.norm(V[loop] - V[np.roll(loop, -1)], axis=1).sum())
    A = 0.5 * float(np.linalg.norm(face_normals(V, F), axis=1).sum())
    return L * L / (4 * np.pi * A) if A > 0 else 1.0


def landmark_spread(uv, F, b):
    """How far the landmarks spread in a disk map: the largest ``|p_i|`` once a disk
    Moebius map puts their centroid at 0 (a fixed-point iteration on the centre).

    Parameters
    ----------
    uv : (n,2) float64
    F : (m,3) int64
    b : list of int or FacePoint

    Returns
    -------
    spread : float
        In [0, 1).
    centre : complex
        The point ``a`` of the disk moved to 0 (``w = (z - a) / (1 - conj(a) z)``).
    """
    p = landmark_positions(b, uv, F)
    z = p[:, 0] + 1j * p[:, 1]
    a = 0j
    for _ in range(50):
        w = (z - a) / (1 - np.conj(a) * z)
        c = w.mean()
        a = (c + a) / (1 + np.conj(a) * c)  # the point the centroid of w comes from
        if abs(c) < 1e-12:
            break
    w = (z - a) / (1 - np.conj(a) * z)
    return float(np.abs(w).max()), complex(a)


def choose(src, tgt, names, holes=True):
    """Decide where to compute (module docstring), before the disk maps: a :class:`Focus`.

    ``src``, ``tgt`` are :class:`solver.pieces.Surface`; ``names`` the landmark names;
    ``holes``: :func:`matched_faces`'s (True for the fit, which follows the surface the
    holes put back give it; the extremal map alone is better off with fills there: ICT's
    head onto the SFM face and back, on the 43 ibug points, 1.12x and 1.08x the baseline
    with fills, 1.37x and 1.36x with the holes put back; with the fit 1.17x and 1.03x
    against 1.03x and 1.02x).
    """
    qs, qt = isoperimetric_ratio(src), isoperimetric_ratio(tgt)
    es, et = qs < ENCLOSING, qt < ENCLOSING
    if es and et:
        return Focus(None, None, qs, qt, "conformal")
    b_s = [src.landmarks[k] for k in names]
    b_t = [tgt.landmarks[k] for k in names]
    P = landmark_positions(b_s, src.V, src.F)
    Q = landmark_positions(b_t, tgt.V, tgt.F)
    if es:
        return Focus(matched_faces(src.V, src.F, tgt.V, tgt.F, P, Q, b_s, holes), None, qs, qt, "matched source")
    if et:
        return Focus(None, matched_faces(tgt.V, tgt.F, src.V, src.F, Q, P, b_t, holes), qs, qt, "matched target")
    return Focus(None, None, qs, qt, "whole")


def conformal_keep(surface, uv, names):
    """The faces of a computation disk to keep under the rule 'conformal', from its disk map
    ``uv``: (m,) bool (:func:`conformal_disk_faces`), and the landmarks' spread."""
    b = [surface.landmarks[k] for k in names]
    spread, a = landmark_spread(uv, surface.F, b)
    return conformal_disk_faces(uv, surface.F, a, spread, b), spread


def conformal_disk_faces(uv, F, a, spread, b):
    """Faces inside the conformal disk around the landmarks where they reach
    ``TRIM_SPREAD`` of its radius: all corners within ``spread / TRIM_SPREAD`` of 0 once
    ``a`` is moved to 0. (m,) bool, the landmarks' neighbourhoods always in."""
    z = uv[:, 0] + 1j * uv[:, 1]
    w = np.abs((z - a) / (1 - np.conj(a) * z))
    keep = np.all(w[F] < spread / TRIM_SPREAD, axis=1)
    return keep | _near_landmarks(F, b, len(uv))


def matched_faces(V, F, V_o, F_o, P, Q, b, holes=True):
    """Faces of (V, F) with a counterpart on the other surface (V_o, F_o): (m,) bool.

    The similarity fit of the landmarks ``P`` onto ``Q`` (:func:`solver.unmatched.similarity`)
    puts the surface on the other; a vertex is matched when the nearest vertex of the other
    is within the distance of the unmatched test (``UNMATCHED_DISTANCE`` of the landmarks'
    RMS radius, docs/math.md section 9) and its normal is within 60 degrees of that vertex's
    normal (``NORMAL_COS``). A face is matched when its corners are; the faces within
    ``PROTECT_RINGS`` of a landmark always are. With ``holes``, what that leaves out inside
    the part kept is put back (:func:`enclosed_filled`).
    """
    from scipy.spatial import cKDTree

    s, R, t = similarity(P, Q)
    radius = float(np.sqrt(((Q - Q.mean(axis=0)) ** 2).sum(axis=1).mean()))
    X = s * V @ R.T + t
    dist, j = cKDTree(V_o).query(X)
    facing = np.einsum("ij,ij->i", vertex_normals(V, F) @ R.T, vertex_normals(V_o, F_o)[j]) >= NORMAL_COS
    ok = (dist <= UNMATCHED_DISTANCE * radius) & facing
    keep = _opened(F, _closed(F, ok[F].all(axis=1))) | _near_landmarks(F, b, len(V))
    return enclosed_filled(F, keep) if holes else keep


def _incidence(F, n=None):
    """(m,n) csr: face-vertex incidence of ``F`` (``n`` vertices; by default F's largest id + 1)."""
    rows = np.repeat(np.arange(len(F)), 3)
    n = int(F.max()) + 1 if n is None else n
    return sp.csr_matrix((np.ones(3 * len(F)), (rows, F.ravel())), shape=(len(F), n))


def _grown(A, keep):
    """The faces sharing a vertex with the faces ``keep``."""
    return np.asarray(A @ (A.T @ keep.astype(float) > 0).astype(float)).ravel() > 0


def _shrunk(A, keep):
    """The faces ``keep`` with no vertex on a face left out."""
    return keep & ~(np.asarray(A @ (A.T @ (~keep).astype(float) > 0).astype(float)).ravel() > 0)


def _closed(F, keep):
    """``keep`` grown by a ring of faces then shrunk by one: notches one face wide filled."""
    A = _incidence(F)
    return _shrunk(A, _grown(A, keep))


def _opened(F, keep):
    """``keep`` shrunk by a ring of faces then grown by one: strips and spikes one face
    wide, which the disk map would shrink to slivers, cut off (ICT's smiling head onto the
    smiling random00 face: disk triangles under 1e-6 of the mean 212 -> 57)."""
    A = _incidence(F)
    return _grown(A, _shrunk(A, keep)) & keep


def enclosed_filled(F, keep):
    """``keep`` (m,) bool with its holes filled by their own faces: every part of the faces
    left out that does not reach the boundary of (V, F).

    Inside the part that corresponds, the test of :func:`matched_faces` leaves out the
    places where the nearest vertex of another identity lies across a thin feature (lips,
    nostrils, eyelids, ears: its normal turned away), and a head's cavities (the inside of
    the mouth, the eye sockets), which a face mask closes over. Cut out, they would become
    fills that correspond to nothing, and the fit would bend around them: ICT's head onto
    the ICT random00 face mask lands the face area 8.0 mm from its true partners so (the
    closest-point baseline 4.0 mm), 2.6 mm with them put back ``HOLE_RINGS`` rings deep
    (docs/math.md section 12); the rest of a large hole (the inside of the mouth, the eye
    sockets) is still filled.
    """
    out = ~np.asarray(keep, dtype=bool)
    m = len(F)
    if not out.any() or out.all():
        return ~out
    adj = face_adjacency(F)  # the face across each edge, -1 on the boundary of (V, F)
    rim = (adj < 0).any(axis=1)
    a, c = np.repeat(np.arange(m), 3), adj.ravel()
    both = (c >= 0) & out[a] & out[np.maximum(c, 0)]
    A = sp.coo_matrix((np.ones(int(both.sum())), (a[both], c[both])), shape=(m, m))
    _, label = sp.csgraph.connected_components(A, directed=False)
    filled = np.ones(m, dtype=bool)
    filled[np.unique(label[out & rim])] = False
    hole = out & filled[label]
    keep = ~out
    mark = np.zeros(int(F.max()) + 1, dtype=bool)
    for _ in range(HOLE_RINGS):
        mark[F[keep]] = True
        keep = keep | (hole & mark[F].any(axis=1))
    return keep


def conformally_remote(V, F, uv):
    """(m,) bool: the faces of a disk map ``uv`` (n,2) of (V, F) that it shrinks below
    ``REMOTE_SCALE`` of the median (their disk area over their area).

    A cut to what corresponds can leave a part joined to the rest by a narrow neck (a
    strip along the cut, a deep fold of a cavity put back): the conformal map shrinks it
    exponentially in the neck's length over its width (docs/math.md section 12), to
    slivers a disk automorphism turns over and a shape key collapses to zero area, and
    nothing on the other surface lands there. Cut away, it is carried like the rest of
    what is left out.
    """
    from .beltrami_coefficient import signed_areas

    a3 = 0.5 * np.linalg.norm(face_normals(V, F), axis=1)
    scale = signed_areas(uv, F) / np.maximum(a3, np.finfo(float).tiny)
    remote = scale < REMOTE_SCALE * np.median(scale)
    mark = np.zeros(int(F.max()) + 1, dtype=bool)
    mark[F[remote]] = True
    return mark[F].any(axis=1)  # with the ring around: the neck too


def rim_faces(F):
    """(m,) bool: the faces of a disk (V, F) with all three corners on its boundary loop.

    On a cut side they are the cut's ears and bridges: the disk map puts all three
    corners on the circle, the landmark map onto the other surface's boundary, and the
    shape key collapses them onto that boundary curve (ICT's smiling head onto the smiling
    random00 face: 10 of the 11 faces collapsed once the remote ones are cut away).
    """
    from .boundary_loop import boundary_loop

    on = np.zeros(int(F.max()) + 1, dtype=bool)
    on[boundary_loop(F)] = True
    return on[F].all(axis=1)


def vertex_normals(V, F):
    """(n,3) unit area-weighted vertex normals (0 for a vertex in no face)."""
    nrm = face_normals(V, F)
    corners = F.T.ravel()  # every face's first corner, then every second, then every third:
    # the order np.add.at(N, F[:, i], nrm) for i = 0, 1, 2 adds them in, so the same sums
    N = np.column_stack([np.bincount(corners, weights=np.tile(nrm[:, d], 3), minlength=len(V))
                         for d in range(3)])
    return N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)


def _near_landmarks(F, b, n):
    """(m,) bool: the faces within ``PROTECT_RINGS`` rings of the landmarks."""
    mark = np.zeros(n, dtype=bool)
    mark[landmark_corners(b, F)] = True
    A = _incidence(F, n)
    faces = np.asarray(A @ mark.astype(float)).ravel() > 0  # the first ring
    for _ in range(PROTECT_RINGS - 1):
        faces = _grown(A, faces)
    return faces
