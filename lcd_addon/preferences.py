"""Add-on preferences (Edit > Preferences > Add-ons > LCD)."""

import bpy
from bpy.props import BoolProperty, FloatProperty

# The extension's root package (``bl_ext.<repo>.lcd`` when installed), parent of lcd_addon.
ROOT_PACKAGE = __package__.rpartition(".")[0]


class LCD_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = ROOT_PACKAGE

    mu_color_max: FloatProperty(
        name="|mu| colour range", default=0.5, min=0.01, max=1.0,
        description="lcd_mu_color runs from dark purple (|mu| 0) to yellow at twice the "
                    "mesh's median |mu|, or at this value if that is lower; folded faces are red")
    tick_seconds: FloatProperty(
        name="Work per UI tick (s)", default=0.05, min=0.005, max=1.0,
        description="How long an interactive run computes before letting the UI redraw")
    print_progress: BoolProperty(
        name="Print progress", default=True,
        description="Print the solver's stages to the console in background and scripted runs")

    def draw(self, _context):
        col = self.layout.column()
        col.prop(self, "mu_color_max")
        col.prop(self, "tick_seconds")
        col.prop(self, "print_progress")


class _Defaults:
    mu_color_max = 0.5
    tick_seconds = 0.05
    print_progress = True


def get(context=None):
    """The preferences, or their defaults when the add-on is registered without being enabled."""
    context = context or bpy.context
    addon = context.preferences.addons.get(ROOT_PACKAGE)
    return addon.preferences if addon is not None and addon.preferences is not None else _Defaults


classes = (LCD_AddonPreferences,)
register, unregister = bpy.utils.register_classes_factory(classes)
