"""Texture bake into the source's own UVs (solver/bake.py, rasterize.py, raster_locator.py).

The baked texels are checked against computations that share none of the bake's fast
paths: samples placed by brute-force point-in-triangle tests, located in the target disk
by :class:`solver.locate_points.PointLocator`, sampled by a plain bilinear lookup; and,
for texels at source vertices, the target texture at the registration's own image of the
vertex (``target_face``/``target_bary``).
"""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from helpers import DATA, disk_mesh, require_data, shared_mesh
from transfer_cases import ICT, ICT_R00, LPS, LPS_TEXTURE, registration, smooth_texture

from solver.bake import bake_texture, iter_bake_texture, sample_bilinear
from solver.errors import MeshError
from solver.locate_points import PointLocator
from solver.raster_locator import RasterLocator, face_adjacency
from solver.rasterize import rasterize_ids, triangle_spans
from solver.run_generator import run_generator

#: The issue's bar for baked texels against the texture at the registration's image.
MEDIAN_BAR = 2.0 / 255.0
#: The bake and the slow path compute the same samples (float32 colour arithmetic).
SAME_SAMPLE = 1e-4


# --------------------------------------------------------------------------- references


def bilinear_ref(img, u, v):
    """Bilinear lookup, texel centres at (j + 0.5)/w, wrapping: a loop-free plain version."""
    h, w = img.shape[:2]
    x, y = u * w - 0.5, v * h - 0.5
    j0, i0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - j0)[:, None], (y - i0)[:, None]
    a = img[i0 % h, j0 % w]
    b = img[i0 % h, (j0 + 1) % w]
    c = img[(i0 + 1) % h, j0 % w]
    d = img[(i0 + 1) % h, (j0 + 1) % w]
    return (1 - fy) * ((1 - fx) * a + fx * b) + fy * ((1 - fx) * c + fx * d)


def rgba(img):
    img = np.asarray(img, dtype=np.float64)
    if img.dtype != np.float64 or img.max() > 1.0:
        img = img / 255.0
    if img.shape[2] == 4:
        return img
    return np.concatenate([img, np.ones(img.shape[:2] + (1,))], axis=2)


def slow_texels(F_s, uv_s, disk_map, target_disk, F_t, uv_t, img, size, texels, samples=2):
    """Mean colour of the samples of each texel (i, j) inside a source UV triangle, and
    how many were inside; every step by brute force or the exact locator."""
    W, H = size
    cen = uv_s.mean(axis=1)
    tree = cKDTree(cen)
    off = (np.arange(samples) + 0.5) / samples
    pts, owner = [], []
    for oy in off:
        for ox in off:
            pts.append(np.c_[(texels[:, 1] + ox) / W, (texels[:, 0] + oy) / H])
            owner.append(np.arange(len(texels)))
    pts, owner = np.concatenate(pts), np.concatenate(owner)
    _, cand = tree.query(pts, k=24)
    T = uv_s[cand]                                    # (p,k,3,2)
    e1, e2 = T[:, :, 1] - T[:, :, 0], T[:, :, 2] - T[:, :, 0]
    d = pts[:, None, :] - T[:, :, 0]
    det = e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]
    b1 = (d[..., 0] * e2[..., 1] - d[..., 1] * e2[..., 0]) / det
    b2 = (e1[..., 0] * d[..., 1] - e1[..., 1] * d[..., 0]) / det
    inside = (b1 >= -1e-12) & (b2 >= -1e-12) & (1 - b1 - b2 >= -1e-12)
    hit = inside.any(axis=1)
    k = np.argmax(inside, axis=1)
    r = np.arange(len(pts))
    f = cand[r, k]
    bary = np.stack([1 - b1[r, k] - b2[r, k], b1[r, k], b2[r, k]], axis=1)
    disk = np.einsum("ij,ijk->ik", bary, disk_map[F_s[f]])
    tf, tb, _ = PointLocator(target_disk, F_t).locate(disk)
    uv = np.einsum("ij,ijk->ik", tb, uv_t[tf])
    col = bilinear_ref(img, uv[:, 0], uv[:, 1]) * hit[:, None]
    total = np.zeros((len(texels), img.shape[2]))
    np.add.at(total, owner, col)
    count = np.bincount(owner, weights=hit, minlength=len(texels))
    return total / np.maximum(count, 1)[:, None], count


def seam_vertices(F, uv):
    """Vertices whose corners carry more than one UV (on a seam or a UV island border)."""
    key = np.round(uv.reshape(-1, 2) * 1e9).astype(np.int64)
    v = F.reshape(-1)
    pairs = np.unique(np.c_[v, key], axis=0)
    counts = np.bincount(pairs[:, 0], minlength=int(F.max()) + 1)
    return counts > 1


def interior_texels(covered):
    """Texels fully inside an island: all samples in, and all 8 neighbours covered."""
    c = covered
    ok = c.copy()
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            ok &= np.roll(np.roll(c, dr, axis=0), dc, axis=1)
    ok[[0, -1], :] = False
    ok[:, [0, -1]] = False
    return ok


# --------------------------------------------------------------------------- rasteriser


def test_spans_cover_exactly_the_samples_inside_each_triangle():
    rng = np.random.default_rng(0)
    P = rng.uniform(-3, 35, size=(60, 3, 2))
    W, H = 32, 24
    for off in ((0.5, 0.5), (0.25, 0.75), (0.0, 0.0)):
        sp = triangle_spans(P, W, H, off)
        got = set()
        for t, r, c, n in zip(*sp):
            got.update((int(t), int(r), int(cc)) for cc in range(c, c + n))
        jj, ii = np.meshgrid(np.arange(W) + off[0], np.arange(H) + off[1])
        q = np.c_[jj.ravel(), ii.ravel()]
        want = set()
        for t, tri in enumerate(P):
            a, b, c = tri
            e = [np.cross(b - a, q - a), np.cross(c - b, q - b), np.cross(a - c, q - c)]
            area = np.cross(b - a, c - a)
            inside = np.all(np.stack(e) * np.sign(area) >= 0, axis=0) if area != 0 else np.zeros(len(q), bool)
            for p in np.flatnonzero(inside):
                want.add((t, int(q[p, 1] - off[1]), int(q[p, 0] - off[0])))
        # samples exactly on an edge may go either way by rounding; there are none here
        assert got == want


def test_a_triangulated_square_leaves_no_sample_out():
    # A jittered grid of both-orientation triangles over [0, 40]^2: every sample belongs
    # to at least one triangle (shared edges computed from the same endpoint).
    rng = np.random.default_rng(1)
    n = 9
    g = np.stack(np.meshgrid(np.linspace(0, 40, n), np.linspace(0, 40, n)), axis=2)
    g[1:-1, 1:-1] += rng.uniform(-1.5, 1.5, size=(n - 2, n - 2, 2))
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = g[i, j], g[i, j + 1], g[i + 1, j + 1], g[i + 1, j]
            tris += [[a, b, c], [a, d, c]]           # the second one clockwise
    ids = rasterize_ids(np.array(tris), 40, 40)
    assert ids.min() >= 0


def test_face_adjacency_is_symmetric():
    V, F = disk_mesh(5)
    adj = face_adjacency(F)
    for f, k in zip(*np.nonzero(adj >= 0)):
        g = adj[f, k]
        assert f in adj[g]
        shared = set(F[f]) - {F[f, k]}
        assert shared <= set(F[g])
    assert np.count_nonzero(adj < 0) == 6 * 5     # boundary edges of a 5-ring hexagon


def test_raster_locator_agrees_with_point_locator():
    tgt = shared_mesh(ICT_R00)
    reg = registration(ICT, ICT_R00)
    rng = np.random.default_rng(2)
    r = np.sqrt(rng.random(40000)) * 1.002
    r[:5000] = 1 - rng.random(5000) * 1e-3          # the crowded rim
    th = rng.random(len(r)) * 2 * np.pi
    P = np.c_[r * np.cos(th), r * np.sin(th)]
    f0, b0, d0 = PointLocator(reg.target_disk, tgt.F).locate(P)
    X0 = np.einsum("ij,ijk->ik", b0, reg.target_disk[tgt.F[f0]])
    for res in (256, 2048):
        f, b, n_out = RasterLocator(reg.target_disk, tgt.F, res).locate(P)
        X = np.einsum("ij,ijk->ik", b, reg.target_disk[tgt.F[f]])
        assert np.abs(X - X0).max() < 1e-12
        assert np.all(b >= 0) and np.allclose(b.sum(axis=1), 1)
        assert n_out == np.count_nonzero(d0 > 0) > 0


# --------------------------------------------------------------------------- synthetic


ROT = np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])


def _seam_case():
    """A planar hexagon cut into two UV islands far apart in the texture (red left, blue
    right, green between), and a rotated, differently triangulated source over the same
    hexagon with one UV island of its own (turned by 0.3 rad), whose triangles straddle
    the cut; the map between them is the identity of the plane."""
    V_t, F_t = disk_mesh(8)
    left = V_t[F_t][:, :, 0].mean(axis=1) < 0
    P = V_t[F_t][:, :, :2]
    uv_t = np.where(left[:, None, None], 0.02 + 0.4 * (P + [1, 0]), 0.58 + 0.4 * P)
    uv_t[:, :, 1] = 0.5 + 0.4 * P[:, :, 1]
    n = 256
    tex = np.zeros((n, n, 3), dtype=np.float32)
    tex[:, :, 1] = 1.0                                # green: no island
    for mask, colour in ((left, (1, 0, 0)), (~left, (0, 0, 1))):
        ids = rasterize_ids(uv_t[mask] * n, n, n)
        grow = ids >= 0
        for _ in range(3):                            # the texture's own padding
            grow = grow | np.roll(grow, 1, 0) | np.roll(grow, -1, 0) | np.roll(grow, 1, 1) | np.roll(grow, -1, 1)
        tex[grow] = colour
    V_s, F_s = disk_mesh(5, jitter=0.25, seed=3)       # its edges cross the cut anywhere
    uv_s = 0.5 + 0.45 * V_s[F_s][:, :, :2] @ ROT.T      # its own layout, turned
    return V_s, F_s, uv_s, V_t, F_t, uv_t, left, tex


def test_a_source_triangle_across_a_target_seam_reads_each_island():
    V_s, F_s, uv_s, V_t, F_t, uv_t, left, tex = _seam_case()
    size = 128
    res = bake_texture(F_s, uv_s, V_s[:, :2], V_t[:, :2], F_t, uv_t, tex, size=size, margin=0)
    img = res.image
    cov = res.covered
    assert cov.mean() > 0.5
    # no green inside the source's island: nothing read between the target's islands
    assert img[cov][:, 1].max() < 1e-6
    # each texel is red and blue in the shares of its samples landing left and right
    texels = np.argwhere(cov)
    loc = PointLocator(V_t[:, :2], F_t)
    red = np.zeros(len(texels))
    count = np.zeros(len(texels))
    for oy in (0.25, 0.75):
        for ox in (0.25, 0.75):
            q = np.c_[(texels[:, 1] + ox) / size, (texels[:, 0] + oy) / size]
            xy = ((q - 0.5) / 0.45) @ ROT                # back through the turn
            f, _, dist = loc.locate(xy)
            inside = dist == 0
            red += left[f] * inside
            count += inside
    share = red / np.maximum(count, 1)
    assert np.abs(img[cov][:, 0] - share).max() < 1e-5
    assert np.abs(img[cov][:, 2] - (1 - share)).max() < 1e-5
    # both islands and the cut itself are there
    assert (share == 1).any() and (share == 0).any() and ((share > 0) & (share < 1)).sum() > 20


def test_per_corner_uvs_would_smear_across_that_seam():
    # What the bake avoids: interpolating the corners' target UVs over a source triangle
    # that straddles the cut reads the gap between the islands.
    from solver.transfer import transfer_corner_uvs

    V_s, F_s, uv_s, V_t, F_t, uv_t, left, tex = _seam_case()
    face, bary, _ = PointLocator(V_t[:, :2], F_t).locate(V_s[:, :2])
    corner = transfer_corner_uvs(uv_t, F_s, face, bary)
    across = left[face[F_s]].any(axis=1) & ~left[face[F_s]].all(axis=1)
    assert across.sum() > 10
    centre = corner[across].mean(axis=1)
    green = bilinear_ref(tex.astype(np.float64), centre[:, 0], centre[:, 1])[:, 1]
    assert (green > 0.5).mean() > 0.5


def test_identity_bake_is_the_texture_supersampled():
    # Source = target (same mesh, same UVs): each texel is the mean of the texture at its
    # 2 x 2 sample points, and an exact vertex map changes nothing.
    V, F = disk_mesh(6, jitter=0.2, seed=4)
    uv = 0.5 + 0.48 * V[F][:, :, :2]
    tex = smooth_texture(64)
    size = 48
    res = bake_texture(F, uv, V[:, :2], V[:, :2], F, uv, tex, size=size, margin=2)
    texels = np.argwhere(res.covered)
    want, count = slow_texels(F, uv, V[:, :2], V[:, :2], F, uv, rgba(tex), (size, size), texels)
    full = count == 4
    assert full.mean() > 0.8
    assert np.abs(res.image[res.covered][full] - want[full]).max() < SAME_SAMPLE
    # partly covered border texels are the mean of their samples inside
    assert np.abs(res.image[res.covered][~full] - want[~full]).max() < SAME_SAMPLE


def test_margin_paints_rings_then_fill():
    P = np.array([[[0.3, 0.3], [0.6, 0.35], [0.4, 0.7]]])
    tex = np.full((8, 8, 3), 0.25, dtype=np.float32)
    D = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    fill = (0.0, 0.5, 0.0, 0.0)
    res = bake_texture(np.array([[0, 1, 2]]), P, D, D, np.array([[0, 1, 2]]), P, tex, size=40,
                       margin=3, fill=fill)
    cov = res.covered
    # Chebyshev distance to the island, by brute force
    ii, jj = np.nonzero(cov)
    gi, gj = np.mgrid[0:40, 0:40]
    dist = np.min(np.maximum(np.abs(gi[..., None] - ii), np.abs(gj[..., None] - jj)), axis=2)
    painted = dist <= 3
    assert np.allclose(res.image[painted], [0.25, 0.25, 0.25, 1.0], atol=1e-6)
    assert np.allclose(res.image[~painted], fill)


def test_generator_reports_progress_and_returns_the_result():
    V, F = disk_mesh(4)
    uv = 0.5 + 0.4 * V[F][:, :, :2]
    gen = iter_bake_texture(F, uv, V[:, :2], V[:, :2], F, uv, smooth_texture(16), size=32)
    fractions = []
    result = run_generator(gen, lambda p: fractions.append(p.fraction))
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert result.image.shape == (32, 32, 4) and result.samples > 0


@pytest.mark.parametrize("change, message", [
    (dict(uv_s=np.zeros((3, 3, 2))), "source UVs uv_s must be"),
    (dict(uv_t=np.full((96, 3, 2), np.nan)), "target UVs uv_t has non-finite"),
    (dict(disk_map=np.zeros((5, 2))), "F_s refers to vertex"),
    (dict(image=np.zeros((4, 4, 5))), "image must be (h,w,c)"),
    (dict(size=0), "bake size must be"),
    (dict(margin=-1), "margin must be"),
    (dict(samples=0), "samples must be"),
])
def test_bad_input_is_named(change, message):
    V, F = disk_mesh(4)
    uv = 0.5 + 0.4 * V[F][:, :, :2]
    args = dict(F_s=F, uv_s=uv, disk_map=V[:, :2], target_disk=V[:, :2], F_t=F, uv_t=uv,
                image=smooth_texture(8))
    kw = {}
    for k, v in change.items():
        (args if k in args else kw)[k] = v
    with pytest.raises(MeshError, match=message.replace("(", r"\(").replace(")", r"\)")):
        bake_texture(*args.values(), **kw)


def test_sample_bilinear_matches_the_reference_and_wraps():
    tex = smooth_texture(16)
    rng = np.random.default_rng(5)
    uv = rng.uniform(-1.5, 2.5, size=(500, 2))
    got = sample_bilinear(tex, uv)
    assert np.abs(got[:, :3] - bilinear_ref(tex.astype(np.float64), uv[:, 0], uv[:, 1])).max() < 1e-5
    assert np.all(got[:, 3] == 1.0)


# --------------------------------------------------------------------------- real faces


def _check_against_references(source, target, tex, size):
    src, tgt = shared_mesh(source), shared_mesh(target)
    reg = registration(source, target)
    res = bake_texture(src.F, src.uv, reg.disk_map, reg.target_disk, tgt.F, tgt.uv, tex, size=size)
    img = rgba(tex)
    W = H = size
    # 1. Random texels against the slow path: the same samples, every step independent.
    rng = np.random.default_rng(6)
    cov = np.argwhere(res.covered)
    texels = cov[rng.choice(len(cov), size=3000, replace=False)]
    want, count = slow_texels(src.F, src.uv, reg.disk_map, reg.target_disk, tgt.F, tgt.uv, img,
                              (W, H), texels)
    full = count == 4
    diff = np.abs(res.image[texels[:, 0], texels[:, 1]] - want).max(axis=1)[full]
    assert np.median(diff) < SAME_SAMPLE / 10 and np.quantile(diff, 0.999) < SAME_SAMPLE
    # 2. Texels at source vertices against the texture at the registration's image of the
    #    vertex, away from seams and island borders (of both UV layouts).
    inner = interior_texels(res.covered)
    seam_t = seam_vertices(tgt.F, tgt.uv)
    seam_s = seam_vertices(src.F, src.uv)
    v = src.F.reshape(-1)
    uv_corner = src.uv.reshape(-1, 2)
    lands = reg.target_face[v]
    ok = ~seam_s[v] & ~seam_t[tgt.F[lands]].any(axis=1)
    ij = np.floor(uv_corner * [W, H]).astype(int)[:, ::-1]
    ok &= (ij >= 0).all(axis=1) & (ij < [H, W]).all(axis=1)
    ij = np.clip(ij, 0, [H - 1, W - 1])
    ok &= inner[ij[:, 0], ij[:, 1]]
    uv_img = np.einsum("ij,ijk->ik", reg.target_bary[v], tgt.uv[lands])
    expect = bilinear_ref(img, uv_img[:, 0], uv_img[:, 1])
    d = np.abs(res.image[ij[:, 0], ij[:, 1]] - expect)[ok][:, :3].max(axis=1)
    assert ok.sum() > 0.5 * len(v)
    assert np.median(d) < MEDIAN_BAR
    return res, np.median(d), np.quantile(diff, 0.999)


def test_ict_pair_bake_matches_the_registration():
    require_data()
    tex = smooth_texture(512)
    res, med, _ = _check_against_references(ICT, ICT_R00, tex, 1024)
    assert res.overlap_samples == 0               # ICT's UVs do not overlap


def test_lps_scan_texture_baked_onto_the_ict_face():
    # The scan is the target (it has the photo texture), the ICT face the source with its
    # own UV layout: the photo lands in ICT's layout, where it can be checked against the
    # photo itself at the registration's image of every ICT vertex.
    require_data()
    from solver.io.read_image import read_image

    tex = read_image(DATA / LPS_TEXTURE)
    assert tex.dtype == np.uint8 and tex.shape == (1024, 1024, 3)
    _check_against_references(ICT, LPS, tex, 1024)


def test_the_scans_landmarks_are_the_same_everywhere():
    # picked once by hand; the benchmark and the picture script carry copies
    import importlib.util

    from helpers import REPO
    from transfer_cases import LPS_LANDMARKS

    for rel in ("benchmarks/bench_transfer.py", "scripts/transfer_pictures.py"):
        spec = importlib.util.spec_from_file_location("copy_" + rel.split("/")[-1][:-3], REPO / rel)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        assert mod.LPS_LANDMARKS == LPS_LANDMARKS, rel
