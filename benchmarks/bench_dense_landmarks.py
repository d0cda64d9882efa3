"""Dense landmark sets: registrations with tens to hundreds of landmarks, as face detectors give.

    python benchmarks/bench_dense_landmarks.py [--repeat 3] [--cases ibug50,ibug68,fps150]

Cases, each `register` in process (one process: ``workers=1``), landmark
exactness and folds checked, seconds median of ``--repeat`` with the CPU seconds beside
(the machine may be shared):

Each with ``--method`` (default teichmuller, the landmark map itself):

- ``ibug50``: ICT neutral onto the SFM mean face through the 50 ibug points both define
  (``ict_sfm_ibug_common.json``);
- ``ibug68``: ICT neutral onto ICT identity random01 through the 68 ibug points of
  ``ict/ict_landmarks.json``;
- ``fps150``: the same pair through 150 vertices spread over the face by farthest-point
  sampling (Euclidean, from the nose tip; boundary vertices and hole-fan hubs excluded).

Bars: ibug50 and ibug68 under 3 s, fps150 under 10 s.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
sys.path.insert(0, str(REPO))

from solver.boundary_loop import boundary_loop  # noqa: E402
from solver.io.read_mesh import read_mesh  # noqa: E402
from solver.register import register  # noqa: E402
from solver.unmatched import HUB_VALENCE  # noqa: E402

BARS = {"ibug50": 3.0, "ibug68": 3.0, "fps150": 10.0}


def farthest_points(V, F, k, start):
    """``k`` vertex ids by farthest-point sampling from ``start``, never a boundary vertex
    or a hole-fan hub (deterministic)."""
    banned = np.zeros(len(V), dtype=bool)
    banned[boundary_loop(F)] = True
    banned[np.bincount(F.ravel(), minlength=len(V)) > HUB_VALENCE] = True
    chosen = [int(start)]
    d = np.where(banned, -1.0, np.linalg.norm(V - V[start], axis=1))
    for _ in range(k - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.where(banned, -1.0, np.minimum(d, np.linalg.norm(V - V[i], axis=1)))
    return chosen


def case(name):
    """``(source path, target path, source landmarks, target landmarks)`` of a case."""
    ict, other = "ict/ict_neutral_face.obj", "ict/ict_random01_seed2024.obj"
    if name == "ibug50":
        pairs = json.loads((DATA / "ict_sfm_ibug_common.json").read_text())["pairs"]
        return (ict, "sfm/sfm_mean.obj", {k: v["ict"] for k, v in pairs.items()},
                {k: v["sfm"] for k, v in pairs.items()})
    if name == "ibug68":
        ids = json.loads((DATA / "ict" / "ict_landmarks.json").read_text())["landmarks68_multipie_0based"]
        L = {str(i): v for i, v in enumerate(ids)}
        return ict, other, L, L
    if name == "fps150":
        m = read_mesh(DATA / ict)
        nose = json.loads((DATA / "ict" / "ict_neutral_face.landmarks.json").read_text())["nose_tip"]
        L = {str(i): v for i, v in enumerate(farthest_points(m.V, m.F, 150, nose))}
        return ict, other, L, L
    raise ValueError(f"unknown case {name!r}")


def run(name, repeat, method="teichmuller"):
    src, tgt, Ls, Lt = case(name)
    s, t = read_mesh(DATA / src), read_mesh(DATA / tgt)
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        reg = register(s.V, s.F, t.V, t.F, Ls, Lt, method=method, workers=1)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    sm = reg.summary
    lm = sm["landmark_map_seconds"]
    stage = sm["seconds"].get(method, sm["seconds"].get("teichmuller", float("nan")))
    ok = sm["landmark_error_disk"] < 1e-9 and sm["flipped_faces"] == 0
    print(f"{name:7s} {method} {len(Ls):4d} landmarks, {len(s.F)} faces: {np.median(wall):6.2f} s (cpu {np.median(cpu):6.2f} s; "
          f"bar {BARS[name]:.0f} s)  landmark map {stage:.2f} s = rows {lm['rows']:.2f} + convex "
          f"{lm['convex']:.2f} + beltrami {lm['beltrami']:.2f};  {sm['iterations']} rounds, converged {sm['converged']}, "
          f"disk landmark error {sm['landmark_error_disk']:.1e}, flipped {sm['flipped_faces']}, surface folds "
          f"{sm['surface_folds']}, max |mu| {sm['mu_max']:.3f}, median {np.nanmedian(np.abs(reg.mu)):.4f}"
          f"{'' if ok else '  FAILED'}", flush=True)
    return ok


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cases", default="ibug50,ibug68,fps150")
    ap.add_argument("--method", default="teichmuller", help="register's method (teichmuller, fit, harmonic)")
    args = ap.parse_args()
    if not DATA.is_dir():
        print(f"shared data not found at {DATA}")
        return 1
    ok = [run(c, args.repeat, args.method) for c in args.cases.split(",")]
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main())
