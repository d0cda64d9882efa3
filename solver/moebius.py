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
    """
    from scipy.optimize import least_squares

    p = _as_complex(p).reshape(-1)
    q = _as_complex(q).reshape(-1)
    if len(p) == 1:
        # phi_q^{-1} o phi_p with phi_c(z) = (z - c)/(1 - conj(c) z): its zero is
        # a = (p - q)/(1 - q conj(p)) and its rotation (1 - q conj(p))/(1 - conj(q) p).
        pp, qq = p[0], q[0]
        a = (pp - qq) / (1 - qq * np.conj(pp))
        e = (1 - qq * np.conj(pp)) / (1 - np.conj(qq) * pp)
        return DiskMoebius(a=complex(a), theta=float(np.angle(e)))

    def unpack(x):
        s = x[0] + 1j * x[1]
        r = abs(s)
        a = s * (np.tanh(r) / r if r > 1e-12 else 1.0)
        return DiskMoebius(a=a, theta=x[2])

    def resid(x):
        d = unpack(x)(p) - q
        return np.r_[d.real, d.imag]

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
    best = None
    for a, th0 in starts:
        r = abs(a)
        s = a * (np.arctanh(min(r, 0.999)) / r if r > 1e-12 else 1.0)
        sol = least_squares(resid, np.array([s.real, s.imag, th0]), method="lm", xtol=1e-15, ftol=1e-15)
        if best is None or sol.cost < best.cost - 1e-15:
            best = sol
        if best.cost < 1e-20:
            break
    M = unpack(best.x)
    return DiskMoebius(a=complex(M.a), theta=float(np.angle(np.exp(1j * M.theta))))
