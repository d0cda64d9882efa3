"""The fit method: the landmark map bent towards the target surface (docs/math.md section 11).

The Teichmueller map knows the landmarks and the two conformal structures, not where the
target surface is between the landmarks. The registration ``phi_T^-1 o f o phi_S`` always
lands on the target surface, so what decides its accuracy is which target point each
source point goes to. The fit takes that from a free template, as non-rigid ICP does, and
keeps the map itself in the space the paper models:

1. **Template** (a viscoelastic non-rigid ICP, after MeshMonk, White et al., Sci. Rep. 9,
   2019): the source, aligned on the landmarks (:func:`solver.fit_start.start_positions`:
   the similarity, or towards the affine map where the landmarks bear it out), is pulled
   towards the target,
   each template point towards the affinity-weighted average of its nearest target points
   in position and normal (the source's rim towards the target's rim, matched there in
   position and direction along it), weighted by how well the normals agree and by an
   inlier weight that falls with the distance as the iterations go on. The pulls first
   move a global affine part of the displacement (a weighted least-squares affine step, as
   affine ICP takes); the rest of each pull is smoothed by repeated neighbour averaging and
   added to the rest of the displacement, which is smoothed the same way ("viscous" and
   "elastic" smoothing), so
   the smoothing resists bending only. The number of averaging rounds, the stiffness,
   decreases geometrically over the iterations, and the template is fitted in layers of
   growing resolution (voxel subsets of the source, the displacement carried to the rest
   by inverse-distance weights), each layer's displacement measured from where the
   previous layer left the template. After every update a smooth correction (Gaussian
   bumps centred on the landmarks) puts the template's landmarks exactly on the target's.
2. **Projection** (after each layer but the first, ``PROJECTED``): each template vertex's
   closest target point gives a target-disk position `t_i`; the map pulled towards them is
   the linear Beltrami solve of the Teichmueller coefficient with a pull `sum c_i |f_i - t_i|^2`
   (:meth:`LinearBeltramiSolver.solve`, landmarks exact, boundary sliding on the circle),
   where the confidence `c_i` is 0 for parts with no counterpart: template vertices far
   from the target (``DATA_DISTANCE``), those whose closest point is on the target's
   boundary (but the source's rim, sent where the template's rim meets the target's, on
   the circle) or in its hole fans, the source's own hole fans, the corners of triangles
   the `t_i` fold and of template triangles whose closest points squeeze them
   (``SQUEEZE``). Where that map folds or its coefficient exceeds ``MAX_MU``, patches
   around those faces are solved again by the linear Beltrami system for the capped
   coefficient (the hole fans filled conformally), the rest held (the idea of Lam and Lui's
   quasi-conformal hybrid registration, SIAM J. Imaging Sci. 7(4), 2014: move the
   coefficient, rebuild the map). The level's map then moves from the current one towards
   that map along the straight path between them (the boundary along the circle) as far
   as it stays valid: fold-free, landmark-exact, within ``MAX_MU + MU_SLACK`` in the disk,
   folding over on the target surface no more often than the start; where it stops short, the
   pull is dropped around the faces that stopped it and the map pulled again. Every map
   passed through is valid; a fold-free PL map is the linear Beltrami solution for its
   own coefficient (docs/math.md section 11), so every one is in the paper's space.

Tried and measured on benchmarks/pairs.py (error in target outer-eye distances, mean over
the scored points; ict_smile / ict_sfm / ict_identity / sfm_identity / sfm_ict; Teichmueller
0.083 / 0.042 / 0.061 / 0.023 / 0.052, closest point 0.120 / 0.038 / 0.065 / 0.028 / 0.050):

- Gauss-Newton on the disk map for the membrane energy of the 3D displacement from the
  aligned source (the map on the surface by construction): steps fold the disk map in the
  small triangles long before the energy is low; with the mu-projection it crawls (ict_smile
  0.083 -> 0.070 in 5 rounds), and that energy's minimum is not the true correspondence
  (ICT smile: 55 at error 0.060 against 84 at the truth).
- Point-to-plane non-rigid ICP with membrane or bending stiffness on the template
  (annealed 30 -> 0.1): ict_smile 0.088 from the aligned source, 0.060 from the Teichmueller
  map; 0.022 only after a whole-surface similarity ICP, which in turn hurts ict_identity
  (0.066) and ict_sfm. Coupling the template to the Teichmueller map, 0.035-0.05.
- The viscoelastic template (above), full resolution, no layers: 0.050 / - / 0.049;
  layers (50/75/100 % of the vertices) make the smoothing act at large scale first:
  0.030 / 0.039 / 0.018 / 0.011 / 0.043 with 90 iterations, 0.032 / 0.039 / 0.018 / 0.013 /
  0.043 with 60. Smoothing by an implicit heat step instead of averaging rounds:
  0.033 / 0.042 / 0.020 / 0.019 / 0.044. Landmarks as a force instead of the exact
  correction: ict_sfm 0.031-0.037 depending on the weight (an over-relaxed pull, unstable
  above 10), the others no better. Symmetric (target-to-template) correspondences and
  inlier weights: no gain; zero force at the source's unmatched parts and the target's
  boundary: worse on the homologous pairs (ict_smile 0.033 -> 0.040).
- The projection: smoothing mu (Laplacian, weight 0.5) moves the rebuilt map far from the
  fit where |mu| is large (sfm_ict 0.043 -> 0.064-0.085); capping alone costs little. The
  current coefficient as the pull's regulariser (instead of the Teichmueller one) drifts
  level by level (sfm_ict 0.044 -> 0.058). A global rebuild from the capped coefficient,
  damped towards the current one where it folds: the same errors, 3-5x the time (74K faces,
  15 s of projection), and at 74K more surface folds than the start.
- The previous version of this module (smoothing of the whole displacement, a level kept
  whole or not at all): 0.029 / 0.042 / 0.018 / 0.012 / 0.044; on ict_sfm no level was
  kept (each folded over on the target more often than the Teichmueller map). Tried since,
  on the two tuned pairs: the affine part of the displacement left out of the elastic
  smoothing (ict_smile 0.029 -> 0.018) but accumulated as the smoothing's own, so that the
  shear the landmarks ask for reaches the rim (a bumpy disk whose rim stays put: 0.65 mean
  edges off, the Teichmueller map's error); as its own affine ICP step instead: 0.014 and
  0.21 edges. Inlier weights from the median distance alone (``k = 4`` throughout): ict_sfm
  0.032, ict_smile 0.045 (its periphery starts far off); MeshMonk's flags (no pull to the
  target's rim), normalised (weighted-average) force smoothing, inlier weights from a
  fixed share of the landmarks' radius or the local median: each worse on one of the two.
  The projection: a level kept only whole, or taken back to the previous map around new
  folds (ramped over a few rings): ict_sfm 0.035, levels 2-3 still failing, their pulled
  maps folding where the ICT neck and nostrils, which SFM lacks, meet trusted points; the
  straight-path line search above: 0.027-0.029, every level moving.
- Not pulling the corners of template triangles that the closest points squeeze
  (``SQUEEZE``): ict_sfm 0.032 -> 0.029 on a Teichmueller start of 0.040 (the start of a
  day earlier, 0.042: 0.028 either way). Tried and dropped: trust cut to its largest
  piece after an opening (removing islands of trusted vertices in the neck), no pull near
  the landmarks, a denser set of target points to seek correspondences among (edge
  midpoints; ict_smile 0.014 -> 0.021, ict_sfm 0.029 -> 0.031), 30 or 40 iterations
  (ict_smile 0.024, 0.023), a projection after the last level only (ict_sfm 0.038), a
  looser pulled solve (fine at 18.6K faces, but at 298K it folds thousands of small disk
  triangles and the fit barely moves), a pull towards the current map where none is
  trusted (ict_smile 0.047).
- Tried since: the first layer not projected (``PROJECTED``; kept), a CG tolerance of
  1e-5 (kept), fewer template iterations on the finest layer (25/15/10 of 50: ict_sfm
  0.027, but ict_identity 0.014 -> 0.016 and a surface fold on sfm_identity), smaller
  layers (at most 6000 points: ict_smile 0.015, ict_sfm 0.029-0.030; 20/50/100 %: ict_sfm 0.039),
  correspondences picked among 8 candidates kept over 2-4 iterations (ict_smile 0.015 -
  0.017), a looser nearest-neighbour search (``SEARCH_EPS`` 1: ict_sfm 0.037), and on the
  MediaPipe pair (below) a denser set of target points (the target subdivided: 0.050),
  affine steps weighted by a tight inlier weight (0.038, but ict_smile 0.017-0.020), no
  affine step (0.033, ict_smile 0.024), the rim not pulled (0.053).
- Chosen (this module), by ``register`` on the Teichmueller starts of 2026-12-17: 0.014 /
  0.029 / 0.014 / 0.012 / 0.044 (Teichmueller 0.083 / 0.040 / 0.060 / 0.023 / 0.051;
  held-out pairs as they came), surface folds before the unfold stage 14 / 12 / 3 / 1 / 17
  (Teichmueller 17 / 17 / 8 / 3 / 21), none after it; ict_smile at 298K faces 0.020. On
  the held-out ICT -> MediaPipe pair (6 lip points, a target of 468 vertices) 0.054
  against the Teichmueller map's 0.049: the template lifts the bottom of ICT's lower lip
  (ibug 58) by 0.15 eye distances onto MediaPipe's upper inner lip (the similarity-aligned
  source is 0.019 off there); the version before the affine step and the falling inlier
  weights came in (commit ``3db1982``) had 0.013, with 4 surface folds after the unfold.
  Why (measured): the first affine step maps the template by a linear part of diagonal
  1.04 / 0.77 / 0.65 (x / height / depth), driven by the pulls of template points whose
  nearest target vertex is on the target's rim (ICT's neck and ears beyond MediaPipe's
  mask; the lowest tenth pulls 7.7, the next 3.0, the rest 1.1-1.7); without them its
  diagonal is 1.01 / 1.00 / 0.97. The next steps of the first layer move ibug 58 up by
  0.05-0.1 (target units) each, 1.2 in all; in the last layer its template normal points
  straight down and its correspondence is the underside of MediaPipe's open upper lip
  (its vertices 12, 38, 268).
  ict_sfm's template has the same pulls (lowest tenth 85, the rest 12-17) and keeps ibug
  58. Tried on the affine step (MediaPipe / ict_sfm / ict_identity): those points and the
  rim left out 0.033 / 0.031 / 0.016 and a surface fold on sfm_identity; those points only
  0.038 / 0.031 / 0.015; only where farther than the median pull 0.037 / 0.030 / 0.014
  (ict_sfm's chin 0.114 -> 0.081, its brows about 0.01 worse each); their weight divided
  by ``1 + d^2 / median d^2`` 0.040 / 0.030; the final inlier weight for them 0.055 /
  0.030 / 0.014; on every pull, Cauchy weights 0.037 / 0.032, Huber 0.052 / 0.031, a
  reweighted fit 0.054 / 0.031, a similarity step 0.053 / 0.032, the landmarks as rows of
  the fit 0.053 / 0.030 (ict_smile 0.015). The rim not pulled 0.053; no falling inlier
  weights 0.053. sfm_identity: its error is on the rim (0.047 there against a mean of
  0.012, rings 4-15 of faces from it 0.022-0.005) and lies along it (0.043 of the rim's
  0.045 after the template), where the closest point of the target's rim says nothing;
  hence the rim matched in direction too (0.0111).
- Where sfm_identity's 0.0111 comes from (3449 vertices; by stage: the similarity-aligned
  source 0.0318, the template after the second layer 0.0177, after the third 0.0109, the
  projected map 0.0111, after the unfold 0.0111: the projection adds 0.0002, all on the
  rim, 0.0359 -> 0.0399; by place, rings of vertices from the rim: rim 0.040, rings 1-3
  0.032, 4-7 0.021, 8-15 0.0049, beyond 0.0021; MeshMonk after its rigid step 0.030 /
  0.022 / 0.0046 / 0.0012 / 0.0013). Half of it is one side of the periphery (the rim's
  stretch with x < 0, rings 0-15: 0.0079 of the mean), slid along the surface (its normal
  part 0.001) by about a vertex spacing from where the similarity put it, there from the
  start: the surface shows no such slide. Started from the aligned source turned by the
  rotation part of the best affine map onto the true rim (-4.75, -1.38, 1.55 degrees),
  the template reaches 0.0026, and from the best affine map onto all true partners
  0.0034; from whole-surface rigid ICP (one way or both ways, with or without the
  landmarks) it turns by 0.5 degrees and the template stays at 0.0108-0.0115. Affine ICP
  of the aligned source (10 steps, landmarks as rows, inlier weights ``k = 4``) before the
  layers: sfm_identity 0.0098 (with the symmetric rim below 0.0046), SFM mean -> random00
  0.0143 -> 0.0033, ict_identity 0.0122, but ict_smile 0.0143 -> 0.0158 and, with the
  symmetric rim, ict_sfm 0.037 with 2 surface folds: not taken. Symmetric correspondences
  on the whole surface too (MeshMonk's): ict_smile 0.0134, sfm_identity 0.0102, but
  sfm_ict 0.051, ict_sfm 0.031. The rim pulled only across the target's rim (its along
  part left to the smoothing): 0.0121; pulled as the rest of the surface: template 0.0126;
  at half weight 0.0114. Symmetric rim affinities (``RIM_PUSH``) at 0.3 / 0.5 / 0.7 of the
  push: sfm_identity 0.0108 / 0.0105 / 0.0105, sfm_ict 0.0383 / 0.0378 / 0.0380, ict_sfm
  0.0290 / 0.0297 / 0.0299, ict_identity 0.0134 / 0.0133 / 0.0133, ict_smile and
  ict_mediapipe within 1 %: 0.5 taken. Then the projection's loss on the rim (template
  0.032, map 0.035 there): the map's rim sent where the template's rim meets the
  target's (``FitSolver._rim_targets``): ict_smile 0.01432 -> 0.01425, ict_sfm 0.02973 ->
  0.02974, ict_identity 0.01337 -> 0.01325, sfm_identity 0.01052 -> 0.01044, sfm_ict
  0.03776 -> 0.03766, ict_mediapipe 0.04881 -> 0.04881.
- The template's start (the landmark similarity), tried again on sfm_identity (0.01044 by
  ``register`` on 2026-12-17; held-out checks SFM mean -> random00 0.01383 and ICT random00
  -> random01, vertex i <-> i, 0.02585). The error responds to the start as a snap, not
  smoothly: the similarity start turned (with the translation) by a share of the polar
  rotation of the best affine map onto all true partners (-3.35, -0.58, 0.87 degrees,
  measuring only) gives, for shares 0 / 0.5 / 0.7 / 0.85 / 1 / 1.5, 0.0105 / 0.0107 /
  0.0104 / 0.0042 / 0.0041 / 0.0048 (the rim's affine rotation 0.0055, the rotation alone
  about the centroid 0.0065). Every estimate of that rotation from the data falls short of
  the snap (the rotation about x, of the affine map from the similarity start): ICP of the
  aligned source before the layers, on 1500 voxel-sampled points, 8 rounds, with the
  template's own correspondences (point-to-plane, inlier weights ``k = 4``), the rim's and
  the landmarks as rows: rigid -0.5, affine -1.7 (-2.1 to -2.4 without the landmark rows or
  with the rim weighted 3-10 times, 20-40 rounds the same); trimmed symmetric closest points
  instead, rim both ways: at most -1.4; the affine map of the 7 landmarks -0.8, the
  similarity without one landmark at most 0.7 from it, the template's own affine part after
  its last layer -2.3. As starts, by ``register`` (sfm_identity / SFM mean -> random00 /
  ict_smile / ict_identity / ICT random00 -> random01): rigid 0.0111 / 0.0122 / 0.0142 /
  0.0136 / 0.0249, affine 0.0114 / 0.0113 / 0.0143 / 0.0131 / 0.0247 (the closest-point
  variants on the two SFM pairs: rigid 0.0109 / 0.0138, similarity 0.0112 / 0.0136, affine
  0.0113 / 0.0114, the affine's rotation alone 0.0113 / 0.0135): each helps a held-out pair
  and makes sfm_identity worse, and the step's own measures (its trimmed surface and rim
  residuals fall on both SFM pairs alike) cannot tell the two apart; on the cross-model
  pairs the rim rows drag the start off (closest points, the ICT -> SFM start 0.052 -> 0.27,
  its landmarks' RMS residual 0.028 -> 0.25 of the eye distance). The template's data term after its last
  layer does tell the snapped start (0.0024 of the eye distance, against 0.0031), after the
  first layer it does not (0.0115 against 0.0116): scoring candidate starts needs a whole
  template per candidate. A rim matched by arc length is no better than the similarity
  (the arc-length parametrisations of the two rims disagree by 0.053 eye distances, the
  similarity's rim 0.055 off). None taken.
- The landmarks' own residual instead (:mod:`solver.fit_start`): the start from the
  landmark affine map, with ``register`` (the error as above; medians over the start and
  three starts turned by 0.5 degrees about random axes, since the result moves by up to
  10 % between such starts: the similarity's sfm_identity 0.0104-0.0111, ict_smile
  0.0135-0.0151, ict_identity 0.0127-0.0157). Everywhere: sfm_identity 0.0097, SFM mean ->
  random00 0.0041, but ict_smile 0.0195 (the smile's mouth corners fitted into a shear of
  the face), ICT -> MediaPipe 0.029 unturned and 0.047-0.049 turned (no gain), the bumpy
  disk of tests/test_fit.py 0.19 -> 0.36 mean edges (its rim, which the truth keeps,
  moved by the interior's affine map). Only where the affine map predicts left-out
  landmarks better than the similarity (median; RMS: nowhere, the nose tip left out
  leaves the depth undetermined): the two SFM pairs and ICT random00 -> random01, not
  ict_smile (0.108 against 0.054) or the cross-model pairs. Blended back to the
  similarity towards the rim (full affine from the landmarks' median distance from the
  rim inwards): sfm_identity 0.0063, SFM mean -> random00 0.0061, the bumpy disk 0.13,
  but the same disk moved by an affine map 1.18 mean edges (the test's bound 0.55): hence
  the rim's own share, the one of 0, 1/4, ..., 1 that brings it nearest the target's rim
  (there 1). Taken: sfm_identity 0.0106 -> 0.0063, SFM mean -> random00 0.0139 -> 0.0062,
  ICT random00 -> random01 0.0259 -> 0.0250; the other five pairs bit-identical.
"""

import time
from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import numpy as np
import scipy.sparse as sp

from .beltrami_coefficient import beltrami_coefficient, fold_free, signed_areas
from .boundary_loop import boundary_loop
from .closest_points import ClosestLoopPoints, ClosestPoints
from .fit_guard import between
from .fit_start import start_positions
from .landmark_map import LandmarkConstraints
from .landmarks import landmark_positions
from .multilevel import SmoothingSolver
from .locate_points import PointLocator
from .run_generator import run_generator
from .tolerances import LANDMARK_DISK
from .unfold import face_normals, surface_folds
from .unmatched import hole_fans
from .vertex_faces import faces_at

#: Share of the source vertices in each template layer; of ``MAX_LAYER_POINTS`` when the
#: source has more (the rest then follow the finest layer by interpolation, and the
#: smoothing, counted in neighbour rounds, keeps its extent on the surface).
LAYERS = (0.3, 0.6, 1.0)
MAX_LAYER_POINTS = 12000
#: A coarse layer's displacement carried to the other vertices is smoothed by this many
#: rounds of one-ring averaging (inverse-distance weights alone leave it piecewise flat).
CARRY_ROUNDS = 10
#: A coarse layer searches its correspondences with normals averaged over 6 neighbours
#: (measured: without, ict_smile 0.029 -> 0.030, ict_sfm 0.031 -> 0.035; the identity
#: then drifts by 2.7e-4 of the diagonal, see tests/test_register.py).
SMOOTH_NORMALS = True
#: Template iterations over all layers, and the averaging rounds of the first (decreasing
#: geometrically to 1 at the last).
ITERATIONS = 60
SMOOTHING_START = 60
#: Neighbours averaged by the smoothing, and target points averaged into a correspondence.
NEIGHBOURS = 10
CORRESPONDENCE_NEIGHBOURS = 3
#: The rim's correspondences are symmetric: each template rim point's affinities to its
#: nearest target rim vertices (weight ``1 - RIM_PUSH``) and those of the target rim
#: vertices that have it among their nearest template rim points (``RIM_PUSH``), so that
#: the whole target rim is covered, not only where the template's rim happens to be
#: (measured, template and projection: sfm_identity 0.0111 -> 0.0105, sfm_ict 0.0430 ->
#: 0.0378, ict_identity 0.0138 -> 0.0133; see the module docstring).
RIM_PUSH = 0.5
#: A target rim vertex draws a template rim point only when nearer to it than this many
#: times the point's distance to the farthest of its own nearest target rim vertices (a
#: stretch of rim the template lacks, a neck or ears beyond a face mask, draws nothing).
RIM_REACH = 2.0
#: Relative slack of the nearest-neighbour search (an approximate search is faster).
SEARCH_EPS = 0.2
#: Nearest target vertices whose faces the projection searches for closest points.
CLOSEST_K = 1
#: Normals enter the correspondence search scaled by this fraction of the RMS radius of the
#: target's landmarks (a unit normal is then worth that length).
NORMAL_SCALE = 0.3
#: Radius of the landmark correction's Gaussian bumps, in units of the smallest distance
#: between two landmarks.
LANDMARK_RADIUS = 0.5
#: The projection trusts a template vertex closer to the target than this many times the
#: median distance (and at least ``DATA_FLOOR`` of the landmarks' RMS radius).
DATA_DISTANCE = 5.0
DATA_FLOOR = 0.01
#: A template triangle whose closest target points span less than this share of its area
#: is squeezed: its corners are not pulled (measured on ict_sfm: 0.032 -> 0.029, the ICT
#: neck no longer pulled onto the SFM chin; ict_smile unchanged).
SQUEEZE = 0.1
#: Weight of the pull towards the template's disk positions, per vertex, against the
#: Beltrami energy. Both put O(1) on the system's diagonal, but for a smooth change of the
#: map the pull's total grows with the vertex count and the energy's does not: the pull is
#: relatively stronger on finer meshes (not resolution independent).
PULL = 1.0
#: Bound on |mu| of the fitted maps.
MAX_MU = 0.95
#: The faces of the pulled map that fold or exceed ``MAX_MU`` are re-solved on patches
#: grown by these many rings of faces in turn (the rest of the map held), for the
#: coefficient capped ``MU_SLACK`` below the bound (the discrete solve follows its
#: coefficient only that closely; the line search takes no map past ``MAX_MU``).
UNTANGLE_RINGS = (2, 4, 8, 16)
MU_SLACK = 0.02
#: Inlier weights of the correspondences: ``exp(-d^2 / (2 k median(d^2)))`` with ``k``
#: falling geometrically from ``INLIER_START`` to ``INLIER_END`` over the iterations: at
#: first every point pulls (the template has to travel), at the end a point much farther
#: from its correspondence than the rest (a neck, ears, a nostril the target lacks) barely
#: pulls (measured: ict_sfm template 0.050 -> 0.036, ict_smile unchanged; a constant
#: ``k = 4`` gives ict_sfm 0.032 but leaves the periphery of ict_smile behind, 0.050).
INLIER_START = 1000.0
INLIER_END = 4.0
#: The projection's steps: at most ``DESCENT_ROUNDS`` pulls, each followed as far along
#: the straight path from the current map as these shares allow (the first that gives a
#: valid map), the pull dropped within ``DESCENT_RINGS`` rings of the faces that stopped it.
DESCENT_ROUNDS = 4
LINE_STEPS = (1.0, 0.7, 0.5, 0.35, 0.25, 0.12, 0.06)
DESCENT_RINGS = 2
#: A share whose map folds more faces than the start within this many rings of the faces
#: folded at the start or at a larger share is refused before the full count.
WATCH_RINGS = 2
#: Conjugate-gradient tolerance of the pulled Beltrami solves, and their tangent-line
#: rounds (at 298K faces a pulled map solved to 1e-4 in one round folds thousands of the
#: disk's smallest triangles, and the line search barely moves: ict_smile 0.072 against
#: 0.020). 1e-5 against 1e-6: the same errors on the six pairs of benchmarks/pairs.py
#: (18.6K faces) and on ict_smile at 298K (0.0203). The solves are conjugate gradients
#: preconditioned by the diagonal, started from the last map
#: (:class:`solver.multilevel.SmoothingSolver`): the pull makes the system well
#: conditioned wherever it acts, so no system is factored (measured on the captured fit
#: of the ICT smile pair, CPU time of the projections, factored and CG-preconditioned by
#: the factor against diagonal-preconditioned: 18.6K faces 0.62 -> 0.45 s, 1 factorisation
#: and 18 CG steps against 112 steps; 74K 6.65 -> 5.39 s, 1 and 40 against 314; 298K
#: 32.6 -> 19.2 s, 2 factorisations against 472 steps; ict_smile's error unchanged at each size, 0.0143,
#: 0.0207, 0.0202).
CG_RTOL = 1e-5
SLIDE_ROUNDS = 2
#: Layers after which the disk map is projected towards the template: all but the first
#: (whose template is still far from the target; the next layer starts from it all the
#: same). Measured, against projecting every layer: the same errors on ict_smile (0.0143,
#: 18.6K and 0.0203 at 298K faces), ict_identity, sfm_identity and sfm_ict, ict_sfm 0.0287
#: -> 0.0293, ict_mediapipe 0.0550 -> 0.0536; the fit's CPU time 2.28 -> 1.85 s at 18.6K
#: faces, 50.0 -> 27.9 s at 298K.
PROJECTED = (False, True, True)


class FitState(NamedTuple):
    """What :func:`iter_fit` reports after each template iteration.

    Attributes
    ----------
    level : int
        Template layer, 1-based.
    n_levels : int
    iteration, n_iterations : int
        Template iteration (over all layers) and their number.
    smoothing : int
        Averaging rounds of this iteration (the stiffness).
    template_distance : float
        Mean distance from the template to its correspondences (target units).
    w : (n,2) float64
        The current disk map: fold-free, landmark-exact (it changes after each projected layer).
    message : str
    """

    level: int
    n_levels: int
    iteration: int
    n_iterations: int
    smoothing: int
    template_distance: float
    w: np.ndarray
    message: str = ""


@dataclass
class Fit:
    """Result of :func:`fit`.

    Attributes
    ----------
    w : (n,2) float64
        The fitted disk map (source disk -> target disk): fold-free, landmark-exact,
        boundary on the unit circle.
    mu : (m,) complex128
        Its Beltrami coefficient, `|mu| <= MAX_MU`.
    template : (n,3) float64
        The final template (target coordinates).
    levels : list of dict
        One per projected layer (``PROJECTED``): ``level`` (the layer, 1-based),
        ``points`` (template vertices), ``smoothing`` (averaging rounds at its start),
        ``residual`` (mean distance from the registration to the template over the
        trusted vertices, target units), ``template_distance`` (mean
        distance from the template to the target), ``trusted`` (share of vertices pulled),
        ``mu_mean``, ``mu_max`` (of the level's map), ``accepted`` (False: no step towards
        the template gave a valid map, fold-free, landmark-exact and with no more surface
        folds than the start, and the level kept the previous map), ``surface_folds``.
    seconds : dict
        'setup' (the solver's own), 'template' (the template chain's set-up and
        iterations, wherever it ran: :class:`TemplateChain`), 'template_wait' (waiting for
        a chain made elsewhere), 'projection', 'total' (the time spent in this process).
    """

    w: np.ndarray
    mu: np.ndarray
    template: np.ndarray
    levels: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)


class _Layer(NamedTuple):
    idx: np.ndarray  # (K,) source vertices of the layer
    avg: sp.csr_matrix  # (K,K) neighbour averaging
    normals_avg: Optional[sp.csr_matrix]  # (K,K) normal smoothing of a coarse layer, or None
    lm_pos: np.ndarray  # (k,3) rows of idx holding each landmark's corners
    rim: np.ndarray  # (r,) rows of idx on the source's boundary


class TemplateStep(NamedTuple):
    """What :meth:`TemplateChain.steps` yields: one per template iteration (``template``
    None), and after each layer its template (``template`` (n,3), ``iteration`` the
    layer's last)."""

    level: int  # the layer, 1-based
    iteration: int  # over all layers, 1-based
    smoothing: int  # averaging rounds of the iteration
    distance: float  # mean distance from the template to its correspondences
    seconds: float  # the chain's time so far (its set-up and iterations)
    template: Optional[np.ndarray] = None
    points: int = 0  # the layer's template vertices
    start_smoothing: int = 0  # averaging rounds at the layer's start


def template_steps(V_s, F_s, V_t, F_t, b_s, b_t, fans_s=None, fans_t=None):
    """Generator: the :class:`TemplateStep` of a :class:`TemplateChain` made here, what a
    worker process streams (:func:`solver.worker.start_iter`) while its caller makes the
    disk maps and the landmark map, which the chain never reads, and then projects each
    layer's template while the worker makes the next. Parameters are those of the chain."""
    yield from TemplateChain(V_s, F_s, V_t, F_t, b_s, b_t, fans_s=fans_s, fans_t=fans_t).steps()


class TemplateChain:
    """The fit's free template (the module docstring's step 1): the landmark-aligned
    source (:func:`solver.fit_start.start_positions`) pulled onto the target over
    ``ITERATIONS`` iterations in ``LAYERS``.

    It reads the two surfaces and their landmarks, never a disk map, so it can be made
    before them, in another process (:func:`template_steps`); :class:`FitSolver` projects
    the disk map towards each layer's template.

    Parameters
    ----------
    V_s : (n,3) float64
    F_s : (m,3) int64
    V_t : (n_t,3) float64
    F_t : (m_t,3) int64
    b_s, b_t : sequence of int or FacePoint
        As for :class:`FitSolver`.
    fans_s, fans_t : (m,) bool and (m_t,) bool, optional
        :func:`solver.unmatched.hole_fans` of the source and the target (computed here otherwise).

    Attributes
    ----------
    X : (n,3) float64
        The source aligned on the landmarks (the first template).
    start : str
        How: 'similarity', 'affine' (:func:`solver.fit_start.start_positions`) or
        'translation' (fewer than 3 landmarks).
    seconds : float
        Time spent so far: the set-up and the iterations stepped.
    """

    def __init__(self, V_s, F_s, V_t, F_t, b_s, b_t, *, fans_s=None, fans_t=None):
        t0 = time.perf_counter()
        self.V_s, self.F_s = np.asarray(V_s, np.float64), np.asarray(F_s, np.int64)
        self.V_t, self.F_t = np.asarray(V_t, np.float64), np.asarray(F_t, np.int64)
        self.bnd = boundary_loop(self.F_s)
        self.bnd_place = np.full(len(self.V_s), -1)  # each boundary vertex's place along the loop
        self.bnd_place[self.bnd] = np.arange(len(self.bnd))
        # a landmark's kind (vertex or face point) depends on the landmarks, faces and
        # boundary only, not on the disk positions (given as zeros)
        kinds = LandmarkConstraints(np.zeros((len(self.V_s), 2)), self.F_s, list(b_s), self.bnd).kind
        self.lm_corners, self.lm_bary = _landmark_corners(kinds, self.F_s)
        self.lm_target = landmark_positions(list(b_t), self.V_t, self.F_t)
        P = landmark_positions(list(b_s), self.V_s, self.F_s)
        self.radius = _rms_radius(self.lm_target, self.V_t)
        self._setup_target(fans_t)
        self._setup_source(fans_s)
        self.start = "translation"
        if len(P) >= 3:  # the similarity, or towards the affine map where the landmarks bear it out
            self.X, self.start = start_positions(self.V_s, P, self.lm_target, self.bnd, self.rim_t)
        else:
            self.X = self.V_s + (self.lm_target.mean(axis=0) - P.mean(axis=0))
        self.layers = [self._layer(share) for share in LAYERS]
        self._ring = None
        self.seconds = time.perf_counter() - t0

    def _setup_target(self, fans_t):
        from scipy.spatial import cKDTree  # slow to import; only the fit needs it

        self.N_t = _vertex_normals(self.V_t, self.F_t)
        self.normal_scale = NORMAL_SCALE * self.radius
        fans_t = hole_fans(self.V_t, self.F_t) if fans_t is None else np.asarray(fans_t, bool)
        # correspondences among the target's surface vertices: not those inside the fans
        # closing its holes (a refined fan has many, and they would draw lips and eyelids in)
        self.surface_t = np.flatnonzero(~_inside(fans_t, self.F_t, len(self.V_t)))
        self.S_t, self.SN_t = self.V_t[self.surface_t], self.N_t[self.surface_t]
        self.tree6 = cKDTree(np.column_stack([self.S_t, self.normal_scale * self.SN_t]))
        self.rim_t = ClosestLoopPoints(self.V_t, boundary_loop(self.F_t))
        # the rim's points in position and direction along it (as the surface's in normal)
        loop = self.rim_t.loop
        tangent = _unit(self.V_t[np.roll(loop, -1)] - self.V_t[np.roll(loop, 1)])
        self.rim_tree6 = cKDTree(np.column_stack([self.V_t[loop], self.normal_scale * tangent]))

    def _setup_source(self, fans_s):
        n = len(self.V_s)
        fans = hole_fans(self.V_s, self.F_s) if fans_s is None else np.asarray(fans_s, bool)
        self.fan_inside = _inside(fans, self.F_s, n)
        self.incidence = _incidence(self.F_s, n)


    def _layer(self, share):
        """A template layer of about ``share`` of the source vertices, with the landmarks' corners."""
        from scipy.spatial import cKDTree

        n = len(self.X)
        k = int(round(share * min(n, MAX_LAYER_POINTS)))
        idx = np.arange(n) if k >= n else _voxel_subsample(self.X, k)
        idx = np.union1d(idx, self.lm_corners.ravel())
        K = len(idx)
        nb = np.asarray(cKDTree(self.X[idx]).query(self.X[idx], k=min(NEIGHBOURS, K))[1]).reshape(K, -1)
        rows = np.repeat(np.arange(K), nb.shape[1])
        avg = sp.csr_matrix((np.full(nb.size, 1.0 / nb.shape[1]), (rows, nb.ravel())), shape=(K, K))
        normals_avg = None
        if K < n and SMOOTH_NORMALS:  # a coarse layer sees the surface at its own scale: normals over 6 neighbours
            nb6 = nb[:, :min(6, nb.shape[1])]
            normals_avg = sp.csr_matrix((np.ones(nb6.size), (np.repeat(np.arange(K), nb6.shape[1]), nb6.ravel())),
                                        shape=(K, K))
        rim = np.flatnonzero(np.isin(idx, self.bnd))
        return _Layer(idx, avg, normals_avg, np.searchsorted(idx, self.lm_corners), rim)

    def smoothing_schedule(self):
        """Averaging rounds of every template iteration: ``SMOOTHING_START`` down to 1."""
        rate = (1.0 / SMOOTHING_START) ** (1.0 / max(ITERATIONS - 1, 1))
        return [max(1, int(round(SMOOTHING_START * rate ** i))) for i in range(ITERATIONS)]

    def steps(self):
        """Generator: a :class:`TemplateStep` per template iteration, and each layer's template
        after its last iteration (each layer's displacement measured from where the previous
        layer left the template)."""
        t0 = time.perf_counter()
        template = self.X.copy()
        rounds = self.smoothing_schedule()
        per = int(np.ceil(ITERATIONS / len(self.layers)))
        it = 0
        for li, layer in enumerate(self.layers):
            spread = self._spread(layer, template)
            local = self._local(layer, spread)
            base = template
            D = np.zeros((len(layer.idx), 3))
            self._affine = np.zeros_like(D)
            self._near = None  # the layer's nearest target points, kept while provably the same
            self._base = base[layer.idx]  # the layer's start and its affine design (K,4)
            self._H = np.column_stack([self._base, np.ones(len(layer.idx))])
            bumps = self._landmark_bumps(layer, base)
            start_rounds = int(rounds[min(it, ITERATIONS - 1)])
            for _ in range(per if li < len(self.layers) - 1 else ITERATIONS - it):
                D, dist = self._template_step(layer, base, D, local, bumps, rounds[it],
                                              it / max(ITERATIONS - 1, 1))
                it += 1
                self.seconds += time.perf_counter() - t0
                yield TemplateStep(li + 1, it, int(rounds[it - 1]), dist, self.seconds)
                t0 = time.perf_counter()
            template = base + self._carry(spread @ D, layer)
            self.seconds += time.perf_counter() - t0
            yield TemplateStep(li + 1, it, int(rounds[it - 1]), float("nan"), self.seconds, template,
                               int(len(layer.idx)), start_rounds)
            t0 = time.perf_counter()

    def _spread(self, layer, V):
        """(n,K) weights that carry a layer's displacement to every vertex (exact on the layer).

        A vertex off the layer takes the inverse-square-distance average of its 3 nearest
        layer vertices, each weighted by how well their normals agree (``(1 + cos) / 2``).
        """
        from scipy.spatial import cKDTree

        n, idx = len(V), layer.idx
        K = len(idx)
        if K == n:
            return sp.identity(n, format="csr")
        off = np.setdiff1d(np.arange(n), idx)
        Nv = _vertex_normals(V, self.F_s, self.incidence)
        d, j = cKDTree(V[idx]).query(V[off], k=3)
        w = (np.einsum("ij,ikj->ik", Nv[off], Nv[idx][j]) / 2 + 0.5) / np.maximum(d ** 2, 1e-300)
        w = np.maximum(w, 1e-12 * w.max(axis=1, keepdims=True))
        w /= w.sum(axis=1, keepdims=True)
        rows = np.r_[np.repeat(off, 3), idx]
        cols = np.r_[j.ravel(), np.arange(K)]
        return sp.csr_matrix((np.r_[w.ravel(), np.ones(K)], (rows, cols)), shape=(n, K))

    def _local(self, layer, spread):
        """What the template's normals at the layer's vertices need: the vertices ``U`` of
        the faces around them, ``spread`` at those rows, those faces (numbered in ``U``) and
        the (K, faces) incidence of the layer's vertices."""
        faces = np.flatnonzero(np.asarray(self.incidence[layer.idx].sum(axis=0)).ravel() > 0)
        U, F_loc = np.unique(self.F_s[faces], return_inverse=True)
        F_loc = F_loc.reshape(-1, 3)
        inc = self.incidence[layer.idx][:, faces].tocsr()
        return U, spread[U].tocsr(), F_loc, inc

    def _carry(self, D, layer):
        """The layer's displacement carried to every vertex (n,3): on a layer of fewer
        vertices than the mesh, the interpolated field smoothed by ``CARRY_ROUNDS`` rounds
        of one-ring averaging (inverse-distance weights alone leave it piecewise flat, and
        the closest points of such a template fold), the layer's own vertices kept."""
        if len(layer.idx) == len(D) or CARRY_ROUNDS == 0:
            return D
        if self._ring is None:
            n = len(D)
            E = np.concatenate([self.F_s[:, [0, 1]], self.F_s[:, [1, 2]], self.F_s[:, [2, 0]]])
            A = sp.csr_matrix((np.ones(2 * len(E)), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n))
            A = (A > 0).astype(np.float64) + sp.identity(n, format="csr")
            self._ring = (sp.diags(1.0 / np.asarray(A.sum(axis=1)).ravel()) @ A).tocsr()
        keep = D[layer.idx].copy()
        for _ in range(CARRY_ROUNDS):
            D = self._ring @ D
            D[layer.idx] = keep
        return D

    def _landmark_bumps(self, layer, base):
        """Gaussian bumps (K,k) centred on the landmarks and the (k,k) system that makes the
        template's landmarks exact: ``D += G @ solve(Phi, residual)``."""
        X = base[layer.idx]
        P = np.einsum("kc,kcj->kj", self.lm_bary, X[layer.lm_pos])
        k = len(P)
        if k > 1:
            sep = np.where(np.eye(k, dtype=bool), np.inf, np.linalg.norm(P[:, None] - P[None], axis=2))
            sigma = LANDMARK_RADIUS * float(sep.min())
        else:
            sigma = LANDMARK_RADIUS * self.radius if self.radius > 0 else float(np.ptp(X, axis=0).max()) / 4
        G = np.exp(-((X[:, None, :] - P[None]) ** 2).sum(axis=2) / sigma ** 2)
        Phi = np.einsum("kc,kcj->kj", self.lm_bary, G[layer.lm_pos])
        return G, np.linalg.inv(Phi + 1e-12 * np.eye(k)), P

    def _template_step(self, layer, base, D, local, bumps, rounds, progress):
        """One update of the layer's displacement ``D`` (K,3) at ``progress`` (0 at the
        first iteration, 1 at the last); returns it and the mean distance from the
        template to its correspondences.

        The displacement is an affine part ``self._affine`` (K,3) plus a viscoelastic rest.
        Each point's pull (towards its correspondence, weighted by normal agreement and
        the inlier weight) first moves the affine part by the weighted least-squares affine
        map of the pulls (a step of affine ICP); what the affine map does not explain is
        smoothed by ``rounds`` rounds of neighbour averaging and added to the rest, which
        is then smoothed the same way ("viscous" and "elastic"). The smoothing so resists
        bending only, never a global change of size, shear or position (which a one-sided
        average at the mesh's rim would pull back every round), and it keeps what only the
        landmarks ask for local (measured: ict_smile 0.029 -> 0.014).
        """
        idx = layer.idx
        U, spread_U, F_loc, inc_loc = local
        P = base[U] + spread_U @ D
        nv = _vertex_normals(P, F_loc, inc_loc)
        if layer.normals_avg is not None:
            nv = _unit(layer.normals_avg @ nv)
        v = self._base + D
        y, ny = self._correspondences(v, nv)
        d2 = ((y - v) ** 2).sum(axis=1)
        k = INLIER_START * (INLIER_END / INLIER_START) ** progress
        inlier = np.exp(-d2 / (2 * k * max(float(np.median(d2)), 1e-300)))
        if len(layer.rim):  # the rim follows the target's rim, near or far
            y[layer.rim], ny[layer.rim] = self._rim_points(v[layer.rim], self.bnd_place[idx[layer.rim]])
            inlier[layer.rim] = 1.0
        weight = (np.einsum("ij,ij->i", nv, ny) / 2 + 0.5) * inlier * ~self.fan_inside[idx]
        H = self._H
        sw = np.sqrt(weight)[:, None] + 1e-6
        step = H @ _weighted_affine(sw * H, sw * (y - v))
        rest = D - self._affine + _smooth(layer.avg, weight[:, None] * (y - v - step), rounds)  # viscous
        self._affine = self._affine + step
        D = self._affine + _smooth(layer.avg, rest, rounds)  # elastic
        G, Phi_inv, P = bumps
        residual = self.lm_target - np.einsum("kc,kcj->kj", self.lm_bary, self._base[layer.lm_pos] + D[layer.lm_pos])
        D = D + G @ (Phi_inv @ residual)
        return D, float(np.linalg.norm(y - v, axis=1).mean())

    def _correspondences(self, v, nv):
        """Affinity-weighted average (K,3) of the nearest target points in position and
        normal, and their averaged unit normal (K,3).

        The nearest ``CORRESPONDENCE_NEIGHBOURS`` are searched again only where the query
        point moved (in position and scaled normal) since its last search by half the gap
        between its last and the next nearest then, or more: closer than that, no other
        target point can have come nearer than any of them (the triangle inequality), so
        the same points are reused, their distances measured afresh."""
        q = np.column_stack([v, self.normal_scale * nv])
        if self._near is None:
            self._near = (q, *self._nearest(q))
        else:
            q0, j, slack = self._near
            moved = q - q0
            stale = np.flatnonzero(np.einsum("ij,ij->i", moved, moved) >= slack ** 2)
            if len(stale):
                q0[stale] = q[stale]
                j[stale], slack[stale] = self._nearest(q[stale])
        P6 = self.tree6.data[self._near[1]]  # (K,k,6): position, scaled normal
        gap = P6 - q[:, None]
        N = P6[:, :, 3:] / self.normal_scale if self.normal_scale > 0 else self.SN_t[self._near[1]]
        aff = (np.einsum("ij,ikj->ik", nv, N) / 2 + 0.5) / np.maximum(np.einsum("ikj,ikj->ik", gap, gap), 1e-300)
        aff = np.maximum(aff, 1e-12 * aff.max(axis=1, keepdims=True))
        aff /= aff.sum(axis=1, keepdims=True)
        Y = np.einsum("ik,ikj->ij", aff, P6)  # the averaged position and scaled normal
        return Y[:, :3], _unit(Y[:, 3:] if self.normal_scale > 0 else np.einsum("ik,ikj->ij", aff, N))

    def _nearest(self, q):
        """The ``CORRESPONDENCE_NEIGHBOURS`` nearest target points (p,k) of the 6D query
        points q (p,6) and half the gap from the last of them to the next (p,) (0 when
        the target has no more points)."""
        k = CORRESPONDENCE_NEIGHBOURS
        kk = min(k + 1, len(self.S_t))
        d, j = self.tree6.query(q, k=kk, eps=SEARCH_EPS)
        d, j = np.asarray(d).reshape(len(q), -1), np.asarray(j).reshape(len(q), -1)
        slack = (d[:, k] - d[:, k - 1]) / 2 if kk > k else np.zeros(len(q))
        return j[:, :k].copy(), slack

    def _rim_points(self, Q, place):
        """Points (r,3) of the target's boundary loop for the template's rim points Q (r,3)
        at ``place`` (r,) along the source's loop, and the target's unit normals there (r,3).

        The closest point of the target's rim says how far the template's rim is from it,
        not where along it: each rim point is matched in position and direction along the
        rim (the affinity-weighted average of the nearest target rim vertices, the
        directions scaled as the surface's normals are), then put on the target's rim by
        its closest point (measured: sfm_identity 0.0122 -> 0.0111, its rim 0.047 -> 0.039
        eye distances along the rim; the other pairs of benchmarks/pairs.py unchanged).
        The affinities are symmetric (``RIM_PUSH``): a target rim vertex also draws the
        template rim points nearest to it, so that a stretch of the target's rim that no
        template rim point is nearest to still pulls the template's rim along towards it.
        """
        loop = self.rim_t.loop
        if len(Q) > 3:
            from scipy.spatial import cKDTree

            order = np.argsort(place)
            T = np.empty_like(Q)
            T[order] = _unit(np.roll(Q[order], -1, axis=0) - np.roll(Q[order], 1, axis=0))
            Q6 = np.column_stack([Q, self.normal_scale * T])
            d, j = self.rim_tree6.query(Q6, k=CORRESPONDENCE_NEIGHBOURS)
            d, j = np.asarray(d).reshape(len(Q), -1), np.asarray(j).reshape(len(Q), -1)
            R = self.V_t[loop]
            a = (1 - RIM_PUSH) * _affinity(d)
            num, den = np.einsum("ik,ikj->ij", a, R[j]), a.sum(axis=1)
            if RIM_PUSH > 0:  # and the target rim vertices' own nearest template rim points, near ones only
                db, jb = cKDTree(Q6).query(self.rim_tree6.data, k=min(CORRESPONDENCE_NEIGHBOURS, len(Q)))
                db, jb = np.asarray(db).reshape(len(loop), -1), np.asarray(jb).reshape(len(loop), -1)
                b = RIM_PUSH * _affinity(db, db <= RIM_REACH * d[jb, -1])
                num += np.column_stack([np.bincount(jb.ravel(), (b * R[:, c, None]).ravel(), len(Q)) for c in range(3)])
                den += np.bincount(jb.ravel(), b.ravel(), len(Q))
            Q = num / den[:, None]
        edge, t, P = self.rim_t.query(Q)
        N = (1 - t)[:, None] * self.N_t[loop[edge]] + t[:, None] * self.N_t[loop[(edge + 1) % len(loop)]]
        return P, _unit(N)


class FitSolver:
    """The fit of a source surface onto a target through a landmark-exact disk map.

    Parameters
    ----------
    V_s : (n,3) float64
    F_s : (m,3) int64
        Source mesh.
    V_t : (n_t,3) float64
    F_t : (m_t,3) int64
        Target mesh.
    uv_s : (n,2) float64
        Source disk map (the domain of the disk map `f`), boundary on the circle.
    uv_t : (n_t,2) float64
        Target disk map.
    b_s, b_t : sequence of int or FacePoint
        Matched landmarks of the source and the target, in the same order.
    w0 : (n,2) float64
        Starting disk map (the Teichmueller map): fold-free, the source landmarks on the
        target landmarks' disk positions.
    fans_s, fans_t : (m,) bool and (m_t,) bool, optional
        :func:`solver.unmatched.hole_fans` of the source and the target, for a caller that
        has them (computed here otherwise).
    template : TemplateChain or iterable of TemplateStep, optional
        The template chain for these meshes and landmarks (made here when None), or its
        steps made elsewhere (:func:`template_steps` in a worker process: the chain never
        reads the disk maps), read only as :meth:`iterate` needs them; the result is the
        same either way.

    Notes
    -----
    Build once (the set-up is about a tenth of the run), then step :meth:`iterate` or call
    :func:`fit`.
    """

    def __init__(self, V_s, F_s, V_t, F_t, uv_s, uv_t, b_s, b_t, w0, *, fans_s=None, fans_t=None, template=None):
        t0 = time.perf_counter()
        self.V_s, self.F_s = np.asarray(V_s, np.float64), np.asarray(F_s, np.int64)
        self.V_t, self.F_t = np.asarray(V_t, np.float64), np.asarray(F_t, np.int64)
        self.uv_s, self.uv_t = np.asarray(uv_s, np.float64), np.asarray(uv_t, np.float64)
        self.w0 = np.asarray(w0, np.float64)
        if self.w0.shape != self.uv_s.shape:
            raise ValueError(f"w0 must be {self.uv_s.shape}, got shape {self.w0.shape}")
        self.bnd = boundary_loop(self.F_s)
        self.lm = LandmarkConstraints(self.uv_s, self.F_s, list(b_s), self.bnd)
        self.q = landmark_positions(list(b_t), self.uv_t, self.F_t)
        self.radius = _rms_radius(landmark_positions(list(b_t), self.V_t, self.F_t), self.V_t)
        fans_s = hole_fans(self.V_s, self.F_s) if fans_s is None else np.asarray(fans_s, bool)
        fans_t = hole_fans(self.V_t, self.F_t) if fans_t is None else np.asarray(fans_t, bool)
        self._setup_target(fans_t)
        self._setup_source(fans_s)
        # the chain is made here unless given; its time is its own (``Fit.seconds['template']``)
        self.chain = TemplateChain(V_s, F_s, V_t, F_t, b_s, b_t, fans_s=fans_s, fans_t=fans_t) \
            if template is None else template
        chain_setup = self.chain.seconds if template is None else 0.0
        self.solver = SmoothingSolver(self.uv_s, self.F_s, rtol=CG_RTOL)
        self.locator = PointLocator(self.uv_t, self.F_t)
        self._located = None  # (n,) target faces of the last map located (_positions)
        self._folds_of = (self.w0, self._surface_folds(self.w0)[0])  # a map and its surface folds
        self.start_folds = int(self._folds_of[1].sum())
        self.mu0 = beltrami_coefficient(self.uv_s, self.F_s, self.w0)
        self.init_seconds = time.perf_counter() - t0  # the chain's set-up too, when made here
        self.setup_seconds = self.init_seconds - chain_setup

    def _setup_target(self, fans_t):
        self.n_t = face_normals(self.V_t, self.F_t)  # for every surface fold count
        self.closest = ClosestPoints(self.V_t, self.F_t, k=CLOSEST_K)
        # target faces that are no surface to land on: hole fans and faces at the boundary
        on_bnd = np.zeros(len(self.V_t), bool)
        loop_t = boundary_loop(self.F_t)
        on_bnd[loop_t] = True
        self.no_surface_t = fans_t | on_bnd[self.F_t].any(axis=1)
        self.rim_t = ClosestLoopPoints(self.V_t, loop_t)  # where the template's rim meets the target's

    def _setup_source(self, fans_s):
        n, m = len(self.V_s), len(self.F_s)
        self.fans = fans_s
        self.fan_v = np.zeros(n, bool)
        self.fan_v[self.F_s[self.fans].ravel()] = True
        self.incidence = _incidence(self.F_s, n)
        self.lm_corners, _ = _landmark_corners(self.lm.kind, self.F_s)

    def iterate(self):
        """Generator: yields a :class:`FitState` per template iteration, returns the :class:`Fit`.

        The template layers come from the chain (:class:`TemplateChain`, or its steps made
        elsewhere); after each layer in ``PROJECTED`` the map is projected towards its template.
        """
        t_start = time.perf_counter()
        seconds = {"setup": self.setup_seconds, "template": 0.0, "projection": 0.0, "template_wait": 0.0}
        own = isinstance(self.chain, TemplateChain)
        steps = self.chain.steps() if own else _waited(self.chain, seconds)
        w = self.w0.copy()
        self._folds_of = (w, self._folds_of[1])
        mu = beltrami_coefficient(self.uv_s, self.F_s, w)
        template, levels, n_levels = None, [], len(LAYERS)
        for st in steps:
            seconds["template"] = st.seconds
            if st.template is None:
                yield FitState(st.level, n_levels, st.iteration, ITERATIONS, st.smoothing, st.distance, w,
                               f"fit: level {st.level}/{n_levels}, iteration {st.iteration}/{ITERATIONS}")
                continue
            template = st.template
            if not PROJECTED[st.level - 1]:
                continue
            t0 = time.perf_counter()
            w, mu, info = self._project(template, w, mu)
            seconds["projection"] += time.perf_counter() - t0
            info.update(level=st.level, points=st.points, smoothing=st.start_smoothing)
            levels.append(info)
            yield FitState(st.level, n_levels, st.iteration, ITERATIONS, st.smoothing, info["template_distance"], w,
                           f"fit: level {st.level}/{n_levels} projected, residual {info['residual']:.3g}")
        seconds["total"] = time.perf_counter() - t_start + self.init_seconds
        return Fit(w=w, mu=mu, template=template, levels=levels, seconds=seconds)

    # --- the projection onto landmark-exact disk maps -----------------------------------
    def _project(self, template, w, mu, pull=PULL):
        """The fold-free, landmark-exact disk map moved from ``w`` towards the template as
        far as it stays valid (see the module docstring and :meth:`_descend`); returns
        ``(w, mu, info)`` (``w, mu`` unchanged if no step was valid)."""
        face, bary, dist = self.closest.query(template)
        t = np.einsum("ij,ijk->ik", bary, self.uv_t[self.F_t[face]])
        limit = max(DATA_DISTANCE * float(np.median(dist)), DATA_FLOOR * self.radius)
        trusted = (dist <= limit) & ~self.no_surface_t[face] & ~self.fan_v
        trusted[self.F_s[signed_areas(t, self.F_s) <= 0].ravel()] = False
        # nor the corners of triangles the closest points squeeze (``SQUEEZE``)
        y = np.einsum("ij,ijk->ik", bary, self.V_t[self.F_t[face]])
        trusted[self.F_s[_areas(y, self.F_s) < SQUEEZE * _areas(template, self.F_s)].ravel()] = False
        t = self._rim_targets(template, t, trusted, limit)
        w, moved, seen = self._descend(w, mu, pull * trusted, t, face)
        mu = beltrami_coefficient(self.uv_s, self.F_s, w)
        folds, (x, _) = seen if seen is not None else self._surface_folds(w, face)
        ok = np.flatnonzero(trusted)
        info = {"residual": float(np.linalg.norm(x[ok] - template[ok], axis=1).mean()) if len(ok) else 0.0,
                "template_distance": float(dist.mean()), "trusted": float(trusted.mean()),
                "mu_mean": float(np.abs(mu).mean()), "mu_max": float(np.abs(mu).max()), "accepted": moved,
                "surface_folds": int(folds.sum())}
        return w, mu, info

    def _rim_targets(self, template, t, trusted, limit):
        """The disk targets ``t`` (n,2) with the source's rim vertices sent where the
        template's rim meets the target's: the closest point of the target's boundary
        loop, on the circle at the angle between its edge's ends (the closest point of the
        surface lies on a face at the boundary, which the pull does not trust), those
        within ``limit`` of it and not in the source's hole fans marked in ``trusted``
        (n,) in place. (Measured on the six pairs of benchmarks/pairs.py: 0.1-1 % lower
        errors, sfm_identity 0.0105 -> 0.0104, ict_identity 0.0134 -> 0.0133.)"""
        loop = self.rim_t.loop
        edge, s, P = self.rim_t.query(template[self.bnd])
        za = self.uv_t[loop[edge]] @ np.array([1.0, 1j])
        zb = self.uv_t[loop[(edge + 1) % len(loop)]] @ np.array([1.0, 1j])
        ang = np.angle(za) + s * np.angle(zb / za)
        ok = (np.linalg.norm(P - template[self.bnd], axis=1) <= limit) & ~self.fan_v[self.bnd]
        t = t.copy()
        t[self.bnd[ok]] = np.column_stack([np.cos(ang[ok]), np.sin(ang[ok])])
        trusted[self.bnd[ok]] = True
        return t

    def _descend(self, w, mu, weights, t, face):
        """Steps from ``w`` towards the map pulled to the targets ``t`` (per-vertex
        ``weights``): the pulled linear Beltrami solve of the Teichmueller coefficient,
        untangled where it folds (:meth:`_untangle`), then followed along the straight
        path from the current map (boundary along the circle) as far as the map stays
        valid (:meth:`_line_search`); where a step stops short, the pull is dropped
        around the faces that stopped it and the map pulled again. Every map passed
        through is valid, so the level can only gain on the start it was given.

        Returns ``(w, moved, (folds, (positions, faces)) or None)``.
        """
        b, bc, ties = self.lm.constraints(self.q)
        weights = weights.copy()
        cur, seen, prev_folds = w, None, None
        pulled = None
        for rnd in range(DESCENT_ROUNDS):
            # a re-pull differs from the last only near the faces that stopped it: one
            # tangent round from the last pulled map
            pulled = cur if pulled is None else pulled
            for _ in range(SLIDE_ROUNDS if rnd == 0 else 1):
                pulled, _ = self.solver.slide_step(self.mu0, b, bc, pulled, self.bnd, ties=ties,
                                                   pull=(weights, t))
            pulled = self.lm.pin(pulled, self.q)
            fixed, _ = self._untangle(pulled, mu)
            if prev_folds is None:
                prev_folds = self._folds_of[1] if self._folds_of[0] is cur else self._surface_folds(cur, face)[0]
            alpha, blockers, got = self._line_search(cur, pulled if fixed is None else fixed, prev_folds, face)
            if got is not None:
                cur, seen = got[0], got[1:]
                prev_folds = seen[0]
                mu = beltrami_coefficient(self.uv_s, self.F_s, cur)
            if alpha >= 1.0:
                break
            weights[self.F_s[self._grow(blockers, DESCENT_RINGS)].ravel()] = 0.0
        if seen is not None:
            self._folds_of = (cur, seen[0])
        return cur, seen is not None, seen

    def _line_search(self, a, b, prev_folds, face):
        """The largest share in ``LINE_STEPS`` of the way from the valid map ``a`` to ``b``
        whose map is valid: fold-free with the boundary once around the circle, landmarks
        exact, ``|mu| <= MAX_MU + MU_SLACK`` in the disk, and no more surface folds than the
        start.

        Returns ``(alpha, blockers, (w, folds, (positions, faces)) or None)``: alpha 0 and
        None if no share is valid; blockers (m,) bool, the faces that failed at the share
        tried first (None if it passed), new surface folds where there are such.
        """
        blockers = None
        qz = self.q[:, 0] + 1j * self.q[:, 1]
        watch = prev_folds.copy()  # faces folded at the start or at a share tried
        for alpha in LINE_STEPS:
            x = between(a, b, alpha, self.bnd)
            nu = beltrami_coefficient(self.uv_s, self.F_s, x)
            bad = (signed_areas(x, self.F_s) <= 0) | (np.abs(nu) > MAX_MU + MU_SLACK)
            exact = np.abs(self.lm.image(x[:, 0] + 1j * x[:, 1]) - qz).max() <= LANDMARK_DISK
            if not bad.any() and exact and fold_free(x, self.F_s, self.bnd):
                if blockers is not None and self._folds_near(x, face, watch) > self.start_folds:
                    continue  # folds where the shares before folded: too many already
                folds, where = self._surface_folds(x, face)
                if folds.sum() <= self.start_folds:
                    return alpha, blockers, (x, folds, where)
                watch |= folds
                bad = folds & ~prev_folds
                if not bad.any():
                    bad = folds
            if blockers is None:
                blockers = bad
        return 0.0, blockers, None

    def _folds_near(self, w, hint_faces, faces):
        """How many of the faces ``faces`` (m,) bool, grown by ``WATCH_RINGS`` rings, the
        registration through ``w`` folds over on the target: a lower bound of the count of
        :meth:`_surface_folds`, from locating their corners only (a face's fold depends on
        its corners alone, and a point's location on it and its hints alone). The corners'
        faces join ``_located`` as a full location would set them."""
        near = self._grow(faces, WATCH_RINGS)
        v = np.unique(self.F_s[near])
        hint = hint_faces[v, None] if self._located is None else np.column_stack([hint_faces[v], self._located[v]])
        fv, bary, _ = self.locator.locate(w[v], hint=hint)
        located = np.zeros(len(w), dtype=np.int64) if self._located is None else self._located.copy()
        located[v] = fv
        self._located = located
        x = np.zeros((len(w), 3))
        x[v] = np.einsum("ij,ijk->ik", bary, self.V_t[self.F_t[fv]])
        return int(surface_folds(self.F_s[near], self.V_t, self.F_t, x, w, located, self.locator, n_t=self.n_t).sum())

    def _untangle(self, w, mu_prev):
        """``w`` with the faces that fold or exceed ``MAX_MU`` (and rings of faces around
        them) re-solved by the linear Beltrami solver for the capped coefficient (the
        current one where ``w`` folds), the rest held. Returns the fold-free map and None,
        or None and the faces still in trouble."""
        nu = beltrami_coefficient(self.uv_s, self.F_s, w)
        folded = signed_areas(w, self.F_s) <= 0
        bad = folded | (np.abs(nu) > MAX_MU)
        trial = np.where(folded, mu_prev, _cap(nu, MAX_MU))
        if self.fans.any():
            # the fans closing holes are no surface: filled conformally from their rims
            trial = np.where(self.fans, 0, trial)
            w = self._patch_solve(w, trial, self.fans)
            folded = signed_areas(w, self.F_s) <= 0
            nu = beltrami_coefficient(self.uv_s, self.F_s, w)
            bad = folded | (np.abs(nu) > MAX_MU)
            trial = np.where(folded & ~self.fans, mu_prev, np.where(self.fans, 0, _cap(nu, MAX_MU)))
        seen = bad.copy()
        for rings in UNTANGLE_RINGS:
            if not bad.any():
                break
            w = self._patch_solve(w, trial, self._grow(seen, rings))
            folded = signed_areas(w, self.F_s) <= 0
            nu = beltrami_coefficient(self.uv_s, self.F_s, w)
            bad = folded | (np.abs(nu) > MAX_MU + MU_SLACK)
            # faces still in trouble ask for less: the current coefficient where they fold,
            # a tenth less distortion where they exceed the bound
            trial = np.where(folded, mu_prev, np.where(bad, 0.9 * _cap(trial, MAX_MU), trial))
            seen |= bad
        exact = np.abs(self.lm.image(w[:, 0] + 1j * w[:, 1]) - (self.q[:, 0] + 1j * self.q[:, 1])).max() <= LANDMARK_DISK
        if bad.any() or not exact or not fold_free(w, self.F_s, self.bnd):
            return None, bad
        return w, None

    def _grow(self, faces, rings):
        """The (m,) face mask grown by ``rings`` rings of faces sharing a vertex. A ring
        adds the faces at the corners of the faces the ring before added (those at older
        faces' corners are in already): while those are few, from their corners alone (the
        work is the region's, not the mesh's: 298K faces, 100 faces grown by 2 rings, 22
        -> 2 ms), else through the whole incidence."""
        out = np.asarray(faces, bool).copy()
        new = np.flatnonzero(out)
        inc = self.incidence  # (n,m) CSR: a vertex's row holds its faces
        for _ in range(rings):
            if not len(new):
                break
            if len(new) > len(out) // 200:
                grown = inc.T @ (inc @ out.astype(np.float64) > 0).astype(np.float64) > 0
                new = np.flatnonzero(grown & ~out)
                out = grown
                continue
            v = np.unique(self.F_s[new])
            near = np.unique(faces_at(inc.indices, inc.indptr, v))  # the faces at v: CSR rows
            new = near[~out[near]]
            out[new] = True
        return out

    def _patch_solve(self, w, mu, patch):
        """``w`` re-solved on the faces ``patch`` for the coefficient ``mu``: the linear
        Beltrami system on the patch's inner vertices, the others (the patch's rim, the
        circle, the landmarks' corners) held where ``w`` has them."""
        from scipy.sparse.linalg import splu

        inner = np.zeros(len(w), bool)
        inner[self.F_s[patch].ravel()] = True
        inner[self.F_s[~patch].ravel()] = False
        inner[self.bnd] = False
        inner[self.lm_corners.ravel()] = False
        free = np.flatnonzero(inner)
        if not len(free):
            return w
        K = self.solver.stiffness(mu, faces=np.flatnonzero(patch))
        Kf = K[free]
        held = w.copy()
        held[free] = 0.0
        rhs = -(Kf @ held)
        lu = splu(Kf[:, free].tocsc())
        out = w.copy()
        out[free] = np.column_stack([lu.solve(rhs[:, 0]), lu.solve(rhs[:, 1])])
        return out

    def _positions(self, w, hint_faces):
        """The registration at every source vertex (``w`` located in the target disk), and
        the target face each lands in."""
        if hint_faces is not None and self._located is not None:
            # the faces the last map landed in, beside the hint: a line search moves little
            hint_faces = np.column_stack([hint_faces, self._located])
        elif hint_faces is not None:
            hint_faces = hint_faces[:, None]
        face, bary, _ = self.locator.locate(w, hint=hint_faces)
        self._located = face
        # solver.transfer.transfer_positions without its checks: the locator's faces are valid
        return np.einsum("ij,ijk->ik", bary, self.V_t[self.F_t[face]]), face

    def _surface_folds(self, w, hint_faces=None):
        """(m,) bool: source faces the registration through ``w`` folds over on the target
        surface (as :func:`solver.register.register` counts them, ``summary['surface_folds']``),
        and ``(positions, target faces)`` of the registration."""
        x, face = self._positions(w, hint_faces)
        return surface_folds(self.F_s, self.V_t, self.F_t, x, w, face, self.locator, n_t=self.n_t), (x, face)


def iter_fit(V_s, F_s, V_t, F_t, uv_s, uv_t, b_s, b_t, w0):
    """Fit the landmark map ``w0`` to the surfaces (docs/math.md section 11).

    A generator: yields a :class:`FitState` after every template iteration and returns the
    :class:`Fit` (as ``StopIteration.value``); :func:`fit` runs it to the end. Parameters
    are those of :class:`FitSolver`.
    """
    solver = FitSolver(V_s, F_s, V_t, F_t, uv_s, uv_t, b_s, b_t, w0)
    return (yield from solver.iterate())


def fit(V_s, F_s, V_t, F_t, uv_s, uv_t, b_s, b_t, w0, callback=None):
    """Run :func:`iter_fit` to the end; ``callback(state)`` after every iteration.

    Returns
    -------
    Fit
    """
    return run_generator(iter_fit(V_s, F_s, V_t, F_t, uv_s, uv_t, b_s, b_t, w0), callback)


def _waited(steps, seconds):
    """The items of the iterable ``steps``, the time spent waiting for each added to
    ``seconds['template_wait']``."""
    steps = iter(steps)
    while True:
        t0 = time.perf_counter()
        st = next(steps, None)
        seconds["template_wait"] += time.perf_counter() - t0
        if st is None:
            return
        yield st


def _affinity(d, keep=None):
    """(p,k) affinities from the distances d (p,k) to each row's k nearest points:
    ``1 / d^2``, each row summing to 1; with ``keep`` (p,k) bool, only the pairs kept (a
    row with none kept is zero)."""
    aff = 1.0 / np.maximum(d ** 2, 1e-300)
    aff = np.maximum(aff, 1e-12 * aff.max(axis=1, keepdims=True))
    if keep is not None:
        aff = np.where(keep, aff, 0.0)
    return aff / np.maximum(aff.sum(axis=1, keepdims=True), 1e-300)


def _weighted_affine(A, B):
    """The least-squares solution (4,3) of ``A x = B`` (A (K,4), B (K,3)): by the normal
    equations when they are well conditioned (half the time of ``lstsq`` at 9412 rows), else by ``lstsq``
    (a flat or degenerate layer)."""
    AtA = A.T @ A
    if np.linalg.cond(AtA) < 1e10:
        return np.linalg.solve(AtA, A.T @ B)
    return np.linalg.lstsq(A, B, rcond=None)[0]


def _inside(faces, F, n):
    """(n,) bool: the vertices every face of which is in the (m,) mask ``faces``."""
    total = np.bincount(F.ravel(), minlength=n)
    inside = np.bincount(F[faces].ravel(), minlength=n)
    return (inside == total) & (total > 0)


def _smooth(avg, X, rounds):
    for _ in range(rounds):
        X = avg @ X
    return X


def _unit(N):
    return N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)


def _cap(mu, bound):
    a = np.abs(mu)
    return np.where(a > bound, mu * (bound / np.maximum(a, 1e-300)), mu)


def _areas(V, F):
    """(m,) areas of the triangles of ``V, F`` (times 2)."""
    return np.linalg.norm(face_normals(V, F), axis=1)


def _incidence(F, n):
    """(n,m) sparse vertex-face incidence of the faces F (m,3)."""
    m = len(F)
    return sp.csr_matrix((np.ones(3 * m), (F.ravel(), np.repeat(np.arange(m), 3))), shape=(n, m))


def _landmark_corners(kinds, F):
    """The corners (k,3) int64 and barycentric weights (k,3) of every landmark, from
    :attr:`LandmarkConstraints.kind` (a vertex landmark is its vertex three times)."""
    corners, bary = [], []
    for kind in kinds:
        corners.append([kind[1]] * 3 if kind[0] == "v" else list(F[kind[1]]))
        bary.append([1.0, 0.0, 0.0] if kind[0] == "v" else list(kind[2]))
    return np.array(corners, dtype=np.int64).reshape(-1, 3), np.array(bary, dtype=np.float64).reshape(-1, 3)


def _vertex_normals(V, F, incidence=None):
    """Area-weighted unit vertex normals (n,3)."""
    if incidence is None:
        incidence = _incidence(F, len(V))
    return _unit(incidence @ face_normals(V, F))


def _rms_radius(P, V):
    """RMS distance of the landmarks from their centroid; a tenth of the mesh's diagonal for one."""
    if len(P) > 1:
        r = float(np.sqrt(((P - P.mean(axis=0)) ** 2).sum(axis=1).mean()))
        if r > 0:
            return r
    return 0.1 * float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def _voxel_subsample(X, k):
    """About ``k`` of the points X (n,3), one per cell of a cubic grid (the one nearest the
    cell's centre), the cell size found by bisection; sorted indices."""
    lo = X.min(axis=0)
    span = float(np.ptp(X, axis=0).max()) or 1.0

    def cells(h):
        c = np.floor((X - lo) / h).astype(np.int64)
        return c, (c[:, 0] * 2_000_003 + c[:, 1]) * 2_000_003 + c[:, 2]

    small, large = span * 1e-4, span
    for _ in range(30):
        h = np.sqrt(small * large)
        if len(np.unique(cells(h)[1])) > k:
            small = h
        else:
            large = h
    c, key = cells(large)
    off = np.linalg.norm((X - lo) / large - (c + 0.5), axis=1)
    order = np.lexsort((off, key))
    first = order[np.r_[True, key[order][1:] != key[order][:-1]]]
    return np.sort(first)

