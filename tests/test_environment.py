"""A Python without the solver's dependencies is told which environment to use (one line,
not a traceback); the command ``make demo`` suggests runs with the project's Python; OBJ
files need nothing beyond numpy, PLY files name trimesh when it is missing."""

import json
import subprocess
import sys

import pytest

from helpers import GOOD_LM, REPO, disk_mesh, write_obj



@pytest.mark.parametrize("module", ["solver"])
def test_a_python_without_numpy_is_told_which_environment_to_use(tmp_path, module):
    # -S: no site-packages, so no numpy; run from the checkout, as `make demo` suggests
    p = subprocess.run([sys.executable, "-S", "-m", module, "register", "s.obj", "t.obj",
                        "--source-landmarks", "a.json", "--target-landmarks", "b.json", "--out",
                        str(tmp_path / "R.npz")], cwd=REPO, capture_output=True, text=True, timeout=60)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    for words in ("lcd: error:", "'numpy'", "lacks", ".venv/bin/python -m solver", "make demo",
                  "pip install -r requirements.txt"):
        assert words in lines[0], (words, lines[0])


def test_importing_without_numpy_explains_too():
    p = subprocess.run([sys.executable, "-S", "-c", f"import sys; sys.path.insert(0, {str(REPO)!r}); import solver"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 1
    assert p.stderr.strip().splitlines()[-1].startswith("ModuleNotFoundError: the LCD solver needs the Python "
                                                        "package 'numpy'")


def test_the_demo_suggests_the_projects_python(tmp_path):
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import demo
    finally:
        sys.path.pop(0)
    line = demo.cli_example(tmp_path)
    exe = sys.executable
    want = str(__import__("pathlib").Path(exe).relative_to(REPO)) if exe.startswith(str(REPO)) else "python"
    assert line.startswith(f"{want} -m solver register ")


def test_obj_needs_no_trimesh_and_ply_names_it(tmp_path, monkeypatch):
    from solver.errors import MeshError
    from solver.io.read_mesh import read_mesh

    # as a Python without trimesh (its submodules too, in case a test before imported them)
    for name in [m for m in sys.modules if m == "trimesh" or m.startswith("trimesh.")] + ["trimesh"]:
        monkeypatch.setitem(sys.modules, name, None)
    V, F = disk_mesh(3)
    m = read_mesh(write_obj(tmp_path / "m.obj", V, F))
    assert m.V.shape == V.shape
    ply = tmp_path / "m.ply"
    ply.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                   "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                   "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(MeshError) as e:
        read_mesh(ply)
    assert "'trimesh'" in str(e.value) and ".venv/bin/python" in str(e.value) and str(ply) in str(e.value)


def test_the_demo_command_runs_without_trimesh(tmp_path):
    """The suggested command on OBJ faces works in a Python that has no trimesh (blocked here)."""
    V, F = disk_mesh(5, jitter=0.2, seed=1)
    Vt, Ft = disk_mesh(5, z=lambda x, y: 0.2 * x * y, jitter=0.2, seed=2)
    s, t = write_obj(tmp_path / "s.obj", V, F), write_obj(tmp_path / "t.obj", Vt, Ft)
    a = tmp_path / "A.json"
    a.write_text(json.dumps(GOOD_LM))
    code = ("import sys; sys.modules['trimesh'] = None; from solver.cli import main; "
            f"sys.exit(main(['register', {str(s)!r}, {str(t)!r}, '--source-landmarks', {str(a)!r}, "
            f"'--target-landmarks', {str(a)!r}, '--out', {str(tmp_path / 'R.npz')!r}, '--quiet']))")
    p = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "R.npz").is_file()
