"""Landmark-matching extremal (Teichmueller) and harmonic maps of the unit disk onto itself.

The paper's Algorithm 1 with the points fixed in MATH.md: the boundary circle maps onto
the circle and slides freely, the constraints come from the `2n - 3` admissible quadratic
differentials of the punctured disk integrated exactly, the convex step is exact, and the
targets move in stages from the best-fitting Moebius map so that every stage stays
fold-free.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from .beltrami_coefficient import beltrami_coefficient, triangle_coordinates
from .boundary_loop import boundary_loop
from .convex_step import harmonic_step, teichmuller_dual, teichmuller_step
from .errors import LandmarkError, MeshError, SolveError
from .linear_beltrami_solver import LinearBeltramiSolver
from .moebius import fit_disk_moebius
from .quadratic_differentials import quadratic_differential_rows

METHODS = ("teichmuller", "harmonic")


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
        for the Teichmueller method), the discrete extremal dilatation's estimate.
    iterations : int
        Convex-step/Beltrami-solve rounds in all stages.
    history : list of dict
        One entry per round: stage, iteration, mu_max, mu_median, k, energy,
        landmark_error.
    seconds : dict
        'align', 'rows', 'convex', 'beltrami', 'total'.
    """

    w: np.ndarray
    mu: np.ndarray
    k: float
    iterations: int
    history: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)


def _landmark_parts(x):
    if hasattr(x, "face") and hasattr(x, "bary"):
        return int(x.face), np.asarray(x.bary, dtype=np.float64)
    if isinstance(x, (tuple, list)) and len(x) == 2 and np.ndim(x[1]) == 1:
        return int(x[0]), np.asarray(x[1], dtype=np.float64)
    if isinstance(x, (int, np.integer)):
        return int(x), None
    raise LandmarkError(f"landmark {x!r} is neither a vertex id nor a (face, bary) point")


def _insert_points(uv, F, b):
    """Make every landmark a vertex, splitting faces (or edges) at face points.

    Returns the refined mesh and the landmark vertex ids in it.
    """
    uv = np.asarray(uv, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n, m = len(uv), len(F)
    pts = list(uv)
    faces = [tuple(f) for f in F]
    parent = list(range(m))
    ids = []
    for j, x in enumerate(b):
        f, bary = _landmark_parts(x)
        if bary is None:
            if not 0 <= f < n:
                raise LandmarkError(f"landmark {j} is vertex {f} but the mesh has {n} vertices")
            ids.append(f)
            continue
        if not 0 <= f < m:
            raise LandmarkError(f"landmark {j} is in face {f} but the mesh has {m} faces")
        if bary.shape != (3,) or np.any(bary < -1e-12) or abs(bary.sum() - 1) > 1e-6:
            raise LandmarkError(f"landmark {j} has barycentric coordinates {bary.tolist()}; need 3 non-negative numbers summing to 1")
        bary = np.clip(bary, 0, None) / np.clip(bary, 0, None).sum()
        if bary.max() > 1 - 1e-9:
            ids.append(int(F[f][int(np.argmax(bary))]))
            continue
        x_pt = bary @ uv[F[f]]
        # locate the point among the current children of face f
        best, best_bc = None, None
        for c in [i for i, pf in enumerate(parent) if pf == f]:
            P = np.array([pts[v] for v in faces[c]])
            T = np.column_stack([P[1] - P[0], P[2] - P[0]])
            l12 = np.linalg.solve(T, x_pt - P[0])
            bc = np.r_[1 - l12.sum(), l12]
            if best_bc is None or bc.min() > best_bc.min():
                best, best_bc = c, bc
        vid = len(pts)
        pts.append(x_pt)
        ids.append(vid)
        a, bb, cc = faces[best]
        tiny = best_bc < 1e-9
        if not tiny.any():
            faces[best] = (a, bb, vid)
            faces.append((bb, cc, vid))
            faces.append((cc, a, vid))
            parent += [parent[best], parent[best]]
            continue
        # on an edge: split this face and its neighbour across that edge in two each
        k = int(np.argmax(tiny))
        tri = faces[best]
        e0, e1 = tri[(k + 1) % 3], tri[(k + 2) % 3]
        opp = tri[k]
        faces[best] = (opp, e0, vid)
        faces.append((e1, opp, vid))
        parent.append(parent[best])
        for c, t in enumerate(faces):
            if c != best and e1 in t and e0 in t and vid not in t:
                i1 = t.index(e1)
                if t[(i1 + 1) % 3] == e0:
                    o = t[(i1 + 2) % 3]
                    faces[c] = (e1, vid, o)
                    faces.append((vid, e0, o))
                    parent.append(parent[c])
                    break
    return np.array(pts), np.array(faces, dtype=np.int64), np.array(ids, dtype=np.int64)


def _check_inputs(uv, F, b, bc):
    uv = np.asarray(uv, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise MeshError(f"uv must be (n,2) float, got shape {uv.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise MeshError(f"F must be (m,3) int, got shape {F.shape}")
    if len(F) and (F.min() < 0 or F.max() >= len(uv)):
        raise MeshError(f"F has indices outside 0..{len(uv) - 1}")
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


def _signed_area2(W, F):
    Z = triangle_coordinates(W, F)
    return np.imag(np.conj(Z[:, 1] - Z[:, 0]) * (Z[:, 2] - Z[:, 0]))


def _fold_free(w, F, bnd):
    if np.any(_signed_area2(w, F) <= 0):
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
                      tol=2e-4, bound=0.9):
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

    Raises
    ------
    LandmarkError
        Landmarks on the boundary, coinciding, or targets outside the disk.
    SolveError
        If no fold-free map could be found.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    t_start = time.perf_counter()
    seconds = {"align": 0.0, "rows": 0.0, "convex": 0.0, "beltrami": 0.0}
    uv0, F0, bc = _check_inputs(uv, F, b, bc)
    n0 = len(uv0)
    uvw, Fw, lm = _insert_points(uv0, F0, b)
    bnd = boundary_loop(Fw)
    on_bnd = np.isin(lm, bnd)
    if on_bnd.any():
        j = int(np.argmax(on_bnd))
        raise LandmarkError(f"landmark {j} (vertex {int(lm[j])}) is on the boundary; landmarks must be interior")
    zs = uvw[:, 0] + 1j * uvw[:, 1]
    p = zs[lm]
    q = bc[:, 0] + 1j * bc[:, 1]
    _distinct(p, "landmarks")
    _distinct(q, "targets")

    t0 = time.perf_counter()
    M = fit_disk_moebius(p, q)
    f = M(zs)
    w = np.column_stack([f.real, f.imag])
    seconds["align"] += time.perf_counter() - t0
    history = []

    def result(w, k, its):
        w_out = w[:n0]
        mu_out = beltrami_coefficient(uv0, F0, w_out)
        seconds["total"] = time.perf_counter() - t_start
        return LandmarkMap(w=w_out, mu=mu_out, k=k, iterations=its, history=history, seconds=seconds)

    def lm_err(w):
        return float(np.max(np.abs(w[lm, 0] + 1j * w[lm, 1] - q)))

    if len(lm) == 1:
        mu = beltrami_coefficient(uvw, Fw, w)
        if not _fold_free(w, Fw, bnd):
            raise SolveError("the Moebius map folds the mesh; refine it")
        yield LandmarkMapState(1, 1, 0, float(np.abs(mu).max()), float(np.median(np.abs(mu))), lm_err(w), "moebius")
        return result(w, 0.0, 0)

    t0 = time.perf_counter()
    A = quadratic_differential_rows(uvw, Fw, p)
    seconds["rows"] += time.perf_counter() - t0
    solver = LinearBeltramiSolver(uvw, Fw)
    area = 0.5 * _signed_area2(uvw, Fw)

    dual = {"lam": None}

    def convex_step(mu, w):
        t0 = time.perf_counter()
        if method == "teichmuller" and convex == "dual":
            nu, dual["lam"] = teichmuller_dual(A, np.real(A @ mu), dual["lam"])
        elif method == "teichmuller":
            nu = teichmuller_step(A, mu, method=convex)
        else:
            Zw = triangle_coordinates(w, Fw)
            fz, _ = _affine(uvw, Fw, Zw)
            nu = harmonic_step(A, mu, np.abs(fz) ** 2 * area, bound=bound, method=convex)
        seconds["convex"] += time.perf_counter() - t0
        return nu

    def beltrami(nu, targets, w):
        t0 = time.perf_counter()
        w_new, _ = solver.slide_step(nu, lm, targets, w, bnd)
        seconds["beltrami"] += time.perf_counter() - t0
        return w_new

    p_aligned = f[lm]
    n_stages = _n_stages(p_aligned, q)
    its = 0
    k = 0.0
    s_done = 0.0  # fraction of the motion done
    stage = 0
    step = 1.0 / n_stages
    mu = beltrami_coefficient(uvw, Fw, w)
    while s_done < 1.0 - 1e-12:
        s_next = min(1.0, s_done + step)
        targets = np.column_stack([(p_aligned + s_next * (q - p_aligned)).real,
                                   (p_aligned + s_next * (q - p_aligned)).imag])
        # Carry the landmarks to the next targets with a smooth warp of the disk.
        w_try = _warp(w, lm, targets)
        if not _fold_free(w_try, Fw, bnd):
            step /= 2
            if step < 1e-4:
                raise SolveError("could not move the landmarks without folding the map, even in 10000 stages")
            continue
        stage += 1
        w = w_try
        s_done = s_next
        last = s_done >= 1.0 - 1e-12
        n_est = stage + int(np.ceil((1.0 - s_done) / step - 1e-9))
        rounds = max_iterations if last else 2
        best = None
        recent = []
        for it in range(1, rounds + 1):
            mu = beltrami_coefficient(uvw, Fw, w)
            nu = convex_step(mu, w)
            if method == "harmonic":
                # the energy step is a fixed-point iteration in f_z: halve the update
                nu = mu + 0.5 * (nu - mu)
            w_new = beltrami(nu, targets, w)
            if not _fold_free(w_new, Fw, bnd):
                # damp the update towards the current coefficient
                ok = False
                for damp in (0.5, 0.25, 0.125):
                    w_new = beltrami(mu + damp * (nu - mu), targets, w)
                    if _fold_free(w_new, Fw, bnd):
                        ok = True
                        break
                if not ok:
                    break
            w = w_new
            its += 1
            k = float(np.abs(nu).max())
            mu = beltrami_coefficient(uvw, Fw, w)
            amu = np.abs(mu)
            rec = dict(stage=stage, iteration=it, mu_max=float(amu.max()), mu_median=float(np.median(amu)),
                       k=k, energy=_energy(uvw, Fw, w, area), landmark_error=lm_err(w))
            history.append(rec)
            yield LandmarkMapState(stage, n_est, it, rec["mu_max"], rec["mu_median"], rec["landmark_error"],
                                   energy=rec["energy"])
            if last:
                score = rec["mu_max"] if method == "teichmuller" else rec["energy"]
                if best is None or score < best[0]:
                    best = (score, w.copy(), k)
                recent.append((rec["mu_median"], k) if method == "teichmuller" else (rec["energy"],))
                if len(recent) >= 3:
                    r3 = np.array(recent[-3:])
                    change = np.abs(np.diff(r3, axis=0)) / np.maximum(np.abs(r3[1:]), 1e-12)
                    if np.all(change <= tol):
                        break
        if last and best is not None:
            w, k = best[1], best[2]
        if step < 1.0 / n_stages:
            step = min(1.0 / n_stages, 2 * step)

    w = _finish(w, uvw, Fw, lm, q, bnd)
    if not _fold_free(w, Fw, bnd) or not _fold_free(w[:n0], F0, boundary_loop(F0)):
        raise SolveError("the final map folds; the mesh may be too coarse around the landmarks")
    return result(w, k, its)


def _energy(uv, F, w, area):
    """Harmonic energy `sum_t (|f_z|^2 + |f_zbar|^2) area_t` of the PL map `w`."""
    a, b = _affine(uv, F, triangle_coordinates(w, F))
    return float(np.sum((np.abs(a) ** 2 + np.abs(b) ** 2) * area))


def _warp(w, lm, targets):
    """Compose the map with a smooth deformation of the disk taking its landmark images to
    `targets` exactly: Gaussian bumps centred on the landmarks, damped by `1 - |w|^2` so
    that the circle stays fixed. (A Dirichlet solve would instead pull single vertices and
    fold their fans on fine meshes.)"""
    z = w[:, 0] + 1j * w[:, 1]
    a = z[lm]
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
    out[lm] = q
    return np.column_stack([out.real, out.imag])


def _affine(uv, F, Zw):
    from .beltrami_coefficient import affine_coefficients

    return affine_coefficients(triangle_coordinates(uv, F), Zw)


def _finish(w, uv, F, lm, q, bnd):
    w = w.copy()
    w[lm, 0], w[lm, 1] = q.real, q.imag
    r = np.linalg.norm(w[bnd], axis=1, keepdims=True)
    w[bnd] = w[bnd] / r
    return w


def landmark_map(uv, F, b, bc, method="teichmuller", callback=None, **options):
    """The extremal (Teichmueller) or harmonic map of the disk with `f(b) = bc`.

    Runs :func:`iter_landmark_map` to the end; `callback(state)` is called after every
    round. Options are those of :func:`iter_landmark_map`.

    Returns
    -------
    LandmarkMap
    """
    gen = iter_landmark_map(uv, F, b, bc, method=method, **options)
    while True:
        try:
            state = next(gen)
        except StopIteration as stop:
            return stop.value
        if callback is not None:
            callback(state)
