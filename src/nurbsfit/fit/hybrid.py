"""Hybrid optimisation of paper 1 §3.2: MEP (ERASMUS GA, Eq. 36) → DOP-I (knots, Eq. 37)
→ DOP-II (weights, Eq. 38).

:func:`hybrid_fit` runs the three stages on a :class:`~nurbsfit.param.Parametrization` (or a
prepared :class:`nurbsfit.fit.lsq.LeastSquaresProblem`) and returns a
:class:`~nurbsfit.fit.lsq.FitResult` (one :class:`~nurbsfit.fit.lsq.StageRecord` per stage);
:func:`nurbsfit.pipeline.surface.write_hybrid_outputs` writes ``convergence.png`` and ``history.json``.

* MEP: :func:`nurbsfit.fit.search.erasmus` minimises Φ (Eq. 34) over degrees, knot counts
  and knot genes; the fitness (:class:`LSQFitness`) is the least-squares core with unit
  weights; the violation of the rank condition Eq. 35 handed to the ADP penalty is the
  number of knot spans that hold no parameters (1 for another failure).  An individual
  with empty knot spans is recognised before any assembly (``O(r log N)``,
  :meth:`~nurbsfit.fit.lsq.LeastSquaresProblem.count_empty_spans`) and not solved: as in
  the paper's Remark 3.1 for the DOP, a point that fails Eq. 35 gets no objective value;
  the ADP penalty ranks it behind every feasible individual by its number of empty spans
  (*choice*; ``screen=False`` solves it anyway and penalises its Φ).  On the ear this
  halves the MEP's time (infeasible individuals were ~55 % of the evaluations, most of
  them at the upper knot counts) and the search ends at a better Φ.
* DOP-I / DOP-II: :mod:`nurbsfit.fit.refine` with exact gradients.
* Every stage is reported with f̃, Φ, the normalised merit of Eq. 45 (f̃ over the previous
  stage's f̃; 1 for the first stage), RMS and max true point-to-surface distance, seconds
  and evaluations.  f̃ of all stages comes from the same least-squares core; a DOP stage
  whose result is worse than its start (only by rounding: the DOP returns its start then)
  reports its start.

Overrides: ``degrees=(p1, p2)`` fixes the degrees in the search; ``n_knots`` (``r`` or
``(r1, r2)``) fixes the knot counts, ``knots=(tu, tv)`` (knot vectors) the counts and, with
``degrees``, the start; with degrees and knots the search is skipped and the DOP starts
from uniform knots (``n_knots``) or the given ones.
"""

from __future__ import annotations

import time
import numpy as np

from ..errors import InputError
from .lsq import FitResult, StageRecord, as_problem, solution_metrics
from .search import Genotype, default_knot_range, erasmus

__all__ = ["LSQFitness", "hybrid_fit"]


class LSQFitness:
    """Fitness of the MEP: ``genotype -> (Φ, feasible, info)`` with the least-squares core.

    Picklable (sent once to each worker process).  With ``screen`` (default), an individual
    whose knot spans leave some span without parameters (Eq. 35 fails) is returned as
    ``(inf, False, {"violation": number of empty spans})`` without a solve.
    """

    def __init__(self, problem, smoothing="paper", screen=True):
        self.problem = problem
        self.smoothing = smoothing
        self.screen = bool(screen)

    def __call__(self, g: Genotype):
        from ..spline.knots import clamped_knots

        iu, iv = g.interior_knots()
        p, q = g.degrees
        knots = (clamped_knots(p, iu), clamped_knots(q, iv))
        if self.screen:
            t0 = time.perf_counter()
            n_empty = self.problem.count_empty_spans((p, q), knots)
            if n_empty:  # Eq. 35 fails: no solve (Remark 3.1); ADP ranks it by its violation
                n_cp = (len(knots[0]) - p - 1) * (len(knots[1]) - q - 1)
                return float("inf"), False, {"violation": float(n_empty), "screened": True,
                                             "seconds": time.perf_counter() - t0, "n_cp": n_cp}
        sol = self.problem.solve((p, q), knots, smoothing=self.smoothing, check=False)
        n_empty = len(sol.empty_spans.get("u", [])) + len(sol.empty_spans.get("v", []))
        info = {"f_tilde": float(sol.f_tilde), "seconds": float(sol.seconds), "n_cp": sol.n_control_points}
        if not sol.ok:
            info["violation"] = float(max(n_empty, 1))
        return float(sol.phi), bool(sol.ok), info


def _stage(name, problem, sol, seconds, evaluations, reference, **kw) -> StageRecord:
    """The StageRecord of a stage ending at ``sol``, with its true point-to-surface distances."""
    from .distance import point_distances

    try:
        d = point_distances(sol.surface(), problem.points, problem.uv)
    except Exception as exc:  # a failed surface has no distances; keep the stage
        return StageRecord.of_solution(name, sol, seconds, evaluations, reference=reference,
                                       note=f"no distances: {exc}", **kw)
    return StageRecord.of_solution(name, sol, seconds, evaluations, reference=reference,
                                   rms_distance=float(np.sqrt(np.mean(d * d))), max_distance=float(d.max()), **kw)


def _counts_or_values(n_knots, knots):
    """(counts (r1, r2), interior values or None) from the ``n_knots`` / ``knots`` overrides."""
    if n_knots is not None and knots is not None:
        raise InputError("give at most one of n_knots=(r1, r2) (interior-knot counts) and knots=(tu, tv) "
                         "(knot vectors)", parameter="knots")
    if n_knots is not None:
        nk = (n_knots, n_knots) if np.isscalar(n_knots) else tuple(n_knots)
        if len(nk) != 2 or not all(np.isscalar(k) and int(k) == k and k >= 0 for k in nk):
            raise InputError(f"n_knots must be a count or two counts (r1, r2) of interior knots, got {n_knots!r}",
                             parameter="n_knots")
        return (int(nk[0]), int(nk[1])), None
    if knots is None:
        return None, None
    if np.isscalar(knots) or len(knots) != 2 or any(np.isscalar(k) for k in knots):
        raise InputError(f"knots=(tu, tv) takes two knot vectors (u, v), got {knots!r}; for interior-knot counts "
                         "use n_knots=(r1, r2)", parameter="knots")
    return None, tuple(np.asarray(k, dtype=float).ravel() for k in knots)


def hybrid_fit(data, *, degree_range=(1, 6), knot_range=None, weight_range=(1.0, 10.0), population=200,
               generations=150, jobs=None, seed=0, refine=True, smoothing="paper", quiet=False, degrees=None,
               n_knots=None, knots=None, executor=None, dop_max_iter=1000, screen=True, k_max=None) -> FitResult:
    """Fit a NURBS surface by the hybrid strategy of paper 1 §3.2 (MEP → DOP-I → DOP-II).

    Parameters
    ----------
    data : Parametrization or LeastSquaresProblem
        Points (N, 3) with their parameters (N, 2): a Parametrization (from
        :func:`nurbsfit.parametrize`, or ``Parametrization.from_points``), or a problem
        prepared once (:class:`~nurbsfit.fit.lsq.LeastSquaresProblem`, e.g. from points and uv).
    degree_range : (lo, hi)
        Degree bounds for both directions (paper §5: [1, 6]).
    knot_range : (lo, hi), optional
        Bounds on the number of interior knots per direction; default from the rule of
        paper §5 (:func:`nurbsfit.fit.search.default_knot_range`).
    weight_range : (lo, hi)
        Weight bounds of DOP-II (paper §5: [1, 10]).
    population, generations : int
        GA size (Table 3: 200, 150).
    jobs : int, optional
        Worker processes for the GA (default ``os.cpu_count()``).
    seed : int
        Seed of every random choice (same seed → same result for any ``jobs``).
    refine : bool
        Run DOP-I and DOP-II after the MEP.
    smoothing : "paper", "uniform" or float
        λ of Eq. 30 (varying with knots and weights, as the paper defines it), Eq. 30 at
        uniform knots of each species (:meth:`~nurbsfit.fit.lsq.LeastSquaresProblem.uniform_lambda`;
        fixed through the DOP), or a fixed value.
    quiet : bool
        No progress bars.
    degrees : (p1, p2), optional
        Fixed degrees (override).
    n_knots : int or (r1, r2), optional
        Fixed interior-knot counts (override).
    knots : (tu, tv) arrays, optional
        Knot vectors (interior values, or full clamped vectors with ``degrees``): their
        counts are fixed; with ``degrees`` the search is skipped and the DOP starts there.
    executor : concurrent.futures.Executor, optional
        Evaluate the GA's population with this executor instead of a process pool.
    dop_max_iter : int
        Iteration limit of each DOP step (Table 4: 1000, the default; with the other Table 4
        tolerances: 1e-6 on f̃, x and the gradient, ``100 N_DV`` evaluations).  On the ear
        DOP-II still gains at 1000 iterations (f̃ ÷ start: 0.81 at 100, 0.69 at 400, 0.65 at
        1000) at ~0.05–0.13 s per iteration; 100 is the quick setting.
    screen : bool
        Give individuals with empty knot spans no solve in the MEP (:class:`LSQFitness`).
    k_max : K_max rule of Eq. 34 when ``data`` is a Parametrization (default "paper")

    Returns
    -------
    FitResult
        ``stages``: StageRecords ``"MEP"``, ``"DOP-I"``, ``"DOP-II"`` (or ``"fixed"``, then the
        DOP stages); ``history``; ``seed``; ``solution`` (the final least-squares solve);
        ``metrics`` (:func:`~nurbsfit.fit.lsq.solution_metrics` with the final stage's
        distances, ``seconds`` and ``evaluations``).
    """
    from ..spline.knots import clamped_knots
    from .refine import model_for, refine_knots, refine_weights

    t_all = time.perf_counter()
    problem = as_problem(data, k_max=k_max)
    counts, values = _counts_or_values(n_knots, knots)
    if degrees is not None:
        degrees = (int(degrees[0]), int(degrees[1]))
    if values is not None:
        if degrees is not None:  # full clamped vectors or interior values -> interior values
            from .lsq import resolve_knots

            full = resolve_knots(values, degrees)
            values = tuple(t[p + 1:len(t) - p - 1] for t, p in zip(full, degrees))
        counts = (values[0].size, values[1].size)
    stages, history = [], {}
    evaluations = 0
    fixed = degrees is not None and counts is not None
    if fixed:
        t0 = time.perf_counter()
        if values is None:
            values = tuple(np.arange(1, r + 1) / (r + 1.0) for r in counts)
        p, q = degrees
        sol = problem.solve(degrees, (clamped_knots(p, values[0]), clamped_knots(q, values[1])), smoothing=smoothing)
        evaluations += 1
        stages.append(_stage("fixed", problem, sol, time.perf_counter() - t0, 1, None))
    else:
        t0 = time.perf_counter()
        deg_b = ((degrees[0],) * 2, (degrees[1],) * 2) if degrees is not None else degree_range
        if counts is not None:
            kn_b = ((counts[0],) * 2, (counts[1],) * 2)
        elif knot_range is not None:
            kn_b = knot_range
        else:
            kn_b = default_knot_range(problem.n_points)
        # load the compiled kernels once here, so that forked workers inherit them (~0.3 s each otherwise)
        problem.solve((1, 1), (clamped_knots(1, []), clamped_knots(1, [])), smoothing=smoothing, check=False)
        res = erasmus(LSQFitness(problem, smoothing, screen=screen), degree_range=deg_b, knot_range=kn_b, population=population,
                      generations=generations, seed=seed, jobs=jobs, executor=executor, quiet=quiet, desc="MEP")
        if not res.feasible:
            raise InputError("the genetic search found no surface meeting the rank condition (paper 1 Eq. 35); "
                             "narrow knot_range (fewer knots) or check the parametrization", parameter="knot_range")
        p, q = res.best.degrees
        iu, iv = res.best.interior_knots()
        sol = problem.solve((p, q), (clamped_knots(p, iu), clamped_knots(q, iv)), smoothing=smoothing)
        evaluations += res.evaluations
        history["mep"] = dict(res.history)
        history["mep"]["generation"] = list(range(len(res.history["best_phi"])))
        stages.append(_stage("MEP", problem, sol, time.perf_counter() - t0, res.evaluations, None,
                             extra={"cache_hits": int(res.requests - res.evaluations),
                                    "genotype": res.best.to_dict(),
                                    "profile": {str(k): v for k, v in res.profile.items()}}))
        values = (iu, iv)
    if refine and sol.ok:
        p, q = sol.degrees
        if smoothing == "uniform":
            # the species' λ, a number: the DOP objective is then the MEP's at fixed λ
            smoothing = problem.uniform_lambda((p, q), sol.interior_knots)
        model = model_for(problem, (p, q), smoothing)
        # DOP-I
        r1 = refine_knots(model, values, quiet=quiet, max_iter=dop_max_iter)
        sol1 = problem.solve((p, q), (clamped_knots(p, r1.interior[0]), clamped_knots(q, r1.interior[1])),
                             smoothing=smoothing)
        if sol1.f_tilde > sol.f_tilde:  # identical up to rounding; never report an increase
            sol1, r1.interior = sol, values
        evaluations += r1.evaluations
        history["dop1"] = r1.history
        stages.append(_stage("DOP-I", problem, sol1, r1.seconds, r1.evaluations, sol.f_tilde,
                             iterations=r1.iterations, message=r1.message))
        # DOP-II
        r2 = refine_weights(model, r1.interior, weight_range=weight_range, quiet=quiet, max_iter=dop_max_iter)
        w = r2.weights
        sol2 = problem.solve((p, q), sol1.knots, weights=w, smoothing=smoothing)
        if sol2.f_tilde > sol1.f_tilde:
            sol2 = sol1
        evaluations += r2.evaluations
        history["dop2"] = r2.history
        stages.append(_stage("DOP-II", problem, sol2, r2.seconds, r2.evaluations, sol1.f_tilde,
                             iterations=r2.iterations, message=r2.message))
        sol = sol2
    metrics = solution_metrics(sol, problem)
    metrics.update(rms_distance=stages[-1].rms_distance, max_distance=stages[-1].max_distance,
                   seconds=time.perf_counter() - t_all, evaluations=int(evaluations))
    return FitResult(surface=sol.surface(), metrics=metrics, stages=tuple(stages), seed=seed, solution=sol,
                     history=history, evaluations=int(evaluations))

