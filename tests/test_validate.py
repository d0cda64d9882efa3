"""solver.validate.validate_mesh: one bad mesh of each kind, every shared mesh passes, speed."""


import numpy as np
import pytest

from helpers import data_id, disk_mesh, shared_mesh_paths
from solver.errors import MeshError
from solver.validate import validate_mesh


def compact(V, F):
    """Drop unreferenced vertices (renumbering F)."""
    used = np.unique(F)
    new = np.full(len(V), -1)
    new[used] = np.arange(len(used))
    return V[used], new[F]


def two_disks(gap=3.0, rings=2):
    V1, F1 = disk_mesh(rings)
    V2, F2 = disk_mesh(rings)
    V2 = V2 + [gap, 0, 0]
    return np.vstack([V1, V2]), np.vstack([F1, F2 + len(V1)])


def torus(nu=8, nv=6, R=2.0, r=0.7):
    """Closed torus grid (chi = 0), consistently oriented."""
    u, v = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = 2 * np.pi * u / nu, 2 * np.pi * v / nv
    V = np.column_stack(
        [((R + r * np.cos(b)) * np.cos(a)).ravel(), ((R + r * np.cos(b)) * np.sin(a)).ravel(), (r * np.sin(b)).ravel()]
    )
    idx = lambda i, j: (i % nu) * nv + (j % nv)  # noqa: E731
    F = []
    for i in range(nu):
        for j in range(nv):
            F += [[idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)], [idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]]
    return V, np.array(F)


def octahedron():
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return V, F


def interior_edge(F):
    """An edge (a, b) used as a->b by some face of a disk, both ends interior-adjacent."""
    from solver.boundary_loop import boundary_loop

    bnd = set(boundary_loop(F).tolist())
    for f in F:
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            if a not in bnd and b not in bnd:
                return int(a), int(b)
    raise AssertionError("no interior edge")


def expect(V, F, *words):
    with pytest.raises(MeshError) as e:
        validate_mesh(V, F)
    msg = str(e.value)
    for w in words:
        assert w in msg, f"{w!r} not in {msg!r}"
    assert "\n" not in msg
    return msg


# --------------------------------------------------------------------------- good input


def test_valid_disk_is_returned_coerced():
    V, F = disk_mesh(3)
    V2, F2 = validate_mesh(V.astype(np.float32), F.astype(np.int32))
    assert V2.dtype == np.float64 and V2.shape == V.shape
    assert F2.dtype == np.int64 and np.array_equal(F2, F)
    assert np.allclose(V2, V, atol=1e-6)


def test_planar_input_is_padded_with_zero_z():
    V, F = disk_mesh(3)
    V2, F2 = validate_mesh(V[:, :2], F)
    assert V2.shape == (len(V), 3)
    assert np.array_equal(V2[:, :2], V[:, :2]) and np.all(V2[:, 2] == 0)


def test_integer_valued_float_faces_are_accepted():
    V, F = disk_mesh(2)
    _, F2 = validate_mesh(V, F.astype(float))
    assert F2.dtype == np.int64 and np.array_equal(F2, F)


def test_vertex_touching_a_single_triangle_is_valid():
    # an "ear": a new boundary vertex joined to one boundary edge only
    V, F = disk_mesh(3)
    from solver.boundary_loop import boundary_loop

    loop = boundary_loop(F)
    a, b = int(loop[0]), int(loop[1])  # mesh on the left of a->b, so the ear is b->a->p
    p = (V[a] + V[b]) / 2 * 1.3
    V2 = np.vstack([V, p])
    F2 = np.vstack([F, [b, a, len(V)]])
    V3, F3 = validate_mesh(V2, F2)
    assert np.sum(np.bincount(F3.ravel()) == 1) >= 1


def test_bent_disk_is_valid():
    V, F = disk_mesh(5, z=lambda x, y: 0.3 * (x * x - y * y), jitter=0.2, seed=3)
    validate_mesh(V, F)


# --------------------------------------------------------------------------- shapes and values


@pytest.mark.parametrize(
    "V, F, words",
    [
        (np.zeros((5, 4)), np.array([[0, 1, 2]]), ["V must be (n,3)", "(5, 4)"]),
        (np.zeros(9), np.array([[0, 1, 2]]), ["V must be (n,3)", "(9,)"]),
        (np.zeros((5, 3)), np.array([[0, 1, 2, 3]]), ["F must be (m,3)", "(1, 4)"]),
        (np.zeros((5, 3)), np.array([0, 1, 2]), ["F must be (m,3)", "(3,)"]),
        (np.zeros((5, 3)), np.array([[0, 1.5, 2]]), ["F must be (m,3) int", "face 0"]),
        (np.zeros((5, 3)), np.array([["a", "b", "c"]]), ["F must be (m,3) int", "dtype"]),
        (np.array([["x", "y", "z"]] * 4), np.array([[0, 1, 2]]), ["V must be (n,3) float", "dtype"]),
        (np.zeros((5, 3)), np.zeros((0, 3), int), ["no faces"]),
        (np.zeros((2, 3)), np.array([[0, 1, 1]]), ["at least 3 vertices"]),
    ],
)
def test_bad_shapes_and_types(V, F, words):
    expect(V, F, *words)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_coordinate_names_the_vertex(bad):
    V, F = disk_mesh(3)
    V[7, 1] = bad
    expect(V, F, "vertex 7", "non-finite")


@pytest.mark.parametrize("value", [-1, 37, 1000])
def test_face_index_out_of_range(value):
    V, F = disk_mesh(3)  # 37 vertices
    F[5, 2] = value
    expect(V, F, "face 5", f"vertex index {value}", "out of range", "37 vertices")


def test_face_with_a_repeated_vertex():
    V, F = disk_mesh(3)
    F[4, 2] = F[4, 0]
    expect(V, F, "face 4", "uses a vertex twice")


@pytest.mark.parametrize("flip", [False, True])
def test_repeated_face(flip):
    V, F = disk_mesh(3)
    extra = F[10][::-1] if flip else F[10][[1, 2, 0]]
    F2 = np.vstack([F, extra])
    expect(V, F2, "faces 10 and 54", "same triangle")


def test_zero_area_face_collinear():
    V, F = disk_mesh(3)
    f = F[0]
    # put the first corner of face 0 on the segment between the other two
    V[f[0]] = 0.3 * V[f[1]] + 0.7 * V[f[2]]
    msg = expect(V, F, "zero area")
    assert "face 0" in msg or "face" in msg


def test_zero_area_face_coincident_vertices():
    V, F = disk_mesh(3)
    f = F[20]
    V[f[1]] = V[f[0]]
    expect(V, F, "zero area", "face")


def test_tiny_but_valid_face_is_not_zero_area():
    # a 1e-5 sliver relative to the bbox is a real (if thin) triangle
    V, F = disk_mesh(3)
    f = F[0]
    V[f[0]] = 0.5 * (V[f[1]] + V[f[2]]) + 1e-5 * np.array([0, 0, 1.0])
    validate_mesh(V, F)


def test_unreferenced_vertex():
    V, F = disk_mesh(3)
    V2 = np.vstack([V[:10], [[5.0, 5.0, 0.0]], V[10:]])
    F2 = np.where(F >= 10, F + 1, F)
    expect(V2, F2, "1 unreferenced", "vertex 10")


# --------------------------------------------------------------------------- topology


def test_non_manifold_edge():
    V, F = disk_mesh(3)
    a, b = interior_edge(F)
    V2 = np.vstack([V, [[0.1, 0.1, 1.0]]])
    F2 = np.vstack([F, [b, a, len(V)]])
    lo, hi = sorted((a, b))
    expect(V2, F2, f"edge ({lo}, {hi})", "3 faces", "non-manifold edge")


def test_inconsistent_orientation():
    V, F = disk_mesh(3)
    F[12] = F[12][::-1]
    expect(V, F, "inconsistent orientation", "same direction")


def test_non_manifold_vertex_two_disks_touching_at_a_boundary_vertex():
    V1, F1 = disk_mesh(2)  # vertex 7 at (1, 0), vertex 13 at (-1, 0)
    V2, F2 = disk_mesh(2)
    V2 = V2 + [2.0, 0, 0]  # its vertex 13 now sits on vertex 7 of the first disk
    assert np.allclose(V2[13], V1[7])
    ids = np.arange(len(V2)) + len(V1)
    ids[13] = 7
    V, F = compact(np.vstack([V1, V2]), np.vstack([F1, ids[F2]]))
    expect(V, F, "vertex 7", "non-manifold", "2 separate fans")


def test_non_manifold_vertex_two_cones_touching_at_an_interior_vertex():
    # a closed octahedron glued to the disk's centre vertex only: vertex 0 has two closed fans
    V, F = disk_mesh(3)
    Vo, Fo = octahedron()
    Vo = Vo * 0.2 + [0, 0, 0.2 + 1e-3]
    ids = np.arange(len(Vo)) + len(V)
    ids[5] = 0  # octahedron's bottom apex (0,0,-1) -> disk centre
    Vo[5] = V[0]
    V2 = np.vstack([V, Vo])
    F2 = np.vstack([F, ids[Fo]])
    V2, F2 = compact(V2, F2)
    expect(V2, F2, "vertex 0", "non-manifold", "2 separate fans")


def test_non_manifold_vertex_pinch_inside_one_piece():
    # identify the centre with a ring-3 vertex (no common neighbour): one face-connected
    # piece, one boundary loop, but vertex 0 now has two closed fans
    V, F = disk_mesh(5)
    v = 1 + 3 * 3 * 2  # first vertex of ring 3
    F = np.where(F == v, 0, F)
    V2, F2 = compact(V, F)
    expect(V2, F2, "vertex 0", "non-manifold", "2 separate fans")


@pytest.mark.parametrize("pieces", [2, 3])
def test_several_connected_pieces(pieces):
    V, F = disk_mesh(3)
    Vs, Fs = [V], [F]
    for k in range(1, pieces):
        Vk, Fk = disk_mesh(k)
        Vs.append(Vk + [5.0 * k, 0, 0])
        Fs.append(Fk + sum(len(x) for x in Vs[:-1]))
    msg = expect(np.vstack(Vs), np.vstack(Fs), f"mesh has {pieces} connected pieces")
    assert "54" in msg  # size of the largest piece (faces)


def test_closed_mesh():
    V, F = octahedron()
    expect(V, F, "closed")


def test_several_boundary_loops():
    V, F = disk_mesh(3)
    keep = ~(F == 0).any(axis=1)  # remove the centre's 6 faces: an annulus
    V2, F2 = compact(V, F[keep])
    expect(V2, F2, "2 boundary loops", "(sizes 18, 6)", "fill the holes")


def test_three_boundary_loops_sizes_longest_first():
    V, F = disk_mesh(6)
    # punch two one-vertex holes: remove the faces around vertices 0 and 40 (ring 4)
    keep = ~((F == 0) | (F == 40)).any(axis=1)
    V2, F2 = compact(V, F[keep])
    expect(V2, F2, "3 boundary loops", "(sizes 36, 6, 6)")


def test_euler_characteristic_of_a_punctured_torus():
    V, F = torus()
    F2 = F[1:]  # one boundary loop of 3 edges, one piece, but a handle: chi = -1
    expect(V, F2, "Euler characteristic -1", "1 handle")


def test_checks_run_in_order_repeated_vertex_before_zero_area():
    V, F = disk_mesh(2)
    F[0, 1] = F[0, 0]
    msg = expect(V, F, "uses a vertex twice")
    assert "zero area" not in msg


# --------------------------------------------------------------------------- real meshes, speed


@pytest.mark.parametrize("path", shared_mesh_paths("disk"), ids=data_id)
def test_every_shared_disk_mesh_is_a_valid_disk(path):
    from solver.io.read_mesh import read_mesh

    m = read_mesh(path)
    V, F = validate_mesh(m.V, m.F)
    assert V.shape == m.V.shape and F.shape == m.F.shape


@pytest.mark.parametrize("path", shared_mesh_paths("other"), ids=data_id)
def test_shared_meshes_of_several_pieces_are_refused_as_disks_naming_the_pieces(path):
    from solver.io.read_mesh import read_mesh

    m = read_mesh(path)
    with pytest.raises(MeshError, match=r"mesh has \d+ connected pieces \(sizes \d+"):
        validate_mesh(m.V, m.F)


def test_conte69_single_triangle_vertices_are_accepted(data_dir):
    from solver.io.read_mesh import read_mesh

    m = read_mesh(data_dir / "other" / "conte69_32k_lh_cortex.obj")
    assert np.sum(np.bincount(m.F.ravel()) == 1) == 10
    validate_mesh(m.V, m.F)


@pytest.mark.parametrize("uv,F,match", [
    (np.zeros((4, 3)), [[0, 1, 2]], r"uv must be \(n,2\) float, got shape \(4, 3\)"),
    (np.zeros((4, 2)), [[0, 1, 2, 3]], r"F must be \(m,3\) int, got shape \(1, 4\)"),
    (np.zeros((4, 2)), [[0, 1, 2], [1, 2, 4]], r"face 1 \(1, 2, 4\) has vertex index 4 out of range"),
    (np.array([[0, 0], [1, 0], [0, np.inf]]), [[0, 1, 2]], r"vertex 2 has a non-finite coordinate"),
])
def test_planar_mesh_coercion_names_the_problem(uv, F, match):
    from solver.validate import coerce_mesh

    with pytest.raises(MeshError, match=match):
        coerce_mesh(uv, F, planar=True)
