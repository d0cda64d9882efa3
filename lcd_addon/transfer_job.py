"""The transfers through a registration: bake the target's texture into the source's UVs,
carry the target's shape keys onto the source (docs/math.md section 13).

Each job reads and checks every input first (an error writes nothing), then takes the
registration of the source onto the target from :mod:`.last_registration` when the last
``lcd.register`` run registered exactly these meshes with these landmarks and options, or
registers them again (stepping the solver like :class:`~.register_job.RegisterJob`), then
runs its own steps, and writes everything at the end. The operators drive a job at once
(``execute``) or a slice per timer tick (``modal``), as ``RegisterJob``: both are
:class:`~.stepped_job.SteppedJob` (``step``, ``close``, ``fraction``, ``stage_text``, ``run``)
with a ``finish`` of their own.

Frames: offsets of the target's keys go to world space with the linear part of the target's
matrix, are carried there, and come back to the source's object space with the inverse of
the source's (positions: the whole affine matrices).
"""

import os
import time
from typing import NamedTuple

import numpy as np

from . import last_registration, mesh_data, register_job, textures
from .errors import AddonError
from .properties import BAKE_OPTIONS, OWN_UV_MAPS, BakeOptions, RegisterOptions, option_defaults
from .stepped_job import SteppedJob

#: Share of the progress bar a registration takes when one has to run first.
REGISTRATION_SHARE = 0.7


class Stage(NamedTuple):
    stage: str
    fraction: float
    message: str


def _scaled(gen, lo, hi):
    """Run a solver generator, yielding its progress mapped into [lo, hi]; returns its value."""
    try:
        while True:
            try:
                p = next(gen)
            except StopIteration as stop:
                return stop.value
            f = float(np.clip(getattr(p, "fraction", 0.0) or 0.0, 0.0, 1.0))
            yield Stage(p.stage, lo + (hi - lo) * f, getattr(p, "message", "") or "")
    finally:
        gen.close()


class _TransferJob(SteppedJob):
    """Inputs of the registration, the registration (cached or stepped), the transfer."""

    def __init__(self, context, *, source="", target="", **registration):
        self.t_start = time.perf_counter()
        # the target's UV map for its texture ('' = its own choice)
        self.uv_map = {**option_defaults(RegisterOptions), **registration}["uv_map"]
        reg = register_job.RegisterJob(context, source=source, target=target, **registration,
                                       output_uv=False, output_shape_key=False, output_distortion=True)
        self.warnings = reg.warnings
        self.src, self.tgt = reg.src, reg.tgt
        self.source, self.target = register_job.resolve_objects(context, self.src.name, self.tgt.name)
        self._key = reg.fingerprint()
        self._reg_job = reg
        self.registered = last_registration.fetch(self._key) is None

    def _start(self):
        self.steps = self._stages()

    def _stages(self):
        cached = last_registration.fetch(self._key)
        lo = 0.0
        if cached is None:
            R = yield from _scaled(self._reg_job.steps, 0.0, REGISTRATION_SHARE)
            last_registration.store(self._key, R)
            cached = last_registration.fetch(self._key)
            lo = REGISTRATION_SHARE
        return (yield from self._transfer(cached, lo))

    def finish(self, _mu_color_max=None):
        """Write the computed outputs (the meshes checked unchanged first); the summary."""
        if self.result is None:
            raise AddonError("the transfer has not finished")
        self.src.unchanged("source")
        self.tgt.unchanged("target")
        summary = self.write(self.result)
        summary.update(source=self.src.name, target=self.tgt.name, registered=self.registered,
                       seconds=time.perf_counter() - self.t_start)
        return summary


# ---------------------------------------------------------------- bake


def bake_uv_map(obj, name=""):
    """The UV layout to bake into: ``name``, else the active map unless the add-on wrote it,
    else the render-active one, else the first of the mesh's own."""
    uvs = obj.data.uv_layers
    if name:
        if uvs.get(name) is None:
            have = ", ".join(l.name for l in uvs) or "none"
            raise AddonError(f"source '{obj.name}' has no UV map '{name}' (it has: {have})")
        return name
    layer = mesh_data.uv_layer_name(obj.data, "", exclude=OWN_UV_MAPS)
    if layer is not None:
        return layer
    raise AddonError(f"source '{obj.name}' has no UV map of its own to bake into"
                     + (f" (only {', '.join(l.name for l in uvs)})" if len(uvs) else ""))


class BakeJob(_TransferJob):
    """``lcd.bake_texture``: parameters as the operator's (the options of
    :class:`~.properties.BakeOptions` and :class:`~.properties.TransferRegistration` by name,
    with their defaults)."""

    def __init__(self, context, **options):
        bake = option_defaults(BakeOptions)
        bake.update((name, options.pop(name)) for name in BAKE_OPTIONS if name in options)
        super().__init__(context, **options)
        import bpy

        src, tgt = self.source, self.target
        image, size, save = bake["image"], bake["size"], bake["save"]
        self.uv_name = bake_uv_map(src, bake["source_uv_map"])
        if image:
            img = bpy.data.images.get(image)
            if img is None:
                raise AddonError(f"there is no image '{image}' in this file")
            node_uv = ""
        else:
            img, node_uv = textures.target_image(tgt)
        want = self.uv_map or node_uv
        t_uv = mesh_data.uv_layer_name(tgt.data, want, exclude=OWN_UV_MAPS)
        if t_uv is None:
            raise AddonError(f"target '{tgt.name}' has no UV map "
                             + (f"'{want}'" if want else "to read its image with"))
        self.image = img
        self.pixels = mesh_data.image_pixels(img)
        h, w = self.pixels.shape[:2]
        self.size = (w, h) if not size else (int(size), int(size))
        self.margin = int(bake["margin"])
        if save == "AUTO":
            save = "FILE" if bpy.data.is_saved else "PACK"
        if save == "FILE" and not bpy.data.is_saved:
            raise AddonError("save the .blend first to write the baked PNG beside it, or pack it")
        if save == "FILE" and not os.access(bpy.path.abspath("//") or ".", os.W_OK):
            raise AddonError(f"the folder of the .blend ({bpy.path.abspath('//')}) is not writable")
        self.save, self.show_material = save, bake["show_material"]
        self.name = textures.output_name(img, src)
        self.uv_s = mesh_data.corner_uvs(src.data, self.uv_name)[self.src.tris.loops]
        self.uv_t = mesh_data.corner_uvs(tgt.data, t_uv)[self.tgt.tris.loops]
        self._start()

    def _transfer(self, reg, lo):
        from ..solver import iter_bake_texture

        res = yield from _scaled(iter_bake_texture(
            self.src.F, self.uv_s, reg["disk_map"], reg["target_disk"], self.tgt.F, self.uv_t,
            self.pixels, size=self.size, margin=self.margin), lo, 1.0)
        if res.overlap_samples:
            self.warnings.append(f"the UV islands of '{self.src.name}' overlap ({res.overlap_samples} "
                                 f"samples): those texels show one of the faces")
        return res

    def write(self, res):
        import bpy

        w, h = self.size
        img = textures.baked_image(self.name, w, h, self.image, self.source)
        new = not img.get("lcd_written")
        try:
            mesh_data.write_image_pixels(img, res.image[:, :, :int(img.channels)])
            textures.save_or_pack(img, self.save)
        except (RuntimeError, OSError) as ex:
            if new:
                bpy.data.images.remove(img)
            raise AddonError(f"could not {'save' if self.save == 'FILE' else 'pack'} the baked "
                             f"image '{self.name}': {ex}") from None
        img["lcd_written"] = True
        mat = textures.show_on(self.source, img, self.uv_name) if self.show_material else None
        return dict(kind="bake", image=img.name, width=w, height=h, uv_map=self.uv_name,
                    material=mat.name if mat else "", file=img.filepath if self.save == "FILE" else "",
                    bake_seconds=res.seconds["total"])


# ---------------------------------------------------------------- shape keys


class ShapeKeyJob(_TransferJob):
    """``lcd.transfer_shape_keys``: every target key but the basis onto the source."""

    def __init__(self, context, **registration):
        super().__init__(context, **registration)
        names, co, settings = mesh_data.shape_keys(self.target)
        if len(names) < 2:
            raise AddonError(f"target '{self.target.name}' has no shape keys besides its basis; "
                             "nothing to transfer")
        if co.shape[1] != len(self.tgt.V):
            raise AddonError(f"target '{self.target.name}': its shape keys have {co.shape[1]} "
                             f"vertices, its mesh {len(self.tgt.V)}")
        s_names, s_co, _ = mesh_data.shape_keys(self.source)
        self.basis_name = s_names[0] if s_names else "Basis"
        if self.basis_name in names[1:]:
            raise AddonError(f"target key '{self.basis_name}' has the name of the source's basis; "
                             "rename one of them")
        self.keys = {n: co[i] for i, n in enumerate(names) if i > 0}
        self.relative = {n: (None if settings[n]["relative_key"] in (names[0], n) else
                             settings[n]["relative_key"]) for n in self.keys}
        self.settings = settings
        self.target_basis = co[0]
        self.source_basis = s_co[0] if s_names else self.src.V_local
        self._start()

    def _transfer(self, reg, lo):
        from ..solver import transfer_shape_keys

        yield Stage("shape_keys", lo, f"carrying {len(self.keys)} shape keys")
        M_t, M_s = self.tgt.M, self.src.M
        world_t = {n: mesh_data.transform_points(M_t, X) for n, X in self.keys.items()}
        out = transfer_shape_keys(mesh_data.transform_points(M_s, self.source_basis),
                                  mesh_data.transform_points(M_t, self.target_basis), self.tgt.F,
                                  reg["target_face"], reg["target_bary"], world_t,
                                  relative=self.relative, F_s=self.src.F, carried_by=reg.get("carried_by"))
        inv = np.linalg.inv(M_s)
        return {n: mesh_data.transform_points(inv, X) for n, X in out.items()}

    def write(self, keys):
        groups = {g.name for g in self.source.vertex_groups}
        settings = {}
        order = list(keys)
        for n in order:
            s = {k: self.settings[n][k] for k in mesh_data.KEY_SETTINGS}
            ref = self.relative[n]
            s["relative_key"] = ref or ""
            if s["vertex_group"] and s["vertex_group"] not in groups:
                self.warnings.append(f"key '{n}': the source has no vertex group "
                                     f"'{s['vertex_group']}', so it has no mask")
                s["vertex_group"] = ""
            settings[n] = s
        from ..solver import relative_order

        ordered = relative_order(order, self.relative)
        mesh_data.write_shape_keys(self.source, {n: keys[n] for n in ordered}, settings,
                                   basis_name=self.basis_name)
        self.source.data.update()
        return dict(kind="shape_keys", keys=len(keys), names=order)
