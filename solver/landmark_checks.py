"""The mistakes users make with landmarks, told in milliseconds before the long run.

Each check compares the two landmark sets as a whole, matched by name: the source's points
brought onto the target's by the best similarity (Umeyama's least-squares rotation, scale
and translation), their misfit measured as an RMS distance relative to the target set's
RMS radius (its *spread*). On the shared pairs that misfit is 0.04-0.12; a mistake raises
it to 0.2-0.9, and undoing the mistake brings it back, which is what names the mistake:

- ids one too large on one side (1-based ids in a 0-based file): every id minus one fits
  at least 1.3 times as well (shifting correct ids never fits better);
- left and right swapped on one side (the configuration mirrored): a mirror image fits at
  least twice as well as any rotation;
- two landmarks swapped (``mouth_left`` for ``mouth_right``): swapping them back fits at
  least 2.5 times as well;
- two landmarks nearly on top of each other on one side and not on the other (the map
  would have to tear them apart), or a landmark inside a sliver face.

Without these, each such set made the staged landmark map give up after 12-16 s on the
ICT pair ("could not move the landmarks without folding the map"). Once the disk maps are
made, :func:`check_turns` names the landmarks of a triangle that turns over between the
disks by a wide margin (one landmark marked past two others), before the staged map; and
:func:`explain_fold` names the landmarks in conflict when a set that passes still cannot be
placed.
"""

import itertools

import numpy as np

from .errors import LandmarkError, SolveError
from .landmarks import face_and_bary, is_face_point, landmark_positions
from .similarity import similarity
from .tolerances import (LANDMARK_FIT_GAIN, LANDMARK_MISFIT, LANDMARK_NEAR, LANDMARK_NEAR_RATIO,
                         LANDMARK_ONE_BASED_GAIN, LANDMARK_SLIVER, LANDMARK_SWAP_GAIN, LANDMARK_TURN,
                         LANDMARK_TURN_SHAPE)

#: Swaps tried for the swapped-pair check up to this many landmarks (k (k - 1) / 2 fits).
MAX_SWAP_LANDMARKS = 80


def misfit(P, Q, mirror=False):
    """RMS distance of the best similarity image of P (k,3) from Q (k,3), over Q's RMS radius.

    With ``mirror``, the best similarity composed with a reflection
    (:func:`solver.similarity.similarity`).
    """
    s, R, t = similarity(P, Q, mirror=mirror)
    r = Q - (s * P @ R.T + t)
    spread = np.sqrt(((Q - Q.mean(axis=0)) ** 2).sum(axis=1).mean())
    return float(np.sqrt((r ** 2).sum(axis=1).mean()) / spread) if spread > 0 else 0.0


def check_landmark_pairs(names, b_s, b_t, V_s, F_s, V_t, F_t, labels=("source", "target")):
    """Raise a :class:`LandmarkError` naming the mistake, when the matched landmark sets
    show one (see the module's description).

    Parameters
    ----------
    names : list of str
        The matched names.
    b_s, b_t : list of int or FacePoint
        The landmarks in the order of ``names``, checked against their meshes.
    V_s, F_s, V_t, F_t : arrays
        The two (validated) meshes.
    labels : (str, str)
        How the messages call the two sides (e.g. the landmark files).
    """
    P = landmark_positions(b_s, V_s, F_s)
    Q = landmark_positions(b_t, V_t, F_t)
    _check_slivers(names, (b_s, b_t), (V_s, V_t), (F_s, F_t), labels)
    _check_near(names, P, Q, labels)
    if len(names) < 4:  # three points fit any similarity too well to tell
        return
    r0 = misfit(P, Q)
    if r0 <= LANDMARK_MISFIT:
        return
    _check_one_based(b_s, b_t, V_s, F_s, V_t, F_t, P, Q, r0, labels)
    r_mirror = misfit(P, Q, mirror=True)
    if r_mirror * LANDMARK_FIT_GAIN <= r0:
        raise LandmarkError(
            f"the landmarks look mirrored between {labels[0]} and {labels[1]} (left and right "
            f"swapped on one side?): the best rotation leaves them {r0:.2f} of their spread apart, "
            f"the best mirror image {r_mirror:.2f}; on a face 'right' is the subject's right: "
            "check the left/right names on one side")
    _check_swapped(names, P, Q, r0, labels)


def _check_slivers(names, bs, Vs, Fs, labels):
    for b, V, F, label in zip(bs, Vs, Fs, labels):
        for name, lm in zip(names, b):
            if not is_face_point(lm):
                continue
            f = int(face_and_bary(lm)[0])
            T = V[F[f]]
            area = 0.5 * np.linalg.norm(np.cross(T[1] - T[0], T[2] - T[0]))
            edges2 = float(np.sum((T - np.roll(T, 1, axis=0)) ** 2))
            quality = 4 * np.sqrt(3) * area / edges2 if edges2 > 0 else 0.0
            if quality < LANDMARK_SLIVER:
                raise LandmarkError(
                    f"{label}: landmark '{name}' is inside face {f}, a sliver (shape quality "
                    f"{quality:.1e}, 1 for an equilateral triangle): a point there cannot be held "
                    "reliably; put the landmark on a vertex nearby instead")


def _check_near(names, P, Q, labels):
    k = len(names)
    if k < 2:
        return
    rel = []
    for X in (P, Q):
        spread = np.sqrt(((X - X.mean(axis=0)) ** 2).sum(axis=1).mean()) or 1.0
        d = np.linalg.norm(X[:, None] - X[None], axis=2) / spread
        np.fill_diagonal(d, np.inf)
        rel.append(d)
    small = np.minimum(rel[0], rel[1])
    with np.errstate(invalid="ignore"):  # (inf / inf on the diagonal: never bad)
        ratio = np.maximum(rel[0], rel[1]) / np.maximum(small, 1e-300)
    bad = (small < LANDMARK_NEAR) & (ratio > LANDMARK_NEAR_RATIO)
    if not bad.any():
        return
    i, j = np.unravel_index(np.argmin(np.where(bad, small, np.inf)), bad.shape)
    side = 0 if rel[0][i, j] < rel[1][i, j] else 1
    raise LandmarkError(
        f"landmarks '{names[i]}' and '{names[j]}' are nearly on top of each other on the {labels[side]} "
        f"({rel[side][i, j]:.1e} of the landmarks' spread apart) but {rel[1 - side][i, j]:.2g} apart on "
        f"the {labels[1 - side]}: the map would have to tear them apart; move one of them, or "
        "remove it on both sides")


def _check_one_based(b_s, b_t, V_s, F_s, V_t, F_t, P, Q, r0, labels):
    for side, (b, V, F) in enumerate(((b_s, V_s, F_s), (b_t, V_t, F_t))):
        if any(is_face_point(x) for x in b) or min(int(x) for x in b) < 1:
            continue
        shifted = landmark_positions([int(x) - 1 for x in b], V, F)
        r = misfit(shifted, Q) if side == 0 else misfit(P, shifted)
        if r * LANDMARK_ONE_BASED_GAIN <= r0:
            raise LandmarkError(
                f"the vertex ids of the {labels[side]} landmarks look 1-based: with every id minus 1 they "
                f"fit the {labels[1 - side]} landmarks {r0 / r:.1f} times better ({r0:.2f} -> {r:.2f} of their "
                "spread); landmark ids are 0-based (the first vertex of the file is 0): subtract 1 "
                "from each")


def _check_swapped(names, P, Q, r0, labels):
    k = len(names)
    if k > MAX_SWAP_LANDMARKS:
        return
    best = (np.inf, 0, 0)
    for i, j in itertools.combinations(range(k), 2):
        order = np.arange(k)
        order[[i, j]] = [j, i]
        best = min(best, (misfit(P, Q[order]), i, j))
    r, i, j = best
    if r * LANDMARK_SWAP_GAIN <= r0:
        raise LandmarkError(
            f"landmarks '{names[i]}' and '{names[j]}' look swapped on one side: swapping them fits "
            f"{r0 / r:.1f} times better ({r0:.2f} -> {r:.2f} of the landmarks' spread); check which "
            f"is which on the {labels[0]} and on the {labels[1]}")


def turned_triangles(p, q):
    """How far each triangle of landmarks turns over between two disks.

    Parameters
    ----------
    p, q : (k,) complex
        The landmarks in the source's disk (after the Moebius alignment) and in the
        target's.

    Returns
    -------
    triples : (t,3) int64
        The triangles of landmarks going round in opposite orders in ``p`` and ``q``.
    depth : (t,) float64
        For each, the smaller of its two areas, each over its set's spread squared (the mean
        squared distance from the set's centroid): near 0 for nearly collinear landmarks
        (eye corners), which any small difference turns over.
    """
    k = len(p)
    if k < 3:
        return np.zeros((0, 3), dtype=np.int64), np.zeros(0)
    T = np.array(list(itertools.combinations(range(k), 3)), dtype=np.int64)

    def areas(z):
        spread = float(np.mean(np.abs(z - z.mean()) ** 2)) or 1.0
        return 0.5 * np.imag(np.conj(z[T[:, 1]] - z[T[:, 0]]) * (z[T[:, 2]] - z[T[:, 0]])) / spread

    a, b = areas(np.asarray(p)), areas(np.asarray(q))
    turned = a * b < 0
    return T[turned], np.minimum(np.abs(a), np.abs(b))[turned]


def turned_shapes(p, q, triples):
    """The smaller of the two shape qualities (4 sqrt(3) area / sum of squared edges, 1 for
    an equilateral triangle) of each triangle of landmarks ``triples`` (t,3) in the disks
    ``p`` and ``q`` (k,) complex: near 0 where it is nearly collinear in one of them."""
    out = np.full(len(triples), np.inf)
    for z in (np.asarray(p), np.asarray(q)):
        a, b, c = (z[triples[:, i]] for i in range(3))
        area = 0.5 * np.abs(np.imag(np.conj(b - a) * (c - a)))
        edges2 = np.abs(b - a) ** 2 + np.abs(c - b) ** 2 + np.abs(a - c) ** 2
        out = np.minimum(out, 4 * np.sqrt(3) * area / np.maximum(edges2, 1e-300))
    return out if len(triples) else np.zeros(0)


def check_turns(names, p, q):
    """Raise a :class:`SolveError` naming the landmarks in conflict, before the staged map,
    when a triangle of them turns over between the disks by at least ``LANDMARK_TURN``
    of the set's spread, or turns over fat in both (shape at least ``LANDMARK_TURN_SHAPE``):
    a landmark on the other side of two others, which the staged map gives up on only
    after its run (17-25 s on the ICT pair). ``p``, ``q`` as in :func:`explain_fold`."""
    T, depth = turned_triangles(p, q)
    if len(depth) and (depth.max() >= LANDMARK_TURN or turned_shapes(p, q, T).max() >= LANDMARK_TURN_SHAPE):
        raise SolveError(f"could not move the landmarks without folding the map: {explain_fold(names, p, q)}")


def explain_fold(names, p, q):
    """Which landmarks a staged landmark map could not place without folding, and why.

    Parameters
    ----------
    names : list of str
    p, q : (k,) complex
        The source landmarks' images in the disk where the staging started (after the
        Moebius alignment) and their targets.

    Returns
    -------
    str
        A sentence naming the landmarks in conflict and what to do.
    """
    k = len(names)
    flips = np.zeros(k)
    turned = 0
    for i, j, l in itertools.combinations(range(k), 3):
        a = np.imag(np.conj(p[j] - p[i]) * (p[l] - p[i]))
        b = np.imag(np.conj(q[j] - q[i]) * (q[l] - q[i]))
        if a * b < 0:
            flips[[i, j, l]] += 1
            turned += 1
    if turned:
        # the landmarks in most of the triangles that turn over
        worst = np.argsort(-flips, kind="stable")
        worst = [int(x) for x in worst[:4] if flips[x] >= 0.5 * flips[worst[0]]]
        who = " and ".join([", ".join(f"'{names[x]}'" for x in worst[:-1]), f"'{names[worst[-1]]}'"]
                           if len(worst) > 1 else [f"'{names[worst[0]]}'"])
        return (f"the landmarks {who} are in conflict: {turned} triangle{'s' if turned > 1 else ''} of "
                "landmarks with them turn over between the source's disk and the target's (they go "
                "round in opposite orders), which a one-to-one map reaches only through extreme "
                "distortion; check that each marks the same point on both meshes, or remove one of them")
    d_p = np.abs(p[:, None] - p[None]) + np.eye(k)
    d_q = np.abs(q[:, None] - q[None]) + np.eye(k)
    ratio = np.maximum(d_p / d_q, d_q / d_p)
    i, j = np.unravel_index(np.argmax(ratio), ratio.shape)
    return (f"the landmarks '{names[i]}' and '{names[j]}' are in conflict: {d_p[i, j]:.2g} apart "
            f"in the source's disk and {d_q[i, j]:.2g} in the target's; check that each marks the "
            "same point on both meshes, move them apart, or remove one of them")
