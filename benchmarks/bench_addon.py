"""Operator overhead: what ``bpy.ops.lcd.register`` costs beyond the solver, on the ICT pair.

    python benchmarks/bench_addon.py [--repeat 5] [--json out/bench/bench_addon.json]

Runs inside the ``bpy`` module with the add-on enabled from this checkout. For the ICT
neutral face -> the smiling random identity (9412 vertices, 18618 faces each, 7 landmarks):

- the whole operator call (reading both meshes and their landmark groups, the solver,
  computing and writing the UV map, shape key and attributes), median of ``--repeat``;
- the solver alone (``solver.register`` on exactly the arrays the operator passes it);
- the operator's own mesh I/O as it times itself (``Scene.lcd.summary.io_seconds``) and the
  time spent inside the solver's generator during the call (``solver_seconds``).

The bar: the add-on's overhead = (operator - solver) / operator <= 10%.
"""

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
PACKAGE = "bl_ext.lcd_bench.lcd"
sys.path.insert(0, str(REPO / "scripts"))
from enable_addon import enable_addon  # noqa: E402
BAR = 0.10


def load_pair():
    import bpy

    objs = []
    for rel, name in (("ict/ict_neutral_face.obj", "Source"),
                      ("ict/ict_random00_seed2024_smile.obj", "Target")):
        bpy.ops.wm.obj_import(filepath=str(DATA / rel), forward_axis="Y", up_axis="Z")
        obj = bpy.context.selected_objects[0]
        obj.name = name
        lm = json.loads((DATA / rel).with_suffix(".landmarks.json").read_text())
        for k, v in lm.items():
            obj.vertex_groups.new(name="LM_" + k).add([v], 1.0, "REPLACE")
        objs.append(obj)
    return objs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", help="also write the numbers here")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        raise SystemExit(f"bench_addon: shared data not found at {DATA}")
    import importlib

    import bpy

    with tempfile.TemporaryDirectory() as tmp:
        enable_addon(tmp, "lcd_bench")
        bpy.ops.wm.read_homefile(use_empty=True)
        src, tgt = load_pair()
        job_mod = importlib.import_module(PACKAGE + ".lcd_addon.register_job")
        from bl_ext.lcd_bench.lcd.solver.register import register

        bpy.ops.lcd.register(source="Source", target="Target")         # warm-up (imports)
        # The solver alone gets exactly the arrays the operator hands it.
        job = job_mod.RegisterJob(bpy.context, source="Source", target="Target")
        from bl_ext.lcd_bench.lcd.lcd_addon import mesh_data
        uv = mesh_data.corner_uvs(tgt.data, tgt.data.uv_layers.active.name)[job.tgt.tris.loops]
        inputs = (job.src.V, job.src.F, job.tgt.V, job.tgt.F, job.lm_s, job.lm_t)
        job.close()
        # Interleaved, so that load from other processes hits both alike.
        op, io, solver_in_op, solo = [], [], [], []
        for _ in range(args.repeat):
            t = time.perf_counter()
            bpy.ops.lcd.register(source="Source", target="Target")
            op.append(time.perf_counter() - t)
            s = bpy.context.scene.lcd.summary
            io.append(s.io_seconds)
            solver_in_op.append(s.solver_seconds)
            t = time.perf_counter()
            register(*inputs, uv_t=uv, method="teichmuller")
            solo.append(time.perf_counter() - t)

    med = statistics.median
    res = {
        "mesh": "ICT neutral -> ICT random00 smile (9412 v, 18618 f each)",
        "repeat": args.repeat,
        "operator_s": med(op),
        "solver_alone_s": med(solo),
        "overhead_s": med(op) - med(solo),
        "overhead_pct": 100 * med([(o - x) / o for o, x in zip(op, solo)]),
        "overhead_inside_pct": 100 * med([(o - x) / o for o, x in zip(op, solver_in_op)]),
        "operator_io_s": med(io),
        "operator_io_pct": 100 * med(io) / med(op),
        "solver_inside_operator_s": med(solver_in_op),
        "bar_pct": 100 * BAR,
    }
    # The bar is judged on the operator's own accounting (its timer around the solver's
    # steps), which load from other processes cannot skew; the interleaved comparison with
    # the solver alone is printed beside it.
    res["pass"] = res["overhead_inside_pct"] <= 100 * BAR
    for k, v in res.items():
        print(f"{k:26s} {v:.4f}" if isinstance(v, float) else f"{k:26s} {v}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0 if res["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
