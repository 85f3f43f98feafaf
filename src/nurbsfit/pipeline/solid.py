"""Six boundary faces from a file to a solid and its output files (paper 2).

:func:`load_faces` reads the faces (nurbsfit/1 JSON, G+Smo XML, STEP/IGES with the
``cad`` extra, or a generated ``example:KIND``); :func:`nurbsfit.solid.build_solid`
works on the values; :func:`write_solid_outputs` writes ``volume.json`` (only for a
valid volume), ``volume.vtu``, ``quality.png`` and ``summary.json``;
:func:`solid_from_source` does the three.  See ``docs/design.md``, "Files and
pictures at the edge".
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
           "fit_faces_with_fallback", "fallback_ladder"]

#: initialisations tried in turn when the requested one leaves the interior invalid (mesh input)
_INIT_FALLBACK = ("laplace", "coons", "poisson", "elasticity")

#: at most this many seconds of the validity stage for each of those initialisations
_FALLBACK_VALIDITY_SECONDS = 60.0

#: seconds of the validity stage when a fitted face folds over itself (no valid volume possible)
_FOLDED_VALIDITY_SECONDS = 20.0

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
    **options : keyword options of :func:`nurbsfit.solid.build_solid`

    Returns
    -------
    (SolidResult, list of written paths)
    """
    from ..solid import build_solid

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


def solid_from_mesh(path, outdir, *, degrees=(2, 2), knots=(6, 6), edge_angle: float = 4.0, smoothing="paper",
                    samples: int = 2, quiet: bool = True, fallback: bool = True, check_iga: bool = False,
                    iga_levels: int = 3, reweight: int = 0, **options):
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
    samples : VTU sample points per element edge
    check_iga, iga_levels : as for :func:`solid_from_source`
    **options : of :func:`nurbsfit.solid.build_solid`

    Returns
    -------
    (SolidResult, BoxFacesFit, list of written paths)
    """
    if check_iga:
        from ..solid.iga import require_nutils

        require_nutils("check_iga")
    from ..mesh import read_mesh
    from ..solid import build_solid
    from ..spline.io import write_nurbsfit

    t = time.perf_counter()
    mesh = read_mesh(path)
    fit, ladder = fit_faces_with_fallback(mesh, degrees=degrees, knots=knots, edge_angle=edge_angle,
                                          smoothing=smoothing, quiet=quiet, fallback=fallback,
                                          reweight=reweight)
    t_faces = time.perf_counter() - t
    if fit.info.get("n_folded_samples", 0) and "validity_time_limit" not in options:
        # a face folded over itself (solid.faces.face_folds) leaves det J <= 0 on it whatever the
        # interior: the validity stage cannot succeed, so it gets a short try only
        options = dict(options, validity_time_limit=_FOLDED_VALIDITY_SECONDS)
    t_build = time.perf_counter()
    result = build_solid(fit.multipatch, name=str(path), quiet=quiet, **options)
    tried_inits = []
    if fallback and not result.success and not fit.info.get("n_folded_samples", 0) \
            and fit.summary()["max_edge_dihedral_deg"] < 180.0:
        # faces that admit a valid volume (no reflex edge, no fold) but an interior the validity
        # stage could not repair from this initialisation: the other initialisations in turn
        # (penguin: elasticity and Poisson stall at -0.03 / -0.06, Laplace and Coons are valid)
        used = options.get("init", "elasticity")
        att = result.summary.get("attempted", {})
        tried_inits.append({"init": used, "success": False, "min_bezier_coefficient": att.get("min_bezier_coefficient"),
                            "seconds": round(time.perf_counter() - t_build, 3)})
        limit = options.get("validity_time_limit", _FALLBACK_VALIDITY_SECONDS)
        limit = _FALLBACK_VALIDITY_SECONDS if limit is None else min(float(limit), _FALLBACK_VALIDITY_SECONDS)
        for init in _INIT_FALLBACK:
            if init == used:
                continue
            t2 = time.perf_counter()
            r2 = build_solid(fit.multipatch, name=str(path), quiet=quiet,
                             **dict(options, init=init, validity_time_limit=limit))
            tried_inits.append({"init": init, "success": bool(r2.success),
                                "seconds": round(time.perf_counter() - t2, 3)})
            if r2.success:
                result = r2
                break
    s = result.summary
    if tried_inits:
        s["init_fallback"] = tried_inits
    s["faces_fit"] = fit.summary()
    s["faces_fit"]["fallback"] = ladder
    s.setdefault("seconds", {})["fit_faces"] = round(t_faces, 4)
    if check_iga:
        _check_iga(result, iga_levels)
    faces_path = write_nurbsfit(fit.multipatch, Path(outdir) / "faces.json")
    written = write_solid_outputs(result, outdir, samples=samples, extra_files=[faces_path])
    return result, fit, [faces_path] + written
