"""Parametrisation quality of B-spline solids and its improvement (paper 2, §4).

Metrics (§4.1), evaluated at the Gauss points of every knot-span element, with
``J = [T_u, T_v, T_w]`` the Jacobian matrix of the map from ``[0, 1]^3``:

* ``det_j``            det J (> 0 for a valid solid);
* ``condition``        ``f_cond = ||J||_F ||J^-1||_F`` (3 for an equilateral, orthogonal
  element, larger otherwise).  The paper's text also writes ``||J||_F^2 / |det J|``,
  which is the 2-D identity; in 3-D the two differ and we use the definition;
* ``oddy``             ``f_Oddy = (||J^T J||_F^2 - ||J||_F^4 / 3) / det(J)^(4/3)`` (0 for
  an equilateral orthogonal element).  The exponent -4/3 makes it independent of
  the element size, as §4.1 states; the printed -3/4 is a typo (Knupp 2000);
* ``orthogonality``    ``f_perp = prod (1 - |cos angle|)`` over the pairs of T_u, T_v,
  T_w (1 for orthogonal elements, 0 for degenerate ones).

:func:`quality_table` gives the Table 5 row (min/max det J, mean and standard
deviation of the other three).  :func:`improve_quality` minimises
``lambda_1 E_stretch + lambda_2 E_bend`` subject to ``J_i >= delta`` over the interior
control points (Eq. 16), where both energies are exact quadratic forms (Kronecker
sums of 1-D Gram matrices of basis derivatives, computed by Gauss quadrature per
knot span) and the constraints are the Bézier coefficients of det J (paper 2,
Eq. 3, from :mod:`nurbsfit.solid.jacobian`).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..errors import ConvergenceWarning, InputError, InvalidGeometryError

__all__ = [
    "METRICS",
    "gauss_points",
    "jacobian_matrices",
    "quality_metrics",
    "quality_table",
    "energy_matrices",
    "energies",
    "ImproveResult",
    "improve_quality",
    "improve_quality_result",
]

METRICS = ("det_j", "condition", "oddy", "orthogonality")


def _spans(t, p):
    """Distinct knots (element boundaries) of a clamped knot vector."""
    t = np.asarray(t, dtype=np.float64)
    return np.unique(t[p: t.size - p])


def gauss_points(knots, degree: int, n: int | None = None):
    """Gauss-Legendre points and weights on every non-empty knot span.

    Parameters
    ----------
    knots : (m,) clamped knot vector
    degree : int
    n : points per span (default ``degree + 1``)

    Returns
    -------
    x : (n_el, n) float array, weights : (n_el, n) float array
    """
    n = int(degree) + 1 if n is None else int(n)
    br = _spans(knots, degree)
    g, w = np.polynomial.legendre.leggauss(n)
    a, b = br[:-1, None], br[1:, None]
    return 0.5 * (a + b) + 0.5 * (b - a) * g[None, :], 0.5 * (b - a) * w[None, :]


def _basis_dense(t, p, x, nd):
    """Dense 1-D basis matrices [(N, n)] of derivative orders 0..nd at x (The NURBS Book A2.3)."""
    from ..spline import basis_functions

    t = np.asarray(t, dtype=np.float64)
    n = t.size - p - 1
    s, v = basis_functions(t, p, np.asarray(x, dtype=np.float64).ravel(), derivatives=nd)
    out = []
    cols = (s - p)[:, None] + np.arange(p + 1)
    rows = np.broadcast_to(np.arange(s.size)[:, None], cols.shape)
    for k in range(nd + 1):
        B = np.zeros((s.size, n))
        B[rows, cols] = v[:, k, :]
        out.append(B)
    return out


def _contract(Bu, Bv, Bw, P):
    """sum_ijk Bu[a,i] Bv[b,j] Bw[c,k] P[i,j,k,:] -> (Na, Nb, Nc, d)."""
    T = np.tensordot(Bu, P, axes=(1, 0))
    T = np.tensordot(Bv, T, axes=(1, 1)).transpose(1, 0, 2, 3)
    T = np.tensordot(Bw, T, axes=(1, 2)).transpose(1, 2, 0, 3)
    return T


def jacobian_matrices(volume, params=None, *, n_gauss=None):
    """Jacobian matrices J = [T_u, T_v, T_w] on a tensor grid of parameters.

    Parameters
    ----------
    volume : Volume
    params : (xu, xv, xw) 1-D parameter arrays, default the Gauss points of every element
    n_gauss : points per span and direction (default degree + 1)

    Returns
    -------
    (Nu, Nv, Nw, 3, 3) float array; ``J[..., :, 0] = T_u`` (columns are derivatives)
    """
    w = getattr(volume, "weights", None)
    if w is not None and np.ptp(w) > 1e-12 * np.abs(w).max():
        raise InputError("quality metrics are implemented for polynomial volumes (or rational ones with equal "
                         "weights); this volume has weights in "
                         f"[{float(np.min(w))}, {float(np.max(w))}]", parameter="volume")
    t, p = volume.knots, volume.degrees
    if params is None:
        params = [gauss_points(t[d], p[d], n_gauss)[0].ravel() for d in range(3)]
    B = [_basis_dense(t[d], p[d], params[d], 1) for d in range(3)]
    P = np.asarray(volume.control_points)
    Tu = _contract(B[0][1], B[1][0], B[2][0], P)
    Tv = _contract(B[0][0], B[1][1], B[2][0], P)
    Tw = _contract(B[0][0], B[1][0], B[2][1], P)
    return np.stack([Tu, Tv, Tw], axis=-1)


def _metrics_from_J(J):
    det = np.linalg.det(J)
    fro2 = np.einsum("...ij,...ij->...", J, J)
    JtJ = np.einsum("...ki,...kj->...ij", J, J)
    ok = det > 0
    safe = np.where(ok, det, 1.0)
    # ||J^-1||_F = ||adj J||_F / |det J|; adj J from the cofactors (cross products of columns)
    c0 = np.cross(J[..., 1], J[..., 2])
    c1 = np.cross(J[..., 2], J[..., 0])
    c2 = np.cross(J[..., 0], J[..., 1])
    adj2 = (c0 ** 2).sum(-1) + (c1 ** 2).sum(-1) + (c2 ** 2).sum(-1)
    cond = np.where(ok, np.sqrt(fro2 * adj2) / safe, np.inf)
    oddy = np.where(ok, (np.einsum("...ij,...ij->...", JtJ, JtJ) - fro2 ** 2 / 3.0) / safe ** (4.0 / 3.0), np.inf)
    n = np.sqrt(np.maximum(np.einsum("...ii->...i", JtJ), 1e-300))
    cuv = np.abs(JtJ[..., 0, 1]) / (n[..., 0] * n[..., 1])
    cuw = np.abs(JtJ[..., 0, 2]) / (n[..., 0] * n[..., 2])
    cvw = np.abs(JtJ[..., 1, 2]) / (n[..., 1] * n[..., 2])
    orth = np.clip((1 - cuv) * (1 - cuw) * (1 - cvw), 0.0, 1.0)
    return {"det_j": det, "condition": cond, "oddy": oddy, "orthogonality": orth}


def quality_metrics(volume, *, n_gauss: int | None = None) -> dict:
    """Quality metrics at the Gauss points of each element (paper 2, §4.1).

    Parameters
    ----------
    volume : Volume
    n_gauss : Gauss points per span and direction (default degree + 1)

    Returns
    -------
    dict of arrays of shape ``(n_el_u, n_el_v, n_el_w, g_u, g_v, g_w)``: ``det_j``,
    ``condition``, ``oddy``, ``orthogonality`` (the last three are inf/undefined where
    det J <= 0), and ``weights`` (the quadrature weights, for integrals).
    """
    t, p = volume.knots, volume.degrees
    xs, ws = zip(*[gauss_points(t[d], p[d], n_gauss) for d in range(3)])
    J = jacobian_matrices(volume, [x.ravel() for x in xs])
    m = _metrics_from_J(J)
    shp = [x.shape for x in xs]  # (n_el, g) per direction
    full = (shp[0][0], shp[0][1], shp[1][0], shp[1][1], shp[2][0], shp[2][1])
    out = {k: v.reshape(full).transpose(0, 2, 4, 1, 3, 5) for k, v in m.items()}
    W = np.einsum("a,b,c->abc", ws[0].ravel(), ws[1].ravel(), ws[2].ravel()).reshape(full)
    out["weights"] = W.transpose(0, 2, 4, 1, 3, 5)
    return out


def quality_table(metrics: dict) -> dict:
    """The Table 5 row: det J min/max, mean and standard deviation of the other metrics.

    Parameters
    ----------
    metrics : dict from :func:`quality_metrics` (or of flat arrays)

    Returns
    -------
    dict with ``det_j_min, det_j_max, condition_mean, condition_std, oddy_mean, oddy_std,
    orthogonality_mean, orthogonality_std, n_points, n_nonpositive``; means over the points
    with det J > 0.
    """
    det = np.asarray(metrics["det_j"]).ravel()
    ok = det > 0
    out = {"det_j_min": float(det.min()), "det_j_max": float(det.max()),
           "n_points": int(det.size), "n_nonpositive": int((~ok).sum())}
    for k in ("condition", "oddy", "orthogonality"):
        v = np.asarray(metrics[k]).ravel()[ok]
        out[f"{k}_mean"] = float(v.mean()) if v.size else float("nan")
        out[f"{k}_std"] = float(v.std()) if v.size else float("nan")
    return out


# ----------------------------------------------------------------------------------------
# Eq. 16: energies as exact quadratic forms

def _gram_1d(t, p):
    """Exact 1-D Gram matrices (M, D1, D2) of N, N', N'' (:func:`nurbsfit.spline.gram.gram_1d`)."""
    from ..spline.gram import gram_1d

    mats = gram_1d(t, p, derivatives=(0, 1, 2))[0]
    return tuple(sp.csr_array(mats[d]) for d in (0, 1, 2))


def energy_matrices(volume):
    """Stiffness matrices of E_stretch and E_bend (paper 2, Eq. 16), exact.

    ``E_stretch = x^T K_s x`` and ``E_bend = x^T K_b x`` per coordinate, with

    * ``K_s = D1 (x) M (x) M + M (x) D1 (x) M + M (x) M (x) D1``,
    * ``K_b = D2 M M + M D2 M + M M D2 + 2 (D1 D1 M + M D1 D1 + D1 M D1)``,

    where ``M, D1, D2`` are the 1-D Gram matrices of the basis functions and of their
    first and second derivatives ((x) = Kronecker product, u slowest).

    Returns
    -------
    (K_s, K_b) : scipy.sparse.csr_array (n, n), n = nu * nv * nw, C-order of the control net
    """
    G = [_gram_1d(volume.knots[d], volume.degrees[d]) for d in range(3)]
    (Mu, D1u, D2u), (Mv, D1v, D2v), (Mw, D1w, D2w) = G

    def k3(a, b, c):
        return sp.kron(a, sp.kron(b, c, format="csr"), format="csr")

    Ks = k3(D1u, Mv, Mw) + k3(Mu, D1v, Mw) + k3(Mu, Mv, D1w)
    Kb = (k3(D2u, Mv, Mw) + k3(Mu, D2v, Mw) + k3(Mu, Mv, D2w)
          + 2.0 * (k3(D1u, D1v, Mw) + k3(Mu, D1v, D1w) + k3(D1u, Mv, D1w)))
    return sp.csr_array(Ks), sp.csr_array(Kb)


def energies(volume) -> dict:
    """E_stretch and E_bend of a volume (exact quadratic forms of :func:`energy_matrices`)."""
    Ks, Kb = energy_matrices(volume)
    P = np.asarray(volume.control_points).reshape(-1, 3)
    return {"stretch": float(np.einsum("ic,ic->", P, Ks @ P)), "bend": float(np.einsum("ic,ic->", P, Kb @ P))}


@dataclass(frozen=True, eq=False)
class ImproveResult:
    """Outcome of :func:`improve_quality`.

    Attributes
    ----------
    volume : Volume (the input when nothing better was found)
    success : bool, energy decreased and the volume stayed valid
    energy_before, energy_after : float, ``lambda_1 E_stretch + lambda_2 E_bend``
    min_coefficient_before, min_coefficient_after : float, min Bézier coefficient of det J
    iterations : int (Newton steps)
    seconds : float
    message : str
    """

    volume: object
    success: bool
    energy_before: float
    energy_after: float
    min_coefficient_before: float
    min_coefficient_after: float
    iterations: int
    seconds: float
    message: str
    history: list = field(default_factory=list)


def _interior_mask(shape):
    m = np.ones(shape, dtype=bool)
    m[[0, -1]] = False
    m[:, [0, -1]] = False
    m[:, :, [0, -1]] = False
    return m


def improve_quality(volume, *, lambdas=(1.0, 1.0), method: str = "active-set", delta: float | None = None,
                    max_iterations: int | None = None, time_limit: float = 60.0, gap: float = 1e-2,
                    quiet: bool = True):
    """The volume with improved quality (paper 2, Eq. 16); see :func:`improve_quality_result`.

    Returns
    -------
    Volume (the input itself, with a ConvergenceWarning, when nothing better was found)
    """
    return improve_quality_result(volume, lambdas=lambdas, method=method, delta=delta,
                                  max_iterations=max_iterations, time_limit=time_limit, gap=gap,
                                  quiet=quiet).volume


def improve_quality_result(volume, *, lambdas=(1.0, 1.0), method: str = "active-set", delta: float | None = None,
                           max_iterations: int | None = None, time_limit: float = 60.0, gap: float = 1e-2,
                           quiet: bool = True) -> ImproveResult:
    """Minimise ``lambda_1 E_stretch + lambda_2 E_bend`` s.t. ``J_i >= delta`` (paper 2, Eq. 16).

    Over the interior control points, with the boundary fixed; ``J_i`` are the Bézier
    coefficients of det J (paper 2, Eq. 3) that the interior points influence, and
    ``E`` is the exact quadratic form of :func:`energy_matrices`.  Two methods:

    ``"active-set"`` (default, fast)
        repeat: solve the equality-free quadratic problem for the free points (one
        sparse solve), move towards its minimiser as far as every ``J_i >= delta``
        allows (bisection on the step, a convex energy decreases monotonically along
        the segment), then fix the control points of the elements whose coefficients
        block the step and solve again for the others.  Every iterate is valid.
        det J is cubic in the control points, so along the segment every coefficient is
        a cubic in the step: three evaluations give it exactly, and the bisection runs
        on those cubics (only on the coefficients whose Bernstein bound on [0, 1] can
        reach ``delta``) instead of on 18 evaluations of the volume; the free-point
        solve is a banded Cholesky factorisation (:func:`_solve_free`); which
        coefficients the interior points move is read from the knot layout
        (:func:`_variable_mask`).  On the duck: 27 s -> ~0.9 s CPU, the same energy.
    ``"barrier"``
        a primal log-barrier (interior-point) method (Boyd & Vandenberghe, *Convex
        Optimization*, §11.3): for increasing ``t`` minimise ``t E(x) - sum log(J_i(x) -
        delta)`` by Newton steps with the Gauss-Newton barrier Hessian ``G^T diag(1/s^2) G``
        (``G = dJ/dx`` exact and sparse from
        :func:`nurbsfit.solid.jacobian.coefficients_and_gradient`) and a backtracking line
        search that keeps every coefficient above its bound.  Closer to the constrained
        optimum, much slower.
    ``"trust-constr"``
        SciPy's trust-region interior-point method on the same problem (exact energy
        Hessian, sparse exact constraint Jacobian); for small volumes (it keeps a dense
        factorisation-free but slow projected CG); iterates may leave the feasible set, so
        the result is checked and the input kept if it is not valid.

    Parameters
    ----------
    volume : Volume, valid (all variable Bézier coefficients of det J positive)
    lambdas : (lambda_1, lambda_2), weights of stretching and bending
    method : "active-set" | "barrier" | "trust-constr"
    delta : lower bound of the coefficients; default ``min(c_min / 2, 0.02 mean J)``
        where ``c_min`` is the smallest variable coefficient of the input (so the input is
        strictly feasible)
    max_iterations : rounds (active-set, default 12) or Newton steps (barrier, default 40)
    time_limit : seconds
    gap : barrier only: relative duality gap ``m / (t E)`` at which to stop
    quiet : no progress bar

    Returns
    -------
    ImproveResult (the input volume with ``success=False`` and a ConvergenceWarning when
    the energy could not be lowered)

    Raises
    ------
    InvalidGeometryError
        the input volume has a non-positive variable Bézier coefficient (make it valid first)
    InputError
        bad lambdas, method or delta
    """
    lam1, lam2 = (float(x) for x in lambdas)
    if lam1 < 0 or lam2 < 0 or lam1 + lam2 <= 0:
        raise InputError(f"lambdas must be non-negative and not both zero, got {lambdas}")
    if method == "barrier":
        return _improve_barrier(volume, lambdas=lambdas, delta=delta, gap=gap,
                                max_iterations=40 if max_iterations is None else int(max_iterations),
                                time_limit=time_limit, quiet=quiet)
    if method == "trust-constr":
        return _improve_trust_constr(volume, lambdas=lambdas, delta=delta,
                                     max_iterations=100 if max_iterations is None else int(max_iterations),
                                     time_limit=time_limit)
    if method != "active-set":
        raise InputError(f"method must be 'active-set', 'barrier' or 'trust-constr', got {method!r}")
    return _improve_active_set(volume, lambdas=lambdas, delta=delta,
                               max_iterations=12 if max_iterations is None else int(max_iterations),
                               time_limit=time_limit, quiet=quiet)


def _quadratic_parts(volume, lambdas):
    Ks, Kb = energy_matrices(volume)
    K = sp.csr_array(float(lambdas[0]) * Ks + float(lambdas[1]) * Kb)
    P = np.array(volume.control_points, dtype=np.float64).reshape(-1, 3)
    return K, P


def _element_control_points(volume):
    """(n_el_u, n_el_v, n_el_w) -> index ranges of the control points of each element per direction."""
    from ..spline import find_spans

    out = []
    for t, p in zip(volume.knots, volume.degrees):
        br = _spans(t, p)
        mid = 0.5 * (br[:-1] + br[1:])
        out.append(find_spans(t, p, mid) - p)  # first control point of each element
    return out


def _variable_mask(volume, model, interior, J):
    """(n_el_u, n_el_v, n_el_w, S) bool: the det J coefficients the interior control points move.

    Structurally these are all coefficients off the 12 edges of the volume (on an edge the
    three tangents depend on boundary control points only, paper 2 §3.1), which costs
    nothing.  The exact test -- a non-zero row of the sparse gradient
    (:func:`~nurbsfit.solid.jacobian.coefficients_and_gradient`, ~2 s on the duck) -- is
    only run when an off-edge coefficient is not positive, where a numerically constant
    coefficient would otherwise be taken for a violated constraint.
    """
    from .jacobian import coefficients_and_gradient

    nel = J.shape[:3]
    var = ~model.edge_mask(np.arange(model.n_elements)).reshape(nel + (-1,))
    Jf = J.reshape(nel + (-1,))
    if var.any() and Jf[var].min() <= 0:
        _, G = coefficients_and_gradient(volume, interior, form="bezier")
        var = _varying_rows(G).reshape(nel + (-1,))
    return var


def _solve_free(K, P, fi, fx):
    """Minimiser of the quadratic energy over the free points ``fi`` with the others fixed.

    ``K[fi, fi] X = -K[fi, fx] P[fx]`` (three right-hand sides).  ``K[fi, fi]`` is symmetric
    positive definite (a Kronecker sum of Gram matrices restricted to interior points) and,
    in the C order of the control net, banded with half-bandwidth ``kd ~ p nv nw``: a banded
    Cholesky factorisation (LAPACK ``pbtrf``, ``n kd^2`` flops) costs ~20x less than a dense
    one and ~10x less than SuperLU on the 3-D stencil (duck: 1309 free points, kd ~ 170).
    SuperLU is the fallback where the band is wide or the factorisation fails.
    """
    from scipy.linalg import cho_solve_banded, cholesky_banded
    from scipy.sparse.linalg import spsolve

    A = sp.coo_array(K[fi][:, fi])
    rhs = -(K[fi][:, fx] @ P[fx])
    n = fi.size
    up = A.col >= A.row
    r, c, v = A.row[up], A.col[up], A.data[up]
    kd = int((c - r).max()) if c.size else 0
    if float(kd) ** 2 * n <= 2e9:
        ab = np.zeros((kd + 1, n))
        ab[kd + r - c, c] = v
        try:
            cb = cholesky_banded(ab, lower=False, check_finite=False)
            return cho_solve_banded((cb, False), rhs, check_finite=False)
        except np.linalg.LinAlgError:  # pragma: no cover - not positive definite: fall back
            pass
    X = spsolve(sp.csc_array(A), rhs)
    return X.reshape(-1, 3) if X.ndim == 1 else X


# values of a cubic at a = 0, 1/3, 2/3, 1 -> its power coefficients
_CUBIC_FIT = np.linalg.inv(np.vander(np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]), 4, increasing=True))


def _improve_active_set(volume, *, lambdas, delta, max_iterations, time_limit, quiet):
    from .._progress import progress
    from .jacobian import _model, _volume_data

    t0 = time.perf_counter()
    shape = tuple(volume.n_control)
    p = volume.degrees
    interior = _interior_mask(shape)
    if not interior.any():
        return ImproveResult(volume, False, 0.0, 0.0, np.nan, np.nan, 0, 0.0, "no interior control points")
    K, P = _quadratic_parts(volume, lambdas)
    knots, degrees, _ = _volume_data(volume)
    model = _model(knots, degrees)

    def energy(Q):
        return float(np.einsum("ic,ic->", Q, K @ Q))

    def coefs(Q):  # the exact product formula (compiled kernels, ~12 ms on the duck)
        return model.coefficients(Q.reshape(shape + (3,)))

    J0 = model.coefficients(P.reshape(shape + (3,))).reshape(model.n_el + model.coef_shape)
    nel = J0.shape[:3]
    var = _variable_mask(volume, model, interior, J0)
    c_bez0 = float(J0.min())
    if not var.any():
        E = energy(P)
        return ImproveResult(volume, False, E, E, c_bez0, c_bez0, 0, time.perf_counter() - t0,
                             "no coefficient depends on the interior control points")
    cv = J0.reshape(nel + (-1,))[var]
    if cv.min() <= 0:
        raise InvalidGeometryError(
            f"improve_quality needs a valid volume, but its smallest variable Bézier coefficient of det J is "
            f"{cv.min():.6g}; make it valid first (nurbsfit.solid.validity.make_valid)")
    d0 = min(0.5 * float(cv.min()), 0.02 * float(np.mean(cv))) if delta is None else float(delta)
    if d0 >= cv.min():
        raise InputError(f"delta {delta} must be below the smallest variable coefficient {cv.min():.6g}")

    def along(Jv_now, fi, D):
        """Power coefficients (4, M) of the variable coefficients along P + a D (exact: det J is cubic)."""
        Y = [Jv_now] + [coefs(_moved(P, fi, D, a)).reshape(nel + (-1,))[var] for a in (1.0 / 3.0, 2.0 / 3.0, 1.0)]
        return _CUBIC_FIT @ np.stack(Y)

    def at(C, a):
        return C[0] + a * (C[1] + a * (C[2] + a * C[3]))

    first = _element_control_points(volume)
    free = interior.copy()
    E0 = energy(P)
    Jv = cv.copy()
    history = [{"iteration": 0, "energy": E0, "min_coefficient": c_bez0, "n_free": int(free.sum())}]
    msg = "converged: the unconstrained minimiser of the free points is valid"
    it = 0
    with progress(max_iterations, desc="improve quality", quiet=quiet) as bar:
        while it < max_iterations:
            if time.perf_counter() - t0 > time_limit:
                msg = f"time limit of {time_limit:g} s reached"
                break
            fi = np.flatnonzero(free.ravel())
            if fi.size == 0:
                msg = "every interior control point is blocked by the constraints"
                break
            fx = np.flatnonzero(~free.ravel())
            D = _solve_free(K, P, fi, fx) - P[fi]
            C = along(Jv, fi, D)
            it += 1
            bar.update(1)
            if np.all(at(C, 1.0) > d0):
                P = _moved(P, fi, D, 1.0)
                history.append({"iteration": it, "energy": energy(P), "step": 1.0, "n_free": int(fi.size)})
                break
            # bisection on the step as before, on the exact cubic instead of 18 volume evaluations,
            # over the coefficients whose cubic can reach d0 on [0, 1] (Bernstein bound)
            b1 = C[0] + C[1] / 3.0
            b2 = b1 + (C[1] + C[2]) / 3.0
            near = np.minimum(np.minimum(C[0], b1), np.minimum(b2, C.sum(axis=0))) <= d0
            Cn = C[:, near]
            lo, hi = 0.0, 1.0
            for _ in range(18):
                mid = 0.5 * (lo + hi)
                if np.all(at(Cn, mid) > d0):
                    lo = mid
                else:
                    hi = mid
            # the cubic is exact up to rounding (~1e-12 of max |J|, far below d0); the final
            # volume is checked with the product formula below
            Jhi, Jv = at(C, hi), at(C, lo)
            P = _moved(P, fi, D, lo)
            history.append({"iteration": it, "energy": energy(P), "step": lo, "n_free": int(fi.size)})
            # elements that block the step: fix their control points
            Jfull = np.full(nel + (var.shape[-1],), np.inf)
            Jfull[var] = Jhi
            blocked = np.argwhere(Jfull.min(axis=-1) <= d0)
            before = int(free.sum())
            for eu, ev, ew in blocked:
                iu, iv, iw = first[0][eu], first[1][ev], first[2][ew]
                free[iu: iu + p[0] + 1, iv: iv + p[1] + 1, iw: iw + p[2] + 1] = False
            free &= interior
            if int(free.sum()) == before:
                msg = "no further progress (the blocking elements have no free control points)"
                break
            msg = "stopped after the iteration limit" if it >= max_iterations else msg
    E1 = energy(P)
    out = volume.with_control_points(P.reshape(shape + (3,)))
    J1 = model.coefficients(P.reshape(shape + (3,))).reshape(nel + (-1,))  # exact product formula
    c1 = float(J1.min())
    okv = bool(np.all(J1[var] > 0))
    success = E1 < E0 * (1 - 1e-12) and okv
    if not success:
        warnings.warn(f"quality improvement did not lower the energy ({msg}); the valid volume is kept",
                      ConvergenceWarning, stacklevel=3)
        out, E1, c1 = volume, E0, c_bez0
    return ImproveResult(out, bool(success), E0, E1, c_bez0, c1, it, time.perf_counter() - t0, msg, history)


def _improve_trust_constr(volume, *, lambdas, delta, max_iterations, time_limit):
    from scipy.optimize import NonlinearConstraint, minimize

    from .jacobian import coefficients_and_gradient, jacobian_bezier_coefficients

    t0 = time.perf_counter()
    shape = tuple(volume.n_control)
    free = _interior_mask(shape)
    if not free.any():
        return ImproveResult(volume, False, 0.0, 0.0, np.nan, np.nan, 0, 0.0, "no interior control points")
    K, P0 = _quadratic_parts(volume, lambdas)
    fi = np.flatnonzero(free.ravel())
    bi = np.flatnonzero(~free.ravel())
    H = sp.csr_array(sp.kron(K[fi][:, fi], sp.eye_array(3), format="csr"))
    g_lin = (K[fi][:, bi] @ P0[bi]).ravel()
    const = float(np.einsum("ic,ic->", P0[bi], K[bi][:, bi] @ P0[bi]))

    def vol(y):
        P = P0.copy()
        P[fi] = y.reshape(-1, 3)
        return volume.with_control_points(P.reshape(shape + (3,)))

    c0, G0 = coefficients_and_gradient(volume, free, form="bspline")
    rows = np.flatnonzero(_varying_rows(G0))
    cv = c0[rows]
    if cv.min() <= 0:
        raise InvalidGeometryError(
            f"improve_quality needs a valid volume, but its smallest variable coefficient of det J is "
            f"{cv.min():.6g}; make it valid first (nurbsfit.solid.validity.make_valid)")
    d0 = min(0.5 * float(cv.min()), 0.02 * float(np.mean(cv))) if delta is None else float(delta)
    cache = {}

    def cg(y):
        key = y.tobytes()
        if key not in cache:
            cache.clear()
            c, G = coefficients_and_gradient(vol(y), free, form="bspline")
            cache[key] = (c[rows], sp.csr_array(G)[rows])
        return cache[key]

    y0 = P0[fi].ravel().copy()
    E = lambda y: float(y @ (H @ y) + 2.0 * g_lin @ y + const)  # noqa: E731
    con = NonlinearConstraint(lambda y: cg(y)[0], d0, np.inf, jac=lambda y: cg(y)[1],
                              hess=lambda y, v: sp.csr_array((y.size, y.size)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = minimize(E, y0, jac=lambda y: 2.0 * (H @ y) + 2.0 * g_lin, hess=lambda y: 2.0 * H,
                       method="trust-constr", constraints=[con],
                       options={"maxiter": int(max_iterations), "verbose": 0},
                       callback=lambda *a: time.perf_counter() - t0 > time_limit)
    E0, E1 = E(y0), E(res.x)
    out = vol(res.x)
    J1 = jacobian_bezier_coefficients(out)
    ok = E1 < E0 and float(cg(res.x)[0].min()) > 0
    c_bez0 = float(jacobian_bezier_coefficients(volume).min())
    if not ok:
        warnings.warn(f"quality improvement did not lower the energy validly ({res.message}); the valid volume "
                      "is kept", ConvergenceWarning, stacklevel=3)
        return ImproveResult(volume, False, E0, E0, c_bez0, c_bez0, int(res.nit), time.perf_counter() - t0,
                             str(res.message))
    return ImproveResult(out, True, E0, E1, c_bez0, float(J1.min()), int(res.nit), time.perf_counter() - t0,
                         str(res.message))


def _varying_rows(G) -> np.ndarray:
    """Rows of a sparse gradient with a (numerically) non-zero entry."""
    G = sp.csr_array(G)
    a = np.abs(G.data)
    tol = 1e-12 * (a.max() if a.size else 0.0)
    G = sp.csr_array((np.where(a > tol, 1.0, 0.0), G.indices, G.indptr), shape=G.shape)
    return np.asarray(G.sum(axis=1)).ravel() > 0


def _moved(P, fi, D, a):
    Q = P.copy()
    Q[fi] = P[fi] + a * D
    return Q


def _improve_barrier(volume, *, lambdas, delta, gap, max_iterations, time_limit, quiet):
    from scipy.sparse.linalg import spsolve

    from .._progress import progress
    from .jacobian import coefficients_and_gradient, jacobian_bezier_coefficients, jacobian_bspline_coefficients

    t0 = time.perf_counter()
    lam1, lam2 = (float(x) for x in lambdas)
    if lam1 < 0 or lam2 < 0 or lam1 + lam2 <= 0:
        raise InputError(f"lambdas must be non-negative and not both zero, got {lambdas}")
    shape = tuple(volume.n_control)
    free = _interior_mask(shape)
    n_free = int(free.sum())
    P0 = np.array(volume.control_points, dtype=np.float64)
    if n_free == 0:
        return ImproveResult(volume, False, 0.0, 0.0, np.nan, np.nan, 0, 0.0, "no interior control points")
    Ks, Kb = energy_matrices(volume)
    K = lam1 * Ks + lam2 * Kb
    fi = np.nonzero(free.ravel())[0]
    bi = np.nonzero(~free.ravel())[0]
    Kff = sp.csr_array(K[fi][:, fi])
    Kfb = K[fi][:, bi]
    Pb = P0.reshape(-1, 3)[bi]
    lin = Kfb @ Pb  # (n_free, 3); E = x^T Kff x + 2 x^T lin + const per coordinate
    const = float(np.einsum("ic,ic->", Pb, K[bi][:, bi] @ Pb))
    # interleaved variables y[3k + c] = x[k, c] (the column order of coefficients_and_gradient)
    H = sp.csr_array(sp.kron(Kff, sp.eye_array(3), format="csr"))
    g_lin = lin.ravel()

    def energy(y):
        return float(y @ (H @ y) + 2.0 * g_lin @ y + const)

    def volume_of(y):
        P = P0.copy()
        P[free] = y.reshape(-1, 3)
        return volume.with_control_points(P)

    # the C0 B-spline form of det J (paper 2, §2.2) has the fewest constraints
    form = "bspline"
    try:
        c, G = coefficients_and_gradient(volume, free, form=form)
        coefs = lambda vol: np.asarray(jacobian_bspline_coefficients(vol)[0]).ravel()  # noqa: E731
    except Exception:  # pragma: no cover - fall back to the per-element Bézier form
        form = "bezier"
        c, G = coefficients_and_gradient(volume, free, form=form)
        coefs = lambda vol: np.asarray(jacobian_bezier_coefficients(vol)).ravel()  # noqa: E731
    G = sp.csr_array(G)
    y = P0[free].ravel().copy()
    varying = _varying_rows(G)
    E0 = energy(y)
    c_bez0 = float(jacobian_bezier_coefficients(volume).min())
    if not np.any(varying):
        return ImproveResult(volume, False, E0, E0, c_bez0, c_bez0, 0,
                             time.perf_counter() - t0, "no coefficient depends on the interior control points")
    cv = c[varying]
    if cv.min() <= 0:
        raise InvalidGeometryError(
            f"improve_quality needs a valid volume, but its smallest variable coefficient of det J is "
            f"{cv.min():.6g}; make it valid first (nurbsfit.solid.validity.make_valid)")
    scale = float(np.mean(np.abs(cv)))
    if delta is None:
        d0 = min(0.5 * float(cv.min()), 0.02 * scale)
    else:
        d0 = float(delta)
        if d0 >= cv.min():
            raise InputError(f"delta {delta} must be below the smallest variable coefficient {cv.min():.6g}")
    vidx = np.nonzero(varying)[0]
    history = [{"iteration": 0, "energy": E0, "min_coefficient": c_bez0}]
    gap = float(gap)
    if not gap > 0:
        raise InputError(f"gap must be positive, got {gap}")
    # barrier weight: the duality gap m/t starts at 10 gap * energy and shrinks 10x per round
    tb = len(vidx) / max(10.0 * gap * abs(E0), 1e-300)
    it = 0
    msg = "converged"
    with progress(max_iterations, desc="improve quality", quiet=quiet) as bar:
        while it < max_iterations and msg == "converged":
            tb *= 10.0
            # barrier terms of this round: coefficients within a factor 1000 of the smallest slack
            # (the others are only kept feasible by the line search)
            s_all = c[vidx] - d0
            act = vidx[s_all <= 1000.0 * s_all.min()]
            for _inner in range(25):
                if it >= max_iterations:
                    break
                if time.perf_counter() - t0 > time_limit:
                    msg = f"time limit of {time_limit:g} s reached"
                    break
                s = c[act] - d0
                Ga = G[act]
                inv = 1.0 / s
                grad = tb * (2.0 * (H @ y) + 2.0 * g_lin) - Ga.T @ inv
                Hb = tb * 2.0 * H + Ga.T @ sp.diags_array(inv ** 2) @ Ga
                step = spsolve(sp.csc_array(Hb), -grad)
                dec = float(-grad @ step)
                if not np.all(np.isfinite(step)) or not np.isfinite(dec) or dec < 0:
                    msg = "Newton direction is not a descent direction"
                    break
                if dec / 2.0 < 1e-6 * max(1.0, tb * abs(energy(y))) * 1e-3:
                    break
                phi0 = tb * energy(y) - np.log(s).sum()
                a, accepted = 1.0, False
                for _ls in range(40):
                    yt = y + a * step
                    ct = coefs(volume_of(yt))
                    if np.all(ct[vidx] - d0 > 0):
                        phit = tb * energy(yt) - np.log(ct[act] - d0).sum()
                        if phit <= phi0 - 0.25 * a * dec:
                            accepted = True
                            break
                    a *= 0.5
                it += 1
                bar.update(1)
                if not accepted:
                    msg = "line search found no decrease"
                    break
                y = yt
                c, G = coefficients_and_gradient(volume_of(y), free, form=form)
                G = sp.csr_array(G)
                history.append({"iteration": it, "energy": energy(y), "min_coefficient": float(c[vidx].min()),
                                "t": tb, "step": a})
                if dec / 2.0 < 1e-4 * len(act):  # Newton decrement small against the barrier size
                    break
            if msg != "converged" or len(vidx) / tb <= gap * max(abs(energy(y)), 1e-300):
                break
    if msg.startswith("line search") and it > 1:
        msg = "converged (line search stalled)"
    E1 = energy(y)
    out = volume_of(y)
    c_out = float(jacobian_bezier_coefficients(out).min())
    ok = E1 < E0 and float(np.min(c[vidx])) > 0  # edge coefficients do not move
    if not ok:
        out, E1, c_out = volume, E0, c_bez0
        warnings.warn(f"quality improvement did not lower the energy ({msg}); the valid volume is kept",
                      ConvergenceWarning, stacklevel=2)
    return ImproveResult(out, bool(ok), E0, E1, c_bez0, c_out, it, time.perf_counter() - t0, msg, history)
