"""The unfold stage (solver/unfold.py) on every benchmark pair: surface folds before and after
it, by the registration's count and by the method-independent measure of ``pairs.quality``,
the vertices it moved, what it does to the error at the scored points and to ``max |mu|``,
and its seconds (wall clock and CPU time, medians of ``--repeat`` runs of the stage alone;
the CPU time is what an idle machine takes when others share it).

With ``--ict-levels``, the ICT pair and its subdivisions instead (level 0: 18.6K faces, 1:
74K, 2: 298K, 3: 1.2M; ``--method teichmuller``, as ``bench_register.py`` runs them): folds
before and after, vertices moved, max and median ``|mu|`` of the morph, the stage's seconds.

    .venv/bin/python benchmarks/bench_unfold.py [--pairs ict_smile ...] [--repeat 5]
    .venv/bin/python benchmarks/bench_unfold.py --ict-levels 0 1 2 [--repeat 3]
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


def registered(V_s, F_s, V_t, F_t, L_s, L_t, **kwargs):
    """Register, keeping the unfold stage's arguments: (registration, arguments)."""
    seen = {}
    real = register_module.relax_folds

    def spy(*args):
        seen["args"] = args
        return real(*args)

    register_module.relax_folds = spy
    try:
        reg = register_module.register(V_s, F_s, V_t, F_t, L_s, L_t, workers=1, **kwargs)
    finally:
        register_module.relax_folds = real
    return reg, seen["args"]


def timed(args, repeat):
    """Medians of ``repeat`` runs of the unfold stage on ``args``: (wall s, CPU s, last result)."""
    runs, cpu = [], []
    for _ in range(repeat):
        fresh = [np.array(a, copy=True) if isinstance(a, np.ndarray) else a for a in args]
        t0, c0 = time.perf_counter(), time.process_time()
        out = register_module.relax_folds(*fresh)
        runs.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(runs), statistics.median(cpu), out


def measure(name, repeat):
    p = pairs.load_pair(name)
    reg, args = registered(p.source.V, p.source.F, p.target.V, p.target.F, p.landmarks_s, p.landmarks_t)
    V_s, F_s, V_t, F_t, uv_t, disk_map, face, bary, dist, fixed, locator = args
    before = transfer_positions(V_t, F_t, face, bary)
    wall, cpu, _ = timed(args, repeat)
    q0, q1 = pairs.quality(p, before, uv_t), pairs.quality(p, reg.positions, uv_t)
    mu0 = np.abs(beltrami_coefficient(V_s, F_s, before)).max()
    return {"pair": name, "faces": len(F_s), "folds": (reg.summary["unfold"]["folds_before"], reg.summary["surface_folds"]),
            "measured": (q0["flipped"], q1["flipped"]), "covered2": (q0["covered_twice"], q1["covered_twice"]),
            "moved": reg.summary["unfold"]["vertices_moved"],
            "error": (pairs.score(p, before)["mean"], pairs.score(p, reg.positions)["mean"]),
            "mu_max": (float(mu0), reg.summary["mu_max"]), "seconds": wall, "cpu": cpu,
            "registration": reg.summary["seconds"]["total"]}


def ict_levels(levels, repeat):
    """The unfold stage on the ICT pair subdivided to each of ``levels``: one row each."""
    from bench_register import ict_levels as subdivided

    meshes, L = subdivided(max(levels) + 1)
    print("faces    folds before -> after  moved  max |mu|  median |mu|  stage s wall / CPU (medians)")
    for lev in levels:
        V_s, F_s, V_t, F_t, uv_t = meshes[lev]
        _, args = registered(V_s, F_s, V_t, F_t, L, L, uv_t=uv_t, method="teichmuller")
        wall, cpu, out = timed(args, repeat if lev < 3 else 1)
        mu = np.abs(out.mu)
        print(f"{len(F_s):>7}  {out.folds_before:>5} -> {int(out.folded.sum()):<5}  {int(out.moved.sum()):>6}  "
              f"{mu.max():.4f}    {np.median(mu):.5f}      {wall:.3f} / {cpu:.3f}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", nargs="+", default=list(pairs.PAIRS))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--ict-levels", nargs="+", type=int, choices=range(4), help="the ICT pair subdivided instead")
    args = ap.parse_args(argv)
    if args.ict_levels:
        return ict_levels(sorted(args.ict_levels), args.repeat)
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
