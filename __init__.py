"""LCD Blender extension: the package Blender loads. The add-on itself lives in ``lcd_addon``.

Imports are deferred to ``register()`` so importing this package (e.g. by test collection)
never pulls in ``bpy``.
"""


def register():
    from . import lcd_addon
    lcd_addon.register()


def unregister():
    from . import lcd_addon
    lcd_addon.unregister()
