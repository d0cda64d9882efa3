"""Plain helpers the tests share: the shared data folder, loaders for its meshes and
landmarks, and a small generated planar disk mesh.

Import them in a test module (``from helpers import disk_mesh, DATA``); pytest puts this
folder on ``sys.path``. The fixtures and the session setup are in ``conftest.py``.
"""

import json
from functools import lru_cache
from types import SimpleNamespace
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
#: ../shared/data relative to the repository root (never copied into the repo).
DATA = REPO.parent / "shared" / "data"


def require_data():
    """Skip the calling test cleanly when ../shared/data is not there."""
    if not DATA.is_dir():
        pytest.skip(f"shared test data not found at {DATA}")
    return DATA


#: Shared meshes left as their sources ship them (several pieces, openings; the data
#: folder's README says which): every other shared mesh is converted to one disk.
NOT_DISKS = ("heads/", "mediapipe/face_model_with_iris.obj")


def shared_mesh_paths(kind="any"):
    """Mesh files (.obj, .ply) under ../shared/data, sorted; [] if the folder is missing.

    Parameters
    ----------
    kind : {'any', 'disk', 'other'}
        Every mesh, only the disk-topology ones, or only those that are not disks
        (:data:`NOT_DISKS`).
    """
    if not DATA.is_dir():
        return []
    paths = sorted(p for p in DATA.rglob("*") if p.suffix.lower() in (".obj", ".ply"))
    if kind == "any":
        return paths
    if kind not in ("disk", "other"):
        raise ValueError(f"kind must be 'any', 'disk' or 'other', got {kind!r}")
    return [p for p in paths if is_disk_mesh(p) == (kind == "disk")]


def is_disk_mesh(path):
    """Whether a shared mesh is one of the disk-topology ones (not in :data:`NOT_DISKS`)."""
    rel = Path(path).relative_to(DATA).as_posix()
    return not any(rel == d or (d.endswith("/") and rel.startswith(d)) for d in NOT_DISKS)


def shared_landmark_paths(kind="any"):
    """``<mesh>.landmarks.json`` files under ../shared/data (beside their mesh), sorted;
    ``kind`` as in :func:`shared_mesh_paths`, of the mesh each belongs to."""
    if not DATA.is_dir():
        return []
    paths = sorted(DATA.rglob("*.landmarks.json"))
    if kind == "any":
        return paths
    return [p for p in paths if is_disk_mesh(mesh_of_landmarks(p)) == (kind == "disk")]


def mesh_of_landmarks(path):
    """The mesh file a ``<mesh>.landmarks.json`` belongs to."""
    path = Path(path)
    stem = path.name[: -len(".landmarks.json")]
    for ext in (".obj", ".ply"):
        p = path.with_name(stem + ext)
        if p.exists():
            return p
    raise FileNotFoundError(f"no mesh beside {path}")


def data_id(path):
    """Short test id for a shared file: its path relative to ../shared/data."""
    return str(Path(path).relative_to(DATA))


@lru_cache(maxsize=None)
def _read_cached(path):
    from solver.io.read_mesh import read_mesh

    return read_mesh(path)


def shared_mesh(rel):
    """A shared mesh as a ``solver.io.read_mesh.Mesh`` (cached; do not modify its arrays).

    Parameters
    ----------
    rel : str
        Path relative to ../shared/data, e.g. ``"ict/ict_neutral_face.obj"``.
    """
    require_data()
    return _read_cached(str(DATA / rel))


def shared_landmarks(rel):
    """The landmarks ``{name: vertex id}`` stored beside a shared mesh (``<mesh>.landmarks.json``)."""
    require_data()
    p = (DATA / rel).with_suffix("")
    return json.loads(p.with_name(p.name + ".landmarks.json").read_text())


def landmarks7():
    """``../shared/data/landmarks7.json``: ``{set description: {name: vertex id}}`` (plus a 'convention' key)."""
    require_data()
    return json.loads((DATA / "landmarks7.json").read_text())


#: Four landmarks on interior vertices of ``disk_mesh(5)`` (rings 0 to 3), for the
#: command-line tests' landmark files.
GOOD_LM = {"a": 0, "b": 4, "c": 15, "d": 27}


def disk_mesh(n_rings=4, radius=1.0, z=None, jitter=0.0, seed=0):
    """A planar hexagonal disk: a centre vertex and rings of 6r vertices.

    Parameters
    ----------
    n_rings : int
        Number of rings R >= 1: n = 1 + 3R(R+1) vertices, m = 6R^2 triangles, boundary
        loop of 6R vertices (ring R).
    radius : float
        Circumradius of the outer hexagon.
    z : callable or None
        ``z(x, y) -> (n,)`` height field to bend the disk into 3D (None: z = 0).
    jitter : float
        Interior vertices are moved by up to ``jitter`` times the ring spacing (uniform,
        seeded); 0 keeps the exact lattice. Keep below about 0.3 to stay fold-free.
    seed : int

    Returns
    -------
    V : (n,3) float64
        Vertex 0 is the centre; ring r occupies ids 1 + 3r(r-1) ... 3r(r+1), counter-clockwise.
    F : (m,3) int64
        Positively oriented (counter-clockwise seen from +z).
    """
    R = int(n_rings)
    if R < 1:
        raise ValueError("n_rings must be >= 1")
    corners = np.exp(1j * np.pi / 3 * np.arange(7))
    pts = [np.zeros(1, complex)]
    for r in range(1, R + 1):
        t = np.arange(6 * r)
        s, j = t // r, t % r
        pts.append(r * corners[s] + j * (corners[s + 1] - corners[s]))
    P = np.concatenate(pts) * (radius / R)

    def idx(r, t):
        if r == 0:
            return np.zeros_like(t)
        return 1 + 3 * r * (r - 1) + t % (6 * r)

    tris = []
    for r in range(1, R + 1):
        for s in range(6):
            j = np.arange(r)
            tris.append(np.stack([idx(r, s * r + j), idx(r, s * r + j + 1), idx(r - 1, s * (r - 1) + j)], 1))
            if r > 1:
                j = np.arange(r - 1)
                tris.append(
                    np.stack([idx(r - 1, s * (r - 1) + j), idx(r, s * r + j + 1), idx(r - 1, s * (r - 1) + j + 1)], 1)
                )
    F = np.concatenate(tris).astype(np.int64)
    if jitter:
        rng = np.random.default_rng(seed)
        interior = np.arange(len(P)) < 1 + 3 * R * (R - 1)
        P = P + interior * jitter * (radius / R) * rng.uniform(0, 1, len(P)) * np.exp(
            2j * np.pi * rng.uniform(0, 1, len(P))
        )
    V = np.column_stack([P.real, P.imag, np.zeros(len(P))])
    if z is not None:
        V[:, 2] = np.asarray(z(V[:, 0], V[:, 1]), dtype=np.float64)
    Z = P[F]
    signed = ((Z[:, 1] - Z[:, 0]).conjugate() * (Z[:, 2] - Z[:, 0])).imag
    F[signed < 0] = F[signed < 0][:, [0, 2, 1]]
    return V, F


def write_obj(path, V, F, uv=None, Fuv=None):
    """Write a plain OBJ (1-based indices; ``uv``/``Fuv`` for ``f v/vt`` corners)."""
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in np.asarray(V, float).reshape(-1, 3)]
    if uv is not None:
        lines += [f"vt {a:.17g} {b:.17g}" for a, b in np.asarray(uv, float)]
        lines += [
            "f " + " ".join(f"{v + 1}/{t + 1}" for v, t in zip(f, ft)) for f, ft in zip(F, Fuv)
        ]
    else:
        lines += ["f " + " ".join(str(int(v) + 1) for v in f) for f in F]
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def holed_disk(n_rings=8, holes=((-0.35, 0.2, 0.16), (0.35, 0.2, 0.16)), z=None, jitter=0.0, seed=0):
    """A :func:`disk_mesh` with round openings cut in it (faces whose centroid lies within
    ``(x, y, r)`` of a hole centre removed), vertices renumbered in their order.

    Returns
    -------
    V : (n,3) float64
    F : (m,3) int64
    old : (n,) int64
        The :func:`disk_mesh` vertex id of every vertex (to place landmarks).
    """
    V, F = disk_mesh(n_rings, z=z, jitter=jitter, seed=seed)
    c = V[F].mean(axis=1)
    keep = np.ones(len(F), dtype=bool)
    for x, y, r in holes:
        keep &= np.hypot(c[:, 0] - x, c[:, 1] - y) > r
    F = F[keep]
    old = np.unique(F)
    new = np.full(len(V), -1)
    new[old] = np.arange(len(old))
    return V[old], new[F], old


def sphere_mesh(subdivisions=2, radius=1.0, centre=(0.0, 0.0, 0.0)):
    """A closed triangulated sphere (a subdivided octahedron pushed onto the sphere),
    outward oriented: 4^s * 8 faces."""
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    for _ in range(subdivisions):
        edges = {}
        Vl = list(V)

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in edges:
                edges[key] = len(Vl)
                Vl.append((Vl[a] + Vl[b]) / 2)
            return edges[key]

        out = []
        for a, b, c in F:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            out += [[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]
        V, F = np.array(Vl), np.array(out)
    V = V / np.linalg.norm(V, axis=1, keepdims=True)
    return V * radius + np.asarray(centre, float), F.astype(np.int64)


# ---------------------------------------------------------------- a modal run without a window


class FakeTimer:
    """What ``event_timer_add`` returns."""


class FakeWindowManager:
    """The window manager calls of a modal operator, recorded."""

    def __init__(self):
        self.added, self.removed, self.progress, self.handlers = [], [], [], []

    def event_timer_add(self, step, window=None):
        t = FakeTimer()
        self.added.append(t)
        return t

    def event_timer_remove(self, timer):
        self.removed.append(timer)

    def progress_begin(self, lo, hi):
        self.progress.append(("begin", lo, hi))

    def progress_update(self, value):
        self.progress.append(("update", value))

    def progress_end(self):
        self.progress.append(("end",))

    def modal_handler_add(self, op):
        self.handlers.append(op)
        return True


class FakeWorkspace:
    """The status bar, recorded (``texts``)."""

    def __init__(self):
        self.texts = []

    def status_text_set(self, text):
        self.texts.append(text)


def fake_modal_run(bpy, runner, props, **class_attrs):
    """An operator of the add-on's ``runner`` class (``RegisterRunner``, ``TransferRunner``)
    with the properties ``props`` and its reports in ``op.reports``, and a context whose
    window manager and workspace record what a modal run does: ``(op, ctx)``, to drive
    ``start_modal`` and ``modal`` by hand."""

    def report(self, kind, message):
        self.reports.append((set(kind), message))

    op = type("FakeOperator", (runner,), {"report": report, **class_attrs})()
    for k, v in props.items():
        setattr(op, k, v)
    op.reports = []
    ctx = SimpleNamespace(window_manager=FakeWindowManager(), window=object(), workspace=FakeWorkspace(),
                          scene=bpy.context.scene, preferences=bpy.context.preferences,
                          active_object=None, selected_objects=[])
    return op, ctx
