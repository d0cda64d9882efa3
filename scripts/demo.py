"""The demo: register two procedurally generated faces and draw what came out.

    python scripts/demo.py --out out/demo

Writes the two faces (OBJ + landmark JSON, so the command line can be tried on them), the
target's texture, the registration (``registration.npz``, ``summary.json``) and three
pictures: the source coloured by ``|mu|``, the target's texture carried onto the source,
and the disk maps side by side.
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


def render(V, F, *, face_colours=None, corner_uv=None, texture=None, width=520):
    """Front view (looking down -z) of a height-field-like surface, per pixel.

    Pixels are located in the xy projection with solver.locate_points; colour comes from
    per-face colours, or from the texture at the pixel's interpolated per-corner UV;
    shading from interpolated vertex normals. Returns an RGBA image and its extent.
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
    shade = 0.3 + 0.7 * np.clip(N @ light, 0.0, 1.0)
    img = np.ones((len(P), 4))
    img[:, :3] = rgb * shade[:, None]
    img[~inside] = [1, 1, 1, 0]
    return img.reshape(height, width, 4), (lo[0], hi[0], lo[1], hi[1])


def draw_face(ax, V, F, title, **kw):
    img, ext = render(V, F, **kw)
    ax.imshow(img, extent=ext, interpolation="bilinear")
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=11)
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    ap.add_argument("--method", default="teichmuller", choices=["teichmuller", "harmonic"])
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    V_s, F_s, _, L_s = demo_face("source")
    V_t, F_t, uv_t, L_t = demo_face("target")
    write_obj(out / "source_face.obj", V_s, F_s)
    write_obj(out / "target_face.obj", V_t, F_t, uv_t)
    for name, L in (("source_face", L_s), ("target_face", L_t)):
        write_outputs({out / f"{name}.landmarks.json": (json.dumps(L, indent=1) + "\n").encode()})
    print(f"source face: {len(V_s)} vertices, {len(F_s)} faces; target face: {len(V_t)} vertices, "
          f"{len(F_t)} faces (with UVs)")

    def progress(p):
        if p.iteration is None:
            print(f"  [{p.fraction:5.1%}] {p.stage}: {p.message}")
        elif p.iteration % 5 == 0:
            print(f"  [{p.fraction:5.1%}] {p.stage}: iteration {p.iteration}, max |mu| {p.mu_max:.4f}")

    reg = register(V_s, F_s, V_t, F_t, L_s, L_t, uv_t=uv_t, method=args.method, callback=progress)
    s = reg.summary

    buf = io.BytesIO()
    np.savez(buf, target_face=reg.target_face, target_bary=reg.target_bary, mu=reg.mu,
             source_disk=reg.source_disk, target_disk=reg.target_disk, disk_map=reg.disk_map,
             uv=reg.uv, positions=reg.positions)
    write_outputs({out / "registration.npz": buf.getvalue(),
                   out / "summary.json": (json.dumps(s, indent=1) + "\n").encode()})

    # Texture of the target: a checkerboard with the landmarks as coloured dots.
    lm_uv = np.array([uv_t[np.argwhere(F_t == L_t[nm])[0][0], np.argwhere(F_t == L_t[nm])[0][1]]
                      for nm in LANDMARK_NAMES])
    tex = make_texture(lm_uv)
    plt.imsave(out / "target_texture.png", tex)

    # 1. The source coloured by |mu|.
    fig, axs = plt.subplots(1, 2, figsize=(11, 6.2))
    absmu = np.abs(reg.mu)
    cmap = plt.get_cmap("magma")
    vmax = max(float(np.quantile(absmu, 0.995)), 1e-6)
    draw_face(axs[0], V_s, F_s, "source face, coloured by |mu| of the registration",
              face_colours=cmap(np.clip(absmu / vmax, 0, 1)))
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, vmax))
    fig.colorbar(sm, ax=axs[0], fraction=0.04, pad=0.02, label="|mu|")
    axs[1].hist(absmu, bins=80, color="0.3")
    axs[1].axvline(s["mu_mean"], color="C1", label=f"mean {s['mu_mean']:.3f}")
    axs[1].axvline(s["disk_mu_max"], color="C0", ls="--",
                   label=f"max |mu| of the disk map f: {s['disk_mu_max']:.3f}")
    axs[1].set_xlabel("|mu| per source face (source surface -> target surface)")
    axs[1].set_ylabel("faces")
    axs[1].legend(fontsize=9)
    axs[1].set_title(f"|mu| nearly constant, as for an extremal map (max {s['mu_max']:.3f}: faces\n"
                     "whose straight image cuts across the target's sharp features)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "mu.png", dpi=110)
    plt.close(fig)

    # 2. The target's texture carried onto the source.
    fig, axs = plt.subplots(1, 3, figsize=(15, 6.6))
    draw_face(axs[0], V_t, F_t, "target face with its texture", corner_uv=uv_t, texture=tex)
    draw_face(axs[1], V_s, F_s, "source face wearing the target's texture\n(transferred UVs)",
              corner_uv=reg.uv, texture=tex)
    draw_face(axs[2], reg.positions, F_s, "source mesh morphed onto the target\n(same UVs)",
              corner_uv=reg.uv, texture=tex)
    for ax, V, L in ((axs[0], V_t, L_t), (axs[1], V_s, L_s)):
        P = np.array([V[L[nm]] for nm in LANDMARK_NAMES])
        ax.scatter(P[:, 0], P[:, 1], s=60, facecolors="none", edgecolors="k", linewidths=1.0)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(out / "checkerboard.png", dpi=110)
    plt.close(fig)

    # 3. The disk maps.
    fig, axs = plt.subplots(1, 3, figsize=(15, 5.4))
    # Shown turned by one common rotation (a disk isometry) so the target's eyes are up.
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
              f"{args.method} map f of the source disk\nmax |mu| {s['disk_mu_max']:.3f}, landmarks on target's")
    axs[0].plot(q[:, 0], q[:, 1], "x", color="k", ms=6)
    axs[1].legend(loc="lower center", bbox_to_anchor=(0.5, -0.16), ncol=4, fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(out / "disks.png", dpi=110)
    plt.close(fig)

    print(f"registration: landmark error {s['landmark_error']:.2e} ({s['landmark_error_relative']:.1e} of the "
          f"target's diagonal), {s['flipped_faces']} flipped faces, max |mu| {s['mu_max']:.3f}, mean |mu| "
          f"{s['mu_mean']:.3f} (disk map f: max {s['disk_mu_max']:.3f}), {s['iterations']} iterations, "
          f"{s['seconds']['total']:.2f} s")
    print(f"wrote to {out.resolve()}/:")
    for f in ("source_face.obj", "source_face.landmarks.json", "target_face.obj", "target_face.landmarks.json",
              "target_texture.png", "registration.npz", "summary.json", "mu.png", "checkerboard.png", "disks.png"):
        print(f"  {f}")
    print("try the command line on them:\n"
          f"  python -m solver register {out}/source_face.obj {out}/target_face.obj "
          f"--source-landmarks {out}/source_face.landmarks.json --target-landmarks {out}/target_face.landmarks.json "
          f"--out {out}/cli_result.npz --summary {out}/cli_summary.json")
    print(f"demo took {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
