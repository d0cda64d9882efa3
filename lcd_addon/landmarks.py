"""Landmarks stored as vertex groups: naming, status, reading, creating and mirroring.

A landmark is a vertex group whose name starts with a prefix (default ``LM_``); the rest of
the name is the landmark's name, matched between source and target. A group with one vertex
is that vertex; a group with several weighted vertices is their weighted average, snapped to
a point inside a face by ``solver.landmarks.landmark_from_weights``.
"""

import re
from typing import NamedTuple

import numpy as np

from . import mesh_data
from .errors import AddonError

DEFAULT_PREFIX = "LM_"

_SEPARATORS = re.compile(r"([_.\-\s]+)")
_SIDE_WORDS = {"right": "left", "left": "right"}
_SIDE_LETTERS = {"R": "L", "L": "R", "r": "l", "l": "r"}


def _same_case(word, like):
    if like.isupper():
        return word.upper()
    if like[:1].isupper():
        return word.capitalize()
    return word


def flip_side_name(name):
    """The name of the mirrored landmark, or None when the name has no side.

    Swaps the words ``right``/``left`` (any case, as separate words) and the single letters
    ``R``/``L`` when they are the first or last word: ``right_eye_outer`` <->
    ``left_eye_outer``, ``eye_R`` <-> ``eye_L``, ``Eye.L`` <-> ``Eye.R``, ``L_brow`` <-> ``R_brow``.
    Separators are ``_``, ``.``, ``-`` and spaces.
    """
    parts = _SEPARATORS.split(name)
    words = [i for i in range(0, len(parts), 2) if parts[i]]
    changed = False
    for i in words:
        low = parts[i].lower()
        if low in _SIDE_WORDS:
            parts[i] = _same_case(_SIDE_WORDS[low], parts[i])
            changed = True
        elif parts[i] in _SIDE_LETTERS and (i == words[0] or i == words[-1]) and len(words) > 1:
            parts[i] = _SIDE_LETTERS[parts[i]]
            changed = True
    return "".join(parts) if changed else None


def landmark_groups(obj, prefix=DEFAULT_PREFIX):
    """Landmark name -> vertex group name for the object's groups starting with ``prefix``."""
    if obj is None or obj.type != "MESH" or not prefix:
        return {}
    n = len(prefix)
    return {g.name[n:]: g.name for g in obj.vertex_groups
            if g.name.startswith(prefix) and len(g.name) > n}


class LandmarkStatus(NamedTuple):
    """Which landmarks pair up between two meshes and within each mesh (left/right)."""

    matched: list
    source_only: list
    target_only: list
    unpaired_source: list   # has a side, but its mirrored partner is not on the source
    unpaired_target: list


def _unpaired(names):
    return sorted(n for n in names if (p := flip_side_name(n)) is not None and p not in names)


def landmark_status(source, target, prefix=DEFAULT_PREFIX):
    """Compare the landmark sets of two objects (either may be None)."""
    s = set(landmark_groups(source, prefix))
    t = set(landmark_groups(target, prefix))
    return LandmarkStatus(sorted(s & t), sorted(s - t), sorted(t - s), _unpaired(s), _unpaired(t))


def read_landmarks(obj, V, F, landmark_from_weights, prefix=DEFAULT_PREFIX, names=None):
    """Read the object's landmark groups as solver landmarks.

    Parameters
    ----------
    obj : bpy.types.Object
    V : (n,3) float64
        Vertex positions in the frame the solver gets (weighted groups are averaged there).
    F : (m,3) int64
        The triangles the solver gets; a FacePoint's face indexes these.
    landmark_from_weights : callable
        ``solver.landmarks.landmark_from_weights(V, F, ids, weights) -> int | FacePoint``.
    names : iterable of str, optional
        Only these landmarks (default: all).

    Returns
    -------
    dict[str, int | FacePoint]
    """
    groups = landmark_groups(obj, prefix)
    if names is not None:
        groups = {k: groups[k] for k in names}
    index = {k: obj.vertex_groups[g].index for k, g in groups.items()}
    members = mesh_data.vertex_group_members(obj, index.values())
    out = {}
    for name, gi in index.items():
        ids, w = members[gi]
        keep = w > 0
        ids, w = ids[keep], w[keep]
        if len(ids) == 0:
            raise AddonError(f"landmark group '{groups[name]}' on '{obj.name}' has no vertex "
                             f"with weight > 0; assign a vertex to it or delete it")
        if len(ids) == 1:
            out[name] = int(ids[0])
        else:
            out[name] = landmark_from_weights(V, F, ids, w)
    return out


def landmark_vertices(obj, group_name):
    """The member vertex ids (j,) of the vertex group ``group_name``, or None when the object
    has no such group (in Edit Mode, call ``obj.update_from_editmode()`` first)."""
    group = obj.vertex_groups.get(group_name)
    if group is None:
        return None
    ids, w = mesh_data.vertex_group_members(obj, [group.index])[group.index]
    return ids[w > 0]


def set_landmark(obj, name, ids, weights=None, prefix=DEFAULT_PREFIX):
    """Create or replace the landmark group ``prefix + name`` (Object Mode).

    ids : (j,) int vertex ids; weights : (j,) float in (0,1], default all 1.
    """
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    weights = np.ones(len(ids)) if weights is None else np.asarray(weights, float).reshape(-1)
    n = len(obj.data.vertices)
    if len(ids) == 0 or len(weights) != len(ids):
        raise AddonError(f"landmark '{name}': need one weight per vertex, got {len(ids)} "
                         f"vertices and {len(weights)} weights")
    if ids.min() < 0 or ids.max() >= n:
        raise AddonError(f"landmark '{name}': vertex id out of range 0..{n - 1}: "
                         f"{int(ids.min() if ids.min() < 0 else ids.max())}")
    group_name = prefix + name
    old = obj.vertex_groups.get(group_name)
    if old is not None:
        obj.vertex_groups.remove(old)
    group = obj.vertex_groups.new(name=group_name)
    for w in np.unique(weights):
        group.add(ids[weights == w].tolist(), float(w), "REPLACE")
    return group


def set_landmark_edit_mode(obj, name, ids, weights, prefix=DEFAULT_PREFIX):
    """Like :func:`set_landmark` while the object is in Edit Mode (writes the edit mesh)."""
    import bmesh

    group_name = prefix + name
    old = obj.vertex_groups.get(group_name)
    if old is not None:
        obj.vertex_groups.remove(old)
    group = obj.vertex_groups.new(name=group_name)
    bm = bmesh.from_edit_mesh(obj.data)
    layer = bm.verts.layers.deform.verify()
    bm.verts.ensure_lookup_table()
    for i, w in zip(np.asarray(ids).tolist(), np.asarray(weights, float).tolist()):
        bm.verts[i][layer][group.index] = w
    bmesh.update_edit_mesh(obj.data, loop_triangles=False, destructive=False)
    return group


def selected_vertices(obj):
    """Selected vertex ids of a mesh object, in Object or Edit Mode.

    Returns
    -------
    (j,) int64
    """
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    return mesh_data.vertex_selection(obj.data)


def nearest_vertices(V, P, chunk=256):
    """Index of the vertex of V (n,3) nearest to each point of P (k,3)."""
    out = np.empty(len(P), dtype=np.int64)
    sq = np.einsum("ij,ij->i", V, V)
    for s in range(0, len(P), chunk):
        q = P[s:s + chunk]
        d = sq[None, :] - 2.0 * q @ V.T
        out[s:s + chunk] = np.argmin(d, axis=1)
    return out


def mirror_landmarks(obj, prefix=DEFAULT_PREFIX, side="MISSING"):
    """Mirror landmark groups across the object's local X = 0 plane.

    Every landmark whose name has a side (see :func:`flip_side_name`) gets a partner group
    with the flipped name, on the vertices nearest to its members mirrored (x -> -x), with
    the same weights.

    Parameters
    ----------
    side : {'MISSING', 'NEGATIVE_X', 'POSITIVE_X'}
        MISSING creates only partners that do not exist yet; NEGATIVE_X (POSITIVE_X) copies
        every sided landmark whose members lie on average at x < 0 (x > 0) to the other side,
        replacing partners that exist.

    Returns
    -------
    list[str]
        Names of the landmarks written.
    """
    if side not in ("MISSING", "NEGATIVE_X", "POSITIVE_X"):
        raise AddonError(f"side must be MISSING, NEGATIVE_X or POSITIVE_X, got {side!r}")
    groups = landmark_groups(obj, prefix)
    sided = {n: p for n in groups if (p := flip_side_name(n)) is not None}
    if not sided:
        return []
    V = mesh_data.vertex_positions(obj.data)
    members = mesh_data.vertex_group_members(
        obj, [obj.vertex_groups[groups[n]].index for n in sided])
    plan = []
    for name, partner in sorted(sided.items()):
        ids, w = members[obj.vertex_groups[groups[name]].index]
        if len(ids) == 0:
            continue
        cx = float(np.average(V[ids, 0], weights=np.maximum(w, 1e-12)))
        if side == "MISSING":
            if partner in groups:
                continue
        elif (side == "NEGATIVE_X") != (cx < 0):
            continue
        P = V[ids] * np.array([-1.0, 1.0, 1.0])
        near = nearest_vertices(V, P)
        # Two members landing on one vertex keep the larger weight.
        uniq, inv = np.unique(near, return_inverse=True)
        wmax = np.zeros(len(uniq))
        np.maximum.at(wmax, inv, w)
        plan.append((partner, uniq, wmax))
    for partner, ids, w in plan:
        set_landmark(obj, partner, ids, w, prefix)
    return [p for p, _, _ in plan]
