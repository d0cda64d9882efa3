"""``pip install .`` and ``pip install -e .`` (pyproject.toml): the ``solver`` package and the
``lcd`` command, the interface of ``python -m solver``, from any folder; the README's Python
snippets run outside the checkout.

Into throwaway environments under the test's temporary folder (never the project's
``.venv``): the package installed with ``--no-deps`` into a fresh venv that reuses this
environment's installed packages (a ``.pth`` file), from a copy of the checkout (so the
build leaves nothing in it). The build backend is in the tree and needs nothing (no
network, no setuptools).
"""

import json
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from helpers import GOOD_LM, REPO, disk_mesh, write_obj

COPY_SKIP = {".git", ".venv", ".venv-peers", "wheels", "out", "build", "dist", "__pycache__",
             ".pytest_cache"}


def _venv(root):
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True, timeout=120)
    py = root / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    (site / "reuse_project_packages.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return py


def _install(py, *args):
    p = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--quiet", "--no-deps",
                        "--no-index", *map(str, args)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr


@pytest.fixture(scope="module")
def checkout(tmp_path_factory):
    dst = tmp_path_factory.mktemp("install") / "lcd-checkout"
    shutil.copytree(REPO, dst, ignore=lambda d, names: [n for n in names if n in COPY_SKIP or n.endswith(".egg-info")])
    return dst


@pytest.fixture(scope="module")
def installed(checkout, tmp_path_factory):
    py = _venv(tmp_path_factory.mktemp("venv") / "v")
    _install(py, checkout)
    return py


@pytest.fixture(scope="module")
def editable(checkout, tmp_path_factory):
    py = _venv(tmp_path_factory.mktemp("venv_e") / "v")
    _install(py, "-e", checkout)
    return py


@pytest.fixture
def inputs(tmp_path):
    """Files named as in the README, in a folder outside any checkout."""
    V, F = disk_mesh(5, jitter=0.2, seed=1)
    Vt, Ft = disk_mesh(5, z=lambda x, y: 0.2 * x * y, jitter=0.2, seed=2)
    write_obj(tmp_path / "source.obj", V, F, 0.5 + 0.45 * V[:, :2], F)
    write_obj(tmp_path / "target.obj", Vt, Ft, 0.5 + 0.4 * Vt[:, [1, 0]], Ft)
    smile = Vt.copy()
    smile[:, 2] += 0.1 * smile[:, 0]
    write_obj(tmp_path / "target_smile.obj", smile, Ft)
    for side in ("source", "target"):
        (tmp_path / f"{side}.landmarks.json").write_text(json.dumps(GOOD_LM))
    from solver.io.read_image import png_bytes

    (tmp_path / "target.png").write_bytes(png_bytes(np.random.default_rng(0).uniform(0, 1, (16, 16, 4))))
    return tmp_path


def _run(args, cwd):
    return subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True, timeout=300)


def _readme_python():
    """The README's Python section: its code blocks, as one program."""
    text = (REPO / "README.md").read_text()
    section = text[text.index("\n## Python\n"):text.index("\n## Blender\n")]
    return "\n".join(re.findall(r"```python\n(.*?)```", section, re.S))


def test_the_package_and_the_lcd_command_work_from_any_folder(installed, inputs):
    bin_ = installed.parent
    p = _run([installed, "-c", "import solver; print(solver.__file__)"], inputs)
    assert p.returncode == 0 and str(REPO) not in p.stdout and "site-packages" in p.stdout, p.stdout + p.stderr
    p = _run([bin_ / "lcd", "--help"], inputs)
    assert p.returncode == 0 and p.stdout.startswith("usage: lcd ") and "register" in p.stdout
    p = _run([bin_ / "lcd", "register", "source.obj", "target.obj", "--source-landmarks", "source.landmarks.json",
              "--target-landmarks", "target.landmarks.json", "--out", "R.npz", "--summary", "S.json", "--quiet"],
             inputs)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    assert json.loads((inputs / "S.json").read_text())["surface_folds"] == 0
    p = _run([bin_ / "lcd", "register", "source.obj", "target.obj", "--source-landmarks", "source.landmarks.json",
              "--target-landmarks", "target.landmarks.json", "--out", "source.obj"], inputs)
    assert p.returncode == 2 and p.stderr.startswith("lcd: error: ")  # the same checks as python -m solver


def test_the_readme_python_runs_outside_the_checkout(installed, inputs):
    code = _readme_python() + "\nassert keys['smile'].shape == src.V.shape and baked.image.shape[2] == 4\n"
    code = code.replace("size=2048", "size=64")  # (the README's size; small here)
    p = _run([installed, "-c", code], inputs)
    assert p.returncode == 0, p.stdout + p.stderr


def test_an_editable_install_is_the_checkout(editable, checkout, inputs):
    p = _run([editable, "-c", "import solver; print(solver.__file__)"], inputs)
    assert p.returncode == 0 and p.stdout.strip() == str(checkout / "solver" / "__init__.py"), p.stdout + p.stderr
    p = _run([editable.parent / "lcd", "--help"], inputs)
    assert p.returncode == 0 and p.stdout.startswith("usage: lcd ")
