"""A closed, genus-g or badly mapped mesh to a watertight C1 poly-NURBS (issue 12, paper 1 §4).

:func:`reconstruct_closed` is the branch of ``nurbsfit surface`` for meshes that are not
a disk (closed, genus g, several boundary loops) or whose one-patch map is too distorted:

1. **segment** the mesh into disk patches with four corners each
   (:func:`nurbsfit.segment`: a closed genus-0 surface is a cube layout of six patches; with
   ``patches="auto"`` (``--patches auto``) rings of four are added between the caps while the
   worst patch aspect ratio is above 4 — not the default, it fits no better on the shared
   meshes; the default ``patches="fit"`` keeps the six unless a patch's map squeezes a
   protrusion, then rings and inset splits (the penguin: 26 patches, RMS 3.08 -> 0.57 %); the
   decision in ``summary.json["patch_count"]``);
2. **split** it by the labels and lay the patches out (:func:`~nurbsfit.fit.multipatch.fit_patches`:
   adjacency, the segmentation's corners, consistent chord-length seam parameters);
3. **fit** all patches as one least-squares problem with **C1** constraints across every seam
   (Eq. 39, master–slave elimination): the shared rows of control points are one set of
   unknowns, so the seams are watertight to rounding (gaps ~1e-16 of the diagonal), and the
   first inner rows on both sides lie on straight lines through them, so the normals agree
   along the seams.  At a corner where three patches meet the C1 conditions of the three
   seams force the corner's two parameter derivatives onto one line: the corner point of a
   patch is then singular (no normal there), which is why the normal jump is reported apart
   at the corners, exactly there and at 1 % of a side away.  The thin-plate weight is the
   scan objective's λ = λ̂ N / n_patches (``SCAN_SMOOTHING``; Eq. 30's ‖G‖/‖E‖ smooths a
   scan too much: duck RMS 0.31 % vs 0.22 % of the diagonal at 9 knots);
3b. **refine the knot values** (DOP-I, after the search only): the interior knots of every class
   of coupled directions by a coordinate search on the search's objective, one knot vector per
   class so the seams stay exact (:mod:`nurbsfit.fit.multipatch_refine`, ``DOP_MAX_EVALUATIONS``
   solves; ``dop=False`` skips it); the stage "DOP-I" in ``summary.json`` holds f̃, RMS and
   max before and after it;
4. **correct the parameters** (rounds of foot points and refit until one lowers the RMS residual by less
   than ``CORRECTION_TOL`` = 0.1 %, at most 30 — the one-patch hybrid fit's rule, see below; the corners kept and the seam and
   rim points sliding only along their side, the same curve point on both sides of a seam:
   :mod:`nurbsfit.fit.multipatch_correction`; duck max 2.3 % -> 1.6 %; the slide: tooth RMS / max
   0.475 / 2.15 % -> 0.450 / 2.12 %, penguin 0.302 / 2.58 % -> 0.265 / 2.54 %,
   torus_open_genus1 (rim points) 0.215 / 2.14 % -> 0.185 / 1.65 %, femur_gfx 0.122 / 0.91 % ->
   0.112 / 0.82 %, torus_oded unchanged, duck 0.126 / 1.07 % -> 0.124 / 1.18 % of the diagonal);
4b. **refine the weights** (DOP-II, after the search only, last, on the corrected parameters):
   the patches become rational, their weights optimised on the same f̃ with the exact adjoint
   gradient of the coupled solve, the weights of the seam rows and of the rows next to them kept
   at 1 so that the seam constraints stay those of the control points and the seams stay
   watertight and C1 (:mod:`nurbsfit.fit.multipatch_weights`, ``DOP2_MAX_EVALUATIONS`` solves in
   ``DOP2_WEIGHT_RANGE``; ``dop2=False`` skips it); the stage "DOP-II" in ``summary.json``;
4c. **the two-sided fit** (after a converged correction, i.e. the default run; ``two_sided``): the
   other direction as data.  Each patch is sampled (61 x 61), every sample's nearest point on the mesh's
   triangles found, and where a sample is farther from the mesh than twice the largest distance of the 8
   points nearest it in uv (and than 3 times the RMS), that mesh point is added as data of the patch at the
   sample's own parameter; a refit of all patches (the same degrees, knots, weights and seam constraints:
   seams exact and C1), up to ``TWO_SIDED_ROUNDS`` rounds, a sample marked again with twice the weight, then
   a second phase at once the local support; no round kept that raises the points' RMS distance by more than
   3 % or their max at all; the round nearest the mesh kept (:mod:`nurbsfit.fit.multipatch_twosided`; the stage "two-sided fit" in
   ``summary.json``).  ``summary.json["surface_to_mesh"]`` (per patch and in all) reports that distance
   on every run;
5. write ``surface.json`` (nurbsfit/1 multipatch with its interfaces), ``summary.json``,
   ``deviation.png`` and the interchange formats; STEP is one sewn, closed shell and solid
   (:func:`nurbsfit.io.cad.write_step_solid`) when the surface is closed (where the faces do
   not sew, the faces as a compound, the reason in ``summary.json["step"]`` and a note).

Squeezed maps: a patch whose map still puts more than ``segment.CONCENTRATED_SQUEEZE_SHARE`` of its
area under 1/10 of its fair share of the square (the segmentation could not split it; penguin patch 7 at a
saturated corner, share 0.09) is fitted on a stretch-reweighted map (``fit_patches(reweight_squeezed=)``,
:func:`nurbsfit.solid.faces._stretch_reweight`, two rounds, the round with the least squeezed share kept,
boundary parameters fixed so the seams keep theirs; a note names the patches).  Measured (bench_closed
penguin, RMS / max / surface-to-mesh max % of the diagonal; patch 7's share 0.090 -> 0.000): fixed fit
0.279 / 2.61 / 4.84 -> 0.204 / 1.54 / 2.77, default 0.223 / 2.10 / 3.21 -> 0.130 / 0.95 / 1.04, CPU
102 -> 107 s; duck, femur, tooth and mushroom the same figures (mushroom's cap, share 0.21 on its
subdivided fit mesh: the rounds do not lower it, its map is kept, as the solid faces found).

Why the default corrects until the rounds stop gaining (issue 12's RMS aim, measured 12/2026 on the tooth
and the mushroom, the two meshes above 0.3 %).  What was looked at, on the default run (% of the diagonal):

* the control-point budget: the tooth's 1976 points allow 247 control points at N/CP >= 8 and the cube
  layout's nets cost 2 (ab + bc + ca) for class sizes a, b, c, so 6 x 6 x 7 rows (240) is the only feasible
  split above the 6-row floor (7 x 7 x 6 = 266); the search can only choose the degrees (5, 3, 3) and the
  knot values.  96 of the 240 are independent (C1 on four sides leaves a 6 x 6 cap net a 2 x 2 interior);
* where the error sits: spread over all six patches (RMS 0.25-0.39 %), a little more on the two caps;
* λ: one weight for all patches (3.25e-5 here); a tenth of it changes the final RMS by 1 % (0.268 -> 0.265 %):
  not the limit;
* DOP-I: 41 of 60 solves, "stall" (f̃ -37.5 %); run again after the correction it gains 0.6 % more;
* the weights' bounds: (0.5, 2) hit at 0.5; the paper's [1, 10] (the one-patch default) fits worse here
  (0.350 against 0.329 % after two rounds), so the bounds stay;
* the correction: two rounds were far from converged, the RMS still falling by 3-10 % a round (tooth after
  DOP-I: 0.491, 0.409, 0.374, 0.352, 0.338, 0.328, 0.320, 0.314, 0.307 % over eight rounds), as the one-patch
  correction converges linearly (:mod:`nurbsfit.fit.correction`).  This was the limit.

So the correction now runs as the one-patch hybrid fit's does: until a round lowers the RMS residual by less
than ``CORRECTION_TOL`` (0.1 %), at most :func:`nurbsfit.fit.hybrid.correction_rounds` (30 here), before
DOP-II and again after it (``DOP2_CORRECTION_ROUNDS``); a fixed fit keeps ``FIXED_CORRECTION_ROUNDS``.
And DOP-I gets at least ``DOP_EVALUATIONS_PER_KNOT`` solves per knot (the mushroom's 13 knots were cut off
at 60 solves still gaining), up to ``DOP_WORK`` point-solves.  Measured (diagnostic runs of the default,
RMS / max before -> after): tooth 0.329 / 1.34 -> 0.265 / 1.36, mushroom 0.305 / 1.92 -> 0.245 / 1.54,
duck 0.100 / 1.05 -> 0.080 / 0.90, femur_gfx 0.095 / 0.48 -> 0.081 / 0.50, penguin 0.130 / 0.95 ->
0.091 / 0.67, torus_oded 0.013 / 0.04 -> 0.011 / 0.03, torus_open_genus1 0.109 / 1.34 -> 0.106 / 1.31;
CPU time of the default run (user seconds, one thread, a loaded 2-core machine): femur 50 -> 59 s, duck 44 s,
penguin 103 s, tooth 20 s, mushroom 37 s; seams, normals and STEP solids as before (``benchmarks/bench_closed.py``).
The price, measured after (bench_closed's surface-to-mesh max ``s>m``, 61 x 61 samples per patch, % of the
diagonal, two rounds -> converged): duck 1.12 -> 0.81, tooth 1.25 -> 1.62, penguin 1.04 -> 1.58, mushroom
1.62 -> 2.33, femur 0.49 -> 1.87.  The converged rounds let points slide away from a strip beside a seam
(femur patches 0 and 3, mushroom patch 2 at its cap's rim), which the smoothing alone then holds, as the
guard of step 3 above prevents for flips but not for such drift.  Tried and not kept: a triangle may grow
at most 1.5x (3x) its area per round: femur s>m 1.17 (1.80) %, but the tooth back to RMS 0.336 / max 2.04 %
and the mushroom's s>m unchanged (2.41 %).  The cure is the two-sided fit of step 4c, which adds the
mesh points that the drift left unheld as data at the parameters where the surface stands off.  Measured
(bench_closed ``--default-only``, RMS / max / s>m % of the diagonal, before -> after; 12/2026): femur
0.081 / 0.50 / 1.87 -> 0.081 / 0.43 / 0.50 (408 mesh points added in 5 rounds), mushroom 0.245 / 1.54 /
2.33 -> 0.248 / 1.54 / 1.50, tooth 0.265 / 1.36 / 1.62 -> 0.266 / 1.16 / 1.33 (phase 2: the surface
overshooting between its worst points), penguin 0.091 / 0.67 / 1.58 -> 0.094 / 0.65 / 1.12 (stopped by
the RMS guard), torus_open_genus1 0.106 / 1.31 / 1.09 -> 0.107 / 1.31 / 0.80; duck (0.81) and
torus_oded (0.07) unchanged; seams, normals, STEP solids as before (volume error femur 0.46 -> 0.26 %,
mushroom 0.52 -> 0.55 %).  The default run on a quiet machine, before -> after: femur 43.6 -> 51.3 s
(the stage 7.3 s), mushroom 24.6 -> 28.0 s.  What was tried beside it (a minimum point density
per uv cell, a correction after it, other thresholds): :mod:`nurbsfit.fit.multipatch_twosided`.

Distances (RMS, max, the deviation picture, the DOP-II guard): from every point to the poly-NURBS,
i.e. the nearest of its own patch and the patches across its seams
(:func:`nurbsfit.fit.multipatch.union_distances`, ``patch_metrics(distances="union")``), as the solid
faces measure theirs.  The own patch alone over-reports at the seams: a seam point keeps the parameter 0
or 1 across its seam, and where the fitted seam curve runs beside the mesh's seam (a path of mesh edges)
the surface passes it inside its own patch or on the neighbour's side, while the Newton from the seam
parameter stops at the side.  Measured (bench_closed, default run): the worst points of the tooth were
all such seam points, 2.12 % of the diagonal from their own patch and 0.04-0.5 % from the surface; its
max is now 1.34 %, in the middle of the two caps (crown and root ends, the fit at the N/CP >= 8 bound).
The DOP-II guard judges the max so too: on the mushroom the weights lower the true max (2.26 -> 1.93 %)
where the own-patch figure rose at the seams (4.08 -> 4.23 %) and refused them (RMS 0.50 -> 0.31 %).
``max_distance_own_patch_rel`` (summary.json, per patch and in all) keeps the own-patch figure.  The
other direction, surface to mesh, was measured apart on the tooth (dense samples of the surface to a
3-times-subdivided mesh): at most 1.25 % of the diagonal, 1.1 % on the seams, so the seams hide no fin
that the points do not see.

Dense meshes (issue 12's brief: real closed scans have 30k-300k vertices).  Measured first (the default
run before, duck_gismo and femur_gfx subdivided once by ``trimesh.remesh.subdivide``: 36.5k / 40.6k vertices):
duck 70 s, femur 175 s on a loaded machine (81 s of CPU); the N/CP >= 8 bound counted on all points let the
nets grow with the density alone (duck 1168 -> 3456 control points at the r_max = 20 cap, femur 1162 ->
2478), the search's solves cost with them (femur: search 88 s of the 175), and twice subdivided (146k) the
duck's run was still in the segmentation after 185 s with 3.6 GB (below).  What changed:

* the search, DOP-I and DOP-II work on a well-spread subsample of ``CLOSED_WORK_POINTS`` (12k) points
  (:func:`work_subsample`: per patch in proportion, stratified over its square), the default nets counted on
  it; every fit after a stage, the correction, the two-sided fit and every figure use all points;
* :func:`nurbsfit.fit.multipatch.union_distances` bounds its queries of the neighbours' samples (the same
  distances, 1.9 s of a 145k-point measure before) and the correction's injectivity guard re-tests only the
  triangles around the vertices it puts back (the same parameters; hundreds of passes over all triangles
  of a dense patch before).

Measured (``bench_closed.py --dense --default-only --carry``, a loaded 2-core machine; % of the diagonal,
RMS / max / surface-to-mesh max; the originals unchanged: duck 0.080 / 0.90 / 0.81, 1168 CP, femur 0.081 /
0.44 / 0.54, 1162 CP): duck_s1 46 s (segmentation 7.4 s), 1342 CP, 0.087 / 1.14 / 1.30, peak 574 MB;
femur_s1 83 s (7.9 s), 1392 CP, 0.084 / 0.62 / 1.10, 582 MB; twice subdivided, with the original's
segmentation carried over (the segmentation's own time apart, below): duck_s2 (146k) 62 s, 1472 CP, 0.092 /
1.24 / 1.39, 680 MB; femur_s2 (162k) 93 s, 1406 CP, 0.091 / 0.62 / 0.74, 696 MB; seams ~1e-16, STEP solids valid, volume errors <= 0.22 %.  The nets per class of coupled
directions come within 20 % on the duck_s1 (degree 4 everywhere, knots 7 / 9 / 11 -> 8 / 10 / 12: the bound
on 12k points allows 1.3x the control points of 9128) but not on every row: the search's outcome on the same
objective varies by more than that between two inputs (its 16 x 12 genetic search ends by patience; at 10k
work points the duck_s1 kept its uniform start (3, 10) and femur_gfx itself moved from 0.54 to 0.89 %
surface-to-mesh), which is the search's variance, not the density's.  The surface-to-mesh max is higher on
the dense rows (1.1-1.4 against 0.5-0.8 %): the two-sided fit's first round lowers it (duck_s1 2.00 -> 1.77 %
at 10k work points) but its guard refuses the round.  Not done here: the segmentation of ~145k vertices
(:mod:`nurbsfit.segment`: its harmonic map's SuperLU with the minimum-degree ordering, > 3 minutes and
> 3.6 GB; COLAMD 8.5 s, 547 MB, CG with an AMG preconditioner 2.3 s, measured apart on the same Laplacian).

Which meshes come here (:func:`nurbsfit.pipeline.surface.reconstruct` decides): one manifold,
oriented component that is not a disk (:func:`needs_patches`), and disks whose one-patch map
is too distorted by the segmentation's threshold (``SPLIT_AREA_DISTORTION`` of
:mod:`nurbsfit.segment`; e.g. ``femur_sack``).

Small meshes: where the vertices are fewer than ``SAMPLE_POINTS_PER_CP`` (8) per control point
of the smallest default nets (six rows per direction and patch), the defaults fit points on the
triangles instead (midpoint subdivision, :func:`sample_small_mesh`: the mesh is the surface), and
the search's N/CP >= 8 bound counts the samples; ``summary.json["sampling"]`` gives
the vertex and the sample counts, the vertices per control point and the distances on the mesh
vertices apart.  Not done when ``knots`` are given (a fixed fit is fitted to the vertices).

Coarse facets: a closed mesh of a curved object with few triangles across its curvature lies inside
the smooth surface through its vertices (each triangle a chord).  Fitted to the vertices, the shell
follows that surface and encloses more than the mesh: torus_oded, 24 triangles around its tube, 1.22 %
(the STEP check allows 1 %).  Where :func:`nurbsfit.mesh.facets.facet_bulge` (point-normal triangles)
puts this share over ``FACET_VOLUME_LIMIT`` (0.5 %), the defaults fit points on the triangles (one
midpoint subdivision: the mesh is the surface), with the N/CP bound still counted on the vertices.
torus_oded: volume error 1.22 -> 0.34 %, the same 252 control points, RMS / max on the vertices
0.013 / 0.04 -> 0.033 / 0.08 % of the diagonal (the fit now runs between the vertices and the facets).
``summary.json["volume"]`` gives the shell's enclosed volume by its own quadrature
(:func:`nurbsfit.spline.multipatch.enclosed_volume`; no OpenCascade needed) against the mesh's.

Degrees and knots: ``degrees``/``knots`` given give one fixed fit.  Otherwise the default
is the search of :mod:`nurbsfit.fit.multipatch_search` started from bicubic with the most
uniform interior knots that keep N/CP >= 8 over all points (the CAD-grade bound of
``search_defaults("scan")``), at most 20, and at least 6 control points per direction
(``default_closed_knots``; ``search=False`` keeps that fit).  The search gives each class
of coupled directions its own degree and knot vector; a fixed fit gives one pair to all
patches, and as a cube layout couples u with v, both numbers of a pair must then be equal.

Speed on many-patch layouts (issue 12: the general layout gives 18-32 patches to genus >= 2 and several
holes).  A run re-solves the coupled system about 300 times (search ~150, DOP-I 60, correction up to 30
rounds, DOP-II ~33 evaluations with their adjoints, the two-sided rounds), and measured on pretzel2 (32
patches, 31k points after the small-mesh subdivision) a solve's cost was mostly per patch and per seam row,
not per point.  What changed (the same results to rounding; :mod:`nurbsfit.fit.multipatch`'s docstring):
SuperLU with diagonal pivots (:func:`~nurbsfit.fit.multipatch.spd_factor`; partial pivoting had lost the
symmetric order: 3.4x the fill, 10x the time), the thin-plate matrices and the continuity maps memoised
(on the knots; on the seams' C1 ratios, which a DOP-I move of an inner knot keeps), the C0 rows of the
elimination by a union-find, DᵀD by the banded numba kernel, one DOP-II model per patch for all its
evaluations, L_max once per run, the two-sided fit's mesh query in numba and its samples reused for the
summary's surface-to-mesh figures.  Measured (``bench_closed.py --generated --default-only``, run alternately
with main on the shared 2-core machine under load; seconds of the run, main -> this): pretzel2 224.5 -> 104.5
(search 108 -> 32 s, DOP-I 28.5 -> 9.4, correction 26 -> 13, DOP-II 23 -> 15), pretzel2_coarse 190 -> 60,
pants 82 -> 42, torus_2holes 90 -> 41, with the same RMS / max / surface-to-mesh figures and search
results; the shared meshes (``--default-only``) duck 43 -> 23, femur 47 -> 37, tooth 22 -> 12, penguin
125 -> 55, mushroom 31 -> 22, torus_oded 16 -> 9, torus_open 19 -> 8.5.  The solves agree to ~1e-14, but
the 23-30 rounds of the parameter correction (yes/no decisions per point: the injectivity guard) carry such
differences on to the 4th digit, and the two-sided fit's guards decide on them: femur RMS / max / s>m %
0.081 / 0.43 / 0.50 -> 0.081 / 0.44 / 0.52, mushroom 0.248 / 1.54 / 1.50 -> 0.252 / 1.55 / 1.51, penguin
0.094 / 0.65 / 1.12 -> 0.091 / 0.67 / 1.61 (main's two-sided round raised the points' RMS by 2.9 %, under the
3 % guard; here by more, so it was not kept); duck, tooth and both tori unchanged.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError, MeshTopologyError, NurbsfitError

DOP_MAX_EVALUATIONS = 60
"""Solves of the DOP-I knot refinement after the search, at least (``dop={"max_evaluations": ...}`` for another):
a budget in solves, not seconds, so that the same input and seed give the same surface on any
machine and under any load (about 5 s on the duck here; measured 39-75 solves per 5 s)."""

DOP_EVALUATIONS_PER_KNOT = 10
"""... and at least this many per knot that is a variable (a sweep of the coordinate search tries each knot
once or twice, so about five sweeps; the stall rule usually ends it earlier).  A fixed 60 cut the mushroom's
13 knots off after four sweeps still gaining (f̃ -66 % after 60 solves, -71 % after 150; final RMS 0.280
against 0.303 % of the diagonal after the same correction); the tooth's 5 knots stall after 41.  At most
``DOP_WORK`` / N solves for N points (but never fewer than ``DOP_MAX_EVALUATIONS``)."""

DOP_WORK = 600_000
"""Point-solves (solves times points) of DOP-I beyond which the per-knot budget is not raised: 60 solves of
a 10k-point mesh, the size of the default run's 90 s aim (the duck's 27 knots would take 270 solves,
about 0.2 s each); the small meshes get their per-knot budget (mushroom 3850 points: 130 solves)."""

DOP2_MAX_EVALUATIONS = 30
"""Objective evaluations (coupled solves, each with its adjoint) of the DOP-II weight refinement after DOP-I."""

DOP2_WEIGHT_RANGE = (0.5, 2.0)
"""Bounds of the free weights of DOP-II (the seam rows keep weight 1)."""

DOP2_CORRECTION_ROUNDS = None
"""Rounds of parameter correction of the rational patches after DOP-II (foot points moved by the new
weights; measured on the tooth: RMS / max 0.486 / 2.54 % of the diagonal without, 0.475 / 2.15 % with
one, against 0.497 / 2.18 % for the B-spline with three rounds).  None (default): the rule of the
correction before DOP-II (``reconstruct_closed(correction_rounds=None)``), rounds until one gains less than
``CORRECTION_TOL``."""

FIXED_CORRECTION_ROUNDS = 2
"""Rounds of parameter correction of a fixed fit (degrees and knots given) when ``correction_rounds`` is None:
the fixed fit is the quick one (aim <= 10 s on a 10k-vertex mesh), the default run corrects until the rounds
stop gaining (``CORRECTION_TOL``)."""

SAMPLE_POINTS_PER_CP = 8.0
"""Points per control point the closed defaults keep: a smaller mesh is fitted to points on its triangles
(:func:`sample_small_mesh`)."""

SAMPLE_KEEP_VERTEX_NETS = False
"""True: a sampled small mesh keeps the nets of its vertices' default knots (the search capped there).
False (default): the samples' own defaults and the search's N/CP >= 8 bound on the samples.  Measured
(``benchmarks/bench_small_meshes.py``, % of the diagonal, surface grid to the triangles / triangles to the
surface, max): annulus capped 0.72 / 0.83, uncapped 0.75 / 0.61; mushroom capped 8.9 / 6.5, uncapped
1.7 / 1.9 (the capped 80 control points cannot follow the cap's rim)."""

FACET_VOLUME_LIMIT = 0.005

CLOSED_WORK_POINTS = 12_000
"""Dense meshes: the search (MEP), DOP-I and DOP-II work on a well-spread subsample of at most this many of
the fitted points (per patch in proportion, stratified over its square: :func:`work_subsample`), and the
default nets (the search's start and its N/CP >= 8 bound) are counted on it; the fit after every stage, the
parameter correction, the two-sided fit and every figure use all points.  Why: the objective Φ is a mean
(size-free), so a subsample of a well-spread set estimates it, while a solve costs about the points times
the net; and the N/CP >= 8 bound, counted on all points, let the net grow with the sampling density alone,
against issue 11's rule (the same shape sampled more densely gives the same degrees and knot counts within
20 %): the duck subdivided once (36.5k vertices) went to the r_max = 20 cap, 3456 control points against
1168 on the 9128 vertices, with twice the surface-to-mesh max (1.54 against 0.81 % of the diagonal), in
70 s.  12k: about the mesh size of the default run's 90 s aim (10k, issue 12), so a dense mesh costs the
search what such a mesh does and gets the nets it gets, and above every shared closed mesh (femur_gfx, 10156
vertices, the largest), whose results stay as they were: at 10k femur_gfx's search ran on 98.5 % of its
points and took another path (RMS / max / surface-to-mesh 0.081 / 0.44 / 0.52 -> 0.082 / 0.47 / 0.89 % of
the diagonal: the search's own variance, see the dense figures below).  At least ``WORK_FLOOR_FACTOR`` times the points the
smallest default nets need at N/CP >= 8 are kept (a layout of many patches needs more: pretzel2's 32)."""

WORK_FLOOR_FACTOR = 4.0

#: a surface that takes the general layout (genus >= 2, several holes) and that the layout cannot cut
#: is subdivided (midpoint, the same triangles) at most this often while it has fewer vertices than
#: GENERAL_SUBDIVIDE_BELOW (measured: generated plates of 1.4-2.3k vertices fail, of >= 3.3k pass)
GENERAL_SUBDIVISIONS = 2
GENERAL_SUBDIVIDE_BELOW = 20000
"""Coarse facets: where the smooth surface through a closed mesh's vertices would enclose more than this
share of the mesh's volume beyond its triangles (:func:`nurbsfit.mesh.facets.facet_bulge`, PN triangles),
the defaults fit points on the triangles (one midpoint subdivision) instead of the vertices, so that the
shell encloses the mesh's volume and not its vertices' (the STEP solid's volume check allows 1 %; half
of it is left to the fit).  The search's N/CP >= 8 bound then still counts the vertices: the samples
hold the triangles, no detail.  Measured (estimate / the vertex fit's volume error): torus_oded
1.21 / 1.22 %, tooth 0.44 / 0.50 %, duck 0.22 / 0.20 %, femur 0.21 / 0.38 %."""

__all__ = ["ClosedRun", "closed_cp_floor", "sample_small_mesh", "work_subsample", "work_points", "reconstruct_closed", "default_closed_knots", "needs_patches", "corner_normal_jumps",
           "closed_surface_metrics"]


@dataclass(frozen=True, eq=False)
class ClosedRun:
    """Outcome of :func:`reconstruct_closed`.

    Attributes
    ----------
    surface : MultiPatch, the fitted poly-NURBS in the mesh's units
    summary : dict, the contents of ``summary.json``
    written : list of Path
    notes : list of str
    """

    surface: object
    summary: dict
    written: list = field(default_factory=list)
    notes: list = field(default_factory=list)


def needs_patches(report) -> bool:
    """Whether a mesh of this :class:`~nurbsfit.mesh.TopologyReport` must be cut into patches.

    True for one manifold, consistently oriented component that is not a disk: closed
    (no boundary loop), genus > 0, or several boundary loops.  Meshes that cannot be
    segmented at all (several components, non-manifold) give False: the disk check then
    refuses them with a message naming the components or vertices.
    """
    if report.n_components != 1 or not report.manifold or not report.oriented or report.n_faces == 0:
        return False
    return not report.is_disk


def default_closed_knots(patch_sizes, degree: int = 3, *, points_per_cp: float = 8.0, r_max: int = 20,
                         min_net: int = 6) -> int:
    """Interior knot count r (the same on every patch) with N/CP >= ``points_per_cp`` over the poly-NURBS.

    N is the number of points of all patches, CP = n_patches (p + 1 + r)² (counting the shared seam
    rows once per patch, so the true N / independent CP is higher).  A patch smaller than the rest
    (a cap) then gets fewer points per control point than the bound; the thin-plate smoothing keeps
    it determined.

    Parameters
    ----------
    patch_sizes : sequence of int, points (vertices) per patch
    degree : int
    points_per_cp : float, the bound of points per control point (8: ``search_defaults("scan")``)
    r_max : int, cap
    min_net : int, at least this many control points per direction (a net of 4 or 5 rows is all
        seam and first inner rows under C1 on four sides: its corners fold)

    Returns
    -------
    int >= 1
    """
    sizes = [max(1, int(n)) for n in patch_sizes]
    side = int(math.floor(math.sqrt(sum(sizes) / (len(sizes) * float(points_per_cp)))))
    return int(max(1, min_net - degree - 1, min(r_max, side - degree - 1)))


def closed_cp_floor(n_vertices, n_patches, degree: int = 3, *, knots=None,
                    points_per_cp: float | None = None) -> int:
    """Control points of the smallest default fit: ``n_patches`` nets of ``p + 1 + r`` rows per direction.

    ``r`` is the interior knot count given, or :func:`default_closed_knots`' for ``n_vertices`` (at
    least its ``min_net`` = 6 rows: fewer fold the corners of a patch with seams on four sides).
    """
    ppcp = SAMPLE_POINTS_PER_CP if points_per_cp is None else float(points_per_cp)
    n_p = max(1, int(n_patches))
    n = max(1, int(n_vertices))
    r = default_closed_knots([n / n_p] * n_p, int(degree), points_per_cp=ppcp) if knots is None else int(knots)
    return n_p * (int(degree) + 1 + r) ** 2


def sample_small_mesh(mesh, labels, n_patches, degree: int = 3, *, knots=None, points_per_cp: float | None = None,
                      max_levels: int = 3, min_levels: int = 0):
    """Points on the triangles of a mesh too small for N/CP >= ``points_per_cp`` at the smallest default nets.

    A mesh with fewer vertices than ``points_per_cp`` times :func:`closed_cp_floor` is refined by
    midpoint subdivision (every triangle into four, :func:`nurbsfit.solid.faces.midpoint_subdivide`:
    the surface is unchanged, the mesh IS the surface) until it has enough, at most
    ``max_levels`` times (64 times the vertices).  The original vertices keep their indices (the
    first ``mesh.n_vertices``), so the figures on them can be reported apart; every child
    triangle keeps its parent's patch label.

    Parameters
    ----------
    mesh : TriMesh;  labels : (n_faces,) patch label per face;  n_patches : int
    degree : the (largest) degree;  knots : the interior knot count given, or None
    points_per_cp : the bound (default ``SAMPLE_POINTS_PER_CP``);  max_levels : int >= 0
    min_levels : int >= 0, subdivide at least this often (a mesh whose facets stand off its smooth
        surface: :data:`FACET_VOLUME_LIMIT`), however many vertices it has

    Returns
    -------
    (mesh, labels, levels): the refined mesh and its face labels (the inputs when ``levels == 0``)
    """
    from ..solid.faces import midpoint_subdivide

    ppcp = SAMPLE_POINTS_PER_CP if points_per_cp is None else float(points_per_cp)
    want = (ppcp * closed_cp_floor(mesh.n_vertices, n_patches, degree, knots=knots, points_per_cp=ppcp)
            if ppcp > 0 else 0)
    lab = np.asarray(labels).ravel()
    k = 0
    while k < int(max_levels) and (mesh.n_vertices < want or k < int(min_levels)):
        mesh = midpoint_subdivide(mesh)       # the children in four blocks of the parents' order
        lab = np.tile(lab, 4)
        k += 1
    return mesh, lab, k


def work_points(n_points: int, n_patches: int, degree: int = 3) -> int:
    """How many of ``n_points`` fitted points the search and the DOP work on (:data:`CLOSED_WORK_POINTS`).

    All of them up to ``max(CLOSED_WORK_POINTS, WORK_FLOOR_FACTOR * SAMPLE_POINTS_PER_CP * floor)`` with
    ``floor`` the control points of the smallest default nets (:func:`closed_cp_floor` at six rows per
    direction and patch), that many beyond.
    """
    floor = int(n_patches) * max(6, int(degree) + 1) ** 2
    cap = int(max(CLOSED_WORK_POINTS, WORK_FLOOR_FACTOR * SAMPLE_POINTS_PER_CP * floor))
    return int(min(int(n_points), cap))


def work_subsample(points, uv, n_work: int, *, seed: int = 0):
    """A well-spread subsample of the patches' points: ``n_work`` in all, per patch in proportion.

    Each patch keeps about ``n_work * N_i / N`` of its ``N_i`` points, drawn by
    :func:`nurbsfit.fit.search.stratified_subsample` over its square (every non-empty cell of a grid of
    about four points a cell keeps one, the density follows the data's), so that the mean objective of
    the subsample estimates that of all points and every knot span keeps points.

    Parameters
    ----------
    points, uv : lists of (N_i, 3) and (N_i, 2) arrays per patch
    n_work : int, the total wanted (all points when it is not below their number)
    seed : int

    Returns
    -------
    (points, uv, index): the lists of the subsample's points and parameters per patch and the (n_i,)
    indices into each patch's points (the inputs and ``arange`` when nothing is left out)
    """
    from ..fit.search import stratified_subsample

    n = sum(len(p) for p in points)
    if int(n_work) >= n:
        return list(points), list(uv), [np.arange(len(p)) for p in points]
    pw, uw, iw = [], [], []
    for k, (P, U) in enumerate(zip(points, uv)):
        want = max(1, int(round(int(n_work) * len(P) / float(n))))
        idx = stratified_subsample(np.asarray(U, float), want, seed=int(seed) + k) if want < len(P) \
            else np.arange(len(P))
        pw.append(np.asarray(P, float)[idx])
        uw.append(np.asarray(U, float)[idx])
        iw.append(idx)
    return pw, uw, iw


def _side_uv(k, t):
    t = np.asarray(t, float)
    z, o = np.zeros_like(t), np.ones_like(t)
    return np.column_stack([(t, z), (o, t), (t, o), (z, t)][k])


def corner_normal_jumps(multipatch, interfaces, *, offset: float = 0.01) -> dict:
    """Normal angle across the seams at their ends (the corners) and at ``offset`` of a side from them.

    Parameters
    ----------
    multipatch : MultiPatch of surfaces
    interfaces : the layout's interfaces (``patches``, ``edges``, ``flip``)
    offset : float, the along-side parameter distance from the corner of the second measure

    Returns
    -------
    dict ``at_corners_deg`` (largest angle between the two patches' normals exactly at a seam end),
    ``near_corners_deg`` (largest at ``offset`` from the ends), ``singular_corners`` (seam ends
    where a patch has no normal of its own: ``|S_u x S_v| < 1e-3 |S_u| |S_v|``, or ``S_u`` and
    ``S_v`` vanish).  Two kinds occur: a corner of 180 degrees (a layout midpoint on a straight
    side: ``S_u`` and ``S_v`` parallel), and a corner where three or five patches meet, at which C1
    seams collapse the 2 x 2 corner control points into one (``S_u = S_v = S_uv = 0``).  There
    the normal the patch has just inside the corner is used: the first term of the Taylor series
    of ``(S_u x S_v)(c + t (a, b))`` in ``t`` that does not vanish, ``(a, b)`` pointing inside
    along the diagonal -- the direction the normal takes once off the corner, the normal the
    surface has there.
    """
    from ..fit.multipatch import _edges_of, _flip_of

    def normals(patch, uv):
        d = patch.derivatives(uv, order=2)
        su, sv = d[:, 1, 0], d[:, 0, 1]
        n = np.cross(su, sv)
        lsu, lsv = np.linalg.norm(su, axis=1), np.linalg.norm(sv, axis=1)
        big = np.max([np.linalg.norm(d[:, a, b], axis=1) for a, b in ((1, 0), (0, 1), (2, 0), (1, 1), (0, 2))],
                     axis=0) + 1e-300
        flat = np.maximum(lsu, lsv) < 1e-9 * big                      # S_u = S_v = 0
        bad = flat | (np.linalg.norm(n, axis=1) < 1e-3 * lsu * lsv)
        if bad.any():
            a, b = (1.0 - 2.0 * np.round(uv[bad])).T[:, :, None]      # into the patch from its corner
            db = d[bad]
            su_t = a * db[:, 2, 0] + b * db[:, 1, 1]                   # d/dt S_u along (a, b)
            sv_t = a * db[:, 1, 1] + b * db[:, 0, 2]
            n1 = np.cross(su_t, db[:, 0, 1]) + np.cross(db[:, 1, 0], sv_t)
            n2 = np.cross(su_t, sv_t)
            n[bad] = np.where(flat[bad][:, None], n2, n1)
        return n, bad

    at, near, sing = 0.0, 0.0, 0
    for itf in interfaces:
        i, j = (int(v) for v in itf["patches"])
        ki, kj = _edges_of(itf)
        flip = _flip_of(itf, ki)
        t = np.array([0.0, offset, 1.0 - offset, 1.0])
        ni, bi = normals(multipatch.patches[i], _side_uv(ki, t))
        nj, bj = normals(multipatch.patches[j], _side_uv(kj, 1.0 - t if flip else t))
        ang = np.degrees(np.arctan2(np.linalg.norm(np.cross(ni, nj), axis=1), np.einsum("ij,ij->i", ni, nj)))
        at = max(at, float(ang[[0, 3]].max()))
        near = max(near, float(ang[[1, 2]].max()))
        sing += int(bi[[0, 3]].sum() + bj[[0, 3]].sum())
    return {"at_corners_deg": at, "near_corners_deg": near, "singular_corners": sing}


def closed_surface_metrics(res, scale: float) -> dict:
    """Figures of a :class:`~nurbsfit.fit.multipatch.PatchesResult` in the mesh's units.

    Parameters
    ----------
    res : PatchesResult of normalised points
    scale : float, the normalisation's scale (lengths times ``scale`` are in the mesh's units)

    Returns
    -------
    dict with ``patches`` (per patch), the totals, ``max_seam_gap`` (absolute and relative to the
    diagonal), ``max_normal_angle_deg`` (along the seams away from the corners), the corner jumps
    (:func:`corner_normal_jumps`) and the seams.
    """
    tot = res.total_metrics
    diag = tot["bbox_diagonal"]
    patches = []
    for i, m in enumerate(res.patch_metrics):
        q = res.params[i].quality
        patches.append({"patch": i, "n_points": int(m["n_points"]),
                        "rms_distance": m["rms_distance"] * scale, "max_distance": m["max_distance"] * scale,
                        "rms_distance_rel": m["rms_distance_rel"], "max_distance_rel": m["max_distance_rel"],
                        "max_distance_own_patch_rel": m.get("max_distance_own_patch_rel", m["max_distance_rel"]),
                        "flipped_triangles": int(m["flipped_triangles"]), "lambda": float(m["lambda"]),
                        "map_quality": _jsonable(q)})
    gaps = [s["max_gap"] for s in res.seams]
    angles = [s["max_normal_angle_deg"] for s in res.seams if np.isfinite(s["max_normal_angle_deg"])]
    corner = corner_normal_jumps(res.multipatch, res.layout.interfaces)
    seams = [{**s, "max_gap": s["max_gap"] * scale,
              "max_cross_derivative_mismatch": s["max_cross_derivative_mismatch"] * scale} for s in res.seams]
    gap = float(max(gaps)) if gaps else 0.0
    return {"patches": patches, "n_points": int(tot["n_points"]),
            "rms_distance": tot["rms_distance"] * scale, "max_distance": tot["max_distance"] * scale,
            "rms_distance_rel": tot["rms_distance_rel"], "max_distance_rel": tot["max_distance_rel"],
            "max_distance_own_patch_rel": tot.get("max_distance_own_patch_rel", tot["max_distance_rel"]),
            "bbox_diagonal": diag * scale, "max_seam_gap": gap * scale, "max_seam_gap_rel": gap / diag,
            "max_normal_angle_deg": float(max(angles)) if angles else 0.0,
            "corner_normal_jump_deg": corner["at_corners_deg"],
            "corner_normal_jump_near_deg": corner["near_corners_deg"],
            "singular_corners": corner["singular_corners"], "seams": seams}


def _jsonable(q):
    if q is None:
        return None
    if isinstance(q, dict):
        d = q
    elif hasattr(q, "as_dict"):
        d = q.as_dict()
    elif hasattr(q, "__dataclass_fields__"):
        d = {k: getattr(q, k) for k in q.__dataclass_fields__}
    else:
        return None
    out = {}
    for k, v in d.items():
        if isinstance(v, (bool, np.bool_)):
            out[k] = bool(v)
        elif isinstance(v, (int, np.integer)):
            out[k] = int(v)
        elif isinstance(v, (float, np.floating)):
            out[k] = float(v)
    return out


def _segmentation_of(mesh, segmentation, *, patches, seed):
    """The segmentation to use: the one given, or :func:`nurbsfit.segment` of the mesh."""
    if segmentation is not None:
        return segmentation
    import nurbsfit

    try:
        seg = nurbsfit.segment
    except AttributeError:
        seg = None
    if not callable(seg):
        raise NurbsfitError(
            f"{mesh.name}: a closed or genus-g mesh must be cut into disk patches, and this build has no "
            "automatic segmentation (nurbsfit.segment); cut it yourself and run `nurbsfit patches` with --labels")
    # no number asked: as few patches as the topology allows (six for closed genus 0). "auto" (asked)
    # adds rings of four where the cube layout has long quarters (nurbsfit.segment's
    # CLOSED_RING_ASPECT rule); not the default: measured on femur_gfx the better-shaped 18
    # patches fit worse at the same control points (RMS 0.139 -> 0.186 %, max 0.92 -> 1.43 % of the
    # diagonal) and the penguin's 10 no better (3.20 -> 3.45 %), benchmarks/bench_closed.py --six
    # none asked: "fit", the six unless a patch's map squeezes a protrusion (then rings and inset splits
    # until no patch's mean area distortion is above nurbsfit.segment's INSET_AREA_DISTORTION; penguin)
    return seg(mesh, patches="fit" if patches is None else patches, seed=seed)


def _seg_summary(seg) -> dict:
    """The segmentation's own figures for summary.json (whatever it reports)."""
    for name in ("summary", "figures", "metrics", "as_dict"):
        v = getattr(seg, name, None)
        if callable(v):
            try:
                v = v()
            except TypeError:
                v = None
        if isinstance(v, dict):
            # the labels (one per face) belong in segments.json (``nurbsfit segment``), not in the summary
            return _json_tree({k: x for k, x in v.items() if k != "labels"})
    return {}


def _patch_count(seg, patches, segmentation) -> dict:
    """How the number of patches was decided (for summary.json)."""
    n = int(len(np.unique(np.asarray(seg.labels))))
    if segmentation is not None:
        return {"patches": n, "decision": "segmentation given"}
    if patches is not None and patches != "auto":
        return {"patches": n, "decision": f"asked (patches={patches})"}
    pc = (getattr(seg, "info", None) or {}).get("patch_count")
    if pc:
        return _json_tree(pc)
    return {"patches": n, "decision": f"as few as the topology and the map allow ({getattr(seg, 'method', '?')})"}


def _json_tree(v):
    if isinstance(v, dict):
        return {str(k): _json_tree(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_tree(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist() if v.size <= 10000 else f"array {v.shape}"
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    return str(v)


def check_closed_options(*, degrees, knots, tolerance=None) -> None:
    """Refuse options that the poly-NURBS branch cannot honour (errors name the parameter)."""
    if tolerance is not None:
        raise InputError("tolerance mode fits one patch; a closed or genus-g mesh is fitted as several "
                         "patches: drop --tolerance and give --degrees/--knots (or neither)", parameter="tolerance")
    if degrees is not None:
        if not all(1 <= int(d) <= 6 for d in degrees):
            raise InputError(f"degrees must be between 1 and 6, got {list(degrees)}", parameter="degrees")
    if knots is not None and not all(int(r) >= 0 for r in knots):
        raise InputError(f"knots must be >= 0 (interior knot counts), got {list(knots)}", parameter="knots")


def reconstruct_closed(mesh, out, *, segmentation=None, patches=None, input_name=None, degrees=None, knots=None,
                       smoothing=None, formats=None, seed: int = 0, quiet: bool = True, repairs=None,
                       topology_report=None, tolerance=None, search=None, correction_rounds=None,
                       split_reason=None, dop=None, dop2=None, two_sided=None) -> ClosedRun:
    """Segment, fit a C1 poly-NURBS and write every output into ``out`` (see the module docstring).

    Parameters
    ----------
    mesh : TriMesh, one manifold oriented component (closed, genus g, or a badly mapped disk)
    out : str or Path, output folder
    segmentation : optional, an object with ``labels`` (one patch label per face of ``mesh``) and
        ``corners`` (per patch four vertex ids of ``mesh``, or None); default :func:`nurbsfit.segment`
    patches : int, optional, the number of patches asked of the segmentation
    input_name : str, the input's name in the summary
    degrees, knots : (2,) ints, optional: one fixed fit; default bicubic, knots from
        :func:`default_closed_knots`
    smoothing : None (λ = λ̂ N / n_patches, the scan objective's weight, ``SCAN_SMOOTHING``), "paper"
        (Eq. 30 per patch) or a number >= 0
    split_reason : str, optional: why an open disk is split (recorded in the summary and the notes)
    correction_rounds : None or int, rounds of parameter correction after the fit (foot points, seam points
        sliding along their side; :mod:`nurbsfit.fit.multipatch_correction`): None (default) rounds until
        one lowers the RMS residual by less than ``CORRECTION_TOL`` (the one-patch hybrid fit's rule, at most
        :func:`nurbsfit.fit.hybrid.correction_rounds`; a fixed fit: ``FIXED_CORRECTION_ROUNDS``), an int that
        many; 0: none
    formats : None (what is installed), "" or a list of formats; ``step`` writes a sewn solid
    seed : int, seed of the segmentation
    quiet : bool, no progress bar
    repairs : dict, what reading the file repaired (for the summary)
    topology_report : TopologyReport of ``mesh``, optional (computed when missing)
    tolerance : must be None (tolerance mode is one patch only)
    search : None (default: when degrees or knots are missing, the search of
        :func:`nurbsfit.fit.multipatch_search.poly_nurbs_search`, started from the default fit),
        False (no search: the default fit), or a dict of options of that search
    dop : None (default: after the search, DOP-I refines the knot values per class of coupled
        directions with ``DOP_MAX_EVALUATIONS`` solves, :func:`nurbsfit.fit.multipatch_refine.refine_poly_knots`
        on the search's objective), False (keep the search's knots), or a dict of its options
    dop2 : None (default: after DOP-I, DOP-II optimises the weights of all patches with
        ``DOP2_MAX_EVALUATIONS`` coupled solves in ``DOP2_WEIGHT_RANGE``,
        :func:`nurbsfit.fit.multipatch_weights.refine_poly_weights`), False (B-spline patches),
        or a dict of its options (``max_evaluations``, ``weight_range``, ``correction_rounds`` after it, default
        ``DOP2_CORRECTION_ROUNDS``; ``keep_max=False`` keeps a result
        that lowers f̃ but raises the max distance, which is refused by default)
    two_sided : None (default: after a correction run until it stops gaining, i.e. not a fixed fit nor an
        int ``correction_rounds``), True, False, or a dict of options of
        :func:`nurbsfit.fit.multipatch_twosided.two_sided_refit` (``rounds``, ``weight``, ...): the last
        stage, surface samples farther from the mesh than their local data explain pulled to their nearest
        mesh points (module docstring, step 4c); ``summary.json["surface_to_mesh"]`` is reported either way

    Returns
    -------
    ClosedRun
    """
    from .. import __version__
    from .._atomic import write_json
    from .._progress import progress
    from ..fit.multipatch import count_design_variables, fit_patches, seam_defects, split_by_labels
    from ..mesh import TriMesh, normalise, topology
    from ..report import multipatch_deviation_png
    from ..spline import MultiPatch
    from ..spline.io import write_nurbsfit
    from ._common import Pictures, write_interchange

    t_all = time.perf_counter()
    out = Path(out)
    input_name = str(mesh.name if input_name is None else input_name)
    check_closed_options(degrees=degrees, knots=knots, tolerance=tolerance)
    _check_two_sided(two_sided)
    want = []
    if formats:
        from ..io.formats import parse_formats, require_formats

        require_formats(formats)
        want = parse_formats(formats)
    topo = topology_report if topology_report is not None else topology(mesh)
    stages = []
    pts_user = np.asarray(mesh.vertices, dtype=np.float64)
    pts, centre, scale = normalise(pts_user, name=input_name)
    nmesh = TriMesh(pts, np.asarray(mesh.faces), name=mesh.name)
    notes = [split_reason] if split_reason else []
    with Pictures() as pictures, progress(6, desc="closed surface", quiet=quiet, unit="stage") as bar:
        t0 = time.perf_counter()
        for attempt in range(GENERAL_SUBDIVISIONS + 1):
            try:
                seg = _segmentation_of(nmesh, segmentation, patches=patches, seed=seed)
                break
            except MeshTopologyError as exc:
                # the general layout (genus >= 2, several holes) needs junctions whose triangle fans
                # reach the regions' interiors; a coarse mesh is segmented and fitted as its midpoint
                # subdivision (the same surface: the triangles are unchanged)
                from ..segment import takes_general_layout

                if (segmentation is not None or not takes_general_layout(topo.genus, len(topo.boundary_loops))
                        or attempt == GENERAL_SUBDIVISIONS or nmesh.n_vertices >= GENERAL_SUBDIVIDE_BELOW):
                    raise
                from ..solid.faces import midpoint_subdivide

                notes.append(f"the general layout found no quad layout on the {nmesh.n_vertices} vertices ({exc}); "
                             "segmented and fitted its midpoint subdivision (the same triangles)")
                mesh = midpoint_subdivide(mesh)
                nmesh = midpoint_subdivide(nmesh)
                pts_user = np.asarray(mesh.vertices, dtype=np.float64)
                pts = np.asarray(nmesh.vertices, dtype=np.float64)
        labels = np.asarray(seg.labels).ravel()
        pc = ((getattr(seg, "info", None) or {}).get("patch_count") if segmentation is None
              and patches in ("auto", None) else None)
        if pc and (pc.get("rings", 1) > 1 or pc.get("inset_splits")):
            notes.append(f"number of patches chosen: {pc['decision']} (give --patches 6 for the cube layout)")
        stages.append({"stage": "segment", "seconds": time.perf_counter() - t0})
        bar.update(1)
        # the defaults only (no --knots given): a small mesh, or one whose facets stand off its smooth
        # surface, is fitted to points on its triangles
        from ..mesh.facets import facet_bulge, mesh_volume

        bulge = facet_bulge(nmesh)
        faceted = knots is None and not topo.boundary_loops and abs(bulge["relative"]) > FACET_VOLUME_LIMIT
        fmesh, flabels, n_levels = sample_small_mesh(
            nmesh, labels, len(np.unique(labels)), 3 if degrees is None else max(int(d) for d in degrees),
            points_per_cp=SAMPLE_POINTS_PER_CP if knots is None else 0.0)
        facet_only = faceted and n_levels == 0
        if facet_only:
            fmesh, flabels, n_levels = sample_small_mesh(nmesh, labels, len(np.unique(labels)), points_per_cp=0.0,
                                                         min_levels=1)
            notes.append(f"coarse facets: a smooth surface through the {nmesh.n_vertices} vertices would enclose "
                         f"{100 * bulge['relative']:.2f} % more than the mesh's triangles (over "
                         f"{100 * FACET_VOLUME_LIMIT:g} %): fitted to {fmesh.n_vertices} points on the triangles, "
                         "N/CP counted on the vertices; give --knots to fit the vertices")
        # the N/CP >= 8 bound counts vertices where only the facets asked for samples
        ppcp_fit = SAMPLE_POINTS_PER_CP * (fmesh.n_vertices / nmesh.n_vertices if facet_only else 1.0)
        if n_levels and not facet_only:
            notes.append(f"{nmesh.n_vertices} vertices are too few for N/CP >= {SAMPLE_POINTS_PER_CP:g} at the "
                         f"smallest default nets: fitted to {fmesh.n_vertices} points on the triangles "
                         f"({n_levels} midpoint subdivisions); the figures on the mesh vertices are in summary.json")
        pmeshes = split_by_labels(fmesh, flabels)
        # which patch points are vertices of the mesh (midpoint subdivision keeps their indices first)
        vert_of = [np.unique(np.asarray(fmesh.faces)[flabels == lab].ravel()) < nmesh.n_vertices
                   for lab in np.unique(flabels)]
        uniq = np.unique(labels)
        corners = None
        seg_corners = getattr(seg, "corners", None)
        if seg_corners is not None:
            corners = []
            for k, lab in enumerate(uniq):
                c = seg_corners[int(lab)] if len(seg_corners) > int(lab) else None
                corners.append(None if c is None else pts[np.asarray(c, dtype=np.int64)])
        sizes = [m.n_vertices for m in pmeshes]
        fixed = degrees is not None and knots is not None
        for name, val in (("degrees", degrees), ("knots", knots)):
            if val is not None and int(val[0]) != int(val[1]) and not fixed:
                raise InputError(f"{name} {list(val)}: the seams of the patch layout couple u with v, so one pair "
                                 f"for all patches must be equal (e.g. {val[0]} {val[0]}); or leave it out and the "
                                 "search picks one per class of coupled directions", parameter=name)
        deg = tuple(int(d) for d in degrees) if degrees is not None else (3, 3)
        # a dense mesh: the search and the DOP on a subsample, the default nets counted on it (CLOSED_WORK_POINTS)
        n_work = work_points(sum(sizes), len(sizes), max(deg))
        sizes_w = [s_ * n_work / float(sum(sizes)) for s_ in sizes]
        # a sampled small mesh: the default knots of its vertices (the samples add no detail)
        kn = tuple(int(r) for r in knots) if knots is not None else (default_closed_knots(
            [nmesh.n_vertices / len(sizes)] * len(sizes) if n_levels and SAMPLE_KEEP_VERTEX_NETS else sizes_w,
            max(deg), points_per_cp=ppcp_fit),) * 2
        if not fixed and search is False:
            notes.append(f"degrees {list(deg)} and interior knots {list(kn)} chosen for N/CP >= 8 over all "
                         f"{sum(sizes)} points; give --degrees and --knots for another fixed fit")
        t0 = time.perf_counter()
        from ..fit.objectives import SCAN_SMOOTHING

        lam = (SCAN_SMOOTHING * sum(sizes) / len(sizes) if smoothing is None else
               "paper" if smoothing == "paper" else float(smoothing))
        from ..segment import CONCENTRATED_SQUEEZE_SHARE

        # a patch whose map still squeezes part of it (the segmentation could not split it: penguin's
        # patch 7 at a saturated corner) gets its map stretch-reweighted, boundary parameters kept
        res = fit_patches(pmeshes, degrees=deg, knots=kn, continuity="C1", smoothing=lam,
                          corners=corners, names=[f"patch {k}" for k in range(len(pmeshes))], distances="union",
                          reweight_squeezed=CONCENTRATED_SQUEEZE_SHARE)
        if res.info.get("reweighted"):
            notes.append("squeezed patch maps, stretch reweighting (share of the area under 1/10 of its fair "
                         "share of the square, before -> after): " + ", ".join(
                             f"patch {r['patch']} {r['squeeze_share']:.3g} -> {r['after']:.3g}"
                             + (" (reweighted map used)" if r["kept"] else " (no gain: its map kept)")
                             for r in res.info["reweighted"]))
        stages.append({"stage": "poly-NURBS least squares (C1)", "degrees": list(deg), "interior_knots": list(kn),
                       "rms_distance_rel": res.total_metrics["rms_distance_rel"],
                       "max_distance_rel": res.total_metrics["max_distance_rel"],
                       "seconds": time.perf_counter() - t0,
                       **{f"{k}_seconds": v for k, v in res.info["seconds"].items()}})
        bar.update(1)
        search_info = None
        if not fixed and search is not False:
            from ..fit.multipatch_search import poly_nurbs_search

            t0 = time.perf_counter()
            pts_p, uv_p, _ = work_subsample([np.asarray(p.mesh.vertices, float) for p in res.params],
                                            [np.clip(np.asarray(p.uv, float), 0.0, 1.0) for p in res.params],
                                            n_work, seed=seed)
            opts = dict(search or {})
            if degrees is not None:
                opts["degree_range"] = (int(degrees[0]),) * 2
            if knots is not None:
                opts["knot_range"] = (int(knots[0]),) * 2
            # no time limit: the search's own bounds (generations, patience) end it, so that the result
            # does not depend on the machine's speed or load
            opts.setdefault("time_limit", None)
            opts.setdefault("l_max", _l_max(res))
            if facet_only:
                opts.setdefault("points_per_cp", ppcp_fit)
            if n_levels and SAMPLE_KEEP_VERTEX_NETS:
                # fitted to samples of a small mesh: no more control points than the smallest default
                # nets, however many samples (they hold the surface between the vertices, no more detail)
                opts.setdefault("knot_range", (1, int(kn[0])))
                opts.setdefault("degree_range", (2, int(deg[0])))
            sr = poly_nurbs_search(pts_p, uv_p, res.layout, seed=seed, start=(deg[0], kn[0]), **opts)
            res = _refit(res, sr.degrees, sr.knots, smoothing=lam, rounds=0)
            deg, kn = None, None
            search_info = {"classes": [c["members"] for c in sr.classes], "best": sr.best.to_dict(),
                           "phi": sr.phi, "evaluations": sr.evaluations, "generations_run": sr.generations_run,
                           "stop_reason": sr.stop_reason, "history": sr.history, "seconds": sr.seconds}
            stages.append({"stage": "poly-NURBS search (MEP, per class of coupled directions)",
                           "work_points": int(sum(len(p) for p in pts_p)), "evaluations": sr.evaluations, "generations": sr.generations_run,
                           "stop_reason": sr.stop_reason, "phi": sr.phi,
                           "rms_distance_rel": res.total_metrics["rms_distance_rel"],
                           "max_distance_rel": res.total_metrics["max_distance_rel"],
                           "seconds": time.perf_counter() - t0})
            if dop is not False:
                res, dop_stage = _dop_stage(res, sr, pts_p, uv_p, lam=lam, options=dop)
                stages.append(dop_stage)
                search_info["dop"] = {k: dop_stage[k] for k in ("interior_knots", "f_tilde_before", "f_tilde",
                                                                 "evaluations", "stop_reason")}
        if correction_rounds is None or correction_rounds:
            t0 = time.perf_counter()
            n_p = res.layout.n_patches
            degs_p = [tuple(int(d) for d in x.degrees) for x in res.multipatch.patches]
            kn_p = [tuple(np.asarray(t) for t in x.knots) for x in res.multipatch.patches]
            before = (res.total_metrics["rms_distance_rel"], res.total_metrics["max_distance_rel"])
            # a fixed fit (--degrees and --knots) is the quick one (aim <= 10 s): its few rounds as before
            c_rounds, c_tol = _correction_plan(FIXED_CORRECTION_ROUNDS if fixed and correction_rounds is None
                                               else correction_rounds, res)
            res = _refit(res, degs_p, kn_p, smoothing=lam, rounds=c_rounds, tol=c_tol)
            n_done = len(res.info.get("correction", []))
            stages.append({"stage": f"parameter correction ({n_done} rounds"
                           + (f" of at most {c_rounds}, until one lowers the RMS residual by less than {c_tol:g}"
                              if c_tol is not None else "") + ", corners kept, seam points along the seams)",
                           "patches": n_p, "rms_distance_rel_before": before[0], "max_distance_rel_before": before[1],
                           "rms_distance_rel": res.total_metrics["rms_distance_rel"],
                           "max_distance_rel": res.total_metrics["max_distance_rel"],
                           "history": res.info.get("correction", []), "seconds": time.perf_counter() - t0})
        if search_info is not None and dop2 is not False:
            # DOP-II last, on the parameters the correction left: its f̃ is the final fit's
            res, dop2_stage = _dop2_stage(res, lam=lam, options=dop2, n_work=n_work, seed=seed)
            stages.append(dop2_stage)
            search_info["dop2"] = {k: dop2_stage[k] for k in ("f_tilde_before", "f_tilde", "n_variables",
                                                              "evaluations", "weight_range", "message")}
        from ..fit.multipatch_twosided import _MeshQuery

        mesh_query = _MeshQuery(pts, nmesh.faces)
        if two_sided is True or isinstance(two_sided, dict) or (
                two_sided is None and correction_rounds is None and not fixed):
            res, ts_stage = _two_sided_stage(res, mesh_query, lam=lam, options=two_sided)
            s2m_samples = ts_stage.pop("_sample_distances", None)
            stages.append(ts_stage)
        else:
            s2m_samples = None
        fig = closed_surface_metrics(res, scale)
        s2m = _surface_to_mesh_figures(res, mesh_query, scale, distances=s2m_samples)
        for pf, d in zip(fig["patches"], s2m.pop("patches")):
            pf["surface_to_mesh"] = d
        dv = np.concatenate([d[:len(m)][m] for d, m in zip(res.distances, vert_of)])
        sampling = {"n_mesh_vertices": int(nmesh.n_vertices), "subdivisions": int(n_levels),
                    "reason": ("coarse facets" if facet_only else "few vertices" if n_levels else None),
                    "facet_bulge_rel": float(bulge["relative"]), "facet_volume_limit": FACET_VOLUME_LIMIT,
                    "n_samples": int(fmesh.n_vertices), "points_per_cp_rule": SAMPLE_POINTS_PER_CP,
                    "n_points_vertices": int(dv.size),
                    "rms_distance_rel_vertices": float(np.sqrt(np.mean(dv * dv)) / fig["bbox_diagonal"] * scale),
                    "max_distance_rel_vertices": float(dv.max() / fig["bbox_diagonal"] * scale)}
        mp_n = res.multipatch
        mp = MultiPatch(patches=tuple(s.with_control_points(np.asarray(s.control_points) * scale + centre)
                                      for s in mp_n.patches),
                        interfaces=mp_n.interfaces, boundaries=mp_n.boundaries)
        written = [write_nurbsfit(mp, out / "surface.json")]
        bar.update(1)
        allp = np.concatenate([np.asarray(p.mesh.vertices) * scale + centre for p in res.params])
        png = pictures.draw(multipatch_deviation_png, mp, allp, np.concatenate(res.distances) * scale,
                            out / "deviation.png",
                            title=f"{Path(input_name).name}: {len(pmeshes)} C1 patches, point-to-surface distance")
        if png is not None:
            written.append(png)
        bar.update(1)
        # seams of the surface in the mesh's units: gaps after the scaling back
        seams_user = seam_defects(mp, res.layout.interfaces, samples=51)
        fig["max_seam_gap_written"] = float(max((s["max_gap"] for s in seams_user), default=0.0))
        closed = not res.layout.free_sides
        step_info = None
        volume_info = None
        if closed:
            from ..spline.multipatch import enclosed_volume

            vol_mesh = mesh_volume(pts_user, mesh.faces)
            vol_surf = abs(enclosed_volume(mp))
            volume_info = {"mesh": abs(vol_mesh), "surface": vol_surf,
                           "error_rel": abs(vol_surf - abs(vol_mesh)) / abs(vol_mesh) if vol_mesh else None,
                           "facet_bulge_rel": float(bulge["relative"])}
        t0 = time.perf_counter()
        fmt_names = want if formats else None
        if closed and (formats is None or "step" in want):
            from ..io.cad import have_ocp

            if have_ocp():
                from ..errors import InvalidGeometryError
                from ..io.cad import write_step, write_step_solid

                tol = max(1e-7 * fig["bbox_diagonal"], 10.0 * fig["max_seam_gap_written"])
                try:
                    path, facts = write_step_solid(mp, out / "surface.step", tolerance=tol)
                    step_info = {**facts, "sewing_tolerance": tol, "mesh_volume": vol_mesh,
                                 "volume_error": abs(abs(facts["volume"]) - abs(vol_mesh)) / abs(vol_mesh)
                                 if vol_mesh else None}
                except InvalidGeometryError as exc:
                    # the faces are still worth having: write them as a compound, say why it is no solid
                    path = write_step(mp, out / "surface.step")
                    step_info = {"valid": False, "closed": False, "n_solids": 0, "sewing_tolerance": tol,
                                 "mesh_volume": vol_mesh, "volume_error": None, "reason": str(exc)}
                    notes.append(f"surface.step holds the {len(mp.patches)} faces, not a solid: {exc}")
                written.append(path)
                fmt_names = [n for n in (want or _default_formats()) if n != "step"]
        if formats == "":
            more, fnotes = [], []
        else:
            more, fnotes = write_interchange(mp, out, "surface", fmt_names if fmt_names is not None else formats,
                                             skip=("json",))
        written.extend(more)
        notes.extend(fnotes)
        stages.append({"stage": "report", "seconds": time.perf_counter() - t0})
        bar.update(1)
        lay = res.layout
        M = lay.direction_coupling()
        summary = {
            "input": input_name,
            "mode": ("poly-NURBS least squares" if fixed else "poly-NURBS least squares (default degrees and knots)"
                     if search is False else "poly-NURBS hybrid optimisation (MEP per class of coupled directions)"),
            "status": "complete",
            "topology": {"closed": len(topo.boundary_loops) == 0, "genus": topo.genus,
                         "boundary_loops": len(topo.boundary_loops), "n_vertices": int(topo.n_vertices),
                         "n_faces": int(topo.n_faces)},
            "n_patches": int(lay.n_patches),
            "continuity": "C1",
            "n_points": fig["n_points"],
            "degrees": list(deg) if deg is not None else [list(x.degrees) for x in mp.patches],
            "interior_knots": list(kn) if kn is not None else [
                [len(t) - 2 * p - 2 for t, p in zip(x.knots, x.degrees)] for x in mp.patches],
            "search": search_info,
            "n_control_points": int(res.fit.n_all),
            "n_independent_control_points": int(res.fit.n_free),
            "points_per_control_point": fig["n_points"] / float(res.fit.n_free),
            "vertices_per_control_point": nmesh.n_vertices / float(res.fit.n_free),
            "sampling": sampling,
            "design_variables_eq40": count_design_variables(M, np.array(
                [len(x.knots[0]) - 2 * x.degrees[0] - 2 for x in mp.patches]
                + [len(x.knots[1]) - 2 * x.degrees[1] - 2 for x in mp.patches])),
            **{k: fig[k] for k in ("rms_distance", "max_distance", "rms_distance_rel", "max_distance_rel",
                                   "max_distance_own_patch_rel", "bbox_diagonal", "max_seam_gap", "max_seam_gap_rel", "max_seam_gap_written",
                                   "max_normal_angle_deg", "corner_normal_jump_deg",
                                   "corner_normal_jump_near_deg", "singular_corners")},
            "surface_to_mesh": s2m,
            "patches": fig["patches"],
            "seams": fig["seams"],
            "segmentation": _seg_summary(seg),
            "patch_count": _patch_count(seg, patches, segmentation),
            "split_reason": split_reason,
            "layout": {"interfaces": [dict(i) for i in lay.interfaces],
                       "free_sides": [[int(a), ["v0", "u1", "v1", "u0"][int(k)]] for a, k in lay.free_sides],
                       "m_conn": lay.m_conn.tolist(), "notes": list(lay.notes)},
            "step": step_info,
            "volume": volume_info,
            "repairs": dict(repairs or {}),
            "notes": notes,
            "seconds": time.perf_counter() - t_all,
            "seed": int(seed),
            "version": __version__,
            "stages": stages,
        }
        written.insert(1, write_json(out / "summary.json", summary))
        bar.update(1)
    return ClosedRun(surface=mp, summary=summary, written=written, notes=notes + list(lay.notes))


def _l_max(res) -> float:
    """L_max of the objectives (the diameter of all fit points, :func:`nurbsfit.fit.objectives.diameter`),
    computed once per run and kept in ``res.info["l_max"]`` (every refit of the run keeps the points and copies
    its info): the search, DOP-I and DOP-II share it (a convex hull of 31k points took 0.7-2 s each time)."""
    from ..fit.objectives import diameter

    if "l_max" not in res.info:
        res.info["l_max"] = float(diameter(np.concatenate([np.asarray(p.mesh.vertices, float) for p in res.params])))
    return res.info["l_max"]


def _dop_stage(res, sr, pts, uvs, *, lam, options):
    """DOP-I after the search: the knot values per class refined (:mod:`nurbsfit.fit.multipatch_refine`).

    Returns the refitted PatchesResult (the search's when nothing was gained) and the stage's figures.
    """
    from ..fit.multipatch_refine import refine_poly_knots

    t0 = time.perf_counter()
    opts = dict(options) if isinstance(options, dict) else {}
    opts.setdefault("time_limit", None)
    iks = sr.best.interior_knots()
    n_vars = sum(len(k) // 2 if c["symmetric"] else len(k) for k, c in zip(iks, sr.classes))
    n_pts = sum(len(p) for p in pts)
    opts.setdefault("max_evaluations", max(DOP_MAX_EVALUATIONS, min(DOP_EVALUATIONS_PER_KNOT * n_vars,
                                                                    int(DOP_WORK // max(n_pts, 1)))))
    before = (res.total_metrics["rms_distance_rel"], res.total_metrics["max_distance_rel"])
    rr = refine_poly_knots(pts, uvs, classes=sr.classes, interfaces=res.layout.interfaces,
                           degrees=list(sr.best.degrees), interior_knots=iks, continuity="C1",
                           weight=None, l_max=_l_max(res), **opts)
    if rr.f_tilde < rr.f_tilde_before:
        res = _refit(res, rr.degrees, rr.knots, smoothing=lam, rounds=0)
    stage = {"stage": "DOP-I (knot values per class of coupled directions)",
             "f_tilde_before": rr.f_tilde_before, "f_tilde": rr.f_tilde, "gain": rr.gain,
             "rms_distance_rel_before": before[0], "max_distance_rel_before": before[1],
             "rms_distance_rel": res.total_metrics["rms_distance_rel"],
             "max_distance_rel": res.total_metrics["max_distance_rel"],
             "interior_knots": [k.tolist() for k in rr.interior_knots], "evaluations": rr.evaluations,
             "sweeps": rr.sweeps, "stop_reason": rr.stop_reason, "seconds": time.perf_counter() - t0}
    return res, stage


def _dop2_stage(res, *, lam, options, n_work=None, seed=0):
    """DOP-II after the parameter correction: the weights of all patches (:mod:`nurbsfit.fit.multipatch_weights`)
    at the parameters of ``res`` (``info["uv"]``, the maps when there was no correction).

    Returns the refitted PatchesResult (rational patches; the input's when nothing was gained)
    and the stage's figures.
    """
    from ..fit.multipatch_weights import refine_poly_weights

    t0 = time.perf_counter()
    opts = dict(options) if isinstance(options, dict) else {}
    opts.setdefault("max_evaluations", DOP2_MAX_EVALUATIONS)
    opts.setdefault("weight_range", DOP2_WEIGHT_RANGE)
    guard = bool(opts.pop("keep_max", True))
    extra, extra_tol = _correction_plan(opts.pop("correction_rounds", DOP2_CORRECTION_ROUNDS), res)
    degs = [tuple(int(d) for d in x.degrees) for x in res.multipatch.patches]
    kn = [tuple(np.asarray(t) for t in x.knots) for x in res.multipatch.patches]
    before = (res.total_metrics["rms_distance_rel"], res.total_metrics["max_distance_rel"])
    pts = [np.asarray(p.mesh.vertices, float) for p in res.params]
    uvs = res.info.get("uv") or [np.clip(np.asarray(p.uv, float), 0.0, 1.0) for p in res.params]
    # a dense mesh: the weights optimised on a subsample at the corrected parameters (λ scaled with it: f̃ is
    # a mean), the refit and the guard on all points
    n_all = sum(len(p) for p in pts)
    pts_w, uvs_w, _ = work_subsample(pts, uvs, n_all if n_work is None else int(n_work), seed=seed)
    n_w = sum(len(p) for p in pts_w)
    rw = refine_poly_weights(pts_w, uvs_w, degrees=degs, knots=kn, interfaces=res.layout.interfaces,
                             continuity="C1", smoothing=float(lam) * n_w / n_all, l_max=_l_max(res), **opts)
    cand = _refit(res, degs, kn, smoothing=lam, rounds=extra, tol=extra_tol, weights=rw.weights, uv=uvs) \
        if rw.f_tilde < rw.f_tilde_before else res
    after = (cand.total_metrics["rms_distance_rel"], cand.total_metrics["max_distance_rel"])
    # f̃ is a least-squares measure: a lower f̃ may come with a larger largest distance (measured on the
    # tooth and the torus); the max is one of the aims, so such a result is not kept (keep_max=False keeps it)
    kept = rw.f_tilde < rw.f_tilde_before and (not guard or after[1] <= before[1])
    if kept:
        res = cand
    wall = np.concatenate([np.ravel(w) for w in rw.weights])
    stage = {"stage": "DOP-II (weights of all patches; the seam rows and the rows next to them kept at 1)",
             "f_tilde_before": rw.f_tilde_before, "f_tilde": rw.f_tilde, "gain": rw.gain,
             "rms_distance_rel_before": before[0], "max_distance_rel_before": before[1],
             "rms_distance_rel": res.total_metrics["rms_distance_rel"],
             "max_distance_rel": res.total_metrics["max_distance_rel"],
             "kept": bool(kept), "rms_distance_rel_weighted": after[0], "max_distance_rel_weighted": after[1],
             "decision": ("rational patches kept: lower f̃" + (" and no larger max distance" if guard else "")
                          if kept else "B-spline patches kept: " + (
                              "no lower f̃" if not rw.f_tilde < rw.f_tilde_before else
                              "the weights lower f̃ but raise the max distance")),
             "n_variables": rw.n_variables, "work_points": int(n_w),
             "weight_range": [float(v) for v in opts["weight_range"]],
             "weights_min": float(wall.min()), "weights_max": float(wall.max()),
             "evaluations": rw.evaluations, "iterations": rw.iterations, "message": rw.message,
             "seconds": time.perf_counter() - t0}
    return res, stage


_TWO_SIDED_OPTIONS = ("rounds", "samples", "weight", "growth", "max_weight", "support_factor", "support_points",
                      "floor", "stall", "rms_tol", "max_tol")


def _check_two_sided(two_sided) -> None:
    """Refuse a ``two_sided`` that is not None, a bool or a dict of :func:`two_sided_refit`'s options."""
    if two_sided is None or isinstance(two_sided, bool):
        return
    if not isinstance(two_sided, dict):
        raise InputError(f"two_sided must be None, True, False or a dict of options, got {two_sided!r}",
                         parameter="two_sided")
    bad = sorted(set(two_sided) - set(_TWO_SIDED_OPTIONS))
    if bad:
        raise InputError(f"two_sided: unknown option(s) {bad}; the options are {list(_TWO_SIDED_OPTIONS)}",
                         parameter="two_sided")


def _surface_to_mesh_figures(res, query, scale, *, distances=None) -> dict:
    """The other direction: ``TWO_SIDED_SAMPLES`` x ``TWO_SIDED_SAMPLES`` samples per patch to the mesh's triangles.

    Returns a dict for ``summary.json["surface_to_mesh"]``: ``max_distance_rel``, ``rms_distance_rel`` (of the
    samples, relative to the diagonal), ``max_distance`` (the mesh's units), ``samples_per_direction`` and
    ``patches`` (the same per patch).
    """
    from ..fit.multipatch_twosided import TWO_SIDED_SAMPLES, surface_to_mesh

    diag = res.total_metrics["bbox_diagonal"]
    # the two-sided stage's samples of the fit it returned (the same grid and surfaces) when it gives them
    d = distances if distances is not None else surface_to_mesh(res.multipatch, None, None,
                                                                samples=TWO_SIDED_SAMPLES, query=query)
    allc = np.concatenate(d)

    def figs(x):
        return {"max_distance_rel": float(x.max() / diag), "rms_distance_rel": float(np.sqrt(np.mean(x * x)) / diag),
                "max_distance": float(x.max() * scale)}

    return {**figs(allc), "samples_per_direction": int(TWO_SIDED_SAMPLES),
            "measure": "patch samples on a uniform grid of the square, each to its nearest point on the mesh's "
                       "triangles", "patches": [figs(x) for x in d]}


def _two_sided_stage(res, query, *, lam, options):
    """The two-sided fit after the correction (and DOP-II): :func:`nurbsfit.fit.multipatch_twosided.two_sided_refit`
    on the parameters of ``res`` (``info["uv"]``), the same degrees, knots and weights.

    Returns the refitted PatchesResult (``res`` when no round came nearer the mesh) and the stage's figures.
    """
    from ..fit.multipatch import PatchesResult, patch_metrics, seam_defects, union_distances
    from ..fit.multipatch_twosided import two_sided_refit

    t0 = time.perf_counter()
    opts = dict(options) if isinstance(options, dict) else {}
    pts = [np.asarray(p.mesh.vertices, float) for p in res.params]
    uvs = res.info.get("uv") or [np.clip(np.asarray(p.uv, float), 0.0, 1.0) for p in res.params]
    mp = res.multipatch
    fit, extra, hist = two_sided_refit(
        res.fit, pts, uvs, None, None, degrees=[tuple(int(d) for d in x.degrees) for x in mp.patches],
        knots=[tuple(np.asarray(t) for t in x.knots) for x in mp.patches], interfaces=res.layout.interfaces,
        continuity="C1", smoothing=lam, boundaries=res.layout.free_sides, weights=[x.weights for x in mp.patches],
        distances=res.distances, query=query,
        measure=lambda f: (res.distances if f is res.fit else
                           union_distances(f.multipatch, pts, uvs, interfaces=res.layout.interfaces)[0]), **opts)
    diag = res.total_metrics["bbox_diagonal"]
    before = (res.total_metrics["rms_distance_rel"], res.total_metrics["max_distance_rel"], hist[0]["max"] / diag)
    best = hist[-1]["best"]
    if best:
        pm, total, dists = patch_metrics(fit, pts, uvs, res.params, diag, interfaces=res.layout.interfaces,
                                         distances="union")
        info = dict(res.info)
        info["two_sided"] = {"added": [int(len(e["points"])) for e in extra]}
        res = PatchesResult(layout=res.layout, params=res.params, fit=fit, patch_metrics=pm, total_metrics=total,
                            seams=seam_defects(fit.multipatch, res.layout.interfaces), distances=dists, info=info)
    stage = {"stage": "two-sided fit (surface samples farther from the mesh than their data explain pulled to it)",
             "rounds": len(hist) - 2, "kept_round": int(best),
             "surface_to_mesh_max_rel_before": before[2], "surface_to_mesh_max_rel": hist[best]["max"] / diag,
             "rms_distance_rel_before": before[0], "max_distance_rel_before": before[1],
             "rms_distance_rel": res.total_metrics["rms_distance_rel"],
             "max_distance_rel": res.total_metrics["max_distance_rel"],
             "added_points": [int(len(e["points"])) for e in extra],
             "history": [{"surface_to_mesh_max_rel": h["max"] / diag, "marked": h["marked"], "added": h["added"]}
                         for h in hist[:-1]],
             "seconds": time.perf_counter() - t0}
    from ..fit.multipatch_twosided import TWO_SIDED_SAMPLES

    if hist[-1].get("samples") == TWO_SIDED_SAMPLES and hist[-1].get("sample_distances") is not None:
        stage["_sample_distances"] = hist[-1]["sample_distances"]     # taken off by the caller (not in the summary)
    return res, stage


def _correction_plan(correction_rounds, res):
    """(rounds, tol) of a parameter correction: an int gives that many rounds (tol None); None gives the
    one-patch hybrid fit's rule, rounds until one lowers the RMS residual by less than
    :data:`nurbsfit.fit.correction.CORRECTION_TOL` relative, at most
    :func:`nurbsfit.fit.hybrid.correction_rounds` of the points (``CORRECTION_MAX_ROUNDS``)."""
    if correction_rounds is not None:
        return int(correction_rounds), None
    from ..fit.correction import CORRECTION_TOL
    from ..fit.hybrid import correction_rounds as round_cap

    return round_cap(sum(len(p.mesh.vertices) for p in res.params)), float(CORRECTION_TOL)


def _refit(res, degrees, knots, *, smoothing, rounds: int = 0, weights=None, uv=None, tol=None):
    """A PatchesResult of the same layout and maps, fitted with per-patch degrees and knot vectors (and
    weights), at the maps' parameters (or ``uv``) after ``rounds`` of parameter correction
    (:func:`nurbsfit.fit.multipatch_correction.correct_multipatch`); ``info["uv"]``: the parameters used."""
    from ..fit.multipatch import PatchesResult, patch_metrics, seam_defects
    from ..fit.multipatch_correction import correct_multipatch

    pts = [np.asarray(p.mesh.vertices, float) for p in res.params]
    uv0 = uv if uv is not None else [np.clip(np.asarray(p.uv, float), 0.0, 1.0) for p in res.params]
    fit, uvs, hist = correct_multipatch(pts, uv0, [np.asarray(p.mesh.faces) for p in res.params],
                                        degrees=list(degrees), knots=list(knots), interfaces=res.layout.interfaces,
                                        continuity="C1", smoothing=smoothing, boundaries=res.layout.free_sides,
                                        rounds=rounds, weights=weights, tol=tol)
    diag = res.total_metrics["bbox_diagonal"]
    pm, total, dists = patch_metrics(fit, pts, uvs, res.params, diag, interfaces=res.layout.interfaces,
                                     distances="union")
    seams = seam_defects(fit.multipatch, res.layout.interfaces)
    info = dict(res.info)
    info["uv"] = uvs
    if rounds:
        info["correction"] = hist
    return PatchesResult(layout=res.layout, params=res.params, fit=fit, patch_metrics=pm, total_metrics=total,
                         seams=seams, distances=dists, info=info)


def _default_formats():
    from ..io.formats import FORMATS

    return list(FORMATS)
