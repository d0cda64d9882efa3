"""Property groups: the registration options, the panel's settings and the last run's summary
(``Scene.lcd``).

Every option of a registration is defined once, in :class:`RegisterOptions`: the scene's
settings and the ``lcd.register`` operator both inherit its annotations (as glTF-Blender-IO's
import and export operators share their base classes), the panel hands the settings to the
operator in a loop over :data:`REGISTER_OPTIONS`, and ``RegisterJob`` takes them by the same
names with the same defaults.
"""

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)

from .landmarks import DEFAULT_PREFIX

METHODS = (
    ("FIT", "Fit", "The Teichmüller map bent until the source follows the target surface between "
     "the landmarks (lips, nostrils, jaw): still one-to-one and landmark-exact"),
    ("TEICHMULLER", "Teichmüller", "Extremal map: the smallest, most uniform angle distortion "
     "that matches the landmarks"),
    ("HARMONIC", "Harmonic", "Landmark-constrained harmonic map: least stretching energy, distortion gathered at the landmarks"),
)

#: The layers a run writes on the source (named in the options that switch them).
UV_MAP = "LCD_Transfer"
SHAPE_KEY = "LCD_Target"
MU_ABS = "lcd_mu_abs"
MU = "lcd_mu"
MU_COLOR = "lcd_mu_color"
#: Boolean face attribute: the faces the map places (the others are carried along).
REGISTERED = "lcd_registered"
#: A vertex group with a vertex on the boundary loop to make the circle of the disk map.
OUTER_GROUP = "LCD_Outer"
FOLDED = "lcd_folded"
#: The UV map ``lcd.disk_map`` writes.
DISK_UV_MAP = "LCD_Disk"
#: UV maps the add-on writes itself: never a default for what it reads (the target's UVs,
#: the layout a bake goes into).
OWN_UV_MAPS = (UV_MAP, DISK_UV_MAP)


class RegisterOptions:
    """The options of a registration, shared by :class:`LCD_PG_settings` and ``lcd.register``.

    Scripts and the README call the operator's properties by these names.
    """

    method: EnumProperty(name="Method", items=METHODS, default="FIT")
    free_unmatched: BoolProperty(
        name="Free unmatched parts", default=True,
        description="Parts of either mesh with no counterpart on the other (a neck, ears) take "
                    "the distortion, so the face itself lines up (off: the plain extremal map)")
    landmark_prefix: StringProperty(
        name="Landmark prefix", default=DEFAULT_PREFIX,
        description="Vertex groups whose name starts with this are landmarks")
    uv_map: StringProperty(name="Target UV map", default="",
                           description="UV map of the target to transfer (empty: its active one, "
                                       f"never the add-on's own {UV_MAP} or {DISK_UV_MAP})")
    output_uv: BoolProperty(name="UV map", default=True,
                            description=f"Write the target's UVs on the source ({UV_MAP})")
    output_shape_key: BoolProperty(name="Shape key", default=True,
                                   description=f"Write the source morphed onto the target "
                                               f"({SHAPE_KEY})")
    output_distortion: BoolProperty(name="Distortion", default=True,
                                    description=f"Write {MU_ABS}, {MU}, {REGISTERED}, {FOLDED} "
                                                f"and the colour attribute {MU_COLOR}")


#: The names of the registration options, in the panel's order.
REGISTER_OPTIONS = tuple(RegisterOptions.__annotations__)


def option_defaults(options):
    """``{name: default}`` of the options an options class defines (:class:`RegisterOptions`,
    :class:`BakeOptions`): what the operator and its job use when one is not given."""
    return {name: prop.keywords["default"] for name, prop in options.__annotations__.items()}


class TransferRegistration:
    """The registration options a transfer needs when it has to register first (the same
    properties as :class:`RegisterOptions`, without the outputs)."""

    method: RegisterOptions.__annotations__["method"]
    free_unmatched: RegisterOptions.__annotations__["free_unmatched"]
    landmark_prefix: RegisterOptions.__annotations__["landmark_prefix"]
    uv_map: RegisterOptions.__annotations__["uv_map"]


#: The names of :class:`TransferRegistration`'s options.
TRANSFER_REGISTRATION = tuple(TransferRegistration.__annotations__)

SAVE_MODES = (
    ("AUTO", "Auto", "A PNG beside the .blend when it has been saved, else packed into it"),
    ("FILE", "PNG file", "A PNG beside the .blend (<image>.png)"),
    ("PACK", "Pack", "Packed into the .blend"),
)


class BakeOptions:
    """The options of a texture bake, shared by the scene's settings and ``lcd.bake_texture``."""

    source_uv_map: StringProperty(
        name="Source UV map", default="",
        description="The source's UV layout to bake into (empty: its active one, never "
                    f"{UV_MAP})")
    image: StringProperty(
        name="Target image", default="",
        description="The image to bake (empty: the image on the base colour of the target's "
                    "material)")
    size: IntProperty(name="Size", default=0, min=0, max=16384, subtype="PIXEL",
                      description="Width and height of the baked image (0: the target image's)")
    margin: IntProperty(name="Margin", default=8, min=0, max=256, subtype="PIXEL",
                        description="Texels grown around the UV islands")
    save: EnumProperty(name="Save", items=SAVE_MODES, default="AUTO",
                       description="Where the baked image goes")
    show_material: BoolProperty(
        name="Show on source", default=True,
        description="Give the source a material showing the baked image (object-linked "
                    "material slots: the mesh keeps its own materials)")


#: The names of the bake options.
BAKE_OPTIONS = tuple(BakeOptions.__annotations__)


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
                           description="Area-weighted mean Beltrami coefficient (the solver's summary)")
    flipped_faces: IntProperty(name="Flipped faces",
                               description="Source faces whose disk map is flipped (solver)")
    folded_faces: IntProperty(name="Folded faces",
                              description="Source triangles folded over on the target (the "
                                          f"solver's surface_folds; red in {MU_COLOR}, {FOLDED})")
    seconds: FloatProperty(name="Seconds", precision=2, description="Whole run, wall clock")
    solver_seconds: FloatProperty(name="Solver seconds", precision=2)
    io_seconds: FloatProperty(name="Mesh I/O seconds", precision=3,
                              description="Reading the meshes and writing the outputs")
    registered_faces: IntProperty(name="Registered triangles",
                                  description="Triangles of the source placed by the map (the "
                                              "others, other pieces and parts cut away, are carried)")
    triangles: IntProperty(name="Triangles", description="Triangles of the source")
    done_source: StringProperty(name="Source", description="What was done with the source mesh")
    done_target: StringProperty(name="Target", description="What was done with the target mesh")
    message: StringProperty(name="Message")


class LCD_PG_settings(RegisterOptions, BakeOptions, bpy.types.PropertyGroup):
    """The panel's choices; the buttons pass them to ``lcd.register`` and the transfers."""

    source: PointerProperty(name="Source", type=bpy.types.Object, poll=_is_mesh,
                            description="Mesh that receives the outputs")
    target: PointerProperty(name="Target", type=bpy.types.Object, poll=_is_mesh,
                            description="Mesh the source is mapped onto")
    new_landmark_name: StringProperty(name="Name", default="nose_tip",
                                      description="Name of the landmark to create")
    summary: PointerProperty(type=LCD_PG_summary)


classes = (LCD_PG_summary, LCD_PG_settings)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register():
    _register()
    bpy.types.Scene.lcd = PointerProperty(type=LCD_PG_settings)


def unregister():
    del bpy.types.Scene.lcd
    _unregister()
