"""scripts/demo.py's pictures: written, small enough for the README, and a |mu| colour scale
that covers the data or says that it clips (never clips silently)."""

import importlib.util
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from helpers import REPO

MAX_BYTES = 300_000
#: The pictures the README shows, in docs/images, written there by `make demo`.
README_PICTURES = ("demo_render.jpg", "checkerboard.png", "mu.png")


def _demo_module():
    pytest.importorskip("matplotlib")
    spec = importlib.util.spec_from_file_location("demo", REPO / "scripts" / "demo.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_mu_scale_covers_the_range_or_clips_above_a_percentile():
    demo = _demo_module()
    rng = np.random.default_rng(2)
    even = rng.uniform(0.05, 0.3, 5000)                  # no long tail: the whole range
    cap, clips = demo.mu_scale(even)
    assert not clips and cap >= even.max() and cap - even.max() <= 0.05
    tail = np.r_[even, [0.9, 0.95]]                      # two outliers: clip, and say so
    cap, clips = demo.mu_scale(tail)
    assert clips and np.quantile(tail, 0.99) <= cap < 0.9
    assert demo.mu_scale(np.zeros(10)) == (0.05, False)  # identity: a scale, not 0 to 0


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """scripts/demo.py run once into a temporary folder (its --docs copies there too)."""
    pytest.importorskip("matplotlib")
    out = tmp_path_factory.mktemp("demo")
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "demo.py"), "--out", str(out),
                        "--docs", str(out / "docs")], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return out


def test_demo_writes_the_pictures_small_enough_to_embed(demo_run):
    plt = pytest.importorskip("matplotlib.pyplot")
    for name in ("mu.png", "checkerboard.png", "disks.png", "target_texture.png"):
        img = plt.imread(demo_run / name)
        assert img.shape[0] > 300 and img[..., :3].std() > 0.05, name   # a real picture
    for name in ("mu.png", "checkerboard.png"):
        size = (demo_run / name).stat().st_size
        assert 0 < size < MAX_BYTES, (name, size)
        assert (demo_run / "docs" / name).read_bytes() == (demo_run / name).read_bytes()


def test_mu_picture_scale_covers_the_data_or_says_it_clips(demo_run):
    """mu_scale.json is the colour bar as drawn; the data comes from registration.npz."""
    plt = pytest.importorskip("matplotlib.pyplot")
    scale = json.loads((demo_run / "mu_scale.json").read_text())
    R = np.load(demo_run / "registration.npz")
    folded = R["folded"]
    assert folded.dtype == bool and folded.shape == R["mu"].shape
    shown = np.abs(R["mu"])[~folded]
    assert abs(scale["data_max"] - shown.max()) < 1e-12
    assert scale["vmin"] == 0.0
    # Covers the data, or the colour bar carries the "> cap" arrow (never a silent clip).
    assert scale["cap"] >= shown.max() or scale["clips"]
    assert scale["clips"] == bool(shown.max() > scale["cap"])
    assert scale["faces_over_cap"] == int(np.count_nonzero(shown > scale["cap"]))
    assert scale["folded_faces"] == int(folded.sum())
    summary = json.loads((demo_run / "summary.json").read_text())
    assert scale["folded_faces"] == summary["surface_folds"]
    # The fold colour is in the picture (its legend entry at least), and is off the ramp.
    img = (plt.imread(demo_run / "mu.png")[..., :3] * 255).round().astype(int)
    fold = np.array([int(scale["folded_colour"][i:i + 2], 16) for i in (1, 3, 5)])
    assert (np.abs(img - fold).max(axis=2) <= 2).sum() >= 20
    ramp = (plt.get_cmap(scale["colormap"])(np.linspace(0, 1, 256))[:, :3] * 255)
    assert np.linalg.norm(ramp - fold, axis=1).min() > 100


def test_readme_shows_the_committed_pictures_each_small():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    top = readme[:readme.index("\n## ")]                  # above the first section
    for name in README_PICTURES:
        path = REPO / "docs" / "images" / name
        assert path.exists(), f"{path} missing: run make demo"
        assert path.stat().st_size < MAX_BYTES, (name, path.stat().st_size)
        assert re.search(r"!\[[^\]]+\]\(docs/images/" + re.escape(name) + r"\)", top), name
