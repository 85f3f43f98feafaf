"""Weight refinement (DOP-II) of a poly-NURBS as a whole (paper 1 §4 with §3.2.2, Eq. 38).

After the search and the knot refinement (DOP-I, :mod:`nurbsfit.fit.multipatch_refine`) the
degrees and knots of every patch are fixed; DOP-II makes the patches rational and optimises
their weights, with the control points re-solved at every step by the same ONE constrained
least-squares problem of all patches (:func:`nurbsfit.fit.multipatch.fit_multipatch`).

Objective: the multipatch f̃ of the search and of DOP-I (:func:`~nurbsfit.fit.multipatch_search.poly_objective`)

    f̃ = ( Σ_i |S_i(u_k) − Q_k|² / N + λ/N Σ_i J_i ) / L_max²

with S_i rational and J_i the thin-plate energy of the rational patch (Eq. 22, element-wise
Gauss quadrature as the one-patch DOP-II: :meth:`nurbsfit.fit._gradients.SurfaceModel.weights_system`).

Seams (*choice*).  C0 of rational patches needs equal homogeneous control points (w P, w) along
a shared side, C1 (Eq. 39) straight lines through them in homogeneous space too; with free
weights on the seam rows both become bilinear in (w, P).  Here the weights of the shared row
and of the first inner row next to every seam are held at 1 on both sides, the rest (the
interior, and the rows along free sides of an open layout) are the variables.  Why: at a
clamped end the value and the cross-boundary derivative of a rational patch depend on those
two rows only, and with unit weights there the surface and its cross derivative along the seam
are exactly those of the B-spline with the same control points (w = 1 and ∂w/∂n = 0 on the
seam).  So the master–slave map ``x = T y`` of the seams (:func:`~nurbsfit.fit.multipatch.continuity_map`)
stays linear and unchanged, the seams stay watertight to rounding and C1 as before; the price
is that the two outer rows of every patch stay polynomial.  A parametrisation of the seam
weights that keeps the constraints linear (e.g. equal weights along the seam, shared by both
sides) was not tried.

Gradient: exact, by the adjoint of the coupled solve.  With ``A y = Tᵀ Dᵀ Q``, ``A = Tᵀ (G + λE) T``,
``x = T y`` and ``R = ∂f̃/∂x = 2a Dᵀ r + 2cλ E x``, one more solve ``A η = Tᵀ R`` and ``Y = T η``
give ``df̃ = ⟨2a r − D Y, dD x⟩ − ⟨r, dD Y⟩ + cλ d⟨x, E x⟩ − λ d⟨Y, E x⟩`` — the one-patch formula
of :mod:`nurbsfit.fit._gradients` patch by patch with Y the patch's rows of ``T η`` (λ is a fixed
number here, the scan weight, so there is no dλ term).  The per-patch contractions are
:meth:`nurbsfit.fit._gradients.WeightSystem.gradient`; the test checks them against finite
differences.

Optimiser: SciPy's L-BFGS-B with bounds ``weight_range`` on the free weights (the one-patch
DOP-II's driver, :func:`nurbsfit.fit.refine._run_lbfgsb`), a budget of objective evaluations
(``max_evaluations``) so that the result does not depend on the machine's speed; the best
feasible point seen is returned (never worse than the start).

Measured (``benchmarks/bench_closed.py --dop2``, one run per mesh and mode on the loaded 2-core
machine; in the closed pipeline DOP-II runs last, on the corrected parameters, 30 evaluations,
weights in [0.5, 2], then one more correction round): f̃ gain duck 9.9 %, femur_gfx 2.8 %,
tooth_molar_t8 4.7 %, torus_oded 0.9 %; final RMS / max % of the diagonal, B-spline with 2 rounds
-> B-spline with 3 rounds -> DOP-II: duck 0.150/1.23 -> 0.144/1.18 -> 0.126/1.07, tooth
0.506/2.20 -> 0.497/2.18 -> 0.475/2.15, torus 0.019/0.11 -> 0.017/0.10 -> 0.016/0.11 (max 0.113 ->
0.107), femur 0.122/0.91 -> 0.120/0.88 -> (0.114/0.913: max up by 0.001, not kept).  Seams stay
watertight (gaps <= 2e-16 of the diagonal), normals C1 (<= 1e-9 degrees), STEP solids valid.
An evaluation costs about 0.16 s on the duck (6 patches of 13 x 13, 486 free weights).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, RankDeficientFitError

__all__ = ["PolyWeightResult", "PolyWeightModel", "refine_poly_weights", "free_weight_mask", "rational_patch_matrices",
           "GAUSS_EXTRA"]

GAUSS_EXTRA = 2
"""Gauss points per element and direction beyond degree + 1 of the rational thin-plate energy (as the one-patch
DOP-II model); with unit weights the quadrature is exact and E equals the B-spline's."""


def free_weight_mask(shape, seam_sides) -> np.ndarray:
    """The weights that are variables of DOP-II: all but the shared row and the first inner row of every seam side.

    Parameters
    ----------
    shape : (nu, nv)
    seam_sides : iterable of sides 0..3 (v0, u1, v1, u0) of this patch that are seams

    Returns
    -------
    (nu, nv) bool array, True where the weight is free
    """
    from .multipatch import side_indices

    m = np.ones(int(shape[0]) * int(shape[1]), bool)
    for k in seam_sides:
        b, i = side_indices(shape, int(k))
        m[b] = False
        m[i] = False
    return m.reshape(int(shape[0]), int(shape[1]))


def _interior(t, p):
    t = np.asarray(t, float)
    return t[p + 1:len(t) - p - 1]


def _band_to_sparse(B):
    """Symmetric sparse matrix from its row-major upper band ``B[i, d] = H[i, i + d]``."""
    import scipy.sparse as sp

    n, k1 = B.shape
    r = np.repeat(np.arange(n), k1)
    c = r + np.tile(np.arange(k1), n)
    v = B.ravel()
    ok = (c < n) & (v != 0)
    r, c, v = r[ok], c[ok], v[ok]
    U = sp.csr_array((v, (r, c)), shape=(n, n))
    return (U + U.T - sp.diags_array(U.diagonal())).tocsr()


def _system(points, uv, degree, knots, weights, *, smoothing=0.0, check_spans=False, L_max=1.0, K_max=1.0):
    from ._gradients import Evaluation, SurfaceModel

    p, q = int(degree[0]), int(degree[1])
    model = SurfaceModel(points, np.clip(np.asarray(uv, float), 0.0, 1.0), (p, q), L_max=L_max, K_max=K_max,
                         smoothing=smoothing, gauss_extra=GAUSS_EXTRA)
    sysw = model.weights_system(_interior(knots[0], p), _interior(knots[1], q), weights, check_spans=check_spans)
    if isinstance(sysw, Evaluation):
        return None, sysw.reason
    return sysw, ""


def rational_patch_matrices(points, uv, degree, knots, weights):
    """The rational design matrix D (N, nu nv) and thin-plate matrix E (nu nv, nu nv) of one patch.

    Used by :func:`nurbsfit.fit.multipatch.fit_multipatch` for a patch with weights; the same
    quadrature as the DOP-II objective (``GAUSS_EXTRA``), so the refit reproduces its f̃.
    """
    sysw, _ = _system(points, uv, degree, knots, weights, check_spans=False)
    return sysw.D, _band_to_sparse(sysw.Eb)


@dataclass(frozen=True, eq=False)
class PolyWeightResult:
    """Outcome of :func:`refine_poly_weights`.

    Attributes
    ----------
    weights : list of (nu, nv) arrays per patch (ones where fixed)
    f_tilde_before, f_tilde : f̃ at the start (unit weights: the B-spline fit) and at the result
    n_variables : int, free weights;  iterations, evaluations : int
    message : str;  seconds : float;  history : f̃ after each iteration (the start first)
    """

    weights: list
    f_tilde_before: float
    f_tilde: float
    n_variables: int
    iterations: int
    evaluations: int
    message: str
    seconds: float
    history: list = field(default_factory=list)

    @property
    def gain(self) -> float:
        """Relative decrease of f̃, ``1 - f̃ / f̃_before``."""
        return 1.0 - self.f_tilde / self.f_tilde_before if self.f_tilde_before > 0 else 0.0


class PolyWeightModel:
    """f̃ of the poly-NURBS as a function of the patches' weights, and its exact gradient (module docstring).

    Parameters
    ----------
    points, uv : lists of (N_i, 3) and (N_i, 2) arrays per patch
    degrees : list of (p, q) per patch;  knots : list of (tu, tv) full knot vectors per patch
    interfaces : the layout's interfaces;  continuity : "C0" | "C1"
    smoothing : float λ (the same for all patches, as the closed pipeline's scan weight)
    l_max : L_max of f̃ (default 1)
    """

    def __init__(self, points, uv, *, degrees, knots, interfaces, continuity="C1", smoothing, l_max=None):
        from .multipatch import _edges_of, cached_continuity_map

        self.points = [np.ascontiguousarray(p, dtype=float) for p in points]
        self.uv = [np.clip(np.asarray(u, float), 0.0, 1.0) for u in uv]
        self.n_p = len(self.points)
        self.degrees = [(int(d[0]), int(d[1])) for d in degrees]
        self.knots = [tuple(np.asarray(t, float) for t in k) for k in knots]
        self.shapes = [(len(t[0]) - d[0] - 1, len(t[1]) - d[1] - 1) for t, d in zip(self.knots, self.degrees)]
        self.lam = float(smoothing)
        if not self.lam >= 0:
            raise InputError(f"smoothing must be a number >= 0, got {smoothing!r}", parameter="smoothing")
        self.N = sum(len(p) for p in self.points)
        L = float(l_max) if l_max else 1.0
        self.a = 1.0 / (self.N * L * L)          # f̃ = a Σ|r|² + a λ Σ J
        self.cmap = cached_continuity_map(self.shapes, self.degrees, self.knots, interfaces, continuity=continuity)
        seam = [set() for _ in range(self.n_p)]
        for itf in interfaces:
            ki, kj = _edges_of(itf)
            seam[int(itf["patches"][0])].add(ki)
            seam[int(itf["patches"][1])].add(kj)
        self.masks = [free_weight_mask(s, seam[i]) for i, s in enumerate(self.shapes)]
        self.n_variables = int(sum(m.sum() for m in self.masks))
        self.evaluations = 0
        self._models = None

    def expand(self, x) -> list:
        """Per-patch (nu, nv) weights from the free weights ``x`` (ones elsewhere)."""
        out, o = [], 0
        x = np.asarray(x, float)
        for m in self.masks:
            w = np.ones(m.shape)
            k = int(m.sum())
            w[m] = x[o:o + k]
            o += k
            out.append(w)
        return out

    def free(self, weights) -> np.ndarray:
        """The free weights of per-patch weights (inverse of :meth:`expand`)."""
        return np.concatenate([np.asarray(w, float).reshape(m.shape)[m] for w, m in zip(weights, self.masks)])

    def evaluate(self, x, *, grad=True):
        """``(f̃, ∂f̃/∂x or None, control points per patch)``; f̃ = inf where a patch's spans hold no points."""
        import scipy.sparse as sp

        from .multipatch import spd_factor

        self.evaluations += 1
        W = self.expand(x)
        systems, H, R = [], [], []
        if self._models is None:
            # one model per patch for all evaluations: its basis at the points, D's pattern and the Gauss
            # elements depend on the knots alone and are cached in it (SurfaceModel._knot_pieces); a model
            # per evaluation recomputed them every time (a third of an evaluation on pretzel2, 32 patches)
            from ._gradients import SurfaceModel

            self._models = [SurfaceModel(self.points[i], self.uv[i], self.degrees[i], L_max=1.0 / np.sqrt(self.a),
                                         K_max=self.a, smoothing=self.lam, gauss_extra=GAUSS_EXTRA)
                            for i in range(self.n_p)]
        for i in range(self.n_p):
            p, q = self.degrees[i]
            s = self._models[i].weights_system(_interior(self.knots[i][0], p), _interior(self.knots[i][1], q), W[i],
                                               check_spans=False)
            systems.append(s)
            H.append(_band_to_sparse(s.Gb + self.lam * s.Eb))
            R.append(s.D.T @ self.points[i])
        T = self.cmap.T
        A = (T.T @ sp.block_diag(H, format="csr") @ T).tocsc()
        try:
            lu = spd_factor(A)
        except RuntimeError:
            return float("inf"), None, None
        y = lu.solve(np.ascontiguousarray(T.T @ np.vstack(R)))
        if not np.all(np.isfinite(y)):
            return float("inf"), None, None
        X = T @ y
        off = self.cmap.offsets
        Xs, rs, EXs, Js = [], [], [], []
        res2 = J = 0.0
        for i, s in enumerate(systems):
            Xi = X[off[i]:off[i + 1]]
            ri = s.D @ Xi - self.points[i]
            EXi = s.E_times(Xi)
            Xs.append(Xi), rs.append(ri), EXs.append(EXi)
            Js.append(float(np.sum(Xi * EXi)))
            res2 += float(np.sum(ri * ri))
            J += Js[-1]
        ft = self.a * (res2 + self.lam * J)
        cps = [Xi.reshape(sh[0], sh[1], 3) for Xi, sh in zip(Xs, self.shapes)]
        if not grad:
            return ft, None, cps
        Rx = np.vstack([2 * self.a * (s.D.T @ ri) + 2 * self.a * self.lam * EXi for s, ri, EXi in zip(systems, rs, EXs)])
        Y = T @ lu.solve(np.ascontiguousarray(T.T @ Rx))
        g = []
        for i, s in enumerate(systems):
            gw = s.gradient(Xs[i], Y[off[i]:off[i + 1]], rs[i], EXs[i], Js[i], self.lam, lam_var=False)
            g.append(gw[self.masks[i].ravel()])
        return ft, np.concatenate(g), cps


def refine_poly_weights(points, uv, *, degrees, knots, interfaces, continuity="C1", smoothing, l_max=None,
                        weights=None, weight_range=(0.5, 2.0), max_evaluations: int = 30, tol: float = 1e-6,
                        quiet: bool = True) -> PolyWeightResult:
    """DOP-II of a poly-NURBS: the free weights of all patches by L-BFGS-B on f̃ (module docstring).

    Parameters
    ----------
    points, uv, degrees, knots, interfaces, continuity, smoothing, l_max : as for :class:`PolyWeightModel`
    weights : optional list of (nu, nv) starting weights (default ones: the B-spline fit)
    weight_range : (lo, hi), bounds of the free weights, 0 < lo <= 1 <= hi
    max_evaluations : int >= 1, the budget of objective evaluations (coupled solves; each with its adjoint)
    tol : L-BFGS-B's relative tolerances
    quiet : no progress bar

    Returns
    -------
    PolyWeightResult
    """
    from .refine import _run_lbfgsb

    t0 = time.perf_counter()
    lo, hi = float(weight_range[0]), float(weight_range[1])
    if not (0 < lo <= 1.0 <= hi):
        raise InputError(f"weight_range must satisfy 0 < lo <= 1 <= hi (the seam rows keep weight 1), got "
                         f"({lo}, {hi})", parameter="weight_range")
    if int(max_evaluations) < 1:
        raise InputError(f"max_evaluations must be >= 1, got {max_evaluations}", parameter="max_evaluations")
    model = PolyWeightModel(points, uv, degrees=degrees, knots=knots, interfaces=interfaces, continuity=continuity,
                            smoothing=smoothing, l_max=l_max)
    x0 = np.ones(model.n_variables) if weights is None else np.clip(model.free(weights), lo, hi)
    f0, _, _ = model.evaluate(x0, grad=False)
    if not np.isfinite(f0):
        raise RankDeficientFitError("DOP-II needs a feasible start: the multi-patch system at the starting weights "
                                    "is singular; use fewer knots or a smoothing > 0", parameter="knots")
    if model.n_variables == 0:
        return PolyWeightResult(model.expand(x0), f0, f0, 0, 0, model.evaluations, "no free weights",
                                time.perf_counter() - t0, [f0])

    def fun(x):
        ft, g, _ = model.evaluate(x, grad=True)
        if not np.isfinite(ft):
            return 10.0, np.zeros_like(x), False
        return ft / f0, g / f0, True

    x, F, hist, nit, nfev, ok, msg = _run_lbfgsb(fun, x0, [(lo, hi)] * model.n_variables, max_iter=1000,
                                                 max_fun=int(max_evaluations), tol=tol, desc="DOP-II (poly-NURBS)",
                                                 quiet=quiet, f0=f0)
    if not F < 1.0:
        x, F = x0, 1.0
    return PolyWeightResult(model.expand(x), float(f0), float(F * f0), model.n_variables, nit, model.evaluations,
                            msg, time.perf_counter() - t0, [h * f0 for h in hist])
