"""scripts/demo_blender.py end to end on small inputs: a .blend with every output and a PNG."""

import json
import subprocess
import sys

import numpy as np
import pytest

from helpers import REPO, shared_landmarks, shared_mesh


def _write_obj(path, V, F, uv=None):
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in V]
    if uv is None:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    else:
        lines += [f"vt {u:.9g} {v:.9g}" for u, v in uv.reshape(-1, 2)]
        lines += [f"f {a + 1}/{3 * i + 1} {b + 1}/{3 * i + 2} {c + 1}/{3 * i + 3}"
                  for i, (a, b, c) in enumerate(F)]
    path.write_text("\n".join(lines) + "\n")


def test_demo_blender_writes_blend_and_render(tmp_path):
    pytest.importorskip("bpy")
    plt = pytest.importorskip("matplotlib.pyplot")
    m = shared_mesh("mediapipe/canonical_face_model.obj")
    lm = shared_landmarks("mediapipe/canonical_face_model.obj")
    Vt = m.V * [1.1, 0.95, 1.0]
    _write_obj(tmp_path / "source_face.obj", m.V, m.F)
    _write_obj(tmp_path / "target_face.obj", Vt, m.F, m.uv)
    for name in ("source_face", "target_face"):
        (tmp_path / f"{name}.landmarks.json").write_text(json.dumps(lm))
    checker = ((np.indices((64, 64)).sum(0) // 8) % 2).astype(float)
    plt.imsave(tmp_path / "target_texture.png", checker, cmap="gray")
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "demo_blender.py"), "--demo",
                        str(tmp_path), "--samples", "1", "--width", "96", "--docs",
                        str(tmp_path / "docs")],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    png = tmp_path / "demo_render.png"
    assert png.stat().st_size > 0 and (tmp_path / "demo.blend").stat().st_size > 0
    img = plt.imread(png)
    assert img.shape[:2] == (43, 96) and img[..., :3].std() > 0.02      # not a blank frame
    jpg = tmp_path / "docs" / "demo_render.jpg"                          # the README's copy
    assert 0 < jpg.stat().st_size < 300_000 and plt.imread(jpg).shape[:2] == (43, 96)

    # The saved .blend holds every output (checked in a fresh process, no add-on needed).
    check = ("import bpy, json; bpy.ops.wm.open_mainfile(filepath=%r); me = bpy.data.objects"
             "['Source'].data; print('RESULT:' + json.dumps([sorted(l.name for l in me.uv_layers),"
             " [k.name for k in me.shape_keys.key_blocks], sorted(a.name for a in me.attributes"
             " if a.name.startswith('lcd_')), bool(bpy.data.images[0].packed_file),"
             " sorted(o.name for o in bpy.data.objects if o.type == 'MESH')]))"
             % str(tmp_path / "demo.blend"))
    r = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, timeout=300)
    line = [l for l in r.stdout.splitlines() if l.startswith("RESULT:")]
    assert line, r.stdout[-2000:] + r.stderr[-2000:]
    uv, keys, attrs, packed, objects = json.loads(line[0][7:])
    assert {"LCD_Transfer", "LCD_Disk"} <= set(uv) and keys == ["Basis", "LCD_Target"]
    assert attrs == ["lcd_folded", "lcd_mu", "lcd_mu_abs", "lcd_mu_color", "lcd_registered"] and packed
    assert objects == ["Source", "Source (plain)", "Target"]
