"""Landmark-matching extremal (Teichmueller) and harmonic maps of the unit disk onto itself.

Algorithm 1 of "Modeling the Space of Point Landmark Constrained Diffeomorphisms" with
the choices of docs/math.md: the boundary circle maps onto the circle and slides freely
(section 4), the constraints come from the `2n - 3` admissible quadratic differentials of
the punctured disk integrated exactly (section 5), the convex step is exact (section 6,
section 7), and the targets move in stages from the best-fitting Moebius map so that every
stage stays fold-free (section 8).
"""

import time
from dataclasses import dataclass, field

import numpy as np

from .beltrami_coefficient import (affine_coefficients, beltrami_coefficient, fold_free, signed_areas,
                                   triangle_coordinates)
from .blas_threads import single_blas_thread
from .boundary_loop import boundary_loop
from .convex_step import DualRows, check_weights, harmonic_step, teichmuller_dual, teichmuller_step
from .errors import LandmarkError, OptionError, SolveError
from .landmarks import FacePoint, validate_landmark_list
from .linear_beltrami_solver import LinearBeltramiSolver
from .moebius import fit_disk_moebius
from .options import LANDMARK_METHODS as METHODS, check_choice  # the extremal map, and the least harmonic energy
from .quadratic_differentials import quadratic_differential_rows
from .run_generator import run_generator
from .tolerances import BARY_CORNER, DISTINCT
from .unmatched import HUB_VALENCE
from .validate import coerce_mesh


#: Relative residual of the conjugate-gradient Beltrami solves between refactorisations.
#: Each round's map only has to be far more accurate than the 5e-4 the iteration stops at:
#: 1e-6 halves the CG steps of 1e-8 and changes the ICT pair's max |mu| by 3e-5
#: (298K faces: the landmark map 13.6 s against 17.1 s).
CG_RTOL = 1e-6

#: Smoothing of the extremal dual (relative to its mean |psi|, docs/math.md section 6) in
#: the stages before the last, and in the last: the recovered coefficient is exactly
#: feasible at any smoothing, and above the optimum by about the smoothing squared.
STAGE_SMOOTHING = 1e-2
FINAL_SMOOTHING = 1e-3

#: Rounds of every stage before the last.
STAGE_ROUNDS = 2

#: Largest strain of the landmarks' configuration per stage (relative motion of neighbours
#: over their distance).
STAGE_STRAIN = 0.5

#: The last stage also stops once the extremal step's optimum `k` has settled (as in the
#: stopping test) and ``PATIENCE`` rounds since the best one have not beaten it: the best
#: round is what it returns, and the median |mu| that the stopping test also waits for
#: creeps on at a rate of about 0.6 per round (the 50 ibug points ICT and SFM share: the
#: best of the last stage's 19 rounds was its seventh).
PATIENCE = 3

#: Tangent-line rounds per Beltrami solve at most: more only while the map folds.
SLIDE_ROUNDS = 3

#: Dampings of a step that folds (docs/math.md section 8): halved from the full step down
#: to the last of these; a round starts from the last round's damping, and after
#: ``RAISE_AFTER`` rounds at it tries twice as much.
DAMPINGS = (1.0, 0.5, 0.25, 0.125)
RAISE_AFTER = 3

#: With per-triangle weights, no triangle is allowed more than this |mu|: where the weighted
#: step asks for more, the triangle's allowance is lowered to what brings it here (a
#: triangle at |mu| = 0.95 is 39 times longer than wide, and every stage's warp and damped
#: step folded such ones: the 50 ibug points ICT and SFM share).
ALLOWANCE_CAP = 0.8

#: The same for the triangles of a hole fan (a hub of valence above ``HUB_VALENCE``): their
#: angles at the hub are a few degrees, so their rim edges dominate the Beltrami system
#: there, and at 0.8 the extremal step folded the matched triangles along the rim (ICT's
#: mouth fan, 1 to 3.5 degrees at the hub, under the 50 ibug points ICT and SFM share: no
#: full step passed, the largest fold-free damping was 0.6 to 0.7, and the last stage took
#: 29 rounds at 0.5; at 0.7 full steps from its eighth round, 19 in all; lower caps take
#: full steps sooner but move the distortion onto the matched faces: 0.6 raised the 7
#: landmarks' ICT-onto-SFM max |mu| by 1.9%, 0.7 left it bit-identical).
FAN_CAP = 0.7

#: With per-triangle weights, a step's |mu| is capped here (a triangle of large weight
#: could otherwise be asked for |mu| >= 1, a fold).
_WEIGHTED_CAP = 0.95


@dataclass
class LandmarkMapState:
    """What the iteration reports after each step."""

    stage: int
    n_stages: int
    iteration: int
    mu_max: float
    mu_median: float
    landmark_error: float
    message: str = ""
    energy: float = float("nan")


@dataclass
class LandmarkMap:
    """Result of :func:`landmark_map`.

    Attributes
    ----------
    w : (n,2) float64
        Image of every input vertex in the unit disk.
    mu : (m,) complex128
        Beltrami coefficient of the map on every input face.
    k : float
        Optimal value of the last convex step (`max |mu|` of the extremal coefficient,
        for the Teichmueller method; `max |mu_t| / weights_t` with weights), the discrete
        extremal dilatation's estimate.
    iterations : int
        Convex-step/Beltrami-solve rounds in all stages.
    history : list of dict
        One entry per round: stage, iteration, mu_max, mu_median, k, energy,
        landmark_error, damping (1.0 for a full step; less when the full step folded the
        map and was damped towards the current coefficient).
    seconds : dict
        'align', 'rows', 'convex', 'beltrami', 'total'.
    converged : bool
        Whether the last stage met the stopping test (`tol`). False when it ran out of
        rounds or every damped step would have folded the map: the map returned is then
        the best round's, still fold-free and landmark-exact, but not at the optimum.
    """

    w: np.ndarray
    mu: np.ndarray
    k: float
    iterations: int
    history: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    converged: bool = True


class LandmarkConstraints:
    """Landmarks as constraints of the Beltrami solve.

    A vertex landmark is a Dirichlet vertex. A point inside a face is held exactly by
    tying one corner of its face to the other two (`w_e = (q - b_1 w_1 - b_2 w_2) / b_e`),
    so the PL map of the given mesh sends the point itself to its target. A point within
    ``BARY_CORNER`` of a corner is held as that corner. The landmark map and the fit
    (:mod:`solver.fit`) hold their landmarks this way.

    Parameters
    ----------
    uv : (n,2) float64
        The source disk.
    F : (m,3) int64
    b : sequence of int, FacePoint or (face, bary)
        The landmarks (checked by :func:`solver.landmarks.validate_landmark_list`).
    bnd : (k,) int64
        The boundary loop in order.

    Attributes
    ----------
    p : (k,) complex128
        The landmarks' positions on ``uv``.
    """

    def __init__(self, uv, F, b, bnd):
        on_bnd = np.zeros(len(uv), bool)
        on_bnd[bnd] = True
        self.kind = []  # per landmark: ("v", vertex) or ("f", face, bary)
        for j, x in enumerate(validate_landmark_list(b, uv, F, loop=bnd)):
            if not isinstance(x, FacePoint):
                self.kind.append(("v", x))
                continue
            f, bary = x.face, np.asarray(x.bary)
            if bary.max() > 1 - BARY_CORNER:
                v = int(F[f][np.argmax(bary)])
                if on_bnd[v]:
                    raise LandmarkError(f"landmark {j} (at vertex {v} of face {f}) is on the boundary")
                self.kind.append(("v", v))
                continue
            self.kind.append(("f", f, bary))
        verts = [k[1] for k in self.kind if k[0] == "v"]
        if len(set(verts)) < len(verts):
            dup = [v for v in verts if verts.count(v) > 1][0]
            raise LandmarkError(f"two landmarks are on vertex {dup}")
        self.vidx = [j for j, k in enumerate(self.kind) if k[0] == "v"]
        self.vid = np.array(verts, dtype=np.int64)
        self._tie_face_points(F, on_bnd, set(verts))
        self.F = F
        self.p = self.image(uv[:, 0] + 1j * uv[:, 1])

    def _tie_face_points(self, F, on_bnd, used):
        """Choose the eliminated corner of every face point: interior, not a landmark, not
        used by another tie, of weight at least 0.2 (``used``: the vertex landmarks)."""
        self.fidx, self.elim, self.others, self.eb, self.ob = [], [], [], [], []
        claimed = set()
        for j, k in enumerate(self.kind):
            if k[0] != "f":
                continue
            f, bary = k[1], k[2]
            corners = F[f]
            order = np.argsort(-bary)
            pick = None
            for c in order:
                v = int(corners[c])
                rest = [int(corners[i]) for i in range(3) if i != c]
                if on_bnd[v] or v in used or v in claimed or bary[c] < 0.2:
                    continue
                if any(r in claimed for r in rest):
                    continue
                pick = c
                break
            if pick is None:
                raise LandmarkError(f"landmark {j} (inside face {f}) shares its face with other landmarks or "
                                    "the boundary too closely; move it or refine the mesh there")
            rest_i = [i for i in range(3) if i != pick]
            self.fidx.append(j)
            self.elim.append(int(corners[pick]))
            self.others.append([int(corners[i]) for i in rest_i])
            self.eb.append(bary[pick])
            self.ob.append(bary[rest_i])
            claimed.add(int(corners[pick]))
            used.update(int(corners[i]) for i in rest_i)
        self.elim = np.array(self.elim, dtype=np.int64)
        self.others = np.array(self.others, dtype=np.int64).reshape(-1, 2)
        self.eb = np.array(self.eb)
        self.ob = np.array(self.ob).reshape(-1, 2)

    def __len__(self):
        return len(self.kind)

    def image(self, z):
        """Images (k,) complex of the landmarks under the PL map with vertex values `z`."""
        out = np.empty(len(self.kind), dtype=np.complex128)
        for j, k in enumerate(self.kind):
            out[j] = z[k[1]] if k[0] == "v" else k[2] @ z[self.F[k[1]]]
        return out

    def constraints(self, targets):
        """`(b, bc, ties)` for :meth:`LinearBeltramiSolver.solve` with landmarks at `targets` (k,2)."""
        b = self.vid
        bc = targets[self.vidx]
        if not len(self.elim):
            return b, bc, None
        q = targets[self.fidx]
        coef = -self.ob / self.eb[:, None]
        const = q / self.eb[:, None]
        return b, bc, (self.elim, self.others, coef, const)

    def pin(self, w, targets):
        """Put the vertex landmarks exactly on their targets (in place)."""
        w[self.vid] = targets[self.vidx]
        return w


def _check_inputs(uv, F, b, bc):
    uv, F = coerce_mesh(uv, F, planar=True)
    bc = np.asarray(bc, dtype=np.float64).reshape(-1, 2)
    if len(b) != len(bc):
        raise LandmarkError(f"{len(b)} landmarks but {len(bc)} targets")
    r = np.linalg.norm(bc, axis=1)
    if not np.all(np.isfinite(bc)):
        raise LandmarkError(f"target {int(np.argmax(~np.isfinite(bc).all(axis=1)))} is not finite")
    if np.any(r >= 1):
        j = int(np.argmax(r >= 1))
        raise LandmarkError(f"target {j} at ({bc[j, 0]:.6g}, {bc[j, 1]:.6g}) is not inside the unit disk (|q| = {r[j]:.6g})")
    return uv, F, bc


def _distinct(z, what):
    d = np.abs(z[:, None] - z[None, :]) + np.eye(len(z))
    if len(z) > 1 and d.min() < DISTINCT:
        i, j = np.unravel_index(np.argmin(d), d.shape)
        raise LandmarkError(f"{what} {i} and {j} are at the same point ({z[i].real:.6g}, {z[i].imag:.6g})")


def _n_stages(p, q):
    """Stages enough that in each the landmarks' motion strains their configuration by
    at most ``STAGE_STRAIN`` (the relative motion of neighbours in the Delaunay
    triangulation of ``p``, over their distance) and moves none towards the circle by
    more than half its distance to it (docs/math.md section 8). A common translation or
    rotation strains nothing; motion along the circle is the boundary's to take."""
    d = q - p
    radial = np.abs(np.real(d * np.conj(p) / np.maximum(np.abs(p), 1e-300)))
    n = float(np.max(radial / (0.5 * (1 - np.abs(p)))))
    e = _neighbour_pairs(p)
    if len(e):
        strain = np.abs(d[e[:, 0]] - d[e[:, 1]]) / np.abs(p[e[:, 0]] - p[e[:, 1]])
        n = max(n, float(strain.max()) / STAGE_STRAIN)
    return int(max(1, np.ceil(n)))


def _neighbour_pairs(p):
    """Pairs (e,2) of landmarks that are neighbours: the edges of the Delaunay
    triangulation of ``p`` (every pair when fewer than four, or all on a line)."""
    k = len(p)
    if k < 2:
        return np.zeros((0, 2), dtype=np.int64)
    if k >= 4:
        from scipy.spatial import Delaunay, QhullError

        try:
            tri = Delaunay(np.column_stack([p.real, p.imag])).simplices
            return np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
        except QhullError:
            pass
    i, j = np.triu_indices(k, 1)
    return np.column_stack([i, j])


class LandmarkMapSolver:
    """The parts of the landmark map that stay fixed on one source disk, built once.

    In the style of geometry-central's ``HeatMethodDistanceSolver``: the constructor
    checks the input and precomputes what every round uses (the boundary loop, the
    landmark constraints, the rows of the admissible quadratic differentials at the
    landmarks, the :class:`~solver.linear_beltrami_solver.LinearBeltramiSolver` with its
    sparsity pattern, the source areas and triangle coordinates); :meth:`convex_step`,
    :meth:`beltrami` and :meth:`round` are the steps of Algorithm 1
    (docs/math.md section 6 and section 7, staged as in section 8), which :func:`iter_landmark_map` stages and iterates.

    Parameters are those of :func:`iter_landmark_map`.

    Attributes
    ----------
    landmarks : LandmarkConstraints
        The landmark constraints (``image(z)`` gives their images under a map ``z``).
    q : (k,) complex128
        The targets.
    seconds : dict
        Time spent so far: 'align', 'rows', 'convex', 'beltrami'.
    """

    def __init__(self, uv, F, b, bc, method="teichmuller", *, convex="dual", bound=0.9, weights=None):
        check_choice("method", method, METHODS)
        if weights is not None and method != "teichmuller":
            raise OptionError(f"weights apply to the teichmuller method only; got method {method!r}")
        self.method, self.convex, self.bound = method, convex, bound
        self.weights = check_weights(weights, len(F))
        self.seconds = {"align": 0.0, "rows": 0.0, "convex": 0.0, "beltrami": 0.0}
        self.uv, self.F, bc = _check_inputs(uv, F, b, bc)
        self.bc = bc
        self.bnd = boundary_loop(self.F)
        self.landmarks = LandmarkConstraints(self.uv, self.F, b, self.bnd)
        self.q = bc[:, 0] + 1j * bc[:, 1]
        _distinct(self.landmarks.p, "landmarks")
        _distinct(self.q, "targets")
        self.A = None
        if len(self.landmarks) > 1:  # one landmark: the Moebius map is the answer
            t0 = time.perf_counter()
            self.A = quadratic_differential_rows(self.uv, self.F, self.landmarks.p)
            self.seconds["rows"] += time.perf_counter() - t0
            self.lbs = LinearBeltramiSolver(self.uv, self.F, rtol=CG_RTOL)
            self.area = signed_areas(self.uv, self.F)
            self.Z = triangle_coordinates(self.uv, self.F)  # for every f_z, f_zbar below
        self._on_bnd = None  # (m,) faces with a boundary vertex, once a step folds
        self._lam = None  # the dual multipliers of the last extremal step
        self._rows = None  # the dual's rows, split and weighted once (DualRows)
        self._cap = None  # ALLOWANCE_CAP per triangle, FAN_CAP in hole fans
        self._allowance = self.weights  # the weights, lowered where they ask for |mu| > ALLOWANCE_CAP
        self.smoothing = FINAL_SMOOTHING  # of the extremal dual (staging sets it per stage)
        self._damping, self._kept = 1.0, 0  # the damping the next round starts from (round)

    def moebius_start(self):
        """The disk Moebius map that brings the landmarks closest to their targets, (n,2)."""
        t0 = time.perf_counter()
        M = fit_disk_moebius(self.landmarks.p, self.q)
        f = M(self.uv[:, 0] + 1j * self.uv[:, 1])
        self.seconds["align"] += time.perf_counter() - t0
        return np.column_stack([f.real, f.imag])

    def fold_free(self, w):
        """Whether the map ``w`` (n,2) is one-to-one onto the disk."""
        return fold_free(w, self.F, self.bnd)

    def landmark_error(self, w):
        """Largest distance of a landmark's image under ``w`` from its target."""
        return float(np.max(np.abs(self.landmarks.image(w[:, 0] + 1j * w[:, 1]) - self.q)))

    def derivatives(self, w):
        """``(f_z, f_zbar)`` (m,) complex128 of the PL map ``w`` on every triangle."""
        return affine_coefficients(self.Z, triangle_coordinates(w, self.F))

    def coefficient(self, w):
        """The Beltrami coefficient (m,) complex128 of the PL map ``w``."""
        a, b_ = self.derivatives(w)
        return b_ / a

    def convex_step(self, mu, w):
        """The coefficient of the convex step from ``mu`` (the map ``w``'s), (m,) complex128:
        least (weighted) `max |nu|` or least harmonic energy among the coefficients
        infinitesimally equivalent to ``mu``; with weights capped at ``_WEIGHTED_CAP``."""
        t0 = time.perf_counter()
        if self.method == "teichmuller" and self.convex == "dual":
            if self._rows is None:
                self._rows = DualRows(self.A, self._allowance, exact=False)
            with single_blas_thread():
                nu, self._lam = self._rows.solve(np.real(self.A @ mu), self._lam, self.smoothing)
            if self.weights is not None:
                self._lower_allowance(nu)
        elif self.method == "teichmuller":
            nu = teichmuller_step(self.A, mu, method=self.convex, weights=self.weights)
        else:
            fz, _ = self.derivatives(w)
            nu = harmonic_step(self.A, mu, np.abs(fz) ** 2 * self.area, bound=self.bound, method=self.convex)
        if self.weights is not None:
            a = np.abs(nu)
            nu = np.where(a > _WEIGHTED_CAP, nu * (_WEIGHTED_CAP / np.maximum(a, 1e-300)), nu)
        self.seconds["convex"] += time.perf_counter() - t0
        return nu

    def _lower_allowance(self, nu):
        """Lower the allowance of the triangles that the weighted step asks for more than
        ``ALLOWANCE_CAP`` (``FAN_CAP`` in hole fans), to what takes them to it at this step's
        optimum (docs/math.md section 9); the next step solves with it (the rows reweighted when it changed)."""
        k = float((np.abs(nu) / self._allowance).max())
        if self._cap is None:
            hub = np.bincount(self.F.ravel(), minlength=len(self.uv)) > HUB_VALENCE
            self._cap = np.where(hub[self.F].any(axis=1), FAN_CAP, ALLOWANCE_CAP)
        allow = np.minimum(self.weights, np.maximum(self._cap / max(k, 1e-300), 1.0))
        if np.max(np.abs(allow - self._allowance) / self._allowance) > 0.01:
            self._allowance = allow
            self._rows.reweight(allow)

    def beltrami(self, nu, targets, w):
        """The map with coefficient ``nu``, landmarks at ``targets`` (k,2), boundary sliding
        on the circle from ``w``'s; returns it and whether it is fold-free."""
        t0 = time.perf_counter()
        b_, bc_, ties = self.landmarks.constraints(targets)
        w_new, _ = self.lbs.slide_step(nu, b_, bc_, w, self.bnd, ties=ties)
        ok = self.fold_free(w_new)
        # Putting the boundary back on the circle pulls a vertex that slid a distance d
        # along its tangent in by about d^2 / 2, which can fold a thin boundary triangle
        # though the solve did not (freed faces at the boundary slide it ten edges at
        # once). Sliding on from there moves it far less, and undoes such folds.
        # (Sliding cannot undo folds that touch no boundary triangle: a step too long.)
        for _ in range(SLIDE_ROUNDS - 1):
            if ok or self._inner_fold(w_new):
                break
            w_new, _ = self.lbs.slide_step(nu, b_, bc_, w_new, self.bnd, ties=ties)
            ok = self.fold_free(w_new)
        self.seconds["beltrami"] += time.perf_counter() - t0
        return w_new, ok

    def _inner_fold(self, w):
        """Whether the map ``w`` folds triangles, none with a boundary vertex."""
        bad = ~(signed_areas(w, self.F) > 0)
        if not bad.any():
            return False
        if self._on_bnd is None:
            v = np.zeros(len(self.uv), dtype=bool)
            v[self.bnd] = True
            self._on_bnd = v[self.F].any(axis=1)
        return not np.any(bad & self._on_bnd)

    def round(self, mu, w, targets):
        """One round: the convex step from ``mu`` (of the map ``w``), then the Beltrami solve,
        damped towards ``mu`` while it folds. The damping starts where the last round's
        ended, and tries twice as much after ``RAISE_AFTER`` rounds that kept it (a full
        step that folds costs up to ``SLIDE_ROUNDS`` solves where the fold touches the
        boundary, one where it does not; see ``FAN_CAP`` for what kept the 50 ibug points
        ICT and SFM share at 0.5).

        Returns ``(w_new, nu, damping)`` (``nu`` the convex step's coefficient, undamped;
        damping 1.0 for the full step), or None when every damped step folds.
        """
        nu = self.convex_step(mu, w)
        if self.method == "harmonic":
            # the energy step is a fixed-point iteration in f_z: halve the update
            nu = mu + 0.5 * (nu - mu)
        damp = self._damping
        while damp >= DAMPINGS[-1]:
            w_new, ok = self.beltrami(nu if damp == 1.0 else mu + damp * (nu - mu), targets, w)
            if ok:
                self._kept = self._kept + 1 if damp == self._damping else 0
                self._damping = damp
                if self._kept >= RAISE_AFTER and damp < 1.0:
                    self._damping, self._kept = min(1.0, 2 * damp), 0
                return w_new, nu, damp
            damp /= 2
        return None

    def measure(self, w, nu, stage, iteration, damping):
        """The map's coefficient and the round's record (see ``LandmarkMap.history``), with
        the score the iteration keeps the best round by."""
        k = float(np.abs(nu).max() if self.weights is None else (np.abs(nu) / self.weights).max())
        a, b_ = self.derivatives(w)
        mu = b_ / a
        amu = np.abs(mu)
        energy = float(np.sum((np.abs(a) ** 2 + np.abs(b_) ** 2) * self.area))  # harmonic energy
        rec = dict(stage=stage, iteration=iteration, mu_max=float(amu.max()), mu_median=float(np.median(amu)),
                   k=k, energy=energy, landmark_error=self.landmark_error(w), damping=damping)
        return mu, rec, _score(self.method, rec, amu, self.weights)

    def result(self, w, k, iterations, history, converged, t_start):
        """The :class:`LandmarkMap` of the final map ``w``: vertex landmarks put exactly on
        their targets and the boundary on the circle, checked fold-free."""
        if iterations:
            w = self.landmarks.pin(w, self.bc)
            w[self.bnd] /= np.linalg.norm(w[self.bnd], axis=1, keepdims=True)
            if not self.fold_free(w):
                raise SolveError("the final map folds; the mesh may be too coarse around the landmarks")
        self.seconds["total"] = time.perf_counter() - t_start
        return LandmarkMap(w=w, mu=beltrami_coefficient(self.uv, self.F, w), k=k, iterations=iterations,
                           history=history, seconds=self.seconds, converged=converged)


def _score(method, rec, amu, weights):
    """What a round is judged by: the harmonic energy, or the norm the extremal step
    minimises (`max |mu|`, or `max |mu_t| / weights_t`)."""
    if method == "harmonic":
        return rec["energy"]
    return rec["mu_max"] if weights is None else float((amu / weights).max())


def _converged(recent, tol):
    """Whether the last three rounds' tracked values (median `|mu|` and `k`, or the
    energy) changed by at most ``tol`` relative."""
    if len(recent) < 3:
        return False
    r3 = np.array(recent[-3:])
    change = np.abs(np.diff(r3, axis=0)) / np.maximum(np.abs(r3[1:]), 1e-12)
    return bool(np.all(change <= tol))


def _stage_targets(p, q, s):
    """The targets (k,2) of the stage that has done the share ``s`` of the motion p -> q."""
    z = p + s * (q - p)
    return np.column_stack([z.real, z.imag])


def _stage(S, w, k, targets, stage, rounds, last, tol, history):
    """The rounds of one stage from the map ``w`` (``stage``: its number and the estimated
    count), each yielding a :class:`LandmarkMapState` and appending to ``history``.

    Returns ``(w, k, rounds done, converged)``; at the last stage, the best round's map
    and its `k`, and whether the rounds met the stopping test.
    """
    mu = S.coefficient(w)
    best, recent, its = None, [], 0
    for it in range(1, rounds + 1):
        done = S.round(mu, w, targets)
        if done is None:
            break
        w, nu, damp = done
        its += 1
        mu, rec, score = S.measure(w, nu, stage[0], it, damp)
        k = rec["k"]
        history.append(rec)
        yield LandmarkMapState(stage[0], stage[1], it, rec["mu_max"], rec["mu_median"], rec["landmark_error"],
                               energy=rec["energy"])
        if last:
            if best is None or score < best[0]:
                best, best_it = (score, w.copy(), k), it
            recent.append((rec["mu_median"], k) if S.method == "teichmuller" else (rec["energy"],))
            if _converged(recent, tol) or (S.method == "teichmuller" and it - best_it >= PATIENCE
                                           and _converged([r[1:] for r in recent], tol)):
                return best[1], best[2], its, True
    if last and best is not None:
        w, k = best[1], best[2]
    return w, k, its, False


def iter_landmark_map(uv, F, b, bc, method="teichmuller", *, convex="dual", max_iterations=60,
                      tol=5e-4, bound=0.9, weights=None):
    """Iterate towards the extremal or harmonic landmark-matching map of the disk.

    A generator: yields a :class:`LandmarkMapState` after every round and returns the
    :class:`LandmarkMap` (as ``StopIteration.value``). :func:`landmark_map` runs it to the
    end. The landmarks move to their targets in fold-free stages (docs/math.md section 8);
    the steps of every round are :class:`LandmarkMapSolver`'s.

    Parameters
    ----------
    uv : (n,2) float64
        Source disk mesh, boundary on the unit circle, positively oriented.
    F : (m,3) int64
    b : sequence of int or (face, bary)
        Landmarks: vertex ids, or points inside faces (objects with ``face`` and
        ``bary`` or ``(face, (a, b, c))`` pairs). Interior, distinct.
    bc : (k,2) float64
        Targets, inside the open unit disk, distinct.
    method : {"teichmuller", "harmonic"}
    convex : {"dual", "clarabel", "cvxpy"}
        Solver of the convex step (all exact; "dual" is the fast one).
    max_iterations : int
        Rounds at the final stage at most.
    tol : float
        Stop when `max |mu|` and the convex optimum change by less than this (relative)
        over three rounds.
    bound : float
        `|mu| <= bound` in the harmonic step. Point constraints let the energy fall by
        concentrating distortion at the landmarks, so the bound is active there; 0.9 keeps
        the Beltrami solve well conditioned.
    weights : (m,) float64, optional
        Teichmueller method only: a positive allowance per triangle, so that the map is
        extremal for `max_t |mu_t| / weights_t` (see :func:`solver.convex_step.teichmuller_step`);
        triangles of large weight take the distortion the others are spared. Each step's
        `|mu|` is capped at 0.95 to keep the map one-to-one.

    Raises
    ------
    LandmarkError
        Landmarks on the boundary, coinciding, or targets outside the disk.
    SolveError
        If no fold-free map could be found.
    """
    t_start = time.perf_counter()
    S = LandmarkMapSolver(uv, F, b, bc, method, convex=convex, bound=bound, weights=weights)
    w = S.moebius_start()
    if S.A is None:
        if not S.fold_free(w):
            raise SolveError("the Moebius map folds the mesh; refine it")
        amu = np.abs(beltrami_coefficient(S.uv, S.F, w))
        yield LandmarkMapState(1, 1, 0, float(amu.max()), float(np.median(amu)), S.landmark_error(w), "moebius")
        return S.result(w, 0.0, 0, [], True, t_start)
    p0 = S.landmarks.image(w[:, 0] + 1j * w[:, 1])
    n_stages = _n_stages(p0, S.q)
    history, its, k, s_done, stage, converged = [], 0, 0.0, 0.0, 0, False
    step = 1.0 / n_stages
    while s_done < 1.0 - 1e-12:
        s_next = min(1.0, s_done + step)
        targets = _stage_targets(p0, S.q, s_next)
        w_try = _warp(w, S.landmarks, targets)  # carry the landmarks with a smooth warp
        if not S.fold_free(w_try):
            step /= 2
            if step < 1e-4:
                raise SolveError("could not move the landmarks without folding the map, even in 10000 stages")
            continue
        stage, w, s_done = stage + 1, w_try, s_next
        last = s_done >= 1.0 - 1e-12
        n_est = stage + int(np.ceil((1.0 - s_done) / step - 1e-9))
        rounds = max_iterations if last else STAGE_ROUNDS
        S.smoothing = FINAL_SMOOTHING if last else STAGE_SMOOTHING
        w, k, n, converged = yield from _stage(S, w, k, targets, (stage, n_est), rounds, last, tol, history)
        its += n
        step = min(1.0 / n_stages, 2 * step)
    return S.result(w, k, its, history, converged, t_start)


def _warp(w, L, targets):
    """Compose the map with a smooth deformation of the disk taking its landmark images to
    `targets` (docs/math.md section 8): `z + (1 - |z|^2) D(z)`, `D` the thin-plate spline
    (affine part and `r^2 log r` kernels at the landmarks) through the displacements
    divided by `1 - |a|^2`, so that the circle stays fixed. It has no length scale: a
    common motion of the landmarks moves the disk around them as one, and only their
    relative motion bends it. (A Dirichlet solve would instead pull single vertices and
    fold their fans on fine meshes; Gaussian bumps as wide as the closest pair folded the
    long thin triangles of freed hole fans once landmarks were dense.) Vertex landmarks
    land exactly; points inside faces nearly, and the next Beltrami solve puts them
    exactly."""
    z = w[:, 0] + 1j * w[:, 1]
    a = L.image(z)
    q = targets[:, 0] + 1j * targets[:, 1]
    k = len(a)
    M = np.zeros((k + 3, k + 3), dtype=np.complex128)
    M[:k, :k] = _tps_kernel(a, a)
    M[:k, k:] = np.column_stack([np.ones(k), a, np.conj(a)])
    M[k:, :k] = M[:k, k:].T
    coef = np.linalg.lstsq(M, np.r_[(q - a) / (1 - np.abs(a) ** 2), np.zeros(3)], rcond=None)[0]
    c, aff = coef[:k], coef[k:]
    out = z.copy()
    chunk = max(1, 4_000_000 // k)
    for s in range(0, len(z), chunk):
        x = z[s:s + chunk]
        D = _tps_kernel(x, a) @ c + aff[0] + aff[1] * x + aff[2] * np.conj(x)
        out[s:s + chunk] = x + (1 - np.abs(x) ** 2) * D
    return L.pin(np.column_stack([out.real, out.imag]), targets)


def _tps_kernel(x, a):
    """The thin-plate kernel `r^2 log r` between points ``x`` (p,) and centres ``a`` (k,)."""
    r2 = np.abs(x[:, None] - a[None, :]) ** 2
    return 0.5 * r2 * np.log(np.where(r2 > 0, r2, 1.0))


def landmark_map(uv, F, b, bc, method="teichmuller", callback=None, **options):
    """The extremal (Teichmueller) or harmonic map of the disk with `f(b) = bc`.

    Runs :func:`iter_landmark_map` to the end; `callback(state)` is called after every
    round. Options are those of :func:`iter_landmark_map`.

    Returns
    -------
    LandmarkMap
    """
    return run_generator(iter_landmark_map(uv, F, b, bc, method=method, **options), callback)
