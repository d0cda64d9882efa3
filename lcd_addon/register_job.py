"""One registration run, from reading the meshes to writing the outputs on the source.

The operator drives a :class:`RegisterJob` either to the end at once (``execute``) or a slice
per timer tick (``modal``). Nothing is written until the solver has finished and every output
has been computed and checked, so an error or a cancel leaves both meshes as they were.

Frames: the solver gets both meshes in world space, so the map is the one between the
surfaces as they appear in the scene (object transforms, including non-uniform scale, taken
into account). The morphed source goes back to the source's local space for the shape key:
``p_local_src = inv(M_src) @ p_world``, with ``p_world = M_tgt @ p_tgt`` on the target surface.
"""

import time
from types import SimpleNamespace

import numpy as np

from . import face_values, landmarks, last_registration, mesh_data, mesh_info
from .errors import AddonError
from .properties import (FOLDED, MU, MU_ABS, MU_COLOR, OUTER_GROUP, OWN_UV_MAPS, REGISTERED,
                         REGISTER_OPTIONS, SHAPE_KEY, UV_MAP, RegisterOptions, option_defaults)
from .stepped_job import SteppedJob


def solver_api():
    """The solver functions the add-on uses, imported on first use (keeps registration fast)."""
    from ..solver import LCDError, iter_register, landmark_from_weights, landmark_positions
    return dict(iter_register=iter_register, landmark_from_weights=landmark_from_weights,
                landmark_positions=landmark_positions, LCDError=LCDError)


def solver_errors():
    """The exception types an operator turns into an error report."""
    from ..solver import LCDError
    return (LCDError, AddonError)


def resolve_objects(context, source="", target=""):
    """The source and target objects: named, or the active mesh and the other selected mesh."""
    import bpy

    def named(name, role):
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise AddonError(f"{role} object '{name}' does not exist")
        return obj

    if source:
        src = named(source, "source")
    else:
        src = context.active_object
        if src is None:
            raise AddonError("no source: give source='name' or make a mesh active")
    if target:
        tgt = named(target, "target")
    else:
        others = [o for o in (context.selected_objects or ()) if o.type == "MESH" and o != src]
        if len(others) != 1:
            raise AddonError(f"no target: give target='name' or select exactly one mesh besides "
                             f"the active one (found {len(others)})")
        tgt = others[0]
    for obj, role in ((src, "source"), (tgt, "target")):
        if obj.type != "MESH":
            raise AddonError(f"{role} '{obj.name}' is a {obj.type}, not a mesh")
        if obj.mode != "OBJECT":
            raise AddonError(f"{role} '{obj.name}' is in {obj.mode} mode; switch to Object Mode")
        if len(obj.data.polygons) == 0:
            raise AddonError(f"{role} '{obj.name}' has no faces")
    if src == tgt:
        raise AddonError(f"source and target are the same object '{src.name}'")
    return src, tgt


class _MeshInput:
    """A mesh as the solver sees it: world-space vertices, loop triangles, sizes to re-check."""

    def __init__(self, obj):
        me = obj.data
        self.name = obj.name
        self.M = mesh_data.world_matrix(obj)
        self.V_local = mesh_data.vertex_positions(me)
        self.V = mesh_data.transform_points(self.M, self.V_local)
        self.tris = mesh_data.loop_triangles(me)
        self.F = self.tris.F
        self.sizes = _sizes(me)
        self.outer = mesh_data.group_vertex(obj, OUTER_GROUP)   # None: the longest loop

    def unchanged(self, role):
        """The object now, checked to be the mesh read (``role`` names it in the error)."""
        import bpy

        obj = bpy.data.objects.get(self.name)
        if obj is None or obj.type != "MESH" or _sizes(obj.data) != self.sizes:
            raise AddonError(f"{role} '{self.name}' was deleted or edited during the run; "
                             f"nothing written")
        return obj


def _sizes(me):
    """What must not change between reading a mesh and writing on it: its element counts."""
    return (len(me.vertices), len(me.loops), len(me.polygons))


class RegisterJob(SteppedJob):
    """Read inputs now, step the solver, then compute and write every output at once.

    Parameters mirror ``bpy.ops.lcd.register``: ``source``, ``target``, ``activate`` and the
    registration options of :class:`~.properties.RegisterOptions` by name (``method``,
    ``free_unmatched``, ``landmark_prefix``, ``uv_map``, ``output_uv``, ``output_shape_key``,
    ``output_distortion``), with the operator's defaults. Raises AddonError (or the solver's
    LCDError) on bad input, before anything is written.
    """

    def __init__(self, context, *, source="", target="", activate=True, **options):
        self.t_start = time.perf_counter()
        unknown = sorted(set(options) - set(REGISTER_OPTIONS))
        if unknown:
            raise TypeError(f"RegisterJob got unknown options {', '.join(unknown)}; "
                            f"it takes {', '.join(REGISTER_OPTIONS)}")
        opt = SimpleNamespace(**{**option_defaults(RegisterOptions), **options})
        api = self.api = solver_api()        # first call imports the solver: not mesh I/O
        t0 = time.perf_counter()
        src, tgt = resolve_objects(context, source, target)
        self.warnings = []
        self.method = opt.method
        self.free_unmatched = opt.free_unmatched
        self.outputs = dict(uv=opt.output_uv, shape_key=opt.output_shape_key,
                            distortion=opt.output_distortion)
        self.activate = activate
        if not any(self.outputs.values()):
            raise AddonError("every output is switched off; nothing to write")
        self.src = _MeshInput(src)
        self.tgt = _MeshInput(tgt)
        uv_t = self._target_uvs(src, tgt, opt.uv_map) if opt.output_uv else None
        self._read_landmarks(src, tgt, opt.landmark_prefix)
        self._warn_shown_keys(src, tgt)
        self.read_seconds = time.perf_counter() - t0

        self.steps = api["iter_register"](
            self.src.V, self.src.F, self.tgt.V, self.tgt.F, self.lm_s, self.lm_t,
            uv_t=uv_t, method=opt.method.lower(), unmatched="free" if opt.free_unmatched else "keep",
            workers=1,  # Blender's Python must not fork
            uv_s=self._source_uvs(src) if opt.output_uv else None,
            outer_s=self.src.outer, outer_t=self.tgt.outer)
        self.progress = None
        self.result = None
        self.solver_seconds = 0.0
        self.write_seconds = 0.0

    def _target_uvs(self, src, tgt, uv_map):
        """The target's UVs per triangle corner (m_t,3,2), or None (with a warning) if it has none."""
        uv_name = mesh_data.uv_layer_name(tgt.data, uv_map, exclude=OWN_UV_MAPS)
        if uv_name is None and uv_map:
            have = ", ".join(l.name for l in tgt.data.uv_layers) or "none"
            raise AddonError(f"target '{tgt.name}' has no UV map '{uv_map}' (it has: {have})")
        if uv_name is None:
            self.warnings.append(f"target '{tgt.name}' has no UV map; UV transfer skipped")
            self.outputs["uv"] = False
            return None
        if mesh_data.uv_map_free_slots(src.data, UV_MAP) <= 0:
            raise AddonError(f"source '{src.name}' already has {mesh_data.MAX_UV_MAPS} UV "
                             f"maps; remove one to make room for '{UV_MAP}'")
        return mesh_data.corner_uvs(tgt.data, uv_name)[self.tgt.tris.loops]

    def _source_uvs(self, src):
        """The source's own UVs per triangle corner (its carried pieces keep them in
        ``LCD_Transfer``): its active UV map, or the first that is not ``LCD_Transfer``;
        None if it has none."""
        names = [l.name for l in src.data.uv_layers if l.name != UV_MAP]
        active = mesh_data.uv_layer_name(src.data)
        name = active if active in names else (names[0] if names else None)
        if name is None:
            return None
        return mesh_data.corner_uvs(src.data, name)[self.src.tris.loops]

    def _read_landmarks(self, src, tgt, prefix):
        """The landmarks both meshes have (``names``, ``lm_s``, ``lm_t``), matched by name."""
        status = landmarks.landmark_status(src, tgt, prefix)
        if not status.matched:
            s = ", ".join(status.source_only) or "none"
            t = ", ".join(status.target_only) or "none"
            raise AddonError(
                f"no landmark pairs with prefix '{prefix}': source '{src.name}' has "
                f"[{s}], target '{tgt.name}' has [{t}]; landmarks are matched by name")
        for side, names, obj in (("source", status.source_only, src),
                                 ("target", status.target_only, tgt)):
            if names:
                self.warnings.append(f"ignored landmarks only on the {side} '{obj.name}': "
                                     + ", ".join(names))
        self.names = status.matched
        from_weights = self.api["landmark_from_weights"]
        self.lm_s = landmarks.read_landmarks(src, self.src.V, self.src.F, from_weights, prefix,
                                             self.names)
        self.lm_t = landmarks.read_landmarks(tgt, self.tgt.V, self.tgt.F, from_weights, prefix,
                                             self.names)

    def _warn_shown_keys(self, src, tgt):
        """Say so when a mesh shows shape keys: the registration reads the basis shapes."""
        for role, obj in (("source", src), ("target", tgt)):
            shown = mesh_data.shown_shape_keys(obj, skip=(SHAPE_KEY,))
            if shown:
                keys = ", ".join(f"'{k}' at {v:.2f}" for k, v in shown[:3]) + (", ..." if len(shown) > 3 else "")
                self.warnings.append(f"{role} '{obj.name}' shows shape keys ({keys}); the registration "
                                     "uses its basis shape (set them to 0, or apply them, to register "
                                     "the shape you see)")

    def fingerprint(self):
        """The key of this registration in :mod:`.last_registration` (its inputs' digest)."""
        return last_registration.fingerprint(self.src.V, self.src.F, self.tgt.V, self.tgt.F,
                                             self.lm_s, self.lm_t, self.method, self.free_unmatched)

    # ---------------------------------------------------------------- outputs

    def compute_outputs(self, mu_color_max=0.5):
        """Every array to write, and the summary, from the finished registration (no writes)."""
        R = self.result
        if R is None:
            raise AddonError("the registration has not finished")
        src, tgt = self.src.unchanged("source"), self.tgt.unchanged("target")
        me = src.data
        n, n_loops, n_polys = self.src.sizes
        P = np.asarray(R.positions, dtype=np.float64)
        if P.shape != (n, 3) or not np.all(np.isfinite(P)):
            raise AddonError(f"solver returned positions of shape {P.shape} (or non-finite) for "
                             f"a source with {n} vertices; nothing written")
        out = {"objects": (src, tgt)}
        if self.outputs["shape_key"]:
            out["shape_key"] = mesh_data.transform_points(np.linalg.inv(self.src.M), P)
        if self.outputs["uv"]:
            if R.uv is None:
                self.warnings.append("the solver returned no UVs; UV transfer skipped")
            else:
                uv = face_values.corner_values(self.src.tris.loops, R.uv, n_loops)
                missing = np.isnan(uv[:, 0])
                if missing.any():
                    raise AddonError(f"{int(missing.sum())} corners of '{src.name}' belong to no "
                                     f"triangle; clean up degenerate faces first")
                out["uv"] = uv

        # Distortion of the surface map basis -> morph (world space), per triangle (the
        # solver's mu is exactly that; |mu| = 1 on a face collapsed on the target), then per
        # polygon.
        mu = np.asarray(R.mu)
        if self.outputs["distortion"]:
            out.update(self._distortion(me, mu, mu_color_max))
        out["summary"] = self._summary(src, tgt)
        return out

    def _distortion(self, me, mu, mu_color_max):
        """``mu`` (n_polys,2), ``mu_abs`` (n_polys,) and ``mu_color`` (n_loops,4) to write."""
        start, _total = mesh_data.polygon_loops(me)
        loop_vert = mesh_data.loop_vertices(me)
        first_edge = np.stack([loop_vert[start], loop_vert[start + 1]], axis=1)
        poly_mu, registered = face_values.registered_polygon_mu(
            self.src.V, self.src.F, self.src.tris.polygon, first_edge, mu, self._registered(),
            self.src.sizes[2])
        mu_abs = np.where(registered, np.abs(poly_mu), face_values.NOT_REGISTERED)
        folded = face_values.polygon_any(self.src.tris.polygon, self.result.folded, self.src.sizes[2])
        colors = face_values.mu_colors(mu_abs, mu_color_max, folded, registered)
        return {"mu": np.stack([poly_mu.real, poly_mu.imag], axis=1), "mu_abs": mu_abs,
                "mu_color": colors[mesh_data.loop_polygons(me)], "registered": registered, "folded": folded}

    def _registered(self):
        """(m,) bool: the triangles the map places (the others are carried)."""
        reg = getattr(self.result, "registered", None)
        return np.ones(len(self.src.F), dtype=bool) if reg is None else np.asarray(reg, dtype=bool)

    def _summary(self, src, tgt):
        """The run's summary: the solver's own (world units: it registered the meshes in world
        space), not recomputed here, and what was done with each mesh."""
        s = self.result.summary
        folds = int(s["surface_folds"])
        if folds:
            self.warnings.append(
                f"{folds} triangles of '{src.name}' fold over on the target (red in {MU_COLOR}, "
                f"{FOLDED} on their faces): add a landmark near them, or refine the source there")
        if s.get("collapsed_faces"):
            self.warnings.append(f"{int(s['collapsed_faces'])} triangles of '{src.name}' collapse to "
                                 "(near) zero area on the target, for example along its boundary")
        return dict(
            source=src.name, target=tgt.name, method=self.method, landmarks=len(self.names),
            landmark_error=float(s["landmark_error"]),
            landmark_error_relative=float(s["landmark_error_relative"]),
            mu_max=float(s["mu_max"]), mu_mean=float(s["mu_mean"]),
            flipped_faces=int(s["flipped_faces"]), folded_faces=folds,
            registered_faces=int(np.count_nonzero(self._registered())), triangles=len(self.src.F),
            done_source=mesh_info.done_text(s.get("source")),
            done_target=mesh_info.done_text(s.get("target")),
        )

    def write(self, out):
        """Write the computed outputs on the source, replacing only the add-on's own layers."""
        src = out["objects"][0]
        me = src.data
        if "uv" in out:
            mesh_data.write_uv_map(me, UV_MAP, out["uv"], activate=self.activate)
        if "shape_key" in out:
            mesh_data.write_shape_key(src, SHAPE_KEY, out["shape_key"])
        if "mu" in out:
            mesh_data.write_attribute(me, REGISTERED, "BOOLEAN", "FACE", out["registered"])
            mesh_data.write_attribute(me, MU_ABS, "FLOAT", "FACE", out["mu_abs"])
            mesh_data.write_attribute(me, MU, "FLOAT2", "FACE", out["mu"])
            mesh_data.write_attribute(me, FOLDED, "BOOLEAN", "FACE", out["folded"])
            mesh_data.write_color_attribute(me, MU_COLOR, out["mu_color"], activate=self.activate)
        me.update()

    def finish(self, mu_color_max=0.5):
        """Compute then write every output; returns the summary dict."""
        t0 = time.perf_counter()
        out = self.compute_outputs(mu_color_max)
        self.write(out)
        last_registration.store(self.fingerprint(), self.result)   # for the transfers
        self.write_seconds = time.perf_counter() - t0
        s = out["summary"]
        s["solver_seconds"] = self.solver_seconds
        s["io_seconds"] = self.read_seconds + self.write_seconds
        s["seconds"] = time.perf_counter() - self.t_start   # wall clock, UI ticks included
        return s
