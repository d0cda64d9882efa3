"""Transfer benchmark (bake, shape keys): bake speed and memory, shape-key speed and accuracy.

    python benchmarks/bench_transfer.py [--repeat 5] [--skip-4096]

Bake: the ICT pair (``ict_neutral_face`` onto ``ict_random00_seed2024``, 18.6K faces each,
registered once) with a 1024 x 1024 test texture, baked at 2048 x 2048 and 4096 x 4096
with 2 x 2 samples per texel and an 8-texel margin: median wall seconds of ``--repeat``
runs, the CPU seconds of the process over the same runs (on a shared machine the wall
clock also counts the other processes), the stages, and the peak memory the bake
allocates (tracemalloc, one extra run). Then the Lee Perry-Smith scan's 1024 x 1024 photo
onto the ICT face at 1024 and 2048. Bars: 2048 under 3 s, 4096 under 10 s, memory under
1.5 GB.

Shape keys: 52 keys onto the 18.6K-face source after the registration, median seconds
(bar: 2 s); and the ICT ground truth (the model adds the same expression offsets to every
identity): the smile of ``ict_random00_seed2024`` carried onto ``ict_neutral_face``, mean
and max error on the vertices it moves by more than 5% of its largest offset, relative to
their mean offset, for the solver's plain interpolated offsets, for offsets that follow the
local frames of the two surfaces (turned by the normals' rotation; through the inverse of
the registration's deformation gradient), for deformation transfer (Sumner and Popovic
2004) and for the nearest-point baseline after a similarity fit on the landmarks.
"""

import argparse
import json
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from transfer_baseline import closest_point_offsets  # noqa: E402

from solver.bake import bake_texture  # noqa: E402
from solver.io.read_image import read_image  # noqa: E402
from solver.io.read_mesh import read_mesh  # noqa: E402
from solver.register import register  # noqa: E402
from solver.shape_transfer import transfer_offsets, transfer_shape_keys  # noqa: E402

LPS_LANDMARKS = {"right_eye_outer": 330, "right_eye_inner": 3768, "left_eye_inner": 3023,
                 "left_eye_outer": 725, "nose_tip": 1071, "mouth_right": 651, "mouth_left": 382}


def landmarks(rel):
    return json.loads((DATA / rel).with_suffix(".landmarks.json").read_text())


def test_texture(n=1024):
    v, u = (np.mgrid[0:n, 0:n] + 0.5) / n
    checker = ((8 * u).astype(int) + (8 * v).astype(int)) % 2
    return np.stack([0.5 + 0.5 * np.sin(40 * u), 0.5 + 0.5 * np.sin(40 * v),
                     0.1 + 0.8 * checker], axis=2).astype(np.float32)


def timed_bakes(args, src, tgt, reg, img, size, repeat):
    wall, cpu, res = [], [], None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        res = bake_texture(src.F, src.uv, reg.disk_map, reg.target_disk, tgt.F, tgt.uv, img, size=size)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    tracemalloc.start()
    bake_texture(src.F, src.uv, reg.disk_map, reg.target_disk, tgt.F, tgt.uv, img, size=size)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    st = res.seconds
    print(f"  {size} x {size}: {statistics.median(wall):.2f} s wall (median of {repeat}; "
          f"cpu {statistics.median(cpu):.2f} s), stages locator {st['locator']:.2f} / samples "
          f"{st['samples']:.2f} / margin {st['margin']:.2f} s (last run), {res.samples / 1e6:.1f} M "
          f"samples, {res.outside_samples} snapped at the rim, peak {peak / 2**20:.0f} MiB")


def bench_bake(args):
    src = read_mesh(DATA / "ict" / "ict_neutral_face.obj")
    tgt = read_mesh(DATA / "ict" / "ict_random00_seed2024.obj")
    reg = register(src.V, src.F, tgt.V, tgt.F, landmarks("ict/ict_neutral_face.obj"),
                   landmarks("ict/ict_random00_seed2024.obj"), uv_t=tgt.uv)
    print("Bake: ICT neutral -> ICT random00 (18.6K faces), 1024^2 test texture, 2 x 2 samples, margin 8")
    for size in (2048,) + (() if args.skip_4096 else (4096,)):
        timed_bakes(args, src, tgt, reg, test_texture(), size, args.repeat)
    lps = read_mesh(DATA / "scans" / "lps_face_R2.5.obj")
    reg2 = register(src.V, src.F, lps.V, lps.F, landmarks("ict/ict_neutral_face.obj"), LPS_LANDMARKS,
                    uv_t=lps.uv)
    photo = read_image(DATA / "scans" / "Map-COL.jpg")
    print("Bake: Lee Perry-Smith scan's photo (1024^2 JPEG) onto the ICT face")
    for size in (1024, 2048):
        timed_bakes(args, src, lps, reg2, photo, size, args.repeat)
    return src, tgt, reg


def errors(D_s, D_true):
    mag = np.linalg.norm(D_true, axis=1)
    moved = mag > 0.05 * mag.max()
    e = np.linalg.norm(D_s - D_true, axis=1)[moved] / mag[moved].mean()
    return e.mean(), e.max(), int(moved.sum()), float(mag[moved].mean())


def normals(V, F):
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], n)
    return N / np.linalg.norm(N, axis=1, keepdims=True)


def turned_by_normals(src, tgt, reg, D):
    """Offsets turned by the least rotation taking the target's normal where each source
    vertex lands onto the source's own vertex normal (Rodrigues)."""
    a = np.einsum("ij,ijk->ik", reg.target_bary, normals(tgt.V, tgt.F)[tgt.F[reg.target_face]])
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = normals(src.V, src.F)
    v, c = np.cross(a, b), np.einsum("ij,ij->i", a, b)
    return D * c[:, None] + np.cross(v, D) + v * (np.einsum("ij,ij->i", v, D) / (1 + c))[:, None]


def frame(V, F):
    e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
    n = np.cross(e1, e2)
    a = np.linalg.norm(n, axis=1)
    return np.stack([e1, e2, n / np.sqrt(a)[:, None]], axis=2), a


def through_gradient(src, reg, D):
    """Offsets through the inverse of the registration's deformation gradient (source
    triangle -> its image on the target, 4th vertex along the scaled normal), averaged per
    vertex by area."""
    S, a = frame(src.V, src.F)
    T, _ = frame(reg.positions, src.F)
    Jinv = S @ np.linalg.inv(T)
    M = np.zeros((len(src.V), 3, 3))
    w = np.zeros(len(src.V))
    for k in range(3):
        np.add.at(M, src.F[:, k], Jinv * a[:, None, None])
        np.add.at(w, src.F[:, k], a)
    return np.einsum("nij,nj->ni", M / w[:, None, None], D)


def deformation_transfer(src, tgt, reg, key):
    """Sumner and Popovic 2004 in the gradient domain: each source triangle takes the key's
    deformation gradient of the target triangle most of its corners land in; the source
    offsets are the least-squares fit of those gradients (a Poisson solve), tied weakly to
    the plain offsets to fix the free translation."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    V, F = src.V, src.F
    S_t, _ = frame(tgt.V, tgt.F)
    T_t, _ = frame(key, tgt.F)
    Q = T_t @ np.linalg.inv(S_t) - np.eye(3)
    fc = reg.target_face[F]
    Qs = Q[np.where(fc[:, 1] == fc[:, 2], fc[:, 1], fc[:, 0])]
    e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
    n = np.cross(e1, e2)
    area2 = np.linalg.norm(n, axis=1)
    n /= area2[:, None]
    rows, cols, vals = [], [], []
    m = len(F)
    for k in range(3):
        e = V[F[:, (k + 2) % 3]] - V[F[:, (k + 1) % 3]]
        g = np.cross(n, e) / area2[:, None]            # gradient of the hat function of corner k
        for d in range(3):
            rows.append(3 * np.arange(m) + d)
            cols.append(F[:, k])
            vals.append(g[:, d])
    G = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(3 * m, len(V)))
    Wa = sp.diags(np.repeat(area2 / 2, 3))
    gV = (G @ V).reshape(m, 3, 3)                       # [f, gradient direction, coordinate]
    want = np.einsum("fij,fkj->fki", Qs, gV).reshape(3 * m, 3)
    mass = np.bincount(F.ravel(), weights=np.repeat(area2 / 6, 3), minlength=len(V))
    eps = 1e-3 * float(np.mean(area2))
    plain = transfer_offsets(tgt.F, reg.target_face, reg.target_bary, key - tgt.V)
    lu = splu((G.T @ Wa @ G + eps * sp.diags(mass)).tocsc())
    return lu.solve(G.T @ (Wa @ want) + eps * mass[:, None] * plain)


def bench_keys(args, src, tgt, reg):
    smile = read_mesh(DATA / "ict" / "ict_random00_seed2024_smile.obj")
    D_true = smile.V - tgt.V
    rng = np.random.default_rng(0)
    keys = {f"key{i:02d}": tgt.V + rng.uniform(-1, 1) * D_true + 0.01 * rng.normal(size=tgt.V.shape)
            for i in range(52)}
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        transfer_shape_keys(src.V, tgt.V, tgt.F, reg.target_face, reg.target_bary, keys)
        times.append(time.perf_counter() - t0)
    print(f"\nShape keys: 52 keys onto {len(src.F)} source faces after the registration: "
          f"{statistics.median(times):.3f} s (median of {args.repeat})")
    plain = transfer_shape_keys(src.V, tgt.V, tgt.F, reg.target_face, reg.target_bary,
                                {"smile": smile.V})["smile"] - src.V
    lm_s, lm_t = landmarks("ict/ict_neutral_face.obj"), landmarks("ict/ict_random00_seed2024.obj")
    names = sorted(lm_s)
    base = closest_point_offsets(src.V, tgt.V, tgt.F, src.V[[lm_s[k] for k in names]],
                                 tgt.V[[lm_t[k] for k in names]], D_true)
    rows = [("plain interpolated offsets (the solver)", plain),
            ("turned by the normals' rotation", turned_by_normals(src, tgt, reg, plain)),
            ("through the inverse deformation gradient", through_gradient(src, reg, plain)),
            ("deformation transfer (Sumner-Popovic)", deformation_transfer(src, tgt, reg, smile.V)),
            ("nearest point after a landmark similarity fit", base)]
    _, _, n_moved, mean_off = errors(plain, D_true)
    print(f"ICT smile onto the neutral face, {n_moved} moved vertices, mean offset {mean_off:.3f} cm; "
          "error / mean offset:")
    print(f"  {'method':50s} {'mean':>7s} {'max':>7s}")
    for name, D in rows:
        mean, mx, _, _ = errors(D, D_true)
        print(f"  {name:50s} {mean:7.4f} {mx:7.3f}")
    ratio = errors(plain, D_true)[0] / errors(base, D_true)[0]
    print(f"  plain / baseline (mean): {ratio:.3f} (bar 0.8)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--skip-4096", action="store_true")
    args = ap.parse_args(argv)
    src, tgt, reg = bench_bake(args)
    bench_keys(args, src, tgt, reg)


if __name__ == "__main__":
    main()
