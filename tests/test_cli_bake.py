"""`python -m solver bake`: the baked texture and the shape files are what the library gives;
bad input exits 2 with one line and writes nothing."""

import json

import numpy as np
import pytest

from helpers import disk_mesh, write_obj
from test_cli import GOOD_LM, run
from transfer_cases import smooth_texture

from solver.bake import bake_texture
from solver.io.read_image import png_bytes, read_image
from solver.io.read_mesh import read_mesh
from solver.shape_transfer import transfer_shape_keys


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """A registered pair of small disks with UVs, a texture and two target shapes."""
    tmp = tmp_path_factory.mktemp("bake")
    Vs, Fs = disk_mesh(5, jitter=0.2, seed=1)
    Vt, Ft = disk_mesh(5, z=lambda x, y: 0.2 * x * y, jitter=0.2, seed=2)
    uv_s = 0.5 + 0.45 * Vs[:, :2]
    uv_t = 0.5 + 0.4 * Vt[:, [1, 0]]
    src = write_obj(tmp / "src.obj", Vs, Fs, uv_s, Fs)
    tgt = write_obj(tmp / "tgt.obj", Vt, Ft, uv_t, Ft)
    (tmp / "A.json").write_text(json.dumps(GOOD_LM))
    res = tmp / "R.npz"
    p = run("register", src, tgt, "--source-landmarks", tmp / "A.json", "--target-landmarks",
            tmp / "A.json", "--out", res, "--quiet")
    assert p.returncode == 0, p.stderr
    img = tmp / "tex.png"
    tex = np.concatenate([smooth_texture(32), np.ones((32, 32, 1), np.float32)], axis=2)
    img.write_bytes(png_bytes(tex))
    shapes = []
    for name, dz in (("jaw_open", 0.1), ("smile", -0.05)):
        V = Vt.copy()
        V[:, 2] += dz * V[:, 0]
        shapes.append(write_obj(tmp / f"{name}.obj", V, Ft))

    class Case:
        pass

    c = Case()
    c.tmp, c.src, c.tgt, c.res, c.img, c.shapes = tmp, src, tgt, res, img, shapes
    return c


def bake(c, *extra):
    return run("bake", c.src, c.tgt, c.res, *map(str, extra))


def test_bake_writes_the_librarys_texture(case):
    out = case.tmp / "baked.png"
    p = bake(case, "--image", case.img, "--out", out, "--size", 40, "--margin", 2)
    assert p.returncode == 0, p.stderr
    got = read_image(out)
    assert got.shape == (40, 40, 4) and got.dtype == np.uint8
    s, t = read_mesh(case.src), read_mesh(case.tgt)
    with np.load(case.res) as z:
        want = bake_texture(s.F, s.uv, z["disk_map"], z["target_disk"], t.F, t.uv,
                            read_image(case.img), size=40, margin=2)
    assert np.array_equal(got, read_image_bytes(png_bytes(want.image), case.tmp))
    assert (got[..., 3] == 0).any() and (got[..., 3] == 255).mean() > 0.5


def read_image_bytes(data, tmp):
    p = tmp / "roundtrip.png"
    p.write_bytes(data)
    return read_image(p)


def test_bake_writes_the_shapes_as_the_source_file_with_new_positions(case):
    out = case.tmp / "keys"
    p = bake(case, "--target-shapes", *case.shapes, "--out-shapes", out)
    assert p.returncode == 0, p.stderr
    assert sorted(x.name for x in out.iterdir()) == ["jaw_open.obj", "smile.obj"]
    s, t = read_mesh(case.src), read_mesh(case.tgt)
    with np.load(case.res) as z:
        want = transfer_shape_keys(s.V, t.V, t.F, z["target_face"], z["target_bary"],
                                   {x.stem: read_mesh(x).V for x in case.shapes})
    for name, X in want.items():
        text = (out / f"{name}.obj").read_text().splitlines()
        orig = case.src.read_text().splitlines()
        assert [x for x in text if not x.startswith("v ")] == [x for x in orig if not x.startswith("v ")]
        got = read_mesh(out / f"{name}.obj")
        assert np.abs(got.V - X).max() < 1e-8 and np.array_equal(got.F, s.F)


@pytest.mark.parametrize("extra, words", [
    (["--image", "IMG"], ["--image and --out go together"]),
    ([], ["nothing to do"]),
    (["--target-shapes", "S0"], ["--target-shapes and --out-shapes go together"]),
])
def test_usage_mistakes(case, extra, words):
    extra = [str(case.img) if e == "IMG" else str(case.shapes[0]) if e == "S0" else e for e in extra]
    p = bake(case, *extra)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert all(w in p.stderr for w in words), p.stderr


def test_a_shape_of_another_mesh_writes_nothing(case):
    V, F = disk_mesh(4)
    other = write_obj(case.tmp / "other.obj", V, F)
    out = case.tmp / "never"
    png = case.tmp / "never.png"
    p = bake(case, "--image", case.img, "--out", png, "--target-shapes", case.shapes[0], other,
             "--out-shapes", out)
    assert p.returncode == 2, p.stderr
    line = p.stderr.strip().splitlines()
    assert len(line) == 1 and "other.obj" in line[0] and "target's vertex order" in line[0]
    assert not out.exists() and not png.exists()


def test_a_registration_of_other_meshes_is_refused(case):
    V, F = disk_mesh(4)
    other = write_obj(case.tmp / "small.obj", V, F, 0.5 + 0.4 * V[:, :2], F)
    png = case.tmp / "never2.png"
    p = run("bake", other, case.tgt, case.res, "--image", case.img, "--out", png)
    assert p.returncode == 2 and "made for these two meshes" in p.stderr, p.stderr
    assert not png.exists()


def test_a_source_without_uvs_is_named(case):
    s = read_mesh(case.src)
    bare = write_obj(case.tmp / "bare.obj", s.V, s.F)
    png = case.tmp / "never3.png"
    p = run("bake", bare, case.tgt, case.res, "--image", case.img, "--out", png)
    assert p.returncode == 2 and "bare.obj: no UVs to bake into" in p.stderr, p.stderr
    # the layout can come from another file of the same mesh
    p = run("bake", bare, case.tgt, case.res, "--image", case.img, "--out", png, "--source-uv",
            case.src, "--size", 16)
    assert p.returncode == 0, p.stderr
    assert read_image(png).shape == (16, 16, 4)


def test_obj_with_positions_keeps_everything_but_the_positions():
    from solver.io.write_obj import obj_with_positions

    text = ("# a quad\r\nmtllib m.mtl\r\nv 0 0 0 1 0 0\r\nv 1 0 0\r\nv 1 1 0\r\nv 0 1 0\r\n"
            "vt 0 0\r\nusemtl skin\r\nf 1/1 2/1 3/1 4/1\r\n")
    V = np.array([[0.5, 0, 0], [1, 0.25, 0], [1, 1, 2], [0, 1, -1.5]])
    out = obj_with_positions(text.encode(), V).decode()
    lines = out.split("\n")
    assert lines[2] == "v 0.5 0 0 1 0 0\r"                 # vertex colour kept, CRLF kept
    assert [x for x in lines if not x.startswith("v ")] == [x for x in text.split("\n") if not x.startswith("v ")]
    assert obj_with_positions(text.encode(), V[:3]) is None  # not the file's vertices: no
