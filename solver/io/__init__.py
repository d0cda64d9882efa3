"""File input and output of the command line and the scripts (as trimesh's ``exchange``).

:func:`read_mesh` reads OBJ and PLY meshes in file order; :func:`write_outputs` writes a set
of files all or nothing, and :func:`write_obj` an OBJ through it; :mod:`.registration_file`
defines the registration file (``RESULT.npz``: its arrays, written by ``register``, read by
``bake``). Landmark files are read by :func:`solver.landmarks.read_landmarks`.
"""

from .read_mesh import Mesh, read_mesh
from .write_obj import write_obj
from .write_outputs import write_outputs

__all__ = ["Mesh", "read_mesh", "write_obj", "write_outputs"]
