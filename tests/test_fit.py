"""The fit method (solver.fit; docs/math.md section 11), on generated meshes.

A bumpy disk and the same disk with its bumps moved by a known smooth map (vertex i is
vertex i): the fit finds that correspondence where the Teichmueller map, which sees only
the landmarks and the conformal structure, does not; every map it passes through is
fold-free and landmark-exact; its data term falls level by level. Also the closest points
the fit reads and the pulled linear Beltrami solve it projects with.
"""

import sys
import time
from functools import lru_cache

import numpy as np
import pytest

from disk_meshes import planar_disk
from tolerances import FIT_AFFINE, FIT_GAIN, FIT_RECOVERY, LANDMARK_REL

from solver.beltrami_coefficient import signed_areas
from solver.boundary_loop import boundary_loop
from solver.closest_points import ClosestPoints, closest_point_barycentric
from solver.fit import MAX_MU, MU_SLACK, PROJECTED, FitSolver, TemplateChain, template_steps
from solver.linear_beltrami_solver import LinearBeltramiSolver
from solver.register import register
from solver.tolerances import LANDMARK_DISK

fit_module = sys.modules["solver.fit"]  # the module (``solver.fit`` is also the function of that name)

_BUMPS = ((0.3, 0.2, 0.25), (-0.35, 0.1, 0.2), (0.0, -0.4, 0.22), (0.1, 0.45, 0.18))
_LANDMARKS = ((0.3, 0.2), (-0.35, 0.1), (0.0, -0.4), (0.1, 0.45), (-0.5, -0.4), (0.55, -0.3))


def _height(x, y):
    return sum(0.25 * np.exp(-((x - a) ** 2 + (y - b) ** 2) / s ** 2) for a, b, s in _BUMPS)


@lru_cache(maxsize=None)
def bumpy_pair(faces=1500, amp=0.15):
    """(V_s, V_t, F, landmarks): a bumpy disk and the same surface with every vertex (and
    so every bump) carried by the smooth map ``(x, y) + amp (sin(pi y), 0.8 sin(pi x)) (1 - r^2)``
    of the disk onto itself; vertex i of the target is the true partner of vertex i."""
    uv, F = planar_disk(faces, seed=1)
    x, y = uv[:, 0], uv[:, 1]
    damp = 1 - x * x - y * y
    V_s = np.column_stack([x, y, _height(x, y)])
    V_t = np.column_stack([x + amp * np.sin(np.pi * y) * damp, y + 0.8 * amp * np.sin(np.pi * x) * damp, _height(x, y)])
    landmarks = {f"l{k}": int(np.argmin(np.linalg.norm(uv - p, axis=1))) for k, p in enumerate(_LANDMARKS)}
    return V_s, V_t, F, landmarks


@lru_cache(maxsize=None)
def _registration(method):
    V_s, V_t, F, L = bumpy_pair()
    return register(V_s, F, V_t, F, L, L, method=method)


def _mean_edge(V, F):
    return float(np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1).mean())


def test_fit_recovers_a_known_smooth_deformation_the_teichmueller_map_misses():
    V_s, V_t, F, L = bumpy_pair()
    h = _mean_edge(V_s, F)
    err = {m: float(np.linalg.norm(_registration(m).positions - V_t, axis=1).mean()) / h
           for m in ("fit", "teichmuller")}
    assert err["fit"] <= FIT_RECOVERY, err
    assert err["fit"] <= FIT_GAIN * err["teichmuller"], err
    s = _registration("fit").summary
    assert s["method"] == "fit" and s["flipped_faces"] == 0
    assert s["landmark_error_relative"] <= LANDMARK_REL
    assert s["surface_folds"] <= _registration("teichmuller").summary["surface_folds"]


def test_fit_follows_an_affine_change_of_the_whole_surface():
    # the template's smoothing resists bending, not a global stretch and shear: the rim of
    # the disk lands where the affine map sends it, far from the landmarks
    V_s, _, F, L = bumpy_pair()
    A = np.array([[1.5, 0.3, 0.0], [-0.1, 0.8, 0.05], [0.0, 0.1, 1.2]])
    V_t = V_s @ A.T + np.array([0.3, -0.2, 0.1])
    h = _mean_edge(V_s, F)
    err = {m: float(np.linalg.norm(register(V_s, F, V_t, F, L, L, method=m).positions - V_t, axis=1).mean()) / h
           for m in ("fit", "teichmuller")}
    assert err["fit"] <= FIT_AFFINE and err["fit"] <= 0.25 * err["teichmuller"], err


def test_summary_reports_every_level_of_the_fit():
    s = _registration("fit").summary
    levels = s["fit_levels"]
    projected = [i + 1 for i, on in enumerate(PROJECTED) if on]
    assert [lv["level"] for lv in levels] == projected and len(levels) >= 2 and projected[-1] == len(PROJECTED)
    for lv in levels:
        assert {"points", "smoothing", "residual", "template_distance", "trusted", "mu_mean", "mu_max",
                "accepted"} <= set(lv)
        assert 0 < lv["mu_mean"] <= lv["mu_max"] <= MAX_MU + MU_SLACK and 0 < lv["trusted"] <= 1
    assert [lv["smoothing"] for lv in levels] == sorted((lv["smoothing"] for lv in levels), reverse=True)
    assert "fit" in s["seconds"] and s["seconds"]["teichmuller"] > 0


def test_the_data_term_falls_level_by_level():
    levels = _registration("fit").summary["fit_levels"]
    dist = [lv["template_distance"] for lv in levels]
    res = [lv["residual"] for lv in levels]
    assert all(b < a for a, b in zip(dist, dist[1:])), dist  # the template reaches the target
    assert all(b < a for a, b in zip(res, res[1:])), res  # and the map follows the template


def test_every_map_of_the_fit_is_fold_free_and_landmark_exact():
    V_s, V_t, F, L = bumpy_pair(faces=800)
    teich = register(V_s, F, V_t, F, L, L, method="teichmuller")
    b = [L[k] for k in teich.landmark_names]
    solver = FitSolver(V_s, F, V_t, F, teich.source_disk, teich.target_disk, b, b, teich.disk_map)
    q = teich.target_disk[b]
    bnd = boundary_loop(F)
    gen, states = solver.iterate(), 0
    while True:
        try:
            st = next(gen)
        except StopIteration as stop:
            result = stop.value
            break
        states += 1
        assert np.all(signed_areas(st.w, F) > 0)
        assert np.abs(np.linalg.norm(st.w[bnd], axis=1) - 1).max() < 1e-12
        assert np.abs(st.w[b] - q).max() <= LANDMARK_DISK
    assert states >= len(solver.chain.layers) and np.all(signed_areas(result.w, F) > 0)
    assert np.abs(result.mu).max() <= MAX_MU + MU_SLACK
    assert not np.array_equal(result.w, teich.disk_map)  # it did move


def test_fit_of_a_surface_onto_itself_stays_the_identity():
    V_s, _, F, L = bumpy_pair()
    reg = register(V_s, F, V_s, F, L, L, method="fit")
    err = np.linalg.norm(reg.positions - V_s, axis=1)
    assert err.mean() <= 0.05 * _mean_edge(V_s, F) and reg.summary["flipped_faces"] == 0


# --- what the fit reads -----------------------------------------------------------------


def test_closest_point_barycentric_matches_a_dense_search():
    rng = np.random.default_rng(3)
    A, B, C = (rng.normal(size=(400, 3)) for _ in range(3))
    P = rng.normal(size=(400, 3)) * 2
    bary = closest_point_barycentric(P, A, B, C)
    assert np.all(bary >= 0) and np.allclose(bary.sum(axis=1), 1)
    best = np.linalg.norm(np.einsum("ij,ijk->ik", bary, np.stack([A, B, C], axis=1)) - P, axis=1)
    s = np.linspace(0, 1, 61)
    u, v = np.meshgrid(s, s)
    keep = (u + v) <= 1
    u, v = u[keep], v[keep]
    grid = A[:, None] + u[None, :, None] * (B - A)[:, None] + v[None, :, None] * (C - A)[:, None]
    dense = np.linalg.norm(grid - P[:, None], axis=2).min(axis=1)
    assert np.all(best <= dense + 1e-12)
    assert np.all(dense - best <= 0.03 * np.linalg.norm(B - A, axis=1).max())


def test_closest_points_on_a_mesh_match_brute_force_near_it():
    V_s, _, F, _ = bumpy_pair()
    rng = np.random.default_rng(4)
    h = _mean_edge(V_s, F)
    Q = V_s[rng.integers(0, len(V_s), 300)] + rng.normal(0, 0.5 * h, (300, 3))
    face, bary, dist = ClosestPoints(V_s, F).query(Q)
    T = V_s[F]
    allb = closest_point_barycentric(np.repeat(Q, len(F), axis=0), np.tile(T[:, 0], (len(Q), 1)),
                                     np.tile(T[:, 1], (len(Q), 1)), np.tile(T[:, 2], (len(Q), 1)))
    alld = np.linalg.norm(np.einsum("ij,ijk->ik", allb, np.tile(T, (len(Q), 1, 1))) - np.repeat(Q, len(F), axis=0),
                          axis=1).reshape(len(Q), len(F))
    assert np.allclose(dist, alld.min(axis=1), atol=1e-12)
    assert np.allclose(np.linalg.norm(np.einsum("ij,ijk->ik", bary, T[face]) - Q, axis=1), dist)


def test_pulled_beltrami_solve_between_the_map_and_its_targets():
    uv, F = planar_disk(1500, seed=2)
    S = LinearBeltramiSolver(uv, F)
    b = np.array([int(np.argmin(np.linalg.norm(uv - p, axis=1))) for p in ((0.3, 0.1), (-0.2, -0.3), (0.0, 0.4))])
    bnd = boundary_loop(F)
    mu = np.zeros(len(F), complex)
    plain, _ = S.slide_step(mu, b, uv[b], uv.copy(), bnd)
    # no weight: the plain map; targets on the map itself: the same map
    zero, _ = S.slide_step(mu, b, uv[b], uv.copy(), bnd, pull=(np.zeros(len(uv)), uv + 0.1))
    same, _ = S.slide_step(mu, b, uv[b], uv.copy(), bnd, pull=(np.ones(len(uv)), plain))
    assert np.abs(zero - plain).max() < 1e-6 and np.abs(same - plain).max() < 1e-6
    # heavy weights: the map follows its targets (a smooth fold-free map with the same landmarks)
    z = uv[:, 0] + 1j * uv[:, 1]
    t = z + 0.05 * (1 - np.abs(z) ** 2) * np.sin(3 * z.real)
    t = np.column_stack([t.real, t.imag])
    t[b] = uv[b]
    follow, _ = S.slide_step(mu, b, uv[b], uv.copy(), bnd, pull=(np.full(len(uv), 1e4), t))
    inside = np.setdiff1d(np.arange(len(uv)), bnd)
    assert np.abs(follow[inside] - t[inside]).max() < 1e-2 < np.abs(plain[inside] - t[inside]).max()
    with pytest.raises(ValueError, match="pull must be"):
        S.solve(mu, b, uv[b], pull=(-np.ones(len(uv)), t))


def test_register_reports_the_fit_as_its_own_stage():
    V_s, V_t, F, L = bumpy_pair(faces=800)
    states = []
    register(V_s, F, V_t, F, L, L, callback=states.append)  # 'fit' is the default
    stages = [p.stage for p in states]
    order = [st for i, st in enumerate(stages) if i == 0 or stages[i - 1] != st]
    assert order == ["validate", "topology", "focus", "source_disk", "target_disk", "align", "teichmuller",
                     "fit", "correspondence", "unfold", "transfer", "carry", "done"]
    fr = [p.fraction for p in states]
    assert all(0 <= f <= 1 for f in fr) and all(b >= a for a, b in zip(fr, fr[1:]))
    assert any(p.iteration for p in states if p.stage == "fit")


# --- the template chain in a worker process ---------------------------------------------

_FORKS = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forks a worker (Linux)")


def _started(monkeypatch):
    """The functions register starts in worker processes, recorded as it starts them."""
    from solver import worker

    started = []
    for name in ("start", "start_iter"):
        real = getattr(worker, name)
        monkeypatch.setattr(worker, name, lambda fn, *a, real=real: started.append(fn) or real(fn, *a))
    return started


@_FORKS
def test_the_template_chain_in_a_worker_gives_the_serial_registration(monkeypatch):
    V_s, V_t, F, L = bumpy_pair(faces=800)
    serial = register(V_s, F, V_t, F, L, L, workers=1)
    started = _started(monkeypatch)
    forked = register(V_s, F, V_t, F, L, L, workers=2)
    assert template_steps in started  # the chain ran in a worker, not here
    arrays = [k for k, v in serial._asdict().items() if isinstance(v, np.ndarray)]
    assert {"positions", "disk_map", "mu", "target_face"} <= set(arrays)
    for k in arrays:
        assert np.array_equal(getattr(forked, k), getattr(serial, k), equal_nan=True), k
    assert forked.summary["fit_levels"] == serial.summary["fit_levels"]


@_FORKS
def test_an_error_in_the_template_chain_reaches_the_caller_and_no_worker_outlives_the_run(monkeypatch):
    import multiprocessing

    from solver.errors import SolveError
    from solver.register import iter_register

    V_s, V_t, F, L = bumpy_pair(faces=800)
    started = _started(monkeypatch)
    real = TemplateChain._layer
    monkeypatch.setattr(TemplateChain, "_layer", lambda self, share: (_ for _ in ()).throw(
        SolveError(f"template layer {share} failed")))
    for workers in (1, 2):  # the same message from this process and from the worker
        with pytest.raises(SolveError, match=r"^template layer 0.3 failed$"):
            register(V_s, F, V_t, F, L, L, workers=workers)
        assert multiprocessing.active_children() == []
    assert started.count(template_steps) == 1
    # a run abandoned while the chain still runs (here: would run for a minute) ends its worker
    monkeypatch.setattr(TemplateChain, "_layer", lambda self, share: time.sleep(60) or real(self, share))
    gen = iter_register(V_s, F, V_t, F, L, L, workers=2)
    while next(gen).stage != "teichmuller":
        pass
    assert started.count(template_steps) == 2 and len(multiprocessing.active_children()) == 1
    t0 = time.perf_counter()
    gen.close()
    assert multiprocessing.active_children() == [] and time.perf_counter() - t0 < 30


def test_folds_near_some_faces_are_those_the_full_count_finds_there():
    from solver.fit import WATCH_RINGS

    V_s, V_t, F, L = bumpy_pair(faces=800)
    teich = register(V_s, F, V_t, F, L, L, method="teichmuller")
    b = [L[k] for k in teich.landmark_names]
    solver = FitSolver(V_s, F, V_t, F, teich.source_disk, teich.target_disk, b, b, teich.disk_map)
    rng = np.random.default_rng(5)
    inner = np.ones(len(V_s), bool)
    inner[boundary_loop(F)] = False
    hint = solver._located.copy()
    counted = 0
    for scale in (0.02, 0.05, 0.1):
        w = teich.disk_map.copy()
        w[inner] += scale * rng.standard_normal((int(inner.sum()), 2))  # folds, in the disk and on the surface
        start = solver._located.copy()
        folds = solver._surface_folds(w, hint)[0]
        for k in (1, 5, 40):
            faces = np.zeros(len(F), bool)
            faces[rng.choice(len(F), k, replace=False)] = True
            solver._located = start.copy()
            near = solver._folds_near(w, hint, faces)
            assert near == int(folds[solver._grow(faces, WATCH_RINGS)].sum())
            assert near <= int(folds.sum())
            counted += near
    assert counted > 0  # the maps do fold where it looked


def _peninsula():
    """A planar mesh of the rectangle [0,4]x[0,1] with a narrow peninsula [1.8,2.2]x[1,3]
    on top: its boundary runs up the peninsula's right side (x = 2.2) and down its left
    side (x = 1.8), 0.4 apart."""
    from scipy.spatial import Delaunay

    g = np.mgrid[0:4.001:0.1, 0:3.001:0.1].reshape(2, -1).T
    P = g[(g[:, 1] <= 1.0 + 1e-9) | ((g[:, 0] >= 1.8 - 1e-9) & (g[:, 0] <= 2.2 + 1e-9))]
    F = Delaunay(P).simplices.astype(np.int64)
    c = P[F].mean(axis=1)
    F = F[(c[:, 1] <= 1.0) | ((c[:, 0] >= 1.8) & (c[:, 0] <= 2.2))]
    Z = P[F]
    flip = np.cross(Z[:, 1] - Z[:, 0], Z[:, 2] - Z[:, 0]) < 0
    F[flip] = F[flip][:, [0, 2, 1]]
    return np.column_stack([P, np.zeros(len(P))]), F


def test_the_rim_is_matched_to_the_stretch_of_the_targets_rim_running_its_way(monkeypatch):
    # a template rim running up the peninsula, nearer its left side (which runs down):
    # the closest point of the target's rim is on the wrong side, the rim's direction
    # picks the right one (docs/math.md section 11)
    V_t, F_t = _peninsula()
    assert len(boundary_loop(F_t)) > 0
    solver = TemplateChain.__new__(TemplateChain)
    solver.V_t, solver.F_t, solver.radius = V_t, F_t, 1.0
    solver._setup_target(None)
    y = np.linspace(1.6, 2.4, 9)
    Q = np.column_stack([np.full_like(y, 1.95), y, np.zeros_like(y)])
    P, N = solver._rim_points(Q, np.arange(len(Q)))
    # (a rim is a closed loop: the ends of this open piece take their direction from each other)
    assert np.allclose(P[1:-1, 0], 2.2, atol=1e-9), P
    assert np.allclose(np.abs(N[:, 2]), 1.0)
    # matched one way only, each point goes straight across (with the target's rim vertices
    # drawing it too, this short piece is drawn along the side it covers: the next test)
    monkeypatch.setattr(fit_module, "RIM_PUSH", 0.0)
    P, _ = solver._rim_points(Q, np.arange(len(Q)))
    assert np.allclose(P[1:-1, 0], 2.2, atol=1e-9), P
    assert np.allclose(P[1:-1, 1], y[1:-1], atol=0.05), P
    # its closest points lie on the left side
    assert np.allclose(solver.rim_t.query(Q)[2][:, 0], 1.8)


def test_the_targets_rim_vertices_draw_the_template_rim_points_nearest_them(monkeypatch):
    # a template rim running along the rectangle's outline, straight across the foot of the
    # target's peninsula: matched one way, every point goes to the nearest stretch of the
    # target's rim running its way and none onto the peninsula's sides; matched both ways,
    # the sides' vertices near the foot draw the template rim points nearest them up onto
    # them (docs/math.md section 11)
    V_t, F_t = _peninsula()
    solver = TemplateChain.__new__(TemplateChain)
    solver.V_t, solver.F_t, solver.radius = V_t, F_t, 1.0
    solver._setup_target(None)
    e = 0.05  # the outline counter-clockwise, as the target's loop runs
    outline = np.vstack([np.column_stack([np.arange(0, 4, e), np.zeros(80)]),
                         np.column_stack([np.full(20, 4.0), np.arange(0, 1, e)]),
                         np.column_stack([np.arange(4, 0, -e), np.ones(80)]),
                         np.column_stack([np.zeros(20), np.arange(1, 0, -e)])])
    Q = np.column_stack([outline, np.zeros(len(outline))])
    P_both, _ = solver._rim_points(Q, np.arange(len(Q)))
    monkeypatch.setattr(fit_module, "RIM_PUSH", 0.0)
    P_one, _ = solver._rim_points(Q, np.arange(len(Q)))
    on_sides = lambda P: (P[:, 1] > 1.05) & (np.abs(np.abs(P[:, 0] - 2.0) - 0.2) < 1e-9)
    assert on_sides(P_both).any() and not on_sides(P_one).any(), (P_both[P_both[:, 1] > 1], P_one[P_one[:, 1] > 1])
    # every matched point is on the target's rim; the rest of the outline stays where it is
    assert np.allclose(solver.rim_t.query(P_both)[2], P_both, atol=1e-12)
    far = np.abs(Q[:, 0] - 2.0) > 0.6
    assert np.allclose(P_both[far], P_one[far], atol=0.06)


def test_the_maps_rim_is_pulled_where_the_templates_rim_meets_the_targets():
    # a planar disk onto itself, the template turned by 0.05 radians: the projection sends
    # each rim vertex to the circle at the angle where the template's rim meets the
    # target's (the closest point of the surface is on a boundary face, never trusted),
    # and trusts it (docs/math.md section 11)
    uv, F = planar_disk(faces=800, seed=2)
    V = np.column_stack([uv, np.zeros(len(uv))])
    b = [int(np.argmin(np.linalg.norm(uv - p, axis=1))) for p in ((0.3, 0.1), (-0.3, 0.1), (0.0, -0.3))]
    solver = FitSolver(V, F, V, F, uv, uv, b, b, uv)
    a = 0.05
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    trusted = np.zeros(len(V), bool)
    t = solver._rim_targets(V @ R.T, uv.copy(), trusted, 0.01)
    bnd = solver.bnd
    inner = np.setdiff1d(np.arange(len(V)), bnd)
    assert trusted[bnd].all() and not trusted[inner].any()
    assert np.allclose(t[inner], uv[inner])
    assert np.allclose(np.linalg.norm(t[bnd], axis=1), 1.0)
    turn = np.angle((t[bnd] @ [1, 1j]) / (uv[bnd] @ [1, 1j]))
    assert np.allclose(turn, a, atol=1e-3), turn
    # a template rim farther than the limit from the target's is not pulled
    trusted[:] = False
    solver._rim_targets(1.2 * V, uv.copy(), trusted, 0.01)
    assert not trusted.any()
