"""Landmark-matching extremal and harmonic maps of the disk: the properties of
docs/math.md section 10 on generated planar disks, a closed-form extremal dilatation, and the
errors for impossible landmarks."""

import numpy as np
import pytest
from scipy.special import ellipk

from disk_meshes import planar_disk
from solver.beltrami_coefficient import beltrami_coefficient
from solver.boundary_loop import boundary_loop
from solver.errors import LandmarkError, OptionError
from solver.landmark_map import LandmarkMapSolver, LandmarkMapState, iter_landmark_map, landmark_map
from solver.moebius import DiskMoebius
from tolerances import (CIRCLE, CONSTANT_SHARE, CONSTANT_SPREAD, CONVEX_AGREE, EXTREMAL_MEDIAN, FLOAT,
                        MOEBIUS_MU)

# seven face-like landmarks (eye corners, nose, mouth corners) and a displaced set
P7 = np.array([-0.35 + 0.3j, -0.12 + 0.28j, 0.12 + 0.28j, 0.35 + 0.3j, 0.0 - 0.05j, -0.2 - 0.35j, 0.2 - 0.35j])
Q7 = np.array([-0.42 + 0.33j, -0.1 + 0.3j, 0.14 + 0.25j, 0.4 + 0.36j, 0.05 - 0.1j, -0.25 - 0.4j, 0.22 - 0.3j])


def _nearest(uv, pts):
    z = uv[:, 0] + 1j * uv[:, 1]
    return np.array([int(np.argmin(np.abs(z - x))) for x in pts])


def _pts(z):
    return np.c_[np.real(z), np.imag(z)]


def _away(F, n, b, rings=2):
    near = np.zeros(n, bool)
    near[b] = True
    for _ in range(rings):
        near[np.unique(F[near[F].any(axis=1)])] = True
    return ~near[F].any(axis=1)


def _check_valid_map(uv, F, r, b, bc):
    bnd = boundary_loop(F)
    assert np.abs(np.linalg.norm(r.w[bnd], axis=1) - 1).max() < CIRCLE
    th = np.angle(r.w[bnd, 0] + 1j * r.w[bnd, 1])
    steps = np.mod(np.diff(np.r_[th, th[0]]), 2 * np.pi)
    assert np.all(steps > 0) and steps.sum() == pytest.approx(2 * np.pi)
    assert np.abs(r.w[b] - bc).max() < FLOAT
    assert np.all(np.abs(r.mu) < 1)
    Z = r.w[F]
    signed = np.cross(Z[:, 1] - Z[:, 0], Z[:, 2] - Z[:, 0]) / 2
    assert np.all(signed > 0)
    # one-to-one onto the disk: image areas add up to the inscribed boundary polygon
    wb = r.w[bnd, 0] + 1j * r.w[bnd, 1]
    poly = 0.5 * np.sum(np.imag(np.conj(wb) * np.roll(wb, -1)))
    assert signed.sum() == pytest.approx(poly, rel=1e-9)


@pytest.fixture(scope="module")
def disk8k():
    return planar_disk(8000, seed=0)


def test_moebius_consistent_landmarks_give_a_conformal_map(disk8k):
    uv, F = disk8k
    b = _nearest(uv, P7[:6])
    z = uv[b, 0] + 1j * uv[b, 1]
    bc = _pts(DiskMoebius(0.2 - 0.1j, 0.4)(z))
    r = landmark_map(uv, F, b, bc)
    _check_valid_map(uv, F, r, b, bc)
    assert np.abs(r.mu).max() <= MOEBIUS_MU


def _two_point_extremal(p, q):
    # Two landmarks in the disk with a free boundary: doubling across the circle gives a
    # sphere with four points, i.e. a rectangular torus; the extremal dilatation is the
    # ratio of the moduli K(1-l)/K(l), l = 4r^2/(1+r^2)^2 for the points +-r that a disk
    # automorphism makes of the pair (r from their pseudo-hyperbolic distance).
    def modulus(a, c):
        d = abs(a - c) / abs(1 - np.conj(a) * c)
        r = (1 - np.sqrt(1 - d * d)) / d
        lam = 4 * r * r / (1 + r * r) ** 2
        return ellipk(1 - lam) / ellipk(lam)

    K = modulus(*q) / modulus(*p)
    K = max(K, 1 / K)
    return (K - 1) / (K + 1)


@pytest.mark.parametrize("p,q", [
    ((0.3, -0.3), (0.5, -0.5)),
    ((0.2 + 0.3j, -0.4 + 0.1j), (0.5 - 0.1j, -0.3 - 0.4j)),
    ((0.1 - 0.2j, 0.4 + 0.4j), (0.0 - 0.3j, 0.2 + 0.2j)),
])
def test_two_landmarks_reach_the_closed_form_extremal_dilatation(disk8k, p, q):
    uv, F = disk8k
    b = _nearest(uv, p)
    z = uv[b, 0] + 1j * uv[b, 1]
    k_exact = _two_point_extremal(z, np.array(q))
    r = landmark_map(uv, F, b, _pts(np.array(q)))
    _check_valid_map(uv, F, r, b, _pts(np.array(q)))
    am = np.abs(r.mu)
    assert np.median(am) == pytest.approx(k_exact, rel=EXTREMAL_MEDIAN)
    assert r.k == pytest.approx(k_exact, rel=EXTREMAL_MEDIAN)


def test_teichmueller_map_has_nearly_constant_modulus():
    uv, F = planar_disk(32000, seed=1)
    b = _nearest(uv, P7)
    r = landmark_map(uv, F, b, _pts(Q7))
    _check_valid_map(uv, F, r, b, _pts(Q7))
    am = np.abs(r.mu)[_away(F, len(uv), b)]
    med = np.median(am)
    assert np.mean(np.abs(am / med - 1) <= CONSTANT_SPREAD) >= CONSTANT_SHARE
    assert r.k == pytest.approx(med, rel=0.01)
    # history: max |mu| falls from the first to the last round of the last stage
    last = [h for h in r.history if h["stage"] == r.history[-1]["stage"]]
    assert last[-1]["mu_max"] <= last[0]["mu_max"]


def test_argument_follows_one_admissible_differential(disk8k):
    # mu = k conj(phi)/|phi| for one admissible phi: the convex step's phi, fitted to the
    # map's own coefficient away from the landmarks, explains its argument
    from solver.convex_step import teichmuller_dual
    from solver.quadratic_differentials import quadratic_differential_rows

    uv, F = disk8k
    b = _nearest(uv, P7)
    r = landmark_map(uv, F, b, _pts(Q7))
    A = quadratic_differential_rows(uv, F, uv[b, 0] + 1j * uv[b, 1])
    nu, lam = teichmuller_dual(A, np.real(A @ r.mu))
    psi = lam @ A
    away = _away(F, len(uv), b, rings=3)
    dev = np.angle(r.mu[away] * psi[away])
    assert np.median(np.abs(dev)) < 0.05


def test_moebius_compositions_leave_the_dilatation_unchanged(disk8k):
    uv, F = disk8k
    b = _nearest(uv, P7)
    base = landmark_map(uv, F, b, _pts(Q7))
    M1 = DiskMoebius(0.15 + 0.1j, 0.5)
    M2 = DiskMoebius(-0.1 + 0.2j, -1.0)
    z = uv[:, 0] + 1j * uv[:, 1]
    moved = landmark_map(_pts(M1(z)), F, b, _pts(M2(Q7)))
    assert moved.k == pytest.approx(base.k, rel=0.01)
    assert np.median(np.abs(moved.mu)) == pytest.approx(np.median(np.abs(base.mu)), rel=0.02)
    away = _away(F, len(uv), b)
    assert np.abs(moved.mu)[away].max() == pytest.approx(np.abs(base.mu)[away].max(), rel=0.15)


@pytest.mark.parametrize("convex", ["clarabel", "cvxpy"])
def test_reference_convex_solvers_give_the_same_map(convex):
    uv, F = planar_disk(1200, seed=3)
    b = _nearest(uv, P7[:5])
    fast = landmark_map(uv, F, b, _pts(Q7[:5]), max_iterations=4)
    ref = landmark_map(uv, F, b, _pts(Q7[:5]), max_iterations=4, convex=convex)
    assert ref.k == pytest.approx(fast.k, rel=100 * CONVEX_AGREE)
    assert np.abs(ref.w - fast.w).max() < 1e-3


def test_converged_says_whether_the_stopping_test_was_met():
    uv, F = planar_disk(1200, seed=3)
    b = _nearest(uv, P7[:5])
    assert landmark_map(uv, F, b, _pts(Q7[:5])).converged
    cut = landmark_map(uv, F, b, _pts(Q7[:5]), max_iterations=2)  # the test needs 3 rounds
    assert not cut.converged and cut.iterations >= 2


def test_the_last_stage_returns_its_best_round_and_stops_soon_after_it():
    # The round returned is the last stage's best (least max |mu|), and the stage ends at
    # most PATIENCE rounds after it (the settled k is checked by the stopping test itself).
    from solver.landmark_map import PATIENCE

    uv, F = planar_disk(1200, seed=3)
    b = _nearest(uv, P7[:5])
    r = landmark_map(uv, F, b, _pts(Q7[:5]))
    last = [h for h in r.history if h["stage"] == r.history[-1]["stage"]]
    best = int(np.argmin([h["mu_max"] for h in last]))
    assert r.converged and len(last) - 1 - best <= PATIENCE
    assert np.abs(r.mu).max() == pytest.approx(last[best]["mu_max"], rel=1e-6)
    assert r.k == last[best]["k"]


def test_weighted_map_lets_heavy_faces_take_the_distortion():
    # Faces of weight 8 may take 8 times the distortion: the rest ends up with a smaller
    # max |mu| than the plain extremal map's, and the heavy faces with a larger one.
    uv, F = planar_disk(1200, seed=3)
    b = _nearest(uv, P7[:5])
    plain = landmark_map(uv, F, b, _pts(Q7[:5]))
    heavy = np.linalg.norm(uv[F].mean(axis=1), axis=1) > 0.8  # a ring at the border
    weighted = landmark_map(uv, F, b, _pts(Q7[:5]), weights=np.where(heavy, 8.0, 1.0))
    assert weighted.converged
    light = ~heavy & _away(F, len(uv), b)
    assert np.median(np.abs(weighted.mu)[light]) < 0.9 * np.median(np.abs(plain.mu)[light])
    assert np.median(np.abs(weighted.mu)[heavy]) > np.median(np.abs(plain.mu)[heavy])
    with pytest.raises(OptionError, match="teichmuller"):
        landmark_map(uv, F, b, _pts(Q7[:5]), method="harmonic", weights=np.ones(len(F)))
    with pytest.raises(OptionError, match="'teichmuller', 'harmonic'; got 'fit'"):
        landmark_map(uv, F, b, _pts(Q7[:5]), method="fit")


def test_harmonic_map_has_less_energy_than_the_extremal_one(disk8k):
    uv, F = disk8k
    b = _nearest(uv, P7)
    h = landmark_map(uv, F, b, _pts(Q7), method="harmonic")
    t = landmark_map(uv, F, b, _pts(Q7), method="teichmuller")
    _check_valid_map(uv, F, h, b, _pts(Q7))
    energies = [x["energy"] for x in h.history]
    assert min(energies) < t.history[-1]["energy"]
    assert h.history[-1]["energy"] <= energies[0]


def test_face_points_are_matched_exactly(disk8k):
    uv, F = disk8k
    z = uv[:, 0] + 1j * uv[:, 1]
    Z = z[F]
    b = []
    for j, x in enumerate(P7[:5]):
        cen = Z.mean(axis=1)
        f = int(np.argmin(np.abs(cen - x)))
        bary = np.array([0.5, 0.3, 0.2]) if j != 2 else np.array([0.6, 0.4, 0.0])  # one on an edge
        b.append((f, bary))
    r = landmark_map(uv, F, b, _pts(Q7[:5]))
    for (f, bary), q in zip(b, Q7[:5]):
        img = bary @ (r.w[F[f], 0] + 1j * r.w[F[f], 1])
        assert abs(img - q) < FLOAT
    assert np.all(np.abs(r.mu) < 1)


def test_one_landmark_is_a_moebius_map(disk8k):
    uv, F = disk8k
    b = _nearest(uv, [0.3 + 0.1j])
    r = landmark_map(uv, F, b, [[0.0, 0.3]])
    assert np.abs(r.w[b] - [0.0, 0.3]).max() < FLOAT
    assert r.iterations == 0
    assert np.abs(r.mu).max() < MOEBIUS_MU


def test_large_displacements_are_staged_and_stay_fold_free(disk8k):
    uv, F = disk8k
    # a squeeze that no disk automorphism undoes
    b = _nearest(uv, [0.5, 0.5j, -0.5, -0.5j])
    bc = _pts(np.array([0.65, 0.08j, -0.65, -0.08j]))
    states = []
    r = landmark_map(uv, F, b, bc, callback=states.append)
    _check_valid_map(uv, F, r, b, bc)
    assert all(isinstance(s, LandmarkMapState) for s in states)
    assert len({s.stage for s in states}) > 1


def test_generator_yields_progress_and_returns_the_map(disk8k):
    uv, F = disk8k
    b = _nearest(uv, P7[:4])
    gen = iter_landmark_map(uv, F, b, _pts(Q7[:4]))
    states = []
    while True:
        try:
            states.append(next(gen))
        except StopIteration as stop:
            result = stop.value
            break
    assert states and states[-1].landmark_error < FLOAT
    assert result.iterations == len(result.history)
    assert set(result.seconds) >= {"rows", "convex", "beltrami", "total"}


@pytest.mark.parametrize("b,bc,match", [
    ("boundary", [[0.1, 0.1], [0.2, 0.3]], "landmark 0 is vertex .* on the mesh boundary"),
    ("same", [[0.1, 0.1], [0.2, 0.3]], "landmarks 0 and 1 are both on vertex 5"),
    ("ok", [[0.1, 0.1], [1.2, 0.0]], "not inside the unit disk"),
    ("ok", [[0.1, 0.1], [0.1, 0.1]], "targets 0 and 1 are at the same point"),
    ("none", np.zeros((0, 2)), "no landmarks"),
])
def test_impossible_landmarks_are_refused(disk8k, b, bc, match):
    uv, F = disk8k
    bnd = boundary_loop(F)
    ids = {"boundary": [int(bnd[0]), 5], "same": [5, 5], "ok": [5, 40], "none": []}[b]
    with pytest.raises(LandmarkError, match=match):
        landmark_map(uv, F, ids, bc)


def test_solver_steps_keep_the_constraints_and_the_landmarks(disk8k):
    # The solver object's steps, one by one: the convex step stays infinitesimally
    # equivalent (Re A nu = Re A mu) and lowers max |mu|; a round lands the landmarks
    # exactly on the stage's targets, fold-free.
    uv, F = disk8k
    b = _nearest(uv, P7[:4])
    S = LandmarkMapSolver(uv, F, b, _pts(Q7[:4]))
    w = S.moebius_start()
    assert S.fold_free(w) and S.A.shape == (2 * 4 - 3, len(F))
    targets = _pts(S.landmarks.image(w[:, 0] + 1j * w[:, 1]) + 0.3 * (S.q - S.landmarks.image(w[:, 0] + 1j * w[:, 1])))
    from solver.landmark_map import _warp

    w = _warp(w, S.landmarks, targets)
    mu = S.coefficient(w)
    nu = S.convex_step(mu, w)
    assert np.abs(np.real(S.A @ (nu - mu))).max() < 1e-9 * np.abs(S.A @ mu).max()
    assert np.abs(nu).max() <= np.abs(mu).max() + FLOAT
    w2, nu2, damping = S.round(mu, w, targets)
    assert S.fold_free(w2) and damping in (1.0, 0.5, 0.25, 0.125)
    assert np.abs(w2[b] - targets).max() < FLOAT
    assert set(S.seconds) == {"align", "rows", "convex", "beltrami"}


def test_a_round_starts_from_the_last_rounds_damping(disk8k, monkeypatch):
    # Where every step of more than half folds: the first round tries the full step, then
    # half; the next three start at half (one solve each), and the one after tries the full
    # step again (RAISE_AFTER = 3).
    from solver.landmark_map import RAISE_AFTER

    uv, F = disk8k
    b = _nearest(uv, P7[:4])
    S = LandmarkMapSolver(uv, F, b, _pts(Q7[:4]))
    w = S.moebius_start()
    mu = S.coefficient(w)
    tried = []

    def beltrami(nu, targets, w_):
        d = float(np.abs(nu - mu).max() / max(np.abs(full - mu).max(), 1e-300))
        tried.append(round(d, 3))
        return w_, d <= 0.5 + 1e-9

    full = S.convex_step(mu, w)
    monkeypatch.setattr(S, "convex_step", lambda mu_, w_: full)
    monkeypatch.setattr(S, "beltrami", beltrami)
    per_round = []
    for _ in range(RAISE_AFTER + 2):
        n = len(tried)
        assert S.round(mu, w, _pts(S.q))[2] == 0.5
        per_round.append(tried[n:])
    assert per_round == [[1.0, 0.5]] + [[0.5]] * RAISE_AFTER + [[1.0, 0.5]]
