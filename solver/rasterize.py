"""Scanline rasterisation of triangles onto a pixel grid, vectorised (docs/math.md section 13).

A pixel grid of ``width`` x ``height`` samples each pixel ``(row i, column j)`` at the point
``(j + ox, i + oy)`` of pixel coordinates (``x`` along columns, ``y`` along rows; the offset
``(ox, oy)`` in [0, 1) picks the sample inside the pixel: 0.5, 0.5 is its centre). A triangle
covers the samples inside it or on its edges, so samples on an edge shared by two triangles
belong to both (the two compute the edge's crossing of a row from the same endpoint, so no
sample on a shared edge is missed by both).

Triangles are cut into *spans*: one run of consecutive covered samples per triangle and
row, ``(triangle, row, first column, count)``. Spans are cheap to store (a triangle of ``r``
rows has ``r`` of them) and the samples of a span are consecutive pixels, so a caller can
walk them in chunks of bounded size.
"""

from typing import NamedTuple

import numpy as np


class Spans(NamedTuple):
    """Runs of covered samples, one per triangle and row (see the module docstring).

    Attributes
    ----------
    tri : (s,) int64
        Triangle of each span.
    row : (s,) int64
        Pixel row.
    col : (s,) int64
        First pixel column.
    count : (s,) int64
        Number of consecutive pixels (>= 1).
    """

    tri: np.ndarray
    row: np.ndarray
    col: np.ndarray
    count: np.ndarray


def ramp(counts):
    """``0 .. c-1`` for every count, concatenated.

    Parameters
    ----------
    counts : (k,) int64, non-negative

    Returns
    -------
    (sum(counts),) int64
    """
    counts = np.asarray(counts, dtype=np.int64)
    ends = np.cumsum(counts)
    total = int(ends[-1]) if len(ends) else 0
    return np.arange(total, dtype=np.int64) - np.repeat(ends - counts, counts)


def triangle_spans(P, width, height, offset=(0.5, 0.5)):
    """The covered samples of every triangle, as spans.

    Parameters
    ----------
    P : (m,3,2) float64
        Triangle corners in pixel coordinates (either orientation; degenerate triangles
        cover nothing).
    width, height : int
        Grid size in pixels; samples outside it are dropped.
    offset : (2,) float
        Sample position ``(ox, oy)`` inside each pixel.

    Returns
    -------
    Spans
    """
    P = np.asarray(P, dtype=np.float64)
    ox, oy = float(offset[0]), float(offset[1])
    m = len(P)
    empty = Spans(*(np.zeros(0, np.int64) for _ in range(4)))
    if m == 0:
        return empty
    # Counter-clockwise corners: left edges then go down (dy < 0), right edges up.
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    area2 = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    P = np.where((area2 < 0)[:, None, None], P[:, [0, 2, 1]], P)
    keep = np.flatnonzero(np.abs(area2) > 0)
    r0 = np.ceil(P[:, :, 1].min(axis=1) - oy).astype(np.int64)
    r1 = np.floor(P[:, :, 1].max(axis=1) - oy).astype(np.int64)
    r0 = np.maximum(r0, 0)
    r1 = np.minimum(r1, int(height) - 1)
    nrows = np.zeros(m, dtype=np.int64)
    nrows[keep] = np.maximum(r1[keep] - r0[keep] + 1, 0)
    tri = np.repeat(np.arange(m, dtype=np.int64), nrows)
    row = r0[tri] + ramp(nrows)
    y = row + oy
    x_lo = np.full(len(tri), -np.inf)
    x_hi = np.full(len(tri), np.inf)
    for k in range(3):
        a, b = P[:, k], P[:, (k + 1) % 3]
        dy = b[:, 1] - a[:, 1]
        # Each edge's crossing is computed from its lower endpoint (lexicographic in y, x),
        # so the two triangles sharing an edge get bit-identical crossings.
        a_low = (a[:, 1] < b[:, 1]) | ((a[:, 1] == b[:, 1]) & (a[:, 0] <= b[:, 0]))
        lo = np.where(a_low[:, None], a, b)
        hi = np.where(a_low[:, None], b, a)
        flat = hi[:, 1] == lo[:, 1]        # a horizontal edge bounds no row (dy == 0)
        slope = (hi[:, 0] - lo[:, 0]) / np.where(flat, 1.0, hi[:, 1] - lo[:, 1])
        xk = lo[tri, 0] + (y - lo[tri, 1]) * slope[tri]
        d = dy[tri]
        x_lo = np.where(d < 0, np.maximum(x_lo, xk), x_lo)
        x_hi = np.where(d > 0, np.minimum(x_hi, xk), x_hi)
    c0 = np.maximum(np.ceil(x_lo - ox), 0)
    c1 = np.minimum(np.floor(x_hi - ox), int(width) - 1)
    ok = c1 >= c0
    if not ok.any():
        return empty
    c0 = c0[ok].astype(np.int64)
    return Spans(tri[ok], row[ok], c0, c1[ok].astype(np.int64) - c0 + 1)


def span_chunks(spans, max_samples):
    """Split spans into consecutive groups of at most ``max_samples`` samples each.

    A span longer than ``max_samples`` forms a group of its own.

    Parameters
    ----------
    spans : Spans
    max_samples : int

    Returns
    -------
    list of slice
        Slices into the span arrays.
    """
    ends = np.cumsum(spans.count)
    out = []
    start = 0
    done = 0
    n = len(ends)
    while start < n:
        stop = int(np.searchsorted(ends, done + max_samples, side="right"))
        stop = max(stop, start + 1)
        out.append(slice(start, stop))
        done = int(ends[stop - 1])
        start = stop
    return out


def rasterize_ids(P, width, height, offset=(0.5, 0.5), fill=-1):
    """Id image: every pixel gets the index of a triangle covering its sample.

    Where triangles overlap (or share an edge through a sample), the highest index wins.

    Parameters
    ----------
    P : (m,3,2) float64
        Triangle corners in pixel coordinates.
    width, height : int
    offset : (2,) float
    fill : int
        Value of pixels no triangle covers.

    Returns
    -------
    ids : (height, width) int32
    """
    ids = np.full(int(height) * int(width), fill, dtype=np.int32)
    spans = triangle_spans(P, width, height, offset)
    for sl in span_chunks(spans, 1 << 22):
        cnt = spans.count[sl]
        pix = np.repeat(spans.row[sl] * int(width) + spans.col[sl], cnt) + ramp(cnt)
        ids[pix] = np.repeat(spans.tri[sl], cnt)
    return ids.reshape(int(height), int(width))
