"""The README's transfer pictures, rendered through the add-on in Blender (the bpy module).

    python scripts/transfer_pictures.py [--out out/transfer] [--samples 16] [--width 1200]
                                        [--docs docs/images]

1. Bake: the ICT face (``ict/ict_neutral_face.obj``, with its own UV layout) is registered
   onto the Lee Perry-Smith scan (``scans/lps_face_R2.5.obj``, its photo ``Map-COL.jpg``)
   by ``lcd.register``, and ``lcd.bake_texture`` bakes the photo into the ICT face's own
   UVs. ``bake.png``: the scan with its photo, the ICT face before (no texture), the ICT
   face after (the baked image through its own UV map); ``bake_texture.png``: the baked
   image itself.
2. Shape keys: the Surrey face (``sfm/sfm_mean.obj``, mm, shown at 1/10 to match ICT's cm)
   is registered onto an ICT identity (``ict/ict_random00_seed2024.obj``) that carries its
   smile as a shape key, and ``lcd.transfer_shape_keys`` carries the smile across.
   ``smile.png``: the ICT identity smiling, the Surrey face, the Surrey face smiling.

``--docs`` also writes the pictures as JPEG into that folder (the README's copies).
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
sys.path.insert(0, str(REPO / "scripts"))
from enable_addon import enable_addon  # noqa: E402

#: The scan's seven landmarks, picked by hand (the same as tests/transfer_cases.py).
LPS_LANDMARKS = {"right_eye_outer": 330, "right_eye_inner": 3768, "left_eye_inner": 3023,
                 "left_eye_outer": 725, "nose_tip": 1071, "mouth_right": 651, "mouth_left": 382}


def import_mesh(rel, name, landmarks=None):
    import bpy

    # Default OBJ axes (Y up): a face looking along the file's +z looks at a camera on -Y.
    bpy.ops.wm.obj_import(filepath=str(DATA / rel))
    obj = bpy.context.selected_objects[0]
    obj.name = obj.data.name = name
    if landmarks is None:
        landmarks = json.loads((DATA / rel).with_suffix(".landmarks.json").read_text())
    for k, v in landmarks.items():
        obj.vertex_groups.new(name="LM_" + k).add([int(v)], 1.0, "REPLACE")
    for p in obj.data.polygons:
        p.use_smooth = True
    return obj


def material(name, image=None, uv_map="", colour=(0.7, 0.62, 0.58, 1.0)):
    import bpy

    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes.get("Principled BSDF")
    bsdf.inputs["Roughness"].default_value = 0.6
    if image is None:
        bsdf.inputs["Base Color"].default_value = colour
        return mat
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    if uv_map:
        uv = nodes.new("ShaderNodeUVMap")
        uv.uv_map = uv_map
        links.new(uv.outputs["UV"], tex.inputs["Vector"])
    links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def wear(obj, mat):
    """Show ``mat`` on ``obj`` through an object-linked slot (the mesh data stays as it is)."""
    if not obj.material_slots:
        obj.data.materials.append(None)
    for slot in obj.material_slots:
        slot.link = "OBJECT"
        slot.material = mat


def side_by_side(objects, height):
    """Scale every object to ``height`` (world z), set them in a row along x."""
    import bpy
    import numpy as np
    from mathutils import Vector

    def box(obj):
        P = np.array([obj.matrix_world @ Vector(c) for c in obj.bound_box])
        return P.min(0), P.max(0)

    x = 0.0
    for obj in objects:
        lo, hi = box(obj)
        obj.scale = [s * height / (hi[2] - lo[2]) for s in obj.scale]
        bpy.context.view_layer.update()
        lo, hi = box(obj)
        obj.location.x += x - lo[0]
        obj.location.z -= lo[2]
        bpy.context.view_layer.update()
        x = box(obj)[1][0] + 0.12 * height
    return x - 0.12 * height


def stage(width_world, height, width, samples):
    import bpy
    import numpy as np

    scene = bpy.context.scene
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.type = "ORTHO"
    aspect = 0.42
    cam_data.ortho_scale = 1.06 * max(width_world, height / aspect)
    cam = bpy.data.objects.new("Camera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = (width_world / 2, -10 * height, height / 2)
    cam.rotation_euler = (np.pi / 2, 0, 0)
    scene.camera = cam
    for name, energy, rot in (("Key", 3.5, (0.75, 0.55, -0.9)), ("Fill", 0.9, (1.3, -0.3, 0.9))):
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
    scene.render.resolution_y = int(width * aspect)
    scene.render.image_settings.file_format = "PNG"


def render(path):
    import bpy

    bpy.context.scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)


def bake_picture(out, args):
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    src = import_mesh("ict/ict_neutral_face.obj", "ICT")
    tgt = import_mesh("scans/lps_face_R2.5.obj", "Scan", LPS_LANDMARKS)
    photo = bpy.data.images.load(str(DATA / "scans" / "Map-COL.jpg"), check_existing=True)
    tgt.data.materials.clear()
    tgt.data.materials.append(material("Scan", photo, tgt.data.uv_layers.active.name))
    t0 = time.perf_counter()
    assert bpy.ops.lcd.register(source="ICT", target="Scan", output_distortion=False) == {"FINISHED"}
    assert bpy.ops.lcd.bake_texture(source="ICT", target="Scan", size=2048, save="PACK") == {"FINISHED"}
    print(f"transfer_pictures: registered and baked in {time.perf_counter() - t0:.1f} s", flush=True)
    baked = bpy.data.images["Map-COL_on_ICT"]
    baked.filepath_raw = str(out / "bake_texture.png")
    baked.file_format = "PNG"
    baked.save()
    before = src.copy()
    before.name = "ICT before"
    bpy.context.scene.collection.objects.link(before)
    wear(before, material("Clay"))
    # the shape key the registration wrote would morph the copies: show the basis
    for obj in (src, before):
        obj.active_shape_key_index = 0
        obj.show_only_shape_key = True
    w = side_by_side([tgt, before, src], 30.0)
    stage(w, 30.0, args.width, args.samples)
    render(out / "bake.png")


def smile_picture(out, args):
    import bpy
    import numpy as np

    bpy.ops.wm.read_homefile(use_empty=True)
    ict = import_mesh("ict/ict_random00_seed2024.obj", "ICT")
    bpy.ops.wm.obj_import(filepath=str(DATA / "ict" / "ict_random00_seed2024_smile.obj"))
    tmp = bpy.context.selected_objects[0]
    smile = np.array([v.co[:] for v in tmp.data.vertices])
    bpy.data.objects.remove(tmp)
    ict.shape_key_add(name="Basis")
    ict.shape_key_add(name="smile").data.foreach_set("co", smile.astype(np.float32).ravel())
    sfm = import_mesh("sfm/sfm_mean.obj", "SFM")
    sfm.scale = (0.1, 0.1, 0.1)                      # mm -> cm, so the offsets keep their size
    bpy.context.view_layer.update()
    t0 = time.perf_counter()
    assert bpy.ops.lcd.transfer_shape_keys(source="SFM", target="ICT") == {"FINISHED"}
    print(f"transfer_pictures: registered and carried the smile in {time.perf_counter() - t0:.1f} s",
          flush=True)
    neutral = sfm.copy()
    neutral.name = "SFM neutral"
    bpy.context.scene.collection.objects.link(neutral)
    ict.data.shape_keys.key_blocks["smile"].value = 1.0
    sfm.data.shape_keys.key_blocks["smile"].value = 1.0
    neutral.show_only_shape_key = True
    neutral.active_shape_key_index = 0
    clay = material("Clay")
    for obj in (ict, sfm, neutral):
        wear(obj, clay)
    w = side_by_side([ict, neutral, sfm], 30.0)
    stage(w, 30.0, args.width, args.samples)
    render(out / "smile.png")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="out/transfer")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--width", type=int, default=1200)
    ap.add_argument("--docs", help="also write JPEG copies here (the README's pictures)")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        raise SystemExit(f"transfer_pictures: the shared data folder {DATA} is missing")
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    import bpy  # noqa: F401  (first: addon_utils comes with it)

    with tempfile.TemporaryDirectory() as tmp:
        enable_addon(tmp, "lcd_pictures")
        bake_picture(out, args)
        smile_picture(out, args)
    if args.docs:
        from PIL import Image

        docs = Path(args.docs)
        docs.mkdir(parents=True, exist_ok=True)
        for name, width in (("bake", None), ("bake_texture", 512), ("smile", None)):
            im = Image.open(out / f"{name}.png").convert("RGB")
            if width:
                im = im.resize((width, width * im.height // im.width), Image.LANCZOS)
            im.save(docs / f"transfer_{name}.jpg", quality=85)
    print(f"transfer_pictures: wrote {out}", flush=True)


if __name__ == "__main__":
    main()
