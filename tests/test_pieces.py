"""solver.pieces: meshes as they come made into the disk the solver computes on (pieces,
openings filled, closed meshes opened, refusals), on small generated meshes."""

import numpy as np
import pytest

from helpers import disk_mesh, holed_disk, sphere_mesh
from solver.boundary_loop import boundary_loops
from solver.errors import LandmarkError, MeshError
from solver.landmarks import FacePoint
from solver.pieces import (describe, fill_opening, mesh_pieces, prepare, renamed, restrict,
                           what_it_is)
from solver.validate import validate_mesh
from test_validate import torus


def ring_loop(k, radius=1.0, wobble=0.0):
    t = 2 * np.pi * np.arange(k) / k
    r = radius * (1 + wobble * np.cos(3 * t))
    return np.column_stack([r * np.cos(t), r * np.sin(t), 0.1 * np.sin(2 * t)])


@pytest.mark.parametrize("k", [3, 4, 7, 42, 138])
def test_fill_is_a_disk_of_well_shaped_triangles_without_a_hub(k):
    P = ring_loop(k, wobble=0.2)
    X, T = fill_opening(P)
    V = np.vstack([P, X])
    validate_mesh(V, T)                         # one disk, the rim its boundary
    loop = boundary_loops(T)[0]
    assert sorted(loop.tolist()) == list(range(k))
    # the rim is used backwards: edge (i, i+1) of the loop appears as (i+1, i)
    E = {tuple(e) for t in T for e in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
    assert all(((i + 1) % k, i) in E for i in range(k))
    valence = np.bincount(T.ravel(), minlength=len(V))
    assert valence.max() <= max(8, k if k <= 6 else 0)   # rings, not one long fan
    A = V[T]
    e = np.linalg.norm(A - np.roll(A, 1, axis=1), axis=2)
    area = 0.5 * np.linalg.norm(np.cross(A[:, 1] - A[:, 0], A[:, 2] - A[:, 0]), axis=1)
    quality = 4 * np.sqrt(3) * area / (e ** 2).sum(axis=1)   # 1 for equilateral
    assert quality.min() > (0.05 if k > 6 else 0.01) and np.median(quality) > 0.6


def test_pieces_are_numbered_by_their_first_face_and_loose_vertices_are_minus_one():
    V1, F1 = disk_mesh(2)
    V2, F2 = sphere_mesh(1, 0.2, (3, 0, 0))
    V = np.vstack([V2, V1, [[9.0, 9, 9]]])
    F = np.vstack([F1 + len(V2), F2])          # the disk's faces come first in the file
    fp, vp, count = mesh_pieces(F, len(V))
    assert count == 2 and fp[0] == 0 and fp[-1] == 1
    assert (vp[:len(V2)] == 1).all() and (vp[len(V2):-1] == 0).all() and vp[-1] == -1
    info = describe(V, F)
    assert [i.faces for i in info] == [len(F1), len(F2)]
    assert len(info[0].loops) == 1 and info[1].loops == [] and info[1].genus == 0


def test_openings_are_filled_and_the_maps_point_back_to_the_users_mesh():
    V, F, old = holed_disk()
    lm = {"a": int(np.flatnonzero(old == 0)[0]), "b": 5, "c": 40}
    S = prepare(V, F, lm)
    assert S.report["openings"] and len(S.report["openings"]) == 2
    validate_mesh(S.V, S.F)                     # the disk
    real = S.vert >= 0
    assert np.array_equal(S.V[real], V[S.vert[real]])
    assert np.array_equal(np.sort(S.face[S.face >= 0]), np.arange(len(F)))
    assert np.array_equal(S.V[S.F[~S.fill]], V[F[S.face[~S.fill]]])   # same corners, same order
    assert S.fill.sum() == S.report["fill_faces"] > 0 and (S.vert < 0).sum() > 0
    for k, v in lm.items():
        assert S.vert[S.landmarks[k]] == v
    # the outer loop is the circle
    outer = boundary_loops(S.F)[0]
    assert len(outer) == S.report["outer"]["vertices"] == 48


def test_a_landmark_on_the_rim_of_an_opening_is_inside_the_disk():
    V, F, _ = holed_disk()
    rims = sorted(boundary_loops(F), key=len)
    rim_vertex = int(rims[0][0])
    S = prepare(V, F, {"corner": rim_vertex, "b": 5})
    inside = set(boundary_loops(S.F)[0].tolist())
    assert S.landmarks["corner"] not in inside


def test_a_landmark_on_the_outer_loop_is_refused_by_name():
    V, F, _ = holed_disk()
    outer = max(boundary_loops(F), key=len)
    with pytest.raises(LandmarkError, match=rf"landmark 'rim' is vertex {int(outer[3])}, which is on the outer"):
        prepare(V, F, {"ok": 5, "rim": int(outer[3])})


def test_the_outer_loop_can_be_named_by_a_vertex():
    V, F, _ = holed_disk()
    hole = min(boundary_loops(F), key=len)
    S = prepare(V, F, {"a": 5, "b": 40}, outer=int(hole[2]))
    assert S.report["outer"]["vertices"] == len(hole) and len(S.report["openings"]) == 2
    with pytest.raises(MeshError, match="named by vertex 5, which is on none of its boundary loops"):
        prepare(V, F, {"a": 6, "b": 40}, outer=5)


def test_landmarks_on_two_pieces_name_the_pieces_and_landmarks():
    V1, F1 = disk_mesh(3)
    V2, F2 = disk_mesh(3)
    V = np.vstack([V1, V2 + [5, 0, 0]])
    F = np.vstack([F1, F2 + len(V1)])
    with pytest.raises(LandmarkError, match=r"2 pieces.*piece 0 \(54 faces\): landmarks 'a', 'b'; "
                                            r"piece 1 \(54 faces\): landmark 'c'"):
        prepare(V, F, {"a": 0, "b": 2, "c": len(V1) + 1})


def test_the_piece_with_the_landmarks_is_the_one_registered_and_the_others_reported():
    V1, F1 = disk_mesh(3)
    V2, F2 = sphere_mesh(1, 0.1, (0, 0, 0.3))
    V = np.vstack([V2, V1])
    F = np.vstack([F2, F1 + len(V2)])          # the sphere is piece 0
    S = prepare(V, F, {"a": len(V2), "b": len(V2) + 2, "c": FacePoint(len(F2) + 3, (0.2, 0.3, 0.5))})
    assert S.piece == 1 and S.report["carried"] == [{"piece": 0, "faces": len(F2)}]
    assert S.landmarks["c"] == FacePoint(3, (0.2, 0.3, 0.5))
    assert what_it_is(V, F, [len(V2)])["piece"] == 1


def test_a_closed_piece_is_opened_far_from_the_landmarks():
    V, F = sphere_mesh(3)
    lm = {"a": int(np.argmax(V[:, 2])), "b": int(np.argmax(V[:, 0] + V[:, 2]))}
    S = prepare(V, F, lm)
    validate_mesh(S.V, S.F)
    assert S.report["outer"]["cut"] and S.report["opened_faces"] > 0
    # the cut is around the far pole, every face kept keeps its corners
    cut = np.setdiff1d(np.arange(len(F)), S.face[S.face >= 0])
    assert len(cut) == S.report["opened_faces"]
    assert V[F[cut]].mean(axis=1)[:, 2].max() < -0.5
    restricted = restrict(S, np.ones(len(S.F), bool))
    assert len(restricted.F) == len(S.F)


def test_a_handle_is_refused_with_the_reason():
    V, F = torus()
    with pytest.raises(MeshError, match=r"1 handle\(s\)"):
        prepare(V, F, {"a": 0, "b": 7})


def test_a_non_manifold_edge_is_refused_with_the_users_ids():
    V, F = disk_mesh(3)
    V = np.vstack([V, [[0.1, 0.1, 1.0]]])
    F = np.vstack([F, [F[10, 1], F[10, 0], len(V) - 1]])
    with pytest.raises(MeshError, match="non-manifold edge"):
        prepare(V, F, {"a": 0, "b": 2})


def test_messages_from_the_disk_name_the_users_vertices_and_faces():
    vert = np.array([10, 11, 12, -1])
    face = np.array([7, -1])
    assert renamed("face 0 (0, 1, 3) has zero area", vert, face) == \
        "face 7 (10, 11, 3 (added by a fill)) has zero area"
    assert renamed("faces 0 and 1 both use edge (1, 2)", vert, face) == \
        "faces 7 and 1 (a fill triangle) both use edge (11, 12)"
    assert renamed("vertex 2 is non-manifold", vert, face) == "vertex 12 is non-manifold"


def test_a_cut_that_strands_a_landmark_grows_back_to_it():
    """A landmark whose kept neighbourhood touches the rest by a vertex only (a mouth corner
    on the rim of a cavity cut away) is joined back, not dropped."""
    V, F = disk_mesh(10, jitter=0.1, seed=4)
    centre = int(np.argmin(np.linalg.norm(V[:, :2], axis=1)))
    far = int(np.argmin(np.linalg.norm(V[:, :2] - [0.45, 0.0], axis=1)))
    S = prepare(V, F, {"a": centre, "b": far})
    c = S.V[S.F].mean(axis=1)
    d = np.linalg.norm(c[:, :2] - S.V[S.landmarks["b"], :2], axis=1)
    ring = np.isin(S.F, S.landmarks["b"]).any(axis=1)
    keep = (d > 0.3) | ring             # b's own faces, a moat around them, then the rest
    R = restrict(S, keep)
    validate_mesh(R.V, R.F)
    assert R.vert[R.landmarks["b"]] == S.vert[S.landmarks["b"]]
    assert R.vert[R.landmarks["a"]] == S.vert[S.landmarks["a"]]


def _walked(F):
    """boundary_loops(F) walked afresh, not remembered."""
    from solver.boundary_loop import _boundary_loops

    return _boundary_loops(np.ascontiguousarray(F, dtype=np.int64))


@pytest.mark.parametrize("case", ["openings", "named hole", "closed", "restricted", "ICT head"])
def test_the_disks_loop_as_remembered_is_the_loop_walked(case):
    # pieces hands each disk's loop to boundary_loop (remember_loops): it must be what the
    # walk gives, from the same start vertex, or every later stage would see another circle
    if case == "ICT head":  # 56 pieces, the skin with four openings
        from helpers import shared_landmarks, shared_mesh

        mesh = shared_mesh("heads/ict_head_neutral.obj")
        S = prepare(mesh.V, mesh.F, shared_landmarks("heads/ict_head_neutral.obj"))
    elif case == "closed":
        V, F = sphere_mesh(3)
        S = prepare(V, F, {"a": int(np.argmax(V[:, 2])), "b": int(np.argmax(V[:, 0] + V[:, 2]))})
    else:
        V, F, old = holed_disk(jitter=0.1, seed=3)
        hole = min(boundary_loops(F), key=len)
        S = prepare(V, F, {"a": 5, "b": 40}, outer=int(hole[2]) if case == "named hole" else None)
        if case == "restricted":
            keep = np.linalg.norm(S.V[S.F].mean(axis=1)[:, :2], axis=1) < 0.8
            S = restrict(S, keep)
    walked = _walked(S.F)
    assert len(walked) == 1
    assert [loop.tolist() for loop in boundary_loops(S.F)] == [walked[0].tolist()]
