"""Factorisations of sparse symmetric positive-definite systems, built once, solved many times.

The one building block behind every SPD system of the solver: the interior Laplacians of
the disk conformal map and the linear Beltrami systems (docs/math.md section 3). A
:class:`SPDFactor` factors a matrix in a given elimination order (or the backend's own),
refactors a new matrix with the same pattern in the same order, and solves real and
complex right-hand sides. The factoring itself is a backend's: :class:`Cholmod` (CHOLMOD's
sparse Cholesky, through the ``cholespy`` package) where that is installed, else
:class:`SuperLU`; :data:`DEFAULT_BACKEND` is the one chosen.
"""

import importlib.util

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import SolveError
from .nested_dissection import nested_dissection

#: Below this many unknowns SuperLU's own minimum-degree order is as good and needs no
#: ordering pass (measured: a 34K-face scan's disk map 0.25 s with it, 0.5 s with ours);
#: above, nested dissection avoids its blow-ups (298K faces: 42 s -> 5.5 s).
MIN_UNKNOWNS = 100_000


class SuperLU:
    """The default backend: SciPy's SuperLU, Cholesky-like on an SPD matrix.

    SciPy ships no sparse Cholesky. SuperLU in symmetric mode with diagonal pivots and no
    row pivoting (``DiagPivotThresh = 0``) factors an SPD matrix stably. Its own
    minimum-degree order (``MMD_AT_PLUS_A``) is the order when none is given.
    """

    @staticmethod
    def factor(A, ordered):
        """Factor the CSC matrix ``A``: in its own order when ``ordered``, else in SuperLU's."""
        return spla.splu(A, permc_spec="NATURAL" if ordered else "MMD_AT_PLUS_A",
                         options={"SymmetricMode": True, "DiagPivotThresh": 0.0})

    @staticmethod
    def solve(factor, b):
        """Solve with a factor of :meth:`factor` for real ``b`` (N,) or (N,k)."""
        return factor.solve(b)

    @staticmethod
    def order(factor):
        """The elimination order a factor made in SuperLU's own order used, (N,) int64."""
        return np.argsort(factor.perm_c)


class SmallSuperLU(SuperLU):
    """SuperLU with small supernodes (``relax=1``, ``panel_size=4``) and no equilibration:
    faster on systems of up to some 50K unknowns, slower on large ones (measured on the
    interior Laplacians of the ICT face and its subdivisions, factor seconds default ->
    these: 9.2K unknowns 0.040 -> 0.032, 37K 0.35 -> 0.22, 149K in nested dissection
    order 1.6 -> 2.0). There it also factors faster than :class:`Cholmod` (9.2K: 0.045 s,
    37K: 0.25 s), which solves three times faster: the choice for a system factored
    twice and solved some 15 times (the disk conformal map), not for the Beltrami rounds.
    """

    @staticmethod
    def factor(A, ordered):
        """Factor the CSC matrix ``A``: in its own order when ``ordered``, else in SuperLU's."""
        return spla.splu(A, permc_spec="NATURAL" if ordered else "MMD_AT_PLUS_A",
                         options={"SymmetricMode": True, "DiagPivotThresh": 0.0, "Equil": False},
                         relax=1, panel_size=4)


class Cholmod:
    """The sparse Cholesky of CHOLMOD (``cholespy``): only `L` is stored, the fill-reducing
    order is its own (each factorisation analyses the pattern again, a small part of the
    cost), and a solve is about three times faster than SuperLU's on the same matrix
    (the 148K-unknown interior Laplacian of the 298K-face ICT face: factor 1.44 s against
    1.16 s plus 0.5 s of nested dissection, a solve 17 ms against 48 ms)."""

    orders_itself = True

    @staticmethod
    def factor(A, ordered):
        """Factor the CSC matrix ``A`` (whole, symmetric); ``ordered`` changes nothing."""
        from cholespy import CholeskySolverD, MatrixType

        A = sp.csc_matrix(A)
        try:
            return CholeskySolverD(A.shape[0], A.indptr.astype(np.int32), A.indices.astype(np.int32),
                                   np.ascontiguousarray(A.data, dtype=np.float64), MatrixType.CSC)
        except Exception as e:  # cholespy reports a matrix that is not positive definite
            raise RuntimeError(str(e) or type(e).__name__) from e

    @staticmethod
    def solve(factor, b):
        """Solve with a factor of :meth:`factor` for real ``b`` (N,) or (N,k)."""
        b = np.ascontiguousarray(b, dtype=np.float64)
        x = np.empty_like(b)
        factor.solve(b, x)
        return x

    @staticmethod
    def order(factor):
        """None: CHOLMOD orders each factorisation itself."""
        return None


def _default_backend():
    # Found, not imported: the import (tens of ms) waits for the first factorisation.
    try:
        found = importlib.util.find_spec("cholespy") is not None
    except (ImportError, ValueError):
        found = False
    return Cholmod if found else SuperLU


#: The backend :class:`SPDFactor` uses unless told: :class:`Cholmod` where ``cholespy`` is
#: installed (it is bundled in every platform's extension zip), else :class:`SuperLU`.
DEFAULT_BACKEND = _default_backend()


class SPDFactor:
    """A sparse symmetric positive-definite matrix, factored for repeated solves.

    Parameters
    ----------
    A : (N,N) scipy.sparse matrix
        Symmetric positive definite.
    order : (N,) int64, optional
        Elimination order: ``A[order][:, order]`` is factored as it is (see
        :func:`geometric_order`). None lets the backend order the unknowns itself.
    what : str, optional
        The system, as error messages name it.
    backend : optional
        Who factors (default :data:`DEFAULT_BACKEND`): an object with
        ``factor(A_csc, ordered)``, ``solve(factor, b)`` for real ``b`` and
        ``order(factor)`` (None when it orders every factorisation itself).

    Raises
    ------
    SolveError
        If the matrix cannot be factored (numerically singular).
    """

    def __init__(self, A, order=None, *, what="system", backend=None):
        backend = DEFAULT_BACKEND if backend is None else backend
        self.order = order
        self.what = what
        self.backend = backend
        N = A.shape[0]
        try:
            if order is None:
                self._factor = backend.factor(A.tocsc(), ordered=False)
            else:
                self._factor = backend.factor(A.tocsr()[order][:, order].tocsc(), ordered=True)
        except RuntimeError as e:  # SuperLU: "Factor is exactly singular"
            raise SolveError(f"cannot factor the {N}x{N} {what}: {e}") from e

    def refactor(self, A):
        """A factor of ``A`` (same size and pattern, new values) in this factor's order.

        The order is reused, not computed again: the given one, or the one the backend
        chose for this factor (a backend that orders every factorisation itself does so).
        """
        order = self.order if self.order is not None else self.backend.order(self._factor)
        return type(self)(A, order, what=self.what, backend=self.backend)

    def solve(self, b):
        """Solve ``A x = b`` for real or complex ``b`` (N,) or (N,k).

        A complex right-hand side is solved as its real and imaginary parts at once.
        """
        b = np.asarray(b)
        if not np.iscomplexobj(b):
            return self._solve_real(b)
        N = b.shape[0]
        re, im = b.real.reshape(N, -1), b.imag.reshape(N, -1)
        x = self._solve_real(np.column_stack([re, im]))
        k = re.shape[1]
        return (x[:, :k] + 1j * x[:, k:]).reshape(b.shape)

    def _solve_real(self, b):
        if self.order is None:
            return self.backend.solve(self._factor, b)
        x = np.empty_like(b)
        x[self.order] = self.backend.solve(self._factor, b[self.order])
        return x


def geometric_order(A, pos, *, copies=1):
    """A fill-reducing elimination order for a system of mesh unknowns, or None.

    The unknowns of ``A`` are ``copies`` copies of the ``N = len(pos)`` unknowns of one
    mesh (one per vertex, at ``pos``: the u and then the v coordinates of a map, say)
    followed by any others (sliding boundary parameters). One nested dissection of the
    leading (N,N) block (:func:`solver.nested_dissection.nested_dissection`) orders every
    copy and the others go last: where the copies meet only through those, this halves
    the ordering work and fills less than dissecting the whole system (298K faces:
    ordering 0.7 s against 1.6 s, then 43M entries and 4.5 s to factor, against 47M and
    6.2 s).

    Parameters
    ----------
    A : (M,M) scipy.sparse matrix
        The system (only the pattern of its leading block is used), M >= copies * N.
    pos : (N,d) float64
        A position per unknown of one copy.
    copies : int

    Returns
    -------
    order : (M,) int64 or None
        None below :data:`MIN_UNKNOWNS` unknowns, where the backend's own order is as good,
        and whenever the default backend orders itself (CHOLMOD).
    """
    N, total = len(pos), A.shape[0]
    if total < MIN_UNKNOWNS or getattr(DEFAULT_BACKEND, "orders_itself", False):
        return None
    q = nested_dissection(A.tocsr()[:N, :N], pos)
    return np.concatenate([c * N + q for c in range(copies)] + [np.arange(copies * N, total)])
