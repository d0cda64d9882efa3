"""Operators: register two meshes, disk-map one, and the landmark tools.

The solver is imported lazily inside the operators (through ``register_job``), so enabling
the add-on does not load scipy or cvxpy. Errors from the solver or from bad input become
``self.report({'ERROR'}, message)`` and ``{'CANCELLED'}``, with nothing written.
"""

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty

from . import landmarks, mesh_data, preferences, register_job
from .errors import AddonError
from .properties import (BAKE_OPTIONS, DISK_UV_MAP, REGISTER_OPTIONS, TRANSFER_REGISTRATION, BakeOptions,
                         RegisterOptions, TransferRegistration)

TIMER_STEP = 0.02        # seconds between modal ticks; the work per tick is in the preferences


def _error_types(op):
    """The exception types to report, or None (after reporting) when the solver will not load."""
    try:
        return register_job.solver_errors()
    except ImportError as ex:
        op.report({"ERROR"}, f"the LCD solver could not be imported ({ex}); reinstall the extension")
        return None


def _mesh_names(_self, _context, edit_text):
    return [o.name for o in bpy.data.objects if o.type == "MESH" and edit_text.lower() in o.name.lower()]


def _scene_prefix(context):
    settings = getattr(context.scene, "lcd", None)
    return (settings.landmark_prefix if settings is not None else "") or landmarks.DEFAULT_PREFIX


class RegisterRunner:
    """invoke / execute / modal / cancel of ``lcd.register``.

    Kept apart from ``bpy.types.Operator`` (the operator class mixes it in) so that tests can
    drive ``start_modal`` and ``modal`` with a fake context and fake events.
    """

    _job = None
    _timer = None
    #: What an ESC says (the job writes nothing before it has finished).
    cancel_text = "LCD registration cancelled; meshes unchanged"

    def make_job(self, context):
        """The job this operator steps (``RegisterJob``; the transfer operators make theirs)."""
        return register_job.RegisterJob(context, **self.job_kwargs())

    def job_kwargs(self):
        options = {name: getattr(self, name) for name in REGISTER_OPTIONS}
        return dict(source=self.source, target=self.target, activate=self.activate, **options)

    # Run to the end: scripts (EXEC_DEFAULT), background mode, the redo panel.
    def execute(self, context):
        errors = _error_types(self)
        if errors is None:
            return {"CANCELLED"}
        prefs = preferences.get(context)
        try:
            job = self.make_job(context)
            job.run(log=_print_line if prefs.print_progress else None)
            summary = job.finish(prefs.mu_color_max)
        except errors as ex:
            self.report({"ERROR"}, str(ex))
            return {"CANCELLED"}
        self._done(context, job, summary)
        return {"FINISHED"}

    def invoke(self, context, _event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        return self.start_modal(context)

    # Interactive: a slice of solver work per timer tick.
    def start_modal(self, context):
        errors = _error_types(self)
        if errors is None:
            return {"CANCELLED"}
        try:
            self._job = self.make_job(context)
        except errors as ex:
            self.report({"ERROR"}, str(ex))
            return {"CANCELLED"}
        wm = context.window_manager
        self._timer = wm.event_timer_add(TIMER_STEP, window=context.window)
        wm.progress_begin(0, 100)
        self._status(context, self._job.stage_text)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            self._job.close()
            self._end(context)
            self.report({"INFO"}, self.cancel_text)
            return {"CANCELLED"}
        if event.type != "TIMER" or event.timer != self._timer:
            return {"PASS_THROUGH"}
        errors = register_job.solver_errors()
        prefs = preferences.get(context)
        job = self._job
        try:
            if not job.step(prefs.tick_seconds):
                context.window_manager.progress_update(int(round(100 * job.fraction)))
                self._status(context, job.stage_text)
                return {"RUNNING_MODAL"}
            summary = job.finish(prefs.mu_color_max)
        except errors as ex:
            self._end(context)
            self.report({"ERROR"}, str(ex))
            return {"CANCELLED"}
        except BaseException:
            self._end(context)
            raise
        self._end(context)
        self._done(context, job, summary)
        return {"FINISHED"}

    def cancel(self, context):
        """Blender cancels the modal run (file loaded, window closed): stop, write nothing."""
        if self._job is not None:
            self._job.close()
        self._end(context)

    # Helpers.
    def _end(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
            wm.progress_end()
        self._status(context, None)

    @staticmethod
    def _status(context, text):
        workspace = getattr(context, "workspace", None)
        if workspace is not None:
            workspace.status_text_set(text)

    def _done(self, context, job, summary):
        settings = getattr(context.scene, "lcd", None)
        if settings is not None:
            s = settings.summary
            for key, value in summary.items():
                setattr(s, key, value)
            s.message = "; ".join(job.warnings)
            s.has_result = True
        for w in job.warnings:
            self.report({"WARNING"}, w)
        self.report({"INFO"},
                    f"LCD: '{summary['source']}' -> '{summary['target']}', "
                    f"{summary['landmarks']} landmarks, error {summary['landmark_error']:.3g}, "
                    f"|mu| max {summary['mu_max']:.3f} mean {summary['mu_mean']:.3f}, "
                    f"{summary['seconds']:.1f} s")


def _print_line(text):
    print(text, flush=True)


class LCD_OT_register(RegisterRunner, RegisterOptions, bpy.types.Operator):
    """Map the source mesh onto the target through their landmarks; write the target's UVs,
    the morphed shape and the distortion on the source"""

    bl_idname = "lcd.register"
    bl_label = "Register"
    bl_options = {"REGISTER", "UNDO"}

    # The options (method, free_unmatched, landmark_prefix, uv_map, output_*) come from
    # RegisterOptions; these are the operator's own.
    source: StringProperty(name="Source", description="Mesh object that receives the outputs "
                           "(empty: the active object)", search=_mesh_names, options={"SKIP_SAVE"})
    target: StringProperty(name="Target", description="Mesh object mapped onto (empty: the other "
                           "selected mesh)", search=_mesh_names, options={"SKIP_SAVE"})
    activate: BoolProperty(name="Make active", default=True,
                           description="Make the new UV map and colour attribute the active ones")

    @classmethod
    def poll(cls, context):
        return _two_meshes(cls, context)


class TransferRunner(RegisterRunner):
    """``RegisterRunner`` for the transfers: the job is a bake or a shape-key transfer."""

    cancel_text = "LCD transfer cancelled; nothing written"
    job_options = TRANSFER_REGISTRATION

    def make_job(self, context):
        from . import transfer_job

        kwargs = {name: getattr(self, name) for name in self.job_options}
        return getattr(transfer_job, self.job_class)(context, source=self.source,
                                                     target=self.target, **kwargs)

    def _done(self, context, job, summary):
        for w in job.warnings:
            self.report({"WARNING"}, w)
        how = "registered first" if summary["registered"] else "the last registration"
        if summary["kind"] == "bake":
            where = summary["file"] or "packed in the .blend"
            self.report({"INFO"}, f"LCD: baked '{summary['image']}' ({summary['width']} x "
                                  f"{summary['height']}, {where}) into '{summary['source']}' UV map "
                                  f"'{summary['uv_map']}' ({how}, {summary['seconds']:.1f} s)")
        else:
            self.report({"INFO"}, f"LCD: {summary['keys']} shape keys of '{summary['target']}' "
                                  f"on '{summary['source']}' ({how}, {summary['seconds']:.1f} s)")


def _two_meshes(cls, context):
    """poll: Object Mode and at least two meshes in the scene."""
    if context.mode != "OBJECT":
        cls.poll_message_set("Switch to Object Mode")
        return False
    meshes = 0
    for obj in context.scene.objects:
        meshes += obj.type == "MESH"
        if meshes >= 2:
            return True
    cls.poll_message_set("Needs a source and a target mesh in the scene")
    return False


_SOURCE = StringProperty(name="Source", description="Mesh object that receives the result "
                         "(empty: the active object)", search=_mesh_names, options={"SKIP_SAVE"})
_TARGET = StringProperty(name="Target", description="Mesh object it comes from (empty: the "
                         "other selected mesh)", search=_mesh_names, options={"SKIP_SAVE"})


class LCD_OT_bake_texture(TransferRunner, TransferRegistration, BakeOptions, bpy.types.Operator):
    """Bake the target's texture into the source's own UV layout through the registration
    (a new image '<image>_on_<source>', saved beside the .blend or packed)"""

    bl_idname = "lcd.bake_texture"
    bl_label = "Bake Texture"
    bl_options = {"REGISTER", "UNDO"}
    job_class = "BakeJob"
    job_options = TRANSFER_REGISTRATION + BAKE_OPTIONS

    source: _SOURCE
    target: _TARGET
    poll = classmethod(_two_meshes)


class LCD_OT_transfer_shape_keys(TransferRunner, TransferRegistration, bpy.types.Operator):
    """Carry every shape key of the target but its basis onto the source, as keys of the same
    names on the source's own basis (a second run replaces them; other keys stay)"""

    bl_idname = "lcd.transfer_shape_keys"
    bl_label = "Transfer Shape Keys"
    bl_options = {"REGISTER", "UNDO"}
    job_class = "ShapeKeyJob"

    source: _SOURCE
    target: _TARGET
    poll = classmethod(_two_meshes)


class LCD_OT_disk_map(bpy.types.Operator):
    """Map the active mesh conformally onto the unit disk; write it as UV map 'LCD_Disk'
    (the disk scaled into the unit UV square)"""

    bl_idname = "lcd.disk_map"
    bl_label = "Disk Map"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        if obj is None or obj.type != "MESH":
            cls.poll_message_set("Make a mesh active")
            return False
        if context.mode != "OBJECT":
            cls.poll_message_set("Switch to Object Mode")
            return False
        return True

    def execute(self, context):
        errors = _error_types(self)
        if errors is None:
            return {"CANCELLED"}
        from ..solver import disk_conformal_map

        obj = context.active_object
        me = obj.data
        try:
            if mesh_data.uv_map_free_slots(me, DISK_UV_MAP) <= 0:
                raise AddonError(f"'{obj.name}' already has {mesh_data.MAX_UV_MAPS} UV maps; "
                                 f"remove one to make room for '{DISK_UV_MAP}'")
            V = mesh_data.transform_points(mesh_data.world_matrix(obj),
                                           mesh_data.vertex_positions(me))
            F = mesh_data.loop_triangles(me).F
            w = disk_conformal_map(V, F)
            uv = 0.5 * (w[mesh_data.loop_vertices(me)] + 1.0)
        except errors as ex:
            self.report({"ERROR"}, str(ex))
            return {"CANCELLED"}
        mesh_data.write_uv_map(me, DISK_UV_MAP, uv)
        self.report({"INFO"}, f"'{obj.name}': wrote UV map '{DISK_UV_MAP}'")
        return {"FINISHED"}


class LCD_OT_add_landmark(bpy.types.Operator):
    """Make a landmark vertex group from the selected vertex (several selected: their
    average, snapped to the surface)"""

    bl_idname = "lcd.add_landmark"
    bl_label = "Add Landmark"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Name", description="Landmark name, without the prefix "
                         "(empty: the panel's name field)")
    landmark_prefix: StringProperty(name="Prefix", description="Empty: the panel's prefix")
    replace: BoolProperty(name="Replace", default=False, options={"SKIP_SAVE"},
                          description="Move the landmark if one of that name exists (otherwise "
                                      "the operator refuses; from the panel it asks first)")

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        if obj is None or obj.type != "MESH" or obj.mode not in {"EDIT", "OBJECT"}:
            cls.poll_message_set("Make a mesh active, in Edit Mode, and select a vertex")
            return False
        return True

    def _target(self, context):
        name = self.name or getattr(getattr(context.scene, "lcd", None), "new_landmark_name", "")
        prefix = self.landmark_prefix or _scene_prefix(context)
        return name.strip(), prefix

    def invoke(self, context, event):
        name, prefix = self._target(context)
        obj = context.active_object
        if name and not self.replace and obj.vertex_groups.get(prefix + name) is not None:
            self.replace = True  # what the confirmation runs
            return context.window_manager.invoke_confirm(
                self, event, title=f"Move landmark '{prefix}{name}'?",
                message=f"'{obj.name}' already has landmark '{prefix}{name}': move it to the "
                        "selection?", confirm_text="Move")
        return self.execute(context)

    def execute(self, context):
        obj = context.active_object
        name, prefix = self._target(context)
        if not name:
            self.report({"ERROR"}, "give the landmark a name")
            return {"CANCELLED"}
        ids = landmarks.selected_vertices(obj)
        if len(ids) == 0:
            self.report({"ERROR"}, f"select a vertex of '{obj.name}' first")
            return {"CANCELLED"}
        before = landmarks.landmark_vertices(obj, prefix + name)
        if before is not None and not self.replace:
            self.report({"ERROR"}, f"'{obj.name}' already has landmark '{prefix}{name}' ("
                        f"{_vertices_text(before)}); to move it use replace=True (the panel asks "
                        "first), or give another name")
            return {"CANCELLED"}
        weights = [1.0] * len(ids)
        if obj.mode == "EDIT":
            landmarks.set_landmark_edit_mode(obj, name, ids, weights, prefix)
        else:
            landmarks.set_landmark(obj, name, ids, weights, prefix)
        what = _vertices_text(ids)
        if before is None:
            self.report({"INFO"}, f"'{obj.name}': landmark '{prefix}{name}' = {what}")
        else:
            self.report({"INFO"}, f"'{obj.name}': moved landmark '{prefix}{name}' from "
                                  f"{_vertices_text(before)} to {what}")
        return {"FINISHED"}


def _vertices_text(ids):
    if len(ids) == 0:
        return "no vertex"
    return f"vertex {int(ids[0])}" if len(ids) == 1 else f"the average of {len(ids)} vertices"


class LCD_OT_mirror_landmarks(bpy.types.Operator):
    """Mirror the landmarks across the object's X = 0 plane, swapping left and right in the
    names (right_eye <-> left_eye, _R <-> _L, .R <-> .L)"""

    bl_idname = "lcd.mirror_landmarks"
    bl_label = "Mirror Landmarks"
    bl_options = {"REGISTER", "UNDO"}

    side: EnumProperty(name="From", default="MISSING", items=(
        ("MISSING", "Missing only", "Create partners that do not exist yet"),
        ("NEGATIVE_X", "-X to +X", "Copy landmarks on the -X side over, replacing partners"),
        ("POSITIVE_X", "+X to -X", "Copy landmarks on the +X side over, replacing partners"),
    ))
    landmark_prefix: StringProperty(name="Prefix", description="Empty: the panel's prefix")

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        if obj is None or obj.type != "MESH" or obj.mode != "OBJECT":
            cls.poll_message_set("Make a mesh active, in Object Mode")
            return False
        return True

    def execute(self, context):
        obj = context.active_object
        prefix = self.landmark_prefix or _scene_prefix(context)
        try:
            written = landmarks.mirror_landmarks(obj, prefix, self.side)
        except AddonError as ex:
            self.report({"ERROR"}, str(ex))
            return {"CANCELLED"}
        self.report({"INFO"}, f"'{obj.name}': mirrored {len(written)} landmarks"
                    + (": " + ", ".join(written) if written else ""))
        return {"FINISHED"}


class LCD_OT_use_selection(bpy.types.Operator):
    """Take the active mesh as the source and the other selected mesh as the target"""

    bl_idname = "lcd.use_selection"
    bl_label = "From Selection"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.mode == "OBJECT" and getattr(context.scene, "lcd", None) is not None

    def execute(self, context):
        try:
            src, tgt = register_job.resolve_objects(context)
        except AddonError as ex:
            self.report({"ERROR"}, str(ex))
            return {"CANCELLED"}
        context.scene.lcd.source = src
        context.scene.lcd.target = tgt
        return {"FINISHED"}


classes = (LCD_OT_register, LCD_OT_bake_texture, LCD_OT_transfer_shape_keys, LCD_OT_disk_map,
           LCD_OT_add_landmark, LCD_OT_mirror_landmarks, LCD_OT_use_selection)
register, unregister = bpy.utils.register_classes_factory(classes)
