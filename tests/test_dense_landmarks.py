"""Dense landmark sets (docs/math.md section 8): the thin-plate warp carries close landmarks
without folding, the stage count ignores a common motion, and 150 landmarks on a disk and
the 68 ibug points between two ICT identities are matched exactly and fold-free."""

import json

import numpy as np
import pytest

from disk_meshes import planar_disk
from helpers import DATA, shared_mesh
from solver.beltrami_coefficient import signed_areas
from solver.boundary_loop import boundary_loop
from solver.landmark_map import LandmarkConstraints, _n_stages, _warp, landmark_map
from solver.register import register
from tolerances import CIRCLE, FLOAT


def _farthest_points(z, k, allowed):
    """Farthest-point sampling of ``k`` of the points ``z`` where ``allowed``, from the
    allowed point nearest the centre (deterministic)."""
    idx = np.flatnonzero(allowed)
    chosen = [int(idx[np.argmin(np.abs(z[idx]))])]
    d = np.where(allowed, np.abs(z - z[chosen[0]]), -1.0)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.where(allowed, np.minimum(d, np.abs(z - z[i])), -1.0)
    return np.array(chosen)


def test_warp_moves_close_landmarks_as_one_without_folding():
    # 40 landmarks 0.03 apart, all moved by the same 0.06: the map must move around them
    # as one (a Gaussian warp as wide as their spacing made a bump at each and folded)
    uv, F = planar_disk(8000, seed=2)
    z = uv[:, 0] + 1j * uv[:, 1]
    grid = (np.arange(8)[:, None] * 0.03 + 1j * np.arange(5)[None, :] * 0.03).ravel() - 0.1 - 0.06j
    b = np.array([int(np.argmin(np.abs(z - g))) for g in grid])
    L = LandmarkConstraints(uv, F, b, boundary_loop(F))
    q = z[b] + 0.06
    out = _warp(uv, L, np.c_[q.real, q.imag])
    assert np.all(signed_areas(out, F) > 0)
    assert np.abs(out[b, 0] + 1j * out[b, 1] - q).max() < FLOAT
    bnd = boundary_loop(F)
    assert np.abs(np.linalg.norm(out[bnd], axis=1) - 1).max() < CIRCLE
    # the vertices among the landmarks move by the landmarks' motion (within 10%)
    inside = np.flatnonzero((np.abs(z.real + 0.0) < 0.08) & (np.abs(z.imag) < 0.04))
    moved = out[inside, 0] + 1j * out[inside, 1] - z[inside]
    assert np.abs(moved - 0.06).max() < 0.006


def test_stage_count_follows_the_strain_not_a_common_motion():
    rng = np.random.default_rng(1)
    p = 0.3 * (rng.uniform(-1, 1, 80) + 1j * rng.uniform(-1, 1, 80))
    assert _n_stages(p, p + 0.15) == 1  # a common translation strains nothing
    assert _n_stages(p, p * np.exp(0.3j)) == 1  # nor does a rotation of 0.3 rad
    assert _n_stages(p, 1.8 * p) >= 2  # an expansion by 80% does (strain 0.8 > 0.5 a stage)
    near = np.array([0.0, 0.9 + 0.0j, 0.0 + 0.5j])
    assert _n_stages(near, near + np.array([0, 0.05, 0])) >= 2  # 0.05 towards the circle 0.1 away


def test_150_landmarks_on_a_disk_are_matched_exactly_and_fold_free():
    uv, F = planar_disk(2500, seed=3)
    z = uv[:, 0] + 1j * uv[:, 1]
    b = _farthest_points(z, 150, np.abs(z) < 0.8)
    p = z[b]
    q = p + 0.06 * np.exp(3j * p.real) * (1 - np.abs(p) ** 2) + 0.05 * p * np.abs(p)
    r = landmark_map(uv, F, b, np.c_[q.real, q.imag])
    assert r.converged
    assert np.abs(r.w[b, 0] + 1j * r.w[b, 1] - q).max() < FLOAT
    assert np.all(signed_areas(r.w, F) > 0)
    bnd = boundary_loop(F)
    assert np.abs(np.linalg.norm(r.w[bnd], axis=1) - 1).max() < CIRCLE
    assert np.abs(r.mu).max() < 0.5
    assert r.k == pytest.approx(np.median(np.abs(r.mu)), rel=0.5)


def test_68_ibug_points_between_two_ict_identities():
    ids = json.loads((DATA / "ict" / "ict_landmarks.json").read_text())["landmarks68_multipie_0based"]
    L = {str(i): v for i, v in enumerate(ids)}
    s, t = shared_mesh("ict/ict_neutral_face.obj"), shared_mesh("ict/ict_random01_seed2024.obj")
    reg = register(s.V, s.F, t.V, t.F, L, L, method="teichmuller", workers=1)
    sm = reg.summary
    assert sm["landmark_error_disk"] < 1e-9
    assert sm["flipped_faces"] == 0
    assert sm["converged"]
    assert sm["landmark_error_relative"] < 1e-6
