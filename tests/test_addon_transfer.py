"""The transfer operators in the ``bpy`` module: ``lcd.bake_texture`` and
``lcd.transfer_shape_keys`` (loaded as in tests/test_addon.py)."""

import importlib
from types import SimpleNamespace

import numpy as np
import pytest

from helpers import fake_modal_run, shared_landmarks, shared_mesh

bpy = pytest.importorskip("bpy")

from test_addon import add_landmarks, addon, fresh, layers, make_object, shape_key_co  # noqa: E402,F401

PACKAGE = "bl_ext.lcd_pytest.lcd"


@pytest.fixture
def mods(fresh):
    return SimpleNamespace(
        addon=fresh,
        transfer_job=importlib.import_module(PACKAGE + ".lcd_addon.transfer_job"),
        last=importlib.import_module(PACKAGE + ".lcd_addon.last_registration"),
        bake=importlib.import_module(PACKAGE + ".solver.bake"),
        shapes=importlib.import_module(PACKAGE + ".solver.shape_transfer"),
    )


def texture(w=64, h=48, seed=0):
    rng = np.random.default_rng(seed)
    px = rng.random((h, w, 4)).astype(np.float32)
    px[..., 3] = 1.0
    return px


def image(name, px):
    img = bpy.data.images.new(name, px.shape[1], px.shape[0])
    img.pixels.foreach_set(px.ravel())
    return img


def textured_material(obj, img, name="TgtMat"):
    mat = bpy.data.materials.new(name)
    nodes = mat.node_tree.nodes
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = img
    mat.node_tree.links.new(tex.outputs["Color"], nodes["Principled BSDF"].inputs["Base Color"])
    obj.data.materials.append(mat)
    return mat


def pair(addon, *, material=True):
    """MediaPipe's face as the source (its own UVs), a bent copy moved, turned and scaled as
    the target, wearing an image through its UVs."""
    m = shared_mesh("mediapipe/canonical_face_model.obj")
    lm = shared_landmarks("mediapipe/canonical_face_model.obj")
    V = m.V
    x, y = V[:, 0], V[:, 1]
    Vt = np.c_[1.15 * x + 0.02 * y ** 2, 0.9 * y + 0.03 * x * y, V[:, 2] + 0.4 * np.sin(x / 4)]
    src = make_object("Src", V, m.F, uv=m.uv)
    tgt = make_object("Tgt", Vt, m.F, uv=m.uv, location=(3.0, -2.0, 1.0), rotation=(0.3, -0.2, 0.9),
                      scale=0.5)
    add_landmarks(addon, src, lm)
    add_landmarks(addon, tgt, lm)
    px = texture()
    img = image("Skin.png", px)
    if material:
        textured_material(tgt, img)
    return src, tgt, img, px


def pixels(img):
    w, h = img.size
    out = np.empty(w * h * img.channels, np.float32)
    img.pixels.foreach_get(out)
    return out.reshape(h, w, img.channels)


def loop_uvs(obj, name):
    me = obj.data
    out = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers[name].uv.foreach_get("vector", out)
    return out.reshape(-1, 2).astype(np.float64)


def state(obj):
    return layers(obj), [s.material.name if s.material else None for s in obj.material_slots]


# ---------------------------------------------------------------- bake


def test_bake_makes_the_solvers_image_and_a_material(mods):
    src, tgt, img, px = pair(mods.addon)
    assert bpy.ops.lcd.register(source="Src", target="Tgt") == {"FINISHED"}
    assert bpy.ops.lcd.bake_texture(source="Src", target="Tgt", margin=2) == {"FINISHED"}
    out = bpy.data.images["Skin_on_Src"]
    assert tuple(out.size) == (64, 48) and out.packed_file is not None     # unsaved .blend: packed
    assert out["lcd_baked"] == "Src"
    # the same bake through the solver, from the registration the run left
    job = mods.transfer_job.BakeJob(bpy.context, source="Src", target="Tgt", margin=2)
    assert not job.registered                       # the last registration was reused
    reg = mods.last.fetch(job._key)
    F_s = np.arange(len(src.data.loops)).reshape(-1, 3)
    want = mods.bake.bake_texture(np.array([p.vertices[:] for p in src.data.polygons]),
                                  loop_uvs(src, "UVMap")[F_s], reg["disk_map"], reg["target_disk"],
                                  np.array([p.vertices[:] for p in tgt.data.polygons]),
                                  loop_uvs(tgt, "UVMap")[F_s], px, margin=2)
    got = pixels(out)
    assert np.abs(got - want.image).max() < 1.5 / 255          # 8-bit storage
    assert (got[..., 3] > 0.5).mean() > 0.3
    # shown on the source through object-linked slots, reading the source's own UVs
    mat = bpy.data.materials["LCD_Skin_on_Src"]
    assert [s.link for s in src.material_slots] == ["OBJECT"] and src.material_slots[0].material == mat
    uv_nodes = [n for n in mat.node_tree.nodes if n.type == "UVMAP"]
    assert uv_nodes[0].uv_map == "UVMap"
    assert "LCD_Transfer" in src.data.uv_layers          # the active map is LCD_Transfer, not used


def test_a_second_bake_reuses_its_image_and_never_touches_a_users(mods):
    src, tgt, img, px = pair(mods.addon)
    user = image("Skin_on_Src", np.zeros((8, 8, 4), np.float32))
    assert bpy.ops.lcd.bake_texture(source="Src", target="Tgt") == {"FINISHED"}
    assert np.all(pixels(user) == 0) and tuple(user.size) == (8, 8)
    ours = [i for i in bpy.data.images if i.get("lcd_baked") == "Src"]
    assert len(ours) == 1 and ours[0].name != "Skin_on_Src"
    n_images, n_mats = len(bpy.data.images), len(bpy.data.materials)
    assert bpy.ops.lcd.bake_texture(source="Src", target="Tgt", size=32) == {"FINISHED"}
    assert len(bpy.data.images) == n_images and len(bpy.data.materials) == n_mats
    assert tuple(ours[0].size) == (32, 32)


def test_bake_registers_first_when_nothing_is_cached(mods):
    src, tgt, img, px = pair(mods.addon)
    mods.last.clear()
    job = mods.transfer_job.BakeJob(bpy.context, source="Src", target="Tgt")
    assert job.registered
    job.run()
    assert job.finish()["registered"] and mods.last.fetch(job._key) is not None


def test_bake_saves_a_png_beside_the_blend(mods, tmp_path):
    src, tgt, img, px = pair(mods.addon)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    (tmp_path / "Skin_on_Src.png").write_bytes(b"someone else's file")
    assert bpy.ops.lcd.bake_texture(source="Src", target="Tgt", save="FILE") == {"FINISHED"}
    out = bpy.data.images["Skin_on_Src"]
    assert (tmp_path / "Skin_on_Src.png").read_bytes() == b"someone else's file"
    path = tmp_path / "Skin_on_Src_1.png"
    assert path.exists() and bpy.path.abspath(out.filepath) == str(path)
    back = bpy.data.images.load(str(path))
    assert tuple(back.size) == (64, 48)
    assert np.abs(pixels(back) - pixels(out)).max() < 1.5 / 255


def test_bake_errors_write_nothing(mods):
    src, tgt, img, px = pair(mods.addon, material=False)
    before = (state(src), state(tgt), sorted(i.name for i in bpy.data.images),
              sorted(m.name for m in bpy.data.materials))
    with pytest.raises(RuntimeError, match="no image texture in its materials"):
        bpy.ops.lcd.bake_texture(source="Src", target="Tgt")
    with pytest.raises(RuntimeError, match="no image 'Nope'"):
        bpy.ops.lcd.bake_texture(source="Src", target="Tgt", image="Nope")
    with pytest.raises(RuntimeError, match="save the .blend first"):
        bpy.ops.lcd.bake_texture(source="Src", target="Tgt", image="Skin.png", save="FILE")
    with pytest.raises(RuntimeError, match="no UV map 'Other'"):
        bpy.ops.lcd.bake_texture(source="Src", target="Tgt", image="Skin.png", source_uv_map="Other")
    src.data.uv_layers["UVMap"].name = "LCD_Transfer"            # only the add-on's own map
    with pytest.raises(RuntimeError, match="no UV map of its own"):
        bpy.ops.lcd.bake_texture(source="Src", target="Tgt", image="Skin.png")
    src.data.uv_layers["LCD_Transfer"].name = "UVMap"
    tgt.data.uv_layers.remove(tgt.data.uv_layers["UVMap"])
    with pytest.raises(RuntimeError, match="target 'Tgt' has no UV map"):
        bpy.ops.lcd.bake_texture(source="Src", target="Tgt", image="Skin.png")
    assert (state(src), sorted(i.name for i in bpy.data.images),
            sorted(m.name for m in bpy.data.materials)) == (before[0], before[2], before[3])


def test_bake_is_one_undo_step(mods):
    src, tgt, img, px = pair(mods.addon)
    bpy.ops.ed.undo_push(message="before")
    assert bpy.ops.lcd.bake_texture("EXEC_DEFAULT", True, source="Src", target="Tgt") == {"FINISHED"}
    assert "Skin_on_Src" in bpy.data.images
    bpy.ops.ed.undo()
    assert "Skin_on_Src" not in bpy.data.images and "LCD_Skin_on_Src" not in bpy.data.materials
    assert not bpy.data.objects["Src"].material_slots


def _fake(mods, cls_name, **props):
    ops = mods.addon.operators
    defaults = dict(source="Src", target="Tgt", method="TEICHMULLER", free_unmatched=True,
                    landmark_prefix="LM_", uv_map="", source_uv_map="", image="", size=0,
                    margin=8, save="AUTO", show_material=True)
    options = ops.TRANSFER_REGISTRATION + ops.BAKE_OPTIONS if cls_name == "BakeJob" else ops.TRANSFER_REGISTRATION
    return fake_modal_run(bpy, ops.TransferRunner, {**defaults, **props}, job_class=cls_name, job_options=options)


def test_modal_bake_cancels_with_esc_and_writes_nothing(mods):
    src, tgt, img, px = pair(mods.addon)
    mods.last.clear()                                   # so it has a registration to step
    before = state(src), len(bpy.data.images)
    mods.addon.preferences.tick_seconds = 0.005
    try:
        op, ctx = _fake(mods, "BakeJob")
        assert op.start_modal(ctx) == {"RUNNING_MODAL"}
        timer = ctx.window_manager.added[0]
        assert op.modal(ctx, SimpleNamespace(type="TIMER", value="NOTHING", timer=timer)) \
            == {"RUNNING_MODAL"}
        assert op._job.result is None
        assert op.modal(ctx, SimpleNamespace(type="ESC", value="PRESS", timer=None)) == {"CANCELLED"}
        assert ctx.window_manager.removed == [timer]
        assert any("nothing written" in m for _k, m in op.reports)
        assert (state(src), len(bpy.data.images)) == before
        # and run to the end, it bakes
        op, ctx = _fake(mods, "BakeJob")
        assert op.start_modal(ctx) == {"RUNNING_MODAL"}
        timer = ctx.window_manager.added[0]
        for _ in range(100000):
            r = op.modal(ctx, SimpleNamespace(type="TIMER", value="NOTHING", timer=timer))
            if r != {"RUNNING_MODAL"}:
                break
        assert r == {"FINISHED"} and "Skin_on_Src" in bpy.data.images
        updates = [p[1] for p in ctx.window_manager.progress if p[0] == "update"]
        assert updates == sorted(updates)
    finally:
        mods.addon.preferences.tick_seconds = 0.05


# ---------------------------------------------------------------- shape keys


def target_keys(tgt):
    """Basis, 'smile' (slider 0..2, masked by group 'mouth'), 'wide' relative to 'smile'."""
    co = np.array([v.co[:] for v in tgt.data.vertices])
    tgt.shape_key_add(name="Basis")
    smile = tgt.shape_key_add(name="smile")
    smile.slider_max = 2.0
    D1 = np.c_[0.02 * co[:, 1], 0.1 * np.sin(co[:, 0]), 0.05 * co[:, 0]]
    smile.data.foreach_set("co", (co + D1).astype(np.float32).ravel())
    g = tgt.vertex_groups.new(name="mouth")
    g.add(list(range(50)), 1.0, "REPLACE")
    smile.vertex_group = "mouth"
    wide = tgt.shape_key_add(name="wide")
    wide.relative_key = smile
    wide.slider_min = -1.0
    D2 = np.c_[0.03 * co[:, 0], np.zeros(len(co)), 0.02 * co[:, 1]]
    wide.data.foreach_set("co", (co + D1 + D2).astype(np.float32).ravel())
    return co, D1, D2


def test_shape_keys_land_on_the_source_basis_through_both_transforms(mods):
    src, tgt, img, px = pair(mods.addon)
    co_t, D1, D2 = target_keys(tgt)
    src.vertex_groups.new(name="mouth")
    assert bpy.ops.lcd.transfer_shape_keys(source="Src", target="Tgt") == {"FINISHED"}
    kb = src.data.shape_keys.key_blocks
    assert [k.name for k in kb] == ["Basis", "smile", "wide"]
    assert kb["smile"].slider_max == 2.0 and kb["smile"].vertex_group == "mouth"
    assert kb["wide"].relative_key.name == "smile" and kb["wide"].slider_min == -1.0
    assert kb["smile"].relative_key.name == "Basis"
    # expected: world offsets of the target (its linear part), carried, back to source space
    job = mods.transfer_job.ShapeKeyJob(bpy.context, source="Src", target="Tgt")
    reg = mods.last.fetch(job._key)
    L_t = np.array(tgt.matrix_world)[:3, :3]
    L_s = np.array(src.matrix_world)[:3, :3]
    F_t = np.array([p.vertices[:] for p in tgt.data.polygons])
    basis = shape_key_co(src, "Basis")
    for name, D in (("smile", D1), ("wide", D1 + D2)):
        carried = mods.shapes.transfer_offsets(F_t, reg["target_face"], reg["target_bary"], D @ L_t.T)
        want = basis + carried @ np.linalg.inv(L_s).T
        assert np.abs(shape_key_co(src, name) - want).max() < 1e-5
    # the source's vertex i is near its counterpart: the offsets nearly match by vertex id,
    # rescaled from the target's space (scale 0.5) to the source's
    got = shape_key_co(src, "smile") - basis
    want = (D1 @ L_t.T) @ np.linalg.inv(L_s).T
    assert np.median(np.linalg.norm(got - want, axis=1)) < 0.2 * np.median(np.linalg.norm(want, axis=1))


def test_a_second_transfer_replaces_its_keys_and_leaves_the_others(mods):
    src, tgt, img, px = pair(mods.addon)
    target_keys(tgt)
    src.shape_key_add(name="Basis")
    mine = src.shape_key_add(name="MyKey")
    mine_co = shape_key_co(src, "MyKey") + 1.0
    mine.data.foreach_set("co", mine_co.astype(np.float32).ravel())
    mine_co = shape_key_co(src, "MyKey")
    assert bpy.ops.lcd.transfer_shape_keys(source="Src", target="Tgt") == {"FINISHED"}
    src.data.shape_keys.key_blocks["smile"].value = 0.7
    first = shape_key_co(src, "smile")
    k = tgt.data.shape_keys.key_blocks["smile"]
    co = np.empty(len(k.data) * 3, np.float32)
    k.data.foreach_get("co", co)
    k.data.foreach_set("co", (co * 1.01).astype(np.float32))
    assert bpy.ops.lcd.transfer_shape_keys(source="Src", target="Tgt") == {"FINISHED"}
    kb = src.data.shape_keys.key_blocks
    assert [x.name for x in kb] == ["Basis", "MyKey", "smile", "wide"]
    assert np.abs(shape_key_co(src, "MyKey") - mine_co).max() == 0
    assert np.abs(shape_key_co(src, "smile") - first).max() > 1e-4
    assert abs(kb["smile"].value - 0.7) < 1e-6                  # the user's slider kept


def test_shape_key_errors_write_nothing(mods):
    src, tgt, img, px = pair(mods.addon)
    before = state(src)
    with pytest.raises(RuntimeError, match="no shape keys besides its basis"):
        bpy.ops.lcd.transfer_shape_keys(source="Src", target="Tgt")
    tgt.shape_key_add(name="Basis")
    with pytest.raises(RuntimeError, match="no shape keys besides its basis"):
        bpy.ops.lcd.transfer_shape_keys(source="Src", target="Tgt")
    assert state(src) == before and src.data.shape_keys is None


def test_a_mask_group_the_source_lacks_is_dropped_with_a_warning(mods):
    src, tgt, img, px = pair(mods.addon)
    target_keys(tgt)
    op, ctx = _fake(mods, "ShapeKeyJob")
    assert op.execute(ctx) == {"FINISHED"}
    assert src.data.shape_keys.key_blocks["smile"].vertex_group == ""
    assert any("no vertex group 'mouth'" in m for _k, m in op.reports)


def test_shape_key_transfer_is_one_undo_step(mods):
    src, tgt, img, px = pair(mods.addon)
    target_keys(tgt)
    bpy.ops.ed.undo_push(message="before")
    assert bpy.ops.lcd.transfer_shape_keys("EXEC_DEFAULT", True, source="Src", target="Tgt") \
        == {"FINISHED"}
    assert bpy.data.objects["Src"].data.shape_keys is not None
    bpy.ops.ed.undo()
    assert bpy.data.objects["Src"].data.shape_keys is None
