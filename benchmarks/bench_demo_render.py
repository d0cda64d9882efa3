"""The demo's Cycles render at its default settings: seconds, median of --runs.

    python benchmarks/bench_demo_render.py [--runs 3] [--no-denoise-too]

Writes the demo faces once (scripts/demo.py) into a temporary folder, then runs
scripts/demo_blender.py on them --runs times and reads the render time it prints (the
render alone, from bpy.ops.render.render to the PNG on disk, in wall clock and in CPU time
over all threads, which a shared machine disturbs less) and its whole run. With
--no-denoise-too, the same without OpenImageDenoise, run for run beside it.
"""

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RENDER = re.compile(r"render ([0-9.]+) s \(CPU ([0-9.]+) s\) at (\d+) px, (\d+) samples(, denoised)?")


def run_blender(demo, extra=()):
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "demo_blender.py"), "--demo",
                        str(demo), *extra], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    m = RENDER.search(r.stdout)
    if r.returncode != 0 or m is None:
        raise SystemExit(f"demo_blender failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    return float(m.group(1)), float(m.group(2)), wall, m.group(0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--no-denoise-too", action="store_true")
    args = ap.parse_args(argv)
    variants = [("default", ())] + ([("no denoise", ("--no-denoise",))] if args.no_denoise_too else [])
    with tempfile.TemporaryDirectory() as tmp:
        r = subprocess.run([sys.executable, str(ROOT / "scripts" / "demo.py"), "--out", tmp],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"demo.py failed:\n{r.stderr[-2000:]}")
        times = {name: [] for name, _ in variants}
        for _ in range(args.runs):
            for name, extra in variants:
                render, cpu, wall, what = run_blender(tmp, extra)
                times[name].append((render, cpu, wall))
                print(f"  {name}: {what}, whole run {wall:.1f} s", flush=True)
    for name, t in times.items():
        t = np.array(t)
        print(f"{name}: render median {np.median(t[:, 0]):.1f} s (min {t[:, 0].min():.1f}, "
              f"max {t[:, 0].max():.1f}; CPU median {np.median(t[:, 1]):.1f} s over all threads), "
              f"whole demo_blender run median {np.median(t[:, 2]):.1f} s, {args.runs} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
