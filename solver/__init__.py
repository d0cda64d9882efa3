"""LCD solver: landmark-constrained extremal maps between disk-topology surfaces.

Pure numpy/scipy/clarabel/cvxpy; never imports bpy. This module only re-exports what a
user of the library needs, grouped by pipeline stage (docs/math.md section 1); the
modules behind it hold the rest. Each name is imported on first use (PEP 562), so
``import solver`` and the command line load only the stages they run:
``from solver import register`` imports the registration and what it needs, nothing else.
"""

from importlib.util import find_spec as _find_spec

for _name in ("numpy", "scipy"):  # what every stage needs: without it, one line saying which Python to use
    if _find_spec(_name) is None:
        from ._environment import missing_dependency

        missing_dependency(ModuleNotFoundError(f"No module named '{_name}'", name=_name))
del _name

from ._lazy import lazy_exports as _lazy_exports
from .errors import LCDError, LandmarkError, MeshError, OptionError, SolveError

#: Where each public name lives (module relative to this package), by pipeline stage.
_HOMES = {
    # 1. mesh and landmark input, checks
    ".boundary_loop": ("boundary_loop",),
    ".io.read_mesh": ("Mesh", "read_mesh"),
    ".io.write_obj": ("write_obj",),
    ".landmarks": ("FacePoint", "landmark_from_weights", "landmark_positions", "match_landmarks",
                   "read_landmarks", "validate_landmarks"),
    ".validate": ("validate_mesh",),
    ".pieces": ("mesh_pieces", "what_it_is"),
    # 2. disk conformal map
    ".disk_conformal_map": ("disk_conformal_map",),
    # 3. alignment
    ".moebius": ("DiskMoebius", "fit_disk_moebius"),
    # 4.-6. the landmark map between disks: constraints, convex step, Beltrami solve
    ".beltrami_coefficient": ("beltrami_coefficient",),
    ".convex_step": ("harmonic_step", "teichmuller_step"),
    ".landmark_map": ("LandmarkMap", "LandmarkMapSolver", "LandmarkMapState", "iter_landmark_map", "landmark_map"),
    ".linear_beltrami_solver": ("LinearBeltramiSolver", "linear_beltrami_solve"),
    ".quadratic_differentials": ("quadratic_differential_rows",),
    # 7. registration and the dense correspondence, the fit to the surfaces
    ".fit": ("Fit", "FitSolver", "FitState", "fit", "iter_fit"),
    ".locate_points": ("PointLocator", "locate_points"),
    ".register": ("Progress", "Registration", "iter_register", "register"),
    # 8. transfer: morph, UVs, texture bake, shape keys
    ".bake": ("BakeResult", "bake_texture", "iter_bake_texture"),
    ".shape_transfer": ("relative_order", "transfer_offsets", "transfer_shape_keys"),
    ".transfer": ("transfer_corner_uvs", "transfer_positions"),
}
__getattr__, __dir__ = _lazy_exports(__name__, _HOMES)

__all__ = [
    # errors
    "LCDError", "LandmarkError", "MeshError", "OptionError", "SolveError",
    # 1. mesh and landmark input, checks
    "FacePoint", "Mesh", "boundary_loop", "landmark_from_weights", "landmark_positions", "match_landmarks",
    "mesh_pieces", "read_landmarks", "read_mesh", "validate_landmarks", "validate_mesh", "what_it_is",
    "write_obj",
    # 2. disk conformal map
    "disk_conformal_map",
    # 3. alignment
    "DiskMoebius", "fit_disk_moebius",
    # 4.-6. the landmark map between disks
    "LandmarkMap", "LandmarkMapSolver", "LandmarkMapState", "LinearBeltramiSolver", "beltrami_coefficient",
    "harmonic_step", "iter_landmark_map", "landmark_map", "linear_beltrami_solve",
    "quadratic_differential_rows", "teichmuller_step",
    # 7. registration and the dense correspondence, the fit to the surfaces
    "Fit", "FitSolver", "FitState", "PointLocator", "Progress", "Registration", "fit", "iter_fit", "iter_register",
    "locate_points", "register",
    # 8. transfer
    "BakeResult", "bake_texture", "iter_bake_texture", "relative_order", "transfer_corner_uvs",
    "transfer_offsets", "transfer_positions", "transfer_shape_keys",
]
