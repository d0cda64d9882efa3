"""Real heads as they come (docs/math.md section 12), on the shared data (skipped without
it): ICT-FaceKit's full head (56 pieces) onto itself smiling, onto the SFM face and back,
onto MediaPipe's face with its iris pieces, and a closed head made from its skin."""

import json
import sys
from functools import lru_cache

import numpy as np
import pytest

from helpers import DATA, REPO, require_data
from solver import read_landmarks, read_mesh, register

HEAD = "heads/ict_head_neutral.obj"
SMILE = "heads/ict_head_neutral_smile.obj"
SFM = "sfm/sfm_mean.obj"
MEDIAPIPE = "mediapipe/face_model_with_iris.obj"


@lru_cache(maxsize=None)
def mesh(rel):
    require_data()
    m = read_mesh(DATA / rel)
    return m, read_landmarks(DATA / (rel[:-4] + ".landmarks.json"))


def baseline(V_s, lm_s, V_t, F_t, lm_t):
    """The closest-point baseline: a similarity fit on the landmarks, then the closest point."""
    from solver.closest_points import ClosestPoints
    from solver.unmatched import similarity

    names = list(lm_s)
    s, R, t = similarity(V_s[[lm_s[k] for k in names]], V_t[[lm_t[k] for k in names]])
    X = s * V_s @ R.T + t
    # exact enough: the closest point among the faces at the 4 nearest vertices
    face, bary, _ = ClosestPoints(V_t, F_t, k=4).query(X)
    return np.einsum("ij,ijk->ik", bary, V_t[F_t[face]])


def ibug_points(source_kind, target_kind, lm_s):
    common = json.loads((DATA / "ict_sfm_ibug_common.json").read_text())["pairs"]
    fixed = set(lm_s.values())
    kept = [(v[source_kind], v[target_kind]) for _, v in sorted(common.items(), key=lambda kv: int(kv[0]))
            if v[source_kind] not in fixed]
    return np.array([a for a, _ in kept]), np.array([b for _, b in kept])


def run(src, tgt):
    (s, lm_s), (t, lm_t) = mesh(src), mesh(tgt)
    reg = register(s.V, s.F, t.V, t.F, lm_s, lm_t, uv_t=t.uv, uv_s=s.uv)
    return s, lm_s, t, lm_t, reg


def check_whole(reg, s, lm_s, t, lm_t):
    n, m = len(s.V), len(s.F)
    assert reg.positions.shape == (n, 3) and np.isfinite(reg.positions).all()
    assert reg.uv.shape == (m, 3, 2) and np.isfinite(reg.uv).all()
    assert reg.target_face.min() >= 0 and reg.target_face.max() < len(t.F)
    assert reg.summary["flipped_faces"] == 0                      # no fold in the disk maps
    P = reg.positions[[lm_s[k] for k in reg.landmark_names]]
    Q = t.V[[lm_t[k] for k in reg.landmark_names]]
    assert np.linalg.norm(P - Q, axis=1).max() < 1e-9
    assert reg.summary["surface_folds"] == 0 and not reg.folded.any()   # none on the registered part


def test_ict_head_onto_itself_smiling():
    s, lm_s, t, lm_t, reg = run(HEAD, SMILE)
    check_whole(reg, s, lm_s, t, lm_t)
    from solver.pieces import mesh_pieces

    _, vp, count = mesh_pieces(s.F, len(s.V))
    assert count == 56 and len(reg.summary["source"]["carried"]) == 55
    d = np.linalg.norm(reg.positions - t.V, axis=1)
    skin = vp == 0
    d0 = np.linalg.norm(baseline(s.V, lm_s, t.V, t.F, lm_t) - t.V, axis=1)
    # the fit (the default): measured 0.174 cm against the baseline's 0.848; a fit whose levels
    # were all refused (a too strict |mu| guard) gave 0.753
    assert d[skin].mean() < 0.35 * d0[skin].mean()
    # eyeballs (pieces 34-37) and teeth (2-33) within a few millimetres of their true place
    eyes, teeth = (vp >= 34) & (vp <= 37), (vp >= 2) & (vp <= 33)
    assert d[eyes].max() < 0.3 and d[teeth].max() < 0.3           # cm


@pytest.mark.parametrize("src,tgt", [(HEAD, SFM), (SFM, HEAD)])
def test_ict_head_and_the_sfm_face_within_a_quarter_of_the_baseline(src, tgt):
    s, lm_s, t, lm_t, reg = run(src, tgt)
    check_whole(reg, s, lm_s, t, lm_t)
    kind = lambda rel: "sfm" if rel.startswith("sfm") else "ict"  # noqa: E731
    ps, pt = ibug_points(kind(src), kind(tgt), lm_s)
    eye = np.linalg.norm(t.V[lm_t["right_eye_outer"]] - t.V[lm_t["left_eye_outer"]])
    ours = np.linalg.norm(reg.positions[ps] - t.V[pt], axis=1).mean() / eye
    base = np.linalg.norm(baseline(s.V, lm_s, t.V, t.F, lm_t)[ps] - t.V[pt], axis=1).mean() / eye
    assert ours <= 1.25 * base, (ours, base)                       # measured 1.12x and 1.09x


def test_ict_head_onto_the_mediapipe_face_with_its_iris_pieces():
    """MediaPipe shares one ibug point with ICT besides the landmarks: the chin (ICT 966,
    MediaPipe 152)."""
    s, lm_s, t, lm_t, reg = run(HEAD, MEDIAPIPE)
    check_whole(reg, s, lm_s, t, lm_t)
    assert reg.summary["target"]["pieces"] == 3
    eye = np.linalg.norm(t.V[lm_t["right_eye_outer"]] - t.V[lm_t["left_eye_outer"]])
    ours = np.linalg.norm(reg.positions[966] - t.V[152]) / eye
    base = np.linalg.norm(baseline(s.V, lm_s, t.V, t.F, lm_t)[966] - t.V[152]) / eye
    assert ours <= 1.25 * base, (ours, base)


def test_a_closed_head_onto_the_full_head():
    """The ICT skin with its neck capped (the fill of solver.pieces): a closed genus-0 head."""
    from solver.boundary_loop import boundary_loops
    from solver.pieces import fill_opening, mesh_pieces

    (h, lm), (t, lm_t) = mesh(HEAD), mesh(SMILE)
    fp, vp, _ = mesh_pieces(h.F, len(h.V))
    V, F = h.V[vp == 0], h.F[fp == 0]
    for loop in boundary_loops(F):
        X, T = fill_opening(V[loop])
        ids = np.concatenate([loop, len(V) + np.arange(len(X))])
        V, F = np.vstack([V, X]), np.vstack([F, ids[T]])
    assert boundary_loops(F) == []
    reg = register(V, F, t.V, t.F, lm, lm_t, uv_t=t.uv)
    s = type("S", (), {"V": V, "F": F})
    # two triangles of the cut with all three corners on its boundary (5 surface folds before
    # the unfold stage, and 5 after it with the boundary held) each span a reflex corner of
    # the target's cut boundary (241 and 271 degrees) with no convex one within their
    # neighbours' reach: no sliding of their corners unfolds them
    check_whole(reg, s, lm, t, lm_t)       # its two folded ears of the cut carried
    assert reg.summary["source"]["outer"]["cut"]
    assert reg.registered.sum() == reg.summary["registered_faces"] < len(F)


def test_a_closed_scan_onto_a_face():
    """The Lee Perry-Smith scan with its rim capped (closed, its mouth and eyes scanned as
    cavities) onto the ICT face: the cavities facing away are cut, the mouth corner on the
    mouth's rim is kept (it hung on by a vertex), landmark-exact and fold-free."""
    from transfer_cases import LPS, LPS_LANDMARKS

    sys.path.insert(0, str(REPO / "benchmarks"))
    from bench_heads import capped

    require_data()
    m = read_mesh(DATA / LPS)
    V, F = capped(m.V, m.F)
    t, lm_t = mesh("ict/ict_neutral_face.obj")
    reg = register(V, F, t.V, t.F, LPS_LANDMARKS, lm_t, uv_t=t.uv)
    s = type("S", (), {"V": V, "F": F})
    check_whole(reg, s, LPS_LANDMARKS, t, lm_t)
    assert reg.summary["source"]["outer"]["cut"] and reg.summary["focus"]["rule"] == "matched source"


def test_the_smile_onto_a_head_of_another_identity():
    """The ICT model adds one smile to every identity: the ICT head onto the ICT head with
    random00's face (bench_heads.identity_head), that head's smile carried back must be the
    head's own smile at every vertex id; within 0.8 of the nearest-point baseline on the
    vertices the smile moves, eyeballs, teeth and lashes on the target's own pieces."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    from bench_heads import identity_head
    from transfer_baseline import closest_point_offsets

    from solver import transfer_shape_keys
    from solver.pieces import mesh_pieces

    (h, lm), (smile, _) = mesh(HEAD), mesh(SMILE)
    r00, _ = mesh("ict/ict_random00_seed2024.obj")
    other = identity_head(h.V, h.F, r00.V)
    truth = smile.V - h.V
    reg = register(h.V, h.F, other, h.F, lm, lm)
    key = {"smile": other + truth}
    D = transfer_shape_keys(h.V, other, h.F, reg.target_face, reg.target_bary, key, F_s=h.F,
                            carried_by=reg.carried_by)["smile"] - h.V
    names = sorted(lm)
    B = closest_point_offsets(h.V, other, h.F, h.V[[lm[k] for k in names]], other[[lm[k] for k in names]], truth)
    mag = np.linalg.norm(truth, axis=1)
    moved = mag > 0.05 * mag.max()
    ours, base = (np.linalg.norm(X - truth, axis=1)[moved].mean() for X in (D, B))
    assert ours <= 0.8 * base, (ours, base)                        # measured 0.37
    _, vp, _ = mesh_pieces(h.F, len(h.V))
    assert np.abs(D - truth)[vp >= 1].max() < 1e-9                  # pieces: their counterparts' offsets


def test_the_head_onto_a_face_whose_cut_has_slivers():
    """ICT's head onto the random01 face: the head cut to what corresponds left parts the
    disk map shrinks to slivers by the circle (area 1e-14 of the mean), which the Moebius
    alignment turned over ('domain triangle ... is not positively oriented'). It
    registers: landmark-exact, no fold, and few faces collapsed in the shape key."""
    (h, lm), (face, lm_f) = mesh(HEAD), mesh("ict/ict_random01_seed2024.obj")
    s = register(h.V, h.F, face.V, face.F, lm, lm_f).summary
    assert s["landmark_error_relative"] < 1e-9
    assert s["flipped_faces"] == 0 and s["surface_folds"] == 0
    assert s["collapsed_faces"] <= 30                                # measured 15 (138 unclean)
