"""What a mesh is (pieces, openings, which loop is outer) before a run, and what a run did
with it, as lines for the panel.

The description before a run reads the mesh once per change of its element counts or
landmark groups (:func:`mesh_lines` caches by them): the panel is drawn many times a
second, the topology pass takes about 0.1 s on a 50K-triangle head.
"""

import numpy as np

from . import landmarks, mesh_data
from .properties import OUTER_GROUP

_cache = {}


def _key(obj, prefix):
    me = obj.data
    groups = tuple(sorted(g.name for g in obj.vertex_groups))
    return (obj.name, me.name, len(me.vertices), len(me.loops), len(me.polygons), prefix, groups)


def mesh_lines(obj, prefix=landmarks.DEFAULT_PREFIX):
    """Lines describing ``obj``'s mesh as the solver will take it (cached)."""
    if obj is None or obj.type != "MESH" or len(obj.data.polygons) == 0:
        return []
    key = _key(obj, prefix)
    if key not in _cache:
        if len(_cache) > 16:
            _cache.clear()
        _cache[key] = _describe(obj, prefix)
    return _cache[key]


def _describe(obj, prefix):
    from ..solver import what_it_is

    me = obj.data
    V = mesh_data.vertex_positions(me)
    F = mesh_data.loop_triangles(me).F
    groups = landmarks.landmark_groups(obj, prefix)
    idx = [obj.vertex_groups[g].index for g in groups.values()]
    members = mesh_data.vertex_group_members(obj, idx) if idx else {}
    lm = [int(ids[0]) for ids, _w in members.values() if len(ids)]
    info = what_it_is(V, F, lm, mesh_data.group_vertex(obj, OUTER_GROUP))
    return describe_lines(info, bool(lm))


def describe_lines(info, have_landmarks):
    """The panel's lines for :func:`solver.pieces.what_it_is`'s answer."""
    which = "with the landmarks" if have_landmarks else "largest"
    lines = []
    if info["pieces"] > 1:
        lines.append(f"{info['pieces']} pieces: piece {info['piece']} ({which}, {info['faces']} "
                     f"triangles) registered, {info['carried']} carried ({info['carried_faces']})")
    else:
        lines.append(f"1 piece, {info['faces']} triangles")
    loops = info["loops"]
    if info["genus"] is None:
        lines.append("not a manifold: it will be refused")
    elif info["genus"] > 0:
        lines.append(f"{info['genus']} handle(s): it will be refused")
    elif not loops:
        lines.append("closed: opened far from the landmarks")
    else:
        k = info["outer"]
        outer = loops[k]
        lines.append(f"outer loop (the circle): {outer[0]} vertices, {outer[1]:.3g} long")
        rest = [str(n) for i, (n, _) in enumerate(loops) if i != k]
        if rest:
            lines.append(f"{len(rest)} opening(s) filled: {', '.join(rest)} vertices")
    return lines


def done_text(side):
    """One line for what a run did with a mesh (``Registration.summary['source']``)."""
    if not side:
        return ""
    parts = []
    if side.get("focus_faces"):
        parts.append(f"computed on {side['focus_faces']} of {side['piece_faces']} triangles")
    if side.get("openings"):
        parts.append(f"{len(side['openings'])} opening(s) filled")
    if side.get("opened_faces"):
        parts.append(f"opened by cutting {side['opened_faces']} triangles")
    carried = side.get("carried") or []
    if carried:
        faces = int(np.sum([c["faces"] for c in carried]))
        shown = ", ".join(f"{c['piece']} ({c['faces']})" for c in carried)
        parts.append(f"{len(carried)} pieces carried, {faces} triangles: {shown}")
    if side.get("cut_faces"):
        parts.append(f"{side['cut_faces']} triangles carried with the surface")
    return "; ".join(parts) or "registered whole"


def wrapped(text, width=60):
    """``text`` split at '; ' and ', ' into lines of about ``width`` characters."""
    lines = []
    for part in text.split("; "):
        line = ""
        for word in part.split(", "):
            piece = word if not line else line + ", " + word
            if len(piece) > width and line:
                lines.append(line + ",")
                line = "  " + word
            else:
                line = piece
        lines.append(line)
    return lines
