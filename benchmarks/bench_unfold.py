"""The unfold stage (solver/unfold.py) on every benchmark pair: surface folds before and after
it, by the registration's count and by the method-independent measure of ``pairs.quality``,
the vertices it moved, what it does to the error at the scored points and to ``max |mu|``,
and its seconds (wall clock and CPU time, medians of ``--repeat`` runs of the stage alone;
the CPU time is what an idle machine takes when others share it).

    .venv/bin/python benchmarks/bench_unfold.py [--pairs ict_smile ...] [--repeat 5]
"""

import argparse
import importlib
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import pairs  # noqa: E402
from solver.beltrami_coefficient import beltrami_coefficient  # noqa: E402
from solver.transfer import transfer_positions  # noqa: E402

register_module = importlib.import_module("solver.register")


def measure(name, repeat):
    p = pairs.load_pair(name)
    seen = {}
    real = register_module.relax_folds

    def spy(*args):
        seen["args"] = args
        return real(*args)

    register_module.relax_folds = spy
    try:
        reg = register_module.register(p.source.V, p.source.F, p.target.V, p.target.F, p.landmarks_s,
                                       p.landmarks_t, workers=1)
    finally:
        register_module.relax_folds = real
    V_s, F_s, V_t, F_t, uv_t, disk_map, face, bary, dist, fixed, locator = seen["args"]
    before = transfer_positions(V_t, F_t, face, bary)
    runs, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        real(*seen["args"])
        runs.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    q0, q1 = pairs.quality(p, before, uv_t), pairs.quality(p, reg.positions, uv_t)
    mu0 = np.abs(beltrami_coefficient(V_s, F_s, before)).max()
    return {"pair": name, "faces": len(F_s), "folds": (reg.summary["unfold"]["folds_before"], reg.summary["surface_folds"]),
            "measured": (q0["flipped"], q1["flipped"]), "covered2": (q0["covered_twice"], q1["covered_twice"]),
            "moved": reg.summary["unfold"]["vertices_moved"],
            "error": (pairs.score(p, before)["mean"], pairs.score(p, reg.positions)["mean"]),
            "mu_max": (float(mu0), reg.summary["mu_max"]), "seconds": statistics.median(runs),
            "cpu": statistics.median(cpu),
            "registration": reg.summary["seconds"]["total"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", nargs="+", default=list(pairs.PAIRS))
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    print("pair          faces  folds before -> after (measured)  moved  mean error (eye)   max |mu|        "
          "stage s wall / CPU (medians)  registration s")
    for name in args.pairs:
        r = measure(name, args.repeat)
        print(f"{r['pair']:<13} {r['faces']:>5}  {r['folds'][0]:>4} -> {r['folds'][1]:<3} ({r['measured'][0]} -> "
              f"{r['measured'][1]})        {r['moved']:>4}   {r['error'][0]:.4f} -> {r['error'][1]:.4f}  "
              f"{r['mu_max'][0]:.3f} -> {r['mu_max'][1]:.3f}   {r['seconds']:.3f} / {r['cpu']:.3f}           "
              f"{r['registration']:.2f}", flush=True)
        assert r["covered2"] == (0.0, 0.0) or r["covered2"][1] <= r["covered2"][0]


if __name__ == "__main__":
    main()
