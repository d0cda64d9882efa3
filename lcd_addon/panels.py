"""The LCD tab in the 3D view's sidebar (draw code only)."""

import bpy

from . import landmarks, mesh_data, mesh_info
from .properties import BAKE_OPTIONS, FOLDED, MU_COLOR, REGISTER_OPTIONS, SHAPE_KEY, TRANSFER_REGISTRATION


class _LCDPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "LCD"


class LCD_PT_main(_LCDPanel, bpy.types.Panel):
    bl_label = "Landmark Registration"
    bl_idname = "LCD_PT_main"

    def draw(self, context):
        layout = self.layout
        s = context.scene.lcd
        col = layout.column(align=True)
        col.prop(s, "source")
        col.prop(s, "target")
        col.operator("lcd.use_selection", icon="RESTRICT_SELECT_OFF")
        layout.prop(s, "method")
        layout.prop(s, "free_unmatched")
        layout.prop(s, "landmark_prefix")
        if s.target is not None:
            layout.prop_search(s, "uv_map", s.target.data, "uv_layers", text="Target UVs")
        for role, obj in (("Source", s.source), ("Target", s.target)):
            lines = mesh_info.mesh_lines(obj, s.landmark_prefix) if obj is not None else []
            if lines:
                box = layout.box().column(align=True)
                box.label(text=f"{role}: {lines[0]}", icon="MESH_DATA")
                for line in lines[1:]:
                    box.label(text=line)
            shown = mesh_data.shown_shape_keys(obj, skip=(SHAPE_KEY,))
            if shown:
                layout.label(text=f"{role} shows shape keys: its basis is registered", icon="INFO")
        col = layout.column(heading="Outputs", align=True)
        col.prop(s, "output_uv")
        col.prop(s, "output_shape_key")
        col.prop(s, "output_distortion")
        row = layout.row()
        row.scale_y = 1.4
        row.enabled = s.source is not None and s.target is not None
        op = row.operator("lcd.register", icon="MOD_MESHDEFORM")
        op.source = s.source.name if s.source else ""
        op.target = s.target.name if s.target else ""
        for name in REGISTER_OPTIONS:
            setattr(op, name, getattr(s, name))
        layout.operator("lcd.disk_map", icon="UV")


class LCD_PT_landmarks(_LCDPanel, bpy.types.Panel):
    bl_label = "Landmarks"
    bl_parent_id = "LCD_PT_main"

    def draw(self, context):
        layout = self.layout
        s = context.scene.lcd
        st = landmarks.landmark_status(s.source, s.target, s.landmark_prefix)
        box = layout.box()
        if s.source is None and s.target is None:
            box.label(text="Pick a source and a target", icon="INFO")
        rows = ([(n, "CHECKMARK", "matched") for n in st.matched]
                + [(n, "ERROR", "target lacks it") for n in st.source_only]
                + [(n, "ERROR", "source lacks it") for n in st.target_only])
        if rows:
            grid = box.grid_flow(columns=2, even_columns=False, align=True)
            for name, icon, note in rows:
                grid.label(text=name, icon=icon)
                grid.label(text=note)
        elif s.source is not None or s.target is not None:
            box.label(text=f"No '{s.landmark_prefix}' vertex groups", icon="INFO")
        box.label(text=f"{len(st.matched)} matched, "
                       f"{len(st.source_only) + len(st.target_only)} missing")
        for role, names in (("source", st.unpaired_source), ("target", st.unpaired_target)):
            if names:
                box.label(text=f"Unpaired on {role}: " + ", ".join(names), icon="MOD_MIRROR")
        col = layout.column(align=True)
        row = col.row(align=True)
        row.prop(s, "new_landmark_name", text="")
        row.operator("lcd.add_landmark", text="Add", icon="ADD").name = s.new_landmark_name
        col.operator("lcd.mirror_landmarks", icon="MOD_MIRROR")


class LCD_PT_result(_LCDPanel, bpy.types.Panel):
    bl_label = "Last Run"
    bl_parent_id = "LCD_PT_main"

    @classmethod
    def poll(cls, context):
        return context.scene.lcd.summary.has_result

    def draw(self, context):
        r = context.scene.lcd.summary
        col = self.layout.column(align=True)
        col.label(text=f"{r.source} -> {r.target} ({r.method.title()})")
        col.label(text=f"Landmarks: {r.landmarks}, error {r.landmark_error:.4g} "
                       f"({100 * r.landmark_error_relative:.3g}% of size)")
        col.label(text=f"|mu| max {r.mu_max:.3f}, mean {r.mu_mean:.3f}")
        if r.flipped_faces or r.folded_faces:
            col.label(text=f"Flipped in the disk: {r.flipped_faces}, folded on the target: "
                           f"{r.folded_faces} (red, {FOLDED})", icon="ERROR")
        else:
            col.label(text="No folds", icon="CHECKMARK")
        if r.triangles and r.registered_faces < r.triangles:
            col.label(text=f"Registered {r.registered_faces} of {r.triangles} triangles "
                           f"(the rest carried, grey in {MU_COLOR})")
        for role, text in (("Source", r.done_source), ("Target", r.done_target)):
            if text:
                for line in mesh_info.wrapped(f"{role}: {text}"):
                    col.label(text=line)
        src = bpy.data.objects.get(r.source)
        keys = src.data.shape_keys if src is not None and src.type == "MESH" else None
        kb = keys.key_blocks.get(SHAPE_KEY) if keys is not None else None
        if kb is not None:
            col.prop(kb, "value", text=f"{SHAPE_KEY} (1: on the target)", slider=True)
        col.label(text=f"{r.seconds:.1f} s (solver {r.solver_seconds:.1f} s, "
                       f"mesh I/O {r.io_seconds:.2f} s)")
        if r.message:
            col.label(text=r.message, icon="INFO")


class LCD_PT_transfer(_LCDPanel, bpy.types.Panel):
    """Under the last run: bake the target's texture into the source's UVs, carry its keys."""

    bl_label = "Transfer"
    bl_parent_id = "LCD_PT_result"

    def draw(self, context):
        layout = self.layout
        s = context.scene.lcd
        src, tgt = s.source, s.target
        col = layout.column(align=True)
        if src is not None:
            col.prop_search(s, "source_uv_map", src.data, "uv_layers", text="Source UVs")
        col.prop_search(s, "image", bpy.data, "images", text="Image")
        row = col.row(align=True)
        row.prop(s, "size")
        row.prop(s, "margin")
        col.prop(s, "save")
        col.prop(s, "show_material")
        ready = src is not None and tgt is not None
        row = layout.row()
        row.enabled = ready
        _hand_over(row.operator("lcd.bake_texture", icon="TEXTURE"), s, BAKE_OPTIONS)
        row = layout.row()
        row.enabled = ready and tgt.data.shape_keys is not None
        _hand_over(row.operator("lcd.transfer_shape_keys", icon="SHAPEKEY_DATA"), s, ())


def _hand_over(op, s, options):
    """The panel's source, target and options into an operator button."""
    op.source = s.source.name if s.source else ""
    op.target = s.target.name if s.target else ""
    for name in TRANSFER_REGISTRATION + tuple(options):
        setattr(op, name, getattr(s, name))


classes = (LCD_PT_main, LCD_PT_landmarks, LCD_PT_result, LCD_PT_transfer)
register, unregister = bpy.utils.register_classes_factory(classes)
