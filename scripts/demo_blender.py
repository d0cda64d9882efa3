"""The demo in Blender: a .blend with every output of the operator and a Cycles render.

    python scripts/demo_blender.py --demo out/demo [--samples 16] [--width 960]

Reads what ``scripts/demo.py`` wrote into ``--demo`` (``source_face.obj``,
``target_face.obj`` with its UVs, their ``*.landmarks.json`` and ``target_texture.png``),
and, in the ``bpy`` module with the add-on enabled from this checkout:

1. imports both faces, turns the landmark files into ``LM_`` vertex groups;
2. runs ``bpy.ops.lcd.register`` (UV map ``LCD_Transfer``, shape key ``LCD_Target``,
   ``lcd_mu_abs`` / ``lcd_mu`` / ``lcd_mu_color``) and ``bpy.ops.lcd.disk_map``;
3. gives the source a material that reads the target's texture through ``LCD_Transfer``
   and the target the same texture through its own UVs, places them side by side with a
   camera and lights;
4. saves ``demo.blend`` (texture packed in) and renders ``demo_render.png`` with Cycles on
   the CPU: left the source wearing the target's texture, right the target itself.
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "bl_ext.lcd_demo.lcd"
sys.path.insert(0, str(REPO / "scripts"))
from enable_addon import enable_addon  # noqa: E402


def import_face(path, name):
    import bpy

    # Default OBJ axes (Y up): a face looking along the file's +z looks at a camera on -Y.
    bpy.ops.wm.obj_import(filepath=str(path))
    obj = bpy.context.selected_objects[0]
    obj.name = obj.data.name = name
    lm = json.loads(path.with_suffix(".landmarks.json").read_text())
    for k, v in lm.items():
        obj.vertex_groups.new(name="LM_" + k).add([int(v)], 1.0, "REPLACE")
    bpy.ops.object.shade_smooth()
    return obj


def textured_material(name, image, uv_map):
    import bpy

    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):        # node materials are the only kind from 5.0 on
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes.get("Principled BSDF")
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    uv = nodes.new("ShaderNodeUVMap")
    uv.uv_map = uv_map
    links.new(uv.outputs["UV"], tex.inputs["Vector"])
    links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.6
    return mat


def stage(src, tgt, width, samples):
    """Side by side placement, camera, lights and Cycles CPU settings."""
    import bpy
    import numpy as np
    from mathutils import Vector

    def bbox(obj):
        P = np.array([obj.matrix_world @ Vector(c) for c in obj.bound_box])
        return P.min(0), P.max(0)

    lo, hi = bbox(src)
    size = hi - lo
    gap = 0.15 * size[0]
    tgt.location.x += (hi[0] - bbox(tgt)[0][0]) + gap
    bpy.context.view_layer.update()
    lo2, hi2 = bbox(tgt)
    lo, hi = np.minimum(lo, lo2), np.maximum(hi, hi2)
    centre = 0.5 * (lo + hi)
    extent = hi - lo

    scene = bpy.context.scene
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = 1.1 * max(extent[0], extent[2] * 16 / 9)
    cam = bpy.data.objects.new("Camera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = (centre[0], lo[1] - 3 * extent[0], centre[2])
    cam.rotation_euler = (np.pi / 2, 0, 0)
    scene.camera = cam

    # A grazing key light from the upper left shows the relief; a soft fill from the right.
    for name, energy, rot in (("Key", 3.5, (0.75, 0.55, -0.9)), ("Fill", 0.8, (1.3, -0.3, 0.9))):
        light = bpy.data.objects.new(name, bpy.data.lights.new(name, "SUN"))
        light.data.energy = energy
        light.rotation_euler = rot
        scene.collection.objects.link(light)
    world = bpy.data.worlds.new("World")
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.05, 0.05, 0.06, 1)
    scene.world = world

    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.render.resolution_x = width
    scene.render.resolution_y = width * 9 // 16
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--demo", default="out/demo", help="folder scripts/demo.py wrote")
    ap.add_argument("--samples", type=int, default=16, help="Cycles samples per pixel")
    ap.add_argument("--width", type=int, default=960, help="render width in pixels (16:9)")
    ap.add_argument("--method", default="TEICHMULLER", choices=["TEICHMULLER", "HARMONIC"])
    args = ap.parse_args(argv)
    demo = Path(args.demo).resolve()
    need = ["source_face.obj", "target_face.obj", "source_face.landmarks.json",
            "target_face.landmarks.json", "target_texture.png"]
    missing = [n for n in need if not (demo / n).exists()]
    if missing:
        raise SystemExit(f"demo_blender: {demo} lacks {', '.join(missing)}; run "
                         f"scripts/demo.py --out {args.demo} first")
    import bpy

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        enable_addon(tmp, "lcd_demo")
        bpy.ops.wm.read_homefile(use_empty=True)
        src = import_face(demo / "source_face.obj", "Source")
        tgt = import_face(demo / "target_face.obj", "Target")
        r = bpy.ops.lcd.register(source=src.name, target=tgt.name, method=args.method)
        if r != {"FINISHED"}:
            raise SystemExit(f"demo_blender: lcd.register returned {r}")
        bpy.ops.object.select_all(action="DESELECT")
        bpy.context.view_layer.objects.active = src
        bpy.ops.lcd.disk_map()

        image = bpy.data.images.load(str(demo / "target_texture.png"))
        image.pack()
        src.data.materials.append(textured_material("Source wears target", image, "LCD_Transfer"))
        tgt.data.materials.append(textured_material("Target", image,
                                                    tgt.data.uv_layers.active.name))
        s = bpy.context.scene.lcd
        s.source, s.target = src, tgt
        stage(src, tgt, args.width, args.samples)

        blend = demo / "demo.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(blend), check_existing=False, compress=True)
        scene = bpy.context.scene
        scene.render.filepath = str(demo / "demo_render.png")
        t1 = time.perf_counter()
        bpy.ops.render.render(write_still=True)
        summary = s.summary
        print(f"demo_blender: {blend.name} and demo_render.png in {demo} "
              f"(register {summary.seconds:.1f} s, |mu| max {summary.mu_max:.3f}, "
              f"landmark error {summary.landmark_error:.2g}; render {time.perf_counter() - t1:.1f} s, "
              f"total {time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
