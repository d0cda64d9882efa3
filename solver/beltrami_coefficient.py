"""Beltrami coefficients of piecewise-linear maps (docs/math.md section 2)."""

import numpy as np

from .tolerances import TURN


def triangle_coordinates(V, F):
    """Complex corner coordinates of every triangle, laid flat.

    Planar input keeps its coordinates (and so its orientation). A 3D triangle is laid
    flat isometrically in its own plane, positively oriented: corner 0 at the origin,
    corner 1 on the positive real axis.

    Parameters
    ----------
    V : (n,2) or (n,3) float64, or (n,) complex128
        Vertex positions.
    F : (m,3) int64
        Faces.

    Returns
    -------
    Z : (m,3) complex128
    """
    F = np.asarray(F, dtype=np.int64)
    V = np.asarray(V)
    if np.iscomplexobj(V):
        return V[F].astype(np.complex128)
    V = V.astype(np.float64, copy=False)
    if V.ndim == 2 and V.shape[1] == 2:
        z = V[:, 0] + 1j * V[:, 1]
        return z[F]
    P = V[F]
    e1 = P[:, 1] - P[:, 0]
    e2 = P[:, 2] - P[:, 0]
    l1 = np.linalg.norm(e1, axis=1)
    x2 = np.einsum("ij,ij->i", e1, e2) / np.where(l1 > 0, l1, 1.0)
    y2 = np.linalg.norm(np.cross(e1, e2), axis=1) / np.where(l1 > 0, l1, 1.0)
    Z = np.zeros((len(F), 3), dtype=np.complex128)
    Z[:, 1] = l1
    Z[:, 2] = x2 + 1j * y2
    return Z


def signed_areas(W, F):
    """Signed area of every image triangle of a planar map.

    Parameters
    ----------
    W : (n,2) float64 or (n,) complex128
    F : (m,3) int64

    Returns
    -------
    area : (m,) float64
        Positive where the triangle keeps its orientation, zero or negative where it folds.
    """
    Z = triangle_coordinates(W, F)
    return 0.5 * np.imag(np.conj(Z[:, 1] - Z[:, 0]) * (Z[:, 2] - Z[:, 0]))


def disk_map_problem(W, F, loop):
    """What keeps a map onto the disk from being one-to-one, or None.

    The check every disk map passes: every image triangle positively oriented, and the
    boundary once around the circle counter-clockwise, in its order (its angle steps
    positive and summing to `2 pi` within ``TURN``).

    Parameters
    ----------
    W : (n,2) float64 or (n,) complex128
        The map.
    F : (m,3) int64
    loop : (k,) int64
        The boundary loop, in order (:func:`solver.boundary_loop.boundary_loop`).

    Returns
    -------
    problem : str or None
        E.g. ``"folds or collapses 3 of 9000 triangles (first: face 17, signed area
        -2.1e-07)"``; None when there is none.
    """
    a = signed_areas(W, F)
    bad = np.flatnonzero(~(a > 0))
    if len(bad):
        return (f"folds or collapses {len(bad)} of {len(F)} triangles "
                f"(first: face {int(bad[0])}, signed area {a[bad[0]]:.3g})")
    z = W if np.iscomplexobj(W) else W[:, 0] + 1j * W[:, 1]
    steps = np.mod(np.angle(z[np.roll(loop, -1)] / z[loop]), 2 * np.pi)  # a step may pass pi
    if not (np.all(steps > 0) and abs(steps.sum() - 2 * np.pi) < TURN):
        return "boundary is not in counter-clockwise order around the circle"
    return None


def fold_free(W, F, loop):
    """Whether the map ``W`` onto the disk is one-to-one: :func:`disk_map_problem` finds
    nothing."""
    return disk_map_problem(W, F, loop) is None


def affine_coefficients(Z, W):
    """Coefficients of the affine maps `w = a z + b conj(z) + c`, one per triangle.

    Parameters
    ----------
    Z, W : (m,3) complex128
        Source and image corners.

    Returns
    -------
    a, b : (m,) complex128
        `a = f_z`, `b = f_zbar`.
    """
    e1 = Z[:, 1] - Z[:, 0]
    e2 = Z[:, 2] - Z[:, 0]
    d1 = W[:, 1] - W[:, 0]
    d2 = W[:, 2] - W[:, 0]
    den = e1 * np.conj(e2) - np.conj(e1) * e2
    a = (d1 * np.conj(e2) - np.conj(e1) * d2) / den
    b = (e1 * d2 - d1 * e2) / den
    return a, b


def beltrami_coefficient(V, F, W):
    """Beltrami coefficient `mu = f_zbar / f_z` of a PL map, per face.

    Parameters
    ----------
    V : (n,2) or (n,3) float64, or (n,) complex128
        Source vertices (3D triangles are laid flat in their own planes).
    F : (m,3) int64
        Faces.
    W : (n,2) or (n,3) float64, or (n,) complex128
        Image of every vertex. A 3D image triangle is laid flat in its own plane,
        corner 0 to 1 along the real axis, so only `|mu|` is frame independent.

    Returns
    -------
    mu : (m,) complex128
        `|mu| < 1` where the map preserves orientation, `>= 1` where it folds.
        A degenerate image triangle gives `|mu| = 1`.
    """
    Z = triangle_coordinates(V, F)
    Wz = triangle_coordinates(W, F)
    a, b = affine_coefficients(Z, Wz)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = b / a
    bad = ~np.isfinite(mu)
    mu[bad] = 1.0 + 0j
    return mu
