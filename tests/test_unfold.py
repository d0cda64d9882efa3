"""The unfold stage (solver.unfold): a registration's surface folds are found and removed.

On the shared pairs the straight morphed triangles across sharp target creases (lips,
eyelids) faced away from the target (14 on ICT neutral onto its smiling identity; on the
SFM identity one boundary triangle across a reflex corner of the target's boundary); after
the stage none does, by the registration's own count and by the benchmarks'
method-independent measure, with the landmarks exact, the disk map one-to-one, the
boundary in order on the circle and every vertex still on the target surface.
"""

import importlib
import sys
from functools import lru_cache

import numpy as np
import pytest

from helpers import REPO, require_data, shared_landmarks, shared_mesh
from tolerances import LANDMARK_REL

from solver.beltrami_coefficient import signed_areas
from solver.boundary_loop import boundary_loop
from solver.locate_points import PointLocator
from solver.unfold import relax_folds, surface_folds

sys.path.insert(0, str(REPO / "benchmarks"))
import pairs  # noqa: E402


def _register(source, target, monkeypatch=None):
    """register() on two shared meshes with their landmarks; with ``monkeypatch``, the
    unfold stage left out (the map as it was before it), returning what it was given too.
    Without it the registration is made once per pair for the tests that read it."""
    if monkeypatch is None:
        return _registered(source, target)
    reg_module = importlib.import_module("solver.register")  # (solver.register is also the function)

    given = {}
    real = reg_module.relax_folds

    def skip(V_s, F_s, V_t, F_t, uv_t, disk_map, face, bary, dist, fixed, locator):
        given.update(fixed=fixed.copy())
        return real(V_s, F_s, V_t, F_t, uv_t, disk_map, face, bary, dist, np.ones_like(fixed), locator)

    monkeypatch.setattr(reg_module, "relax_folds", skip)
    s, t = shared_mesh(source), shared_mesh(target)
    reg = reg_module.register(s.V, s.F, t.V, t.F, shared_landmarks(source), shared_landmarks(target),
                              workers=1)
    return s, t, reg, given


@lru_cache(maxsize=None)
def _registered(source, target):
    s, t = shared_mesh(source), shared_mesh(target)
    reg = importlib.import_module("solver.register").register(
        s.V, s.F, t.V, t.F, shared_landmarks(source), shared_landmarks(target), workers=1)
    return s, t, reg, {}


def _check_boundary_in_order(W, loop):
    """The boundary of the disk map ``W`` on the unit circle, once around it in order."""
    assert np.allclose(np.linalg.norm(W[loop], axis=1), 1.0, atol=1e-12)
    turn = np.angle(np.exp(1j * np.diff(np.angle(W[np.r_[loop, loop[0]]] @ [1, 1j]))))
    assert np.all(turn > 0) and np.isclose(turn.sum(), 2 * np.pi)


def _check_fold_free(s, t, reg, source, target):
    assert reg.summary["surface_folds"] == 0 and not reg.folded.any()
    # the benchmarks' measure from nothing but where each vertex lands
    face, bary, dist = pairs.project(t.V, t.F, reg.positions)
    assert pairs.flipped_triangles(s.F, t.V, t.F, reg.target_disk, face, bary, reg.positions) == 0
    diag = np.linalg.norm(t.V.max(0) - t.V.min(0))
    assert dist.max() <= 1e-9 * diag  # on the target surface
    assert np.all(signed_areas(reg.disk_map, s.F) > 0)  # one-to-one in the disk
    assert reg.summary["flipped_faces"] == 0
    assert reg.summary["landmark_error_relative"] <= LANDMARK_REL
    L_s, L_t = shared_landmarks(source), shared_landmarks(target)
    for nm in reg.landmark_names:
        assert np.linalg.norm(reg.disk_map[L_s[nm]] - reg.target_disk[L_t[nm]]) < 1e-9


@pytest.mark.parametrize("source,target,before", [
    ("ict/ict_neutral_face.obj", "ict/ict_random00_seed2024_smile.obj", 10),
    ("sfm/sfm_random00_seed2024.obj", "sfm/sfm_mean.obj", 1),
])
def test_the_shared_pairs_end_without_surface_folds(source, target, before):
    require_data()
    s, t, reg, _ = _register(source, target)
    _check_fold_free(s, t, reg, source, target)
    assert reg.summary["unfold"]["folds_before"] >= before  # there were folds to remove
    moved = reg.summary["unfold"]["vertices_moved"]
    assert 0 < moved < 0.01 * len(s.V)


def test_fixed_vertices_never_move_and_nothing_else_changes(monkeypatch):
    """The stage with every vertex fixed returns the map it was given, folds and all; the
    real stage moves only free vertices near the folds."""
    require_data()
    src, tgt = "sfm/sfm_random00_seed2024.obj", "sfm/sfm_mean.obj"
    s, t, frozen, given = _register(src, tgt, monkeypatch)
    assert frozen.summary["surface_folds"] == frozen.summary["unfold"]["folds_before"] > 0
    assert frozen.summary["unfold"]["vertices_moved"] == 0
    monkeypatch.undo()
    _, _, reg, _ = _register(src, tgt)
    moved = np.linalg.norm(reg.disk_map - frozen.disk_map, axis=1) > 0
    assert moved.sum() == reg.summary["unfold"]["vertices_moved"] > 0
    fixed = given["fixed"]
    assert not (moved & fixed).any()
    assert fixed[list(shared_landmarks(src).values())].all()
    loop = boundary_loop(s.F)  # free, but only along the circle, in order
    assert not fixed[loop].any()
    _check_boundary_in_order(reg.disk_map, loop)
    # only around the folded faces: within two rings of their corners
    near = np.zeros(len(s.V), dtype=bool)
    near[s.F[frozen.folded]] = True
    for _ in range(2):
        near[s.F[near[s.F].any(axis=1)]] = True
    assert not (moved & ~near).any()
    # the map it came from, everywhere else
    assert np.array_equal(reg.target_face[~moved], frozen.target_face[~moved])
    # and no more distortion than it had (its fold was forced out at first)
    assert reg.summary["mu_max"] <= frozen.summary["mu_max"] + 1e-12


def _notched_disk(n=24, notch=0.85, turn=0.75):
    """A planar target with a notch in its boundary (spoke 0 pulled in to ``notch``: a
    reflex corner), the same mesh as source, and a disk map of the source whose boundary is
    turned by ``turn`` of a spoke's angle along the circle (its interior as the target's):
    the image of the boundary triangle ending at the notch cuts across it and folds."""
    radii = (0.5, 0.9, 1.0)
    t = 2 * np.pi * np.arange(n) / n
    uv = np.vstack([[0.0, 0.0]] + [np.c_[r * np.cos(t), r * np.sin(t)] for r in radii])
    F = [[0, 1 + i, 1 + (i + 1) % n] for i in range(n)]
    for k in range(len(radii) - 1):
        a, b = 1 + k * n, 1 + (k + 1) * n
        for i in range(n):
            j = (i + 1) % n
            F += [[a + i, b + i, b + j], [a + i, b + j, a + j]]
    F = np.array(F)
    V = np.c_[uv, np.zeros(len(uv))]
    V[1::n, :2] *= notch  # spoke 0
    loop = boundary_loop(F)
    W = uv.copy()
    W[loop] = np.c_[np.cos(t + turn * 2 * np.pi / n), np.sin(t + turn * 2 * np.pi / n)]
    return V, F, uv, W, loop


def test_a_boundary_fold_is_removed_by_sliding_the_boundary_along_the_target():
    """A boundary triangle with two corners on the boundary, folded across a reflex corner
    of the target's boundary, its third corner pinned (a landmark): moving free interior
    vertices cannot unfold it; sliding its boundary corners along the circle (their images
    along the target's boundary) does, keeping the map one-to-one, on the surface, the
    boundary in order and the landmark where it was."""
    V, F, uv, W, loop = _notched_disk()
    assert np.all(signed_areas(V[:, :2], F) > 0) and np.all(signed_areas(W, F) > 0)
    locator = PointLocator(uv, F)
    face, bary, dist = locator.locate(W)
    P = np.einsum("ij,ijk->ik", bary, V[F[face]])
    folded = surface_folds(F, V, F, P, W, face, locator)
    n_loop = np.isin(F, loop).sum(axis=1)
    assert folded.any() and (n_loop[folded] == 2).any()
    pinned = np.zeros(len(V), dtype=bool)
    pinned[F[folded & (n_loop == 2)][0][~np.isin(F[folded & (n_loop == 2)][0], loop)]] = True
    # with the boundary fixed (as it was) the boundary fold stays
    stuck = pinned.copy()
    stuck[loop] = True
    before = relax_folds(V, F, V, F, uv, W, face, bary, dist, stuck, locator)
    assert before.folded.any() and (n_loop[before.folded] == 2).all()
    r = relax_folds(V, F, V, F, uv, W, face, bary, dist, pinned, locator)
    assert r.folds_before == folded.sum() and not r.folded.any()
    assert r.moved[loop].any() and not r.moved[pinned].any()
    assert np.array_equal(r.disk_map[pinned], W[pinned])
    assert np.all(signed_areas(r.disk_map, F) > 0)
    _check_boundary_in_order(r.disk_map, loop)
    # every vertex where the correspondence puts its disk point (the boundary snapped onto
    # the target's boundary edges), so on the target surface
    f2, b2, d2 = locator.locate(r.disk_map)
    assert np.allclose(np.einsum("ij,ijk->ik", b2, V[F[f2]]), r.positions, atol=1e-12)
    assert np.allclose(d2, r.dist, atol=1e-12) and np.all(r.dist[~np.isin(np.arange(len(V)), loop)] == 0)
    assert not surface_folds(F, V, F, r.positions, r.disk_map, r.face, locator).any()


def _ear_across_a_notch(n=24, notch=0.85, at=0.001):
    """The notched target of :func:`_notched_disk` and a source: the same disk turned by half
    a spoke, with an ear (a triangle on a boundary edge, its tip in no other face) whose
    tip lands on the circle ``at`` of half a spoke past the notch and whose two other corners
    land on either side of it: all three images on the target's boundary, across its
    reflex corner (a hair past it, where the one-corner moves left such an ear on the ICT
    head onto itself smiling)."""
    V_t, F_t, uv_t, _, _ = _notched_disk(n, notch)
    loop = boundary_loop(F_t)
    h = np.pi / n
    rot = np.array([[np.cos(h), np.sin(h)], [-np.sin(h), np.cos(h)]])
    W = uv_t @ rot  # turned by half a spoke (counter-clockwise)
    b_hi = int(loop[np.argmin(np.abs(np.angle(W[loop] @ [1, 1j]) - h))])
    b_lo = int(loop[np.argmin(np.abs(np.angle(W[loop] @ [1, 1j]) + h))])
    tip = len(W)
    W = np.vstack([W, [np.cos(at * h), np.sin(at * h)]])
    F_s = np.vstack([F_t, [b_lo, tip, b_hi]])
    V_s = np.c_[W, np.zeros(len(W))]
    return V_s, F_s, W, V_t, F_t, uv_t, tip


def test_an_ear_across_a_reflex_corner_slides_along_the_boundary_with_its_neighbours():
    """A folded ear (all three corners on the boundary, straddling a reflex corner of the
    target's boundary) cannot be undone one corner at a time: each corner must stay between
    its boundary neighbours, and no single move lowers the fold count. Sliding the ear's run
    of boundary vertices along the circle together (its neighbours following less and less)
    does: no fold is left, the map stays one-to-one, the boundary in order on the circle,
    every vertex on the target surface, a fixed vertex where it was."""
    V_s, F_s, W, V_t, F_t, uv_t, tip = _ear_across_a_notch()
    assert np.all(signed_areas(W, F_s) > 0)
    loop = boundary_loop(F_s)
    assert tip in loop
    locator = PointLocator(uv_t, F_t)
    face, bary, dist = locator.locate(W)
    P = np.einsum("ij,ijk->ik", bary, V_t[F_t[face]])
    folded = surface_folds(F_s, V_t, F_t, P, W, face, locator)
    assert np.flatnonzero(folded).tolist() == [len(F_s) - 1]  # the ear, and only it
    fixed = np.zeros(len(V_s), dtype=bool)
    fixed[0] = True  # the centre, a landmark
    r = relax_folds(V_s, F_s, V_t, F_t, uv_t, W, face, bary, dist, fixed, locator)
    assert r.folds_before == 1 and not r.folded.any()
    assert r.moved[tip] and r.moved[loop].sum() >= 3 and not r.moved[fixed].any()
    assert np.array_equal(r.disk_map[fixed], W[fixed])
    assert np.all(signed_areas(r.disk_map, F_s) > 0)
    _check_boundary_in_order(r.disk_map, loop)
    f2, b2, _ = locator.locate(r.disk_map)
    assert np.allclose(np.einsum("ij,ijk->ik", b2, V_t[F_t[f2]]), r.positions, atol=1e-12)
    assert not surface_folds(F_s, V_t, F_t, r.positions, r.disk_map, r.face, locator).any()
