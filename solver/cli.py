"""Command line: ``python -m solver disk ...``, ``register ...`` and ``bake ...``.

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
import signal
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

from .errors import LCDError, MeshError
from .io.output_paths import check_outputs
from .io.write_outputs import write_outputs
from .entry import STOP_SIGNALS, collect_again, stop_now, stop_while_starting
from .options import METHODS

# numpy, scipy and the solver's stages are imported where a command needs them, after
# console() has set the signal handlers (this module's imports are the standard library's).

PREFIX = "lcd"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (status 2)."""

    def error(self, message):
        self.exit(2, f"{PREFIX}: error: {message} (see '{self.prog} --help')\n")


def build_parser(prog="python -m solver"):
    """The argument parser of ``python -m solver`` (and of ``lcd``, with ``prog='lcd'``)."""
    from .io.registration_file import REGISTRATION_ARRAYS, shape_text

    p = _Parser(
        prog=prog,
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
        "Meshes are taken as they come: the piece with the landmarks is registered (its openings "
        "filled, a closed piece opened), the other pieces are carried along. RESULT.npz holds "
        + ", ".join(f"{k} {shape_text(s)}" for k, (s, _) in REGISTRATION_ARRAYS.items())
        + " and, when the target has UVs, uv (m_s,3,2) (see the README).",
    )
    r.add_argument("source", metavar="SOURCE", help="source mesh (OBJ or PLY)")
    r.add_argument("target", metavar="TARGET", help="target mesh (OBJ or PLY)")
    r.add_argument("--source-landmarks", required=True, metavar="A.json",
                   help='source landmarks: {"name": vertex_id} or {"name": {"face": f, "bary": [a, b, c]}}')
    r.add_argument("--target-landmarks", required=True, metavar="B.json",
                   help="target landmarks, same names as the source's")
    r.add_argument("--method", choices=METHODS, default="fit",
                   help="map between the disks: fit (default: the Teichmueller map fitted to the "
                   "surfaces between the landmarks), teichmuller (the extremal map) or harmonic")
    r.add_argument("--out", required=True, metavar="RESULT.npz", help="output .npz")
    r.add_argument("--out-mesh", metavar="MORPHED.obj",
                   help="also write the source morphed onto the target as an OBJ mesh (the "
                   "source's triangles and, when the target has UVs, the target's UVs carried across)")
    r.add_argument("--summary", metavar="SUMMARY.json",
                   help="also write the summary (landmark_error, flipped_faces, mu_max, mu_mean, "
                   "iterations, seconds)")
    r.add_argument("--unmatched", choices=("free", "keep"), default="free",
                   help="parts of either surface with no counterpart on the other (after a "
                   "similarity fit on the landmarks): free (default) lets them take the distortion "
                   "(on the target's side by mapping target onto source and inverting), keep gives "
                   "the plain extremal map")
    r.add_argument("--outer-boundary", type=int, metavar="VERTEX",
                   help="a source vertex on the boundary loop that becomes the circle of the disk "
                   "map (default: the longest loop in 3D; every other loop is an opening, filled "
                   "for the computation)")
    r.add_argument("--target-outer-boundary", type=int, metavar="VERTEX",
                   help="the same for the target")
    r.add_argument("--workers", choices=("auto", "1", "2"), default="auto",
                   help="processes for the two disk maps: 2 maps the target in a forked worker "
                   "(default auto: 2 on Linux with two cores and meshes of 10000 faces or more)")
    r.add_argument("--quiet", action="store_true", help="no progress on stderr")
    r.set_defaults(func=_cmd_register)
    _add_bake_parser(sub)
    return p


def _add_bake_parser(sub):
    b = sub.add_parser(
        "bake",
        help="carry the target's texture and shape keys onto the source through a registration",
        description="Through RESULT.npz (written by `register` for SOURCE and TARGET): bake the "
        "target's texture IMAGE into the source's own UV layout (--image, --out), and/or carry "
        "target shape keys onto the source (--target-shapes, --out-shapes).",
    )
    b.add_argument("source", metavar="SOURCE", help="source mesh (OBJ or PLY), as registered")
    b.add_argument("target", metavar="TARGET", help="target mesh (OBJ or PLY) with the image's UVs")
    b.add_argument("result", metavar="RESULT.npz", help="the registration of SOURCE onto TARGET")
    b.add_argument("--source-uv", metavar="UV.obj",
                   help="take the UV layout to bake into from this file (the same mesh as SOURCE, "
                   "e.g. exported with another UV map; default: SOURCE's own UVs)")
    b.add_argument("--image", metavar="IMAGE", help="the target's texture (PNG, JPEG, ...)")
    b.add_argument("--out", metavar="BAKED.png", help="the baked texture (8-bit RGBA PNG)")
    b.add_argument("--size", type=int, metavar="N",
                   help="baked texture size N x N (default: the image's own size)")
    b.add_argument("--margin", type=int, default=8, metavar="N",
                   help="texels of margin grown around the UV islands (default 8); beyond it "
                   "the texture is transparent")
    b.add_argument("--samples", type=int, default=2, metavar="N",
                   help="N x N samples per texel (default 2)")
    b.add_argument("--target-shapes", nargs="+", metavar="SHAPE.obj",
                   help="target shape keys: meshes with the target's vertices in the target's "
                   "order; each becomes a source shape named after its file")
    b.add_argument("--out-shapes", metavar="DIR",
                   help="folder for the source shapes (DIR/<name>.obj: SOURCE with the key's "
                   "positions; created if missing)")
    b.add_argument("--shape-scale", type=float, default=1.0, metavar="S",
                   help="factor on the offsets, source units per target unit (default 1)")
    b.add_argument("--quiet", action="store_true", help="no progress on stderr")
    b.set_defaults(func=_cmd_bake)


def main(argv=None, prog="python -m solver"):
    """Run the command line; returns the exit status.

    SIGTERM and SIGHUP are handled as Ctrl-C is: the run stops, temporary files and
    worker processes are removed, and the status is 128 + the signal's number.
    """
    args = build_parser(prog).parse_args(argv)
    try:
        with _signals_as_interrupts():
            return args.func(args)
    except KeyboardInterrupt as e:
        e = e if isinstance(e, Interrupted) else Interrupted(signal.SIGINT)
        wrote = getattr(args, "wrote", None)
        _error(f"interrupted ({e.name}); " + ("the outputs had been written: " + ", ".join(wrote)
                                             if wrote else "nothing written"))
        return 128 + e.signum
    except LCDError as e:
        _error(str(e))
        return 2
    except OSError as e:
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        _error(f"{where}{e.strerror or e}")
        return 2
    except Exception as e:  # an internal bug: one line, traceback on request
        if os.environ.get("LCD_DEBUG") == "1":
            import traceback

            traceback.print_exc()
        line = f"{type(e).__name__}: {e}".replace("\n", " ")
        print(f"{PREFIX}: internal error: {line} (set LCD_DEBUG=1 for the traceback)",
              file=sys.stderr, flush=True)
        return 1


def console(argv=None, prog="lcd"):
    """The ``lcd`` command (``pip install .``'s entry point) and ``python -m solver``: run
    :func:`main` and exit with its status. Every output is written, synced and renamed by
    then, so the interpreter's teardown of numpy and scipy (about 0.1 s) is skipped.

    The signal handlers come first (:func:`solver.entry.stop_while_starting`; ``lcd`` and
    ``python -m solver`` set them before this module is imported), before numpy and the
    solver: a signal while they load or the arguments are read ends the process with
    128 + its number and one line, nothing written, no traceback."""
    stop_while_starting()
    try:
        status = main(argv, prog)
    except SystemExit as e:  # argparse: usage errors and --help
        status = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, SIGTERM or SIGHUP during a command."""

    def __init__(self, signum=None):
        super().__init__()
        self.signum = int(signum or signal.SIGINT)
        self.name = signal.Signals(self.signum).name


@contextmanager
def _signals_as_interrupts():
    """SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted` in the block (main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, _frame):
        raise Interrupted(signum)

    old = {signum: signal.signal(signum, handler) for signum in STOP_SIGNALS}
    try:
        yield
    finally:
        for signum, h in old.items():  # after a command, stop_while_starting's "nothing written"
            signal.signal(signum, signal.SIG_IGN if h is stop_now else h)  # is no longer true


def _write(args, outputs):
    """write_outputs, then note on ``args`` that they are written (for an interrupt's message)."""
    write_outputs(outputs, written=lambda: setattr(args, "wrote", [str(k) for k in outputs]))


def _error(message):
    print(f"{PREFIX}: error: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


def _info(args, message):
    if not getattr(args, "quiet", False):
        print(f"{PREFIX}: {message}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- commands


def _load_mesh(path, disk=True):
    """read_mesh + validate_mesh (``disk``) or coerce_mesh (a mesh as it comes, for
    ``register``, whose piece to register is checked as a disk there), messages prefixed
    by the path."""
    from .io.read_mesh import read_mesh
    from .validate import coerce_mesh, validate_mesh

    mesh = read_mesh(path)  # its errors already name the path
    try:
        V, F = (validate_mesh if disk else coerce_mesh)(mesh.V, mesh.F)
    except MeshError as e:
        raise MeshError(f"{path}: {e}") from None
    if V.shape == mesh.V.shape:  # the same numbers: held once (and sent once by a worker)
        mesh = mesh._replace(V=V, F=F)
    return mesh, V, F


def _load_any_mesh(path):
    return _load_mesh(path, disk=False)


#: With ``--workers auto``, target files at least this large are read in a worker while the
#: source is read (``--workers 2`` always does): a 37 MB OBJ with UVs took 2.4 s to parse,
#: the 2.6 MB ICT head 0.48 s.
PARALLEL_READ_BYTES = 2_000_000


def _load_meshes(source, target, workers, load=None):
    """:func:`_load_mesh` (or ``load``) of both files, the target's in a worker process when
    it pays."""
    from . import worker

    load = _load_mesh if load is None else load
    job = worker.start(load, target) if _read_in_worker(target, workers) else None
    try:
        src = load(source)
    except BaseException:
        worker.close(job)
        raise
    return src, (load(target) if job is None else worker.finish(job))


def _cmd_disk(args):
    check_outputs([(args.out, "--out", (".npz",))], [args.mesh])
    t0 = time.perf_counter()
    _mesh, V, F = _load_mesh(args.mesh)
    from .disk_conformal_map import disk_conformal_map

    import numpy as np

    from .io.registration_file import npz_bytes

    collect_again()
    uv = np.asarray(disk_conformal_map(V, F), dtype=np.float64)
    _write(args, {args.out: npz_bytes({"uv": uv})})
    _info(args, f"wrote {args.out} ({len(V)} vertices, {len(F)} faces, "
                f"{time.perf_counter() - t0:.2f} s)")
    return 0


def _cmd_register(args):
    from .io.registration_file import registration_bytes

    outs = [(args.out, "--out", (".npz",)), (args.summary, "--summary", (".json",)),
            (args.out_mesh, "--out-mesh", (".obj",))]
    check_outputs([o for o in outs if o[0]],
                  [args.source, args.target, args.source_landmarks, args.target_landmarks])

    (src_mesh, V_s, F_s), (tgt_mesh, V_t, F_t), lm_s, lm_t = _read_sides(args)

    from .register import register

    workers = args.workers if args.workers == "auto" else int(args.workers)
    collect_again()
    reg = register(V_s, F_s, V_t, F_t, lm_s, lm_t, uv_t=tgt_mesh.uv, method=args.method,
                   unmatched=args.unmatched, workers=workers, callback=_progress_printer(args),
                   uv_s=src_mesh.uv, outer_s=args.outer_boundary, outer_t=args.target_outer_boundary)
    outputs = {args.out: registration_bytes(reg, with_uv=tgt_mesh.uv is not None)}
    if args.out_mesh:
        from .io.write_obj import obj_bytes

        outputs[args.out_mesh] = obj_bytes(reg.positions, F_s, reg.uv if tgt_mesh.uv is not None else None)
    if args.summary:
        summary = dict(reg.summary)
        summary.setdefault("method", args.method)
        summary.setdefault("landmark_names", list(reg.landmark_names))
        text = json.dumps(json_safe(summary), indent=1, allow_nan=False) + "\n"
        outputs[args.summary] = text.encode()
    _write(args, outputs)
    for side in ("source", "target"):
        _info(args, f"{side}: {describe_side(reg.summary.get(side))}")
    if not reg.summary.get("converged", True):
        which = "teichmuller map (the fit's start)" if args.method == "fit" else f"{args.method} map"
        _info(args, f"warning: the {which} stopped after {reg.summary['iterations']} rounds "
                    "without meeting its stopping test (a further step would fold the map or the "
                    "rounds ran out); the result is fold-free and landmark-exact but not optimal")
    for line in reg.summary.get("warnings", ()):
        _info(args, f"warning: {line}")
    _info(args, "wrote " + ", ".join(str(k) for k in outputs))
    return 0


#: The steps of :func:`_side`, in the order the command takes them for both sides.
SIDE_STEPS = ("mesh", "landmarks", "validate", "topology")


def _read_sides(args):
    """``register``'s inputs read and checked: each side's mesh, landmarks and disk to
    compute on (:func:`_side`), the target's in a worker process while the source's are
    made here when it pays (as :func:`_load_meshes` decides for the files), the disks kept
    for ``register`` (:func:`solver.pieces.keep_prepared`). A problem is raised in the
    command's order whichever process found it: the meshes (source first), the landmark
    files, their names matched, the landmarks on the meshes, their pairs, the disks.
    Returns ``(mesh, V, F)`` of each side and the landmarks of each, checked."""
    from .landmark_checks import check_landmark_pairs
    from .landmarks import match_landmarks
    from .pieces import keep_prepared
    from . import worker

    sides = [(args.source, args.source_landmarks, args.outer_boundary, "source"),
             (args.target, args.target_landmarks, args.target_outer_boundary, "target")]
    job = worker.start(_side, *sides[1]) if _read_in_worker(args.target, args.workers) else None
    try:
        src = _side(*sides[0])
        _raise_at(src, "mesh")
        tgt = _side(*sides[1]) if job is None else worker.finish(job)
    except BaseException:
        worker.close(job)
        raise
    if job is not None and "surface" in tgt:  # made in the worker: register's to reuse
        keep_prepared(tgt["surface"], *tgt["mesh"][1:], tgt["validated"], *sides[1][2:])
    for step in SIDE_STEPS[:2]:
        _raise_at(src, step)
        _raise_at(tgt, step)
    labels = (f"source ({args.source_landmarks})", f"target ({args.target_landmarks})")
    names = match_landmarks(src["landmarks"], tgt["landmarks"], *labels)
    _raise_at(src, "validate")
    _raise_at(tgt, "validate")
    lm_s, lm_t = src["validated"], tgt["validated"]
    check_landmark_pairs(names, [lm_s[k] for k in names], [lm_t[k] for k in names], *src["mesh"][1:],
                         *tgt["mesh"][1:], labels)  # (register checks again, naming no files)
    _raise_at(src, "topology")
    _raise_at(tgt, "topology")
    return src["mesh"], tgt["mesh"], lm_s, lm_t


def _read_in_worker(target, workers):
    """Whether :func:`_load_meshes` would read ``target`` in a worker process."""
    from . import worker

    try:
        big = os.path.getsize(target) >= PARALLEL_READ_BYTES
    except OSError:
        big = False  # read_mesh names the problem
    return workers == "2" or (workers == "auto" and big and worker.can_fork())


def _side(mesh_path, lm_path, outer, which):
    """One side of ``register`` read and checked by itself, step by step
    (:data:`SIDE_STEPS`): the mesh (read and coerced, :func:`_load_any_mesh`), its
    landmark file read, the landmarks checked on the mesh, the disk to compute on
    (:func:`_check_topology`). Returns a dict of what each step made (``mesh``,
    ``landmarks``, ``validated``, ``surface``) and, when a step failed, ``error``: the
    step and its exception, raised by :func:`_raise_at` when the command reaches that
    step for this side."""
    from .landmarks import read_landmarks, validate_landmarks

    out, step = {}, "mesh"
    try:
        out["mesh"] = _, V, F = _load_any_mesh(mesh_path)
        step = "landmarks"
        out["landmarks"] = read_landmarks(lm_path)
        step = "validate"
        out["validated"] = validate_landmarks(out["landmarks"], V, F, source=f"{lm_path} on {mesh_path}",
                                              boundary=())
        step = "topology"
        out["surface"] = _check_topology(V, F, out["validated"], outer, mesh_path, lm_path, which)
    except (LCDError, OSError) as e:
        out["error"] = (step, e)
    return out


def _raise_at(side, step):
    """Raise the error of :func:`_side`'s ``side`` if it failed at ``step``."""
    if side.get("error") and side["error"][0] == step:
        raise side["error"][1]


def _check_topology(V, F, landmarks, outer, mesh_path, lm_path, which):
    """The disk ``register`` will compute on (:func:`solver.pieces.prepare`, which keeps
    it for ``register``), made here first so that a problem with the mesh or its landmarks
    stops the command before any progress, named with the files."""
    from .errors import LandmarkError
    from .pieces import prepare

    try:
        return prepare(V, F, landmarks, outer, which)
    except LandmarkError as e:
        raise LandmarkError(f"{lm_path} on {mesh_path}: {e}") from None
    except MeshError as e:
        raise MeshError(f"{mesh_path}: {e}") from None


def describe_side(side):
    """One line for what was done with a mesh (``Registration.summary['source']``)."""
    if not side:
        return "?"
    parts = [f"piece {side['piece']} registered ({side['piece_faces']} faces)" if side["pieces"] > 1
             else f"{side['piece_faces']} faces"]
    outer = side["outer"]
    parts.append(f"circle: {'a cut opening the closed mesh' if outer['cut'] else 'outer loop'} "
                 f"({outer['vertices']} vertices)")
    if side["openings"]:
        parts.append(f"{len(side['openings'])} opening(s) filled ({', '.join(map(str, side['openings']))} "
                     "vertices)")
    if "focus_faces" in side:
        parts.append(f"computed on {side['focus_faces']} of its faces")
    if side.get("cut_faces"):
        parts.append(f"{side['cut_faces']} faces carried with the registered surface")
    if side["carried"]:
        faces = sum(c["faces"] for c in side["carried"])
        parts.append(f"{len(side['carried'])} other piece(s) carried ({faces} faces)")
    return "; ".join(parts)


def _progress_printer(args):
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

    return progress


def _cmd_bake(args):
    if (args.image is None) != (args.out is None):
        raise LCDError("--image and --out go together (the texture to bake and where to write it)")
    if (args.target_shapes is None) != (args.out_shapes is None):
        raise LCDError("--target-shapes and --out-shapes go together")
    if args.image is None and args.target_shapes is None:
        raise LCDError("nothing to do: give --image and --out, or --target-shapes and --out-shapes")
    from .io.registration_file import read_registration

    _check_bake_outputs(args)
    (src_mesh, V_s, F_s), (tgt_mesh, V_t, F_t) = _load_meshes(args.source, args.target, "auto",
                                                              _load_any_mesh)
    reg = read_registration(args.result, len(V_s), len(V_t), len(F_t))
    keys = _read_shapes(args.target_shapes, V_t, F_t) if args.target_shapes else None
    collect_again()
    outputs = {}
    if args.image:
        outputs[args.out] = _baked_png(args, src_mesh, F_s, tgt_mesh, F_t, reg)
    if keys:
        outputs.update(_shape_files(args, src_mesh, V_s, V_t, F_t, reg, keys))
    made = None
    if args.out_shapes and not Path(args.out_shapes).exists():
        made = Path(args.out_shapes)
        made.mkdir(parents=True)
    try:
        _write(args, outputs)
    except BaseException:
        if made is not None and not any(made.iterdir()):
            made.rmdir()
        raise
    _info(args, "wrote " + (", ".join(str(k) for k in outputs) if len(outputs) <= 4 else
                            f"{len(outputs)} files"))
    return 0


def _check_bake_outputs(args):
    """check_outputs for ``bake``: --out, and every DIR/<name>.obj of --out-shapes."""
    inputs = [args.source, args.target, args.result, args.image, args.source_uv,
              *(args.target_shapes or ())]
    outs = [(args.out, "--out", (".png",))] if args.out else []
    if args.out_shapes:
        folder = Path(args.out_shapes)
        if folder.exists() and not folder.is_dir():
            raise LCDError(f"{folder}: not a folder (for --out-shapes)")
        if folder.is_dir():
            outs += [(folder / f"{Path(p).stem}.obj", "--out-shapes", (".obj",)) for p in args.target_shapes]
        elif not os.access(_existing_parent(folder), os.W_OK | os.X_OK):
            raise LCDError(f"{folder}: cannot be created, {_existing_parent(folder)} is not writable "
                           "(for --out-shapes)")
    check_outputs(outs, inputs)


def _existing_parent(path):
    path = Path(os.path.abspath(path))
    while not path.exists():
        path = path.parent
    return path


def _baked_png(args, src_mesh, F_s, tgt_mesh, F_t, reg):
    import numpy as np

    from .bake import bake_texture
    from .io.read_image import png_bytes, read_image

    uv_s = src_mesh.uv
    where = args.source
    if args.source_uv:
        uv_mesh, _V, F = _load_any_mesh(args.source_uv)
        if not np.array_equal(F, F_s):
            raise LCDError(f"{args.source_uv}: not the same mesh as {args.source} (its "
                           f"{len(F)} triangles differ from the source's {len(F_s)})")
        uv_s, where = uv_mesh.uv, args.source_uv
    if uv_s is None:
        raise LCDError(f"{where}: no UVs to bake into (give the source's UV layout with --source-uv)")
    if tgt_mesh.uv is None:
        raise LCDError(f"{args.target}: the target has no UVs, so its image cannot be read")
    image = read_image(args.image)
    last = [-1]

    def progress(p):
        step = int(10 * p.fraction)
        if step != last[0]:
            last[0] = step
            _info(args, f"[bake] {100 * p.fraction:3.0f}% {p.message}")

    res = bake_texture(F_s, uv_s, reg["disk_map"], reg["target_disk"], F_t, tgt_mesh.uv, image,
                       size=args.size, margin=args.margin, samples=args.samples, callback=progress)
    if res.skipped_faces:
        _info(args, f"warning: {res.skipped_faces} source faces are not registered (carried pieces, "
                    "parts cut away) and were not baked")
    if res.overlap_samples:
        _info(args, f"warning: {res.overlap_samples} samples fell where the source's UV islands "
                    "overlap; those texels show one of the overlapping faces")
    return png_bytes(res.image)


def _read_shapes(paths, V_t, F_t):
    """Target shapes by name (their file stems), each checked to be the target's mesh."""
    from .io.read_mesh import read_mesh

    keys = {}
    for path in paths:
        name = Path(path).stem
        if name in keys:
            raise LCDError(f"{path}: two target shapes are named '{name}' (names come from the files)")
        mesh = read_mesh(path)
        if len(mesh.V) != len(V_t) or len(mesh.F) != len(F_t):
            raise LCDError(f"{path}: {len(mesh.V)} vertices and {len(mesh.F)} triangles, but the "
                           f"target has {len(V_t)} and {len(F_t)}: a shape must be the target's "
                           "mesh with moved vertices, in the target's vertex order")
        keys[name] = mesh.V
    return keys


def _shape_files(args, src_mesh, V_s, V_t, F_t, reg, keys):
    from .shape_transfer import transfer_shape_keys
    from .io.write_obj import obj_bytes, obj_with_positions

    shapes = transfer_shape_keys(V_s, V_t, F_t, reg["target_face"], reg["target_bary"], keys,
                                 scale=args.shape_scale, F_s=src_mesh.F, carried_by=reg.get("carried_by"))
    original = Path(args.source).read_bytes() if Path(args.source).suffix.lower() == ".obj" else None
    out = {}
    for name, X in shapes.items():
        data = obj_with_positions(original, X) if original is not None else None
        out[str(Path(args.out_shapes) / f"{name}.obj")] = (
            data if data is not None else obj_bytes(X, src_mesh.F, src_mesh.uv))
    _info(args, f"carried {len(shapes)} shape keys onto {len(V_s)} source vertices")
    return out


# --------------------------------------------------------------------------- output


def json_safe(x):
    """Numpy scalars and arrays to plain Python; NaN and infinities to None."""
    import numpy as np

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
