"""The demo in Blender: a .blend with every output of the operator and a Cycles render.

    python scripts/demo_blender.py --demo out/demo [--samples 16] [--width 1100]
        [--no-denoise] [--docs docs/images]

Reads what ``scripts/demo.py`` wrote into ``--demo`` (``source_face.obj``,
``target_face.obj`` with its UVs, their ``*.landmarks.json`` and ``target_texture.png``),
and, in the ``bpy`` module with the add-on enabled from this checkout:

1. imports both faces, turns the landmark files into ``LM_`` vertex groups;
2. runs ``bpy.ops.lcd.register`` (UV map ``LCD_Transfer``, shape key ``LCD_Target``,
   ``lcd_mu_abs`` / ``lcd_mu`` / ``lcd_mu_color``) and ``bpy.ops.lcd.disk_map``;
3. gives the source a material that reads the target's texture through ``LCD_Transfer``,
   the target the same texture through its own UVs, and a clay copy of the source (same
   mesh) its own shape; lays out source, target and result side by side, labelled, under
   three soft area lights and a sky-to-floor world;
4. saves ``demo.blend`` (texture packed in) and renders ``demo_render.png`` with Cycles on
   the CPU, denoised with OpenImageDenoise when the build has it (16 samples, 1100 x 495:
   22 s on the project's 2-core machine while other work ran, 14 s of CPU; see
   benchmarks/bench_demo_render.py); with ``--docs``, also a JPEG copy for the README.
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
sys.path.insert(0, str(REPO))
from enable_addon import enable_addon  # noqa: E402
from solver.io.write_outputs import write_outputs  # noqa: E402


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


def _material(name):
    import bpy

    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):        # node materials are the only kind from 5.0 on
        mat.use_nodes = True
    return mat, mat.node_tree.nodes.get("Principled BSDF")


def textured_material(name, image, uv_map):
    mat, bsdf = _material(name)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    uv = nodes.new("ShaderNodeUVMap")
    uv.uv_map = uv_map
    links.new(uv.outputs["UV"], tex.inputs["Vector"])
    links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.6
    return mat


def clay_material(name, rgb=(0.24, 0.225, 0.21), roughness=0.6):
    mat, bsdf = _material(name)
    bsdf.inputs["Base Color"].default_value = (*rgb, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    return mat


def plain_copy(src, name):
    """A second object showing the source mesh (shared data) with its own clay material
    (a mid grey: base colours are linear)."""
    import bpy

    obj = src.copy()
    obj.name = name
    bpy.context.scene.collection.objects.link(obj)
    obj.material_slots[0].link = "OBJECT"
    obj.material_slots[0].material = clay_material("Clay")
    return obj


def _bbox(obj):
    import numpy as np
    from mathutils import Vector

    P = np.array([obj.matrix_world @ Vector(c) for c in obj.bound_box])
    return P.min(0), P.max(0)


def label(text, x, z, y, size):
    """A text object standing in the picture plane (facing the camera on -Y), centred at x."""
    import bpy

    curve = bpy.data.curves.new("Label " + text, "FONT")
    curve.body = text
    curve.size = size
    curve.align_x = "CENTER"
    curve.align_y = "TOP"
    obj = bpy.data.objects.new("Label " + text, curve)
    obj.location = (x, y, z)
    obj.rotation_euler = (1.5707963, 0, 0)
    mat, bsdf = _material("Label")
    bsdf.inputs["Base Color"].default_value = (0.0, 0.0, 0.0, 1)
    bsdf.inputs["Emission Color"].default_value = (0.85, 0.85, 0.85, 1)
    bsdf.inputs["Emission Strength"].default_value = 1.0
    curve.materials.append(mat)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def lay_out(objects, labels):
    """Place the objects side by side along x with a gap, each with its label below.

    ``labels``: (title, subtitle) per object. Returns the bounding box (lo, hi) of the
    faces and labels.
    """
    import bpy
    import numpy as np

    x = None
    boxes = []
    for obj in objects:
        lo, hi = _bbox(obj)
        if x is None:
            gap = 0.15 * (hi[0] - lo[0])
            x = lo[0]
        obj.location.x += x - lo[0]
        bpy.context.view_layer.update()
        boxes.append(_bbox(obj))
        x = boxes[-1][1][0] + gap
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    size = 0.09 * (hi[2] - lo[2])
    for (l, h), (title, subtitle) in zip(boxes, labels):
        cx = 0.5 * (l[0] + h[0])
        label(title, cx, lo[2] - 0.35 * size, lo[1], size)
        label(subtitle, cx, lo[2] - 1.5 * size, lo[1], 0.6 * size)
    lo = lo.copy()
    lo[2] -= 2.5 * size
    return lo, hi


def camera(lo, hi, width, height):
    import bpy

    scene = bpy.context.scene
    centre = 0.5 * (lo + hi)
    extent = hi - lo
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = 1.05 * max(extent[0], 1.06 * extent[2] * width / height)
    cam = bpy.data.objects.new("Camera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = (centre[0], lo[1] - 3 * extent[0], centre[2])
    cam.rotation_euler = (1.5707963, 0, 0)
    scene.camera = cam
    return cam


def soft_lights(lo, hi):
    """Three large area lights (key, fill, rim) and a sky-to-floor gradient world.

    Large emitters give soft shadows (no hard shadow under the nose); the world, brighter
    above than below, fills what the lights miss. The camera sees a plain dark grey.
    """
    import bpy
    from mathutils import Vector

    scene = bpy.context.scene
    centre = Vector(0.5 * (lo + hi))
    span = float(max(hi - lo))
    # (name, direction from the faces towards the light, power in W per span^2, size)
    for name, d, power, size in (("Key", (-0.9, -1.0, 0.75), 34.0, 0.8),
                                 ("Fill", (1.0, -0.9, -0.35), 7.0, 0.8),
                                 ("Rim", (0.4, 1.0, 0.8), 16.0, 0.4)):
        light = bpy.data.objects.new(name, bpy.data.lights.new(name, "AREA"))
        light.data.shape = "DISK"
        light.data.size = size * span
        light.data.energy = power * span * span
        direction = Vector(d).normalized()
        light.location = centre + 1.5 * span * direction
        light.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
        light.visible_camera = False          # a light, not a thing in the picture
        scene.collection.objects.link(light)

    world = bpy.data.worlds.new("World")
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    nodes, links = world.node_tree.nodes, world.node_tree.links
    bg = nodes["Background"]
    coords = nodes.new("ShaderNodeTexCoord")
    xyz = nodes.new("ShaderNodeSeparateXYZ")
    ramp = nodes.new("ShaderNodeValToRGB")           # direction's z in [-1, 1] -> colour
    ramp.color_ramp.elements[0].position = 0.3
    ramp.color_ramp.elements[0].color = (0.06, 0.055, 0.05, 1)
    ramp.color_ramp.elements[1].position = 0.85
    ramp.color_ramp.elements[1].color = (0.16, 0.17, 0.19, 1)
    to01 = nodes.new("ShaderNodeMapRange")
    to01.inputs["From Min"].default_value = -1.0
    links.new(coords.outputs["Generated"], xyz.inputs["Vector"])
    links.new(xyz.outputs["Z"], to01.inputs["Value"])
    links.new(to01.outputs["Result"], ramp.inputs["Fac"])
    seen = nodes.new("ShaderNodeBackground")          # what the camera sees behind the faces
    seen.inputs["Color"].default_value = (0.035, 0.035, 0.04, 1)
    path = nodes.new("ShaderNodeLightPath")
    mix = nodes.new("ShaderNodeMixShader")
    links.new(ramp.outputs["Color"], bg.inputs["Color"])
    links.new(path.outputs["Is Camera Ray"], mix.inputs["Fac"])
    links.new(bg.outputs["Background"], mix.inputs[1])
    links.new(seen.outputs["Background"], mix.inputs[2])
    links.new(mix.outputs["Shader"], nodes["World Output"].inputs["Surface"])
    scene.world = world


def _use_openimagedenoise(c):
    """Turn on OpenImageDenoise on the CPU: (True, '') or (False, why not)."""
    try:
        import _cycles
    except ImportError as e:
        return False, f"Cycles' module is not importable ({e})"
    if not getattr(_cycles, "with_openimagedenoise", False):
        return False, "this Cycles build has no OpenImageDenoise"
    try:
        c.denoiser = "OPENIMAGEDENOISE"
        c.denoising_use_gpu = False
        # The fast prefilter and balanced quality: measured on this scene, as clean as
        # accurate/high for about a quarter of the denoising time.
        c.denoising_prefilter = "FAST"
        c.denoising_quality = "BALANCED"
    except (TypeError, AttributeError) as e:
        return False, f"OpenImageDenoise could not be set ({e})"
    c.use_denoising = True
    return True, ""


def cycles_settings(width, height, samples, denoise=True):
    """Cycles on the CPU with OpenImageDenoise when this build has it; returns whether it does."""
    import bpy

    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.use_adaptive_sampling = True
    c.max_bounces = 3
    c.diffuse_bounces = c.glossy_bounces = 2
    # Three lights need no light tree, and a smooth dim world no importance map: measured on
    # this scene, 27 -> 15 s of CPU for the same picture.
    c.use_light_tree = False
    scene.world.cycles.sampling_method = "NONE"
    c.use_denoising = False
    denoised = False
    if denoise:
        denoised, why = _use_openimagedenoise(c)
        if not denoised:
            print(f"demo_blender: {why}; rendering without denoising (expect grain)")
    scene.render.resolution_x = width
    scene.render.resolution_y = height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.compression = 100
    return denoised


def stage(src, tgt, plain, width, samples, denoise=True):
    """Source (clay), target and result side by side, labelled; camera, lights, Cycles."""
    height = int(round(width * 0.45))
    lo, hi = lay_out([plain, tgt, src], [("source", "its own shape"),
                                         ("target", "its shape and texture"),
                                         ("result", "the source wearing the target's texture")])
    camera(lo, hi, width, height)
    soft_lights(lo, hi)
    return cycles_settings(width, height, samples, denoise)


def docs_copy(png, jpg, quality=90):
    """The render as a JPEG (a fifth of the PNG's size, no visible loss at this quality)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.open(png).convert("RGB").save(buf, format="JPEG", quality=quality, optimize=True,
                                        subsampling=0)
    jpg.parent.mkdir(parents=True, exist_ok=True)
    write_outputs({jpg: buf.getvalue()})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--demo", default="out/demo", help="folder scripts/demo.py wrote")
    ap.add_argument("--samples", type=int, default=16,
                    help="Cycles samples per pixel (adaptive, then denoised)")
    ap.add_argument("--width", type=int, default=1100, help="render width in pixels (20:9)")
    ap.add_argument("--no-denoise", action="store_true", help="render without OpenImageDenoise")
    ap.add_argument("--docs", default=None,
                    help="also write the render here as demo_render.jpg, small enough to embed "
                         "(make demo: docs/images)")
    ap.add_argument("--method", default="TEICHMULLER", choices=["FIT", "TEICHMULLER", "HARMONIC"])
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
        # The add-on leaves its new shape key LCD_Target at 0 (the source's own shape), which
        # the picture shows.
        assert src.data.shape_keys.key_blocks["LCD_Target"].value == 0.0
        plain = plain_copy(src, "Source (plain)")
        denoised = stage(src, tgt, plain, args.width, args.samples, not args.no_denoise)

        blend = demo / "demo.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(blend), check_existing=False, compress=True)
        scene = bpy.context.scene
        scene.render.filepath = str(demo / "demo_render.png")
        t1, c1 = time.perf_counter(), time.process_time()
        bpy.ops.render.render(write_still=True)
        t_render, c_render = time.perf_counter() - t1, time.process_time() - c1
        if args.docs:
            docs_copy(demo / "demo_render.png", Path(args.docs) / "demo_render.jpg")
        summary = s.summary
        print(f"demo_blender: {blend.name} and demo_render.png in {demo} "
              f"(register {summary.seconds:.1f} s, |mu| max {summary.mu_max:.3f}, "
              f"landmark error {summary.landmark_error:.2g}; render {t_render:.1f} s (CPU {c_render:.1f} s) at "
              f"{args.width} px, {args.samples} samples{', denoised' if denoised else ''}; "
              f"total {time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
