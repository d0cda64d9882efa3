"""Procedural face-like disk surfaces for the demo (no data files needed).

Two visibly different "faces": height fields over an elliptic disk with eye sockets, brows,
a nose, cheeks, lips and a chin. The source is a wider, rounder face with a broad smile
(mouth corners raised, cheeks lifted), the target a longer, narrower, neutral face with a
longer nose; they are triangulated differently (a jittered hexagonal grid and a sunflower
spiral, both Delaunay), the seven named landmarks are placed exactly on vertices, and the
target has per-corner UVs (a frontal projection). Faces look along +z with +y up; the
subject's right is -x.
"""

import numpy as np
from scipy.spatial import Delaunay

LANDMARK_NAMES = ("right_eye_outer", "right_eye_inner", "left_eye_inner", "left_eye_outer",
                  "nose_tip", "mouth_right", "mouth_left")

# Proportions of the two demo faces (units: about a decimetre).
# smile: how far the mouth corners rise above the middle of the mouth; cheek_y: height of
# the cheek pads over the nose tip (a smile lifts them).
_STYLES = {
    "source": dict(rx=0.85, ry=0.98, eye_y=0.24, eye_dx=0.31, eye_w=0.13, nose_y=-0.12,
                   nose_h=0.22, nose_w=0.14, mouth_y=-0.44, mouth_w=0.27, smile=0.09,
                   brow=0.07, cheek=0.10, cheek_y=0.08, lip=0.045, dome=0.38, chin=0.05),
    "target": dict(rx=0.79, ry=1.05, eye_y=0.30, eye_dx=0.29, eye_w=0.11, nose_y=-0.16,
                   nose_h=0.30, nose_w=0.09, mouth_y=-0.52, mouth_w=0.20, smile=0.0,
                   brow=0.10, cheek=0.07, cheek_y=0.0, lip=0.07, dome=0.40, chin=0.09),
}


def _g(x, y, cx, cy, sx, sy):
    return np.exp(-(((x - cx) / sx) ** 2 + ((y - cy) / sy) ** 2))


def _height(x, y, s):
    """Face height field z(x, y) for the style dict s."""
    u = x / s["rx"]
    v = y / s["ry"]
    z = s["dome"] * (1.0 - 0.75 * u ** 2 - 0.35 * v ** 2 - 0.15 * u ** 4)
    ey, edx = s["eye_y"], s["eye_dx"]
    for sg in (-1.0, 1.0):
        z -= 0.09 * _g(x, y, sg * edx, ey, 0.16, 0.10)                     # eye socket
        z += 0.03 * _g(x, y, sg * edx, ey, 0.07, 0.04)                     # eyeball
        z += s["brow"] * _g(x, y, sg * edx, ey + 0.17, 0.22, 0.06)         # brow ridge
        z += s["cheek"] * _g(x, y, sg * 0.45 * s["rx"] / 0.8, s["nose_y"] + s["cheek_y"], 0.18, 0.16)
        z += 0.04 * _g(x, y, sg * 0.09, s["nose_y"] + 0.02, 0.05, 0.04)    # nostril wing
    # Nose: a ridge from between the eyes to the tip, widening downwards, and the tip.
    t = np.clip((ey - y) / (ey - s["nose_y"]), 0.0, 1.2)
    ridge = np.where(y < ey + 0.05, t ** 1.3, 0.0)
    width = 0.05 + s["nose_w"] * t
    fall = np.exp(-np.clip((s["nose_y"] - y) / 0.09, 0.0, None) ** 2)  # under the tip
    z += s["nose_h"] * ridge * np.exp(-(x / width) ** 2) * fall
    z += 0.05 * _g(x, y, 0.0, s["nose_y"], 0.06, 0.05)
    # Lips and mouth groove along the mouth line (a parabola through the corners: a smile
    # bends it up), chin.
    mw = s["mouth_w"]
    my = s["mouth_y"] + s["smile"] * np.minimum((x / mw) ** 2, 1.5)
    z += s["lip"] * _g(x, y - my, 0.0, 0.045, mw * 0.85, 0.035)
    z += s["lip"] * 1.1 * _g(x, y - my, 0.0, -0.05, mw * 0.75, 0.045)
    z -= 0.02 * _g(x, y - my, 0.0, 0.0, mw, 0.012)
    z += s["chin"] * _g(x, y, 0.0, s["mouth_y"] - 0.33, 0.25, 0.12)
    return z


def _landmark_xy(s):
    ey, edx, ew = s["eye_y"], s["eye_dx"], s["eye_w"]
    return np.array([
        [-(edx + ew), ey], [-(edx - ew), ey], [edx - ew, ey], [edx + ew, ey],
        [0.0, s["nose_y"]], [-s["mouth_w"], s["mouth_y"] + s["smile"]],
        [s["mouth_w"], s["mouth_y"] + s["smile"]],
    ])


def _points(kind, s, h, rng):
    """Boundary points on the ellipse, interior points, landmark points (first after boundary)."""
    rx, ry = s["rx"], s["ry"]
    per = np.pi * (3 * (rx + ry) - np.sqrt((3 * rx + ry) * (rx + 3 * ry)))
    nb = int(np.ceil(per / h))
    t = np.linspace(0.0, 2 * np.pi, nb, endpoint=False)
    B = np.c_[rx * np.cos(t), ry * np.sin(t)]
    if kind == "hex":
        ys = np.arange(-ry, ry + h, h * np.sqrt(3) / 2)
        pts = [np.c_[np.arange(-rx, rx + h, h) + (i % 2) * h / 2, np.full(len(np.arange(-rx, rx + h, h)), y)]
               for i, y in enumerate(ys)]
        I = np.concatenate(pts)
        I += rng.uniform(-0.15, 0.15, I.shape) * h
    else:  # sunflower spiral over the ellipse
        area = np.pi * rx * ry
        n = int(area / (h * h * np.sqrt(3) / 2))
        i = np.arange(n) + 0.5
        r = np.sqrt(i / n)
        a = i * np.pi * (3.0 - np.sqrt(5.0))
        I = np.c_[rx * r * np.cos(a), ry * r * np.sin(a)]
    L = _landmark_xy(s)
    # Keep interior points away from the boundary and from the landmarks.
    rad = np.sqrt((I[:, 0] / rx) ** 2 + (I[:, 1] / ry) ** 2)
    keep = rad < 1.0 - 0.7 * h / min(rx, ry)
    d = np.linalg.norm(I[:, None, :] - L[None], axis=2).min(axis=1)
    keep &= d > 0.5 * h
    return B, L, I[keep]


def demo_face(which="source", resolution=None, seed=0):
    """A procedural face-like disk surface with the seven named landmarks.

    Parameters
    ----------
    which : {'source', 'target'}
        'source': wider, rounder, smiling face on a jittered hexagonal grid (about 7.5K
        faces);
        'target': longer, narrower, neutral face with a longer nose on a sunflower
        spiral (about 12K faces).
    resolution : float, optional
        Target edge length (default 0.028 for the source, 0.022 for the target).
    seed : int
        Seed of the grid jitter.

    Returns
    -------
    V : (n,3) float64
        Vertices; faces look along +z, +y up, subject's right is -x.
    F : (m,3) int64
        Triangles, counter-clockwise seen from +z (disk topology, one boundary loop).
    uv : (m,3,2) float64
        Per-corner UVs in [0,1]^2 (a frontal projection of the face's bounding box).
    landmarks : dict of str -> int
        The seven named landmark vertex ids.
    """
    if which not in _STYLES:
        raise ValueError(f"which must be 'source' or 'target', got {which!r}")
    s = _STYLES[which]
    h = resolution or (0.028 if which == "source" else 0.022)
    rng = np.random.default_rng(seed)
    B, L, I = _points("hex" if which == "source" else "spiral", s, h, rng)
    XY = np.concatenate([B, L, I])
    F = Delaunay(XY).simplices.astype(np.int64)
    e1 = XY[F[:, 1]] - XY[F[:, 0]]
    e2 = XY[F[:, 2]] - XY[F[:, 0]]
    neg = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    F[neg] = F[neg][:, ::-1]
    # Drop slivers along the hull (near-collinear boundary triples) so every face is sound.
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    F = F[area > 1e-3 * h * h]
    V = np.c_[XY, _height(XY[:, 0], XY[:, 1], s)]
    lo = XY.min(axis=0)
    span = (XY.max(axis=0) - lo).max()
    uv_v = (XY - lo) / span
    uv = uv_v[F]
    landmarks = {nm: int(len(B) + i) for i, nm in enumerate(LANDMARK_NAMES)}
    return V, F, uv, landmarks
