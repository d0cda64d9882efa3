"""The landmark map of a large disk solved on a coarse mesh of it (solver/multilevel.py):
the coarse mesh is a sound disk with the landmarks as vertices, and the fine map it gives
is landmark-exact, one-to-one and as extremal as the fine iteration's."""

import numpy as np
import pytest
import scipy.sparse as sp

from disk_meshes import planar_disk
from solver import multilevel
from solver.beltrami_coefficient import fold_free, signed_areas
from solver.boundary_loop import boundary_loop
from solver.landmark_map import LandmarkConstraints, landmark_map
from solver.linear_beltrami_solver import LinearBeltramiSolver
from solver.run_generator import run_generator
from solver.tolerances import LANDMARK_DISK
from tolerances import CIRCLE, FLOAT

P7 = np.array([-0.35 + 0.3j, -0.12 + 0.28j, 0.12 + 0.28j, 0.35 + 0.3j, 0.0 - 0.05j, -0.2 - 0.35j, 0.2 - 0.35j])
Q7 = np.array([-0.42 + 0.33j, -0.1 + 0.3j, 0.14 + 0.25j, 0.4 + 0.36j, 0.05 - 0.1j, -0.25 - 0.4j, 0.22 - 0.3j])


def _nearest(uv, pts):
    z = uv[:, 0] + 1j * uv[:, 1]
    return np.array([int(np.argmin(np.abs(z - x))) for x in pts])


@pytest.fixture(scope="module")
def disk16k():
    return planar_disk(16000, seed=1)


def test_coarse_disk_is_a_disk_with_the_landmarks_as_vertices(disk16k):
    uv, F = disk16k
    bnd = boundary_loop(F)
    b = list(_nearest(uv, P7[:5])) + [(int(np.argmin(np.abs(uv[F].mean(axis=1) @ [1, 1j] - 0.3j))), (0.5, 0.3, 0.2))]
    L = LandmarkConstraints(uv, F, b, bnd)
    c = multilevel.coarse_disk(uv, F, L.p, bnd, faces=2000)
    assert 1000 < len(c.F) < 4000
    assert np.all(signed_areas(c.uv, c.F) > 0)
    cb = boundary_loop(c.F)  # one loop, every vertex of it on the circle
    assert np.abs(np.linalg.norm(c.uv[cb], axis=1) - 1).max() < CIRCLE
    assert np.abs(c.uv[c.landmarks] @ [1, 1j] - L.p).max() == 0
    assert not np.isin(c.landmarks, cb).any()
    # the coarse triangles tile the fine disk's polygon less the slivers between chords
    assert signed_areas(c.uv, c.F).sum() == pytest.approx(signed_areas(uv, F).sum(), rel=0.02)
    assert np.all(np.abs(uv[F[c.fine_face]].mean(axis=1) - c.uv[c.F].mean(axis=1)).max(axis=1) < 0.1)


def test_small_meshes_run_the_fine_iteration(disk16k, monkeypatch):
    uv, F = disk16k
    b = _nearest(uv, P7)
    monkeypatch.setattr(multilevel, "MULTILEVEL_ABOVE", len(F))
    r = run_generator(multilevel.iter_multilevel_landmark_map(uv, F, b, np.c_[Q7.real, Q7.imag]), None)
    assert "coarse" not in r.seconds


def test_coarse_solve_gives_a_landmark_exact_one_to_one_extremal_map(disk16k, monkeypatch):
    uv, F = disk16k
    f = int(np.argmin(np.abs(uv[F].mean(axis=1) @ [1, 1j] - P7[6])))
    b = list(_nearest(uv, P7[:6])) + [(f, np.array([0.5, 0.3, 0.2]))]  # one point inside a face
    bc = np.c_[Q7.real, Q7.imag]
    monkeypatch.setattr(multilevel, "MULTILEVEL_ABOVE", 4000)
    monkeypatch.setattr(multilevel, "COARSE_FACES", 3000)
    r = run_generator(multilevel.iter_multilevel_landmark_map(uv, F, b, bc), None)
    fine = landmark_map(uv, F, b, bc)
    assert "coarse" in r.seconds and "coarse_tried" not in r.seconds  # the coarse path made it
    bnd = boundary_loop(F)
    assert fold_free(r.w, F, bnd)
    assert np.abs(r.w[b[:6]] - bc[:6]).max() < FLOAT
    assert abs(b[6][1] @ (r.w[F[f]] @ [1, 1j]) - Q7[6]) < LANDMARK_DISK
    assert np.abs(np.linalg.norm(r.w[bnd], axis=1) - 1).max() < CIRCLE
    amu, fmu = np.abs(r.mu), np.abs(fine.mu)
    # the extremal map's near-constant modulus: the median within 2%, the k estimate within 2%
    assert np.median(amu) == pytest.approx(np.median(fmu), rel=0.02)
    assert r.k == pytest.approx(fine.k, rel=0.02)
    assert amu.max() < 1


def test_a_landmark_outside_the_coarse_boundary_runs_the_fine_iteration(disk16k, monkeypatch):
    # a face point a fifth of the way in from a boundary edge: inside the fine polygon,
    # outside the coarse one, whose chords span several fine boundary edges
    uv, F = disk16k
    bnd = boundary_loop(F)
    on_b = np.zeros(len(uv), bool)
    on_b[bnd] = True
    edge = np.flatnonzero(on_b[F].sum(axis=1) == 2)
    b = list(_nearest(uv, P7[:4]))
    c0 = multilevel.coarse_disk(uv, F, uv[b] @ [1, 1j], bnd, faces=300)
    ang = np.sort(np.angle(c0.uv[boundary_loop(c0.F)] @ [1, 1j]))
    gaps = np.diff(np.r_[ang, ang[0] + 2 * np.pi])
    mid = ang[np.argmax(gaps)] + gaps.max() / 2  # the middle of the longest coarse chord
    f = int(edge[np.argmin(np.abs(np.exp(1j * np.angle(uv[F[edge]].mean(axis=1) @ [1, 1j])) - np.exp(1j * mid)))])
    bary = np.where(on_b[F[f]], 0.4, 0.2)
    b = b + [(f, bary)]
    p = bary @ (uv[F[f]] @ [1, 1j])
    bc = np.r_[np.c_[Q7[:4].real, Q7[:4].imag], [[0.97 * p.real, 0.97 * p.imag]]]
    L = LandmarkConstraints(uv, F, b, bnd)
    assert multilevel.coarse_disk(uv, F, L.p, bnd, faces=300) is None
    monkeypatch.setattr(multilevel, "MULTILEVEL_ABOVE", 4000)
    monkeypatch.setattr(multilevel, "COARSE_FACES", 300)
    r = run_generator(multilevel.iter_multilevel_landmark_map(uv, F, b, bc), None)
    assert "coarse" not in r.seconds and "coarse_tried" not in r.seconds
    assert fold_free(r.w, F, bnd)
    img = bary @ (r.w[F[f]] @ [1, 1j])
    assert abs(img - (bc[-1] @ [1, 1j])) < LANDMARK_DISK  # the registration's landmark-exact bar


def test_the_coarse_correction_solves_in_fewer_steps_nearer_the_factored_map(disk16k):
    # SmoothingSolver with and without the coarse mesh's correction, from the identity:
    # the same system (a smooth coefficient, the landmarks fixed, the boundary sliding)
    uv, F = disk16k
    bnd = boundary_loop(F)
    b, bc = _nearest(uv, P7), np.c_[Q7.real, Q7.imag]
    c = multilevel.coarse_disk(uv, F, LandmarkConstraints(uv, F, b, bnd).p, bnd, faces=1500)
    face, bary, _ = c.located
    interp = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(len(uv)), 3), c.F[face].ravel())),
                           shape=(len(uv), len(c.uv)))
    mu = 0.3 * np.exp(3j * uv[F].mean(axis=1)[:, 0])
    exact, _ = LinearBeltramiSolver(uv, F).slide_step(mu, b, bc, uv.copy(), bnd)
    w, steps = {}, {}
    for name, I in (("diagonal", None), ("two-level", interp)):
        s = multilevel.SmoothingSolver(uv, F)
        s.interpolation = I
        w[name], _ = s.slide_step(mu, b, bc, uv.copy(), bnd)
        steps[name] = s.cg_iterations
    assert 0 < steps["two-level"] < steps["diagonal"] / 2
    err = {k: np.abs(v - exact).max() for k, v in w.items()}
    assert err["two-level"] < 1e-3 and err["two-level"] <= err["diagonal"]
