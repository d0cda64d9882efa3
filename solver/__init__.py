"""LCD solver: landmark-constrained extremal maps between disk-topology surfaces.

Pure numpy/scipy/clarabel/cvxpy; never imports bpy. This module only re-exports.
"""

from .disk_conformal_map import disk_conformal_map
from .errors import LCDError, LandmarkError, MeshError, SolveError
from .landmarks import (
    FacePoint,
    landmark_from_weights,
    landmark_positions,
    match_landmarks,
    read_landmarks,
    validate_landmarks,
)
from .read_mesh import Mesh, read_mesh
from .register import Progress, Registration, iter_register, register
from .validate import validate_mesh

__all__ = ["LCDError", "LandmarkError", "MeshError", "SolveError"]
__all__ += ["FacePoint", "landmark_from_weights", "landmark_positions", "match_landmarks",
            "read_landmarks", "validate_landmarks", "Mesh", "read_mesh", "validate_mesh"]
__all__ += ["Progress", "Registration", "iter_register", "register"]
__all__ += ["disk_conformal_map"]

from .beltrami_coefficient import beltrami_coefficient, signed_areas
from .boundary_loop import boundary_loop, boundary_loops
from .convex_step import harmonic_step, teichmuller_step
from .landmark_map import LandmarkMap, LandmarkMapState, iter_landmark_map, landmark_map
from .linear_beltrami_solver import LinearBeltramiSolver, linear_beltrami_solve
from .moebius import DiskMoebius, fit_disk_moebius
from .quadratic_differentials import admissible_basis, quadratic_differential_rows

__all__ += ["beltrami_coefficient", "signed_areas", "boundary_loop", "boundary_loops", "harmonic_step", "teichmuller_step",
            "LandmarkMap", "LandmarkMapState", "iter_landmark_map", "landmark_map", "LinearBeltramiSolver",
            "linear_beltrami_solve", "DiskMoebius", "fit_disk_moebius", "admissible_basis",
            "quadratic_differential_rows"]

from .bake import BakeResult, bake_texture, iter_bake_texture
from .shape_transfer import transfer_offsets, transfer_shape_keys

__all__ += ["BakeResult", "bake_texture", "iter_bake_texture", "transfer_offsets", "transfer_shape_keys"]
