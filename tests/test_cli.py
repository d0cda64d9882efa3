"""The command line: bad input exits 2 with one stderr line and writes nothing; real runs
write complete outputs."""

import importlib.util
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from helpers import GOOD_LM, REPO, disk_mesh, write_obj



def run(*args, env=None):
    t = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-m", "solver", *map(str, args)],
        cwd=REPO,
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=600,
    )
    p.seconds = time.perf_counter() - t
    return p


@pytest.fixture
def case(tmp_path):
    """A good source/target pair with landmark files, and a runner for `register`."""
    Vs, Fs = disk_mesh(5, jitter=0.2, seed=1)
    Vt, Ft = disk_mesh(5, z=lambda x, y: 0.2 * x * y, jitter=0.2, seed=2)
    src = write_obj(tmp_path / "src.obj", Vs, Fs)
    tgt = write_obj(tmp_path / "tgt.obj", Vt, Ft)
    a = tmp_path / "A.json"
    b = tmp_path / "B.json"
    a.write_text(json.dumps(GOOD_LM))
    b.write_text(json.dumps(GOOD_LM))
    out = tmp_path / "out" / "R.npz"
    out.parent.mkdir()

    class Case:
        pass

    c = Case()
    c.tmp, c.src, c.tgt, c.a, c.b, c.out = tmp_path, src, tgt, a, b, out
    c.V, c.F = Vs, Fs

    def register(source=None, target=None, a=None, b=None, *extra):
        return run(
            "register", source or c.src, target or c.tgt,
            "--source-landmarks", a or c.a, "--target-landmarks", b or c.b,
            "--out", c.out, *extra,
        )

    c.register = register
    return c


def assert_bad(p, out, *words):
    """Status 2, exactly one stderr line (no traceback) with the words, nothing written."""
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("lcd: error: ")
    assert "Traceback" not in p.stderr
    for w in words:
        assert w in lines[0], f"{w!r} not in {lines[0]!r}"
    assert not out.exists()
    assert list(out.parent.iterdir()) == [] or all(x.name != out.name for x in out.parent.iterdir())
    assert not [x for x in out.parent.iterdir() if x.suffix == ".tmp"]
    return lines[0]


# --------------------------------------------------------------------------- help, usage


def test_help_works():
    p = run("--help")
    assert p.returncode == 0 and "register" in p.stdout and "disk" in p.stdout
    p = run("register", "--help")
    assert p.returncode == 0 and "--source-landmarks" in p.stdout and "--summary" in p.stdout


@pytest.mark.parametrize(
    "args, word",
    [([], "COMMAND"), (["register", "a.obj"], "required"), (["frobnicate"], "invalid choice"),
     (["disk", "m.obj"], "--out")],
)
def test_usage_errors_exit_2_with_one_line(args, word):
    p = run(*args)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0] and lines[0].startswith("lcd: error: ")


def test_bad_method_is_a_usage_error(case):
    p = case.register(None, None, None, None, "--method", "conformal")
    assert_bad(p, case.out, "--method", "conformal")


# --------------------------------------------------------------------------- bad input (each named, nothing written)


def test_missing_file(case):
    missing = case.tmp / "nope.obj"
    assert_bad(case.register(missing), case.out, str(missing), "no such file")


def test_empty_file(case):
    empty = case.tmp / "empty.obj"
    empty.write_text("")
    assert_bad(case.register(None, empty), case.out, str(empty), "empty")


def test_nan_coordinates(case):
    V = case.V.copy()
    V[5, 0] = np.nan
    bad = write_obj(case.tmp / "nan.obj", V, case.F)
    assert_bad(case.register(bad), case.out, str(bad), "vertex 5", "non-finite")


def test_face_index_out_of_range(case):
    bad = case.tmp / "oob.obj"
    write_obj(bad, case.V, case.F)
    with open(bad, "a") as f:
        f.write("f 1 2 999\n")
    assert_bad(case.register(bad), case.out, str(bad), "line 242", "vertex 999", "out of range")


def test_a_mesh_with_a_handle_is_refused(case):
    from test_validate import torus

    bad = write_obj(case.tmp / "torus.obj", *torus())
    bad_lm = case.tmp / "torus.json"
    bad_lm.write_text(json.dumps({"a": 0, "b": 7, "c": 20, "d": 33}))
    assert_bad(case.register(None, bad, None, bad_lm), case.out, str(bad), "handle")


def test_an_opening_is_filled_and_every_vertex_written(case):
    """A source with a hole (two boundary loops) registers; the npz has every vertex and face
    of the file, and the summary says which loop became the circle."""
    from test_validate import compact

    keep = ~(case.F == 0).any(axis=1)
    V, F = compact(case.V, case.F[keep])
    src = write_obj(case.tmp / "annulus.obj", V, F)
    lm = case.tmp / "annulus.json"
    lm.write_text(json.dumps({"a": 1, "b": 3, "c": 14, "d": 26}))  # vertex 0 is gone: ids shift by 1
    summ = case.tmp / "out" / "S.json"
    p = case.register(src, None, lm, None, "--summary", summ)
    assert p.returncode == 0, p.stderr
    z = np.load(case.out)
    assert z["positions"].shape == (len(V), 3) and z["registered"].shape == (len(F),)
    assert z["registered"].all() and z["registered_vertices"].all()
    s = json.loads(summ.read_text())
    assert s["source"]["openings"] == [6] and s["source"]["outer"]["vertices"] == 30
    assert "opening(s) filled" in p.stderr


def test_a_second_piece_is_carried_and_every_vertex_written(case):
    """A source of two pieces: the disk and a small sphere above it (carried); landmarks on
    both pieces are refused in one line naming the pieces."""
    from helpers import sphere_mesh

    Ve, Fe = sphere_mesh(1, 0.1, (0.2, 0.1, 0.3))
    V, F = np.vstack([case.V, Ve]), np.vstack([case.F, Fe + len(case.V)])
    src = write_obj(case.tmp / "two.obj", V, F)
    p = case.register(src, None, None, None, "--outer-boundary", str(1 + 3 * 5 * 4))
    assert p.returncode == 0, p.stderr
    z = np.load(case.out)
    assert z["positions"].shape == (len(V), 3) and np.isfinite(z["positions"]).all()
    assert z["registered"].tolist() == [True] * len(case.F) + [False] * len(Fe)
    assert np.isnan(z["mu"][len(case.F):]).all() and np.isnan(z["disk_map"][len(case.V):]).all()
    assert z["target_face"].max() < len(case.F) and "1 other piece(s) carried (32 faces)" in p.stderr
    assert z["carried_by"].tolist() == [0] * len(case.V) + [2] * len(Ve)   # the map; a similarity
    case.out.unlink()
    bad = case.tmp / "both.json"
    bad.write_text(json.dumps({**GOOD_LM, "d": len(case.V) + 2}))
    assert_bad(case.register(src, None, bad), case.out, str(bad), "2 pieces", "piece 1 (32 faces): landmark 'd'")


def test_outer_boundary_must_be_on_a_loop(case):
    p = case.register(None, None, None, None, "--outer-boundary", "0")
    assert_bad(p, case.out, str(case.src), "vertex 0, which is on none of its boundary loops")


def test_non_manifold_edge(case):
    from test_validate import interior_edge

    a, b = interior_edge(case.F)
    V = np.vstack([case.V, [[0.1, 0.1, 1.0]]])
    F = np.vstack([case.F, [b, a, len(case.V)]])
    bad = write_obj(case.tmp / "nme.obj", V, F)
    assert_bad(case.register(bad), case.out, str(bad), "non-manifold edge")


def test_malformed_landmark_json(case):
    bad = case.tmp / "bad.json"
    bad.write_text('{"a": 0,\n "b": 4,,\n}')
    assert_bad(case.register(None, None, bad), case.out, str(bad), "malformed JSON", "line 2")


def test_landmark_name_on_one_side_only(case):
    bad = case.tmp / "more.json"
    bad.write_text(json.dumps({**GOOD_LM, "chin": 30}))
    assert_bad(case.register(None, None, bad), case.out, "landmark 'chin' is in the source", "only", str(bad))


def test_landmark_id_out_of_range(case):
    bad = case.tmp / "oor.json"
    bad.write_text(json.dumps({**GOOD_LM, "a": 99999}))
    assert_bad(case.register(None, None, None, bad), case.out, str(bad),
               "landmark 'a' is vertex 99999 but the mesh has 91 vertices")


def test_two_landmarks_on_one_vertex(case):
    bad = case.tmp / "dup.json"
    bad.write_text(json.dumps({**GOOD_LM, "d": 4}))
    p = case.register(None, None, bad, None)
    assert_bad(p, case.out, str(bad), "'b' and 'd' are both on vertex 4")


def test_landmark_on_the_boundary(case):
    bad = case.tmp / "bnd.json"
    bnd = 1 + 3 * 5 * 4  # first vertex of ring 5, the boundary
    bad.write_text(json.dumps({**GOOD_LM, "c": bnd}))
    assert_bad(case.register(None, None, None, bad), case.out, str(bad), f"vertex {bnd}", "boundary")


def test_no_landmarks_at_all(case):
    bad = case.tmp / "none.json"
    bad.write_text("{}")
    assert_bad(case.register(None, None, bad, bad), case.out, str(bad), "no landmarks")


# --------------------------------------------------------------------------- more bad input


def test_unsupported_mesh_format(case):
    bad = case.tmp / "m.stl"
    bad.write_text("solid\nendsolid\n")
    assert_bad(case.register(bad), case.out, "unsupported")


def test_missing_landmark_file(case):
    missing = case.tmp / "nope.json"
    assert_bad(case.register(None, None, missing), case.out, str(missing), "no such file")


def test_output_folder_missing(case):
    out = case.tmp / "no_such_dir" / "R.npz"
    p = run("register", case.src, case.tgt, "--source-landmarks", case.a,
            "--target-landmarks", case.b, "--out", out)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "does not exist" in p.stderr and not out.exists()


def test_disk_command_bad_input(tmp_path):
    from test_validate import octahedron

    bad = write_obj(tmp_path / "closed.obj", *octahedron())
    out = tmp_path / "uv.npz"
    p = run("disk", bad, "--out", out)
    assert_bad(p, out, str(bad), "closed")
    p = run("disk", tmp_path / "missing.ply", "--out", out)
    assert_bad(p, out, "missing.ply", "no such file")


# --------------------------------------------------------------------------- internals (in process)


def test_internal_error_is_status_1_one_line(monkeypatch, capsys, tmp_path):
    from solver import cli

    def boom(args):
        raise RuntimeError("something broke\ninside")

    monkeypatch.setattr(cli, "_cmd_disk", boom)
    monkeypatch.delenv("LCD_DEBUG", raising=False)
    rc = cli.main(["disk", "x.obj", "--out", str(tmp_path / "o.npz")])
    err = capsys.readouterr().err
    assert rc == 1
    assert len(err.strip().splitlines()) == 1 and "internal error" in err and "RuntimeError" in err
    monkeypatch.setenv("LCD_DEBUG", "1")
    rc = cli.main(["disk", "x.obj", "--out", str(tmp_path / "o.npz")])
    assert rc == 1 and "Traceback" in capsys.readouterr().err


def test_outputs_are_written_whole_or_not_at_all(tmp_path):
    from solver.io.write_outputs import write_outputs as _write_outputs

    good = tmp_path / "a.npz"
    bad = tmp_path / "missing_dir" / "b.json"
    with pytest.raises(OSError):
        _write_outputs({good: b"data", bad: b"{}"})
    assert not good.exists()
    assert list(tmp_path.iterdir()) == []
    _write_outputs({good: b"data"})
    assert good.read_bytes() == b"data" and [p.name for p in tmp_path.iterdir()] == ["a.npz"]
    umask = os.umask(0)
    os.umask(umask)
    assert good.stat().st_mode & 0o777 == 0o666 & ~umask


def test_json_safe():
    from solver.cli import json_safe

    s = json_safe({"a": np.float64(1.5), "b": np.int64(3), "c": np.array([1, 2]), "d": float("nan"),
                   "e": {"x": np.float32(2)}, "f": np.bool_(True), "g": (1, 2)})
    assert json.dumps(s, allow_nan=False) == '{"a": 1.5, "b": 3, "c": [1, 2], "d": null, "e": {"x": 2.0}, "f": true, "g": [1, 2]}'


# --------------------------------------------------------------------------- real runs


def _have(module):
    try:
        return importlib.util.find_spec(module) is not None
    except ImportError:
        return False


needs_disk_map = pytest.mark.skipif(not _have("solver.disk_conformal_map"),
                                    reason="solver.disk_conformal_map not written yet")


def _register_importable():
    try:
        import solver.register  # noqa: F401

        return True
    except ImportError:
        return False


needs_register = pytest.mark.skipif(not _register_importable(),
                                    reason="solver.register or its dependencies not written yet")


@needs_disk_map
def test_disk_command_writes_uv(tmp_path):
    V, F = disk_mesh(6, z=lambda x, y: 0.3 * x * x, jitter=0.2)
    mesh = write_obj(tmp_path / "m.obj", V, F)
    out = tmp_path / "uv.npz"
    p = run("disk", mesh, "--out", out)
    assert p.returncode == 0, p.stderr
    uv = np.load(out)["uv"]
    assert uv.shape == (len(V), 2) and np.all(np.isfinite(uv))
    from solver.boundary_loop import boundary_loop

    r = np.linalg.norm(uv[boundary_loop(F)], axis=1)
    assert np.allclose(r, 1, atol=1e-9)
    assert [x.name for x in tmp_path.iterdir() if x.suffix == ".tmp"] == []


@needs_register
@pytest.mark.parametrize("with_uv", [False, True])
def test_register_writes_result_and_summary(case, with_uv):
    tgt = case.tgt
    if with_uv:
        from solver.io.read_mesh import read_mesh

        m = read_mesh(case.tgt)
        uv = m.V[:, :2] * 0.5 + 0.5
        tgt = write_obj(case.tmp / "tgt_uv.obj", m.V, m.F, uv, m.F)
    summary = case.tmp / "out" / "S.json"
    p = case.register(None, tgt, None, None, "--summary", summary)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) >= 2  # progress lines
    R = np.load(case.out)
    n_s, m_s = len(case.V), len(case.F)
    assert R["target_face"].shape == (n_s,) and R["target_face"].dtype.kind == "i"
    assert R["target_bary"].shape == (n_s, 3)
    assert R["mu"].shape == (m_s,) and np.iscomplexobj(R["mu"])
    assert R["folded"].shape == (m_s,) and R["folded"].dtype == bool
    S0 = json.loads(summary.read_text())
    assert int(R["folded"].sum()) == S0["surface_folds"]
    assert R["source_disk"].shape == (n_s, 2) and R["disk_map"].shape == (n_s, 2)
    assert R["target_disk"].shape[1] == 2
    assert ("uv" in R.files) == with_uv
    if with_uv:
        assert R["uv"].shape == (m_s, 3, 2)
    S = json.loads(summary.read_text())
    for k in ("landmark_error", "flipped_faces", "mu_max", "mu_mean", "iterations", "seconds"):
        assert k in S
    assert "total" in S["seconds"] and "teichmuller" in S["seconds"]
    assert S["flipped_faces"] == 0
    leftovers = [x.name for x in case.out.parent.iterdir() if x.suffix == ".tmp"]
    assert leftovers == []


@needs_register
def test_register_quiet_prints_nothing(case):
    p = case.register(None, None, None, None, "--quiet", "--method", "harmonic")
    assert p.returncode == 0, p.stderr
    assert p.stderr.strip() == ""
    assert case.out.exists()


@needs_register
def test_register_with_face_point_landmarks(case):
    from tolerances import LANDMARK_REL

    a = case.tmp / "Af.json"
    b = case.tmp / "Bf.json"
    a.write_text(json.dumps({"a": 0, "b": 4, "c": {"face": 40, "bary": [0.2, 0.3, 0.5]}, "d": 27}))
    b.write_text(json.dumps({"a": {"face": 2, "bary": [0.6, 0.2, 0.2]}, "b": 4,
                             "c": {"face": 40, "bary": [0.5, 0.3, 0.2]}, "d": 27}))
    summary = case.tmp / "out" / "S.json"
    p = case.register(None, None, a, b, "--quiet", "--summary", summary)
    assert p.returncode == 0, p.stderr
    S = json.loads(summary.read_text())
    from solver.io.read_mesh import read_mesh

    Vt = read_mesh(case.tgt).V
    diag = np.linalg.norm(Vt.max(0) - Vt.min(0))
    assert S["landmark_error"] <= LANDMARK_REL * diag
    assert S["flipped_faces"] == 0


@needs_register
def test_register_with_workers_reads_and_maps_in_two_processes_alike(case):
    # --workers 2 reads the target and maps its disk in forked workers (on Linux; one
    # process elsewhere): the same result, and bad input still exits 2 naming the file.
    out1 = case.tmp / "out" / "R1.npz"
    p = case.register(None, None, None, None, "--workers", "1", "--quiet")
    assert p.returncode == 0, p.stderr
    case.out.rename(out1)
    p = case.register(None, None, None, None, "--workers", "2", "--quiet")
    assert p.returncode == 0, p.stderr
    one, two = np.load(out1), np.load(case.out)
    assert np.array_equal(one["target_face"], two["target_face"])
    assert np.abs(one["disk_map"] - two["disk_map"]).max() < 1e-12
    case.out.unlink()
    out1.unlink()
    V = case.V.copy()
    V[5, 0] = np.nan
    bad = write_obj(case.tmp / "nan.obj", V, case.F)
    assert_bad(case.register(None, bad, None, None, "--workers", "2"), case.out, str(bad), "vertex 5")
    assert_bad(case.register(bad, None, None, None, "--workers", "2"), case.out, str(bad), "vertex 5")
