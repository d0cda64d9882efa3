"""Unmatched parts of a source surface: the hole fans found at any refinement, and the
parts far from the target."""

import numpy as np
import pytest

from helpers import require_data
from solver.io.read_mesh import read_mesh
from solver.subdivide import subdivide
from solver.unmatched import hole_fans, unmatched_faces


def dome_with_fan(rings=6, per_ring=24):
    """A dome (z = 1 - r^2) of `rings` rings around a hole of radius 0.3, closed by a fan
    (a hub at the hole's centre, raised off the dome, joined to the rim's 24 vertices)."""
    r = np.linspace(0.3, 1.0, rings)
    t = 2 * np.pi * np.arange(per_ring) / per_ring
    R, T = np.meshgrid(r, t, indexing="ij")
    T = T + 0.5 * (np.arange(rings) % 2)[:, None] * (2 * np.pi / per_ring)
    V = np.column_stack([(R * np.cos(T)).ravel(), (R * np.sin(T)).ravel(), (1 - R ** 2).ravel()])
    F = []
    for i in range(rings - 1):
        for j in range(per_ring):
            a, b = i * per_ring + j, i * per_ring + (j + 1) % per_ring
            c, d = a + per_ring, b + per_ring
            F += [(a, c, b), (b, c, d)] if i % 2 == 0 else [(a, c, d), (a, d, b)]
    hub = len(V)
    V = np.vstack([V, [0.0, 0.0, 1.2]])
    F += [(hub, j, (j + 1) % per_ring) for j in range(per_ring)]
    return V, np.array(F)


def test_hole_fan_is_the_hubs_ring_and_the_same_region_once_refined():
    V, F = dome_with_fan()
    fan = hole_fans(V, F)
    assert np.array_equal(np.flatnonzero(fan), np.flatnonzero((F == len(V) - 1).any(axis=1)))
    expected = fan
    for _ in range(2):  # each fan triangle is split into 4, then 16: still the fan
        V, F, _ = subdivide(V, F)
        expected = np.tile(expected, 4)
        assert np.array_equal(hole_fans(V, F), expected)


def test_no_hub_no_fan():
    V, F = dome_with_fan()
    F = F[~(F == len(V) - 1).any(axis=1)]  # the hole left open: no vertex of high valence
    assert not hole_fans(V[:-1], F).any()


def test_shared_faces_hole_fans():
    # ICT closes both eyes and the mouth (hubs 9409-9411, valence 74, 42, 42); the Surrey
    # face only its mouth (vertex 3448, valence 48), and its eye corners of valence 14
    # and 16 are not hubs. At 4x the faces ICT's fans are the same region.
    data = require_data()
    ict = read_mesh(data / "ict" / "ict_neutral_face.obj")
    fan = hole_fans(ict.V, ict.F)
    hubs = np.isin(ict.F, [9409, 9410, 9411]).any(axis=1)
    assert np.array_equal(fan, hubs) and fan.sum() == 74 + 42 + 42
    V2, F2, _ = subdivide(ict.V, ict.F)
    assert np.array_equal(hole_fans(V2, F2), np.tile(fan, 4))
    sfm = read_mesh(data / "sfm" / "sfm_mean.obj")
    assert np.array_equal(np.flatnonzero(hole_fans(sfm.V, sfm.F)), np.flatnonzero((sfm.F == 3448).any(axis=1)))


def test_unmatched_faces_are_the_part_the_target_lacks():
    # source: the dome; target: the same dome cut to r <= 0.65 and moved. The outer
    # rings (far from the cut target) are unmatched, and with them the fan; the inner
    # rings are not.
    V, F = dome_with_fan()
    r = np.hypot(V[:, 0], V[:, 1])
    keep = (r[F] <= 0.66).all(axis=1) & ~(F == len(V) - 1).any(axis=1)
    used, Ft = np.unique(F[keep], return_inverse=True)
    Vt = 3.0 * V[used] + np.array([5.0, 0.0, 0.0])
    Ft = Ft.reshape(-1, 3)
    lm = np.flatnonzero((r > 0.3) & (r < 0.66))[::5]
    mask = unmatched_faces(V, F, Vt, Ft, V[lm], Vt[np.searchsorted(used, lm)])
    outer = (r[F] > 0.95).any(axis=1)
    assert mask[outer].all()
    assert mask[(F == len(V) - 1).any(axis=1)].all()
    assert not mask[keep].any()
    # a target covering the whole source leaves nothing unmatched, fans included
    Vw = 3.0 * V + np.array([5.0, 0.0, 0.0])
    assert not unmatched_faces(V, F, Vw, F, V[lm], Vw[lm]).any()
