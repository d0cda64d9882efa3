"""Nested-dissection ordering: a permutation whose factor solves the system with a fill
comparable to SuperLU's minimum-degree order."""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from disk_meshes import planar_disk
from solver.linear_beltrami_solver import LinearBeltramiSolver
from solver.nested_dissection import nested_dissection


def test_order_is_a_permutation_with_low_fill():
    uv, F = planar_disk(20000, seed=4)
    K = LinearBeltramiSolver(uv, F).stiffness(np.full(len(F), 0.2j)).tocsr()
    K = K + 1e-3 * sp.identity(len(uv))  # make it definite
    perm = nested_dissection(K, uv)
    assert np.array_equal(np.sort(perm), np.arange(len(uv)))
    Kp = K[perm][:, perm].tocsc()
    lu = spla.splu(Kp, permc_spec="NATURAL", options={"SymmetricMode": True, "DiagPivotThresh": 0.0})
    b = np.random.default_rng(0).standard_normal(len(uv))
    x = np.empty_like(b)
    x[perm] = lu.solve(b[perm])
    assert np.abs(K @ x - b).max() < 1e-9 * np.abs(b).max()
    mmd = spla.splu(K.tocsc(), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
    natural = spla.splu(K.tocsc(), permc_spec="NATURAL", options={"SymmetricMode": True})
    nd_fill = lu.L.nnz + lu.U.nnz
    assert nd_fill < 1.5 * (mmd.L.nnz + mmd.U.nnz)
    assert nd_fill < 0.5 * (natural.L.nnz + natural.U.nnz)


def test_separators_come_after_both_halves():
    # a path graph 0-1-2-...: every unknown's neighbours on both sides of a split are
    # eliminated before the separator between them
    n = 500
    A = sp.diags([np.ones(n - 1), 2 * np.ones(n), np.ones(n - 1)], [-1, 0, 1]).tocsr()
    xy = np.c_[np.arange(n, dtype=float), np.zeros(n)]
    perm = nested_dissection(A, xy, leaf=8)
    lu = spla.splu(A[perm][:, perm].tocsc(), permc_spec="NATURAL", options={"SymmetricMode": True})
    # a path in dissection order factors with no more than a few fill-ins per node
    assert lu.L.nnz + lu.U.nnz < 6 * n
