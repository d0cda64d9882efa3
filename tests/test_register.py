"""Registration (solver.register), the baseline it is measured against, and the demo faces.

Properties, not golden numbers: landmarks exact, no flips, barycentric coordinates valid,
the morph on the target surface, the identity registration, UVs at the landmarks, and on
the shared ICT pair an error no larger than the closest-point baseline. (Point location
and the transfers have their own test files.)
"""

import json
import sys
from functools import lru_cache

import numpy as np
import pytest

from helpers import REPO, require_data, shared_mesh
from tolerances import BARY_SUM, FLOAT, LANDMARK_REL

from solver.beltrami_coefficient import beltrami_coefficient
from solver.demo_faces import LANDMARK_NAMES, demo_face
from solver.errors import LandmarkError, MeshError
from solver.locate_points import locate_points
from solver.transfer import transfer_positions

sys.path.insert(0, str(REPO / "benchmarks"))
from register_baseline import closest_point_baseline, closest_points, umeyama  # noqa: E402

#: A registered vertex lies within this fraction of the target diagonal of its face's plane.
ON_SURFACE_REL = 1e-9
#: Barycentric coordinates are never below this.
BARY_MIN = -1e-9


# --- baseline helper ---------------------------------------------------------------


def test_baseline_closest_points_match_brute_force():
    V, F = demo_face("source", resolution=0.08)[:2]
    rng = np.random.default_rng(5)
    Q = V[rng.integers(0, len(V), 300)] + rng.normal(0, 0.05, (300, 3))
    P, face, dist = closest_points(V, F, Q, k=4)
    from register_baseline import closest_point_on_triangles

    T = V[F]
    allp = closest_point_on_triangles(np.broadcast_to(Q[:, None], (len(Q), len(F), 3)),
                                      T[None, :, 0], T[None, :, 1], T[None, :, 2])
    brute = np.linalg.norm(allp - Q[:, None], axis=2).min(axis=1)
    assert np.abs(dist - brute).max() < 1e-12
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    X = rng.normal(size=(7, 3))
    s, R2, t = umeyama(X, 2.5 * X @ R.T + [1, 2, 3])
    assert abs(s - 2.5) < 1e-12 and np.allclose(R2, R) and np.allclose(t, [1, 2, 3])


# --- demo faces --------------------------------------------------------------------


def test_demo_faces_are_valid_different_disks_with_the_seven_landmarks():
    from solver.validate import validate_mesh

    src = demo_face("source")
    tgt = demo_face("target")
    for V, F, uv, lm in (src, tgt):
        validate_mesh(V, F)
        assert 5000 <= len(F) <= 20000
        assert sorted(lm) == sorted(LANDMARK_NAMES)
        assert len(set(lm.values())) == 7
        assert uv.shape == (len(F), 3, 2) and uv.min() >= 0 and uv.max() <= 1
        # Subject's right is -x, eyes above the nose above the mouth.
        x = {k: V[v] for k, v in lm.items()}
        assert x["right_eye_outer"][0] < x["right_eye_inner"][0] < 0 < x["left_eye_inner"][0] < x["left_eye_outer"][0]
        assert x["mouth_right"][1] < x["nose_tip"][1] < x["right_eye_inner"][1]
        assert x["nose_tip"][2] == max(V[list(lm.values()), 2])
    assert len(src[1]) != len(tgt[1])


# --- registration ------------------------------------------------------------------


@lru_cache(maxsize=None)
def _demo_pair(res_s=0.05, res_t=0.04):
    return demo_face("source", resolution=res_s), demo_face("target", resolution=res_t)


@lru_cache(maxsize=None)
def _demo_registration(method="teichmuller"):
    from solver.register import register

    (V_s, F_s, _, L_s), (V_t, F_t, uv_t, L_t) = _demo_pair()
    states = []
    reg = register(V_s, F_s, V_t, F_t, L_s, L_t, uv_t=uv_t, method=method, callback=states.append)
    return reg, states


@lru_cache(maxsize=None)
def _plain_extremal(source, target):
    """The plain extremal map (unmatched="keep", method="teichmuller") of two shared meshes on
    their landmarks, made once for the tests that read it (do not modify its arrays)."""
    from helpers import shared_landmarks
    from solver.register import register

    s, t = shared_mesh(source), shared_mesh(target)
    return register(s.V, s.F, t.V, t.F, shared_landmarks(source), shared_landmarks(target),
                    unmatched="keep", method="teichmuller")


def _diag(V):
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


@pytest.mark.parametrize("method", ["teichmuller", "harmonic"])
def test_register_demo_faces_properties(method):
    (V_s, F_s, _, L_s), (V_t, F_t, uv_t, L_t) = _demo_pair()
    reg, states = _demo_registration(method)
    n_s, m_s = len(V_s), len(F_s)
    # Fields and shapes.
    assert reg.source_disk.shape == (n_s, 2) and reg.disk_map.shape == (n_s, 2)
    assert reg.target_disk.shape == (len(V_t), 2)
    assert reg.target_face.shape == (n_s,) and reg.target_face.dtype == np.int64
    assert reg.target_bary.shape == (n_s, 3) and reg.positions.shape == (n_s, 3)
    assert reg.uv.shape == (m_s, 3, 2)
    assert reg.mu.shape == (m_s,) and reg.mu.dtype == np.complex128
    assert reg.folded.shape == (m_s,) and reg.folded.dtype == bool
    assert sorted(reg.landmark_names) == sorted(LANDMARK_NAMES)
    s = reg.summary
    for key in ("landmark_error", "flipped_faces", "mu_max", "mu_mean", "iterations", "seconds"):
        assert key in s
    assert {"total", "teichmuller", "validate", "source_disk", "target_disk", "correspondence"} <= set(s["seconds"])
    assert s["method"] == method
    assert s["converged"] is True
    # the two generated faces differ a little at the rim: a few source faces are freed by
    # the default unmatched="free"; the harmonic method frees none
    assert (s["unmatched_faces"] < 0.05 * m_s) if method == "teichmuller" else (s["unmatched_faces"] == 0)
    json.dumps(s)  # serialisable as is
    # Disks: boundary on the circle.
    for uvd, F in ((reg.source_disk, F_s), (reg.target_disk, F_t)):
        from solver.boundary_loop import boundary_loop

        assert np.abs(np.linalg.norm(uvd[boundary_loop(F)], axis=1) - 1).max() < 1e-9
    # No flips, valid barycentric coordinates.
    assert s["flipped_faces"] == 0
    assert reg.target_bary.min() >= BARY_MIN
    assert np.abs(reg.target_bary.sum(axis=1) - 1).max() <= BARY_SUM
    assert reg.target_face.min() >= 0 and reg.target_face.max() < len(F_t)
    # The morph lies on the target surface: each vertex in its target face's plane.
    T = V_t[F_t[reg.target_face]]
    nrm = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    off = np.abs(np.einsum("ij,ij->i", reg.positions - T[:, 0], nrm))
    assert off.max() <= ON_SURFACE_REL * _diag(V_t)
    # And inside the face: it is the barycentric combination.
    assert np.abs(np.einsum("ij,ijk->ik", reg.target_bary, T) - reg.positions).max() < 1e-12
    # Landmarks exact, in 3D and in the disk.
    diag = _diag(V_t)
    for nm in reg.landmark_names:
        assert np.linalg.norm(reg.positions[L_s[nm]] - V_t[L_t[nm]]) <= LANDMARK_REL * diag
    assert s["landmark_error"] <= LANDMARK_REL * diag
    assert s["landmark_error_relative"] <= LANDMARK_REL
    assert np.abs(s["landmark_error_relative"] - s["landmark_error"] / diag) < FLOAT
    # The disk map hits the target disk landmarks.
    for nm in reg.landmark_names:
        assert np.linalg.norm(reg.disk_map[L_s[nm]] - reg.target_disk[L_t[nm]]) < 1e-9
    # UVs at the landmarks equal the target's UVs there (any target corner at that vertex).
    for nm in reg.landmark_names:
        vs, vt = L_s[nm], L_t[nm]
        fs, cs = np.argwhere(F_s == vs)[0]
        ft, ct = np.argwhere(F_t == vt)[0]
        assert np.abs(reg.uv[fs, cs] - uv_t[ft, ct]).max() < 1e-9
    # mu is the Beltrami coefficient of the morph, summarised honestly.
    from solver.beltrami_coefficient import beltrami_coefficient

    assert np.allclose(reg.mu, beltrami_coefficient(V_s, F_s, reg.positions))
    assert abs(s["mu_max"] - np.abs(reg.mu).max()) < FLOAT
    area = np.linalg.norm(np.cross(V_s[F_s[:, 1]] - V_s[F_s[:, 0]], V_s[F_s[:, 2]] - V_s[F_s[:, 0]]), axis=1)
    assert abs(s["mu_mean"] - np.sum(area * np.abs(reg.mu)) / area.sum()) < FLOAT  # area-weighted
    assert np.abs(reg.mu).max() < 1
    assert int(reg.folded.sum()) == s["surface_folds"]
    # Progress: every stage reported in order, fractions non-decreasing in [0, 1].
    stages = [p.stage for p in states]
    order = ["validate", "topology", "focus", "source_disk", "target_disk", "align", method,
             "correspondence", "unfold", "transfer", "carry", "done"]
    assert [st for i, st in enumerate(stages) if i == 0 or stages[i - 1] != st] == order
    fr = [p.fraction for p in states]
    assert all(0 <= f <= 1 for f in fr) and all(b >= a for a, b in zip(fr, fr[1:]))
    assert any(p.iteration is not None and p.mu_max is not None for p in states if p.stage == method)


#: The fit of a mesh onto itself drifts this far at most (fraction of the diagonal): its
#: coarse template layers search correspondences with normals averaged at their own
#: scale, which pulls a vertex a little off itself (measured 2.7e-4 on the demo face).
FIT_IDENTITY_REL = 5e-4


@pytest.mark.parametrize("method", ["teichmuller", "fit"])
def test_register_a_mesh_to_itself_is_the_identity(method):
    from solver.register import register

    V, F, uv, L = demo_face("source", resolution=0.06)
    reg = register(V, F, V, F, L, L, uv_t=uv, method=method)
    tol = 1e-6 if method == "teichmuller" else FIT_IDENTITY_REL
    assert np.abs(reg.positions - V).max() <= tol * _diag(V)
    assert np.abs(reg.mu).max() < (1e-3 if method == "teichmuller" else 0.05)
    assert np.abs(reg.uv - uv).max() < tol * 10
    assert reg.summary["flipped_faces"] == 0
    assert reg.summary["surface_folds"] == 0
    assert reg.folded.shape == (len(F),) and reg.folded.dtype == bool and not reg.folded.any()


def test_surface_folds_mark_exactly_the_faces_folded_over():
    """A flat target, its own disk; the morph pushes one interior vertex across its
    neighbours: the faces around it that turn over are folded, no other."""
    from solver.locate_points import PointLocator
    from scipy.spatial import Delaunay

    from solver.unfold import surface_folds

    t = np.linspace(-1, 1, 9)
    X, Y = np.meshgrid(t, t)
    V_t = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    F = Delaunay(V_t[:, :2]).simplices.astype(np.int64)
    e1, e2 = V_t[F[:, 1]] - V_t[F[:, 0]], V_t[F[:, 2]] - V_t[F[:, 0]]
    F[np.cross(e1, e2)[:, 2] < 0] = F[np.cross(e1, e2)[:, 2] < 0][:, ::-1]
    k = 40                                   # the centre vertex
    positions = V_t.copy()
    positions[k, :2] += [0.4, 0.1]           # past its right-hand neighbour (spacing 0.25)
    disk_map = positions[:, :2]
    locator = PointLocator(V_t[:, :2], F)
    face = locator.locate(disk_map)[0]
    folded = surface_folds(F, V_t, F, positions, disk_map, face, locator)
    P = positions[F]
    turned = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])[:, 2] < 0
    assert folded.dtype == bool and folded.shape == (len(F),)
    assert turned.any() and np.array_equal(folded, turned)


def test_a_collapsed_face_is_counted_apart_from_the_folds():
    """A triangle morphed to a segment has no facing: it is among the collapsed faces and
    not among the folded ones, while a triangle truly turned over stays folded."""
    from solver.register import _after_unfold, collapsed
    from solver.unfold import Relaxed

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 0, 0], [2, 1, 0]], dtype=float)
    F = np.array([[0, 1, 2], [1, 3, 2], [1, 4, 3], [4, 5, 3]])
    P = V.copy()
    P[3] = [0.5, 0.5, 1e-13]                 # face 1 collapses onto the segment 1-2 (noise facing)
    P[5] = [1.5, -1.0, 0.0]                  # face 3 turns over
    assert np.array_equal(collapsed(F, P), [False, True, False, False])
    relaxed = Relaxed._make([None] * len(Relaxed._fields))._replace(
        moved=np.zeros(len(V), bool), face=None, bary=None, positions=P,
        folded=np.array([False, True, False, True]))
    folded = _after_unfold(None, F, relaxed)[-1]
    assert np.array_equal(folded, [False, False, False, True])


def test_iter_register_returns_the_registration():
    from solver.register import Progress, Registration, iter_register

    (V_s, F_s, _, L_s), (V_t, F_t, _, L_t) = _demo_pair()
    gen = iter_register(V_s, F_s, V_t, F_t, L_s, L_t)
    n = 0
    while True:
        try:
            p = next(gen)
        except StopIteration as stop:
            reg = stop.value
            break
        assert isinstance(p, Progress)
        n += 1
    assert isinstance(reg, Registration) and reg.uv is None and n >= 8


def test_disk_maps_in_a_worker_process_give_the_same_registration():
    from solver.register import register

    (V_s, F_s, _, L_s), (V_t, F_t, uv_t, L_t) = _demo_pair()
    serial = register(V_s, F_s, V_t, F_t, L_s, L_t, uv_t=uv_t, workers=1)
    forked = register(V_s, F_s, V_t, F_t, L_s, L_t, uv_t=uv_t, workers=2)
    assert np.abs(forked.target_disk - serial.target_disk).max() < 1e-12
    assert np.abs(forked.positions - serial.positions).max() < 1e-9 * _diag(V_t)
    assert np.array_equal(forked.target_face, serial.target_face)


def test_worker_errors_reach_the_caller_and_a_dead_worker_is_replaced(monkeypatch):
    import importlib
    import os

    from solver.errors import SolveError

    register_module = importlib.import_module("solver.register")  # the module, not the function

    (V_s, F_s, _, L_s), (V_t, F_t, _, L_t) = _demo_pair()
    real = register_module.disk_conformal_map
    parent = os.getpid()

    def failing(V, F):
        if len(F) == len(F_t) and os.getpid() != parent:
            raise SolveError("target disk map failed in the worker")
        return real(V, F)

    monkeypatch.setattr(register_module, "disk_conformal_map", failing)
    with pytest.raises(SolveError, match="in the worker"):
        register_module.register(V_s, F_s, V_t, F_t, L_s, L_t, workers=2)

    def dying(V, F):
        if os.getpid() != parent:
            os._exit(3)  # the worker process dies without a word
        return real(V, F)

    monkeypatch.setattr(register_module, "disk_conformal_map", dying)
    reg = register_module.register(V_s, F_s, V_t, F_t, L_s, L_t, workers=2)
    ref = register_module.register(V_s, F_s, V_t, F_t, L_s, L_t, workers=1)
    assert np.abs(reg.target_disk - ref.target_disk).max() < 1e-12
    with pytest.raises(ValueError, match="workers"):
        register_module.register(V_s, F_s, V_t, F_t, L_s, L_t, workers=3)


@pytest.mark.parametrize("option, value, accepted", [
    ("method", "conformal", "'fit', 'teichmuller', 'harmonic'"),
    ("method", None, "'fit', 'teichmuller', 'harmonic'"),
    ("unmatched", "drop", "'free', 'keep'"),
    ("workers", 3, "'auto', 1, 2"),
    ("workers", "2", "'auto', 1, 2"),
    ("workers", True, "'auto', 1, 2"),
])
def test_a_bad_option_is_an_lcd_error_naming_it_and_its_choices(option, value, accepted):
    """Before any work (the meshes are not even looked at): an OptionError, which is an
    LCDError (what the add-on and the command line catch) and a ValueError."""
    from solver import LCDError, register
    from solver.errors import OptionError

    with pytest.raises(OptionError) as e:
        register(None, None, None, None, {}, {}, **{option: value})
    assert isinstance(e.value, LCDError) and isinstance(e.value, ValueError)
    assert str(e.value) == f"{option} must be one of {accepted}; got {value!r}"


def test_register_rejects_bad_input():
    from solver.register import register

    (V_s, F_s, _, L_s), (V_t, F_t, uv_t, L_t) = _demo_pair()
    with pytest.raises(ValueError, match="method"):
        register(V_s, F_s, V_t, F_t, L_s, L_t, method="conformal")
    with pytest.raises(MeshError, match="target UVs"):
        register(V_s, F_s, V_t, F_t, L_s, L_t, uv_t=uv_t[:-1])
    with pytest.raises(LandmarkError):
        register(V_s, F_s, V_t, F_t, {"a": L_s["nose_tip"]}, {"b": L_t["nose_tip"]})
    with pytest.raises(MeshError, match="source"):
        register(V_s, F_s[:, :2], V_t, F_t, L_s, L_t)


# --- the shared ICT pair -----------------------------------------------------------


def test_ict_pair_beats_the_closest_point_baseline():
    require_data()
    from solver.register import register

    src = shared_mesh("ict/ict_neutral_face.obj")
    tgt = shared_mesh("ict/ict_random00_seed2024_smile.obj")
    from helpers import shared_landmarks

    L = shared_landmarks("ict/ict_neutral_face.obj")
    reg = register(src.V, src.F, tgt.V, tgt.F, L, L, uv_t=tgt.uv)
    assert reg.summary["flipped_faces"] == 0
    assert reg.summary["landmark_error_relative"] <= LANDMARK_REL
    ids = np.array([L[nm] for nm in reg.landmark_names])
    base = closest_point_baseline(src.V, tgt.V, tgt.F, src.V[ids], tgt.V[ids])
    ours = np.linalg.norm(reg.positions - tgt.V, axis=1).mean()
    theirs = np.linalg.norm(base - tgt.V, axis=1).mean()
    assert ours <= theirs, f"mean error {ours:.4f} > baseline {theirs:.4f}"


def test_registration_and_its_reverse_have_the_same_dilatation():
    # The inverse of an extremal map is extremal with the same K: registering ICT onto
    # the Surrey face and back must give the same typical |mu| between the disks (their
    # maxima differ: local spikes at the hole fans), from two different triangulations.
    # unmatched="keep" (the default, said here because it matters): the plain extremal map.
    require_data()
    ict, sfm = "ict/ict_neutral_face.obj", "sfm/sfm_mean.obj"
    medians = []
    for source, target in ((ict, sfm), (sfm, ict)):
        reg = _plain_extremal(source, target)
        mu = np.abs(beltrami_coefficient(reg.source_disk, shared_mesh(source).F, reg.disk_map))
        medians.append(float(np.median(mu)))
    assert medians[0] > 0.1  # a far from conformal pair, so the check means something
    assert abs(medians[0] - medians[1]) <= 0.02 * medians[0], medians


def test_unmatched_parts_take_the_distortion_and_the_face_lines_up_better():
    # ICT's neck and ears have no partner on the Surrey face. Freed (unmatched="free"), they
    # take the squeeze and the 43 unconstrained ibug points land closer to their
    # partners than with the plain extremal map; landmarks stay exact, nothing folds.
    require_data()
    from helpers import shared_landmarks
    from solver.register import register

    s, t = shared_mesh("ict/ict_neutral_face.obj"), shared_mesh("sfm/sfm_mean.obj")
    Ls, Lt = shared_landmarks("ict/ict_neutral_face.obj"), shared_landmarks("sfm/sfm_mean.obj")
    pairs = json.loads((REPO.parent / "shared" / "data" / "ict_sfm_ibug_common.json").read_text())["pairs"]
    others = [(v["ict"], v["sfm"]) for v in pairs.values() if v["ict"] not in set(Ls.values())]
    ps, pt = np.array(others).T
    eye = np.linalg.norm(t.V[Lt["right_eye_outer"]] - t.V[Lt["left_eye_outer"]])
    names = sorted(Ls)
    base = closest_point_baseline(s.V[ps], t.V, t.F, s.V[[Ls[n] for n in names]], t.V[[Lt[n] for n in names]])
    baseline = float(np.linalg.norm(base - t.V[pt], axis=1).mean() / eye)
    errors = {}
    for mode in ("keep", "free"):
        reg = (_plain_extremal("ict/ict_neutral_face.obj", "sfm/sfm_mean.obj") if mode == "keep" else
               register(s.V, s.F, t.V, t.F, Ls, Lt, unmatched=mode, method="teichmuller"))
        assert reg.summary["flipped_faces"] == 0
        assert reg.summary["landmark_error_relative"] <= LANDMARK_REL
        errors[mode] = float(np.linalg.norm(reg.positions[ps] - t.V[pt], axis=1).mean() / eye)
        if mode == "free":
            n = reg.summary["unmatched_faces"]
            assert 0.1 * len(s.F) < n < 0.5 * len(s.F)  # neck and ears, not the face
    assert errors["free"] < 0.85 * errors["keep"], errors
    assert errors["free"] <= 1.25 * baseline, (errors, baseline)  # the bar, in this mode
    # a mesh onto itself has nothing unmatched
    reg = register(t.V, t.F, t.V, t.F, Lt, Lt, unmatched="free", method="teichmuller")
    assert reg.summary["unmatched_faces"] == 0


def test_free_mode_slides_folds_away_instead_of_damping():
    # ICT onto the smiling identity with its unmatched parts freed: the first full step
    # slides boundary vertices about ten edges along their tangents, and putting them
    # back on the circle folds thin boundary triangles (the solve itself does not). More
    # tangent-line rounds undo that, so every round is a full step and the iteration
    # reaches its fixed point in a few rounds (damping instead took 12 and returned an
    # early round's map, 0.47 cm off the true partners where the fixed point is 0.67).
    require_data()
    from helpers import shared_landmarks
    from solver.landmark_map import landmark_map
    from solver.landmarks import landmark_positions
    from solver.register import UNMATCHED_WEIGHT, register
    from solver.unmatched import unmatched_faces

    s, t = shared_mesh("ict/ict_neutral_face.obj"), shared_mesh("ict/ict_random00_seed2024_smile.obj")
    L = shared_landmarks("ict/ict_neutral_face.obj")
    reg = register(s.V, s.F, t.V, t.F, L, L, unmatched="free", method="teichmuller")
    b = [L[n] for n in reg.landmark_names]
    far = unmatched_faces(s.V, s.F, t.V, t.F, s.V[b], t.V[b])
    assert far.sum() == reg.summary["unmatched_faces"] > 0
    weights = np.where(far, UNMATCHED_WEIGHT, 1.0)
    lm = landmark_map(reg.source_disk, s.F, b, landmark_positions(b, reg.target_disk, t.F), weights=weights)
    assert lm.converged and lm.iterations <= 8
    assert all(h["damping"] == 1.0 for h in lm.history), [h["damping"] for h in lm.history]
    # what register returned, but for the few vertices its unfold stage moved
    off = np.linalg.norm(lm.w - reg.disk_map, axis=1) > 1e-6
    assert off.sum() <= reg.summary["unfold"]["vertices_moved"] < 0.01 * len(off)


def _ibug_error(reg, s, t, sa, sb, Ls, Lt):
    # mean distance of the unconstrained shared ibug points from their partners, and the
    # closest-point baseline's, relative to the target's outer-eye distance
    pairs = json.loads((REPO.parent / "shared" / "data" / "ict_sfm_ibug_common.json").read_text())["pairs"]
    others = [(v[sa], v[sb]) for v in pairs.values() if v[sa] not in set(Ls.values())]
    ps, pt = np.array(others).T
    eye = np.linalg.norm(t.V[Lt["right_eye_outer"]] - t.V[Lt["left_eye_outer"]])
    names = sorted(Ls)
    base = closest_point_baseline(s.V[ps], t.V, t.F, s.V[[Ls[n] for n in names]], t.V[[Lt[n] for n in names]])
    ours = np.linalg.norm(reg.positions[ps] - t.V[pt], axis=1).mean() / eye
    return float(ours), float(np.linalg.norm(base - t.V[pt], axis=1).mean() / eye)


def test_bare_face_onto_one_with_a_neck_is_mapped_back_and_inverted(monkeypatch):
    # The Surrey face has no neck or ears; ICT's face has. With the unmatched parts on
    # the target, unmatched="free" maps ICT onto the Surrey face with them freed and
    # inverts that: the 43 unconstrained ibug points then land within 1.25x the
    # closest-point error (measured 1.21x; the plain extremal map 2.36x), landmarks
    # exact, no source triangle flipped.
    require_data()
    import importlib
    from helpers import shared_landmarks

    reg_mod = importlib.import_module("solver.register")  # the module: solver.register is also the function

    s, t = shared_mesh("sfm/sfm_mean.obj"), shared_mesh("ict/ict_neutral_face.obj")
    Ls, Lt = shared_landmarks("sfm/sfm_mean.obj"), shared_landmarks("ict/ict_neutral_face.obj")
    reg = reg_mod.register(s.V, s.F, t.V, t.F, Ls, Lt, method="teichmuller")
    sm = reg.summary
    assert sm["inverted"] and sm["unmatched_faces"] == 0 and sm["unmatched_target_faces"] > 0.1 * len(t.F)
    assert sm["flipped_faces"] == 0 and sm["landmark_error_relative"] <= LANDMARK_REL and sm["converged"]
    ours, baseline = _ibug_error(reg, s, t, "sfm", "ict", Ls, Lt)
    plain = _plain_extremal("sfm/sfm_mean.obj", "ict/ict_neutral_face.obj")
    assert not plain.summary["inverted"]
    assert ours <= 1.25 * baseline and ours < 0.7 * _ibug_error(plain, s, t, "sfm", "ict", Ls, Lt)[0]
    # had the inverse folded a source triangle, the forward map is made instead, freeing
    # nothing: the plain extremal map
    monkeypatch.setattr(reg_mod, "_inverse_ok", lambda *a: False)
    back = reg_mod.register(s.V, s.F, t.V, t.F, Ls, Lt, method="teichmuller")
    assert not back.summary["inverted"] and back.summary["unmatched_target_faces"] == 0
    assert np.allclose(back.disk_map, plain.disk_map, atol=1e-9)


def test_source_face_points_keep_the_forward_map():
    # a source landmark inside a face would not stay exact through the inversion
    require_data()
    from helpers import shared_landmarks
    from solver.landmarks import FacePoint
    from solver.register import register

    s, t = shared_mesh("sfm/sfm_mean.obj"), shared_mesh("ict/ict_neutral_face.obj")
    Ls, Lt = shared_landmarks("sfm/sfm_mean.obj"), shared_landmarks("ict/ict_neutral_face.obj")
    v = Ls["nose_tip"]
    f = int(np.flatnonzero((s.F == v).any(axis=1))[0])
    bary = np.array([0.6, 0.2, 0.2])
    Ls = {**Ls, "nose_tip": FacePoint(f, tuple(bary))}
    reg = register(s.V, s.F, t.V, t.F, Ls, Lt)
    assert not reg.summary["inverted"] and reg.summary["unmatched_target_faces"] == 0
    assert reg.summary["flipped_faces"] == 0 and reg.summary["landmark_error_relative"] <= LANDMARK_REL


def test_register_with_face_point_landmarks_is_exact_there():
    from solver.landmarks import FacePoint
    from solver.register import register

    (V_s, F_s, _, L_s), (V_t, F_t, uv_t, L_t) = _demo_pair()
    L_s, L_t = dict(L_s), dict(L_t)
    fs = int(np.argwhere((F_s == L_s["nose_tip"]).any(axis=1))[0][0])
    L_s["nose_tip"] = FacePoint(fs, (0.2, 0.3, 0.5))
    ft = int(np.argwhere((F_t == L_t["mouth_left"]).any(axis=1))[0][0])
    L_t["mouth_left"] = FacePoint(ft, (0.3, 0.3, 0.4))
    reg = register(V_s, F_s, V_t, F_t, L_s, L_t, uv_t=uv_t)
    s = reg.summary
    assert s["flipped_faces"] == 0
    assert s["landmark_error_relative"] <= LANDMARK_REL
    # Independently: f at the source face point, located in the target disk, lifted to 3D.
    fp = np.einsum("j,jk->k", np.array([0.2, 0.3, 0.5]), reg.disk_map[F_s[fs]])
    face, bary, _ = locate_points(reg.target_disk, F_t, fp[None])
    hit = transfer_positions(V_t, F_t, face, bary)[0]
    assert np.linalg.norm(hit - V_t[L_t["nose_tip"]]) <= LANDMARK_REL * _diag(V_t)
    target_mouth = np.einsum("j,jk->k", np.array([0.3, 0.3, 0.4]), V_t[F_t[ft]])
    assert np.linalg.norm(reg.positions[L_s["mouth_left"]] - target_mouth) <= LANDMARK_REL * _diag(V_t)


def test_auto_workers_only_where_forking_is_safe(monkeypatch):
    import importlib
    import threading

    register_module = importlib.import_module("solver.register")
    worker = importlib.import_module("solver.worker")
    big = np.zeros((register_module.PARALLEL_MIN_FACES, 3), dtype=np.int64)
    small = big[:10]
    monkeypatch.setattr(worker.sys, "platform", "linux")
    monkeypatch.setattr(worker.os, "cpu_count", lambda: 2)
    monkeypatch.delitem(worker.sys.modules, "bpy", raising=False)
    assert register_module._use_worker("auto", big, big)
    assert not register_module._use_worker("auto", big, small)
    assert not register_module._use_worker(1, big, big)
    assert register_module._use_worker(2, small, small)
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert not register_module._use_worker("auto", big, big)  # another thread runs
    finally:
        stop.set()
        other.join()
    monkeypatch.setattr(worker.os, "cpu_count", lambda: 1)
    assert not register_module._use_worker("auto", big, big)
    monkeypatch.setattr(worker.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(worker.sys, "platform", "darwin")
    assert not register_module._use_worker("auto", big, big)
