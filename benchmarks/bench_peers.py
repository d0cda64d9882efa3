"""Run the peers, the registration methods a user would pick instead of LCD, on every pair.

Runs in the peers' own environment (``.venv-peers``, from ``benchmarks/requirements-peers.txt``:
MeshMonk and trimesh, never dependencies of the project), so it imports nothing from
``solver/``: meshes are read with trimesh (vertex and face order kept as in the file),
pairs and landmarks come from ``benchmarks/pairs.py``. For every pair of ``pairs.PAIRS``
and every peer it writes ``out/bench/peers/<pair>_<peer>.npz`` with ``positions`` (n_s,3),
where each source vertex lands in the target's coordinates, ``seconds`` and ``cpu_seconds``
(the medians of ``--repeat`` runs' wall clock and CPU time, every thread counted, reading
excluded: ``pairs.timed``), ``runs`` (every run's pair) and the source's ``faces``; ``benchmarks/bench_fit.py`` scores them beside ours.

The peers, each as its authors recommend for faces, started from the similarity that
brings the source's landmarks onto the target's (Umeyama), the initialisation both
MeshMonk's tutorial and trimesh's non-rigid ICP assume:

- ``meshmonk``: MeshMonk 0.3.0's ``pyramid_register`` (non-rigid ICP on a mesh pyramid,
  viscoelastic smoothing annealed from many iterations to one) as its Python quickstart
  calls it: every parameter at its default, every vertex active, the meshes in their own
  units (ICT and MediaPipe in cm, SFM in mm; ``transform_sigma`` is in mesh units).
- ``meshmonk_rigid``: the same after MeshMonk's rigid ICP step, also at its defaults
  (``rigid_params={}``: 80 iterations, no scaling).
- ``meshmonk_face``: the setup MeshMonk's face tutorial recommends (batch processing of
  faces): the boundary vertices of both meshes flagged out, the rigid step with scaling
  (30 iterations, inlier kappa 3), then the pyramid as above.
- ``amberg``: trimesh's ``registration.nricp_amberg`` (Amberg et al. 2007) with its default
  schedule, the seven landmarks given as source vertex ids and target positions (its last
  stage gives them weight 0, as shipped).
- ``sumner``: trimesh's ``registration.nricp_sumner`` (Sumner and Popovic 2004), defaults,
  the landmarks given the same way.

Usage (normally through ``make bench-peers``)::

    .venv-peers/bin/python benchmarks/bench_peers.py [--pairs ict_smile ict_sfm] [--peers amberg] [--repeat 3]
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pairs  # noqa: E402
from register_baseline import umeyama  # noqa: E402

OUT = pairs.REPO / "out" / "bench" / "peers"
PEERS = ("meshmonk", "meshmonk_rigid", "meshmonk_face", "amberg", "sumner")
#: meshmonk_face: the rigid step of MeshMonk's face tutorial.
FACE_RIGID = {"num_iterations": 30, "use_scaling": True, "inlier_kappa": 3.0}


def read_obj(rel):
    """(V, F) of a shared triangle mesh, in the file's order (as ``solver.io.read_mesh`` keeps it)."""
    import trimesh

    m = trimesh.load(str(pairs.DATA / rel), process=False, maintain_order=True)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def boundary_vertices(F):
    """Vertices on edges used by one face only."""
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    u, c = np.unique(E, axis=0, return_counts=True)
    return np.unique(u[c == 1])


def aligned_source(V_s, F_s, V_t, L_s, L_t):
    """The source moved by the similarity that best brings its landmarks onto the target's."""
    names = sorted(set(L_s) & set(L_t))
    s, R, t = umeyama(V_s[[L_s[n] for n in names]], V_t[[L_t[n] for n in names]])
    return s * V_s @ R.T + t, names


def run_meshmonk(V_s, F_s, V_t, F_t, L_s, L_t, peer):
    import meshmonk

    X, _ = aligned_source(V_s, F_s, V_t, L_s, L_t)
    flags_s = np.ones(len(X), np.float32)
    flags_t = np.ones(len(V_t), np.float32)
    if peer == "meshmonk_face":
        flags_s[boundary_vertices(F_s)] = 0.0
        flags_t[boundary_vertices(F_t)] = 0.0
    rigid = {"meshmonk": None, "meshmonk_rigid": {}, "meshmonk_face": dict(FACE_RIGID)}[peer]
    F_s32, F_t32 = F_s.astype(np.int32), F_t.astype(np.int32)
    res = meshmonk.pyramid_register(
        floating_features=meshmonk.features_from_vertices(X.astype(np.float32), F_s32),
        target_features=meshmonk.features_from_vertices(V_t.astype(np.float32), F_t32),
        floating_faces=F_s32, target_faces=F_t32, floating_flags=flags_s, target_flags=flags_t,
        rigid_params=rigid)
    return np.asarray(res.aligned_vertices, dtype=np.float64)


def run_trimesh(V_s, F_s, V_t, F_t, L_s, L_t, which):
    import trimesh
    from trimesh import registration

    X, names = aligned_source(V_s, F_s, V_t, L_s, L_t)
    src = trimesh.Trimesh(X, F_s, process=False)
    tgt = trimesh.Trimesh(V_t, F_t, process=False)
    ids = np.array([L_s[n] for n in names])
    pos = V_t[[L_t[n] for n in names]]
    fit = registration.nricp_amberg if which == "amberg" else registration.nricp_sumner
    return np.asarray(fit(src, tgt, source_landmarks=ids, target_positions=pos), dtype=np.float64)


def run(peer, V_s, F_s, V_t, F_t, L_s, L_t):
    """Where each source vertex lands, by ``peer`` (target coordinates)."""
    if peer.startswith("meshmonk"):
        return run_meshmonk(V_s, F_s, V_t, F_t, L_s, L_t, peer)
    return run_trimesh(V_s, F_s, V_t, F_t, L_s, L_t, peer)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", nargs="+", default=list(pairs.PAIRS), choices=list(pairs.PAIRS))
    ap.add_argument("--peers", nargs="+", default=list(PEERS), choices=list(PEERS))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    import meshmonk

    meshmonk.set_log_level("error")
    OUT.mkdir(parents=True, exist_ok=True)
    for name in args.pairs:
        pair = pairs.PAIRS[name]
        (V_s, F_s), (V_t, F_t) = read_obj(pair.source), read_obj(pair.target)
        L_s, L_t = pairs.landmarks_of(pair.source), pairs.landmarks_of(pair.target)
        for peer in args.peers:
            P, clock = pairs.timed(lambda: run(peer, V_s, F_s, V_t, F_t, L_s, L_t), args.repeat)
            path = OUT / f"{name}_{peer}.npz"
            tmp = path.with_name(path.stem + ".tmp.npz")
            np.savez(tmp, positions=P, seconds=clock["seconds"], cpu_seconds=clock["cpu_seconds"],
                     runs=np.array(clock["runs"]), faces=F_s)
            tmp.replace(path)
            print(f"{name:13s} {peer:15s} {clock['seconds']:7.2f} s (CPU {clock['cpu_seconds']:6.2f} s)  -> "
                  f"{path.relative_to(pairs.REPO)}", flush=True)


if __name__ == "__main__":
    main()
