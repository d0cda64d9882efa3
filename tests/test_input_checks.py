"""Inputs at the edges: landmark files nested deeply or holding enormous numbers, face
arrays of the wrong type, coordinates so large (or a mesh so small) that areas leave float64.
Each gets one clear line naming the problem (exit 2 on the command line, an LCDError in
Python, the same message both ways), never an internal error or a screen of warnings."""

import json
import warnings

import numpy as np
import pytest

from helpers import GOOD_LM, disk_mesh, write_obj

from solver import cli, register, validate_mesh
from solver.errors import LandmarkError, MeshError
from solver.landmarks import read_landmarks



def one_line(capsys, argv, *words):
    rc = cli.main([str(a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("lcd: error: "), (rc, err)
    for w in words:
        assert w in err[0], (w, err[0])
    assert len(err[0]) < 400
    return err[0]


@pytest.fixture
def pair(tmp_path):
    V, F = disk_mesh(5, jitter=0.2, seed=1)
    src = write_obj(tmp_path / "s.obj", V, F)
    a = tmp_path / "A.json"
    a.write_text(json.dumps(GOOD_LM))
    return tmp_path, src, a, V, F


def register_argv(tmp, src, a, b, tgt=None):
    return ["register", src, tgt or src, "--source-landmarks", a, "--target-landmarks", b,
            "--out", tmp / "R.npz", "--quiet"]


@pytest.mark.parametrize("text,words", [
    ("[" * 100000 + "]" * 100000, ("nested too deeply",)),
    ('{"a": ' + "[" * 5000 + "1" + "]" * 5000 + "}", ("nested too deeply",)),
    ('{"a": 1' + "0" * 5000 + "}", ("too long",)),
    ('{"a": 1' + "0" * 100 + "}", ("digits)", "far beyond")),
    ('{"a": {"face": 1' + "0" * 100 + ', "bary": [1, 0, 0]}}', ("face 10000000...",)),
])
def test_deep_or_enormous_json_is_a_clear_error(pair, capsys, text, words):
    tmp, src, a, _, _ = pair
    bad = tmp / "bad.json"
    bad.write_text(text)
    with pytest.raises(LandmarkError) as e:
        read_landmarks(bad)
    assert str(bad) in str(e.value)
    line = one_line(capsys, register_argv(tmp, src, a, bad), str(bad), *words)
    assert "internal error" not in line


@pytest.mark.parametrize("F_of,words", [
    (lambda F: F + 0.25, ("whole numbers",)),
    (lambda F: F.astype(bool), ("dtype bool",)),
    (lambda F: F.astype(float) * 1e19, ("out of range",)),
    (lambda F: F.astype(np.uint64) + np.uint64(2 ** 63), ("out of range",)),
    (lambda F: F.astype(complex), ("dtype complex",)),
])
def test_face_arrays_are_checked_in_python(pair, F_of, words):
    _, _, _, V, F = pair
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning on the way
        with pytest.raises(MeshError) as e:
            register(V, F_of(F), V, F, GOOD_LM, GOOD_LM)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_integral_float_faces_are_accepted(pair):
    _, _, _, V, F = pair
    Vv, Ff = validate_mesh(V, F.astype(np.float64))
    assert Ff.dtype == np.int64 and np.array_equal(Ff, F)


@pytest.mark.parametrize("scale,words", [(1e200, ("too large", "scale the mesh down")),
                                         (1e80, ("too large",)),
                                         (1e-200, ("too small", "scale the mesh up"))])
def test_coordinates_out_of_float64_reach_give_one_line(pair, capsys, scale, words):
    tmp, src, a, V, F = pair
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(MeshError) as e:
            validate_mesh(V * scale, F)
    for w in words:
        assert w in str(e.value)
    big = write_obj(tmp / "big.obj", V * scale, F)
    line = one_line(capsys, register_argv(tmp, src, a, a, tgt=big), str(big), *words)
    assert str(e.value) in line  # the same words in Python and on the command line


def test_vertex_arrays_of_booleans_are_refused(pair):
    _, _, _, V, F = pair
    with pytest.raises(MeshError, match="dtype bool"):
        validate_mesh(V > 0, F)
