"""The fit's rule on surface folds (solver.fit_guard; docs/math.md section 11), on small
generated meshes: its result never has more surface folds than the Teichmueller start,
after the unfold stage too.
"""

import sys

import numpy as np

from test_fit import bumpy_pair

from solver.fit_guard import unfolded_no_worse
from solver.register import register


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
