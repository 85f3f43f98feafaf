"""From six boundary surfaces to a valid, quality-improved B-spline solid (paper 2, Fig. 3).

Stages: match the faces (:func:`~nurbsfit.solid.box_from_faces`) -> initial solid
(:func:`~nurbsfit.solid.initialise`, §3.2.1) -> valid solid
(:func:`nurbsfit.solid.validity.make_valid`, §3.2.2-3.2.4; skipped when the initial
solid is already valid) -> quality improvement (:func:`~nurbsfit.solid.improve_quality`,
Eq. 16).  :func:`build_solid` takes the faces as values and returns a
:class:`SolidResult` with the three volumes and a JSON-ready summary; reading the
faces from a file and writing the outputs is :mod:`nurbsfit.pipeline.solid`'s job.
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

__all__ = ["SolidResult", "build_solid", "stage_report", "certify_by_refinement"]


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


def rep_min(volume) -> float:
    from .jacobian import min_bezier_coefficient

    return float(min_bezier_coefficient(volume))


def _n_invalid(volume) -> int:
    from .jacobian import invalid_elements

    return int(np.count_nonzero(invalid_elements(volume)))


def _fixed_coefficient_mask(volume):
    """(n_el_u, n_el_v, n_el_w, M) bool: det J coefficients the interior control points cannot change.

    These are the coefficients on the 12 edges of the volume (there the three tangents
    depend on boundary control points only, paper 2 §3.1), read from the knot layout
    instead of from the zero rows of the exact gradient (the same set on the duck, ~2 s
    less per call).

    Returns
    -------
    (J, fixed) : the Bézier coefficients of det J (product formula) and the mask, both
    shaped (n_el_u, n_el_v, n_el_w, M)
    """
    from .jacobian import _model, _volume_data

    knots, degrees, cp = _volume_data(volume)
    m = _model(knots, degrees)
    J = m.coefficients(cp).reshape(m.n_el + (-1,))
    return J, m.edge_mask(np.arange(m.n_elements)).reshape(m.n_el + (-1,))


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


def build_solid(faces, *, name: str | None = None, init: str = "elasticity", techniques=("D", "C", "H"),
                improve: bool = True, lambdas=(1.0, 1.0), poisson_ratio: float = 0.3, parameters: str = "greville",
                tol: float = 1e-6, seed: int = 0,
                quiet: bool = True, validity_time_limit: float | None = 300.0,
                improve_time_limit: float = 120.0, validity_options: dict | None = None) -> SolidResult:
    """Build a valid trivariate B-spline solid from six boundary surfaces (paper 2).

    Parameters
    ----------
    faces : MultiPatch or sequence of six surfaces bounding a topological box (read them
        from a file or ``example:KIND`` with :func:`nurbsfit.pipeline.load_faces`)
    name : str, the input's name in the summary (default: the type of ``faces``)
    init : "elasticity" | "coons" | "poisson" | "laplace"
    techniques : validity techniques, subset of ("D", "C", "H") or "O" (see ``make_valid``)
    improve : run the quality improvement (Eq. 16)
    lambdas : (lambda_1, lambda_2) of Eq. 16
    poisson_ratio : elasticity initialisation
    parameters : "greville" | "uniform", node parameters of the initialisation (see ``initialise``)
    tol : relative face-matching tolerance
    seed : passed to the validity optimisation
    quiet : no progress bars
    validity_time_limit, improve_time_limit : seconds per stage (None / ``inf``: no time limit; the
        work is then bounded by counts alone, so the result does not depend on the machine's speed)
    validity_options : further keyword options of :func:`nurbsfit.solid.validity.make_valid`
        (``max_iterations``, ``max_rounds``: deterministic work limits of the validity stage)

    Returns
    -------
    SolidResult (``success=False`` when no valid volume was found; nothing is raised for that)
    """
    from .._progress import progress
    from .boundary import box_from_faces
    from .init import initialise
    from .quality import improve_quality_result, quality_metrics

    if isinstance(faces, (str, bytes, os.PathLike)):
        raise InputError(f"faces must be six boundary surfaces (a MultiPatch or a sequence), got the path "
                         f"{str(faces)!r}; read it first with nurbsfit.pipeline.load_faces", parameter="faces")
    seconds, cpu = {}, {}  # wall and CPU (process) seconds per stage
    tech = techniques if isinstance(techniques, str) else "".join(techniques)
    summary = {"input": str(name) if name is not None else type(faces).__name__,
               "init": init, "parameters": parameters, "techniques": tech, "improve": bool(improve),
               "lambdas": [float(x) for x in lambdas], "seed": int(seed)}
    metrics = {}
    stages = {}
    with progress(4, desc="solid", quiet=quiet) as bar:
        t, c = time.perf_counter(), time.process_time()
        bar.set_postfix_str("faces")
        box = box_from_faces(faces, tol=tol)
        seconds["faces"] = time.perf_counter() - t
        cpu["faces"] = time.process_time() - c
        summary.update({"n_control": list(box.n_control), "degrees": list(box.degrees),
                        "faces": [dict(s) for s in box.sources]})
        bar.update(1)

        t, c = time.perf_counter(), time.process_time()
        bar.set_postfix_str(f"initialise ({init})")
        initial = initialise(box, init, poisson_ratio=poisson_ratio, parameters=parameters)
        seconds["initialise"] = time.perf_counter() - t
        cpu["initialise"] = time.process_time() - c
        metrics["initial"] = quality_metrics(initial)
        stages["initial"] = stage_report(initial, metrics["initial"])
        bar.update(1)

        t, c = time.perf_counter(), time.process_time()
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
                               time_limit=validity_time_limit, **dict(validity_options or {}))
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
        cpu["validity"] = time.process_time() - c
        if valid is not None:
            metrics["valid"] = metrics["initial"] if valid is initial else quality_metrics(valid)
            stages["valid"] = stages["initial"] if valid is initial else stage_report(valid, metrics["valid"])
        bar.update(1)

        improved = None
        t, c = time.perf_counter(), time.process_time()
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
        cpu["improve"] = time.process_time() - c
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
    summary["cpu_seconds"] = {k: round(float(v), 4) for k, v in cpu.items()}
    return SolidResult(box, initial, valid, improved, success, summary, metrics)

