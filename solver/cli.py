"""Command line: ``python -m solver disk ...`` and ``python -m solver register ...``.

Exit status: 0 on success; 2 for bad input (one line on stderr naming the problem and
where, nothing written); 1 for an unexpected internal error (one line; the traceback only
with the environment variable ``LCD_DEBUG=1``). Output files are written whole or not at
all: each goes to a temporary file in its destination folder and is renamed into place
only when every output is complete.
"""

import argparse
import json
import math
import numbers
import os
import sys
import time
from pathlib import Path

import numpy as np

from .errors import LCDError, MeshError
from .write_outputs import write_outputs

PREFIX = "lcd"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (status 2)."""

    def error(self, message):
        self.exit(2, f"{PREFIX}: error: {message} (see '{self.prog} --help')\n")


def build_parser():
    """The argument parser of ``python -m solver``."""
    p = _Parser(
        prog="python -m solver",
        description="Landmark-matching Teichmueller (extremal quasiconformal) maps between "
        "disk-topology surfaces.",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    d = sub.add_parser(
        "disk",
        help="disk conformal map of a mesh",
        description="Map a disk-topology mesh conformally onto the unit disk; writes `uv` (n,2).",
    )
    d.add_argument("mesh", metavar="MESH", help="OBJ or PLY file (one piece, one boundary loop)")
    d.add_argument("--out", required=True, metavar="RESULT.npz", help="output .npz with `uv` (n,2)")
    d.add_argument("--quiet", action="store_true", help="print nothing on success")
    d.set_defaults(func=_cmd_disk)

    r = sub.add_parser(
        "register",
        help="register a source surface onto a target surface by landmarks",
        description="Landmark-matching registration phi_T^-1 o f o phi_S of SOURCE onto TARGET. "
        "RESULT.npz holds target_face (n_s,), target_bary (n_s,3), mu (m_s,), source_disk (n_s,2), "
        "target_disk (n_t,2), disk_map (n_s,2) and, when the target has UVs, uv (m_s,3,2).",
    )
    r.add_argument("source", metavar="SOURCE", help="source mesh (OBJ or PLY)")
    r.add_argument("target", metavar="TARGET", help="target mesh (OBJ or PLY)")
    r.add_argument("--source-landmarks", required=True, metavar="A.json",
                   help='source landmarks: {"name": vertex_id} or {"name": {"face": f, "bary": [a, b, c]}}')
    r.add_argument("--target-landmarks", required=True, metavar="B.json",
                   help="target landmarks, same names as the source's")
    r.add_argument("--method", choices=("teichmuller", "harmonic"), default="teichmuller",
                   help="map between the disks (default: teichmuller)")
    r.add_argument("--out", required=True, metavar="RESULT.npz", help="output .npz")
    r.add_argument("--summary", metavar="SUMMARY.json",
                   help="also write the summary (landmark_error, flipped_faces, mu_max, mu_mean, "
                   "iterations, seconds)")
    r.add_argument("--unmatched", choices=("free", "keep"), default="free",
                   help="parts of either surface with no counterpart on the other (after a "
                   "similarity fit on the landmarks): free (default) lets them take the distortion "
                   "(on the target's side by mapping target onto source and inverting), keep gives "
                   "the plain extremal map")
    r.add_argument("--workers", choices=("auto", "1", "2"), default="auto",
                   help="processes for the two disk maps: 2 maps the target in a forked worker "
                   "(default auto: 2 on Linux with two cores and meshes of 10000 faces or more)")
    r.add_argument("--quiet", action="store_true", help="no progress on stderr")
    r.set_defaults(func=_cmd_register)
    return p


def main(argv=None):
    """Run the command line; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except LCDError as e:
        _error(str(e))
        return 2
    except OSError as e:
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        _error(f"{where}{e.strerror or e}")
        return 2
    except KeyboardInterrupt:
        _error("interrupted; nothing written")
        return 130
    except Exception as e:  # an internal bug: one line, traceback on request
        if os.environ.get("LCD_DEBUG") == "1":
            import traceback

            traceback.print_exc()
        line = f"{type(e).__name__}: {e}".replace("\n", " ")
        print(f"{PREFIX}: internal error: {line} (set LCD_DEBUG=1 for the traceback)",
              file=sys.stderr, flush=True)
        return 1


def _error(message):
    print(f"{PREFIX}: error: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


def _info(args, message):
    if not getattr(args, "quiet", False):
        print(f"{PREFIX}: {message}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- commands


def _load_mesh(path):
    """read_mesh + validate_mesh, messages prefixed by the path."""
    from .read_mesh import read_mesh
    from .validate import validate_mesh

    mesh = read_mesh(path)  # its errors already name the path
    try:
        V, F = validate_mesh(mesh.V, mesh.F)
    except MeshError as e:
        raise MeshError(f"{path}: {e}") from None
    return mesh, V, F


#: With ``--workers auto``, target files at least this large are read in a worker while the
#: source is read (``--workers 2`` always does): a 37 MB OBJ with UVs took 2.4 s to parse.
PARALLEL_READ_BYTES = 4_000_000


def _load_meshes(source, target, workers):
    """:func:`_load_mesh` of both files, the target's in a worker process when it pays."""
    from . import worker

    try:
        big = os.path.getsize(target) >= PARALLEL_READ_BYTES
    except OSError:
        big = False  # read_mesh names the problem
    parallel = workers == "2" or (workers == "auto" and big and worker.can_fork())
    job = worker.start(_load_mesh, target) if parallel else None
    try:
        src = _load_mesh(source)
    except BaseException:
        worker.close(job)
        raise
    return src, (_load_mesh(target) if job is None else worker.finish(job))


def _check_output(path, option):
    """Fail early (status 2) when an output cannot be written where asked."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise LCDError(f"{path}: folder {folder} does not exist (for {option})")
    if path.is_dir():
        raise LCDError(f"{path}: is a folder (for {option})")
    if not os.access(folder, os.W_OK):
        raise LCDError(f"{path}: folder {folder} is not writable (for {option})")


def _cmd_disk(args):
    _check_output(args.out, "--out")
    t0 = time.perf_counter()
    _mesh, V, F = _load_mesh(args.mesh)
    from .disk_conformal_map import disk_conformal_map

    uv = np.asarray(disk_conformal_map(V, F), dtype=np.float64)
    write_outputs({args.out: _npz_bytes({"uv": uv})})
    _info(args, f"wrote {args.out} ({len(V)} vertices, {len(F)} faces, "
                f"{time.perf_counter() - t0:.2f} s)")
    return 0


def _cmd_register(args):
    from .landmarks import match_landmarks, read_landmarks, validate_landmarks

    _check_output(args.out, "--out")
    if args.summary:
        _check_output(args.summary, "--summary")
        if Path(args.summary).resolve() == Path(args.out).resolve():
            raise LCDError(f"{args.out}: --out and --summary name the same file")

    (src_mesh, V_s, F_s), (tgt_mesh, V_t, F_t) = _load_meshes(args.source, args.target, args.workers)
    lm_s = read_landmarks(args.source_landmarks)
    lm_t = read_landmarks(args.target_landmarks)
    match_landmarks(lm_s, lm_t, f"source ({args.source_landmarks})", f"target ({args.target_landmarks})")
    lm_s = validate_landmarks(lm_s, V_s, F_s, source=f"{args.source_landmarks} on {args.source}")
    lm_t = validate_landmarks(lm_t, V_t, F_t, source=f"{args.target_landmarks} on {args.target}")

    from .register import register

    def progress(p):
        if args.quiet:
            return
        parts = [f"{PREFIX}: [{p.stage}] {100 * float(p.fraction):3.0f}%"]
        if p.message:
            parts.append(" ".join(str(p.message).split()))
        extra = []
        if p.iteration is not None and f"iteration {p.iteration}" not in str(p.message):
            extra.append(f"iteration {p.iteration}")
        if p.mu_max is not None:
            extra.append(f"max |mu| {float(p.mu_max):.4f}")
        if extra:
            parts.append("(" + ", ".join(extra) + ")")
        print(" ".join(parts), file=sys.stderr, flush=True)

    workers = args.workers if args.workers == "auto" else int(args.workers)
    reg = register(V_s, F_s, V_t, F_t, lm_s, lm_t, uv_t=tgt_mesh.uv, method=args.method,
                   unmatched=args.unmatched, workers=workers, callback=progress)

    arrays = {
        "target_face": np.asarray(reg.target_face, dtype=np.int64),
        "target_bary": np.asarray(reg.target_bary, dtype=np.float64),
        "mu": np.asarray(reg.mu, dtype=np.complex128),
        "folded": np.asarray(reg.folded, dtype=bool),
        "source_disk": np.asarray(reg.source_disk, dtype=np.float64),
        "target_disk": np.asarray(reg.target_disk, dtype=np.float64),
        "disk_map": np.asarray(reg.disk_map, dtype=np.float64),
    }
    if tgt_mesh.uv is not None and reg.uv is not None:
        arrays["uv"] = np.asarray(reg.uv, dtype=np.float64)
    outputs = {args.out: _npz_bytes(arrays)}
    if args.summary:
        summary = dict(reg.summary)
        summary.setdefault("method", args.method)
        summary.setdefault("landmark_names", list(reg.landmark_names))
        text = json.dumps(json_safe(summary), indent=1, allow_nan=False) + "\n"
        outputs[args.summary] = text.encode()
    write_outputs(outputs)
    if not reg.summary.get("converged", True):
        _info(args, f"warning: the {args.method} map stopped after {reg.summary['iterations']} rounds "
                    "without meeting its stopping test (a further step would fold the map or the "
                    "rounds ran out); the result is fold-free and landmark-exact but not optimal")
    _info(args, "wrote " + ", ".join(str(k) for k in outputs))
    return 0


# --------------------------------------------------------------------------- output


def json_safe(x):
    """Numpy scalars and arrays to plain Python; NaN and infinities to None."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, numbers.Integral):
        return int(x)
    if isinstance(x, numbers.Real):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, numbers.Complex):
        return [json_safe(x.real), json_safe(x.imag)]
    if x is None or isinstance(x, str):
        return x
    return str(x)


def _npz_bytes(arrays):
    import io

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()
