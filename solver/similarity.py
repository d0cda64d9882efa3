"""The least-squares similarity between two matched point sets (Umeyama 1991).

The one such fit of the solver: the unmatched parts are found after it
(docs/math.md section 9), the fit's template starts from it (section 11), the landmark
checks measure a landmark set's misfit by it, and a shape-key transfer between meshes in
different units takes its scale (section 13).
"""

import numpy as np


def similarity(P, Q, *, mirror=False):
    """The similarity ``Q ~ s R P + t`` of least squared distance.

    The rotation comes from the SVD of the centred sets' covariance, its last singular
    direction flipped when that is what makes it a rotation (S. Umeyama, "Least-squares
    estimation of transformation parameters between two point patterns", IEEE PAMI 13(4),
    1991).

    Parameters
    ----------
    P, Q : (k,d) float64
        Matched points (``P[i]`` onto ``Q[i]``), k >= 1.
    mirror : bool, optional
        Fit the best similarity composed with a reflection instead (``det R = -1``): how
        well a set fits the other's mirror image.

    Returns
    -------
    s : float
        The scale; 1.0 when the points ``P`` all coincide (no scale is fitted then).
    R : (d,d) float64
        Orthogonal, ``det R = +1`` (``-1`` with ``mirror``).
    t : (d,) float64
    """
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    mp, mq = P.mean(axis=0), Q.mean(axis=0)
    X, Y = P - mp, Q - mq
    U, S, Wt = np.linalg.svd(Y.T @ X / len(P))
    D = np.ones(P.shape[1])
    if (np.linalg.det(U) * np.linalg.det(Wt) < 0) != mirror:
        D[-1] = -1.0
    R = (U * D) @ Wt
    var = (X ** 2).sum() / len(P)
    s = float((S * D).sum() / var) if var > 0 else 1.0
    return s, R, mq - s * R @ mp
