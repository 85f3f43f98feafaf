"""Tolerance mode: the surface with the fewest control points whose largest point-to-surface
distance is at most T.

The question a CAD user asks is "the lightest surface within T", not "the best surface for a
merit". The search has three steps, each a plain least-squares solve of :mod:`.lsq`:

1. **Grow** (error-driven knot insertion, in the spirit of The NURBS Book §9.4.1's
   approximation to within a tolerance, but on scattered data): start from one interior knot per
   direction; after every fit, the true distances (Newton closest point, :mod:`.distance`) of
   the points beyond T are summed per knot span in u and in v, and the worst spans of either
   direction (those with at least 30 % of the worst span's excess, at most a quarter of the
   spans per step) are halved. Knots go where the shape needs them, not everywhere, which is
   what makes this lighter than a uniform net: a uniform net must be as fine everywhere as the
   worst feature needs.
2. **Correct** (optional, :func:`nurbsfit.fit.correction.correct_parameters` when available):
   foot-point parameters of the feasible surface, so that the next fits measure the true
   distance rather than the mapped-parameter residual.  Two rounds.  More rounds lower the
   corrected surface's max distance further but do not give fewer control points after the
   prune: with the continuous rounds (``benchmarks/bench_tolerance.py``, T = 1 % and 0.5 %)
   2 / 5 / 10 rounds gave ear 572 / 644 / 644 and 1240 / 1280 / 1190, face 272 / 270 / 255
   and 484 / 575 / 483, the demo scan 42 / 42 / 42 and 130 / 130 / 120, terrain 255 / 340 /
   340 and 768 / 825 / 690 (sums 3763 / 4106 / 3764): the greedy removal ends elsewhere from
   other parameters, and no count wins everywhere.  Against the earlier Newton rounds the
   same 2 rounds gave the same counts except the ear (644 -> 572 at 1 %, where the Newton
   rounds' refit broke T and was dropped; 1395 -> 1240 at 0.5 %).
3. **Prune** (greedy knot removal): every interior knot is tried for removal, in turn, and
   dropped where the refit still meets T; passes repeat until none can go. A removal is first
   screened by the residual at the parameters (an upper bound of the true distance, so a pass
   is conclusive without the Newton projection); only the doubtful ones are projected.

The smoothing is a fixed small thin-plate weight ``λ = rel_smoothing × λ_uniform`` (Eq. 30 at
uniform knots of the same counts), enough to keep the normal equations well-posed where a knot
span holds few points, far too small to move a surface that meets T.

The max distance is not monotone in the knot count (the benchmark
``benchmarks/bench_tolerance.py`` shows it for uniform nets), so every candidate is checked
by its own fit and the search never assumes monotonicity.
"""

from __future__ import annotations

import dataclasses
import re
import time
import warnings

import numpy as np

from ..errors import InputError, NurbsfitWarning
from ..spline.knots import clamped_knots
from .distance import closest_points, param_residuals
from .lsq import FitResult, LeastSquaresProblem, StageRecord, as_problem, solution_metrics

__all__ = ["fit_to_tolerance", "parse_tolerance", "resolve_tolerance"]


def parse_tolerance(spec):
    """``("length", T)`` for a number, ``("relative", f)`` for ``"F%"`` (F percent of the diagonal).

    Raises
    ------
    InputError
        for anything else, or a value that is not finite and positive.
    """
    if isinstance(spec, str):
        text = spec.strip()
        m = re.fullmatch(r"([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*%", text)
        if m:
            f = float(m.group(1)) / 100.0
            if not (np.isfinite(f) and f > 0):
                raise InputError(f"tolerance must be a positive percentage, got {spec!r}", parameter="tolerance")
            return ("relative", f)
        try:
            spec = float(text)
        except ValueError:
            raise InputError(f"tolerance must be a length (e.g. 0.05) or a percentage of the bounding-box "
                             f"diagonal (e.g. 0.1%), got {spec!r}", parameter="tolerance") from None
    try:
        t = float(spec)
    except (TypeError, ValueError):
        raise InputError(f"tolerance must be a number or a percentage string, got {spec!r}",
                         parameter="tolerance") from None
    if not (np.isfinite(t) and t > 0):
        raise InputError(f"tolerance must be a finite length > 0, got {spec!r}", parameter="tolerance")
    return ("length", t)


def resolve_tolerance(spec, bbox_diagonal: float) -> float:
    """The tolerance as a length: a number as given, ``"F%"`` as F/100 × the bounding-box diagonal."""
    kind, value = parse_tolerance(spec)
    return value * float(bbox_diagonal) if kind == "relative" else value


class _Fitter:
    """Solves at given interior knots; caches nothing but the problem and the rule for λ."""

    def __init__(self, problem, degrees, rel_smoothing):
        self.problem = problem
        self.degrees = degrees
        self.rel = float(rel_smoothing)
        self.solves = 0

    def lam(self, iu, iv):
        if self.rel <= 0:
            return 0.0
        return self.rel * self.problem.uniform_lambda(self.degrees, (len(iu), len(iv)))

    def solve(self, iu, iv, weights=None):
        """The fit at these interior knots; where a knot span holds too few points for the
        system to be regular at the small λ, λ grows (×100, three times at most)."""
        p, q = self.degrees
        knots = (clamped_knots(p, iu), clamped_knots(q, iv))
        lam = self.lam(iu, iv)
        for _ in range(4):
            self.solves += 1
            sol = self.problem.solve((p, q), knots, weights=weights, smoothing=lam, residual="fast", check=False)
            if sol.ok and np.all(np.isfinite(sol.control_points)):
                return sol, sol.surface()
            if lam <= 0:
                break
            lam *= 100.0
        return None, None

    def distances(self, surface):
        return closest_points(surface, self.problem.points, self.problem.uv)[0]

    def meets(self, surface, tol):
        """(meets T, distances or None): residuals at the parameters first (an upper bound)."""
        r = param_residuals(surface, self.problem.points, self.problem.uv)
        if r.max() <= tol:
            return True, r
        d = self.distances(surface)
        return bool(d.max() <= tol), d


def _split(iu, iv, uv, d, tol, grow, min_points):
    """Halve the spans with the most excess distance; a half must keep ``min_points`` parameters."""
    viol = d > tol
    ex = d[viol] - tol
    su = np.searchsorted(iu, uv[viol, 0], side="right")
    sv = np.searchsorted(iv, uv[viol, 1], side="right")
    score = (np.bincount(su, weights=ex, minlength=len(iu) + 1), np.bincount(sv, weights=ex, minlength=len(iv) + 1))
    top = max(score[0].max(), score[1].max())
    out = []
    for interior, s in zip((iu, iv), score):
        edges = np.concatenate([[0.0], interior, [1.0]])
        k = max(1, int(grow * (len(interior) + 1)))
        x = np.sort(uv[:, len(out)])
        new = []
        for j in np.argsort(-s, kind="stable"):
            if len(new) >= k or not s[j] > 0:
                break
            if s[j] < 0.3 * top and new:
                break
            a, m, b = edges[j], 0.5 * (edges[j] + edges[j + 1]), edges[j + 1]
            lo_i, hi_i = np.searchsorted(x, a), np.searchsorted(x, b)
            left = np.searchsorted(x, m) - lo_i
            right = hi_i - np.searchsorted(x, m)
            if min(left, right) < min_points:
                # crowded or sparse parameters: halve the span's points instead of its length
                if hi_i - lo_i < 2 * min_points:
                    continue
                m = 0.5 * (x[(lo_i + hi_i) // 2 - 1] + x[(lo_i + hi_i) // 2])
                if not (a < m < b) or min(m - a, b - m) < 1e-9:
                    continue
            new.append(m)
        out.append(np.sort(np.concatenate([interior, new])))
    return out[0], out[1]


def fit_to_tolerance(data, tolerance, uv=None, *, degrees=(3, 3), rel_smoothing=1e-4, max_control_points=None,
                     correction=True, prune=True, grow=0.25, faces=None, quiet=True) -> FitResult:
    """The fewest-control-point surface whose max point-to-surface distance is ≤ ``tolerance``.

    Parameters
    ----------
    data : Parametrization, LeastSquaresProblem, or (N, 3) points with ``uv``
    tolerance : float (a length in the points' units) or ``"F%"`` (of the bounding-box diagonal)
    uv : (N, 2) array, with points only
    degrees : (p, q), default bicubic
    rel_smoothing : float ≥ 0, λ as a multiple of Eq. 30's λ at uniform knots
    max_control_points : int, optional, the largest net tried (default N / 2)
    correction : bool, correct the parameters by foot-point projection once T is met
    prune : bool, remove the knots that are not needed
    grow : float in (0, 1], the largest fraction of spans split per step
    faces : (m, 3) ints, optional (for the map check of the correction)
    quiet : bool

    Returns
    -------
    FitResult
        ``metrics`` holds ``tolerance``, ``met`` (bool), ``max_distance``, ``rms_distance``
        and ``tolerance_note`` (why T was not met, when it was not: the closest it got).
        Stages ``tolerance-grow``, ``correction`` (when it ran), ``tolerance-prune``.
        When T is not met a :class:`~nurbsfit.errors.NurbsfitWarning` says so.
    """
    t_all = time.perf_counter()
    problem = as_problem(data, uv, faces=faces, k_max="length")
    if faces is None and hasattr(data, "mesh") and getattr(data, "mesh", None) is not None:
        faces = np.asarray(data.mesh.faces, dtype=np.int64)
    tol = resolve_tolerance(tolerance, problem.bbox_diagonal)
    p, q = (int(degrees), int(degrees)) if np.isscalar(degrees) else (int(degrees[0]), int(degrees[1]))
    if not (1 <= p <= 12 and 1 <= q <= 12):
        raise InputError(f"degrees must be between 1 and 12, got {(p, q)}", parameter="degrees")
    if not (0 < grow <= 1):
        raise InputError(f"grow must be in (0, 1], got {grow!r}", parameter="grow")
    N = problem.n_points
    cap = int(max_control_points) if max_control_points else max(16, N // 2)
    fitter = _Fitter(problem, (p, q), rel_smoothing)
    stages = []

    # 1. grow
    t0 = time.perf_counter()
    iu, iv = np.array([0.5]), np.array([0.5])
    best = None          # (iu, iv, sol, surface, d) of the first net meeting T
    closest = None       # the net with the smallest max distance so far
    note = ""
    while True:
        sol, surf = fitter.solve(iu, iv)
        ncp = (len(iu) + p + 1) * (len(iv) + q + 1)
        if surf is None:
            note = f"the net {len(iu)}x{len(iv)} could not be solved (knot spans without points)"
            break
        d = fitter.distances(surf)
        if closest is None or d.max() < closest[4].max():
            closest = (iu, iv, sol, surf, d)
        if d.max() <= tol:
            best = closest
            break
        if ncp >= cap:
            note = (f"no net up to {cap} control points (max_control_points) meets it; the noise of the "
                    f"points may exceed the tolerance")
            break
        iu2, iv2 = _split(iu, iv, problem.uv, d, tol, grow, min_points=max(p, q) + 1)
        if len(iu2) == len(iu) and len(iv2) == len(iv):
            note = "no knot span can be split further"
            break
        iu, iv = iu2, iv2
    stages.append(_record("tolerance-grow", closest[2], closest[4], time.perf_counter() - t0, fitter.solves))

    # 2. correct the parameters of the feasible surface
    if best is not None and correction:
        t0 = time.perf_counter()
        n0 = fitter.solves
        try:
            from .correction import correct_parameters
        except ImportError:  # pragma: no cover - the correction module ships with the package
            correct_parameters = None
        if correct_parameters is not None:
            cres = correct_parameters(best[3], problem.points, problem.uv, faces=faces, rounds=2,
                                      smoothing=fitter.lam(best[0], best[1]))
            cprob = LeastSquaresProblem(problem.points, cres.uv, faces=faces, k_max="length")
            cfit = _Fitter(cprob, (p, q), rel_smoothing)
            cfit.solves = fitter.solves
            sol, surf = cfit.solve(best[0], best[1])
            kept = False
            if surf is not None:
                d = cfit.distances(surf)
                # the correction lowers the residuals in the mean; where it pushes the max over T
                # the map's parameters stay (T is the contract of this mode)
                if d.max() <= tol:
                    best, problem, fitter, kept = (best[0], best[1], sol, surf, d), cprob, cfit, True
            fitter.solves = cfit.solves
            rec = _record("correction", sol if kept else best[2], d if kept else best[4],
                          time.perf_counter() - t0, fitter.solves - n0)
            stages.append(dataclasses.replace(rec, extra={"kept": kept}))

    # 3. prune
    if best is not None and prune:
        t0 = time.perf_counter()
        n0 = fitter.solves
        iu, iv, sol, surf, d = best
        changed = True
        while changed:
            changed = False
            for direction in (0, 1):
                k = 0
                while k < len((iu, iv)[direction]):
                    cur = (iu, iv)[direction]
                    trial = np.delete(cur, k)
                    tu_, tv_ = (trial, iv) if direction == 0 else (iu, trial)
                    s2, f2 = fitter.solve(tu_, tv_)
                    if f2 is not None:
                        ok, d2 = fitter.meets(f2, tol)
                        if ok:
                            iu, iv, sol, surf, d = tu_, tv_, s2, f2, d2
                            changed = True
                            continue
                    k += 1
        d = fitter.distances(surf)
        best = (iu, iv, sol, surf, d)
        stages.append(_record("tolerance-prune", sol, d, time.perf_counter() - t0, fitter.solves - n0))

    final = best if best is not None else closest
    iu, iv, sol, surf, d = final
    met = bool(d.max() <= tol)
    metrics = solution_metrics(sol, problem)
    metrics.update({
        "tolerance": float(tol), "met": met,
        "rms_distance": float(np.sqrt(np.mean(d ** 2))), "max_distance": float(d.max()),
        "rms_distance_rel": float(np.sqrt(np.mean(d ** 2)) / problem.bbox_diagonal),
        "max_distance_rel": float(d.max() / problem.bbox_diagonal),
        "bbox_diagonal": float(problem.bbox_diagonal),
        "seconds": time.perf_counter() - t_all,
    })
    if not met:
        metrics["tolerance_note"] = (f"tolerance {tol:.6g} not met: the closest was max distance {d.max():.6g} "
                                     f"with {sol.n_control_points} control points ({note})")
        warnings.warn(metrics["tolerance_note"], NurbsfitWarning, stacklevel=2)
    return FitResult(surface=surf, metrics=metrics, stages=tuple(stages), seed=None, solution=sol,
                     evaluations=fitter.solves, uv=np.array(problem.uv))


def _record(name, sol, d, seconds, evaluations):
    return StageRecord.of_solution(name, sol, seconds, evaluations, rms_distance=float(np.sqrt(np.mean(d ** 2))),
                                   max_distance=float(d.max()))
