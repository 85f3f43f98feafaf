"""Deterministic optimisation phase (DOP) of paper 1 §3.2.2: knots (DOP-I, Eq. 37), then
weights (DOP-II, Eq. 38), with the exact gradients of :mod:`nurbsfit.fit._gradients`.

* DOP-I: the knot genes β (Eq. 31, decoded by :func:`nurbsfit.fit.search.knots_from_beta`)
  with the degrees and knot counts fixed and unit weights; bounds ``beta_range``
  (Table 2: [0.001, 0.999]).
* DOP-II: the weights in ``[w_lb, w_ub]`` (§5: [1, 10]) with the knots fixed.

The paper uses MATLAB's active-set ``fmincon``; here SciPy's L-BFGS-B (bounds only; the
rank constraint Eq. 35 is not differentiable and is handled as Remark 3.1 says: an
evaluation that fails the rank check returns a high value, 10× the starting merit, and
the line search backs off).  Table 4 tolerances: at most ``100 N_DV`` evaluations and 1000
iterations, 1e-6 on the objective change (L-BFGS-B ``ftol``, relative), on the projected
gradient (``gtol``) and on the change of the design variables (checked after each
iteration).  The objective handed to the optimiser is the normalised merit of Eq. 45,
``f̃ / f̃_start``, so these relative tolerances mean the same whatever the data's scale.
The best feasible point seen is returned, so f̃ never increases over the start.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConvergenceWarning, InputError
from ._gradients import SurfaceModel
from .search import beta_from_knots, knots_from_beta, knots_from_beta_jacobian

__all__ = ["RefineResult", "refine_knots", "refine_weights", "model_for", "gain_stalled", "SCAN_DOP_STALL",
           "capped_lambda", "CAP_LAMBDA_SPAN", "CAP_RTOL", "CAP_RTOL_CORRECTION"]

#: stall rule of the DOP for ``objective="scan"``: stop when the last 10 iterations lowered the merit by
#: less than 1e-3 (relative, in total); docs/performance.md has the measurements behind it
SCAN_DOP_STALL = (10, 1e-3)

#: the roughness cap's λ is searched within λ_s × 10^(±CAP_LAMBDA_SPAN) (λ_s = λ̂ N, the search's)
CAP_LAMBDA_SPAN = 4.0
#: ... and accepted when its fit's energy is within this relative margin below the cap
CAP_RTOL = 0.02
#: ... and within this margin in the rounds of the parameter correction, whose stopping rule compares
#: consecutive rounds: with CAP_RTOL there, where λ lands inside the window depended on rounding (a
#: 1 % change of J moved λ by up to 14 %, and femur4_patch0's RMS differed by 10 % between a mesh
#: and its × 1e3 copy)
CAP_RTOL_CORRECTION = 1e-3

_PENALTY = 10.0  # merit of an evaluation failing the rank check (Remark 3.1), × the start value


@dataclass
class RefineResult:
    """Outcome of one DOP step.

    Attributes
    ----------
    interior : (ndarray (r1,), ndarray (r2,))
        Interior knots (DOP-I: optimised; DOP-II: as given).
    weights : ndarray (nu, nv) or None
        DOP-II: optimised weights; DOP-I: None (unit weights).
    f_tilde, f_tilde_start : float
        f̃ (Eq. 34) at the end and at the start.
    iterations, evaluations : int
    history : list of float
        f̃ after each iteration (the start first).
    success : bool
    message : str
    seconds : float
    evaluation : object
        The :class:`nurbsfit.fit._gradients.Evaluation` at the returned point.
    """

    interior: tuple
    weights: np.ndarray | None
    f_tilde: float
    f_tilde_start: float
    iterations: int
    evaluations: int
    history: list = field(default_factory=list)
    success: bool = True
    message: str = ""
    seconds: float = 0.0
    evaluation: object = None

    @property
    def merit(self) -> float:
        """Normalised merit of paper 1 Eq. 45: ``f̃ / f̃_start``."""
        return self.f_tilde / self.f_tilde_start if self.f_tilde_start > 0 else float("nan")


def model_for(problem, degrees, smoothing="paper") -> SurfaceModel:
    """The DOP model of a :class:`nurbsfit.fit.lsq.LeastSquaresProblem` (same L_max, K_max, quadrature)."""
    return SurfaceModel(problem.points, problem.uv, degrees, L_max=problem.l_max, K_max=problem.k_max,
                        smoothing=smoothing, gauss_extra=getattr(problem, "rational_gauss_extra", 2))


def gain_stalled(history, window: int, tol: float) -> bool:
    """Whether the last ``window`` iterations gained less than ``tol`` (relative, in total).

    Parameters
    ----------
    history : sequence of float
        The merit after each iteration, the start first (decreasing or flat).
    window : int >= 1
    tol : float >= 0

    Returns
    -------
    bool: ``history[-1-window] - history[-1] < tol * |history[-1-window]|``; False while fewer
    than ``window`` iterations have run.
    """
    if window is None or len(history) <= int(window):
        return False
    ref = float(history[-1 - int(window)])
    return ref - float(history[-1]) < float(tol) * abs(ref)


def _check_stall(stall):
    if stall is None:
        return None
    try:
        window, tol = int(stall[0]), float(stall[1])
    except (TypeError, ValueError, IndexError):
        raise InputError(f"stall must be None or (window, tol), e.g. (10, 1e-3), got {stall!r}",
                         parameter="stall") from None
    if window < 1 or not (tol >= 0):
        raise InputError(f"stall=(window, tol) needs window >= 1 and tol >= 0, got {stall!r}", parameter="stall")
    return window, tol


def _run_lbfgsb(fun, x0, bounds, *, max_iter, max_fun, tol, desc, quiet, f0, r_sum=0, stall=None):
    from scipy.optimize import minimize

    from .._progress import progress

    hist = [1.0]
    best = {"F": 1.0, "x": np.array(x0, dtype=float)}
    nfev = [0]
    state = {"x_prev": np.array(x0, dtype=float), "xchange": False, "stalled": False}

    def wrapped(x):
        nfev[0] += 1
        F, g, feas = fun(x)
        if feas and F < best["F"]:
            best["F"], best["x"] = F, np.array(x, dtype=float)
        return F, g

    with progress(max_iter, desc=desc, quiet=quiet) as bar:
        def cb(intermediate_result):
            hist.append(float(intermediate_result.fun))
            bar.update(1)
            ft = best["F"] * f0
            phi = ft ** (1.0 / r_sum) if r_sum > 0 else ft
            bar.set_postfix_str(f"best Φ={phi:.6g} f̃/f̃₀={best['F']:.6g}")
            if stall is not None and gain_stalled(hist, *stall):
                state["stalled"] = True
                raise StopIteration
            x = np.asarray(intermediate_result.x)
            if np.max(np.abs(x - state["x_prev"])) < tol:
                state["xchange"] = True
                raise StopIteration
            state["x_prev"] = x.copy()

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = minimize(wrapped, np.asarray(x0, dtype=float), jac=True, method="L-BFGS-B", bounds=bounds,
                           callback=cb, options={"maxiter": max_iter, "maxfun": max_fun, "ftol": tol, "gtol": tol})
    if state["stalled"]:
        msg = f"gain of the last {stall[0]} iterations below {stall[1]:g}"
    else:
        msg = "design-variable change below tolerance" if state["xchange"] else str(res.message)
    success = bool(res.success) or state["xchange"] or state["stalled"]
    return best["x"], best["F"], hist, int(res.nit), nfev[0], success, msg


def capped_lambda(energy_at, cap: float, lam: float, *, lo: float, hi: float, rtol: float = CAP_RTOL,
                  max_steps: int = 12, slope: float = -0.5, info: dict | None = None):
    """The smallest λ in ``[lo, hi]`` whose fit is no rougher than ``cap``: ``J(λ) ≤ cap``.

    At fixed knots, weights and parameters the least-squares fit of Eq. 27 at λ minimises
    ``residual + λ J``; its residual rises and its thin-plate energy J falls as λ grows
    (Tikhonov), so the fit with the smallest residual among those with ``J ≤ cap`` is the one
    at the smallest such λ (the Lagrange multiplier of the constraint), or ``lo`` where the
    constraint does not bind.  Found by a safeguarded secant on ``log J`` against ``log λ``
    (J ≈ c λ^s locally), from ``lam``; a few solves, fewer from a close start.

    Parameters
    ----------
    energy_at : callable ``λ -> (J, payload)``
        The fit at λ: its energy (``inf``/``nan`` where it failed) and anything to return with it.
    cap : float > 0
        The largest energy allowed.
    lam : float
        Starting λ (clipped to ``[lo, hi]``).
    lo, hi : float, 0 < lo <= hi
    rtol : float
        Accept a λ whose J lies in ``[cap (1 - rtol), cap]``.
    max_steps : int
        At most this many fits.
    slope : float < 0
        First guess of ``d log J / d log λ``.
    info : dict, optional
        Receives ``"slope"``, the last estimate of that slope (to start the next call with).

    Returns
    -------
    (λ, J, payload, fits): the accepted λ, its energy, its payload and the number of fits.  Where
    even ``hi`` is rougher than ``cap`` (or no fit with ``J ≤ cap`` was found in ``max_steps``),
    the smoothest fit seen (largest λ).
    """
    lo, hi = float(lo), float(hi)
    x_lo, x_hi = np.log(lo), np.log(hi)
    x = float(np.clip(np.log(max(float(lam), lo)), x_lo, x_hi))
    target = np.log(float(cap) * (1.0 - 0.5 * float(rtol)))  # aim inside the acceptance window
    feas = None  # (x, logJ, J, payload) of the smallest feasible λ seen
    infeas = None  # (x, logJ) of the largest infeasible λ seen
    rough = None  # the largest λ tried: the fallback
    s = float(slope)
    prev = None
    fits = 0
    for _ in range(int(max_steps)):
        J, payload = energy_at(float(np.exp(x)))
        fits += 1
        ok = bool(np.isfinite(J)) and J >= 0
        lj = np.log(max(J, 1e-300)) if ok else np.inf
        if rough is None or x > rough[0]:
            rough = (x, lj, J, payload)
        if ok and J <= cap:
            if feas is None or x < feas[0]:
                feas = (x, lj, J, payload)
            if J >= cap * (1.0 - rtol) or x <= x_lo + 1e-12:
                break
        elif infeas is None or x > infeas[0]:
            infeas = (x, lj)
        if ok and prev is not None and prev[0] != x and np.isfinite(prev[1]) and lj != prev[1]:
            s_new = (lj - prev[1]) / (x - prev[0])
            if s_new < 0:
                s = float(np.clip(s_new, -4.0, -0.05))
        if ok:
            prev = (x, lj)
        # next λ: the secant step towards log J = log cap, kept inside the bracket
        lo_b = infeas[0] if infeas is not None else x_lo
        hi_b = feas[0] if feas is not None else x_hi
        if ok:
            x_new = x + (target - lj) / s
        else:
            x_new = x + 1.0  # a failed fit: more smoothing
        if infeas is not None and feas is not None:
            if not (lo_b < x_new < hi_b):
                x_new = 0.5 * (lo_b + hi_b)
            if hi_b - lo_b < 0.02:  # λ known to 2 %: take the feasible end
                break
        x_new = float(np.clip(x_new, max(lo_b, x_lo), min(hi_b, x_hi)))
        if abs(x_new - x) < 1e-9:
            break
        x = x_new
    best = feas if feas is not None else rough
    if info is not None:
        info["slope"] = float(s)
    return float(np.exp(best[0])), float(best[2]), best[3], fits


def refine_knots(model: SurfaceModel, interior, *, beta_range=(0.001, 0.999), max_iter=1000, max_fun=None,
                 tol=1e-6, quiet=True, desc="DOP-I", stall=None) -> RefineResult:
    """DOP-I (paper 1 Eq. 37): optimise the knot genes β at fixed degrees, knot counts, unit weights.

    Parameters
    ----------
    model : SurfaceModel
        Data, degrees and normalisation (see :func:`model_for`).
    interior : (array (r1,), array (r2,))
        Starting interior knots (the MEP's best), strictly increasing in ]0, 1[.
    beta_range : (lo, hi)
        Bounds on β.
    max_iter, max_fun, tol :
        Table 4 (``max_fun`` defaults to ``100 (r1 + r2)``).
    stall : (window, tol), optional
        Also stop when the last ``window`` iterations lowered the merit f̃/f̃_start by less
        than ``tol`` relative, in total (:func:`gain_stalled`; :data:`SCAN_DOP_STALL` for the
        scan objective).  None (default): Table 4's tolerances only.

    Returns
    -------
    RefineResult
    """
    t0 = time.perf_counter()
    stall = _check_stall(stall)
    iu = np.asarray(interior[0], dtype=float)
    iv = np.asarray(interior[1], dtype=float)
    r1, r2 = iu.size, iv.size
    ev0 = model.knots(iu, iv, grad=False)
    if not ev0.ok:
        raise InputError(f"DOP-I needs a feasible start; the starting knots fail the rank check: {ev0.reason}")
    f0 = ev0.f_tilde
    if r1 + r2 == 0:
        return RefineResult((iu, iv), None, f0, f0, 0, 1, [f0], True, "no interior knots", time.perf_counter() - t0, ev0)
    lo, hi = beta_range
    b0 = np.clip(np.concatenate([beta_from_knots(iu), beta_from_knots(iv)]), lo, hi)

    def fun(x):
        v1, J1 = knots_from_beta_jacobian(x[:r1])
        v2, J2 = knots_from_beta_jacobian(x[r1:])
        ev = model.knots(v1, v2, grad=True)
        if not ev.ok:
            return _PENALTY, np.zeros_like(x), False
        gu, gv = ev.grad
        g = np.concatenate([J1.T @ gu, J2.T @ gv]) / f0
        return ev.f_tilde / f0, g, True

    x, F, hist, nit, nfev, ok, msg = _run_lbfgsb(fun, b0, [(lo, hi)] * (r1 + r2), max_iter=max_iter,
                                                 max_fun=max_fun or 100 * (r1 + r2), tol=tol, desc=desc,
                                                 quiet=quiet, f0=f0, r_sum=r1 + r2, stall=stall)
    v1, v2 = knots_from_beta(x[:r1]), knots_from_beta(x[r1:])
    if F >= 1.0:  # never worse than the start
        v1, v2 = iu, iv
    ev = model.knots(v1, v2, grad=False)
    if not ok:
        warnings.warn(f"DOP-I stopped before convergence: {msg}", ConvergenceWarning, stacklevel=2)
    return RefineResult((v1, v2), None, ev.f_tilde, f0, nit, nfev, [h * f0 for h in hist], ok, msg,
                        time.perf_counter() - t0, ev)


def refine_weights(model: SurfaceModel, interior, *, weights=None, weight_range=(1.0, 10.0), max_iter=1000,
                   max_fun=None, tol=1e-6, quiet=True, desc="DOP-II", stall=None) -> RefineResult:
    """DOP-II (paper 1 Eq. 38): optimise the weights in ``weight_range`` at fixed knots.

    Parameters
    ----------
    model : SurfaceModel
    interior : (array (r1,), array (r2,))
        Interior knots (DOP-I's result).
    weights : ndarray (nu, nv), optional
        Starting weights (default: ones, the B-spline of DOP-I).
    weight_range : (lo, hi)
        Bounds (paper §5: [1, 10]).
    max_iter, max_fun, tol :
        Table 4 (``max_fun`` defaults to ``100 n_CP``).
    stall : (window, tol), optional
        As in :func:`refine_knots`.

    Returns
    -------
    RefineResult
    """
    t0 = time.perf_counter()
    stall = _check_stall(stall)
    iu = np.asarray(interior[0], dtype=float)
    iv = np.asarray(interior[1], dtype=float)
    nu, nv = iu.size + model.p + 1, iv.size + model.q + 1
    lo, hi = float(weight_range[0]), float(weight_range[1])
    if not (0 < lo <= hi):
        raise InputError(f"weight_range must satisfy 0 < lo <= hi, got ({lo}, {hi})")
    w0 = np.ones((nu, nv)) if weights is None else np.asarray(weights, dtype=float).reshape(nu, nv)
    w0 = np.clip(w0, lo, hi)
    ev0 = model.weights(iu, iv, w0, grad=False)
    if not ev0.ok:
        raise InputError(f"DOP-II needs a feasible start; the knots fail the rank check: {ev0.reason}")
    f0 = ev0.f_tilde

    def fun(x):
        ev = model.weights(iu, iv, x.reshape(nu, nv), grad=True)
        if not ev.ok:
            return _PENALTY, np.zeros_like(x), False
        return ev.f_tilde / f0, ev.grad.ravel() / f0, True

    x, F, hist, nit, nfev, ok, msg = _run_lbfgsb(fun, w0.ravel(), [(lo, hi)] * (nu * nv), max_iter=max_iter,
                                                 max_fun=max_fun or 100 * nu * nv, tol=tol, desc=desc,
                                                 quiet=quiet, f0=f0, r_sum=iu.size + iv.size, stall=stall)
    w = x.reshape(nu, nv) if F < 1.0 else w0
    ev = model.weights(iu, iv, w, grad=False)
    if not ok:
        warnings.warn(f"DOP-II stopped before convergence: {msg}", ConvergenceWarning, stacklevel=2)
    return RefineResult((iu, iv), w, ev.f_tilde, f0, nit, nfev, [h * f0 for h in hist], ok, msg,
                        time.perf_counter() - t0, ev)
