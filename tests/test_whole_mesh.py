"""register() on meshes as they come (docs/math.md section 12), generated: an open mouth
with its corners on the rim, eyeballs as separate pieces, a loose vertex, one side open and
the other closed, a closed source. Every output covers every vertex, corner and face."""

import numpy as np
import pytest

from helpers import sphere_mesh
from solver import register
from solver.boundary_loop import boundary_loops
from solver.demo_faces import demo_face
from solver.errors import LandmarkError
from solver.tolerances import LANDMARK_DISK


def _segment_distance(P, a, b):
    t = np.clip((P - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
    return np.linalg.norm(P - (a + t[:, None] * (b - a)), axis=1)


def open_mouth(V, F, uv, lm, width=0.02, shrink=0.0):
    """The face with the faces along the mouth (between and at its corners, or a share
    ``shrink`` short of them) removed: an opening whose rim holds both mouth corners."""
    a, b = V[lm["mouth_right"], :2], V[lm["mouth_left"], :2]
    a, b = a + shrink * (b - a), b + shrink * (a - b)
    near = _segment_distance(V[F].mean(axis=1)[:, :2], a, b) < width
    keep = ~near
    return V, F[keep], uv[keep], lm


def with_eyeballs(V, F, uv, lm, radius=0.06):
    """The face and two small spheres behind its eyes (separate pieces), plus a loose vertex."""
    parts_V, parts_F, parts_uv = [V], [F], [uv]
    n = len(V)
    for outer, inner in (("right_eye_outer", "right_eye_inner"), ("left_eye_outer", "left_eye_inner")):
        c = (V[lm[outer]] + V[lm[inner]]) / 2 - [0, 0, radius + 0.01]
        Ve, Fe = sphere_mesh(1, radius, c)
        parts_V.append(Ve)
        parts_F.append(Fe + n)
        parts_uv.append(np.full((len(Fe), 3, 2), 0.25))
        n += len(Ve)
    parts_V.append(V.mean(axis=0)[None] + [0, 0, -0.3])  # a loose vertex, in no face
    return np.vstack(parts_V), np.vstack(parts_F), np.concatenate(parts_uv), n


@pytest.fixture(scope="module")
def faces():
    Vs, Fs, uvs, lms = demo_face("source", resolution=0.05)
    Vt, Ft, uvt, lmt = demo_face("target", resolution=0.045)
    return (Vs, Fs, uvs, lms), (Vt, Ft, uvt, lmt)


def check_whole(reg, V_s, F_s, lm_s, V_t, F_t, lm_t):
    n, m = len(V_s), len(F_s)
    assert reg.positions.shape == (n, 3) and np.isfinite(reg.positions).all()
    assert reg.target_face.shape == (n,) and reg.target_face.min() >= 0 and reg.target_face.max() < len(F_t)
    assert np.allclose(reg.target_bary.sum(axis=1), 1) and reg.target_bary.min() >= -1e-12
    assert reg.uv.shape == (m, 3, 2) and np.isfinite(reg.uv).all()
    assert reg.mu.shape == (m,) and reg.folded.shape == (m,) and reg.registered.shape == (m,)
    assert np.isfinite(reg.mu[reg.registered]).all() and np.isnan(reg.mu[~reg.registered]).all()
    assert reg.summary["flipped_faces"] == 0
    P = reg.positions[[lm_s[k] for k in reg.landmark_names]]
    Q = V_t[[lm_t[k] for k in reg.landmark_names]]
    assert np.abs(P - Q).max() < 1e-9 and reg.summary["landmark_error_disk"] <= LANDMARK_DISK


def test_an_open_mouth_with_eyeballs_onto_a_closed_face(faces):
    (Vs, Fs, uvs, lms), (Vt, Ft, uvt, lmt) = faces
    Vs, Fs, uvs, lms = open_mouth(Vs, Fs, uvs, lms)
    rims = boundary_loops(Fs)
    assert len(rims) == 2 and all(lms[k] in set(min(rims, key=len).tolist()) for k in ("mouth_right", "mouth_left"))
    V, F, uv_s, n_face = with_eyeballs(Vs, Fs, uvs, lms)
    reg = register(V, F, Vt, Ft, lms, lmt, uv_t=uvt, uv_s=uv_s, workers=1)
    check_whole(reg, V, F, lms, Vt, Ft, lmt)
    s = reg.summary["source"]
    assert s["pieces"] == 3 and s["openings"] == [len(min(rims, key=len))] and s["fill_faces"] > 0
    assert [c["piece"] for c in s["carried"]] == [1, 2] and s["carried"][0]["faces"] == 32
    assert reg.registered[:len(Fs)].all() and not reg.registered[len(Fs):].any()
    in_face = np.zeros(len(V), bool)
    in_face[np.unique(Fs)] = True
    assert np.array_equal(reg.registered_vertices, in_face)
    assert np.array_equal(reg.uv[len(Fs):], uv_s[len(Fs):])      # the eyeballs keep their UVs
    # each eyeball moves with the eye it sits behind: its centre lands behind the target's eye
    for (a, b), ids in ((("right_eye_outer", "right_eye_inner"), slice(len(Vs), len(Vs) + 18)),
                        (("left_eye_outer", "left_eye_inner"), slice(len(Vs) + 18, len(Vs) + 36))):
        eye_t = (Vt[lmt[a]] + Vt[lmt[b]]) / 2
        c = reg.positions[ids].mean(axis=0)
        assert np.linalg.norm(c[:2] - eye_t[:2]) < 0.05 and c[2] < eye_t[2]
        size = np.ptp(reg.positions[ids], axis=0)
        assert np.allclose(size, size[0], rtol=0.05)             # still round (a similarity)
    assert np.isfinite(reg.positions[-1]).all()                  # the loose vertex is carried


def test_a_closed_mouth_onto_an_open_one_lands_some_vertices_in_the_target_fill(faces):
    (Vs, Fs, uvs, lms), (Vt, Ft, uvt, lmt) = faces
    Vt, Ft, uvt, lmt = open_mouth(Vt, Ft, uvt, lmt, width=0.04, shrink=0.2)
    reg = register(Vs, Fs, Vt, Ft, lms, lmt, uv_t=uvt, workers=1)
    check_whole(reg, Vs, Fs, lms, Vt, Ft, lmt)
    assert reg.summary["target"]["openings"] and reg.summary["landed_in_fill"] > 0
    assert reg.registered.all()
    assert any("fill" in w for w in reg.summary["warnings"])


def test_landmarks_on_an_eyeball_and_the_face_are_refused(faces):
    (Vs, Fs, uvs, lms), (Vt, Ft, uvt, lmt) = faces
    V, F, uv_s, n_face = with_eyeballs(Vs, Fs, uvs, lms)
    bad = dict(lms, nose_tip=n_face - 3)                         # a vertex of the second eyeball
    with pytest.raises(LandmarkError, match=r"source landmarks are on 2 pieces.*'nose_tip'"):
        register(V, F, Vt, Ft, bad, lmt, workers=1)


def test_a_closed_source_is_opened_and_every_vertex_written(faces):
    """The source face closed by a back (a second sheet joined along its rim)."""
    (Vs, Fs, uvs, lms), (Vt, Ft, uvt, lmt) = faces
    from solver.pieces import fill_opening

    rim = boundary_loops(Fs)[0]
    X, T = fill_opening(Vs[rim] - [0, 0, 0.0])
    X[:, 2] -= 0.3                                               # the back bulges behind the face
    ids = np.concatenate([rim, len(Vs) + np.arange(len(X))])
    V, F = np.vstack([Vs, X]), np.vstack([Fs, ids[T]])
    assert boundary_loops(F) == []
    reg = register(V, F, Vt, Ft, lms, lmt, uv_t=uvt, workers=1)
    check_whole(reg, V, F, lms, Vt, Ft, lmt)
    s = reg.summary["source"]
    assert s["outer"]["cut"] and s["opened_faces"] > 0
    assert not reg.registered[len(Fs):].all()                    # some of the back is carried


def test_a_folded_face_with_every_corner_on_the_circle_is_freed_at_its_tip():
    """solver.whole_mesh._folded_ears: an ear (two edges on the circle) frees its tip, a face
    bridging the circle its corner in the fewest faces; interior folds, which the last stage
    can undo, and landmarks are never freed."""
    from types import SimpleNamespace

    from helpers import disk_mesh
    from solver.boundary_loop import boundary_loop
    from solver.whole_mesh import _folded_ears

    V, F = disk_mesh(4)
    loop = boundary_loop(F)           # an ear outside the first boundary edge
    a, b = int(loop[0]), int(loop[1])
    if not any(f[i] == a and f[(i + 1) % 3] == b for f in F.tolist() for i in range(3)):
        a, b = b, a
    V = np.vstack([V, 1.2 * (V[a] + V[b]) / 2])
    F = np.vstack([F, [b, a, len(V) - 1]])
    loop = set(boundary_loop(F).tolist())
    on = np.array([all(v in loop for v in f) for f in F.tolist()])
    count = np.bincount(F.ravel())
    ear = int(np.flatnonzero(on & (count[F] == 1).any(axis=1))[0])
    inner = int(np.flatnonzero(~np.isin(F, list(loop)).any(axis=1))[0])
    folded = np.zeros(len(F), dtype=bool)
    folded[[ear, inner]] = True
    tip = int(F[ear][count[F[ear]] == 1][0])
    faces, tips = _folded_ears(SimpleNamespace(F=F, landmarks={"a": int(F[inner, 0])}), folded)
    assert tips.tolist() == [tip] and np.flatnonzero(faces).tolist() == [ear]
    faces, tips = _folded_ears(SimpleNamespace(F=F, landmarks={"a": tip}), folded)
    assert len(tips) == 0 or tip not in tips.tolist()
