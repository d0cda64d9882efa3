"""Boundary loops: order, orientation, and the errors for closed and multiply-bounded meshes."""

import numpy as np
import pytest

from disk_meshes import planar_disk
from solver.boundary_loop import boundary_loop, boundary_loops
from solver.errors import MeshError


def test_loop_runs_counter_clockwise_on_a_positive_disk():
    uv, F = planar_disk(1000)
    loop = boundary_loop(F)
    assert np.allclose(np.linalg.norm(uv[loop], axis=1), 1)
    th = np.unwrap(np.angle(uv[loop, 0] + 1j * uv[loop, 1]))
    assert np.all(np.diff(th) > 0)
    assert th[-1] - th[0] == pytest.approx(2 * np.pi, abs=0.2)


def test_annulus_has_two_loops_and_is_rejected():
    uv, F = planar_disk(1000)
    inner = np.linalg.norm(uv[F].mean(axis=1), axis=1) < 0.3
    F2 = F[~inner]
    loops = boundary_loops(F2)
    assert len(loops) == 2
    with pytest.raises(MeshError, match=r"2 boundary loops \(sizes \d+, \d+\)"):
        boundary_loop(F2)


def test_closed_mesh_is_rejected():
    F = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])
    with pytest.raises(MeshError, match="closed"):
        boundary_loop(F)
