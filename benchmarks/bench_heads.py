"""Heads as they come (docs/math.md section 12): ICT-FaceKit's full head (26719 vertices, 56
pieces) onto itself smiling, onto the SFM face and back, onto MediaPipe's face with its iris
pieces; closed heads (the ICT skin with every opening capped, the Lee Perry-Smith scan
capped) onto the full head, onto the ICT face and back; the ICT face onto its smiling
identity beside them, for what a face costs; shape keys carried on full heads.

    python benchmarks/bench_heads.py [--repeat 3] [--no-cli] [--no-keys] [--methods teichmuller fit]

For every pair: seconds (median of ``--repeat`` in-process runs in one process, wall and
CPU: on a shared machine the CPU time is what an idle one takes), the share of the CPU
time spent on openings and pieces (stages 'topology' and 'carry') and on deciding where to
compute ('focus', which maps the parts it keeps again), iterations, surface folds (and
the faces freed at folded ears the unfold stage could not lay along the target); the
accuracy against the closest-point baseline (a similarity fit on the landmarks, then the
closest target point): per piece for the smiling head (vertex i is vertex i), on the ibug
points ICT and SFM share for SFM, on the chin (the one such point MediaPipe has) for
MediaPipe. Then the command ``python -m solver register`` for the smiling head, start to
exit (median of ``--repeat``, and the CPU time of all its processes).

Shape keys (``--no-keys`` leaves them out): the ICT model adds the same expression offsets
to every identity, so the smile carried from one identity to another has a true answer at
every vertex id: the ICT head onto the ICT random00 face (key: its smile), that face onto
the head (key: the head's smile), and the head onto another full head, the ICT head with
random00's face (:func:`identity_head`; key: it plus the head's smile offsets). Errors on
the vertices the smile moves (more than 5% of its largest offset) over their mean offset,
and per piece in millimetres, against the nearest-point transfer after a similarity fit
on the landmarks; and 52 keys onto the head, after the registration.
"""

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from register_baseline import closest_point_baseline  # noqa: E402
from transfer_baseline import closest_point_offsets  # noqa: E402

from solver import read_landmarks, read_mesh, register, transfer_shape_keys  # noqa: E402
from solver.boundary_loop import boundary_loops  # noqa: E402
from solver import pieces  # noqa: E402
from solver.carry import harmonic_carry, piece_carry  # noqa: E402
from solver.pieces import fill_opening, mesh_pieces  # noqa: E402

HEAD, SMILE = "heads/ict_head_neutral.obj", "heads/ict_head_neutral_smile.obj"
SFM, MEDIAPIPE = "sfm/sfm_mean.obj", "mediapipe/face_model_with_iris.obj"
FACE, R00, R00_SMILE = "ict/ict_neutral_face.obj", "ict/ict_random00_seed2024.obj", "ict/ict_random00_seed2024_smile.obj"
LPS = "scans/lps_face_R2.5.obj"
#: The Lee Perry-Smith scan's landmarks, picked by hand (tests/transfer_cases.py).
LPS_LANDMARKS = {"right_eye_outer": 330, "right_eye_inner": 3768, "left_eye_inner": 3023,
                 "left_eye_outer": 725, "nose_tip": 1071, "mouth_right": 651, "mouth_left": 382}
#: The ICT face area: the head's first vertices (the ICT faces' ids).
FACE_AREA = 9409
#: Pieces of the ICT head by what they are (piece numbers as solver.pieces numbers them).
ICT_PARTS = {"skin": [0], "mouth socket": [1], "teeth and gums": list(range(2, 34)),
             "eyeballs": list(range(34, 38)), "eye blend, lashes, occlusion": list(range(38, 56))}


def load(rel, landmarks=None):
    m = read_mesh(DATA / rel)
    return m.V, m.F, m.uv, landmarks or read_landmarks(DATA / (rel[:-4] + ".landmarks.json"))


def capped(V, F):
    """Every boundary loop of (V, F) closed by a fill: a closed mesh."""
    for loop in boundary_loops(F):
        X, T = fill_opening(V[loop])
        ids = np.concatenate([loop, len(V) + np.arange(len(X))])
        V, F = np.vstack([V, X]), np.vstack([F, ids[T]])
    return V, F


def closed_head():
    V, F, uv, lm = load(HEAD)
    fp, vp, _ = mesh_pieces(F, len(V))
    return (*capped(V[vp == 0], F[fp == 0]), None, lm)


def closed_lps():
    V, F, _, lm = load(LPS, LPS_LANDMARKS)
    return (*capped(V, F), None, lm)


def identity_head(V, F, face_V):
    """The ICT head (V, F) with another identity's face area ``face_V`` (its first
    ``FACE_AREA`` vertices): the face's displacement extended harmonically over the skin,
    every other piece moved by the similarity of the skin near it (solver.carry)."""
    n = len(V)
    fp, vp, _ = mesh_pieces(F, n)
    known = np.arange(n) < FACE_AREA
    D0 = np.zeros((n, 3))
    D0[:FACE_AREA] = face_V[:FACE_AREA] - V[:FACE_AREA]
    D, reached = harmonic_carry(F[fp == 0], n, known, D0)
    X = V + np.where(reached[:, None], D, 0.0)
    rest = np.flatnonzero(~reached & (vp >= 0))
    groups = [rest[vp[rest] == p] for p in np.unique(vp[rest])]
    return piece_carry(V, X, groups, V[reached], X[reached])


class StageCPU:
    """A ``register`` callback booking the process's CPU time to the stage it reports
    (``seconds``); the second disk maps of two whole heads (after the first 'target_disk')
    to 'focus', as the summary's wall-clock seconds book them."""

    def __init__(self):
        self.seconds, self.stage, self.last, self.mapped = {}, None, time.process_time(), False

    def __call__(self, progress):
        now = time.process_time()
        if self.stage is not None:
            self.seconds[self.stage] = self.seconds.get(self.stage, 0.0) + now - self.last
        stage = progress.stage
        if stage in ("source_disk", "target_disk") and self.mapped:
            stage = "focus"
        self.mapped |= stage == "target_disk"
        self.stage, self.last = stage, now


def timed(src, tgt, repeat, method):
    """Median seconds per stage over ``repeat`` runs (and ``cpu``: the process's CPU time,
    what an idle machine's wall clock would be for the serial part; ``cpu_<stage>``: its
    share per stage, :class:`StageCPU`), the last registration."""
    runs, reg = [], None
    for _ in range(repeat):
        pieces._MADE.clear()          # a cold run: no disk kept from the last one
        clock = StageCPU()
        c0 = time.process_time()
        reg = register(src[0], src[1], tgt[0], tgt[1], src[3], tgt[3], uv_t=tgt[2], uv_s=src[2], workers=1,
                       method=method, callback=clock)
        runs.append(dict(reg.summary["seconds"], cpu=time.process_time() - c0,
                         **{"cpu_" + k: v for k, v in clock.seconds.items()}))
    med = {k: float(np.median([r.get(k, 0.0) for r in runs])) for k in runs[0]}
    return med, reg


def baseline(src, tgt):
    names = list(src[3])
    return closest_point_baseline(src[0], tgt[0], tgt[1], src[0][[src[3][k] for k in names]],
                                  tgt[0][[tgt[3][k] for k in names]])


def eye(tgt):
    lm = tgt[3]
    return float(np.linalg.norm(tgt[0][lm["right_eye_outer"]] - tgt[0][lm["left_eye_outer"]]))


def ibug_ratio(src, tgt, reg, kinds):
    common = json.loads((DATA / "ict_sfm_ibug_common.json").read_text())["pairs"]
    fixed = set(src[3].values())
    kept = [(v[kinds[0]], v[kinds[1]]) for _, v in sorted(common.items(), key=lambda kv: int(kv[0]))
            if v[kinds[0]] not in fixed]
    ps, pt = np.array([a for a, _ in kept]), np.array([b for _, b in kept])
    B = baseline(src, tgt)
    e = eye(tgt)
    ours = np.linalg.norm(reg.positions[ps] - tgt[0][pt], axis=1).mean() / e
    base = np.linalg.norm(B[ps] - tgt[0][pt], axis=1).mean() / e
    return f"{len(ps)} ibug points: {100 * ours:.2f}% of the eye distance, baseline {100 * base:.2f}%, {ours / base:.2f}x"


def chin_ratio(src, tgt, reg):
    B = baseline(src, tgt)
    e = eye(tgt)
    ours = np.linalg.norm(reg.positions[966] - tgt[0][152]) / e
    base = np.linalg.norm(B[966] - tgt[0][152]) / e
    return f"chin: {100 * ours:.2f}% of the eye distance, baseline {100 * base:.2f}%, {ours / base:.2f}x"


def per_piece(src, tgt, reg):
    _, vp, _ = mesh_pieces(src[1], len(src[0]))
    d = np.linalg.norm(reg.positions - tgt[0], axis=1)
    b = np.linalg.norm(baseline(src, tgt) - tgt[0], axis=1)
    lines = []
    for name, ids in ICT_PARTS.items():
        k = np.isin(vp, ids)
        lines.append(f"  {name:30s} {int(k.sum()):6d} vertices: mean {10 * d[k].mean():6.2f} mm, "
                     f"max {10 * d[k].max():6.2f} mm (baseline mean {10 * b[k].mean():6.2f} mm)")
    k = np.arange(len(d)) < FACE_AREA
    lines.append(f"  {'skin, the ICT face area':30s} {int(k.sum()):6d} vertices: mean {10 * d[k].mean():6.2f} mm "
                 f"(baseline {10 * b[k].mean():6.2f} mm)")
    return lines


def report(name, sec, reg, extra):
    s = reg.summary
    c = {k[4:]: v for k, v in sec.items() if k.startswith("cpu_")}
    total = sec["cpu"]
    share = c.get("topology", 0.0) + c.get("carry", 0.0)
    lm = sum(v for k, v in c.items() if k in ("teichmuller", "harmonic"))
    print(f"{name}: {sec['total']:.2f} s wall, {total:.2f} s CPU (CPU: openings and pieces "
          f"{c.get('topology', 0.0):.2f} + {c.get('carry', 0.0):.2f} s = {100 * share / total:.0f}%, focus "
          f"{c.get('focus', 0.0):.2f} s = {100 * c.get('focus', 0.0) / total:.0f}%, disk maps "
          f"{c.get('source_disk', 0.0) + c.get('target_disk', 0.0):.2f} s, landmark map {lm:.2f} s, fit "
          f"{c.get('fit', 0.0):.2f} s, unfold {c.get('unfold', 0.0):.2f} s), {s['iterations']} iterations, "
          f"focus '{s['focus']['rule']}', registered {s['registered_faces']} of {len(reg.registered)} triangles, "
          f"surface folds {s['surface_folds']} (before the unfold {s['unfold']['folds_before']}, ears freed "
          f"{s['unfold'].get('freed_ears', 0)}), flipped {s['flipped_faces']}, landmark error "
          f"{s['landmark_error']:.1e}, inverted {s['inverted']}")
    for line in extra:
        print(line)


def cli_seconds(repeat, method):
    with tempfile.TemporaryDirectory() as tmp:
        args = [sys.executable, "-m", "solver", "register", str(DATA / HEAD), str(DATA / SMILE),
                "--source-landmarks", str(DATA / (HEAD[:-4] + ".landmarks.json")),
                "--target-landmarks", str(DATA / (SMILE[:-4] + ".landmarks.json")),
                "--out", str(Path(tmp) / "r.npz"), "--quiet", "--method", method]
        out, cpu = [], []
        for _ in range(repeat):
            t, c = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
            subprocess.run(args, cwd=REPO, check=True)
            d = resource.getrusage(resource.RUSAGE_CHILDREN)
            out.append(time.perf_counter() - t)
            cpu.append(d.ru_utime - c.ru_utime + d.ru_stime - c.ru_stime)
    return float(np.median(out)), out, float(np.median(cpu))


def registrations(a, method, m):
    """Every pair of the module's description, with method ``method``."""
    sec, reg = timed(m["face"], m["r00_smile"], a.repeat, method)
    report("for comparison, ICT face -> ICT random00 smiling (one disk each)", sec, reg, [])
    sec, reg = timed(m["head"], m["smile"], a.repeat, method)
    report("ICT head -> ICT head smiling", sec, reg, per_piece(m["head"], m["smile"], reg))
    for name, src, tgt, kinds in (("ICT head -> SFM face", m["head"], m["sfm"], ("ict", "sfm")),
                                  ("SFM face -> ICT head", m["sfm"], m["head"], ("sfm", "ict"))):
        sec, reg = timed(src, tgt, a.repeat, method)
        report(name, sec, reg, ["  " + ibug_ratio(src, tgt, reg, kinds)])
    sec, reg = timed(m["head"], m["mp"], a.repeat, method)
    report("ICT head -> MediaPipe face with iris", sec, reg, ["  " + chin_ratio(m["head"], m["mp"], reg)])
    for name, src, tgt in ((f"closed ICT skin ({len(m['closed'][1])} triangles) -> ICT head", m["closed"], m["head"]),
                           (f"closed Lee Perry-Smith scan ({len(m['lps_closed'][1])} triangles) -> ICT head",
                            m["lps_closed"], m["head"]),
                           ("ICT head -> closed Lee Perry-Smith scan", m["head"], m["lps_closed"]),
                           ("closed Lee Perry-Smith scan -> ICT face", m["lps_closed"], m["face"]),
                           ("Lee Perry-Smith scan as it comes -> ICT head", m["lps"], m["head"])):
        sec, reg = timed(src, tgt, 1, method)
        report(name + " (1 run)", sec, reg, [])


def key_errors(D, truth, vp):
    """(relative mean on the moved vertices, per-part mean mm) of offsets ``D``."""
    mag = np.linalg.norm(truth, axis=1)
    moved = mag > 0.05 * mag.max()
    e = np.linalg.norm(D - truth, axis=1)
    parts = {"moved": moved}
    if vp is not None:
        parts.update({"moved, face area": moved & (np.arange(len(D)) < FACE_AREA),
                      "moved, beyond": moved & (np.arange(len(D)) >= FACE_AREA)})
        parts.update({k: np.isin(vp, v) for k, v in ICT_PARTS.items() if k != "skin"})
    return e[moved].mean() / mag[moved].mean(), {k: 10 * e[p].mean() for k, p in parts.items() if p.any()}


def key_case(name, src, tgt, key, truth, method):
    """The smile carried (ours: pieces follow as a whole; plain: every vertex at its landing
    point) against the nearest-point baseline; prints one block."""
    reg = register(src[0], src[1], tgt[0], tgt[1], src[3], tgt[3], uv_t=tgt[2], uv_s=src[2], workers=1,
                   method=method)
    args = (src[0], tgt[0], tgt[1], reg.target_face, reg.target_bary, {"smile": key})
    ours = transfer_shape_keys(*args, F_s=src[1], carried_by=reg.carried_by)["smile"] - src[0]
    plain = transfer_shape_keys(*args)["smile"] - src[0]
    names = sorted(src[3])
    base = closest_point_offsets(src[0], tgt[0], tgt[1], src[0][[src[3][k] for k in names]],
                                 tgt[0][[tgt[3][k] for k in names]], key - tgt[0])
    vp = mesh_pieces(src[1], len(src[0]))[1] if len(src[0]) > FACE_AREA + 3 else None
    rows = [(label, *key_errors(D, truth, vp)) for label, D in
            (("ours", ours), ("every vertex at its landing point", plain), ("nearest point baseline", base))]
    print(f"{name} ({method}): error / mean offset on the moved vertices: "
          + ", ".join(f"{label} {rel:.3f}" for label, rel, _ in rows)
          + f"; ours / baseline {rows[0][1] / rows[2][1]:.2f}")
    for part in rows[0][2]:
        print(f"  {part:30s} mm: " + ", ".join(f"{label} {per[part]:.2f}" for label, _, per in rows))
    return reg


def keys(a, method, m):
    smile_V = read_mesh(DATA / SMILE).V
    head, r00 = m["head"], m["r00"]
    offsets = smile_V - head[0]
    key_case("ICT head -> ICT random00 face, its smile", head, r00, read_mesh(DATA / R00_SMILE).V, offsets, method)
    key_case("ICT random00 face -> ICT head, its smile", r00, head, smile_V,
             read_mesh(DATA / R00_SMILE).V - r00[0], method)
    other = identity_head(head[0], head[1], r00[0])
    tgt = (other, head[1], head[2], head[3])
    reg = key_case("ICT head -> the ICT head with random00's face, its smile", head, tgt, other + offsets,
                   offsets, method)
    rng = np.random.default_rng(0)
    many = {f"key{i:02d}": other + rng.uniform(-1, 1) * offsets for i in range(52)}
    times = []
    for _ in range(a.repeat):
        c0 = time.process_time()
        transfer_shape_keys(head[0], other, head[1], reg.target_face, reg.target_bary, many, F_s=head[1],
                            carried_by=reg.carried_by)
        times.append(time.process_time() - c0)
    print(f"  52 keys onto the head ({len(head[1])} triangles) after the registration: "
          f"{statistics.median(times):.2f} s CPU (median of {a.repeat})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-cli", action="store_true")
    ap.add_argument("--no-keys", action="store_true")
    ap.add_argument("--methods", nargs="+", default=["teichmuller", "fit"])
    a = ap.parse_args(argv)
    m = {"head": load(HEAD), "smile": load(SMILE), "sfm": load(SFM), "mp": load(MEDIAPIPE), "face": load(FACE),
         "r00": load(R00),
         "r00_smile": load(R00_SMILE),
         "closed": closed_head(), "lps_closed": closed_lps(), "lps": load(LPS, LPS_LANDMARKS)}
    for method in a.methods:
        print(f"--- method {method}")
        registrations(a, method, m)
        if not a.no_keys:
            keys(a, method, m)
        if not a.no_cli:
            med, runs, cpu = cli_seconds(a.repeat, method)
            print(f"command line, ICT head -> ICT head smiling, start to exit: median {med:.2f} s "
                  f"({', '.join(f'{x:.2f}' for x in runs)}), CPU {cpu:.2f} s over all its processes")


if __name__ == "__main__":
    main()
