"""A disk-like mesh to a fitted surface and its output files (paper 1, §2.2 and §3).

:func:`reconstruct` is what ``nurbsfit surface`` and ``nurbsfit demo`` run: map the
mesh onto the unit square (:func:`nurbsfit.param.parametrize`), fit a surface (one
least-squares fit, paper 1 Eq. 27/30, when degrees and knots are both fixed;
otherwise the hybrid optimisation :func:`nurbsfit.fit.hybrid.hybrid_fit`), then write
``surface.json``, ``parametrization.json``, ``summary.json``, ``deviation.png``,
``surface.vtk``, the interchange formats and, for the hybrid optimisation,
``history.json`` and ``convergence.png``.  The stages take and return values; this
module does the files and pictures (``docs/design.md``, "Files and pictures at the edge").

STEP and IGES are written by a forked child process
(:func:`nurbsfit.pipeline._common.start_interchange`) while this process draws the two
pictures and writes ``surface.vtk``: OpenCascade's import alone takes ~1.4 s and the
pictures ~2 s, one core each instead of one after the other (the command's wall time on
the ear falls by about the import; the files are the same bytes as written inline).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["SurfaceRun", "reconstruct", "check_fit_options", "default_knots", "write_hybrid_outputs",
           "SUMMARY_KEYS"]

#: Keys every surface summary.json has (issue 4).
SUMMARY_KEYS = ("input", "status", "n_points", "degrees", "interior_knots", "n_control_points", "lambda", "f",
                "f_tilde", "phi", "f_av", "rms_param", "max_param", "rms_distance", "max_distance",
                "bbox_diagonal", "seconds", "seed", "version", "stages")


@dataclass(frozen=True, eq=False)
class SurfaceRun:
    """Outcome of :func:`reconstruct`.

    Attributes
    ----------
    surface : Surface, the fitted surface
    summary : dict, the contents of ``summary.json``
    written : list of Path, the files written (``summary.json`` included)
    notes : list of str, one line each (formats skipped and why)
    """

    surface: object
    summary: dict
    written: list = field(default_factory=list)
    notes: list = field(default_factory=list)


def check_fit_options(n_points: int, *, degrees=None, knots=None, degree_range=(1, 6), knot_range=None,
                      population: int = 200, generations: int = 150, dop_iterations: int = 1000,
                      formats=None) -> None:
    """Refuse bad fit options before any work is done (errors name the parameter).

    Raises
    ------
    InputError
        A degree outside 1..6, a negative knot count, bad ranges, more control points
        than points for a fixed fit, an unknown format, too small a population.
    """
    if degrees is not None and not all(1 <= d <= 6 for d in degrees):
        raise InputError(f"degrees must be between 1 and 6, got {list(degrees)}", parameter="degrees")
    if knots is not None and not all(r >= 0 for r in knots):
        raise InputError(f"knots must be >= 0 (interior knot counts), got {list(knots)}", parameter="knots")
    lo, hi = degree_range
    if not 1 <= lo <= hi <= 6:
        raise InputError(f"degree_range must satisfy 1 <= LO <= HI <= 6, got {lo} {hi}", parameter="degree_range")
    if knot_range is not None and not 0 <= knot_range[0] <= knot_range[1]:
        raise InputError(f"knot_range must satisfy 0 <= LO <= HI, got {list(knot_range)}", parameter="knot_range")
    if degrees is not None and knots is not None:
        n_cp = (degrees[0] + knots[0] + 1) * (degrees[1] + knots[1] + 1)
        if n_cp > n_points:
            # more unknowns than data: only the smoothing term would decide the surface
            side = max(0, int((n_points / 3.0) ** 0.5))
            raise InputError(
                f"degrees {degrees[0]} {degrees[1]} with knots {knots[0]} {knots[1]} give {n_cp} control points "
                f"for only {n_points} points; use fewer: knots {max(0, side - degrees[0] - 1)} "
                f"{max(0, side - degrees[1] - 1)} keeps about three points per control point, the paper's bound",
                parameter="knots")
    if formats:
        from ..io.formats import require_formats

        require_formats(formats)  # an unknown name or a missing extra: refused before any work is done
    if population < 2:
        raise InputError(f"population must be >= 2, got {population}", parameter="population")
    if generations < 1:
        raise InputError(f"generations must be >= 1, got {generations}", parameter="generations")
    if dop_iterations < 1:
        raise InputError(f"dop_iterations must be >= 1, got {dop_iterations}", parameter="dop_iterations")


def default_knots(n_points: int, degrees) -> tuple:
    """Uniform knot counts with about 10 points per control point, at most 20 interior knots."""
    out = []
    for p in degrees:
        n_side = int(math.sqrt(max(n_points, 1) / 10.0))
        out.append(max(1, min(20, n_side - p - 1)))
    return tuple(out)


def write_hybrid_outputs(result, outdir) -> list:
    """Write ``OUT/history.json`` and ``OUT/convergence.png`` of a hybrid optimisation.

    Parameters
    ----------
    result : HybridResult (``history`` and ``stages`` are written)
    outdir : folder

    Inside a :class:`~nurbsfit.pipeline._common.Pictures` context (as in
    :func:`reconstruct`) a missing matplotlib skips the picture; outside it raises
    :class:`~nurbsfit.errors.MissingDependencyError` after ``history.json`` is written.

    Returns
    -------
    list of Path (the PNG only when drawn)
    """
    from .._atomic import write_json
    from ..report import convergence_png
    from ._common import draw

    out = Path(outdir)
    hist = dict(result.history)
    hist["stages"] = [st.as_dict() for st in result.stages]
    written = [write_json(out / "history.json", hist)]
    png = draw(convergence_png, result.history, out / "convergence.png")
    if png is not None:
        written.append(png)
    return written


def _wants_cad(formats) -> bool:
    """Whether ``formats`` asks for STEP or IGES (a bad value: False, it is refused where it is used)."""
    from ..io.formats import parse_formats

    try:
        return bool({"step", "iges"} & set(parse_formats(formats)))
    except Exception:  # noqa: BLE001
        return False


def _in_units(value, scale: float, power: int):
    """``value * scale**power`` (a normalised quantity in the mesh's units), or None where the result
    is not a float64 (squared lengths of a mesh at 1e300 overflow, at 1e-300 underflow); lengths
    themselves always are."""
    import math

    if value is None or not math.isfinite(value) or value == 0:
        return value
    lg = math.log10(abs(value)) + power * math.log10(scale)
    if not -307 < lg < 308:
        return None
    return float(value) * float(scale) ** power if -300 < power * math.log10(scale) < 300 else \
        math.copysign(10.0 ** lg, value)


def _too_distorted(param, mesh=None):
    """Why a disk's one-patch map is too distorted to fit (the segmentation's rule), or None."""
    from ..segment import one_patch_map_too_distorted

    why = one_patch_map_too_distorted(mesh, param)
    return None if why is None else why + ": fitted as several patches"


#: a finished fit whose RMS / max distance to the points is above these shares of the bounding-box
#: diagonal is flagged (a warning and ``summary.json["warnings"]``): the defaults reach RMS <= 0.27 % and
#: max <= 1.4 % on every shared scan and <= 0.55 % / 2.4 % on them with noise of 0.5 % of the diagonal, while
#: the squeezed maps found so far missed by RMS 2.5-8 % with exit 0 and no word (benchmarks/bench_unseen.py)
POOR_RMS, POOR_MAX = 0.01, 0.05


def _noted(run, notes, out=None):
    """``run`` with ``notes`` put first in its printed notes (summary.json has them as ``repairs``), and
    flagged when its fit is poor (:func:`_flag_poor`) unless ``out`` is None (a net the caller fixed: degrees
    and knots both given, the accuracy is what was asked for)."""
    if notes and isinstance(getattr(run, "notes", None), list):
        run.notes[:0] = notes
    if out is not None:
        _flag_poor(run, out)
    return run


def _flag_poor(run, out) -> None:
    """Warn (:class:`~nurbsfit.errors.NurbsfitWarning`) and add ``summary.json["warnings"]`` when the fit misses
    the points by more than :data:`POOR_RMS` (RMS) or :data:`POOR_MAX` (max) of the diagonal.

    The message names the worst patch and its map's mean area distortion (a squeezed map is the cause
    met so far) and what to try (measured: on the penguin with one 3 % hole, 17 patches, RMS 2.47 %, neither
    ``--patches auto`` nor ``--patches 29`` gets better than RMS 2.39 %).  Nothing is refused: the files are
    the best the defaults found.
    """
    import warnings

    from .._atomic import write_json
    from ..errors import NurbsfitWarning

    s = run.summary
    if s.get("status") != "complete" or "rms_distance_rel" not in s or s.get("mode") == "tolerance":
        return
    rms, mx = float(s["rms_distance_rel"]), float(s["max_distance_rel"])
    if not (rms > POOR_RMS or mx > POOR_MAX):
        return
    msg = (f"poor fit: the surface misses the points by RMS {100 * rms:.3g} % / max {100 * mx:.3g} % of the "
           f"bounding-box diagonal (flagged above {100 * POOR_RMS:g} % / {100 * POOR_MAX:g} %)")
    patches = s.get("patches") or []
    if patches:
        worst = max(patches, key=lambda p: p.get("rms_distance_rel", 0.0))
        ad = (worst.get("map_quality") or {}).get("area_distortion_mean")
        msg += (f"; worst: patch {worst.get('patch')} of {len(patches)}, RMS {100 * worst['rms_distance_rel']:.3g} %"
                + (f", its map's mean area distortion {ad:.3g} (a squeezed map above ~50)" if ad is not None else "")
                + "; the layout leaves part of the scan squeezed (more rings from --patches do not cure it): give "
                  "your own cut (nurbsfit patches MESH --labels FILE)")
    else:
        msg += "; try --tolerance 0.2% (the fewest control points that reach it) or --patches auto"
    s.setdefault("warnings", []).append(msg)
    write_json(Path(out) / "summary.json", s)
    warnings.warn(msg, NurbsfitWarning, stacklevel=3)


def _reorient(mesh, topo, repairs):
    """A manifold one-component mesh whose faces are partly flipped, oriented consistently (sweep, issue 13).

    Scans often come with some triangles wound the other way (an exporter, a merged piece).  ``segment`` and
    ``solid`` orient such a mesh (:func:`nurbsfit.mesh.orient_faces`); ``surface`` refused it ("edges whose
    faces are oriented inconsistently").  The orientation is a repair of the same kind as welding: the
    same surface, the faces' corners reordered, so it is done here and counted in ``repairs``
    (``reoriented_faces``; closed components outward).  A non-orientable surface (Moebius) is left to
    the checks that follow, which refuse it.

    Returns
    -------
    (mesh, topology, repairs) : the oriented mesh, its topology report and the repairs with the count.
    """
    if topo.oriented or not topo.manifold or topo.n_components != 1 or mesh.n_faces == 0:
        return mesh, topo, repairs
    from ..errors import MeshTopologyError
    from ..mesh import orient_faces, topology

    try:
        oriented = orient_faces(mesh, outward=True)
    except MeshTopologyError:
        return mesh, topo, repairs
    n = int(np.count_nonzero(np.any(np.asarray(oriented.faces) != np.asarray(mesh.faces), axis=1)))
    topo = topology(oriented)
    return oriented, topo, {**(repairs or {}), "reoriented_faces": n}


def reconstruct(mesh, out, *, input_name=None, param=None, degrees=None, knots=None, smoothing=None,
                k_max="paper", population=None, generations: int = 150, degree_range=None,
                knot_range=None, weight_range=(1.0, 10.0), jobs=None, refine: bool = True,
                dop_iterations: int = 1000, formats=None, seed: int = 0, quiet: bool = True,
                objective: str = "scan", correction=None, tolerance=None, repairs=None, cloud=None,
                patches=None, executor=None) -> SurfaceRun:
    """Parametrize, fit and write every output into ``out``.

    The fit runs in normalised coordinates (the bounding box centred, its largest half-side 1:
    :func:`nurbsfit.mesh.normalise`), so that millimetres, metres, 1e300 or a mesh 1e6 away from
    the origin give the same surface up to scale; the surface and every reported length are in
    the mesh's units.

    Parameters
    ----------
    mesh : TriMesh, an open disk, or None with ``param`` (a point cloud: ``Parametrization.from_points``
        of given parameters, or :func:`nurbsfit.param.cloud.parametrize_cloud` of a raw cloud);
        a closed, genus-g or several-loop mesh, or a disk whose
        one-patch map is too distorted (the segmentation's thresholds, without ``param`` and
        ``tolerance``), goes to :func:`nurbsfit.pipeline.closed.reconstruct_closed`
        (segmentation, C1 poly-NURBS) and the result is a :class:`~nurbsfit.pipeline.closed.ClosedRun`
    out : str or Path, output folder (created with the first file)
    input_name : str, the input's name in the summary (default: the mesh's name)
    param : Parametrization, optional (default: :func:`nurbsfit.param.parametrize` of ``mesh``)
    degrees, knots : (2,) ints, optional
        Both given: one least-squares fit with uniform knots.  Otherwise the hybrid
        optimisation, with a given one fixed.
    smoothing : "paper" | "uniform" | float >= 0, the thin-plate weight λ; default: the objective's
    k_max : K_max rule of the objective (Eq. 34), see :func:`nurbsfit.fit.objectives.parse_k_max`
    population, generations, degree_range, knot_range, weight_range, jobs, refine, dop_iterations
        Options of :func:`nurbsfit.fit.hybrid.hybrid_fit` (``dop_iterations`` is its ``dop_max_iter``).
    objective : "scan" (default) or "paper" (:mod:`nurbsfit.fit.objectives`)
    correction : bool or None, parameter correction after the refinement (None: the objective's default)
    repairs : dict, optional: what reading the file repaired (welded vertices, duplicate and collapsed
        faces removed, ...), reported in ``summary.json`` with the map's own repairs
    cloud : dict, optional: what reading and parametrizing a point cloud did (format, parameter
        scaling, outliers dropped, ...), written as ``summary["cloud"]``
    patches : int, optional: the number of patches asked of the segmentation (then always the
        poly-NURBS branch)
    tolerance : float or "F%", optional: tolerance mode (:func:`nurbsfit.fit.fit_to_tolerance`),
        bicubic unless ``degrees`` is given
    formats : None (what is installed), "" (none) or a list of interchange formats
    seed : int, seed of every random choice
    quiet : bool, no progress bars
    executor : concurrent.futures.Executor, optional: evaluates the genetic search's population instead
        of ``jobs`` local processes (e.g. :func:`nurbsfit.fit.distributed.dask_executor`); same result

    Returns
    -------
    SurfaceRun
        ``summary["status"]`` is ``"complete"``.

    Raises
    ------
    FitInterrupted
        Ctrl-C / SIGTERM during the hybrid optimisation: the best surface so far was written
        (``surface.json``, ``parametrization.json``, ``summary.json`` with ``"status": "interrupted"``,
        ``history.json``; no pictures, no ``surface.vtk``, no interchange formats); ``partial`` is its
        SurfaceRun.  An interrupt elsewhere is a plain KeyboardInterrupt and writes nothing more.
    """
    from .. import __version__
    from .._atomic import write_json
    from ..fit import LeastSquaresProblem, distance_metrics
    from ..fit.distance import closest_points
    from ..fit.lsq import resolve_knots, solution_metrics
    from ..fit.objectives import check_objective, default_smoothing, objective_values, smoothness
    from ..io import write_surface_vtk
    from ..io.parametrization import write_parametrization
    from ..mesh import normalise
    from ..param import parametrize
    from ..report import surface_deviation_png
    from ..spline.io import write_nurbsfit
    from ._common import Pictures, start_interchange

    out = Path(out)
    if input_name is None:
        input_name = mesh.name if mesh is not None else (param.info.get("name", "<points>") if param else "<points>")
    input_name = str(input_name)
    objective = check_objective(objective)
    speck_notes = []  # what clean_scan repaired, printed with the run's notes
    if param is None:
        from ..mesh import topology
        from .closed import needs_patches

        from ..mesh import require_welded

        require_welded(mesh)  # an unwelded file: the --weld-tol that joins it, not "3512 components"
        from ..mesh.repair import clean_scan

        mesh, fixed, fix_notes = clean_scan(mesh)  # scanner debris dropped, missing facets closed
        if fixed:
            repairs = {**(repairs or {}), **fixed}
            speck_notes.extend(fix_notes)
        topo = topology(mesh)
        mesh, topo, repairs = _reorient(mesh, topo, repairs)
        if not topo.is_disk and not needs_patches(topo):
            from ..segment import check_segmentable

            check_segmentable(mesh)  # non-manifold / several components: which vertices or components
        if needs_patches(topo) or patches is not None:  # closed, genus g, several loops: patches (issue 12)
            from .closed import reconstruct_closed

            return _noted(reconstruct_closed(mesh, out, input_name=input_name, degrees=degrees, knots=knots,
                                             smoothing=smoothing if not isinstance(smoothing, str) else None,
                                             formats=formats, seed=seed, quiet=quiet, repairs=repairs,
                                             topology_report=topo, tolerance=tolerance, patches=patches),
                          speck_notes, out if degrees is None or knots is None else None)
    t_all = time.perf_counter()
    stages = []
    if tolerance is not None:
        from ..fit.tolerance import parse_tolerance

        parse_tolerance(tolerance)  # bad input before any work
    t0 = time.perf_counter()
    if param is None:
        param = parametrize(mesh)
        reason = _too_distorted(param, mesh) if tolerance is None else None
        if reason:  # a disk whose one-patch map squeezes it (issue 12): segment -> C1 poly-NURBS
            from .closed import reconstruct_closed

            run = reconstruct_closed(mesh, out, input_name=input_name, degrees=degrees, knots=knots,
                                     smoothing=smoothing if not isinstance(smoothing, str) else None,
                                     formats=formats, seed=seed, quiet=quiet, repairs=repairs,
                                     split_reason=reason)
            return _noted(run, speck_notes, out if degrees is None or knots is None else None)
    stages.append({"stage": "parametrize", "method": param.method, "flipped": int(param.flipped),
                   "seconds": time.perf_counter() - t0})
    pts_user = np.asarray(param.points, dtype=np.float64)
    pts, centre, scale = normalise(pts_user, name=input_name)
    uv = np.clip(np.asarray(param.uv, dtype=np.float64), 0.0, 1.0)
    faces = None if param.mesh is None else np.asarray(param.mesh.faces, dtype=np.int64)
    check_fit_options(len(pts), degrees=degrees, knots=knots,
                      degree_range=degree_range if degree_range is not None else (1, 6), knot_range=knot_range,
                      population=population if population is not None else 200, generations=generations,
                      dop_iterations=dop_iterations, formats=formats)
    smoothing_given = smoothing is not None  # hybrid_fit's roughness cap applies to its default λ only
    if smoothing is None:
        smoothing = default_smoothing(objective, len(pts))
    t0 = time.perf_counter()
    problem = LeastSquaresProblem(pts, uv, faces=faces, k_max=k_max)
    stages.append({"stage": "prepare", "l_max": _in_units(problem.l_max, scale, 1),
                   "k_max": _in_units(problem.k_max, scale, -2),
                   "k_max_rule": str(k_max), "seconds": time.perf_counter() - t0})
    extra_written = []
    hybrid_res = None  # a finished hybrid optimisation: history.json and convergence.png at the report
    fit_uv = uv
    interrupted = None  # the FitInterrupted of a stopped hybrid optimisation
    tol_info = {}
    with Pictures() as pictures:
        if tolerance is not None:
            from ..fit.tolerance import fit_to_tolerance, resolve_tolerance

            tol = resolve_tolerance(tolerance, problem.bbox_diagonal * scale)
            res = fit_to_tolerance(problem, tol / scale, degrees=tuple(degrees) if degrees else (3, 3),
                                   correction=correction is not False, faces=faces, quiet=quiet)
            surface, sol = res.surface, res.solution
            fit_uv = res.uv if res.uv is not None else uv
            for rec in res.stages:
                st = rec.as_dict()
                st["stage"] = st["name"]
                for k in ("rms_distance", "max_distance"):
                    st[k] *= scale
                stages.append(st)
            tol_info = {"tolerance": tol, "tolerance_met": bool(res.metrics["met"])}
            if "tolerance_note" in res.metrics:
                tol_info["tolerance_note"] = (f"tolerance {tol:.6g} not met: the closest was max distance "
                                              f"{res.metrics['max_distance'] * scale:.6g} with "
                                              f"{sol.n_control_points} control points")
            mode = "tolerance"
        elif degrees is None or knots is None:
            from .. import _idle
            from ..errors import FitInterrupted
            from ..fit import hybrid
            from ..report import preload

            _idle.when_idle(preload)  # the pictures' pyplot import while the search's workers compute
            if formats != "" and _wants_cad(formats):  # and OpenCascade's, for the STEP/IGES child
                from ..io.cad import preload as cad_preload

                _idle.when_idle(cad_preload)
            try:
                res = hybrid.hybrid_fit(problem, degree_range=None if degree_range is None else tuple(degree_range),
                                        knot_range=None if knot_range is None else tuple(knot_range),
                                        weight_range=tuple(weight_range), population=population,
                                        generations=generations, jobs=jobs, seed=seed, refine=refine,
                                        smoothing=smoothing if smoothing_given else None, quiet=quiet,
                                        objective=objective, correction=correction,
                                        degrees=None if degrees is None else tuple(degrees),
                                        n_knots=None if knots is None else tuple(knots), dop_max_iter=dop_iterations,
                                        **({} if executor is None else {"executor": executor}))
            except FitInterrupted as exc:  # Ctrl-C / SIGTERM: write the best so far, then stop (exit 130)
                res, interrupted = exc.partial, exc
            finally:
                _idle.clear()
            surface = res.surface
            sol = res.solution
            fit_uv = res.uv if res.uv is not None else uv
            if sol is None or not np.all(np.isfinite(sol.control_points)):
                w = np.asarray(surface.weights) if surface.rational else None
                sol = problem.solve(surface.degrees, surface.knots, weights=w, smoothing=smoothing,
                                    residual="exact")
            for rec in res.stages:
                st = rec.as_dict()
                st.setdefault("stage", st.get("name", "hybrid"))
                for k in ("rms_distance", "max_distance"):
                    st[k] *= scale
                stages.append(st)
            if interrupted is None:
                hybrid_res = res
            else:  # no pictures: history.json only
                hist = dict(res.history)
                hist["stages"] = [st.as_dict() for st in res.stages]
                extra_written = [write_json(out / "history.json", hist)]
            mode = "hybrid optimisation"
        else:
            degrees, knots = tuple(degrees), tuple(knots)
            t0 = time.perf_counter()
            sol = problem.solve(degrees, resolve_knots(knots, degrees), smoothing=smoothing, residual="exact")
            if not np.all(np.isfinite(sol.control_points)):
                from ..errors import RankDeficientFitError

                raise RankDeficientFitError(
                    f"{input_name}: degrees {list(degrees)} and interior knot counts {list(knots)} cannot be fitted "
                    f"to {len(pts)} points: {sol.reason}; use fewer knots or a smoothing > 0", parameter="knots")
            surface = sol.surface()
            dm = distance_metrics(surface, pts, uv, bbox_diagonal=problem.bbox_diagonal)
            stages.append({"stage": "least-squares", "f_tilde": sol.f_tilde, "phi": sol.phi,
                           "rms_distance": dm["rms_distance"] * scale, "max_distance": dm["max_distance"] * scale,
                           "seconds": time.perf_counter() - t0, "evaluations": 1})
            mode = "least squares"
        t0 = time.perf_counter()
        # convergence.png needs the history only: drawn by a forked child (Pictures.start) while this
        # process does the figures, the files and deviation.png (one core each; the same PNG bytes);
        # write_hybrid_outputs' draw collects it
        if interrupted is None and hybrid_res is not None:
            from ..report import convergence_png

            pictures.start(convergence_png, hybrid_res.history, out / "convergence.png")
        fit_problem = problem if fit_uv is uv else LeastSquaresProblem(pts, fit_uv, l_max=problem.l_max,
                                                                       k_max=problem.k_max)
        metrics = solution_metrics(sol, fit_problem)
        metrics["f_tilde"], metrics["phi"] = objective_values(
            objective, f=sol.f, f_tilde_paper=sol.f_tilde, phi_paper=sol.phi, n_points=problem.n_points,
            l_max=problem.l_max, degrees=sol.degrees, interior=sol.interior_knots)
        dist, _ = closest_points(surface, pts, fit_uv)  # once: the metrics and the picture share it
        metrics.update(distance_metrics(surface, pts, fit_uv, bbox_diagonal=problem.bbox_diagonal, distances=dist))
        smooth = smoothness(surface, sol.energy, problem.l_max)
        # back to the mesh's units: lengths x scale, squared lengths x scale², K_max / scale²
        for k in ("rms_param", "max_param", "rms_distance", "max_distance", "bbox_diagonal", "l_max"):
            metrics[k] *= scale
        for k in ("f", "data_term", "energy"):
            metrics[k] = _in_units(metrics[k], scale, 2)
        metrics["k_max"] = _in_units(metrics["k_max"], scale, -2)
        if "thin_plate_energy" in smooth:
            smooth["thin_plate_energy"] = _in_units(smooth["thin_plate_energy"], scale, 2)
        dist = dist * scale
        surface = surface.with_control_points(np.asarray(surface.control_points) * scale + centre)
        written = [write_nurbsfit(surface, out / "surface.json"),
                   write_parametrization(param, out / "parametrization.json")]
        if interrupted is None:
            # STEP/IGES (OpenCascade's import most of it) in a child process while the pictures are drawn
            cad = start_interchange(surface, out, "surface", formats)
            try:
                if hybrid_res is not None:
                    extra_written = list(write_hybrid_outputs(hybrid_res, out))
                png = pictures.draw(surface_deviation_png, surface, fit_uv, dist, out / "deviation.png",
                                    title=f"{Path(input_name).name}: point-to-surface distance")
                if png is not None:
                    written.append(png)
                written.append(write_surface_vtk(surface, out / "surface.vtk"))
                more, notes = cad.result()
            except BaseException:  # (an uncollected convergence.png child is stopped by Pictures' exit)
                cad.cancel()
                raise
        else:  # stop within 2 s: only the files that hold the result
            more, notes = [], ["interrupted: the best surface so far; pictures, surface.vtk and the interchange "
                               "formats skipped"]
        written.extend(more)
        stages.append({"stage": "report", "seconds": time.perf_counter() - t0})
        summary = {
            "input": input_name,
            "mode": mode,
            "status": "interrupted" if interrupted is not None else "complete",
            **{k: metrics[k] for k in ("n_points", "degrees", "interior_knots", "n_control_points")},
            "lambda": metrics["lambda"],
            **{k: metrics[k] for k in ("f", "f_tilde", "phi", "f_av", "rms_param", "max_param", "rms_distance",
                                       "max_distance", "rms_param_rel", "max_param_rel", "rms_distance_rel",
                                       "max_distance_rel", "bbox_diagonal", "l_max", "k_max", "ok", "reason")},
            "rational": bool(surface.rational),
            "repairs": {**(repairs or {}), "collapsed_boundary_triangles": int(param.n_collapsed),
                        "edges_split": int(param.n_split)},
            "objective": objective,
            "smoothness": smooth,
            **tol_info,
            **({"cloud": cloud} if cloud is not None else {}),
            "seconds": time.perf_counter() - t_all,
            "seed": int(seed),
            "version": __version__,
            "stages": stages,
        }
        if "tolerance_note" in tol_info:
            notes = list(notes) + [tol_info["tolerance_note"]]
        written.insert(2, write_json(out / "summary.json", summary))
    if interrupted is not None:
        interrupted.partial = SurfaceRun(surface=surface, summary=summary, written=written + list(extra_written),
                                         notes=notes)
        raise interrupted
    return _noted(SurfaceRun(surface=surface, summary=summary, written=written + list(extra_written),
                             notes=speck_notes + list(notes)), [], out if degrees is None or knots is None else None)
