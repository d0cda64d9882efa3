"""The tolerances the solver decides by, in one place (as trimesh's ``tol``).

Each is a threshold that turns a floating-point quantity into a yes or no: whether a point
is a vertex, a barycentric coordinate zero, a face of zero area, a boundary in order. The
tests import the ones they check against (``tests/tolerances.py``). Parameters of a method
(step sizes, iteration counts, stopping rules) stay beside the method they tune.
"""

#: Barycentric coordinates must sum to 1 within this before being normalised.
BARY_SUM = 1e-6
#: Barycentric coordinates at or below this count as zero (the point is on an edge or vertex).
BARY_ZERO = 1e-12
#: Slightly negative barycentric coordinates from round-off, down to -this, are clipped to 0.
BARY_NEG = 1e-9
#: A point inside a face whose largest barycentric coordinate is within this of 1 is held
#: as that corner vertex by the Beltrami solve (tying a corner of weight ~1 to the other
#: two would divide by nothing).
BARY_CORNER = 1e-9
#: A point coincides with a vertex within this fraction of the bounding-box diagonal
#: (:func:`solver.landmarks.landmark_from_weights` returns the vertex then).
SNAP_REL = 1e-9
#: A face whose area is below this fraction of the squared bounding-box diagonal has zero
#: area (float64 round-off on coordinates of that size is ~1e-16).
ZERO_AREA_REL = 1e-14
#: A morphed triangle whose area is below this fraction of the mean morphed area has
#: collapsed: its normal is rounding noise, so it is counted apart from the surface folds.
COLLAPSED_REL = 1e-6
#: Two landmarks, or two targets, in the disk closer than this are the same point.
DISTINCT = 1e-12
#: A disk map's boundary goes once around the circle: its angle steps sum to `2 pi`
#: within this.
TURN = 1e-6
#: A map made the other way and inverted keeps the landmarks exact: within this in the disk.
LANDMARK_DISK = 1e-9
#: Point location: barycentric slack accepted as "inside" (points on an edge or at a vertex
#: land in either neighbour; the clamped coordinates then agree to rounding).
INSIDE = 1e-10
#: ... and for the texture bake's samples (:class:`solver.raster_locator.RasterLocator`),
#: whose clamped coordinates then differ from the exact ones by about this much, far below
#: a texel.
INSIDE_SAMPLE = 1e-9
#: Coordinates up to this magnitude (and meshes at least ``MIN_EXTENT`` across) keep the
#: squared areas the checks compute (coordinates to the fourth power) inside float64.
MAX_COORDINATE = 1e50
MIN_EXTENT = 1e-50
#: Landmark sets (solver.landmark_checks): a similarity fit leaves the shared pairs' sets
#: 0.04-0.12 of their spread apart; above this misfit the checks look for a mistake ...
LANDMARK_MISFIT = 0.15
#: ... and one is named when undoing it fits this many times better: a mirror image,
LANDMARK_FIT_GAIN = 2.0
#: every id minus one (shifting correct ids by one never fitted better than 0.68 times as
#: well on the benchmark pairs, 7 or 50 landmarks; ids one too large on ICT's smile 1.46),
LANDMARK_ONE_BASED_GAIN = 1.3
#: or swapping two landmarks back this many times better (one swapped pair on the shared
#: pairs: 0.33-0.88 -> 0.04-0.12).
LANDMARK_SWAP_GAIN = 2.5
#: Two landmarks closer than this share of their set's spread on one side ...
LANDMARK_NEAR = 1e-3
#: ... and this many times farther apart (relatively) on the other are a mistake.
LANDMARK_NEAR_RATIO = 10.0
#: A landmark inside a face of shape quality (4 sqrt(3) area / sum of squared edges, 1 for
#: an equilateral triangle) below this is inside a sliver.
LANDMARK_SLIVER = 1e-3
#: A triangle of landmarks turning over between the disks with both its areas above this
#: share of their set's spread squared (solver.landmark_checks.turned_triangles) cannot be
#: placed: on the ICT pair the nose tip moved 30-40 % of the way to the chin turns triangles
#: by up to 0.19 and is placed (max |mu| 0.94-0.95), moved past the mouth by 0.37 and the
#: staged map gives up after 17-25 s; the benchmark pairs' 7 landmarks turn none, their 50
#: shared ibug points (placed) up to 0.13.
LANDMARK_TURN = 0.3
#: ... or with both its shapes (4 sqrt(3) area / sum of squared edges, 1 for an equilateral
#: triangle) above this: a fat triangle turned inside out, which the spread-relative area
#: misses in dense sets (their neighbours' triangles are small against the whole set).
#: Measured (the disks the staged map starts from): correct sets turn triangles of shape up
#: to 0.17 (the 50 ibug points ICT and SFM share; 0.06 for 150 sampled points, 0.04 for
#: the 68 ibug points between ICT identities, none for the benchmark pairs' 7); a landmark
#: swapped with a neighbour or moved past it, 0.19-0.99, at least 0.29 in the dense sets.
LANDMARK_TURN_SHAPE = 0.3
