"""scripts/fit_picture.py: on two small generated faces it registers both ways, renders and
writes a labelled picture whose two maps differ; on the shared Surrey face its texture
carries the face's ibug contours."""

import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest

from helpers import DATA, REPO

MAX_BYTES = 300_000


def _module():
    spec = importlib.util.spec_from_file_location("fit_picture", REPO / "scripts" / "fit_picture.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fit_picture_on_small_faces(tmp_path):
    pytest.importorskip("bpy")
    plt = pytest.importorskip("matplotlib.pyplot")
    sys.path.insert(0, str(REPO))
    from solver.demo_faces import demo_face
    from solver.io.write_obj import write_obj

    for which, resolution in (("source", 0.08), ("target", 0.07)):   # about 900 and 1200 faces
        V, F, uv, L = demo_face(which, resolution=resolution)
        write_obj(tmp_path / f"{which}.obj", V, F, uv if which == "target" else None)
        (tmp_path / f"{which}.landmarks.json").write_text(json.dumps(L))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "fit_picture.py"), "--source",
                        str(tmp_path / "source.obj"), "--target", str(tmp_path / "target.obj"), "--out",
                        str(out), "--width", "300", "--samples", "1", "--texture", "256", "--docs",
                        str(tmp_path / "docs")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    picture = plt.imread(out / "fit_vs_teichmuller.png")
    assert picture.shape[1] == 300 and picture[..., :3].std() > 0.1             # not blank
    jpg = tmp_path / "docs" / "fit_vs_teichmuller.jpg"
    assert 0 < jpg.stat().st_size < MAX_BYTES
    report = json.loads((out / "fit_picture.json").read_text())
    assert set(report["register_seconds"]) == {"TEICHMULLER", "FIT"}
    assert report["ibug_scores"] == {"TEICHMULLER": None, "FIT": None}           # no ibug points here
    teich, fit = (plt.imread(out / f"Source_{m}.png")[..., :3] for m in ("teichmuller", "fit"))
    for img in (teich, fit):
        blue = (img[..., 2] > img[..., 0] + 0.1).mean()          # the checkerboard's blue squares
        cream = (img[..., 0] > img[..., 2] + 0.03).mean()        # and its cream ones
        assert blue > 0.05 and cream > 0.05
    assert teich.shape == fit.shape and np.abs(teich - fit).mean() > 0.01      # two different maps


def test_texture_carries_the_targets_ibug_contours():
    pytest.importorskip("matplotlib")
    if not (DATA / "sfm" / "sfm_mean.obj").exists():
        pytest.skip("shared data not found")
    fp = _module()
    path = DATA / "sfm" / "sfm_mean.obj"
    mesh, _ = fp.read_face(path)
    ibug = fp.ibug_vertices(path)
    assert len(ibug) == 50 and ibug[9] == 33                         # the chin (sfm_landmarks.json)

    def red(img):
        return (img[..., 0] > 180) & (img[..., 1] < 60) & (img[..., 2] < 60)

    plain = fp.grid_texture(mesh, {}, size=256)
    drawn = fp.grid_texture(mesh, ibug, size=256)
    assert not red(plain).any() and red(drawn).mean() > 0.002
    uv = fp.vertex_uv(mesh)
    u, v = uv[ibug[52]]                       # the top of the upper lip is on a red line
    i, j = int((1 - v) * 256), int(u * 256)
    assert red(drawn)[max(i - 2, 0):i + 3, max(j - 2, 0):j + 3].any()
