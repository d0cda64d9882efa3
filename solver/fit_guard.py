"""The fit's rule on surface folds kept after the unfold stage (docs/math.md section 11).

The fit checks every map it passes through before the unfold stage; that stage then moves
the corners of folded faces, and it does not undo the same folds on the fitted map and on
the Teichmueller start. :func:`unfolded_no_worse` makes the rule hold for what the user
gets: where the fitted map's result folds more than the start's, maps part of the way back
(:func:`path_maps`) and finally the start are tried in turn.
"""

import numpy as np

from .beltrami_coefficient import beltrami_coefficient, fold_free


#: Shares of the way from the Teichmueller start to the fitted map tried, in turn, when the
#: fitted map comes out of the unfold stage with more surface folds than the start does.
FALLBACK_SHARES = (0.5, 0.25)


def between(a, b, alpha, bnd):
    """The disk map ``a + alpha (b - a)`` (n,2), the boundary vertices ``bnd`` moved by
    angle along the circle: the path the fit's line search steps along."""
    out = a + alpha * (b - a)
    za = a[bnd, 0] + 1j * a[bnd, 1]
    zb = b[bnd, 0] + 1j * b[bnd, 1]
    ang = np.angle(za) + alpha * np.angle(zb / za)
    out[bnd] = np.column_stack([np.cos(ang), np.sin(ang)])
    return out


def unfolded_no_worse(relaxed, start, relax, folds, path=()):
    """The fit's rule after the unfold stage: the registration the user gets never has more
    surface folds than the Teichmueller start would have after the same stage (the fit
    checks its maps before that stage, and the stage does not undo the same folds on both:
    1.2M faces of the ICT pair, 170 against the start's 177 before it, 10 against 7 after).

    Parameters
    ----------
    relaxed : object
        The unfold stage's result on the fitted map.
    start : object
        The Teichmueller start, as ``relax`` takes it.
    relax : callable
        ``relax(map) -> result`` of the unfold stage.
    folds : callable
        ``folds(result) -> int``, the surface folds the summary counts.
    path : iterable
        Maps between the start and the fitted map to try in turn (made lazily).

    Returns
    -------
    (result, kept, counts): the first of the fitted map, the maps of ``path`` and the start
    whose result folds no more than the start's; ``kept`` is ``'fit'``, the index in
    ``path`` or ``'start'``; ``counts`` the folds of each result made. The start's unfold
    runs only when the fitted map's result folds at all.
    """
    n_fit = folds(relaxed)
    counts = {"fit": n_fit}
    if n_fit == 0:
        return relaxed, "fit", counts
    r_start = relax(start)
    counts["start"] = n_start = folds(r_start)
    if n_fit <= n_start:
        return relaxed, "fit", counts
    for k, w in enumerate(path):
        r = relax(w)
        counts[k] = folds(r)
        if counts[k] <= n_start:
            return r, k, counts
    return r_start, "start", counts


def path_maps(a, b, uv_s, F_s, bnd, bound, shares=FALLBACK_SHARES):
    """Generator: the maps :func:`between` the start ``a`` and the fitted map ``b`` (n,2)
    at ``shares``, those valid only: fold-free in the disk (``uv_s, F_s``, boundary ``bnd``
    once around the circle) and ``|mu| <= bound`` (their landmarks are exact: both ends'
    are, and a landmark is never on the boundary)."""
    for alpha in shares:
        x = between(a, b, alpha, bnd)
        if fold_free(x, F_s, bnd) and np.abs(beltrami_coefficient(uv_s, F_s, x)).max() <= bound:
            yield x
