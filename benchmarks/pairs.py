"""The benchmark pairs and how a dense correspondence is scored on them.

Every benchmark that compares registration methods (ours, the closest-point baseline,
MeshMonk, non-rigid ICP) reads its pairs and scores from here, so that all of them are
measured the same way.

A pair is a source mesh, a target mesh, their landmarks (the seven shared names) and the
points whose true partners are known:

- ``vertices``: the two meshes share their triangulation (ICT identities and
  expressions, SFM identities), so source vertex i's true partner is target vertex i;
  every vertex is scored.
- ``ibug``: faces of different models (ICT, SFM, MediaPipe), scored on the ibug 68 points
  defined on both (:func:`ibug_points`) that are not constrained as landmarks.

Errors are distances in units of the target's outer-eye distance (the sets use different
units and scales).

Beside the errors (:func:`score`), :func:`quality` measures what any method's result does
to the surfaces, from nothing but where each source vertex lands: flipped triangles
(:func:`flipped_triangles`, the judgement of the registration's ``surface_folds``),
degenerate triangles (:func:`degenerate_triangles`), the share of the target covered twice
or more (:func:`covered_twice`) and the landmark error (:func:`landmark_error`).
:func:`timed` is every benchmark's clock (wall and CPU).

The MediaPipe face (vertex i is MediaPipe's face landmark i) names no ibug points, but its
lip contours (MediaPipe's ``face_mesh_connections.py``: outer lips 61, 185, 40, 39, 37, 0,
267, ..., 291, ..., 17, ...; inner lips 78, 191, 80, 81, 82, 13, 312, ..., 308, ..., 14,
...) define six of them exactly: where each contour crosses the midline (0, 17, 13, 14:
ibug 52, 58, 63, 67, the top and bottom of the lips and the inner edges of both lips) and
the inner contour's corners (78, 308: ibug 61, 65; its outer corners 61, 291 are the
landmarks). Those six are :data:`MEDIAPIPE_IBUG`. Its other named points do not serve:
the chin (152, ibug 9) and ``forehead_top`` lie on its boundary, where every method's
answer is decided by how it treats the boundary, and the nose base (2, "noseBottom") sits
between the columella's foot and the philtrum (ICT's ibug 34 is the deepest point between
nose and lip, MediaPipe's 164), half a centimetre apart, as large as the errors ranked.
Six points along the lips make a narrow score: the pair ranks how methods place the lips,
nothing else.
"""

import json
import os
import statistics
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"


class Pair(NamedTuple):
    source: str  # path under ../shared/data
    target: str
    scored: str  # 'vertices' or 'ibug'
    held_out: bool  # True: not one of the two pairs the methods are tuned on


PAIRS = {
    "ict_smile": Pair("ict/ict_neutral_face.obj", "ict/ict_random00_seed2024_smile.obj", "vertices", False),
    "ict_sfm": Pair("ict/ict_random01_seed2024.obj", "sfm/sfm_mean.obj", "ibug", False),
    "ict_identity": Pair("ict/ict_neutral_face.obj", "ict/ict_random01_seed2024.obj", "vertices", True),
    "sfm_identity": Pair("sfm/sfm_random00_seed2024.obj", "sfm/sfm_mean.obj", "vertices", True),
    "sfm_ict": Pair("sfm/sfm_mean.obj", "ict/ict_random00_seed2024.obj", "ibug", True),
    "ict_mediapipe": Pair("ict/ict_neutral_face.obj", "mediapipe/canonical_face_model.obj", "ibug", True),
}

#: ibug 68 number (1-based) -> MediaPipe face vertex, from MediaPipe's lip contours (above).
MEDIAPIPE_IBUG = {52: 0, 58: 17, 61: 78, 63: 13, 65: 308, 67: 14}
#: Where the shared data keeps each face set's ibug points: (file, key).
IBUG_FILES = {"ict": ("ict/ict_landmarks.json", "landmarks68_multipie_0based"),
              "sfm": ("sfm/sfm_landmarks.json", "ibug68_to_sfm_vertex_0based")}


class LoadedPair(NamedTuple):
    name: str
    source: object  # solver.io.read_mesh.Mesh
    target: object
    landmarks_s: dict  # name -> vertex id
    landmarks_t: dict
    scored_s: np.ndarray  # (k,) source vertex ids scored
    scored_t: np.ndarray  # (k,) their true partners on the target
    eye: float  # the target's outer-eye distance


def landmarks_of(rel):
    """The ``{name: vertex id}`` landmarks beside a shared mesh."""
    return json.loads((DATA / (rel[:-4] + ".landmarks.json")).read_text())


def load_pair(name):
    """Read a pair of :data:`PAIRS` with its landmarks and scored points."""
    from solver.io.read_mesh import read_mesh

    pair = PAIRS[name]
    s, t = read_mesh(DATA / pair.source), read_mesh(DATA / pair.target)
    L_s, L_t = landmarks_of(pair.source), landmarks_of(pair.target)
    if pair.scored == "vertices":
        if len(s.V) != len(t.V):
            raise ValueError(f"pair {name}: 'vertices' needs one triangulation, got {len(s.V)} and {len(t.V)}")
        ps = pt = np.arange(len(s.V))
    else:
        ps, pt = ibug_partners(pair.source, pair.target, L_s)
    eye = float(np.linalg.norm(t.V[L_t["right_eye_outer"]] - t.V[L_t["left_eye_outer"]]))
    return LoadedPair(name, s, t, L_s, L_t, ps, pt, eye)


def ibug_points(rel):
    """``{ibug number (1-based): vertex id}`` of a shared face (any file of the ICT, SFM or
    MediaPipe sets, by its folder); ``{}`` for other meshes."""
    which = Path(rel).parts[0] if not Path(rel).is_absolute() else None
    if which == "mediapipe":
        return dict(MEDIAPIPE_IBUG)
    if which not in IBUG_FILES:
        return {}
    path, key = IBUG_FILES[which]
    ids = json.loads((DATA / path).read_text())[key]
    if isinstance(ids, list):
        return {i + 1: int(v) for i, v in enumerate(ids)}
    return {int(k): int(v) for k, v in ids.items()}


def ibug_partners(rel_s, rel_t, landmarks_s):
    """The ibug points both faces have, but for the source's landmarks: (k,) source vertex
    ids and (k,) their partners on the target, in ibug order."""
    a, b = ibug_points(rel_s), ibug_points(rel_t)
    fixed = set(landmarks_s.values())
    kept = [(a[k], b[k]) for k in sorted(set(a) & set(b)) if a[k] not in fixed]
    return np.array([v for v, _ in kept], dtype=np.int64), np.array([v for _, v in kept], dtype=np.int64)


def timed(fn, repeat):
    """Run ``fn`` ``repeat`` times: (its last result, a dict of ``seconds`` and ``cpu_seconds``,
    the medians of the runs' wall clock and CPU time, and ``runs``: every run's pair).

    CPU time is this process's user and system time and that of the child processes it has
    waited for (the registration's forked worker), summed over all threads: on a machine
    others share it is the steadier of the two.
    """
    runs = []
    for _ in range(repeat):
        c0, t0 = os.times(), time.perf_counter()
        out = fn()
        t1, c1 = time.perf_counter(), os.times()
        runs.append((t1 - t0, sum(c1[:4]) - sum(c0[:4])))
    return out, {"seconds": statistics.median(r[0] for r in runs),
                 "cpu_seconds": statistics.median(r[1] for r in runs), "runs": runs}


def score(pair, positions):
    """Errors of a correspondence on a loaded pair.

    Parameters
    ----------
    pair : LoadedPair
    positions : (n_s,3) float64
        Where each source vertex lands (target coordinates).

    Returns
    -------
    dict
        ``mean``, ``median``, ``p90``, ``max`` of the scored points' distances to their
        true partners, in units of the target's outer-eye distance, and ``points``.
    """
    P = np.asarray(positions, dtype=np.float64)
    if P.shape != pair.source.V.shape:
        raise ValueError(f"positions must be {pair.source.V.shape}, got {P.shape}")
    d = np.linalg.norm(P[pair.scored_s] - pair.target.V[pair.scored_t], axis=1) / pair.eye
    return {"mean": float(d.mean()), "median": float(np.median(d)), "p90": float(np.quantile(d, 0.9)),
            "max": float(d.max()), "points": int(len(d))}


# --- measures that apply to any method's result -----------------------------------------
# A result is an (n_s,3) array of where each source vertex lands, on the target surface or
# off it; the morphed triangle is straight between its corners' images.

#: Degenerate: a morphed triangle of area below this share of the mean morphed area.
DEGENERATE_SHARE = 1e-6
#: Cells per side of the grid on [-1, 1]^2 on which :func:`covered_twice` rasterises.
COVER_GRID = 2048


def target_normals(V_t, F_t):
    """(m_t,3) unnormalised face normals of the target (its corners' order)."""
    T = np.asarray(V_t, dtype=np.float64)[F_t]
    return np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])


def project(V_t, F_t, positions):
    """The closest target point of every result vertex: ``face`` (n,), ``bary`` (n,3), ``dist`` (n,)."""
    from register_baseline import closest_points  # benchmarks/ is on sys.path for its scripts

    P, face, dist = closest_points(V_t, F_t, positions)
    T = np.asarray(V_t, dtype=np.float64)[F_t[face]]
    return face, _bary3(P, T), dist


def _bary3(P, T):
    """Barycentric coordinates of points P (n,3) in triangles T (n,3,3), clipped to >= 0."""
    e1, e2, d = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0], P - T[:, 0]
    a, b, c = (np.einsum("ij,ij->i", x, y) for x, y in ((e1, e1), (e1, e2), (e2, e2)))
    p, q = np.einsum("ij,ij->i", d, e1), np.einsum("ij,ij->i", d, e2)
    den = a * c - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(den > 0, (c * p - b * q) / den, 1 / 3)
        w = np.where(den > 0, (a * q - b * p) / den, 1 / 3)
    B = np.clip(np.stack([1 - v - w, v, w], axis=1), 0.0, None)
    return B / B.sum(axis=1, keepdims=True)


def flipped_triangles(F_s, V_t, F_t, uv_t, face, bary, positions):
    """Morphed triangles facing against the target surface where they land.

    The judgement of ``solver.unfold.surface_folds``, for a result that need not lie on
    the target: a morphed triangle (straight between its corners' images) is compared with
    the target faces holding its corners' closest target points (``face``); where all three
    agree with its own normal (positive dot products) it is not flipped, otherwise it is
    judged against the target face holding its centroid's image on the target: the
    centroid of its corners' closest points carried into the target's disk map (as in
    :func:`covered_twice`), located there. (The closest target point of the straight
    triangle's 3D centroid would be another choice; off the surface, across a crease, it
    falls on the far side and flags triangles that lie flat on the surface: 42 against 15
    on the ICT smile pair's Teichmueller map.)

    Two things differ from the registration's ``summary['surface_folds']``, which judges
    the registered disk's triangles where its point location put each vertex, before the
    result is assembled. A corner whose closest point lies on a target edge or vertex
    belongs to every face there and agrees if one of them does (the registration takes the
    one face its point location gave: on sfm_ict one corner on a crease vertex made the
    count 1 against the summary's 0, by which of the vertex's faces was picked). And a
    triangle :func:`degenerate_triangles` counts is not judged (its normal is rounding
    noise): the summary counts it (ict_mediapipe, teichmuller: 57 collapsed triangles, areas
    under 1e-12 of the mean; 8 of them had a negative normal here and 2, among those 8, in
    the summary's own positions, all in target faces on the target's boundary). On a registration's result with neither, the two
    counts are the same.

    Parameters
    ----------
    F_s : (m_s,3) int64
    V_t : (n_t,3) float64, F_t : (m_t,3) int64
    uv_t : (n_t,2) float64
        The target's disk conformal map.
    face : (n_s,) int64, bary : (n_s,3) float64
        Closest target point of each result vertex (:func:`project`).
    positions : (n_s,3) float64

    Returns
    -------
    int
    """
    from solver.locate_points import PointLocator

    P = np.asarray(positions, dtype=np.float64)
    n_t = target_normals(V_t, F_t)
    T = P[F_s]
    n_s = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    area = 0.5 * np.linalg.norm(n_s, axis=1)
    judged = area >= DEGENERATE_SHARE * area.mean()
    corner_faces = face[F_s]
    dots = np.einsum("ijk,ik->ij", n_t[corner_faces], n_s)
    unsure = np.flatnonzero(np.any(dots < 0, axis=1) & judged)
    unsure = unsure[[not _agrees_at_ties(F_s[i], n_s[i], F_t, n_t, face, bary) for i in unsure]]
    if not len(unsure):
        return 0
    w = np.einsum("ij,ijk->ik", bary, np.asarray(uv_t, dtype=np.float64)[F_t[face]])
    cf, _, _ = PointLocator(uv_t, F_t).locate(w[F_s[unsure]].mean(axis=1), hint=corner_faces[unsure])
    return int(np.count_nonzero(np.einsum("ij,ij->i", n_t[cf], n_s[unsure]) < 0))


#: A barycentric coordinate at most this is zero: the point is on the face's edge or corner.
ON_EDGE = 1e-9


def _agrees_at_ties(corners, normal, F_t, n_t, face, bary):
    """Whether each corner of one morphed triangle (its vertex ids ``corners``) agrees with
    ``normal`` in some target face holding its closest point (every face at a target vertex
    or edge it lies on)."""
    for v in corners:
        f = face[v]
        if n_t[f] @ normal >= 0:
            continue
        on = F_t[f][bary[v] > ON_EDGE]  # the face's vertices the point is not opposite to
        holding = np.flatnonzero(np.isin(F_t, on).sum(axis=1) == len(on))
        if not np.any(n_t[holding] @ normal >= 0):
            return False
    return True


def degenerate_triangles(F_s, positions):
    """Morphed triangles of area below :data:`DEGENERATE_SHARE` of the mean morphed area."""
    T = np.asarray(positions, dtype=np.float64)[F_s]
    area = 0.5 * np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    return int(np.count_nonzero(area < DEGENERATE_SHARE * area.mean()))


def rasterise(uv, F, grid=COVER_GRID, budget=4_000_000):
    """The cells of a grid on [-1, 1]^2 whose centres lie strictly inside each triangle.

    Triangles of either orientation count; a centre on an edge or corner belongs to none of
    the triangles sharing it, so a triangulation without overlaps covers no cell twice.

    Parameters
    ----------
    uv : (n,2) float64, F : (m,3) int64
    grid : int
        Cells per side (cell width ``2 / grid``).
    budget : int
        Candidate cells tested at once (memory).

    Returns
    -------
    tri, cell : (k,) int64
        One pair per (triangle, cell centre inside it); ``cell = row * grid + column``.
    """
    T = np.asarray(uv, dtype=np.float64)[F]
    h = 2.0 / grid
    lo = np.clip(np.ceil((T.min(axis=1) + 1.0) / h - 0.5), 0, grid).astype(np.int64)
    hi = np.clip(np.floor((T.max(axis=1) + 1.0) / h - 0.5), -1, grid - 1).astype(np.int64)
    size = np.maximum(hi - lo + 1, 0)  # (m,2) cells along x, y
    order = np.argsort(size.prod(axis=1), kind="stable")
    order = order[size[order].prod(axis=1) > 0]
    tris, cells = [], []
    start = 0
    while start < len(order):
        rest = size[order[start:]]
        cost = np.arange(1, len(rest) + 1) * np.maximum.accumulate(rest[:, 0]) * np.maximum.accumulate(rest[:, 1])
        stop = start + max(1, int(np.searchsorted(cost, budget, side="right")))
        idx = order[start:stop]
        wx, wy = size[idx].max(axis=0)
        ix = lo[idx, 0][:, None, None] + np.arange(wx)[None, None, :]
        iy = lo[idx, 1][:, None, None] + np.arange(wy)[None, :, None]
        ok = (ix <= hi[idx, 0][:, None, None]) & (iy <= hi[idx, 1][:, None, None])
        x, y = -1.0 + (ix + 0.5) * h, -1.0 + (iy + 0.5) * h
        A, B, C = T[idx, 0], T[idx, 1], T[idx, 2]
        e = [(Q[:, 0, None, None] - P[:, 0, None, None]) * (y - P[:, 1, None, None])
             - (Q[:, 1, None, None] - P[:, 1, None, None]) * (x - P[:, 0, None, None])
             for P, Q in ((A, B), (B, C), (C, A))]
        inside = ok & (((e[0] > 0) & (e[1] > 0) & (e[2] > 0)) | ((e[0] < 0) & (e[1] < 0) & (e[2] < 0)))
        t, r, c = np.nonzero(inside)
        tris.append(idx[t])
        cells.append(iy[t, r, 0] * grid + ix[t, 0, c])
        start = stop
    if not tris:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(tris), np.concatenate(cells)


def covered_twice(F_s, V_t, F_t, uv_t, face, bary, grid=COVER_GRID):
    """Share of the target's area that the result covers twice or more.

    Every result vertex is taken to its closest target point (``face``, ``bary``:
    :func:`project`) and carried into the target's disk conformal map ``uv_t`` by those
    barycentric coordinates; each source triangle becomes the straight triangle between its
    corners' images there. The image triangles and the target's own disk triangles are
    rasterised on a ``grid`` x ``grid`` grid over [-1, 1]^2 (:func:`rasterise`: a cell
    counts for a triangle when its centre lies strictly inside it). A cell inside target
    triangle ``t`` stands for ``area_3d(t) / area_disk(t)`` of target area per unit disk
    area; the share is the target area of the cells inside two or more image triangles over
    that of all cells inside the target. A one-to-one result (image triangles that do not
    overlap) scores 0 exactly; the rasterisation error of a non-zero share is of the order
    of the density-weighted area of the cells the overlaps' outlines cross (one cell,
    ``2 / grid`` wide, along each outline). Measured on the peers' results on the two tuned
    pairs (shares of 2% to 27%), grids of 1024, 2048 and 4096 agree within 0.08 percentage
    points.

    Parameters
    ----------
    F_s : (m_s,3) int64
    V_t : (n_t,3) float64, F_t : (m_t,3) int64
    uv_t : (n_t,2) float64
        The target's disk conformal map (``solver.disk_conformal_map(V_t, F_t)``).
    face : (n_s,) int64, bary : (n_s,3) float64
        Closest target point of each result vertex.
    grid : int

    Returns
    -------
    float
    """
    uv_t = np.asarray(uv_t, dtype=np.float64)
    w = np.einsum("ij,ijk->ik", bary, uv_t[F_t[face]])
    _, cell = rasterise(w, F_s, grid)
    count = np.bincount(cell, minlength=grid * grid)
    ttri, tcell = rasterise(uv_t, F_t, grid)
    Tt, Tu = np.asarray(V_t, dtype=np.float64)[F_t], uv_t[F_t]
    a3 = 0.5 * np.linalg.norm(np.cross(Tt[:, 1] - Tt[:, 0], Tt[:, 2] - Tt[:, 0]), axis=1)
    e1, e2 = Tu[:, 1] - Tu[:, 0], Tu[:, 2] - Tu[:, 0]
    a2 = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    dens = a3[ttri] / a2[ttri]
    return float(dens[count[tcell] >= 2].sum() / dens.sum())


def landmark_error(pair, positions):
    """Largest distance between a source landmark's image and its target landmark, over the
    target's bounding-box diagonal (as ``summary['landmark_error_relative']``)."""
    P = np.asarray(positions, dtype=np.float64)
    names = sorted(set(pair.landmarks_s) & set(pair.landmarks_t))
    ids_s = [pair.landmarks_s[n] for n in names]
    ids_t = [pair.landmarks_t[n] for n in names]
    d = np.linalg.norm(P[ids_s] - pair.target.V[ids_t], axis=1)
    diag = float(np.linalg.norm(pair.target.V.max(axis=0) - pair.target.V.min(axis=0)))
    return float(d.max() / diag)


def quality(pair, positions, uv_t, grid=COVER_GRID):
    """The measures above for one result on a loaded pair.

    Parameters
    ----------
    pair : LoadedPair
    positions : (n_s,3) float64
    uv_t : (n_t,2) float64
        The target's disk conformal map.

    Returns
    -------
    dict
        ``flipped``, ``degenerate``, ``covered_twice`` (share of the target's area),
        ``landmark_error`` (relative to the target's diagonal), ``off_surface`` (mean
        distance to the target surface, outer-eye units).
    """
    P = np.asarray(positions, dtype=np.float64)
    if P.shape != pair.source.V.shape:
        raise ValueError(f"positions must be {pair.source.V.shape}, got {P.shape}")
    F_s, V_t, F_t = pair.source.F, pair.target.V, pair.target.F
    face, bary, dist = project(V_t, F_t, P)
    return {"flipped": flipped_triangles(F_s, V_t, F_t, uv_t, face, bary, P),
            "degenerate": degenerate_triangles(F_s, P),
            "covered_twice": covered_twice(F_s, V_t, F_t, uv_t, face, bary, grid),
            "landmark_error": landmark_error(pair, P),
            "off_surface": float(dist.mean() / pair.eye)}
