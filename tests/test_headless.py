"""The README's headless recipe works as written: with the ``bpy`` module (the script opens
the .blend and enables the add-on, which that module never loads by itself) and as Blender
runs it (the file already open, arguments after ``--``; no Blender binary here, so Blender's
state is reproduced in the module). A failing operator exits 1 and saves nothing."""

import re
import shlex
import subprocess
import sys

import numpy as np
import pytest

from helpers import REPO, shared_landmarks, shared_mesh

bpy = pytest.importorskip("bpy")

from test_addon import add_landmarks, addon, fresh, make_object  # noqa: E402,F401

SCRIPT = REPO / "scripts" / "lcd_headless.py"


def recipe(kind):
    """The README's command line for ``kind`` ('blender' or 'python'), joined."""
    text = (REPO / "README.md").read_text()
    block = re.search(r"```sh\n(blender -b scene\.blend --python-exit-code 1 --python scripts/lcd_headless\.py.*?)```",
                      text, re.S).group(1)
    lines = block.replace("\\\n", " ").splitlines()
    return next(line for line in lines if line.startswith("blender" if kind == "blender" else "python"))


@pytest.fixture
def scene(fresh, tmp_path):
    m = shared_mesh("mediapipe/canonical_face_model.obj")
    lm = shared_landmarks("mediapipe/canonical_face_model.obj")
    V = m.V
    Vt = np.c_[1.1 * V[:, 0], 0.9 * V[:, 1], V[:, 2] + 0.3 * np.sin(V[:, 0] / 4)]
    add_landmarks(fresh, make_object("A", V, m.F), lm)
    add_landmarks(fresh, make_object("B", Vt, m.F, uv=m.uv), lm)
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True)
    return path


def _check_saved(path, registered=True):
    bpy.ops.wm.open_mainfile(filepath=str(path))
    a = bpy.data.objects["A"]
    keys = a.data.shape_keys
    assert (keys is not None and "LCD_Target" in keys.key_blocks) == registered
    bpy.ops.wm.read_homefile(use_empty=True)


def test_the_recipe_with_the_bpy_module(scene):
    argv = shlex.split(recipe("python"))
    assert argv[:3] == ["python", "scripts/lcd_headless.py", "scene.blend"]
    argv = [sys.executable, str(SCRIPT), str(scene), *argv[3:]]
    p = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    _check_saved(scene)


def test_the_recipe_as_blender_runs_it(scene):
    # blender -b scene.blend ... --python scripts/lcd_headless.py -- ARGS: the file is open,
    # sys.argv is Blender's, the script reads what follows "--"
    argv = shlex.split(recipe("blender"))
    assert argv[:2] == ["blender", "-b"] and "--" in argv
    code = ("import bpy, runpy, sys; bpy.ops.wm.open_mainfile(filepath=sys.argv[1]); "
            "sys.argv = sys.argv[2:]; runpy.run_path(sys.argv[sys.argv.index('--python') + 1], "
            "run_name='__main__')")
    blender_argv = [a if a != "scene.blend" else str(scene) for a in argv]
    blender_argv = [a if a != "scripts/lcd_headless.py" else str(SCRIPT) for a in blender_argv]
    p = subprocess.run([sys.executable, "-c", code, str(scene), *blender_argv], cwd=REPO,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    _check_saved(scene)


def test_a_failing_operator_exits_1_and_saves_nothing(scene):
    p = subprocess.run([sys.executable, str(SCRIPT), str(scene), "--run",
                        "bpy.ops.lcd.register(source='A', target='Nope')", "--save"],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert p.returncode == 1
    assert "lcd_headless: error:" in p.stderr and "'Nope' does not exist" in p.stderr
    _check_saved(scene, registered=False)
