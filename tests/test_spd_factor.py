"""The SPD factor every stiffness system goes through: it solves what it factored, in the
order it was given or its backend's, refactors in the same order, solves complex
right-hand sides as two real ones, names a singular system, and takes another backend.
Every test runs with SuperLU and, where ``cholespy`` is installed, with CHOLMOD; without
it the default falls back to SuperLU."""

import numpy as np
import pytest
import scipy.sparse as sp

from disk_meshes import planar_disk
from solver.errors import SolveError
from solver.linear_beltrami_solver import LinearBeltramiSolver
import solver.spd_factor as spd_factor
from solver.spd_factor import Cholmod, SPDFactor, SuperLU, geometric_order

try:
    import cholespy  # noqa: F401
    BACKENDS = [SuperLU, Cholmod]
except ImportError:
    BACKENDS = [SuperLU]


@pytest.fixture(params=BACKENDS, ids=lambda b: b.__name__)
def backend(request, monkeypatch):
    """Each backend in turn, as the default every SPDFactor of the test uses."""
    monkeypatch.setattr(spd_factor, "DEFAULT_BACKEND", request.param)
    return request.param


def _system(seed=0, shift=1e-3):
    uv, F = planar_disk(4000, seed=seed)
    K = LinearBeltramiSolver(uv, F).stiffness(np.full(len(F), 0.3 - 0.1j)).tocsr()
    return (K + shift * sp.identity(len(uv))).tocsr(), uv


def _residual(A, x, b):
    return np.abs(A @ x - b).max() / np.abs(b).max()


def test_solves_real_and_complex_right_hand_sides(backend):
    A, _ = _system()
    rng = np.random.default_rng(0)
    f = SPDFactor(A)
    b = rng.standard_normal(A.shape[0])
    assert _residual(A, f.solve(b), b) < 1e-10
    B = rng.standard_normal((A.shape[0], 3))
    assert _residual(A, f.solve(B), B) < 1e-10
    z = b + 1j * rng.standard_normal(A.shape[0])
    x = f.solve(z)
    assert np.iscomplexobj(x) and x.shape == z.shape
    scale = np.abs(x).max()
    assert np.abs(x.real - f.solve(z.real)).max() < 1e-12 * scale
    assert np.abs(x.imag - f.solve(z.imag)).max() < 1e-12 * scale
    Z = B + 1j * B[:, ::-1]
    assert f.solve(Z).shape == Z.shape and _residual(A, f.solve(Z), Z) < 1e-10


def test_a_given_order_and_a_refactor_in_it_solve_exactly(backend):
    A, uv = _system()
    order = np.random.default_rng(1).permutation(A.shape[0])
    f = SPDFactor(A, order)
    b = np.random.default_rng(2).standard_normal(A.shape[0])
    assert _residual(A, f.solve(b), b) < 1e-10
    A2 = A + 0.5 * sp.diags(np.random.default_rng(3).uniform(1, 2, A.shape[0]))
    g = f.refactor(A2)
    assert g.order is order  # the order is reused, not recomputed
    assert _residual(A2, g.solve(b), b) < 1e-10
    # a factor in the backend's own order refactors in that order
    # (CHOLMOD orders every factorisation itself: no order to keep)
    h = SPDFactor(A)
    assert h.order is None
    r = h.refactor(A2)
    if backend is SuperLU:
        assert r.order is not None and np.array_equal(np.sort(r.order), np.arange(A.shape[0]))
    else:
        assert r.order is None
    assert _residual(A2, r.solve(b), b) < 1e-10


def test_geometric_order_orders_every_copy_alike_and_the_tail_last(monkeypatch):
    monkeypatch.setattr(spd_factor, "DEFAULT_BACKEND", SuperLU)
    A, uv = _system()
    N = A.shape[0]
    assert geometric_order(A, uv) is None  # below the threshold the backend orders
    monkeypatch.setattr(spd_factor, "MIN_UNKNOWNS", 100)
    B = sp.block_diag((A, A, sp.identity(5)), format="csr")
    order = geometric_order(B, uv, copies=2)
    assert np.array_equal(np.sort(order), np.arange(2 * N + 5))
    assert np.array_equal(order[N:2 * N], order[:N] + N)
    assert np.array_equal(order[2 * N:], np.arange(2 * N, 2 * N + 5))
    monkeypatch.setattr(spd_factor, "DEFAULT_BACKEND", Cholmod)
    assert geometric_order(B, uv, copies=2) is None  # CHOLMOD orders every system itself


def test_without_cholespy_the_default_is_superlu(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "cholespy", None)  # import cholespy raises ImportError
    assert spd_factor._default_backend() is SuperLU
    monkeypatch.undo()
    assert spd_factor.DEFAULT_BACKEND is (Cholmod if Cholmod in BACKENDS else SuperLU)


def test_a_singular_system_is_named(backend):
    A, _ = _system(shift=0.0)  # a stiffness matrix: constants in its kernel
    A = A.tolil()
    A[0, :] = 0
    A[:, 0] = 0
    with pytest.raises(SolveError, match=r"cannot factor the \d+x\d+ test system"):
        SPDFactor(A.tocsr(), what="test system")


class _DenseCholesky:
    """A backend with the three methods a backend needs (dense, for the test)."""

    @staticmethod
    def factor(A, ordered):
        return np.linalg.cholesky(A.toarray())

    @staticmethod
    def solve(L, b):
        return np.linalg.solve(L.T, np.linalg.solve(L, b))

    @staticmethod
    def order(L):
        return np.arange(L.shape[0])


def test_another_backend_slots_in_behind_the_same_interface():
    uv, F = planar_disk(300, seed=5)
    K = LinearBeltramiSolver(uv, F).stiffness(np.full(len(F), 0.2j))
    A = (K + 1e-2 * sp.identity(len(uv))).tocsr()
    b = np.random.default_rng(4).standard_normal(len(uv)) * (1 + 1j)
    ref = SPDFactor(A).solve(b)
    for order in (None, np.random.default_rng(5).permutation(len(uv))):
        f = SPDFactor(A, order, backend=_DenseCholesky)
        assert np.abs(f.solve(b) - ref).max() < 1e-9 * np.abs(ref).max()
        assert np.abs(f.refactor(2 * A).solve(b) - ref / 2).max() < 1e-9 * np.abs(ref).max()
