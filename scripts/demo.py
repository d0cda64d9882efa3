"""The demo: register two procedurally generated faces and draw what came out.

    python scripts/demo.py --out out/demo [--docs docs/images]

Writes the two faces (OBJ + landmark JSON, so the command line can be tried on them), the
target's texture, the registration (``registration.npz`` with the fold mask,
``summary.json``) and three pictures: ``mu.png``, the source coloured by its angle
distortion ``|mu|`` (the colour bar as drawn in ``mu_scale.json``), ``checkerboard.png``,
the target's texture carried onto the source, and ``disks.png``, the disk maps side by
side. ``--docs`` copies the first two there (the README shows them).
"""

import argparse
import io
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from solver.demo_faces import LANDMARK_NAMES, demo_face  # noqa: E402
from solver.register import register  # noqa: E402
from solver.io.registration_file import registration_bytes  # noqa: E402
from solver.io.write_obj import write_obj  # noqa: E402
from solver.io.write_outputs import write_outputs  # noqa: E402

LM_COLOURS = ["#e6194b", "#f58231", "#ffe119", "#3cb44b", "#4363d8", "#911eb4", "#f032e6"]


def make_texture(uv_landmarks, size=512, squares=10):
    """Checkerboard with a coloured dot at every target landmark's UV: (size,size,3) float."""
    y, x = np.mgrid[0:size, 0:size]
    u = (x + 0.5) / size
    v = 1.0 - (y + 0.5) / size  # image row 0 is v = 1
    chk = ((np.floor(u * squares) + np.floor(v * squares)) % 2).astype(bool)
    img = np.where(chk[..., None], [0.93, 0.87, 0.78], [0.25, 0.38, 0.55])
    # Fine lines every half square make distortion visible.
    fine = (np.abs(((u * squares * 2) % 1) - 0.5) > 0.46) | (np.abs(((v * squares * 2) % 1) - 0.5) > 0.46)
    img = np.where(fine[..., None], img * 0.8, img)
    for (lu, lv), c in zip(uv_landmarks, LM_COLOURS):
        d = np.hypot(u - lu, v - lv)
        img = np.where((d < 0.018)[..., None], matplotlib.colors.to_rgb(c), img)
    return img


def sample(img, uv):
    """Nearest-pixel colour of ``img`` at ``uv`` (k,2) in [0,1]^2 (v up)."""
    h, w = img.shape[:2]
    i = np.clip(((1.0 - uv[:, 1]) * h).astype(int), 0, h - 1)
    j = np.clip((uv[:, 0] * w).astype(int), 0, w - 1)
    return img[i, j]


def vertex_normals(V, F):
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], n)
    return N / np.linalg.norm(N, axis=1, keepdims=True)


def render(V, F, *, face_colours=None, corner_uv=None, texture=None, width=520, ambient=0.3,
           unshaded=None, background=None):
    """Front view (looking down -z) of a height-field-like surface, per pixel.

    Pixels are located in the xy projection with solver.locate_points; colour comes from
    per-face colours, or from the texture at the pixel's interpolated per-corner UV;
    shading from interpolated vertex normals, from ``ambient`` (facing away from the light)
    to 1; faces in the (m,) bool mask ``unshaded`` keep their colour as is. Outside the
    surface: transparent, or the RGB ``background``. Returns an RGBA image and its extent.
    """
    from solver.locate_points import locate_points

    lo = V[:, :2].min(axis=0)
    hi = V[:, :2].max(axis=0)
    pad = 0.02 * (hi - lo).max()
    lo, hi = lo - pad, hi + pad
    height = int(round(width * (hi[1] - lo[1]) / (hi[0] - lo[0])))
    x = lo[0] + (np.arange(width) + 0.5) * (hi[0] - lo[0]) / width
    y = hi[1] - (np.arange(height) + 0.5) * (hi[1] - lo[1]) / height
    P = np.stack(np.meshgrid(x, y), axis=-1).reshape(-1, 2)
    face, bary, dist = locate_points(V[:, :2], F, P)
    inside = dist <= 1e-12
    if face_colours is not None:
        rgb = np.asarray(face_colours)[face, :3]
    else:
        uvp = np.einsum("pj,pjk->pk", bary, corner_uv[face])
        rgb = sample(texture, uvp)
    N = np.einsum("pj,pjk->pk", bary, vertex_normals(V, F)[F[face]])
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    light = np.array([-0.35, 0.45, 0.82])
    light /= np.linalg.norm(light)
    shade = ambient + (1.0 - ambient) * np.clip(N @ light, 0.0, 1.0)
    if unshaded is not None:
        shade = np.where(np.asarray(unshaded)[face], 1.0, shade)
    img = np.ones((len(P), 4))
    img[:, :3] = rgb * shade[:, None]
    img[~inside] = [1, 1, 1, 0] if background is None else [*matplotlib.colors.to_rgb(background), 1]
    return img.reshape(height, width, 4), (lo[0], hi[0], lo[1], hi[1])


def draw_face(ax, V, F, title, **kw):
    img, ext = render(V, F, **kw)
    ax.imshow(img, extent=ext, interpolation="bilinear" if "background" not in kw else "nearest")
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=13)
    ax.axis("off")


def draw_disk(ax, uv, F, pts, title):
    seg = uv[np.r_[F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]]
    ax.add_collection(LineCollection(seg, colors="0.55", linewidths=0.15))
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(t), np.sin(t), color="k", lw=0.8)
    for p, c, nm in zip(pts, LM_COLOURS, LANDMARK_NAMES):
        ax.plot(p[0], p[1], "o", color=c, ms=6, mec="k", mew=0.6, label=nm.replace("_", " "))
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.05, 1.05)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=11)
    ax.axis("off")


# The |mu| picture: a perceptual ramp from 0 to a cap; above the cap, and for folded faces,
# colours that are not on the ramp.
MU_CMAP = "viridis"
MU_OVER = "#ffffff"       # |mu| above the cap (said on the colour bar: "> cap")
MU_FOLDED = "#ff1f1f"     # faces folded over on the target (not a |mu| at all)
MU_BACKGROUND = "0.2"     # behind the face, so that white reads as a colour
#: The scale covers the whole range unless the largest |mu| is more than this many times
#: the 99th percentile; then it stops at that percentile and says so.
MU_TAIL = 1.5
#: Largest size of every picture the demo writes (the README embeds them).
MAX_PICTURE_BYTES = 300_000


def _nice_ceil(x, step=0.05):
    return max(step, float(np.ceil(x / step - 1e-9) * step))


def mu_scale(mu_abs):
    """Colour scale for ``mu_abs`` (k,): ``(cap, clips)``.

    The whole range [0, max] (rounded up to 0.05) when the largest value is at most
    ``MU_TAIL`` times the 99th percentile, else [0, 99th percentile rounded up] and
    ``clips`` True (the picture must then say that it clips).
    """
    mu_abs = np.asarray(mu_abs, dtype=np.float64)
    if len(mu_abs) == 0:
        return 0.05, False
    top = float(mu_abs.max())
    q = float(np.quantile(mu_abs, 0.99))
    if top <= MU_TAIL * q:
        return _nice_ceil(top), False
    cap = _nice_ceil(q)
    return cap, top > cap


def save_png(fig, path, dpi):
    """Save ``fig`` as an RGB PNG; returns its size in bytes.

    (No palette: quantizing to 256 colours drops rare colours, such as a few folded faces.)
    """
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor="white")
    buf.seek(0)
    out = io.BytesIO()
    Image.open(buf).convert("RGB").save(out, format="PNG", optimize=True)
    write_outputs({Path(path): out.getvalue()})
    return len(out.getvalue())


def mu_picture(path, V, F, mu, folded, mean_line=None):
    """The source coloured by |mu| with its colour bar, and the histogram of |mu|.

    Returns the scale as drawn (written beside the picture as ``mu_scale.json``): the colour
    bar's limits, whether it marks the values above its cap, and the data it shows.
    """
    from matplotlib.colors import Normalize
    from matplotlib.patches import Patch

    absmu = np.abs(mu)
    shown = absmu[~folded]
    cap, clips = mu_scale(shown)
    cmap = plt.get_cmap(MU_CMAP).with_extremes(over=MU_OVER)
    norm = Normalize(0.0, cap)
    colours = cmap(norm(absmu))
    colours[folded] = matplotlib.colors.to_rgba(MU_FOLDED)
    fig, axs = plt.subplots(1, 2, figsize=(12, 6.4), gridspec_kw={"width_ratios": [1.25, 1]})
    draw_face(axs[0], V, F, "angle distortion |mu|: 0 = shapes kept", face_colours=colours,
              ambient=0.55, unshaded=folded | (absmu > cap), background=MU_BACKGROUND)
    if folded.any():          # circled too, so that a single small face cannot be missed
        c = V[F[folded]].mean(axis=1)
        axs[0].scatter(c[:, 0], c[:, 1], s=90, facecolors="none", edgecolors=MU_FOLDED, linewidths=1.2)
    cb = fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axs[0], fraction=0.05,
                      pad=0.02, extend="max" if clips else "neither")
    cb.set_label("|mu|  (0: angles kept; 1: a face squashed flat)", fontsize=11)
    n_over = int(np.count_nonzero(shown > cap))
    handles = [Patch(facecolor=MU_FOLDED, edgecolor="k", lw=0.5,
                     label=f"folded over on the target (circled): {int(folded.sum())} faces")]
    if clips:
        cb.ax.text(0.5, 1.09, f"> {cap:.2f}", transform=cb.ax.transAxes, ha="center", fontsize=11)
        handles.append(Patch(facecolor=MU_OVER, edgecolor="k", lw=0.5,
                             label=f"|mu| > {cap:.2f} (off the scale): {n_over} faces"))
    axs[0].legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.02), fontsize=10,
                  frameon=False)
    _mu_histogram(axs[1], shown, cap, cmap, norm, mean_line)
    fig.tight_layout()
    size = save_png(fig, path, dpi=90)
    plt.close(fig)
    return {"colormap": MU_CMAP, "vmin": float(norm.vmin), "cap": float(norm.vmax),
            "clips": cb.extend in ("max", "both"), "data_max": float(shown.max()) if len(shown) else 0.0,
            "faces": int(len(absmu)), "faces_over_cap": n_over, "folded_faces": int(folded.sum()),
            "over_colour": MU_OVER, "folded_colour": MU_FOLDED, "bytes": size}


def _mu_histogram(ax, shown, cap, cmap, norm, mean_line):
    top = max(float(shown.max()) if len(shown) else 0.0, cap)
    counts, edges, bars = ax.hist(shown, bins=np.linspace(0.0, top, 61), edgecolor="none")
    for bar, lo_edge in zip(bars, edges[:-1]):
        bar.set_facecolor(cmap(norm(lo_edge + 0.5 * (edges[1] - edges[0]))))
        bar.set_edgecolor("0.4" if lo_edge >= cap else "none")
        bar.set_linewidth(0.4)
    ax.axvline(cap, color="0.3", ls=":", lw=1)
    ax.text(cap, 0.97, f" top of the colour bar ({cap:.2f})", transform=ax.get_xaxis_transform(),
            ha="left", va="top", fontsize=9, color="0.3")
    if mean_line is not None:
        ax.axvline(mean_line, color="k", lw=1, label=f"mean {mean_line:.3f}")
        ax.legend(fontsize=10, frameon=False, loc="center right")
    ax.set_yscale("log")
    ax.set_xlabel("|mu| per source face (whole range)", fontsize=11)
    ax.set_ylabel("faces (log scale)", fontsize=11)
    ax.set_title(f"how many faces distort how much (max {shown.max():.2f})", fontsize=13)
    ax.spines[["top", "right"]].set_visible(False)


def checkerboard_picture(path, V_s, F_s, L_s, V_t, F_t, uv_t, L_t, uv, tex):
    """Source, target with its checkerboard, and the source wearing it, all at one scale.

    Returns the bytes written.
    """
    fig, axs = plt.subplots(1, 3, figsize=(14, 6.4), layout="constrained")
    draw_face(axs[0], V_s, F_s, "source", face_colours=np.full((len(F_s), 3), 0.8))
    draw_face(axs[1], V_t, F_t, "target, with its texture", corner_uv=uv_t, texture=tex)
    draw_face(axs[2], V_s, F_s, "source wearing the target's texture\n(the checkerboard carried across)",
              corner_uv=uv, texture=tex)
    for ax, V, L in ((axs[0], V_s, L_s), (axs[1], V_t, L_t), (axs[2], V_s, L_s)):
        P = np.array([V[L[nm]] for nm in LANDMARK_NAMES])
        if ax is axs[0]:
            ax.scatter(P[:, 0], P[:, 1], s=60, c=LM_COLOURS, edgecolors="k", linewidths=0.8, zorder=3)
        else:   # a ring, so the texture's own dot shows inside it
            ax.scatter(P[:, 0], P[:, 1], s=140, facecolors="none", edgecolors="k", linewidths=1.2,
                       zorder=3)
    handles = [plt.Line2D([], [], ls="", marker="o", ms=8, mfc=c, mec="k", label=nm.replace("_", " "))
               for c, nm in zip(LM_COLOURS, LANDMARK_NAMES)]
    fig.legend(handles=handles, loc="lower center", ncol=7, fontsize=10, frameon=False,
               title="landmarks: dots on the source and in the texture, rings at the landmark vertices",
               title_fontsize=10)
    fig.get_layout_engine().set(rect=(0, 0.1, 1, 0.9))
    lo = np.minimum(V_s.min(axis=0), V_t.min(axis=0))
    hi = np.maximum(V_s.max(axis=0), V_t.max(axis=0))
    for ax in axs:                      # one scale for all three: the shapes differ
        ax.set_xlim(lo[0] - 0.02, hi[0] + 0.02)
        ax.set_ylim(lo[1] - 0.02, hi[1] + 0.02)
    size = save_png(fig, path, dpi=85)
    plt.close(fig)
    return size


def disks_picture(path, reg, F_s, F_t, L_s, L_t, method):
    """The disk maps side by side, turned by one rotation so the target's eyes are up."""
    s = reg.summary
    fig, axs = plt.subplots(1, 3, figsize=(15, 5.4))
    zt = reg.target_disk[:, 0] + 1j * reg.target_disk[:, 1]
    up = zt[[L_t[nm] for nm in LANDMARK_NAMES[:4]]].mean() - zt[[L_t[nm] for nm in LANDMARK_NAMES[5:]]].mean()
    rot = np.exp(1j * (np.pi / 2 - np.angle(up)))

    def turn(uv):
        z = rot * (uv[:, 0] + 1j * uv[:, 1])
        return np.c_[z.real, z.imag]

    sd, td, dm = turn(reg.source_disk), turn(reg.target_disk), turn(reg.disk_map)
    p = np.array([sd[L_s[nm]] for nm in LANDMARK_NAMES])
    q = np.array([td[L_t[nm]] for nm in LANDMARK_NAMES])
    draw_disk(axs[0], sd, F_s, p, "source disk (conformal, Moebius-aligned;\nx: target landmarks)")
    draw_disk(axs[1], td, F_t, q, "target disk (conformal)")
    draw_disk(axs[2], dm, F_s, q,
              f"{method} map f of the source disk\nmax |mu| {s['disk_mu_max']:.3f}, landmarks on target's")
    axs[0].plot(q[:, 0], q[:, 1], "x", color="k", ms=6)
    axs[1].legend(loc="lower center", bbox_to_anchor=(0.5, -0.16), ncol=4, fontsize=8, frameon=False)
    fig.tight_layout()
    size = save_png(fig, path, dpi=90)
    plt.close(fig)
    return size


def write_faces(out):
    """The two demo faces as OBJ + landmark JSON in ``out``."""
    V_s, F_s, _, L_s = demo_face("source")
    V_t, F_t, uv_t, L_t = demo_face("target")
    write_obj(out / "source_face.obj", V_s, F_s)
    write_obj(out / "target_face.obj", V_t, F_t, uv_t)
    for name, L in (("source_face", L_s), ("target_face", L_t)):
        write_outputs({out / f"{name}.landmarks.json": (json.dumps(L, indent=1) + "\n").encode()})
    print(f"source face: {len(V_s)} vertices, {len(F_s)} faces; target face: {len(V_t)} vertices, "
          f"{len(F_t)} faces (with UVs)")
    return (V_s, F_s, L_s), (V_t, F_t, uv_t, L_t)


def _progress(p):
    if p.iteration is None:
        print(f"  [{p.fraction:5.1%}] {p.stage}: {p.message}")
    elif p.iteration % 5 == 0:
        print(f"  [{p.fraction:5.1%}] {p.stage}: iteration {p.iteration}, max |mu| {p.mu_max:.4f}")


def write_registration(out, reg):
    write_outputs({out / "registration.npz": registration_bytes(reg),
                   out / "summary.json": (json.dumps(reg.summary, indent=1) + "\n").encode()})


def cli_example(out):
    """The command line ``make demo`` suggests for its faces, run with this Python: the
    project's environment (``.venv/bin/python``) when the demo ran in it, which has every
    dependency (another Python without them is told so, and how to get them)."""
    exe = Path(sys.executable)
    try:
        python = str(exe.relative_to(REPO)) if exe.is_absolute() else str(exe)
    except ValueError:
        python = "python"
    return (f"{python} -m solver register {out}/source_face.obj {out}/target_face.obj "
            f"--source-landmarks {out}/source_face.landmarks.json --target-landmarks "
            f"{out}/target_face.landmarks.json --out {out}/cli_result.npz --summary {out}/cli_summary.json")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    ap.add_argument("--method", default="teichmuller", choices=["fit", "teichmuller", "harmonic"])
    ap.add_argument("--docs", default=None,
                    help="also copy mu.png and checkerboard.png here (make demo: docs/images)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    (V_s, F_s, L_s), (V_t, F_t, uv_t, L_t) = write_faces(out)
    reg = register(V_s, F_s, V_t, F_t, L_s, L_t, uv_t=uv_t, method=args.method, callback=_progress)
    s = reg.summary
    folded = np.asarray(reg.folded, dtype=bool)
    write_registration(out, reg)

    # Texture of the target: a checkerboard with the landmarks as coloured dots.
    lm_uv = np.array([uv_t[np.argwhere(F_t == L_t[nm])[0][0], np.argwhere(F_t == L_t[nm])[0][1]]
                      for nm in LANDMARK_NAMES])
    tex = make_texture(lm_uv)
    plt.imsave(out / "target_texture.png", tex)

    scale = mu_picture(out / "mu.png", V_s, F_s, reg.mu, folded, mean_line=s["mu_mean"])
    write_outputs({out / "mu_scale.json": (json.dumps(scale, indent=1) + "\n").encode()})
    checkerboard_picture(out / "checkerboard.png", V_s, F_s, L_s, V_t, F_t, uv_t, L_t, reg.uv, tex)
    disks_picture(out / "disks.png", reg, F_s, F_t, L_s, L_t, args.method)

    for name in ("mu.png", "checkerboard.png"):
        if (out / name).stat().st_size > MAX_PICTURE_BYTES:
            print(f"warning: {name} is {(out / name).stat().st_size} bytes, over the "
                  f"{MAX_PICTURE_BYTES} the README's pictures may take")
    if args.docs:
        docs = Path(args.docs)
        docs.mkdir(parents=True, exist_ok=True)
        write_outputs({docs / n: (out / n).read_bytes() for n in ("mu.png", "checkerboard.png")})

    print(f"registration: landmark error {s['landmark_error']:.2e} ({s['landmark_error_relative']:.1e} of the "
          f"target's diagonal), {s['flipped_faces']} flipped faces, {int(folded.sum())} folded, max |mu| "
          f"{s['mu_max']:.3f}, mean |mu| {s['mu_mean']:.3f} (disk map f: max {s['disk_mu_max']:.3f}), "
          f"{s['iterations']} iterations, {s['seconds']['total']:.2f} s")
    print(f"|mu| colour scale 0 to {scale['cap']:.2f} (data max {scale['data_max']:.3f}"
          f"{', clipped above the cap and marked' if scale['clips'] else ', whole range'})")
    print(f"wrote to {out.resolve()}/:")
    for f in ("source_face.obj", "source_face.landmarks.json", "target_face.obj", "target_face.landmarks.json",
              "target_texture.png", "registration.npz", "summary.json", "mu.png", "mu_scale.json",
              "checkerboard.png", "disks.png"):
        print(f"  {f}")
    if args.docs:
        print(f"copied mu.png and checkerboard.png to {Path(args.docs).resolve()}/")
    print("try the command line on them:\n  " + cli_example(out))
    print(f"demo took {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
