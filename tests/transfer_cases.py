"""Registrations the transfer tests share (bake, shape keys), computed once per session.

``LPS_LANDMARKS`` are the seven landmarks of the Lee Perry-Smith scan
(``scans/lps_face_R2.5.obj``, which ships without a landmarks file), picked by hand once:
the eye corners where the eyelid slit ends in the texture (``Map-COL.jpg``) and on the
surface, the nose tip (the frontmost vertex), the mouth corners (the frontmost vertex
where the lip lines meet). Checked visually: the ICT face wearing the scan's texture
baked through a registration on these landmarks has the scan's eyes, brows, nose and lips
on its own (the README's picture).
"""

from functools import lru_cache

import numpy as np

from helpers import shared_landmarks, shared_mesh

LPS = "scans/lps_face_R2.5.obj"
LPS_TEXTURE = "scans/Map-COL.jpg"
LPS_LANDMARKS = {"right_eye_outer": 330, "right_eye_inner": 3768, "left_eye_inner": 3023,
                 "left_eye_outer": 725, "nose_tip": 1071, "mouth_right": 651, "mouth_left": 382}
ICT = "ict/ict_neutral_face.obj"
ICT_R00 = "ict/ict_random00_seed2024.obj"
ICT_R00_SMILE = "ict/ict_random00_seed2024_smile.obj"


@lru_cache(maxsize=None)
def registration(source, target):
    """``solver.register`` of two shared meshes (the default method and options)."""
    from solver.register import register

    src, tgt = shared_mesh(source), shared_mesh(target)
    lm = {ICT: None, ICT_R00: None, LPS: LPS_LANDMARKS}
    lm_s = lm.get(source) or shared_landmarks(source)
    lm_t = lm.get(target) or shared_landmarks(target)
    return register(src.V, src.F, tgt.V, tgt.F, lm_s, lm_t, uv_t=tgt.uv)


def smooth_texture(n=512, seed=0):
    """A smooth RGB test texture (n,n,3) float32 whose every texel differs: sums of a few
    low-frequency waves, so a wrong UV reads a visibly different colour while the
    bilinear sampling error between neighbouring samples stays small."""
    rng = np.random.default_rng(seed)
    v, u = (np.mgrid[0:n, 0:n] + 0.5) / n
    out = np.empty((n, n, 3), dtype=np.float32)
    for c in range(3):
        f = rng.uniform(3, 9, size=(3, 2))
        ph = rng.uniform(0, 2 * np.pi, size=3)
        waves = sum(np.sin(2 * np.pi * (fx * u + fy * v) + p) for (fx, fy), p in zip(f, ph))
        out[:, :, c] = 0.5 + waves / 6.5
    return out
