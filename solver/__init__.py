"""LCD solver: landmark-constrained extremal maps between disk-topology surfaces.

Pure numpy/scipy/clarabel/cvxpy; never imports bpy. This module only re-exports what a
user of the library needs, grouped by pipeline stage (docs/math.md section 1); the
modules behind it hold the rest.
"""

try:  # what every stage needs: without it, say which environment to use (one line)
    import numpy as _numpy  # noqa: F401
    import scipy.sparse as _sparse  # noqa: F401
except ModuleNotFoundError as _e:
    from ._environment import missing_dependency

    missing_dependency(_e)

from .errors import LCDError, LandmarkError, MeshError, SolveError

# 1. mesh and landmark input, checks
from .boundary_loop import boundary_loop
from .io import Mesh, read_mesh, write_obj
from .landmarks import (FacePoint, landmark_from_weights, landmark_positions, match_landmarks, read_landmarks,
                        validate_landmarks)
from .validate import validate_mesh
from .pieces import mesh_pieces, what_it_is

# 2. disk conformal map
from .disk_conformal_map import disk_conformal_map

# 3. alignment
from .moebius import DiskMoebius, fit_disk_moebius

# 4.-6. the landmark map between disks: constraints, convex step, Beltrami solve
from .beltrami_coefficient import beltrami_coefficient
from .convex_step import harmonic_step, teichmuller_step
from .landmark_map import LandmarkMap, LandmarkMapSolver, LandmarkMapState, iter_landmark_map, landmark_map
from .linear_beltrami_solver import LinearBeltramiSolver, linear_beltrami_solve
from .quadratic_differentials import quadratic_differential_rows

# 7. registration and the dense correspondence, the fit to the surfaces
from .fit import Fit, FitSolver, FitState, fit, iter_fit
from .locate_points import PointLocator, locate_points
from .register import Progress, Registration, iter_register, register

# 8. transfer: morph, UVs, texture bake, shape keys
from .bake import BakeResult, bake_texture, iter_bake_texture
from .shape_transfer import relative_order, transfer_offsets, transfer_shape_keys
from .transfer import transfer_corner_uvs, transfer_positions

__all__ = [
    # errors
    "LCDError", "LandmarkError", "MeshError", "SolveError",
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
