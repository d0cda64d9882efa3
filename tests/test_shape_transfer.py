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


def _similarity_residual(P, Q):
    """RMS distance of Q from the best similarity image of P, over P's size."""
    from solver.carry import weighted_similarity

    s, R, t = weighted_similarity(P, Q, np.ones(len(P)))
    return float(np.sqrt(((s * P @ R.T + t - Q) ** 2).sum(axis=1).mean()) / np.ptp(P, axis=0).max())


def test_carried_pieces_follow_a_key_as_a_whole():
    """Eyeballs (pieces the registration carried) take the similarity that best fits the
    key's motion of the face around them: they stay round and turn with the face; read
    vertex by vertex at the nearest registered vertex's landing point they would not."""
    from solver import register
    from solver.carry import LOOSE, PIECE, REGISTERED
    from solver.demo_faces import demo_face
    from test_whole_mesh import with_eyeballs

    Vs, Fs, uvs, lms = demo_face("source", resolution=0.06)
    Vt, Ft, uvt, lmt = demo_face("target", resolution=0.055)
    V, F, uv_s, _ = with_eyeballs(Vs, Fs, uvs, lms)
    reg = register(V, F, Vt, Ft, lms, lmt, uv_t=uvt, uv_s=uv_s, workers=1, method="teichmuller")
    how = reg.carried_by
    assert (how[:len(Vs)] == REGISTERED).all() and (how[len(Vs):-1] == PIECE).all() and how[-1] == LOOSE
    a = np.radians(12.0)   # the key: the target face turned about its nose
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    c = Vt[lmt["nose_tip"]]
    key = {"turn": (Vt - c) @ R.T + c}
    ours = transfer_shape_keys(V, Vt, Ft, reg.target_face, reg.target_bary, key, F_s=F, carried_by=how)["turn"]
    plain = transfer_shape_keys(V, Vt, Ft, reg.target_face, reg.target_bary, key)["turn"]
    assert np.array_equal(ours[:len(Vs)], plain[:len(Vs)])       # the registered part as before
    for ids in (slice(len(Vs), len(Vs) + 18), slice(len(Vs) + 18, len(Vs) + 36)):
        assert _similarity_residual(V[ids], ours[ids]) < 1e-9    # moved as a whole
        assert _similarity_residual(V[ids], plain[ids]) > 0.01   # torn apart (0.03)
        # and turned with the face: its centre near where the face's turn takes it (not
        # exactly: the registered vertices take the turn of where they land on the target)
        want = (V[ids].mean(axis=0) - c) @ R.T + c
        assert np.linalg.norm(ours[ids].mean(axis=0) - want) < 0.2 * np.linalg.norm(want - V[ids].mean(axis=0))
