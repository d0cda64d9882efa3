"""The transfers through a registration: bake the target's texture into the source's UVs,
carry the target's shape keys onto the source (docs/math.md section 13).

Each job reads and checks every input first (an error writes nothing), then takes the
registration of the source onto the target from :mod:`.last_registration` when the last
``lcd.register`` run registered exactly these meshes with these landmarks and options, or
registers them again (stepping the solver like :class:`~.register_job.RegisterJob`), then
runs its own steps, and writes everything at the end. The operators drive a job at once
(``execute``) or a slice per timer tick (``modal``), with the same interface as
``RegisterJob``: ``step``, ``close``, ``fraction``, ``stage_text``, ``run``, ``finish``.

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
from .properties import OWN_UV_MAPS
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


class _TransferJob:
    """Inputs of the registration, the registration (cached or stepped), the transfer."""

    def __init__(self, context, *, source="", target="", method="FIT",
                 free_unmatched=True, landmark_prefix="LM_", uv_map=""):
        self.t_start = time.perf_counter()
        self.uv_map = uv_map          # the target's UV map for its texture ('' = its own choice)
        reg = register_job.RegisterJob(
            context, source=source, target=target, method=method, free_unmatched=free_unmatched,
            landmark_prefix=landmark_prefix, output_uv=False, output_shape_key=False,
            output_distortion=True)
        self.warnings = reg.warnings
        self.src, self.tgt = reg.src, reg.tgt
        self.source, self.target = register_job.resolve_objects(context, self.src.name, self.tgt.name)
        self._key = reg.fingerprint()
        self._reg_job = reg
        self.registered = last_registration.fetch(self._key) is None
        self.progress = None
        self.result = None
        self._gen = None

    def _start(self):
        self._gen = self._steps()

    def _steps(self):
        cached = last_registration.fetch(self._key)
        lo = 0.0
        if cached is None:
            R = yield from _scaled(self._reg_job._gen, 0.0, REGISTRATION_SHARE)
            last_registration.store(self._key, R)
            cached = last_registration.fetch(self._key)
            lo = REGISTRATION_SHARE
        return (yield from self._transfer(cached, lo))

    # ---------------------------------------------------------------- stepping

    def step(self, budget=0.05):
        """Advance for about ``budget`` seconds; True once every output is computed."""
        if self.result is not None:
            return True
        end = time.perf_counter() + budget
        while True:
            try:
                self.progress = next(self._gen)
            except StopIteration as stop:
                self.result = stop.value
                return True
            if time.perf_counter() >= end:
                return False

    def close(self):
        """Stop (cancel): nothing was written, nothing is."""
        self._gen.close()

    @property
    def fraction(self):
        return 0.0 if self.progress is None else float(self.progress.fraction)

    @property
    def stage_text(self):
        p = self.progress
        if p is None:
            return "LCD: starting"
        return f"LCD: {p.stage} {100 * self.fraction:.0f}%" + (f" - {p.message}" if p.message else "")

    def run(self, log=None):
        """Run to the end, calling ``log(line)`` when the stage or 10% changes."""
        last = None
        while not self.step(0.0):
            if log is not None and self.progress is not None:
                key = (self.progress.stage, int(10 * self.fraction))
                if key != last:
                    last = key
                    log(self.stage_text)

    def finish(self, _mu_color_max=None):
        """Write the computed outputs (the meshes checked unchanged first); the summary."""
        import bpy

        if self.result is None:
            raise AddonError("the transfer has not finished")
        for inp, role in ((self.src, "source"), (self.tgt, "target")):
            obj = bpy.data.objects.get(inp.name)
            if obj is None or obj.type != "MESH" or register_job._sizes(obj.data) != inp.sizes:
                raise AddonError(f"{role} '{inp.name}' was deleted or edited during the run; "
                                 f"nothing written")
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
    """``lcd.bake_texture``: parameters as the operator's."""

    def __init__(self, context, *, source_uv_map="", image="", size=0, margin=8, save="AUTO",
                 show_material=True, **registration):
        super().__init__(context, **registration)
        import bpy

        src, tgt = self.source, self.target
        self.uv_name = bake_uv_map(src, source_uv_map)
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
        self.margin = int(margin)
        if save == "AUTO":
            save = "FILE" if bpy.data.is_saved else "PACK"
        if save == "FILE" and not bpy.data.is_saved:
            raise AddonError("save the .blend first to write the baked PNG beside it, or pack it")
        if save == "FILE" and not os.access(bpy.path.abspath("//") or ".", os.W_OK):
            raise AddonError(f"the folder of the .blend ({bpy.path.abspath('//')}) is not writable")
        self.save, self.show_material = save, show_material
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
                                  relative=self.relative)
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
        ordered = _relative_first(order, self.relative)
        mesh_data.write_shape_keys(self.source, {n: keys[n] for n in ordered}, settings,
                                   basis_name=self.basis_name)
        self.source.data.update()
        return dict(kind="shape_keys", keys=len(keys), names=order)


def _relative_first(names, relative):
    """``names`` ordered so that a key comes after the key it is relative to."""
    out, seen = [], set()

    def visit(n):
        if n in seen or n is None:
            return
        seen.add(n)
        visit(relative.get(n))
        out.append(n)

    for n in names:
        visit(n)
    return out
