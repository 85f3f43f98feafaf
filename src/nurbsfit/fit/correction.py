"""Parameter correction: foot-point projection of every point onto the current surface, then refit.

After the refinement the parameters ``u_k`` are still those of the mesh map; the residual
``|S(u_k) − Q_k|`` then holds a tangential part that no control net can remove.  Each round
of :func:`correct_parameters`

1. projects every point onto the surface, Newton's method on ``|S(u) − Q|²`` from the current
   parameter (The NURBS Book §6.1, point inversion; vectorised,
   :func:`nurbsfit.fit.distance.closest_points`), the parameters clamped to [0, 1]²;
2. keeps the boundary points on their side of the square: a point with ``u = 0`` keeps
   ``u = 0`` and only its ``v`` moves (corners do not move);
3. keeps the map injective: with ``faces``, a point whose move flips a triangle of the
   parametrization (signed uv area ≤ 0 where it was > 0) has its step halved, up to
   ``max_halvings`` times, then keeps its old parameter;
4. refits with the same degrees, knots and weights (paper 1 Eq. 27).

Alternating projection and refit converges linearly and slowly (each refit moves the
surface only a little along the tangential residual the projection removed): on the ear
the final RMS distance, relative to the uniform-knot λ = 0 fit, is 0.579 after 3 rounds,
0.559 after 10, 0.542 after 30, with the thin-plate energy falling too (0.606, 0.580,
0.549 of that fit's); on the carpet 0.454, 0.247, 0.18.  A round costs one vectorised
projection and one solve (~0.07 s on the ear's 5.3k points), so ``tol`` runs rounds
until one lowers the RMS residual by less than ``tol`` relative (``rounds`` the cap)
instead of a fixed few (:data:`CORRECTION_TOL`, :data:`CORRECTION_MAX_ROUNDS`: the
hybrid fit's default).  Over-relaxed steps (ω = 1.5–3 times the foot-point step) were
tried and rejected: the residual stops falling monotonically and the rule stops early at
a worse fit on the ear, the face and the femur patch.

This is the parameter correction of G+Smo's ``gsHFitting`` and PCL's B-spline fitting
("apply parameter correction" after each refinement level).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

__all__ = ["CorrectionResult", "correct_parameters", "boundary_sides_from_uv", "signed_areas",
           "CORRECTION_TOL", "CORRECTION_MAX_ROUNDS"]

#: default stopping rule of the hybrid fit's correction: stop after a round that lowered the
#: RMS parameter residual by less than this, relative (``correct_parameters(tol=...)``) ...
CORRECTION_TOL = 1e-3
#: ... or after this many rounds
CORRECTION_MAX_ROUNDS = 30


@dataclass
class CorrectionResult:
    """Outcome of :func:`correct_parameters`.

    Attributes
    ----------
    surface : Surface
        The refit after the last round.
    uv : (N, 2) array
        The corrected parameters.
    solution : LSQSolution
        Least-squares solution of the last refit.
    history : list of dict
        Per round (round 0 = the input surface at the input parameters): ``rms_param``
        and ``max_param`` (residuals at the parameters of that round), ``moved`` (points
        whose parameter changed), ``held`` (points kept back to avoid a flip).
    seconds : float
    """

    surface: object
    uv: np.ndarray
    solution: object
    history: list = field(default_factory=list)
    seconds: float = 0.0


def signed_areas(uv, faces) -> np.ndarray:
    """(m,) signed areas of the triangles in the parameter plane (positive: counter-clockwise)."""
    U = np.asarray(uv, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    a, b, c = U[F[:, 0]], U[F[:, 1]], U[F[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def boundary_sides_from_uv(uv, tol: float = 1e-12) -> np.ndarray:
    """(N, 2) bool: ``[k, 0]`` the point's u is fixed (u = 0 or 1), ``[k, 1]`` its v is fixed."""
    U = np.asarray(uv, dtype=np.float64)
    return (U <= tol) | (U >= 1.0 - tol)


def _residuals(surface, points, uv):
    from .distance import param_residuals

    return param_residuals(surface, points, uv)


def correct_parameters(surface, points, uv, *, faces=None, boundary_sides="auto", rounds: int = 3,
                       smoothing=0.0, l_max=None, max_halvings: int = 5, max_iter: int = 30,
                       tol=None, roughness_cap=None, lambda_bounds=None) -> CorrectionResult:
    """Foot-point parameter correction with refits at fixed knots and weights (module docstring).

    Parameters
    ----------
    surface : Surface
        The current fit (its degrees, knots and weights are kept).
    points : (N, 3) array
    uv : (N, 2) array in [0, 1]², the parameters ``surface`` was fitted with
    faces : (m, 3) int array, optional
        The tessellation: no triangle of the uv map may flip.  Without it, only the
        domain and the boundary sides are enforced.
    boundary_sides : "auto" or (N, 2) bool array
        Which parameter coordinate of each point is fixed (``"auto"``: the coordinates at
        0 or 1, :func:`boundary_sides_from_uv`).
    rounds : int >= 1
        Project-and-refit rounds (with ``tol``: at most this many).
    smoothing : float or "paper"
        λ of the refits (Eq. 27; the fit's own λ, e.g. λ̂ N of the scan objective).
    l_max : float, optional
        L_max of the data (saves its computation).
    max_halvings : int
        Step halvings for a point whose move would flip a triangle.
    max_iter : int
        Newton iterations of the projection.
    tol : float, optional
        Stop after the first round that lowered the RMS parameter residual by less than
        ``tol`` relative to the round before (or raised it); None: always ``rounds`` rounds.
        With ``roughness_cap``, from round 2 on the measure is the Lagrangian
        ``sqrt((Σ r² + λ (J − cap)) / N)`` (``history[k]["rms_lagrangian"]``).  It does not jump
        where the round's λ does, so the stopping round does not depend on rounding.
    roughness_cap : float, optional
        Each refit takes the smallest λ in ``lambda_bounds`` whose thin-plate energy is at
        most this (:func:`nurbsfit.fit.refine.capped_lambda`, from the previous round's λ;
        ``smoothing`` is the first round's start): the most accurate refit no rougher than
        the cap.  The projection makes the parameters follow the surface, which lets the same
        λ fit sharper (the energy rose by up to 2× over a correction on femur4_patch0), so
        the λ is re-chosen every round.  None (default): every refit at ``smoothing``.
    lambda_bounds : (lo, hi), needed with ``roughness_cap``

    Returns
    -------
    CorrectionResult

    Raises
    ------
    InputError
        for wrong shapes or ``rounds < 1``.
    """
    from .distance import closest_points
    from .lsq import LeastSquaresProblem

    t0 = time.perf_counter()
    P = np.ascontiguousarray(points, dtype=np.float64)
    U = np.clip(np.array(uv, dtype=np.float64), 0.0, 1.0)
    if P.ndim != 2 or P.shape[1] != 3 or U.shape != (len(P), 2):
        raise InputError(f"points must be (N, 3) and uv (N, 2); got {P.shape} and {np.shape(uv)}", parameter="uv")
    if int(rounds) < 1:
        raise InputError(f"rounds must be >= 1, got {rounds}", parameter="rounds")
    if tol is not None and not float(tol) >= 0:
        raise InputError(f"tol must be a number >= 0 or None, got {tol!r}", parameter="tol")
    if isinstance(boundary_sides, str):
        if boundary_sides != "auto":
            raise InputError(f"boundary_sides must be 'auto' or an (N, 2) bool array, got {boundary_sides!r}",
                             parameter="boundary_sides")
        fixed = boundary_sides_from_uv(U)
    else:
        fixed = np.asarray(boundary_sides, dtype=bool)
        if fixed.shape != U.shape:
            raise InputError(f"boundary_sides must have shape {U.shape}, got {fixed.shape}", parameter="boundary_sides")
    if roughness_cap is not None:
        if lambda_bounds is None or not np.isscalar(smoothing) or isinstance(smoothing, str):
            raise InputError("roughness_cap needs lambda_bounds=(lo, hi) and a numeric smoothing (the first λ)",
                             parameter="roughness_cap")
        from .refine import CAP_RTOL_CORRECTION, capped_lambda
    lam_r, cap_state = smoothing, {"slope": -0.5}
    F = None if faces is None else np.asarray(faces, dtype=np.int64)
    sign0 = None if F is None else np.sign(signed_areas(U, F))
    degrees = tuple(int(d) for d in surface.degrees)
    knots = tuple(np.asarray(t, dtype=np.float64) for t in surface.knots)
    weights = np.asarray(surface.weights) if surface.rational else None
    lmax = l_max
    r0 = _residuals(surface, P, U)
    history = [{"round": 0, "rms_param": float(np.sqrt(np.mean(r0 * r0))), "max_param": float(r0.max()),
                "moved": 0, "held": 0}]
    sol = None
    for rnd in range(1, int(rounds) + 1):
        _, V = closest_points(surface, P, U, max_iter=max_iter)
        V = np.clip(V, 0.0, 1.0)
        V[fixed] = U[fixed]
        step = V - U
        held = np.zeros(len(U), dtype=bool)
        if F is not None:
            scale = np.ones(len(U))
            for _ in range(int(max_halvings) + 1):
                cand = U + scale[:, None] * step
                bad = np.sign(signed_areas(cand, F)) != sign0
                if not bad.any():
                    break
                pts = np.unique(F[bad].ravel())
                pts = pts[scale[pts] > 0]
                if not pts.size:
                    break
                scale[pts] *= 0.5
                if _ == int(max_halvings) - 1:
                    scale[pts] = 0.0  # last resort: these points keep their parameter
            held = scale < 1.0
            cand = U + scale[:, None] * step
            # a flip may remain where a held point's neighbours still cross it: hold the whole triangle
            bad = np.sign(signed_areas(cand, F)) != sign0
            while bad.any():
                pts = np.unique(F[bad].ravel())
                cand[pts] = U[pts]
                held[pts] = True
                bad = np.sign(signed_areas(cand, F)) != sign0
            V = cand
        moved = int(np.count_nonzero(np.any(V != U, axis=1)))
        U = V
        prob = LeastSquaresProblem(P, U, l_max=lmax, k_max=0.0)
        lmax = prob.l_max
        if roughness_cap is None:
            sol = prob.solve(degrees, knots, weights=weights, smoothing=smoothing)
        else:
            def energy_at(lam, prob=prob):
                s_ = prob.solve(degrees, knots, weights=weights, smoothing=lam)
                return (s_.energy if np.all(np.isfinite(s_.control_points)) else np.inf), s_

            lam_r, _, sol, _ = capped_lambda(energy_at, float(roughness_cap), float(lam_r),
                                             lo=lambda_bounds[0], hi=lambda_bounds[1], rtol=CAP_RTOL_CORRECTION,
                                             slope=cap_state["slope"], info=cap_state)
        if not np.all(np.isfinite(sol.control_points)):
            raise InputError(f"the refit after parameter correction round {rnd} failed ({sol.reason})",
                             parameter="rounds")
        surface = sol.surface()
        r = _residuals(surface, P, U)
        history.append({"round": rnd, "rms_param": float(np.sqrt(np.mean(r * r))), "max_param": float(r.max()),
                        "moved": moved, "held": int(held.sum()), "lambda": float(sol.lam)})
        if roughness_cap is not None:
            # the stopping rule's measure: the Lagrangian of min residual s.t. J ≤ cap at the round's λ,
            # residual + λ (J − cap), as an RMS.  The rule accepts J within CAP_RTOL below the cap, so λ
            # jumps by a few % where J leaves that window; the residual jumps with it (−λ ΔJ), the
            # Lagrangian only by (J − cap) Δλ, so the stop does not hinge on where λ landed
            lag = float(np.sum(r * r)) + float(sol.lam) * (float(sol.energy) - float(roughness_cap))
            history[-1]["rms_lagrangian"] = float(np.sqrt(max(lag, 0.0) / len(P)))
        if tol is not None:
            key = "rms_lagrangian" if roughness_cap is not None and rnd > 1 else "rms_param"
            prev, cur = history[-2][key], history[-1][key]
            if not cur < prev * (1.0 - float(tol)):
                break
    return CorrectionResult(surface=surface, uv=U, solution=sol, history=history, seconds=time.perf_counter() - t0)
