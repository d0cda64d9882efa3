"""Where to compute (solver.focus): the part of a surface that corresponds to the other.

The test of matched_faces leaves out, inside the part that corresponds, thin features whose
nearest vertex on another identity lies across them (lips, nostrils, eyelids) and a head's
cavities; enclosed_filled puts such holes back with their own faces (a few rings into a
large one), never what reaches the boundary (the back of a head, a neck).
"""

import numpy as np

from helpers import disk_mesh

from solver import focus



def test_holes_are_filled_with_their_own_faces_and_what_reaches_the_boundary_stays_out():
    V, F = disk_mesh(20)  # ring spacing 0.05
    c = V[F].mean(axis=1)[:, :2]
    small = np.linalg.norm(c - [0.3, 0.3], axis=1) < 0.8 * focus.HOLE_RINGS * 0.05  # a nostril: a small hole
    big = np.linalg.norm(c - [-0.3, 0.0], axis=1) < 0.5  # a mouth: a large one
    rim = c[:, 0] > 0.75  # the back of the head: reaches the boundary
    assert small.any() and big.any() and rim.any()
    keep = ~(small | big | rim)
    out = focus.enclosed_filled(F, keep)
    assert out[keep].all()  # nothing kept is dropped
    assert out[small].all()  # a small hole is filled whole
    assert not out[rim].any()  # what reaches the boundary stays out
    # a large hole: its faces within HOLE_RINGS rings of the kept part, not its middle
    assert out[big].any() and not out[big].all()
    middle = np.linalg.norm(c - [-0.3, 0.0], axis=1) < 0.5 - (focus.HOLE_RINGS + 1) * 1.2 * 0.05
    assert middle.any() and not out[middle].any()
    # with every face kept, or none, nothing changes
    assert focus.enclosed_filled(F, np.ones(len(F), dtype=bool)).all()
    assert not focus.enclosed_filled(F, np.zeros(len(F), dtype=bool)).any()
