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
* Species choice (scan objective): the simplest species within
  :data:`SCAN_SPECIES_TOLERANCE` of the best Φ (:func:`~nurbsfit.fit.search.simplest_within`),
  after :func:`~nurbsfit.fit.search.search_simpler` has given every simpler species with
  fewer control points its uniform-knot individual and, where it can reach the tolerance, a
  deterministic knot search.  Without it the rule's input was "best individual *seen*",
  which depends on where the GA happened to go: femur4_patch0 went from 1,2 to 1,4 knots
  under 4× subdivision because the GA never visited (2, 3) with 1 × 1 or 1 × 2 knots there.
* DOP-I / DOP-II: :mod:`nurbsfit.fit.refine` with exact gradients.
* Roughness cap (scan objective, default smoothing; ``roughness_cap``).  The search picks
  the species with λ = λ̂N; the refinement then fits each knot vector, weight set and
  corrected parametrization with the smallest λ whose thin-plate energy J is at most
  J_cap, the energy of the plain least squares of the same net (uniform knots, λ = 0, the
  mapped uv): the most accurate fit that is no rougher than plain least squares (λ is the
  Lagrange multiplier of ``min residual s.t. J ≤ J_cap``).  J_cap and the rule are
  scale-free (J and J_cap are both length²) and size-free (both converge as the sampling
  gets denser).  Why not a fixed λ̂: measured against the uniform λ = 0 fit at the same
  net (``benchmarks/bench_hybrid.py``), λ̂N left the ear at RMS 0.54× with J 0.55× (λ too
  high: energy left unused) and femur4_patch0's 24-CP net at J 7.7× (λ far too low: a
  net that small has no wavelength that λ̂ = h⁴ damps, so the knots bought accuracy with
  roughness); a fixed λ̂N/3 gave the ear 0.43× but the face 1.26× and the femur patch
  14× the energy.  DOP-I still runs at λ̂N, and the cap's λ is found at its knots.  The
  knots hardly depend on λ: the ear's DOP-I knots found at λ ≈ 0, λ̂N/3 and λ̂N, all
  refitted at λ̂N, give RMS 0.691, 0.686 and 0.687.  Measured on the ear, face, terrain and
  femur patch (uniform start, cap, DOP-II, correction), running DOP-I at the cap's λ of its
  start instead gives final RMS ratios within ±0.02 of this: ear 0.386 against 0.405,
  terrain 0.661 / 0.656, face 0.600 / 0.597, femur 0.858 / 0.846.  It costs twice the
  iterations on the ear (211 against 98), because a lower λ leaves the knots more to do.
  Re-running DOP-I at the capped λ gained under 0.3 % of the merit.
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

import contextvars
import dataclasses
import functools
import os
import time

import numpy as np

from ..errors import InputError
from .lsq import FitResult, LeastSquaresProblem, StageRecord, as_problem, solution_metrics
from .objectives import check_objective, default_smoothing, objective_values, scan_problem, search_defaults
from .search import Genotype, erasmus

__all__ = ["LSQFitness", "hybrid_fit", "SCAN_WORK_POINTS", "correction_rounds"]

#: default ``work_points`` of :func:`hybrid_fit` for the scan objective (docs/performance.md)
SCAN_WORK_POINTS = 30_000


def correction_rounds(n_points: int) -> int:
    """Round cap of the default parameter correction for ``n_points`` points.

    :data:`~nurbsfit.fit.correction.CORRECTION_MAX_ROUNDS` rounds up to
    :data:`SCAN_WORK_POINTS` points, then the same work (rounds × points) at most, never
    fewer than 3 rounds: a round costs a projection and a solve on all points (~3 s on a
    250k-point scan, where 23 rounds doubled the whole fit's time), while the search and the
    DOP work on the subsample.
    """
    from .correction import CORRECTION_MAX_ROUNDS

    n = max(int(n_points), 1)
    return int(min(CORRECTION_MAX_ROUNDS, max(3, round(CORRECTION_MAX_ROUNDS * SCAN_WORK_POINTS / n))))
#: scan objective: species whose best Φ_s is within this relative margin of the best count as
#: equal, and the simplest of them is taken (``hybrid_fit(species_tolerance=...)``)
SCAN_SPECIES_TOLERANCE = 0.08


def _cap_energy(problem, degrees, counts, lam_floor) -> float:
    """J_cap: the thin-plate energy of uniform-knot, λ = 0 least squares of the net (degrees, counts)
    on ``problem``'s uv (λ = ``lam_floor`` where the λ = 0 system is singular)."""
    from ..spline.knots import clamped_knots

    kn = tuple(clamped_knots(d, np.arange(1, r + 1) / (r + 1.0)) for d, r in zip(degrees, counts))
    sol = problem.solve(tuple(degrees), kn, smoothing=0.0, check=False)
    if not (sol.ok and np.isfinite(sol.energy)):
        sol = problem.solve(tuple(degrees), kn, smoothing=float(lam_floor), check=False)
    return float(sol.energy)


def _capper(prob, degrees, j_cap, bounds, scale=1.0):
    """``(interior, weights, λ0) -> (λ, J, solution, fits)``: :func:`nurbsfit.fit.refine.capped_lambda` on ``prob``
    (λ in the full problem's units; ``scale`` converts it for a subsample)."""
    from ..spline.knots import clamped_knots
    from .refine import capped_lambda

    p, q = degrees

    def cap(interior, weights, lam0):
        kn = (clamped_knots(p, interior[0]), clamped_knots(q, interior[1]))

        def energy_at(lam):
            s_ = prob.solve((p, q), kn, weights=weights, smoothing=lam * scale, check=False)
            return (s_.energy if s_.ok else np.inf), s_

        return capped_lambda(energy_at, j_cap, lam0, lo=bounds[0], hi=bounds[1])

    return cap


class LSQFitness:
    """Fitness of the MEP: ``genotype -> (Φ, feasible, info)`` with the least-squares core.

    Picklable (sent once to each worker process).  With ``screen`` (default), an individual
    whose knot spans leave some span without parameters (Eq. 35 fails) is returned as
    ``(inf, False, {"violation": number of empty spans})`` without a solve.
    """

    def __init__(self, problem, smoothing="paper", screen=True, objective="paper"):
        self.problem = problem
        self.smoothing = smoothing
        self.screen = bool(screen)
        self.objective = check_objective(objective)  # Φ of Eq. 34 or of the scan objective (fit.objectives)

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
        ft, ph = _objective(self.objective, self.problem, sol)
        info = {"f_tilde": ft, "seconds": float(sol.seconds), "n_cp": sol.n_control_points}
        if not sol.ok:
            info["violation"] = float(max(n_empty, 1))
        return ph, bool(sol.ok), info


def _objective(objective, problem, sol):
    """(f̃, Φ) of ``objective`` for a solution (:func:`nurbsfit.fit.objectives.objective_values`)."""
    return objective_values(objective, f=sol.f, f_tilde_paper=sol.f_tilde, phi_paper=sol.phi,
                            n_points=problem.n_points, l_max=problem.l_max, degrees=sol.degrees,
                            interior=sol.interior_knots)


def _stage(name, problem, sol, seconds, evaluations, reference, objective="paper", extra=None,
           **kw) -> StageRecord:
    """The StageRecord of a stage ending at ``sol``, with its true point-to-surface distances.

    ``f_tilde``/``phi`` are the objective's (Eq. 34 or the scan objective); ``merit`` is Eq. 45
    (the paper's f̃ over the previous stage's) in both modes.
    """
    from .distance import point_distances

    extra = {"objective": objective, **(extra or {})}
    try:
        d = point_distances(sol.surface(), problem.points, problem.uv)
        rec = StageRecord.of_solution(name, sol, seconds, evaluations, reference=reference, extra=extra,
                                      rms_distance=float(np.sqrt(np.mean(d * d))), max_distance=float(d.max()), **kw)
    except Exception as exc:  # a failed surface has no distances; keep the stage
        rec = StageRecord.of_solution(name, sol, seconds, evaluations, reference=reference, extra=extra,
                                      note=f"no distances: {exc}", **kw)
    ft, ph = _objective(objective, problem, sol)
    return dataclasses.replace(rec, f_tilde=float(ft), phi=float(ph))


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


#: what :func:`hybrid_fit` has so far (problem, stages, last solution), for an interrupt
_SO_FAR: contextvars.ContextVar = contextvars.ContextVar("nurbsfit_hybrid_so_far")


def _note(**kw) -> None:
    so_far = _SO_FAR.get(None)
    if so_far is not None:
        so_far.update(kw)


def _best_so_far_on_interrupt(fit):
    """Ctrl-C / SIGTERM inside :func:`hybrid_fit` raises :class:`~nurbsfit.errors.FitInterrupted`
    whose ``partial`` is a FitResult of the last finished stage (or of the MEP's best individual
    so far), ``metrics["status"] == "interrupted"``; with nothing found yet, the plain interrupt."""

    @functools.wraps(fit)
    def wrapper(*args, **kwargs):
        from ..errors import FitInterrupted

        so_far: dict = {}
        token = _SO_FAR.set(so_far)
        try:
            return fit(*args, **kwargs)
        except KeyboardInterrupt as exc:
            partial = _partial_result(so_far, exc)
            if partial is None:
                raise
            raise FitInterrupted("hybrid fit interrupted", partial=partial) from exc
        finally:
            _SO_FAR.reset(token)

    return wrapper


def _partial_result(so_far, exc):
    """FitResult of what ``so_far`` holds (see :func:`_best_so_far_on_interrupt`), or None."""
    from ..spline.knots import clamped_knots

    problem, stages = so_far.get("problem"), list(so_far.get("stages", ()))
    sol = so_far.get("sol")
    search = getattr(exc, "partial", None)
    if problem is None:
        return None
    if sol is None and search is not None and search.feasible:  # interrupted in the MEP: its best so far
        p, q = search.best.degrees
        iu, iv = search.best.interior_knots()
        t0 = time.perf_counter()
        sol = problem.solve((p, q), (clamped_knots(p, iu), clamped_knots(q, iv)), smoothing=so_far["smoothing"])
        so_far.setdefault("history", {})["mep"] = dict(search.history)
        stages.append(_stage("MEP", problem, sol, time.perf_counter() - t0, search.evaluations, None,
                             so_far.get("objective", "paper"),
                             extra={"genotype": search.best.to_dict(), "stop_reason": "interrupted",
                                    "generations_run": int(search.generations_run)}))
    if sol is None or not sol.ok:
        return None
    metrics = solution_metrics(sol, problem)
    if stages:
        metrics.update(rms_distance=stages[-1].rms_distance, max_distance=stages[-1].max_distance)
    metrics.update(status="interrupted", evaluations=int(sum(st.evaluations for st in stages)))
    return FitResult(surface=sol.surface(), metrics=metrics, stages=tuple(stages), seed=so_far.get("seed", 0),
                     solution=sol, history=dict(so_far.get("history", {})),
                     evaluations=int(metrics["evaluations"]), uv=so_far.get("uv"))


@_best_so_far_on_interrupt
def hybrid_fit(data, *, degree_range=None, knot_range=None, weight_range=(1.0, 10.0), population=None,
               generations=150, jobs=None, seed=0, refine=True, smoothing=None, quiet=False, degrees=None,
               n_knots=None, knots=None, executor=None, dop_max_iter=1000, screen=True, k_max=None,
               objective="scan", correction=None, patience=None, screen_points=None,
               dop_stall="auto", work_points=None, sweep=None,
               species_tolerance=None, roughness_cap=None) -> FitResult:
    """Fit a NURBS surface by the hybrid strategy of paper 1 §3.2 (MEP → DOP-I → DOP-II).

    Parameters
    ----------
    data : Parametrization or LeastSquaresProblem
        Points (N, 3) with their parameters (N, 2): a Parametrization (from
        :func:`nurbsfit.parametrize`, or ``Parametrization.from_points``), or a problem
        prepared once (:class:`~nurbsfit.fit.lsq.LeastSquaresProblem`, e.g. from points and uv).
    degree_range : (lo, hi), optional
        Degree bounds for both directions; default (2, 6) for ``objective="scan"``, (1, 6)
        (paper §5) for ``"paper"`` (:func:`nurbsfit.fit.objectives.search_defaults`).
    knot_range : (lo, hi), optional
        Bounds on the number of interior knots per direction; default: up to N/CP ≥ 8
        (scan) or the rule of paper §5, N/CP ≥ 3 (:func:`nurbsfit.fit.search.default_knot_range`).
    weight_range : (lo, hi)
        Weight bounds of DOP-II (paper §5: [1, 10]).
    population, generations : int
        GA size (Table 3: 200, 150).  ``population`` default: 200 for ``objective="paper"``,
        :func:`nurbsfit.fit.search.default_population` (≤ 200, from the species space) for
        ``"scan"``.
    patience : int, optional
        Early stopping of the MEP after this many generations without a relative gain of
        1e-4 in the best Φ (:func:`nurbsfit.fit.search.erasmus`); default 15 for ``"scan"``,
        none for ``"paper"`` (0 also means none).
    screen_points : int, optional
        Multi-fidelity MEP (``"scan"`` with a numeric smoothing only, whose Φ_s is a mean and
        so comparable between point sets): individuals are screened on a stratified
        subsample of this many points (:func:`nurbsfit.fit.search.stratified_subsample`,
        seeded by ``seed``; λ scaled with the sample) and the best 10 % of each generation
        re-evaluated on all points.  Default ``max(4000, ⌈3N/8⌉)``, off when that is not
        below N; 0: off.
    jobs : int, optional
        Worker processes for the GA (default ``os.cpu_count()``).
    seed : int
        Seed of every random choice (same seed → same result for any ``jobs``).
    refine : bool
        Run DOP-I and DOP-II after the MEP.
    smoothing : "paper", "uniform" or float, optional
        Default: λ = λ̂ N for ``objective="scan"`` (:func:`nurbsfit.fit.objectives.scan_lambda`),
        ``"paper"`` for ``objective="paper"``.  λ of Eq. 30 (varying with knots and weights, as the paper defines it), Eq. 30 at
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
    work_points : int, optional
        Large scans (``"scan"`` with a numeric smoothing): the MEP and the DOP work on a
        stratified subsample of this many points (:func:`nurbsfit.fit.search.stratified_subsample`,
        seeded by ``seed``; λ scaled with it, so that Φ_s is the same mean); the stages' solves,
        distances and the parameter correction use all points.  Default
        :data:`SCAN_WORK_POINTS` (30,000: scans up to that size are fitted on all points); 0: off.
    dop_stall : (window, tol), None or "auto"
        Stall rule of each DOP step (:func:`nurbsfit.fit.refine.gain_stalled`): stop when the
        last ``window`` iterations lowered f̃ by less than ``tol`` relative, in total.
        ``"auto"`` (default): :data:`nurbsfit.fit.refine.SCAN_DOP_STALL` (10, 1e-3) for
        ``objective="scan"``, none for ``"paper"`` (Table 4's tolerances only).
    screen : bool
        Give individuals with empty knot spans no solve in the MEP (:class:`LSQFitness`).
    k_max : K_max rule of Eq. 34 when ``data`` is a Parametrization (default "paper")
    objective : "scan" or "paper"
        What the search and the DOP minimise: the scale- and size-free Φ_s (default) or
        Eq. 34 as published, the reproduction mode (:mod:`nurbsfit.fit.objectives`).
        With ``"scan"`` the problem's K_max is replaced by 1/L_max² (the stages' f̃, Φ
        are Φ_s's, ``merit`` is Eq. 45 in both modes).
    correction : bool, optional
        After the refinement, foot-point parameter correction with refits at fixed knots and
        weights (:func:`nurbsfit.fit.correction.correct_parameters`, rounds until one gains
        less than :data:`~nurbsfit.fit.correction.CORRECTION_TOL` relative, at most
        :func:`correction_rounds`), a stage ``"correction"``.  Default: on for ``objective="scan"``, off for ``"paper"``.
    sweep : bool, optional
        Seed the search with the best uniform-knot species of a deterministic coordinate
        search (:func:`nurbsfit.fit.search.species_sweep`, on the screening subsample).  Default
        on for ``"scan"`` (its result is then stable under resampling of the same shape and at
        least as good as the best uniform species), off for ``"paper"`` (the paper's random
        initial population).
    species_tolerance : float, optional
        The MEP's result is the simplest species (degrees closest to bicubic, then the fewest
        control points) whose best Φ lies within this relative margin of the best Φ found
        (:func:`nurbsfit.fit.search.simplest_within`); default
        :data:`SCAN_SPECIES_TOLERANCE` for ``"scan"``, 0 (the best individual, as the paper)
        for ``"paper"``.  Before the choice, the species simpler than the pick get a short
        deterministic search of their own on all (work) points
        (:func:`nurbsfit.fit.search.search_simpler`: uniform knots, then a coordinate search
        of the knot genes where the tolerance is within reach), so that the rule compares
        species that were all searched, not only those the GA happened to visit (the MEP
        stage's ``extra["simpler_search"]``: evaluations and seconds).
    roughness_cap : bool, optional
        After the search, every fit (DOP-I's knots, DOP-II and its weights, each correction
        round; DOP-I's knot search itself stays at the search's λ) takes the smallest
        λ whose result is no rougher than the plain least squares of its net: thin-plate
        energy J ≤ J of uniform knots, λ = 0, same degrees and counts, same uv (:func:`_cap_energy`,
        :func:`nurbsfit.fit.refine.capped_lambda`; λ within λ̂N × 10^±4).  It is the most
        accurate fit within that roughness (module docstring, "Roughness cap").  Default: on
        for ``"scan"`` with the default smoothing, off otherwise (the search and any given λ
        keep their λ throughout).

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
    objective = check_objective(objective)
    smoothing_default = smoothing is None
    if smoothing is None:
        smoothing = default_smoothing(objective, problem.n_points)
    defaults = search_defaults(objective, problem.n_points)
    if degree_range is None:
        degree_range = defaults["degree_range"]
    if objective == "scan":
        problem = scan_problem(problem)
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
    # the search and the DOP work on a stratified subsample of large scans (λ scaled with it, so
    # that Φ_s, a mean, is the same function); every stage's solve and figures use all points
    numeric_scan = objective == "scan" and np.isscalar(smoothing) and not isinstance(smoothing, str)
    work, work_smoothing, n_work = problem, smoothing, 0
    if work_points is None:
        work_points = SCAN_WORK_POINTS if numeric_scan else 0
    if int(work_points) < 0:
        raise InputError(f"work_points must be >= 0 (0: all points), got {work_points}", parameter="work_points")
    if numeric_scan and 0 < int(work_points) < problem.n_points:
        from .search import stratified_subsample

        widx = stratified_subsample(problem.uv, int(work_points), seed=seed)
        work = LeastSquaresProblem(problem.points[widx], problem.uv[widx], l_max=problem.l_max, k_max=problem.k_max)
        work_smoothing = float(smoothing) * len(widx) / problem.n_points
        n_work = len(widx)
    _note(problem=problem, smoothing=smoothing, stages=stages, history=history, seed=seed, objective=objective)
    fixed = degrees is not None and counts is not None
    if fixed:
        t0 = time.perf_counter()
        if values is None:
            values = tuple(np.arange(1, r + 1) / (r + 1.0) for r in counts)
        p, q = degrees
        sol = problem.solve(degrees, (clamped_knots(p, values[0]), clamped_knots(q, values[1])), smoothing=smoothing)
        evaluations += 1
        stages.append(_stage("fixed", problem, sol, time.perf_counter() - t0, 1, None, objective))
        _note(sol=sol)
    else:
        t0 = time.perf_counter()
        deg_b = ((degrees[0],) * 2, (degrees[1],) * 2) if degrees is not None else degree_range
        if counts is not None:
            kn_b = ((counts[0],) * 2, (counts[1],) * 2)
        elif knot_range is not None:
            kn_b = knot_range
        else:
            kn_b = defaults["knot_range"]
        # load the compiled kernels once here, so that forked workers inherit them (~0.3 s each otherwise)
        problem.solve((1, 1), (clamped_knots(1, []), clamped_knots(1, [])), smoothing=smoothing, check=False)
        fitness = LSQFitness(work, work_smoothing, screen=screen, objective=objective)
        sub_fit, n_sub, idx = None, work.n_points, None
        if numeric_scan:
            n_sub = screen_points if screen_points is not None else max(4000, -(-3 * work.n_points // 8))
            if 0 < n_sub < work.n_points:
                from .search import stratified_subsample

                idx = stratified_subsample(work.uv, n_sub, seed=seed)
                sub = LeastSquaresProblem(work.points[idx], work.uv[idx], l_max=work.l_max, k_max=work.k_max)
                sub_fit = LSQFitness(sub, float(smoothing) * len(idx) / problem.n_points, screen=screen,
                                     objective=objective)
        if population is None:
            from .search import default_population

            population = 200 if objective == "paper" else default_population(deg_b, kn_b)
        if patience is None:
            patience = 15 if objective == "scan" else 0
        if sweep is None:
            sweep = objective == "scan"
        seeds, n_sweep, t_sweep = [], 0, time.perf_counter()
        if sweep:  # the best uniform-knot species seed the search (stable species choice, never worse)
            from .search import species_sweep

            # in local worker processes; with a given executor (a dask cluster) in this process, as
            # before, so that the cluster gets the prepared problem once per run (the MEP's scatter)
            seeds, n_sweep = species_sweep(sub_fit or fitness, deg_b, kn_b, keep=max(1, population // 10),
                                           jobs=1 if executor is not None else
                                           (os.cpu_count() or 1) if jobs is None else jobs)
        t_sweep = time.perf_counter() - t_sweep
        res = erasmus(fitness, degree_range=deg_b, knot_range=kn_b, population=population,
                      generations=generations, seed=seed, jobs=jobs, executor=executor, quiet=quiet, desc="MEP",
                      patience=patience or None, screen_fitness=sub_fit, initial=seeds)
        if not res.feasible:
            raise InputError("the genetic search found no surface meeting the rank condition (paper 1 Eq. 35); "
                             "narrow knot_range (fewer knots) or check the parametrization", parameter="knot_range")
        if species_tolerance is None:
            species_tolerance = SCAN_SPECIES_TOLERANCE if objective == "scan" else 0.0
        chosen, simpler = res.best, None
        if float(species_tolerance) > 0 and res.species_best:
            from .search import search_simpler, simplest_within

            t_simpler = time.perf_counter()
            species_best, n_simpler = search_simpler(fitness, res.species_best, float(species_tolerance),
                                                     deg_b, kn_b)
            res.species_best = species_best
            evaluations += n_simpler
            simpler = {"evaluations": int(n_simpler), "seconds": float(time.perf_counter() - t_simpler)}
            pick = simplest_within(species_best, float(species_tolerance))
            if pick is not None:
                chosen = pick[1]
        runners = sorted(res.species_best.items(), key=lambda kv: kv[1][0])[:8]
        p, q = chosen.degrees
        iu, iv = chosen.interior_knots()
        sol = problem.solve((p, q), (clamped_knots(p, iu), clamped_knots(q, iv)), smoothing=smoothing)
        evaluations += res.evaluations
        history["mep"] = dict(res.history)
        history["mep"]["generation"] = list(range(len(res.history["best_phi"])))
        stages.append(_stage("MEP", problem, sol, time.perf_counter() - t0, res.evaluations, None, objective,
                             extra={"cache_hits": int(res.requests - res.evaluations),
                                    "genotype": chosen.to_dict(),
                                    "species_tolerance": float(species_tolerance),
                                    "simpler_search": simpler,
                                    "best_species": list(res.best.degrees + res.best.n_knots),
                                    "runners_up": [{"species": list(k), "phi": float(v[0])} for k, v in runners],
                                    "profile": {str(k): v for k, v in res.profile.items()},
                                    "population": int(population), "generations_run": int(res.generations_run),
                                    "stop_reason": res.stop_reason, "patience": int(patience or 0),
                                    "screen_points": int(len(idx) if idx is not None else 0),
                                    "work_points": int(n_work),
                                    "full_evaluations": int(res.full_evaluations),
                                    "sweep": {"evaluations": int(n_sweep), "seconds": float(t_sweep),
                                              "seeds": [list(g.degrees + g.n_knots) for g in seeds]}}))
        _note(sol=sol)
        values = (iu, iv)
    if isinstance(dop_stall, str):
        if dop_stall != "auto":
            raise InputError(f"dop_stall must be 'auto', None or (window, tol), got {dop_stall!r}",
                             parameter="dop_stall")
        from .refine import SCAN_DOP_STALL

        dop_stall = SCAN_DOP_STALL if objective == "scan" else None
    if roughness_cap is None:
        roughness_cap = numeric_scan and smoothing_default
    cap_info, j_cap, cap_bounds = None, None, None
    if refine and sol.ok:
        p, q = sol.degrees
        if smoothing == "uniform":
            # the species' λ, a number: the DOP objective is then the MEP's at fixed λ
            smoothing = problem.uniform_lambda((p, q), sol.interior_knots)
        model = model_for(work, (p, q), work_smoothing if work is not problem else smoothing)
        if work is not problem and not model.knots(np.asarray(values[0], float), np.asarray(values[1], float),
                                                   grad=False).ok:
            model = model_for(problem, (p, q), smoothing)  # a span empty in the subsample: all points
        capping = (bool(roughness_cap) and np.isscalar(smoothing) and not isinstance(smoothing, str)
                   and float(smoothing) > 0)  # its λ range is relative to the search's λ
        if capping:  # the roughness cap (module docstring): λ per fit, J ≤ J_cap
            from .refine import CAP_LAMBDA_SPAN

            lam_s = float(smoothing)
            cap_bounds = (lam_s * 10.0 ** -CAP_LAMBDA_SPAN, lam_s * 10.0 ** CAP_LAMBDA_SPAN)
            j_cap = _cap_energy(problem, (p, q), sol.interior_knots, cap_bounds[0])
            capping = bool(np.isfinite(j_cap) and j_cap > 0)  # a plane's energy is 0: nothing to cap
        if capping:
            m_prob = work if model.Q.shape[0] == work.n_points else problem
            m_scale = m_prob.n_points / problem.n_points
            capper = _capper(m_prob, (p, q), j_cap, cap_bounds, m_scale)
            cap_info = {"energy_cap": j_cap, "lambda_search": lam_s, "lambda_bounds": list(cap_bounds), "fits": 0}
        # DOP-I, at the search's λ (the knots hardly depend on λ: module docstring)
        r1 = refine_knots(model, values, quiet=quiet, max_iter=dop_max_iter, stall=dop_stall)
        lam_1 = smoothing
        if capping:
            lam_1, _, _, n_fits = capper(r1.interior, None, lam_s)
            cap_info["fits"] += int(n_fits)
            cap_info["lambda_dop1"] = float(lam_1)
        sol1 = problem.solve((p, q), (clamped_knots(p, r1.interior[0]), clamped_knots(q, r1.interior[1])),
                             smoothing=lam_1)
        if not capping and sol1.f_tilde > sol.f_tilde:  # identical up to rounding; never report an increase
            sol1, r1.interior = sol, values
        evaluations += r1.evaluations
        history["dop1"] = r1.history
        stages.append(_stage("DOP-I", problem, sol1, r1.seconds, r1.evaluations, sol.f_tilde, objective,
                             iterations=r1.iterations, message=r1.message,
                             extra={"lambda": float(sol1.lam), "energy": float(sol1.energy)}))
        _note(sol=sol1)
        # DOP-II, at the cap's λ of DOP-I's knots
        if capping:
            model.smoothing = lam_1 * m_scale
        r2 = refine_weights(model, r1.interior, weight_range=weight_range, quiet=quiet, max_iter=dop_max_iter,
                            stall=dop_stall)
        w = r2.weights
        lam_2 = lam_1
        if capping:
            lam_2, _, _, n_fits = capper(r1.interior, w, lam_1)
            cap_info["fits"] += int(n_fits)
        sol2 = problem.solve((p, q), sol1.knots, weights=w, smoothing=lam_2)
        if (sol2.data_term > sol1.data_term) if capping else (sol2.f_tilde > sol1.f_tilde):
            sol2 = sol1
        evaluations += r2.evaluations
        history["dop2"] = r2.history
        stages.append(_stage("DOP-II", problem, sol2, r2.seconds, r2.evaluations, sol1.f_tilde, objective,
                             iterations=r2.iterations, message=r2.message,
                             extra={"lambda": float(sol2.lam), "energy": float(sol2.energy),
                                    **({"roughness_cap": cap_info} if cap_info else {})}))
        sol = sol2
        _note(sol=sol)
    surface = sol.surface() if np.all(np.isfinite(sol.control_points)) else None
    final_uv = None
    if (objective == "scan" if correction is None else correction) and sol.ok:
        from .correction import CORRECTION_TOL, correct_parameters
        from .distance import point_distances

        t0 = time.perf_counter()
        cr = correct_parameters(surface, problem.points, problem.uv, faces=problem.faces, smoothing=sol.lam,
                                l_max=problem.l_max, rounds=correction_rounds(problem.n_points),
                                tol=CORRECTION_TOL, roughness_cap=j_cap if cap_info else None,
                                lambda_bounds=cap_bounds)
        d = point_distances(cr.surface, problem.points, cr.uv)
        ft, ph = _objective(objective, problem, cr.solution)
        rms = float(np.sqrt(np.mean(d * d)))
        kept = bool(cr.solution.ok and rms < stages[-1].rms_distance)
        rec = StageRecord.of_solution("correction", cr.solution, time.perf_counter() - t0, len(cr.history) - 1,
                                      rms_distance=rms, max_distance=float(d.max()),
                                      extra={"objective": objective, "rounds": cr.history, "kept": kept,
                                             "lambda": float(cr.solution.lam),
                                             "energy": float(cr.solution.energy)})
        stages.append(dataclasses.replace(rec, f_tilde=float(ft), phi=float(ph)))
        evaluations += len(cr.history) - 1
        if kept:
            surface, sol, final_uv = cr.surface, cr.solution, cr.uv
            problem = LeastSquaresProblem(problem.points, cr.uv, l_max=problem.l_max, k_max=problem.k_max)
            _note(sol=sol, uv=final_uv, problem=problem)
    metrics = solution_metrics(sol, problem)
    last = next(r for r in reversed(stages) if r.name != "correction" or r.extra.get("kept"))
    metrics.update(rms_distance=last.rms_distance, max_distance=last.max_distance,
                   seconds=time.perf_counter() - t_all, evaluations=int(evaluations))
    return FitResult(surface=surface, metrics=metrics, stages=tuple(stages), seed=seed, solution=sol,
                     history=history, evaluations=int(evaluations), uv=final_uv)

