"""solver.landmarks: reading, validation, matching, positions, weighted landmarks."""

import json

import numpy as np
import pytest

from helpers import DATA, data_id, disk_mesh, landmarks7, mesh_of_landmarks, shared_landmark_paths, shared_mesh
from solver.boundary_loop import boundary_loop
from solver.errors import LandmarkError
from solver.landmarks import (
    FacePoint,
    landmark_from_weights,
    landmark_positions,
    match_landmarks,
    read_landmarks,
    validate_landmarks,
)
from solver.io.read_mesh import read_mesh
from solver.validate import validate_mesh
from tolerances import BARY_SUM, FLOAT, SNAP_REL


def write(tmp_path, obj, name="lm.json"):
    p = tmp_path / name
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return p


def expect_read(p, *words):
    with pytest.raises(LandmarkError) as e:
        read_landmarks(p)
    msg = str(e.value)
    assert str(p) in msg, msg
    for w in words:
        assert w in msg, f"{w!r} not in {msg!r}"
    assert "\n" not in msg
    return msg


def expect_valid(lm, V, F, *words, source="A.json"):
    with pytest.raises(LandmarkError) as e:
        validate_landmarks(lm, V, F, source=source)
    msg = str(e.value)
    assert source in msg
    for w in words:
        assert w in msg, f"{w!r} not in {msg!r}"
    return msg


@pytest.fixture
def disk():
    return disk_mesh(3)  # 37 vertices, 54 faces, boundary = ring 3 (ids 19..36)


def interior_face(F):
    bnd = set(boundary_loop(F).tolist())
    return next(i for i, f in enumerate(F) if not (set(f.tolist()) & bnd))


def face_with_boundary_edge(F):
    loop = boundary_loop(F)
    a, b = int(loop[0]), int(loop[1])
    for i, f in enumerate(F.tolist()):
        if a in f and b in f:
            return i, a, b
    raise AssertionError


# --------------------------------------------------------------------------- shared files


@pytest.mark.parametrize("path", shared_landmark_paths("disk"), ids=data_id)
def test_every_shared_landmark_file_reads_and_validates(path):
    lm = read_landmarks(path)
    m = read_mesh(mesh_of_landmarks(path))
    V, F = validate_mesh(m.V, m.F)
    out = validate_landmarks(lm, V, F, source=str(path))
    assert list(out) == list(lm) and len(out) == 7
    assert all(isinstance(v, int) for v in out.values())
    raw = json.loads(path.read_text())
    assert out == raw


@pytest.mark.parametrize("path", shared_landmark_paths("other"), ids=data_id)
def test_landmark_files_of_the_meshes_that_are_not_disks_name_vertices_of_their_mesh(path):
    lm = read_landmarks(path)
    m = read_mesh(mesh_of_landmarks(path))
    assert len(lm) == 7 and lm == json.loads(path.read_text())
    ids = np.array(list(lm.values()))
    assert np.all((ids >= 0) & (ids < len(m.V))) and len(set(ids.tolist())) == 7
    assert np.all(np.isin(ids, m.F))  # every landmark is a vertex of some face


def test_landmarks7_sets_validate_on_their_meshes(data_dir):
    table = landmarks7()
    checked = 0
    for key, lm in table.items():
        if key == "convention":
            continue
        pattern = key.split()[0]
        for mesh in sorted(data_dir.glob(pattern)):
            m = read_mesh(mesh)
            validate_landmarks(lm, *validate_mesh(m.V, m.F), source=str(mesh))
            checked += 1
    assert checked >= 7  # 4 ICT + 2 SFM + MediaPipe


def test_ibug_common_points_are_interior_on_ict_and_sfm(data_dir):
    pairs = json.loads((data_dir / "ict_sfm_ibug_common.json").read_text())["pairs"]
    for side, rel in (("ict", "ict/ict_neutral_face.obj"), ("sfm", "sfm/sfm_mean.obj")):
        m = shared_mesh(rel)
        out = validate_landmarks({k: v[side] for k, v in pairs.items()}, m.V, m.F, source=rel)
        assert len(out) == 50


def test_id_out_of_range_message_on_ict(data_dir):
    m = shared_mesh("ict/ict_neutral_face.obj")
    msg = expect_valid({"nose_tip": 99999}, m.V, m.F)
    assert "landmark 'nose_tip' is vertex 99999 but the mesh has 9412 vertices" in msg


# --------------------------------------------------------------------------- read_landmarks


def test_read_vertex_and_face_point_forms(tmp_path):
    p = write(tmp_path, {"a": 3, "b": {"face": 7, "bary": [0.2, 0.3, 0.5 + 4e-7]}, "c": 5.0})
    lm = read_landmarks(p)
    assert list(lm) == ["a", "b", "c"]
    assert lm["a"] == 3 and isinstance(lm["a"], int)
    assert lm["c"] == 5 and isinstance(lm["c"], int)
    assert isinstance(lm["b"], FacePoint) and lm["b"].face == 7
    assert abs(sum(lm["b"].bary) - 1) < FLOAT
    assert np.allclose(lm["b"].bary, [0.2, 0.3, 0.5], atol=BARY_SUM)


def test_missing_and_empty_files(tmp_path):
    expect_read(tmp_path / "none.json", "no such file")
    expect_read(write(tmp_path, "  \n"), "empty")


def test_malformed_json_gives_line_and_column(tmp_path):
    p = write(tmp_path, '{"a": 1,\n "b": }\n')
    expect_read(p, "malformed JSON", "line 2, column 7")


def test_not_utf8(tmp_path):
    p = tmp_path / "bin.json"
    p.write_bytes(b"\xff\xfe\x00{")
    expect_read(p)


@pytest.mark.parametrize("obj, word", [([1, 2, 3], "list"), ('"nose"', "str"), ("42", "int")])
def test_top_level_must_be_an_object(tmp_path, obj, word):
    p = write(tmp_path, obj if isinstance(obj, str) else json.dumps(obj))
    expect_read(p, "expected a JSON object", word)


def test_empty_object_is_no_landmarks(tmp_path):
    expect_read(write(tmp_path, {}), "no landmarks")


def test_name_given_twice(tmp_path):
    expect_read(write(tmp_path, '{"a": 1, "a": 2}'), "landmark 'a' is given twice")


@pytest.mark.parametrize(
    "value, words",
    [
        ("12", ["'x'", "str"]),
        ([1, 2], ["'x'", "list"]),
        (None, ["'x'", "NoneType"]),
        (True, ["'x'", "true"]),
        (-3, ["'x'", "vertex -3", "non-negative"]),
        (3.5, ["'x'", "3.5"]),
        ({"face": 1}, ["'x'", "keys ['face']"]),
        ({"face": -1, "bary": [1, 0, 0]}, ["'x'", "face -1"]),
        ({"face": 1.5, "bary": [1, 0, 0]}, ["'x'", "face 1.5"]),
        ({"face": 1, "bary": [0.5, 0.5]}, ["'x'", "3 finite numbers"]),
        ({"face": 1, "bary": ["a", 0, 1]}, ["'x'", "3 numbers"]),
        ({"face": 1, "bary": [1.2, -0.2, 0]}, ["'x'", "negative"]),
        ({"face": 1, "bary": [0.5, 0.5, 0.5]}, ["'x'", "summing to 1.5"]),
    ],
)
def test_bad_values_name_the_landmark_and_file(tmp_path, value, words):
    expect_read(write(tmp_path, {"ok": 1, "x": value}), *words)


# --------------------------------------------------------------------------- validate_landmarks


def test_validate_returns_normalised_landmarks(disk):
    V, F = disk
    f = interior_face(F)
    out = validate_landmarks({"a": 0, "b": FacePoint(f, (0.2, 0.3, 0.5)), "c": FacePoint(f, (0, 1, 0))}, V, F)
    assert out["a"] == 0
    assert isinstance(out["b"], FacePoint) and out["b"].face == f
    assert out["c"] == int(F[f, 1])  # a face point sitting on a corner is that vertex


def test_vertex_out_of_range(disk):
    V, F = disk
    expect_valid({"a": 0, "nose_tip": 37}, V, F, "landmark 'nose_tip' is vertex 37 but the mesh has 37 vertices")


def test_face_out_of_range(disk):
    V, F = disk
    expect_valid({"a": FacePoint(54, (0.3, 0.3, 0.4))}, V, F, "landmark 'a'", "face 54", "54 faces")


def test_no_landmarks(disk):
    V, F = disk
    expect_valid({}, V, F, "no landmarks")


def test_landmark_on_a_boundary_vertex(disk):
    V, F = disk
    b = int(boundary_loop(F)[3])
    expect_valid({"a": 0, "chin": b}, V, F, f"landmark 'chin' is vertex {b}", "boundary")


def test_face_point_on_a_boundary_edge(disk):
    V, F = disk
    f, a, b = face_with_boundary_edge(F)
    bary = [0.5 if v in (a, b) else 0.0 for v in F[f].tolist()]
    expect_valid({"chin": FacePoint(f, tuple(bary))}, V, F, "landmark 'chin'", "boundary edge")


def test_face_point_on_a_boundary_corner(disk):
    V, F = disk
    f, a, _ = face_with_boundary_edge(F)
    bary = [1.0 if v == a else 0.0 for v in F[f].tolist()]
    expect_valid({"chin": FacePoint(f, tuple(bary))}, V, F, "landmark 'chin'", "boundary")


def test_face_point_inside_a_face_touching_the_boundary_is_fine(disk):
    V, F = disk
    f, _, _ = face_with_boundary_edge(F)
    out = validate_landmarks({"p": FacePoint(f, (0.2, 0.3, 0.5))}, V, F)
    assert isinstance(out["p"], FacePoint)


def test_two_landmarks_on_one_vertex(disk):
    V, F = disk
    expect_valid({"a": 5, "b": 2, "c": 5}, V, F, "landmarks 'a' and 'c' are both on vertex 5")


def test_face_point_on_the_same_vertex_as_a_vertex_landmark(disk):
    V, F = disk
    f = interior_face(F)
    expect_valid({"a": int(F[f, 2]), "b": FacePoint(f, (0, 0, 1))}, V, F, "'a' and 'b'", f"vertex {int(F[f, 2])}")


def test_same_edge_point_from_the_two_faces_of_the_edge(disk):
    V, F = disk
    f = interior_face(F)
    a, b = int(F[f, 0]), int(F[f, 1])
    g = next(i for i, h in enumerate(F.tolist()) if i != f and a in h and b in h)
    bf = [0.25 if v == a else 0.75 if v == b else 0.0 for v in F[f].tolist()]
    bg = [0.25 if v == a else 0.75 if v == b else 0.0 for v in F[g].tolist()]
    expect_valid({"p": FacePoint(f, tuple(bf)), "q": FacePoint(g, tuple(bg))}, V, F, "'p' and 'q'", "same point")
    # a different point on that edge is fine
    bg2 = [0.5 if v in (a, b) else 0.0 for v in F[g].tolist()]
    validate_landmarks({"p": FacePoint(f, tuple(bf)), "q": FacePoint(g, tuple(bg2))}, V, F)


def test_validate_rechecks_types(disk):
    V, F = disk
    expect_valid({"a": -1}, V, F, "'a'", "non-negative")
    expect_valid({"a": "7"}, V, F, "'a'")


# --------------------------------------------------------------------------- match_landmarks


def test_match_by_name_in_source_order():
    src = {"b": 1, "a": 2, "c": 3}
    tgt = {"c": 9, "b": 8, "a": 7}
    assert match_landmarks(src, tgt) == ["b", "a", "c"]


def test_name_on_one_side_only():
    with pytest.raises(LandmarkError) as e:
        match_landmarks({"a": 1, "chin": 2}, {"a": 1})
    assert "landmark 'chin' is in the source landmarks only" in str(e.value)


def test_names_on_both_sides_only_are_all_listed():
    with pytest.raises(LandmarkError) as e:
        match_landmarks({"a": 1, "x": 2, "y": 3}, {"a": 1, "z": 4}, "source (A.json)", "target (B.json)")
    msg = str(e.value)
    assert "landmarks 'x', 'y' are in the source (A.json) landmarks only" in msg
    assert "landmark 'z' is in the target (B.json) landmarks only" in msg


def test_match_empty_side():
    with pytest.raises(LandmarkError, match="no landmarks"):
        match_landmarks({}, {"a": 1})


# --------------------------------------------------------------------------- positions


def test_positions_of_vertices_and_face_points(disk):
    V, F = disk
    f = interior_face(F)
    P = landmark_positions([4, FacePoint(f, (0.2, 0.3, 0.5))], V, F)
    assert P.shape == (2, 3)
    assert np.array_equal(P[0], V[4])
    assert np.allclose(P[1], 0.2 * V[F[f, 0]] + 0.3 * V[F[f, 1]] + 0.5 * V[F[f, 2]], atol=FLOAT)
    # works on a planar map too, and on a dict (values in order)
    P2 = landmark_positions({"x": 4, "y": FacePoint(f, (0.2, 0.3, 0.5))}, V[:, :2], F)
    assert P2.shape == (2, 2) and np.allclose(P2, P[:, :2])


# --------------------------------------------------------------------------- landmark_from_weights


def test_weights_on_one_vertex_give_that_vertex(disk):
    V, F = disk
    assert landmark_from_weights(V, F, [9], [2.0]) == 9
    assert landmark_from_weights(V, F, [9, 4], [1.0, 0.0]) == 9


def test_two_adjacent_vertices_give_the_edge_midpoint(disk):
    V, F = disk
    a, b = int(F[0, 0]), int(F[0, 1])
    lm = landmark_from_weights(V, F, [a, b], [1.0, 1.0])
    assert isinstance(lm, FacePoint)
    P = landmark_positions([lm], V, F)[0]
    assert np.allclose(P, (V[a] + V[b]) / 2, atol=1e-12)
    corners = F[lm.face].tolist()
    assert a in corners and b in corners


def test_planar_average_lies_on_the_surface_exactly():
    V, F = disk_mesh(4, jitter=0.2, seed=2)
    ids, w = [0, 3, 9], [0.5, 0.3, 0.2]
    lm = landmark_from_weights(V, F, ids, w)
    p = (np.array(w)[:, None] * V[ids]).sum(0)
    assert np.allclose(landmark_positions([lm], V, F)[0], p, atol=1e-12)


def test_curved_average_is_snapped_to_the_closest_surface_point():
    V, F = disk_mesh(4, z=lambda x, y: 0.8 * (x * x + y * y))
    ring = np.arange(1, 7)  # the centre's neighbours: their average is above the surface
    lm = landmark_from_weights(V, F, ring, np.ones(6))
    p = V[ring].mean(0)
    q = landmark_positions([lm], V, F)[0]
    assert np.linalg.norm(q - p) > 1e-3  # p was off the surface
    # brute force over the faces touching those vertices
    faces = np.flatnonzero(np.isin(F, ring).any(axis=1))
    g = np.linspace(0, 1, 41)
    uu, vv = np.meshgrid(g, g)
    keep = uu + vv <= 1
    uu, vv = uu[keep], vv[keep]
    S = (1 - uu - vv)[None, :, None] * V[F[faces, 0]][:, None] + uu[None, :, None] * V[F[faces, 1]][:, None] + vv[None, :, None] * V[F[faces, 2]][:, None]
    assert np.linalg.norm(q - p) <= np.linalg.norm(S - p, axis=2).min() + 1e-12


def test_average_of_a_faces_corners_is_that_faces_centroid():
    V, F = disk_mesh(3, z=lambda x, y: 0.5 * x * x + 0.2 * y)
    f = interior_face(F)
    lm = landmark_from_weights(V, F, list(F[f]), [1, 1, 1])
    assert isinstance(lm, FacePoint) and lm.face == f
    assert np.allclose(lm.bary, [1 / 3, 1 / 3, 1 / 3], atol=1e-12)
    q = landmark_positions([lm], V, F)[0]
    snap = SNAP_REL * np.linalg.norm(V.max(0) - V.min(0))
    assert np.min(np.linalg.norm(V[F[lm.face]] - q, axis=1)) > snap


@pytest.mark.parametrize(
    "ids, w, word",
    [([], [], "non-empty"), ([1, 2], [1.0], "shape"), ([99], [1.0], "out of range"), ([1, 2], [1, -1], "non-negative"), ([1, 2], [0, 0], "all zero"), ([1.5], [1], "integers")],
)
def test_weights_errors(disk, ids, w, word):
    V, F = disk
    with pytest.raises(LandmarkError, match=word):
        landmark_from_weights(V, F, np.array(ids), np.array(w, float))


def test_landmark_lists_are_checked_as_named_sets_are(disk):
    from solver.landmarks import validate_landmark_list

    V, F = disk
    loop = boundary_loop(F)
    f, a, b = face_with_boundary_edge(F)
    good = [0, FacePoint(7, (0.2, 0.3, 0.5)), (9, (0.0, 1.0, 0.0))]
    out = validate_landmark_list(good, V, F)
    assert out == validate_landmark_list(good, V, F, loop=loop)
    assert out[:2] == [0, FacePoint(7, (0.2, 0.3, 0.5))] and out[2] == int(F[9, 1])  # a corner is its vertex
    on_edge = [FacePoint(f, tuple(0.5 * (F[f] == a) + 0.5 * (F[f] == b)))]
    for kw in ({}, {"loop": loop}):
        with pytest.raises(LandmarkError, match=r"landmark 0 .* is on boundary edge"):
            validate_landmark_list(on_edge, V, F, **kw)
        with pytest.raises(LandmarkError, match=r"landmark 1 is vertex \d+, which is on the mesh boundary"):
            validate_landmark_list([0, int(loop[2])], V, F, **kw)
        with pytest.raises(LandmarkError, match="landmarks 0 and 2 are both on vertex 0"):
            validate_landmark_list([0, 1, 0], V, F, **kw)
