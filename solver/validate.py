"""Coerce and validate a disk-topology triangle mesh.

Every check is vectorised (sorting and ``np.unique`` on edge keys, one sparse
connected-components pass for vertex fans and one for pieces), so a 300K-face mesh is
checked in a fraction of a second.
"""

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .errors import MeshError
from .tolerances import MAX_COORDINATE, MIN_EXTENT, ZERO_AREA_REL



def validate_mesh(V, F):
    """Coerce a mesh to standard arrays and check it is a single topological disk.

    Parameters
    ----------
    V : (n,3) or (n,2) array_like of float
        Vertex positions; planar (n,2) input is padded with z = 0.
    F : (m,3) array_like of int
        Triangles (integer-valued floats are accepted).

    Returns
    -------
    V : (n,3) float64
    F : (m,3) int64

    Raises
    ------
    MeshError
        On the first problem found, in this order: array shapes, non-finite coordinates,
        indices out of range, faces using a vertex twice, repeated faces, zero-area faces,
        unreferenced vertices, non-manifold edges, inconsistent orientation, non-manifold
        vertices, several connected pieces, no boundary (closed), several boundary loops,
        Euler characteristic other than 1. The message names the offending vertex, face,
        edge or sizes. Vertices that touch a single triangle are valid.
    """
    V, F = coerce_mesh(V, F)
    n, m = len(V), len(F)

    bad = np.flatnonzero((F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0]))
    if len(bad):
        f = int(bad[0])
        raise MeshError(f"face {f} {tuple(F[f].tolist())} uses a vertex twice")

    F0, F1, F2 = F[:, 0], F[:, 1], F[:, 2]
    lo = np.minimum(np.minimum(F0, F1), F2)
    hi = np.maximum(np.maximum(F0, F1), F2)
    if n < 2**21:  # one int64 key per vertex set
        fkey = (lo * n + (F0 + F1 + F2 - lo - hi)) * n + hi
        sf = np.sort(fkey)
        has_dup = bool(np.any(sf[1:] == sf[:-1]))
    else:
        has_dup = True  # decided exactly below
    if has_dup:
        S = np.sort(F, axis=1)
        order = np.lexsort((S[:, 2], S[:, 1], S[:, 0]))
        So = S[order]
        dup = np.flatnonzero((So[1:] == So[:-1]).all(axis=1))
        if len(dup):
            a, b = sorted((int(order[dup[0]]), int(order[dup[0] + 1])))
            raise MeshError(
                f"faces {a} and {b} are the same triangle (vertices {tuple(F[a].tolist())}); "
                "remove the repeated face"
            )

    diag2 = float(np.sum((V.max(axis=0) - V.min(axis=0)) ** 2))
    X, Y, Z = V[:, 0].copy(), V[:, 1].copy(), V[:, 2].copy()  # contiguous gathers
    x0, y0, z0 = X[F0], Y[F0], Z[F0]
    ux, uy, uz = X[F1] - x0, Y[F1] - y0, Z[F1] - z0
    vx, vy, vz = X[F2] - x0, Y[F2] - y0, Z[F2] - z0
    cx = uy * vz - uz * vy
    cy = uz * vx - ux * vz
    cz = ux * vy - uy * vx
    area = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)
    bad = np.flatnonzero(area <= ZERO_AREA_REL * diag2)
    if len(bad):
        f = int(bad[0])
        raise MeshError(
            f"face {f} {tuple(F[f].tolist())} has zero area ({area[f]:.3g}; "
            f"{len(bad)} such faces)"
        )

    require_referenced(F, n)

    # Half-edges h = 3*f + i run from F[f, i] to F[f, (i+1) % 3]. One sort of the
    # undirected edge keys finds non-manifold edges, orientation clashes, twins and
    # boundary edges.
    tail = F.ravel()
    head = F[:, [1, 2, 0]].ravel()
    ukey = np.minimum(tail, head) * n + np.maximum(tail, head)
    order = np.argsort(ukey)
    su = ukey[order]
    bad = np.flatnonzero(su[2:] == su[:-2])
    if len(bad):
        k = int(su[bad[0]])
        count = int(np.sum(su == k))
        n_bad = len(np.unique(su[bad]))
        raise MeshError(
            f"edge ({k // n}, {k % n}) is shared by {count} faces "
            f"(non-manifold edge; {n_bad} such edges)"
        )
    pair = np.flatnonzero(su[1:] == su[:-1])
    h1, h2 = order[pair], order[pair + 1]
    bad = np.flatnonzero(tail[h1] == tail[h2])
    if len(bad):
        a, b = sorted((int(h1[bad[0]]), int(h2[bad[0]])))
        raise MeshError(
            f"faces {a // 3} and {b // 3} both use edge ({int(tail[a])}, {int(head[a])}) "
            f"in the same direction (inconsistent orientation; flip one of them; "
            f"{len(bad)} such edges)"
        )

    # Vertex fans. Around a vertex, faces joined through shared (interior) edges form
    # paths (open fans) and cycles (closed fans); a manifold vertex has exactly one.
    # Open fans per vertex = faces at it - interior edges at it (each path has one more
    # face than edges), which is cheap; a second *closed* fan is found by the full
    # corner-graph check, run whenever a later topological check fails (a vertex pinch
    # inside one piece always lowers the Euler characteristic below 1).
    faces_at = np.bincount(tail, minlength=n)
    inner_at = np.bincount(tail[h1], minlength=n) + np.bincount(head[h1], minlength=n)
    open_fans = faces_at - inner_at
    if np.any(open_fans > 1):
        _raise_if_non_manifold_vertex(n, m, tail, h1, h2)

    # With manifold vertices, pieces joined through faces' shared edges are the pieces.
    # Face adjacency as CSR directly: row f lists the faces across its 3 edges (itself
    # across a boundary edge).
    nbr = np.arange(3 * m, dtype=np.int64) // 3
    nbr[h1] = h2 // 3
    nbr[h2] = h1 // 3
    A = sp.csr_matrix((np.ones(3 * m), nbr, np.arange(0, 3 * m + 1, 3)), shape=(m, m))
    npieces, plab = connected_components(A, directed=False)
    if npieces > 1:
        _raise_if_non_manifold_vertex(n, m, tail, h1, h2)
        fsize = np.sort(np.bincount(plab, minlength=npieces))[::-1]
        shown = ", ".join(str(int(s)) for s in fsize[:8]) + (", ..." if npieces > 8 else "")
        raise MeshError(
            f"mesh has {npieces} connected pieces (sizes {shown} faces); keep one piece"
        )

    # Boundary: half-edges without a twin. Every boundary vertex now has one boundary
    # edge in and one out, so the loops are the cycles of that permutation (same
    # message as solver.boundary_loop.boundary_loop, computed without a Python walk).
    lone = np.ones(3 * m, dtype=bool)
    lone[h1] = False
    lone[h2] = False
    bt, bh = tail[lone], head[lone]
    if len(bt) == 0:
        _raise_if_non_manifold_vertex(n, m, tail, h1, h2)
        raise MeshError("mesh is closed (it has no boundary); cut it open to a disk")
    verts, idx = np.unique(np.concatenate([bt, bh]), return_inverse=True)
    k = len(bt)
    B = sp.csr_matrix((np.ones(k, np.int8), (idx[:k], idx[k:])), shape=(len(verts),) * 2)
    nloops, llab = connected_components(B, directed=False)
    if nloops > 1:
        _raise_if_non_manifold_vertex(n, m, tail, h1, h2)
        sizes = ", ".join(str(int(s)) for s in np.sort(np.bincount(llab))[::-1])
        raise MeshError(
            f"mesh has {nloops} boundary loops (sizes {sizes}); fill the holes or cut it to a disk"
        )

    n_edges = 3 * m - len(pair)
    chi = n - n_edges + m
    if chi != 1:
        _raise_if_non_manifold_vertex(n, m, tail, h1, h2)
        raise MeshError(
            f"mesh has Euler characteristic {chi} (V - E + F = {n} - {n_edges} + {m}), "
            f"expected 1 for a disk: it has {(1 - chi) // 2} handle(s); cut them open"
        )
    return V, F


def _raise_if_non_manifold_vertex(n, m, tail, h1, h2):
    """Raise MeshError naming a vertex whose faces form more than one fan.

    Corners are joined across the interior edges through their vertex: twins
    h1 = (a->b) in face f and h2 = (b->a) in face g join corner h1 (f at a) with corner
    next(h2) (g at a), and corner next(h1) (f at b) with corner h2. A manifold vertex's
    corners form one connected group.
    """
    nh1 = h1 - h1 % 3 + (h1 % 3 + 1) % 3
    nh2 = h2 - h2 % 3 + (h2 % 3 + 1) % 3
    rows = np.concatenate([h1, nh1])
    cols = np.concatenate([nh2, h2])
    G = sp.csr_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(3 * m, 3 * m))
    nfan, lab = connected_components(G, directed=False)
    rep = np.zeros(nfan, dtype=np.int64)
    rep[lab] = tail  # corner c sits at vertex tail[c]
    fans = np.bincount(rep, minlength=n)
    bad = np.flatnonzero(fans > 1)
    if len(bad):
        v = int(bad[0])
        raise MeshError(
            f"vertex {v} is non-manifold: its faces form {int(fans[v])} separate fans "
            f"(e.g. two cones touching at a point; {len(bad)} such vertices)"
        )


def coerce_mesh(V, F, *, planar=False):
    """Coerce a triangle mesh to standard arrays, checking what every stage relies on.

    The one coercer of the solver: :func:`validate_mesh` starts with it, and the stages
    that take a mesh as it comes (the disk conformal map, the disk-level solvers, point
    location) call it themselves.

    Parameters
    ----------
    V : (n,3) or (n,2) array_like of float
        Vertex positions; (n,2) input is padded with z = 0 unless ``planar``.
    F : (m,3) array_like of int
        Triangles (integer-valued floats are accepted, booleans are not).
    planar : bool
        A planar mesh (a disk map ``uv``): V must be (n,2) and stays so.

    Returns
    -------
    V : (n,3) float64, or (n,2) with ``planar``
    F : (m,3) int64
        Both C-contiguous copies.

    Raises
    ------
    MeshError
        On the first problem, in this order: array shapes and types (boolean arrays and
        non-integral face indices refused), fewer than 3 vertices, no faces, non-finite
        coordinates, coordinates too large or a mesh too small for float64 areas,
        indices out of range.
    """
    name, shape = ("uv", "(n,2)") if planar else ("V", "(n,3)")
    try:
        V = np.asarray(V)
    except Exception as e:
        raise MeshError(f"{name} must be an {shape} array of float, got {type(V).__name__} ({e})") from None
    if V.ndim != 2 or V.shape[1] not in ((2,) if planar else (2, 3)):
        raise MeshError(f"{name} must be {shape} float, got shape {V.shape}")
    if V.dtype.kind not in "fiu":
        raise MeshError(f"{name} must be {shape} float, got dtype {V.dtype}")
    if len(V) < 3:
        raise MeshError(f"mesh needs at least 3 vertices, got {len(V)}")
    V = V.astype(np.float64)
    if V.shape[1] == 2 and not planar:
        V = np.column_stack([V, np.zeros(len(V))])
    V = np.ascontiguousarray(V)
    F = _coerce_faces(F)
    n = len(V)
    bad = np.flatnonzero(~np.isfinite(V).all(axis=1))
    if len(bad):
        i = int(bad[0])
        raise MeshError(
            f"vertex {i} has a non-finite coordinate {tuple(V[i].tolist())} "
            f"({len(bad)} such vertices)"
        )
    _check_scale(V)
    if F.min() < 0 or F.max() >= n:
        bad = np.flatnonzero(((F < 0) | (F >= n)).any(axis=1))
        f = int(bad[0])
        j = int(F[f][(F[f] < 0) | (F[f] >= n)][0])
        raise MeshError(
            f"face {f} {tuple(F[f].tolist())} has vertex index {j} out of range "
            f"(the mesh has {n} vertices, 0-based)"
        )
    return V, F


def _coerce_faces(F):
    try:
        F = np.asarray(F)
    except Exception as e:
        raise MeshError(f"F must be an (m,3) array of int, got {type(F).__name__} ({e})") from None
    if F.ndim != 2 or F.shape[1] != 3:
        raise MeshError(f"F must be (m,3) int, got shape {F.shape}")
    if len(F) == 0:
        raise MeshError("mesh has no faces")
    if F.dtype.kind == "f":
        if not np.all(np.isfinite(F)) or np.any(F != np.round(F)):
            bad = np.flatnonzero(~(np.isfinite(F) & (F == np.round(F))).all(axis=1))
            raise MeshError(f"F must be (m,3) int, face {int(bad[0])} is {tuple(F[bad[0]].tolist())}"
                            " (vertex indices are whole numbers)")
        if np.abs(F).max() >= 2.0 ** 62:  # would not survive the cast to int64
            f = int(np.flatnonzero((np.abs(F) >= 2.0 ** 62).any(axis=1))[0])
            raise MeshError(f"face {f} {tuple(F[f].tolist())} has a vertex index out of range")
    elif F.dtype.kind not in "iu":
        raise MeshError(f"F must be (m,3) int, got dtype {F.dtype}")
    elif F.dtype.kind == "u" and F.max() >= 2 ** 62:
        f = int(np.flatnonzero((F >= 2 ** 62).any(axis=1))[0])
        raise MeshError(f"face {f} {tuple(F[f].tolist())} has a vertex index out of range")
    return np.ascontiguousarray(F.astype(np.int64))


def _check_scale(V):
    """Coordinates whose lengths, areas and their squares fit in float64 (one clear line,
    instead of overflow warnings and a "zero area" that is not)."""
    big = float(np.abs(V).max())
    if big > MAX_COORDINATE:
        i = int(np.argmax(np.abs(V).max(axis=1)))
        raise MeshError(f"vertex {i} has coordinate {big:.3g}: too large to compute lengths and areas "
                        f"in float64 (at most {MAX_COORDINATE:.0e}); scale the mesh down")
    size = float(np.max(V.max(axis=0) - V.min(axis=0)))
    if 0 < size < MIN_EXTENT:
        raise MeshError(f"the mesh is {size:.3g} across: too small to compute areas in float64 (at "
                        f"least {MIN_EXTENT:.0e}); scale the mesh up")


def require_referenced(F, n):
    """Raise MeshError unless every one of the ``n`` vertices belongs to a face of ``F``."""
    bad = np.flatnonzero(np.bincount(F.ravel(), minlength=n) == 0)
    if len(bad):
        raise MeshError(
            f"mesh has {len(bad)} unreferenced vertices (first: vertex {int(bad[0])}); "
            "remove vertices that belong to no face"
        )
