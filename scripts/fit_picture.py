"""The README's fit picture: ICT's neutral face wearing the Surrey face's UV grid, through the
Teichmueller map and through the fit, side by side, with the mouth and nose zoomed.

    python scripts/fit_picture.py [--source ict/ict_neutral_face.obj] [--target sfm/sfm_mean.obj]
        [--out out/fit_picture] [--width 1250] [--samples 8] [--no-denoise] [--docs docs/images]

Meshes are paths, or paths under ``../shared/data``; each has its ``<mesh>.landmarks.json``
beside it, and the target has UVs. The texture is ``scripts/demo.py``'s checkerboard in the
target's UVs with, when the target is a shared ICT or Surrey face, the target's own ibug
contours (``benchmarks/pairs.py``'s ``ibug_points``) drawn into it in red: its lip line,
nostril base, eyes, brows and nose bridge. Through a registration that follows the surfaces
those red lines land on the source's own lips, nostrils and eyes, which are drawn over the
source's panels in yellow when the source is such a face too.

In the ``bpy`` module with the add-on enabled from this checkout: the target and two copies
of the source are imported, ``bpy.ops.lcd.register`` maps one copy with
``method='TEICHMULLER'`` and the other with ``method='FIT'`` (whatever ``solver/fit.py`` is
now), each copy wears the texture through its ``LCD_Transfer`` UVs and the target through
its own; each is rendered alone (Cycles on the CPU, the demo's soft lights, OpenImageDenoise,
seen from a little below so that the nostrils show), and the two copies once more zoomed on
the mouth and nose. The panels are put together with labels in
``<out>/fit_vs_teichmuller.png`` (``--docs``: a JPEG copy, under 300 KB, for the README),
and the scores of both maps at the ibug points the two faces share, when they do, in
``<out>/fit_picture.json``.
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
sys.path.insert(0, str(REPO / "benchmarks"))
sys.path.insert(0, str(REPO / "scripts"))
sys.path.insert(0, str(REPO))

import demo  # noqa: E402  (scripts/demo.py: the checkerboard, save_png)
import demo_blender  # noqa: E402  (import_face, textured_material, soft_lights, cycles_settings, docs_copy)
import pairs  # noqa: E402  (benchmarks/pairs.py: the shared faces' ibug points)
from enable_addon import enable_addon  # noqa: E402
from solver.io.read_mesh import read_mesh  # noqa: E402
from solver.io.write_outputs import write_outputs  # noqa: E402

PICTURE = "fit_vs_teichmuller"
METHODS = (("TEICHMULLER", "Teichmueller map"), ("FIT", "fit (the default)"))
#: ibug 68-point contours (1-based), drawn as polylines; closed ones end where they start.
IBUG_CONTOURS = (list(range(18, 23)), list(range(23, 28)), list(range(28, 32)), list(range(32, 37)),
                 list(range(37, 43)) + [37], list(range(43, 49)) + [43], list(range(49, 61)) + [49],
                 list(range(61, 69)) + [61])
SKETCH_RGB = (0.86, 0.05, 0.08)
OUTLINE_RGB = (1.0, 0.84, 0.0)
#: The camera looks up at the faces by this angle (radians), so the nostrils show.
PITCH = 0.26
MAX_BYTES = demo.MAX_PICTURE_BYTES
#: JPEG qualities tried for the README's copy, best first, until it fits in MAX_BYTES.
JPEG_QUALITIES = (90, 86, 82, 78, 74, 70)


def resolve(path):
    """A mesh path as given, or under the shared data folder."""
    p = Path(path)
    return p if p.exists() or p.is_absolute() else DATA / p


def read_face(path):
    """(mesh, landmarks) of a face file with its ``.landmarks.json`` beside it."""
    lm = path.with_suffix(".landmarks.json")
    if not path.exists() or not lm.exists():
        raise SystemExit(f"fit_picture: {path if not path.exists() else lm} not found")
    return read_mesh(path), json.loads(lm.read_text())


def shared_name(path):
    """The path of a mesh under the shared data folder, or None."""
    try:
        return str(path.resolve().relative_to(DATA.resolve()))
    except ValueError:
        return None


def ibug_vertices(path):
    """{ibug number: vertex id} of a shared ICT, Surrey or MediaPipe face, else {}."""
    rel = shared_name(path)
    return pairs.ibug_points(rel) if rel else {}


def vertex_uv(mesh):
    """(n,2) one UV per vertex (the first corner's) from the mesh's per-corner UVs."""
    uv = np.zeros((len(mesh.V), 2))
    uv[mesh.F.ravel()] = mesh.uv.reshape(-1, 2)
    return uv


def grid_texture(mesh, ibug, size=2048, squares=24):
    """The target's texture: the demo's checkerboard in its UVs with its ibug contours in red.

    Returns (size,size,3) uint8, row 0 at v = 1.
    """
    from PIL import Image, ImageDraw

    uv = vertex_uv(mesh)
    tex = demo.make_texture([], size=size, squares=squares)   # no landmark dots: they would hide the mouth corners
    img = Image.fromarray((255 * tex).round().astype(np.uint8))
    draw = ImageDraw.Draw(img)
    width = max(2, size // 340)
    for line in contours(ibug, np.c_[uv[:, 0], 1.0 - uv[:, 1]] * size):
        draw.line([tuple(p) for p in line.tolist()], fill=tuple(int(255 * c) for c in SKETCH_RGB),
                  width=width, joint="curve")
    return np.asarray(img)


def ibug_scores(src_path, tgt_path, L_s, V_t, L_t, positions):
    """Mean distance (target outer-eye units) from the source's ibug points' images to the
    target's, at the ibug points both faces have that are not landmarks (as
    ``benchmarks/pairs.py`` scores its pairs); None if there are none."""
    rel_s, rel_t = shared_name(src_path), shared_name(tgt_path)
    if not rel_s or not rel_t:
        return None
    s, t = pairs.ibug_partners(rel_s, rel_t, L_s)
    if not len(s):
        return None
    eye = np.linalg.norm(V_t[L_t["right_eye_outer"]] - V_t[L_t["left_eye_outer"]])
    d = np.linalg.norm(positions[s] - V_t[t], axis=1) / eye
    return {"points": len(d), "mean": float(d.mean())}


# --- Blender ---------------------------------------------------------------------------

def world_vertices(obj):
    """(n,3) float64 world positions of a mesh object's vertices."""
    M = np.array(obj.matrix_world)
    co = np.empty(3 * len(obj.data.vertices))
    obj.data.vertices.foreach_get("co", co)
    return co.reshape(-1, 3) @ M[:3, :3].T + M[:3, 3]


def view_axes(pitch=PITCH):
    """(right, up, forward) of a camera looking along +Y, tilted up by ``pitch``."""
    c, s = np.cos(pitch), np.sin(pitch)
    return np.array([1.0, 0, 0]), np.array([0, -s, c]), np.array([0, c, s])


def frame(points, margin=0.04, landmarks=None):
    """The box (x0, x1, y0, y1) of ``points`` (k,3) in the camera's right/up coordinates;
    with ``landmarks``, only down to a little below the chin (a neck is left out)."""
    right, up, _ = view_axes()
    x, y = points @ right, points @ up
    if landmarks is not None:
        eyes = y[[landmarks[n] for n in demo.LANDMARK_NAMES[:4]]].mean()
        mouth = y[[landmarks["mouth_right"], landmarks["mouth_left"]]].mean()
        keep = y >= mouth - 0.9 * (eyes - mouth)
        x, y = x[keep], y[keep]
    pad = margin * max(np.ptp(x), np.ptp(y))
    return x.min() - pad, x.max() + pad, y.min() - pad, y.max() + pad


def aim(cam, box, px_per_unit):
    """Point the orthographic camera at ``box`` (camera coordinates); returns (width, height) px."""
    import bpy

    right, up, forward = view_axes()
    x0, x1, y0, y1 = box
    w, h = x1 - x0, y1 - y0
    centre = 0.5 * (x0 + x1) * right + 0.5 * (y0 + y1) * up
    cam.location = tuple(centre - 100.0 * max(w, h) * forward)
    cam.rotation_euler = (np.pi / 2 + PITCH, 0.0, 0.0)
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = max(w, h)
    cam.data.clip_end = 400.0 * max(w, h)
    scene = bpy.context.scene
    scene.render.resolution_x = max(16, int(round(w * px_per_unit)))
    scene.render.resolution_y = max(16, int(round(h * px_per_unit)))
    return scene.render.resolution_x, scene.render.resolution_y


def place(obj, landmarks, scale):
    """Scale ``obj`` and move it so that its landmarks' centroid is at the origin."""
    import bpy

    obj.scale = (scale, scale, scale)
    bpy.context.view_layer.update()
    c = world_vertices(obj)[list(landmarks.values())].mean(axis=0)
    obj.location = tuple(np.array(obj.location) - c)
    bpy.context.view_layer.update()


def mouth_and_nose(P, L):
    """The points (k,3) whose box is the zoom: nose bridge to below the lower lip, beyond
    the mouth corners."""
    nose, mr, ml = P[L["nose_tip"]], P[L["mouth_right"]], P[L["mouth_left"]]
    eyes = P[[L["right_eye_inner"], L["left_eye_inner"]]].mean(axis=0)
    mouth = 0.5 * (mr + ml)
    wide = 0.55 * (ml - mr)
    return np.array([mr - wide, ml + wide, nose + 0.35 * (eyes - nose), mouth + 0.75 * (mouth - nose)])


def render_to(path):
    import bpy

    bpy.context.scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return path


def register_both(src_path, tgt_path, texture_png):
    """Import the target and a copy of the source per method, register each copy with its
    method (``lcd.register``) and dress all in the texture: the copies through their
    ``LCD_Transfer`` UVs, the target through its own. Returns (target, {method: copy},
    {method: seconds})."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    tgt = demo_blender.import_face(tgt_path, "Target")
    copies = {m: demo_blender.import_face(src_path, f"Source {m.lower()}") for m, _ in METHODS}
    seconds = {}
    for method, obj in copies.items():
        t0 = time.perf_counter()
        r = bpy.ops.lcd.register(source=obj.name, target=tgt.name, method=method, output_distortion=False)
        if r != {"FINISHED"}:
            raise SystemExit(f"fit_picture: lcd.register ({method}) returned {r}")
        seconds[method] = time.perf_counter() - t0
    image = bpy.data.images.load(str(texture_png))
    tgt_uv = tgt.data.uv_layers.active.name
    tgt.data.materials.append(demo_blender.textured_material("Target grid", image, tgt_uv))
    for obj in copies.values():
        obj.data.materials.append(demo_blender.textured_material("Grid " + obj.name, image, "LCD_Transfer"))
    return tgt, copies, seconds


def morphed(obj):
    """(n,3) where the add-on's shape key LCD_Target puts each source vertex (target units)."""
    kb = obj.data.shape_keys.key_blocks["LCD_Target"]
    co = np.empty(3 * len(kb.data), dtype=np.float32)
    kb.data.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def shoot(args, tgt, copies, L_s, L_t, out):
    """Each object alone, then the source copies zoomed on the mouth and nose.

    Returns [(PNG, box)] in the order target, copies, zoomed copies (box: what the render
    shows, in camera coordinates), and the camera coordinates (n_s,2) of the source's
    vertices.
    """
    import bpy

    src = next(iter(copies.values()))
    P_t = world_vertices(tgt)
    P_s = world_vertices(src)
    eye_t = np.linalg.norm(P_t[L_t["right_eye_outer"]] - P_t[L_t["left_eye_outer"]])
    eye_s = np.linalg.norm(P_s[L_s["right_eye_outer"]] - P_s[L_s["left_eye_outer"]])
    for obj in copies.values():
        place(obj, L_s, 1.0)
    place(tgt, L_t, eye_s / eye_t)            # shown at the source's size (the units differ)
    P_s = world_vertices(src)
    whole = frame(P_s, landmarks=L_s)
    zoom = frame(mouth_and_nose(P_s, L_s), margin=0.0)
    demo_blender.soft_lights(P_s.min(axis=0), P_s.max(axis=0))
    demo_blender.cycles_settings(args.width, args.width, args.samples, not args.no_denoise)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    bpy.context.scene.collection.objects.link(cam)
    bpy.context.scene.camera = cam
    full_px = 0.3 * args.width / (whole[1] - whole[0])
    zoom_px = 0.5 * args.width / (zoom[1] - zoom[0])
    shots = [(tgt, frame(world_vertices(tgt), landmarks=L_t), full_px, "")]
    shots += [(o, whole, full_px, "") for o in copies.values()]
    shots += [(o, zoom, zoom_px, "_zoom") for o in copies.values()]
    views = []
    for who, box, px, suffix in shots:
        for o in (tgt, *copies.values()):
            o.hide_render = o is not who
        aim(cam, box, px)
        views.append((render_to(out / (who.name.replace(" ", "_") + suffix + ".png")), box))
    right, up, _ = view_axes()
    return views, np.c_[P_s @ right, P_s @ up]


def contours(ibug, xy):
    """The ibug contours through the points ``xy`` (n,2) of their vertices: a list of (k,2).

    A contour is drawn through the points the face has when it has at least three in four
    of them (the Surrey face lacks the inner mouth corners); with fewer its line would not
    follow the feature (the MediaPipe face's six lip points).
    """
    lines = [[ibug[k] for k in c if k in ibug] for c in IBUG_CONTOURS]
    return [xy[ids] for ids, c in zip(lines, IBUG_CONTOURS) if len(ids) > 1 and len(ids) >= 0.75 * len(c)]


# --- the picture -----------------------------------------------------------------------

def display_name(path):
    return {"ict_neutral_face": "ICT neutral face", "sfm_mean": "Surrey face (mean)",
            "canonical_face_model": "MediaPipe face"}.get(path.stem, path.stem.replace("_", " "))


def to_pixels(xy, box, shape):
    """Camera coordinates (k,2) -> pixel coordinates (k,2) of a render of ``box``, ``shape`` (h, w)."""
    x0, x1, y0, y1 = box
    h, w = shape[:2]
    xy = np.asarray(xy, dtype=np.float64)
    return np.c_[(xy[:, 0] - x0) * w / (x1 - x0), (y1 - xy[:, 1]) * h / (y1 - y0)]


def compose(path, views, labels, scores, sketch, outline, width):
    """The panels with their labels in one PNG ``width`` pixels wide; returns its size in bytes.

    ``views``: (target, teichmuller, fit, teichmuller zoom, fit zoom), each (PNG, box);
    ``outline``: the source's own ibug contours in camera coordinates (list of (k,2)),
    drawn over the source panels.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    from PIL import Image

    fig, ax = plt.subplot_mosaic("ttaabb;xxxyyy", figsize=(15, 12.4), layout="constrained",
                                 gridspec_kw={"height_ratios": [1.25, 1]})
    fig.get_layout_engine().set(w_pad=0.02, h_pad=0.04)
    zoom_box = views[3][1]
    titles = [f"target: {labels['target']}\nwith its UV grid"]
    titles += [f"{labels['source']} wearing it:\n{label}" for _, label in METHODS]
    titles += [f"mouth and nose, {label}" + ("" if scores.get(m) is None else
               f"\n{scores[m]['points']} ibug points: mean error {scores[m]['mean']:.3f} of the outer-eye distance")
               for m, label in METHODS]
    for key, (png, box), title in zip("tabxy", views, titles):
        img = np.asarray(Image.open(png).convert("RGB"))
        ax[key].imshow(img, interpolation="lanczos")
        ax[key].set_title(title, fontsize=15)
        ax[key].axis("off")
        if key == "t":
            continue
        for line in outline:
            ax[key].plot(*to_pixels(line, box, img.shape).T, color=OUTLINE_RGB, lw=1.6 if key in "xy" else 0.9)
        ax[key].set_xlim(0, img.shape[1])
        ax[key].set_ylim(img.shape[0], 0)
        if key in "ab":
            (x0, y0), (x1, y1) = to_pixels([zoom_box[::2], zoom_box[1::2]], box, img.shape)
            ax[key].add_patch(Rectangle((x0, y1), x1 - x0, y0 - y1, fill=False, ec="white", lw=1.5, ls="--"))
    legend = []
    if sketch:
        legend.append("red: the target's lips, nostril base, eyes, brows and nose bridge (its ibug contours), "
                      "drawn into its texture")
    if outline:
        legend.append("yellow: the same contours of the source itself, where the red should land")
    if legend:
        fig.supxlabel("\n".join(legend), fontsize=13)
    size = demo.save_png(fig, path, dpi=width / 15)
    plt.close(fig)
    return size


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--source", default="ict/ict_neutral_face.obj")
    ap.add_argument("--target", default="sfm/sfm_mean.obj", help="a face with UVs")
    ap.add_argument("--out", default="out/fit_picture")
    ap.add_argument("--width", type=int, default=1250, help="width of the picture in pixels")
    ap.add_argument("--samples", type=int, default=8, help="Cycles samples per pixel (then denoised)")
    ap.add_argument("--texture", type=int, default=2048, help="texture size in pixels")
    ap.add_argument("--no-denoise", action="store_true")
    ap.add_argument("--docs", default=None, help=f"also write {PICTURE}.jpg here (the README's copy)")
    args = ap.parse_args(argv)
    src_path, tgt_path = resolve(args.source), resolve(args.target)
    (_, L_s), (mt, L_t) = read_face(src_path), read_face(tgt_path)
    if mt.uv is None:
        raise SystemExit(f"fit_picture: the target {tgt_path} has no UVs to carry across")
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    ibug = ibug_vertices(tgt_path)
    texture_png = out / "grid_texture.png"
    from PIL import Image

    Image.fromarray(grid_texture(mt, ibug, size=args.texture)).save(texture_png)
    import bpy  # noqa: F401  (first: addon_utils comes with it)

    with tempfile.TemporaryDirectory() as tmp:
        enable_addon(tmp, "lcd_fit_picture")
        tgt, copies, seconds = register_both(src_path, tgt_path, texture_png)
        # the shape keys hold the morph in the source's mesh coordinates: the files' axes, as mt.V
        scores = {m: ibug_scores(src_path, tgt_path, L_s, mt.V, L_t, morphed(o)) for m, o in copies.items()}
        t1, c1 = time.perf_counter(), time.process_time()
        views, xy_s = shoot(args, tgt, copies, L_s, L_t, out)
        t_render, c_render = time.perf_counter() - t1, time.process_time() - c1
        labels = {"target": display_name(tgt_path), "source": display_name(src_path)}
    png = out / f"{PICTURE}.png"
    size = compose(png, views, labels, scores, bool(ibug), contours(ibug_vertices(src_path), xy_s), args.width)
    report = {"source": str(args.source), "target": str(args.target), "register_seconds": seconds,
              "render_seconds": t_render, "render_cpu_seconds": c_render, "ibug_scores": scores, "png_bytes": size}
    if args.docs:
        jpg = Path(args.docs) / f"{PICTURE}.jpg"
        for quality in JPEG_QUALITIES:          # the best that fits (a checkerboard is busy)
            demo_blender.docs_copy(png, jpg, quality=quality)
            if jpg.stat().st_size <= MAX_BYTES:
                break
        report["jpg_bytes"], report["jpg_quality"] = jpg.stat().st_size, quality
        if report["jpg_bytes"] > MAX_BYTES:
            print(f"fit_picture: warning: {jpg} is {report['jpg_bytes']} bytes, over {MAX_BYTES}")
    write_outputs({out / "fit_picture.json": (json.dumps(report, indent=1) + "\n").encode()})
    print(f"fit_picture: {png} ({size} bytes; register {', '.join(f'{m.lower()} {s:.1f} s' for m, s in seconds.items())}"
          f", render {t_render:.1f} s (CPU {c_render:.1f} s), total {time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
