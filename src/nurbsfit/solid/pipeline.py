"""From six boundary surfaces to a valid, quality-improved B-spline solid (paper 2, Fig. 3).

Stages: read/match the faces (:func:`~nurbsfit.solid.box_from_faces`) -> initial
solid (:func:`~nurbsfit.solid.initialise`, §3.2.1) -> valid solid
(:func:`nurbsfit.solid.validity.make_valid`, §3.2.2-3.2.4; skipped when the initial
solid is already valid) -> quality improvement (:func:`~nurbsfit.solid.improve_quality`,
Eq. 16).  :func:`build_solid` returns a :class:`SolidResult` with the three volumes and
a JSON-ready summary; :func:`write_solid_outputs` writes ``volume.json`` (only for a
valid volume), ``volume.vtu``, ``quality.png`` and ``summary.json``.
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["SolidResult", "load_faces", "build_solid", "write_solid_outputs", "stage_report", "certify_by_refinement"]


@dataclass(frozen=True, eq=False)
class SolidResult:
    """Outcome of :func:`build_solid`.

    Attributes
    ----------
    box : BoxFaces, the matched faces
    initial, valid, improved : Volume or None (valid/improved are None when
        not reached; ``valid`` is None when the solid could not be made valid)
    success : bool, a valid volume was obtained
    summary : dict, JSON-ready (stages, seconds, metric table, validity details)
    metrics : dict stage -> metrics dict (per Gauss point arrays, see ``quality_metrics``)
    """

    box: object
    initial: object
    valid: object
    improved: object
    success: bool
    summary: dict
    metrics: dict = field(default_factory=dict)

    @property
    def volume(self):
        """The final volume: improved if available, else valid (None when invalid)."""
        return self.improved if self.improved is not None else self.valid


def load_faces(source, *, seed: int = 0):
    """Six boundary faces from a file or a generated example.

    Parameters
    ----------
    source : path of a ``nurbsfit/1`` JSON multipatch (``.json``), a G+Smo XML file
        (``.xml``), a STEP/IGES file of six faces (``cad`` extra), ``"example:KIND"`` (optionally ``"example:KIND:N"`` with N control
        points per direction) for :func:`nurbsfit.examples.deformed_box`, or a MultiPatch
        / sequence of surfaces (returned as is)
    seed : unused (the examples are deterministic); kept for a uniform interface

    Returns
    -------
    MultiPatch or sequence of six surfaces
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
                             "(optionally example:KIND:N for N control points per direction)")
        kw = {}
        if len(parts) > 2:
            try:
                kw["n_control"] = int(parts[2])
            except ValueError:
                raise InputError(f"example {s!r}: the resolution after the second ':' must be an integer") from None
        return deformed_box(kind, **kw)
    path = Path(s)
    if not path.exists():
        raise InputError(f"input '{path}' does not exist; give a nurbsfit/1 .json, a G+Smo .xml or example:KIND")
    suffix = path.suffix.lower()
    if suffix == ".json":
        from ..spline.io import read_nurbsfit

        obj = read_nurbsfit(path)
    elif suffix in (".xml", ".step", ".stp", ".iges", ".igs"):
        from ..io import read_any  # G+Smo XML; STEP/IGES with the 'cad' extra

        obj = read_any(path)
    else:
        raise InputError(f"input '{path}': unknown file type '{suffix}'; expected .json (nurbsfit/1), .xml "
                         "(G+Smo) or .step/.iges (six faces)")
    kind = getattr(obj, "_kind", None)
    if kind == "volume":  # a volume: its six boundary surfaces
        from .boundary import SIDES

        return [obj.boundary(side) for side in SIDES]
    if kind != "multipatch":
        raise InputError(f"input '{path}' holds a {kind or type(obj).__name__}, expected six boundary surfaces "
                         "(a multipatch) or a volume")
    return obj


def rep_min(volume) -> float:
    from .jacobian import min_bezier_coefficient

    return float(min_bezier_coefficient(volume))


def _n_invalid(volume) -> int:
    from .jacobian import invalid_elements

    return int(np.count_nonzero(invalid_elements(volume)))


def _fixed_coefficient_mask(volume):
    """(n_el_u, n_el_v, n_el_w, M) bool: det J coefficients the interior control points cannot change."""
    from .jacobian import coefficients_and_gradient, jacobian_bezier_coefficients
    from .quality import _interior_mask, _varying_rows

    J = jacobian_bezier_coefficients(volume)
    _, G = coefficients_and_gradient(volume, _interior_mask(tuple(volume.n_control)), form="bezier")
    return J.reshape(J.shape[:3] + (-1,)), ~_varying_rows(G).reshape(J.shape[:3] + (-1,))


def edge_min_det_j(volume, *, n_per_element: int = 16) -> float:
    """Smallest det J sampled along the 12 edges of the volume (fixed by the boundary faces)."""
    from .quality import _spans, jacobian_matrices

    best = np.inf
    for d in range(3):
        br = _spans(volume.knots[d], volume.degrees[d])
        t = np.unique(np.concatenate([np.linspace(a, b, n_per_element + 1) for a, b in zip(br[:-1], br[1:])]))
        o = [k for k in range(3) if k != d]
        for a in volume.domain[o[0]]:
            for b in volume.domain[o[1]]:
                xs = [None] * 3
                xs[d], xs[o[0]], xs[o[1]] = t, np.array([a]), np.array([b])
                best = min(best, float(np.linalg.det(jacobian_matrices(volume, xs)).min()))
    return best


def certify_by_refinement(volume, *, max_rounds: int = 4, fixed_only: bool = False):
    """Tighten the Bézier bound of det J by knot insertion until every coefficient is positive.

    Knot insertion (The NURBS Book A5.1) leaves the solid unchanged, and the Bernstein
    coefficients of det J on smaller elements bound it more tightly (paper 2, §2.2), so an
    element whose bound is non-positive only by the looseness of the bound (typically on
    the volume's edges, where the interior control points have no influence) is split at
    the midpoints of its knot spans in u, v and w.

    Parameters
    ----------
    volume : Volume
    max_rounds : int, rounds of splitting
    fixed_only : only split elements whose non-positive coefficients are fixed by the
        boundary (those the validity optimisation cannot change)

    Returns
    -------
    (volume, n_knots_inserted)
    """
    from .jacobian import jacobian_bezier_coefficients
    from .quality import _spans

    V = volume
    inserted = 0
    if fixed_only and edge_min_det_j(volume) <= 0:
        return V, 0  # det J really is non-positive on an edge: no refinement can certify it
    for _ in range(int(max_rounds)):
        if fixed_only:
            J, fixed = _fixed_coefficient_mask(V)
            bad = np.where(fixed, J, np.inf).min(axis=-1) <= 0
        else:
            J = jacobian_bezier_coefficients(V)
            bad = J.reshape(J.shape[:3] + (-1,)).min(axis=-1) <= 0
        if not bad.any():
            break
        idx = np.argwhere(bad)
        for d in range(3):
            br = _spans(V.knots[d], V.degrees[d])
            e = np.unique(idx[:, d])
            mids = 0.5 * (br[e] + br[e + 1])
            V = V.refine(d, mids)
            inserted += mids.size
    return V, inserted


def stage_report(volume, metrics=None) -> dict:
    """Validity and quality numbers of one volume (one stage of the summary).

    Returns
    -------
    dict with ``min_bezier_coefficient``, ``sampled_min_det_j``, ``n_invalid_elements``,
    ``n_elements`` and ``quality`` (the Table 5 row of :func:`quality_table`)
    """
    from .jacobian import min_bezier_coefficient, sampled_min_det_j
    from .quality import quality_metrics, quality_table

    m = quality_metrics(volume) if metrics is None else metrics
    nel = int(np.prod(m["det_j"].shape[:3]))
    return {
        "min_bezier_coefficient": float(min_bezier_coefficient(volume)),
        "sampled_min_det_j": float(sampled_min_det_j(volume)),
        "n_invalid_elements": _n_invalid(volume),
        "n_elements": nel,
        "quality": quality_table(m),
    }


def build_solid(source, *, init: str = "elasticity", techniques=("D", "C", "H"), improve: bool = True,
                lambdas=(1.0, 1.0), poisson_ratio: float = 0.3, parameters: str = "greville",
                tol: float = 1e-6, seed: int = 0,
                quiet: bool = True, validity_time_limit: float | None = 300.0,
                improve_time_limit: float = 120.0) -> SolidResult:
    """Build a valid trivariate B-spline solid from six boundary surfaces (paper 2).

    Parameters
    ----------
    source : anything :func:`load_faces` accepts (file path, ``example:KIND``, faces)
    init : "elasticity" | "coons" | "poisson" | "laplace"
    techniques : validity techniques, subset of ("D", "C", "H") or "O" (see ``make_valid``)
    improve : run the quality improvement (Eq. 16)
    lambdas : (lambda_1, lambda_2) of Eq. 16
    poisson_ratio : elasticity initialisation
    parameters : "greville" | "uniform", node parameters of the initialisation (see ``initialise``)
    tol : relative face-matching tolerance
    seed : passed to the validity optimisation
    quiet : no progress bars
    validity_time_limit, improve_time_limit : seconds per stage

    Returns
    -------
    SolidResult (``success=False`` when no valid volume was found; nothing is raised for that)
    """
    from .._progress import progress
    from .boundary import box_from_faces
    from .init import initialise
    from .quality import improve_quality_result, quality_metrics

    seconds = {}
    tech = techniques if isinstance(techniques, str) else "".join(techniques)
    summary = {"input": str(source) if isinstance(source, (str, os.PathLike)) else type(source).__name__,
               "init": init, "parameters": parameters, "techniques": tech, "improve": bool(improve),
               "lambdas": [float(x) for x in lambdas], "seed": int(seed)}
    metrics = {}
    stages = {}
    with progress(4, desc="solid", quiet=quiet) as bar:
        t = time.perf_counter()
        bar.set_postfix_str("faces")
        faces = load_faces(source, seed=seed)
        box = box_from_faces(faces, tol=tol)
        seconds["faces"] = time.perf_counter() - t
        summary.update({"n_control": list(box.n_control), "degrees": list(box.degrees),
                        "faces": [dict(s) for s in box.sources]})
        bar.update(1)

        t = time.perf_counter()
        bar.set_postfix_str(f"initialise ({init})")
        initial = initialise(box, init, poisson_ratio=poisson_ratio, parameters=parameters)
        seconds["initialise"] = time.perf_counter() - t
        metrics["initial"] = quality_metrics(initial)
        stages["initial"] = stage_report(initial, metrics["initial"])
        bar.update(1)

        t = time.perf_counter()
        bar.set_postfix_str("validity")
        valid = None
        if stages["initial"]["n_invalid_elements"] == 0 and stages["initial"]["sampled_min_det_j"] > 0:
            valid = initial
            summary["validity"] = {"success": True, "message": "the initial solid is already valid",
                                   "n_invalid_before": 0, "n_invalid_after": 0, "iterations": 0}
        else:
            from .validity import make_valid

            # fixed (edge) coefficients that are non-positive only by the looseness of the bound:
            # split those elements first (the solid is unchanged), the optimiser cannot move them
            start, n_pre = certify_by_refinement(initial, fixed_only=True)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = make_valid(start, techniques=techniques, seed=seed, quiet=quiet,
                               time_limit=validity_time_limit)
            summary["validity"] = {"success": bool(r.success), "message": str(r.message),
                                   "n_invalid_before": int(r.n_invalid_before),
                                   "n_invalid_after": int(r.n_invalid_after), "iterations": int(r.iterations),
                                   "seconds": float(r.seconds), "edge_refinement_knots_inserted": int(n_pre)}
            if n_pre:
                summary["n_control"] = list(start.n_control)
            rep = stage_report(r.volume)
            if r.success and rep["n_invalid_elements"] == 0 and rep["sampled_min_det_j"] > 0:
                valid = r.volume
            else:
                summary["validity"]["success"] = False
                stages["attempted"] = rep
        if valid is not None and rep_min(valid) <= 0:
            # valid up to the looseness of the bound on fixed (edge) coefficients: refine to certify
            refined, n_ins = certify_by_refinement(valid)
            summary["validity"]["refinement_knots_inserted"] = int(n_ins)
            if n_ins:
                summary["validity"]["message"] += (f"; {n_ins} knot(s) inserted to tighten the Bezier bound "
                                                   "(the solid is unchanged)")
                valid = refined
                summary["n_control"] = list(valid.n_control)
        seconds["validity"] = time.perf_counter() - t
        if valid is not None:
            metrics["valid"] = metrics["initial"] if valid is initial else quality_metrics(valid)
            stages["valid"] = stages["initial"] if valid is initial else stage_report(valid, metrics["valid"])
        bar.update(1)

        improved = None
        t = time.perf_counter()
        if valid is not None and improve:
            bar.set_postfix_str("quality")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ir = improve_quality_result(valid, lambdas=lambdas, quiet=quiet, time_limit=improve_time_limit)
            summary["improvement"] = {"success": bool(ir.success), "message": ir.message,
                                      "energy_before": ir.energy_before, "energy_after": ir.energy_after,
                                      "iterations": int(ir.iterations)}
            cand = ir.volume
            rep = stage_report(cand)
            if rep["n_invalid_elements"] == 0 and rep["sampled_min_det_j"] > 0:
                improved = cand
                metrics["improved"] = quality_metrics(improved)
                stages["improved"] = rep
            else:  # pragma: no cover - the barrier keeps every iterate valid
                summary["improvement"]["success"] = False
                summary["improvement"]["message"] += "; result not valid, the valid volume is kept"
        seconds["improve"] = time.perf_counter() - t
        bar.update(1)

    success = valid is not None
    summary["is_valid"] = success
    final = stages.get("improved") or stages.get("valid")
    summary["certified"] = bool(final is not None and final["min_bezier_coefficient"] > 0
                                and final["sampled_min_det_j"] > 0)
    summary["status"] = "valid" if success else "invalid: the solid could not be made valid"
    for name in ("initial", "valid", "improved"):
        summary[name] = stages.get(name)
    if "attempted" in stages:
        summary["attempted"] = stages["attempted"]
    summary["invalid_elements"] = {k: (stages[k]["n_invalid_elements"] if k in stages else None)
                                   for k in ("initial", "valid", "improved")}
    summary["metric_table"] = {k: stages[k]["quality"] for k in ("initial", "valid", "improved") if k in stages}
    summary["seconds"] = {k: round(float(v), 4) for k, v in seconds.items()}
    return SolidResult(box, initial, valid, improved, success, summary, metrics)


def _element_means(metrics: dict) -> dict:
    """Per-element cell data from per-Gauss-point metrics: min det J, means of the others."""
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


def _write_vtu_fallback(volume, path, cell_data):  # pragma: no cover - used only without nurbsfit.io.vtk
    import meshio

    from .._atomic import atomic_path

    br = [np.unique(np.asarray(t)[p: len(t) - p]) for t, p in zip(volume.knots, volume.degrees)]
    G = np.stack(np.meshgrid(*br, indexing="ij"), axis=-1)
    pts = volume.evaluate(G.reshape(-1, 3))
    n = [b.size for b in br]
    idx = np.arange(pts.shape[0]).reshape(n)
    c = idx[:-1, :-1, :-1]
    hexes = np.stack([c, idx[1:, :-1, :-1], idx[1:, 1:, :-1], idx[:-1, 1:, :-1],
                      idx[:-1, :-1, 1:], idx[1:, :-1, 1:], idx[1:, 1:, 1:], idx[:-1, 1:, 1:]], axis=-1)
    mesh = meshio.Mesh(pts, [("hexahedron", hexes.reshape(-1, 8))],
                       cell_data={k: [np.asarray(v, dtype=np.float64).ravel()] for k, v in cell_data.items()})
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")
    return Path(path)


def _quality_png(result: SolidResult, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._atomic import atomic_path

    fig, axes = plt.subplots(2, 2, figsize=(9, 7))
    names = {"det_j": "det J", "condition": "condition number f_cond", "oddy": "Oddy metric f_Oddy",
             "orthogonality": "orthogonality f_perp"}
    colors = {"initial": "tab:gray", "valid": "tab:blue", "improved": "tab:orange"}
    for ax, key in zip(axes.ravel(), names):
        data = {}
        for st in ("initial", "valid", "improved"):
            m = result.metrics.get(st)
            if m is None or (st == "valid" and result.valid is result.initial):
                continue
            v = np.asarray(m[key]).ravel()
            v = v[np.isfinite(v)]
            if key != "det_j":
                v = v[np.asarray(m["det_j"]).ravel()[np.isfinite(np.asarray(m[key]).ravel())] > 0]
            data[st] = v
        if not data:
            continue
        allv = np.concatenate(list(data.values()))
        lo, hi = np.percentile(allv, [0, 99.5]) if allv.size else (0, 1)
        if key == "orthogonality":
            lo, hi = 0.0, 1.0
        if not hi > lo:
            hi = lo + 1.0
        bins = np.linspace(lo, hi, 41)
        for st, v in data.items():
            ax.hist(np.clip(v, lo, hi), bins=bins, histtype="step", linewidth=1.6, label=st, color=colors[st],
                    density=True)
        ax.set_title(names[key])
        ax.set_ylabel("density (Gauss points)")
        ax.legend(fontsize=8)
    fig.suptitle("paper 2 §4.1 metrics at the Gauss points, before / after improvement")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return Path(path)


def write_solid_outputs(result: SolidResult, outdir, *, samples: int = 2) -> list:
    """Write ``summary.json`` and, for a valid result, ``volume.json``, ``volume.vtu`` and ``quality.png``.

    An invalid result gets ``summary.json`` (saying so), ``quality.png`` and a
    ``volume.vtu`` of the best attempt for inspection, but never ``volume.json``.

    Returns
    -------
    list of written paths
    """
    from .._atomic import write_json
    from ..spline.io import write_nurbsfit

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    t = time.perf_counter()
    vol = result.volume if result.success else result.initial
    if result.success:
        written.append(write_nurbsfit(vol, out / "volume.json"))
    stage = "improved" if result.improved is not None else ("valid" if result.success else "initial")
    m = result.metrics.get(stage)
    if m is None:
        from .quality import quality_metrics

        m = quality_metrics(vol)
    cd = _element_means(m)
    try:
        from ..io.vtk import write_volume_vtu
    except ImportError:  # pragma: no cover
        written.append(_write_vtu_fallback(vol, out / "volume.vtu", cd))
    else:
        written.append(write_volume_vtu(vol, out / "volume.vtu", cell_data=cd, samples=samples))
    try:
        written.append(_quality_png(result, out / "quality.png"))
    except ImportError:  # pragma: no cover - matplotlib missing
        pass
    summary = dict(result.summary)
    secs = dict(summary.get("seconds", {}))
    secs["outputs"] = round(time.perf_counter() - t, 4)
    summary["seconds"] = secs
    summary["files"] = [p.name for p in written] + ["summary.json"]
    written.append(write_json(out / "summary.json", summary))
    return written
