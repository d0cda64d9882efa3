"""Where a registration's surface folds are, and which stage leaves them.

For each pair given, runs :func:`solver.register.iter_register` (CPU seconds per stage,
from the Progress it yields), keeps the unfold stage's input and output (the computation
disks' correspondence before and after :func:`solver.unfold.relax_folds`) and sorts every
surface fold, before and after that stage, by place:

- ``fan``: a face of a hole fan of the source (:func:`solver.unmatched.hole_fans`: a fill
  the mesh was shipped with, e.g. SFM's mouth);
- ``reflex``: its corners land in target faces touching a vertex of the target's
  computation-disk boundary whose interior angle on the surface is above
  ``REFLEX_DEGREES`` (a notch of a cut: the disk map lays every boundary angle straight);
- ``target rim``: touching the target's computation-disk boundary elsewhere;
- ``source rim``: a corner on the source's computation-disk boundary;
- ``inside``: the rest.

The fit's per-level fold counts (``summary['fit_levels']``) are printed with the surface
folds of its Teichmueller start on the fit's own disks (``FitSolver.start_folds``), which
may differ from ``--method teichmuller`` (the fit computes on disks chosen with
``focus.choose(..., holes=True)``).

Usage::

    .venv/bin/python benchmarks/fold_sites.py SOURCE.obj TARGET.obj [more pairs]
        [--method fit|teichmuller|harmonic]

each mesh with its ``.landmarks.json`` beside it.
"""

import argparse
import contextlib
import importlib
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from solver.boundary_loop import boundary_loop  # noqa: E402
from solver.io.read_mesh import read_mesh  # noqa: E402
from solver.run_generator import run_generator  # noqa: E402
from solver.unfold import face_normals, surface_folds  # noqa: E402
from solver.unmatched import hole_fans  # noqa: E402

#: A target boundary vertex with more than this interior angle (degrees) on the surface is
#: a reflex corner of the computation disk's boundary.
REFLEX_DEGREES = 200.0
#: The places, in the order a fold is given the first that fits.
PLACES = ("fan", "reflex", "target rim", "source rim", "inside")


def interior_angles(V, F):
    """(n,) sum of the triangle angles at each vertex, degrees."""
    total = np.zeros(len(V))
    for j in range(3):
        a = V[F[:, (j + 1) % 3]] - V[F[:, j]]
        b = V[F[:, (j + 2) % 3]] - V[F[:, j]]
        cos = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
        total += np.bincount(F[:, j], np.degrees(np.arccos(np.clip(cos, -1, 1))), minlength=len(V))
    return total


def places(V_s, F_s, V_t, F_t, folded, face):
    """(k,) place name of every folded source face (``folded`` (m_s,) bool), its corners in
    target faces ``face`` (n_s,)."""
    fan = hole_fans(V_s, F_s)
    rim_t = np.zeros(len(V_t), dtype=bool)
    rim_t[boundary_loop(F_t)] = True
    reflex = rim_t & (interior_angles(V_t, F_t) > REFLEX_DEGREES)
    rim_s = np.zeros(len(V_s), dtype=bool)
    rim_s[boundary_loop(F_s)] = True
    ids = np.flatnonzero(folded)
    corners_t = F_t[face[F_s[ids]]].reshape(len(ids), 9)  # (k,9) target vertices touched
    tests = (fan[ids], reflex[corners_t].any(axis=1), rim_t[corners_t].any(axis=1),
             rim_s[F_s[ids]].any(axis=1), np.ones(len(ids), dtype=bool))
    first = np.argmax(np.stack(tests), axis=0)
    return [PLACES[i] for i in first]


@contextlib.contextmanager
def kept_unfold(record):
    """Within it, :func:`solver.unfold.relax_folds` as register calls it appends
    ``(args, result)`` to ``record``; the fit's start folds go to ``record`` as ints."""
    reg = importlib.import_module("solver.register")
    fit = importlib.import_module("solver.fit")
    relax, init = reg.relax_folds, fit.FitSolver.__init__

    def relax_kept(*args):
        out = relax(*args)
        record.append((args, out))
        return out

    def init_kept(self, *args, **kwargs):
        init(self, *args, **kwargs)
        record.append(self.start_folds)

    reg.relax_folds, fit.FitSolver.__init__ = relax_kept, init_kept
    try:
        yield record
    finally:
        reg.relax_folds, fit.FitSolver.__init__ = relax, init


def run(src, tgt, method):
    """Register ``src`` onto ``tgt`` (paths); returns (summary, stage CPU seconds, record)."""
    reg = importlib.import_module("solver.register")
    A, B = read_mesh(src), read_mesh(tgt)
    la = json.loads(Path(src).with_suffix(".landmarks.json").read_text())
    lb = json.loads(Path(tgt).with_suffix(".landmarks.json").read_text())
    cpu, record, last = {}, [], [None, time.process_time()]

    def lap(p):  # the CPU time since the last progress report goes to that report's stage
        now = time.process_time()
        if last[0] is not None:
            cpu[last[0]] = cpu.get(last[0], 0.0) + now - last[1]
        last[:] = [p.stage, now]

    with kept_unfold(record):
        result = run_generator(reg.iter_register(A.V, A.F, B.V, B.F, la, lb, method=method), lap)
    return result.summary, cpu, record


def report(src, tgt, method):
    """Print one pair's stages, fold counts and fold places."""
    summary, cpu, record = run(src, tgt, method)
    starts = [r for r in record if isinstance(r, int)]
    args, out = [r for r in record if not isinstance(r, int)][-1]
    V_s, F_s, V_t, F_t, _uv_t, W0, face0, bary0, _dist, _fixed, locator = args
    P0 = np.einsum("ij,ijk->ik", bary0, V_t[F_t[face0]])
    before = surface_folds(F_s, V_t, F_t, P0, W0, face0, locator, n_t=face_normals(V_t, F_t))
    print(f"{Path(src).stem} -> {Path(tgt).stem} ({method}): source disk {len(F_s)} faces, "
          f"target disk {len(F_t)} faces")
    print("  CPU s per stage: " + ", ".join(f"{k} {v:.2f}" for k, v in cpu.items() if v >= 0.01)
          + f"; total {sum(cpu.values()):.2f}")
    if starts:
        levels = ", ".join(f"level {L['level']} {L['surface_folds']}{'' if L['accepted'] else ' (kept start)'}"
                           for L in summary.get("fit_levels", []))
        print(f"  fit: start {starts[-1]} folds; {levels}")
    for name, folded, face in (("before unfold", before, face0), ("after unfold", out.folded, out.face)):
        where = places(V_s, F_s, V_t, F_t, folded, face)
        counts = ", ".join(f"{p} {where.count(p)}" for p in PLACES if where.count(p))
        print(f"  {name}: {int(folded.sum())} folds ({counts or 'none'})")
    print(f"  result: surface_folds {summary['surface_folds']}, collapsed {summary['collapsed_faces']}, "
          f"mu_max {summary['mu_max']:.3f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="+", help="source and target .obj files, in pairs")
    ap.add_argument("--method", default="fit")
    args = ap.parse_args(argv)
    if len(args.meshes) % 2:
        ap.error("meshes come in pairs: SOURCE TARGET [SOURCE TARGET ...]")
    for src, tgt in zip(args.meshes[::2], args.meshes[1::2]):
        report(src, tgt, args.method)


if __name__ == "__main__":
    main()
