"""Knot refinement (DOP-I) of a poly-NURBS as a whole (paper 1 §4, Eq. 40–44): the deterministic phase.

After the genetic search (:mod:`nurbsfit.fit.multipatch_search`) has fixed the degree and the
number of interior knots of every class of coupled directions
(:func:`~nurbsfit.fit.multipatch.direction_classes`), the knot *values* are refined with the
degrees, counts and the maps kept.  The variables are the interior knots of every class — one
knot vector per class, so every member direction of a class (both sides of every seam it runs
along, mirrored where a member runs against the reference direction) keeps the same vector and
the C0/C1 seams stay exact.  A class reversed onto itself by a cycle of seams (``symmetric``)
moves its knots in mirrored pairs (its middle knot, when r is odd, stays at ½).

Objective: the search's f̃ (:func:`nurbsfit.fit.multipatch_search.poly_objective`), i.e. ONE
constrained least-squares solve of all patches and the thin-plate term at the same λ:

    f̃ = ( Σ_i |S_i(u_k) − Q_k|² / N + λ/N Σ_i J_i ) / L_max²

(the knot counts are fixed here, so the parsimony factor n_free^½ of Φ is a constant).

Method (*choice*): a coordinate (pattern) search directly on the knot values, not a gradient
method.  Why: the analytic gradient of the one-patch DOP-I (:mod:`nurbsfit.fit._gradients`)
does not carry over as is — the C1 elimination map ``T`` of the seams itself depends on the
knot spacing next to every seam (the cross-derivative factors), and a finite-difference
gradient needs 2 × (number of knots) full solves per step; the previous attempt (L-BFGS-B with
finite differences on the duck) gained nothing within 15 s.  With a few tens of knots a
coordinate search with an adaptive step per knot costs about as many solves per sweep as one
finite-difference gradient, but every solve can be accepted at once.  Per knot ``k`` between its
neighbours ``a < k < b`` the trial points are ``k ± s (min(k − a, b − k))`` with a step factor
``s`` (start ``step``, ×1.5 after a success, ×0.5 after a failure, at most 0.9 so that the
ordering is kept with a margin); the knot's last successful direction is tried first and
accepted at once when it lowers f̃, the opposite one only when it does not (one solve per
knot where the descent direction persists, two otherwise).
Stopping: ``time_limit`` seconds (checked before every solve; or a budget of solves,
``max_evaluations``), ``max_sweeps``, or a sweep whose
relative gain is below ``stall_tol`` (the gain-stall rule).  It never returns worse than its
start (only improvements are accepted).

Measured (``benchmarks/bench_closed.py --dop``, search without / with DOP-I in one run, 5 s,
2-core machine under load): f̃ gain duck 10.7 % (41 solves, 5.7 s), femur_gfx 9.3 % (39, 5.5 s),
tooth_molar_t8 37.5 % (41, 3.8 s, stalled), torus_oded 17.8 % (75, 5.2 s); after the parameter
correction RMS / max % of the diagonal 0.165/1.56 -> 0.154/1.40 (duck), 0.138/0.95 -> 0.126/0.90
(femur), 0.605/4.23 -> 0.506/2.20 (tooth), 0.022/0.14 -> 0.019/0.10 (torus); seams watertight
(gaps <= 3e-16 of the diagonal), STEP solids valid (volume error < 1.3 %, tooth 0.18 -> 0.49 %).
The time limit makes the result depend on the machine's speed (as the search's own limit does).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

__all__ = ["PolyRefineResult", "refine_poly_knots"]


@dataclass(frozen=True, eq=False)
class PolyRefineResult:
    """Outcome of :func:`refine_poly_knots`.

    Attributes
    ----------
    interior_knots : list of (r_c,) arrays, the refined interior knots per class
    degrees, knots : per-patch degrees and full knot vectors (``expand_class_genes``)
    f_tilde_before, f_tilde : f̃ of the start and of the result
    info_before, info : the objective's figures (``rms`` normalised units, ``n_free``)
    evaluations : int;  sweeps : int;  stop_reason : str;  seconds : float
    history : list of f̃ after each sweep
    """

    interior_knots: list
    degrees: list
    knots: list
    f_tilde_before: float
    f_tilde: float
    info_before: dict
    info: dict
    evaluations: int
    sweeps: int
    stop_reason: str
    seconds: float
    history: list = field(default_factory=list)

    @property
    def gain(self) -> float:
        """Relative decrease of f̃, ``1 - f̃ / f̃_before``."""
        return 1.0 - self.f_tilde / self.f_tilde_before if self.f_tilde_before > 0 else 0.0


def _free_indices(r, symmetric):
    """Indices of the knots that are variables (a symmetric class: the first half, the rest mirrored)."""
    return list(range(r // 2)) if symmetric else list(range(r))


def _set_knot(ik, j, value, symmetric):
    out = np.array(ik, float)
    out[j] = value
    if symmetric:
        out[len(out) - 1 - j] = 1.0 - value
    return out


def refine_poly_knots(points, uv, *, classes, interfaces, degrees, interior_knots, continuity: str = "C1",
                      weight=None, l_max=None, time_limit: float | None = 5.0, max_sweeps: int = 10,
                      stall_tol: float = 1e-3, step: float = 0.3, max_evaluations: int | None = None
                      ) -> PolyRefineResult:
    """Refine the interior knot values of every class of coupled directions (module docstring).

    Parameters
    ----------
    points, uv : lists of (N_i, 3) and (N_i, 2) arrays per patch (the maps of the layout)
    classes : output of :func:`~nurbsfit.fit.multipatch.direction_classes`
    interfaces : the layout's interfaces
    degrees : (n_classes,) ints;  interior_knots : list of increasing (r_c,) arrays in ]0, 1[
    continuity : "C0" | "C1"
    weight : λ̂ of the objective (default ``SCAN_SMOOTHING``);  l_max : L_max (default 1)
    time_limit : float seconds or None (no solve starts after it);  max_sweeps : int
    stall_tol : stop after a sweep of relative gain below this
    step : initial step factor (fraction of the smaller neighbouring gap)
    max_evaluations : int or None, a budget of solves (the start's included) instead of or with the
        time limit: with ``time_limit=None`` the result does not depend on the machine's speed

    Returns
    -------
    PolyRefineResult
    """
    from .multipatch import expand_class_genes
    from .multipatch_search import poly_objective

    t0 = time.perf_counter()
    if len(degrees) != len(classes) or len(interior_knots) != len(classes):
        raise InputError(f"give one degree and one interior knot array per class ({len(classes)}), got "
                         f"{len(degrees)} and {len(interior_knots)}", parameter="interior_knots")
    if not 0.0 < step < 1.0:
        raise InputError(f"step must be in ]0, 1[, got {step}", parameter="step")
    ks = []
    for c, ik in enumerate(interior_knots):
        ik = np.asarray(ik, float).ravel()
        if ik.size and (np.any(np.diff(ik) <= 0) or ik[0] <= 0.0 or ik[-1] >= 1.0):
            raise InputError(f"interior knots of class {c} must increase strictly inside ]0, 1[, got {ik.tolist()}",
                             parameter="interior_knots")
        ks.append(ik)
    degrees = [int(p) for p in degrees]
    n_eval = [0]

    def objective(kk):
        n_eval[0] += 1
        try:
            return poly_objective(degrees, kk, points=points, uv=uv, classes=classes, interfaces=interfaces,
                                  continuity=continuity, weight=weight, l_max=l_max)
        except Exception as exc:  # a singular system: not an acceptable move
            return float("inf"), {"reason": str(exc)[:200]}

    def over():
        return ((time_limit is not None and time.perf_counter() - t0 > time_limit)
                or (max_evaluations is not None and n_eval[0] >= int(max_evaluations)))

    f0, info0 = objective(ks)
    f, info = f0, info0
    steps = {(c, j): float(step) for c, ik in enumerate(ks) for j in _free_indices(len(ik), classes[c]["symmetric"])}
    signs: dict = {}
    hist, reason, sweep = [], "max_sweeps", 0
    out_of_time = False
    for sweep in range(1, int(max_sweeps) + 1):
        f_start = f
        for (c, j), s in list(steps.items()):
            if over():
                out_of_time = True
                break
            ik = ks[c]
            a = ik[j - 1] if j > 0 else 0.0
            b = ik[j + 1] if j + 1 < len(ik) else 1.0
            if classes[c]["symmetric"]:
                b = min(b, 0.5 if len(ik) % 2 == 0 else ik[len(ik) // 2])  # stays left of its mirror
                if len(ik) % 2 == 0 and j == len(ik) // 2 - 1:
                    b = 0.5
            h = s * min(ik[j] - a, b - ik[j])
            best = None
            sign = signs.get((c, j), 1.0)
            for dirn in (sign, -sign):       # the last successful direction first; the other only if it fails
                if over():
                    out_of_time = True
                    break
                trial = list(ks)
                trial[c] = _set_knot(ik, j, ik[j] + dirn * h, classes[c]["symmetric"])
                ft, it = objective(trial)
                if ft < f:
                    best = (ft, it, trial)
                    signs[(c, j)] = dirn
                    break
            if best is not None:
                f, info, ks = best[0], best[1], best[2]
                steps[(c, j)] = min(0.9, s * 1.5)
            else:
                steps[(c, j)] = s * 0.5
            if out_of_time:
                break
        hist.append(float(f))
        if out_of_time:
            reason = "time_limit" if time_limit is not None and time.perf_counter() - t0 > time_limit else "evaluations"
            break
        if not f < f_start * (1.0 - stall_tol):
            reason = "stall"
            break
    degs, kn = expand_class_genes(classes, len(points), degrees, ks)
    return PolyRefineResult(interior_knots=[k.copy() for k in ks], degrees=degs, knots=kn, f_tilde_before=float(f0),
                            f_tilde=float(f), info_before=dict(info0), info=dict(info), evaluations=n_eval[0],
                            sweeps=sweep, stop_reason=reason, seconds=time.perf_counter() - t0, history=hist)
