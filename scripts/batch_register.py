"""Fit one template face onto several scans with the LCD add-on, headless.

    blender -b --python scripts/batch_register.py -- \\
        --template template.obj --scans scan1.obj scan2.obj ... --out out/batch
    # or, with the bpy module (the add-on is then enabled from this checkout):
    python scripts/batch_register.py --template template.obj --scans scans/*.obj --out out/batch

Landmarks come from ``<mesh>.landmarks.json`` beside each OBJ (``{"name": vertex_id}``), or
from ``LM_`` vertex groups when the template is an object of an open .blend
(``--template-object NAME``). For every scan a copy of the template is registered onto the
scan (``bpy.ops.lcd.register(source=copy, target=scan)``), so every fitted face shares the
template's topology and UVs: the copy's shape key ``LCD_Target`` is the template on the scan.

Writes into ``--out``: ``<scan>_fit.obj`` (the template morphed onto the scan, with the
template's UVs), ``batch.blend`` (template, scans and fitted copies) and ``summary.json``
(landmark error, |mu|, seconds per scan). Exit status 1 if any scan failed (its error is in
the summary; the others are still written).
"""

import argparse
import json
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts"))
from enable_addon import ensure_addon  # noqa: E402


def _argv():
    return sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]


def import_obj(path, prefix):
    import bpy

    bpy.ops.object.select_all(action="DESELECT")
    bpy.ops.wm.obj_import(filepath=str(path))
    obj = bpy.context.selected_objects[0]
    obj.name = path.stem
    lm_path = path.with_name(path.stem + ".landmarks.json")
    if lm_path.exists():
        for name, vid in json.loads(lm_path.read_text()).items():
            if not isinstance(vid, int):
                raise SystemExit(f"batch_register: {lm_path}: landmark {name!r} must be a vertex "
                                 f"id here, got {vid!r}")
            group = obj.vertex_groups.get(prefix + name) or obj.vertex_groups.new(name=prefix + name)
            group.add([vid], 1.0, "REPLACE")
    return obj


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--template", help="template OBJ (landmarks in <name>.landmarks.json)")
    ap.add_argument("--template-object", help="or: name of the template object in the open .blend")
    ap.add_argument("--scans", nargs="+", required=True, help="scan OBJ files")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--method", default="TEICHMULLER", choices=["FIT", "TEICHMULLER", "HARMONIC"])
    ap.add_argument("--prefix", default="LM_", help="landmark vertex-group prefix")
    args = ap.parse_args(_argv() if argv is None else argv)
    if bool(args.template) == bool(args.template_object):
        ap.error("give exactly one of --template and --template-object")
    import bpy

    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        ensure_addon(tmp)
        if args.template:
            bpy.ops.wm.read_homefile(use_empty=True)
            template = import_obj(Path(args.template), args.prefix)
        else:
            template = bpy.data.objects.get(args.template_object)
            if template is None or template.type != "MESH":
                raise SystemExit(f"batch_register: no mesh object {args.template_object!r}")
        template.hide_render = True
        for scan_path in map(Path, args.scans):
            scan = import_obj(scan_path, args.prefix)
            fit = template.copy()
            fit.data = template.data.copy()
            fit.name = fit.data.name = f"{template.name}_on_{scan.name}"
            bpy.context.scene.collection.objects.link(fit)
            try:
                bpy.ops.lcd.register(source=fit.name, target=scan.name, method=args.method,
                                     landmark_prefix=args.prefix, output_uv=False)
            except RuntimeError as ex:                       # the operator's error report
                results[scan.name] = {"error": str(ex).strip()}
                bpy.data.objects.remove(fit)
                print(f"batch_register: {scan.name}: {str(ex).strip()}", flush=True)
                continue
            s = bpy.context.scene.lcd.summary
            results[scan.name] = {k: getattr(s, k) for k in (
                "landmark_error", "landmark_error_relative", "mu_max", "mu_mean",
                "folded_faces", "seconds")}
            fit.data.shape_keys.key_blocks["LCD_Target"].value = 1.0
            bpy.ops.object.select_all(action="DESELECT")
            fit.select_set(True)
            bpy.context.view_layer.objects.active = fit
            obj_path = out / f"{scan.name}_fit.obj"
            bpy.ops.wm.obj_export(filepath=str(obj_path), export_selected_objects=True,
                                  export_uv=True, export_normals=False, export_materials=False,
                                  apply_modifiers=True)
            results[scan.name]["obj"] = obj_path.name
            print(f"batch_register: {scan.name}: landmark error {s.landmark_error:.3g}, "
                  f"|mu| max {s.mu_max:.3f}, {s.seconds:.1f} s -> {obj_path.name}", flush=True)
        bpy.ops.wm.save_as_mainfile(filepath=str(out / "batch.blend"), check_existing=False)
    (out / "summary.json").write_text(json.dumps(results, indent=1) + "\n")
    return 1 if any("error" in r for r in results.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
