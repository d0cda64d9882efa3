"""The one bridge between Blender mesh data and numpy arrays.

Everything goes through ``foreach_get`` / ``foreach_set`` on contiguous buffers, with the
buffer size checked against the collection before every ``foreach_set`` (a wrong size would
otherwise raise deep inside Blender or, worse, write a prefix). The only Python loop over
vertices is :func:`vertex_group_members`, because Blender has no bulk accessor for deform
weights; it reads every group in a single pass.

Vocabulary (as in the solver): ``V (n,3) float64``, ``F (m,3) int64`` (loop triangles),
per-corner arrays have one row per mesh loop (``n_loops``), per-face arrays one row per
polygon (``n_polys``).
"""

from typing import NamedTuple

import numpy as np

from .errors import AddonError


class Triangles(NamedTuple):
    """The mesh's loop triangles (Blender's own triangulation of its polygons).

    F : (m,3) int64 vertex ids; loops : (m,3) int64 corner (loop) ids;
    polygon : (m,) int64 polygon id of each triangle.
    """

    F: np.ndarray
    loops: np.ndarray
    polygon: np.ndarray


def _get(collection, attr, n, width, dtype):
    buf = np.empty(n * width, dtype=dtype)
    collection.foreach_get(attr, buf)
    return buf.reshape(n, width) if width > 1 else buf


def _set(collection, attr, values, width, dtype, what):
    n = len(collection)
    values = np.ascontiguousarray(values, dtype=dtype).reshape(-1)
    if values.size != n * width:
        raise AddonError(
            f"{what}: expected {n} x {width} values, got {values.size}")
    collection.foreach_set(attr, values)


def vertex_positions(mesh):
    """Vertex coordinates in object space.

    Returns
    -------
    V : (n,3) float64
    """
    return _get(mesh.vertices, "co", len(mesh.vertices), 3, np.float32).astype(np.float64)


def vertex_selection(mesh):
    """Selected vertices (object-mode data; call ``obj.update_from_editmode()`` first in Edit Mode).

    Returns
    -------
    ids : (j,) int64
    """
    sel = _get(mesh.vertices, "select", len(mesh.vertices), 1, bool)
    return np.flatnonzero(sel).astype(np.int64)


def _all_triangles(mesh):
    # Polygons have >= 3 corners, so this many corners means every polygon is a triangle;
    # corners are stored polygon after polygon (face offsets), so polygon p owns 3p..3p+2.
    return len(mesh.loops) == 3 * len(mesh.polygons)


def loop_triangles(mesh, fast=True):
    """Triangulate the polygons the way Blender does (``Mesh.loop_triangles``).

    A mesh made of triangles only is read straight from its corners (the same triangles,
    several times faster than the generic loop-triangle collection).

    Returns
    -------
    Triangles
    """
    if fast and _all_triangles(mesh):
        m = len(mesh.polygons)
        return Triangles(loop_vertices(mesh).reshape(m, 3),
                         np.arange(3 * m, dtype=np.int64).reshape(m, 3),
                         np.arange(m, dtype=np.int64))
    mesh.calc_loop_triangles()
    tris = mesh.loop_triangles
    m = len(tris)
    F = _get(tris, "vertices", m, 3, np.int32).astype(np.int64)
    loops = _get(tris, "loops", m, 3, np.int32).astype(np.int64)
    polygon = _get(tris, "polygon_index", m, 1, np.int32).astype(np.int64)
    return Triangles(F, loops, polygon)


def loop_vertices(mesh):
    """Vertex id of every corner.

    Returns
    -------
    (n_loops,) int64
    """
    n = len(mesh.loops)
    attr = mesh.attributes.get(".corner_vert")      # Blender 4.x: a fast int attribute
    if attr is not None and attr.data_type == "INT" and len(attr.data) == n:
        return _get(attr.data, "value", n, 1, np.int32).astype(np.int64)
    return _get(mesh.loops, "vertex_index", n, 1, np.int32).astype(np.int64)


def polygon_loops(mesh):
    """First corner and corner count of every polygon.

    Returns
    -------
    loop_start, loop_total : (n_polys,) int64
    """
    n = len(mesh.polygons)
    if _all_triangles(mesh):
        return np.arange(0, 3 * n, 3, dtype=np.int64), np.full(n, 3, dtype=np.int64)
    start = _get(mesh.polygons, "loop_start", n, 1, np.int32).astype(np.int64)
    total = _get(mesh.polygons, "loop_total", n, 1, np.int32).astype(np.int64)
    return start, total


def loop_polygons(mesh):
    """Polygon id of every corner.

    Returns
    -------
    (n_loops,) int64
    """
    start, total = polygon_loops(mesh)
    out = np.empty(len(mesh.loops), dtype=np.int64)
    # Corners of a polygon are contiguous from loop_start; no ordering between polygons assumed.
    order = np.argsort(start, kind="stable")
    out[np.repeat(start[order], total[order]) + _ramp(total[order])] = np.repeat(order, total[order])
    return out


def _ramp(counts):
    """0..c-1 for every count, concatenated."""
    ends = np.cumsum(counts)
    return np.arange(ends[-1] if len(ends) else 0) - np.repeat(ends - counts, counts)


def uv_layer_name(mesh, name="", exclude=()):
    """The UV map called ``name``; when ``name`` is empty, the active one unless its name is
    in ``exclude`` (e.g. the add-on's own outputs), else the render-active one, else the
    first; None if there is none."""
    if name:
        return name if mesh.uv_layers.get(name) is not None else None
    uvs = mesh.uv_layers
    mine = [l for l in uvs if l.name not in exclude]
    for layer in ([uvs.active] if uvs.active is not None else []) + [l for l in mine if l.active_render] + mine:
        if layer.name not in exclude:
            return layer.name
    return None


def corner_uvs(mesh, name):
    """Per-corner UV coordinates of the UV map ``name``.

    Returns
    -------
    (n_loops,2) float64
    """
    layer = mesh.uv_layers[name]
    return _get(layer.uv, "vector", len(mesh.loops), 2, np.float32).astype(np.float64)


def world_matrix(obj):
    """Object-to-world matrix.

    Returns
    -------
    (4,4) float64
    """
    return np.array(obj.matrix_world, dtype=np.float64)


def transform_points(M, P):
    """Apply a (4,4) affine matrix to points P (n,3)."""
    P = np.asarray(P, dtype=np.float64)
    return P @ M[:3, :3].T + M[:3, 3]


def vertex_group_members(obj, group_indices):
    """Members and weights of some vertex groups, read in one pass over the vertices.

    Parameters
    ----------
    obj : bpy.types.Object
    group_indices : iterable of int
        ``VertexGroup.index`` values.

    Returns
    -------
    dict[int, tuple[(j,) int64, (j,) float64]]
        For every requested group: member vertex ids and their weights (empty arrays for
        an empty group).
    """
    wanted = set(int(g) for g in group_indices)
    out = {g: ([], []) for g in wanted}
    if not wanted:
        return {}
    # Blender offers no foreach_get for deform weights; this is one pass over the vertices
    # touching only their (usually empty) group lists.
    for v in obj.data.vertices:
        groups = v.groups
        if groups:
            for g in groups:
                entry = out.get(g.group)
                if entry is not None:
                    entry[0].append(v.index)
                    entry[1].append(g.weight)
    return {g: (np.array(ids, dtype=np.int64), np.array(w, dtype=np.float64))
            for g, (ids, w) in out.items()}


# ---------------------------------------------------------------- writing

MAX_UV_MAPS = 8


def uv_map_free_slots(mesh, name):
    """How many UV maps can still be added (0 means ``name`` must already exist to be written)."""
    if mesh.uv_layers.get(name) is not None:
        return 1
    return MAX_UV_MAPS - len(mesh.uv_layers)


def write_uv_map(mesh, name, uv, activate=False):
    """Create or overwrite the UV map ``name`` with per-corner coordinates uv (n_loops,2).

    ``activate`` makes it the active map (the one the UV editor shows); the map materials
    render through when they name none (``active_render``) is never changed here (a new
    mesh's only UV map is both, as Blender makes it).
    """
    layer = mesh.uv_layers.get(name)
    if layer is None:
        layer = mesh.uv_layers.new(name=name, do_init=False)
        if layer is None:
            raise AddonError(f"mesh '{mesh.name}' has no room for UV map '{name}' "
                             f"(Blender allows {MAX_UV_MAPS})")
    _set(mesh.uv_layers[name].uv, "vector", uv, 2, np.float32, f"UV map '{name}'")
    if activate:
        render = next((l.name for l in mesh.uv_layers if l.active_render), None)
        mesh.uv_layers.active = mesh.uv_layers[name]
        if render is not None:  # (setting the active map must not move the render one)
            mesh.uv_layers[render].active_render = True


def write_shape_key(obj, name, co, basis_name="Basis"):
    """Create or overwrite the shape key ``name`` with vertex coordinates co (n,3).

    A reference key ``basis_name`` holding the current vertex positions is added first
    when the mesh has no shape keys. A new key starts at value 0 (Blender 5.0 would start
    it at 1, 4.2 at 0): the mesh keeps showing its own shape until the slider moves; a
    replaced key keeps its value.
    """
    mesh = obj.data
    co = np.asarray(co, dtype=np.float32)
    if co.shape != (len(mesh.vertices), 3):
        raise AddonError(f"shape key '{name}': expected ({len(mesh.vertices)}, 3) positions, "
                         f"got {co.shape}")
    if mesh.shape_keys is None:
        obj.shape_key_add(name=basis_name, from_mix=False)
    key = mesh.shape_keys.key_blocks.get(name)
    if key is None:
        key = obj.shape_key_add(name=name, from_mix=False)
        key.value = 0.0
    _set(key.data, "co", co, 3, np.float32, f"shape key '{name}'")


_ATTRIBUTE_FIELD = {"FLOAT": ("value", 1, np.float32), "FLOAT2": ("vector", 2, np.float32),
                    "FLOAT_COLOR": ("color", 4, np.float32), "BOOLEAN": ("value", 1, bool)}


def _fresh_attribute(mesh, name, data_type, domain):
    attr = mesh.attributes.get(name)
    if attr is not None and (attr.data_type != data_type or attr.domain != domain):
        mesh.attributes.remove(attr)
        attr = None
    if attr is None:
        if data_type == "FLOAT_COLOR":
            mesh.color_attributes.new(name, data_type, domain)
        else:
            mesh.attributes.new(name, data_type, domain)
    # Look the layer up again: adding or removing layers invalidates earlier references.
    return mesh.attributes[name]


def write_attribute(mesh, name, data_type, domain, values):
    """Create or overwrite a generic attribute (FLOAT, FLOAT2, FLOAT_COLOR or BOOLEAN) on a
    domain.

    values : (n_domain,) or (n_domain, width) float (bool for BOOLEAN)
    """
    field, width, dtype = _ATTRIBUTE_FIELD[data_type]
    attr = _fresh_attribute(mesh, name, data_type, domain)
    _set(attr.data, field, values, width, dtype, f"attribute '{name}'")


def group_vertex(obj, name):
    """The first vertex of the vertex group ``name`` (lowest id), or None if the object has
    no such group or it is empty."""
    group = obj.vertex_groups.get(name)
    if group is None:
        return None
    ids, _w = vertex_group_members(obj, [group.index])[group.index]
    return int(ids.min()) if len(ids) else None


def write_color_attribute(mesh, name, rgba, activate=False):
    """Create or overwrite a per-corner linear colour attribute ``name``, rgba (n_loops,4)."""
    write_attribute(mesh, name, "FLOAT_COLOR", "CORNER", rgba)
    if activate:
        mesh.color_attributes.active_color_name = name


# ---------------------------------------------------------------- shape keys

#: Shape key settings carried with a transferred key (``relative_key`` by name).
KEY_SETTINGS = ("slider_min", "slider_max", "vertex_group", "interpolation", "mute")


def shown_shape_keys(obj, skip=()):
    """The shape keys that change how the object looks: ``[(name, value)]`` of the keys
    other than the reference (and those named in ``skip``) that are mixed in (not muted,
    value not 0), or the key pinned with *Shape Key Lock*."""
    keys = obj.data.shape_keys if obj is not None and obj.type == "MESH" else None
    if keys is None or not keys.use_relative:
        return []
    blocks = keys.key_blocks
    ref = keys.reference_key.name
    if obj.show_only_shape_key:
        kb = blocks[obj.active_shape_key_index] if 0 <= obj.active_shape_key_index < len(blocks) else None
        return [] if kb is None or kb.name == ref or kb.name in skip else [(kb.name, 1.0)]
    return [(kb.name, float(kb.value)) for kb in blocks
            if kb.name != ref and kb.name not in skip and not kb.mute and kb.value != 0.0]


def shape_keys(obj):
    """Every shape key of the object's mesh, positions and settings.

    Returns
    -------
    names : list of str
        In the mesh's order; ``names[0]`` is the reference (basis) key.
    co : (k,n,3) float64
        Positions per key, object space.
    settings : dict of str -> dict
        Per key: ``relative_key`` (a name) and :data:`KEY_SETTINGS`.

    An object without shape keys gives ``[]``, a (0,n,3) array and ``{}``.
    """
    me = obj.data
    n = len(me.vertices)
    if me.shape_keys is None:
        return [], np.zeros((0, n, 3)), {}
    blocks = me.shape_keys.key_blocks
    co = np.empty((len(blocks), n, 3))
    settings = {}
    for i, kb in enumerate(blocks):
        co[i] = _get(kb.data, "co", len(kb.data), 3, np.float32).astype(np.float64)
        settings[kb.name] = dict(relative_key=kb.relative_key.name,
                                 **{k: getattr(kb, k) for k in KEY_SETTINGS})
    return [kb.name for kb in blocks], co, settings


def write_shape_keys(obj, keys, settings, basis_name="Basis"):
    """Create or overwrite shape keys with positions and settings; other keys untouched.

    Parameters
    ----------
    keys : dict of str -> (n,3) float
        Positions in object space, in an order where every key comes after the key it is
        relative to.
    settings : dict of str -> dict
        Per key, any of ``relative_key`` (a key name; missing: the reference key) and
        :data:`KEY_SETTINGS`. A replaced key keeps its value (clamped to the new range);
        a new one starts at 0.
    """
    mesh = obj.data
    n = len(mesh.vertices)
    for name, co in keys.items():
        if np.shape(co) != (n, 3):
            raise AddonError(f"shape key '{name}': expected ({n}, 3) positions, got {np.shape(co)}")
    if mesh.shape_keys is None:
        obj.shape_key_add(name=basis_name, from_mix=False)
    blocks = mesh.shape_keys.key_blocks
    for name, co in keys.items():
        kb = blocks.get(name)
        if kb is None:
            kb = obj.shape_key_add(name=name, from_mix=False)
            kb.value = 0.0
        _set(kb.data, "co", co, 3, np.float32, f"shape key '{name}'")
        s = settings.get(name, {})
        ref = blocks.get(s.get("relative_key") or "") or mesh.shape_keys.reference_key
        kb.relative_key = ref
        for k in KEY_SETTINGS:
            if k in s:
                setattr(kb, k, s[k])
        kb.value = min(max(kb.value, kb.slider_min), kb.slider_max)


# ---------------------------------------------------------------- images

def image_pixels(image):
    """An image's pixels as stored (float, its own colour space), row 0 at the bottom.

    Returns
    -------
    (h,w,c) float32
        ``c`` is the image's channel count (4 for most).
    """
    w, h = (int(s) for s in image.size)
    c = int(image.channels)
    if w == 0 or h == 0 or c == 0:
        raise AddonError(f"image '{image.name}' has no pixels (is its file missing? "
                         f"{image.filepath or 'no file path'})")
    buf = np.empty(w * h * c, dtype=np.float32)
    image.pixels.foreach_get(buf)
    return buf.reshape(h, w, c)


def write_image_pixels(image, pixels):
    """Set every pixel of ``image`` from (h,w,4) floats, row 0 at the bottom."""
    w, h = (int(s) for s in image.size)
    c = int(image.channels)
    pixels = np.ascontiguousarray(pixels, dtype=np.float32)
    if pixels.shape != (h, w, c):
        raise AddonError(f"image '{image.name}': expected ({h}, {w}, {c}) pixels, got {pixels.shape}")
    image.pixels.foreach_set(pixels.reshape(-1))
    image.update()
