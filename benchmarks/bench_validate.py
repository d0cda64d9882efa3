"""Mesh reading and validation: seconds (median of 5) for generated disks up to 300K faces
and for every shared mesh.

    python benchmarks/bench_validate.py
"""

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from helpers import DATA, disk_mesh  # noqa: E402
from solver.io.read_mesh import read_mesh  # noqa: E402
from solver.validate import validate_mesh  # noqa: E402


def median_seconds(fn, runs=5):
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return float(np.median(out))


def main():
    print(f"{'mesh':45s} {'faces':>8} {'read s':>8} {'validate s':>10}")
    for rings in (56, 112, 224):
        V, F = disk_mesh(rings, z=lambda x, y: np.sin(3 * x) * 0.1, jitter=0.2, seed=1)
        print(f"{'generated disk, ' + str(rings) + ' rings':45s} {len(F):8d} {'':>8} "
              f"{median_seconds(lambda: validate_mesh(V, F)):10.3f}")
    if DATA.is_dir():
        for path in sorted(p for p in DATA.rglob("*") if p.suffix.lower() in (".obj", ".ply")):
            t_read = median_seconds(lambda: read_mesh(path))
            m = read_mesh(path)
            t_val = median_seconds(lambda: validate_mesh(m.V, m.F))
            print(f"{str(path.relative_to(DATA)):45s} {len(m.F):8d} {t_read:8.3f} {t_val:10.3f}")


if __name__ == "__main__":
    main()
