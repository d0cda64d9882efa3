"""The SPD factor every stiffness system goes through: it solves what it factored, in the
order it was given or its backend's, refactors in the same order, solves complex
right-hand sides as two real ones, names a singular system, and takes another backend."""

import numpy as np
import pytest
import scipy.sparse as sp

from disk_meshes import planar_disk
from solver.errors import SolveError
from solver.linear_beltrami_solver import LinearBeltramiSolver
from solver.spd_factor import SPDFactor, geometric_order


def _system(seed=0, shift=1e-3):
    uv, F = planar_disk(4000, seed=seed)
    K = LinearBeltramiSolver(uv, F).stiffness(np.full(len(F), 0.3 - 0.1j)).tocsr()
    return (K + shift * sp.identity(len(uv))).tocsr(), uv


def _residual(A, x, b):
    return np.abs(A @ x - b).max() / np.abs(b).max()


def test_solves_real_and_complex_right_hand_sides():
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


def test_a_given_order_and_a_refactor_in_it_solve_exactly():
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
    h = SPDFactor(A)
    assert h.order is None
    r = h.refactor(A2)
    assert r.order is not None and np.array_equal(np.sort(r.order), np.arange(A.shape[0]))
    assert _residual(A2, r.solve(b), b) < 1e-10


def test_geometric_order_orders_every_copy_alike_and_the_tail_last(monkeypatch):
    import solver.spd_factor as spd_factor

    A, uv = _system()
    N = A.shape[0]
    assert geometric_order(A, uv) is None  # below the threshold the backend orders
    monkeypatch.setattr(spd_factor, "MIN_UNKNOWNS", 100)
    B = sp.block_diag((A, A, sp.identity(5)), format="csr")
    order = geometric_order(B, uv, copies=2)
    assert np.array_equal(np.sort(order), np.arange(2 * N + 5))
    assert np.array_equal(order[N:2 * N], order[:N] + N)
    assert np.array_equal(order[2 * N:], np.arange(2 * N, 2 * N + 5))


def test_a_singular_system_is_named():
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
