"""Registration benchmark: accuracy against the closest-point baseline, and speed.

    python benchmarks/bench_register.py [--repeat 5] [--skip-298k] [--no-cli]

Accuracy (each against the bar printed beside it):
- ICT neutral -> ICT smiling identity (same triangulation, vertex i is vertex i): mean
  distance of each registered source vertex to its true partner, ours and the baseline
  (similarity fit on the landmarks, then the closest target point), plus landmark error and
  flipped faces.
- ICT -> Surrey face and back (7 landmarks constrained): error on the other shared ibug
  points, relative to the target's outer-eye distance, ours and the baseline.

Speed: the ICT pair, then the same surfaces 1-to-4 midpoint subdivided (original vertex
ids kept, so the landmarks stay valid) to 74K and 298K faces: seconds per stage (median of
``--repeat`` in-process runs, at most 3 at 298K) and the whole command
``python -m solver register ...`` from process start to exit.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from register_baseline import closest_point_baseline  # noqa: E402

from solver.io.read_mesh import read_mesh  # noqa: E402
from solver.subdivide import subdivide  # noqa: E402
from solver.io.write_obj import write_obj  # noqa: E402
from solver.register import register  # noqa: E402


def ict_pair():
    s = read_mesh(DATA / "ict" / "ict_neutral_face.obj")
    t = read_mesh(DATA / "ict" / "ict_random00_seed2024_smile.obj")
    L = json.loads((DATA / "ict" / "ict_neutral_face.landmarks.json").read_text())
    return s, t, L


def accuracy_ict():
    s, t, L = ict_pair()
    reg = register(s.V, s.F, t.V, t.F, L, L, uv_t=t.uv)
    plain = register(s.V, s.F, t.V, t.F, L, L, uv_t=t.uv, unmatched="keep")
    ids = np.array([L[nm] for nm in reg.landmark_names])
    base = closest_point_baseline(s.V, t.V, t.F, s.V[ids], t.V[ids])
    ours = np.linalg.norm(reg.positions - t.V, axis=1)
    alt = np.linalg.norm(plain.positions - t.V, axis=1)
    theirs = np.linalg.norm(base - t.V, axis=1)
    eye = np.linalg.norm(t.V[L["right_eye_outer"]] - t.V[L["left_eye_outer"]])
    sm = reg.summary
    print("ICT neutral -> ICT smile (18.6K faces, vertex i = vertex i)")
    print(f"  landmark error {sm['landmark_error']:.3g} cm ({sm['landmark_error_relative']:.2g} of the diagonal), "
          f"flipped faces {sm['flipped_faces']}, max |mu| {sm['mu_max']:.3f} (disk map {sm['disk_mu_max']:.3f}), "
          f"mean |mu| {sm['mu_mean']:.4f}, iterations {sm['iterations']}")
    print(f"  mean distance to the true partner: ours {ours.mean():.4f} cm ({ours.mean() / eye:.2%} of outer-eye "
          f"distance), baseline {theirs.mean():.4f} cm ({theirs.mean() / eye:.2%});  ratio {ours.mean() / theirs.mean():.3f}")
    print(f"  median: ours {np.median(ours):.4f}, baseline {np.median(theirs):.4f};  90th pct: ours "
          f"{np.quantile(ours, 0.9):.4f}, baseline {np.quantile(theirs, 0.9):.4f}")
    print(f"  default unmatched='free' freed {sm['unmatched_faces']} source faces; with unmatched='keep': "
          f"mean {alt.mean():.4f} cm, ratio {alt.mean() / theirs.mean():.3f}")
    return ours.mean(), theirs.mean()


def accuracy_cross(source="ict/ict_neutral_face.obj", target="sfm/sfm_mean.obj"):
    """Error on the shared ibug points not constrained, between an ICT and a Surrey face."""
    s, t = read_mesh(DATA / source), read_mesh(DATA / target)
    L_s = json.loads((DATA / (source[:-4] + ".landmarks.json")).read_text())
    L_t = json.loads((DATA / (target[:-4] + ".landmarks.json")).read_text())
    sa, sb = source.split("/")[0], target.split("/")[0]  # "ict" or "sfm"
    common = json.loads((DATA / "ict_sfm_ibug_common.json").read_text())["pairs"]
    fixed_s = set(L_s.values())
    others = [(v[sa], v[sb]) for k, v in common.items() if v[sa] not in fixed_s]
    ps = np.array([a for a, _ in others])
    pt = np.array([b for _, b in others])
    reg = register(s.V, s.F, t.V, t.F, L_s, L_t)
    plain = register(s.V, s.F, t.V, t.F, L_s, L_t, unmatched="keep")
    names = reg.landmark_names
    base = closest_point_baseline(s.V[ps], t.V, t.F, s.V[[L_s[n] for n in names]], t.V[[L_t[n] for n in names]])
    eye = np.linalg.norm(t.V[L_t["right_eye_outer"]] - t.V[L_t["left_eye_outer"]])
    ours = np.linalg.norm(reg.positions[ps] - t.V[pt], axis=1) / eye
    alt = np.linalg.norm(plain.positions[ps] - t.V[pt], axis=1) / eye
    theirs = np.linalg.norm(base - t.V[pt], axis=1) / eye
    sm = reg.summary
    print(f"{source} -> {target} ({len(others)} ibug points not constrained; relative to the outer-eye distance)")
    print(f"  landmark error {sm['landmark_error_relative']:.2g} of the diagonal, flipped faces {sm['flipped_faces']}, "
          f"max |mu| {sm['mu_max']:.3f} (disk map {sm['disk_mu_max']:.3f})")
    print(f"  mean error: ours {ours.mean():.4f}, baseline {theirs.mean():.4f};  ratio {ours.mean() / theirs.mean():.3f} "
          f"(bar: <= 1.25);  max: ours {ours.max():.4f}, baseline {theirs.max():.4f}")
    freed = (f"inverted, {sm['unmatched_target_faces']} target faces freed" if sm["inverted"]
             else f"{sm['unmatched_faces']} source faces freed")
    print(f"  default unmatched='free' ({freed}); with unmatched='keep': "
          f"mean {alt.mean():.4f}, ratio {alt.mean() / theirs.mean():.3f}")
    return ours.mean(), theirs.mean()


def time_stages(V_s, F_s, V_t, F_t, L, uv_t, repeat):
    rows = []
    for _ in range(repeat):
        reg = register(V_s, F_s, V_t, F_t, L, L, uv_t=uv_t)
        rows.append(reg.summary["seconds"])
    keys = list(rows[0])
    return {k: float(np.median([r[k] for r in rows])) for k in keys}, reg


def time_cli(src, tgt, lm, out, repeat):
    cmd = [sys.executable, "-m", "solver", "register", str(src), str(tgt), "--source-landmarks", str(lm),
           "--target-landmarks", str(lm), "--out", str(out), "--quiet"]
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
        ts.append(time.perf_counter() - t0)
        if r.returncode != 0:
            return None, r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"status {r.returncode}"
    return float(np.median(ts)), None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--skip-298k", action="store_true")
    ap.add_argument("--no-cli", action="store_true")
    ap.add_argument("--no-accuracy", action="store_true")
    args = ap.parse_args()
    if not DATA.is_dir():
        print(f"shared data not found at {DATA}")
        return 1
    if not args.no_accuracy:
        accuracy_ict()
        accuracy_cross("ict/ict_neutral_face.obj", "sfm/sfm_mean.obj")
        accuracy_cross("ict/ict_neutral_face.obj", "sfm/sfm_random00_seed2024.obj")
        accuracy_cross("sfm/sfm_mean.obj", "ict/ict_neutral_face.obj")
        accuracy_cross("sfm/sfm_random00_seed2024.obj", "ict/ict_random01_seed2024.obj")
        print()

    s, t, L = ict_pair()
    levels = [0, 1] if args.skip_298k else [0, 1, 2]
    meshes = [(s.V, s.F, t.V, t.F, t.uv)]
    for _ in range(max(levels)):
        Vs, Fs, Vt, Ft, uvt = meshes[-1]
        a = subdivide(Vs, Fs)
        b = subdivide(Vt, Ft, uvt)
        meshes.append((a[0], a[1], b[0], b[1], b[2]))
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lm = tmp / "landmarks.json"
        lm.write_text(json.dumps(L))
        for lev in levels:
            Vs, Fs, Vt, Ft, uvt = meshes[lev]
            rep = args.repeat if lev < 2 else min(args.repeat, 3)  # a 298K run takes about a minute with its command
            sec, reg = time_stages(Vs, Fs, Vt, Ft, L, uvt, rep)
            cli = err = None
            if not args.no_cli:
                src, tgt = tmp / f"s{lev}.obj", tmp / f"t{lev}.obj"
                if lev == 0:
                    src, tgt = DATA / "ict" / "ict_neutral_face.obj", DATA / "ict" / "ict_random00_seed2024_smile.obj"
                else:
                    write_obj(src, Vs, Fs)
                    write_obj(tgt, Vt, Ft, uvt)
                cli, err = time_cli(src, tgt, lm, tmp / "r.npz", rep)
            results.append((len(Fs), rep, sec, cli, err, reg.summary))
            stages = ", ".join(f"{k} {v:.3f}" for k, v in sec.items() if k not in ("total",))
            print(f"{len(Fs):7d} faces ({'median of ' + str(rep) if rep > 1 else '1 run'}): {stages}; "
                  f"total {sec['total']:.2f} s in process"
                  + ("" if args.no_cli else (f"; command {cli:.2f} s start to exit" if cli else f"; command failed: {err}"))
                  + f"  [flipped {reg.summary['flipped_faces']}, landmark err {reg.summary['landmark_error_relative']:.1g},"
                    f" iterations {reg.summary['iterations']}]", flush=True)
    for (f0, _, s0, c0, _, _), (f1, _, s1, c1, _, _) in zip(results, results[1:]):
        g = s1["total"] / s0["total"]
        gc = f", command {c1 / c0:.2f}x" if c0 and c1 else ""
        print(f"growth {f0} -> {f1} faces: in process {g:.2f}x{gc} (bar ~4.6x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
