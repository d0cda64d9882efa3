"""Per-triangle solver results mapped back to Blender polygons and corners (numpy only).

The solver works on the loop triangles; Blender shows polygons (n-gons) and corners:

- per-corner values (UVs) are written exactly per loop: every loop is a corner of at least
  one loop triangle and takes that corner's value (in an n-gon a loop shared by several
  triangles takes one of them; their values agree unless the map crosses a UV seam there);
- per-face values (``lcd_mu``, ``lcd_mu_abs``) are those of the polygon's most distorted
  triangle, the largest ``|mu|``, so ``|lcd_mu| == lcd_mu_abs`` on every face. ``mu``'s
  argument depends on the frame it is measured in; ``lcd_mu`` is given in the polygon's
  tangent frame: x along its first edge (first corner to second), y = normal x x.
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


# sRGB stops of a blue-cyan-green-yellow-red ramp, converted to linear for FLOAT_COLOR.
_RAMP = np.array([[0.05, 0.10, 0.60], [0.00, 0.70, 0.90], [0.20, 0.80, 0.20],
                  [0.98, 0.85, 0.10], [0.85, 0.10, 0.10]]) ** 2.2


def mu_colors(mu_abs, vmax):
    """Linear RGBA colours showing |mu| from 0 (blue) to ``vmax`` and above (red).

    Returns
    -------
    (len(mu_abs),4) float64
    """
    t = np.clip(np.asarray(mu_abs, dtype=np.float64) / float(vmax), 0.0, 1.0)
    x = np.linspace(0.0, 1.0, len(_RAMP))
    rgba = np.ones((len(t), 4))
    for c in range(3):
        rgba[:, c] = np.interp(t, x, _RAMP[:, c])
    return rgba
