"""The benchmark's measures of any method's result (benchmarks/pairs.py).

On generated flat disks with known answers (a fold across a line covers a known share of
the target twice and flips the triangles past it; collapsed vertices make degenerate
triangles), and on a shared pair, where they must agree with the registration's own
summary: the flipped count is ``summary['surface_folds']`` and our one-to-one map covers
nothing twice.
"""

import sys

import numpy as np
import pytest

from helpers import DATA, REPO, disk_mesh

sys.path.insert(0, str(REPO / "benchmarks"))
import pairs  # noqa: E402

needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"shared test data not found at {DATA}")


def _measures(V, F, P, uv=None):
    """flipped, degenerate, covered twice of result P on the flat target (V, F)."""
    uv = V[:, :2] if uv is None else uv  # a flat disk inside [-1, 1]^2 is its own parametrisation
    face, bary, _ = pairs.project(V, F, P)
    return (pairs.flipped_triangles(F, V, F, uv, face, bary, P), pairs.degenerate_triangles(F, P),
            pairs.covered_twice(F, V, F, uv, face, bary, grid=1024))


def test_identity_result_has_no_flips_no_degenerate_triangles_and_covers_once():
    V, F = disk_mesh(n_rings=8, jitter=0.2)
    assert _measures(V, F, V.copy()) == (0, 0, 0.0)


def test_a_fold_along_a_row_of_edges_covers_the_folded_share_twice_and_flips_what_it_turns_over():
    R = 16
    V, F = disk_mesh(n_rings=R)  # hexagon of circumradius 1, corners at (+-1, 0), rows of edges along x
    b = np.sqrt(3) / 2 * (R // 2) / R  # the row at half the hexagon's height
    P = V.copy()
    P[:, 1] = np.where(V[:, 1] > b, 2 * b - V[:, 1], V[:, 1])
    flipped, degenerate, twice = _measures(V, F, P)
    # The part above y = b (a trapezoid, 5/24 of the hexagon) is laid back onto the part below.
    assert abs(twice - 5 / 24) < 2e-3
    above = np.all(V[F, 1] >= b - 1e-12, axis=1)
    assert flipped == int(above.sum()) > 0
    assert degenerate == 0


def test_collapsed_vertices_make_exactly_the_triangles_that_lose_an_edge_degenerate():
    V, F = disk_mesh(n_rings=6)
    P = V.copy()
    P[[0, 1, 2]] = P[0]  # the centre and two neighbours on one point
    lost = np.array([len(set(f) & {0, 1, 2}) >= 2 for f in F])
    assert pairs.degenerate_triangles(F, P) == int(lost.sum()) > 0


def test_landmark_error_is_relative_to_the_target_diagonal():
    V, F = disk_mesh(n_rings=3)
    mesh = type("M", (), {"V": V, "F": F})
    pair = pairs.LoadedPair("flat", mesh, mesh, {"a": 0, "b": 5}, {"a": 0, "b": 5}, np.arange(3), np.arange(3), 1.0)
    P = V.copy()
    P[5] += [0.3, 0.4, 0.0]
    diag = np.linalg.norm(V.max(axis=0) - V.min(axis=0))
    assert pairs.landmark_error(pair, P) == pytest.approx(0.5 / diag)


def test_a_triangle_collapsed_past_its_edge_is_degenerate_not_flipped():
    """A vertex pushed a hair past its neighbour: the two triangles on that edge turn over
    with areas of 1e-10 of the mean, noise rather than a fold; the benchmark counts them as
    degenerate only (it counted them as flipped too, before)."""
    V, F = disk_mesh(n_rings=6)
    v = 0  # the centre; u, a neighbour
    u = int(next(x for f in F if v in f for x in f if x != v))
    P = V.copy()
    P[v] = V[u] + 1e-10 * (V[u] - V[v])
    flipped, degenerate, _ = _measures(V, F, P)
    assert (flipped, degenerate) == (0, 2)


@needs_data
@pytest.mark.parametrize("name, method", [("sfm_identity", "teichmuller"), ("sfm_identity", "harmonic"),
                                          ("sfm_ict", "fit")])  # sfm_ict: a corner on a crease vertex
def test_on_a_shared_pair_flips_are_the_registrations_surface_folds_and_nothing_is_covered_twice(name, method):
    import solver

    pair = pairs.load_pair(name)
    s, t = pair.source, pair.target
    reg = solver.register(s.V, s.F, t.V, t.F, pair.landmarks_s, pair.landmarks_t, method=method, workers=1)
    uv_t = solver.disk_conformal_map(t.V, t.F)
    q = pairs.quality(pair, reg.positions, uv_t)
    assert q["flipped"] == reg.summary["surface_folds"]
    # One-to-one in the disk: image triangles do not overlap, so no cell centre lies
    # strictly inside two of them (0 exactly; the tolerance allows for source vertices
    # snapped onto the target disk's boundary polygon).
    assert q["covered_twice"] <= 1e-4
    assert q["degenerate"] == 0
    assert q["landmark_error"] <= 1e-9
    assert q["off_surface"] <= 1e-9
    # and the scoring sees the same morph the summary describes
    assert q["landmark_error"] == pytest.approx(reg.summary["landmark_error_relative"], abs=1e-12)


def test_closest_points_with_a_few_long_fan_faces_match_brute_force():
    from register_baseline import closest_point_on_triangles, closest_points

    V, F = disk_mesh(n_rings=10, z=lambda x, y: 0.2 * np.sin(3 * x) * np.cos(2 * y))
    # a fan of long triangles hanging off the rim (radius far above the median: tested whole)
    hub = len(V)
    V = np.vstack([V, [[0.0, 0.0, -1.5]]])
    rim = np.arange(len(V) - 1 - 60, len(V) - 1)
    F = np.vstack([F, np.stack([rim[:-1], rim[1:], np.full(len(rim) - 1, hub)], axis=1)])
    Q = np.random.default_rng(1).uniform(-1.3, 1.3, (400, 3))
    P, face, dist = closest_points(V, F, Q)
    T = V[F]
    allp = closest_point_on_triangles(np.broadcast_to(Q[:, None], (len(Q), len(F), 3)),
                                      T[None, :, 0], T[None, :, 1], T[None, :, 2])
    d = np.linalg.norm(allp - Q[:, None], axis=2)
    assert np.allclose(dist, d.min(axis=1), atol=1e-12)
    assert np.allclose(np.linalg.norm(P - Q, axis=1), dist, atol=1e-12)
    assert np.any(face >= len(F) - len(rim) + 1)  # some points are closest to the fan


@needs_data
def test_ibug_points_of_each_face_set_and_the_mediapipe_pair():
    import json

    common = json.loads((DATA / "ict_sfm_ibug_common.json").read_text())["pairs"]
    ict, sfm = pairs.ibug_points("ict/ict_neutral_face.obj"), pairs.ibug_points("sfm/sfm_mean.obj")
    assert len(ict) == 68 and len(sfm) == 50 and sorted(set(ict) & set(sfm)) == sorted(map(int, common))
    assert all(ict[int(k)] == v["ict"] and sfm[int(k)] == v["sfm"] for k, v in common.items())
    assert pairs.ibug_points("scans/lps_face_R2.5.obj") == {}
    # MediaPipe's six lip points: the four midline ones on its mirror plane, from top to
    # bottom upper lip, its inner edge, the lower lip's inner edge, the lower lip; the inner
    # corners mirrored, inside the outer corners (the landmarks) and on the mouth's line.
    pair = pairs.load_pair("ict_mediapipe")
    mp, L = pair.target.V, pair.landmarks_t
    ids = pairs.MEDIAPIPE_IBUG
    mid = mp[[ids[52], ids[63], ids[67], ids[58]]]
    assert np.all(mid[:, 0] == 0.0) and np.all(np.diff(mid[:, 1]) < 0)
    right, left = mp[ids[61]], mp[ids[65]]
    assert right[0] == -left[0] and mp[L["mouth_right"]][0] < right[0] < 0
    assert abs(right[1] - mp[L["mouth_right"]][1]) < 0.2 * abs(mid[0, 1] - mid[3, 1])
    # scored: the six, less none (none is a landmark), against ICT's same six
    assert len(pair.scored_t) == 6 and set(pair.scored_t) == set(ids.values())
    assert list(pair.scored_s) == [ict[k] for k in sorted(ids)]
