"""Moebius automorphisms of the unit disk, `z -> e^{it} (z - a) / (1 - conj(a) z)`."""

from typing import NamedTuple

import numpy as np


def _as_complex(z):
    z = np.asarray(z)
    if np.iscomplexobj(z):
        return z.astype(np.complex128)
    z = z.astype(np.float64)
    if z.ndim >= 1 and z.shape[-1] == 2:
        return z[..., 0] + 1j * z[..., 1]
    return z.astype(np.complex128)


class DiskMoebius(NamedTuple):
    """The disk automorphism `z -> e^{i theta} (z - a) / (1 - conj(a) z)`, `|a| < 1`."""

    a: complex = 0j
    theta: float = 0.0

    def __call__(self, z):
        """Apply to complex `z`, or to points `(..., 2)`; returns the same kind."""
        as_pts = not np.iscomplexobj(np.asarray(z)) and np.asarray(z).shape[-1:] == (2,)
        zc = _as_complex(z)
        w = np.exp(1j * self.theta) * (zc - self.a) / (1 - np.conj(self.a) * zc)
        if as_pts:
            return np.stack([w.real, w.imag], axis=-1)
        return w

    def inverse(self):
        """The inverse map, again a :class:`DiskMoebius`."""
        # z = e^{-it} w' ... : inverse of e^{it}(z-a)/(1-conj(a)z) is w -> (e^{-it}w + a)/(1 + conj(a) e^{-it} w)
        # = e^{0}(w - b)/(1 - conj(b) w) * e^{i s} with b = -a e^{it}, s = -t.
        return DiskMoebius(a=-self.a * np.exp(1j * self.theta), theta=-self.theta)


def fit_disk_moebius(p, q):
    """The disk automorphism `M` minimising `sum_i |M(p_i) - q_i|^2`.

    Parameters
    ----------
    p, q : (k,) complex128 or (k,2) float64
        Landmark positions in the open unit disk.

    Returns
    -------
    M : DiskMoebius
        For `k = 1` the map takes `p` exactly to `q` (with no rotation about it).

    Notes
    -----
    Levenberg-Marquardt (:func:`_levenberg_marquardt`) over ``(Re s, Im s, theta)`` with
    ``a = tanh(|s|) s / |s|`` (every ``s`` a valid ``|a| < 1``), from a few starts; three
    unknowns, so a few milliseconds without SciPy's optimiser (whose import alone took
    0.055 s of a command's start).
    """
    p = _as_complex(p).reshape(-1)
    q = _as_complex(q).reshape(-1)
    if len(p) == 1:
        # phi_q^{-1} o phi_p with phi_c(z) = (z - c)/(1 - conj(c) z): its zero is
        # a = (p - q)/(1 - q conj(p)) and its rotation (1 - q conj(p))/(1 - conj(q) p).
        pp, qq = p[0], q[0]
        a = (pp - qq) / (1 - qq * np.conj(pp))
        e = (1 - qq * np.conj(pp)) / (1 - np.conj(qq) * pp)
        return DiskMoebius(a=complex(a), theta=float(np.angle(e)))

    # Starts: the best rotation alone, and the map taking the landmarks' centroid to the
    # targets' centroid followed by its best rotation (both in closed form); a few more
    # rotations guard against a poor local minimum when the sets are far apart.
    def rotation_start(a):
        m = DiskMoebius(a=a)
        return float(np.angle(np.sum(q * np.conj(m(p)))))

    starts = [(0j, rotation_start(0j))]
    pc, qc = p.mean(), q.mean()
    if abs(pc) < 1 and abs(qc) < 1:
        a = (pc - qc) / (1 - qc * np.conj(pc))
        starts.append((a, rotation_start(a)))
    starts += [(0j, th) for th in (starts[0][1] + np.pi / 2, starts[0][1] + np.pi, starts[0][1] - np.pi / 2)]
    best, best_cost = None, np.inf
    for a, th0 in starts:
        r = abs(a)
        s = a * (np.arctanh(min(r, 0.999)) / r if r > 1e-12 else 1.0)
        x, cost = _levenberg_marquardt(p, q, np.array([s.real, s.imag, th0]))
        if best is None or cost < best_cost - 1e-15:
            best, best_cost = x, cost
        if best_cost < 1e-20:
            break
    M = _unpack(best)
    return DiskMoebius(a=complex(M.a), theta=float(np.angle(np.exp(1j * M.theta))))


def _unpack(x):
    """The :class:`DiskMoebius` of the parameters ``x = (Re s, Im s, theta)``."""
    s = x[0] + 1j * x[1]
    r = abs(s)
    return DiskMoebius(a=s * (np.tanh(r) / r if r > 1e-12 else 1.0), theta=x[2])


def _residual_jacobian(p, q, x):
    """Residuals ``(Re, Im)`` of ``M(p) - q`` (2k,) and their Jacobian (2k,3) in ``x``."""
    s = x[0] + 1j * x[1]
    r = abs(s)
    if r > 1e-8:
        t = np.tanh(r)
        g = t / r
        dg = (r * (1 - t * t) - t) / r ** 2  # d(tanh(r)/r)/dr
    else:
        g, dg = 1.0 - r * r / 3, -2.0 * r / 3
    a = g * s
    rot = np.exp(1j * x[2])
    den = 1 - np.conj(a) * p
    f = rot * (p - a) / den
    df_da = -rot / den  # f is holomorphic in a and in conj(a) separately
    df_dac = rot * (p - a) * p / den ** 2
    k = len(p)
    J = np.empty((2 * k, 3))
    for c, da in enumerate((g + s * dg * (x[0] / r if r > 1e-8 else 0.0),
                            1j * g + s * dg * (x[1] / r if r > 1e-8 else 0.0))):
        col = df_da * da + df_dac * np.conj(da)
        J[:k, c], J[k:, c] = col.real, col.imag
    J[:k, 2], J[k:, 2] = -f.imag, f.real  # d f / d theta = i f
    d = f - q
    return np.concatenate([d.real, d.imag]), J


def _levenberg_marquardt(p, q, x, iterations=200):
    """Minimise ``|M_x(p) - q|^2`` from ``x`` (3,): the minimiser and half its value (as
    SciPy's ``cost``).

    Steps ``(J^T J + lam diag(J^T J)) dx = -J^T r`` (Marquardt's scaling; J. J. More, "The
    Levenberg-Marquardt algorithm: implementation and theory", 1978), ``lam`` updated from
    the ratio of the actual to the predicted decrease (H. B. Nielsen, "Damping parameter
    in Marquardt's method", 1999); stops when the step is below 1e-15 of ``|x|``, the
    gradient vanishes to rounding, or both the actual and the predicted decrease are below
    1e-13 of the cost (the minimiser then moves by about 1e-7 of its size at most, where
    the least squares are that flat).
    """
    res, J = _residual_jacobian(p, q, x)
    cost = 0.5 * float(res @ res)
    A, g = J.T @ J, J.T @ res
    lam, nu = 1e-3, 2.0
    for _ in range(iterations):
        if np.max(np.abs(g)) <= 1e-15 * max(cost, 1e-30) ** 0.5:
            break
        D = np.diag(np.maximum(np.diag(A), 1e-30))
        dx = np.linalg.solve(A + lam * D, -g)
        if np.linalg.norm(dx) <= 1e-15 * (np.linalg.norm(x) + 1e-15):
            break
        res_n, J_n = _residual_jacobian(p, q, x + dx)
        cost_n = 0.5 * float(res_n @ res_n)
        predicted = -float(g @ dx) - 0.5 * float(dx @ A @ dx)
        rho = (cost - cost_n) / predicted if predicted > 0 else -1.0
        if rho > 0:
            done = cost - cost_n <= 1e-13 * cost and predicted <= 1e-13 * cost
            x, res, J, cost = x + dx, res_n, J_n, cost_n
            if done:  # neither the actual nor the predicted decrease is above rounding
                break
            A, g = J.T @ J, J.T @ res
            lam *= max(1 / 3, 1 - (2 * rho - 1) ** 3)
            nu = 2.0
        else:
            lam *= nu
            nu *= 2.0
            if lam > 1e30:
                break
    return x, cost
