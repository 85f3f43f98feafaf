"""Parameter correction: foot-point projection of every point onto the current surface, then refit.

After the refinement the parameters ``u_k`` are still those of the mesh map; the residual
``|S(u_k) − Q_k|`` then holds a tangential part that no control net can remove.  Each round
of :func:`correct_parameters`

1. moves every point towards its foot point on the surface: a fixed number
   (:data:`FOOT_POINT_STEPS`) of Gauss–Newton steps on ``|S(u) − Q|²`` from the current
   parameter (The NURBS Book §6.1, point inversion, without its stop test), each at most
   :data:`FOOT_POINT_MAX_STEP` long, the parameters clipped to [0, 1]²;
2. keeps the boundary points on their side of the square: a point with ``u = 0`` keeps
   ``u = 0`` and only its ``v`` moves (the 1-D step along the boundary; corners do not move);
3. keeps the map injective: with ``faces``, each point's step is scaled down so that no
   triangle of the parametrization loses more than :data:`AREA_SHRINK` of its uv area
   nor falls below :data:`AREA_FLOOR` of its area in the input map (:func:`_no_flip_scale`,
   a bound that holds whatever the neighbours do), in :data:`NO_FLIP_PASSES` passes on the
   rest of the step;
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

Every step of a round is a continuous function of the surface and the points (no yes/no
test, no pick among iterates), so that two inputs that differ by rounding — a mesh and its
copy in other units, normalised — give results that differ by rounding.  The first version
projected with Newton's closest point (its stop test and best-iterate pick) and halved the
steps of the points of triangles that would flip (a yes/no test per triangle): both select
between outcomes, and the rounds compound the selections.  On femur4_patch0 a 1e-14
relative change of the points moved parameters by 1e-6 after one round and by 0.1 after
eight, and the default run's final RMS differed by 17 % between the mesh and its × 1e-3 copy.
Now the same 1e-14 change moves them by 1e-13 after one round and 1e-10 after twelve (a few
points pinned at :data:`AREA_FLOOR` are less well conditioned: 3e-5 after fourteen), and the
default run's RMS / diagonal (``benchmarks/bench_invariance.py``) is 1.160e-2, 1.157e-2 (× 1e-3),
1.160e-2 (× 1e3), where it was 1.116e-2, 1.311e-2, 1.119e-2.  What is left comes from
DOP-I and DOP-II, whose L-BFGS-B paths amplify the rounding (femur: knots 1e-9 apart,
DOP-II's weights 1e-2 in [1, 10], its RMS 5.6e-4; the ear's DOP-I stall rule stops at
iteration 84 or 88), and the rounds no longer amplify it.  The continuous rounds are no worse:
from the same DOP-II surfaces, final RMS (normalised units) ear 7.3007e-3 against 7.3122e-3,
face 6.5797e-3 against 6.5799e-3, femur4_patch0 2.378e-2 against 2.288e-2 or 2.688e-2 (the old
rounds' result depended on rounding).

This is the parameter correction of G+Smo's ``gsHFitting`` and PCL's B-spline fitting
("apply parameter correction" after each refinement level).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

__all__ = ["CorrectionResult", "correct_parameters", "boundary_sides_from_uv", "signed_areas",
           "CORRECTION_TOL", "CORRECTION_MAX_ROUNDS", "AREA_SHRINK", "AREA_FLOOR", "NO_FLIP_PASSES", "FOOT_POINT_STEPS",
           "FOOT_POINT_MAX_STEP"]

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


#: no-flip limiter of the correction: a round may shrink a parametrization triangle's (signed) uv area
#: by at most this fraction of its area before the round (:func:`_no_flip_scale`)
AREA_SHRINK = 0.75
#: ... nor below this fraction of its area in the input map (the rounds compound the shrinking)
AREA_FLOOR = 0.01
#: limiter passes per round, each on the rest of the step (an area can fall to (1 − AREA_SHRINK)^passes)
NO_FLIP_PASSES = 3
#: Gauss–Newton iterations of the foot-point step per round (:func:`_foot_point_step`) ...
FOOT_POINT_STEPS = 2
#: ... each at most this long in the parameter square (a trust radius: a point far from the
#: surface, where |S_u| or |S_v| is small, cannot jump across the square in one step)
FOOT_POINT_MAX_STEP = 0.25


def _foot_point_step(surface, points, uv, fixed, steps: int = FOOT_POINT_STEPS,
                     max_step: float = FOOT_POINT_MAX_STEP) -> np.ndarray:
    """(N, 2) parameter steps towards the foot points: ``steps`` Gauss–Newton iterations on |S(u) − Q|².

    Each iteration solves ``(JᵀJ) Δ = −Jᵀ r`` with ``J = [S_u S_v]`` and ``r = S(u) − Q`` (for a
    point with a fixed coordinate, the 1-D step along the free one), shortens Δ to ``max_step``,
    and clips to [0, 1]².  A fixed number of iterations, no convergence test and no choice of
    the best iterate: the step is a continuous function of the surface and the points, so that
    data differing by rounding (a mesh and its copy in other units) get steps differing by
    rounding.  Newton's closest point (:func:`nurbsfit.fit.distance.closest_points`) converges to
    the same foot point where it converges, but its stop test and best-iterate pick select
    between iterates, and on femur4_patch0 a 1e-14 relative change of the points moved some
    parameters by 1e-6 (a few by 1e-3) in one round.  Where ``JᵀJ`` is singular (a degenerate
    surface point) the point does not move.
    """
    from . import _kernels as K
    from .distance import _surface_arrays

    tu, p, tv, q, Pw = _surface_arrays(surface)
    Q = np.ascontiguousarray(points, dtype=np.float64)
    U0 = np.asarray(uv, dtype=np.float64)
    U = U0.copy()
    fu, fv = fixed[:, 0], fixed[:, 1]
    out = np.zeros((len(Q), 2, 2, 3))
    for _ in range(int(steps)):
        K.evaluate_surface_ders(tu, p, tv, q, Pw, np.ascontiguousarray(U[:, 0]), np.ascontiguousarray(U[:, 1]),
                                1, out)
        r = out[:, 0, 0] - Q
        Su, Sv = out[:, 1, 0], out[:, 0, 1]
        a, b, c = np.sum(Su * Su, 1), np.sum(Su * Sv, 1), np.sum(Sv * Sv, 1)
        gu, gv = np.sum(Su * r, 1), np.sum(Sv * r, 1)
        det = a * c - b * b
        ok2 = det > 1e-12 * a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            du = np.where(ok2, -(c * gu - b * gv) / det, 0.0)
            dv = np.where(ok2, -(a * gv - b * gu) / det, 0.0)
            du1 = np.where(a > 0, -gu / a, 0.0)  # v fixed: the 1-D step in u
            dv1 = np.where(c > 0, -gv / c, 0.0)  # u fixed: the 1-D step in v
        du = np.where(fv, du1, du)
        dv = np.where(fu, dv1, dv)
        du[fu] = 0.0
        dv[fv] = 0.0
        d = np.column_stack([du, dv])
        n = np.sqrt(du * du + dv * dv)
        d *= np.minimum(1.0, float(max_step) / np.maximum(n, 1e-300))[:, None]
        U = np.clip(U + np.nan_to_num(d, nan=0.0, posinf=0.0, neginf=0.0), 0.0, 1.0)
    return U - U0


def _no_flip_scale(uv, step, faces, sign0, shrink: float = AREA_SHRINK, floor=None) -> np.ndarray:
    """(N,) step scales in [0, 1] under which no triangle's uv area falls below ``1 − shrink`` of its area now,
    nor below ``floor`` ((m,) areas, e.g. a fraction of the input map's; None: 0).

    A triangle's signed area with its vertices moved by ``s_a d_a, s_b d_b, s_c d_c`` is
    multi-affine in the scales: ``A(s) = A₀ + Σ g_v s_v + Σ h_uv s_u s_v`` (the area is linear in
    each vertex).  With every ``s_v ≤ σ`` it is at least ``A₀ − G σ − H σ²`` (``G``, ``H``: the
    sums of the negative parts of ``g``, ``h``, signs taken so that ``A₀ > 0``), which is
    ``≥ A₀ − κ`` for ``σ ≤ σ_T = 2 κ / (G + √(G² + 4 H κ))``, with the allowed loss
    ``κ = min(shrink A₀, max(A₀ − floor, 0))``.  Each point
    takes the smallest ``σ_T`` of its triangles (1 at most): no triangle flips or degenerates,
    and the scale is a continuous function of the parameters and steps (a minimum of continuous
    functions), unlike halving the steps of the points of triangles that would flip, a yes/no
    test per triangle whose outcome rounding can change (on femur4_patch0 it held 2/3 of the
    points in a round, and a 1e-14 relative change of the data changed the final RMS by 2.5 %).
    """
    U = np.asarray(uv, dtype=np.float64)
    D = np.asarray(step, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    sgn = np.where(np.asarray(sign0) < 0, -1.0, 1.0)

    # the triangles' corners unmoved and moved by the whole step, gathered once (the same sums as
    # U[F] + s D[F] for s = 0, 1: the seven areas below cost one gather instead of seven)
    Ug = [U[F[:, k]] for k in range(3)]
    Dg = [D[F[:, k]] for k in range(3)]
    corner = [(Ug[k] + 0 * Dg[k], Ug[k] + 1 * Dg[k]) for k in range(3)]

    def area(sa, sb, sc):
        a, b, c = corner[0][sa], corner[1][sb], corner[2][sc]
        return sgn * 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))

    A0 = area(0, 0, 0)
    ga, gb, gc = area(1, 0, 0) - A0, area(0, 1, 0) - A0, area(0, 0, 1) - A0
    hab = area(1, 1, 0) - A0 - ga - gb
    hbc = area(0, 1, 1) - A0 - gb - gc
    hac = area(1, 0, 1) - A0 - ga - gc
    G = np.maximum(-ga, 0) + np.maximum(-gb, 0) + np.maximum(-gc, 0)
    H = np.maximum(-hab, 0) + np.maximum(-hbc, 0) + np.maximum(-hac, 0)
    kA = float(shrink) * np.maximum(A0, 0.0)
    if floor is not None:
        kA = np.minimum(kA, np.maximum(A0 - np.asarray(floor, dtype=np.float64), 0.0))
    den = G + np.sqrt(G * G + 4.0 * H * kA)
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.where(den > 0, 2.0 * kA / den, np.inf)
    scale = np.ones(len(U))
    for j in range(3):
        np.minimum.at(scale, F[:, j], sigma)
    return np.clip(scale, 0.0, 1.0)


def _residuals(surface, points, uv):
    from .distance import param_residuals

    return param_residuals(surface, points, uv)


def correct_parameters(surface, points, uv, *, faces=None, boundary_sides="auto", rounds: int = 3,
                       smoothing=0.0, l_max=None, max_iter: int = FOOT_POINT_STEPS,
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
    max_iter : int
        Gauss–Newton steps of the foot-point move per round (:func:`_foot_point_step`).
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
    # no triangle is squashed below this fraction of its area in the input map (rounds compound)
    area_floor = None if F is None else AREA_FLOOR * np.abs(signed_areas(U, F))
    degrees = tuple(int(d) for d in surface.degrees)
    knots = tuple(np.asarray(t, dtype=np.float64) for t in surface.knots)
    weights = np.asarray(surface.weights) if surface.rational else None
    lmax = l_max
    r0 = _residuals(surface, P, U)
    history = [{"round": 0, "rms_param": float(np.sqrt(np.mean(r0 * r0))), "max_param": float(r0.max()),
                "moved": 0, "held": 0}]
    sol = None
    for rnd in range(1, int(rounds) + 1):
        step = _foot_point_step(surface, P, U, fixed, steps=int(max_iter))
        V = np.clip(U + step, 0.0, 1.0)
        V[fixed] = U[fixed]
        held = np.zeros(len(U), dtype=bool)
        if F is not None:
            W = U.copy()
            for _ in range(int(NO_FLIP_PASSES)):  # each pass: the rest of the step, limited again
                scale = _no_flip_scale(W, V - W, F, sign0, AREA_SHRINK, floor=area_floor)
                W = W + scale[:, None] * (V - W)
            held = np.any(W != V, axis=1)
            V = W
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
