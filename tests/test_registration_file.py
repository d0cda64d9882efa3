"""The registration file RESULT.npz (solver.io.registration_file): written and read back."""

import io
from types import SimpleNamespace

import numpy as np
import pytest

from solver.errors import LCDError
from solver.io.registration_file import (OPTIONAL_TRANSFER_ARRAYS, REGISTRATION_ARRAYS, TRANSFER_ARRAYS,
                                         read_registration, registration_bytes, shape_text)


def fake_registration(n_s=5, m_s=4, n_t=6, uv=True):
    rng = np.random.default_rng(0)
    return SimpleNamespace(
        target_face=rng.integers(0, 3, n_s), target_bary=rng.random((n_s, 3)),
        mu=rng.random(m_s) + 1j * rng.random(m_s), folded=rng.random(m_s) > 0.5,
        source_disk=rng.random((n_s, 2)), target_disk=rng.random((n_t, 2)),
        disk_map=rng.random((n_s, 2)), positions=rng.random((n_s, 3)),
        registered=rng.random(m_s) > 0.2, registered_vertices=rng.random(n_s) > 0.2,
        carried_by=rng.integers(0, 5, n_s).astype(np.int8),
        uv=rng.random((m_s, 3, 2)) if uv else None)


def test_every_array_is_written_with_its_shape_and_type_and_read_back(tmp_path):
    reg = fake_registration()
    path = tmp_path / "r.npz"
    path.write_bytes(registration_bytes(reg))
    sizes = {"n_s": 5, "m_s": 4, "n_t": 6}
    with np.load(path) as z:
        assert z.files == list(REGISTRATION_ARRAYS) + ["uv"]
        for name, (shape, dtype) in REGISTRATION_ARRAYS.items():
            assert z[name].shape == tuple(sizes.get(d, d) for d in shape) and z[name].dtype == dtype
            assert np.array_equal(z[name], getattr(reg, name))
    back = read_registration(path, 5, 6, 3)
    assert list(back) == list(TRANSFER_ARRAYS + OPTIONAL_TRANSFER_ARRAYS)
    assert all(np.array_equal(back[k], getattr(reg, k)) for k in back)
    with np.load(path) as z:   # a file written before carried_by: read without it
        np.savez(tmp_path / "old.npz", **{k: z[k] for k in z.files if k != "carried_by"})
    assert list(read_registration(tmp_path / "old.npz", 5, 6, 3)) == list(TRANSFER_ARRAYS)
    for reg, with_uv in ((fake_registration(uv=False), True), (reg, False)):
        with np.load(io.BytesIO(registration_bytes(reg, with_uv=with_uv))) as z:
            assert z.files == list(REGISTRATION_ARRAYS)
    assert shape_text(("n_s",)) == "(n_s,)" and shape_text(("m_s", 3, 2)) == "(m_s,3,2)"


def test_a_registration_of_other_meshes_is_refused_by_name(tmp_path):
    path = tmp_path / "r.npz"
    path.write_bytes(registration_bytes(fake_registration()))
    with pytest.raises(LCDError, match=r"disk_map has shape \(5, 2\), but SOURCE and TARGET need \(7, 2\)"):
        read_registration(path, 7, 6, 3)
    with pytest.raises(LCDError, match="target_face refers to face 2; TARGET has 2 faces"):
        read_registration(path, 5, 6, 2)
    np.savez(path, uv=np.zeros(3))
    with pytest.raises(LCDError, match="not a registration written by `register`"):
        read_registration(path, 5, 6, 3)
    with pytest.raises(LCDError, match="no such file"):
        read_registration(tmp_path / "none.npz", 5, 6, 3)
