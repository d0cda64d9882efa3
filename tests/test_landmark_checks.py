"""The mistakes users make with landmarks (solver.landmark_checks): each named, with what to
do, at the validate stage, before any disk map, instead of a staged landmark map giving up
after 12-16 s; a landmark marked past two others named once the disk maps are made; and
sets without a mistake (the seven landmarks and the 50 shared ibug points on every
benchmark pair) pass."""

import importlib
import json
import sys

import numpy as np
import pytest

from helpers import REPO, DATA, disk_mesh, require_data, write_obj

from solver import FacePoint, iter_register
from solver.errors import LandmarkError, SolveError
from solver.landmarks import landmark_positions

sys.path.insert(0, str(REPO / "benchmarks"))
import pairs  # noqa: E402

MIRROR = {"right_eye_outer": "left_eye_outer", "left_eye_outer": "right_eye_outer",
          "right_eye_inner": "left_eye_inner", "left_eye_inner": "right_eye_inner",
          "mouth_right": "mouth_left", "mouth_left": "mouth_right", "nose_tip": "nose_tip"}


def refused_before_the_disk_maps(V_s, F_s, V_t, F_t, L_s, L_t, *words):
    """The run stops with a LandmarkError while validating: no stage after it has started."""
    stages = []
    gen = iter_register(V_s, F_s, V_t, F_t, L_s, L_t, workers=1)
    with pytest.raises(LandmarkError) as e:
        for p in gen:
            stages.append(p.stage)
    assert stages == ["validate"], stages
    for w in words:
        assert w in str(e.value), (w, str(e.value))
    return str(e.value)


@pytest.fixture(scope="module")
def ict():
    require_data()
    return pairs.load_pair("ict_smile")


def test_left_and_right_swapped_on_one_side(ict):
    L_t = {MIRROR[k]: v for k, v in ict.landmarks_t.items()}
    refused_before_the_disk_maps(ict.source.V, ict.source.F, ict.target.V, ict.target.F, ict.landmarks_s,
                                 L_t, "mirrored", "left/right")


def test_two_landmarks_swapped(ict):
    L_t = dict(ict.landmarks_t)
    L_t["mouth_left"], L_t["mouth_right"] = L_t["mouth_right"], L_t["mouth_left"]
    refused_before_the_disk_maps(ict.source.V, ict.source.F, ict.target.V, ict.target.F, ict.landmarks_s,
                                 L_t, "'mouth_right' and 'mouth_left'", "swapped")


@pytest.mark.parametrize("side", ["source", "target"])
def test_one_based_ids_on_one_side(ict, side):
    L_s, L_t = dict(ict.landmarks_s), dict(ict.landmarks_t)
    shifted = {k: v + 1 for k, v in (L_s if side == "source" else L_t).items()}
    L_s, L_t = (shifted, L_t) if side == "source" else (L_s, shifted)
    refused_before_the_disk_maps(ict.source.V, ict.source.F, ict.target.V, ict.target.F, L_s, L_t,
                                 f"the vertex ids of the {side} landmarks look 1-based", "subtract 1")


def test_the_command_line_names_the_files(ict, tmp_path, capsys):
    from solver import cli

    a, b = tmp_path / "face.landmarks.json", tmp_path / "smile.landmarks.json"
    a.write_text(json.dumps(ict.landmarks_s))
    b.write_text(json.dumps({MIRROR[k]: v for k, v in ict.landmarks_t.items()}))
    rc = cli.main(["register", str(DATA / pairs.PAIRS["ict_smile"].source), str(DATA / pairs.PAIRS["ict_smile"].target),
                   "--source-landmarks", str(a), "--target-landmarks", str(b), "--out", str(tmp_path / "R.npz"),
                   "--quiet", "--workers", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "mirrored" in err[0] and str(a) in err[0] and str(b) in err[0]
    assert not (tmp_path / "R.npz").exists()


def test_sets_without_a_mistake_pass():
    from solver.landmark_checks import check_landmark_pairs

    require_data()
    common = json.loads((DATA / "ict_sfm_ibug_common.json").read_text())["pairs"]
    for name, pair in pairs.PAIRS.items():
        p = pairs.load_pair(name)
        names = sorted(p.landmarks_s)
        check_landmark_pairs(names, [p.landmarks_s[n] for n in names], [p.landmarks_t[n] for n in names],
                             p.source.V, p.source.F, p.target.V, p.target.F)
        sa, sb = pair.source.split("/")[0], pair.target.split("/")[0]
        if not {sa, sb} <= {"ict", "sfm"}:
            continue   # the MediaPipe face's six lip points: its mouth is open, ICT's closed
        ks = sorted(common, key=int)
        check_landmark_pairs(ks, [common[k][sa] for k in ks], [common[k][sb] for k in ks],
                             p.source.V, p.source.F, p.target.V, p.target.F)


def _disks():
    V, F = disk_mesh(8, jitter=0.1, seed=1)
    Vt = V.copy()
    Vt[:, 2] = 0.1 * V[:, 0] ** 2
    return V, F, Vt, F, {"a": 0, "b": 40, "c": 60, "d": 100}


def test_landmarks_nearly_on_top_of_each_other_on_one_side():
    V, F, Vt, Ft, L = _disks()
    V = V.copy()
    V[41] = V[40] + 1e-6 * (V[41] - V[40])  # 'e' right next to 'b' on the source only
    refused_before_the_disk_maps(V, F, Vt, Ft, {**L, "e": 41}, {**L, "e": 120},
                                 "'b' and 'e'", "nearly on top of each other on the source", "move one")


def test_a_landmark_inside_a_sliver():
    V, F, Vt, Ft, L = _disks()
    V = V.copy()
    a, b, c = F[7]
    mid = 0.5 * (V[b] + V[c])
    V[a] = mid + 1e-5 * (V[a] - mid)  # face 7 all but flat
    L_s = {**L, "e": FacePoint(7, (0.2, 0.4, 0.4))}
    refused_before_the_disk_maps(V, F, Vt, Ft, L_s, {**L, "e": 5}, "'e'", "face 7", "sliver", "vertex nearby")


def test_a_run_that_cannot_place_its_landmarks_names_them(monkeypatch):
    """When the staged map gives up (the landmark map raising), the message names the
    landmarks whose triangle turns over between the disks and says what to do."""
    V, F, Vt, Ft, L = _disks()
    register_module = importlib.import_module("solver.register")

    def gives_up(*args, **kwargs):
        raise SolveError("could not move the landmarks without folding the map")
        yield  # a generator, as iter_landmark_map

    monkeypatch.setattr(register_module, "iter_landmark_map", gives_up)
    # 'c' and 'd' exchange places on the target: triangles with them turn over
    L_t = {**L, "c": L["d"], "d": L["c"]}
    monkeypatch.setattr(register_module, "check_landmark_pairs", lambda *a, **k: None)
    with pytest.raises(SolveError) as e:
        register_module.register(V, F, Vt, Ft, L, L_t, workers=1)
    msg = str(e.value)
    assert msg.startswith("could not move the landmarks without folding the map: ")
    assert "in conflict" in msg and "'c'" in msg and "'d'" in msg and "remove one" in msg


def test_a_landmark_moved_past_two_others_is_named_before_the_landmark_map(ict, monkeypatch):
    """The nose tip marked at the chin on the target (past the mouth corners): named as in
    conflict once the disk maps are made, without running the staged map (which gave up
    only after 17-25 s); moved 30 % of the way there (turning triangles too, placed with
    max |mu| 0.94) it is not refused."""
    register_module = importlib.import_module("solver.register")
    from solver.landmark_checks import turned_triangles
    from solver.tolerances import LANDMARK_TURN

    def not_run(*args, **kwargs):
        raise AssertionError("the staged landmark map ran")
        yield

    monkeypatch.setattr(register_module, "iter_landmark_map", not_run)
    p = ict
    L_t = {**p.landmarks_t, "nose_tip": 966}  # ICT's chin
    stages = []
    with pytest.raises(SolveError) as e:
        for st in register_module.iter_register(p.source.V, p.source.F, p.target.V, p.target.F, p.landmarks_s,
                                                L_t, workers=1):
            stages.append(st.stage)
    assert stages[-1] == "teichmuller" and "source_disk" in stages
    msg = str(e.value)
    assert msg.startswith("could not move the landmarks without folding the map: the landmarks ")
    assert all(f"'{n}'" in msg for n in ("nose_tip", "mouth_right", "mouth_left")) and "remove one" in msg
    # the same check, on the disks, for a nose tip a third of the way down: turned, but not
    # as far as the limit
    seen = _stop_at_the_landmark_map(monkeypatch, register_module)
    a, b = p.target.V[p.landmarks_t["nose_tip"]], p.target.V[966]
    near = int(np.argmin(np.linalg.norm(p.target.V - (a + 0.3 * (b - a)), axis=1)))
    with pytest.raises(SolveError, match="^stopped"):
        register_module.register(p.source.V, p.source.F, p.target.V, p.target.F, p.landmarks_s,
                                 {**p.landmarks_t, "nose_tip": near}, workers=1)
    _, depth = turned_triangles(*seen["pq"])
    assert len(depth) and 0 < depth.max() < LANDMARK_TURN


def _stop_at_the_landmark_map(monkeypatch, register_module):
    """Replaces register's landmark map by one that records the landmarks in the source's
    disk and their targets (``seen["pq"]``, complex) and stops with SolveError('stopped')."""
    seen = {}

    def stop(uv, F, b, targets, **kwargs):
        seen["pq"] = (landmark_positions(b, uv, F) @ np.array([1, 1j]), np.asarray(targets) @ np.array([1, 1j]))
        raise SolveError("stopped")
        yield

    monkeypatch.setattr(register_module, "iter_landmark_map", stop)
    return seen


def _ibug68(ict_pair_files=("ict/ict_neutral_face.obj", "ict/ict_random01_seed2024.obj")):
    from helpers import shared_mesh

    ids = json.loads((DATA / "ict" / "ict_landmarks.json").read_text())["landmarks68_multipie_0based"]
    s, t = (shared_mesh(f) for f in ict_pair_files)
    return s, t, {str(i): v for i, v in enumerate(ids)}


def test_dense_sets_turn_no_fat_triangle_and_a_swapped_neighbour_is_named(monkeypatch):
    """The 68 ibug points between two ICT identities turn hundreds of nearly collinear
    landmark triangles (eye and lip contours) but none fat in both disks; two neighbours
    swapped on the target ('22' and '23', the brow) pass the validate checks and turn fat
    triangles (spread-relative depth only 0.21, below LANDMARK_TURN): named before the
    staged map, which would give up on them only after its run."""
    require_data()
    register_module = importlib.import_module("solver.register")
    from solver.landmark_checks import turned_shapes, turned_triangles
    from solver.tolerances import LANDMARK_TURN_SHAPE

    s, t, L = _ibug68()
    seen = _stop_at_the_landmark_map(monkeypatch, register_module)
    with pytest.raises(SolveError, match="^stopped"):
        register_module.register(s.V, s.F, t.V, t.F, L, L, workers=1)
    T, _ = turned_triangles(*seen["pq"])
    assert len(T) > 100  # many turn ...
    assert turned_shapes(*seen["pq"], T).max() < 0.5 * LANDMARK_TURN_SHAPE  # ... none fat
    L_t = {**L, "22": L["23"], "23": L["22"]}
    with pytest.raises(SolveError) as e:
        register_module.register(s.V, s.F, t.V, t.F, L, L_t, workers=1)
    msg = str(e.value)
    assert msg.startswith("could not move the landmarks without folding the map: the landmarks ")
    assert "'22'" in msg and "'23'" in msg and "remove one" in msg


def test_turned_shapes():
    from solver.landmark_checks import turned_shapes

    p = np.array([0, 1, 0.5 + 0.866j, 2 + 0.01j])
    T = np.array([[0, 1, 2], [0, 1, 3]])
    shapes = turned_shapes(p, p.conj(), T)  # a mirror image keeps every shape
    assert shapes[0] == pytest.approx(1.0, abs=1e-3)  # equilateral
    assert shapes[1] < 0.02  # nearly collinear
    assert len(turned_shapes(p, p, np.zeros((0, 3), dtype=np.int64))) == 0
