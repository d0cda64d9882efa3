"""Heads as they come: ICT-FaceKit's full head (26719 vertices, 56 pieces) onto itself
smiling, onto the SFM face and back, onto MediaPipe's face with its iris pieces, and a
closed head (its skin with the neck capped) onto the full head.

    python benchmarks/bench_heads.py [--repeat 3] [--no-cli] [--methods teichmuller fit]

For every pair: seconds (median of ``--repeat`` in-process runs in one process, wall and
CPU: on a shared machine the CPU time is what an idle one takes), the share of the run
spent on openings and pieces (stages 'topology' and 'carry') and on deciding where to
compute ('focus', which maps the parts it keeps again), iterations, surface folds; the
accuracy against the closest-point baseline (a similarity fit on the landmarks, then the
closest target point): per piece for the smiling head (vertex i is vertex i), on the ibug
points ICT and SFM share for SFM, on the chin (the one such point MediaPipe has) for
MediaPipe. Then the command ``python -m solver register`` for the smiling head, start to
exit (median of ``--repeat``).
"""

import argparse
import json
import resource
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

from solver import read_landmarks, read_mesh, register  # noqa: E402
from solver.boundary_loop import boundary_loops  # noqa: E402
from solver import pieces  # noqa: E402
from solver.pieces import fill_opening, mesh_pieces  # noqa: E402

HEAD, SMILE = "heads/ict_head_neutral.obj", "heads/ict_head_neutral_smile.obj"
SFM, MEDIAPIPE = "sfm/sfm_mean.obj", "mediapipe/face_model_with_iris.obj"
#: Pieces of the ICT head by what they are (piece numbers as solver.pieces numbers them).
ICT_PARTS = {"skin": [0], "mouth socket": [1], "teeth and gums": list(range(2, 34)),
             "eyeballs": list(range(34, 38)), "eye blend, lashes, occlusion": list(range(38, 56))}


def load(rel):
    m = read_mesh(DATA / rel)
    return m.V, m.F, m.uv, read_landmarks(DATA / (rel[:-4] + ".landmarks.json"))


def closed_head():
    V, F, uv, lm = load(HEAD)
    fp, vp, _ = mesh_pieces(F, len(V))
    V, F = V[vp == 0], F[fp == 0]
    for loop in boundary_loops(F):
        X, T = fill_opening(V[loop])
        ids = np.concatenate([loop, len(V) + np.arange(len(X))])
        V, F = np.vstack([V, X]), np.vstack([F, ids[T]])
    return V, F, None, lm


def timed(src, tgt, repeat, method):
    """Median seconds per stage over ``repeat`` runs (and ``cpu``: the process's CPU time,
    what an idle machine's wall clock would be for the serial part), the last registration."""
    runs, reg = [], None
    for _ in range(repeat):
        pieces._MADE.clear()          # a cold run: no disk kept from the last one
        c0 = time.process_time()
        reg = register(src[0], src[1], tgt[0], tgt[1], src[3], tgt[3], uv_t=tgt[2], uv_s=src[2], workers=1,
                       method=method)
        runs.append(dict(reg.summary["seconds"], cpu=time.process_time() - c0))
    med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
    return med, reg


def baseline(src, tgt):
    names = list(src[3])
    return closest_point_baseline(src[0], tgt[0], tgt[1], src[0][[src[3][k] for k in names]],
                                  tgt[0][[tgt[3][k] for k in names]])


def eye(tgt):
    lm = tgt[3]
    return float(np.linalg.norm(tgt[0][lm["right_eye_outer"]] - tgt[0][lm["left_eye_outer"]]))


def ibug_ratio(src, tgt, reg, kinds):
    common = json.loads((DATA / "ict_sfm_ibug_common.json").read_text())["pairs"]
    fixed = set(src[3].values())
    kept = [(v[kinds[0]], v[kinds[1]]) for _, v in sorted(common.items(), key=lambda kv: int(kv[0]))
            if v[kinds[0]] not in fixed]
    ps, pt = np.array([a for a, _ in kept]), np.array([b for _, b in kept])
    B = baseline(src, tgt)
    e = eye(tgt)
    ours = np.linalg.norm(reg.positions[ps] - tgt[0][pt], axis=1).mean() / e
    base = np.linalg.norm(B[ps] - tgt[0][pt], axis=1).mean() / e
    return f"{len(ps)} ibug points: {100 * ours:.2f}% of the eye distance, baseline {100 * base:.2f}%, {ours / base:.2f}x"


def chin_ratio(src, tgt, reg):
    B = baseline(src, tgt)
    e = eye(tgt)
    ours = np.linalg.norm(reg.positions[966] - tgt[0][152]) / e
    base = np.linalg.norm(B[966] - tgt[0][152]) / e
    return f"chin: {100 * ours:.2f}% of the eye distance, baseline {100 * base:.2f}%, {ours / base:.2f}x"


def per_piece(src, tgt, reg):
    _, vp, _ = mesh_pieces(src[1], len(src[0]))
    d = np.linalg.norm(reg.positions - tgt[0], axis=1)
    b = np.linalg.norm(baseline(src, tgt) - tgt[0], axis=1)
    lines = []
    for name, pieces in ICT_PARTS.items():
        k = np.isin(vp, pieces)
        lines.append(f"  {name:30s} {int(k.sum()):6d} vertices: mean {10 * d[k].mean():6.2f} mm, "
                     f"max {10 * d[k].max():6.2f} mm (baseline mean {10 * b[k].mean():6.2f} mm)")
    k = np.arange(len(d)) < 9409
    lines.append(f"  {'skin, the ICT face area':30s} {int(k.sum()):6d} vertices: mean {10 * d[k].mean():6.2f} mm "
                 f"(baseline {10 * b[k].mean():6.2f} mm)")
    return lines


def report(name, sec, reg, extra):
    s = reg.summary
    pieces = sec["topology"] + sec["carry"]
    print(f"{name}: {sec['total']:.2f} s wall, {sec['cpu']:.2f} s CPU (openings and pieces {sec['topology']:.2f} + {sec['carry']:.2f} s = "
          f"{100 * pieces / sec['total']:.0f}%, focus {sec['focus']:.2f} s = {100 * sec['focus'] / sec['total']:.0f}%, "
          f"landmark map {sec['teichmuller']:.2f} s, fit {sec.get('fit', 0.0):.2f} s), {s['iterations']} iterations, focus '{s['focus']['rule']}', "
          f"registered {s['registered_faces']} of {len(reg.registered)} triangles, "
          f"surface folds {s['surface_folds']}, flipped {s['flipped_faces']}, "
          f"landmark error {s['landmark_error']:.1e}, inverted {s['inverted']}")
    for line in extra:
        print(line)


def cli_seconds(repeat, method):
    with tempfile.TemporaryDirectory() as tmp:
        args = [sys.executable, "-m", "solver", "register", str(DATA / HEAD), str(DATA / SMILE),
                "--source-landmarks", str(DATA / (HEAD[:-4] + ".landmarks.json")),
                "--target-landmarks", str(DATA / (SMILE[:-4] + ".landmarks.json")),
                "--out", str(Path(tmp) / "r.npz"), "--quiet", "--method", method]
        out, cpu = [], []
        for _ in range(repeat):
            t, c = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
            subprocess.run(args, cwd=REPO, check=True)
            d = resource.getrusage(resource.RUSAGE_CHILDREN)
            out.append(time.perf_counter() - t)
            cpu.append(d.ru_utime - c.ru_utime + d.ru_stime - c.ru_stime)
    return float(np.median(out)), out, float(np.median(cpu))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-cli", action="store_true")
    ap.add_argument("--methods", nargs="+", default=["teichmuller", "fit"])
    a = ap.parse_args(argv)
    head, smile, sfm, mp = load(HEAD), load(SMILE), load(SFM), load(MEDIAPIPE)
    closed = closed_head()
    for method in a.methods:
        print(f"--- method {method}")
        sec, reg = timed(head, smile, a.repeat, method)
        report("ICT head -> ICT head smiling", sec, reg, per_piece(head, smile, reg))
        for name, src, tgt, kinds in (("ICT head -> SFM face", head, sfm, ("ict", "sfm")),
                                      ("SFM face -> ICT head", sfm, head, ("sfm", "ict"))):
            sec, reg = timed(src, tgt, a.repeat, method)
            report(name, sec, reg, ["  " + ibug_ratio(src, tgt, reg, kinds)])
        sec, reg = timed(head, mp, a.repeat, method)
        report("ICT head -> MediaPipe face with iris", sec, reg, ["  " + chin_ratio(head, mp, reg)])
        sec, reg = timed(closed, head, a.repeat, method)
        report(f"closed ICT skin ({len(closed[1])} triangles) -> ICT head", sec, reg, [])
        if not a.no_cli:
            med, runs, cpu = cli_seconds(a.repeat, method)
            print(f"command line, ICT head -> ICT head smiling, start to exit: median {med:.2f} s "
                  f"({', '.join(f'{x:.2f}' for x in runs)}), CPU {cpu:.2f} s over all its processes")


if __name__ == "__main__":
    main()
