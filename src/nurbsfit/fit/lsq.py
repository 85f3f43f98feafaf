"""Least-squares B-spline / NURBS surface fitting with thin-plate smoothing (paper 1, §3.1).

The control points solve (paper 1 Eq. 27)

    (G + λ E) X = Dᵀ b,    G = DᵀD (Eq. 29),  E = A + 2B + C (Eq. 24–26),

for x, y and z at once (one banded Cholesky factorisation, three solves).

How it is fast (this is the fitness function of the genetic algorithm; see
``docs/performance.md``, "Band layout and banded Cholesky" and "Moments per knot-span cell"):

* The data set is prepared once (:class:`LeastSquaresProblem`): points centred,
  sorted by u (and lazily by v), ``L_max``, ``K_max`` and ``sum |Q|²`` computed.
* B-spline case (unit weights): each point contributes Chebyshev moments
  ``T_m(s) T_l(t)`` (``m <= 2p``, ``l <= 2q``) to its knot-span cell, in local
  coordinates of the cell; since a product of two basis functions is a polynomial of
  degree ``2p`` on a span, the cell's block of G and of Dᵀb follow exactly from the
  moments and the per-span Chebyshev coefficients of the basis.  No basis function
  is evaluated per point.  The two contractions (first direction per row of cells,
  second direction per column) are batched matrix products (BLAS), scattered into
  the band by numba kernels; work arrays are reused between solves.
* G is assembled directly in LAPACK's lower band layout, control points ordered so
  that the direction giving the smaller half-bandwidth ``kd = p_a n_b + p_b`` is the
  inner index; E is added into the band from the Kronecker form
  ``E = Gu2 ⊗ Gv0 + 2 Gu1 ⊗ Gv1 + Gu0 ⊗ Gv2`` of exact 1-D Gram matrices (Gauss–Legendre
  per knot span); ``‖E‖_F`` for λ (Eq. 30) is computed from the 1-D factors.
* ``f = bᵀb - Xᵀ Dᵀb`` (Eq. 20 at the optimum) needs no second pass over the points;
  ``residual="exact"`` evaluates the surface at every point instead.
* NURBS case (non-unit weights): the rational basis has no tensor form, so G and Dᵀb
  are accumulated per point and E by element-wise 2-D Gauss quadrature, both banded.

The solve is a composition of visible steps (as G+Smo's ``gsFitting``: assemble, smoothing
weight, factor/solve, diagnose), shared with the DOP model :class:`nurbsfit.fit._gradients.SurfaceModel`,
which adds only its adjoints: :meth:`LeastSquaresProblem.assemble` (→ :class:`NormalEquations`),
:func:`smoothing_weight` (Eq. 30), :meth:`NormalEquations.add_smoothing`,
:meth:`LeastSquaresProblem.empty_spans_of`, :func:`factor_banded` / :func:`solve_banded`
(→ :class:`BandFactor`), :meth:`LeastSquaresProblem.diagnose` (:func:`merit_tilde`,
:func:`merit_phi`).  :func:`fit_surface` returns a :class:`FitResult` with
:class:`StageRecord` stages, the result type of :func:`nurbsfit.fit.hybrid.hybrid_fit` too.

The rank condition Eq. 35 is a result flag (:attr:`LSQSolution.ok`) with the reason —
knot spans that hold no parameter, a failed factorisation or a tiny pivot
``min L_ii² / A_ii`` — never an exception.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import lapack

from ..errors import InputError, NurbsfitWarning, RankDeficientFitError
from ..spline.gram import gram_1d
from ..spline.knots import resolve_knots, validate_knots
from . import _kernels as K
from .objectives import diameter, f_av as _f_av, parse_k_max, resolve_k_max

__all__ = ["LeastSquaresProblem", "LSQSolution", "FitResult", "StageRecord", "fit_surface", "resolve_knots",
           "as_problem", "fit_knots", "energy_matrix", "NormalEquations", "BandFactor",
           "smoothing_weight", "factor_banded", "solve_banded", "merit_tilde", "merit_phi"]

_MAXDEG = 12


def _cheb_tables():
    nodes, tmats, gauss = [], [], []
    for p in range(_MAXDEG + 1):
        x = np.cos(np.pi * (np.arange(p + 1) + 0.5) / (p + 1))
        T = np.cos(np.outer(np.arange(p + 1), np.arccos(x)))
        nodes.append(np.ascontiguousarray(x))
        tmats.append(np.ascontiguousarray(T))
        gx, gw = np.polynomial.legendre.leggauss(p + 1)
        gauss.append((gx, gw))
    return nodes, tmats, gauss


_NODES, _TMATS, _GAUSS = _cheb_tables()
#: (a, b) pairs with b >= a of the local basis functions, per degree
_PAIRS = [np.array([(a, b) for a in range(p + 1) for b in range(a, p + 1)], dtype=np.int64).reshape(-1, 2)
          for p in range(_MAXDEG + 1)]


def _span_table(t, p):
    n = t.shape[0] - p - 1
    return K.span_table(t, p, 4 * (n - p) + 4)


@dataclass(frozen=True, eq=False, repr=False)
class LSQSolution:
    """The result of :meth:`LeastSquaresProblem.solve`.

    Attributes
    ----------
    control_points : (nu, nv, 3) array (NaN where the factorisation failed)
    weights : (nu, nv) array or None (B-spline)
    knots : (tu, tv) full clamped knot vectors
    degrees : (p, q)
    lam : float, the smoothing weight λ used (Eq. 30 for ``"paper"``)
    f : float, Eq. 20 (sum of squared residuals + λ J, J summed over x, y, z)
    data_term : float, sum of squared residuals at the mapped parameters
    energy : float, J = sum over x, y, z of Xᵀ E X (Eq. 21, 24)
    f_tilde, phi, f_av : Eq. 34, 34, 46 (``inf`` where the factorisation failed)
    ok : bool, the rank condition Eq. 35 holds (every knot span holds parameters and
        the factorisation succeeded with pivots above ``pivot_tol``)
    reason : str, empty when ``ok``, else what failed (names the empty spans)
    empty_spans : dict ``{"u": [...], "v": [...]}`` of empty (non-degenerate) knot-span indices
    min_pivot : float, ``min L_ii² / A_ii`` of the Cholesky factor
    n_points : int
    seconds : float, wall time of the solve
    """

    control_points: np.ndarray
    weights: np.ndarray | None
    knots: tuple
    degrees: tuple
    lam: float
    f: float
    data_term: float
    energy: float
    f_tilde: float
    phi: float
    f_av: float
    ok: bool
    reason: str
    empty_spans: dict
    min_pivot: float
    n_points: int
    seconds: float = 0.0
    _factor: object = field(default=None, repr=False)

    @property
    def n_control_points(self) -> int:
        return int(self.control_points.shape[0] * self.control_points.shape[1])

    @property
    def interior_knots(self) -> tuple:
        """(r1, r2): numbers of interior knots per direction."""
        return tuple(int(len(t) - 2 * (p + 1)) for t, p in zip(self.knots, self.degrees))

    def surface(self):
        """The fitted surface: a :class:`nurbsfit.spline.Surface`, rational iff it was solved with weights.

        Raises
        ------
        RankDeficientFitError
            if the factorisation failed (no control points).
        """
        from ..spline import Surface

        if not np.all(np.isfinite(self.control_points)):
            raise RankDeficientFitError(f"no surface: the least-squares system is singular ({self.reason})")
        return Surface(self.knots, self.degrees, self.control_points, self.weights)

    def solve_system(self, rhs) -> np.ndarray:
        """Solve ``(G + λE) Y = rhs`` with the stored factorisation (e.g. adjoint solves for gradients).

        Parameters
        ----------
        rhs : (nu, nv) or (nu, nv, k) array in control-point order

        Returns
        -------
        array of the same shape as ``rhs``.
        """
        if self._factor is None:
            if np.all(np.isfinite(self.control_points)):
                raise InputError("no factorisation stored: solve with keep_factor=True to use solve_system")
            raise RankDeficientFitError(f"no factorisation available ({self.reason})")
        c, swapped = self._factor
        r = np.asarray(rhs, dtype=np.float64)
        nu, nv = self.control_points.shape[:2]
        flat = r.reshape(nu, nv, -1)
        if swapped:
            flat = flat.transpose(1, 0, 2)
        y, info = lapack.dpbtrs(c, np.ascontiguousarray(flat.reshape(nu * nv, -1)), lower=1)
        y = y.reshape(flat.shape)
        if swapped:
            y = y.transpose(1, 0, 2)
        return np.ascontiguousarray(y).reshape(r.shape)


@dataclass(frozen=True)
class StageRecord:
    """One stage of a fit (least squares, or MEP / DOP-I / DOP-II of the hybrid, paper 1 §3.2).

    Attributes
    ----------
    name : str, ``"least-squares"``, ``"fixed"``, ``"MEP"``, ``"DOP-I"`` or ``"DOP-II"``
    seconds : float, wall time of the stage
    evaluations : int, least-squares / objective evaluations of the stage
    f_tilde, phi, f_av : float, Eq. 34, 34, 46 of the stage's surface
    rms_distance, max_distance : float, true point-to-surface distances (NaN when the
        stage has no surface; ``note`` says why)
    degrees : (p1, p2)
    n_interior_knots : (r1, r2)
    n_control_points : int
    lam : float, the smoothing weight λ (Eq. 27, 30)
    merit : float, f̃ over the previous stage's f̃ (Eq. 45; 1 for the first stage)
    ok : bool, the rank condition Eq. 35 holds
    iterations : int or None, optimiser iterations (DOP stages)
    message : str or None, the optimiser's stop message (DOP stages)
    note : str or None
    extra : dict, stage-specific numbers (MEP: ``cache_hits``, ``genotype``, ``profile``)
    """

    name: str
    seconds: float
    evaluations: int
    f_tilde: float
    phi: float
    f_av: float
    rms_distance: float
    max_distance: float
    degrees: tuple
    n_interior_knots: tuple
    n_control_points: int
    lam: float
    merit: float = 1.0
    ok: bool = True
    iterations: int | None = None
    message: str | None = None
    note: str | None = None
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """JSON-ready dict (``history.json``'s and ``summary.json``'s stage entries): ``name``,
        ``degrees``, ``n_interior_knots``, ``n_control_points``, ``lambda``, ``f_tilde``, ``phi``,
        ``merit``, ``f_av``, ``seconds``, ``evaluations``, ``ok``, ``rms_distance``,
        ``max_distance``, then ``note``, ``iterations``, ``message`` where set, then ``extra``."""
        d = {
            "name": self.name,
            "degrees": [int(x) for x in self.degrees],
            "n_interior_knots": [int(x) for x in self.n_interior_knots],
            "n_control_points": int(self.n_control_points),
            "lambda": float(self.lam),
            "f_tilde": float(self.f_tilde),
            "phi": float(self.phi),
            "merit": float(self.merit),
            "f_av": float(self.f_av),
            "seconds": float(self.seconds),
            "evaluations": int(self.evaluations),
            "ok": bool(self.ok),
            "rms_distance": float(self.rms_distance),
            "max_distance": float(self.max_distance),
        }
        for k in ("note", "iterations", "message"):
            v = getattr(self, k)
            if v is not None:
                d[k] = v
        d.update(self.extra)
        return d

    @classmethod
    def of_solution(cls, name, sol, seconds, evaluations, *, reference=None, rms_distance=float("nan"),
                    max_distance=float("nan"), **kw) -> "StageRecord":
        """The record of a stage that ended at the least-squares solution ``sol`` (LSQSolution).

        ``reference``: the previous stage's f̃ (for ``merit``); ``kw``: the other fields.
        """
        return cls(name=name, seconds=float(seconds), evaluations=int(evaluations), f_tilde=float(sol.f_tilde),
                   phi=float(sol.phi), f_av=float(sol.f_av), rms_distance=float(rms_distance),
                   max_distance=float(max_distance), degrees=tuple(int(x) for x in sol.degrees),
                   n_interior_knots=tuple(int(x) for x in sol.interior_knots),
                   n_control_points=int(sol.n_control_points), lam=float(sol.lam),
                   merit=float(sol.f_tilde / reference) if reference else 1.0, ok=bool(sol.ok), **kw)


@dataclass(frozen=True, eq=False)
class FitResult:
    """A fitted surface with its metrics: the result of :func:`fit_surface` and of
    :func:`nurbsfit.fit.hybrid.hybrid_fit`.

    Attributes
    ----------
    surface : Surface
    metrics : dict (lambda, f, f_tilde, phi, f_av, l_max, k_max, degrees, interior_knots,
        n_control_points, ok, reason, and the true point-to-surface distances rms_distance,
        max_distance (+ for fit_surface the parameter residuals and ``*_rel`` values
        relative to the bounding-box diagonal), seconds, ...)
    stages : tuple of StageRecord, one per stage that ran
    seed : int or None, the seed of the random choices (hybrid), None for a fixed fit
    solution : LSQSolution of the final least-squares solve (knots, weights, λ, ...)
    history : dict, the hybrid's convergence history: ``mep`` (per generation ``best_phi,
        mean_phi, n_feasible, n_species, penalty, evaluations, generation``), ``dop1``,
        ``dop2`` (f̃ per iteration, the start first); empty for a fixed fit
    evaluations : int, least-squares / objective evaluations of all stages
    uv : (N, 2) array or None, the parameters of the final fit where a stage changed them
        (parameter correction); None: the input's
    """

    surface: object
    metrics: dict
    stages: tuple
    seed: int | None = None
    solution: LSQSolution | None = None
    history: dict = field(default_factory=dict)
    evaluations: int = 0
    uv: np.ndarray | None = None


class LeastSquaresProblem:
    """A data set prepared once for many least-squares solves (paper 1, §3.1).

    Parameters
    ----------
    points : (N, 3) array_like
        Target points (TPs).
    uv : (N, 2) array_like
        Their parameters in [0, 1]² (e.g. from the shape-preserving map).
    faces : (m, 3) int array_like, optional
        The tessellation, for ``K_max`` (Eq. 34).  Without it, the uv points are
        Delaunay-triangulated and that tessellation is used.
    l_max : float, optional
        Override ``L_max`` (largest distance between target points) of Eq. 34.
    k_max : "paper" (default), "length", "qQ" or float, optional
        ``K_max`` of Eq. 34: the paper's largest |discrete Gaussian curvature|, ``1/L_max²``,
        a quantile of |K|, or a value (:func:`nurbsfit.fit.objectives.resolve_k_max`).

    Raises
    ------
    InputError
        for wrong shapes, non-finite values, parameters outside [0, 1]² or fewer than 3 points.
    """

    #: extra Gauss points per direction (beyond degree + 1) of the rational energy quadrature
    rational_gauss_extra = 4

    def __init__(self, points, uv, *, faces=None, l_max=None, k_max=None):
        P = np.asarray(points, dtype=np.float64)
        U = np.asarray(uv, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != 3:
            raise InputError(f"points must have shape (N, 3), got {P.shape}")
        if U.ndim != 2 or U.shape[1] != 2:
            raise InputError(f"uv must have shape (N, 2), got {U.shape}")
        if len(P) != len(U):
            raise InputError(f"points and uv must have the same length, got {len(P)} points and {len(U)} parameters")
        if len(P) < 3:
            raise InputError(f"at least 3 target points are needed, got {len(P)}")
        for name, arr in (("points", P), ("uv", U)):
            if not np.all(np.isfinite(arr)):
                bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
                raise InputError(f"{name}[{bad}] is not finite ({arr[bad].tolist()}); remove or repair that point")
        tol = 1e-9
        if U.min() < -tol or U.max() > 1 + tol:
            bad = int(np.argwhere((U < -tol) | (U > 1 + tol))[0, 0])
            raise InputError(f"parameters must lie in [0, 1]²; uv[{bad}] = {U[bad].tolist()}; "
                             "normalise the parametrization onto the unit square")
        U = np.clip(U, 0.0, 1.0)
        self.points = P.copy()
        self.uv = U.copy()
        self.points.setflags(write=False)
        self.uv.setflags(write=False)
        self.n_points = len(P)
        lo, hi = P.min(axis=0), P.max(axis=0)
        self.center = 0.5 * (lo + hi)
        self.bbox_diagonal = float(np.linalg.norm(hi - lo))
        C = P - self.center
        self._bb = float(np.einsum("ij,ij->", C, C))
        order = np.argsort(U[:, 0], kind="stable")
        self._order_u = order
        self._a_u = np.ascontiguousarray(U[order, 0])
        self._b_u = np.ascontiguousarray(U[order, 1])
        self._xyz_u = np.ascontiguousarray(C[order])
        self._by_v = None
        self._work = _Workspace()
        self.faces = None if faces is None else np.asarray(faces, dtype=np.int64)
        self.l_max = float(l_max) if l_max is not None else diameter(P)
        rule = parse_k_max("paper" if k_max is None else k_max)
        F = self.faces
        if rule == "length" or not isinstance(rule, str):
            F = np.zeros((0, 3), np.int64)          # no curvature needed
        elif F is None:
            from scipy.spatial import Delaunay

            try:
                F = Delaunay(U).simplices
            except Exception:
                F = np.zeros((0, 3), np.int64)
        self.k_max = resolve_k_max(rule, P, F, self.l_max)
        self._uniform_lam = {}  # (p1, p2, r1, r2) -> λ, see uniform_lambda
        if self.l_max <= 0:
            raise InputError("all target points coincide (L_max = 0); nothing to fit")

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_by_v"] = None
        d["_work"] = None
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._work = _Workspace()

    def _sorted(self, swapped):
        if not swapped:
            return self._a_u, self._b_u, self._xyz_u
        if self._by_v is None:
            order = np.argsort(self.uv[:, 1], kind="stable")
            C = self.points - self.center
            self._by_v = (np.ascontiguousarray(self.uv[order, 1]), np.ascontiguousarray(self.uv[order, 0]),
                          np.ascontiguousarray(C[order]))
        return self._by_v

    def uniform_lambda(self, degrees, counts) -> float:
        """λ of Eq. 30 at uniform knots with these degrees and interior-knot counts (cached).

        With ``smoothing="uniform"`` every knot vector of a species (p1, p2, r1, r2) uses this
        λ, so the knot values cannot lower the smoothing weight.  Under Eq. 30 proper
        (``"paper"``), a very narrow span at a clamped end (basis second derivatives ~ p²/h²,
        so ‖E‖_F ~ h^-3/2) or a cluster of p knots makes ‖E‖_F huge and λ tiny: on the ear the
        search puts the first u-knot at 2e-4 and gets λ ≈ 2e-10 where uniform knots give
        3e-5, which switches the smoothing off.
        """
        key = (int(degrees[0]), int(degrees[1]), int(counts[0]), int(counts[1]))
        if key not in self._uniform_lam:
            kn = resolve_knots((key[2], key[3]), key[:2])
            self._uniform_lam[key] = float(self.solve(key[:2], kn, smoothing="paper", check=False).lam)
        return self._uniform_lam[key]

    def count_empty_spans(self, degrees, knots) -> int:
        """Number of non-degenerate knot spans (both directions) holding no parameter (Eq. 35).

        The same spans :meth:`solve` reports in ``empty_spans`` (a parameter on a knot
        belongs to the span on its right; 1.0 to the last span), found in
        ``O(r log N)`` on the sorted parameters, without assembling anything.
        """
        total = 0
        for d, (t, p) in enumerate(zip(knots, degrees)):
            t = np.asarray(t, dtype=np.float64)
            p = int(p)
            xs = self._a_u if d == 0 else self._sorted(True)[0]
            n = t.shape[0] - p - 1
            lo = t[p:n]
            hi = t[p + 1:n + 1]
            first = np.searchsorted(xs, lo, side="left")
            last = np.searchsorted(xs, hi, side="left")
            last[-1] = xs.shape[0]
            total += int(np.count_nonzero((hi > lo) & (last == first)))
        return total

    # ------------------------------------------------------------------ solve
    def solve(self, degrees, knots, weights=None, smoothing="paper", *, residual="fast",
              pivot_tol=1e-10, check=True, keep_factor=False) -> LSQSolution:
        """Control points of the least-squares surface, paper 1 Eq. 27, and its objectives.

        The composition of the visible steps: :meth:`assemble` (G and Dᵀb in band storage,
        E's factors), :func:`smoothing_weight` (λ, Eq. 30), :meth:`NormalEquations.add_smoothing`,
        :meth:`empty_spans_of` (Eq. 35), :func:`factor_banded` + :func:`solve_banded`
        (banded Cholesky, pivot-ratio rank check) and :meth:`diagnose` (f, f̃, Φ).

        Parameters
        ----------
        degrees : (p, q) ints, 1 <= p, q <= 12
        knots : (tu, tv) full clamped knot vectors on [0, 1]
        weights : (nu, nv) positive array, optional; None or all ones: B-spline
        smoothing : "paper" (λ = ‖G‖_F / ‖E‖_F, Eq. 30), "uniform" (Eq. 30 at uniform knots with
            the same degrees and knot counts: λ then depends on the integers only, see
            :meth:`uniform_lambda`), a number ≥ 0, or 0 (none)
        residual : "fast" (f = bᵀb − Xᵀ Dᵀb, no second pass; absolute error ~1e-16 bᵀb)
            or "exact" (surface evaluated at every point)
        pivot_tol : float, pivots ``L_ii² / A_ii`` below this flag a rank deficiency
        check : bool, validate the knots (skip on hot paths with trusted input)
        keep_factor : bool, keep the Cholesky factor in the solution for
            :meth:`LSQSolution.solve_system` (otherwise work arrays are reused between
            solves; a problem object is not meant to be shared between threads)

        Returns
        -------
        LSQSolution
        """
        t0 = time.perf_counter()
        p, q = int(degrees[0]), int(degrees[1])
        tu = np.ascontiguousarray(knots[0], dtype=np.float64)
        tv = np.ascontiguousarray(knots[1], dtype=np.float64)
        if check:
            _check_knots(tu, p, "u")
            _check_knots(tv, q, "v")
        if residual not in ("fast", "exact"):
            raise InputError(f"residual must be 'fast' or 'exact', got {residual!r}", parameter="residual")
        # before any work array is touched: "uniform" may run a solve of its own
        rule = self.smoothing_rule(smoothing, (p, q), (tu.shape[0] - 2 * (p + 1), tv.shape[0] - 2 * (q + 1)))
        W = _check_weights(weights, (tu.shape[0] - p - 1, tv.shape[0] - q - 1), check)
        neq = self.assemble((p, q), (tu, tv), W, keep_factor=keep_factor)
        lam = smoothing_weight(rule, *neq.frobenius2()) if rule == "paper" else rule
        neq.add_smoothing(lam)
        empty, reasons = self.empty_spans_of(neq)
        fac = factor_banded(neq.band, pivot_tol)
        if fac.factor is None:
            reasons.append(fac.reason)
            return self._failed(tu, tv, p, q, W, lam, empty, "; ".join(reasons), t0)
        if fac.reason:
            reasons.append(fac.reason)
        X = solve_banded(fac.factor, neq.rhs)
        return self.diagnose(neq, X, lam, fac, empty, reasons, residual=residual, t0=t0, keep_factor=keep_factor)

    def smoothing_rule(self, smoothing, degrees, counts):
        """The λ rule of a solve: ``"paper"`` (Eq. 30 from this solve's G and E) or a number.

        ``"uniform"`` becomes the number :meth:`uniform_lambda` of ``degrees`` and the
        interior-knot ``counts`` (r1, r2); a number must be >= 0.

        Raises
        ------
        InputError
            for any other value.
        """
        if isinstance(smoothing, str):
            if smoothing == "uniform":
                return self.uniform_lambda(degrees, counts)
            if smoothing == "paper":
                return "paper"
        else:
            try:
                lam = float(smoothing)
            except (TypeError, ValueError):
                lam = float("nan")
            if lam >= 0:
                return lam
        raise InputError(f"smoothing must be 'paper', 'uniform' or a number >= 0, got {smoothing!r}",
                         parameter="smoothing")

    def assemble(self, degrees, knots, weights=None, *, keep_factor=False) -> "NormalEquations":
        """Step 1: the normal equations ``G X = Dᵀb`` (Eq. 27–29) in LAPACK lower band storage.

        Control points are ordered so that the direction with the smaller half-bandwidth
        ``kd = p_a n_b + p_b`` is the inner index (``swapped`` when that is u).  B-spline:
        cell moments of the points (no basis evaluation per point), contracted by batched
        BLAS products into the band; E's 1-D Gram factors (Gauss–Legendre per span).
        NURBS: G and Dᵀb per point, E by element-wise 2-D Gauss quadrature, both banded.

        Parameters
        ----------
        degrees : (p, q)
        knots : (tu, tv) validated full clamped knot vectors
        weights : (nu, nv) array or None (B-spline; all ones are passed as None)
        keep_factor : bool, fresh arrays instead of the reused work arrays

        Returns
        -------
        NormalEquations
        """
        p, q = int(degrees[0]), int(degrees[1])
        tu, tv = knots
        nu = tu.shape[0] - p - 1
        nv = tv.shape[0] - q - 1
        rational = weights is not None
        kd_v = p * nv + q
        kd_u = q * nu + p
        swapped = kd_u < kd_v
        if swapped:
            ta, pa, tb, pb, na, nb, kd = tv, q, tu, p, nv, nu, kd_u
        else:
            ta, pa, tb, pb, na, nb, kd = tu, p, tv, q, nu, nv, kd_v
        a, b, xyz = self._sorted(swapped)
        ncp = na * nb
        taba = _span_table(ta, pa)
        tabb = _span_table(tb, pb)
        nsa = na - pa
        nsb = nb - pb
        work = self._work
        cnt = work.get("cnt", (nsa, nsb), np.int64)
        band = np.zeros((ncp, kd + 1)) if keep_factor else work.get("band", (ncp, kd + 1))
        rhs = work.get("rhs", (ncp, 3))
        ga = gb = eband = Wi = None
        if not rational:
            ca, mida, iha = K.chebyshev_coefficients(ta, pa, _NODES[pa], _TMATS[pa])
            cb, midb, ihb = K.chebyshev_coefficients(tb, pb, _NODES[pb], _TMATS[pb])
            mu = work.get("mu", (nsa, 2 * pa + 1, nsb, 2 * pb + 1))
            mx = work.get("mx", (nsa, nsb, pa + 1, pb + 1, 3))
            K.accumulate_moments(a, b, xyz, ta, pa, taba, mida, iha, tb, pb, tabb, midb, ihb, mu, mx, cnt)
            _assemble_band(mu, cnt, K.product_coefficients(ca), K.product_coefficients(cb), pa, pb, na, nb, band,
                           work=work)
            K.assemble_rhs_moments(mx, cnt, ca, cb, pa, pb, na, nb, rhs)
            gxa, gwa = _GAUSS[pa]
            gxb, gwb = _GAUSS[pb]
            ga = K.gram_matrices(ta, pa, gxa, gwa)
            gb = K.gram_matrices(tb, pb, gxb, gwb)
        else:
            W = np.asarray(weights, dtype=np.float64)
            Wi = np.ascontiguousarray(W.T if swapped else W)
            K.assemble_rational(a, b, xyz, ta, pa, taba, tb, pb, tabb, Wi, band, rhs, cnt)
            gxa, gwa = _GAUSS[min(pa + self.rational_gauss_extra, _MAXDEG)]
            gxb, gwb = _GAUSS[min(pb + self.rational_gauss_extra, _MAXDEG)]
            eband = np.zeros_like(band) if keep_factor else work.get("eband", band.shape)
            _rational_energy(ta, pa, tb, pb, Wi, gxa, gwa, gxb, gwb, eband)
        return NormalEquations(band=band, rhs=rhs, cnt=cnt, ga=ga, gb=gb, eband=eband, weights=Wi,
                               swapped=swapped, knots=(tu, tv), degrees=(p, q), inner=(ta, pa, taba, tb, pb, tabb),
                               shape=(na, nb), sorted_points=(a, b, xyz))

    def empty_spans_of(self, neq: "NormalEquations"):
        """Step 4 (rank condition Eq. 35, first part): the knot spans that hold no parameter.

        Returns
        -------
        empty : dict ``{"u": [...], "v": [...]}`` of span indices (non-degenerate spans only)
        reasons : list of str, one per direction with empty spans (names up to 5 spans)
        """
        ta, pa, _, tb, pb, _ = neq.inner
        tu, tv = neq.knots
        p, q = neq.degrees
        cnt = neq.cnt
        empty = {"u": [], "v": []}
        ca_cnt = cnt.sum(axis=1)
        cb_cnt = cnt.sum(axis=0)
        ea = [int(i) for i in np.flatnonzero(ca_cnt == 0) if ta[i + pa + 1] > ta[i + pa]]
        eb = [int(i) for i in np.flatnonzero(cb_cnt == 0) if tb[i + pb + 1] > tb[i + pb]]
        empty["v" if neq.swapped else "u"] = ea
        empty["u" if neq.swapped else "v"] = eb
        reasons = []
        for d in ("u", "v"):
            if empty[d]:
                t = tu if d == "u" else tv
                pd = p if d == "u" else q
                spans = ", ".join(f"{i} [{t[i + pd]:.6g}, {t[i + pd + 1]:.6g})" for i in empty[d][:5])
                more = f" and {len(empty[d]) - 5} more" if len(empty[d]) > 5 else ""
                reasons.append(f"knot span(s) in {d} hold no parameters: {spans}{more}")
        return empty, reasons

    def diagnose(self, neq: "NormalEquations", X, lam, fac: "BandFactor", empty, reasons, *, residual="fast",
                 t0=None, keep_factor=False) -> LSQSolution:
        """Step 6: objectives of the solution ``X`` (Eq. 20, 21, 34, 46) and the result.

        ``f = bᵀb − Xᵀ Dᵀb`` (Eq. 20 at the optimum, ``residual="fast"``) or the residual at
        every point (``"exact"``); J = Σ Xᵀ E X; f̃ and Φ by :func:`merit_tilde` and
        :func:`merit_phi`.  A negative or NaN f̃ (rounding in a near-singular system) is
        flagged infeasible with f̃ = inf.

        Parameters
        ----------
        neq : NormalEquations of the solve (λE already added)
        X : (nu * nv, 3) solution in the band's control-point order (centred coordinates)
        lam : float
        fac : BandFactor
        empty, reasons : from :meth:`empty_spans_of` (+ the factorisation's note)
        """
        t0 = time.perf_counter() if t0 is None else t0
        na, nb = neq.shape
        ta, pa, taba, tb, pb, tabb = neq.inner
        a, b, xyz = neq.sorted_points
        rational = neq.eband is not None
        if rational:
            energy = _band_quadratic(neq.eband, X)
        else:
            energy = K.energy_quadratic(neq.ga, neq.gb, X.reshape(na, nb, 3))
        if residual == "exact":
            Pw = _homog(X.reshape(na, nb, 3), neq.weights)
            res = np.empty((len(a), 3))
            K.point_residuals(a, b, xyz, ta, pa, taba, tb, pb, tabb, Pw, res)
            data = float(np.einsum("ij,ij->", res, res))
            fval = data + lam * energy
        else:
            fval = self._bb - float(np.einsum("ij,ij->", X, neq.rhs))
            data = max(fval - lam * energy, 0.0)
        cp = X.reshape(na, nb, 3)
        W = neq.weights
        if neq.swapped:
            cp = cp.transpose(1, 0, 2)
            W = None if W is None else W.T
        cp = cp + self.center
        ft = merit_tilde(data, energy, lam, self.l_max, self.k_max)
        if not ft >= 0.0:  # negative or NaN: only rounding in a near-singular system produces that
            reasons.append(f"the objective is not a number >= 0 (f̃ = {ft:.3g}, thin-plate energy {energy:.3g}): "
                           "G + λE is too ill-conditioned for these knots")
            ft = float("inf")
        tu, tv = neq.knots
        p, q = neq.degrees
        ph = merit_phi(ft, tu.shape[0] - 2 * (p + 1), tv.shape[0] - 2 * (q + 1))
        tu.setflags(write=False)
        tv.setflags(write=False)
        return LSQSolution(
            control_points=cp, weights=(None if W is None else W.copy()), knots=(tu, tv), degrees=(p, q),
            lam=lam, f=fval, data_term=data, energy=energy, f_tilde=ft, phi=ph,
            f_av=_f_av(ft, self.n_points), ok=not reasons, reason="; ".join(reasons), empty_spans=empty,
            min_pivot=fac.min_pivot, n_points=self.n_points, seconds=time.perf_counter() - t0,
            _factor=(fac.factor, neq.swapped) if keep_factor else None)

    def _failed(self, tu, tv, p, q, W, lam, empty, reason, t0):
        nu = tu.shape[0] - p - 1
        nv = tv.shape[0] - q - 1
        inf = float("inf")
        return LSQSolution(
            control_points=np.full((nu, nv, 3), np.nan), weights=W, knots=(tu, tv), degrees=(p, q),
            lam=lam, f=inf, data_term=inf, energy=inf, f_tilde=inf, phi=inf, f_av=inf, ok=False,
            reason=reason, empty_spans=empty, min_pivot=0.0, n_points=self.n_points,
            seconds=time.perf_counter() - t0, _factor=None)


@dataclass(eq=False, repr=False)
class NormalEquations:
    """The assembled system of one solve (:meth:`LeastSquaresProblem.assemble`).

    Attributes
    ----------
    band : (nu * nv, kd + 1) array, ``G`` (then ``G + λE``) in LAPACK's lower band layout
        ``band[i, d] = H[i + d, i]``, control points in the oriented order
    rhs : (nu * nv, 3) array, ``Dᵀ b`` of the centred points
    cnt : (n_spans_a, n_spans_b) int array, points per knot-span cell
    ga, gb : (3, n, p + 1) arrays, 1-D Gram factors of E (B-spline), else None
    eband : (nu * nv, kd + 1) array, E in band form (NURBS), else None
    weights : (na, nb) array in the oriented order (NURBS), else None
    swapped : bool, v is the outer index (u inner)
    knots, degrees : the solve's (tu, tv) and (p, q)
    inner : (ta, pa, span table a, tb, pb, span table b), oriented
    shape : (na, nb), oriented control-net shape
    sorted_points : (a, b, xyz) the points' oriented parameters and centred coordinates
    """

    band: np.ndarray
    rhs: np.ndarray
    cnt: np.ndarray
    ga: np.ndarray | None
    gb: np.ndarray | None
    eband: np.ndarray | None
    weights: np.ndarray | None
    swapped: bool
    knots: tuple
    degrees: tuple
    inner: tuple
    shape: tuple
    sorted_points: tuple

    def frobenius2(self):
        """``(‖G‖_F², ‖E‖_F²)`` for λ of Eq. 30 (E's from its 1-D factors for a B-spline)."""
        g2 = K.band_frobenius2(self.band)
        e2 = K.band_frobenius2(self.eband) if self.eband is not None else K.energy_frobenius2(self.ga, self.gb)
        return g2, e2

    def add_smoothing(self, lam):
        """Step 3: ``band += λ E`` (Eq. 27; nothing for λ = 0)."""
        if lam > 0:
            if self.eband is not None:
                self.band += lam * self.eband
            else:
                na, nb = self.shape
                K.add_scaled_energy(self.band, self.ga, self.gb, self.inner[1], self.inner[4], na, nb, lam)


@dataclass(frozen=True, eq=False, repr=False)
class BandFactor:
    """Banded Cholesky factor with its rank check (:func:`factor_banded`).

    Attributes
    ----------
    factor : (kd + 1, n) array in LAPACK's lower layout, or None (factorisation failed)
    min_pivot : float, ``min L_ii² / A_ii`` (0 when failed)
    argmin : int, the unknown of the smallest pivot ratio (or of the failure)
    reason : str, empty when the factor exists and every pivot ratio is >= the tolerance
    """

    factor: np.ndarray | None
    min_pivot: float
    argmin: int
    reason: str


def smoothing_weight(rule, g2, e2) -> float:
    """Step 2: the smoothing weight λ of Eq. 27.

    Parameters
    ----------
    rule : "paper" (Eq. 30: ``λ = ‖G‖_F / ‖E‖_F``, 0 when E = 0) or a number >= 0 (returned)
    g2, e2 : float, ``‖G‖_F²`` and ``‖E‖_F²``
    """
    if isinstance(rule, str):
        return float(np.sqrt(g2 / e2)) if e2 > 0 else 0.0
    return float(rule)


def factor_banded(band, pivot_tol=1e-10, *, overwrite=True) -> BandFactor:
    """Step 5a: banded Cholesky of ``G + λE`` (LAPACK ``dpbtrf``) and the rank check of Eq. 35.

    Parameters
    ----------
    band : (n, kd + 1) array, lower band ``band[i, d] = H[i + d, i]`` (C order; ``band.T`` is
        LAPACK's layout, so no copy is made); overwritten with the factor when ``overwrite``
    pivot_tol : float, pivot ratios ``L_ii² / H_ii`` below this are reported in ``reason``

    Returns
    -------
    BandFactor
    """
    diag = band[:, 0].copy()
    n = band.shape[0]
    c, info = lapack.dpbtrf(band.T, lower=1, overwrite_ab=1 if overwrite else 0)
    if info != 0:
        return BandFactor(None, 0.0, int(info - 1),
                          f"G + λE is singular: the Cholesky factorisation failed at pivot {info - 1} "
                          f"of {n} (too many control points for the data; fewer knots or smoothing > 0)")
    piv = c[0] * c[0] / np.where(diag > 0, diag, 1.0)
    i = int(piv.argmin())
    min_piv = float(piv[i])
    reason = ""
    if min_piv < pivot_tol:
        reason = (f"G + λE is numerically rank deficient: smallest pivot ratio {min_piv:.3g} "
                  f"< {pivot_tol:g} at unknown {i}")
    return BandFactor(c, min_piv, i, reason)


def solve_banded(factor, rhs) -> np.ndarray:
    """Step 5b: ``X`` of ``(G + λE) X = rhs`` from :func:`factor_banded`'s factor (``dpbtrs``).

    Parameters
    ----------
    factor : (kd + 1, n) lower band factor
    rhs : (n,) or (n, k) array

    Returns
    -------
    array of the shape of ``rhs``
    """
    X, _ = lapack.dpbtrs(factor, rhs, lower=1)
    return X


def merit_tilde(data, energy, lam, l_max, k_max) -> float:
    """f̃ of Eq. 34: ``data / L_max² + λ J K_max`` (data = Σ residual², J = Σ Xᵀ E X)."""
    return data / (l_max * l_max) + lam * energy * k_max


def merit_phi(f_tilde, r1, r2) -> float:
    """Φ of Eq. 34: ``f̃^(1 / (r1 + r2))`` (f̃ itself without interior knots)."""
    e = r1 + r2
    return f_tilde ** (1.0 / e) if e > 0 else f_tilde


def _check_weights(weights, shape, check):
    """The weights as an array, or None for a B-spline (None or all ones)."""
    if weights is None:
        return None
    W = np.asarray(weights, dtype=np.float64)
    if W.shape != tuple(shape):
        raise InputError(f"weights must have shape ({shape[0]}, {shape[1]}) (the control net), got {W.shape}",
                         parameter="weights")
    if check and (not np.all(np.isfinite(W)) or W.min() <= 0):
        raise InputError("weights must be finite and positive", parameter="weights")
    if np.all(W == 1.0):
        return None
    return W


# ---------------------------------------------------------------------- helpers
def _check_knots(t, p, d):
    if not 1 <= p <= _MAXDEG:
        raise InputError(f"degree in {d} must be between 1 and {_MAXDEG}, got {p}")
    validate_knots(t, p, name=f"knots in {d}", domain=(0.0, 1.0))


def _band_to_dense(g):
    n, w = g.shape
    M = np.zeros((n, n))
    for d in range(w):
        idx = np.arange(n - d)
        M[idx, idx + d] = g[: n - d, d]
        M[idx + d, idx] = g[: n - d, d]
    return M


def energy_matrix(knots, degrees, weights=None, *, gauss_extra=4):
    """The thin-plate energy matrix E = A + 2B + C (paper 1 Eq. 24–26) as a sparse matrix.

    Control points ordered ``iu * nv + iv`` (``nurbsfit.spline`` convention).  For a
    B-spline, ``E = Gu2 ⊗ Gv0 + 2 Gu1 ⊗ Gv1 + Gu0 ⊗ Gv2`` (exact); with ``weights``,
    element-wise 2-D Gauss quadrature with ``degree + gauss_extra`` points per direction.

    Returns
    -------
    scipy.sparse.csr_array (nu*nv, nu*nv)
    """
    import scipy.sparse as sp

    tu = np.ascontiguousarray(knots[0], dtype=np.float64)
    tv = np.ascontiguousarray(knots[1], dtype=np.float64)
    p, q = int(degrees[0]), int(degrees[1])
    nu, nv = tu.size - p - 1, tv.size - q - 1
    if weights is None:
        ga, gb = gram_1d(tu, p)[0], gram_1d(tv, q)[0]
        Ua = [sp.csr_array(ga[r]) for r in range(3)]
        Vb = [sp.csr_array(gb[r]) for r in range(3)]
        E = sp.kron(Ua[2], Vb[0]) + 2 * sp.kron(Ua[1], Vb[1]) + sp.kron(Ua[0], Vb[2])
        return sp.csr_array(E)
    W = np.ascontiguousarray(weights, dtype=np.float64)
    kd = p * nv + q
    eb = np.zeros((nu * nv, kd + 1))
    gxa, gwa = _GAUSS[min(p + gauss_extra, _MAXDEG)]
    gxb, gwb = _GAUSS[min(q + gauss_extra, _MAXDEG)]
    K.assemble_rational_energy(tu, p, tv, q, W, gxa, gwa, gxb, gwb, eb)
    return sp.csr_array(_band_to_dense(eb))


class _Workspace:
    """Reusable zeroed work arrays (growing flat buffers), so that repeated solves of
    different sizes do not pay page faults for fresh large allocations."""

    def __init__(self):
        self._bufs = {}

    def get(self, name, shape, dtype=np.float64, zero=True):
        n = 1
        for d in shape:
            n *= int(d)
        buf = self._bufs.get(name)
        if buf is None or buf.size < n or buf.dtype != dtype:
            buf = np.empty(max(n, int(1.25 * (0 if buf is None else buf.size))), dtype=dtype)
            self._bufs[name] = buf
        a = buf[:n].reshape(shape)
        if zero:
            a.fill(0)
        return a


#: the last rational energy band (key, band): E depends on knots, degrees and weights only, so
#: repeated solves at fixed knots and weights with other parameters (the parameter correction's
#: rounds, each a new problem) reuse it instead of the 2-D quadrature (~17 ms on the ear's net)
_LAST_ENERGY: list = [None, None]


def _rational_energy(ta, pa, tb, pb, Wi, gxa, gwa, gxb, gwb, eband):
    """``K.assemble_rational_energy`` into the zeroed ``eband``, reusing the last result for the same input."""
    key = (pa, pb, gxa.size, gxb.size, ta.tobytes(), tb.tobytes(), Wi.shape, Wi.tobytes())
    last_key, last = _LAST_ENERGY
    if last_key == key and last.shape == eband.shape:
        np.copyto(eband, last)
        return
    K.assemble_rational_energy(ta, pa, tb, pb, Wi, gxa, gwa, gxb, gwb, eband)
    _LAST_ENERGY[0], _LAST_ENERGY[1] = key, eband.copy()


def _assemble_band(mu, cnt, cua, cub, pa, pb, na, nb, band, work=None):
    """G in band form from the cell moments, the two contractions as batched matrix products.

    ``T_i = Cua_i @ mu_i`` per row of cells, summed over cells into ``H``, then
    ``O_j = H_j @ Cub_jᵀ`` per column of cells, scattered into the band
    (``G[(ia,ib),(ja,jb)] = Σ_cells Σ_{m,l} Cua[i,a,a',m] Cub[j,b,b',l] mu[i,j,m,l]``; the
    loop version is the oracle ``tests/_oracles.assemble_band_moments``).
    """
    if work is None:
        work = _Workspace()
    nsa, ma, nsb, mb = mu.shape
    pairs = _PAIRS[pa]
    npr = pairs.shape[0]
    T = work.get("T", (nsa, npr, nsb * mb), zero=False)
    A = work.get("A", (nsa, npr, ma), zero=False)
    np.copyto(A, cua[:, pairs[:, 0], pairs[:, 1], :])
    np.matmul(A, mu.reshape(nsa, ma, nsb * mb), out=T)
    H = work.get("H", (na, pa + 1, nsb * mb))
    K.scatter_first_contraction(T, pairs, nsb, mb, H)
    Hm = work.get("Hm", (nsb, na * (pa + 1), mb), zero=False)
    np.copyto(Hm, H.reshape(na * (pa + 1), nsb, mb).transpose(1, 0, 2))
    C = work.get("C", (nsb, mb, (pb + 1) ** 2), zero=False)
    np.copyto(C, cub.reshape(nsb, (pb + 1) ** 2, mb).transpose(0, 2, 1))
    O = work.get("O", (nsb, na * (pa + 1), (pb + 1) ** 2), zero=False)
    np.matmul(Hm, C, out=O)
    K.scatter_band(O, pa, pb, na, nb, band)


def _band_quadratic(band, X):
    """Σ over columns of Xᵀ M X for a symmetric M in lower band form."""
    n, w = band.shape
    tot = float(np.einsum("i,ij,ij->", band[:, 0], X, X))
    for d in range(1, w):
        tot += 2.0 * float(np.einsum("i,ij,ij->", band[: n - d, d], X[: n - d], X[d:]))
    return tot


def _homog(cp, W):
    na, nb, _ = cp.shape
    Pw = np.empty((na, nb, 4))
    if W is None:
        Pw[..., :3] = cp
        Pw[..., 3] = 1.0
    else:
        Pw[..., :3] = cp * W[..., None]
        Pw[..., 3] = W
    return Pw


def fit_knots(degrees, *, n_knots=None, knots=None):
    """Full knot vectors (tu, tv) from exactly one of ``n_knots`` and ``knots``.

    Parameters
    ----------
    degrees : (p, q)
    n_knots : int or (r1, r2) ints, optional
        Numbers of interior knots per direction (uniform knots).
    knots : (tu, tv) arrays, optional
        Knot vectors per direction: full clamped vectors (detected by their clamped ends)
        or interior values in ]0, 1[.

    Returns
    -------
    (tu, tv) float arrays

    Raises
    ------
    InputError
        when neither or both are given, counts are passed as ``knots`` or vectors as
        ``n_knots``, or there are not two entries (u, v).
    """
    if (n_knots is None) == (knots is None):
        raise InputError("give exactly one of n_knots=(r1, r2) (interior-knot counts, uniform knots) and "
                         "knots=(tu, tv) (knot vectors)", parameter="knots" if knots is not None else "n_knots")
    if n_knots is not None:
        nk = (n_knots, n_knots) if np.isscalar(n_knots) else tuple(n_knots)
        if len(nk) != 2 or not all(np.isscalar(k) for k in nk):
            raise InputError(f"n_knots must be a count or two counts (r1, r2) of interior knots, got {n_knots!r}; "
                             "pass knot vectors as knots=(tu, tv)", parameter="n_knots")
        return resolve_knots(nk, degrees)
    if np.isscalar(knots):
        raise InputError(f"knots=(tu, tv) takes knot vectors, got the number {knots!r}; for interior-knot counts "
                         "use n_knots=(r1, r2)", parameter="knots")
    if len(knots) != 2:
        raise InputError(f"knots must give one entry per direction (u, v), got {len(knots)}", parameter="knots")
    if any(np.isscalar(k) for k in knots):
        raise InputError(f"knots=(tu, tv) takes knot vectors (full or interior values), got {tuple(knots)!r}; "
                         "for interior-knot counts use n_knots=(r1, r2)", parameter="knots")
    return resolve_knots(tuple(knots), degrees)


def as_problem(data, uv=None, *, faces=None, k_max=None) -> LeastSquaresProblem:
    """The :class:`LeastSquaresProblem` of a fit's input.

    Parameters
    ----------
    data : Parametrization (its points, uv clipped to [0, 1]² and mesh faces, if any),
        LeastSquaresProblem (returned as is), or (N, 3) points with ``uv``
    uv : (N, 2) array, with points only
    faces : (m, 3) int array, optional, with points only (K_max of Eq. 34)
    k_max : K_max rule of Eq. 34 (:class:`LeastSquaresProblem`)
    """
    if isinstance(data, LeastSquaresProblem):
        if uv is not None:
            raise InputError("uv is given with a LeastSquaresProblem, which holds its own parameters", parameter="uv")
        return data
    if hasattr(data, "uv") and hasattr(data, "points") and hasattr(data, "corners"):  # a Parametrization
        if uv is not None:
            raise InputError("uv is given with a Parametrization, which holds its own parameters", parameter="uv")
        mesh = getattr(data, "mesh", None)
        f = None if mesh is None else np.asarray(mesh.faces, dtype=np.int64)
        return LeastSquaresProblem(np.asarray(data.points, dtype=np.float64),
                                   np.clip(np.asarray(data.uv, dtype=np.float64), 0.0, 1.0),
                                   faces=f if faces is None else faces, k_max=k_max)
    if uv is None:
        raise InputError("uv is missing: pass a Parametrization, or points (N, 3) with their uv (N, 2)",
                         parameter="uv")
    return LeastSquaresProblem(data, uv, faces=faces, k_max=k_max)


def fit_surface(data, uv=None, *, degrees, n_knots=None, knots=None, weights=None, smoothing="paper",
                faces=None, problem=None, distances=True, k_max=None) -> FitResult:
    """Fit a B-spline (or NURBS, with ``weights``) surface to points with known parameters.

    Paper 1 Eq. 27 with thin-plate smoothing (Eq. 20–30).

    Parameters
    ----------
    data : Parametrization (from :func:`nurbsfit.parametrize` or
        ``Parametrization.from_points``), LeastSquaresProblem, or (N, 3) points with ``uv``
    uv : (N, 2) array in [0, 1]², with points only
    degrees : (p, q) or int
    n_knots : int or (r1, r2), numbers of interior knots (uniform knots)
    knots : (tu, tv), knot vectors per direction (full clamped or interior values); give
        exactly one of ``n_knots`` and ``knots``
    weights : (nu, nv) array, optional
    smoothing : "paper", "uniform", a number >= 0, or 0
    faces : (m, 3) int array, optional (for K_max of Eq. 34), with points only
    problem : LeastSquaresProblem, optional, a prepared problem of the same data (reused)
    distances : bool, compute true point-to-surface distances (Newton closest point)
    k_max : K_max rule of Eq. 34 (default "paper")

    Returns
    -------
    FitResult with one StageRecord ``"least-squares"`` and ``metrics``: lambda, f, f_tilde,
    phi, f_av, rms_param, max_param, rms_distance, max_distance (and ``*_rel`` relative to
    the bounding-box diagonal), bbox_diagonal, n_points, n_control_points, degrees,
    interior_knots, ok, reason, seconds.

    Raises
    ------
    RankDeficientFitError
        when G + λE is singular (no control points can be computed); the message
        names the knot spans without parameters.
    InputError
        for bad knots (see :func:`fit_knots`) and bad data.
    """
    from .distance import distance_metrics

    t0 = time.perf_counter()
    if np.isscalar(degrees):
        degrees = (int(degrees), int(degrees))
    degrees = (int(degrees[0]), int(degrees[1]))
    tu, tv = fit_knots(degrees, n_knots=n_knots, knots=knots)
    prob = problem if problem is not None else as_problem(data, uv, faces=faces, k_max=k_max)
    sol = prob.solve(degrees, (tu, tv), weights=weights, smoothing=smoothing, residual="exact")
    if not np.all(np.isfinite(sol.control_points)):
        raise RankDeficientFitError(
            f"cannot fit degrees {degrees} with {sol.interior_knots} interior knots to {prob.n_points} points: "
            f"{sol.reason}")
    if not sol.ok:
        warnings.warn(f"rank condition (paper 1 Eq. 35) not met: {sol.reason}", NurbsfitWarning, stacklevel=2)
    surf = sol.surface()
    metrics = solution_metrics(sol, prob)
    if distances:
        metrics.update(distance_metrics(surf, prob.points, prob.uv, bbox_diagonal=prob.bbox_diagonal))
    metrics["seconds"] = time.perf_counter() - t0
    nan = float("nan")
    stage = StageRecord.of_solution("least-squares", sol, metrics["seconds"], 1,
                                    rms_distance=metrics.get("rms_distance", nan),
                                    max_distance=metrics.get("max_distance", nan),
                                    note=None if distances else "distances not computed (distances=False)")
    return FitResult(surface=surf, metrics=metrics, stages=(stage,), seed=None, solution=sol, evaluations=1)


def solution_metrics(sol: LSQSolution, prob: LeastSquaresProblem) -> dict:
    """The scalar metrics of a solution (no distances), JSON-ready."""
    return {
        "n_points": int(prob.n_points),
        "degrees": [int(d) for d in sol.degrees],
        "interior_knots": [int(r) for r in sol.interior_knots],
        "n_control_points": sol.n_control_points,
        "lambda": float(sol.lam),
        "f": float(sol.f),
        "data_term": float(sol.data_term),
        "energy": float(sol.energy),
        "f_tilde": float(sol.f_tilde),
        "phi": float(sol.phi),
        "f_av": float(sol.f_av),
        "l_max": float(prob.l_max),
        "k_max": float(prob.k_max),
        "bbox_diagonal": float(prob.bbox_diagonal),
        "ok": bool(sol.ok),
        "reason": sol.reason,
    }
