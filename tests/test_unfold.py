"""The unfold stage (solver.unfold): a registration's surface folds are found and removed.

On the shared pairs the straight morphed triangles across sharp target creases (lips,
eyelids) faced away from the target (15 on ICT neutral onto its smiling identity, 3 on the
SFM identity); after the stage none does, by the registration's own count and by the
benchmarks' method-independent measure, with the landmarks exact, the disk map one-to-one
and every vertex still on the target surface.
"""

import importlib
import sys

import numpy as np
import pytest

from helpers import REPO, require_data, shared_landmarks, shared_mesh
from tolerances import LANDMARK_REL

from solver.beltrami_coefficient import signed_areas
from solver.boundary_loop import boundary_loop

sys.path.insert(0, str(REPO / "benchmarks"))
import pairs  # noqa: E402


def _register(source, target, monkeypatch=None):
    """register() on two shared meshes with their landmarks; with ``monkeypatch``, the
    unfold stage left out (the map as it was before it), returning what it was given too."""
    reg_module = importlib.import_module("solver.register")  # (solver.register is also the function)

    given = {}
    if monkeypatch is not None:
        real = reg_module.relax_folds

        def skip(V_s, F_s, V_t, F_t, uv_t, disk_map, face, bary, fixed, locator):
            given.update(fixed=fixed.copy())
            return real(V_s, F_s, V_t, F_t, uv_t, disk_map, face, bary, np.ones_like(fixed), locator)

        monkeypatch.setattr(reg_module, "relax_folds", skip)
    s, t = shared_mesh(source), shared_mesh(target)
    reg = reg_module.register(s.V, s.F, t.V, t.F, shared_landmarks(source), shared_landmarks(target),
                              workers=1)
    return s, t, reg, given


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
    assert fixed[boundary_loop(s.F)].all()
    assert fixed[list(shared_landmarks(src).values())].all()
    # only around the folded faces: within two rings of their corners
    near = np.zeros(len(s.V), dtype=bool)
    near[s.F[frozen.folded]] = True
    for _ in range(2):
        near[s.F[near[s.F].any(axis=1)]] = True
    assert not (moved & ~near).any()
    # the map it came from, everywhere else
    assert np.array_equal(reg.target_face[~moved], frozen.target_face[~moved])
