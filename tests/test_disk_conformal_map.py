"""Tests for solver.disk_conformal_map: hand-checkable planar and spherical cases, then
properties on every shared mesh (circle, order, no fold, one-to-one) and the published
distortion bars on the two meshes of Choi and Lui's code."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from helpers import DATA, data_id, disk_mesh, require_data, shared_mesh, shared_mesh_paths
from disk_meshes import planar_disk
from tolerances import CIRCLE, FLOAT
from solver.beltrami_coefficient import beltrami_coefficient
from solver.boundary_loop import boundary_loop
from solver.disk_conformal_map import disk_conformal_map
from solver.errors import MeshError

#: A planar mesh of the unit disk is mapped by an exact disk Moebius map (round-off only).
EXACT_MOEBIUS = 1e-9
#: A Moebius image of such a mesh: its vertices move by this much at most from the nearest
#: Moebius map of the input, and max |mu| stays below MESH_MOEBIUS_MU (discretisation).
MESH_MOEBIUS = 2e-4
MESH_MOEBIUS_MU = 1e-3
#: A 3000-face spherical cap against stereographic projection (flat triangles on a sphere).
CAP_POSITION = 1e-3
CAP_MEAN_MU = 0.015
#: Same |mu| for a rotated, scaled, translated copy of the surface.
SIMILARITY_MU = 1e-6
#: The triangles' areas add up to the boundary polygon's area (relative).
AREA_SUM_REL = 1e-9

#: max |mu| and mean |mu| of Choi and Lui's published MATLAB code (fast disk conformal
#: map) on the same meshes: ours must be no worse.
CHOI_BARS = {
    "scans/choi_human_face.obj": (0.2831, 0.02142),
    "other/choi_chinese_lion.obj": (0.7328, 0.02406),
}


def _complex(uv):
    return uv[:, 0] + 1j * uv[:, 1]


def _signed_areas(uv, F):
    a = uv[F[:, 1]] - uv[F[:, 0]]
    b = uv[F[:, 2]] - uv[F[:, 0]]
    return 0.5 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])


def _check_disk_map(uv, F):
    """Properties every result must have: shape, circle, CCW order, no fold, one-to-one."""
    n = int(F.max()) + 1
    assert uv.shape == (n, 2) and uv.dtype == np.float64
    assert np.all(np.isfinite(uv))
    loop = boundary_loop(F)
    w = _complex(uv)
    assert np.max(np.abs(np.abs(w[loop]) - 1.0)) < CIRCLE
    gaps = np.mod(np.angle(w[np.roll(loop, -1)] / w[loop]), 2 * np.pi)  # a gap may pass pi
    assert np.all(gaps > 0), "boundary not counter-clockwise in the loop's order"
    assert abs(gaps.sum() - 2 * np.pi) < CIRCLE, "boundary winds more than once"
    area = _signed_areas(uv, F)
    assert np.all(area > 0), f"{int(np.sum(area <= 0))} folded triangles"
    # One-to-one onto the inscribed polygon: the triangles' (absolute) areas add up to the
    # polygon's area, which is pi minus sum (gap - sin gap)/2 <= sum gap^3/12.
    poly = 0.5 * np.sum(np.sin(gaps))
    assert abs(np.abs(area).sum() - poly) < AREA_SUM_REL * poly
    assert 0 <= np.pi - poly <= np.sum(gaps ** 3) / 12 + 1e-12
    interior = np.ones(n, bool)
    interior[loop] = False
    assert np.all(np.abs(w[interior]) < 1.0)


def _fit_disk_moebius(z, w):
    """The disk Moebius map M(z) = e^{it} (z - a) / (1 - conj(a) z) nearest to w = M(z).

    a is M^{-1}(0): the source point of the image vertex nearest to 0, refined by a few
    Gauss-Newton steps on sum |M(z) - w|^2 over (a, t).
    """
    k = int(np.argmin(np.abs(w)))
    a = z[k]
    t = float(np.angle(np.mean(w * (1 - np.conj(a) * z) / np.where(z == a, 1, z - a))))
    x = np.array([a.real, a.imag, t])

    def residual(x):
        a = x[0] + 1j * x[1]
        m = np.exp(1j * x[2]) * (z - a) / (1 - np.conj(a) * z)
        r = m - w
        return np.concatenate([r.real, r.imag])

    for _ in range(20):
        r = residual(x)
        J = np.empty((len(r), 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = 1e-7
            J[:, j] = (residual(x + e) - r) / 1e-7
        x = x - np.linalg.lstsq(J, r, rcond=None)[0]
    a = x[0] + 1j * x[1]
    return lambda q: np.exp(1j * x[2]) * (q - a) / (1 - np.conj(a) * q)


# ---------------------------------------------------------------------------------------
# Hand-checkable cases


def test_planar_unit_disk_maps_by_a_moebius_map():
    """A planar mesh of the unit disk with its boundary on the circle: the identity has zero
    conformal energy, so the result is a disk Moebius map of the input."""
    uv0, F = planar_disk(faces=2000, seed=1)
    V = np.c_[uv0, np.zeros(len(uv0))]
    uv = disk_conformal_map(V, F)
    _check_disk_map(uv, F)
    z, w = _complex(uv0), _complex(uv)
    M = _fit_disk_moebius(z, w)
    assert np.max(np.abs(M(z) - w)) < EXACT_MOEBIUS
    mu = np.abs(beltrami_coefficient(V, F, uv))
    assert mu.max() < EXACT_MOEBIUS


def test_moebius_image_of_planar_disk_maps_by_a_moebius_map():
    """The same for a Moebius image of that disk (a different, non-uniform mesh of the
    disk): conformality does not depend on where the mesh is dense."""
    uv0, F = planar_disk(faces=2000, seed=2)
    z0 = _complex(uv0)
    a = 0.4 - 0.3j
    z = (z0 - a) / (1 - np.conj(a) * z0)
    z[boundary_loop(F)] /= np.abs(z[boundary_loop(F)])
    V = np.c_[z.real, z.imag, np.zeros(len(z))]
    uv = disk_conformal_map(V, F)
    _check_disk_map(uv, F)
    w = _complex(uv)
    M = _fit_disk_moebius(z, w)
    assert np.max(np.abs(M(z) - w)) < MESH_MOEBIUS
    assert np.abs(beltrami_coefficient(V, F, uv)).max() < MESH_MOEBIUS_MU


def test_spherical_cap_maps_by_stereographic_projection():
    """A spherical cap is mapped onto the disk by stereographic projection (conformal);
    the result must be that projection up to a disk Moebius map."""
    uv0, F = planar_disk(faces=3000, seed=3)
    s = 0.8 * _complex(uv0)  # cap: the stereographic image of |s| <= 0.8
    d = 1 + np.abs(s) ** 2
    V = np.c_[2 * s.real / d, 2 * s.imag / d, (1 - np.abs(s) ** 2) / d]
    uv = disk_conformal_map(V, F)
    _check_disk_map(uv, F)
    w = _complex(uv)
    M = _fit_disk_moebius(s / 0.8, w)
    assert np.max(np.abs(M(s / 0.8) - w)) < CAP_POSITION
    assert np.mean(np.abs(beltrami_coefficient(V, F, uv))) < CAP_MEAN_MU


def test_rotation_and_scale_of_the_surface_do_not_change_mu():
    """Conformality is a property of the surface's shape: a rotated, scaled copy gives the
    same |mu| (the map is computed from angles only)."""
    V, F = disk_mesh(8, jitter=0.2, seed=4, z=lambda x, y: 0.5 * x * y + 0.3 * x ** 2)
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, c, s], [0, -s, c]])
    uv1 = disk_conformal_map(V, F)
    uv2 = disk_conformal_map(37.0 * V @ R.T + [1, 2, 3], F)
    mu1 = np.abs(beltrami_coefficient(V, F, uv1))
    mu2 = np.abs(beltrami_coefficient(V, F, uv2))
    assert np.max(np.abs(mu1 - mu2)) < SIMILARITY_MU
    assert np.max(np.abs(np.abs(_complex(uv1)) - np.abs(_complex(uv2)))) < SIMILARITY_MU


def _cot_harmonic_uniform_boundary(V, F):
    """Plain cotangent-harmonic map with a uniform circle boundary (independent code)."""
    n = len(V)
    loop = boundary_loop(F)
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, o = F[:, (k + 1) % 3], F[:, (k + 2) % 3], F[:, k]
        a, b = V[i] - V[o], V[j] - V[o]
        cot = np.einsum("ij,ij->i", a, b) / np.linalg.norm(np.cross(a, b), axis=1)
        rows += [i, j, i, j]
        cols += [j, i, i, j]
        vals += [-cot / 2, -cot / 2, cot / 2, cot / 2]
    L = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), (n, n))
    inner = np.setdiff1d(np.arange(n), loop)
    t = 2 * np.pi * np.arange(len(loop)) / len(loop)
    uv = np.zeros((n, 2))
    uv[loop] = np.c_[np.cos(t), np.sin(t)]
    uv[inner] = sla.spsolve(L[inner][:, inner].tocsc(), -(L[inner][:, loop] @ uv[loop]))
    return uv


def test_no_fold_where_the_cotangent_harmonic_map_folds():
    """A spiky mesh with negative cotangent weights: its cotangent-harmonic map folds, ours
    must not."""
    rng = np.random.default_rng(0)
    amp = rng.uniform(0.2, 3)
    V, F = disk_mesh(6, jitter=0.3, seed=0)
    V[:, 2] = amp * rng.standard_normal(len(V)) * (rng.uniform(size=len(V)) < 0.15)
    harmonic = _cot_harmonic_uniform_boundary(V, F)
    assert np.sum(_signed_areas(harmonic, F) <= 0) > 0  # the case is a real one
    uv = disk_conformal_map(V, F)
    _check_disk_map(uv, F)


def test_folds_are_repaired_on_a_patch_without_a_second_factorisation(monkeypatch):
    """ICT's face: its cotangent-harmonic map folds 56 triangles at the hole fans. They are
    re-solved with positive weights on a patch around them, so the interior system is
    factored twice (the map, the polish) and not a third time for the whole fallback,
    and the map is at least as conformal as with the whole fallback (mean |mu| 0.0306)."""
    require_data()
    import importlib

    dcm = importlib.import_module("solver.disk_conformal_map")
    made = []
    real = dcm.SPDFactor

    class Counting(real):  # its refactor() makes Counting factors too
        def __init__(self, *a, **k):
            made.append(k.get("what"))
            super().__init__(*a, **k)

    monkeypatch.setattr(dcm, "SPDFactor", Counting)
    m = shared_mesh("ict/ict_neutral_face.obj")
    uv = disk_conformal_map(m.V, m.F)
    _check_disk_map(uv, m.F)
    assert [w for w in made if w != "patch system"] == ["interior system"] * 2
    assert "patch system" in made  # the patch is solved by a factor of its own block
    assert np.abs(beltrami_coefficient(m.V, m.F, uv)).mean() < 0.0306


def test_patch_solve_is_harmonic_inside_and_holds_the_rest():
    from solver.disk_conformal_map import patch_solve, _stiffness, _cotangents, _flat_triangles

    V, F = disk_mesh(6, jitter=0.2, seed=1)
    n = len(V)
    is_b = np.zeros(n, dtype=bool)
    is_b[boundary_loop(F)] = True
    Z, _ = _flat_triangles(V, F)
    Lp = _stiffness(F, _cotangents(Z), n, clamp=True).tocsr()
    rng = np.random.default_rng(2)
    w = V[:, 0] + 1j * V[:, 1] + 0.01 * (rng.standard_normal(n) + 1j * rng.standard_normal(n))
    seed = np.zeros(n, dtype=bool)
    seed[np.argmin(np.abs(w))] = True  # the vertex nearest the centre
    out = patch_solve(w, F, Lp, is_b, seed, rings=2)
    moved = out != w
    assert 5 < moved.sum() < 0.2 * n and not moved[is_b].any()
    assert np.abs((Lp @ out)[moved]).max() < 1e-10 * np.abs(w).max()  # harmonic on the patch
    assert patch_solve(w, F, Lp, is_b, np.ones(n, dtype=bool), rings=1) is None  # too big


def test_rings_grown_along_the_edges_are_the_triangles_at_the_vertices():
    """grown: each ring adds the other corners of every triangle at the vertices so far
    (the definition, written out face by face), read from a stiffness pattern or from the
    edges; a ring count past the mesh stops at the whole mesh."""
    from solver.disk_conformal_map import _cotangents, _edge_graph, _flat_triangles, _stiffness, grown

    V, F = disk_mesh(8, jitter=0.2, seed=3)
    n = len(V)
    Lp = _stiffness(F, _cotangents(_flat_triangles(V, F)[0]), n, clamp=True).tocsr()
    seed = np.zeros(n, dtype=bool)
    seed[[0, n // 2]] = True
    near = seed.copy()
    for rings in range(1, 7):
        near[F[near[F].any(axis=1)].ravel()] = True
        assert np.array_equal(grown(seed, Lp, rings), near)
        assert np.array_equal(grown(seed, _edge_graph(F, n), rings), near)
    assert 2 < near.sum() < n and grown(seed, Lp, 0).sum() == 2 and grown(seed, Lp, 100).all()


def test_local_repair_unfolds_and_stays_harmonic_away_from_the_folds():
    """The repair where patches keep folding (the 1.2M-face ICT face), tried on ICT's face:
    the map is fold-free, keeps the boundary, and still solves the cotangent system at all
    but a few interior vertices (those near the folds), where the whole-interior clamp
    changes it at every vertex next to a negative weight. The clamped whole-interior
    re-solve by conjugate gradients is the factored one's to round-off."""
    require_data()
    import importlib

    dcm = importlib.import_module("solver.disk_conformal_map")
    from solver.beltrami_coefficient import signed_areas
    from solver.spd_factor import SPDFactor

    m = shared_mesh("ict/ict_neutral_face.obj")
    V, F, n = m.V, m.F, len(m.V)
    loop = boundary_loop(F)
    inner = np.setdiff1d(np.arange(n), loop)
    Z, area = dcm._flat_triangles(V, F)
    blocks = dcm._stiffness_blocks(F, dcm._cotangents(Z), dcm._rank(n, inner, loop), len(inner))
    K_ii, K_ib = blocks[0], blocks[1]
    lu = SPDFactor(K_ii)
    mass = np.bincount(F.ravel(), np.repeat(area / 3.0, 3), minlength=n)
    theta, w_in = dcm._boundary_newton(lu, K_ib, blocks[2], blocks[3], V, loop, mass[loop], mass[inner])
    w = np.empty(n, dtype=np.complex128)
    w[loop], w[inner] = np.exp(1j * theta), w_in
    folded = signed_areas(w, F) <= 0
    assert folded.sum() > 10  # the case: the harmonic map folds
    out = dcm._repair_locally(w, F, folded, inner, loop, lu, blocks)
    assert out is not None and np.all(signed_areas(out, F) > 0)
    assert np.array_equal(out[loop], w[loop])
    residual = np.abs(K_ii @ out[inner] + K_ib @ out[loop])
    changed = residual > 1e-6 * np.abs(K_ii.diagonal()).max()
    off = K_ii - sp.diags(K_ii.diagonal())
    negative = np.asarray((off > 0).sum(axis=1)).ravel() > 0  # next to a negative weight
    assert 0 < changed.sum() < 0.05 * len(inner) < negative.sum()
    Lp = dcm._stiffness(F, dcm._cotangents(Z), n, clamp=True)
    by_cg = dcm._whole_interior(Lp, w, inner, loop, lu, close=True)
    factored = dcm._whole_interior(Lp, w, inner, loop, lu, close=False)
    assert np.abs(by_cg - factored).max() < 1e-8


def test_spikes_at_the_boundary_do_not_collapse_a_boundary_arc():
    """Random spikes near the boundary squeeze the conformal boundary arcs exponentially;
    two boundary vertices must never merge (a zero-area boundary triangle)."""
    for seed in (12, 131, 133, 576):  # cases that once merged two boundary vertices (or
        # left half the circle empty: a boundary gap above pi)
        rng = np.random.default_rng(seed)
        rings, amp = int(rng.integers(3, 12)), rng.uniform(0.1, 5)
        V, F = disk_mesh(rings, jitter=rng.uniform(0, 0.45), seed=seed)
        height = amp * rng.standard_normal(len(V))  # (draw order kept: seeds name cases)
        V[:, 2] = height * (rng.uniform(size=len(V)) < rng.uniform(0.05, 0.5))
        uv = disk_conformal_map(V, F)
        _check_disk_map(uv, F)
        w = _complex(uv)[boundary_loop(F)]
        assert np.min(np.mod(np.angle(np.roll(w, -1) / w), 2 * np.pi)) > 1e-6


def test_single_triangle_and_ear_vertices():
    """A lone triangle (no interior vertex) and a disk with an ear (a boundary vertex
    touching one triangle) both map onto the circle without folds."""
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2]])
    uv = disk_conformal_map(V, F)
    _check_disk_map(uv, F)
    V, F = disk_mesh(4)
    loop = boundary_loop(F)
    i, j = loop[0], loop[1]
    ear = len(V)
    V = np.vstack([V, (V[i] + V[j]) / 2 * 1.3])
    F = np.vstack([F, [[j, i, ear]]])
    uv = disk_conformal_map(V, F)
    _check_disk_map(uv, F)


@pytest.mark.parametrize(
    "V, F, match",
    [
        (np.zeros((3, 4)), np.array([[0, 1, 2]]), "V must be"),
        (np.zeros((3, 3)), np.array([[0, 1, 2, 0]]), "F must be"),
        (np.zeros((3, 3)), np.array([[0, 1, 3]]), "out of range"),
        (np.array([[0.0, 0, 0], [1, 0, 0], [0, np.nan, 0]]), np.array([[0, 1, 2]]), "non-finite"),
        (np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]), np.array([[0, 1, 2]]), "zero area"),
    ],
)
def test_bad_arrays_raise_mesh_error(V, F, match):
    with pytest.raises(MeshError, match=match):
        disk_conformal_map(V, F)


def test_annulus_and_closed_mesh_raise_mesh_error():
    V, F = disk_mesh(3)
    keep = ~np.isin(F, [0]).any(axis=1)  # remove the centre fan: an annulus
    with pytest.raises(MeshError, match="belong to no face"):
        disk_conformal_map(V, F[keep])
    with pytest.raises(MeshError, match="2 boundary loops"):
        disk_conformal_map(V[1:], F[keep] - 1)
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    with pytest.raises(MeshError, match="closed"):
        disk_conformal_map(V, F)


# ---------------------------------------------------------------------------------------
# Real meshes


@pytest.mark.parametrize("rel", sorted(CHOI_BARS))
def test_choi_meshes_beat_the_published_code(rel):
    mesh = shared_mesh(rel)
    uv = disk_conformal_map(mesh.V, mesh.F)
    _check_disk_map(uv, mesh.F)
    mu = np.abs(beltrami_coefficient(mesh.V, mesh.F, uv))
    bar_max, bar_mean = CHOI_BARS[rel]
    assert mu.max() <= bar_max, f"max |mu| {mu.max():.4f} > {bar_max}"
    assert mu.mean() <= bar_mean, f"mean |mu| {mu.mean():.5f} > {bar_mean}"


@pytest.mark.parametrize("path", shared_mesh_paths("disk"), ids=data_id)
def test_every_shared_disk_mesh_maps_without_folds(path):
    require_data()
    mesh = shared_mesh(str(path.relative_to(DATA)))
    uv = disk_conformal_map(mesh.V, mesh.F)
    _check_disk_map(uv, mesh.F)
    mu = np.abs(beltrami_coefficient(mesh.V, mesh.F, uv))
    assert np.all(mu < 1.0)
    # Deterministic: the same input gives the same map.
    assert np.max(np.abs(disk_conformal_map(mesh.V, mesh.F) - uv)) <= FLOAT


def test_shared_data_folder_has_meshes():
    require_data()
    assert len(shared_mesh_paths("disk")) >= 10
    assert len(shared_mesh_paths("other")) >= 3  # the two heads and the 3-piece MediaPipe face
