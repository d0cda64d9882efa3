"""Registration benchmark: accuracy against the closest-point baseline, and speed.

    python benchmarks/bench_register.py [--repeat 5] [--sizes 18k,74k,298k,1.2m]
        [--methods fit,teichmuller] [--skip-298k] [--no-accuracy]

Accuracy (each against the bar printed beside it):
- ICT neutral -> ICT smiling identity (same triangulation, vertex i is vertex i): mean
  distance of each registered source vertex to its true partner, ours and the baseline
  (similarity fit on the landmarks, then the closest target point), plus landmark error and
  flipped faces.
- ICT -> Surrey face and back (7 landmarks constrained): error on the other shared ibug
  points, relative to the target's outer-eye distance, ours and the baseline.

Speed, per method (the default fit, and the Teichmueller map alone): the ICT pair, then the
same surfaces 1-to-4 midpoint subdivided (original vertex ids kept, so the landmarks stay
valid) to 74K, 298K and 1.2M faces: the command ``python -m solver register ...`` from
process start to exit (wall time, its CPU time and peak RSS; median of ``--repeat`` runs,
at most 3 at 298K and 1 at 1.2M), its seconds per stage (from its ``--summary``), max and
median |mu|, folds and landmark error, and the growth per 4x faces. On a shared machine
the CPU time is the steadier figure.
"""

import argparse
import json
import os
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
from solver import spd_factor  # noqa: E402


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


# Runs argv[1:] in a forked child and prints [exit status, wall s, CPU s, peak RSS KiB] (wait4).
# A small launcher forks it, because Linux carries the peak RSS of the process that
# starts a command across exec (this benchmark holds every mesh: 384 MiB at the start).
_LAUNCH = """import json, os, sys, time
t0 = time.perf_counter()
pid = os.fork()
if pid == 0:
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.execv(sys.argv[1], sys.argv[1:])
_, st, ru = os.wait4(pid, 0)
print(json.dumps([os.waitstatus_to_exitcode(st), time.perf_counter() - t0, ru.ru_utime + ru.ru_stime,
                  ru.ru_maxrss]))
"""


def time_cli(src, tgt, lm, tmp, method, repeat):
    """``python -m solver register`` from start to exit, ``repeat`` times.

    Returns ({stage: median seconds, from its --summary}, (wall s, CPU s, peak RSS MiB)
    medians, the last summary with ``mu_median`` from its RESULT.npz), or (None, error
    line, None). CPU time and peak RSS are the command process's own, from ``wait4`` in a
    launcher (``_LAUNCH``): its CPU time includes the forked target-disk worker's (the
    command waits for it); the peak RSS is the command's (a launcher of 10-20 MiB is its
    floor)."""
    out, summ = tmp / "r.npz", tmp / "r.json"
    cmd = [sys.executable, "-m", "solver", "register", str(src), str(tgt), "--source-landmarks", str(lm),
           "--target-landmarks", str(lm), "--method", method, "--out", str(out), "--summary", str(summ), "--quiet"]
    runs, stages = [], []
    for _ in range(repeat):
        r = subprocess.run([sys.executable, "-c", _LAUNCH, *cmd], cwd=REPO, capture_output=True, text=True)
        status, wall, cpu, rss = json.loads(r.stdout.strip().splitlines()[-1])
        if status != 0:
            text = r.stderr.strip()
            return None, text.splitlines()[-1] if text else f"status {status}", None
        runs.append((wall, cpu, rss / 1024))
        summary = json.loads(summ.read_text())
        stages.append(summary["seconds"])
    summary["mu_median"] = float(np.median(np.abs(np.load(out)["mu"])))
    sec = {k: float(np.median([r[k] for r in stages])) for k in stages[0]}
    return sec, tuple(float(np.median([r[k] for r in runs])) for k in range(3)), summary


def ict_levels(n):
    """The ICT pair and its 1-to-4 midpoint subdivisions, ``n`` meshes: 18.6K, 74K, 298K, 1.2M faces."""
    s, t, L = ict_pair()
    meshes = [(s.V, s.F, t.V, t.F, t.uv)]
    for _ in range(n - 1):
        Vs, Fs, Vt, Ft, uvt = meshes[-1]
        a = subdivide(Vs, Fs)
        b = subdivide(Vt, Ft, uvt)
        meshes.append((a[0], a[1], b[0], b[1], b[2]))
    return meshes, L


def speed(levels, methods, repeat):
    """Per method: one row per mesh size (the command's stages, wall time, CPU time and peak
    RSS, |mu| and exactness), then the growth per 4x faces."""
    meshes, L = ict_levels(max(levels) + 1)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lm = tmp / "landmarks.json"
        lm.write_text(json.dumps(L))
        for method in methods:
            print(f"method {method}")
            results = []
            for lev in levels:
                Vs, Fs, Vt, Ft, uvt = meshes[lev]
                rep = repeat if lev < 2 else min(repeat, 3 if lev == 2 else 1)  # 1.2M: minutes a run
                src, tgt = tmp / f"s{lev}.obj", tmp / f"t{lev}.obj"
                if lev == 0:
                    src, tgt = DATA / "ict" / "ict_neutral_face.obj", DATA / "ict" / "ict_random00_seed2024_smile.obj"
                elif not src.exists():
                    write_obj(src, Vs, Fs)
                    write_obj(tgt, Vt, Ft, uvt)
                sec, com, sm = time_cli(src, tgt, lm, tmp, method, rep)
                if sec is None:
                    print(f"{len(Fs):8d} faces: command failed: {com}", flush=True)
                    continue
                results.append((len(Fs), com))
                _print_row(len(Fs), rep, sec, com, sm)
            _print_growth(results)


def _print_row(faces, rep, sec, com, sm):
    stages = ", ".join(f"{k} {v:.2f}" for k, v in sec.items() if k != "total")
    print(f"{faces:8d} faces ({'median of ' + str(rep) if rep > 1 else '1 run'}): command {com[0]:.2f} s start to exit "
          f"({com[1]:.2f} s CPU, peak RSS {com[2]:.0f} MiB); stages: {stages}; total {sec['total']:.2f} s "
          f"[max |mu| {sm['mu_max']:.4f}, median {sm['mu_median']:.4f}, flipped {sm['flipped_faces']}, "
          f"surface folds {sm['surface_folds']}, landmark err {sm['landmark_error_relative']:.1g}]", flush=True)


def _print_growth(results):
    for (f0, m0), (f1, m1) in zip(results, results[1:]):
        print(f"  growth {f0} -> {f1} faces: command {m1[0] / m0[0]:.2f}x (CPU {m1[1] / m0[1]:.2f}x, "
              f"peak RSS {m1[2] / m0[2]:.2f}x)  (bar: at most 4.3x)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--sizes", default="18k,74k,298k,1.2m",
                    help="comma-separated among 18k, 74k, 298k, 1.2m (default: all four)")
    ap.add_argument("--methods", default="fit,teichmuller", help="comma-separated (default: fit,teichmuller)")
    ap.add_argument("--skip-298k", action="store_true", help="only 18k and 74k")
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
    names = ["18k", "74k", "298k", "1.2m"]
    sizes = ["18k", "74k"] if args.skip_298k else args.sizes.split(",")
    bad = [x for x in sizes if x not in names]
    if bad:
        ap.error(f"--sizes: unknown size {bad[0]!r} (choose among {', '.join(names)})")
    print(f"SPD backend: {spd_factor.DEFAULT_BACKEND.__name__}; load average {os.getloadavg()[0]:.1f} at the start")
    speed(sorted(names.index(x) for x in sizes), args.methods.split(","), args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
