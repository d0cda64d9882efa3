"""Named tolerances for the tests (one place, as trimesh's ``constants.tol``).

Relative tolerances are fractions of a mesh's bounding-box diagonal unless named otherwise.
The solver's own thresholds live in :mod:`solver.tolerances`; those a test checks against
are imported from there, not copied.
"""

from solver.tolerances import BARY_SUM, SNAP_REL  # noqa: F401  (re-exported for the tests)

#: Coordinates read from a text file must equal Python's float() of the same text exactly.
READ_EXACT = 0.0

#: Boundary vertices of a disk map lie on the unit circle to this (absolute, in the disk).
CIRCLE = 1e-9

#: A landmark lands on its target to this fraction of the bounding-box diagonal.
LANDMARK_REL = 1e-6

#: Floating-point agreement of two computations of the same quantity (absolute, O(1) values).
FLOAT = 1e-12

# --- extremal maps between disks ---
#: PCG-solved linear Beltrami maps against a direct solve (relative residual 1e-8).
SOLVE = 1e-6
#: max |mu| of a map whose landmarks are consistent with a disk Moebius map (the bar).
MOEBIUS_MU = 0.03
#: A converged Teichmueller map: this share of the faces away from the landmarks ...
CONSTANT_SHARE = 0.95
#: ... has |mu| within this relative distance of the median.
CONSTANT_SPREAD = 0.05
#: Closed-form extremal dilatation: median |mu| and the convex optimum k, relative.
EXTREMAL_MEDIAN = 0.02
#: Two exact convex solvers (interior point vs dual Newton) agree on mu to this.
CONVEX_AGREE = 1e-5

# --- the fit method ---
#: A known smooth deformation of a bumpy disk: the fit's mean error, in mean edge lengths,
#: is at most this (measured 0.21 at 1.5K faces) ...
FIT_RECOVERY = 0.35
#: ... and at most this share of the Teichmueller map's (measured 0.32; the Teichmueller
#: map is 0.65 edge lengths off).
FIT_GAIN = 0.5
#: The bumpy disk moved by an affine map: the fit's mean error in mean edge lengths
#: (measured 0.39; a template whose smoothing resists the affine part, 0.96; the
#: Teichmueller map 2.7).
FIT_AFFINE = 0.55
