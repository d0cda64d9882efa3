"""File input and output of the command line and the scripts (as trimesh's ``exchange``).

:func:`read_mesh` reads OBJ and PLY meshes in file order; :func:`write_outputs` writes a set
of files all or nothing, and :func:`write_obj` an OBJ through it; :mod:`.registration_file`
defines the registration file (``RESULT.npz``: its arrays, written by ``register``, read by
``bake``). Landmark files are read by :func:`solver.landmarks.read_landmarks`.
"""

from .._lazy import lazy_exports as _lazy_exports

#: Where each public name lives (imported on first use: the command line imports
#: ``output_paths`` before numpy).
_HOMES = {".read_mesh": ("Mesh", "read_mesh"), ".write_obj": ("write_obj",),
          ".write_outputs": ("write_outputs",)}
__getattr__, __dir__ = _lazy_exports(__name__, _HOMES)

__all__ = ["Mesh", "read_mesh", "write_obj", "write_outputs"]
