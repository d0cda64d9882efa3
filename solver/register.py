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
from .errors import LandmarkError, MeshError, SolveError
from .fit import FitSolver
from .landmark_checks import check_landmark_pairs, explain_fold
from .landmark_map import METHODS as LANDMARK_METHODS, iter_landmark_map
from .landmarks import is_face_point, landmark_positions, match_landmarks, validate_landmarks
from .locate_points import PointLocator
from .moebius import fit_disk_moebius
from .run_generator import run_generator
from .transfer import transfer_corner_uvs, transfer_positions
from .tolerances import LANDMARK_DISK
from .unfold import relax_folds
from .unmatched import hole_fans, unmatched_faces
from .validate import validate_mesh
from . import worker

#: The methods of :func:`register`: 'fit' (the default) is the Teichmueller map fitted to
#: the surfaces between the landmarks (:mod:`solver.fit`).
METHODS = ("fit",) + tuple(LANDMARK_METHODS)

#: With ``workers='auto'``, the disk maps run in two processes when both meshes have at
#: least this many faces. Below, the fork costs about what the second core saves
#: (measured, demo faces: 7K faces 0.28 s against 0.26 s serial, 12K 0.55 s against 0.64 s).
PARALLEL_MIN_FACES = 10_000

#: ``unmatched='free'``: the unmatched faces (:func:`solver.unmatched.unmatched_faces`)
#: may take this many times the distortion of the rest (the convex step's weight; see
#: :func:`solver.convex_step.teichmuller_step`).
UNMATCHED_WEIGHT = 8.0
UNMATCHED = ("free", "keep")
#: ``unmatched='free'`` maps target onto source and inverts when the target's unmatched
#: share of its area is more than this many times the source's. (Where both have some,
#: as ICT's face onto its smiling random identity, 27.8% and 28.6%, the forward map lines
#: up better: 0.67 cm from the true partners against 0.78.)
REVERSE_SHARE = 2.0

# Share of the whole run each stage is expected to take, for Progress.fraction (the fit's
# share is taken from the landmark map's when the method is 'fit').
_WEIGHTS = {
    "validate": 0.02,
    "source_disk": 0.10,
    "target_disk": 0.10,
    "align": 0.01,
    "landmark_map": 0.67,
    "fit": 0.0,
    "correspondence": 0.05,
    "unfold": 0.01,
    "transfer": 0.04,
}
_FIT_SHARE = 0.55


class Progress(NamedTuple):
    """State reported by :func:`iter_register`.

    Attributes
    ----------
    stage : str
        'validate', 'source_disk', 'target_disk', 'align', the landmark map's method
        ('teichmuller' or 'harmonic'), 'fit' (method 'fit'), 'correspondence', 'unfold',
        'transfer' or 'done'.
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
    """Result of :func:`register`.

    Attributes
    ----------
    source_disk : (n_s,2) float64
        Source disk map, already Moebius-aligned to the target (the domain of `f`); not
        aligned when the map was made target onto source and inverted (``summary['inverted']``).
    target_disk : (n_t,2) float64
        Target disk map.
    disk_map : (n_s,2) float64
        `f` at every source vertex: where it lands in the target disk.
    target_face : (n_s,) int64
        Target face each source vertex lands in.
    target_bary : (n_s,3) float64
        Its barycentric coordinates there (>= 0, rows sum to 1).
    positions : (n_s,3) float64
        The morph: each source vertex's position on the target surface, in target
        coordinates.
    uv : (m_s,3,2) float64 or None
        Per source face corner, the target's UV where that corner's vertex lands (None when
        the target has no UVs).
    mu : (m_s,) complex128
        Beltrami coefficient of the registration (source surface -> target surface, the PL
        map taking source vertices to ``positions``) per source face, as
        :func:`~solver.beltrami_coefficient.beltrami_coefficient` gives it: each image triangle
        is laid flat positively oriented, so `|mu| < 1` unless degenerate (folds on the surface
        are in ``folded``). `|mu|` is frame free;
        `arg mu` is measured in each source face's own frame: the face laid flat with its
        corner 0 at the origin and the edge from corner 0 to corner 1 along the positive real
        axis (the target triangle's frame does not affect `mu`).
    landmark_names : list of str
        Names of the matched landmarks, in the order used everywhere.
    folded : (m_s,) bool
        Source faces whose morphed triangle faces away from the target surface where it lands
        (folded over on the target; `mu` cannot show these); their count is
        ``summary['surface_folds']``.
    summary : dict
        ``landmark_error`` (max distance between the registration's image of a source
        landmark and the target landmark, target units), ``landmark_error_relative`` (the same
        over the target's bounding box diagonal), ``landmark_error_disk`` (in the target
        disk), ``flipped_faces`` (source faces whose disk map has non-positive signed area),
        ``surface_folds`` (morphed faces facing away from the target surface
        where they land; `mu` cannot show these, see above), ``unfold`` (``folds_before``: the
        surface folds before the last stage, :func:`solver.unfold.relax_folds`, laid them
        along the target; ``vertices_moved``), ``mu_max``, ``mu_mean`` (of ``|mu|``, weighted
        by the source faces' areas), ``disk_mu_max``, ``disk_mu_mean`` (of `f`, the same
        way), ``iterations``, ``converged``
        (the landmark map met its stopping test; see :class:`solver.landmark_map.LandmarkMap`),
        ``unmatched_faces`` (freed with ``unmatched='free'``), ``unmatched_target_faces`` and
        ``inverted`` (the map made target onto source and inverted), ``method``,
        ``outside_points`` (source vertices snapped onto the target disk's boundary polygon;
        when inverted, onto that of the target mesh laid in the source's disk), ``seconds`` (per
        stage, plus ``total`` and ``teichmuller``: the landmark map stage, whichever method),
        and with method 'fit' ``fit_levels`` (per level of the fit: ``level``, ``points``,
        ``smoothing`` (its stiffness: averaging rounds), ``residual`` (mean distance from the
        registration to the fitted template over the vertices it follows, target units),
        ``template_distance``, ``trusted``, ``mu_mean``, ``mu_max``, ``accepted``; see
        :class:`solver.fit.Fit`).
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


def register(V_s, F_s, V_t, F_t, landmarks_s, landmarks_t, *, uv_t=None, method="fit",
             unmatched="free", workers="auto", callback=None):
    """Register a source surface onto a target surface with matching landmarks.

    Parameters
    ----------
    V_s : (n_s,3) float64
        Source vertices.
    F_s : (m_s,3) int64
        Source faces (disk topology).
    V_t : (n_t,3) float64
        Target vertices.
    F_t : (m_t,3) int64
        Target faces (disk topology).
    landmarks_s, landmarks_t : dict of str -> int or FacePoint
        Landmarks by name (a vertex id, or a point inside a face); matched by name.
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
        target in a forked worker process while this one maps the source. 'auto' means 2
        where that is safe and pays: Linux (fork), at least two cores, meshes of at least
        ``PARALLEL_MIN_FACES`` faces each, no other thread running, and not inside Blender
        (whose Python must not fork). A worker that cannot start or dies is replaced by
        the serial map.
    callback : callable, optional
        Called with each :class:`Progress`.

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
                                       unmatched=unmatched, workers=workers), callback)


def iter_register(V_s, F_s, V_t, F_t, landmarks_s, landmarks_t, *, uv_t=None,
                  method="fit", unmatched="free", workers="auto"):
    """Generator form of :func:`register`.

    Yields a :class:`Progress` at the start of every stage and once per landmark map
    iteration; returns the :class:`Registration` (as ``StopIteration.value``).
    Parameters are those of :func:`register`. The stages, in order, are the functions
    below it: the checks, the two disk conformal maps, the unmatched parts, the landmark
    map between the disks (and with method 'fit' its fit to the surfaces), the dense
    correspondence, the unfold stage (every method ends with it: :mod:`solver.unfold`), and
    the transfers with the summary.
    """
    _check_options(method, unmatched, workers)
    clock = _Clock()
    yield Progress("validate", _done_before("validate"), "checking meshes and landmarks")
    V_s, F_s, V_t, F_t, names, b_s, b_t, uv_t = _validated_input(V_s, F_s, V_t, F_t, landmarks_s, landmarks_t, uv_t)
    clock.lap("validate")
    uv_s, uv_td = yield from _disk_maps(V_s, F_s, V_t, F_t, workers, clock)
    yield Progress("align", _done_before("align"), f"Moebius alignment of {len(names)} landmarks")
    lm_method = "teichmuller" if method == "fit" else method
    free = _unmatched_parts(V_s, F_s, V_t, F_t, b_s, b_t, unmatched, lm_method)
    clock.lap("align")
    disk = yield from _landmark_disk_map(uv_s, F_s, uv_td, F_t, b_s, b_t, lm_method, free, names, method)
    clock.lap(lm_method)
    clock.seconds["teichmuller"] = clock.seconds[lm_method]
    fitted = None
    if method == "fit":
        disk, fitted = yield from _fitted_disk_map(V_s, F_s, V_t, F_t, b_s, b_t, uv_td, disk)
        clock.lap("fit")
    yield Progress("correspondence", _done_before("correspondence"),
                   f"locating {len(V_s)} source vertices in the target disk")
    locator, (face, bary, dist) = _correspondence(uv_td, F_t, disk)
    clock.lap("correspondence")
    yield Progress("unfold", _done_before("unfold"), "laying folded triangles along the target")
    relaxed = relax_folds(V_s, F_s, V_t, F_t, uv_td, disk.disk_map, face, bary, _fixed(F_s, b_s), locator)
    disk, face, bary, positions, folded = _after_unfold(disk, F_s, relaxed)
    clock.lap("unfold")
    yield Progress("transfer", _done_before("transfer"), "morph, UVs and distortion")
    uv = None if uv_t is None else transfer_corner_uvs(uv_t, F_s, face, bary)
    mu = beltrami_coefficient(V_s, F_s, positions)
    summary = _summary(V_s, F_s, V_t, F_t, b_s, b_t, names, uv_td, disk, locator, folded, mu, free, dist,
                       method, relaxed)
    clock.lap("transfer")
    clock.seconds["total"] = time.perf_counter() - clock.start
    summary["seconds"] = clock.seconds
    summary["landmark_map_seconds"] = {k: float(v) for k, v in disk.lm.seconds.items()}
    if fitted is not None:
        summary["fit_levels"] = fitted.levels
        summary["fit_seconds"] = {k: float(v) for k, v in fitted.seconds.items()}
    reg = Registration(
        source_disk=disk.source_disk,
        target_disk=np.asarray(uv_td, dtype=np.float64),
        disk_map=disk.disk_map,
        target_face=face,
        target_bary=bary,
        positions=positions,
        uv=uv,
        mu=np.asarray(mu, dtype=np.complex128),
        landmark_names=names,
        summary=summary,
        folded=folded,
    )
    yield Progress("done", 1.0,
                   f"done in {clock.seconds['total']:.2f} s: max |mu| {summary['mu_max']:.3f}, "
                   f"landmark error {summary['landmark_error']:.3g}")
    return reg


class _Clock:
    """Seconds per stage: :meth:`lap` books the time since the last lap to a stage."""

    def __init__(self):
        self.start = self.last = time.perf_counter()
        self.seconds = {}

    def lap(self, stage):
        now = time.perf_counter()
        self.seconds[stage] = now - self.last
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
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if unmatched not in UNMATCHED:
        raise ValueError(f"unmatched must be one of {', '.join(UNMATCHED)}, got {unmatched!r}")
    if workers not in ("auto", 1, 2):
        raise ValueError(f"workers must be 'auto', 1 or 2, got {workers!r}")


def _validated_input(V_s, F_s, V_t, F_t, landmarks_s, landmarks_t, uv_t):
    """Stage 'validate': both meshes and landmark sets checked, the landmarks matched by
    name, the target UVs checked. Returns ``V_s, F_s, V_t, F_t, names, b_s, b_t, uv_t``
    (``b_s``, ``b_t`` the matched landmarks in the order of ``names``)."""
    V_s, F_s = _validated(V_s, F_s, "source")
    V_t, F_t = _validated(V_t, F_t, "target")
    landmarks_s = _validated_landmarks(landmarks_s, V_s, F_s, "source")
    landmarks_t = _validated_landmarks(landmarks_t, V_t, F_t, "target")
    names = list(match_landmarks(landmarks_s, landmarks_t, "source", "target"))
    if not names:
        raise LandmarkError("source and target share no landmark name")
    if uv_t is not None:
        uv_t = np.asarray(uv_t, dtype=np.float64)
        if uv_t.shape != (len(F_t), 3, 2):
            raise MeshError(
                f"target UVs must be (m_t,3,2) = ({len(F_t)}, 3, 2), got shape {uv_t.shape}")
        if not np.all(np.isfinite(uv_t)):
            bad = int(np.argmax(~np.all(np.isfinite(uv_t), axis=(1, 2))))
            raise MeshError(f"target UVs of face {bad} are not finite: {uv_t[bad].tolist()}")
    b_s = [landmarks_s[nm] for nm in names]
    b_t = [landmarks_t[nm] for nm in names]
    check_landmark_pairs(names, b_s, b_t, V_s, F_s, V_t, F_t)  # the mistakes users make
    return V_s, F_s, V_t, F_t, names, b_s, b_t, uv_t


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


def _unmatched_parts(V_s, F_s, V_t, F_t, b_s, b_t, unmatched, method):
    """Stage 'align': the parts of either surface with no counterpart, as an :class:`_Unmatched`.

    When the target has most of the unmatched surface (a bare face onto one with a neck),
    its parts are the ones to free: the map is made the other way (target onto source,
    those parts weighted) and inverted. Source landmarks inside faces would not stay exact
    through the inversion, so they keep the forward map.
    """
    if unmatched != "free" or method != "teichmuller":
        return _Unmatched(None, None, 0, 0)
    P3, Q3 = landmark_positions(b_s, V_s, F_s), landmark_positions(b_t, V_t, F_t)
    far = unmatched_faces(V_s, F_s, V_t, F_t, P3, Q3, fans=False)
    far_t = unmatched_faces(V_t, F_t, V_s, F_s, Q3, P3, fans=False)
    share_s, share_t = _area_share(V_s, F_s, far), _area_share(V_t, F_t, far_t)
    if share_t > REVERSE_SHARE * share_s and not any(is_face_point(x) for x in b_s):
        far_t |= hole_fans(V_t, F_t)
        return _Unmatched(None, np.where(far_t, UNMATCHED_WEIGHT, 1.0), 0, int(np.count_nonzero(far_t)))
    if far.any():
        far |= hole_fans(V_s, F_s)
        return _Unmatched(np.where(far, UNMATCHED_WEIGHT, 1.0), None, int(np.count_nonzero(far)), 0)
    return _Unmatched(None, None, 0, 0)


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
        lm = yield from _disk_map_between(_aligned(M, uv_td, F_t), F_t, b_t, p, method, free.weights_t, done,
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
    uv_s = _aligned(M, uv_s, F_s)
    lm = yield from _disk_map_between(uv_s, F_s, b_s, q, method, free.weights, done, share, names)
    return _DiskMap(uv_s, np.asarray(lm.w, dtype=np.float64), lm.mu, lm, M, False, None)


def _fitted_disk_map(V_s, F_s, V_t, F_t, b_s, b_t, uv_td, disk):
    """Stage 'fit': the landmark map ``disk`` fitted to the surfaces (:mod:`solver.fit`),
    yielding Progress. Returns the :class:`_DiskMap` of the fitted map (still ``inverted``
    when the start was, but located afresh) and the :class:`solver.fit.Fit`."""
    done = _done_before("fit", "fit")
    share = _weights("fit")["fit"]
    yield Progress("fit", done, f"fitting the map to the surfaces ({len(F_s)} faces)")
    solver = FitSolver(V_s, F_s, V_t, F_t, disk.source_disk, uv_td, b_s, b_t, disk.disk_map)
    gen = solver.iterate()
    while True:
        try:
            st = next(gen)
        except StopIteration as stop:
            fitted = stop.value
            break
        yield Progress("fit", done + share * min(st.iteration / max(st.n_iterations, 1), 0.99), st.message,
                       st.iteration)
    return disk._replace(disk_map=fitted.w, disk_mu=fitted.mu, located=None), fitted


def _correspondence(uv_td, F_t, disk):
    """Stage 'correspondence': the target's point locator, and the target face,
    barycentric coordinates and snap distance of every source vertex. (An inverted map was
    made from the correspondence: the target faces and weights that placed each vertex.)"""
    locator = PointLocator(uv_td, F_t)
    return locator, (disk.located if disk.located is not None else locator.locate(disk.disk_map))


def _summary(V_s, F_s, V_t, F_t, b_s, b_t, names, uv_td, disk, locator, folded, mu, free, dist, method,
             relaxed):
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
        "outside_points": int(np.count_nonzero((dist > 0) & ~relaxed.moved)),
        "moebius": {"a": [float(np.real(disk.M.a)), float(np.imag(disk.M.a))], "theta": float(disk.M.theta)},
    }


def _disk_map_between(uv, F, b, targets, method, weights, done, w0, names):
    """Run the landmark map of ``uv`` (``b`` to ``targets``), yielding Progress over the
    share ``w0`` of the run; returns it. (``names`` name the landmarks when it gives up.)"""
    gen = iter_landmark_map(uv, F, b, targets, method=method, weights=weights)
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


def _aligned(M, uv, F):
    """``uv`` moved by the disk automorphism ``M``, boundary put back on the circle exactly."""
    out = np.asarray(M(uv), dtype=np.float64)
    bnd = boundary_loop(F)
    out[bnd] /= np.linalg.norm(out[bnd], axis=1, keepdims=True)
    return out


def _inverse_ok(disk_map, F_s, b_s, q):
    """Whether the inverted map folds no source triangle and keeps the landmarks exact."""
    exact = np.linalg.norm(landmark_positions(b_s, disk_map, F_s) - q, axis=1).max() <= LANDMARK_DISK
    return bool(exact and np.all(signed_areas(disk_map, F_s) > 0))


def _area_share(V, F, faces):
    """Share of the surface area of ``V, F`` in the faces of the mask ``faces``."""
    if not faces.any():
        return 0.0
    T = V[F]
    area = np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    return float(area[faces].sum() / area.sum())


def _use_worker(workers, F_s, F_t):
    if workers == "auto":
        return worker.can_fork() and min(len(F_s), len(F_t)) >= PARALLEL_MIN_FACES
    return workers == 2


def _disk_map_job(V, F):
    # what the worker runs: the module's disk_conformal_map, looked up when it runs
    return disk_conformal_map(V, F)


def area_weighted_mean(x, V, F):
    """The mean of a per-face quantity ``x`` (m,) over the surface ``V, F``: weighted by
    the faces' areas (the summary's ``mu_mean``; a mesh's small faces do not count more)."""
    T = V[F]
    area = np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    total = float(area.sum())
    return float(np.dot(area, x) / total) if total > 0 else float(np.mean(x))


def _fixed(F_s, b_s):
    """(n_s,) bool: the source vertices the unfold stage must not move: the boundary, the
    landmark vertices and the corners of every face holding a landmark."""
    fixed = np.zeros(int(F_s.max()) + 1, dtype=bool)
    fixed[boundary_loop(F_s)] = True
    for lm in b_s:
        if is_face_point(lm):
            fixed[F_s[int(lm.face if hasattr(lm, "face") else lm[0])]] = True
        else:
            fixed[int(lm)] = True
    return fixed


def _after_unfold(disk, F_s, relaxed):
    """The disk map and correspondence after :func:`solver.unfold.relax_folds`: ``disk``
    (its map and Beltrami coefficient updated where vertices moved), face, bary, positions
    and the fold mask."""
    if relaxed.moved.any():
        disk = disk._replace(disk_map=relaxed.disk_map,
                             disk_mu=beltrami_coefficient(disk.source_disk, F_s, relaxed.disk_map))
    return disk, relaxed.face, relaxed.bary, relaxed.positions, relaxed.folded


def _validated(V, F, which):
    try:
        return validate_mesh(V, F)
    except MeshError as e:
        raise MeshError(f"{which} mesh: {e}") from None


def _validated_landmarks(landmarks, V, F, which):
    if not isinstance(landmarks, dict):
        raise LandmarkError(
            f"{which} landmarks must be a dict name -> vertex id or FacePoint, got "
            f"{type(landmarks).__name__}")
    return validate_landmarks(landmarks, V, F, source=f"{which} landmarks")
