"""The benchmark pairs and how a dense correspondence is scored on them.

Every benchmark that compares registration methods (ours, the closest-point baseline,
MeshMonk, non-rigid ICP) reads its pairs and scores from here, so that all of them are
measured the same way.

A pair is a source mesh, a target mesh, their landmarks (the seven shared names) and the
points whose true partners are known:

- ``vertices``: the two meshes share their triangulation (ICT identities and
  expressions, SFM identities), so source vertex i's true partner is target vertex i;
  every vertex is scored.
- ``ibug``: ICT and SFM faces, scored on the ibug points defined on both
  (``ict_sfm_ibug_common.json``) that are not constrained as landmarks.

Errors are distances in units of the target's outer-eye distance (the sets use different
units and scales).
"""

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"


class Pair(NamedTuple):
    source: str  # path under ../shared/data
    target: str
    scored: str  # 'vertices' or 'ibug'
    held_out: bool  # True: not one of the two pairs the methods are tuned on


PAIRS = {
    "ict_smile": Pair("ict/ict_neutral_face.obj", "ict/ict_random00_seed2024_smile.obj", "vertices", False),
    "ict_sfm": Pair("ict/ict_random01_seed2024.obj", "sfm/sfm_mean.obj", "ibug", False),
    "ict_identity": Pair("ict/ict_neutral_face.obj", "ict/ict_random01_seed2024.obj", "vertices", True),
    "sfm_identity": Pair("sfm/sfm_random00_seed2024.obj", "sfm/sfm_mean.obj", "vertices", True),
    "sfm_ict": Pair("sfm/sfm_mean.obj", "ict/ict_random00_seed2024.obj", "ibug", True),
}


class LoadedPair(NamedTuple):
    name: str
    source: object  # solver.io.read_mesh.Mesh
    target: object
    landmarks_s: dict  # name -> vertex id
    landmarks_t: dict
    scored_s: np.ndarray  # (k,) source vertex ids scored
    scored_t: np.ndarray  # (k,) their true partners on the target
    eye: float  # the target's outer-eye distance


def landmarks_of(rel):
    """The ``{name: vertex id}`` landmarks beside a shared mesh."""
    return json.loads((DATA / (rel[:-4] + ".landmarks.json")).read_text())


def load_pair(name):
    """Read a pair of :data:`PAIRS` with its landmarks and scored points."""
    from solver.io.read_mesh import read_mesh

    pair = PAIRS[name]
    s, t = read_mesh(DATA / pair.source), read_mesh(DATA / pair.target)
    L_s, L_t = landmarks_of(pair.source), landmarks_of(pair.target)
    if pair.scored == "vertices":
        if len(s.V) != len(t.V):
            raise ValueError(f"pair {name}: 'vertices' needs one triangulation, got {len(s.V)} and {len(t.V)}")
        ps = pt = np.arange(len(s.V))
    else:
        sa, sb = pair.source.split("/")[0], pair.target.split("/")[0]  # 'ict' or 'sfm'
        common = json.loads((DATA / "ict_sfm_ibug_common.json").read_text())["pairs"]
        fixed = set(L_s.values())
        kept = [(v[sa], v[sb]) for _, v in sorted(common.items(), key=lambda kv: int(kv[0])) if v[sa] not in fixed]
        ps = np.array([a for a, _ in kept])
        pt = np.array([b for _, b in kept])
    eye = float(np.linalg.norm(t.V[L_t["right_eye_outer"]] - t.V[L_t["left_eye_outer"]]))
    return LoadedPair(name, s, t, L_s, L_t, ps, pt, eye)


def score(pair, positions):
    """Errors of a correspondence on a loaded pair.

    Parameters
    ----------
    pair : LoadedPair
    positions : (n_s,3) float64
        Where each source vertex lands (target coordinates).

    Returns
    -------
    dict
        ``mean``, ``median``, ``p90``, ``max`` of the scored points' distances to their
        true partners, in units of the target's outer-eye distance, and ``points``.
    """
    P = np.asarray(positions, dtype=np.float64)
    if P.shape != pair.source.V.shape:
        raise ValueError(f"positions must be {pair.source.V.shape}, got {P.shape}")
    d = np.linalg.norm(P[pair.scored_s] - pair.target.V[pair.scored_t], axis=1) / pair.eye
    return {"mean": float(d.mean()), "median": float(np.median(d)), "p90": float(np.quantile(d, 0.9)),
            "max": float(d.max()), "points": int(len(d))}
