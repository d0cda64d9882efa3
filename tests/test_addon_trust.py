"""The add-on never hides a fold and never changes what the user did not ask for (the
``bpy`` module, loaded as in tests/test_addon.py): the render UV map stays, a second run the
other way reads the mesh's own UVs, *Add* does not silently move a landmark, shape keys the
meshes show are said to be left out, LCD_Target starts at 0 on every Blender, folds are
marked (``lcd_folded``), counted and warned about, and the panel shows the solver's summary."""

import importlib
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from test_addon import (_Layout, _fake_run, add_landmarks, addon, attribute, face_pair,  # noqa: E402,F401
                        fresh, group_members, grid, make_object, shape_key_co, world)

PACKAGE = "bl_ext.lcd_pytest.lcd"


def run(op, ctx):
    """A RegisterRunner driven to the end (execute), with its reports."""
    assert op.execute(ctx) == {"FINISHED"}, op.reports
    return op.reports


def own_uvs(obj, seed=3):
    """Give ``obj`` a UV map 'Own' of its own (random per corner), make it active and render."""
    layer = obj.data.uv_layers.new(name="Own")
    uv = np.random.default_rng(seed).uniform(0, 1, (len(obj.data.loops), 2)).astype(np.float32)
    layer.uv.foreach_set("vector", uv.ravel())
    obj.data.uv_layers.active = layer
    layer.active_render = True
    return uv


def test_the_render_uv_map_stays_and_a_second_run_reads_the_meshs_own_uvs(fresh):
    src, tgt, lm = face_pair(fresh)
    own = own_uvs(src)
    assert bpy.ops.lcd.register(source="Src", target="Tgt") == {"FINISHED"}
    uvs = src.data.uv_layers
    assert uvs["Own"].active_render and not uvs["LCD_Transfer"].active_render
    # Roles swapped: the default Target UVs are Src's own map, never its LCD_Transfer.
    assert bpy.ops.lcd.register(source="Tgt", target="Src") == {"FINISHED"}
    md = fresh.mesh_data
    got = md.corner_uvs(tgt.data, "LCD_Transfer")
    lv_t, lv_s = md.loop_vertices(tgt.data), md.loop_vertices(src.data)
    for name, vid in lm.items():  # at a landmark, Src's own UV of that vertex
        want = own[lv_s == vid]
        for u in got[lv_t == vid]:
            assert np.min(np.linalg.norm(want - u, axis=1)) < 1e-5, name


def test_add_landmark_does_not_move_one_silently(fresh, capfd):
    V, F = grid()
    obj = make_object("G", V, F)
    bpy.context.view_layer.objects.active = obj
    sel = np.zeros(len(V), dtype=bool)
    sel[30] = True
    obj.data.vertices.foreach_set("select", sel)
    assert bpy.ops.lcd.add_landmark(name="nose_tip") == {"FINISHED"}
    sel[:] = False
    sel[40] = True
    obj.data.vertices.foreach_set("select", sel)
    with pytest.raises(RuntimeError, match="already has landmark 'LM_nose_tip' .vertex 30.*replace"):
        bpy.ops.lcd.add_landmark(name="nose_tip")
    assert group_members(obj, "LM_nose_tip") == {30: 1.0}
    capfd.readouterr()
    assert bpy.ops.lcd.add_landmark(name="nose_tip", replace=True) == {"FINISHED"}
    assert group_members(obj, "LM_nose_tip") == {40: 1.0}
    assert "moved landmark 'LM_nose_tip' from vertex 30 to vertex 40" in capfd.readouterr().out


def test_shape_keys_the_meshes_show_are_said_to_be_left_out(fresh):
    src, tgt, lm = face_pair(fresh)
    tgt.shape_key_add(name="Basis", from_mix=False)
    smile = tgt.shape_key_add(name="smile", from_mix=False)
    co = np.empty(3 * len(tgt.data.vertices), np.float32)
    smile.data.foreach_get("co", co)
    smile.data.foreach_set("co", co + 0.3)
    smile.value = 0.7
    log = []
    bpy.context.scene.lcd.source, bpy.context.scene.lcd.target = src, tgt
    fresh.panels.LCD_PT_main.draw(SimpleNamespace(layout=_Layout(log)), bpy.context)
    labels = [kw.get("text") for name, _a, kw in log if name == "label"]
    assert "Target shows shape keys: its basis is registered" in labels
    op, ctx = _fake_run(fresh)
    reports = run(op, ctx)
    warn = [m for kind, m in reports if "WARNING" in kind]
    assert any("target 'Tgt' shows shape keys ('smile' at 0.70)" in m and "basis" in m for m in warn), warn
    # and it did register the basis: the morph hits the target landmarks where the basis has them
    K = world(src, shape_key_co(src, "LCD_Target"))
    Vt = world(tgt, shape_key_co(tgt, "Basis"))
    for vid in lm.values():
        assert np.linalg.norm(K[vid] - Vt[vid]) < 1e-4


def test_lcd_target_starts_at_zero_and_a_rerun_keeps_the_users_value(fresh):
    src, tgt, lm = face_pair(fresh)
    assert bpy.ops.lcd.register(source="Src", target="Tgt") == {"FINISHED"}
    kb = src.data.shape_keys.key_blocks["LCD_Target"]
    assert kb.value == 0.0  # the source shows its own shape (Blender 5.0 alone would say 1)
    kb.value = 0.6
    assert bpy.ops.lcd.register(source="Src", target="Tgt") == {"FINISHED"}
    assert src.data.shape_keys.key_blocks["LCD_Target"].value == pytest.approx(0.6)


def _with_folds(monkeypatch, addon, faces):
    """The solver's registration with the faces ``faces`` marked folded (the add-on shows
    what the solver says; a real fold-free run has none to show)."""
    rj = addon.register_job
    real = rj.solver_api
    seen = {}

    def api():
        out = real()
        inner = out["iter_register"]

        def iter_register(*a, **k):
            reg = yield from inner(*a, **k)
            folded = reg.folded.copy()
            folded[faces] = True
            reg = reg._replace(folded=folded, summary={**reg.summary, "surface_folds": int(folded.sum())})
            seen["reg"] = reg
            return reg
        return {**out, "iter_register": iter_register}
    monkeypatch.setattr(rj, "solver_api", api)
    return seen


def test_folds_are_marked_counted_and_warned_about(fresh, monkeypatch):
    src, tgt, lm = face_pair(fresh)
    faces = [5, 17, 40]
    seen = _with_folds(monkeypatch, fresh, faces)
    op, ctx = _fake_run(fresh)
    reports = run(op, ctx)
    reg = seen["reg"]
    attr = src.data.attributes["lcd_folded"]
    assert (attr.data_type, attr.domain) == ("BOOLEAN", "FACE")
    folded = np.zeros(len(attr.data), dtype=bool)
    attr.data.foreach_get("value", folded)
    assert np.array_equal(folded, reg.folded)  # all triangles: one per face
    col = attribute(src, "lcd_mu_color")
    red = (col[:, 0] > 0.9) & (col[:, 1] < 0.05) & (col[:, 2] < 0.05)
    poly = fresh.mesh_data.loop_polygons(src.data)
    assert set(poly[red]) == set(faces)
    s = bpy.context.scene.lcd.summary
    assert s.folded_faces == len(faces) == reg.summary["surface_folds"]
    assert any("WARNING" in kind and "3 triangles of 'Src' fold over" in m for kind, m in reports)
    log = []
    fresh.panels.LCD_PT_result.draw(SimpleNamespace(layout=_Layout(log)), bpy.context)
    errors = [kw.get("text") for name, _a, kw in log if name == "label" and kw.get("icon") == "ERROR"]
    assert errors and "folded on the target: 3" in errors[0]


def test_the_panel_shows_the_solvers_summary(fresh, monkeypatch):
    src, tgt, lm = face_pair(fresh)
    seen = _with_folds(monkeypatch, fresh, [])
    op, ctx = _fake_run(fresh)
    run(op, ctx)
    want = seen["reg"].summary
    s = bpy.context.scene.lcd.summary
    for key in ("mu_max", "mu_mean", "landmark_error", "landmark_error_relative"):
        assert getattr(s, key) == pytest.approx(want[key], rel=1e-6, abs=1e-12), key
    # the one mean: area-weighted over the source's triangles (the solver works in world space)
    V = world(src, np.array([v.co for v in src.data.vertices]))
    F = fresh.mesh_data.loop_triangles(src.data).F
    area = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    assert want["mu_mean"] == pytest.approx(np.sum(area * np.abs(seen["reg"].mu)) / area.sum(), rel=1e-6)
