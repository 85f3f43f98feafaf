"""Disk patches to one C0/C1-connected multipatch and its output files (paper 1 §4).

:func:`reconstruct_patches` is what ``nurbsfit patches`` runs: lay out and fit the
patches as one least-squares problem (:func:`nurbsfit.fit.multipatch.fit_patches`),
then write ``surface.json`` (nurbsfit/1 multipatch with interfaces),
``summary.json``, ``deviation.png`` and the interchange formats.  The distances reported are
to the poly-NURBS (:func:`nurbsfit.fit.multipatch.union_distances`: a point's own patch and the
patches across its seams), as the closed pipeline reports them: the own patch alone over-reports
at the seams, where a point's foot point may lie on the neighbour.  ``max_distance_own_patch_rel``
(per patch and in ``total``) keeps the own-patch figure, an upper bound.
:func:`read_labels` and :func:`read_corners` read the optional input files.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["PatchesRun", "reconstruct_patches", "check_patch_options", "read_labels", "read_corners"]


@dataclass(frozen=True, eq=False)
class PatchesRun:
    """Outcome of :func:`reconstruct_patches`.

    Attributes
    ----------
    result : the :func:`~nurbsfit.fit.multipatch.fit_patches` result (multipatch, layout, metrics)
    summary : dict, the contents of ``summary.json``
    written : list of Path, the files written
    notes : list of str, one line each (layout notes, formats skipped and why)
    """

    result: object
    summary: dict
    written: list = field(default_factory=list)
    notes: list = field(default_factory=list)


def check_patch_options(*, degrees, knots, tol, collapse) -> None:
    """Refuse bad options of :func:`reconstruct_patches` (errors name the parameter)."""
    if not all(1 <= d <= 6 for d in degrees):
        raise InputError(f"degrees must be between 1 and 6, got {list(degrees)}", parameter="degrees")
    if not all(r >= 0 for r in knots):
        raise InputError(f"knots must be >= 0 (interior knot counts), got {list(knots)}", parameter="knots")
    if not tol > 0:
        raise InputError(f"tol must be > 0, got {tol}", parameter="tol")
    if not 0 <= collapse < 0.25:
        raise InputError(f"collapse must be in [0, 0.25), got {collapse}", parameter="collapse")


def read_labels(path, n_faces: int) -> np.ndarray:
    """(n_faces,) patch labels, one number per line of a text file."""
    try:
        lab = np.loadtxt(path, ndmin=1)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read the labels ({exc}); expected a text file with one integer per "
                         "face") from None
    if lab.shape != (n_faces,):
        raise InputError(f"{path}: {lab.size} labels for {n_faces} faces; give one integer label per face")
    return lab


def read_corners(path, n_patches: int) -> list:
    """One entry per patch from a JSON file: None (automatic) or four corners."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read the corners ({exc}); expected a JSON list with one entry per "
                         "patch: null or four corners") from None
    if not isinstance(data, list) or len(data) != n_patches:
        raise InputError(f"{path}: expected a JSON list of {n_patches} entries (one per patch: null or four "
                         f"corners), got {type(data).__name__} of length {len(data) if isinstance(data, list) else 0}")
    return data


def reconstruct_patches(meshes, out, *, names=None, degrees=(3, 3), knots=(6, 6), continuity: str = "C0",
                        smoothing="paper", tol: float = 1e-6, collapse: float = 0.02, corners=None,
                        formats=None, seed: int = 0, quiet: bool = True) -> PatchesRun:
    """Fit the patches as one multipatch and write every output into ``out``.

    Parameters
    ----------
    meshes : sequence of TriMesh, disk patches sharing their seam vertices by position
    out : str or Path, output folder (created with the first file)
    names : sequence of str, the patches' names in the summary (default: the meshes' names)
    degrees, knots : (2,) ints, degrees and uniform interior knot counts of every patch
    continuity : "C0" | "C1" across the seams (Eq. 39)
    smoothing : "paper" | float >= 0, thin-plate weight λ per patch (Eq. 30)
    tol : seam vertices closer than ``tol`` times the bounding-box diagonal coincide
    collapse : seams shorter than this fraction of a patch's boundary become a corner point
    corners : None or one entry per patch (None or four corners), see ``fit_patches``
    formats : interchange formats, see :func:`nurbsfit.io.write_formats`
    seed : int, recorded in the summary (the fit has no random choice)
    quiet : bool, no progress bar

    Returns
    -------
    PatchesRun
    """
    from .. import __version__
    from .._atomic import write_json
    from .._progress import progress
    from ..fit.multipatch import count_design_variables, count_independent_design_variables, fit_patches
    from ..io import write_formats
    from ..report import multipatch_deviation_png
    from ..spline.io import write_nurbsfit
    from ._common import Pictures

    t0 = time.perf_counter()
    out = Path(out)
    check_patch_options(degrees=degrees, knots=knots, tol=tol, collapse=collapse)
    if formats:
        from ..io.formats import require_formats

        require_formats(formats)  # an unknown name or a missing extra: refused before any work is done
    names = [str(m.name) for m in meshes] if names is None else [str(n) for n in names]
    with Pictures() as pictures, progress(5, desc="patches", quiet=quiet, unit="stage") as bar:
        res = fit_patches(meshes, degrees=tuple(degrees), knots=tuple(knots), continuity=continuity,
                          smoothing=smoothing, tol=tol, collapse=collapse, names=names, bar=bar, corners=corners,
                          distances="union")
        mp = res.multipatch
        written = [write_nurbsfit(mp, out / "surface.json")]
        pts = np.concatenate([np.asarray(p.mesh.vertices) for p in res.params])
        png = pictures.draw(multipatch_deviation_png, mp, pts, np.concatenate(res.distances), out / "deviation.png",
                            title=f"{len(meshes)} patches, {continuity}: point-to-surface distance")
        if png is not None:
            written.append(png)
        fmt_written, notes = write_formats(mp, out, "surface", formats)
        written.extend(w for w in fmt_written if Path(w).name != "surface.json")
        bar.update(1)
    lay = res.layout
    n_p = lay.n_patches
    M = lay.direction_coupling()
    r = np.array([knots[0]] * n_p + [knots[1]] * n_p)
    try:
        n_exact = count_independent_design_variables(M, r)
    except InputError:
        n_exact = None
    gaps = [s["max_gap"] for s in res.seams]
    angles = [s["max_normal_angle_deg"] for s in res.seams]
    summary = {
        "input": names,
        "n_patches": n_p,
        "continuity": continuity,
        "degrees": list(degrees),
        "interior_knots": list(knots),
        "smoothing": smoothing,
        "n_control_points": res.fit.n_all,
        "n_independent_control_points": res.fit.n_free,
        "design_variables_eq40": count_design_variables(M, r),
        "design_variables_by_classes": n_exact,
        "patches": [{"patch": i, "input": names[i], **{k: m[k] for k in (
            "n_points", "rms_distance", "max_distance", "rms_distance_rel", "max_distance_rel", "rms_param",
            "max_param", "flipped_triangles", "lambda")},
            "max_distance_own_patch_rel": m.get("max_distance_own_patch_rel", m["max_distance_rel"]),
            "corners": np.asarray(meshes[i].vertices)[lay.corners[i]].tolist()}
            for i, m in enumerate(res.patch_metrics)],
        "total": res.total_metrics,
        "seams": res.seams,
        "max_seam_gap": float(max(gaps)) if gaps else 0.0,
        "max_normal_angle_deg": float(np.nanmax(angles)) if angles else 0.0,
        "layout": {"interfaces": [dict(i) for i in lay.interfaces],
                   "free_sides": [[int(a), ["v0", "u1", "v1", "u0"][int(k)]] for a, k in lay.free_sides],
                   "m_conn": lay.m_conn.tolist(), "direction_coupling": M.tolist(), "notes": lay.notes},
        "seam_parameter_mismatch": res.info["seam_parameter_mismatch"],
        "notes": notes,
        "seconds": time.perf_counter() - t0,
        "stage_seconds": res.info["seconds"],
        "seed": int(seed),
        "version": __version__,
    }
    written.insert(1, write_json(out / "summary.json", summary))
    return PatchesRun(result=res, summary=summary, written=written, notes=list(lay.notes) + list(notes))
