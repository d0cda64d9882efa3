"""End to end: build the extension zips, install the Linux one into a bpy that has only
Blender's own Python packages, and register two shared ICT faces through the operator.

The child process runs ``python -I -S`` with ``sys.path`` = the standard library plus a
folder of links to ``bpy`` and the packages bpy itself ships with (numpy, requests,
zstandard, ...), never scipy, clarabel, cvxpy, osqp or scs: those can only come from the
wheels inside the zip, which Blender installs into its extensions' ``site-packages``.
"""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from helpers import DATA, REPO, require_data

SITE = Path(sys.prefix) / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}" / "site-packages"
# bpy and what the bpy wheel depends on (Blender ships these with its own Python).
BLENDER_OWN = ["bpy", "numpy", "numpy.libs", "requests", "certifi", "charset_normalizer", "idna",
               "urllib3", "zstandard", "Cython", "cython.py", "pyximport"]
BUNDLED = {"scipy", "clarabel", "cvxpy", "osqp", "scs", "cffi", "pycparser", "jinja2",
           "markupsafe", "joblib", "cloudpickle", "threadpoolctl", "cholespy"}
ZIP_TOP_LEVEL = {"__init__.py", "blender_manifest.toml", "lcd_addon", "solver", "wheels"}
MAX_ZIP = 100 * 1024 * 1024

# Tolerances, relative to the target's bounding-box diagonal (float32 storage in Blender).
ON_SURFACE_REL = 2e-6
LANDMARK_REL_FLOAT32 = 2e-6
UV_ABS = 1e-5
MU_REL = 1e-3        # |mu| from float32 shape-key coordinates: 99.9% of faces agree to 3e-4
MU_MEDIAN = 1e-5


@pytest.fixture(scope="module")
def zips(tmp_path_factory):
    pytest.importorskip("bpy")
    out = tmp_path_factory.mktemp("zips")
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "build_extension.py"),
                        "--out", str(out)], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stdout + r.stderr
    return {z.name: z for z in out.glob("lcd-*.zip")}


def test_zips_per_platform_small_and_clean(zips):
    assert sorted(zips) == ["lcd-0.1.0-linux_x64.zip", "lcd-0.1.0-macos_arm64.zip",
                            "lcd-0.1.0-macos_x64.zip", "lcd-0.1.0-windows_x64.zip"]
    tags = {"linux_x64": "linux", "windows_x64": "win_amd64", "macos_arm64": "macosx",
            "macos_x64": "macosx"}
    for name, path in zips.items():
        assert path.stat().st_size <= MAX_ZIP, name
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
        top = {n.split("/", 1)[0] for n in names}
        extra = {t for t in top - ZIP_TOP_LEVEL if not t.startswith(("LICENSE", "COPYING"))}
        assert ZIP_TOP_LEVEL <= top and not extra, (name, extra)
        assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)
        wheels = [n.split("/", 1)[1] for n in names if n.startswith("wheels/")]
        dists = [w.split("-")[0].lower() for w in wheels]
        assert sorted(dists) == sorted(BUNDLED), (name, dists)       # one of each, no numpy
        plat = name[len("lcd-0.1.0-"):-len(".zip")]
        for w in wheels:
            assert w.endswith("none-any.whl") or tags[plat] in w, (name, w)
            if plat == "macos_arm64":
                assert "x86_64" not in w, w
            if plat == "macos_x64":
                assert "arm64" not in w, w


CHILD = r'''
import json, sys
sys.path.insert(0, SITE)
out = {}
try:
    import scipy
    out["scipy_before"] = scipy.__file__
except ImportError:
    out["scipy_before"] = None

import bpy
import numpy as np
from mathutils import Matrix
from mathutils.bvhtree import BVHTree

r = bpy.ops.extensions.package_install_files(filepath=ZIP, repo="user_default",
                                              enable_on_install=True)
out["install"] = sorted(r)
out["enabled"] = "bl_ext.user_default.lcd" in bpy.context.preferences.addons
import scipy, cvxpy, clarabel, osqp, scs
out["modules"] = {m.__name__: m.__file__ for m in (scipy, cvxpy, clarabel, osqp, scs)}
from bl_ext.user_default.lcd.solver.beltrami_coefficient import beltrami_coefficient

bpy.ops.wm.read_homefile(use_empty=True)

def load(rel, name, loc, rot, scale):
    bpy.ops.wm.obj_import(filepath=DATA + "/" + rel, forward_axis="Y", up_axis="Z")
    obj = bpy.context.selected_objects[0]
    obj.name = name
    obj.location, obj.rotation_euler, obj.scale = loc, rot, (scale,) * 3
    lm = json.load(open(DATA + "/" + rel.replace(".obj", ".landmarks.json")))
    for k, v in lm.items():
        obj.vertex_groups.new(name="LM_" + k).add([v], 1.0, "REPLACE")
    return obj, lm

def arr(collection, attr, width, dtype=np.float32):
    a = np.empty(len(collection) * width, dtype)
    collection.foreach_get(attr, a)
    return a.reshape(len(collection), width).astype(float) if width > 1 else a

def snapshot(obj):
    me = obj.data
    return dict(uv=sorted(l.name for l in me.uv_layers),
                attributes=sorted(a.name for a in me.attributes),
                shape_keys=[k.name for k in me.shape_keys.key_blocks] if me.shape_keys else [],
                co=arr(me.vertices, "co", 3).round(6).tolist())

def world(M, P):
    M = np.array(M)
    return P @ M[:3, :3].T + M[:3, 3]

A, lm_a = load("ict/ict_neutral_face.obj", "A", (1, 2, 3), (0.2, 0.1, -0.3), 2.0)
B, lm_b = load("ict/ict_random00_seed2024_smile.obj", "B", (-40, 5, 10), (0.5, -0.4, 0.2), 0.7)
bpy.ops.mesh.primitive_torus_add(major_segments=48, minor_segments=12, major_radius=10)
ball = bpy.context.active_object
ball.name = "Ball"          # a closed mesh is opened; one with a handle is refused
for i, k in enumerate(lm_b):
    ball.vertex_groups.new(name="LM_" + k).add([40 + 3 * i], 1.0, "REPLACE")
bpy.context.view_layer.update()
bpy.ops.wm.save_as_mainfile(filepath=SCENE, copy=True)      # for the headless command test

before = snapshot(A)
try:
    bpy.ops.lcd.register(source="A", target="Ball")
    out["closed_error"] = None
except RuntimeError as ex:
    out["closed_error"] = str(ex)
out["closed_unchanged"] = snapshot(A) == before and snapshot(B)["shape_keys"] == []

bpy.ops.ed.undo_push(message="before LCD")
import time
t = time.perf_counter()
out["register"] = sorted(bpy.ops.lcd.register("EXEC_DEFAULT", True, source="A", target="B"))
out["register_seconds"] = time.perf_counter() - t
s = bpy.context.scene.lcd.summary
out["summary"] = {k: getattr(s, k) for k in ("landmark_error", "landmark_error_relative",
                  "mu_max", "mu_mean", "folded_faces", "flipped_faces", "seconds",
                  "solver_seconds", "io_seconds")}
me = A.data
out["layers"] = snapshot(A)
del out["layers"]["co"]

MA, MB = np.array(A.matrix_world), np.array(B.matrix_world)
Va, Vb = arr(me.vertices, "co", 3), arr(B.data.vertices, "co", 3)
K = arr(me.shape_keys.key_blocks["LCD_Target"].data, "co", 3)
Kw = world(MA, K)
Vbw = world(MB, Vb)
diag = float(np.linalg.norm(Vbw.max(0) - Vbw.min(0)))
out["diag"] = diag

# On the target surface: nearest point of the target (its local frame, scale 0.7).
B.data.calc_loop_triangles()
Fb = arr(B.data.loop_triangles, "vertices", 3, np.int32).astype(int)
tree = BVHTree.FromPolygons(Vb.tolist(), Fb.tolist())
Kb = world(np.linalg.inv(MB), Kw)
scale_b = 0.7
dist = np.array([tree.find_nearest(p)[3] for p in Kb.tolist()]) * scale_b
out["surface_dist_max_rel"] = float(dist.max() / diag)

out["landmark_err_rel"] = {k: float(np.linalg.norm(Kw[lm_a[k]] - Vbw[lm_b[k]]) / diag)
                           for k in lm_a}

# UVs at the landmarks.
uv_a = arr(me.uv_layers["LCD_Transfer"].uv, "vector", 2)
uv_b = arr(B.data.uv_layers["UVMap"].uv, "vector", 2)
lv_a = arr(me.loops, "vertex_index", 1, np.int32)
lv_b = arr(B.data.loops, "vertex_index", 1, np.int32)
uv_err = {}
for k in lm_a:
    want = uv_b[lv_b == lm_b[k]]
    uv_err[k] = max(float(np.min(np.linalg.norm(want - u, axis=1))) for u in uv_a[lv_a == lm_a[k]])
out["uv_err"] = uv_err

# |mu| of basis -> shape key (local frames; the transforms are similarities), with the
# folds judged independently: image triangle normal against the target's face normal at
# the nearest target point of the image triangle's centroid.
me.calc_loop_triangles()
Fa = arr(me.loop_triangles, "vertices", 3, np.int32).astype(int)
mu = np.abs(beltrami_coefficient(Va, Fa, K))
written = arr(me.attributes["lcd_mu_abs"].data, "value", 1)
cen = Kb[Fa].mean(axis=1)
nrm = np.array([tree.find_nearest(p)[1] for p in cen.tolist()])
img = np.cross(Kb[Fa[:, 1]] - Kb[Fa[:, 0]], Kb[Fa[:, 2]] - Kb[Fa[:, 0]])
folded = np.einsum("ij,ij->i", img, nrm) < 0
expect = np.where(folded, 1 / np.maximum(mu, 1e-300), mu)
diff = np.abs(written - expect) / np.maximum(1, expect)
agree = folded == (written >= 1)
out["mu_diff_median"] = float(np.median(diff))
out["mu_close_share"] = float(np.mean(diff[agree] < MU_TOL))     # where both see the same fold
out["mu_diff_percentiles"] = np.percentile(diff[agree], [50, 90, 99, 99.5, 99.9]).tolist()
out["folded_test"] = int(folded.sum())
out["folded_written"] = int((written >= 1).sum())
out["folded_agree_share"] = float(np.mean(folded == (written >= 1)))
# lcd_mu_color: red (off the viridis ramp) on the polygons the solver judged folded.
col = arr(me.attributes["lcd_mu_color"].data, "color", 4)
tri_loop = arr(me.loop_triangles, "loops", 3, np.int32)[:, 0].astype(int)
red = (col[tri_loop, 0] > 0.9) & (col[tri_loop, 1] < 0.05) & (col[tri_loop, 2] < 0.05)
tri_poly = arr(me.loop_triangles, "polygon_index", 1, np.int32)
out["red_triangles"] = int(red.sum())
out["red_polygons"] = len(set(tri_poly[red].tolist()))
out["red_agree_share"] = float(np.mean(red == folded))

# Undo restores the source.
bpy.ops.ed.undo()
A = bpy.data.objects["A"]
out["undo_restored"] = snapshot(A) == before

# The transfers: bake and shape keys. B wears an image encoding its own UVs (R = u, G = v); baked into
# A's own UVs, each texel holds the target UV its point lands on, which at A's vertices is
# what the registration wrote as LCD_Transfer (uv_a, read before the undo).
B = bpy.data.objects["B"]
img = bpy.data.images.new("Skin", 256, 256, float_buffer=True)
img.colorspace_settings.name = "Non-Color"
tv, tu = (np.mgrid[0:256, 0:256] + 0.5) / 256.0
img.pixels.foreach_set(np.stack([tu, tv, 0.5 + 0.0 * tu, 1.0 + 0.0 * tu], axis=2).astype(np.float32).ravel())
mat = bpy.data.materials.new("Skin")
tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
tex.image = img
mat.node_tree.links.new(tex.outputs["Color"], mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"])
B.data.materials.append(mat)
before, n_images = snapshot(A), len(bpy.data.images)
try:
    bpy.ops.lcd.bake_texture(source="A", target="B", image="Nope")
    out["bake_error"] = None
except RuntimeError as ex:
    out["bake_error"] = str(ex)
out["bake_error_unchanged"] = snapshot(A) == before and len(bpy.data.images) == n_images
bpy.ops.ed.undo_push(message="before the bake")
t = time.perf_counter()
out["bake"] = sorted(bpy.ops.lcd.bake_texture("EXEC_DEFAULT", True, source="A", target="B", size=1024))
out["bake_seconds"] = time.perf_counter() - t
A = bpy.data.objects["A"]
baked = bpy.data.images.get("Skin_on_A")
out["baked"] = dict(size=list(baked.size), packed=baked.packed_file is not None,
                    slots=[(s.link, s.material.name) for s in A.material_slots])
buf = np.empty(1024 * 1024 * 4, np.float32)
baked.pixels.foreach_get(buf)
buf = buf.reshape(1024, 1024, 4)
own = arr(A.data.uv_layers["UVMap"].uv, "vector", 2)
ij = np.clip(np.floor(own * 1024).astype(int), 0, 1023)
got = buf[ij[:, 1], ij[:, 0], :2]
out["bake_uv_err_median"] = float(np.median(np.linalg.norm(got - uv_a, axis=1)))
bpy.ops.ed.undo()
A = bpy.data.objects["A"]
out["bake_undone"] = "Skin_on_A" not in bpy.data.images and not A.material_slots

# Shape keys against the ICT ground truth: C is the random identity with the smile of the
# same identity as a key; on A (the neutral face) it must be A + (smile - C) at the same ids.
C, lm_c = load("ict/ict_random00_seed2024.obj", "C", (20, -5, 3), (0.1, 0.3, -0.2), 1.3)
bpy.ops.wm.obj_import(filepath=DATA + "/ict/ict_random00_seed2024_smile.obj", forward_axis="Y",
                      up_axis="Z")
S = bpy.context.selected_objects[0]
S_co = arr(S.data.vertices, "co", 3)
bpy.data.objects.remove(S)
C_co = arr(C.data.vertices, "co", 3)
C.shape_key_add(name="Basis")
C.shape_key_add(name="smile").data.foreach_set("co", S_co.astype(np.float32).ravel())
bpy.context.view_layer.update()
bpy.ops.ed.undo_push(message="before the keys")
out["keys"] = sorted(bpy.ops.lcd.transfer_shape_keys("EXEC_DEFAULT", True, source="A", target="C"))
A, C = bpy.data.objects["A"], bpy.data.objects["C"]
kb = A.data.shape_keys.key_blocks
out["key_names"] = [k.name for k in kb]
D = arr(kb["smile"].data, "co", 3) - arr(kb["Basis"].data, "co", 3)
L_a, L_c = np.array(A.matrix_world)[:3, :3], np.array(C.matrix_world)[:3, :3]
truth = (S_co - C_co) @ L_c.T @ np.linalg.inv(L_a).T
mag = np.linalg.norm(truth, axis=1)
moved = mag > 0.05 * mag.max()
out["key_err_mean"] = float(np.mean(np.linalg.norm(D - truth, axis=1)[moved]) / mag[moved].mean())
bpy.ops.ed.undo()
out["keys_undone"] = bpy.data.objects["A"].data.shape_keys is None

# ICT-FaceKit's full head as one object with its 56 pieces, onto the same head smiling.
from bl_ext.user_default.lcd.solver.pieces import mesh_pieces
H, lm_h = load("heads/ict_head_neutral.obj", "Head", (0, 0, 0), (0, 0, 0), 1.0)
Hs, lm_hs = load("heads/ict_head_neutral_smile.obj", "HeadSmile", (0, 0, 0), (0, 0, 0), 1.0)
H.data.calc_loop_triangles()
Fh = arr(H.data.loop_triangles, "vertices", 3, np.int32).astype(int)
head = {"pieces": int(mesh_pieces(Fh, len(H.data.vertices))[2])}
before_h = snapshot(H)
H.vertex_groups.new(name="LCD_Outer").add([lm_h["nose_tip"]], 1.0, "REPLACE")   # on no loop
try:
    bpy.ops.lcd.register(source="Head", target="HeadSmile")
    head["error"] = None
except RuntimeError as ex:
    head["error"] = str(ex)
head["error_unchanged"] = snapshot(H) == before_h
H.vertex_groups.remove(H.vertex_groups["LCD_Outer"])
bpy.ops.ed.undo_push(message="before the head")
t = time.perf_counter()
head["register"] = sorted(bpy.ops.lcd.register("EXEC_DEFAULT", True, source="Head", target="HeadSmile"))
head["seconds"] = time.perf_counter() - t
H = bpy.data.objects["Head"]
me = H.data
s = bpy.context.scene.lcd.summary
head["summary"] = {k: getattr(s, k) for k in ("registered_faces", "triangles", "done_source", "landmark_error")}
head["layers"] = snapshot(H)
del head["layers"]["co"]
K = arr(me.shape_keys.key_blocks["LCD_Target"].data, "co", 3)
uv = arr(me.uv_layers["LCD_Transfer"].uv, "vector", 2)
mu_abs = arr(me.attributes["lcd_mu_abs"].data, "value", 1)
reg = arr(me.attributes["lcd_registered"].data, "value", 1, bool)
head["sizes"] = [len(K), len(me.vertices), len(uv), len(me.loops), len(mu_abs), len(reg), len(me.polygons)]
head["finite"] = bool(np.isfinite(K).all() and np.isfinite(uv).all() and np.isfinite(mu_abs).all())
head["mu_abs_off"] = sorted(set(np.round(mu_abs[~reg], 6).tolist()))
head["mu_abs_on"] = [float(mu_abs[reg].min()), float(mu_abs[reg].max())]
Vs = arr(Hs.data.vertices, "co", 3)
tri_poly = arr(me.loop_triangles, "polygon_index", 1, np.int32)
fp, vp, _ = mesh_pieces(Fh, len(me.vertices))
d = np.linalg.norm(K - Vs, axis=1)
head["eyes_teeth_max"] = float(d[(vp >= 2) & (vp <= 37)].max())
head["skin_mean"] = float(d[vp == 0].mean())
head["landmark_err"] = float(max(np.linalg.norm(K[v] - Vs[lm_hs[k]]) for k, v in lm_h.items()))
bpy.ops.ed.undo()
head["undone"] = snapshot(bpy.data.objects["Head"]) == before_h
# The smile's offsets as a key of the smiling head, carried back onto the head (56 pieces):
# the key lands on the smiling head again, its eyeballs and teeth on the target's own.
Hs = bpy.data.objects["HeadSmile"]
Vh = arr(bpy.data.objects["Head"].data.vertices, "co", 3)
Hs.shape_key_add(name="Basis")
Hs.shape_key_add(name="smile").data.foreach_set("co", (2 * Vs - Vh).astype(np.float32).ravel())
bpy.context.view_layer.update()
bpy.ops.ed.undo_push(message="before the head's keys")
head["keys"] = sorted(bpy.ops.lcd.transfer_shape_keys("EXEC_DEFAULT", True, source="Head", target="HeadSmile"))
kb = bpy.data.objects["Head"].data.shape_keys.key_blocks
head["key_names"] = [k.name for k in kb]
dk = np.linalg.norm(arr(kb["smile"].data, "co", 3) - Vs, axis=1)
head["key_skin_mean"] = float(dk[vp == 0].mean())
head["key_eyes_teeth_max"] = float(dk[(vp >= 2) & (vp <= 37)].max())
bpy.ops.ed.undo()
head["keys_undone"] = bpy.data.objects["Head"].data.shape_keys is None
out["head"] = head
bpy.ops.wm.save_userpref()          # as `blender --command extension install-file -e` does
print("RESULT:" + json.dumps(out))
'''


# The README's headless command, run in a new process that only has the saved preferences
# (the extension installed and enabled there) and the saved scene.
HEADLESS = r'''
import json, sys
sys.path.insert(0, SITE)
import bpy
# A Blender binary loads the user preferences (and so enables the extension) at start-up;
# the bpy module starts from factory settings, so load them as Blender would.
bpy.ops.wm.read_userpref()
bpy.ops.wm.open_mainfile(filepath=SCENE)
exec(EXPR)
bpy.ops.wm.open_mainfile(filepath=SCENE)
me = bpy.data.objects["A"].data
print("RESULT:" + json.dumps({
    "shape_keys": [k.name for k in me.shape_keys.key_blocks] if me.shape_keys else [],
    "uv": [l.name for l in me.uv_layers],
    "target_keys": bool(bpy.data.objects["B"].data.shape_keys)}))
'''
README_EXPR = ("import bpy; bpy.ops.lcd.register(source='A', target='B'); "
               "bpy.ops.wm.save_mainfile()")


def _run_child(code, tmp, env):
    script = tmp / "child.py"
    script.write_text(code)
    r = subprocess.run([sys.executable, "-I", "-S", str(script)], capture_output=True, text=True,
                       env=env, cwd=tmp, timeout=600)
    lines = [l for l in r.stdout.splitlines() if l.startswith("RESULT:")]
    assert r.returncode == 0 and lines, r.stdout[-3000:] + r.stderr[-3000:]
    return json.loads(lines[-1][len("RESULT:"):])


@pytest.fixture(scope="module")
def installed_run(zips, tmp_path_factory):
    require_data()
    tmp = tmp_path_factory.mktemp("blender_env")
    site = tmp / "site"
    site.mkdir()
    for name in BLENDER_OWN:
        if (SITE / name).exists():
            (site / name).symlink_to(SITE / name)
    assert not any((site / b).exists() for b in BUNDLED)
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(tmp),
           "BLENDER_USER_RESOURCES": str(tmp / "blender_user")}
    scene = tmp / "scene.blend"
    out = _run_child(f"SITE = {str(site)!r}\nZIP = {str(zips['lcd-0.1.0-linux_x64.zip'])!r}\n"
                     f"DATA = {str(DATA)!r}\nMU_TOL = {MU_REL!r}\nSCENE = {str(scene)!r}\n"
                     + CHILD, tmp, env)
    out["headless"] = _run_child(f"SITE = {str(site)!r}\nSCENE = {str(scene)!r}\n"
                                 f"EXPR = {README_EXPR!r}\n" + HEADLESS, tmp, env)
    return out, tmp


def test_solver_packages_come_only_from_the_zip(installed_run):
    out, tmp = installed_run
    assert out["scipy_before"] is None                 # not importable before the install
    assert out["install"] == ["FINISHED"] and out["enabled"]
    ext_site = str(tmp / "blender_user" / "extensions" / ".local")
    for name, path in out["modules"].items():
        assert path.startswith(ext_site), (name, path)


def test_a_target_with_a_handle_is_refused_and_the_source_unchanged(installed_run):
    out, _ = installed_run
    assert out["closed_error"] is not None and "handle" in out["closed_error"]
    assert out["closed_unchanged"]


def test_installed_head_with_its_pieces_gets_every_output(installed_run):
    """ICT-FaceKit's full head imported as one object (56 pieces) onto itself smiling: all
    three outputs on the whole object, one undo step, nothing written on error."""
    out, _ = installed_run
    h = out["head"]
    assert h["pieces"] == 56
    assert h["error"] is not None and "none of its boundary loops" in h["error"] and h["error_unchanged"]
    assert h["register"] == ["FINISHED"]
    lay = h["layers"]
    assert "LCD_Transfer" in lay["uv"] and lay["shape_keys"] == ["Basis", "LCD_Target"]
    assert {"lcd_mu_abs", "lcd_mu", "lcd_mu_color", "lcd_registered"} <= set(lay["attributes"])
    n, nv, nuv, nl, nmu, nreg, npoly = h["sizes"]
    assert n == nv and nuv == nl and nmu == nreg == npoly and h["finite"]
    assert h["mu_abs_off"] == [-1.0] and 0 <= h["mu_abs_on"][0] and h["mu_abs_on"][1] <= 1
    assert 0 < h["summary"]["registered_faces"] < h["summary"]["triangles"]
    assert "55 pieces carried" in h["summary"]["done_source"]
    assert h["landmark_err"] < 1e-4                              # cm, float32 storage
    assert h["eyes_teeth_max"] < 0.3 and h["skin_mean"] < 1.0    # cm
    assert h["undone"]
    # shape keys on the whole head: every vertex keyed, pieces onto the target's own
    assert h["keys"] == ["FINISHED"] and h["key_names"] == ["Basis", "smile"] and h["keys_undone"]
    assert h["key_eyes_teeth_max"] < 0.3 and h["key_skin_mean"] < 1.0     # cm


def test_installed_register_outputs_match_the_target(installed_run):
    out, _ = installed_run
    assert out["register"] == ["FINISHED"]
    lay = out["layers"]
    assert "LCD_Transfer" in lay["uv"] and lay["shape_keys"] == ["Basis", "LCD_Target"]
    assert {"lcd_mu_abs", "lcd_mu", "lcd_mu_color"} <= set(lay["attributes"])
    assert out["surface_dist_max_rel"] < ON_SURFACE_REL
    assert max(out["landmark_err_rel"].values()) < LANDMARK_REL_FLOAT32, out["landmark_err_rel"]
    assert max(out["uv_err"].values()) < UV_ABS, out["uv_err"]
    assert out["mu_diff_median"] < MU_MEDIAN and out["mu_close_share"] > 0.999
    # the summary counts the solver's folded triangles; lcd_mu_color paints their polygons
    assert out["red_polygons"] <= out["summary"]["folded_faces"] <= out["red_triangles"], out
    assert out["red_agree_share"] > 0.98, out["red_agree_share"]
    assert out["folded_agree_share"] > 0.98       # fold tests differ near the eye and mouth fans


def test_undo_restores_the_installed_run(installed_run):
    out, _ = installed_run
    assert out["undo_restored"]


def test_installed_bake_reads_the_target_where_the_registration_lands(installed_run):
    out, _ = installed_run
    assert out["bake_error"] is not None and "no image 'Nope'" in out["bake_error"]
    assert out["bake_error_unchanged"]
    assert out["bake"] == ["FINISHED"]
    assert out["baked"]["size"] == [1024, 1024] and out["baked"]["packed"]
    assert out["baked"]["slots"] == [["OBJECT", "LCD_Skin_on_A"]]
    # texels at A's vertices hold the target UV the registration sends them to, to about a
    # texel of the 1024 bake (float image: no 8-bit rounding)
    assert out["bake_uv_err_median"] < 2.0 / 1024, out["bake_uv_err_median"]
    assert out["bake_undone"]


def test_installed_shape_keys_meet_the_ict_ground_truth(installed_run):
    out, _ = installed_run
    assert out["keys"] == ["FINISHED"] and out["key_names"] == ["Basis", "smile"]
    assert out["key_err_mean"] < 0.1, out["key_err_mean"]      # the solver: 0.050
    assert out["keys_undone"]


def test_readme_headless_command_registers_and_saves(installed_run):
    out, _ = installed_run
    h = out["headless"]
    assert h["shape_keys"] == ["Basis", "LCD_Target"] and "LCD_Transfer" in h["uv"]
    assert not h["target_keys"]
