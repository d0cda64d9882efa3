"""The fit template's start: the landmark similarity, or towards the landmark affine map
where the landmarks bear it out (docs/math.md section 11).

The template (:class:`solver.fit.TemplateChain`) starts from the source mapped onto the
target by a map fitted to the matched landmarks. The similarity leaves the landmarks'
residual to the template's landmark correction, which is local (Gaussian bumps of half the
smallest landmark distance), so the periphery stays where the similarity put it. An affine
map also takes up a change of proportions (a longer, narrower, flatter face), but with 12
parameters on a handful of points it may as well fit an expression (mouth corners raised by
a smile) into a shear of the whole face. So it is considered only when it predicts each
landmark from the others better than the similarity does (the median over the landmarks of
the distance from the landmark's partner to where the map fitted to the other landmarks
sends it; the median, because one left-out landmark, the nose tip, leaves points nearly in
a plane, on which an affine map's depth is barely determined). Nor is it extrapolated to
the rim, which the landmarks do not see, unless the rim agrees: a vertex at distance ``d``
from the source's boundary moves ``a + (1 - a) min(1, d / d_L)`` of the way from the
similarity's image to the affine map's, ``d_L`` the median distance of the landmarks from
the boundary and ``a`` the share (of ``RIM_SHARES``) that brings the source's rim nearest
the target's.

Measured (``register``, the error in target outer-eye distances; medians over the start
and three starts turned by 0.5 degrees about random axes, as the fit's result moves by up
to 10 % between such starts): SFM random00 -> SFM mean 0.0106 -> 0.0063, SFM mean ->
random00 0.0139 -> 0.0062, ICT random00 -> random01 0.0259 -> 0.0250; the generated bumpy
disk of tests/test_fit.py 0.195 -> 0.143 mean edges. The affine map everywhere instead:
0.0097, 0.0041 and 0.36 (the disk's rim, which the truth keeps, moved off by the
interior's affine map); the rim always at the similarity: the same disk moved by an affine
map 1.18 mean edges against 0.55 allowed, hence the rim's own share. More in the
:mod:`solver.fit` docstring.
"""

import numpy as np

from .similarity import similarity

#: Landmarks needed before the affine map is considered (each left-out fit keeps one fewer,
#: and an affine map of 3D needs 4 points not in a plane).
AFFINE_MIN_LANDMARKS = 6
#: Shares of the way to the affine map tried for the rim (the one nearest the target's rim
#: is taken; vertices farther in move the rest of the way as their distance from the rim
#: grows to the landmarks' median distance).
RIM_SHARES = (0.0, 0.25, 0.5, 0.75, 1.0)


def _affine(P, Q):
    """Least-squares affine map ``Q ~ P @ A.T + t``: (A (3,3), t (3,))."""
    H = np.column_stack([P, np.ones(len(P))])
    M = np.linalg.lstsq(H, Q, rcond=None)[0]
    return M[:3].T, M[3]


def _similar(P, Q):
    """The similarity of :func:`solver.similarity.similarity` as (s R (3,3), t (3,))."""
    s, R, t = similarity(P, Q)
    return s * R, t


def _left_out_median(P, Q, fit_map):
    """Median over i of the distance from Q[i] to the image of P[i] under ``fit_map`` fitted
    to the other points."""
    keep = np.ones(len(P), dtype=bool)
    d = np.empty(len(P))
    for i in range(len(P)):
        keep[i] = False
        A, t = fit_map(P[keep], Q[keep])
        d[i] = np.linalg.norm(A @ P[i] + t - Q[i])
        keep[i] = True
    return float(np.median(d))


def start_positions(V, P, Q, rim=(), rim_target=None):
    """Where the fit's template starts: the source mapped by the landmark similarity, or
    moved towards the landmark affine map where it predicts left-out landmarks better.

    Parameters
    ----------
    V : (n,3) float64
        The source's vertices.
    P : (k,3) float64
        The source's landmarks, k >= 3.
    Q : (k,3) float64
        Their partners on the target.
    rim : (r,) int, optional
        The source's boundary loop, in order (none: the affine map everywhere).
    rim_target : ClosestLoopPoints, optional
        The target's boundary loop (:class:`solver.closest_points.ClosestLoopPoints`):
        the rim itself is moved the share of ``RIM_SHARES`` towards the affine map that
        brings it nearest that loop (none: the rim stays at the similarity's image).

    Returns
    -------
    X : (n,3) float64
        ``s V R^T + t`` (the similarity ``S``), or, when the landmarks number
        ``AFFINE_MIN_LANDMARKS`` or more and do not lie in a plane, the affine map ``A`` is
        orientation-preserving and its left-out median is below the similarity's,
        ``S(v) + min(1, d(v) / d_L) (A(v) - S(v))`` with ``d`` the distance from the rim
        and ``d_L`` the landmarks' median distance from it.
    kind : str
        'similarity' or 'affine'.
    """
    P, Q = np.asarray(P, np.float64), np.asarray(Q, np.float64)
    s, R, t = similarity(P, Q)
    X = s * V @ R.T + t
    if not _affine_borne_out(P, Q):
        return X, "similarity"
    A, u = _affine(P, Q)
    move = V @ A.T + u - X
    share = np.ones((len(V), 1))
    rim = np.asarray(rim, dtype=np.int64)
    if len(rim):
        from scipy.spatial import cKDTree  # slow to import; only the fit needs it

        tree = cKDTree(V[rim])
        d_L = float(np.median(tree.query(P)[0]))
        if d_L <= 0:  # half the landmarks on the rim: no interior to carry the affine map
            return X, "similarity"
        share = np.minimum(tree.query(V)[0] / d_L, 1.0)[:, None]
        if rim_target is not None:  # the rim as far towards the affine map as brings it nearest the target's
            gap = [_rim_gap(X[rim] + a * move[rim], rim_target) for a in RIM_SHARES]
            a = RIM_SHARES[int(np.argmin(gap))]
            share = a + (1 - a) * share
    return X + share * move, "affine"


def _rim_gap(R, rim_target):
    """How far a rim polygon R (r,3) is from the target's boundary loop (a
    :class:`solver.closest_points.ClosestLoopPoints`): the median distance from its vertices
    to the loop plus the median distance from the loop's vertices to it."""
    from .closest_points import ClosestLoopPoints

    _, _, near_t = rim_target.query(R)
    _, _, near_s = ClosestLoopPoints(R, np.arange(len(R))).query(rim_target.A)
    return float(np.median(np.linalg.norm(R - near_t, axis=1))
                 + np.median(np.linalg.norm(rim_target.A - near_s, axis=1)))


def _affine_borne_out(P, Q):
    """Whether the landmark affine map is taken (:func:`start_positions`)."""
    if len(P) < AFFINE_MIN_LANDMARKS:
        return False
    sv = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
    if sv[-1] <= 1e-6 * sv[0]:  # in a plane: the affine map's normal part is undetermined
        return False
    A, _ = _affine(P, Q)
    return bool(np.linalg.det(A) > 0 and _left_out_median(P, Q, _affine) < _left_out_median(P, Q, _similar))
