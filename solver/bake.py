"""Bake the target's texture into the source's own UV layout (docs/math.md section 13).

Every texture sample of the output (``samples x samples`` per texel) goes through the maps
exactly:

1. the sample's point in the source's UV layout lies in one source triangle (scanline
   rasterisation of the source's UV triangles, :mod:`solver.rasterize`);
2. the disk map ``f`` is linear on that triangle, so the sample's image in the target disk
   is the same barycentric combination of its corners' ``disk_map`` (one affine map per
   source face, from texel coordinates to the disk);
3. that point lies in one triangle of the target's disk map, found by
   :class:`~solver.raster_locator.RasterLocator`, with its barycentric coordinates;
4. the target UV is that combination of *that one face's* corner UVs, so a source triangle
   that straddles a seam of the target's UV layout still reads each side from its own
   island (interpolating per-corner UVs across the source triangle, as the ``uv`` of a
   registration does, would smear the texture between the islands);
5. the target image is sampled there bilinearly (wrapping at the image borders, as
   Blender's *Repeat* extension does).

A texel is the mean of its samples that fell in a source triangle (a texel on an island's
border averages the samples inside). Texels no sample reached get the colour of the
nearest covered texel when it is at most ``margin`` texels away (the usual bake margin,
so mipmaps and bilinear lookups at island borders do not bleed the background in), then
``fill`` (transparent by default).

Images are ``(height, width, channels)`` arrays whose row 0 is the bottom of the image
(``v`` from 0 at row 0 to 1 at the top, as in Blender's ``Image.pixels``; files store the
top row first, see :mod:`solver.io.read_image`). Texel ``(i, j)`` covers
``u in [j/W, (j+1)/W], v in [i/H, (i+1)/H]``.
"""

import time
from typing import NamedTuple

import numpy as np

from .errors import MeshError
from .raster_locator import RasterLocator
from .rasterize import ramp, span_chunks, triangle_spans
from .run_generator import run_generator

#: Largest output side accepted.
MAX_SIZE = 16384
#: Samples processed per step (small enough that a step's arrays stay in the processor's cache).
CHUNK_SAMPLES = 1 << 16


class BakeProgress(NamedTuple):
    """State yielded by :func:`iter_bake_texture`: ``stage``, ``fraction`` in [0, 1], ``message``."""

    stage: str
    fraction: float
    message: str


class BakeResult(NamedTuple):
    """Result of :func:`bake_texture`.

    Attributes
    ----------
    image : (H,W,4) float32
        The baked texture, row 0 at the bottom; alpha is the target image's (1 when it has
        none) inside the islands and the margin, ``fill`` outside.
    covered : (H,W) bool
        Texels at least one sample of which fell in a source UV triangle.
    samples : int
        Samples taken (in the source's islands).
    outside_samples : int
        Samples whose disk image lay outside the target's disk polygon (snapped onto its
        boundary; only along the rim).
    overlap_samples : int
        Samples that fell in more than one source triangle: overlapping UV islands (each
        such texel shows one of the faces) or, rarely, a sample exactly on a shared edge.
    seconds : dict
        ``locator``, ``samples``, ``margin`` and ``total``.
    skipped_faces : int
        Source faces not baked because they are not registered (a corner's ``disk_map`` is
        NaN: a carried piece or a part cut away, docs/math.md section 12).
    """

    image: np.ndarray
    covered: np.ndarray
    samples: int
    outside_samples: int
    overlap_samples: int
    seconds: dict
    skipped_faces: int = 0


def bake_texture(F_s, uv_s, disk_map, target_disk, F_t, uv_t, image, *, size=None, margin=8,
                 samples=2, fill=(0.0, 0.0, 0.0, 0.0), callback=None):
    """Bake the target's texture into the source's UV layout through a registration.

    Parameters
    ----------
    F_s : (m_s,3) int64
        Source faces.
    uv_s : (m_s,3,2) float64
        The source's own UVs per face corner (the layout to bake into).
    disk_map : (n_s,2) float64
        Where each source vertex lands in the target disk (``Registration.disk_map``); a
        source face with a NaN corner (not registered) is not baked.
    target_disk : (n_t,2) float64
        The target's disk map (``Registration.target_disk``); target faces with a NaN
        corner (off the disk the registration computed on) are left out.
    F_t : (m_t,3) int64
        Target faces.
    uv_t : (m_t,3,2) float64
        The target's UVs per face corner (those of ``image``).
    image : (h,w,c) array, c in {1, 3, 4}
        The target's texture, row 0 at the bottom; uint8, uint16 or float values.
    size : int or (int, int), optional
        Output ``width`` or ``(width, height)``; default the target image's.
    margin : int
        Texels of dilation around the islands.
    samples : int
        Samples per texel along each axis (2: 2 x 2 supersampling).
    fill : (4,) float
        RGBA of texels beyond the margin.
    callback : callable, optional
        Called with each :class:`BakeProgress`.

    Returns
    -------
    BakeResult

    Raises
    ------
    MeshError
        Bad shapes or values (named).
    """
    gen = iter_bake_texture(F_s, uv_s, disk_map, target_disk, F_t, uv_t, image, size=size,
                            margin=margin, samples=samples, fill=fill)
    return run_generator(gen, callback)


def iter_bake_texture(F_s, uv_s, disk_map, target_disk, F_t, uv_t, image, *, size=None, margin=8,
                      samples=2, fill=(0.0, 0.0, 0.0, 0.0)):
    """Generator form of :func:`bake_texture`: yields :class:`BakeProgress` about every
    million samples, returns the :class:`BakeResult`. Parameters as there."""
    t0 = time.perf_counter()
    a = _checked(F_s, uv_s, disk_map, target_disk, F_t, uv_t, image, size, margin, samples, fill)
    W, H = a["size"]
    yield BakeProgress("locator", 0.0, f"indexing {len(a['F_t'])} target disk faces")
    locator = RasterLocator(a["target_disk"], a["F_t"])
    seconds = {"locator": time.perf_counter() - t0}
    t1 = time.perf_counter()
    P_s = a["uv_s"] * np.array([W, H], dtype=np.float64)
    to_disk = _affine_maps(P_s, a["disk_map"][a["F_s"]])
    to_uv = _affine_maps(a["target_disk"][a["F_t"]], a["uv_t"])
    img = a["image"].reshape(-1, 4).view(np.complex128).ravel()   # one 16-byte texel per item
    img_shape = a["image"].shape[:2]
    acc = np.zeros((H * W, 4), dtype=np.float32)
    acc_c = acc.view(np.complex128).ravel()     # one RGBA texel per item
    cnt = np.zeros(H * W, dtype=np.uint8)        # samples per texel (<= 64)
    offsets = (np.arange(samples) + 0.5) / samples
    passes = [(ox, oy) for oy in offsets for ox in offsets]
    sp = triangle_spans(P_s, W, H, passes[0])
    total = max(int(sp.count.sum()) * len(passes), 1)
    n_samples = n_outside = n_overlap = 0

    def add(p, pix, u, v):
        # A texel met twice in one step (overlapping islands) keeps one sample, and is
        # counted once, so the mean stays right.
        nonlocal n_overlap, n_samples
        col = _sample_c(img, img_shape, u, v).view(np.float32)
        acc_c[pix] = (acc_c.take(pix).view(np.float32) + col).view(np.complex128)
        n_overlap += int(np.count_nonzero(cnt.take(pix) > p))
        cnt[pix] += 1
        n_samples += len(pix)

    for p, (ox, oy) in enumerate(passes):
        if p:
            sp = triangle_spans(P_s, W, H, (ox, oy))
        later = []                      # samples the fast locator left to the exact one
        for sl in span_chunks(sp, CHUNK_SAMPLES):
            pix, x, y = _chunk_disk_points(sp, sl, to_disk, W, ox, oy)
            face = locator.locate_faces(x, y, defer=True)[0]
            left = face < 0
            if left.any():
                later.append((pix[left], x[left], y[left]))
                keep = ~left
                pix, x, y, face = pix[keep], x[keep], y[keep], face[keep]
            add(p, pix, *_apply(to_uv, face, x, y))
            yield BakeProgress("samples", 0.05 + 0.9 * n_samples / total,
                               f"baking: {_count(n_samples)} of {_count(total)} samples")
        if later:
            pix, x, y = (np.concatenate(c) for c in zip(*later))
            face, snapped, snapped_bary = locator.locate_faces(x, y)
            u, v = _apply(to_uv, face, x, y)
            if len(snapped):
                T = a["uv_t"][face[snapped]]
                u[snapped], v[snapped] = np.einsum("ij,ijk->ik", snapped_bary, T).T
            add(p, pix, u, v)
            n_outside += len(snapped)
    seconds["samples"] = time.perf_counter() - t1
    yield BakeProgress("margin", 0.95, f"margin of {a['margin']} texels")
    t2 = time.perf_counter()
    covered = cnt > 0
    acc.reshape(-1)[:] *= np.repeat(1.0 / np.maximum(cnt, 1).astype(np.float32), 4)
    out_img = _dilate(acc.reshape(H, W, 4), covered.reshape(H, W), a["margin"], a["fill"])
    seconds["margin"] = time.perf_counter() - t2
    seconds["total"] = time.perf_counter() - t0
    yield BakeProgress("done", 1.0, f"baked {W} x {H} in {seconds['total']:.2f} s")
    return BakeResult(out_img, covered.reshape(H, W), n_samples, n_outside, n_overlap, seconds,
                      a["skipped"])


def _count(n):
    return f"{n / 1e6:.1f} M" if n >= 1e6 else f"{n:,}"


def _affine_maps(P, D):
    """Per triangle, the affine map taking the corners ``P`` to the corners ``D``.

    Parameters
    ----------
    P, D : (m,3,2) float64

    Returns
    -------
    list of six (m,) float64
        ``(M00, M01, t0, M10, M11, t1)`` with ``d = M p + t``; zeros for a degenerate
        ``P`` triangle (it covers no sample).
    """
    E = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]], axis=2)      # (m,2,2) columns e1, e2
    G = np.stack([D[:, 1] - D[:, 0], D[:, 2] - D[:, 0]], axis=2)
    det = E[:, 0, 0] * E[:, 1, 1] - E[:, 0, 1] * E[:, 1, 0]
    ok = det != 0
    inv = np.zeros_like(E)
    inv[ok, 0, 0] = E[ok, 1, 1] / det[ok]
    inv[ok, 1, 1] = E[ok, 0, 0] / det[ok]
    inv[ok, 0, 1] = -E[ok, 0, 1] / det[ok]
    inv[ok, 1, 0] = -E[ok, 1, 0] / det[ok]
    M = G @ inv
    t = D[:, 0] - np.einsum("mij,mj->mi", M, P[:, 0])
    t[~ok] = 0.0
    cols = (M[:, 0, 0], M[:, 0, 1], t[:, 0], M[:, 1, 0], M[:, 1, 1], t[:, 1])
    return [np.ascontiguousarray(c) for c in cols]


def _apply(maps, face, x, y):
    """The affine maps of ``face`` applied to the points (x, y): (u, v)."""
    a00, a01, t0, a10, a11, t1 = (c.take(face) for c in maps)
    return a00 * x + a01 * y + t0, a10 * x + a11 * y + t1


def _chunk_disk_points(sp, sl, to_disk, W, ox, oy):
    """Flat texel index and disk point (x, y) of every sample of the spans ``sl``.

    Along a span the disk point moves by the first column of its face's map per texel.
    """
    cnt = sp.count[sl]
    tri = sp.tri[sl]
    a00, a01, t0, a10, a11, t1 = (c.take(tri) for c in to_disk)
    x0 = sp.col[sl] + ox
    y0 = sp.row[sl] + oy
    k = ramp(cnt)
    x = np.repeat(a00 * x0 + a01 * y0 + t0, cnt) + k * np.repeat(a00, cnt)
    y = np.repeat(a10 * x0 + a11 * y0 + t1, cnt) + k * np.repeat(a10, cnt)
    pix = np.repeat(sp.row[sl] * W + sp.col[sl], cnt) + k
    return pix, x, y


def sample_bilinear(image, uv):
    """Bilinear sample of an image at UVs, wrapping at the borders (Blender's *Repeat*).

    Parameters
    ----------
    image : (h,w,c) array
        Row 0 at the bottom (``v = 0``); texel ``(i, j)`` is centred on
        ``((j + 0.5)/w, (i + 0.5)/h)``. Integer types are scaled to [0, 1].
    uv : (p,2) float64

    Returns
    -------
    (p,4) float32
        RGBA (alpha 1 when the image has none).
    """
    img = _image_float(image)
    uv = np.asarray(uv, dtype=np.float64)
    flat = img.reshape(-1, 4).view(np.complex128).ravel()
    out = _sample_c(flat, img.shape[:2], uv[:, 0], uv[:, 1])
    return out.view(np.float32).reshape(-1, 4)


def _sample_c(flat, shape, u, v):
    """Bilinear sample of an RGBA float32 image viewed as one complex128 per texel.

    The arithmetic runs on the gathered texels as flat float32 arrays (weights repeated
    per channel): numpy is several times slower on (p,4) arrays broadcast against (p,1).
    """
    h, w = shape
    x = u * w - 0.5
    y = v * h - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = np.repeat((x - x0).astype(np.float32), 4)
    fy = np.repeat((y - y0).astype(np.float32), 4)
    ix = x0.astype(np.int64)
    iy = y0.astype(np.int64)
    if len(ix) and ix.min() >= 0 and ix.max() < w - 1:
        i0, i1 = ix, ix + 1
    else:                                   # wrap around (Repeat)
        i0 = np.mod(ix, w)
        i1 = np.where(i0 + 1 == w, 0, i0 + 1)
    if len(iy) and iy.min() >= 0 and iy.max() < h - 1:
        r0 = iy * w
        r1 = r0 + w
    else:
        r0 = np.mod(iy, h) * w
        r1 = np.where(r0 + w == h * w, 0, r0 + w)

    def px(idx):
        return flat.take(idx).view(np.float32)

    a = px(r0 + i0)
    top = a + (px(r0 + i1) - a) * fx
    a = px(r1 + i0)
    bot = a + (px(r1 + i1) - a) * fx
    top += (bot - top) * fy
    return top.view(np.complex128)


def _dilate(img, covered, margin, fill):
    """Grow the islands by ``margin`` rings of texels, then paint the rest ``fill``.

    Ring ``k`` is the texels not yet painted with a painted 8-neighbour; each copies one
    of them, an edge neighbour before a corner one (as Blender's *Extend* margin). Only
    texels within ``margin`` (Chebyshev distance) of an island are visited.
    """
    H, W = covered.shape
    if margin > 0 and covered.any() and not covered.all():
        flat = img.reshape(H * W, 4).view(np.complex128).ravel()
        near = _grow(_grow(covered, margin, 0), margin, 1) & ~covered
        todo = np.flatnonzero(near)
        painted = covered.reshape(-1).copy()
        rows, cols = np.divmod(todo, W)
        # edge neighbours first, then corners: a texel copies the first painted one
        steps = ((0, -1), (0, 1), (-1, 0), (1, 0), (-1, -1), (-1, 1), (1, -1), (1, 1))
        for _ring in range(margin):
            if not len(todo):
                break
            src = np.full(len(todo), -1, dtype=np.int64)
            for dr, dc in steps:
                ok = (rows + dr >= 0) & (rows + dr < H) & (cols + dc >= 0) & (cols + dc < W)
                nb = np.where(ok, todo + (dr * W + dc), 0)
                src = np.where((src < 0) & ok & painted.take(nb), nb, src)
            now = src >= 0
            flat[todo[now]] = flat.take(src[now])
            painted[todo[now]] = True
            todo, rows, cols = todo[~now], rows[~now], cols[~now]
        covered = painted.reshape(H, W)
    img.reshape(H * W, 4)[~covered.reshape(-1)] = fill
    return img


def _grow(mask, r, axis):
    """``mask`` (2-D) dilated by ``r`` cells both ways along ``axis``: a running OR over
    windows of ``2r + 1`` cells, built by doubling the window (a few whole-array ORs)."""
    n = mask.shape[axis]
    L = 2 * r + 1
    shape = list(mask.shape)
    shape[axis] += 2 * r
    f = np.zeros(shape, dtype=bool)

    def cut(lo, hi):
        return (slice(lo, hi), slice(None)) if axis == 0 else (slice(None), slice(lo, hi))

    f[cut(r, r + n)] = mask
    N = shape[axis]
    w = 1                              # f[i] = OR of the padded mask over [i, i + w)
    while 2 * w <= L:
        f[cut(0, N - w)] |= f[cut(w, N)]
        w *= 2
    if w < L:
        f[cut(0, N - (L - w))] |= f[cut(L - w, N)]
    return f[cut(0, n)]


def _checked(F_s, uv_s, disk_map, target_disk, F_t, uv_t, image, size, margin, samples, fill):
    """Coerced and validated inputs (MeshError naming the bad one)."""
    F_s = np.asarray(F_s, dtype=np.int64)
    F_t = np.asarray(F_t, dtype=np.int64)
    for name, F in (("source faces F_s", F_s), ("target faces F_t", F_t)):
        if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
            raise MeshError(f"{name} must be (m,3) int with m >= 1, got shape {F.shape}")
    arrays = {}
    for name, x, shape in (("source UVs uv_s", uv_s, (len(F_s), 3, 2)),
                           ("target UVs uv_t", uv_t, (len(F_t), 3, 2)),
                           ("disk_map", disk_map, None), ("target_disk", target_disk, None)):
        x = np.asarray(x, dtype=np.float64)
        if shape is not None and x.shape != shape:
            raise MeshError(f"{name} must be {shape} (one UV per face corner), got shape {x.shape}")
        if shape is None and (x.ndim != 2 or x.shape[1] != 2):
            raise MeshError(f"{name} must be (n,2) float, got shape {x.shape}")
        if shape is None and not np.any(np.isinf(x)) and np.isfinite(x).all(axis=1).any():
            pass  # NaN rows: vertices off the registered disk, their faces left out below
        elif not np.all(np.isfinite(x)):
            raise MeshError(f"{name} has non-finite values (first at row "
                            f"{int(np.argmax(~np.isfinite(x.reshape(len(x), -1)).all(axis=1)))})")
        arrays[name.split()[-1]] = x
    for name, F, n in (("F_s", F_s, len(arrays["disk_map"])), ("F_t", F_t, len(arrays["target_disk"]))):
        if F.min() < 0 or F.max() >= n:
            raise MeshError(f"{name} refers to vertex {int(F.max() if F.max() >= n else F.min())}, "
                            f"out of range for {n} vertices")
    F_s, uv_s_in, skipped = _registered_faces(F_s, arrays["uv_s"], arrays["disk_map"], "source")
    F_t, uv_t_in, _ = _registered_faces(F_t, arrays["uv_t"], arrays["target_disk"], "target")
    arrays["uv_s"], arrays["uv_t"] = uv_s_in, uv_t_in
    img = _image_float(image)
    if size is None:
        size = (img.shape[1], img.shape[0])
    elif np.ndim(size) == 0:
        size = (int(size), int(size))
    W, H = (int(s) for s in size)
    if not (1 <= W <= MAX_SIZE and 1 <= H <= MAX_SIZE):
        raise MeshError(f"bake size must be 1..{MAX_SIZE} texels per side, got {W} x {H}")
    if int(margin) != margin or margin < 0:
        raise MeshError(f"margin must be a whole number of texels >= 0, got {margin}")
    if int(samples) != samples or not 1 <= samples <= 8:
        raise MeshError(f"samples must be 1..8 per axis, got {samples}")
    fill = np.asarray(fill, dtype=np.float32).reshape(-1)
    if fill.shape != (4,) or not np.all(np.isfinite(fill)):
        raise MeshError(f"fill must be 4 finite values (RGBA), got {fill.tolist()}")
    return dict(F_s=F_s, F_t=F_t, uv_s=arrays["uv_s"], uv_t=arrays["uv_t"],
                disk_map=np.nan_to_num(arrays["disk_map"]), target_disk=np.nan_to_num(arrays["target_disk"]),
                image=img, size=(W, H), margin=int(margin), fill=fill, skipped=skipped)


def _registered_faces(F, uv, disk, which):
    """The faces whose corners all have a (finite) disk position, their UVs, and how many
    were left out."""
    ok = np.isfinite(disk[F]).all(axis=(1, 2))
    if not ok.any():
        raise MeshError(f"no {which} face has all its corners on the registered disk")
    return F[ok], uv[ok], int(np.count_nonzero(~ok))


def _image_float(image):
    """The target image as (h,w,4) float32 in [0,1] for integer types (alpha 1 if absent)."""
    img = np.asarray(image)
    if img.ndim == 2:
        img = img[:, :, None]
    if img.ndim != 3 or img.shape[2] not in (1, 2, 3, 4) or img.shape[0] < 1 or img.shape[1] < 1:
        raise MeshError(f"image must be (h,w,c) with c in 1..4 channels, got shape {img.shape}")
    if np.issubdtype(img.dtype, np.integer):
        scale = float(np.iinfo(img.dtype).max)
        img = img.astype(np.float32) / scale
    elif np.issubdtype(img.dtype, np.floating):
        img = img.astype(np.float32, copy=False)
        if not np.all(np.isfinite(img)):
            raise MeshError("image has non-finite values")
    else:
        raise MeshError(f"image must be numeric, got dtype {img.dtype}")
    c = img.shape[2]
    if c == 4:
        return np.ascontiguousarray(img)
    out = np.ones(img.shape[:2] + (4,), dtype=np.float32)
    if c in (1, 2):
        out[:, :, :3] = img[:, :, :1]
        if c == 2:
            out[:, :, 3] = img[:, :, 1]
    else:
        out[:, :, :3] = img
    return out
