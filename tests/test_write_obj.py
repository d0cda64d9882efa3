"""OBJ writing: what read_mesh reads back is what was written, UV seams included."""

import numpy as np

from disk_meshes import planar_disk
from solver.read_mesh import read_mesh
from solver.write_obj import write_obj


def test_round_trip_keeps_vertices_faces_and_corner_uvs(tmp_path):
    uv, F = planar_disk(300, seed=2)
    V = np.c_[uv, 0.1 * uv[:, 0] ** 2]
    corner_uv = np.random.default_rng(0).uniform(size=(len(F), 3, 2))  # every corner its own
    path = tmp_path / "m.obj"
    write_obj(path, V, F, corner_uv)
    m = read_mesh(path)
    assert np.allclose(m.V, V, rtol=1e-9, atol=1e-12)
    assert np.array_equal(m.F, F)
    assert np.allclose(m.uv, corner_uv, atol=1e-9)
    write_obj(path, V, F)
    assert read_mesh(path).uv is None
    assert [p.name for p in tmp_path.iterdir()] == ["m.obj"]
