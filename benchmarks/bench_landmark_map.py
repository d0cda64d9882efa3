"""Teichmueller optimisation between disks: seconds per stage and per iteration.

For planar disks of about 10K, 40K and 160K triangles with seven face-like landmarks,
prints the median over several runs of the total and of each part (quadratic-differential
rows, convex step, Beltrami solve), seconds per iteration, max |mu| over all faces and
away from the landmarks' two rings, and writes a convergence plot (max |mu| and the
convex optimum k per iteration, as the paper's Fig. 8).

    python benchmarks/bench_landmark_map.py [--runs 5] [--sizes 10000 40000 160000] [--out out/bench]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from disk_meshes import planar_disk  # noqa: E402
from solver.landmark_map import landmark_map  # noqa: E402

P7 = np.array([-0.35 + 0.3j, -0.12 + 0.28j, 0.12 + 0.28j, 0.35 + 0.3j, 0.0 - 0.05j, -0.2 - 0.35j, 0.2 - 0.35j])
Q7 = np.array([-0.42 + 0.33j, -0.1 + 0.3j, 0.14 + 0.25j, 0.4 + 0.36j, 0.05 - 0.1j, -0.25 - 0.4j, 0.22 - 0.3j])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--sizes", type=int, nargs="+", default=[10000, 40000, 160000])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    histories = {}
    print(f"{'faces':>7} {'runs':>4} {'total s':>8} {'rows':>6} {'convex':>7} {'beltrami':>8} {'its':>4} "
          f"{'s/it':>6} {'k':>7} {'max|mu|':>8} {'max away':>8}")
    for size in args.sizes:
        uv, F = planar_disk(size, seed=0)
        z = uv[:, 0] + 1j * uv[:, 1]
        b = np.array([int(np.argmin(np.abs(z - x))) for x in P7])
        bc = np.c_[Q7.real, Q7.imag]
        runs = []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            r = landmark_map(uv, F, b, bc)
            runs.append((time.perf_counter() - t0, r))
        sec = {k: float(np.median([r.seconds[k] for _, r in runs])) for k in ("rows", "convex", "beltrami")}
        total = float(np.median([t for t, _ in runs]))
        r = runs[-1][1]
        near = np.zeros(len(uv), bool)
        near[b] = True
        for _ in range(2):
            near[np.unique(F[near[F].any(axis=1)])] = True
        away = ~near[F].any(axis=1)
        am = np.abs(r.mu)
        print(f"{len(F):7d} {args.runs:4d} {total:8.3f} {sec['rows']:6.3f} {sec['convex']:7.3f} "
              f"{sec['beltrami']:8.3f} {r.iterations:4d} {total / max(r.iterations, 1):6.3f} {r.k:7.4f} "
              f"{am.max():8.4f} {am[away].max():8.4f}")
        histories[len(F)] = r.history
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import matplotlib.ticker
    except ImportError:
        return
    fig, ax = plt.subplots(figsize=(6, 4))
    for m, hist in histories.items():
        its = np.arange(1, len(hist) + 1)
        ax.plot(its, [h["mu_max"] for h in hist], "o-", label=f"max |mu|, {m} faces")
        ax.plot(its, [h["k"] for h in hist], "--", label=f"k (convex optimum), {m} faces")
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax.set_xlabel("iteration")
    ax.set_ylabel("|mu|")
    ax.set_title("Teichmueller iteration, 7 landmarks")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = args.out / "teichmuller_convergence.png"
    fig.savefig(path, dpi=120)
    print(f"convergence plot: {path}")


if __name__ == "__main__":
    main()
