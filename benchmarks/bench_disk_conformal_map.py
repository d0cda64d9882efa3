"""Benchmark of solver.disk_conformal_map on every mesh in ../shared/data.

Prints, per mesh: faces, seconds (median of --repeat runs of disk_conformal_map, wall and
process CPU), max |mu|, mean |mu| and the number of folded triangles; then the command
line ``python -m solver disk MESH --out R.npz`` from process start to exit (median of
--repeat runs, wall and CPU) on the two meshes of Choi and Lui's published code, beside
that code's numbers (the bars ours must meet).

    .venv/bin/python benchmarks/bench_disk_conformal_map.py [--repeat 5] [--no-cli]
"""

import argparse
import compileall
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
sys.path.insert(0, str(REPO))

from solver.beltrami_coefficient import beltrami_coefficient  # noqa: E402
from solver.disk_conformal_map import disk_conformal_map  # noqa: E402
from solver.errors import MeshError  # noqa: E402
from solver.io.read_mesh import read_mesh  # noqa: E402

#: Choi and Lui's MATLAB code on the same meshes: (max |mu|, mean |mu|, seconds).
CHOI = {
    "scans/choi_human_face.obj": (0.2831, 0.02142, 3.0),
    "other/choi_chinese_lion.obj": (0.7328, 0.02406, 3.9),
}


def _signed_areas(uv, F):
    a = uv[F[:, 1]] - uv[F[:, 0]]
    b = uv[F[:, 2]] - uv[F[:, 0]]
    return 0.5 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])


def bench_mesh(path, repeat):
    mesh = read_mesh(path)
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        uv = disk_conformal_map(mesh.V, mesh.F)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    mu = np.abs(beltrami_coefficient(mesh.V, mesh.F, uv))
    folded = int(np.sum(_signed_areas(uv, mesh.F) <= 0))
    return len(mesh.F), statistics.median(wall), statistics.median(cpu), mu.max(), mu.mean(), folded


def bench_cli(path, repeat):
    """Median wall seconds and CPU seconds (user + sys) of the command, start to exit.

    The solver's modules are byte-compiled first, as an installed extension's are: with
    ``PYTHONDONTWRITEBYTECODE`` set, every run would otherwise compile them again."""
    compileall.compile_dir(REPO / "solver", quiet=1)
    wall, cpu = [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "R.npz"
        for _ in range(repeat):
            t0 = time.perf_counter()
            proc = subprocess.Popen(
                [sys.executable, "-m", "solver", "disk", str(path), "--out", str(out)],
                cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            _, status, usage = os.wait4(proc.pid, 0)
            wall.append(time.perf_counter() - t0)
            proc.returncode = os.waitstatus_to_exitcode(status)
            if proc.returncode != 0:
                raise RuntimeError(f"command failed with status {proc.returncode} on {path}")
            cpu.append(usage.ru_utime + usage.ru_stime)
    return statistics.median(wall), statistics.median(cpu)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-cli", action="store_true", help="skip the command-line timings")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"no shared data at {DATA}")
        return 1
    paths = sorted(p for p in DATA.rglob("*") if p.suffix.lower() in (".obj", ".ply"))
    print(f"{'mesh':42s} {'faces':>6s} {'wall s':>7s} {'cpu s':>7s} {'max|mu|':>8s} "
          f"{'mean|mu|':>9s} {'folded':>6s}")
    for p in paths:
        rel = str(p.relative_to(DATA))
        try:
            m, wall, cpu, mx, mean, folded = bench_mesh(p, args.repeat)
        except MeshError as e:  # closed heads, meshes with holes: not disks
            print(f"{rel:42s} not a disk: {str(e)[:60]}")
            continue
        note = ""
        if rel in CHOI:
            bmax, bmean, _ = CHOI[rel]
            note = f"   (Choi-Lui: {bmax:.4f} {bmean:.5f})"
        print(f"{rel:42s} {m:6d} {wall:7.3f} {cpu:7.3f} {mx:8.4f} {mean:9.5f} {folded:6d}{note}")
    if args.no_cli:
        return 0
    if not (REPO / "solver" / "cli.py").exists():
        print("solver/cli.py not there yet: no command-line timings")
        return 0
    print()
    print(f"{'command line: python -m solver disk MESH --out R.npz':56s} {'wall s':>7s} "
          f"{'cpu s':>7s} {'Choi-Lui s':>10s} {'speed-up (wall)':>15s}")
    for rel, (_, _, choi_s) in CHOI.items():
        if not (DATA / rel).exists():
            continue
        wall, cpu = bench_cli(DATA / rel, args.repeat)
        print(f"{rel:56s} {wall:7.3f} {cpu:7.3f} {choi_s:10.1f} {choi_s / wall:14.1f}x")
    print(f"(load average now {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs: wall times "
          "include waiting for a CPU)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
