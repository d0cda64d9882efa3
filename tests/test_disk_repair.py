"""The aligned disk (docs/math.md sections 1 and 3): a disk automorphism moves the corners
of a sliver by the circle so that it turns over when its pole lies in the sliver's
circumcircle; :func:`solver.disk_repair.moved_disk` lays such triangles out afresh."""

import numpy as np
import pytest

from solver.beltrami_coefficient import signed_areas
from solver.disk_repair import moved_disk
from solver.errors import MeshError
from solver.linear_beltrami_solver import LinearBeltramiSolver
from solver.moebius import DiskMoebius


def sliver_disk(n=24, depth=1e-7):
    """A fan disk (centre 0, ``n`` vertices on the circle) whose triangle on the boundary
    edge at angle 0 is split by a vertex ``depth`` inside the edge's midpoint: (c, i, x),
    (c, x, i+1) and the sliver (i, i+1, x). Returns uv, F and the sliver's index."""
    t = 2 * np.pi * (np.arange(n) - 0.5) / n  # the edge 0-1 straddles angle 0
    uv = np.r_[[[0.0, 0.0]], np.c_[np.cos(t), np.sin(t)]]
    mid = 0.5 * (uv[1] + uv[2])
    uv = np.r_[uv, [mid * (1 - depth / np.linalg.norm(mid))]]
    x = len(uv) - 1
    F = [[0, 1 + k, 1 + (k + 1) % n] for k in range(1, n)]
    F += [[0, 1, x], [0, x, 2], [1, 2, x]]
    return uv, np.array(F, dtype=np.int64), len(F) - 1


def test_the_move_alone_turns_the_sliver_over():
    uv, F, s = sliver_disk()
    assert signed_areas(uv, F).min() > 0
    M = DiskMoebius(a=0.9 + 0j)  # pole 1.11, inside the sliver's huge circumcircle
    raw = np.asarray(M(uv))
    assert signed_areas(raw, F)[s] < 0
    with pytest.raises(MeshError, match="not positively oriented"):
        LinearBeltramiSolver(raw, F)


@pytest.mark.parametrize("held", [(), (0,)])
def test_moved_disk_lays_the_sliver_out(held):
    uv, F, s = sliver_disk()
    M = DiskMoebius(a=0.9 + 0j, theta=0.3)
    out = moved_disk(M, uv, F, held)
    raw = np.asarray(M(uv))
    assert signed_areas(out, F).min() > 0
    LinearBeltramiSolver(out, F)  # accepted
    bnd = np.arange(1, 25)
    assert np.allclose(np.linalg.norm(out[bnd], axis=1), 1.0, atol=1e-15)
    assert np.allclose(out[bnd], raw[bnd], atol=1e-12)  # the boundary moved by M only
    assert np.allclose(out[list(held)], raw[list(held)])
    moved = np.linalg.norm(out - raw, axis=1) > 1e-12
    assert moved.any() and moved.sum() <= 2  # a patch: the sliver's vertex (and the centre)


def test_moved_disk_changes_nothing_when_nothing_turns():
    uv, F, _ = sliver_disk(depth=1e-2)
    M = DiskMoebius(a=0.3 - 0.2j, theta=1.0)
    out = moved_disk(M, uv, F)
    raw = np.asarray(M(uv))
    b = np.arange(1, 25)
    raw[b] /= np.linalg.norm(raw[b], axis=1, keepdims=True)
    assert np.array_equal(out, raw)
