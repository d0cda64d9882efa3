"""The fit's guarantees (solver.fit, solver.fit_guard; docs/math.md section 11), on small
generated meshes: every map it passes through keeps |mu| within ``MAX_MU``, in the disk and
on the surfaces (the registration's coefficient, what the summary reports), and its result
never has more surface folds than the Teichmueller start, after the unfold stage too.

The bumpy pair's fit stays below |mu| 0.32 on its own, so the bound is lowered to 0.3 here
to make it act (the code before these guards let the disk map reach 0.309 and the
registration 0.314 under that bound).
"""

import sys

import numpy as np
import pytest

from test_fit import bumpy_pair

from solver.beltrami_coefficient import beltrami_coefficient
from solver.fit import FitSolver
from solver.fit_guard import capped, dilatation, from_dilatation, lowered_caps, surface_mu, unfolded_no_worse
from solver.locate_points import PointLocator
from solver.register import register
from solver.transfer import transfer_positions

fit_module = sys.modules["solver.fit"]

BOUND = 0.3


def _positions(reg_t, V_t, F_t, w):
    face, bary, _ = PointLocator(reg_t, F_t).locate(w)
    return transfer_positions(V_t, F_t, face, bary)


def test_every_map_of_the_fit_keeps_mu_within_the_bound_in_the_disk_and_on_the_surfaces(monkeypatch):
    monkeypatch.setattr(fit_module, "MAX_MU", BOUND)
    V_s, V_t, F, L = bumpy_pair(faces=800)
    teich = register(V_s, F, V_t, F, L, L, method="teichmuller")
    b = [L[k] for k in teich.landmark_names]
    solver = FitSolver(V_s, F, V_t, F, teich.source_disk, teich.target_disk, b, b, teich.disk_map)
    gen, maps = solver.iterate(), []
    while True:
        try:
            maps.append(next(gen).w)
        except StopIteration as stop:
            result = stop.value
            break
    maps.append(result.w)
    for w in maps:
        assert np.abs(beltrami_coefficient(teich.source_disk, F, w)).max() <= BOUND
        x = _positions(teich.target_disk, V_t, F, w)
        assert np.abs(surface_mu(V_s, F, x)).max() <= BOUND
    assert np.abs(result.mu).max() <= BOUND
    # the bound acted and the fit still moved: both levels took a step
    assert all(lv["accepted"] for lv in result.levels)
    assert max(lv["mu_max"] for lv in result.levels) > BOUND - 0.05


def test_lowered_caps_compose_the_dilatations():
    nu = np.array([0.5, 0.9, 0.2 + 0.1j])
    mu = np.array([0.6, 0.95, 0.1])
    caps, over = lowered_caps(np.full(3, 0.95), nu, mu, 0.9)
    assert over.tolist() == [False, True, False]
    assert caps[0] == caps[2] == 0.95
    # K(cap) K(mu) / K(nu) is K(bound): the registration brought to the bound
    assert dilatation(caps[1]) * dilatation(0.95) / dilatation(0.9) == pytest.approx(dilatation(0.9))
    assert from_dilatation(dilatation(0.7)) == pytest.approx(0.7)
    c = capped(np.array([0.5j, 0.1]), np.array([0.4, 0.4]))
    assert np.allclose(c, [0.4j, 0.1])


def test_the_unfold_guard_keeps_the_first_map_that_folds_no_more_than_the_start():
    made = []

    def relax(w):
        made.append(w)
        return w

    folds = {"fit": 5, "start": 3, "a": 4, "b": 2, "c": 0}.get
    r, kept, counts = unfolded_no_worse("fit", "start", relax, folds, iter(["a", "b", "c"]))
    assert (r, kept) == ("b", 1) and made == ["start", "a", "b"] and counts == {"fit": 5, "start": 3, 0: 4, 1: 2}
    made.clear()
    assert unfolded_no_worse("fit", "start", relax, {"fit": 0}.get, iter(["a"]))[1] == "fit" and made == []
    assert unfolded_no_worse("fit", "start", relax, {"fit": 3, "start": 3}.get, iter(["a"]))[1] == "fit"
    assert unfolded_no_worse("fit", "start", relax, {"fit": 4, "start": 3, "a": 9}.get, iter(["a"]))[:2] == ("start", "start")


def test_register_never_returns_a_fit_that_folds_more_after_the_unfold_than_the_start(monkeypatch):
    # the unfold stage is made to leave 3 folds on every map but the Teichmueller start and
    # the second map of the path from it: the fit must come back with that map's result
    register_module = sys.modules["solver.register"]
    real, calls = register_module.relax_folds, []

    def relax(*args):
        r = real(*args)
        calls.append(args[5])
        if len(calls) in (1, 3):  # the fitted map, the first map of the path
            extra = np.zeros(len(r.folded), bool)
            extra[:3] = True
            r = r._replace(folded=r.folded | extra)
        return r

    V_s, V_t, F, L = bumpy_pair(faces=800)
    teich = register(V_s, F, V_t, F, L, L, method="teichmuller")
    monkeypatch.setattr(register_module, "relax_folds", relax)
    reg = register(V_s, F, V_t, F, L, L, method="fit")
    s = reg.summary
    assert len(calls) == 4 and s["fit_kept"]["map"] == 0.25
    assert s["fit_kept"]["surface_folds"] == {"fit": 3, "start": 0, "0": 3, "1": 0}
    assert s["surface_folds"] <= teich.summary["surface_folds"] and s["flipped_faces"] == 0
    assert np.abs(reg.disk_map[:, :] - teich.disk_map).max() > 0  # part of the fit kept
    assert s["landmark_error_relative"] <= 1e-9
    start_share = 0.25 * calls[0] + 0.75 * calls[1]  # inside the disk; the rim moves by angle
    inner = np.linalg.norm(calls[1], axis=1) < 0.999
    assert np.allclose(calls[3][inner], start_share[inner])
