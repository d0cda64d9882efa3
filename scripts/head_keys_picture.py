"""The README's picture of a shape key carried onto a full head: the smile of an ICT identity
(``ict/ict_random00_seed2024_smile.obj``, a face mask) carried onto ICT-FaceKit's full head
(56 pieces), whose eyeballs, teeth and lashes the face mask does not have: they follow the
surface around them as a whole (solver.carry.piece_offsets).

    python scripts/head_keys_picture.py [--out out/heads] [--docs docs/images]

Writes ``head_smile.png`` (and ``head_smile.json``: the errors against the ICT model's own
smile, which is the same for every identity) to ``--out``; with ``--docs``, copies the
picture there. Needs ../shared/data. Flat-shaded triangles (matplotlib), no renderer.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts"))

from head_picture import PIECE_COLOURS, PIECE_GROUPS, draw, load, plt, publish  # noqa: E402

from solver import register, transfer_shape_keys  # noqa: E402
from solver.pieces import mesh_pieces  # noqa: E402

SKIN = (0.86, 0.74, 0.66, 1.0)


def colours(F, fp, skin_alpha=1.0):
    """Skin, and each group of pieces in its colour."""
    import matplotlib

    c = np.tile(SKIN, (len(F), 1))
    c[:, 3] = skin_alpha
    for name, ids in PIECE_GROUPS.items():
        c[np.isin(fp, ids)] = matplotlib.colors.to_rgba(PIECE_COLOURS[name])
    return c


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(REPO / "out" / "heads"))
    ap.add_argument("--docs", help="also copy head_smile.png into this folder")
    a = ap.parse_args(argv)
    (h, lm), (r00, lm_r) = load("heads/ict_head_neutral.obj"), load("ict/ict_random00_seed2024.obj")
    smile_r, _ = load("ict/ict_random00_seed2024_smile.obj")
    truth = load("heads/ict_head_neutral_smile.obj")[0].V - h.V
    reg = register(h.V, h.F, r00.V, r00.F, lm, lm_r, uv_s=h.uv)
    key = transfer_shape_keys(h.V, r00.V, r00.F, reg.target_face, reg.target_bary, {"smile": smile_r.V},
                              F_s=h.F, carried_by=reg.carried_by)["smile"]
    fp, vp, _ = mesh_pieces(h.F, len(h.V))
    skin = np.tile(SKIN, (len(r00.F), 1))
    fig, axs = plt.subplots(1, 4, figsize=(16, 5.6))
    draw(axs[0], smile_r.V, r00.F, skin, 0, "an ICT identity smiling (a face mask)")
    draw(axs[1], h.V, h.F, colours(h.F, fp), 0, "ICT-FaceKit's head (56 pieces)")
    draw(axs[2], key, h.F, colours(h.F, fp), 0, "its smile carried onto the head")
    draw(axs[3], key, h.F, colours(h.F, fp, 0.22), 30, "the same: eyeballs and teeth follow")
    err = np.linalg.norm(key - h.V - truth, axis=1)
    mag = np.linalg.norm(truth, axis=1)
    moved = mag > 0.05 * mag.max()
    figures = {"moved_vertices": int(moved.sum()), "mean_offset_cm": float(mag[moved].mean()),
               "error_over_mean_offset": float(err[moved].mean() / mag[moved].mean())}
    for name, ids in PIECE_GROUPS.items():
        figures[f"{name} mean error cm"] = float(err[np.isin(vp, ids)].mean())
    publish(fig, figures, Path(a.out), "head_smile", a.docs)


if __name__ == "__main__":
    main()
