"""Add-on tests against the PyPI ``bpy`` module, a fresh empty home file around each test.

The add-on is loaded the way Blender loads an extension: a local extension repository whose
``lcd`` entry links to this checkout, enabled with ``addon_utils`` (so ``__package__`` is
``bl_ext.lcd_pytest.lcd`` and the solver is the ``solver`` sub-package of it).
"""

import importlib
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from helpers import REPO, FakeTimer, fake_modal_run, shared_landmarks, shared_mesh

bpy = pytest.importorskip("bpy")

REPO_MODULE = "lcd_pytest"
PACKAGE = f"bl_ext.{REPO_MODULE}.lcd"

# Named tolerances (float32 storage in Blender bounds what can be asked of written data).
F32_REL = 2e-6       # relative to the bounding-box diagonal: a float32 coordinate
MU_F32 = 1e-4        # |mu| recomputed from float32 positions vs the written value
UV_F32 = 1e-6        # UV coordinates stored as float32


@pytest.fixture(scope="module")
def addon(tmp_path_factory):
    import addon_utils

    root = tmp_path_factory.mktemp("ext_repo")
    (root / "lcd").symlink_to(REPO, target_is_directory=True)
    prefs = bpy.context.preferences
    repo = prefs.extensions.repos.new(name=REPO_MODULE, module=REPO_MODULE,
                                      custom_directory=str(root), source="USER")
    mod = addon_utils.enable(PACKAGE, default_set=True, handle_error=None)
    assert mod is not None, "the add-on failed to enable"
    yield SimpleNamespace(
        module=mod,
        landmarks=importlib.import_module(PACKAGE + ".lcd_addon.landmarks"),
        mesh_data=importlib.import_module(PACKAGE + ".lcd_addon.mesh_data"),
        operators=importlib.import_module(PACKAGE + ".lcd_addon.operators"),
        panels=importlib.import_module(PACKAGE + ".lcd_addon.panels"),
        properties=importlib.import_module(PACKAGE + ".lcd_addon.properties"),
        register_job=importlib.import_module(PACKAGE + ".lcd_addon.register_job"),
        preferences=prefs.addons[PACKAGE].preferences,
    )
    addon_utils.disable(PACKAGE, default_set=True)
    prefs.extensions.repos.remove(repo)


@pytest.fixture
def fresh(addon):
    bpy.ops.wm.read_homefile(use_empty=True)
    yield addon
    bpy.ops.wm.read_homefile(use_empty=True)


# ---------------------------------------------------------------- helpers

def make_object(name, V, F, uv=None, location=(0, 0, 0), rotation=(0, 0, 0), scale=1.0):
    """A mesh object from arrays; uv (m,3,2) per triangle corner becomes the UV map 'UVMap'."""
    me = bpy.data.meshes.new(name)
    me.from_pydata(np.asarray(V, float).tolist(), [], np.asarray(F, int).tolist())
    me.update()
    if uv is not None:
        layer = me.uv_layers.new(name="UVMap")
        layer.uv.foreach_set("vector", np.asarray(uv, np.float32).reshape(-1))
    obj = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = location
    obj.rotation_euler = rotation
    obj.scale = (scale, scale, scale)
    bpy.context.view_layer.update()
    return obj


def add_landmarks(addon, obj, table):
    for name, vid in table.items():
        addon.landmarks.set_landmark(obj, name, [vid])


def face_pair(addon, *, target_transform=True, target_uv=True):
    """Source: MediaPipe canonical face; target: a smoothly bent, stretched copy of it, moved,
    rotated and scaled, with the file's UVs."""
    m = shared_mesh("mediapipe/canonical_face_model.obj")
    lm = shared_landmarks("mediapipe/canonical_face_model.obj")
    V = m.V
    x, y = V[:, 0], V[:, 1]
    Vt = np.c_[1.15 * x + 0.02 * y ** 2, 0.9 * y + 0.03 * x * y, V[:, 2] + 0.4 * np.sin(x / 4)]
    src = make_object("Src", V, m.F)
    kw = dict(location=(3.0, -2.0, 1.0), rotation=(0.3, -0.2, 0.9), scale=0.5) if target_transform else {}
    tgt = make_object("Tgt", Vt, m.F, uv=m.uv if target_uv else None, **kw)
    add_landmarks(addon, src, lm)
    add_landmarks(addon, tgt, lm)
    return src, tgt, lm


def grid(n=9, size=2.0, jitter=0.0, seed=0):
    """A planar n x n vertex grid in z = 0, symmetric about x = 0, triangulated."""
    t = np.linspace(-size / 2, size / 2, n)
    X, Y = np.meshgrid(t, t)
    V = np.c_[X.ravel(), Y.ravel(), np.zeros(n * n)]
    if jitter:
        V[:, :2] += np.random.default_rng(seed).uniform(-jitter, jitter, (n * n, 2))
    q = np.arange(n * n).reshape(n, n)
    a, b, c, d = q[:-1, :-1].ravel(), q[:-1, 1:].ravel(), q[1:, 1:].ravel(), q[1:, :-1].ravel()
    F = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    return V, F


def layers(obj):
    me = obj.data
    keys = [k.name for k in me.shape_keys.key_blocks] if me.shape_keys else []
    return dict(uv=sorted(l.name for l in me.uv_layers),
                attributes=sorted((a.name, a.data_type, a.domain) for a in me.attributes),
                shape_keys=keys, groups=sorted(g.name for g in obj.vertex_groups))


def co(obj):
    return np.array([v.co[:] for v in obj.data.vertices])


def shape_key_co(obj, name):
    kb = obj.data.shape_keys.key_blocks[name]
    out = np.empty(len(kb.data) * 3, np.float32)
    kb.data.foreach_get("co", out)
    return out.reshape(-1, 3).astype(float)


def attribute(obj, name):
    a = obj.data.attributes[name]
    width = {"FLOAT": 1, "FLOAT2": 2, "FLOAT_COLOR": 4, "BOOLEAN": 1}[a.data_type]
    key = {"FLOAT": "value", "FLOAT2": "vector", "FLOAT_COLOR": "color", "BOOLEAN": "value"}[a.data_type]
    out = np.empty(len(a.data) * width, bool if a.data_type == "BOOLEAN" else np.float32)
    a.data.foreach_get(key, out)
    return out.reshape(len(a.data), width).squeeze()


def world(obj, P):
    M = np.array(obj.matrix_world)
    return P @ M[:3, :3].T + M[:3, 3]


def group_members(obj, name):
    gi = obj.vertex_groups[name].index
    return {v.index: g.weight for v in obj.data.vertices for g in v.groups if g.group == gi}


# ---------------------------------------------------------------- landmark names

@pytest.mark.parametrize("name, flipped", [
    ("right_eye_outer", "left_eye_outer"),
    ("left_eye_inner", "right_eye_inner"),
    ("mouth_right", "mouth_left"),
    ("Right_Brow", "Left_Brow"),
    ("LEFT.cheek", "RIGHT.cheek"),
    ("eye_R", "eye_L"),
    ("Eye.L", "Eye.R"),
    ("L_brow", "R_brow"),
    ("cheek-r", "cheek-l"),
    ("nose_tip", None),
    ("brightness", None),       # 'right' inside a word is not a side
    ("chin_Lower", None),
    ("L", None),
])
def test_flip_side_name(addon, name, flipped):
    assert addon.landmarks.flip_side_name(name) == flipped
    if flipped is not None:
        assert addon.landmarks.flip_side_name(flipped) == name


# ---------------------------------------------------------------- landmark tools

def test_add_landmark_from_edit_mode_selection(fresh):
    import bmesh

    V, F = grid()
    obj = make_object("G", V, F)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    bm = bmesh.from_edit_mesh(obj.data)
    bm.verts.ensure_lookup_table()
    for v in bm.verts:
        v.select = False
    bm.verts[30].select = True
    bmesh.update_edit_mesh(obj.data)
    assert bpy.ops.lcd.add_landmark(name="nose_tip") == {"FINISHED"}
    # A second call replaces the group: two vertices now, equal weights.
    bm = bmesh.from_edit_mesh(obj.data)
    bm.verts.ensure_lookup_table()
    bm.verts[30].select = False
    bm.verts[40].select = True
    bm.verts[41].select = True
    bmesh.update_edit_mesh(obj.data)
    assert bpy.ops.lcd.add_landmark(name="chin") == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    assert group_members(obj, "LM_nose_tip") == {30: 1.0}
    assert group_members(obj, "LM_chin") == {40: 1.0, 41: 1.0}

    # The weighted group is read as the midpoint of the edge 40-41, inside a face.
    from bl_ext.lcd_pytest.lcd.solver.landmarks import landmark_from_weights, landmark_positions
    lm = fresh.landmarks.read_landmarks(obj, V, F, landmark_from_weights)
    assert lm["nose_tip"] == 30
    p = landmark_positions([lm["chin"]], V, F)[0]
    assert np.allclose(p, 0.5 * (V[40] + V[41]), atol=1e-12)


def test_add_landmark_needs_a_selection(fresh):
    V, F = grid()
    obj = make_object("G", V, F)
    bpy.context.view_layer.objects.active = obj
    obj.data.vertices.foreach_set("select", [False] * len(V))
    with pytest.raises(RuntimeError, match="select a vertex"):
        bpy.ops.lcd.add_landmark(name="nose_tip")
    assert "LM_nose_tip" not in obj.vertex_groups


def test_mirror_landmarks_swaps_names_and_sides(fresh):
    V, F = grid(n=9)
    obj = make_object("G", V, F)
    bpy.context.view_layer.objects.active = obj
    right = int(np.flatnonzero(np.isclose(V[:, 0], -0.75) & np.isclose(V[:, 1], 0.25))[0])
    a, b = (int(np.flatnonzero(np.isclose(V[:, 0], x) & np.isclose(V[:, 1], -0.5))[0])
            for x in (-1.0, -0.75))
    nose = int(np.flatnonzero(np.isclose(V[:, 0], 0) & np.isclose(V[:, 1], 0))[0])
    L = fresh.landmarks
    L.set_landmark(obj, "right_eye_outer", [right])
    L.set_landmark(obj, "brow_R", [a, b], [0.25, 0.75])
    L.set_landmark(obj, "nose_tip", [nose])
    assert bpy.ops.lcd.mirror_landmarks() == {"FINISHED"}
    names = {g.name for g in obj.vertex_groups}
    assert names == {"LM_right_eye_outer", "LM_brow_R", "LM_nose_tip", "LM_left_eye_outer",
                     "LM_brow_L"}

    def at(x, y):
        return int(np.flatnonzero(np.isclose(V[:, 0], x) & np.isclose(V[:, 1], y))[0])

    assert group_members(obj, "LM_left_eye_outer") == {at(0.75, 0.25): 1.0}
    assert group_members(obj, "LM_brow_L") == {at(1.0, -0.5): 0.25, at(0.75, -0.5): 0.75}
    # MISSING mode never overwrites: a second run changes nothing.
    before = {n: group_members(obj, n) for n in names}
    bpy.ops.lcd.mirror_landmarks()
    assert {n: group_members(obj, n) for n in names} == before
    # NEGATIVE_X copies -x over +x, replacing: move the right eye, mirror again.
    L.set_landmark(obj, "right_eye_outer", [at(-0.5, 0.5)])
    bpy.ops.lcd.mirror_landmarks(side="NEGATIVE_X")
    assert group_members(obj, "LM_left_eye_outer") == {at(0.5, 0.5): 1.0}
    assert group_members(obj, "LM_right_eye_outer") == {at(-0.5, 0.5): 1.0}


def test_mirror_picks_the_nearest_vertex_on_an_asymmetric_mesh(fresh):
    V, F = grid(n=11, jitter=0.04, seed=3)
    obj = make_object("G", V, F)
    bpy.context.view_layer.objects.active = obj
    src = int(np.argmin(np.linalg.norm(V[:, :2] - [-0.6, 0.3], axis=1)))
    fresh.landmarks.set_landmark(obj, "left_ear", [src])
    bpy.ops.lcd.mirror_landmarks()
    (got,) = group_members(obj, "LM_right_ear")
    mirrored = V[src] * [-1, 1, 1]
    d = np.linalg.norm(V - mirrored, axis=1)
    assert got == int(np.argmin(d))


def test_landmark_status_matched_missing_unpaired(fresh):
    V, F = grid()
    a = make_object("A", V, F)
    b = make_object("B", V, F)
    L = fresh.landmarks
    for name, vid in {"nose_tip": 40, "right_eye": 30, "left_eye": 32, "chin": 4}.items():
        L.set_landmark(a, name, [vid])
    for name, vid in {"nose_tip": 40, "right_eye": 30, "mouth_left": 5}.items():
        L.set_landmark(b, name, [vid])
    a.vertex_groups.new(name="not_a_landmark")
    st = L.landmark_status(a, b, "LM_")
    assert st.matched == ["nose_tip", "right_eye"]
    assert st.source_only == ["chin", "left_eye"]
    assert st.target_only == ["mouth_left"]
    assert st.unpaired_source == []
    assert st.unpaired_target == ["mouth_left", "right_eye"]


class _Layout:
    """Records every call a panel's draw makes; returns itself for sub-layouts."""

    def __init__(self, log):
        self.__dict__["log"] = log

    def __getattr__(self, name):
        def call(*args, **kwargs):
            self.log.append((name, args, kwargs))
            return self
        return call

    def __setattr__(self, name, value):
        self.log.append(("set", name, value))


def test_panel_lists_matched_and_missing_landmarks(fresh):
    V, F = grid()
    a = make_object("A", V, F)
    b = make_object("B", V, F)
    L = fresh.landmarks
    L.set_landmark(a, "nose_tip", [40])
    L.set_landmark(a, "right_eye", [30])
    L.set_landmark(b, "nose_tip", [40])
    bpy.context.scene.lcd.source = a
    bpy.context.scene.lcd.target = b
    log = []
    panel = SimpleNamespace(layout=_Layout(log))
    fresh.panels.LCD_PT_main.draw(panel, bpy.context)
    fresh.panels.LCD_PT_landmarks.draw(panel, bpy.context)
    labels = [kw.get("text") for name, _a, kw in log if name == "label"]
    assert "nose_tip" in labels and "matched" in labels
    assert "right_eye" in labels and "target lacks it" in labels
    assert "1 matched, 1 missing" in labels
    assert any(t and t.startswith("Unpaired on source: right_eye") for t in labels)
    # The Register button carries the pickers' objects.
    assert ("set", "source", "A") in log and ("set", "target", "B") in log
    # ... and every registration option of the scene settings.
    handed = {name for kind, name, _v in (e for e in log if e[0] == "set")}
    assert set(fresh.properties.REGISTER_OPTIONS) <= handed


def test_operator_and_scene_settings_share_the_options_and_their_defaults(fresh):
    # Scripts and the README call the operator's properties by these names and rely on
    # these defaults; the scene settings (the panel) offer the same options.
    expected = dict(method="FIT", free_unmatched=True, landmark_prefix="LM_", uv_map="",
                    output_uv=True, output_shape_key=True, output_distortion=True)
    assert tuple(expected) == fresh.properties.REGISTER_OPTIONS
    op_props = bpy.ops.lcd.register.get_rna_type().properties
    scene_props = bpy.context.scene.lcd.bl_rna.properties
    for name, default in expected.items():
        for props in (op_props, scene_props):
            prop = props[name]
            assert prop.default == default, (name, prop.default)
            assert prop.name == op_props[name].name and prop.description == op_props[name].description
    assert {p.identifier: p.default for p in op_props if p.identifier in ("source", "target", "activate")} \
        == {"source": "", "target": "", "activate": True}
    assert fresh.properties.option_defaults(fresh.properties.RegisterOptions) == expected


# ---------------------------------------------------------------- mesh data

def test_mesh_data_round_trips_and_checks_sizes(fresh):
    V, F = grid()
    obj = make_object("G", V, F)
    md = fresh.mesh_data
    assert np.allclose(md.vertex_positions(obj.data), V)
    tris = md.loop_triangles(obj.data)
    assert tris.F.shape == F.shape and np.array_equal(np.sort(tris.F, 1), np.sort(F, 1))
    # The corner fast path for triangle meshes agrees with Blender's loop triangles.
    slow = md.loop_triangles(obj.data, fast=False)
    assert np.array_equal(slow.polygon, tris.polygon)
    assert np.array_equal(np.sort(slow.F, 1), np.sort(tris.F, 1))
    assert np.array_equal(np.sort(slow.loops, 1), np.sort(tris.loops, 1))
    lv = md.loop_vertices(obj.data)
    assert np.array_equal(lv[tris.loops], tris.F) and np.array_equal(lv[slow.loops], slow.F)
    slow_lv = np.empty(len(obj.data.loops), np.int32)
    obj.data.loops.foreach_get("vertex_index", slow_lv)
    assert np.array_equal(lv, slow_lv)
    uv = np.random.default_rng(0).random((len(obj.data.loops), 2))
    md.write_uv_map(obj.data, "X", uv)
    assert np.allclose(md.corner_uvs(obj.data, "X"), uv, atol=UV_F32)
    with pytest.raises(fresh.register_job.AddonError, match="expected"):
        md.write_uv_map(obj.data, "X", uv[:-1])
    with pytest.raises(fresh.register_job.AddonError, match="expected"):
        md.write_attribute(obj.data, "a", "FLOAT", "FACE", np.zeros(len(F) + 1))
    # Loop -> polygon map against Blender's own per-polygon corner ranges.
    lp = md.loop_polygons(obj.data)
    for p in obj.data.polygons:
        assert set(lp[p.loop_start:p.loop_start + p.loop_total]) == {p.index}


# ---------------------------------------------------------------- the register operator

def test_register_writes_every_output(fresh):
    src, tgt, lm = face_pair(fresh)
    user = layers(src)
    assert bpy.ops.lcd.register(source="Src", target="Tgt") == {"FINISHED"}
    got = layers(src)
    assert got["uv"] == sorted(user["uv"] + ["LCD_Transfer"])
    assert got["shape_keys"] == ["Basis", "LCD_Target"]
    attrs = {a[0]: a[1:] for a in got["attributes"]}
    assert attrs["lcd_mu_abs"] == ("FLOAT", "FACE")
    assert attrs["lcd_mu"] == ("FLOAT2", "FACE")
    assert attrs["lcd_mu_color"] == ("FLOAT_COLOR", "CORNER")
    assert src.data.color_attributes.active_color_name == "lcd_mu_color"
    assert tgt.data.shape_keys is None and layers(tgt)["uv"] == ["UVMap"]   # target untouched

    # The shape key, taken to world space, hits every target landmark and lies on the target.
    K = world(src, shape_key_co(src, "LCD_Target"))
    Vt = world(tgt, co(tgt))
    diag = np.linalg.norm(Vt.max(0) - Vt.min(0))
    for name, vid in lm.items():
        assert np.linalg.norm(K[vid] - Vt[vid]) < F32_REL * diag, name
    summary = bpy.context.scene.lcd.summary
    assert summary.has_result and summary.landmarks == 7
    assert summary.landmark_error < F32_REL * diag
    log = []
    assert fresh.panels.LCD_PT_result.poll(bpy.context)
    fresh.panels.LCD_PT_result.draw(SimpleNamespace(layout=_Layout(log)), bpy.context)
    labels = [kw.get("text") for name, _a, kw in log if name == "label"]
    assert "Src -> Tgt (Fit)" in labels
    assert any(t.startswith("Landmarks: 7, error") for t in labels)
    assert f"|mu| max {summary.mu_max:.3f}, mean {summary.mu_mean:.3f}" in labels

    # |mu| per face equals the distortion of basis -> shape key (all faces are triangles
    # here); a face folded on the target carries the reflected map's 1/|mu| >= 1.
    from bl_ext.lcd_pytest.lcd.solver.beltrami_coefficient import beltrami_coefficient
    F = fresh.mesh_data.loop_triangles(src.data).F
    mu = np.abs(beltrami_coefficient(co(src), F, shape_key_co(src, "LCD_Target")))
    mu_abs = attribute(src, "lcd_mu_abs")
    folded = mu_abs >= 1
    expect = np.where(folded, 1 / np.maximum(mu, 1e-300), mu)
    close = np.abs(mu_abs - expect) < MU_F32 * np.maximum(1, expect)
    assert close.mean() > 0.99 and np.median(np.abs(mu_abs - expect)) < MU_F32
    assert np.allclose(np.hypot(*attribute(src, "lcd_mu").T), mu_abs, rtol=1e-6)
    assert summary.mu_max == pytest.approx(float(mu_abs.max()), rel=1e-5)
    # Folded faces (the solver's fold mask, and any collapsed) are red in lcd_mu_color, off
    # the ramp, and counted in the summary (all faces are triangles here: one face each).
    col = attribute(src, "lcd_mu_color")
    red_corner = (col[:, 0] > 0.9) & (col[:, 1] < 0.05) & (col[:, 2] < 0.05)
    red = np.zeros(len(src.data.polygons), dtype=bool)
    red[fresh.mesh_data.loop_polygons(src.data)[red_corner]] = True
    assert red[folded].all()
    assert summary.folded_faces == int(red.sum())

    # Transferred UVs at the landmarks equal the target's UVs there.
    uv_s = fresh.mesh_data.corner_uvs(src.data, "LCD_Transfer")
    uv_t = fresh.mesh_data.corner_uvs(tgt.data, "UVMap")
    lv_s = fresh.mesh_data.loop_vertices(src.data)
    lv_t = fresh.mesh_data.loop_vertices(tgt.data)
    for name, vid in lm.items():
        want = uv_t[lv_t == vid]
        for u in uv_s[lv_s == vid]:
            assert np.min(np.linalg.norm(want - u, axis=1)) < 1e-5, name


def test_register_accounts_for_both_transforms(fresh):
    """Non-uniform scales, rotations and offsets on both objects: the shape key, taken to
    world space with the source's matrix, sits on the target as the scene shows it."""
    from mathutils import Vector
    from mathutils.bvhtree import BVHTree

    src, tgt, lm = face_pair(fresh)
    src.location, src.rotation_euler, src.scale = (-4, 1, 2), (0.1, 0.5, -0.3), (1.5, 0.8, 1.1)
    tgt.scale = (0.6, 0.45, 0.5)
    bpy.context.view_layer.update()
    assert bpy.ops.lcd.register(source="Src", target="Tgt") == {"FINISHED"}
    K = world(src, shape_key_co(src, "LCD_Target"))
    Vt = world(tgt, co(tgt))
    diag = np.linalg.norm(Vt.max(0) - Vt.min(0))
    for name, vid in lm.items():
        assert np.linalg.norm(K[vid] - Vt[vid]) < F32_REL * diag, name
    Ft = fresh.mesh_data.loop_triangles(tgt.data).F
    tree = BVHTree.FromPolygons(Vt.tolist(), Ft.tolist())
    dist = np.array([tree.find_nearest(Vector(p))[3] for p in K])
    assert dist.max() < F32_REL * diag
    # Not trivially so: the source's own local coordinates are far from the target.
    assert np.abs(shape_key_co(src, "LCD_Target") - Vt).max() > 0.1 * diag


def test_register_maps_polygons_and_corners(fresh):
    """On quads, per-corner UVs follow the loops and per-face mu is the worst triangle's."""
    src, tgt, lm = face_pair(fresh, target_transform=False)
    bpy.context.view_layer.objects.active = src
    bpy.ops.object.select_all(action="DESELECT")
    src.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.tris_convert_to_quads()
    bpy.ops.object.mode_set(mode="OBJECT")
    n_quads = sum(p.loop_total == 4 for p in src.data.polygons)
    assert n_quads > 100
    # (the Teichmueller method: the fit's discrete choices follow the float32 rounding of
    # Blender's coordinates, so its mu would agree to about 1e-2 only)
    assert bpy.ops.lcd.register(source="Src", target="Tgt", method="TEICHMULLER") == {"FINISHED"}

    # The solver on the same triangles (Blender's loop triangles) gives mu per triangle;
    # each polygon carries its worst triangle's.
    from bl_ext.lcd_pytest.lcd.solver.register import register
    tris = fresh.mesh_data.loop_triangles(src.data)
    R = register(co(src), tris.F, co(tgt), fresh.mesh_data.loop_triangles(tgt.data).F, lm, lm,
                 method="teichmuller")
    worst = np.zeros(len(src.data.polygons))
    np.maximum.at(worst, tris.polygon, np.abs(R.mu))
    mu_abs = attribute(src, "lcd_mu_abs")
    assert np.allclose(mu_abs, worst, rtol=1e-6)
    assert np.allclose(np.hypot(*attribute(src, "lcd_mu").T), mu_abs, rtol=1e-6)
    # Every corner of a vertex carries that vertex's UV (no seams in a transfer onto a
    # seamless target): one UV per vertex, and landmarks get the target's.
    uv = fresh.mesh_data.corner_uvs(src.data, "LCD_Transfer")
    lv = fresh.mesh_data.loop_vertices(src.data)
    per_vertex = np.zeros((len(src.data.vertices), 2))
    per_vertex[lv] = uv
    assert np.abs(uv - per_vertex[lv]).max() < 1e-5
    colors = attribute(src, "lcd_mu_color")
    lp = fresh.mesh_data.loop_polygons(src.data)
    same = np.abs(colors - colors[src.data.polygons[lp[0]].loop_start]).max(1) == 0
    assert same[lp == lp[0]].all()        # one colour per polygon
    # ... the ramp's colour of the polygon's |mu|, red where the solver found a fold
    fv = importlib.import_module(PACKAGE + ".lcd_addon.face_values")
    folded = fv.polygon_any(tris.polygon, R.folded, len(src.data.polygons))
    want = fv.mu_colors(mu_abs, 0.5, folded)[lp]
    assert np.abs(colors - want).max() < 1e-5


def test_rerun_replaces_only_its_own_layers(fresh):
    src, tgt, lm = face_pair(fresh)
    src.data.uv_layers.new(name="Mine")
    src.data.attributes.new("my_weights", "FLOAT", "POINT")
    src.data.attributes.new("lcd_mu", "INT", "POINT")           # squatting on our name
    src.shape_key_add(name="Basis")
    smile = src.shape_key_add(name="Smile", from_mix=False)
    smile.data[0].co.x += 1.0
    assert bpy.ops.lcd.register(source="Src", target="Tgt") == {"FINISHED"}
    first = layers(src)
    k1 = shape_key_co(src, "LCD_Target")
    assert bpy.ops.lcd.register(source="Src", target="Tgt", method="HARMONIC") == {"FINISHED"}
    second = layers(src)
    assert second == first
    assert first["shape_keys"] == ["Basis", "Smile", "LCD_Target"]
    assert ("lcd_mu", "FLOAT2", "FACE") in first["attributes"]
    assert ("my_weights", "FLOAT", "POINT") in first["attributes"]
    assert src.data.shape_keys.key_blocks["Smile"].data[0].co.x == pytest.approx(
        src.data.vertices[0].co.x + 1.0)
    k2 = shape_key_co(src, "LCD_Target")
    assert np.abs(k2 - k1).max() > 1e-4            # harmonic differs: the key was rewritten
    assert bpy.context.scene.lcd.summary.method == "HARMONIC"


def test_free_unmatched_parts_reaches_the_solver(fresh, monkeypatch):
    src, tgt, lm = face_pair(fresh)
    api = fresh.register_job.solver_api()
    seen = []

    def spy(*args, **kwargs):
        seen.append(kwargs["unmatched"])
        return api["iter_register"](*args, **kwargs)

    monkeypatch.setattr(fresh.register_job, "solver_api", lambda: {**api, "iter_register": spy})
    assert bpy.ops.lcd.register(source="Src", target="Tgt") == {"FINISHED"}
    assert bpy.ops.lcd.register(source="Src", target="Tgt", free_unmatched=False) == {"FINISHED"}
    assert seen == ["free", "keep"]
    assert bpy.context.scene.lcd.free_unmatched is True  # the panel's default, as the command line's


def test_errors_write_nothing(fresh):
    src, tgt, lm = face_pair(fresh)
    bpy.ops.mesh.primitive_torus_add(major_segments=24, minor_segments=8)
    ring = bpy.context.active_object
    ring.name = "Ring"
    add_landmarks(fresh, ring, {k: i for i, k in enumerate(lm, start=20)})
    before_src, before_tgt, co_src = layers(src), layers(tgt), co(src)

    with pytest.raises(RuntimeError, match="handle"):   # a closed mesh is opened, a torus is not
        bpy.ops.lcd.register(source="Src", target="Ring")
    with pytest.raises(RuntimeError, match="does not exist"):
        bpy.ops.lcd.register(source="Src", target="Nope")
    with pytest.raises(RuntimeError, match="same object"):
        bpy.ops.lcd.register(source="Src", target="Src")
    with pytest.raises(RuntimeError, match="no UV map 'Missing'"):
        bpy.ops.lcd.register(source="Src", target="Tgt", uv_map="Missing")
    tgt.vertex_groups.remove(tgt.vertex_groups["LM_nose_tip"])
    tgt.vertex_groups.new(name="LM_nose_tip")                   # empty landmark group
    with pytest.raises(RuntimeError, match="LM_nose_tip.*no vertex"):
        bpy.ops.lcd.register(source="Src", target="Tgt")
    for g in list(tgt.vertex_groups):
        tgt.vertex_groups.remove(g)
    with pytest.raises(RuntimeError, match="no landmark pairs"):
        bpy.ops.lcd.register(source="Src", target="Tgt")
    assert layers(src) == before_src
    assert np.array_equal(co(src), co_src)
    assert layers(tgt)["uv"] == before_tgt["uv"] and tgt.data.shape_keys is None
    assert not bpy.context.scene.lcd.summary.has_result


def test_poll_rejects_wrong_context(fresh):
    V, F = grid()
    obj = make_object("G", V, F)
    assert not bpy.ops.lcd.register.poll()            # one mesh only
    make_object("H", V, F)
    assert bpy.ops.lcd.register.poll()
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    assert not bpy.ops.lcd.register.poll()
    assert not bpy.ops.lcd.mirror_landmarks.poll()
    assert bpy.ops.lcd.add_landmark.poll()
    bpy.ops.object.mode_set(mode="OBJECT")


def test_target_without_uvs_skips_the_uv_output(fresh):
    src, tgt, lm = face_pair(fresh, target_uv=False)
    assert bpy.ops.lcd.register(source="Src", target="Tgt") == {"FINISHED"}
    got = layers(src)
    assert "LCD_Transfer" not in got["uv"] and "LCD_Target" in got["shape_keys"]
    assert "no UV map" in bpy.context.scene.lcd.summary.message


def test_defaults_active_and_other_selected(fresh):
    src, tgt, lm = face_pair(fresh)
    bpy.ops.object.select_all(action="DESELECT")
    src.select_set(True)
    tgt.select_set(True)
    bpy.context.view_layer.objects.active = src
    assert bpy.ops.lcd.register(output_uv=False, output_distortion=False) == {"FINISHED"}
    got = layers(src)
    assert got["shape_keys"] == ["Basis", "LCD_Target"] and "LCD_Transfer" not in got["uv"]
    assert not any(a[0].startswith("lcd_") for a in got["attributes"])


def test_undo_restores_the_source(fresh):
    src, tgt, lm = face_pair(fresh)
    before, co_before = layers(src), co(src)
    bpy.ops.ed.undo_push(message="before LCD")
    assert bpy.ops.lcd.register("EXEC_DEFAULT", True, source="Src", target="Tgt") == {"FINISHED"}
    assert "LCD_Target" in layers(bpy.data.objects["Src"])["shape_keys"]
    bpy.ops.ed.undo()
    src = bpy.data.objects["Src"]                     # undo reloads the data: look it up again
    assert layers(src) == before
    assert np.array_equal(co(src), co_before)


def test_disk_map_writes_a_disk_uv_map(fresh):
    m = shared_mesh("mediapipe/canonical_face_model.obj")
    obj = make_object("Face", m.V, m.F)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.lcd.disk_map() == {"FINISHED"}
    uv = fresh.mesh_data.corner_uvs(obj.data, "LCD_Disk")
    lv = fresh.mesh_data.loop_vertices(obj.data)
    r = np.linalg.norm(uv - 0.5, axis=1)
    assert r.max() <= 0.5 + 1e-6
    from bl_ext.lcd_pytest.lcd.solver.boundary_loop import boundary_loop
    bnd = np.isin(lv, boundary_loop(m.F))
    assert np.allclose(r[bnd], 0.5, atol=1e-6)
    assert r[~bnd].max() < 0.5
    per_vertex = np.zeros((len(m.V), 2))
    per_vertex[lv] = uv
    assert np.abs(per_vertex[lv] - uv).max() == 0       # one UV per vertex


# ---------------------------------------------------------------- the modal run

def _fake_run(addon, **props):
    defaults = dict(source="Src", target="Tgt", method="TEICHMULLER", free_unmatched=True,
                    landmark_prefix="LM_", uv_map="", output_uv=True, output_shape_key=True, output_distortion=True,
                    activate=True)
    return fake_modal_run(bpy, addon.operators.RegisterRunner, {**defaults, **props})


def test_modal_run_cancels_with_esc_and_writes_nothing(fresh):
    src, tgt, lm = face_pair(fresh)
    before, co_before = layers(src), co(src)
    fresh.preferences.tick_seconds = 0.005
    try:
        op, ctx = _fake_run(fresh)
        assert op.start_modal(ctx) == {"RUNNING_MODAL"}
        wm = ctx.window_manager
        assert wm.handlers == [op] and len(wm.added) == 1
        timer = wm.added[0]
        assert op.modal(ctx, SimpleNamespace(type="MOUSEMOVE", value="NOTHING", timer=None)) \
            == {"PASS_THROUGH"}
        assert op.modal(ctx, SimpleNamespace(type="TIMER", value="NOTHING", timer=FakeTimer())) \
            == {"PASS_THROUGH"}                                  # someone else's timer
        assert op.modal(ctx, SimpleNamespace(type="TIMER", value="NOTHING", timer=timer)) \
            == {"RUNNING_MODAL"}
        job = op._job
        assert job.result is None and job.progress is not None    # mid-run
        assert ctx.workspace.texts[-1].startswith("LCD: ")
        assert op.modal(ctx, SimpleNamespace(type="ESC", value="PRESS", timer=None)) \
            == {"CANCELLED"}
        assert wm.removed == [timer] and op._timer is None
        assert wm.progress[0][0] == "begin" and wm.progress[-1] == ("end",)
        assert ctx.workspace.texts[-1] is None
        assert job.steps.gi_frame is None                         # the generator was closed
        assert any("cancelled" in m for _k, m in op.reports)
        assert layers(src) == before and np.array_equal(co(src), co_before)
        assert tgt.data.shape_keys is None
        assert not bpy.context.scene.lcd.summary.has_result
    finally:
        fresh.preferences.tick_seconds = 0.05


def test_modal_run_finishes_like_execute(fresh):
    src, tgt, lm = face_pair(fresh)
    fresh.preferences.tick_seconds = 0.005
    try:
        op, ctx = _fake_run(fresh)
        assert op.start_modal(ctx) == {"RUNNING_MODAL"}
        timer = ctx.window_manager.added[0]
        for ticks in range(1, 100000):
            r = op.modal(ctx, SimpleNamespace(type="TIMER", value="NOTHING", timer=timer))
            if r != {"RUNNING_MODAL"}:
                break
        assert r == {"FINISHED"} and ticks > 2
    finally:
        fresh.preferences.tick_seconds = 0.05
    wm = ctx.window_manager
    assert wm.removed == [timer] and wm.progress[-1] == ("end",)
    updates = [p[1] for p in wm.progress if p[0] == "update"]
    assert updates == sorted(updates) and 0 <= updates[0] and updates[-1] <= 100
    stages = {t.split()[1] for t in ctx.workspace.texts if t}
    assert "teichmuller" in stages and len(stages) >= 3      # the status bar follows the stages
    modal_key = shape_key_co(src, "LCD_Target")
    assert bpy.ops.lcd.register(source="Src", target="Tgt", method="TEICHMULLER") == {"FINISHED"}
    assert np.abs(shape_key_co(src, "LCD_Target") - modal_key).max() < 1e-6


# ---------------------------------------------------------------- scripts

def _write_obj(path, V, F):
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in V]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")


def test_batch_register_fits_the_template_to_every_scan(fresh, tmp_path):
    import json

    sys.path.insert(0, str(REPO / "scripts"))
    try:
        batch = importlib.import_module("batch_register")
    finally:
        sys.path.remove(str(REPO / "scripts"))
    m = shared_mesh("mediapipe/canonical_face_model.obj")
    lm = shared_landmarks("mediapipe/canonical_face_model.obj")
    scans = []
    for i, (sx, bend) in enumerate([(1.1, 0.3), (0.9, -0.2)]):
        V = m.V.copy()
        V[:, 0] *= sx
        V[:, 2] += bend * np.sin(V[:, 0] / 4)
        p = tmp_path / f"scan{i}.obj"
        _write_obj(p, V, m.F)
        (tmp_path / f"scan{i}.landmarks.json").write_text(json.dumps(lm))
        scans.append((p, V))
    bad = tmp_path / "nolandmarks.obj"
    _write_obj(bad, m.V, m.F)
    template = REPO.parent / "shared" / "data" / "mediapipe" / "canonical_face_model.obj"
    out = tmp_path / "out"
    status = batch.main(["--template", str(template), "--scans", *[str(p) for p, _ in scans],
                         str(bad), "--out", str(out)])
    assert status == 1                                   # the scan without landmarks failed
    summary = json.loads((out / "summary.json").read_text())
    assert "no landmark pairs" in summary["nolandmarks"]["error"]
    assert (out / "batch.blend").exists()
    from solver.io.read_mesh import read_mesh
    for p, V in scans:
        entry = summary[p.stem]
        assert "error" not in entry and entry["mu_max"] < 1
        fit = read_mesh(out / entry["obj"])
        assert fit.V.shape == m.V.shape and fit.uv is not None      # template topology + UVs
        diag = np.linalg.norm(V.max(0) - V.min(0))
        for name, vid in lm.items():
            assert np.linalg.norm(fit.V[vid] - V[vid]) < 1e-5 * diag, (p.name, name)


def test_invoke_in_background_runs_to_the_end_and_prints_progress(fresh, capfd):
    src, tgt, lm = face_pair(fresh)
    assert bpy.app.background
    assert bpy.ops.lcd.register("INVOKE_DEFAULT", source="Src", target="Tgt") == {"FINISHED"}
    assert "LCD_Target" in layers(src)["shape_keys"]
    lines = [l for l in capfd.readouterr().out.splitlines() if l.startswith("LCD: ")]
    stages = {l.split()[1] for l in lines}
    assert "teichmuller" in stages and len(stages) >= 3
    pct = [int(l.split()[2].rstrip("%")) for l in lines]
    assert pct == sorted(pct)


def test_pieces_and_openings_are_shown_before_and_registered_with_every_output(fresh):
    """A source with an eye opening and an eyeball piece (MediaPipe's face, faces around the
    right eye removed, a small sphere behind it): the panel's lines tell what it is before the
    run; the run writes every output on the whole object, lcd_registered false and lcd_mu_abs
    -1 on the eyeball, its own UVs kept in LCD_Transfer."""
    from helpers import sphere_mesh

    mesh_info = importlib.import_module(PACKAGE + ".lcd_addon.mesh_info")
    m = shared_mesh("mediapipe/canonical_face_model.obj")
    lm = shared_landmarks("mediapipe/canonical_face_model.obj")
    eye = (m.V[lm["right_eye_outer"]] + m.V[lm["right_eye_inner"]]) / 2
    hole = np.linalg.norm(m.V[m.F].mean(axis=1) - eye, axis=1) < 0.5
    Ve, Fe = sphere_mesh(1, 0.4, eye - [0, 0, 0.6])
    V = np.vstack([m.V, Ve])
    F = np.vstack([m.F[~hole], Fe + len(m.V)])
    uv = np.concatenate([m.uv[~hole], np.full((len(Fe), 3, 2), 0.5)])
    src = make_object("Src", V, F, uv=uv)
    tgt = make_object("Tgt", m.V * [1.1, 0.95, 1.0], m.F, uv=m.uv)
    add_landmarks(fresh, src, lm)
    add_landmarks(fresh, tgt, lm)
    lines = mesh_info.mesh_lines(src)
    assert lines[0].startswith("2 pieces: piece 0 (with the landmarks") and "1 carried (32)" in lines[0]
    assert lines[1].startswith("outer loop (the circle)") and lines[2].startswith("1 opening(s) filled")
    assert bpy.ops.lcd.register(source="Src", target="Tgt", method="TEICHMULLER") == {"FINISHED"}
    reg = attribute(src, "lcd_registered").astype(bool)
    mu_abs = attribute(src, "lcd_mu_abs")
    n_face = int((~hole).sum())
    assert reg[:n_face].all() and not reg[n_face:].any()
    assert np.all(mu_abs[n_face:] == -1.0) and np.all((mu_abs[:n_face] >= 0) & (mu_abs[:n_face] < 1))
    K = shape_key_co(src, "LCD_Target")
    assert K.shape == (len(V), 3) and np.isfinite(K).all()
    me = src.data
    t = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers["LCD_Transfer"].uv.foreach_get("vector", t)
    t = t.reshape(-1, 2)
    assert np.allclose(t[3 * n_face:], 0.5)                      # the eyeball keeps its UVs
    s = bpy.context.scene.lcd.summary
    assert s.registered_faces == n_face and s.triangles == len(F)
    assert "1 opening(s) filled" in s.done_source and "1 pieces carried" in s.done_source
    assert "1 (32)" in s.done_source
