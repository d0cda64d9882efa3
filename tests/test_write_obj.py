"""OBJ writing: what read_mesh reads back is what was written, UV seams included."""

import numpy as np

from disk_meshes import planar_disk
from solver.io.read_mesh import read_mesh
from solver.io.write_obj import write_obj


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


def test_equal_corner_uvs_share_a_vt_line_and_seams_keep_theirs(tmp_path):
    uv, F = planar_disk(300, seed=2)
    V = np.c_[uv, 0.1 * uv[:, 0] ** 2]
    corner_uv = uv[F].copy()  # one UV per vertex: no seam
    corner_uv[7] += 0.5       # face 7 cut out along a seam: its corners get their own UVs
    path = tmp_path / "m.obj"
    write_obj(path, V, F, corner_uv)
    lines = path.read_text().splitlines()
    assert sum(ln.startswith("vt ") for ln in lines) == len(V) + 3
    m = read_mesh(path)
    assert np.allclose(m.uv, corner_uv, atol=1e-9)
    assert np.array_equal(m.F, F)
