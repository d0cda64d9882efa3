"""Landmark-matching registration of two disk-topology surfaces (docs/math.md section 1).

    source S --phi_S--> disk D_S --M--> D_S' --f--> disk D_T <--phi_T-- target T
    registration = phi_T^{-1} o f o M o phi_S

`phi_S`, `phi_T` are disk conformal maps, `M` the disk Moebius map that brings the source
landmarks closest to the target's, `f` the landmark-matching map between the disks with
free boundary: the Teichmueller map fitted to the surfaces (method 'fit', docs/math.md
section 11, the default), or the Teichmueller or harmonic map itself. `phi_T^{-1}` is applied by point location in the
target's disk map, which gives the dense correspondence every transfer reads from.
"""

import time
from typing import NamedTuple, Optional

import numpy as np

from .beltrami_coefficient import beltrami_coefficient, signed_areas
from .boundary_loop import boundary_loop
from .disk_conformal_map import disk_conformal_map
from .disk_repair import moved_disk
from .errors import LandmarkError, MeshError, SolveError
from . import fit_guard
from .fit import MAX_MU, FitSolver, template_steps
from .landmark_checks import check_landmark_pairs, check_turns, explain_fold
from .landmark_map import iter_landmark_map
from .landmarks import is_face_point, landmark_corners, landmark_positions, match_landmarks, validate_landmarks
from .locate_points import PointLocator
from .moebius import fit_disk_moebius
from .multilevel import iter_multilevel_landmark_map
from .options import METHODS, UNMATCHED, WORKERS, check_choice  # (METHODS: cli, tests)
from .run_generator import run_generator
from .transfer import transfer_positions
from .tolerances import COLLAPSED_REL, LANDMARK_DISK
from .unfold import face_normals, relax_folds
from .unmatched import hole_fans, unmatched_faces
from .validate import coerce_mesh
from . import focus, pieces, worker
from .whole_mesh import whole_mesh

#: With ``workers='auto'``, the disk maps run in two processes when both meshes have at
#: least this many faces. Below, the fork costs about what the second core saves
#: (measured, demo faces: 7K faces 0.28 s against 0.26 s serial, 12K 0.55 s against 0.64 s).
PARALLEL_MIN_FACES = 10_000

#: ``unmatched='free'``: the unmatched faces (:func:`solver.unmatched.unmatched_faces`)
#: may take this many times the distortion of the rest (the convex step's weight; see
#: :func:`solver.convex_step.teichmuller_step`).
UNMATCHED_WEIGHT = 8.0
#: ``unmatched='free'`` maps target onto source and inverts when the target's unmatched
#: share of its area is more than this many times the source's. (Where both have some,
#: as ICT's face onto its smiling random identity, 27.8% and 28.6%, the forward map lines
#: up better: 0.67 cm from the true partners against 0.78.)
REVERSE_SHARE = 2.0

# Share of the whole run each stage is expected to take, for Progress.fraction (the fit's
# share is taken from the landmark map's when the method is 'fit').
_WEIGHTS = {
    "validate": 0.02,
    "topology": 0.02,
    "focus": 0.01,
    "source_disk": 0.09,
    "target_disk": 0.09,
    "refocus": 0.05,
    "align": 0.01,
    "landmark_map": 0.59,
    "fit": 0.0,
    "correspondence": 0.05,
    "unfold": 0.01,
    "transfer": 0.03,
    "carry": 0.03,
}
_FIT_SHARE = 0.55


class Progress(NamedTuple):
    """State reported by :func:`iter_register`.

    Attributes
    ----------
    stage : str
        'validate', 'topology', 'focus' (where to compute; for two whole heads after the
        disk maps too), 'source_disk', 'target_disk', 'align', the landmark map's method
        ('teichmuller' or 'harmonic'), 'fit' (method 'fit'), 'correspondence', 'unfold',
        'transfer', 'carry' or 'done'.
    fraction : float
        Estimated share of the whole run done so far, in [0, 1].
    message : str
        One line for a status bar.
    iteration : int or None
        Iteration of the landmark map solver or of the fit (their own counts), else None.
    mu_max : float or None
        Current `max |mu|` of the disk map during the landmark map stage, else None.
    """

    stage: str
    fraction: float
    message: str
    iteration: Optional[int] = None
    mu_max: Optional[float] = None


class Registration(NamedTuple):
    """Result of :func:`register`, for every vertex, corner and face of the meshes given.

    The map is computed on one disk per side (docs/math.md section 12): the registered
    piece (the one with the landmarks), its openings filled, a closed piece opened, and,
    where one surface is a whole head, the part that corresponds (``summary['source']``,
    ``summary['target']`` say what was done). The rest of the source (its other pieces,
    what was cut away) is carried along the registered surface. ``registered`` and
    ``registered_vertices`` say which faces and vertices the map itself places.

    Attributes
    ----------
    source_disk : (n_s,2) float64
        Source disk map, already Moebius-aligned to the target (the domain of `f`); not
        aligned when the map was made target onto source and inverted (``summary['inverted']``).
        NaN at vertices not registered.
    target_disk : (n_t,2) float64
        Target disk map; NaN at target vertices off its disk.
    disk_map : (n_s,2) float64
        `f` at every registered source vertex: where it lands in the target disk (NaN at the
        others).
    target_face : (n_s,) int64
        Target face each source vertex lands in (the target's own face ids). A registered
        vertex that lands in a fill of a target opening, and every vertex not registered,
        get the target face closest to its position (``positions``), which is where its UV
        and shape keys are read.
    target_bary : (n_s,3) float64
        Its barycentric coordinates there (>= 0, rows sum to 1).
    positions : (n_s,3) float64
        The morph of every source vertex in target coordinates: registered vertices on the
        target surface (on a fill where they land in one), the others carried
        (:mod:`solver.carry`).
    uv : (m_s,3,2) float64 or None
        Per source face corner, the target's UV at ``target_face``, ``target_bary`` of the
        corner's vertex; faces of the source's other pieces keep their own UVs when
        ``uv_s`` is given (None when the target has no UVs).
    mu : (m_s,) complex128
        Beltrami coefficient of the registration (source surface -> target surface, the PL
        map taking source vertices to ``positions``) per registered source face, as
        :func:`~solver.beltrami_coefficient.beltrami_coefficient` gives it: each image triangle
        is laid flat positively oriented, so `|mu| < 1` unless degenerate (folds on the surface
        are in ``folded``). `|mu|` is frame free;
        `arg mu` is measured in each source face's own frame: the face laid flat with its
        corner 0 at the origin and the edge from corner 0 to corner 1 along the positive real
        axis (the target triangle's frame does not affect `mu`). NaN on faces not registered.
    landmark_names : list of str
        Names of the matched landmarks, in the order used everywhere.
    folded : (m_s,) bool
        Registered source faces whose morphed triangle faces away from the target surface
        where it lands (folded over on the target; `mu` cannot show these); their count is
        ``summary['surface_folds']``. A face collapsed to (near) zero area is not among them
        (its normal is rounding noise): ``summary['collapsed_faces']`` counts those.
    summary : dict
        ``landmark_error`` (max distance between the registration's image of a source
        landmark and the target landmark, target units), ``landmark_error_relative`` (the same
        over the target's bounding box diagonal), ``landmark_error_disk`` (in the target
        disk), ``flipped_faces`` (source faces whose disk map has non-positive signed area),
        ``surface_folds`` (morphed faces facing away from the target surface
        where they land; `mu` cannot show these, see above), ``collapsed_faces`` (morphed
        faces of area below 1e-6 of the mean: not judged as folds), ``unfold`` (``folds_before``: the
        surface folds before the last stage, :func:`solver.unfold.relax_folds`, laid them
        along the target; ``vertices_moved``), ``mu_max``, ``mu_mean`` (of ``|mu|`` on the
        registered faces, weighted by their areas), ``disk_mu_max``, ``disk_mu_mean`` (of `f`,
        the same way), ``iterations``, ``converged``
        (the landmark map met its stopping test; see :class:`solver.landmark_map.LandmarkMap`),
        ``unmatched_faces`` (freed with ``unmatched='free'``), ``unmatched_target_faces`` and
        ``inverted`` (the map made target onto source and inverted), ``method``,
        ``outside_points`` (source vertices snapped onto the target disk's boundary polygon;
        when inverted, onto that of the target mesh laid in the source's disk), ``source``
        and ``target`` (what each mesh is and what was done with it: pieces, the registered
        piece, its outer loop, the openings filled, a closed piece opened, the faces cut away
        and carried, the carried pieces and their faces), ``focus`` (where the map was
        computed, docs/math.md section 12), ``registered_faces``, ``landed_in_fill``,
        ``warnings`` (a list of sentences), ``seconds`` (per
        stage, plus ``total`` and ``teichmuller``: the landmark map stage, whichever method),
        and with method 'fit' ``fit_levels`` (per level of the fit: ``level``, ``points``,
        ``smoothing`` (its stiffness: averaging rounds), ``residual`` (mean distance from the
        registration to the fitted template over the vertices it follows, target units),
        ``template_distance``, ``trusted``, ``mu_mean``, ``mu_max``, ``accepted``; see
        :class:`solver.fit.Fit`).
    registered : (m_s,) bool
        Source faces placed by the map itself (the others are carried).
    registered_vertices : (n_s,) bool
        Source vertices placed by the map itself.
    carried_by : (n_s,) int8
        How each source vertex was placed: 0 by the map, 1 cut from the registered piece
        and carried with the surface around it, 2 on another piece moved by the similarity
        of the registered surface near it, 3 on another piece fitted onto a target piece of
        the same mesh, 4 in no face (:mod:`solver.carry`'s ``REGISTERED`` ... ``LOOSE``).
        Shape keys carry the same way (:func:`solver.shape_transfer.transfer_shape_keys`).
    """

    source_disk: np.ndarray
    target_disk: np.ndarray
    disk_map: np.ndarray
    target_face: np.ndarray
    target_bary: np.ndarray
    positions: np.ndarray
    uv: Optional[np.ndarray]
    mu: np.ndarray
    landmark_names: list
    summary: dict
    folded: np.ndarray
    registered: Optional[np.ndarray] = None
    registered_vertices: Optional[np.ndarray] = None
    carried_by: Optional[np.ndarray] = None


def register(V_s, F_s, V_t, F_t, landmarks_s, landmarks_t, *, uv_t=None, method="fit",
             unmatched="free", workers="auto", callback=None, uv_s=None, outer_s=None, outer_t=None):
    """Register a source surface onto a target surface with matching landmarks.

    The meshes are taken as they come (docs/math.md section 12): several connected pieces
    (the one that holds the landmarks is registered, the others are carried along), a piece
    with openings (every boundary loop but the outer one is filled for the computation), a
    closed piece (opened far from the landmarks). A piece with handles, or not a manifold,
    is refused.

    Parameters
    ----------
    V_s : (n_s,3) float64
        Source vertices.
    F_s : (m_s,3) int64
        Source faces.
    V_t : (n_t,3) float64
        Target vertices.
    F_t : (m_t,3) int64
        Target faces.
    landmarks_s, landmarks_t : dict of str -> int or FacePoint
        Landmarks by name (a vertex id, or a point inside a face); matched by name. All on
        one piece of each mesh, none on its outer loop (on the rim of an opening is fine).
    uv_t : (m_t,3,2) float64, optional
        Target UVs per face corner, transferred to the source.
    method : {'fit', 'teichmuller', 'harmonic'}
        The disk map between the landmarks: 'fit' (the default) starts from the extremal
        map and bends it, within the fold-free landmark-exact maps built by the linear
        Beltrami solver, until the registration follows a non-rigid template fitted to the
        target surface (:mod:`solver.fit`, docs/math.md section 11); 'teichmuller' is the
        extremal map (least `max |mu|`), 'harmonic' the least-harmonic-energy map.
    unmatched : {'free', 'keep'}
        Teichmueller method: what to do with parts of either surface that have no
        counterpart on the other (a neck or ears one face lacks), found by a similarity
        fit on the landmarks and a distance test (:func:`solver.unmatched.unmatched_faces`).
        'free' (the default) lets their faces, and with them the fans closing eye and mouth
        holes, take ``UNMATCHED_WEIGHT`` times the distortion of the rest: the map is
        extremal for that weighted norm, so the squeeze goes where the surfaces do not
        correspond instead of over the whole face. When the target has the unmatched parts
        (``REVERSE_SHARE``), the map is made target onto source, weighted there, and
        inverted (``summary['inverted']``; the forward map, freeing nothing, if the inverse
        would fold a source triangle). ICT's face with neck and ears onto the Surrey face
        lands its 43 unconstrained ibug points 1.17x as far from their partners as the
        closest-point baseline (the plain extremal map 1.82x); the Surrey face onto ICT's,
        inverted, 1.21x (plain 2.31x). 'keep' is the plain extremal map, which 'free' also
        is where nothing is unmatched. The fit starts from that map; the harmonic method
        ignores it.
    workers : {'auto', 1, 2}
        Processes for the two disk conformal maps, which are independent: 2 maps the
        target in a forked worker process while this one maps the source, and with method
        'fit' makes the fit's template chain in another, which reads no disk map, from
        before the disk maps (after them when the focus is 'conformal' or the source is cut
        to what corresponds) while this one makes them and the landmark map, each layer
        read as it is done. 'auto' means 2 where that is safe and pays: Linux (fork), at
        least two cores, meshes of at least ``PARALLEL_MIN_FACES`` faces each, no other
        thread running, and not inside Blender (whose Python must not fork). A worker that
        cannot start or dies is replaced by the serial computation; the result is the same.
    callback : callable, optional
        Called with each :class:`Progress`.
    uv_s : (m_s,3,2) float64, optional
        The source's own UVs per face corner: the faces of its carried pieces keep them in
        ``Registration.uv`` (without them, they read the target's UVs where they land).
    outer_s, outer_t : int, optional
        A vertex on the boundary loop of the registered piece that becomes the circle of
        the disk map (default: the longest loop in 3D).

    Returns
    -------
    Registration

    Raises
    ------
    MeshError, LandmarkError
        Bad input (named, with where).
    SolveError
        If no fold-free landmark-matching map was found.
    """
    return run_generator(iter_register(V_s, F_s, V_t, F_t, landmarks_s, landmarks_t, uv_t=uv_t, method=method,
                                       unmatched=unmatched, workers=workers, uv_s=uv_s, outer_s=outer_s,
                                       outer_t=outer_t), callback)


def iter_register(V_s, F_s, V_t, F_t, landmarks_s, landmarks_t, *, uv_t=None,
                  method="fit", unmatched="free", workers="auto", uv_s=None, outer_s=None,
                  outer_t=None):
    """Generator form of :func:`register`.

    Yields a :class:`Progress` at the start of every stage and once per landmark map
    iteration; returns the :class:`Registration` (as ``StopIteration.value``).
    Parameters are those of :func:`register`. The stages, in order, are the functions
    below it: the checks, the pieces and openings (:mod:`solver.pieces`), where to compute
    (:mod:`solver.focus`), the two disk conformal maps, the unmatched parts, the landmark
    map between the disks (and with method 'fit' its fit to the surfaces), the dense
    correspondence, the unfold stage (every method ends with it, on the computation disk:
    :mod:`solver.unfold`), the transfers with the summary, and the whole mesh
    (:mod:`solver.carry`, :mod:`solver.whole_mesh`).

    With method 'fit' and a worker (``workers``), the fit's template chain, which reads
    no disk map, runs in a worker process while this one makes the disk maps and the
    landmark map (:func:`_start_template`); a worker still running when the run ends,
    however it ends, is ended with it.
    """
    _check_options(method, unmatched, workers)
    jobs = []
    try:
        return (yield from _stages(V_s, F_s, V_t, F_t, landmarks_s, landmarks_t, uv_t, method, unmatched,
                                   workers, uv_s, outer_s, outer_t, jobs))
    finally:
        for job in jobs:
            worker.close(job)


def _stages(V_s, F_s, V_t, F_t, landmarks_s, landmarks_t, uv_t, method, unmatched, workers, uv_s, outer_s,
            outer_t, jobs):
    # the body of iter_register; ``jobs`` collects the worker jobs it starts
    clock = _Clock()
    yield Progress("validate", _done_before("validate"), "checking meshes and landmarks")
    V_s, F_s, V_t, F_t, names, lm_s, lm_t, uv_t, uv_s = _validated_input(
        V_s, F_s, V_t, F_t, landmarks_s, landmarks_t, uv_t, uv_s)
    clock.lap("validate")
    yield Progress("topology", _done_before("topology"), "pieces, openings and outer loops")
    src = pieces.prepare(V_s, F_s, lm_s, outer_s, "source")
    tgt = pieces.prepare(V_t, F_t, lm_t, outer_t, "target")
    clock.lap("topology")
    yield Progress("focus", _done_before("focus"), "where the surfaces correspond")
    chosen = focus.choose(src, tgt, names, holes=method == "fit")
    src, tgt = _restricted(src, tgt, chosen.keep_s, chosen.keep_t)
    clock.lap("focus")

    def start_template(s, t):  # the fit's template chain started in a worker, once its disks are known
        _start_template(method, workers, s, t, names, jobs)

    cut = chosen.keep_s is not None  # then trimmed after the disk maps
    if chosen.rule != "conformal" and not cut:
        start_template(src, tgt)
    uv_sd, uv_td = yield from _disk_maps(src.V, src.F, tgt.V, tgt.F, workers, clock)
    # (a cut target is left as it is: trimmed, a face onto a head had more folds and cost
    # more, ICT random00 -> ICT head 0 -> 1 fold and 7 -> 23 s CPU)
    src, uv_sd = _without_remote(src, uv_sd, cut, "source")
    if chosen.rule != "conformal" and cut:
        start_template(src, tgt)
    if chosen.rule == "conformal":
        src, tgt, uv_sd, uv_td = yield from _conformal_focus(src, tgt, uv_sd, uv_td, names, workers, clock,
                                                             start_template)
    b_s = [src.landmarks[k] for k in names]
    b_t = [tgt.landmarks[k] for k in names]
    yield Progress("align", _done_before("align"), f"Moebius alignment of {len(names)} landmarks")
    lm_method = "teichmuller" if method == "fit" else method
    free = _unmatched_parts(src, tgt, b_s, b_t, unmatched, lm_method)
    clock.lap("align")
    disk = yield from _landmark_disk_map(uv_sd, src.F, uv_td, tgt.F, b_s, b_t, lm_method, free, names, method)
    clock.lap(lm_method)
    clock.seconds["teichmuller"] = clock.seconds[lm_method]
    fitted, locator, start = None, None, disk
    if method == "fit":
        disk, fitted, locator = yield from _fitted_disk_map(src.V, src.F, tgt.V, tgt.F, b_s, b_t, uv_td, disk,
                                                            (free.fans_s, free.fans_t), jobs[0] if jobs else None)
        clock.lap("fit")
    yield Progress("correspondence", _done_before("correspondence"),
                   f"locating {len(src.V)} source vertices in the target disk")
    locator, (face, bary, dist) = _correspondence(uv_td, tgt.F, disk, locator)
    clock.lap("correspondence")
    yield Progress("unfold", _done_before("unfold"), "laying folded triangles along the target")
    fixed = _fixed(src.F, b_s)
    relaxed = relax_folds(src.V, src.F, tgt.V, tgt.F, uv_td, disk.disk_map, face, bary, dist, fixed, locator)
    if fitted is not None:
        disk, relaxed, kept = _fit_unfold_guard(src, tgt, uv_td, start, disk, relaxed, fixed, locator)
    disk, face, bary, positions, folded = _after_unfold(disk, src.F, relaxed)
    clock.lap("unfold")
    yield Progress("transfer", _done_before("transfer"), "morph and distortion")
    mu = relaxed.mu  # beltrami_coefficient(src.V, src.F, positions), kept by the unfold stage
    summary = _summary(src.V, src.F, tgt.V, tgt.F, b_s, b_t, names, uv_td, disk, locator, folded, mu, free,
                       method, relaxed)
    clock.lap("transfer")
    yield Progress("carry", _done_before("carry"), "carrying the other pieces, writing every vertex")
    whole = whole_mesh(src, tgt, V_s, F_s, V_t, F_t, uv_s, uv_t, _DiskResult(
        disk.source_disk, uv_td, disk.disk_map, face, bary, positions, mu, folded))
    _whole_summary(summary, src, tgt, whole, chosen, V_s, F_s)
    clock.lap("carry")
    clock.seconds["total"] = time.perf_counter() - clock.start
    summary["seconds"] = clock.seconds
    summary["landmark_map_seconds"] = {k: float(v) for k, v in disk.lm.seconds.items()}
    if fitted is not None:
        summary["fit_levels"] = fitted.levels
        summary["fit_seconds"] = {k: float(v) for k, v in fitted.seconds.items()}
        summary["fit_kept"] = kept
    reg = _registration(whole, names, summary)
    yield Progress("done", 1.0,
                   f"done in {clock.seconds['total']:.2f} s: max |mu| {summary['mu_max']:.3f}, "
                   f"landmark error {summary['landmark_error']:.3g}")
    return reg


def _registration(whole, names, summary):
    """The :class:`Registration` of the whole meshes (:func:`solver.whole_mesh.whole_mesh`)."""
    return Registration(
        source_disk=whole.source_disk, target_disk=whole.target_disk, disk_map=whole.disk_map,
        target_face=whole.target_face, target_bary=whole.target_bary, positions=whole.positions,
        uv=whole.uv, mu=whole.mu, landmark_names=names, summary=summary, folded=whole.folded,
        registered=whole.registered, registered_vertices=whole.registered_vertices,
        carried_by=whole.carried_by)


class _DiskResult(NamedTuple):
    """The registration between the computation disks, as :func:`solver.whole_mesh.whole_mesh` reads it."""

    source_disk: np.ndarray
    target_disk: np.ndarray
    disk_map: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    positions: np.ndarray
    mu: np.ndarray
    folded: np.ndarray


def _restricted(src, tgt, keep_s, keep_t):
    """The disks cut down to the faces ``keep_s``, ``keep_t`` (None: whole)."""
    if keep_s is not None:
        src = pieces.restrict(src, keep_s, "source")
    if keep_t is not None:
        tgt = pieces.restrict(tgt, keep_t, "target")
    return src, tgt


def _without_remote(surface, uv, cut, which):
    """The source cut by :func:`solver.focus.choose` (``cut``) and its disk map ``uv``, with the
    faces the map shrinks to nothing (:func:`solver.focus.conformally_remote`) and those with
    three corners on the cut (:func:`solver.focus.rim_faces`) cut away too and the disk
    mapped again; ``surface, uv`` as they were when there are none."""
    for _ in range(focus.REMOTE_ROUNDS if cut else 0):
        remote = focus.conformally_remote(surface.V, surface.F, uv) | focus.rim_faces(surface.F)
        if not remote.any():
            break
        surface = pieces.restrict(surface, ~remote, which)
        uv = disk_conformal_map(surface.V, surface.F)
    return surface, uv


def _conformal_focus(src, tgt, uv_s, uv_t, names, workers, clock, cut=None):
    """Stage 'focus' for two whole heads (:func:`solver.focus.conformal_keep`): each disk cut
    to the conformal disk around its landmarks and mapped again (``cut(src, tgt)`` called
    with the cut disks first). Returns ``src, tgt, uv_s, uv_t``."""
    yield Progress("focus", _done_before("refocus"), "the conformal disks around the landmarks")
    keep_s, _ = focus.conformal_keep(src, uv_s, names)
    keep_t, _ = focus.conformal_keep(tgt, uv_t, names)
    src, tgt = _restricted(src, tgt, keep_s, keep_t)
    if cut is not None:
        cut(src, tgt)
    uv_s, uv_t = yield from _disk_maps(src.V, src.F, tgt.V, tgt.F, workers, _Clock())
    clock.lap("focus")
    return src, tgt, uv_s, uv_t


def _whole_summary(summary, src, tgt, whole, chosen, V_s, F_s):
    """The summary's whole-mesh entries; |mu| and folds counted on the user's faces."""
    reg = whole.registered
    amu = np.abs(whole.mu[reg])
    summary["mu_max"] = float(amu.max()) if len(amu) else 0.0
    summary["mu_mean"] = area_weighted_mean(amu, V_s, F_s[reg]) if len(amu) else 0.0
    summary["surface_folds"] = int(np.count_nonzero(whole.folded))
    summary["collapsed_faces"] = int(np.count_nonzero(collapsed(F_s[reg], whole.positions)))
    summary["registered_faces"] = int(np.count_nonzero(reg))
    summary["landed_in_fill"] = whole.report["landed_in_fill"]
    summary["unfold"]["freed_ears"] = whole.report["folded_ears"]
    side = dict(src.report, cut_faces=whole.report["cut_faces"],
                carried_vertices=whole.report["carried_vertices"])
    summary["source"] = side
    summary["target"] = dict(tgt.report)
    summary["focus"] = {"rule": chosen.rule, "isoperimetric_source": chosen.ratio_s,
                        "isoperimetric_target": chosen.ratio_t}
    warnings = []
    if summary["surface_folds"]:
        warnings.append(f"{summary['surface_folds']} registered faces fold over on the target "
                        "surface (the map between the disks is fold-free; see folded)")
    if summary["collapsed_faces"]:
        warnings.append(f"{summary['collapsed_faces']} registered faces collapse to (near) zero area "
                        "on the target surface (for example along its boundary)")
    if whole.report["landed_in_fill"]:
        warnings.append(f"{whole.report['landed_in_fill']} source vertices land in a fill of a "
                        "target opening: on the fill, with the UV of the closest target face")
    summary["warnings"] = warnings


class _Clock:
    """Seconds per stage: :meth:`lap` books the time since the last lap to a stage."""

    def __init__(self):
        self.start = self.last = time.perf_counter()
        self.seconds = {}

    def lap(self, stage):
        now = time.perf_counter()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - self.last
        self.last = now


def _weights(method):
    """``_WEIGHTS`` for ``method``: with 'fit', the fit takes its share from the landmark map's."""
    if method != "fit":
        return _WEIGHTS
    w = dict(_WEIGHTS)
    w["fit"] = _FIT_SHARE * w["landmark_map"]
    w["landmark_map"] -= w["fit"]
    return w


def _done_before(stage, method="teichmuller"):
    """The share of the run done when ``stage`` (a key of ``_WEIGHTS``) starts."""
    done = 0.0
    for key, weight in _weights(method).items():
        if key == stage:
            return done
        done += weight
    raise KeyError(stage)


def _check_options(method, unmatched, workers):
    check_choice("method", method, METHODS)
    check_choice("unmatched", unmatched, UNMATCHED)
    check_choice("workers", workers, WORKERS)


def _validated_input(V_s, F_s, V_t, F_t, landmarks_s, landmarks_t, uv_t, uv_s):
    """Stage 'validate': both meshes coerced, both landmark sets checked on them (range,
    duplicates; the boundary is checked on the disks) and matched by name, the UVs checked.
    Returns ``V_s, F_s, V_t, F_t, names, lm_s, lm_t, uv_t, uv_s`` (``lm_s``, ``lm_t`` the
    matched landmarks by name, in the order of ``names``)."""
    V_s, F_s = _validated(V_s, F_s, "source")
    V_t, F_t = _validated(V_t, F_t, "target")
    landmarks_s = _validated_landmarks(landmarks_s, V_s, F_s, "source")
    landmarks_t = _validated_landmarks(landmarks_t, V_t, F_t, "target")
    names = list(match_landmarks(landmarks_s, landmarks_t, "source", "target"))
    if not names:
        raise LandmarkError("source and target share no landmark name")
    uv_t = _checked_uvs(uv_t, F_t, "target")
    uv_s = _checked_uvs(uv_s, F_s, "source")
    check_landmark_pairs(names, [landmarks_s[k] for k in names], [landmarks_t[k] for k in names],
                         V_s, F_s, V_t, F_t)  # the mistakes users make
    return (V_s, F_s, V_t, F_t, names, {k: landmarks_s[k] for k in names},
            {k: landmarks_t[k] for k in names}, uv_t, uv_s)


def _checked_uvs(uv, F, which):
    if uv is None:
        return None
    uv = np.asarray(uv, dtype=np.float64)
    sym = which[0]
    if uv.shape != (len(F), 3, 2):
        raise MeshError(
            f"{which} UVs must be (m_{sym},3,2) = ({len(F)}, 3, 2), got shape {uv.shape}")
    if not np.all(np.isfinite(uv)):
        bad = int(np.argmax(~np.all(np.isfinite(uv), axis=(1, 2))))
        raise MeshError(f"{which} UVs of face {bad} are not finite: {uv[bad].tolist()}")
    return uv


def _disk_maps(V_s, F_s, V_t, F_t, workers, clock):
    """Stages 'source_disk' and 'target_disk': both disk conformal maps, yielding Progress.

    The two maps are independent: with a worker, the target's runs in a second process
    while this one maps the source, and "target_disk" times only the wait.
    """
    target_job = worker.start(_disk_map_job, V_t, F_t) if _use_worker(workers, F_s, F_t) else None
    try:
        yield Progress("source_disk", _done_before("source_disk"),
                       f"disk conformal map of the source ({len(F_s)} faces)")
        uv_s = disk_conformal_map(V_s, F_s)
        clock.lap("source_disk")
        yield Progress("target_disk", _done_before("target_disk"),
                       f"disk conformal map of the target ({len(F_t)} faces)")
        uv_td = disk_conformal_map(V_t, F_t) if target_job is None else worker.finish(target_job)
        target_job = None
    finally:
        worker.close(target_job)  # only when the source's map failed or the run was abandoned
    clock.lap("target_disk")
    return uv_s, uv_td


class _Unmatched(NamedTuple):
    """The triangle weights of ``unmatched='free'`` (None: nothing freed on that side)."""

    weights: Optional[np.ndarray]
    weights_t: Optional[np.ndarray]
    n: int
    n_t: int
    fans_s: Optional[np.ndarray] = None  # hole_fans of the source, when computed here
    fans_t: Optional[np.ndarray] = None  # of the target


def _unmatched_parts(src, tgt, b_s, b_t, unmatched, method):
    """Stage 'align': the parts of either disk with no counterpart, as an :class:`_Unmatched`.

    The fills of openings count as unmatched together with faces the distance test finds,
    as hole fans do (docs/math.md sections 9 and 12). When the target has
    most of the unmatched surface (a bare face onto one with a neck), its parts are the
    ones to free: the map is made the other way (target onto source, those parts weighted)
    and inverted. Source landmarks inside faces would not stay exact through the
    inversion, so they keep the forward map.
    """
    if unmatched != "free" or method != "teichmuller":
        return _Unmatched(None, None, 0, 0)
    V_s, F_s, V_t, F_t = src.V, src.F, tgt.V, tgt.F
    P3, Q3 = landmark_positions(b_s, V_s, F_s), landmark_positions(b_t, V_t, F_t)
    far = _with_fills(unmatched_faces(V_s, F_s, V_t, F_t, P3, Q3, fans=False), src.fill)
    far_t = _with_fills(unmatched_faces(V_t, F_t, V_s, F_s, Q3, P3, fans=False), tgt.fill)
    share_s, share_t = _area_share(V_s, F_s, far), _area_share(V_t, F_t, far_t)
    if share_t > REVERSE_SHARE * share_s and not any(is_face_point(x) for x in b_s):
        fans_t = hole_fans(V_t, F_t)
        far_t |= fans_t
        return _Unmatched(None, np.where(far_t, UNMATCHED_WEIGHT, 1.0), 0, int(np.count_nonzero(far_t)), None, fans_t)
    if far.any():
        fans_s = hole_fans(V_s, F_s)
        far |= fans_s
        return _Unmatched(np.where(far, UNMATCHED_WEIGHT, 1.0), None, int(np.count_nonzero(far)), 0, fans_s)
    return _Unmatched(None, None, 0, 0)


def _with_fills(far, fill):
    """The unmatched faces and, when there are any, the fills: alone, the fills would soak
    up the whole mismatch (ICT head onto the SFM face, on the ibug points: 1.27x the
    closest-point baseline with them freed alone, 1.12x without)."""
    return far | fill if far.any() else far


class _DiskMap(NamedTuple):
    """The landmark map between the disks, as the later stages read it."""

    source_disk: np.ndarray  # (n_s,2), Moebius-aligned unless inverted
    disk_map: np.ndarray  # (n_s,2), f at every source vertex
    disk_mu: np.ndarray  # (m_s,) complex, the Beltrami coefficient of f
    lm: object  # the LandmarkMap made (forward, or target onto source)
    M: object  # the DiskMoebius alignment
    inverted: bool
    located: Optional[tuple]  # inverted: (face, bary, distance) of every source vertex


def _landmark_disk_map(uv_s, F_s, uv_td, F_t, b_s, b_t, method, free, names, run_method=None):
    """Stage 'teichmuller' or 'harmonic': the landmark map between the disks, yielding
    Progress; made target onto source and inverted where ``free.weights_t`` says so and
    the inverse folds nothing, else forward. Returns a :class:`_DiskMap`. (``run_method``,
    the registration's method, only sets the progress fractions.)"""
    p = landmark_positions(b_s, uv_s, F_s)
    q = landmark_positions(b_t, uv_td, F_t)
    done = _done_before("landmark_map", run_method or method)
    share = _weights(run_method or method)["landmark_map"]
    yield Progress(method, done, f"{method} map between the disks")
    if free.weights_t is not None:
        M = fit_disk_moebius(q, p)
        lm = yield from _disk_map_between(_aligned(M, uv_td, F_t, b_t), F_t, b_t, p, method, free.weights_t, done,
                                          share, names)
        # Each source vertex lies in one triangle of the target mesh as mapped into the
        # source's disk; the same barycentric weights in the target's disk invert the map.
        located = PointLocator(lm.w, F_t).locate(uv_s)
        disk_map = transfer_positions(uv_td, F_t, located[0], located[1])
        if _inverse_ok(disk_map, F_s, b_s, q):
            return _DiskMap(uv_s, disk_map, beltrami_coefficient(uv_s, F_s, disk_map), lm, M, True, located)
        # the inverse, linear on the source's triangles, folds one (or misses a
        # landmark): make the map forward, with nothing freed
        yield Progress(method, done, f"{method} map between the disks (forward)")
    M = fit_disk_moebius(p, q)
    uv_s = _aligned(M, uv_s, F_s, b_s)
    lm = yield from _disk_map_between(uv_s, F_s, b_s, q, method, free.weights, done, share, names)
    return _DiskMap(uv_s, np.asarray(lm.w, dtype=np.float64), lm.mu, lm, M, False, None)


def _fitted_disk_map(V_s, F_s, V_t, F_t, b_s, b_t, uv_td, disk, fans=(None, None), template=None):
    """Stage 'fit': the landmark map ``disk`` fitted to the surfaces (:mod:`solver.fit`),
    yielding Progress; ``template`` is the :func:`_start_template` job of the fit's template
    chain, if one was started (else the fit makes the chain itself). Returns the
    :class:`_DiskMap` of the fitted map (still ``inverted`` when the start was, but
    located afresh), the :class:`solver.fit.Fit` and the fit's point locator of the
    target's disk (the correspondence's too)."""
    done = _done_before("fit", "fit")
    share = _weights("fit")["fit"]
    yield Progress("fit", done, f"fitting the map to the surfaces ({len(F_s)} faces)")
    solver = FitSolver(V_s, F_s, V_t, F_t, disk.source_disk, uv_td, b_s, b_t, disk.disk_map,
                       fans_s=fans[0], fans_t=fans[1],
                       template=None if template is None else worker.results(template))
    gen = solver.iterate()
    while True:
        try:
            st = next(gen)
        except StopIteration as stop:
            fitted = stop.value
            break
        yield Progress("fit", done + share * min(st.iteration / max(st.n_iterations, 1), 0.99), st.message,
                       st.iteration)
    return disk._replace(disk_map=fitted.w, disk_mu=fitted.mu, located=None), fitted, solver.locator


def _correspondence(uv_td, F_t, disk, locator=None):
    """Stage 'correspondence': the target's point locator (``locator``, the fit's, when
    given: built once), and the target face, barycentric coordinates and snap distance of
    every source vertex. (An inverted map was made from the correspondence: the target
    faces and weights that placed each vertex.)"""
    locator = PointLocator(uv_td, F_t) if locator is None else locator
    return locator, (disk.located if disk.located is not None else locator.locate(disk.disk_map))


def _summary(V_s, F_s, V_t, F_t, b_s, b_t, names, uv_td, disk, locator, folded, mu, free, method, relaxed):
    """Stage 'transfer': the summary of :class:`Registration` (but for the seconds)."""
    # The registration at each landmark: f at the source landmark, then phi_T^{-1}.
    f_p = landmark_positions(b_s, disk.disk_map, F_s)
    lf, lb, _ = locator.locate(f_p)
    lm_img = transfer_positions(V_t, F_t, lf, lb)
    lm_t = landmark_positions(b_t, V_t, F_t)
    err = np.linalg.norm(lm_img - lm_t, axis=1)
    diag = float(np.linalg.norm(V_t.max(axis=0) - V_t.min(axis=0)))
    q = landmark_positions(b_t, uv_td, F_t)
    return {
        "method": method,
        "landmark_error": float(err.max()),
        "landmark_error_relative": float(err.max() / diag) if diag > 0 else float(err.max()),
        "landmark_error_disk": float(np.linalg.norm(f_p - q, axis=1).max()),
        "landmark_errors": {nm: float(e) for nm, e in zip(names, err)},
        "flipped_faces": int(np.count_nonzero(signed_areas(disk.disk_map, F_s) <= 0)),
        "surface_folds": int(np.count_nonzero(folded)),
        "unfold": {"folds_before": relaxed.folds_before, "vertices_moved": int(np.count_nonzero(relaxed.moved))},
        "mu_max": float(np.abs(mu).max()),
        "mu_mean": area_weighted_mean(np.abs(mu), V_s, F_s),
        "disk_mu_max": float(np.abs(disk.disk_mu).max()),
        "disk_mu_mean": area_weighted_mean(np.abs(disk.disk_mu), V_s, F_s),
        "iterations": int(disk.lm.iterations),
        "converged": bool(disk.lm.converged),
        "unmatched_faces": free.n,
        "unmatched_target_faces": free.n_t if disk.inverted else 0,
        "inverted": disk.inverted,
        "outside_points": int(np.count_nonzero(relaxed.dist > 0)),
        "moebius": {"a": [float(np.real(disk.M.a)), float(np.imag(disk.M.a))], "theta": float(disk.M.theta)},
    }


def _disk_map_between(uv, F, b, targets, method, weights, done, w0, names):
    """Run the landmark map of ``uv`` (``b`` to ``targets``), yielding Progress over the
    share ``w0`` of the run; returns it. (``names`` name the landmarks when it gives up, or
    before it starts when a triangle of them turns over too far to be placed.)"""
    check_turns(names, landmark_positions(b, uv, F) @ np.array([1, 1j]), np.asarray(targets) @ np.array([1, 1j]))
    gen = iter_multilevel_landmark_map(uv, F, b, targets, method=method, weights=weights, run=iter_landmark_map)
    frac_max = 0.0
    while True:
        try:
            st = next(gen)
        except StopIteration as stop:
            return stop.value
        except SolveError as e:  # say which landmarks could not be placed, and what to do
            p = landmark_positions(b, uv, F) @ np.array([1, 1j])
            raise SolveError(f"{e}: {explain_fold(names, p, np.asarray(targets) @ np.array([1, 1j]))}") from None
        n_st = max(st.n_stages, 1)
        stage_no = min(max(st.stage, 1), n_st)  # 1-based
        it = st.iteration
        inner = 1.0 - 1.0 / (1.0 + it / 10.0)
        frac = min((stage_no - 1 + inner) / n_st, 0.99)
        frac_max = max(frac, frac_max)
        msg = st.message or f"{method}: stage {stage_no}/{n_st}, iteration {it}"
        yield Progress(method, done + w0 * frac_max, msg, it, float(st.mu_max))


def _aligned(M, uv, F, b):
    """``uv`` moved by the disk automorphism ``M``, boundary put back on the circle exactly,
    and the slivers the move turns over laid out afresh with the landmarks ``b`` held
    (:func:`solver.disk_repair.moved_disk`)."""
    return moved_disk(M, uv, F, landmark_corners(b, F))


def _inverse_ok(disk_map, F_s, b_s, q):
    """Whether the inverted map folds no source triangle and keeps the landmarks exact."""
    exact = np.linalg.norm(landmark_positions(b_s, disk_map, F_s) - q, axis=1).max() <= LANDMARK_DISK
    return bool(exact and np.all(signed_areas(disk_map, F_s) > 0))


def _area_share(V, F, faces):
    """Share of the surface area of ``V, F`` in the faces of the mask ``faces``."""
    if not faces.any():
        return 0.0
    area = np.linalg.norm(face_normals(V, F), axis=1)
    return float(area[faces].sum() / area.sum())


def _use_worker(workers, F_s, F_t):
    if workers == "auto":
        return worker.can_fork() and min(len(F_s), len(F_t)) >= PARALLEL_MIN_FACES
    return workers == 2


def _start_template(method, workers, src, tgt, names, jobs):
    """With method 'fit' and a worker (as :func:`_use_worker` decides for the disk maps),
    the fit's template chain (:func:`solver.fit.template_steps`) for the disks ``src``,
    ``tgt`` started in a worker process and added to ``jobs``; else nothing (the fit then
    makes it in this process, with the same result)."""
    if method != "fit" or not _use_worker(workers, src.F, tgt.F):
        return
    job = worker.start_iter(template_steps, src.V, src.F, tgt.V, tgt.F, [src.landmarks[k] for k in names],
                            [tgt.landmarks[k] for k in names])
    if job is not None:
        jobs.append(job)


def _disk_map_job(V, F):
    # what the worker runs: the module's disk_conformal_map, looked up when it runs
    return disk_conformal_map(V, F)


def area_weighted_mean(x, V, F):
    """The mean of a per-face quantity ``x`` (m,) over the surface ``V, F``: weighted by
    the faces' areas (the summary's ``mu_mean``; a mesh's small faces do not count more)."""
    area = np.linalg.norm(face_normals(V, F), axis=1)
    total = float(area.sum())
    return float(np.dot(area, x) / total) if total > 0 else float(np.mean(x))


def _fit_unfold_guard(src, tgt, uv_td, start, disk, relaxed, fixed, locator):
    """The fit's rule kept after the unfold stage (:func:`solver.fit_guard.unfolded_no_worse`):
    ``(disk, relaxed, kept)`` of the fitted map, or where its unfolded registration folds
    more than the Teichmueller ``start``'s, of a map part of the way from the start
    (``kept`` the share) or of the start itself."""
    def relax(d):
        face, bary, dist = _correspondence(uv_td, tgt.F, d, locator)[1]
        return d, relax_folds(src.V, src.F, tgt.V, tgt.F, uv_td, d.disk_map, face, bary, dist, fixed, locator)

    def folds(r):
        return int(np.count_nonzero(_folded(src.F, r[1])))

    bnd = boundary_loop(src.F)
    path = (disk._replace(disk_map=x, disk_mu=beltrami_coefficient(disk.source_disk, src.F, x), located=None)
            for x in fit_guard.path_maps(start.disk_map, disk.disk_map, disk.source_disk, src.F, bnd, MAX_MU))
    (disk, relaxed), kept, counts = fit_guard.unfolded_no_worse((disk, relaxed), start, relax, folds, path)
    kept = kept if isinstance(kept, str) else fit_guard.FALLBACK_SHARES[kept]
    return disk, relaxed, {"map": kept, "surface_folds": {str(k): v for k, v in counts.items()}}


def _fixed(F_s, b_s):
    """(n_s,) bool: the source vertices the unfold stage must not move: the landmark
    vertices and the corners of every face holding a landmark (boundary vertices slide
    along the circle)."""
    fixed = np.zeros(int(F_s.max()) + 1, dtype=bool)
    fixed[landmark_corners(b_s, F_s)] = True
    return fixed


def _after_unfold(disk, F_s, relaxed):
    """The disk map and correspondence after :func:`solver.unfold.relax_folds`: ``disk``
    (its map and Beltrami coefficient updated where vertices moved), face, bary, positions
    and the fold mask."""
    if relaxed.moved.any():
        disk = disk._replace(disk_map=relaxed.disk_map,
                             disk_mu=beltrami_coefficient(disk.source_disk, F_s, relaxed.disk_map))
    return disk, relaxed.face, relaxed.bary, relaxed.positions, _folded(F_s, relaxed)


def _folded(F_s, relaxed):
    """(m_s,) bool: the faces :func:`solver.unfold.relax_folds`' result ``relaxed`` leaves
    folded over on the target surface, collapsed ones (:func:`collapsed`) not counted."""
    return relaxed.folded & ~collapsed(F_s, relaxed.positions)


def collapsed(F_s, positions):
    """Morphed triangles of (near) zero area: (m_s,) bool, area below
    :data:`~solver.tolerances.COLLAPSED_REL` of the mean morphed area. Their normal is
    rounding noise, so they are neither folded nor not: ``summary['collapsed_faces']``
    counts them (for example triangles laid along the target's boundary)."""
    area = np.linalg.norm(face_normals(positions, F_s), axis=1)
    return area < COLLAPSED_REL * area.mean()


def _validated(V, F, which):
    """The mesh coerced; the registered piece is checked as a disk later (solver.pieces)."""
    try:
        return coerce_mesh(V, F)
    except MeshError as e:
        raise MeshError(f"{which} mesh: {e}") from None


def _validated_landmarks(landmarks, V, F, which):
    if not isinstance(landmarks, dict):
        raise LandmarkError(
            f"{which} landmarks must be a dict name -> vertex id or FacePoint, got "
            f"{type(landmarks).__name__}")
    return validate_landmarks(landmarks, V, F, source=f"{which} landmarks", boundary=())
