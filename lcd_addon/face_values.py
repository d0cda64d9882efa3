"""Per-triangle solver results mapped back to Blender polygons and corners (numpy only).

The solver works on the loop triangles; Blender shows polygons (n-gons) and corners:

- per-corner values (UVs) are written exactly per loop: every loop is a corner of at least
  one loop triangle and takes that corner's value (in an n-gon a loop shared by several
  triangles takes one of them; their values agree unless the map crosses a UV seam there);
- per-face values (``lcd_mu``, ``lcd_mu_abs``) are those of the polygon's most distorted
  triangle, the largest ``|mu|``, so ``|lcd_mu| == lcd_mu_abs`` on every face. ``mu``'s
  argument depends on the frame it is measured in; ``lcd_mu`` is given in the polygon's
  tangent frame: x along its first edge (first corner to second), y = normal x x;
- ``lcd_mu_color`` shows ``|mu|`` per face on a perceptual ramp (viridis) scaled to the
  mesh's own distribution, and folded faces in a red that is not on the ramp.
"""

import numpy as np


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def polygon_mu(V, F, polygon, first_edge, mu, n_polys):
    """Beltrami coefficients per polygon, in each polygon's first-edge frame.

    Parameters
    ----------
    V : (n,3) float64
        Source vertices (the frame ``mu`` was measured in).
    F : (m,3) int64
        Triangles; ``mu[t]`` is measured in triangle t's own frame (corner 0 at the origin,
        corner 1 on the positive real axis, ``solver.beltrami_coefficient``'s convention).
    polygon : (m,) int64
        Polygon of every triangle.
    first_edge : (n_polys,2) int64
        First and second vertex of every polygon.
    mu : (m,) complex128
    n_polys : int

    Returns
    -------
    poly_mu : (n_polys,) complex128
        mu of the polygon's triangle with the largest ``|mu|``, rotated into the polygon frame.
    """
    P0, P1, P2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    normal = _unit(np.cross(P1 - P0, P2 - P0))
    x_tri = _unit(P1 - P0)
    e = V[first_edge[polygon, 1]] - V[first_edge[polygon, 0]]
    e = _unit(e - np.einsum("ij,ij->i", e, normal)[:, None] * normal)
    # Angle from the polygon's x axis to the triangle's, around the triangle normal. With
    # z_poly = exp(i phi) z_tri, mu_poly = mu_tri exp(2 i phi).
    phi = np.arctan2(np.einsum("ij,ij->i", np.cross(e, x_tri), normal),
                     np.einsum("ij,ij->i", e, x_tri))
    mu_rot = mu * np.exp(2j * phi)
    # Pick, per polygon, the triangle with the largest |mu| (ties: any).
    order = np.lexsort((np.abs(mu), polygon))        # by polygon, then |mu| ascending
    last = np.ones(len(order), dtype=bool)
    last[:-1] = polygon[order][1:] != polygon[order][:-1]
    out = np.zeros(n_polys, dtype=np.complex128)
    out[polygon[order][last]] = mu_rot[order][last]
    return out


def corner_values(loops, values, n_loops):
    """Scatter per-triangle-corner values onto mesh corners.

    Parameters
    ----------
    loops : (m,3) int64
        Loop id of every triangle corner.
    values : (m,3,k) float
    n_loops : int

    Returns
    -------
    (n_loops,k) float64
        Loops that belong to no triangle (none in a valid mesh) get NaN.
    """
    values = np.asarray(values, dtype=np.float64)
    out = np.full((n_loops, values.shape[-1]), np.nan)
    out[loops.reshape(-1)] = values.reshape(-1, values.shape[-1])
    return out


def triangle_areas(V, F):
    """Areas of the triangles, (m,) float64."""
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)


# viridis (perceptually uniform, readable by colour-blind eyes) at 11 even stops, sRGB.
_RAMP = np.array([[0.2670, 0.0049, 0.3294], [0.2826, 0.1409, 0.4575], [0.2539, 0.2653, 0.5300],
                  [0.2068, 0.3718, 0.5531], [0.1636, 0.4711, 0.5581], [0.1276, 0.5669, 0.5506],
                  [0.1347, 0.6586, 0.5176], [0.2669, 0.7488, 0.4406], [0.4775, 0.8214, 0.3182],
                  [0.7414, 0.8734, 0.1496], [0.9932, 0.9062, 0.1439]])
#: Folded (or collapsed) faces: a red that is nowhere on the ramp, sRGB.
FOLDED_SRGB = (1.0, 0.08, 0.08)
#: The ramp spans [0, this many times the mesh's median |mu|] (at most the preference's
#: maximum, at least ``MIN_RANGE``): a typical face sits half way up (teal), yellow marks
#: twice its distortion or more, and the variation inside the face shows (the extremal
#: map keeps |mu| nearly even there: on ICT neutral onto a smile, ICT onto the SFM mean,
#: the inner face's quartiles are within 0.04-0.09 and 0.08-0.11). Not a high percentile:
#: where a neck, ears or hole fans take large |mu| over much of the mesh, the percentile
#: lands on them (ICT onto the SFM mean, 33% of the faces unmatched: 98th percentile 0.73,
#: median 0.099; ICT neutral onto a smile: 0.375 and 0.048).
RANGE_MEDIANS = 2.0
#: Below this range the ramp would paint noise (an identity map's |mu| ~ 1e-4) as colours.
MIN_RANGE = 0.05


def _srgb_to_linear(c):
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


#: ``lcd_mu_abs`` of a face that is not registered (a carried piece, a part cut away): a
#: value no registered face has (those are in [0, 1]).
NOT_REGISTERED = -1.0
#: Not registered faces in ``lcd_mu_color``: a neutral grey, off the ramp, sRGB.
CARRIED_SRGB = (0.55, 0.55, 0.55)


def registered_polygon_mu(V, F, polygon, first_edge, mu, registered, n_polys):
    """:func:`polygon_mu` over the registered triangles only, and which polygons are
    registered (those with a registered triangle); the others get 0.

    Returns
    -------
    poly_mu : (n_polys,) complex128
    poly_registered : (n_polys,) bool
    """
    registered = np.asarray(registered, dtype=bool)
    mu = np.where(registered, np.nan_to_num(mu), 0.0)
    poly_mu = polygon_mu(V, F, polygon, first_edge, mu, n_polys)
    poly_reg = polygon_any(polygon, registered, n_polys)
    poly_mu[~poly_reg] = 0.0
    return poly_mu, poly_reg


def polygon_any(polygon, mask, n_polys):
    """(n_polys,) bool: polygons with at least one triangle in the (m,) bool ``mask``."""
    out = np.zeros(n_polys, dtype=bool)
    out[np.asarray(polygon)[np.asarray(mask, dtype=bool)]] = True
    return out


def mu_color_range(mu_abs, vmax, folded=None):
    """Top of the lcd_mu_color ramp: ``RANGE_MEDIANS`` times the median |mu| of the faces
    that are neither folded nor collapsed (|mu| >= 1), within [``MIN_RANGE``, ``vmax``]."""
    mu_abs = np.asarray(mu_abs, dtype=np.float64)
    ok = np.isfinite(mu_abs) & (mu_abs < 1.0)
    if folded is not None:
        ok &= ~np.asarray(folded, dtype=bool)
    if not ok.any():
        return float(vmax)
    top = RANGE_MEDIANS * float(np.median(mu_abs[ok]))
    return min(max(top, MIN_RANGE), float(vmax))


def mu_colors(mu_abs, vmax, folded=None, registered=None):
    """Linear RGBA colours of |mu| on the viridis ramp, folded faces in ``FOLDED_SRGB``.

    Parameters
    ----------
    mu_abs : (k,) float
        |mu| per face.
    vmax : float
        Largest top of the ramp (the add-on's preference); the ramp runs from 0 (dark
        purple) to :func:`mu_color_range` (yellow), values above it are yellow.
    folded : (k,) bool, optional
        Faces folded over on the target. They, and faces with |mu| >= 1 (collapsed), are
        red, a colour off the ramp.
    registered : (k,) bool, optional
        Faces the map places; the others (carried) are grey, ``CARRIED_SRGB``.

    Returns
    -------
    (k,4) float64
        Linear RGB (for a FLOAT_COLOR attribute) and alpha 1.
    """
    mu_abs = np.asarray(mu_abs, dtype=np.float64)
    finite = np.where(np.isfinite(mu_abs), mu_abs, 0.0)      # (the others are red below)
    ranged = mu_abs if registered is None else np.where(registered, mu_abs, np.nan)
    t = np.clip(finite / mu_color_range(ranged, vmax, folded), 0.0, 1.0)
    x = np.linspace(0.0, 1.0, len(_RAMP))
    rgba = np.ones((len(t), 4))
    for c in range(3):           # interpolated in sRGB (the ramp's own space), then linear
        rgba[:, c] = _srgb_to_linear(np.interp(t, x, _RAMP[:, c]))
    off = ~np.isfinite(mu_abs) | (mu_abs >= 1.0)
    if registered is not None:
        off &= np.asarray(registered, dtype=bool)
    if folded is not None:
        off |= np.asarray(folded, dtype=bool)
    rgba[off, :3] = _srgb_to_linear(FOLDED_SRGB)
    if registered is not None:
        rgba[~np.asarray(registered, dtype=bool), :3] = _srgb_to_linear(CARRIED_SRGB)
    return rgba
