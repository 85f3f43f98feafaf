"""Six boundary faces from a file to a solid and its output files (paper 2).

:func:`load_faces` reads the faces (nurbsfit/1 JSON, G+Smo XML, STEP/IGES with the
``cad`` extra, or a generated ``example:KIND``); :func:`nurbsfit.solid.build_solid`
works on the values; :func:`write_solid_outputs` writes ``volume.json`` (only for a
valid volume), ``volume.vtu``, ``quality.png`` and ``summary.json``;
:func:`solid_from_source` does the three.  See ``docs/design.md``, "Files and
pictures at the edge".

From a closed mesh (:func:`solid_from_mesh`) the faces are fitted first, on two ladders:

* **convexity** (:func:`fit_faces_with_fallback`): while the faces leave a reflex edge,
  fewer knots and a larger edge angle (stiffer faces fold less over the edges);
* **accuracy** (:func:`fit_faces_accurate`): while the boundary deviation misses the aims
  (:data:`DEVIATION_AIMS`, issue 13: RMS <= 0.5 %, max <= 3 % of the bounding-box
  diagonal), the same cube layout fitted again with more knots (:func:`accuracy_rungs`:
  +2, +4, +5, +6, one to a few seconds each on the same layout), at most :data:`MAX_REFITS`
  refits, ending after two knot counts in a row whose every fit folds an edge.
  A rung fitted with paper 1's Eq. 30 weights that folds an edge but meets the aims is fitted again at the same
  knots with the uniform thin-plate weight :data:`REFOLD_SMOOTHING` (0.003): on the duck
  every refined Eq.-30 rung folds the three edges at one cube corner (faces 0, 2, 5, where the
  maps crowd; dihedral 347-359°, more convex-edge rounds do not converge), 0.003 keeps 10 and
  12 knots convex (178.7° / 175.8°) at 0.29 % / 2.66 % and 0.26 % / 2.35 % (the solid valid
  both times); 0.006 is convex too but holds the max at 3.09 % (10) and 0.01 at 3.15-3.2 %.
  On the femur the weight does not unfold (12 knots: 0.003 / 0.006 / 0.02 fold; 11 knots with
  0.003 / 0.01 / 0.02 fold too).  13 knots with Eq. 30 are convex at 0.465 % / 2.75 % where
  12 fold, and the solid is valid, but a +7 rung was measured at 69.8 CPU s for the whole
  command (60 s aim; its improvement stage alone ~45 s wall) with a 3.1° smallest edge
  dihedral (a near-cusp), so it is not on the ladder: the femur keeps 11.  Measured
  before this: the mushroom meets the aims at 12 knots (6: 1.48 % / 5.06 %), the femur came to
  0.54 % / 2.97 % at 11, the duck kept 6 (0.45 % / 3.62 %), the tooth meets them at 6.
  The worst points sit near the cube's corners and edges,
  where the convex-edge constraints cost deviation of order ``tan(edge_angle)`` times one
  control-point spacing and the maps onto the square crowd; more knots shrink both.  A
  refined rung is kept only when its edges stay convex, and the solid is built from the
  best convex rung; when that solid cannot be made valid, from the next one (down to the
  first).  Graded knots at the ends (``fit_box_faces(end_knots=...)``) and the full layout
  search per rung were measured too: one extra knot per end (6 knots) gains no more than two
  uniform knots (femur 0.75 % / 3.47 %, mushroom 0.91 % / 3.66 %, vs 8 knots 0.76 / 3.35 and
  0.90 / 3.49) and folds the duck's edges (8 knots + 1 per end: 347.5°; femur 11 + 1: 359.8°
  at 0.43 % / 2.59 %), two fold all three; the full search costs 60-70 s
  per rung on the duck and the femur (and at 9 knots only the duck's segment layout stays
  convex, 0.34 % / 3.25 %).  The edge angle costs no deviation at these knots (femur and
  mushroom at 11 knots: the same figures at 2°, 3°, 4°).
  ``summary.json`` ``faces_fit.accuracy`` lists every rung (knots, deviation, dihedral,
  seconds, whether it met the aims, the solid's status where one was built, the chosen one).

  **Crushed face maps** (where the femur's deviation sat).  Profiled, a femur refit costs
  1.5-2 CPU s (the constrained solves ~1 s, the deviation measure 0.2 s, the layout and maps
  0.5 s); the first rung's layout search is 12-19 s and the rest of the command the solid.  So
  cheaper rungs would not have bought much; the deviation did not come from the knots
  either: at 11 knots 93 % of the squared deviation lay in the interior of one face (the cap
  holding the femoral head, 1.14 % RMS, every other face <= 0.31 %), whose map puts 44 % of
  its area under 1/10 of its fair share of the square (:func:`nurbsfit.solid.faces.
  _crushed_area_share`; duck and tooth <= 2 % on every face).  On the refits (not the first
  rung's layout search) the maps of such faces (share > :data:`CRUSHED_AREA_LIMIT`) are
  stretch-reweighted, :data:`CRUSHED_REWEIGHT_ROUNDS` rounds, the round with the smallest
  share kept (the mushroom's cap, 0.24, gets worse with every round: its map is kept); the
  other faces and every edge parameter stay, so the edges' convexity is decided as before.
  Femur (Eq. 30 weights, same layout; RMS / max % of the diagonal, smallest dihedral)::

      knots   map as is              crushed cap reweighted
      8       0.76 / 3.35            0.32 / 1.30   5.7°  (near-cusp)
      10      0.60 / 3.24  74°       0.23 / 1.10   74°
      11      0.54 / 2.97  74°       0.20 / 1.10   74°
      12      reflex (358.9°)        reflex

  Every face reweighted (the ``--reweight`` option, 3-20 rounds) folds the femur's edges at 8-11 knots.
  A rung meeting the aims whose smallest edge dihedral is under :data:`NEAR_CUSP_DEG` (10°;
  two faces almost folded onto each other; every first rung here has >= 20°) is kept only
  as a fallback and the climb goes on: the femur ends at 10 knots.  :func:`nurbsfit.solid.
  faces.face_folds` no longer counts a face's four corner samples (S_u x S_v there is the
  cross product of the two edge tangents), which flagged the femur's 10-knot faces as folded
  and cut their validity stage to 20 s.
* **the dihedral family** (the penguin) is refitted once on its own layout, at
  :data:`DIHEDRAL_STEPS` (+6) knots, with the maps reweighted and the folds bridged as in its
  first fit, and with the thin-plate weights of :data:`DIHEDRAL_SMOOTHING` in turn (0.001,
  then 0.003) until one is convex and unfolded (Eq. 30's weights deviate more at finer nets:
  8 knots 2.14 % / 7.36 %, 10 knots 1.87 % / 7.90 %; 0.003: 8 knots folds a face, 10 knots
  1.23 % / 5.02 %, smallest dihedral 16.8°; 0.001: 10 knots 1.03 % / 4.37 %, 53.8°, valid,
  43 CPU s for the whole command; vs 1.98 % / 6.38 % at the first rung).  The weight was the
  duck's (0.003 unfolds its crowded corner); on the bridged flippers it is the bridges'
  stiffness, and a lighter one lets the faces follow the body next to them (every face's
  deviation falls, the bridged faces' most).  The refit's bridges start narrower than the first
  fit's (``solid.faces._UNFOLD_RADII_REFIT``: 6 % of the diagonal, widened to 7 % and 8 % while a
  fold stays): 709 instead of 920 points left out, 0.91 % / 4.72 %, smallest dihedral 53.6°,
  valid, 48.5 CPU s.  The refit's knots (:data:`DIHEDRAL_STEPS`, +6) go to the caps rather than
  the belt's long vertical direction (no class over :data:`DIHEDRAL_MAX_ANISOTROPY` = 2 times the
  median's; the proportional rule put that class at the 3 r + 2 clamp, 32, where the bridged
  flippers, not the resolution, set the sides' deviation): 12/12/24 knots per class instead of
  10/10/32, 0.87 % / 4.39 %, smallest dihedral 42.9°, valid, 45 CPU s for the whole command.
  The aims (0.5 % / 3 %) stay out of reach while the flippers are bridged: at 10 knots the
  left-out points alone are ~1.7-1.8 % RMS (max 4.2-4.4 %) of the two side faces that hold
  them, the kept ones 0.5-0.6 %.  Cube edges along the flippers instead (two of the four cuts
  through them) were measured worse: 2.3-2.4 % / 6.5-8.4 %, a 4° edge or a folded one.
  **Soft bridges** (:data:`DIHEDRAL_BRIDGE_SOFT`, ``solid.faces`` step 9): the points near a
  fold keep a data weight that rises smoothly from 0 at 0.6 of the bridge radius to 1 at it,
  instead of the hard cut; the refit tries them first at each thin-plate weight and the hard
  cut where they leave a fold or a reflex edge: 0.83 % / 4.01 %, smallest dihedral 57.3°,
  valid (366 points at weight 0 instead of 674 left out; the flipper faces 3 / 5 0.87 / 1.16 %
  RMS instead of 1.03 / 1.17).
  **Footprints** (:data:`DIHEDRAL_FOOTPRINT`, ``solid.faces`` step 12): a face folded over a flipper
  is fitted again with the flipper's points at the parameters of the body wall behind them, and keeps
  that fit where it lowers its max deviation by more than it raises its RMS: the right flipper's face
  (4.01 % -> 3.19 % max) takes it, the left one's does not (3.31 % -> 3.32 %): 0.83 % / 3.31 %,
  valid (min coefficient 1.7e-3), ~3 CPU s more.
  A rung that folds a face counts as reflex.  When the solid of the best rung cannot be made
  valid, the next convex rung's is built, and the last of the :data:`MAX_SOLIDS` solids goes to
  the first rung's faces (what the command without the ladder builds).

**Deterministic budgets.**  Every decision of the command is made on counts, never on seconds,
so that a slower or busier machine builds the same solid from the same mesh, only later.
Earlier the ladder's rungs were gated by a CPU-time budget (half of ``--time-budget`` 60 s)
and the validity stage's short tries by wall limits stretched by the load (wall over CPU
seconds, up to 4x); a loaded machine inflates CPU seconds too (a shared core's caches; a
virtual machine's stolen time), so it skipped rungs: the penguin came out 1.98 % / 6.38 %
instead of 0.83 % / 4.01 % at load 6-8, and the duck at load ~5 (2026-12-18 04:47) kept its
first rung, 0.45 % / 3.62 %, its 8-knot refit skipped ("time budget 30 CPU s") where an idle
machine reaches 0.29 % / 2.66 % at 10 knots.  Now:

* the ladder makes at most :data:`MAX_REFITS` (6) refits (``fit_box_faces`` calls, each
  bounded by its own round counts: convex-edge rounds, unfold rounds, reweighting rounds); the
  climbs measured end by their own rules first (duck 4 refits, femur 2, mushroom 4, penguin 1;
  the tooth meets the aims at its first rung);
* at most :data:`MAX_SOLIDS` (3) solids are built from the rungs, the last from the first rung;
* the validity and improvement stages run without time limits (``validity_time_limit=None``,
  ``improve_time_limit=inf``), bounded by their counts: SLSQP iterations per sub-problem,
  divide-and-conquer rounds, improvement rounds (12); folded faces get
  :data:`FOLDED_VALIDITY_WORK`, the fallback initialisations :data:`FALLBACK_VALIDITY_WORK`.

**Dense meshes** (issue 13's sweep: the duck subdivided once took 147 s and came out 0.41 % /
3.76 %): the first rung's layout search passes :data:`REFOLD_SMOOTHING` to
:func:`nurbsfit.solid.fit_box_faces` (``refold_smoothing``): a layout that fits well but whose
Eq.-30 faces fold an edge is fitted again with the thin-plate 0.003 before the next layout, and
when that first rung is the refolded one the accuracy rungs start from its weight (finer Eq.-30
faces fold more).  With the layouts made only when fitted, the data term capped at
``solid.faces.MAX_DATA_POINTS`` points and ``nurbsfit.segment``'s layout fitted only where no
principal layout is convex (``solid.faces`` step 13), the dense duck is 0.24 % / 2.58 % at 10
knots (segment layout), valid, 33 CPU s; the five shared meshes keep their rungs and figures.

The faces-file path (``nurbsfit solid faces.json``, G+Smo XML, STEP / IGES, ``example:KIND``:
:func:`solid_from_source`) runs its validity and improvement stages on the same counts (it had
``build_solid``'s 300 / 120 wall seconds): the G+Smo duck gives the same solid (certified min
coefficient 4.85e-4, net 19 x 13 x 9, the same quality row; ``benchmarks/bench_solid_command.py``).

``tests/test_solid_accuracy.py`` runs the ladder and the solid stages with every clock of the
``time`` module 1000x fast and compares with the real clock: the same rungs and faces, the same
repaired volume (and shows that a limit in seconds would have changed it).
"""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["load_faces", "write_solid_outputs", "solid_from_source", "element_means", "MESH_SUFFIXES",
           "solid_from_mesh",
           "fit_faces_with_fallback", "fallback_ladder", "DEVIATION_AIMS", "meets_aims", "accuracy_rungs",
           "fit_faces_accurate", "REFOLD_SMOOTHING", "CRUSHED_AREA_LIMIT", "CRUSHED_REWEIGHT_ROUNDS", "NEAR_CUSP_DEG",
           "DIHEDRAL_STEPS", "DIHEDRAL_SMOOTHING", "DIHEDRAL_MAX_ANISOTROPY", "DIHEDRAL_BRIDGE_SOFT",
           "DIHEDRAL_FOOTPRINT",
           "MAX_REFITS", "MAX_SOLIDS", "FOLDED_VALIDITY_WORK", "FALLBACK_VALIDITY_WORK"]

#: initialisations tried in turn when the requested one leaves the interior invalid (mesh input)
_INIT_FALLBACK = ("laplace", "coons", "poisson", "elasticity")

#: work limits (``make_valid`` options) of the validity stage for each of those initialisations
#: (they replace 60 wall seconds x the load; penguin's 12/12/24 faces from Laplace: 2 of the 4
#: divide-and-conquer rounds repair 369 invalid elements in 14 sub-problems, 17 CPU s at load ~6)
FALLBACK_VALIDITY_WORK = {"max_rounds": 2}

#: work limits of the validity stage when a fitted face folds over itself (no valid volume possible
#: on the fold; a few flagged samples next to a corner may still give one: the mushroom's 12-knot
#: faces, 224 invalid elements repaired in 6 sub-problems / 110 SLSQP iterations); they replace 20
#: wall seconds x the load
FOLDED_VALIDITY_WORK = {"max_rounds": 1, "max_iterations": 100}

#: refits of the accuracy ladder at most (``fit_box_faces`` calls after the first rung)
MAX_REFITS = 6

#: solids built at most from the ladder's rungs (best first; the last try goes to the first rung)
MAX_SOLIDS = 3

#: file types read as a closed triangulation (the faces are fitted first: ``fit_box_faces``)
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off")


def load_faces(source):
    """Six boundary faces from a file or a generated example.

    Parameters
    ----------
    source : str or os.PathLike, or faces
        A ``nurbsfit/1`` JSON multipatch or volume (``.json``), a G+Smo XML file
        (``.xml``), a STEP/IGES file of six faces (``cad`` extra), ``"example:KIND"``
        (optionally ``"example:KIND:N"`` with N control points per direction) for
        :func:`nurbsfit.examples.deformed_box`, or a MultiPatch / sequence of surfaces
        (returned as is).  A volume gives its six boundary surfaces.

    Returns
    -------
    MultiPatch or list of six surfaces
    """
    if not isinstance(source, (str, os.PathLike)):
        return source
    s = str(source)
    if s.startswith("example:"):
        from ..examples.boxes import BOX_KINDS, deformed_box

        parts = s.split(":")
        kind = parts[1] if len(parts) > 1 else ""
        if kind not in BOX_KINDS:
            raise InputError(f"unknown example {s!r}; use example:KIND with KIND one of {', '.join(BOX_KINDS)} "
                             "(optionally example:KIND:N for N control points per direction)", parameter="source")
        kw = {}
        if len(parts) > 2:
            try:
                kw["n_control"] = int(parts[2])
            except ValueError:
                raise InputError(f"example {s!r}: the resolution after the second ':' must be an integer",
                                 parameter="source") from None
        return deformed_box(kind, **kw)
    path = Path(s)
    if not path.exists():
        raise InputError(f"input '{path}' does not exist; give a nurbsfit/1 .json, a G+Smo .xml or example:KIND",
                         parameter="source")
    suffix = path.suffix.lower()
    if suffix == ".json":
        from ..spline.io import read_nurbsfit

        obj = read_nurbsfit(path)
    elif suffix in (".xml", ".step", ".stp", ".iges", ".igs"):
        from ..io import read_any  # G+Smo XML; STEP/IGES with the 'cad' extra

        obj = read_any(path)
    else:
        raise InputError(f"input '{path}': unknown file type '{suffix}'; expected .json (nurbsfit/1), .xml "
                         "(G+Smo) or .step/.iges (six faces)", parameter="source")
    kind = getattr(obj, "_kind", None)
    if kind == "volume":  # a volume: its six boundary surfaces
        from ..solid.boundary import SIDES

        return [obj.boundary(side) for side in SIDES]
    if kind != "multipatch":
        raise InputError(f"input '{path}' holds a {kind or type(obj).__name__}, expected six boundary surfaces "
                         "(a multipatch) or a volume", parameter="source")
    return obj


def element_means(metrics: dict) -> dict:
    """Per-element cell data from per-Gauss-point metrics: min det J, means of the others.

    Parameters
    ----------
    metrics : dict of (n_el_u, n_el_v, n_el_w, ...) arrays ``det_j``, ``condition``, ``oddy``,
        ``orthogonality`` (see :func:`nurbsfit.solid.quality_metrics`)

    Returns
    -------
    dict of (n_el_u, n_el_v, n_el_w) arrays ``det_j_min``, ``condition``, ``oddy``,
    ``orthogonality`` (the means over the Gauss points where det J > 0; NaN where none)
    """
    out = {}
    det = metrics["det_j"]
    sh = det.shape[:3]
    out["det_j_min"] = det.reshape(sh + (-1,)).min(axis=-1)
    for k in ("condition", "oddy", "orthogonality"):
        v = np.where(det > 0, metrics[k], np.nan).reshape(sh + (-1,))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out[k] = np.nanmean(v, axis=-1)
    return out


def write_solid_outputs(result, outdir, *, samples: int = 2, extra_files=()) -> list:
    """Write ``summary.json`` and, for a valid result, ``volume.json``, ``volume.vtu`` and ``quality.png``.

    An invalid result gets ``summary.json`` (saying so), ``quality.png`` and a
    ``volume.vtu`` of the best attempt for inspection, but never ``volume.json``.
    Without matplotlib ``quality.png`` is skipped with one warning.

    Parameters
    ----------
    result : SolidResult of :func:`nurbsfit.solid.build_solid`
    outdir : folder (created with the first file)
    samples : int, VTU sample points per element edge
    extra_files : paths already written to ``outdir`` by the caller (listed in ``files``)

    Returns
    -------
    list of written paths
    """
    from .._atomic import write_json
    from ..io.vtk import write_volume_vtu
    from ..report import quality_png
    from ..spline.io import write_nurbsfit
    from ._common import Pictures

    out = Path(outdir)
    written = []
    t, c = time.perf_counter(), time.process_time()
    vol = result.volume if result.success else result.initial
    if result.success:
        written.append(write_nurbsfit(vol, out / "volume.json"))
    stage = "improved" if result.improved is not None else ("valid" if result.success else "initial")
    m = result.metrics.get(stage)
    if m is None:
        from ..solid.quality import quality_metrics

        m = quality_metrics(vol)
    written.append(write_volume_vtu(vol, out / "volume.vtu", cell_data=element_means(m), samples=samples))
    shown = {k: v for k, v in result.metrics.items()
             if not (k == "valid" and result.valid is result.initial)}  # the same volume once
    with Pictures() as pics:
        png = pics.draw(quality_png, shown, out / "quality.png")
        if png is not None:
            written.append(png)
        summary = dict(result.summary)
        secs = dict(summary.get("seconds", {}))
        secs["outputs"] = round(time.perf_counter() - t, 4)
        summary["seconds"] = secs
        if "cpu_seconds" in summary:
            summary["cpu_seconds"] = dict(summary["cpu_seconds"], outputs=round(time.process_time() - c, 4))
        summary["files"] = [Path(p).name for p in extra_files] + [p.name for p in written] + ["summary.json"]
        written.append(write_json(out / "summary.json", summary))
    return written


def solid_from_source(source, outdir, *, samples: int = 2, check_iga: bool = False, iga_levels: int = 3,
                      **options):
    """Load the faces (:func:`load_faces`), build the solid and write its outputs.

    Parameters
    ----------
    source : anything :func:`load_faces` accepts
    outdir : folder of the outputs
    samples : int, see :func:`write_solid_outputs`
    check_iga : also run :func:`nurbsfit.solid.iga.poisson_convergence` on the valid volume
        (extra ``iga``, refused up front without it) and put it in the summary as ``iga``
    iga_levels : its refinement levels
    **options : keyword options of :func:`nurbsfit.solid.build_solid`; the validity and
        improvement stages run without time limits unless given (``validity_time_limit=None``,
        ``improve_time_limit=inf``): their work is bounded by counts (SLSQP iterations,
        divide-and-conquer rounds, improvement rounds), as on the mesh path, so a slower or
        busier machine builds the same solid from the same faces, only later

    Returns
    -------
    (SolidResult, list of written paths)
    """
    from ..solid import build_solid

    options = dict(options)
    options.setdefault("validity_time_limit", None)
    options.setdefault("improve_time_limit", float("inf"))
    if check_iga:
        from ..solid.iga import require_nutils

        require_nutils("check_iga")
    t = time.perf_counter()
    faces = load_faces(source)
    t_load = time.perf_counter() - t
    name = str(source) if isinstance(source, (str, os.PathLike)) else None
    result = build_solid(faces, name=name, **options)
    secs = result.summary.setdefault("seconds", {})
    secs["faces"] = round(float(secs.get("faces", 0.0)) + t_load, 4)  # reading belongs to the faces stage
    if check_iga:
        _check_iga(result, iga_levels)
    return result, write_solid_outputs(result, outdir, samples=samples)


def _check_iga(result, iga_levels: int) -> None:
    """Poisson convergence rates on the valid volume into ``summary["iga"]`` (or why not)."""
    secs = result.summary.setdefault("seconds", {})
    if result.success:
        from ..solid.iga import poisson_convergence

        t, c = time.perf_counter(), time.process_time()
        result.summary["iga"] = poisson_convergence(result.volume, levels=iga_levels)  # nutils log off
        secs["iga"] = round(time.perf_counter() - t, 4)
        if "cpu_seconds" in result.summary:
            result.summary["cpu_seconds"]["iga"] = round(time.process_time() - c, 4)
    else:
        result.summary["iga"] = {"skipped": "no valid volume"}


def _first(value):
    return int(value) if isinstance(value, (int, np.integer)) else int(list(value)[0])


def fallback_ladder(knots, edge_angle: float) -> list:
    """The (knots, edge_angle) rungs tried in turn while the fitted faces leave a reflex edge.

    Fewer knots make stiffer faces that fold less over the edges, a larger edge angle
    tilts them further below the tangent plane; each costs boundary deviation, so the
    requested settings come first.  Rungs: as given; knots - 2 (at least 3) with the
    edge angle doubled (at most 12°); 3 knots with 8° (at least the given angle).
    """
    r, a = _first(knots), float(edge_angle)
    rungs = [(r, a), (max(3, r - 2), min(12.0, 2.0 * a) if a > 0 else 4.0), (min(r, 3), max(a, 8.0))]
    out = []
    for rung in rungs:
        if rung not in out:
            out.append(rung)
    return out


def fit_faces_with_fallback(mesh, *, degrees=(2, 2), knots=(6, 6), edge_angle: float = 4.0, smoothing="paper",
                            quiet: bool = True, fallback: bool = True, **options):
    """:func:`nurbsfit.solid.fit_box_faces` down the :func:`fallback_ladder` until no edge is reflex.

    Parameters
    ----------
    mesh : TriMesh;  degrees, knots, edge_angle, smoothing, **options : of ``fit_box_faces``
    fallback : False: only the given settings

    Returns
    -------
    (BoxFacesFit, list of dict per rung tried: ``knots``, ``edge_angle_deg``,
    ``max_edge_dihedral_deg``, ``rms_distance_rel``, ``max_distance_rel``, ``seconds``,
    ``chosen``) -- the first fit without a reflex edge, else the first one (the requested
    settings).
    """
    from ..solid.faces import fit_box_faces

    rungs = fallback_ladder(knots, edge_angle) if fallback else [(_first(knots), float(edge_angle))]
    tried, fits = [], []
    for r, a in rungs:
        t = time.perf_counter()
        f = fit_box_faces(mesh, degrees=degrees, knots=r, edge_angle=a, smoothing=smoothing, quiet=quiet, **options)
        s = f.summary()
        tried.append({"knots": r, "edge_angle_deg": a, "max_edge_dihedral_deg": float(s["max_edge_dihedral_deg"]),
                      "min_edge_dihedral_deg": float(s["min_edge_dihedral_deg"]),
                      "rms_distance_rel": float(s["total"]["rms_distance_rel"]),
                      "max_distance_rel": float(s["total"]["max_distance_rel"]),
                      "seconds": round(time.perf_counter() - t, 3), "chosen": False})
        fits.append(f)
        if s["max_edge_dihedral_deg"] < 180.0:
            break
    # none convex: the requested settings (every reflex edge defeats the solid alike; the
    # first rung has the smallest deviation)
    k = next((i for i, e in enumerate(tried) if e["max_edge_dihedral_deg"] < 180.0), 0)
    tried[k]["chosen"] = True
    return fits[k], tried


def _build_with_init_fallback(fit, path, quiet, fallback, options):
    """``build_solid`` on fitted faces, then the other initialisations where it stays invalid.

    A face folded over itself (:func:`nurbsfit.solid.faces.face_folds`) leaves det J <= 0 on
    it whatever the interior, so the validity stage gets a short try only
    (:data:`FOLDED_VALIDITY_WORK`). Faces that admit a valid volume (no reflex edge, no fold)
    whose interior the validity stage could not repair from the requested initialisation are
    built again from the others in turn (the penguin: elasticity and Poisson stall at -0.03 /
    -0.06, Laplace and Coons are valid), each with :data:`FALLBACK_VALIDITY_WORK`.

    The stages run without time limits (``validity_time_limit=None``, ``improve_time_limit=inf``
    unless ``options`` give them): their work is bounded by counts (SLSQP iterations,
    divide-and-conquer rounds, improvement rounds), so a slower or busier machine builds the
    same solid, only later.

    Returns
    -------
    (SolidResult, list of dict per initialisation tried after the first; empty if none)
    """
    from ..solid import build_solid

    folded = bool(fit.info.get("n_folded_samples", 0))
    options = dict(options)
    options.setdefault("validity_time_limit", None)
    options.setdefault("improve_time_limit", float("inf"))
    if folded and "validity_options" not in options:
        options["validity_options"] = dict(FOLDED_VALIDITY_WORK)
    t_build = time.perf_counter()
    result = build_solid(fit.multipatch, name=str(path), quiet=quiet, **options)
    tried_inits = []
    if fallback and not result.success and not folded and fit.summary()["max_edge_dihedral_deg"] < 180.0:
        used = options.get("init", "elasticity")
        att = result.summary.get("attempted", {})
        tried_inits.append({"init": used, "success": False, "min_bezier_coefficient": att.get("min_bezier_coefficient"),
                            "seconds": round(time.perf_counter() - t_build, 3)})
        work = dict(FALLBACK_VALIDITY_WORK, **(options.get("validity_options") or {}))
        for init in _INIT_FALLBACK:
            if init == used:
                continue
            t2 = time.perf_counter()
            r2 = build_solid(fit.multipatch, name=str(path), quiet=quiet,
                             **dict(options, init=init, validity_options=work))
            tried_inits.append({"init": init, "success": bool(r2.success),
                                "seconds": round(time.perf_counter() - t2, 3)})
            if r2.success:
                result = r2
                break
    return result, tried_inits


def solid_from_mesh(path, outdir, *, degrees=(2, 2), knots=(6, 6), edge_angle: float = 4.0, smoothing="paper",
                    samples: int = 2, quiet: bool = True, fallback: bool = True, check_iga: bool = False,
                    iga_levels: int = 3, reweight: int = 0, accuracy: bool = True, max_refits: int | None = None,
                    max_solids: int | None = None, weld_tol: float = 1e-9, **options):
    """A solid from a closed triangulation: faces (:func:`nurbsfit.solid.fit_box_faces`), solid, outputs.

    Writes ``faces.json`` (the six fitted faces, nurbsfit/1 multipatch) and everything
    :func:`write_solid_outputs` writes; ``summary.json`` gets ``faces_fit`` (per-face and
    total deviation from the mesh, relative to the bounding-box diagonal, and the
    per-edge dihedral report) and ``seconds.fit_faces``.

    Parameters
    ----------
    path : mesh file (.stl, .obj, .ply, .off), closed, genus 0
    outdir : folder of the outputs
    degrees, knots, edge_angle, smoothing, reweight : of :func:`nurbsfit.solid.fit_box_faces`
    fallback : while the faces leave a reflex edge, fit again with fewer knots / a larger
        edge angle (:func:`fit_faces_with_fallback`; ``summary.json`` ``faces_fit.fallback``);
        and when faces without a reflex edge or a fold still give no valid volume, build it
        again from the other initialisations in turn (``summary.json`` ``init_fallback``)
    accuracy : while the deviation misses :data:`DEVIATION_AIMS`, fit again with more knots
        (:func:`fit_faces_accurate`; ``summary.json`` ``faces_fit.accuracy``); the solid is
        built from the best convex rung, and from the next one where it cannot be made valid
    max_refits : refits of the accuracy ladder at most (default :data:`MAX_REFITS`)
    max_solids : solids built at most, from the rungs best first while the last one stays
        invalid and the next rung is convex; the last of them from the first rung (default
        :data:`MAX_SOLIDS`).  Counts, not seconds: the same solid on any machine at any load
    samples : VTU sample points per element edge
    check_iga, iga_levels : as for :func:`solid_from_source`
    weld_tol : float, :func:`nurbsfit.mesh.read_mesh`'s (``--weld-tol``)
    **options : of :func:`nurbsfit.solid.build_solid`

    Returns
    -------
    (SolidResult, BoxFacesFit, list of written paths)
    """
    if check_iga:
        from ..solid.iga import require_nutils

        require_nutils("check_iga")
    from ..mesh import read_mesh
    from ..spline.io import write_nurbsfit

    max_solids = MAX_SOLIDS if max_solids is None else max(int(max_solids), 1)
    t, c_start = time.perf_counter(), time.process_time()
    mesh = read_mesh(path, weld_tol=weld_tol)
    from ..mesh import require_welded

    require_welded(mesh, weld_tol=weld_tol)  # an unwelded file: which weld tolerance joins it, not "3512 components"
    from ..mesh.repair import clean_scan

    mesh, fixed, _ = clean_scan(mesh)  # scanner debris dropped, missing facets closed: counted
    fits, rungs, ladder = fit_faces_accurate(mesh, degrees=degrees, knots=knots, edge_angle=edge_angle,
                                             smoothing=smoothing, quiet=quiet, fallback=fallback, accuracy=accuracy,
                                             max_refits=max_refits, reweight=reweight)
    t_faces, c_faces = time.perf_counter() - t, time.process_time() - c_start
    t_solid = 0.0
    order = list(range(len(fits)))
    k0 = next((i for i, e in enumerate(rungs) if e.get("rung") == 0), 0)   # the first rung's fit
    n_built = 0
    while order:
        k = order.pop(0)
        fit = fits[k]
        ts = time.perf_counter()
        result, tried_inits = _build_with_init_fallback(fit, path, quiet, fallback, options)
        n_built += 1
        t_solid += time.perf_counter() - ts
        rungs[k]["solid"] = result.summary.get("status")
        if result.success or not order or rungs[order[0]].get("max_edge_dihedral_deg", 360.0) >= 180.0:
            break
        if n_built >= max_solids:
            break
        if n_built == max_solids - 1:
            # one solid left: the first rung's faces get it (what the command without the
            # accuracy ladder would build), the other rungs not
            order = [k0] if k0 in order else []
    for e in rungs:
        e["chosen"] = False
    rungs[k]["chosen"] = True
    s = result.summary
    if tried_inits:
        s["init_fallback"] = tried_inits
    s["faces_fit"] = fit.summary()
    s["faces_fit"]["fallback"] = ladder
    s["faces_fit"]["accuracy"] = rungs
    s["faces_fit"]["aims"] = dict(DEVIATION_AIMS)
    s["faces_fit"]["meets_aims"] = bool(rungs[k].get("meets_aims"))
    s["faces_fit"].update(fixed)
    s.setdefault("seconds", {})["fit_faces"] = round(t_faces, 4)
    if "cpu_seconds" in s:
        s["cpu_seconds"]["fit_faces"] = round(c_faces, 4)
    if k:
        s["seconds"]["solids_tried"] = round(t_solid, 4)
    if check_iga:
        _check_iga(result, iga_levels)
    faces_path = write_nurbsfit(fit.multipatch, Path(outdir) / "faces.json")
    written = write_solid_outputs(result, outdir, samples=samples, extra_files=[faces_path])
    return result, fit, [faces_path] + written


#: thin-plate weights of the refit of an accuracy rung that folds an edge (duck, 10 knots:
#: paper 1 Eq. 30 folds at 358.8°, 0.003 is convex at 178.7° with 0.29 % / 2.66 %)
REFOLD_SMOOTHING = (0.003,)

#: a face map that leaves more than this share of the face's 3-D area under 1/10 of its fair
#: parameter area is "crushed" (solid.faces._crushed_area_share; femur's head cap 0.44, mushroom's
#: cap 0.24, duck and tooth <= 0.02 on every face)
CRUSHED_AREA_LIMIT = 0.1

#: rounds of stretch reweighting of a crushed face's map on the accuracy rungs (the best round kept)
CRUSHED_REWEIGHT_ROUNDS = 2

#: an edge whose smallest dihedral is under this many degrees is a near-cusp: the two faces almost
#: fold onto each other there (no scanned shape here has such a ridge; the rung-0 fits have >= 20°)
NEAR_CUSP_DEG = 10.0

#: thin-plate weights of the refit of a "dihedral" layout, tried in turn until one is convex and
#: unfolded (penguin, 10 knots, same layout and bridges: 0.003 1.23 % / 5.02 %, smallest dihedral
#: 16.8°; 0.0015 1.12 / 4.40, 56.1°; 0.001 1.03 / 4.37, 53.8°; 0.0005 folds an edge, 358.3°;
#: 0.0002 1.80 / 7.55, a face folded)
DIHEDRAL_SMOOTHING = (0.001, 0.003)

#: extra knots of the refits of a "dihedral" layout (solid.faces step 9; one refit: each costs
#: 5-18 CPU s with its unfold rounds, penguin), with no direction class over
#: DIHEDRAL_MAX_ANISOTROPY times the median's knots: penguin, thin-plate 0.001, classes
#: (caps' two directions, the belt's vertical one) 10/10/32 (+4: the vertical class at the 3 r + 2
#: clamp) 0.91 % / 4.72 %; 13/13/32 0.86 / 4.09; 13/13/26 (+7, at most 2x) 0.87 / 4.10, smallest
#: dihedral 62° (the sides' deviation is the bridged flippers', not their vertical resolution:
#: 10/10/26 gives 0.92 / 4.69; the bottom cap with the feet, 1151 points on 13 x 13 control
#: points, gains: 1.00 -> 0.90 % RMS), but its solid (net 17 x 30 x 17) takes 71 CPU s for the
#: whole command (validity 21 s, improvement 25 s; min coefficient 8e-5); 12/12/24 (+6, at most
#: 2x; net 15 x 27 x 15): 0.87 / 4.39, smallest dihedral 42.9°, valid, 45 CPU s; 15/15/24 0.86 / 4.13;
#: 12/12/21 (at most 1.75x) 0.87 / 4.06, 58.3°, valid, but 54 CPU s (validity 27 s instead of 12);
#: 12/12/18 (1.5x) 0.96 / 5.35; at 12/12/24 the fixed 8 % bridges leave an edge reflex (358.6°)
DIHEDRAL_STEPS = (6,)

#: (see DIHEDRAL_STEPS)
DIHEDRAL_MAX_ANISOTROPY = 2.0

#: soft fold bridges of the "dihedral" refit (solid.faces ``unfold_soft``): a point's data weight is 0
#: within this fraction of the bridge radius of a fold core and rises smoothly (smoothstep) to 1 at the
#: radius, instead of the hard cut (0 inside, 1 outside); None: the hard cut only
DIHEDRAL_BRIDGE_SOFT = 0.6

#: footprints of the folded faces of the "dihedral" refit (solid.faces ``footprint``, step 12): a face
#: folded over a flipper is fitted again with the flipper's points at the parameters of the body wall
#: behind them, kept where that lowers its max deviation by more than it raises its RMS (penguin:
#: 0.83 % / 4.01 % -> 0.83 % / 3.31 %, the right flipper's face 4.01 -> 3.19 %; solid valid)
DIHEDRAL_FOOTPRINT = True

#: boundary deviation aims of issue 13, relative to the bounding-box diagonal
DEVIATION_AIMS = {"rms": 0.005, "max": 0.03}


def meets_aims(entry: dict, aims=None) -> bool:
    """Whether a faces rung (``rms_distance_rel``, ``max_distance_rel``) meets the deviation aims.

    Parameters
    ----------
    entry : dict with ``rms_distance_rel`` and ``max_distance_rel`` (fractions of the diagonal)
    aims : dict ``rms``, ``max`` (default :data:`DEVIATION_AIMS`)
    """
    a = DEVIATION_AIMS if aims is None else aims
    return bool(entry["rms_distance_rel"] <= a["rms"] and entry["max_distance_rel"] <= a["max"])


def accuracy_rungs(knots, steps=(2, 4, 5, 6)) -> list:
    """Knot counts of the accuracy ladder: the given one, then ``knots + step`` per step (rising)."""
    r = _first(knots)
    out = [r]
    for st in steps:
        if r + int(st) not in out and int(st) > 0:
            out.append(r + int(st))
    return out


def _rung_entry(f, rung, knots, edge_angle, smoothing, t, aims) -> dict:
    """The ``faces_fit.accuracy`` entry of a refitted rung (``t``: its start, perf_counter)."""
    s = f.summary()
    e = {"rung": rung, "knots": knots, "end_knots": 0, "edge_angle_deg": edge_angle, "smoothing": smoothing,
         "reweighted_faces": list(f.info.get("reweighted_faces", [])),
         "rms_distance_rel": float(s["total"]["rms_distance_rel"]),
         "max_distance_rel": float(s["total"]["max_distance_rel"]),
         "max_edge_dihedral_deg": float(s["max_edge_dihedral_deg"]),
         "min_edge_dihedral_deg": float(s["min_edge_dihedral_deg"]),
         "seconds": round(time.perf_counter() - t, 3)}
    e["meets_aims"] = meets_aims(e, aims)
    return e


def _near_cusp(entry) -> bool:
    """Whether a faces rung's smallest edge dihedral is under :data:`NEAR_CUSP_DEG` (faces almost folded)."""
    return float(entry.get("min_edge_dihedral_deg", 180.0)) < NEAR_CUSP_DEG


def _rung_score(entry, aims):
    """Sort key of a faces rung: convex first, then meeting the aims, then no near-cusp edge, then
    the worse of the two deviation ratios."""
    a = DEVIATION_AIMS if aims is None else aims
    ratio = max(entry["rms_distance_rel"] / a["rms"], entry["max_distance_rel"] / a["max"])
    bad = entry["max_edge_dihedral_deg"] >= 180.0 or bool(entry.get("folds", 0))
    return (bad, not meets_aims(entry, a), _near_cusp(entry), ratio)


def fit_faces_accurate(mesh, *, degrees=(2, 2), knots=(6, 6), edge_angle: float = 4.0, smoothing="paper",
                       quiet: bool = True, fallback: bool = True, accuracy: bool = True, aims=None,
                       steps=(2, 4, 5, 6), max_refits: int | None = None, max_reflex: int = 2,
                       refold_smoothing=REFOLD_SMOOTHING, dihedral_steps=None, dihedral_smoothing=None,
                       dihedral_soft="default", dihedral_footprint=None, **options):
    """Faces on the convexity ladder, then refitted with more knots while the deviation misses the aims.

    The first rung is :func:`fit_faces_with_fallback`; while its deviation misses ``aims``
    (and it is convex), the same cube layout (axis, corner angle, phase of the first fit) is
    fitted again with :func:`accuracy_rungs` knots, stopping at the first rung that is
    convex and meets the aims, after ``max_reflex`` reflex rungs in a row (finer faces
    fold more, not less), or once ``max_refits`` refits are made (a count of
    :func:`nurbsfit.solid.fit_box_faces` calls, each bounded by its own round counts: the
    rungs tried do not depend on the machine's speed or load; module docstring,
    "Deterministic budgets").
    On the refits the maps of crushed faces are reweighted (module docstring); a rung
    meeting the aims with a near-cusp edge (:data:`NEAR_CUSP_DEG`) does not end the climb.
    A first rung of the "dihedral" family is refitted at ``dihedral_steps`` more knots, soft
    fold bridges first (:data:`DIHEDRAL_BRIDGE_SOFT`), the hard cut where they leave a fold or a
    reflex edge.

    Parameters
    ----------
    mesh : TriMesh;  degrees, knots, edge_angle, smoothing, fallback, **options : of
        :func:`fit_faces_with_fallback`
    accuracy : False: the first rung only
    aims : dict ``rms``, ``max`` (default :data:`DEVIATION_AIMS`)
    steps : extra knots per accuracy rung
    max_refits : refits (``fit_box_faces`` calls after the first rung) at most (default
        :data:`MAX_REFITS`); the rungs past it are recorded as skipped
    max_reflex : knot counts in a row whose every fit folds an edge that end the climb
    dihedral_soft : ``unfold_soft`` of those refits (default :data:`DIHEDRAL_BRIDGE_SOFT`; None: the
        hard cut only)
    dihedral_footprint : ``footprint`` of those refits (default :data:`DIHEDRAL_FOOTPRINT`)
    dihedral_steps : extra knots of the refits of a "dihedral"-family first rung (default
        :data:`DIHEDRAL_STEPS`), each fitted with the ``dihedral_smoothing`` weights in turn
        (default :data:`DIHEDRAL_SMOOTHING`) until one is convex and unfolded
    refold_smoothing : thin-plate weights (numbers) tried in turn, at the same knots, when a
        rung fitted with ``smoothing="paper"`` folds an edge but meets the aims (the refit
        costs deviation, so a rung that misses anyway would only spend a refit; the
        femur's 12, 0.53 % / 2.68 %, is not refitted); empty: none

    Returns
    -------
    (list of BoxFacesFit, list of dict per rung, list of dict of the convexity ladder) -- the
    fits and their rung entries sorted best first (convex, meeting the aims, smaller
    deviation ratio); each entry has ``knots``, ``end_knots``, ``edge_angle_deg``, ``smoothing``,
    ``rms_distance_rel``, ``max_distance_rel``, ``max_edge_dihedral_deg``, ``meets_aims``,
    ``seconds``, ``rung`` (order tried).
    """
    from ..solid.faces import fit_box_faces

    dihedral_steps = DIHEDRAL_STEPS if dihedral_steps is None else dihedral_steps
    dihedral_smoothing = DIHEDRAL_SMOOTHING if dihedral_smoothing is None else dihedral_smoothing
    dihedral_soft = DIHEDRAL_BRIDGE_SOFT if isinstance(dihedral_soft, str) and dihedral_soft == "default" \
        else dihedral_soft
    dihedral_footprint = DIHEDRAL_FOOTPRINT if dihedral_footprint is None else bool(dihedral_footprint)
    max_refits = MAX_REFITS if max_refits is None else int(max_refits)
    t0 = time.perf_counter()
    # the first rung's layout search refits a well-fitting layout whose Eq.-30 faces fold an edge
    # with the same stiffer weights before it moves on to the next layout (fit_box_faces
    # ``refold_smoothing``; the dense duck: every layout's Eq.-30 faces fold at its crowded corner)
    first, ladder = fit_faces_with_fallback(mesh, degrees=degrees, knots=knots, edge_angle=edge_angle,
                                            smoothing=smoothing, quiet=quiet, fallback=fallback,
                                            **dict(options, refold_smoothing=tuple(refold_smoothing)
                                                   if smoothing == "paper" else ()))
    chosen = next(e for e in ladder if e["chosen"])
    entries = [{"rung": 0, "knots": chosen["knots"], "end_knots": 0, "edge_angle_deg": chosen["edge_angle_deg"],
                "smoothing": first.info.get("smoothing", smoothing),
                "rms_distance_rel": chosen["rms_distance_rel"], "max_distance_rel": chosen["max_distance_rel"],
                "max_edge_dihedral_deg": chosen["max_edge_dihedral_deg"],
                "min_edge_dihedral_deg": chosen["min_edge_dihedral_deg"],
                "seconds": round(time.perf_counter() - t0, 3)}]
    entries[0]["meets_aims"] = meets_aims(entries[0], aims)
    fits = [first]
    lay = first.info["layout"]
    n_refits = 0
    n_reflex = 0
    # a layout of the dihedral family (solid.faces: ray poles, cuts on convex level lines,
    # reweighted maps, folds bridged) cannot be refitted by axis / corner angle / phase, and
    # more knots fold it more: such faces stay at their first rung
    refit = first.info.get("layout_family", "principal") != "dihedral"
    # faces whose map crushes part of them (the femur's head) get their maps spread on the refits
    # (solid.faces._stretch_reweight, only those faces, the best round kept): with the shared edge
    # parameters fixed, the edges' convexity is decided as before and the data reach the control points
    ropts = dict(options)
    if not options.get("reweight") and max(first.info.get("crushed_area_shares") or [0.0]) > CRUSHED_AREA_LIMIT:
        ropts.update(reweight=CRUSHED_REWEIGHT_ROUNDS, reweight_crushed=CRUSHED_AREA_LIMIT)
    if not refit:
        entries[0]["folds"] = int(first.info.get("n_folded_samples", 0))

    def try_rung(r, w, opts, folds=False):
        """Fit the faces at knots ``r`` and thin-plate weight ``w`` on the first rung's layout, record the
        rung; None (recorded as skipped) once ``max_refits`` refits are made (a count, not seconds:
        the same rungs on any machine at any load).  ``folds``: record the folded samples too (the
        dihedral family)."""
        nonlocal n_refits
        if n_refits >= max_refits:
            entries.append({"rung": len(entries), "knots": r, "smoothing": w,
                            "skipped": f"refit budget: {max_refits} refit(s) made"})
            return None
        n_refits += 1
        t = time.perf_counter()
        f = fit_box_faces(mesh, degrees=degrees, knots=r, edge_angle=chosen["edge_angle_deg"], smoothing=w,
                          quiet=quiet, axis=lay["axis"], corner_angle=lay.get("corner_angle_deg"),
                          phase=lay.get("phase"), **opts)
        e = _rung_entry(f, len(entries), r, chosen["edge_angle_deg"], w, t, aims)
        if folds:
            e["folds"] = int(f.info.get("n_folded_samples", 0))
        entries.append(e)
        fits.append(f)
        return e

    if accuracy and not refit and not entries[0]["meets_aims"] and entries[0]["max_edge_dihedral_deg"] < 180.0 \
            and not entries[0]["folds"]:
        # the dihedral family refitted on its own layout (same axis, corner turn, caps on the same
        # level lines, cuts, ray poles), its maps reweighted and its folds bridged as in the first
        # fit, at DIHEDRAL_STEPS more knots with the thin-plate weights of ``dihedral_smoothing``
        # (Eq. 30's weights fold or deviate more at finer nets); a rung that folds a face counts
        # as reflex (a folded face defeats the solid alike)
        from ..solid.faces import _UNFOLD_RADII_REFIT

        # the bridges start narrower than the first fit's and widen while a fold stays
        dopts = dict(options, cap_fraction="dihedral", cuts="dihedral", poles="ray",
                     reweight=options.get("reweight") or "auto", unfold=len(_UNFOLD_RADII_REFIT),
                     unfold_radius=_UNFOLD_RADII_REFIT, max_anisotropy=DIHEDRAL_MAX_ANISOTROPY,
                     footprint=dihedral_footprint)
        # soft bridges (DIHEDRAL_BRIDGE_SOFT) first, the hard cut where they leave a fold or a reflex edge
        tries = [(w, soft) for w in dihedral_smoothing
                 for soft in ((dihedral_soft, None) if dihedral_soft is not None else (None,))]
        for r in accuracy_rungs(chosen["knots"], dihedral_steps)[1:]:
            done_r = False
            for w, soft in tries:
                e = try_rung(r, w, dict(dopts, unfold_soft=soft), folds=True)
                if e is None:
                    done_r = True
                    break
                e["bridge_soft"] = soft
                if e["max_edge_dihedral_deg"] < 180.0 and not e["folds"]:
                    done_r = e["meets_aims"] and not _near_cusp(e)
                    break
            if done_r:
                break
    if accuracy and refit and not entries[0]["meets_aims"] and entries[0]["max_edge_dihedral_deg"] < 180.0:
        stop = False
        for r in accuracy_rungs(chosen["knots"], steps)[1:]:
            # a rung that folds an edge but meets the aims is fitted again with the thin-plate
            # weights of ``refold_smoothing`` (stiffer faces over the crowded corner), same knots
            tries = [smoothing] + ([w for w in refold_smoothing if w != smoothing] if smoothing == "paper" else [])
            if smoothing == "paper" and entries[0]["smoothing"] != "paper":
                # the first rung's Eq.-30 faces folded and its refold weight unfolded them: finer
                # Eq.-30 faces fold more, so the refits start from that weight
                tries = [entries[0]["smoothing"]] + [w for w in refold_smoothing if w != entries[0]["smoothing"]]
            folded = True
            for w in tries:
                e = try_rung(r, w, ropts)
                if e is None:
                    stop = True
                    break
                if e["max_edge_dihedral_deg"] < 180.0:
                    folded = False
                    # a near-cusp (two faces almost folded onto each other) meets the aims only
                    # as a fallback: the climb goes on for a rung without one
                    stop = e["meets_aims"] and not _near_cusp(e)
                    break
                if not e["meets_aims"]:  # the refit costs deviation: only where the fold alone misses
                    break
            if stop:
                break
            n_reflex = n_reflex + 1 if folded else 0
            if n_reflex >= int(max_reflex):
                break
    done = [i for i, e in enumerate(entries) if "skipped" not in e]
    order = sorted(done, key=lambda i: _rung_score(entries[i], aims))
    skipped = [e for e in entries if "skipped" in e]
    return [fits[i] for i in order], [entries[i] for i in order] + skipped, ladder
