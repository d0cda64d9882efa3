"""The README's picture of a whole head registered as it comes: ICT-FaceKit's full head
(56 pieces) onto itself smiling and onto the SFM face, |mu| on the registered faces, the
rest (other pieces, what was cut away) carried and shown grey.

    python scripts/head_picture.py [--out out/heads] [--docs docs/images]

Writes ``head_mu.png`` (and ``head_mu.json``: the runs' figures) to ``--out``; with
``--docs``, copies the picture there. Needs ../shared/data. Flat-shaded triangles drawn back
to front (matplotlib), no renderer needed.
"""

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
sys.path.insert(0, str(REPO))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402

from solver import read_landmarks, read_mesh, register  # noqa: E402
from solver.pieces import mesh_pieces  # noqa: E402
from solver.io.write_outputs import write_outputs  # noqa: E402

CMAP = "viridis"
CARRIED = (0.62, 0.62, 0.62)
FOLDED = "#ff1414"
PIECE_COLOURS = {"mouth socket": "#d98c8c", "teeth and gums": "#f2ead3", "eyeballs": "#7fb3d5",
                 "eye blend, lashes, occlusion": "#5b4a3a"}
PIECE_GROUPS = {"mouth socket": [1], "teeth and gums": list(range(2, 34)),
                "eyeballs": list(range(34, 38)), "eye blend, lashes, occlusion": list(range(38, 56))}


def view(V, yaw):
    """Rotate about the vertical (y) axis by ``yaw`` degrees; the viewer looks along -z."""
    a = np.radians(yaw)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return V @ R.T


def draw(ax, V, F, colours, yaw, title, shade=True):
    """Faces of (V, F) in ``colours`` (m,4), flat shaded, back to front, seen from ``yaw``."""
    P = view(V, yaw)
    T = P[F]
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    front = n[:, 2] > 0
    light = np.array([-0.3, 0.4, 0.87])
    light /= np.linalg.norm(light)
    k = 0.45 + 0.55 * np.clip(n @ light, 0, 1) if shade else np.ones(len(F))
    c = np.array(colours, dtype=float)
    c[:, :3] *= k[:, None]
    order = np.argsort(T[:, :, 2].mean(axis=1))
    order = order[front[order]]
    ax.add_collection(PolyCollection(T[order][:, :, :2], facecolors=c[order], edgecolors="none",
                                     antialiased=False))
    lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title, fontsize=11)


def mu_colours(reg, cap):
    cmap = plt.get_cmap(CMAP)
    c = cmap(Normalize(0, cap)(np.nan_to_num(np.abs(reg.mu))))
    c[~reg.registered, :3] = CARRIED
    c[reg.folded] = matplotlib.colors.to_rgba(FOLDED)
    return c


def piece_colours(F, fp):
    c = np.tile([*CARRIED, 1.0], (len(F), 1))
    for name, pieces in PIECE_GROUPS.items():
        c[np.isin(fp, pieces)] = matplotlib.colors.to_rgba(PIECE_COLOURS[name])
    return c


def load(rel):
    m = read_mesh(DATA / rel)
    return m, read_landmarks(DATA / (rel[:-4] + ".landmarks.json"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(REPO / "out" / "heads"))
    ap.add_argument("--docs", help="also copy head_mu.png into this folder")
    ap.add_argument("--method", default="fit", choices=("fit", "teichmuller", "harmonic"))
    a = ap.parse_args(argv)
    (h, lm), (smile, lm_s), (sfm, lm_f) = (load("heads/ict_head_neutral.obj"),
                                           load("heads/ict_head_neutral_smile.obj"), load("sfm/sfm_mean.obj"))
    r1 = register(h.V, h.F, smile.V, smile.F, lm, lm_s, uv_t=smile.uv, uv_s=h.uv, method=a.method)
    r2 = register(h.V, h.F, sfm.V, sfm.F, lm, lm_f, method=a.method)
    fp, _, _ = mesh_pieces(h.F, len(h.V))
    cap = float(np.ceil(np.quantile(np.abs(r1.mu[r1.registered]), 0.99) / 0.05) * 0.05)
    fig, axs = plt.subplots(1, 4, figsize=(16, 5.6))
    draw(axs[0], h.V, h.F, mu_colours(r1, cap), 0, "onto itself smiling: |mu| (grey: carried)")
    draw(axs[1], h.V, h.F, mu_colours(r1, cap), 70, "the same, from its left")
    inner = fp != 0
    draw(axs[2], h.V, h.F[inner], piece_colours(h.F[inner], fp[inner]), 25,
         "its 55 other pieces, carried")
    draw(axs[3], h.V, h.F, mu_colours(r2, cap), 25, "onto the SFM face: what corresponds")
    handles = [matplotlib.patches.Patch(color=PIECE_COLOURS[k], label=k) for k in PIECE_COLOURS]
    handles.append(matplotlib.patches.Patch(color=CARRIED, label="carried (not registered)"))
    axs[2].legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, -0.16), fontsize=9, frameon=False)
    cb = fig.colorbar(plt.cm.ScalarMappable(norm=Normalize(0, cap), cmap=CMAP), ax=axs[:2], fraction=0.03,
                      pad=0.01, extend="max")
    cb.set_label(f"|mu| of the registered faces (0: angles kept), method {a.method}")
    figures = {name: {k: r.summary[k] for k in ("iterations", "mu_max", "mu_mean", "registered_faces",
                                                  "surface_folds", "landmark_error")}
               for name, r in (("smile", r1), ("sfm", r2))}
    figures["cap"] = cap
    publish(fig, figures, Path(a.out), "head_mu", a.docs)


def publish(fig, figures, out, name, docs=None):
    """Writes ``fig`` as ``out/name.png`` and ``figures`` as ``out/name.json``; with
    ``docs``, copies the picture into that folder too."""
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / f"{name}.png", dpi=70, facecolor="white")
    plt.close(fig)
    write_outputs({out / f"{name}.json": (json.dumps(figures, indent=1) + "\n").encode()})
    print(f"wrote {out / f'{name}.png'} ({(out / f'{name}.png').stat().st_size // 1024} KB)")
    if docs:
        shutil.copy(out / f"{name}.png", Path(docs) / f"{name}.png")
        print(f"copied to {Path(docs) / f'{name}.png'}")


if __name__ == "__main__":
    main()
