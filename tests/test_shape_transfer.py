"""Shape keys carried through a registration (solver/shape_transfer.py)."""

import sys

import numpy as np
import pytest

from helpers import REPO, disk_mesh, shared_landmarks, shared_mesh
from tolerances import FLOAT
from transfer_cases import ICT, ICT_R00, ICT_R00_SMILE, registration

from solver.errors import MeshError
from solver.locate_points import PointLocator
from solver.shape_transfer import fit_scale, relative_order, transfer_offsets, transfer_shape_keys

sys.path.insert(0, str(REPO / "benchmarks"))
from transfer_baseline import closest_point_offsets  # noqa: E402

#: The issue's bar: mean error on the moved vertices at most this share of the baseline's.
BASELINE_SHARE = 0.8
#: Vertices "the smile moves": offset above this share of its largest.
MOVED = 0.05


def smile_errors(D_s, D_true):
    """Errors on the moved vertices, relative to their mean true offset."""
    mag = np.linalg.norm(D_true, axis=1)
    moved = mag > MOVED * mag.max()
    e = np.linalg.norm(D_s - D_true, axis=1)[moved] / mag[moved].mean()
    return e


def test_ict_smile_lands_on_the_neutral_face_as_the_model_says():
    # ICT adds the same expression offsets to every identity: the neutral face's smile is
    # the random identity's smile offsets at the same vertex ids.
    src, tgt, smile = shared_mesh(ICT), shared_mesh(ICT_R00), shared_mesh(ICT_R00_SMILE)
    reg = registration(ICT, ICT_R00)
    keys = transfer_shape_keys(src.V, tgt.V, tgt.F, reg.target_face, reg.target_bary,
                               {"smile": smile.V})
    D_true = smile.V - tgt.V
    ours = smile_errors(keys["smile"] - src.V, D_true)
    lm_s, lm_t = shared_landmarks(ICT), shared_landmarks(ICT_R00)
    names = sorted(lm_s)
    base = smile_errors(closest_point_offsets(src.V, tgt.V, tgt.F, src.V[[lm_s[n] for n in names]],
                                              tgt.V[[lm_t[n] for n in names]], D_true), D_true)
    assert len(ours) > 1000
    assert ours.mean() <= BASELINE_SHARE * base.mean()
    assert ours.mean() < 0.1                      # measured 0.050 (baseline 0.074)
    assert np.median(ours) < 0.05


def test_a_vertex_landing_on_a_vertex_takes_its_offset_exactly():
    V, F = disk_mesh(4, jitter=0.2, seed=1)
    f, b, _ = PointLocator(V[:, :2], F).locate(V[:, :2])
    rng = np.random.default_rng(0)
    keys = {"a": V + rng.normal(size=V.shape), "b": V * 2.0}
    out = transfer_shape_keys(V + 5.0, V, F, f, b, keys)
    for name, X in keys.items():
        assert np.abs(out[name] - (V + 5.0 + X - V)).max() < 1e-12
    assert list(out) == ["a", "b"]


def test_affine_offset_fields_are_carried_exactly_and_linearly():
    # PL interpolation reproduces any offset field affine in the target's positions at the
    # points where the source vertices land; and it is linear in the offsets.
    src, tgt = shared_mesh(ICT), shared_mesh(ICT_R00)
    reg = registration(ICT, ICT_R00)
    A = np.array([[0.1, -0.2, 0.05], [0.3, 0.0, 0.1], [-0.1, 0.2, 0.4]])
    c = np.array([1.0, -2.0, 0.5])
    D1 = tgt.V @ A.T + c
    got = transfer_offsets(tgt.F, reg.target_face, reg.target_bary, D1)
    assert np.abs(got - (reg.positions @ A.T + c)).max() < 1e-9 * np.abs(D1).max()
    rng = np.random.default_rng(1)
    D2 = rng.normal(size=tgt.V.shape)
    both = transfer_offsets(tgt.F, reg.target_face, reg.target_bary, np.stack([D1, D2, 2 * D1 - 3 * D2]))
    assert both.shape == (3, len(src.V), 3)
    assert np.abs(both[0] - got).max() < FLOAT * np.abs(D1).max()
    assert np.abs(both[2] - (2 * both[0] - 3 * both[1])).max() < 1e-9 * np.abs(D1).max()


def test_relative_keys_stay_chains():
    V, F = disk_mesh(3)
    f, b, _ = PointLocator(V[:, :2], F).locate(V[:, :2] * 0.9)
    rng = np.random.default_rng(2)
    k1 = V + rng.normal(size=V.shape)
    k2 = k1 + rng.normal(size=V.shape)
    out = transfer_shape_keys(V, V, F, f, b, {"k2": k2, "k1": k1}, relative={"k2": "k1"})
    plain = transfer_shape_keys(V, V, F, f, b, {"k1": k1, "k2": k2})
    assert np.abs(out["k1"] - plain["k1"]).max() < 1e-12
    # k2 = the source's k1 plus k2's offsets from k1: by linearity the same as from basis
    assert np.abs(out["k2"] - plain["k2"]).max() < 1e-12
    with pytest.raises(MeshError, match="cycle"):
        transfer_shape_keys(V, V, F, f, b, {"a": k1, "b": k2}, relative={"a": "b", "b": "a"})
    with pytest.raises(MeshError, match="'zz', which is not among the keys"):
        transfer_shape_keys(V, V, F, f, b, {"a": k1}, relative={"a": "zz"})


def test_relative_order_puts_every_key_after_its_reference():
    names = ["a", "b", "c", "d", "e"]
    relative = {"a": "c", "c": "e", "b": None, "d": "a"}
    order = relative_order(names, relative)
    assert sorted(order) == names and order.index("e") < order.index("c") < order.index("a") < order.index("d")
    assert order == ["e", "c", "a", "b", "d"]  # otherwise in the given order
    assert relative_order(names, {}) == names
    with pytest.raises(MeshError, match="cycle through"):
        relative_order(["a", "b", "c"], {"a": "b", "b": "c", "c": "a"})


def test_scale_and_fit_scale():
    rng = np.random.default_rng(3)
    P = rng.normal(size=(7, 3))
    a = 0.7
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    assert abs(fit_scale(P, 2.5 * P @ R.T + [1, 2, 3]) - 2.5) < 1e-12
    V, F = disk_mesh(3)
    f, b, _ = PointLocator(V[:, :2], F).locate(V[:, :2])
    out = transfer_shape_keys(V, V, F, f, b, {"k": V + 1.0}, scale=a)
    assert np.abs(out["k"] - (V + a)).max() < 1e-12
    with pytest.raises(MeshError, match="scale must be a positive number"):
        transfer_shape_keys(V, V, F, f, b, {"k": V}, scale=0)
    with pytest.raises(MeshError, match="all coincide"):
        fit_scale(np.zeros((3, 3)), P[:3])


def test_bad_keys_are_named():
    V, F = disk_mesh(3)
    f, b, _ = PointLocator(V[:, :2], F).locate(V[:, :2])
    with pytest.raises(MeshError, match="target key 'jaw' has shape"):
        transfer_shape_keys(V, V, F, f, b, {"jaw": V[:-1]})
    bad = V.copy()
    bad[4, 1] = np.nan
    with pytest.raises(MeshError, match="target key 'jaw' has non-finite positions .*vertex 4"):
        transfer_shape_keys(V, V, F, f, b, {"jaw": bad})
    with pytest.raises(MeshError, match="correspondence has"):
        transfer_shape_keys(V[:-1], V, F, f, b, {"jaw": V})
    with pytest.raises(MeshError, match="out of range"):
        transfer_offsets(F, f + len(F), b, V)
