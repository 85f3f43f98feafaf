"""Six compatible boundary faces of a solid from a closed triangulation (paper 2 §5, Eq. 17-18).

:func:`fit_box_faces` is paper 2's Figure 7 as one function:

1. **Partition** the closed genus-0 mesh into six areas with the topology of a cube's
   faces (:mod:`nurbsfit.solid._cube_layout`: two harmonic functions, no shape
   assumption), split it into six disk meshes (:func:`nurbsfit.fit.multipatch.split_by_labels`).
2. **Layout and maps**: :func:`nurbsfit.fit.find_layout` finds the eight corners and
   the twelve shared sides; :func:`nurbsfit.fit.multipatch.parametrize_patches` maps
   each area onto the unit square with the *same* chord-length parameters for the
   shared vertices on both sides of every edge (paper 1 §4 step 2b; the paper's
   harmonic parametrization, with shape-preserving weights).
3. **One constrained fit** of the six surfaces (Eq. 17: data term + thin-plate
   smoothing per face, the smoothing weight of paper 1 Eq. 30) with the same degree and
   knot vector on every edge, the edge control points shared (Eq. 18 as C0 by
   master-slave elimination, :func:`nurbsfit.fit.fit_multipatch`) -- the faces close
   exactly.
4. **Convex edges.**  On an edge of a tensor-product volume det J is
   ``det[T, a, s]``: the edge tangent and the two faces' cross-boundary derivatives,
   fixed by the faces alone.  Two faces fitted to a smooth part of the mesh meet at
   about 180°, on either side of it by the fitting noise, and where they meet at a
   reflex angle no interior control point can make det J positive.  The paper's answer
   (G1 constraints, Eq. 18, degenerate edges) leaves det J = 0 on the edges, and its
   simplified G1 conditions at the corners are a construction of their own.  Here the
   fit is done twice: the first fit gives, at every edge control point ``b``, the
   outward normal ``n`` (mean of the faces meeting there) and each face's first inner
   control point ``m``; the second fit adds the linear constraints
   ``n . (m - b) = -min(-n . (m - b)_1, tan(edge_angle) |(m - b)_1 tangential|)``:
   every face leaves every edge (and every corner) at least ``edge_angle`` below the
   tangent plane.  Then ``a`` and ``s`` point to opposite sides of the edge and both
   below the plane, so ``det[T, a, s]`` has the sign of a convex edge wherever the
   faces do not fold -- the edges become shallow ridges (dihedral about
   ``180° - 2 edge_angle`` on smooth parts, sharper where the mesh has a ridge), at a
   boundary deviation of order ``tan(edge_angle)`` times one control-point spacing.  At
   a corner the three edges all leave below the tangent plane: a flat pyramid apex,
   convex too.

5. **Several layouts.**  The layout is cheap and the fit a few seconds, and whether a
   layout admits convex edges depends on the shape (a face corner spanning nearly 180° of
   the tangent plane folds), so up to ``layouts`` layouts (three principal axes, the caps'
   corners turned by 2 x 30° or not, two phases of the side faces) are fitted in turn
   until one has no reflex sample and a small residual.  Layouts whose face corners are
   not the 8 three-face corners of a cube are skipped.  The layout of
   :func:`nurbsfit.segment` (a harmonic cylinder map, its own caps) is one more candidate,
   tried last (on the penguin, whose caps by the principal axis hold both feet and the
   head with the beak, it halves the deviation of the plain fit, 4.4 % -> 2.0 % RMS, but
   its side edges still fold).
6. **Small meshes are refined first.**  A mesh with fewer than ``min_vertices``
   vertices (the mushroom: 226) is split by midpoint subdivision (every triangle into
   four, the new vertices on the old edges: the surface is unchanged) until it has that
   many.  With ~40 vertices per face and 8 x 8 control points the fit is carried by the
   smoothing term alone between the data, and the faces fold over the edges (dihedral
   angles near 360°) whatever ``edge_angle`` says; the denser samples of the same
   piecewise-linear surface hold the faces to it.
7. **Knots per direction.**  The cube's three directions (four parallel edges each) get
   interior knot counts in proportion to their edge lengths (``knots`` for the median
   one), so a long bone gets more control points along its length (paper 2's femur net is
   30 x 14 x 10).  Degree 2 by default, as paper 2's duck and femur: the Jacobian then has
   degree 5 instead of 8 per direction and the validity stage has far fewer invalid
   elements to repair.
8. **Crushed protrusions (options, off by default).**  A convex-combination map of a
   face that holds a protrusion (the penguin's flippers, beak, feet, tail) gives its
   triangles ~0 parameter area (penguin, principal-axis layout: median map/mesh area
   ratio 0.09, 43 % of the triangles under 1/100 of their share), so no control points
   go there and the fit is ~4-7 % of the diagonal off.  ``reweight=n`` re-solves every
   face map ``n`` times with its weights divided by the local area stretch (boundary
   parameters fixed, so the shared edges keep theirs; the rows stay convex combinations,
   so the map stays one-to-one): 20 rounds give a median ratio 0.93, plain-fit RMS 1.1 %
   (knots 6) and, constrained, 0.50 % RMS / 2.5 % max (knots 12).  ``cap_fraction=
   "convex"`` ends each cap on the most convex band between 6 % and 30 % of the area
   (the 1/6 caps end at the penguin's neck and ankles, concave grooves where the faces
   meet at a reflex angle all along the edge), ``balance`` makes the four side faces of
   equal area and ``poles="ray"`` puts the caps' poles at the middle of either end
   instead of the tip of a protrusion.  None of them gives the penguin a layout without
   reflex samples yet: the side edges cross the flippers and the faces flip there
   (isolated samples at ~0° / ~360°), so they are not tried by default.

   **Why reweighting stays off by default** (``nurbsfit solid MESH --reweight N``,
   whole command with the fallback ladder, ``benchmarks/bench_solid_mesh.py --args
   "--reweight N"``; 2 loaded cores, two benches at once, so the seconds are inflated;
   RMS / max deviation in % of the diagonal, dihedral min..max in degrees, rung =
   knots/edge angle chosen by the ladder)::

       mesh        N   valid  RMS   max   dihedral      rung  s
       duck        0   yes    0.45  3.62   24.8..175.0  6/4   118
       duck        10  yes    1.23  5.32   45.6..176.1  4/8    87
       duck        20  yes    1.27  5.57   46.1..175.6  4/8   153
       femur_gfx   0   yes    0.96  4.11   26.7..176.9  6/4    43
       femur_gfx   10  NO     0.77  3.12   79.1..171.3  3/8    64
       femur_gfx   20  yes    0.68  3.13   60.9..175.3  4/8    81
       tooth       0   yes    0.40  2.54  131.7..176.7  6/4    12
       tooth       10  yes    0.31  1.54  121.8..178.4  6/4     6
       tooth       20  yes    0.30  1.46  109.0..178.9  6/4     8
       mushroom    0   yes    1.48  5.06  134.6..175.6  6/4    37
       mushroom    10  yes    1.44  5.29   25.8..177.3  6/4    18
       mushroom    20  NO     0.98  3.49   23.7..176.7  6/4    36
       penguin     20  NO     0.94  4.91    3.5..359.8  6/4    83   (no rung convex)

   Reweighting lowers the deviation where the fit keeps its knots (tooth; mushroom at
   N = 20), and the femur gains even at 4 knots, but on the duck and the femur the first
   rung (6 knots, 4°) gets a reflex edge, so the ladder falls to 4 or 3 knots (duck: RMS
   0.45 -> 1.2 %), and femur (N = 10) and mushroom (N = 20) end with interior Bezier
   coefficients the validity stage cannot raise (exit 3).  No N keeps all four valid,
   hence opt-in.  ``reweight_crushed=share`` reweights only the faces whose map leaves more
   than ``share`` of their area under 1/10 of its fair parameter area, keeping the best
   round: the accuracy ladder of :mod:`nurbsfit.pipeline.solid` does so on its refits (the
   femur's head cap: 0.54 % -> 0.20 % RMS at 11 knots, edges as before).

9. **Layouts by predicted dihedral, for shapes with protrusions (automatic).**  When every
   layout above leaves a reflex edge (the penguin: feet, flippers, beak), up to
   ``dihedral_layouts`` more are made and fitted: per principal axis and cap-corner turn,
   the caps end on the level line of ``f`` and the four vertical edges run along the level
   lines of the angular coordinate whose smallest *predicted bend* is largest
   (``cap_fraction="dihedral"``, ``cuts="dihedral"`` of
   :func:`nurbsfit.solid._cube_layout.cube_labels`; the bend across a curve is the angle
   between the two sides' mean normals within ~3 % of the diagonal, no fit needed, so the
   choice is cheap), poles at the middle of either end (``poles="ray"``); they are fitted
   in the order of that prediction.  Their face maps are stretch-reweighted (20 rounds)
   when a face map crushes a protrusion (over 5 % of a face's triangles under 1/100 of
   their fair parameter area: measured, penguin 47 %), and a face that folds over itself
   (:func:`face_folds`: on a thin protrusion -- the flippers -- a few control points fold
   the surface into a fin, and det J then changes sign on the face whatever the interior)
   is refitted with the mesh data within 8 % of the diagonal of the fold left to the
   smoothing term, up to 8 times: the face bridges the protrusion.  The deviation is
   still measured on all mesh points.  Penguin (knots 6, 4°): the first such layout
   (longest axis, caps 24 % / 8 %, cap corners turned) has no reflex edge (dihedral
   55..178.5°) and, after 8 rounds (1131 of 3362 points left out: both flippers), no fold,
   where every principal-axis layout and ``nurbsfit.segment``'s fold at ~359°; the price
   is the deviation at the bridged flippers (RMS 1.98 %, max 6.4 % of the diagonal).  The
   accuracy ladder's refit of such a layout (``unfold_radius=_UNFOLD_RADII_REFIT``) starts
   its bridges at 6 % and widens them to 7 % and 8 % only while a fold stays, and holds the
   belt's long direction class at twice the median's knots (``max_anisotropy``).  Its
   solid is valid from the Laplace initialisation (``nurbsfit.pipeline.solid`` tries the
   other initialisations when the faces admit a valid volume; elasticity stalls at a
   min coefficient of -0.03).  Meshes whose first layouts are convex never get here.

   **Soft bridges** (``unfold_soft=a``, the refit's default through
   ``nurbsfit.pipeline.solid.DIHEDRAL_BRIDGE_SOFT`` = 0.6): instead of leaving the points
   within the bridge radius out, each point gets the data weight :func:`_bridge_weights` of
   its distance to the nearest fold core (over the rounds, in units of that round's radius):
   0 within ``a`` of the radius, a smoothstep up to 1 at the radius
   (:func:`nurbsfit.fit.fit_multipatch` ``point_weights``).  The face then follows the flipper's
   base part of the way.  Penguin refit (12/12/24 knots, thin-plate 0.001, the same radii;
   RMS / max % of the diagonal, smallest dihedral, points of weight 0)::

       bridges         RMS   max   dihedral  weight 0  faces 3 / 5 (the flippers')
       hard cut        0.87  4.39  42.9      674       1.03 / 3.9   1.17 / 4.4
       soft a = 0.8    0.89  4.71  45.8      514
       soft a = 0.7    0.85  4.34  35.8      401
       soft a = 0.6    0.83  4.01  57.3      366       0.87 / 3.3   1.16 / 4.0   (solid valid)
       soft a = 0.55   0.83  4.02  44.6      319       (faces 0 / 4 worse: 0.96 / 4.0, 0.59 / 3.8)
       soft a = 0.5    0.78  3.67  54.0      269       4 folded samples left after 10 rounds
       (radii to 10 %: an edge folds, 293°)
       soft a = 0      0.72  2.98  16.4      0         69 folded samples (solid: min coefficient -6.3)

   The fold is what limits the weights near the flippers: rounds that raise them while no
   fold appears (``unfold_raise``: the radii narrowed by 10 % or 25 %, or every weight raised
   to a floor of 5 %) fold a face at the first step, and a finer thin-plate weight (0.0008)
   or a stiffer one (0.0015) fits worse (0.90 / 4.62, 0.88 / 3.77).  Lower smoothing on the
   bottom cap alone (the feet; data weights x 3 or x 10 on face 0) folds it and bridges 470
   more points (1.46 % RMS); a parameter correction (closest-point parameters of the points
   away from the bridges, twice) folds the bottom cap too, and bridged again it is 0.99 / 5.05.
   Of the squared deviation at the soft refit about a third is the bottom cap's (feet, 0.91 %
   RMS, not bridged) and half the two flipper faces'.

10. **Knots where the deviation is (opt-in).**  ``class_knots`` gives every direction class its
   own interior knots (one vector per class: the faces still share them along every edge, as
   the volume's tensor product needs); :func:`adapted_class_knots` makes them from an earlier
   fit: the class's spans holding the most squared deviation split at their midpoints, the
   pairs holding the least merged.  Penguin, on the soft-bridged refit (12/12/24 knots,
   thin-plate 0.001; 0.83 % / 4.01 %; the bottom cap, face 0, holds 38 % of the squared
   deviation spread over its middle nine spans in both directions, the flipper faces 3 / 5
   23 % / 35 %, the worst points on the bridges)::

       knots (classes 0 / 1 / 2)                    RMS   max   dihedral  faces 0 / 3 / 5 RMS
       uniform 12 / 12 / 24                         0.83  4.01  57.3      0.91 0.87 1.16
       split 3 / 3 / 0          (15 / 15 / 24)      0.80  3.90  57.4      0.86 0.87 1.11
       split 2 / 2 / 2          (14 / 14 / 26)      0.80  3.91  57.3      0.87 0.90 1.10
       split 3 / 3 / 0, merge 0 / 0 / 4 (15/15/20)  0.79  3.85  37.9      0.87 0.87 1.08
       split 4 / 4 / 2, merge 2 / 2 / 6 (14/14/20)  1.18  7.76  65.9      1.65 0.87 1.33
       equidistributed deviation, same counts       1.03  6.92  47.1      1.49 0.82 1.09
         (half uniform; 0.3 uniform: 1.24 / 7.06)

   Local splits gain a little (uniform 15 / 15 / 24 measured 0.86 / 4.13), but every knot taken
   from the caps' end spans costs the bottom cap more than the middle gains (the convex-edge
   constraints sit there), and the bridged flippers hold the maximum whatever the knots: the
   aims (0.5 % / 3 %) stay out of reach this way.  And the solid pays four times over: the
   0.79 / 3.85 faces (net 19 x 24 x 19 after certification, 8664 control points instead of
   6075) take 104.6 CPU s for validity and improvement against 26.3 s for the uniform 12 / 12 /
   24 faces (both valid, min coefficient 0.0115 / 0.0114; 2 cores at load ~6, 2026-12-18), so
   the command would miss its 60 s.  The ladder does not use it.

11. **Cube edges on the shape's convex ridges (measured, not used).**  A sharp convex crease is
   where a cube edge may go (its dihedral < 180°), and inside a face it needs many knots and
   folds; so the penguin's cube edges were to follow its ridges.  Where its deviation is
   (``benchmarks/bench_solid_mesh.py --per-face``, the soft-bridged refit, 0.83 % / 4.01 %): the
   bottom cap (both feet and the tail) 37.7 % of the squared deviation (0.91 % RMS, max 2.74 %),
   the flipper faces 3 / 5 23.0 % / 35.4 % (0.87 / 1.16 % RMS, max 3.31 / 4.01 %, on the bridged
   flippers), the other three 3.8 % together.  Where its ridges are (smoothed bend density: the
   length-weighted dihedral bend of the mesh edges within 3 % of the axis extent over the disk's
   area; one mesh edge's own bend is faceting noise here, 5 % of the edges bend by over 25°):
   the flippers' rims (density ~1100-1300 °/unit² against ~150-250 on the body), the soles'
   rims, the beak.  Horizontal cross-sections show why no *vertical* cube edge can use the
   flipper rims: between 30 % and 65 % of the height each flipper is a separate island beside the
   body (a finger hanging from the shoulder; its outer side and the body wall behind it are
   0.23-0.27 apart along the cross-section, 6-7 % of the diagonal, the gap 0.05-0.08), so a path
   along its rim from the bottom loop to the top loop would have to climb back up the finger.
   The one placement of edges on the rims is the rim itself as a cap's boundary: the top cap
   = head, shoulders and both flippers' outer sides (a "poncho"), the belt faces = the body wall,
   the armpit (a 180° concave hairpin inside the face) and the flippers' inner sides.  Built
   as a minimum cut (:func:`scipy.sparse.csgraph.maximum_flow` on the dual graph, each mesh edge
   costing its length x ``exp(-density / 250)``, grooves x ``(1 + |density| / 250)``) between the
   cap and the far half, it stays at the neck (the dihedral cap's rim is already convex there,
   density ~490); seeded with the flippers' outer sides (triangles whose segment to the axis
   crosses the surface twice; their inner sides cross it once) and joined to the head by
   corridors, it gives a cube layout, but its rim runs over the flipper's curved sides rather than
   on the crease (the coarse rim, one or two mesh edges wide, hardly stands out from the
   flipper's own curvature), and fitted (6 knots, the dihedral family's reweighting and unfold
   rounds) it folds five of the twelve edges (352-360°) and 32 samples at 3.26 % / 8.10 % (the
   poncho cap alone 3.7 % RMS).  Moving the bottom cap's rim onto the cheapest loop between the
   4 % and 30 % levels puts it at the ankles' grooves (predicted bend -116°).  Soft bridges at
   a = 0.5 (0.78 / 3.67 %) keep 4 folded samples and a reflex edge (313°) with 14 unfold rounds
   as with 10.  So the penguin's aims stay out of reach with six faces: a face that does not
   fold around a flipper misses either its outer side or the body wall behind it by about half
   their separation (3-3.5 % of the diagonal at mid-height), above the 3 % max aim, and at
   the soft-bridged refit the flipper faces alone hold 1.6 times the squared deviation that the
   0.5 % RMS aim allows all six (the experiments' code: not kept, no option uses it).

12. **Footprints of a folded face's overhang** (``footprint``, the accuracy ladder's "dihedral" refit
   by default).  The soft bridge lets the face pass over a flipper somewhere between its outer side
   and the body wall behind it, wherever the smoothing puts it (the right flipper's face: max 4.01 %).
   Instead, the points of a folded face whose segment to the axis crosses the face again (an
   overhang's outer and inner sides) get the face map's parameters at the last crossing, the body
   wall behind them (:func:`_footprint_uvs`); the face map no longer gives the flipper a region
   of its own, so the face cannot fold around it and fits the mean of the layers there, and the
   few folds left are bridged as before (12 to 27 points at weight 0 instead of 366).  Penguin
   (12/12/24 knots, thin-plate 0.001, soft bridges 0.6; RMS / max % of the diagonal)::

       variant                                  total RMS / max   faces 3 / 5 (RMS / max)
       soft bridges only (before)               0.83  4.01        0.87 / 3.31   1.16 / 4.01
       both flipper faces footprinted           0.90  3.32        1.14 / 3.32   1.18 / 3.19
       outer layer (2 crossings) weight 2 / 3         3.86 / 4.23 1.13 / 3.86   1.19 / 3.78 (w 2)
       outer layer weight 0.5                         3.85        1.16 / 3.75   1.22 / 3.85
       inner layer (1 crossing) left out              4.02        1.14 / 3.97   1.15 / 4.02
       parameters moved 70 % / 85 % of the way        3.82 / 3.53 1.11 / 3.53   1.17 / 3.30 (85 %)
       thin-plate 0.0005                        folds (17 samples: 1.85 / 8.72), hard cuts 3.08 / 12.6
       face 5 only (the rule below)             0.83  3.31        0.87 / 3.31   1.18 / 3.19

   The footprint lowers the right flipper face's max by a fifth at the same RMS, and on the left
   one only costs RMS, so it is kept per face where it lowers the face's max deviation by more,
   relative, than it raises its RMS (:func:`_footprint_choice`; the total RMS is a mean over the
   faces, the total max the largest face's): 0.83 % / 4.01 % -> 0.83 % / 3.31 %, smallest
   dihedral 57.3°, the solid valid (min coefficient 1.7e-3, was 1.1e-2).  It is decided on one
   plain fit of every folded face footprinted (no bridges), then the chosen faces' footprints are
   fitted with the other faces' bridges (~3 CPU s more for the penguin's refit).  Meshes whose first layouts are convex
   never reach it.

13. **Dense meshes** (issue 13's robustness sweep: the G+Smo duck subdivided once, 36506 vertices,
   took 147 s against 20 s and came out 0.41 % / 3.76 % instead of 0.29 % / 2.66 %).  Where the
   time and the accuracy went, profiled: (a) every candidate layout was made before the first was
   fitted (13 harmonic layouts and ``nurbsfit.segment``'s: 45 of the dense duck's 56 s of layout
   search; 6 s of the original duck's 8), (b) on the dense mesh every principal layout's Eq.-30
   faces fold at the duck's crowded corner (faces 0, 2, 5; 302-357°) -- the same corner that folds
   every refined rung of the original (module ``nurbsfit.pipeline.solid``) -- so the search fell
   through to the "dihedral" layouts of step 9, whose footprint search (step 12: every point
   against every triangle of its face) cost 156 s; (c) ``nurbsfit.segment``'s harmonic cylinder map
   costs a sparse LU that grows faster than the mesh (dense femur, 40618 vertices: ~40 CPU s).  The
   fit itself is linear in the points (the dense duck's fits 1-3 s) and Eq. 30's weight scales
   with the data term, so a plain fit of the same layout on the subdivided mesh is the original's
   (0.44 % / 3.67 %, 176.5°, with the original's labels carried over to the four children of every
   triangle; the cube layouts differ by 0.9 % of the area, the labels' staircase along the
   edges).  Now:

   * each layout is made only when it is fitted (same order, same choice), and the last few are
     kept (:func:`_make_layout`; the accuracy ladder's refits make the first rung's layout again),
     as are the caps and belt per axis of :func:`nurbsfit.solid._cube_layout.cube_labels` (the
     four layouts of an axis differ only in the corner turn and the phase); the labels are the
     same bit for bit (27 layouts of the duck, femur and penguin compared with the main branch);
   * a layout that fits within ``good_rms`` but whose Eq.-30 faces fold over an edge is fitted
     again with ``refold_smoothing`` (the accuracy ladder's thin-plate 0.003) before the next
     layout; on the dense duck the first layouts stay folded (327°) and the segment layout
     unfolds (178.7°, 0.36 % / 3.80 % at 6 knots), and its refits climb from that weight to 10
     knots: 0.24 % / 2.58 %, valid;
   * a numeric thin-plate weight means the same at any density: the data term of a mesh with
     more than :data:`MAX_DATA_POINTS` vertices weighs as that of so many points
     (:func:`_data_scale`, uniform data weights below 1; Eq. 30's fits are unchanged by it, and
     every mesh point is still measured).  Without it the 0.003 of the ladder would smooth the
     subdivided duck four times less than the duck (``tests/test_solid_dense.py``: a subdivided
     bumpy ellipsoid at thin-plate 0.01 deviates half as much uncapped, as much capped);
   * ``nurbsfit.segment``'s layout is fitted only where no principal layout is convex (none of the
     five shared meshes chooses it over a convex one).

   ``benchmarks/bench_solid_mesh.py --subdivide dense`` has the figures: the five shared meshes
   keep theirs; the dense duck 0.24 % / 2.58 % (was 0.41 / 3.76), femur 0.34 % / 1.50 % and the
   tooth subdivided twice 0.36 % / 2.28 %, all valid, in well under 60 CPU s.

:func:`edge_dihedrals` reports the interior dihedral angle per cube edge (sampled;
smallest over the edge's interior, largest over all samples).  The deviation from the
mesh is measured from every mesh vertex to the union of the six faces (the solid's
boundary), relative to the bounding-box diagonal.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..mesh.facets import triangle_areas
from ..errors import InputError, MeshTopologyError, RankDeficientFitError

__all__ = ["BoxFacesFit", "fit_box_faces", "edge_dihedrals", "face_folds", "face_orientation", "midpoint_subdivide",
           "adapted_class_knots"]

_ALONG = (0, 1, 0, 1)
_HIGH = (False, True, True, False)


@dataclass(frozen=True, eq=False)
class BoxFacesFit:
    """Result of :func:`fit_box_faces`.

    Attributes
    ----------
    multipatch : MultiPatch of six Surfaces (the faces; C0 interfaces)
    labels : (m,) int64, face label 0..5 of every triangle of the (oriented) mesh
    mesh : TriMesh, the input oriented outward
    layout : PatchLayout;  params : list of Parametrization (per face)
    face_metrics : list of dict per face (``rms_distance_rel``, ``max_distance_rel``, ...)
    total_metrics : dict (all faces together)
    edges : list of dict per cube edge (:func:`edge_dihedrals`)
    info : dict (seconds, settings, layout info, largest gap on the edges)
    """

    multipatch: object
    labels: np.ndarray
    mesh: object
    layout: object
    params: list
    face_metrics: list
    total_metrics: dict
    edges: list
    info: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready summary: settings, per-face and total deviation, per-edge dihedral angles."""
        return {"faces": self.face_metrics, "total": self.total_metrics, "edges": self.edges,
                "min_edge_dihedral_deg": min(e["min_dihedral_deg"] for e in self.edges),
                "max_edge_dihedral_deg": max(e["max_dihedral_deg"] for e in self.edges),
                **{k: v for k, v in self.info.items()}}


def _as_pair(value, name):
    if isinstance(value, (int, np.integer)):
        return int(value), int(value)
    try:
        a, b = (int(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be an integer or a pair of equal integers, got {value!r}",
                         parameter=name) from None
    if a != b:
        raise InputError(f"{name} must be equal in u and v ({a} != {b}): the cube layout couples the u direction "
                         f"of some faces with the v direction of others; give one value like {name}={a}",
                         parameter=name)
    return a, b


def face_orientation(multipatch, n: int = 24) -> float:
    """+1 when ``S_u x S_v`` points out of the closed surface the faces bound, else -1.

    Sign of the flux ``Σ_faces ∫ S . (S_u x S_v) du dv`` (three times the enclosed volume
    for outward normals; divergence theorem).
    """
    return _orientation(multipatch, n)


def _orientation(multipatch, n=24):
    t = (np.arange(n) + 0.5) / n
    U, V = np.meshgrid(t, t, indexing="ij")
    uv = np.column_stack([U.ravel(), V.ravel()])
    flux = 0.0
    for s in multipatch.patches:
        d = s.derivatives(uv, order=1)
        flux += float(np.einsum("ij,ij->", d[:, 0, 0], np.cross(d[:, 1, 0], d[:, 0, 1])))
    return 1.0 if flux >= 0 else -1.0


def _side_uv(k, t):
    t = np.asarray(t, float)
    z, o = np.zeros_like(t), np.ones_like(t)
    return np.column_stack([(t, z), (o, t), (t, o), (z, t)][k])


def _edge_frames(surface, k, t, sign):
    """Point, along-edge tangent, inward cross derivative and unit outward normal on side k at t."""
    d = surface.derivatives(_side_uv(k, t), order=1)
    su, sv = d[:, 1, 0], d[:, 0, 1]
    along = su if _ALONG[k] == 0 else sv
    cross = sv if _ALONG[k] == 0 else su
    inward = -cross if _HIGH[k] else cross
    nrm = sign * np.cross(su, sv)
    ln = np.linalg.norm(nrm, axis=1, keepdims=True)
    return d[:, 0, 0], along, inward, nrm / np.where(ln > 0, ln, 1.0)


def edge_dihedrals(multipatch, interfaces, *, samples: int = 101, orientation: float | None = None,
                   _t=None) -> list:
    """Interior dihedral angle between the two faces along every shared edge, sampled.

    At each sample the two faces' inward cross-boundary derivatives (pointing from the
    edge into each face) are projected onto the plane normal to the edge tangent; the
    angle between them is the interior angle when the second face lies on the inner
    side of the first face's tangent plane (convex, < 180°), else 360° minus it (reflex).

    Parameters
    ----------
    multipatch : MultiPatch of the faces of a closed surface
    interfaces : shared sides (``patches``, ``edges``, ``flip``), e.g. ``PatchLayout.interfaces``
    samples : points per edge, corners included
    orientation : +1/-1, sign that makes ``S_u x S_v`` outward (default: :func:`face_orientation`)

    Returns
    -------
    list of dict per edge: ``patches``, ``sides``, ``min_dihedral_deg`` and ``mean_dihedral_deg``
    (over the samples between the two corners: at a corner the angle between two faces is
    ill-defined where a face's corner is flat), ``dihedral_at_corners_deg``,
    ``max_dihedral_deg`` (all samples, corners included), ``at_min`` (along-edge parameter on
    the first patch), ``n_reflex`` (samples over 180° + 1e-6°)
    """
    sign = _orientation(multipatch) if orientation is None else float(orientation)
    t = np.linspace(0.0, 1.0, int(samples)) if _t is None else np.asarray(_t, float)
    out = []
    for itf in interfaces:
        i, j = (int(v) for v in itf["patches"])
        ki, kj = (int(v) for v in itf["edges"])
        flip = bool(itf["flip"]) if not isinstance(itf["flip"], (list, tuple)) else bool(itf["flip"][_ALONG[ki]])
        pi, Ti, ai, ni = _edge_frames(multipatch.patches[i], ki, t, sign)
        pj, Tj, aj, nj = _edge_frames(multipatch.patches[j], kj, 1.0 - t if flip else t, sign)
        T = Ti / np.maximum(np.linalg.norm(Ti, axis=1, keepdims=True), 1e-300)
        ap = ai - np.einsum("ij,ij->i", ai, T)[:, None] * T
        sp_ = aj - np.einsum("ij,ij->i", aj, T)[:, None] * T
        phi = np.degrees(np.arctan2(np.linalg.norm(np.cross(ap, sp_), axis=1), np.einsum("ij,ij->i", ap, sp_)))
        reflex = np.einsum("ij,ij->i", ni, sp_) > 0
        ang = np.where(reflex, 360.0 - phi, phi)
        inner = ang[1:-1] if len(ang) > 2 else ang
        sides = itf.get("sides", ["?", "?"])
        out.append({"patches": [i, j], "sides": [str(sides[0]), str(sides[1])],
                    "min_dihedral_deg": float(inner.min()), "max_dihedral_deg": float(ang.max()),
                    "mean_dihedral_deg": float(inner.mean()), "at_min": float(t[1 + np.argmin(inner)] if len(ang) > 2 else t[np.argmin(ang)]),
                    "dihedral_at_corners_deg": [float(ang[0]), float(ang[-1])],
                    "n_reflex": int(np.count_nonzero(ang > 180.0 + 1e-6))})
        if _t is not None:
            out[-1]["_angles"] = ang
    return out


def _fold_points(multipatch, sign, n):
    """Per face the (k, 3) sample points next to a fold (see :func:`face_folds`)."""
    t = np.linspace(0.0, 1.0, int(n))
    U, V = np.meshgrid(t, t, indexing="ij")
    uv = np.column_stack([U.ravel(), V.ravel()])
    out = []
    for s in multipatch.patches:
        d = s.derivatives(uv, order=1)
        nrm = sign * np.cross(d[:, 1, 0], d[:, 0, 1])
        ln = np.linalg.norm(nrm, axis=1)
        bad = (ln <= 1e-12 * max(float(np.median(ln)), 1e-300)).reshape(n, n)   # a sample on the fold itself
        nrm = (nrm / np.maximum(ln, 1e-300)[:, None]).reshape(n, n, 3)
        fu = np.einsum("ijk,ijk->ij", nrm[1:], nrm[:-1]) < 0
        fv = np.einsum("ijk,ijk->ij", nrm[:, 1:], nrm[:, :-1]) < 0
        # at a face's corner S_u x S_v is the cross product of the two edge tangents, ill-defined
        # where the corner spans nearly 180° (as in edge_dihedrals): the corner samples decide nothing
        bad[[0, 0, -1, -1], [0, -1, 0, -1]] = False
        fu[[0, 0, -1, -1], [0, -1, 0, -1]] = False
        fv[[0, -1, 0, -1], [0, 0, -1, -1]] = False
        bad[1:] |= fu
        bad[:-1] |= fu
        bad[:, 1:] |= fv
        bad[:, :-1] |= fv
        out.append(d[:, 0, 0].reshape(n, n, 3)[bad])
    return out


def face_folds(multipatch, *, n: int = 61, orientation: float | None = None) -> list:
    """Samples of every face next to a fold: the unit normals of two neighbouring samples > 90° apart.

    On an ``n x n`` grid per face the normals ``S_u x S_v`` of neighbouring samples (1 / (n - 1)
    apart) turn by more than 90° (or a sample's normal is zero) only where the face folds over
    itself (a cusp: ``S_u x S_v`` passes through zero) -- on a thin protrusion (a penguin's flipper) that the face's few
    control points cannot wrap, they fold it into a fin.  On a folded face ``det J`` is <= 0
    somewhere on the face whatever the interior control points: no valid volume.

    Returns
    -------
    list of dict per face: ``n_folded_samples`` and ``at`` (the 3-D mean of those samples, or None)
    """
    sign = _orientation(multipatch) if orientation is None else float(orientation)
    out = []
    for P in _fold_points(multipatch, sign, n):
        out.append({"n_folded_samples": int(len(P)), "at": P.mean(axis=0).tolist() if len(P) else None})
    return out


def _greville(knots, degree):
    t = np.asarray(knots, float)
    p = int(degree)
    n = len(t) - p - 1
    return np.array([t[k + 1:k + p + 1].mean() for k in range(n)])


def _convex_edge_constraints(fit, interfaces, edge_angle, sign, boost=None, ref=None):
    """The linear constraints ``n . (m - b) = value`` of step 4 (module docstring), as ``(C, d)``.

    ``boost`` (n_free,) multiplies ``tan(edge_angle)`` at each independent edge control point
    (raised where a previous round left a reflex sample).  The normals come from ``fit``,
    the cross vectors ``m - b`` from ``ref`` (the unconstrained fit; default ``fit``), so the
    targets do not feed back on themselves."""
    import scipy.sparse as sp

    from ..fit.multipatch import side_indices

    cmap = fit.cmap
    T = cmap.T.tocsr()
    nnz = np.diff(T.indptr)
    if np.any(nnz != 1):
        raise InputError("convex-edge constraints need a C0 layout (each control point equal to one independent "
                         "point)", parameter="continuity")
    col = T.indices[T.indptr[:-1]]
    mp = fit.multipatch
    xall = np.concatenate([c.reshape(-1, 3) for c in (ref or fit).control_points])
    nsum = np.zeros((cmap.n_free, 3))
    pairs = []
    for itf in interfaces:
        for (p, k) in ((int(itf["patches"][0]), int(itf["edges"][0])), (int(itf["patches"][1]), int(itf["edges"][1]))):
            s = mp.patches[p]
            shape = s.control_points.shape[:2]
            b, m = side_indices(shape, k)
            a = _ALONG[k]
            g = _greville(s.knots[a], s.degrees[a])
            _, _, _, nrm = _edge_frames(s, k, g, sign)
            bg = b + cmap.offsets[p]
            np.add.at(nsum, col[bg], nrm)
            pairs += list(zip((m + cmap.offsets[p]).tolist(), bg.tolist()))
    ln = np.linalg.norm(nsum, axis=1, keepdims=True)
    nfree = nsum / np.where(ln > 0, ln, 1.0)
    tan = np.tan(np.radians(edge_angle))
    seen = set()
    rows, cols, vals, d = [], [], [], []
    for (mi, bi) in pairs:
        key = (int(col[mi]), int(col[bi]))
        if key in seen or key[0] == key[1]:
            continue
        seen.add(key)
        n = nfree[col[bi]]
        a = xall[mi] - xall[bi]
        an = float(n @ a)
        at = float(np.linalg.norm(a - an * n))
        r = len(d)
        for c in range(3):
            rows += [r, r]
            cols += [3 * mi + c, 3 * bi + c]
            vals += [n[c], -n[c]]
        f = 1.0 if boost is None else float(boost[col[bi]])
        d.append(min(an, -tan * f * at))
    C = sp.csr_array((np.asarray(vals), (np.asarray(rows), np.asarray(cols))), shape=(len(d), 3 * T.shape[0]))
    return C, np.asarray(d)


def _reflex_boost(fit, interfaces, sign, boost, *, limit=179.0, per_span=8):
    """Double ``boost`` at the edge control points whose basis functions carry a sample over ``limit``.

    Returns the number of such samples (0: nothing to do)."""
    from ..fit.multipatch import side_indices
    from ..spline import basis_functions  # noqa: F401

    cmap = fit.cmap
    T = cmap.T.tocsr()
    col = T.indices[T.indptr[:-1]]
    mp = fit.multipatch
    n_bad = 0
    for itf in interfaces:
        i, ki = int(itf["patches"][0]), int(itf["edges"][0])
        s = mp.patches[i]
        a = _ALONG[ki]
        tk = np.asarray(s.knots[a], float)
        p = int(s.degrees[a])
        br = np.unique(tk)
        t = np.unique(np.concatenate([np.linspace(x, y, per_span + 1) for x, y in zip(br[:-1], br[1:])]))
        e = edge_dihedrals(mp, [itf], samples=2, orientation=sign, _t=t)[0]
        bad_t = t[e["_angles"] > limit]
        if bad_t.size == 0:
            continue
        n_bad += int(bad_t.size)
        b, _ = side_indices(s.control_points.shape[:2], ki)
        nb = len(b)
        for tt in bad_t:
            span = min(max(int(np.searchsorted(tk, tt, side="right")) - 1, p), nb - 1)
            ks = np.arange(span - p, span + 1)
            ks = ks[(ks >= 0) & (ks < nb)]
            c = col[b[ks] + cmap.offsets[i]]
            boost[c] = np.minimum(2.0 * boost[c], 16.0)
    return n_bad


def _union_distances(multipatch, pts, uvs, *, n: int = 48):
    """Distance of every face's mesh points to the union of the six faces (the solid's boundary).

    Per point the smaller of: the closest point on its own face (Newton from its mapped
    parameters) and the closest point on the face holding the nearest of ``n x n`` dense
    samples per face (Newton from that sample).  The own face alone over-reports near the
    edges, where the fitted edge curve may pass a seam vertex at another parameter or on
    the neighbouring face's side.
    """
    from scipy.spatial import cKDTree

    from ..fit.distance import closest_points

    t = np.linspace(0.0, 1.0, n)
    U, V = np.meshgrid(t, t, indexing="ij")
    grid = np.column_stack([U.ravel(), V.ravel()])
    samples = np.concatenate([s.evaluate(grid) for s in multipatch.patches])
    owner = np.repeat(np.arange(len(multipatch.patches)), len(grid))
    tree = cKDTree(samples)
    out = []
    for i, (P, uv) in enumerate(zip(pts, uvs)):
        d_own, _ = closest_points(multipatch.patches[i], P, uv)
        dn, k = tree.query(P)
        best = np.minimum(d_own, dn)
        face = owner[k]
        for j in np.unique(face):
            sel = np.flatnonzero(face == j)
            dj, _ = closest_points(multipatch.patches[j], P[sel], grid[k[sel] - j * len(grid)])
            best[sel] = np.minimum(best[sel], dj)
        out.append(best)
    return out


def _class_knots(layout, params, p, r, anisotropic, end_knots=0, max_anisotropy=None, class_interior=None):
    """Per-face degrees and knot vectors: ``r`` uniform interior knots for the median direction class.

    The cube's three direction classes (four parallel edges each, :func:`direction_classes`)
    get interior knot counts in proportion to their mean edge length when ``anisotropic``
    (``(r + p + 1) L_c / L_median - p - 1``, at least 1 and at most ``3 r + 2``, or
    ``max_anisotropy r`` where that is smaller), so a long shape (a femur) gets more control
    points along its length.  ``class_interior`` (one increasing array in (0, 1) per class, e.g.
    :func:`adapted_class_knots`) gives the interior knots instead.
    """
    from ..fit.multipatch import _side_positions, direction_classes, expand_class_genes

    classes = direction_classes(layout)
    if class_interior is not None:
        if len(class_interior) != len(classes):
            raise InputError(f"class_knots: give one interior knot array per direction class ({len(classes)}), "
                             f"got {len(class_interior)}", parameter="class_knots")
        interior = [np.sort(np.asarray(u, float).ravel()) for u in class_interior]
        degs, kns = expand_class_genes(classes, layout.n_patches, [p] * len(classes), interior)
        return list(degs), list(kns), [len(u) for u in interior]
    n_p = layout.n_patches
    lengths = []
    for cls in classes:
        ls = []
        for (i, d, _) in cls["members"]:
            X = np.asarray(params[i].mesh.vertices)
            for k in ((0, 2) if d == 0 else (1, 3)):
                pos = _side_positions(layout, layout.boundaries[i], i, k)
                P = X[layout.boundaries[i][pos]]
                ls.append(float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum()))
        lengths.append(float(np.mean(ls)))
    med = float(np.median(lengths))
    counts = []
    for L in lengths:
        if anisotropic and med > 0:
            c = int(round((r + p + 1) * L / med)) - p - 1
            top = 3 * r + 2 if max_anisotropy is None else min(3 * r + 2, int(round(float(max_anisotropy) * r)))
            counts.append(int(min(max(c, 1 if r > 0 else 0), top)))
        else:
            counts.append(int(r))
    interior = [np.linspace(0.0, 1.0, c + 2)[1:-1] for c in counts]
    if end_knots:  # graded ends: the first and last spans split again end_knots times (halving)
        graded = []
        for u in interior:
            h = 1.0 / (len(u) + 1)
            extra = [h * 0.5 ** j for j in range(1, int(end_knots) + 1)]
            graded.append(np.sort(np.concatenate([u, extra, 1.0 - np.asarray(extra)])))
        interior = graded
    degs, kns = expand_class_genes(classes, n_p, [p] * len(classes), interior)
    return list(degs), list(kns), counts


def _corner_sectors(parts, layout, frac=0.15):
    """(n_patches, 4) angle in degrees at every face corner between its two sides (chords to 15 % along)."""
    from ..fit.multipatch import _side_positions

    out = np.zeros((layout.n_patches, 4))
    for i in range(layout.n_patches):
        X = np.asarray(parts[i].vertices)
        bnd = layout.boundaries[i]
        for k in range(4):
            pos_out = _side_positions(layout, bnd, i, k)
            pos_in = _side_positions(layout, bnd, i, (k + 3) % 4)[::-1]
            c = X[bnd[pos_out[0]]]
            ends = []
            for pos in (pos_out, pos_in):
                P = X[bnd[pos]]
                L = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
                j = min(int(np.searchsorted(L, frac * L[-1])), len(P) - 1)
                ends.append(P[j] - c)
            a, b = ends
            out[i, k] = np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), float(a @ b)))
    return out


def midpoint_subdivide(mesh):
    """Split every triangle into four at its edge midpoints (the surface is unchanged).

    Parameters
    ----------
    mesh : TriMesh

    Returns
    -------
    TriMesh with ``n_vertices + n_edges`` vertices and ``4 n_faces`` triangles, the same
    orientation; the old vertices keep their indices.
    """
    from ..mesh import TriMesh

    V = np.asarray(mesh.vertices, float)
    F = np.asarray(mesh.faces, np.int64)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    ab, bc, ca = len(V) + inv.ravel().reshape(3, -1)
    a, b, c = F.T
    V2 = np.vstack([V, 0.5 * (V[uniq[:, 0]] + V[uniq[:, 1]])])
    F2 = np.concatenate([np.c_[a, ab, ca], np.c_[ab, b, bc], np.c_[ca, bc, c], np.c_[ab, bc, ca]])
    return TriMesh(V2, F2, name=mesh.name)


def _tri_areas(m):
    x = np.asarray(m.vertices, float)
    f = np.asarray(m.faces, np.int64)
    return triangle_areas(x, f)


#: the last few layouts made (:func:`_make_layout`), keyed by the mesh's bytes and the layout's settings:
#: the accuracy ladder's refits make the first rung's layout again (``nurbsfit.segment``'s on a dense
#: duck: 9-11 s each time)
_LAYOUT_CACHE: dict = {}
_LAYOUT_CACHE_SIZE = 4


def _make_layout(m, ax, corner_angle, phase, cap_fraction, poles="extreme", balance=False, cuts=None):
    """One cube layout (principal axis index ``ax`` or a direction): labels, parts, layout, corner sectors.

    Deterministic in the mesh and the settings, so the last :data:`_LAYOUT_CACHE_SIZE` are kept
    (a dict shallow-copied out: callers may set keys of their own)."""
    import hashlib

    h = hashlib.sha1(np.ascontiguousarray(m.vertices, float).tobytes())
    h.update(np.ascontiguousarray(m.faces, np.int64).tobytes())
    axk = ax if isinstance(ax, (str, type(None), int, np.integer)) else tuple(np.asarray(ax, float).ravel().tolist())
    ck = cuts if isinstance(cuts, (str, type(None))) else tuple(np.asarray(cuts, float).ravel().tolist())
    key = (h.hexdigest(), str(axk), float(corner_angle), float(phase), str(cap_fraction), poles, bool(balance), str(ck))
    if key in _LAYOUT_CACHE:
        hit = _LAYOUT_CACHE[key]
        return dict(hit, linfo=dict(hit["linfo"]))
    out = _make_layout_uncached(m, ax, corner_angle, phase, cap_fraction, poles, balance, cuts)
    _LAYOUT_CACHE[key] = out
    while len(_LAYOUT_CACHE) > _LAYOUT_CACHE_SIZE:
        _LAYOUT_CACHE.pop(next(iter(_LAYOUT_CACHE)))
    return dict(out, linfo=dict(out["linfo"]))


def _make_layout_uncached(m, ax, corner_angle, phase, cap_fraction, poles="extreme", balance=False, cuts=None):
    """:func:`_make_layout` without the cache."""
    from ..fit import find_layout
    from ..fit.multipatch import split_by_labels
    from ._cube_layout import cube_labels

    if isinstance(ax, str) and ax == "segment":  # nurbsfit.segment's harmonic cylinder map
        from ..segment import segment

        seg = segment(m)
        if len(np.unique(seg.labels)) != 6:
            raise InputError(f"{m.name}: nurbsfit.segment gave {len(np.unique(seg.labels))} patches, not a cube's six",
                             parameter="axis")
        labels = np.asarray(seg.labels, np.int64)
        areas = np.bincount(labels, weights=_tri_areas(m), minlength=6)
        linfo = {"axis": "segment", "method": seg.method, "face_area_fractions": (areas / areas.sum()).tolist()}
        corner_angle, phase = 0.0, 0.0
    elif ax is None or isinstance(ax, (int, np.integer)):
        x = np.asarray(m.vertices, float)
        c = x.mean(axis=0)
        w, E = np.linalg.eigh((x - c).T @ (x - c))
        direction = E[:, 2 - int(ax or 0)]
    elif not isinstance(ax, str):
        direction = np.asarray(ax, float)
    if not isinstance(ax, str):
        labels, linfo = cube_labels(m, cap_fraction=cap_fraction, axis=direction, corner_angle=corner_angle,
                                    phase=phase, poles=poles, balance=balance, cuts=cuts)
    parts = split_by_labels(m, labels)
    layout = find_layout(parts)
    if len(layout.interfaces) != 12 or layout.free_sides:
        raise InputError(f"{m.name}: the six areas do not form a cube layout ({len(layout.interfaces)} shared "
                         f"sides, {len(layout.free_sides)} free sides); try another cap_fraction or axis",
                         parameter="cap_fraction")
    cg = {}
    for i in range(layout.n_patches):
        for v in layout.corners[i]:
            cg.setdefault(int(layout.gids[i][int(v)]), set()).add(i)
    if len(cg) != 8 or any(len(ps) != 3 for ps in cg.values()):
        raise InputError(f"{m.name}: the layout's face corners are not the 8 corners of a cube ({len(cg)} corner "
                         f"points, faces per corner {sorted(len(ps) for ps in cg.values())})",
                         parameter="cap_fraction")
    sectors = _corner_sectors(parts, layout)
    linfo = dict(linfo, corner_angle_deg=float(corner_angle), phase=float(phase),
                 max_corner_sector_deg=float(sectors.max()), min_corner_sector_deg=float(sectors.min()))
    return {"labels": labels, "linfo": linfo, "parts": parts, "layout": layout, "sectors": sectors}


#: the data term of a denser mesh counts as that of this many points (fit_box_faces ``max_data_points``):
#: above every shared mesh (femur 10156 vertices, duck 9128), so their fits are unchanged
MAX_DATA_POINTS = 12000


def _data_scale(n_points, max_data_points=None) -> float:
    """Data weight of every point: ``min(1, max_data_points / n_points)``.

    The least-squares data term ``Σ_k |S(u_k) - p_k|²`` grows with the number of points while
    the thin-plate term does not, so a numeric smoothing weight (the accuracy ladder's 0.003, the
    dihedral refits' 0.001) smooths a subdivided mesh of the same shape 4 times less; with the
    weights capped the data term of a dense scan weighs as that of ``max_data_points`` well-spread
    points (its mean over the same surface, in expectation).  Eq. 30's weight is proportional to
    the data term and unchanged by the scale.
    """
    cap = MAX_DATA_POINTS if max_data_points is None else max_data_points
    if not cap or n_points <= cap:
        return 1.0
    return float(cap) / float(n_points)


#: rounds of stretch reweighting of a "dihedral" layout's face maps when they crush a protrusion
_AUTO_REWEIGHT = 20
#: rounds of leaving the data near a fold to the smoothing term (a "dihedral" layout's fit)
_UNFOLD_ROUNDS = 8
#: ... of the data within this fraction of the diagonal of a fold
_UNFOLD_RADIUS = 0.08
#: bridge radii per round of a "dihedral" layout's refit (pipeline.solid's accuracy ladder):
#: 3/4 of _UNFOLD_RADIUS first, widened by 1/8 of it after 4 and 7 rounds while a fold stays,
#: so a fold that a narrower bridge removes keeps the data around it (penguin, 10 knots,
#: thin-plate 0.001: 0.08 x 8 rounds 1.03 % / 4.37 %, 920 points left out; this 0.91 % / 4.72 %,
#: 709 left out, both unfolded; 0.06 x 8 or x 16 leaves 2 folded samples, 0.04 x 8: 28;
#: a linear 0.03 -> 0.08 over 8 or 12 rounds leaves 15-34)
_UNFOLD_RADII_REFIT = (0.06,) * 4 + (0.07,) * 3 + (0.08,) * 3
#: ... i.e. when more than this fraction of a face's triangles gets under 1/100 of its fair parameter area
_CRUSHED_LIMIT = 0.05


def _crushed_fraction(q) -> float:
    """Fraction of a face map's triangles with under 1/100 of their share of parameter area."""
    from ..param.quality import area_share_ratios

    _, ratio = area_share_ratios(q.mesh.vertices, q.mesh.faces, q.uv)
    return 0.0 if ratio is None else float(np.mean(ratio < 0.01))


def _crushed_area_share(q, factor: float = 0.1) -> float:
    """Share of a face's 3-D area whose map onto the square has under ``factor`` of its fair parameter area.

    Area-weighted (unlike :func:`_crushed_fraction`, which counts triangles): the part of the
    surface that the face's control points cannot reach, because its data sit in a sliver
    of the parameter square (the femur's head: 44 % of its cap under 1/10; the duck and the
    tooth: <= 2 % on every face).  :func:`nurbsfit.param.quality.squeezed_area_share` with no
    flat triangles left out.
    """
    from ..param.quality import squeezed_area_share

    return squeezed_area_share(q.mesh.vertices, q.mesh.faces, q.uv, factor)


def _stretch_reweight(q, iters: int = 5, power: float = 0.5, keep_best: bool = False):
    """Spread a crushed map: Floater weights divided by the local area stretch, boundary fixed.

    Yoshizawa, Belyaev & Seidel (2004) style: each round divides the convex-combination
    weight of neighbour ``j`` by ``sigma_j ** power``, ``sigma_j`` the (area-weighted)
    ratio of 3D to parameter area around ``j`` (normalised by the totals), and re-solves
    with the same boundary parameters -- shared edges keep their parameters.  The rows
    stay positive convex combinations, so the map stays one-to-one (Floater); a
    protrusion whose triangles the harmonic map shrank to ~0 gets parameter area back.

    The rounds start from the cotangent weights, not from the map's own (shape-preserving)
    ones, and do not always spread: ``keep_best`` returns, of the input and the map after
    every round, the one with the smallest :func:`_crushed_area_share` (the femur's head
    cap: 0.44 -> 0.10 -> 0.001 in two rounds; the mushroom's cap: 0.24 -> 0.75, so the
    input is kept).
    """
    import dataclasses

    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    from ._cube_layout import harmonic_weights

    X = np.asarray(q.mesh.vertices, float)
    F = np.asarray(q.mesh.faces, np.int64)
    U = np.array(q.uv, float)
    n = len(X)
    bnd = np.asarray(q.boundary, np.int64)
    inner = np.setdiff1d(np.arange(n), bnd)
    if inner.size == 0:
        return q
    W0 = harmonic_weights(X, F).tocsr()
    A3 = triangle_areas(X, F)
    A3 /= A3.sum()
    scale = np.ones(n)
    best_share, best_uv = (_crushed_area_share(q), U.copy()) if keep_best else (None, None)
    for _ in range(int(iters)):
        d1, d2 = U[F[:, 1]] - U[F[:, 0]], U[F[:, 2]] - U[F[:, 0]]
        A2 = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
        A2 = np.maximum(A2 / A2.sum(), 1e-12)
        st = A3 / A2                                   # > 1: crushed
        num = np.zeros(n)
        den = np.zeros(n)
        np.add.at(num, F.ravel(), np.repeat(A3 * st, 3))
        np.add.at(den, F.ravel(), np.repeat(A3, 3))
        sig = np.sqrt(num / np.maximum(den, 1e-300))
        scale = scale / np.maximum(sig / np.median(sig), 1e-6) ** power
        W = (W0 @ sp.diags_array(scale)).tocsr()
        L = (sp.diags_array(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()
        A = L[inner][:, inner].tocsc()
        rhs = -(L[inner][:, bnd] @ U[bnd])
        U[inner] = np.column_stack([spsolve(A, rhs[:, k]) for k in range(2)])
        if keep_best:
            share = _crushed_area_share(dataclasses.replace(q, uv=U))
            if share < best_share:
                best_share, best_uv = share, U.copy()
    return dataclasses.replace(q, uv=best_uv if keep_best else U)


def _unfold_radii(radius, rounds: int) -> list:
    """Bridge radius (fraction of the diagonal) of each unfold round: a number for every round, or
    ``(first, last)`` growing linearly over the rounds (a fold that a small bridge removes keeps it)."""
    if np.ndim(radius) == 0:
        return [float(radius)] * max(int(rounds), 1)
    if len(radius) != 2:                       # one radius per round (the last one repeated)
        r = [float(x) for x in radius]
        return (r + [r[-1]] * max(int(rounds), 1))[:max(int(rounds), 1)]
    r0, r1 = (float(x) for x in radius)
    n = max(int(rounds), 1)
    return [r0 + (r1 - r0) * k / max(n - 1, 1) for k in range(n)]


def _footprint_uvs(m, params, uvs, faces, axis):
    """Parameters of the points of ``faces`` moved to the footprint of the overhang they lie on.

    For each point of such a face the segment from just inside the surface to the axis line
    (through the area centroid along ``axis``) is intersected with the face's own triangles; the
    last crossing (nearest the axis: the body wall behind a flipper) gives, by barycentric
    interpolation of the face map, the point's new parameters.  Points whose segment crosses
    nothing (the body wall itself) keep theirs.

    Returns
    -------
    (list of (n_i, 2) arrays, number of points moved)
    """
    x = np.asarray(m.vertices, float)
    F = np.asarray(m.faces, np.int64)
    P0, P1, P2 = x[F[:, 0]], x[F[:, 1]], x[F[:, 2]]
    tn = np.cross(P1 - P0, P2 - P0)
    area = 0.5 * np.linalg.norm(tn, axis=1)
    c = ((P0 + P1 + P2) / 3.0 * area[:, None]).sum(axis=0) / area.sum()
    e = np.asarray(axis, float) if axis is not None and not isinstance(axis, str) else None
    if e is None:
        return uvs, 0
    e = e / np.linalg.norm(e)
    scale = float(np.linalg.norm(x.max(axis=0) - x.min(axis=0)))
    out = [np.array(u, float) for u in uvs]
    moved = 0
    for i in faces:
        q = np.asarray(params[i].mesh.vertices, float)
        loc = np.asarray(params[i].mesh.faces, np.int64)
        tq = np.cross(q[loc[:, 1]] - q[loc[:, 0]], q[loc[:, 2]] - q[loc[:, 0]])
        vn = np.zeros_like(q)
        for k in range(3):
            np.add.at(vn, loc[:, k], tq)
        vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
        A, B, C = q[loc[:, 0]], q[loc[:, 1]], q[loc[:, 2]]
        e1, e2 = B - A, C - A
        orig = q - 1e-6 * scale * vn
        foot = c + np.outer((q - c) @ e, e)
        new = out[i].copy()
        # the segment from a point to its foot on the axis is perpendicular to the axis (its height
        # along ``e`` is the point's, up to the 1e-6 inward step), so only the triangles whose height
        # range holds it can cross it: points in height order, per chunk the triangles of its slab
        # (the same crossings as all triangles, in the same order; the dense duck's 156 s was this
        # test against every triangle of the face)
        hp = (q - c) @ e
        tri_h = np.stack([(A - c) @ e, (B - c) @ e, (C - c) @ e], axis=1)
        t_lo, t_hi = tri_h.min(axis=1), tri_h.max(axis=1)
        by_h = np.argsort(hp, kind="stable")
        margin = 2e-6 * scale
        for s0 in range(0, len(q), 256):
            idx = by_h[s0:s0 + 256]
            cand = np.flatnonzero((t_hi >= hp[idx].min() - margin) & (t_lo <= hp[idx].max() + margin))
            if cand.size == 0:
                continue
            Ac, e1c, e2c, locc = A[cand], e1[cand], e2[cand], loc[cand]
            o = orig[idx][:, None, :]
            d = (foot[idx] - orig[idx])[:, None, :]
            h = np.cross(d, e2c[None])
            det = np.einsum("ijk,jk->ij", h, e1c)
            ok = np.abs(det) > 1e-14 * scale ** 3
            inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
            sv = o - Ac[None]
            u = inv * np.einsum("ijk,ijk->ij", sv, h)
            qq = np.cross(sv, e1c[None])
            v = inv * np.einsum("ijk,ijk->ij", d, qq)
            t = inv * np.einsum("jk,ijk->ij", e2c, qq)
            hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6) & (t < 1)
            tt = np.where(hit, t, -1.0)
            last = np.argmax(tt, axis=1)
            has = tt[np.arange(len(last)), last] > 0
            # a crossing of the point's own triangles next to it is no layer behind it
            own = (locc[None, :, :] == idx[:, None, None]).any(axis=2)
            for r in np.flatnonzero(has):
                j = last[r]
                if own[r, j]:
                    continue
                uu, vv = u[r, j], v[r, j]
                lj = locc[j]
                new[idx[r]] = (1 - uu - vv) * out[i][lj[0]] + uu * out[i][lj[1]] + vv * out[i][lj[2]]
                moved += 1
        out[i] = new
    return out, moved


def _footprint_choice(bridged, footprinted, faces) -> list:
    """The faces (of ``faces``) whose footprint fit lowers their max deviation by more, relative,
    than it raises their RMS deviation.

    ``bridged`` / ``footprinted``: per face the distances of its points to the faces of the two fits
    (:func:`_union_distances`).  The total RMS is a mean over the faces and the total max the
    largest face's, so a face's own two figures decide for it (penguin, 12/12/24 knots: face 5, the
    right flipper's, 1.16 / 4.01 % -> 1.18 / 3.19 %, taken; face 3, 0.87 / 3.31 % -> 1.14 / 3.32 %,
    not).
    """
    out = []
    for i in faces:
        mb, mf = float(np.max(bridged[i])), float(np.max(footprinted[i]))
        rb = float(np.sqrt(np.mean(np.square(bridged[i]))))
        rf = float(np.sqrt(np.mean(np.square(footprinted[i]))))
        if mf < mb and (mb - mf) / mb > (rf - rb) / max(rb, 1e-300):
            out.append(int(i))
    return out


def _bridge_weights(scaled, inner):
    """Data weights of the points next to a fold: 0 within ``inner`` of the bridge radius, 1 beyond it.

    ``scaled`` is a point's distance to the nearest fold core in units of the bridge radius;
    between ``inner`` and 1 the weight rises as the smoothstep ``3 t^2 - 2 t^3`` (``inner`` >= 1:
    the hard cut, 0 inside the radius).
    """
    s = np.asarray(scaled, float)
    a = float(inner)
    if a >= 1.0:
        return (s > 1.0).astype(float)
    t = np.clip((s - a) / (1.0 - a), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _attempt(m, lay, method, p, r, smoothing, edge_angle, max_rounds, seconds, anisotropic=True, reweight=0,
             unfold=0, unfold_radius=0.04, end_knots=0, reweight_crushed=None, max_anisotropy=None,
             unfold_soft=None, unfold_raise=0, unfold_raise_factor=1.25, class_knots=None, footprint=False,
             data_scale=1.0):
    """The constrained fit of one layout (:func:`_make_layout`).

    ``data_scale`` (<= 1) multiplies every point's data weight (:func:`_data_scale`: a dense mesh's
    data term counts as that of :data:`MAX_DATA_POINTS` points); the reported ``rms`` is unscaled."""
    from ..fit.multipatch import fit_multipatch, parametrize_patches

    labels, linfo, parts, layout = lay["labels"], lay["linfo"], lay["parts"], lay["layout"]
    t = time.perf_counter()
    params, pinfo = parametrize_patches(parts, layout, method=method)
    crushed = max(_crushed_fraction(q) for q in params)
    if reweight == "auto":
        reweight = _AUTO_REWEIGHT if crushed > _CRUSHED_LIMIT else 0
    shares = [_crushed_area_share(q) for q in params]
    if reweight and reweight_crushed is not None:   # only the faces whose maps crush part of them
        new = [_stretch_reweight(q, int(reweight), keep_best=True) if sh > float(reweight_crushed) else q
               for q, sh in zip(params, shares)]
        changed = [i for i, (a, b) in enumerate(zip(params, new)) if a is not b and not np.array_equal(a.uv, b.uv)]
        params = new
    elif reweight:
        params = [_stretch_reweight(q, int(reweight)) for q in params]
        changed = list(range(len(params)))
    else:
        changed = []
    seconds["parametrize"] += time.perf_counter() - t
    t = time.perf_counter()
    pts = [np.asarray(q.mesh.vertices, float) for q in params]
    uvs = [np.clip(np.asarray(q.uv, float), 0.0, 1.0) for q in params]
    degs, kns, class_counts = _class_knots(layout, params, p, r, anisotropic, end_knots, max_anisotropy,
                                           class_interior=class_knots)
    kw = dict(degrees=degs, knots=kns, interfaces=layout.interfaces, continuity="C0", smoothing=smoothing)
    sign = None

    def constrained(pts_, uvs_, w_=None):
        nonlocal sign
        if data_scale != 1.0:
            w_ = [np.full(len(q), float(data_scale)) for q in pts_] if w_ is None else \
                [float(data_scale) * np.asarray(w, float) for w in w_]
        kw_ = kw if w_ is None else dict(kw, point_weights=w_)
        fit_ = fit_multipatch(pts_, uvs_, **kw_)
        if sign is None:
            sign = _orientation(fit_.multipatch)
        n_c, rounds_ = 0, []
        if edge_angle > 0:
            boost = np.ones(fit_.cmap.n_free)
            first = fit_
            for _ in range(int(max_rounds)):
                C, d = _convex_edge_constraints(fit_, layout.interfaces, float(edge_angle), sign, boost, ref=first)
                n_c = int(C.shape[0])
                fit_ = fit_multipatch(pts_, uvs_, linear_constraints=(C, d), **kw_)
                n_bad = _reflex_boost(fit_, layout.interfaces, sign, boost)
                rounds_.append(n_bad)
                if n_bad == 0:
                    break
        return fit_, n_c, rounds_

    first_fit = constrained(pts, uvs)
    # folds (face_folds): the data of a folded face within unfold_radius of the fold are left to the
    # smoothing term (the face bridges the thin protrusion instead of folding it into a fin); with
    # unfold_soft their data weights fall off smoothly towards the fold instead of a hard cut
    diag = float(np.linalg.norm(np.concatenate(pts).max(axis=0) - np.concatenate(pts).min(axis=0)))
    radii = _unfold_radii(unfold_radius, int(unfold))

    def bridged(start, uvs_, scaled0=None):
        """The unfold rounds from the constrained fit ``start`` on the parameters ``uvs_``: the fit,
        the points at weight 0, the bridges (per point the smallest distance to a fold core over the
        rounds, in units of that round's radius) and the refit with them.  ``scaled0``: bridges to
        start from (``start`` None: the fit with them is made first)."""
        from scipy.spatial import cKDTree

        scaled = [np.full(len(q), np.inf) for q in pts] if scaled0 is None else [np.array(v) for v in scaled0]

        def refit(g, floor=0.0):
            """The constrained fit with the data weights of ``scaled * g`` (g > 1: narrower bridges),
            raised to at least ``floor``."""
            if unfold_soft is None and floor <= 0:
                keep = [sc * g > 1.0 for sc in scaled]
                return constrained([q[k] for q, k in zip(pts, keep)], [q[k] for q, k in zip(uvs_, keep)]), \
                    int(sum((~k).sum() for k in keep))
            w = [float(floor) + (1.0 - float(floor)) * _bridge_weights(sc * g, 1.0 if unfold_soft is None
                                                                       else unfold_soft) for sc in scaled]
            return constrained(pts, uvs_, w), int(sum((x <= 0).sum() for x in w))

        res, n_drop = (start, 0) if start is not None else refit(1.0)
        for k in range(int(unfold)):
            fpts = _fold_points(res[0].multipatch, sign, 61)
            if not any(len(fp) for fp in fpts):
                break
            for i, fp in enumerate(fpts):
                if len(fp):
                    dd, _ = cKDTree(fp).query(pts[i])
                    scaled[i] = np.minimum(scaled[i], dd / (radii[k] * diag))
            res, n_drop = refit(1.0)
        return res, n_drop, scaled, refit

    (fit, n_constraints, rounds), n_dropped, scaled, refit = bridged(first_fit, uvs)
    n_footprint, footprint_faces = 0, []
    folded = [i for i, fp in enumerate(_fold_points(first_fit[0].multipatch, sign, 61)) if len(fp)]
    if footprint and unfold and folded:
        # a face folded over an overhang (a flipper beside the body) fitted again with the overhang's
        # points at the parameters of the body wall behind them (their footprint: the face fits the
        # mean of the layers there instead of folding around them); kept per face where it lowers
        # the face's max deviation by more (relative) than it raises its RMS deviation
        uvs_f, moved = _footprint_uvs(m, params, uvs, folded, linfo.get("axis"))
        if moved:
            # decided on one plain fit (no bridges): the unfold rounds only for the faces kept
            plain = constrained(pts, uvs_f)
            d_b = _union_distances(fit.multipatch, pts, uvs)
            d_f = _union_distances(plain[0].multipatch, pts, uvs)
            footprint_faces = _footprint_choice(d_b, d_f, folded)
            if footprint_faces:
                if footprint_faces == folded:
                    res_f = bridged(plain, uvs_f)
                else:
                    # the chosen faces' footprints with the other faces' bridges, one fit (then more
                    # unfold rounds only while a fold stays)
                    uvs_f, moved = _footprint_uvs(m, params, uvs, footprint_faces, linfo.get("axis"))
                    mix = [np.full(len(pts[i]), np.inf) if i in footprint_faces else scaled[i]
                           for i in range(len(pts))]
                    res_f = bridged(None, uvs_f, mix)
                (fit, n_constraints, rounds), n_dropped, scaled, refit = res_f
                n_footprint = int(moved)

    def unfolded(fit_):
        if any(len(fp) for fp in _fold_points(fit_.multipatch, sign, 61)):
            return False
        return max(edge_dihedrals(fit_.multipatch, [itf], orientation=sign, _t=np.linspace(0, 1, 101))[0]
                   ["_angles"].max() for itf in layout.interfaces) < 180.0

    n_raised = 0
    if unfold and unfold_raise and any(np.isfinite(sc).any() for sc in scaled) and unfolded(fit):
        # raise the weights (narrow the bridges) while the faces stay unfolded and convex
        g = 1.0
        floors = list(unfold_raise) if np.ndim(unfold_raise) else [None] * int(unfold_raise)
        for fl in floors:
            if fl is None:
                g *= float(unfold_raise_factor)
            cand, nd = refit(g, 0.0 if fl is None else fl)
            if not unfolded(cand[0]):
                break
            (fit, n_constraints, rounds), n_dropped = cand, nd
            n_raised += 1
    dense = []
    for itf in layout.interfaces:
        dense.append(edge_dihedrals(fit.multipatch, [itf], orientation=sign, _t=np.linspace(0, 1, 101))[0]["_angles"].max())
    # (only where they decide: the "dihedral" layouts; the others are chosen by their edges alone)
    folds = sum(f["n_folded_samples"] for f in face_folds(fit.multipatch, orientation=sign)) if unfold else 0
    seconds["fit"] += time.perf_counter() - t
    return {"folds": int(folds), "labels": labels, "linfo": linfo, "layout": layout, "params": params,
            "pinfo": pinfo, "fit": fit,
            "sign": sign, "n_constraints": n_constraints, "rounds": rounds, "max_dihedral": float(max(dense)),
            "rms": float(np.sqrt(fit.f / float(data_scale) / sum(len(q) for q in pts))), "class_knots": class_counts,
            "reweight": int(reweight), "crushed_fraction": float(crushed), "n_unfold_dropped": n_dropped,
            "n_footprint": int(n_footprint), "footprint_faces": list(footprint_faces),
            "n_unfold_raised": n_raised,
            "crushed_area_shares": [float(x) for x in shares],
            "reweighted_faces": changed}


def fit_box_faces(mesh, *, degrees=(2, 2), knots=(6, 6), smoothing="paper", edge_angle: float = 4.0,
                  cap_fraction=1.0 / 6.0, axis=None, method: str = "shape-preserving",
                  samples: int = 101, max_rounds: int = 6, corner_angle=None, layouts: int = 6,
                  anisotropic: bool = True, good_rms: float = 0.008, min_vertices: int = 1000,
                  reweight: int = 0, poles: str = "extreme", balance: bool = False, cuts=None,
                  dihedral_layouts: int = 3, quiet: bool = True, phase=None,
                  end_knots: int = 0, reweight_crushed=None, unfold: int = 0, unfold_radius=None,
                  max_anisotropy=None, unfold_soft=None, unfold_raise: int = 0,
                  unfold_raise_factor: float = 1.25, class_knots=None, footprint: bool = False,
                  max_data_points=None, refold_smoothing=()) -> BoxFacesFit:
    """Six faces of a topological box fitted together to a closed genus-0 triangulation.

    Parameters
    ----------
    mesh : TriMesh, closed, manifold, genus 0 (oriented or not)
    degrees : int or (p, p), the degree of every face in both directions
    knots : int or (r, r), uniform interior knots of every face in both directions (the
        cube layout couples u with v, so both must be equal)
    smoothing : "paper" (paper 1 Eq. 30 per face) or a number >= 0: the thin-plate weight
        (Eq. 17's stretching/bending term)
    edge_angle : degrees >= 0; every face leaves every cube edge at least this far below
        the tangent plane (0: plain C0 fit, edges may be reflex)
    cap_fraction : of the cube layout (:func:`nurbsfit.solid._cube_layout.cube_labels`)
    axis : direction from the bottom to the top cap, 0/1/2 for a principal axis, or
        ``"segment"`` for the layout of :func:`nurbsfit.segment`; with
        ``corner_angle`` None as well, twelve layouts are made (principal axes 0, 1, 2; the
        caps' corners turned by 2 x 30° or flat; two phases of the side faces), up to
        ``layouts`` of them and then the ``"segment"`` layout are fitted
        until one fit has no reflex sample and a parameter-residual RMS <= ``good_rms`` times the
        diagonal (else the best of them: no reflex edge first, then the smaller deviation)
    corner_angle : degrees, see ``cube_labels``
    anisotropic : ``knots`` is the count of the median of the cube's three direction classes;
        the others get counts in proportion to their edge lengths (False: ``knots`` everywhere)
    method : parametrization weights of the maps onto the square
    reweight : rounds of stretch reweighting of every face's map (:func:`_stretch_reweight`;
        0: none).  Harmonic maps shrink protrusions (the penguin's flippers, beak, feet) to
        ~0 parameter area; 20 rounds bring the penguin's median map/mesh area ratio from
        0.09 to 0.93 and its plain-fit RMS from 7 % to 2 % (knots 6) or 0.8 % (knots 12)
    min_vertices : a mesh with fewer vertices is refined by :func:`midpoint_subdivide`
        (surface unchanged) until it has at least this many (0: never); ``mesh`` of the
        result is then the refined mesh and ``info["subdivisions"]`` says how often
    poles, balance : of :func:`nurbsfit.solid._cube_layout.cube_labels` (where the caps' poles sit:
        axis extremes or the middle of either end; side faces of equal area)
    cuts : of :func:`nurbsfit.solid._cube_layout.cube_labels` (where the vertical edges run)
    dihedral_layouts : how many "dihedral" layouts (module docstring, step 9) are fitted at most
        when every other layout leaves a reflex edge (0: none); only without ``axis``,
        ``corner_angle`` and ``cuts``
    samples : points per edge for :func:`edge_dihedrals`
    max_rounds : rounds of the convex-edge fit; after each, the tilt is doubled at the edge
        control points whose basis functions carry a sample over 179° (8 per knot span)
    quiet : no progress bar
    phase : of the side faces, with ``axis`` given (None: 0.125); with ``axis`` and
        ``corner_angle`` the ``layout`` of an earlier fit's ``info`` is made again
    reweight_crushed : with ``reweight`` rounds: only the faces whose map leaves more than this
        share of their 3-D area under 1/10 of its fair parameter area (:func:`_crushed_area_share`)
        are reweighted, the best round kept (None: every face, all rounds)
    unfold : rounds of leaving the data near a fold to the smoothing term (step 9; 0: none), for
        a refit of a "dihedral" layout (``axis``, ``corner_angle``, ``cap_fraction="dihedral"``,
        ``cuts="dihedral"``, ``poles="ray"``, ``reweight="auto"``)
    unfold_radius : the bridge radius of those rounds, a fraction of the diagonal: a number
        (default ``_UNFOLD_RADIUS``, 0.08), ``(first, last)`` growing linearly over the rounds,
        or one radius per round (``_UNFOLD_RADII_REFIT``: 0.06 widened to 0.08 while a fold stays)
    max_anisotropy : with ``anisotropic``, no direction class gets more than this many times
        ``knots`` interior knots (None: ``3 knots + 2``)
    unfold_soft : with ``unfold``: None, the hard cut (points within the bridge radius left out), or
        ``a`` in [0, 1): data weights 0 within ``a`` times the radius, rising smoothly to 1 at it
        (:func:`_bridge_weights`)
    unfold_raise : rounds, after the unfold rounds leave the faces unfolded and convex, that raise
        the weights while they stay so: a count (each narrows the bridges by
        ``unfold_raise_factor``) or a sequence of weight floors; 0: none (penguin: the first such
        step folds a face, so the ladder does not use them)
    footprint : with ``unfold``: a face folded over an overhang (a flipper hanging beside the body)
        is fitted again with the overhang's points at the parameters of the body wall behind them
        (:func:`_footprint_uvs`), and keeps that fit where it lowers its max deviation by more,
        relative, than it raises its RMS deviation (:func:`_footprint_choice`; step 12)
    class_knots : with ``axis`` given: one interior knot array per direction class of the layout
        (:func:`adapted_class_knots` of an earlier fit on the same layout) instead of ``knots``
    max_data_points : the data term of a mesh with more vertices (after ``min_vertices``) counts as
        that of this many points: every data weight is ``max_data_points / n_vertices``
        (:func:`_data_scale`; default :data:`MAX_DATA_POINTS`; 0: weight 1 at any density).  Eq. 30's
        weights scale with the data and are unchanged by it; a
        number ``smoothing`` then means the same on a denser scan of the same shape
    refold_smoothing : thin-plate weights (numbers) tried in turn on a layout whose ``smoothing="paper"``
        fit leaves a reflex edge although it fits within ``good_rms``, before the next layout (the
        accuracy ladder passes ``nurbsfit.pipeline.solid.REFOLD_SMOOTHING``); empty: none
    end_knots : extra interior knots per end of every knot vector, each halving the end
        span again (0: uniform): control points gathered at the cube's edges and corners,
        where the convex-edge constraints cost the most deviation

    Returns
    -------
    BoxFacesFit (``multipatch`` goes straight into :func:`nurbsfit.solid.build_solid`)

    Raises
    ------
    MeshTopologyError : the mesh is not one closed manifold genus-0 surface
    InputError : bad options
    """
    from .._progress import progress
    from ..fit import find_layout
    from ..fit.distance import param_residuals
    from ..fit.multipatch import fit_multipatch, parametrize_patches, seam_defects, split_by_labels
    from ..mesh import TriMesh
    from ._cube_layout import cube_labels, layout_bends, require_closed_genus0

    if not isinstance(mesh, TriMesh):
        raise InputError(f"mesh must be a TriMesh (read it with nurbsfit.read_mesh), got {type(mesh).__name__}",
                         parameter="mesh")
    p, _ = _as_pair(degrees, "degrees")
    r, _ = _as_pair(knots, "knots")
    if not 1 <= p <= 7:
        raise InputError(f"degrees must be 1..7, got {p}", parameter="degrees")
    if r < 0:
        raise InputError(f"knots must be >= 0 interior knots, got {r}", parameter="knots")
    if not (np.isfinite(edge_angle) and 0.0 <= float(edge_angle) < 45.0):
        raise InputError(f"edge_angle must be in [0, 45) degrees, got {edge_angle!r}", parameter="edge_angle")
    seconds = {}
    t0 = time.perf_counter()
    with progress(4, desc="faces", quiet=quiet) as bar:
        m = require_closed_genus0(mesh)
        n_sub = 0
        while m.n_vertices < int(min_vertices) and n_sub < 6:
            m = midpoint_subdivide(m)
            n_sub += 1
        seconds["layout"] = seconds["parametrize"] = seconds["fit"] = 0.0
        if axis is not None or corner_angle is not None:
            cands = [(axis, 30.0 if corner_angle is None else float(corner_angle),
                      0.125 if phase is None else float(phase))]
        else:
            cands = [(k, ca, ph) for k in (0, 1, 2) for ca in (30.0, 0.0) for ph in (0.125, 0.0)]
            cands = cands[:int(max(1, layouts))]
            cands.append(("segment", 0.0, 0.0))  # nurbsfit.segment's layout, after the others
        tried, best = [], None
        x0 = np.asarray(m.vertices, float)
        diag0 = float(np.linalg.norm(x0.max(axis=0) - x0.min(axis=0)))
        scale = _data_scale(m.n_vertices, max_data_points)
        akw = dict(anisotropic=anisotropic, reweight=reweight, end_knots=end_knots,
                   reweight_crushed=reweight_crushed, unfold=int(unfold),
                   unfold_radius=_UNFOLD_RADIUS if unfold_radius is None else unfold_radius,
                   max_anisotropy=max_anisotropy, unfold_soft=unfold_soft,
                   unfold_raise=unfold_raise, unfold_raise_factor=unfold_raise_factor,
                   class_knots=class_knots, footprint=footprint, data_scale=scale)
        # each layout made only when it is fitted (in the order of ``cands``; sorting by the corner
        # sectors predicted the fits worse): the first convex one usually ends the search, and a
        # layout costs as much as a fit (dense duck: 13 layouts made up front were 45 of 56 s)
        n_made = 0
        for (ax, ca, ph) in cands:
            if n_made >= int(max(1, layouts)) + 1:
                break
            if isinstance(ax, str) and ax == "segment" and axis is None and best is not None \
                    and best["max_dihedral"] < 180.0:
                # nurbsfit.segment's layout only where no principal layout is convex: its harmonic
                # cylinder map is the costliest candidate and grows faster than the mesh (sparse LU:
                # dense femur, 40618 vertices, ~40 CPU s; the five shared meshes never choose it over
                # a convex principal layout)
                tried.append({"axis": "segment", "skipped": "a principal layout is convex"})
                continue
            t = time.perf_counter()
            try:
                lay = _make_layout(m, ax, ca, ph, cap_fraction, poles=poles, balance=balance, cuts=cuts)
            except (InputError, RankDeficientFitError) as exc:
                tried.append({"axis": ax if not hasattr(ax, "tolist") else list(map(float, ax)),
                              "corner_angle_deg": ca, "phase": ph, "error": str(exc)})
                continue
            finally:
                seconds["layout"] += time.perf_counter() - t
            n_made += 1
            try:
                att = _attempt(m, lay, method, p, r, smoothing, edge_angle, max_rounds, seconds, **akw)
            except (InputError, RankDeficientFitError) as exc:
                tried.append({**{k: lay["linfo"][k] for k in ("axis", "corner_angle_deg", "phase")}, "error": str(exc)})
                continue
            tried.append({**{k: lay["linfo"][k] for k in ("axis", "corner_angle_deg", "phase",
                                                          "max_corner_sector_deg")},
                          "max_dihedral_deg": att["max_dihedral"], "rms_param": att["rms"]})
            att["smoothing"] = smoothing
            if att["max_dihedral"] >= 180.0 and isinstance(smoothing, str) and att["rms"] <= good_rms * diag0:
                # a layout that fits well but whose Eq.-30 faces fold over an edge (the duck's crowded
                # corner of faces 0, 2, 5) is fitted again with the stiffer thin-plate weights of
                # ``refold_smoothing`` before the next layout, as the accuracy ladder does at finer knots
                for w in refold_smoothing:
                    try:
                        att2 = _attempt(m, lay, method, p, r, float(w), edge_angle, max_rounds, seconds, **akw)
                    except (InputError, RankDeficientFitError):
                        continue
                    tried.append({**tried[-1], "smoothing": float(w), "max_dihedral_deg": att2["max_dihedral"],
                                  "rms_param": att2["rms"]})
                    if att2["max_dihedral"] < 180.0:
                        att = att2
                        att["smoothing"] = float(w)
                        break
            # no reflex edge first, then the smaller deviation
            key = (att["max_dihedral"] >= 180.0, att["rms"])
            if best is None or key < (best["max_dihedral"] >= 180.0, best["rms"]):
                best = att
            if att["max_dihedral"] < 180.0 and att["rms"] <= good_rms * diag0:
                break
        if (best is None or best["max_dihedral"] >= 180.0) and dihedral_layouts and axis is None \
                and corner_angle is None and cuts is None:
            n_fitted, done, spare = 0, False, []
            for ax in (0, 1, 2):          # made per axis (longest first), only as far as needed
                t = time.perf_counter()
                dls = []
                for ca in (30.0, 0.0):
                    try:
                        lay = _make_layout(m, ax, ca, 0.0, "dihedral", poles="ray", balance=False, cuts="dihedral")
                    except (InputError, RankDeficientFitError, MeshTopologyError) as exc:
                        tried.append({"axis": ax, "corner_angle_deg": ca, "layout": "dihedral", "error": str(exc)})
                        continue
                    lay["linfo"]["predicted_min_bend_deg"] = float(layout_bends(m, lay["labels"])["min"])
                    dls.append(lay)
                seconds["layout"] += time.perf_counter() - t
                # the largest predicted smallest bend first (a prediction of the smallest fitted dihedral);
                # a predicted groove (bend < 0) gives a reflex edge: such layouts only when there is no other
                dls.sort(key=lambda d: -d["linfo"]["predicted_min_bend_deg"])
                spare += [d for d in dls if d["linfo"]["predicted_min_bend_deg"] <= 0.0]
                todo = [d for d in dls if d["linfo"]["predicted_min_bend_deg"] > 0.0]
                if ax == 2 and n_fitted == 0 and not todo and spare:
                    todo = [max(spare, key=lambda d: d["linfo"]["predicted_min_bend_deg"])]
                for lay in todo:
                    if n_fitted >= int(dihedral_layouts):
                        break
                    n_fitted += 1
                    try:
                        att = _attempt(m, lay, method, p, r, smoothing, edge_angle, max_rounds, seconds,
                                       anisotropic=anisotropic, reweight=reweight or "auto", unfold=_UNFOLD_ROUNDS,
                                       unfold_radius=_UNFOLD_RADIUS, data_scale=scale)
                    except (InputError, RankDeficientFitError, MeshTopologyError) as exc:
                        tried.append({**{k: lay["linfo"][k] for k in ("axis", "corner_angle_deg")},
                                      "layout": "dihedral", "error": str(exc)})
                        continue
                    tried.append({**{k: lay["linfo"][k] for k in ("axis", "corner_angle_deg", "max_corner_sector_deg",
                                                                  "predicted_min_bend_deg", "cuts", "cap_fractions")},
                                  "layout": "dihedral", "reweight_rounds": att["reweight"],
                                  "max_dihedral_deg": att["max_dihedral"], "folded_samples": att["folds"],
                                  "unfold_dropped_points": att["n_unfold_dropped"],
                                  "rms_param": att["rms"]})
                    att["family"] = "dihedral"
                    key = (att["max_dihedral"] >= 180.0, att["folds"] > 0, att["rms"])
                    if best is None or key < (best["max_dihedral"] >= 180.0, best["folds"] > 0, best["rms"]):
                        best = att
                    if att["max_dihedral"] < 180.0 and att["folds"] == 0:
                        done = True
                        break
                if done or n_fitted >= int(dihedral_layouts):
                    break
        if best is None:
            raise MeshTopologyError(f"{mesh.name}: no cube layout of the closed mesh could be fitted "
                                    f"({'; '.join(t['error'] for t in tried if 'error' in t)})")
        labels, linfo, layout, params, pinfo, fit, sign = (best[k] for k in (
            "labels", "linfo", "layout", "params", "pinfo", "fit", "sign"))
        n_constraints, rounds = best["n_constraints"], best["rounds"]
        pts = [np.asarray(q.mesh.vertices, float) for q in params]
        uvs = [np.clip(np.asarray(q.uv, float), 0.0, 1.0) for q in params]
        bar.update(3)

        t = time.perf_counter()
        allp = np.asarray(m.vertices, float)
        diag = float(np.linalg.norm(allp.max(axis=0) - allp.min(axis=0)))
        dists = _union_distances(fit.multipatch, pts, uvs)
        fm = []
        for i, dd in enumerate(dists):
            rp = param_residuals(fit.multipatch.patches[i], pts[i], uvs[i])
            mt = {"n_points": int(len(dd)), "rms_distance": float(np.sqrt(np.mean(dd * dd))),
                  "max_distance": float(dd.max()), "rms_param": float(np.sqrt(np.mean(rp * rp))),
                  "max_param": float(rp.max()), "lambda": float(fit.lambdas[i])}
            for k in ("rms_distance", "max_distance", "rms_param", "max_param"):
                mt[k + "_rel"] = mt[k] / diag
            fm.append(mt)
        dd = np.concatenate(dists)
        total = {"n_points": int(len(dd)), "rms_distance": float(np.sqrt(np.mean(dd * dd))),
                 "max_distance": float(dd.max()), "bbox_diagonal": diag}
        total["rms_distance_rel"] = total["rms_distance"] / diag
        total["max_distance_rel"] = total["max_distance"] / diag
        seams = seam_defects(fit.multipatch, layout.interfaces, samples=samples)
        edges = edge_dihedrals(fit.multipatch, layout.interfaces, samples=samples, orientation=sign)
        folds = face_folds(fit.multipatch, n=61, orientation=sign)
        for mt, fo in zip(fm, folds):
            mt["n_folded_samples"], mt["fold_at"] = fo["n_folded_samples"], fo["at"]
        for e, s in zip(edges, seams):
            e["max_gap"] = float(s["max_gap"])
        seconds["measure"] = time.perf_counter() - t
        bar.update(1)
    seconds["total"] = time.perf_counter() - t0
    info = {"degrees": [p, p], "knots": [r, r], "knots_per_direction_class": best["class_knots"],
            "smoothing": best.get("smoothing", smoothing), "data_scale": float(scale),
            "n_control_per_face": [list(c.shape[:2]) for c in fit.control_points],
            "edge_angle_deg": float(edge_angle), "end_knots": int(end_knots), "reweight_rounds": int(best["reweight"]),
            "crushed_fraction": best["crushed_fraction"], "crushed_area_shares": best["crushed_area_shares"],
            "reweighted_faces": best["reweighted_faces"], "subdivisions": n_sub, "n_vertices_fitted": int(m.n_vertices),
            "n_edge_constraints": n_constraints, "n_unfold_dropped": int(best["n_unfold_dropped"]),
            "n_unfold_raised": int(best.get("n_unfold_raised", 0)), "n_footprint": int(best.get("n_footprint", 0)),
            "footprint_faces": list(best.get("footprint_faces", [])),
            "n_folded_samples": int(sum(fo["n_folded_samples"] for fo in folds)),
            "edge_rounds_samples_over_179deg": rounds,
            "max_edge_gap": max(float(s["max_gap"]) for s in seams),
            "max_edge_gap_rel": max(float(s["max_gap"]) for s in seams) / diag,
            "layout": linfo, "layout_family": best.get("family", "principal"), "layouts_tried": tried, "seam_parameter_mismatch": float(pinfo["seam_parameter_mismatch"]),
            "seconds": {k: round(float(v), 4) for k, v in seconds.items()}}
    return BoxFacesFit(multipatch=fit.multipatch, labels=labels, mesh=m, layout=layout, params=params,
                       face_metrics=fm, total_metrics=total, edges=edges, info=info)


def adapted_class_knots(fit: BoxFacesFit, *, split=1, merge=0, base=None):
    """Interior knots per direction class refined where an earlier fit deviates (local refinement).

    For every direction class of ``fit``'s layout the squared distances of its faces' mesh points
    to the six faces are summed per knot span of the class (each member face contributes its
    points by their ``u`` or ``v``, mirrored where the member runs against the class; a class
    reversed onto itself gets the symmetric sum).  ``merge`` knots are removed first, each the one
    whose two spans hold the least deviation together (greedy), then the ``split`` spans holding
    the most are split at their midpoints.  The knots stay shared along every edge (one vector
    per class), so the faces still close and meet the volume's tensor-product structure.

    Parameters
    ----------
    fit : BoxFacesFit
    split, merge : counts per class (a sequence in the layout's class order,
        :func:`nurbsfit.fit.multipatch.direction_classes`) or one count for every class
    base : interior knots per class to refine (default: ``fit``'s own), e.g. the uniform knots of a
        finer refit on the same layout, refined by the coarser fit's deviation

    Returns
    -------
    list of increasing arrays in (0, 1), one per class (``fit_box_faces(class_knots=...)``)
    """
    from ..fit.multipatch import direction_classes

    classes = direction_classes(fit.layout)
    pts = [np.asarray(q.mesh.vertices, float) for q in fit.params]
    uvs = [np.clip(np.asarray(q.uv, float), 0.0, 1.0) for q in fit.params]
    dists = _union_distances(fit.multipatch, pts, uvs)
    n_split = [int(split)] * len(classes) if np.ndim(split) == 0 else [int(c) for c in split]
    n_merge = [int(merge)] * len(classes) if np.ndim(merge) == 0 else [int(c) for c in merge]
    if len(n_split) != len(classes) or len(n_merge) != len(classes) or min(n_split + n_merge) < 0:
        raise InputError(f"split and merge: one count >= 0 per direction class ({len(classes)}), got "
                         f"{split!r} and {merge!r}", parameter="split")
    out = []
    for c, cls in enumerate(classes):
        i0, d0, r0 = cls["members"][0]
        if base is not None:
            kn = np.concatenate([[0.0], np.sort(np.asarray(base[c], float)), [1.0]])
        else:
            kn = np.unique(np.asarray(fit.multipatch.patches[i0].knots[d0], float))
            if r0:
                kn = np.sort(1.0 - kn)
        e = np.zeros(len(kn) - 1)
        for (i, d, rev) in cls["members"]:
            t = 1.0 - uvs[i][:, d] if rev else uvs[i][:, d]
            e += np.histogram(t, bins=kn, weights=dists[i] ** 2)[0]
        if cls["symmetric"]:
            e = 0.5 * (e + e[::-1])
        top = np.sort(np.argsort(-e, kind="stable")[:n_split[c]])
        new = 0.5 * (kn[top] + kn[top + 1])
        inner, ee = list(kn[1:-1]), list(e)
        for _ in range(n_merge[c]):
            if not inner:
                break
            j = int(np.argmin([ee[k] + ee[k + 1] for k in range(len(inner))]))
            ee[j:j + 2] = [ee[j] + ee[j + 1]]
            del inner[j]
        u = np.sort(np.concatenate([np.asarray(inner, float), new]))
        if cls["symmetric"]:
            u = np.unique(np.round(np.concatenate([u, 1.0 - u]), 12))
        out.append(u)
    return out
