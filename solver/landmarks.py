"""Landmarks: reading, checking, matching by name, and positions on a mesh.

A landmark is either a vertex id (int, 0-based position in the mesh file) or a point
inside a face, :class:`FacePoint` ``(face, bary)``. Landmark files are JSON objects::

    {"nose_tip": 4857, "chin": {"face": 1200, "bary": [0.2, 0.3, 0.5]}}
"""

import json
import math
import numbers
from pathlib import Path
from typing import NamedTuple, Tuple

import numpy as np

from .boundary_loop import boundary_edges
from .closest_points import closest_point_barycentric
from .errors import LandmarkError
from .io.read_file import read_file
from .tolerances import BARY_NEG, BARY_SUM, BARY_ZERO, SNAP_REL


class FacePoint(NamedTuple):
    """A point inside (or on the edge of) face ``face`` with barycentric ``bary``.

    ``bary`` weights the face's corners ``F[face, 0], F[face, 1], F[face, 2]``; it is
    non-negative and sums to 1.
    """

    face: int
    bary: Tuple[float, float, float]


def is_face_point(x):
    """Whether the landmark ``x`` is a point inside a face rather than a vertex id.

    The one test the solver uses: a :class:`FacePoint` (or any object with ``face`` and
    ``bary``) or a ``(face, (a, b, c))`` pair is a face point; anything else is read as a
    vertex id.
    """
    if hasattr(x, "face") and hasattr(x, "bary"):
        return True
    return isinstance(x, tuple) and len(x) == 2 and np.ndim(x[1]) == 1


def face_and_bary(x):
    """``(face, bary)`` of a face point in any form :func:`is_face_point` accepts."""
    return (x.face, x.bary) if hasattr(x, "face") else x


def _where(source):
    return f"{source}: " if source else ""


def _parse_value(label, value, where):
    """A landmark value to int | FacePoint (types, signs and sums only; no mesh yet).

    ``label`` names the landmark in messages (``'nose_tip'``, or a position ``3``). JSON's
    ``{"face": f, "bary": [a, b, c]}`` and the face points of :func:`is_face_point` become
    FacePoints with ``bary`` clipped at 0 and normalised.
    """
    if isinstance(value, bool):
        raise LandmarkError(f"{where}landmark {label} is {json.dumps(value)}, expected a vertex id (non-negative integer)")
    if isinstance(value, numbers.Integral):
        if value < 0:
            raise LandmarkError(f"{where}landmark {label} is vertex {_short(value)}; vertex ids are 0-based and "
                                "non-negative")
        if value >= 2 ** 62:
            raise LandmarkError(f"{where}landmark {label} is vertex {_short(value)}, far beyond any mesh")
        return int(value)
    if isinstance(value, numbers.Real):
        if math.isfinite(value) and float(value).is_integer():
            return _parse_value(label, int(value), where)
        raise LandmarkError(f"{where}landmark {label} is {value!r}, expected a vertex id (non-negative integer)")
    if isinstance(value, dict) and set(value) == {"face", "bary"}:
        return _parse_face_point(label, value["face"], value["bary"], where)
    if is_face_point(value):
        return _parse_face_point(label, *face_and_bary(value), where)
    if isinstance(value, dict):
        raise LandmarkError(
            f"{where}landmark {label} is an object with keys {sorted(value)}, "
            "expected {\"face\": f, \"bary\": [a, b, c]}"
        )
    raise LandmarkError(
        f"{where}landmark {label} is {type(value).__name__} {json.dumps(value) if isinstance(value, (list, str)) else value!r}, "
        "expected a vertex id or {\"face\": f, \"bary\": [a, b, c]}"
    )


def _short(n):
    """An integer for a message: itself, or its first digits and length when it is long."""
    t = str(int(n))
    return t if len(t) <= 20 else f"{t[:8]}... ({len(t.lstrip('-'))} digits)"


def _parse_face_point(label, face, bary, where):
    if isinstance(face, bool) or not isinstance(face, numbers.Integral):
        if not (isinstance(face, numbers.Real) and math.isfinite(face) and float(face).is_integer()):
            raise LandmarkError(f"{where}landmark {label} has face {face!r}, expected a face index (non-negative integer)")
    face = int(face)
    if face < 0 or face >= 2 ** 62:
        raise LandmarkError(f"{where}landmark {label} is on face {_short(face)}; face indices are 0-based, "
                            "non-negative and within the mesh")
    try:
        b = np.asarray(bary, dtype=np.float64)
    except (TypeError, ValueError):
        raise LandmarkError(f"{where}landmark {label} has bary {bary!r}, expected 3 numbers") from None
    if b.shape != (3,) or not np.all(np.isfinite(b)):
        raise LandmarkError(f"{where}landmark {label} has bary {bary!r}, expected 3 finite numbers")
    if np.any(b < -BARY_NEG):
        raise LandmarkError(f"{where}landmark {label} has a negative barycentric coordinate in {b.tolist()}")
    if abs(b.sum() - 1.0) > BARY_SUM:
        raise LandmarkError(
            f"{where}landmark {label} has bary {b.tolist()} summing to {b.sum():.9g}, expected 1"
        )
    b = np.clip(b, 0.0, None)
    b = b / b.sum()
    return FacePoint(face, tuple(float(x) for x in b))


def read_landmarks(path):
    """Read a landmark file.

    Parameters
    ----------
    path : str or os.PathLike
        JSON object ``{"name": vertex_id}`` (0-based) or
        ``{"name": {"face": f, "bary": [a, b, c]}}`` (bary non-negative, summing to 1
        within 1e-6; it is normalised).

    Returns
    -------
    landmarks : dict[str, int | FacePoint]
        In file order.

    Raises
    ------
    LandmarkError
        Missing, empty or unreadable file, malformed JSON (with line and column), a
        top-level value that is not an object, a name given twice, a value of the wrong
        type, a negative or non-integer id, a bad ``bary``, or no landmarks at all. The
        message names the file and the landmark. Ranges against a mesh are checked by
        :func:`validate_landmarks`.
    """
    path = Path(path)
    data = read_file(path, LandmarkError)
    try:
        text = data.decode("utf-8-sig").replace("\r\n", "\n").replace("\r", "\n")  # as text mode reads it
    except UnicodeDecodeError as e:
        raise LandmarkError(f"{path}: not a UTF-8 text file ({e.reason} at byte {e.start})") from None
    if not text.strip():
        raise LandmarkError(f"{path}: file is empty")

    def pairs(items):
        seen = {}
        for k, v in items:
            if k in seen:
                raise LandmarkError(f"{path}: landmark '{k}' is given twice")
            seen[k] = v
        return seen

    try:
        data = json.loads(text, object_pairs_hook=pairs)
    except json.JSONDecodeError as e:
        raise LandmarkError(f"{path}: malformed JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise LandmarkError(f"{path}: JSON nested too deeply to read; a landmark file is one object "
                            '{"name": vertex_id, ...}') from None
    except ValueError as e:  # an integer of thousands of digits (Python's conversion limit)
        raise LandmarkError(f"{path}: a number in the file is too long to read ({e}); vertex ids "
                            "are small non-negative integers") from None
    if not isinstance(data, dict):
        raise LandmarkError(
            f"{path}: expected a JSON object {{\"name\": vertex_id, ...}}, got {type(data).__name__}"
        )
    if not data:
        raise LandmarkError(f"{path}: no landmarks (the object is empty)")
    where = f"{path}: "
    return {str(k): _parse_value(f"'{k}'", v, where) for k, v in data.items()}


def validate_landmarks(landmarks, V, F, source=None, boundary=None):
    """Check landmarks against a (validated) disk mesh.

    Parameters
    ----------
    landmarks : dict[str, int | FacePoint]
        As from :func:`read_landmarks` (or built in code; values are re-checked).
    V : (n,3) float64
    F : (m,3) int64
        A validated disk mesh (see :func:`solver.validate.validate_mesh`).
    source : str, optional
        Where the landmarks come from (e.g. the file path), to name in messages.
    boundary : (k,2) int array_like, optional
        The edges a landmark must not lie on (default: every boundary edge of ``F``).
        A mesh as it comes (several pieces, openings) passes only its outer loop's edges,
        or none, since a landmark on the rim of an opening is inside the disk the solver
        computes on (docs/math.md section 12).

    Returns
    -------
    landmarks : dict[str, int | FacePoint]
        Same names and order; a FacePoint whose bary has a single non-zero entry becomes
        that vertex's id, bary normalised.

    Raises
    ------
    LandmarkError
        No landmarks, a vertex id or face out of range, a landmark on the mesh boundary
        (a boundary vertex, or a face point on a boundary edge), or two landmarks on one
        vertex or point.
    """
    where = _where(source)
    if not isinstance(landmarks, dict) or not landmarks:
        raise LandmarkError(f"{where}no landmarks")
    E = None if boundary is None else np.asarray(boundary, dtype=np.int64).reshape(-1, 2)
    checked = _on_mesh([(f"'{name}'", value) for name, value in landmarks.items()], len(V), F, where, E)
    return dict(zip(landmarks, checked))


def validate_landmark_list(b, V, F, loop=None):
    """Check a sequence of landmarks against a mesh, as :func:`validate_landmarks` does.

    The disk-level solvers take their landmarks this way; messages name a landmark by
    its position in ``b``.

    Parameters
    ----------
    b : sequence of int, FacePoint or (face, bary)
    V : (n,d) float64
    F : (m,3) int64
    loop : (k,) int64, optional
        The mesh's one boundary loop in order, when the caller has it (saves finding the
        boundary edges again).

    Returns
    -------
    landmarks : list of int | FacePoint

    Raises
    ------
    LandmarkError
        As :func:`validate_landmarks`.
    """
    if len(b) == 0:
        raise LandmarkError("no landmarks given")
    E = None if loop is None else np.column_stack([loop, np.roll(loop, -1)])
    return _on_mesh([(str(j), x) for j, x in enumerate(b)], len(V), F, "", E)


def _on_mesh(items, n, F, where, E=None):
    """``[(label, value)]`` parsed and checked against a mesh of ``n`` vertices ``F`` (its
    boundary edges ``E`` (k,2), found here when not given)."""
    F = np.asarray(F, dtype=np.int64)
    E = boundary_edges(F) if E is None else E
    on_bnd = np.zeros(n, dtype=bool)
    on_bnd[E.ravel()] = True
    bnd_edges = set(zip(np.minimum(E[:, 0], E[:, 1]).tolist(), np.maximum(E[:, 0], E[:, 1]).tolist()))
    out = []
    seen = {}
    for label, value in items:
        lm = _parse_value(label, value, where)
        if isinstance(lm, FacePoint):
            lm, key = _face_point_on_mesh(label, lm, F, bnd_edges, where)
        if not isinstance(lm, FacePoint):
            if lm >= n:
                hint = (" (vertex ids are 0-based, the last is n - 1: were the ids written from 1?)"
                        if lm == n else "")
                raise LandmarkError(f"{where}landmark {label} is vertex {_short(lm)} but the mesh has {n} "
                                    f"vertices{hint}")
            if on_bnd[lm]:
                raise LandmarkError(
                    f"{where}landmark {label} is vertex {lm}, which is on the mesh boundary; "
                    "landmarks must be inside the mesh"
                )
            key = ("vertex", lm)
        if key in seen:
            what = f"vertex {lm}" if key[0] == "vertex" else "the same point"
            raise LandmarkError(f"{where}landmarks {seen[key]} and {label} are both on {what}")
        seen[key] = label
        out.append(lm)
    return out


def _face_point_on_mesh(label, lm, F, bnd_edges, where):
    """A parsed FacePoint on the mesh: the vertex it is at, or itself and a key that is the
    same for the same point given on another face or in another corner order."""
    if lm.face >= len(F):
        raise LandmarkError(f"{where}landmark {label} is on face {lm.face} but the mesh has {len(F)} faces")
    corners = F[lm.face]
    b = np.asarray(lm.bary)
    support = np.flatnonzero(b > BARY_ZERO)
    if len(support) == 1:
        return int(corners[support[0]]), None
    if len(support) == 2:
        a, c = sorted(int(x) for x in corners[support])
        if (a, c) in bnd_edges:
            raise LandmarkError(
                f"{where}landmark {label} (face {lm.face}, bary {list(lm.bary)}) is on boundary "
                f"edge ({a}, {c}); landmarks must be inside the mesh"
            )
        t = float(b[support[list(corners[support]).index(a)]])
        return lm, ("edge", a, c, round(t, 9))
    o = np.argsort(corners)
    return lm, ("face", tuple(corners[o].tolist()), tuple(round(float(x), 9) for x in b[o]))


def match_landmarks(src, tgt, src_label="source", tgt_label="target"):
    """Names present in both landmark sets.

    Parameters
    ----------
    src, tgt : dict[str, int | FacePoint]
    src_label, tgt_label : str
        How to call each side in messages (e.g. include the file path).

    Returns
    -------
    names : list[str]
        In the source's order.

    Raises
    ------
    LandmarkError
        If either side is empty, or a name is on one side only (all such names are listed:
        "landmark 'chin' is in the source landmarks only").
    """
    if not src:
        raise LandmarkError(f"no landmarks in the {src_label} landmarks")
    if not tgt:
        raise LandmarkError(f"no landmarks in the {tgt_label} landmarks")
    only_s = [k for k in src if k not in tgt]
    only_t = [k for k in tgt if k not in src]
    parts = []
    for names, label in ((only_s, src_label), (only_t, tgt_label)):
        if names:
            listed = ", ".join(f"'{k}'" for k in names)
            parts.append(f"landmark{'s' if len(names) > 1 else ''} {listed} "
                         f"{'are' if len(names) > 1 else 'is'} in the {label} landmarks only")
    if parts:
        raise LandmarkError("; ".join(parts) + " (landmarks are matched by name)")
    return [k for k in src]


def landmark_positions(landmarks, V, F):
    """Positions of landmarks on a mesh.

    Parameters
    ----------
    landmarks : sequence of (int | FacePoint), or dict of them (values in order)
    V : (n,d) float64
        Vertex positions (3D surface, or a (n,2) disk map).
    F : (m,3) int64

    Returns
    -------
    P : (k,d) float64
        ``V[i]`` for a vertex id, ``sum(bary * V[F[face]])`` for a FacePoint.
    """
    if isinstance(landmarks, dict):
        landmarks = list(landmarks.values())
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    k = len(landmarks)
    ids = np.zeros((k, 3), dtype=np.int64)
    w = np.zeros((k, 3))
    for i, lm in enumerate(landmarks):
        if is_face_point(lm):
            face, bary = face_and_bary(lm)
            ids[i] = F[int(face)]
            w[i] = bary
        else:
            ids[i] = int(lm)
            w[i, 0] = 1.0
    return np.einsum("kj,kjd->kd", w, V[ids])


def landmark_corners(b, F):
    """(k,) int64, sorted: the vertices of the landmarks ``b`` on the faces ``F`` (a face
    point's: the corners of its face)."""
    out = []
    for lm in b:
        if is_face_point(lm):
            out.extend(int(c) for c in F[int(face_and_bary(lm)[0])])
        else:
            out.append(int(lm))
    return np.unique(np.array(out, dtype=np.int64))


def landmark_from_weights(V, F, ids, weights):
    """A landmark at the weighted average of some vertices, snapped onto the surface.

    Parameters
    ----------
    V : (n,3) float64
    F : (m,3) int64
    ids : (k,) int
        Vertex ids.
    weights : (k,) float
        Non-negative, not all zero (normalised here).

    Returns
    -------
    landmark : int or FacePoint
        The closest point of the surface to ``sum(w_i V[ids_i]) / sum(w)``, searched on
        the faces that touch one of ``ids``. An int (vertex id) when that point is within
        1e-9 of the bounding-box diagonal of a vertex, else a FacePoint.

    Raises
    ------
    LandmarkError
        Empty input, length mismatch, ids out of range, negative or all-zero weights.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    ids = np.asarray(ids)
    w = np.asarray(weights, dtype=np.float64)
    if ids.ndim != 1 or len(ids) == 0:
        raise LandmarkError(f"ids must be a non-empty (k,) array of vertex ids, got shape {ids.shape}")
    if ids.dtype.kind not in "iu":
        raise LandmarkError(f"ids must be integers, got dtype {ids.dtype}")
    if w.shape != ids.shape:
        raise LandmarkError(f"weights must have the shape of ids {ids.shape}, got {w.shape}")
    bad = np.flatnonzero((ids < 0) | (ids >= len(V)))
    if len(bad):
        raise LandmarkError(f"vertex id {int(ids[bad[0]])} out of range (the mesh has {len(V)} vertices)")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise LandmarkError(f"weights must be finite and non-negative, got {w.tolist()[:10]}")
    if w.sum() <= 0:
        raise LandmarkError("weights are all zero")
    p = (w[:, None] * V[ids]).sum(axis=0) / w.sum()

    touch = np.zeros(len(V), dtype=bool)
    touch[ids] = True
    faces = np.flatnonzero(touch[F].any(axis=1))
    if len(faces) == 0:
        raise LandmarkError(f"none of the vertices {ids.tolist()[:10]} belongs to a face")
    bary = closest_point_barycentric(p, V[F[faces, 0]], V[F[faces, 1]], V[F[faces, 2]])
    q = np.einsum("fj,fjd->fd", bary, V[F[faces]])
    d2 = np.sum((q - p) ** 2, axis=1)
    best = int(np.argmin(d2))
    f = int(faces[best])
    b = bary[best]
    point = q[best]
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    corner_d = np.linalg.norm(V[F[f]] - point, axis=1)
    j = int(np.argmin(corner_d))
    if corner_d[j] <= SNAP_REL * diag:
        return int(F[f, j])
    b = np.clip(b, 0.0, None)
    b = b / b.sum()
    return FacePoint(f, tuple(float(x) for x in b))
