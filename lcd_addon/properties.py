"""Property groups: the panel's settings and the last run's summary (``Scene.lcd``)."""

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)

METHODS = (
    ("TEICHMULLER", "Teichmüller", "Extremal map: the smallest, most uniform angle distortion "
     "that matches the landmarks"),
    ("HARMONIC", "Harmonic", "Landmark-constrained harmonic map: least stretching energy, distortion gathered at the landmarks"),
)


def _is_mesh(_self, obj):
    return obj.type == "MESH"


class LCD_PG_summary(bpy.types.PropertyGroup):
    """What the last registration did (shown in the panel, saved with the scene)."""

    has_result: BoolProperty(default=False)
    source: StringProperty(name="Source")
    target: StringProperty(name="Target")
    method: StringProperty(name="Method")
    landmarks: IntProperty(name="Landmarks", description="Landmark pairs constrained")
    landmark_error: FloatProperty(
        name="Landmark error", precision=6,
        description="Largest distance between a morphed source landmark and its target "
                    "landmark, in world units")
    landmark_error_relative: FloatProperty(
        name="Relative landmark error", precision=6,
        description="Landmark error divided by the target's bounding-box diagonal")
    mu_max: FloatProperty(name="Max |mu|", precision=4,
                          description="Largest Beltrami coefficient of the map over the faces")
    mu_mean: FloatProperty(name="Mean |mu|", precision=4,
                           description="Area-weighted mean Beltrami coefficient")
    flipped_faces: IntProperty(name="Flipped faces",
                               description="Source faces whose disk map is flipped (solver)")
    folded_faces: IntProperty(name="Folded faces",
                              description="Source faces folded over on the target (|mu| >= 1)")
    seconds: FloatProperty(name="Seconds", precision=2, description="Whole run, wall clock")
    solver_seconds: FloatProperty(name="Solver seconds", precision=2)
    io_seconds: FloatProperty(name="Mesh I/O seconds", precision=3,
                              description="Reading the meshes and writing the outputs")
    message: StringProperty(name="Message")


class LCD_PG_settings(bpy.types.PropertyGroup):
    """The panel's choices; the Register button passes them to ``lcd.register``."""

    source: PointerProperty(name="Source", type=bpy.types.Object, poll=_is_mesh,
                            description="Mesh that receives the outputs")
    target: PointerProperty(name="Target", type=bpy.types.Object, poll=_is_mesh,
                            description="Mesh the source is mapped onto")
    method: EnumProperty(name="Method", items=METHODS, default="TEICHMULLER")
    free_unmatched: BoolProperty(
        name="Free unmatched parts", default=True,
        description="Parts of either mesh with no counterpart on the other (a neck, ears) take "
                    "the distortion, so the face itself lines up (off: the plain extremal map)")
    landmark_prefix: StringProperty(name="Landmark prefix", default="LM_",
                                    description="Vertex groups whose name starts with this "
                                                "are landmarks")
    uv_map: StringProperty(name="Target UV map",
                           description="UV map of the target to transfer (empty: its active one)")
    output_uv: BoolProperty(name="UV map", default=True,
                            description="Write the target's UVs on the source (LCD_Transfer)")
    output_shape_key: BoolProperty(name="Shape key", default=True,
                                   description="Write the source morphed onto the target "
                                               "(LCD_Target)")
    output_distortion: BoolProperty(name="Distortion", default=True,
                                    description="Write lcd_mu_abs, lcd_mu and the colour "
                                                "attribute lcd_mu_color")
    new_landmark_name: StringProperty(name="Name", default="nose_tip",
                                      description="Name of the landmark to create")
    show_landmarks: BoolProperty(name="Landmarks", default=True)
    summary: PointerProperty(type=LCD_PG_summary)


classes = (LCD_PG_summary, LCD_PG_settings)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register():
    _register()
    bpy.types.Scene.lcd = PointerProperty(type=LCD_PG_settings)


def unregister():
    del bpy.types.Scene.lcd
    _unregister()
