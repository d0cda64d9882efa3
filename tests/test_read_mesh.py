"""solver.io.read_mesh.read_mesh: the file's vertex order and count, per-corner UVs, polygons,
PLY, and clear errors naming the path."""

import struct

import numpy as np
import pytest

from helpers import data_id, disk_mesh, shared_mesh_paths, write_obj
from solver.errors import MeshError
from solver.io.read_mesh import Mesh, read_mesh


def raw_obj(path):
    """Independent reading of a simple OBJ: v lines, vt lines, face corner (v, vt) lists."""
    V, T, faces = [], [], []
    for line in open(path):
        s = line.split()
        if not s:
            continue
        if s[0] == "v":
            V.append([float(x) for x in s[1:4]])
        elif s[0] == "vt":
            T.append([float(x) for x in s[1:3]])
        elif s[0] == "f":
            faces.append([tuple(int(x) - 1 if x else -1 for x in (c.split("/") + [""])[:2]) for c in s[1:]])
    return np.array(V), np.array(T), faces


@pytest.mark.parametrize("path", [p for p in shared_mesh_paths() if p.suffix == ".obj"], ids=data_id)
def test_shared_obj_keeps_the_files_vertices_faces_and_uvs(path):
    V, T, faces = raw_obj(path)
    m = read_mesh(path)
    assert isinstance(m, Mesh)
    assert m.V.dtype == np.float64 and m.F.dtype == np.int64 and m.face_polygon.dtype == np.int64
    # exact count and exact coordinates, in the file's order
    assert m.V.shape == V.shape
    assert np.array_equal(m.V, V)
    # faces as in the file, polygons (the heads' quads) split into fans (c0, c_k, c_k+1)
    fans = [[f[0], f[k], f[k + 1]] for f in faces for k in range(1, len(f) - 1)]
    polygon = [i for i, f in enumerate(faces) for _ in range(len(f) - 2)]
    Fr = np.array([[c[0] for c in t] for t in fans])
    assert np.array_equal(m.F, Fr)
    assert np.array_equal(m.face_polygon, np.array(polygon))
    if len(T) and all(c[1] >= 0 for f in faces for c in f):
        Tr = np.array([[c[1] for c in t] for t in fans])
        assert m.uv is not None and m.uv.shape == (len(Fr), 3, 2)
        assert np.array_equal(m.uv, T[Tr])
    else:
        assert m.uv is None


def test_textured_scan_has_uv_seams_but_vertices_are_not_split(data_dir):
    path = data_dir / "scans" / "lps_face_R2.5.obj"
    V, T, faces = raw_obj(path)
    m = read_mesh(path)
    assert len(m.V) == 4492 == len(V)
    assert m.uv is not None
    # a seam: some vertex has corners with different UVs (the file has 4745 vt for 4492 v)
    corners_v = m.F.ravel()
    corners_uv = m.uv.reshape(-1, 2)
    order = np.argsort(corners_v, kind="stable")
    cv, cu = corners_v[order], corners_uv[order]
    same_v = cv[1:] == cv[:-1]
    differ = np.any(cu[1:] != cu[:-1], axis=1)
    assert np.sum(same_v & differ) > 0
    # the trimesh public loader (default options) re-indexes vertices at those seams
    import trimesh

    t = trimesh.load(path, process=False)
    assert len(t.vertices) != 4492 or not np.array_equal(np.asarray(t.vertices), V)
    # ... while its maintain_order path agrees with ours on positions and faces (it has
    # one UV per vertex there, so it cannot keep both sides of a seam)
    t = trimesh.load(path, process=False, maintain_order=True)
    assert np.array_equal(np.asarray(t.vertices), m.V) and np.array_equal(np.asarray(t.faces), m.F)


def test_shared_mesh_as_binary_ply_reads_back_identically(data_dir, tmp_path):
    import trimesh

    m = read_mesh(data_dir / "ict" / "ict_neutral_face.obj")
    t = trimesh.Trimesh(m.V, m.F, process=False)
    p = tmp_path / "ict.ply"
    p.write_bytes(trimesh.exchange.ply.export_ply(t, encoding="binary"))
    r = read_mesh(p)
    # trimesh's exporter writes float32 coordinates
    assert np.array_equal(r.V, m.V.astype(np.float32).astype(np.float64))
    assert np.array_equal(r.F, m.F) and r.uv is None


def test_polygons_are_fan_triangulated_with_source_index_and_uvs(tmp_path):
    p = tmp_path / "poly.obj"
    p.write_text(
        "# square, pentagon and a triangle; vertex 7 unreferenced\n"
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\nv 1.5 2 0\nv 9 9 9\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0.5\nvt 0.2 0.8\nvt 0.9 0.1\n"
        "usemtl a\n"
        "f 1/1 2/2 3/3 4/4\n"
        "usemtl b\n"
        "f 2/2 5/5 6/6 7/7 3/3\n"
        "f 3/3 7/7 4/6\n"
    )
    m = read_mesh(p)
    assert m.V.shape == (8, 3)  # the unreferenced vertex is kept
    assert np.array_equal(m.V[7], [9, 9, 9])
    assert np.array_equal(m.F, [[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 6], [1, 6, 2], [2, 6, 3]])
    assert np.array_equal(m.face_polygon, [0, 0, 1, 1, 1, 2])
    vt = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.2, 0.8], [0.9, 0.1]])
    assert np.array_equal(m.uv[1], vt[[0, 2, 3]])
    assert np.array_equal(m.uv[4], vt[[1, 6, 2]])
    assert np.array_equal(m.uv[5], vt[[2, 6, 5]])  # per-corner: vertex 3 has uv 6 here


def test_quads_only_and_normals(tmp_path):
    p = tmp_path / "quads.obj"
    p.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\nvn 0 0 1\n"
        "f 1//1 2//1 3//1 4//1\nf 2//1 5//1 6//1 3//1\n"
    )
    m = read_mesh(p)
    assert np.array_equal(m.F, [[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]])
    assert np.array_equal(m.face_polygon, [0, 0, 1, 1])
    assert m.uv is None


def test_mixed_corner_formats(tmp_path):
    p = tmp_path / "mixed.obj"
    p.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nvt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\n"
        "f 1/1 2/2 3/3\nf 1 3 4\nf 2/2/1 5/1/1 3/3/1\nf 2//1 5//1 3//1\nf 4/3 3/2 5/1\n"
    )
    m = read_mesh(p)
    assert np.array_equal(m.F, [[0, 1, 2], [0, 2, 3], [1, 4, 2], [1, 4, 2], [3, 2, 4]])
    assert m.uv is None  # not every corner has a vt


def test_negative_obj_indices_count_from_the_end(tmp_path):
    p = tmp_path / "rel.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf -4 -3 -2\nf 2 4 3\n")
    m = read_mesh(p)
    assert np.array_equal(m.F, [[0, 1, 2], [1, 3, 2]])


def test_generated_seam_mesh_round_trip(tmp_path):
    # a disk whose UV map has a seam: each face gets its own three vt (fully split UVs)
    V, F = disk_mesh(3, z=lambda x, y: 0.1 * x * y, jitter=0.2)
    rng = np.random.default_rng(0)
    uv = rng.random((3 * len(F), 2))
    Fuv = np.arange(3 * len(F)).reshape(-1, 3)
    p = write_obj(tmp_path / "seams.obj", V, F, uv, Fuv)
    m = read_mesh(p)
    assert np.array_equal(m.V, V) and np.array_equal(m.F, F)
    assert np.array_equal(m.uv, uv[Fuv])


def ply_ascii(V, polys, vertex_uv=None, face_uv=None):
    head = ["ply", "format ascii 1.0", f"element vertex {len(V)}"]
    head += ["property float64 x", "property float64 y", "property float64 z"]
    if vertex_uv is not None:
        head += ["property float64 s", "property float64 t"]
    head += [f"element face {len(polys)}", "property list uchar int vertex_indices"]
    if face_uv is not None:
        head += ["property list uchar float texcoord"]
    head += ["end_header"]
    rows = []
    for i, v in enumerate(V):
        r = [repr(float(x)) for x in v]
        if vertex_uv is not None:
            r += [repr(float(x)) for x in vertex_uv[i]]
        rows.append(" ".join(r))
    for k, p in enumerate(polys):
        r = [str(len(p))] + [str(i) for i in p]
        if face_uv is not None:
            r += [str(2 * len(p))] + [repr(float(x)) for x in np.ravel(face_uv[k])]
        rows.append(" ".join(r))
    return ("\n".join(head + rows) + "\n").encode()


def test_ply_ascii_mixed_polygons_with_vertex_uv(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0.5, 0]], float)
    st = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]])
    p = tmp_path / "m.ply"
    p.write_bytes(ply_ascii(V, [[0, 1, 2, 3], [1, 4, 2]], vertex_uv=st))
    m = read_mesh(p)
    assert np.array_equal(m.V, V)
    assert np.array_equal(m.F, [[0, 1, 2], [0, 2, 3], [1, 4, 2]])
    assert np.array_equal(m.face_polygon, [0, 0, 1])
    assert np.array_equal(m.uv, st[m.F])


def test_ply_ascii_per_face_texcoord(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    tc = [np.array([[0, 0], [0.5, 0], [0.5, 0.5]]), np.array([[0.6, 0.1], [0.9, 0.9], [0.1, 0.9]])]
    p = tmp_path / "t.ply"
    p.write_bytes(ply_ascii(V, [[0, 1, 2], [0, 2, 3]], face_uv=tc))
    m = read_mesh(p)
    assert np.allclose(m.uv, np.stack(tc), atol=1e-7)  # stored as float32


def test_ply_binary_keeps_order(tmp_path):
    V, F = disk_mesh(3, jitter=0.2)
    head = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(V)}\n"
        "property double x\nproperty double y\nproperty double z\n"
        f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()
    body = V.astype("<f8").tobytes() + b"".join(struct.pack("<B3i", 3, *map(int, f)) for f in F)
    p = tmp_path / "b.ply"
    p.write_bytes(head + body)
    m = read_mesh(p)
    assert np.array_equal(m.V, V) and np.array_equal(m.F, F) and m.uv is None


def test_ply_binary_mixed_polygons(tmp_path):
    pytest.importorskip("meshio")
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0.5, 0]], float)
    head = (
        "ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty double x\n"
        "property double y\nproperty double z\nelement face 3\n"
        "property list uchar int vertex_indices\nend_header\n"
    ).encode()
    body = V.astype("<f8").tobytes() + struct.pack("<B4i", 4, 0, 1, 2, 3)
    body += struct.pack("<B3i", 3, 1, 4, 2) + struct.pack("<B3i", 3, 2, 4, 3)
    p = tmp_path / "mixed.ply"
    p.write_bytes(head + body)
    m = read_mesh(p)
    assert np.array_equal(m.V, V)
    assert np.array_equal(m.F, [[0, 1, 2], [0, 2, 3], [1, 4, 2], [2, 4, 3]])
    assert np.array_equal(m.face_polygon, [0, 0, 1, 2])


# --------------------------------------------------------------------------- errors


def expect(path, *words):
    with pytest.raises(MeshError) as e:
        read_mesh(path)
    msg = str(e.value)
    assert str(path) in msg
    for w in words:
        assert w in msg, f"{w!r} not in {msg!r}"
    assert "\n" not in msg


def test_missing_file(tmp_path):
    expect(tmp_path / "nope.obj", "no such file")


@pytest.mark.parametrize("text", ["", "   \n\n"])
def test_empty_file(tmp_path, text):
    p = tmp_path / "e.obj"
    p.write_text(text)
    expect(p, "empty")


def test_directory_is_not_a_file(tmp_path):
    d = tmp_path / "d.obj"
    d.mkdir()
    expect(d, "not a file")


def test_unsupported_format(tmp_path):
    p = tmp_path / "m.stl"
    p.write_text("solid x\nendsolid x\n")
    expect(p, "unsupported", ".stl")


def test_garbage_obj(tmp_path):
    p = tmp_path / "g.obj"
    p.write_bytes(bytes(range(256)) * 10)
    expect(p)


def test_garbage_ply(tmp_path):
    p = tmp_path / "g.ply"
    p.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\nnot numbers\n")
    expect(p)


def test_obj_without_faces(tmp_path):
    p = tmp_path / "pts.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    expect(p, "no faces")


def test_obj_without_vertices(tmp_path):
    p = tmp_path / "nov.obj"
    p.write_text("# nothing\no thing\n")
    expect(p, "no vertices")


def test_obj_face_index_beyond_the_file(tmp_path):
    p = tmp_path / "oob.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 3 9\n")
    expect(p, "line 5", "vertex 9", "out of range", "3 'v' lines")


def test_obj_index_zero(tmp_path):
    p = tmp_path / "zero.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")
    expect(p, "index 0")


def test_obj_texture_index_beyond_the_file(tmp_path):
    p = tmp_path / "vt.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nf 1/1 2/2 3/7\n")
    expect(p, "texture coordinate 7", "2 'vt'")


def test_obj_face_with_two_vertices(tmp_path):
    p = tmp_path / "two.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2\n")
    expect(p, "line 5", "three vertices", "has 2")


def test_obj_unparseable_face_line(tmp_path):
    p = tmp_path / "bad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n")
    expect(p)


def test_import_solver_does_not_load_trimesh():
    # the Blender extension ships without trimesh: only read_mesh needs it, lazily
    import subprocess
    import sys

    from helpers import REPO

    code = "import sys, solver; print('trimesh' in sys.modules, 'meshio' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
