"""The bound on |mu| that the fit keeps on every map it passes through (docs/math.md section 11).

The fit moves the disk map ``w`` (source disk -> target disk) and checks its coefficient
`nu` there; what the user gets is the registration ``phi_T^-1 o w o phi_S`` between the
surfaces, whose coefficient `mu` (:func:`surface_mu`) differs from `nu` by the discrete
conformal maps' own small distortion. Where that distortion adds to a large `nu`, a disk
bound alone lets the registration past it (the ICT pair: `|nu| = 0.961`, `|mu| = 0.974`
on the same face). So the fit bounds both by ``bound``, and where the registration
exceeds it lowers that face's cap on `nu` by the ratio of the dilatations
`K = (1 + |mu|) / (1 - |mu|)`, which multiply under composition: a disk coefficient of
dilatation ``K(bound) K(nu) / K(mu)`` brings the registration to about ``bound``.

The discrete conformal maps alone can distort a face past the bound: the Teichmueller map
of ICT onto SFM has `|nu| <= 0.80` in the disk but `|mu|` up to 0.979 on four interior
faces (of 18618). Such a face may keep the start's `|mu|` (:func:`surface_allowance`), no
more: the fit never makes the registration more distorted than ``max(bound, start)``.
"""

import numpy as np

from .beltrami_coefficient import beltrami_coefficient, fold_free


def surface_mu(V_s, F_s, x):
    """(m,) complex: the Beltrami coefficient of the registration, the source faces ``V_s,
    F_s`` (n,3), (m,3) laid onto the positions ``x`` (n,3) on the target (only ``|mu|`` is
    frame independent)."""
    return beltrami_coefficient(V_s, F_s, x)


def dilatation(a):
    """`K = (1 + a) / (1 - a)` of ``|mu| = a`` (array), infinite at 1."""
    a = np.asarray(a, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return (1.0 + a) / np.maximum(1.0 - a, 0.0)


def from_dilatation(K):
    """``|mu|`` of the dilatation ``K >= 1`` (array)."""
    K = np.asarray(K, dtype=np.float64)
    return np.where(np.isfinite(K), (K - 1.0) / (K + 1.0), 1.0)


def lowered_caps(caps, nu, mu, bound):
    """The caps (m,) on `|nu|` with those of the faces where the registration's ``|mu|``
    (m,) exceeds ``bound`` (float or (m,)) lowered to `K^-1(K(bound) K(nu) / K(mu))`
    (never raised), and the (m,) mask of those faces. ``nu`` (m,) is the disk map's
    coefficient."""
    a = np.abs(mu)
    bound = np.broadcast_to(np.asarray(bound, dtype=np.float64), a.shape)
    over = a > bound
    if not over.any():
        return caps, over
    K = dilatation(bound[over]) * dilatation(np.abs(nu[over])) / dilatation(a[over])
    out = caps.copy()
    out[over] = np.minimum(out[over], from_dilatation(np.maximum(K, 1.0)))
    return out, over


def surface_allowance(mu_start, bound):
    """(m,) the registration's allowed ``|mu|`` per face: ``bound``, or the start's
    ``|mu_start|`` (m,) where that is larger."""
    return np.maximum(bound, np.abs(mu_start))


def capped(mu, caps):
    """``mu`` (m,) complex scaled down to ``|mu| <= caps`` (m,) where it exceeds them."""
    a = np.abs(mu)
    return np.where(a > caps, mu * (caps / np.maximum(a, 1e-300)), mu)


#: Shares of the way from the Teichmueller start to the fitted map tried, in turn, when the
#: fitted map comes out of the unfold stage with more surface folds than the start does.
FALLBACK_SHARES = (0.5, 0.25)


def between(a, b, alpha, bnd):
    """The disk map ``a + alpha (b - a)`` (n,2), the boundary vertices ``bnd`` moved by
    angle along the circle (as the fit's line search steps)."""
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
