"""Landmark-matching extremal (Teichmueller) and harmonic maps of the unit disk onto itself.

The paper's Algorithm 1 with the points fixed in docs/math.md: the boundary circle maps onto
the circle and slides freely, the constraints come from the `2n - 3` admissible quadratic
differentials of the punctured disk integrated exactly, the convex step is exact, and the
targets move in stages from the best-fitting Moebius map so that every stage stays
fold-free.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from .beltrami_coefficient import affine_coefficients, beltrami_coefficient, signed_areas, triangle_coordinates
from .boundary_loop import boundary_loop
from .convex_step import check_weights, harmonic_step, teichmuller_dual, teichmuller_step
from .errors import LandmarkError, SolveError
from .linear_beltrami_solver import LinearBeltramiSolver
from .moebius import fit_disk_moebius
from .quadratic_differentials import quadratic_differential_rows
from .run_generator import run_generator
from .validate import coerce_planar_mesh

METHODS = ("teichmuller", "harmonic")

#: Relative residual of the conjugate-gradient Beltrami solves between refactorisations.
#: Each round's map only has to be far more accurate than the 5e-4 the iteration stops at:
#: 1e-6 halves the CG steps of 1e-8 and changes the ICT pair's max |mu| by 3e-5
#: (298K faces: the landmark map 13.6 s against 17.1 s).
CG_RTOL = 1e-6

#: Tangent-line rounds per Beltrami solve at most: more only while the map folds.
SLIDE_ROUNDS = 3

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


def _landmark_parts(x):
    if hasattr(x, "face") and hasattr(x, "bary"):
        return int(x.face), np.asarray(x.bary, dtype=np.float64)
    if isinstance(x, (tuple, list)) and len(x) == 2 and np.ndim(x[1]) == 1:
        return int(x[0]), np.asarray(x[1], dtype=np.float64)
    if isinstance(x, (int, np.integer)):
        return int(x), None
    raise LandmarkError(f"landmark {x!r} is neither a vertex id nor a (face, bary) point")


class _Landmarks:
    """Landmarks as constraints of the Beltrami solve.

    A vertex landmark is a Dirichlet vertex. A point inside a face is held exactly by
    tying one corner of its face to the other two (`w_e = (q - b_1 w_1 - b_2 w_2) / b_e`),
    so the PL map of the given mesh sends the point itself to its target.
    """

    def __init__(self, uv, F, b, bnd):
        n, m = len(uv), len(F)
        on_bnd = np.zeros(n, bool)
        on_bnd[bnd] = True
        self.kind = []  # per landmark: ("v", vertex) or ("f", face, bary)
        for j, x in enumerate(b):
            f, bary = _landmark_parts(x)
            if bary is None:
                if not 0 <= f < n:
                    raise LandmarkError(f"landmark {j} is vertex {f} but the mesh has {n} vertices")
                if on_bnd[f]:
                    raise LandmarkError(f"landmark {j} (vertex {f}) is on the boundary; landmarks must be interior")
                self.kind.append(("v", f))
                continue
            if not 0 <= f < m:
                raise LandmarkError(f"landmark {j} is in face {f} but the mesh has {m} faces")
            if bary.shape != (3,) or not np.all(np.isfinite(bary)) or np.any(bary < -1e-9) \
                    or abs(bary.sum() - 1) > 1e-6:
                raise LandmarkError(f"landmark {j} has barycentric coordinates {np.round(bary, 9).tolist()}; "
                                    "need 3 non-negative numbers summing to 1")
            bary = np.clip(bary, 0, None)
            bary = bary / bary.sum()
            corners = F[f]
            if bary.max() > 1 - 1e-9:
                v = int(corners[np.argmax(bary)])
                if on_bnd[v]:
                    raise LandmarkError(f"landmark {j} (at vertex {v} of face {f}) is on the boundary")
                self.kind.append(("v", v))
                continue
            support = corners[bary > 1e-12]
            if np.all(on_bnd[support]) and len(support) <= 2:
                raise LandmarkError(f"landmark {j} (face {f}, bary {np.round(bary, 6).tolist()}) lies on the boundary")
            self.kind.append(("f", f, bary))
        verts = [k[1] for k in self.kind if k[0] == "v"]
        if len(set(verts)) < len(verts):
            dup = [v for v in verts if verts.count(v) > 1][0]
            raise LandmarkError(f"two landmarks are on vertex {dup}")
        # choose the eliminated corner of every face point: interior, not a landmark,
        # not used by another tie
        used = set(verts)
        self.vidx = [j for j, k in enumerate(self.kind) if k[0] == "v"]
        self.vid = np.array(verts, dtype=np.int64)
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
        self.F = F
        self.p = self.image(uv[:, 0] + 1j * uv[:, 1])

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
    uv, F = coerce_planar_mesh(uv, F)
    bc = np.asarray(bc, dtype=np.float64).reshape(-1, 2)
    if len(b) == 0:
        raise LandmarkError("no landmarks given")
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
    if len(z) > 1 and d.min() < 1e-12:
        i, j = np.unravel_index(np.argmin(d), d.shape)
        raise LandmarkError(f"{what} {i} and {j} are at the same point ({z[i].real:.6g}, {z[i].imag:.6g})")


def _fold_free(w, F, bnd):
    if np.any(signed_areas(w, F) <= 0):
        return False
    th = np.angle(w[bnd, 0] + 1j * w[bnd, 1])
    steps = np.mod(np.diff(np.r_[th, th[0]]), 2 * np.pi)
    return bool(np.all(steps > 0) and abs(steps.sum() - 2 * np.pi) < 1e-6)


def _n_stages(p, q):
    # Move each landmark at most a fraction of its room (distance to the other landmarks
    # and to the circle) per stage.
    d = np.abs(q - p)
    room = 1 - np.abs(p)
    if len(p) > 1:
        sep = np.abs(p[:, None] - p[None, :]) + 10 * np.eye(len(p))
        room = np.minimum(room, sep.min(axis=1))
    return int(max(1, np.ceil(np.max(d / (0.5 * room)))))


def iter_landmark_map(uv, F, b, bc, method="teichmuller", *, convex="dual", max_iterations=60,
                      tol=5e-4, bound=0.9, weights=None):
    """Iterate towards the extremal or harmonic landmark-matching map of the disk.

    A generator: yields a :class:`LandmarkMapState` after every round and returns the
    :class:`LandmarkMap` (as ``StopIteration.value``). :func:`landmark_map` runs it to the
    end.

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
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if weights is not None and method != "teichmuller":
        raise ValueError("weights apply to the teichmuller method only")
    weights = check_weights(weights, len(F))
    t_start = time.perf_counter()
    seconds = {"align": 0.0, "rows": 0.0, "convex": 0.0, "beltrami": 0.0}
    uv, F, bc = _check_inputs(uv, F, b, bc)
    bnd = boundary_loop(F)
    L = _Landmarks(uv, F, b, bnd)
    zs = uv[:, 0] + 1j * uv[:, 1]
    p = L.p
    q = bc[:, 0] + 1j * bc[:, 1]
    _distinct(p, "landmarks")
    _distinct(q, "targets")

    t0 = time.perf_counter()
    M = fit_disk_moebius(p, q)
    f = M(zs)
    w = np.column_stack([f.real, f.imag])
    seconds["align"] += time.perf_counter() - t0
    history = []

    def result(w, k, its, converged=True):
        seconds["total"] = time.perf_counter() - t_start
        return LandmarkMap(w=w, mu=beltrami_coefficient(uv, F, w), k=k, iterations=its, history=history,
                           seconds=seconds, converged=converged)

    def lm_err(w):
        return float(np.max(np.abs(L.image(w[:, 0] + 1j * w[:, 1]) - q)))

    if len(L) == 1:
        mu = beltrami_coefficient(uv, F, w)
        if not _fold_free(w, F, bnd):
            raise SolveError("the Moebius map folds the mesh; refine it")
        yield LandmarkMapState(1, 1, 0, float(np.abs(mu).max()), float(np.median(np.abs(mu))), lm_err(w), "moebius")
        return result(w, 0.0, 0)

    t0 = time.perf_counter()
    A = quadratic_differential_rows(uv, F, p)
    seconds["rows"] += time.perf_counter() - t0
    solver = LinearBeltramiSolver(uv, F)
    solver.rtol = CG_RTOL
    area = signed_areas(uv, F)
    Zs = triangle_coordinates(uv, F)  # source triangles, for every f_z, f_zbar below

    def derivatives(w):
        return affine_coefficients(Zs, triangle_coordinates(w, F))

    def coefficient(w):
        a, b_ = derivatives(w)
        return b_ / a

    dual = {"lam": None}

    def convex_step(mu, w):
        t0 = time.perf_counter()
        if method == "teichmuller" and convex == "dual":
            nu, dual["lam"] = teichmuller_dual(A, np.real(A @ mu), dual["lam"], weights)
        elif method == "teichmuller":
            nu = teichmuller_step(A, mu, method=convex, weights=weights)
        else:
            fz, _ = derivatives(w)
            nu = harmonic_step(A, mu, np.abs(fz) ** 2 * area, bound=bound, method=convex)
        if weights is not None:
            a = np.abs(nu)
            nu = np.where(a > _WEIGHTED_CAP, nu * (_WEIGHTED_CAP / np.maximum(a, 1e-300)), nu)
        seconds["convex"] += time.perf_counter() - t0
        return nu

    def beltrami(nu, targets, w):
        # returns the map and whether it is fold-free
        t0 = time.perf_counter()
        b_, bc_, ties = L.constraints(targets)
        w_new, _ = solver.slide_step(nu, b_, bc_, w, bnd, ties=ties)
        ok = _fold_free(w_new, F, bnd)
        # Putting the boundary back on the circle pulls a vertex that slid a distance d
        # along its tangent in by about d^2 / 2, which can fold a thin boundary triangle
        # though the solve did not (freed faces at the boundary slide it ten edges at
        # once). Sliding on from there moves it far less, and undoes such folds.
        for _ in range(SLIDE_ROUNDS - 1):
            if ok:
                break
            w_new, _ = solver.slide_step(nu, b_, bc_, w_new, bnd, ties=ties)
            ok = _fold_free(w_new, F, bnd)
        seconds["beltrami"] += time.perf_counter() - t0
        return w_new, ok

    p_aligned = L.image(f)
    n_stages = _n_stages(p_aligned, q)
    its = 0
    k = 0.0
    s_done = 0.0  # fraction of the motion done
    stage = 0
    converged = False
    step = 1.0 / n_stages
    while s_done < 1.0 - 1e-12:
        s_next = min(1.0, s_done + step)
        targets = np.column_stack([(p_aligned + s_next * (q - p_aligned)).real,
                                   (p_aligned + s_next * (q - p_aligned)).imag])
        # Carry the landmarks to the next targets with a smooth warp of the disk.
        w_try = _warp(w, L, targets)
        if not _fold_free(w_try, F, bnd):
            step /= 2
            if step < 1e-4:
                raise SolveError("could not move the landmarks without folding the map, even in 10000 stages")
            continue
        stage += 1
        w = w_try
        mu = coefficient(w)
        s_done = s_next
        last = s_done >= 1.0 - 1e-12
        n_est = stage + int(np.ceil((1.0 - s_done) / step - 1e-9))
        rounds = max_iterations if last else 2
        best = None
        recent = []
        for it in range(1, rounds + 1):
            nu = convex_step(mu, w)
            if method == "harmonic":
                # the energy step is a fixed-point iteration in f_z: halve the update
                nu = mu + 0.5 * (nu - mu)
            w_new, ok = beltrami(nu, targets, w)
            if not ok:
                # damp the update towards the current coefficient
                for damp in (0.5, 0.25, 0.125):
                    w_new, ok = beltrami(mu + damp * (nu - mu), targets, w)
                    if ok:
                        break
                if not ok:
                    break
            else:
                damp = 1.0
            w = w_new
            its += 1
            k = float(np.abs(nu).max() if weights is None else (np.abs(nu) / weights).max())
            a, b_ = derivatives(w)
            mu = b_ / a
            amu = np.abs(mu)
            energy = float(np.sum((np.abs(a) ** 2 + np.abs(b_) ** 2) * area))  # harmonic energy
            rec = dict(stage=stage, iteration=it, mu_max=float(amu.max()), mu_median=float(np.median(amu)),
                       k=k, energy=energy, landmark_error=lm_err(w), damping=damp)
            history.append(rec)
            yield LandmarkMapState(stage, n_est, it, rec["mu_max"], rec["mu_median"], rec["landmark_error"],
                                   energy=rec["energy"])
            if last:
                if method == "harmonic":
                    score = rec["energy"]
                else:  # the norm the step minimises
                    score = rec["mu_max"] if weights is None else float((amu / weights).max())
                if best is None or score < best[0]:
                    best = (score, w.copy(), k)
                recent.append((rec["mu_median"], k) if method == "teichmuller" else (rec["energy"],))
                if len(recent) >= 3:
                    r3 = np.array(recent[-3:])
                    change = np.abs(np.diff(r3, axis=0)) / np.maximum(np.abs(r3[1:]), 1e-12)
                    if np.all(change <= tol):
                        converged = True
                        break
        if last and best is not None:
            w, k = best[1], best[2]
        if step < 1.0 / n_stages:
            step = min(1.0 / n_stages, 2 * step)

    w = L.pin(w, bc)
    w[bnd] /= np.linalg.norm(w[bnd], axis=1, keepdims=True)
    if not _fold_free(w, F, bnd):
        raise SolveError("the final map folds; the mesh may be too coarse around the landmarks")
    return result(w, k, its, converged)


def _warp(w, L, targets):
    """Compose the map with a smooth deformation of the disk taking its landmark images to
    `targets`: Gaussian bumps centred on the landmarks, damped by `1 - |w|^2` so that the
    circle stays fixed. (A Dirichlet solve would instead pull single vertices and fold
    their fans on fine meshes.) Vertex landmarks land exactly; points inside faces nearly,
    and the next Beltrami solve puts them exactly."""
    z = w[:, 0] + 1j * w[:, 1]
    a = L.image(z)
    q = targets[:, 0] + 1j * targets[:, 1]
    k = len(a)
    sep = np.abs(a[:, None] - a[None, :]) + 10 * np.eye(k)
    sigma = min(0.5, float(sep.min()))

    def basis(x):
        return np.exp(-np.abs(x[:, None] - a[None, :]) ** 2 / sigma ** 2) * (1 - np.abs(x[:, None]) ** 2)

    G = basis(a)
    c = np.linalg.solve(G + 1e-12 * np.eye(k), q - a)
    out = z.copy()
    chunk = 200000
    for s in range(0, len(z), chunk):
        out[s:s + chunk] = z[s:s + chunk] + basis(z[s:s + chunk]) @ c
    out = np.column_stack([out.real, out.imag])
    return L.pin(out, targets)


def landmark_map(uv, F, b, bc, method="teichmuller", callback=None, **options):
    """The extremal (Teichmueller) or harmonic map of the disk with `f(b) = bc`.

    Runs :func:`iter_landmark_map` to the end; `callback(state)` is called after every
    round. Options are those of :func:`iter_landmark_map`.

    Returns
    -------
    LandmarkMap
    """
    return run_generator(iter_landmark_map(uv, F, b, bc, method=method, **options), callback)
