"""Admissible holomorphic quadratic differentials of the punctured disk (docs/math.md section 5)
and their exact integrals over triangles.

For the unit disk with interior punctures `p_1..p_n` and a free boundary, the admissible
differentials are the rational functions

    phi(z) = sum_k [ c_k / (z - p_k)  -  conj(c_k) conj(p_k)^2 / (z - 1/conj(p_k)) ]

with `sum_k (c_k - conj(c_k) conj(p_k)^2) = 0` and `Im sum_k c_k p_k = 0`: a real space of
dimension `2n - 3`. (Reflecting `phi dz^2` across the circle, `phi(z) = conj(phi(1/conj z)) / z^4`,
these conditions are exactly holomorphy at `0` and at infinity.)
"""

import numpy as np

from .beltrami_coefficient import triangle_coordinates
from .errors import LandmarkError


def triangle_pole_integrals(Z, p):
    """Exact `integral over t of dA / (z - p)` for every triangle `t`.

    Green's theorem with `zeta = z - p`: `(1/2i) * contour integral of conj(zeta)/zeta dzeta`,
    valid wherever `p` lies (inside, outside, on an edge or at a corner). On an edge
    `zeta0 -> zeta1` with `d = zeta1 - zeta0` the integral is
    `conj(d) + 2i Im(conj(zeta0) d) / d * Log(zeta1/zeta0)`; the `conj(d)` terms cancel
    around a triangle and an edge through `p` adds nothing.

    Parameters
    ----------
    Z : (m,3) complex128
        Triangle corners, positively oriented.
    p : complex
        The pole.

    Returns
    -------
    I : (m,) complex128
    """
    return _pole_integrals(Z, np.roll(Z, -1, axis=1) - Z, p)


def _pole_integrals(Z, D, p):
    # Log(zeta1/zeta0) = ln|zeta1| - ln|zeta0| + i atan2(Im, Re of conj(zeta0) zeta1), and
    # Im(conj(zeta0) zeta1) = Im(conj(zeta0) d) is the edge's coefficient itself.
    z0 = Z - p
    z1 = np.roll(z0, -1, axis=-1)
    x = np.conj(z0) * z1
    coef = x.imag
    ok = coef != 0
    with np.errstate(divide="ignore", invalid="ignore"):
        la = np.log(np.abs(z0))
        lr = np.roll(la, -1, axis=-1) - la
        logr = np.where(ok, lr, 0) + 1j * np.arctan2(coef, x.real)
        term = np.where(ok, coef / D * logr, 0)
    return term.sum(axis=-1)


def _far_pole_integrals(Z, q):
    # integral of dA/(z - q) for |q| >> |z|: -(1/q) sum_j integral (z/q)^j, to second order
    # (used for the mirror pole 1/conj(p) of a landmark very near the centre).
    e1 = Z[:, 1] - Z[:, 0]
    e2 = Z[:, 2] - Z[:, 0]
    area = 0.5 * np.imag(np.conj(e1) * e2)
    zc = Z.mean(axis=1)
    m2 = (Z[:, 0] ** 2 + Z[:, 1] ** 2 + Z[:, 2] ** 2 + Z[:, 0] * Z[:, 1] + Z[:, 1] * Z[:, 2] + Z[:, 2] * Z[:, 0]) / 6
    return -(area / q) * (1 + zc / q + m2 / q ** 2)


def admissible_basis(p):
    """A real basis of the admissible quadratic differentials, as coefficients `c`.

    Parameters
    ----------
    p : (n,) complex128
        Punctures, inside the unit disk, distinct.

    Returns
    -------
    C : (2n-3, n) complex128
        Row `j` holds `c_1..c_n` of basis differential `phi_j`; rows are orthonormal as
        real vectors.
    """
    p = np.asarray(p, dtype=np.complex128).reshape(-1)
    n = len(p)
    if n < 2:
        return np.zeros((0, n), dtype=np.complex128)
    # Real unknowns x = [Re c, Im c]; three real linear conditions L x = 0.
    pc2 = np.conj(p) ** 2
    # c - conj(c) conj(p)^2 with c = a + ib: (a + ib) - (a - ib)(pr2 + i pi2)
    re1 = np.r_[1 - pc2.real, -pc2.imag]
    im1 = np.r_[-pc2.imag, 1 + pc2.real]
    # Im(c p) = a Im p + b Re p
    im2 = np.r_[p.imag, p.real]
    L = np.vstack([re1, im1, im2])
    _, s, Vt = np.linalg.svd(L)
    N = Vt[3:]  # (2n-3, 2n), orthonormal, spanning the null space of L
    return N[:, :n] + 1j * N[:, n:]


def quadratic_differential_rows(uv, F, p):
    """Constraint rows `a_jt = integral over triangle t of phi_j dA`, integrated exactly.

    Parameters
    ----------
    uv : (n,2) float64
        Disk mesh (the source disk).
    F : (m,3) int64
    p : (k,) complex128 or (k,2) float64
        Landmark positions in the disk (punctures).

    Returns
    -------
    A : (2k-3, m) complex128
        Empty (0, m) when `k < 2`.
    """
    p = np.asarray(p)
    if p.ndim == 2:
        p = p[:, 0] + 1j * p[:, 1]
    p = p.astype(np.complex128)
    if np.any(np.abs(p) >= 1):
        k = int(np.argmax(np.abs(p) >= 1))
        raise LandmarkError(f"puncture {k} at {p[k]:.6g} is not inside the unit disk")
    C = admissible_basis(p)
    m = len(F)
    if not len(C):
        return np.zeros((0, m), dtype=np.complex128)
    # phi_j = sum_k C_jk / (z - p_k) - conj(C_jk) conj(p_k)^2 / (z - 1/conj(p_k)): the rows
    # are one product of the coefficients with the integrals of all 2k poles over every
    # triangle. Each edge's term is computed once for both its triangles (it changes sign
    # with the edge's direction) and each vertex's logarithm once, chunks of poles at a time.
    near = np.abs(p) > 1e-3
    mirror = np.where(near, 1 / np.conj(np.where(near, p, 1)), np.inf)
    B = np.concatenate([C, -np.conj(C) * (np.conj(p) ** 2)[None, :]], axis=1)  # (2k-3, 2k)
    z = np.asarray(uv, dtype=np.float64) @ np.array([1, 1j])
    edges = _EdgeSums(F, len(z))
    poles = np.concatenate([p, mirror[near]])
    I = np.zeros((len(p) + int(near.sum()), m), dtype=np.complex128)
    chunk = max(1, _PAIRS // max(len(edges.a), 1))
    for s in range(0, len(poles), chunk):
        I[s:s + chunk] = edges.integrals(z, poles[s:s + chunk])
    if near.all():
        return B @ I
    J = np.zeros((len(p), m), dtype=np.complex128)
    J[near] = I[len(p):]
    Z = triangle_coordinates(uv, F)
    for k in np.flatnonzero(~near):
        if p[k] != 0:
            J[k] = _far_pole_integrals(Z, 1 / np.conj(p[k]))
    return B @ np.concatenate([I[:len(p)], J])


#: Pole-edge pairs per chunk of :func:`quadratic_differential_rows` (about 100 MB of
#: temporaries).
_PAIRS = 1 << 20


class _EdgeSums:
    """The mesh's edges, each once, and the signed sum taking edge terms to triangles."""

    def __init__(self, F, n):
        import scipy.sparse as sp

        F = np.asarray(F, dtype=np.int64)
        m = len(F)
        a, b = F.ravel(), np.roll(F, -1, axis=1).ravel()  # corner edges a -> b, per triangle
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        key, idx = np.unique(lo * n + hi, return_inverse=True)
        self.a, self.b = key // n, key % n
        self.z = None
        sign = np.where(a == lo, 1.0, -1.0)
        self.S = sp.csr_matrix((sign, (idx.ravel(), np.repeat(np.arange(m), 3))), shape=(len(key), m))

    def integrals(self, z, poles):
        """`integral over t of dA / (z - p)` (len(poles), m) (see :func:`_pole_integrals`)
        for the vertices ``z`` (n,) complex."""
        if self.z is not z:
            self.z, self.inv_d = z, 1 / (z[self.b] - z[self.a])
        poles = np.asarray(poles, dtype=np.complex128)[:, None]
        with np.errstate(divide="ignore"):  # (a pole on a vertex: its edges add nothing)
            la = np.log(np.abs(z[None, :] - poles))  # per vertex
        z0, z1 = z[self.a][None, :] - poles, z[self.b][None, :] - poles
        x = np.conj(z0) * z1
        coef = x.imag
        with np.errstate(invalid="ignore"):
            term = (coef * self.inv_d) * ((la[:, self.b] - la[:, self.a]) + 1j * np.arctan2(coef, x.real))
        term[coef == 0] = 0  # an edge through the pole adds nothing
        return np.asarray((self.S.T @ term.T).T)


def evaluate_differential(c, p, z):
    """Evaluate `phi(z)` for coefficients `c` (n,) and punctures `p` (n,) at points `z`."""
    c = np.asarray(c, dtype=np.complex128)
    p = np.asarray(p, dtype=np.complex128)
    z = np.asarray(z, dtype=np.complex128)[..., None]
    mirror = np.where(p != 0, np.conj(c) * np.conj(p) ** 2 / (z - 1 / np.where(p != 0, np.conj(p), 1)), 0)
    return np.sum(c / (z - p) - mirror, axis=-1)
