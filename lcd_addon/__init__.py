"""The LCD add-on: landmark vertex groups, the register / disk-map operators and the sidebar.

Modules by role: ``properties`` (property groups), ``preferences``, ``operators``, ``panels``
(draw only), ``mesh_data`` (the only bpy <-> numpy bridge), ``landmarks`` (landmark tools),
``register_job`` (one registration run), ``face_values`` (triangles -> polygons, numpy only).
"""

from . import operators, panels, preferences, properties

_modules = (properties, preferences, operators, panels)


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
