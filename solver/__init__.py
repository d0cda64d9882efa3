"""LCD solver: landmark-constrained extremal maps between disk-topology surfaces.

Pure numpy/scipy/clarabel/cvxpy; never imports bpy. This module only re-exports.
"""

from .errors import LCDError, LandmarkError, MeshError, SolveError

__all__ = ["LCDError", "LandmarkError", "MeshError", "SolveError"]
