"""DOP (nurbsfit.fit.refine, nurbsfit.fit._gradients): exact gradients of f̃ against central
differences, the model against the least-squares core, the refinement never increasing f̃."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.interpolate as si

from nurbsfit.fit._gradients import SurfaceModel
from nurbsfit.fit.lsq import LeastSquaresProblem
from nurbsfit.fit.refine import model_for, refine_knots, refine_weights
from nurbsfit.spline import basis_jet, clamped_knots, gram_1d


def _data(n=350, seed=1):
    rng = np.random.default_rng(seed)
    uv = rng.random((n, 2))
    P = np.c_[2 * uv, np.sin(3 * uv[:, 0]) * np.cos(2 * uv[:, 1]) + 0.01 * rng.standard_normal(n)]
    return P, uv, rng


def _central(fun, x, h):
    g = np.zeros_like(x)
    for i in range(x.size):
        a, b = x.copy(), x.copy()
        a.flat[i] += h
        b.flat[i] -= h
        g.flat[i] = (fun(a) - fun(b)) / (2 * h)
    return g


def _central4(fun, x, h=1e-4):
    """Fourth-order central differences (truncation ~h⁴, rounding ~eps/h)."""
    g = np.zeros_like(x)
    for i in range(x.size):
        e = np.zeros_like(x)
        e.flat[i] = h
        g.flat[i] = (-fun(x + 2 * e) + 8 * fun(x + e) - 8 * fun(x - e) + fun(x - 2 * e)) / (12 * h)
    return g


def _knots(rng, base):
    """Well-separated interior knots: a base set jittered by ±0.02."""
    return np.asarray(base) + rng.uniform(-0.02, 0.02, len(base))


@pytest.mark.parametrize("p", [1, 2, 3, 5])
def test_basis_jet_matches_scipy(p):
    rng = np.random.default_rng(p)
    t = clamped_knots(p, np.sort(rng.random(5)))
    x = rng.random(60)
    s, val, _ = basis_jet(t, p, x, min(p, 3), tangents=False)
    n = len(t) - p - 1
    for d in range(min(p, 3) + 1):
        ref = np.column_stack([si.BSpline(t, np.eye(n)[i], p)(x, nu=d) for i in range(n)])
        got = np.zeros_like(ref)
        for k in range(x.size):
            got[k, s[k] - p:s[k] + 1] = val[k, :, d]
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


@pytest.mark.parametrize("p", [1, 2, 4])
def test_basis_knot_tangents_central_differences(p):
    rng = np.random.default_rng(10 + p)
    t = clamped_knots(p, np.sort(rng.uniform(0.05, 0.95, 5)))
    x = rng.random(30)
    s, val, tan = basis_jet(t, p, x, 2)
    h = 1e-7
    for m in range(2 * p):
        gi = s - p + 1 + m
        for k in np.flatnonzero((gi > p) & (gi < len(t) - p - 1)):
            tp, tm = t.copy(), t.copy()
            tp[gi[k]] += h
            tm[gi[k]] -= h
            fd = (basis_jet(tp, p, x[k:k + 1], 2, spans=s[k:k + 1])[1]
                  - basis_jet(tm, p, x[k:k + 1], 2, spans=s[k:k + 1])[1]) / (2 * h)
            np.testing.assert_allclose(tan[k, :, :, m], fd[0], rtol=1e-5, atol=1e-6 * np.abs(fd).max() + 1e-9)


def test_gram_knot_derivative_central_differences():
    p = 3
    iu = np.array([0.2, 0.45, 0.7])
    mats, dmats = gram_1d(clamped_knots(p, iu), p, tangents=True)
    h = 1e-6
    for d in (0, 1, 2):
        for l in range(iu.size):
            a, b = iu.copy(), iu.copy()
            a[l] += h
            b[l] -= h
            fd = (gram_1d(clamped_knots(p, a), p)[0][d] - gram_1d(clamped_knots(p, b), p)[0][d]) / (2 * h)
            np.testing.assert_allclose(dmats[d][l], fd, atol=1e-6 * np.abs(fd).max())
    # oracle: the Gram matrix equals a fine scipy quadrature of the basis products
    t = clamped_knots(p, iu)
    n = len(t) - p - 1
    xs = np.linspace(0, 1, 20001)
    B = np.column_stack([si.BSpline(t, np.eye(n)[i], p)(xs, nu=1) for i in range(n)])
    ref = np.trapezoid(B[:, :, None] * B[:, None, :], xs, axis=0)
    np.testing.assert_allclose(mats[1], ref, atol=1e-6 * np.abs(ref).max())


@pytest.mark.parametrize("degrees", [(2, 3), (1, 2), (3, 3)])
@pytest.mark.parametrize("smoothing", ["paper", 0.01])
def test_knot_gradient_central_differences(degrees, smoothing):
    P, uv, rng = _data()
    prob = LeastSquaresProblem(P, uv)
    m = SurfaceModel(P, uv, degrees, L_max=prob.l_max, K_max=prob.k_max, smoothing=smoothing)
    iu = _knots(rng, [0.2, 0.4, 0.55, 0.8])
    iv = _knots(rng, [0.25, 0.5, 0.7])
    ev = m.knots(iu, iv)
    g = np.concatenate(ev.grad)
    x = np.concatenate([iu, iv])
    fd = _central4(lambda z: m.knots(z[:4], z[4:], grad=False).f_tilde, x)
    assert np.max(np.abs(g - fd)) <= 1e-6 * np.max(np.abs(fd))


@pytest.mark.parametrize("degrees", [(2, 3), (1, 2), (3, 2)])
@pytest.mark.parametrize("smoothing", ["paper", 0.01])
def test_weight_gradient_central_differences(degrees, smoothing):
    P, uv, rng = _data(seed=4)
    prob = LeastSquaresProblem(P, uv)
    m = SurfaceModel(P, uv, degrees, L_max=prob.l_max, K_max=prob.k_max, smoothing=smoothing)
    iu = _knots(rng, [0.3, 0.5, 0.75])
    iv = _knots(rng, [0.4, 0.7])
    w = rng.uniform(1, 3, (iu.size + degrees[0] + 1, iv.size + degrees[1] + 1))
    ev = m.weights(iu, iv, w)
    fun = lambda z: m.weights(iu, iv, z, grad=False).f_tilde  # noqa: E731
    fd = _central4(fun, w)
    assert np.max(np.abs(ev.grad - fd)) <= 1e-6 * np.max(np.abs(fd))


def test_paper_gradient_alone_is_not_the_gradient():
    """The adjoint and dλ terms matter: without them the knot gradient is off (envelope fails)."""
    P, uv, rng = _data(seed=7)
    prob = LeastSquaresProblem(P, uv)
    iu, iv = np.array([0.3, 0.6]), np.array([0.4, 0.8])
    m = SurfaceModel(P, uv, (2, 2), L_max=prob.l_max, K_max=prob.k_max)
    ev = m.knots(iu, iv)
    X = ev.control_points
    # gradient with the control points held fixed (Appendix A): differentiate f̃(X fixed) numerically
    t = lambda a, b: (clamped_knots(2, a), clamped_knots(2, b))  # noqa: E731

    def fixed_X(z):
        tu, tv = t(z[:2], z[2:])
        Du = si.BSpline.design_matrix(uv[:, 0], tu, 2).toarray()
        Dv = si.BSpline.design_matrix(uv[:, 1], tv, 2).toarray()
        D = (Du[:, :, None] * Dv[:, None, :]).reshape(len(uv), -1)
        Mu, Mv = gram_1d(tu, 2)[0], gram_1d(tv, 2)[0]
        E = np.kron(Mu[2], Mv[0]) + 2 * np.kron(Mu[1], Mv[1]) + np.kron(Mu[0], Mv[2])
        G = D.T @ D
        lam = np.linalg.norm(G) / np.linalg.norm(E)
        Xf = X.reshape(-1, 3)
        r = D @ Xf - P
        return float(np.sum(r * r) / prob.l_max ** 2 + lam * prob.k_max * np.sum(Xf * (E @ Xf)))

    x = np.concatenate([iu, iv])
    g_fixed = _central(fixed_X, x, 1e-6)
    g_true = np.concatenate(ev.grad)
    fd = _central(lambda z: m.knots(z[:2], z[2:], grad=False).f_tilde, x, 1e-6)
    assert np.max(np.abs(g_true - fd)) <= 1e-6 * np.max(np.abs(fd))
    assert np.max(np.abs(g_fixed - fd)) > 1e-3 * np.max(np.abs(fd))


@pytest.mark.parametrize("weighted", [False, True])
def test_model_equals_least_squares_core(weighted):
    P, uv, rng = _data(seed=2)
    prob = LeastSquaresProblem(P, uv)
    p, q = 3, 2
    iu, iv = _knots(rng, [0.2, 0.4, 0.55, 0.8]), _knots(rng, [0.25, 0.5, 0.7])
    m = model_for(prob, (p, q))
    knots = (clamped_knots(p, iu), clamped_knots(q, iv))
    if weighted:
        w = rng.uniform(1, 3, (iu.size + p + 1, iv.size + q + 1))
        e, s = m.weights(iu, iv, w, grad=False), prob.solve((p, q), knots, weights=w, residual="exact")
    else:
        e, s = m.knots(iu, iv, grad=False), prob.solve((p, q), knots, residual="exact")
    np.testing.assert_allclose(e.f_tilde, s.f_tilde, rtol=1e-10)
    np.testing.assert_allclose(e.lam, s.lam, rtol=1e-12)
    np.testing.assert_allclose(e.control_points, s.control_points, atol=1e-10 * np.abs(P).max())


def test_empty_span_is_infeasible():
    P, uv, _ = _data(seed=3)
    uv = uv.copy()
    uv[:, 0] = np.where((uv[:, 0] > 0.4) & (uv[:, 0] < 0.5), 0.39, uv[:, 0])
    m = SurfaceModel(P, uv, (2, 2), L_max=1.0, K_max=1.0)
    ev = m.knots(np.array([0.41, 0.49]), np.array([0.5]), grad=False)
    assert not ev.ok and "no parameters" in ev.reason


def test_dop_improves_on_its_own_start():
    """DOP-I and DOP-II lower f̃ from their start by far more than rounding (so the optimiser,
    not the never-worse-than-the-start guard, gives the result), ending at their best iterate."""
    P, uv, rng = _data(n=500, seed=5)
    prob = LeastSquaresProblem(P, uv)
    m = model_for(prob, (2, 2))
    start = (np.array([0.15, 0.3, 0.8]), np.array([0.2, 0.35, 0.5]))
    r1 = refine_knots(m, start, max_iter=60)
    assert r1.f_tilde <= r1.f_tilde_start
    assert r1.f_tilde < 0.99 * r1.f_tilde_start
    assert np.all(np.diff(np.concatenate([[0], r1.interior[0], [1]])) > 0)
    r2 = refine_weights(m, r1.interior, max_iter=30)
    np.testing.assert_allclose(r2.f_tilde_start, r1.f_tilde, rtol=1e-8)  # rational vs Kronecker E
    assert r2.f_tilde < 0.9 * r2.f_tilde_start
    np.testing.assert_allclose(min(r2.history), r2.f_tilde, rtol=1e-10)
    np.testing.assert_allclose(min(r1.history), r1.f_tilde, rtol=1e-10)
    assert r2.weights.min() >= 1.0 and r2.weights.max() <= 10.0 and np.ptp(r2.weights) > 1e-3
    # the optimised weights' f̃ is what the least-squares core computes for them
    s = prob.solve((2, 2), (clamped_knots(2, r1.interior[0]), clamped_knots(2, r1.interior[1])), weights=r2.weights,
                   residual="exact")
    np.testing.assert_allclose(s.f_tilde, r2.f_tilde, rtol=1e-7)


# ---------------------------------------------------------------- stall rule (scan objective)
def test_gain_stalled_property():
    """gain_stalled is true exactly when the last `window` iterations gained less than `tol`
    (relative, in total), and false while fewer than `window` iterations have run."""
    from nurbsfit.fit.refine import gain_stalled

    rng = np.random.default_rng(0)
    for _ in range(200):
        h = np.concatenate([[1.0], np.cumprod(1 - rng.uniform(0, 3e-3, rng.integers(1, 40)))])
        w, tol = int(rng.integers(1, 15)), float(rng.uniform(1e-4, 1e-2))
        got = gain_stalled(list(h), w, tol)
        if len(h) <= w:
            assert not got
        else:
            gain = (h[-1 - w] - h[-1]) / h[-1 - w]
            assert got == (gain < tol)
    assert gain_stalled([1.0] + [0.5] * 11, 10, 1e-3)            # flat for 10 iterations: stalled
    assert not gain_stalled([1.0] + [0.5] * 10, 10, 1e-3)        # the window still holds the start
    assert not gain_stalled([1.0] + [0.5] * 8, 10, 1e-3)         # too few iterations yet
    assert not gain_stalled([1.0, 0.9, 0.8], 2, 1e-3)            # 20 % gained in 2 iterations


def _slow_problem():
    """A 12-D Rosenbrock valley, scaled to merit 1 at the start: L-BFGS-B gains for many iterations."""
    from scipy.optimize import rosen, rosen_der

    x0 = np.full(12, -1.2)
    s = rosen(x0)
    return (lambda x: (rosen(x) / s + 1e-3, rosen_der(x) / s, True)), x0, 1.0 + 1e-3


def test_dop_stall_rule_stops_when_the_gain_falls_below_the_tolerance():
    """With stall=(10, 1e-2) the optimiser stops at the first iteration where the last 10 gained
    < 1 % in total (its history ends stalled, no earlier prefix is), and the run without the rule
    goes on along the same iterates."""
    from nurbsfit.fit.refine import _run_lbfgsb, gain_stalled

    fun, x0, f0 = _slow_problem()

    def run(stall):
        F = lambda x: (lambda r: (r[0] / f0, r[1] / f0, r[2]))(fun(x))  # merit 1 at the start
        return _run_lbfgsb(F, x0, [(-3, 3)] * x0.size, max_iter=500, max_fun=5000, tol=1e-12, desc="t",
                           quiet=True, f0=1.0, stall=stall)

    *_, hist_s, nit_s, _, ok_s, msg_s = run((10, 1e-2))
    *_, hist_n, nit_n, _, _, _ = run(None)
    assert ok_s and "gain of the last 10" in msg_s
    assert gain_stalled(hist_s, 10, 1e-2)
    assert not any(gain_stalled(hist_s[:k], 10, 1e-2) for k in range(1, len(hist_s)))
    assert len(hist_n) > len(hist_s)                       # without the rule it goes on ...
    np.testing.assert_allclose(hist_n[:len(hist_s)], hist_s, rtol=1e-12)  # ... along the same path
    # and while the gain is above the tolerance it does not stop: every earlier window gained >= 1 %
    for k in range(11, len(hist_s)):
        assert (hist_s[k - 1 - 10] - hist_s[k - 1]) >= 1e-2 * hist_s[k - 1 - 10]


def test_refine_stall_argument_checked():
    from nurbsfit.errors import InputError

    P, uv, _ = _data(n=200, seed=2)
    m = model_for(LeastSquaresProblem(P, uv), (2, 2))
    with pytest.raises(InputError, match="window"):
        refine_knots(m, (np.array([0.5]), np.array([0.5])), stall=(0, 1e-3))
    r = refine_knots(m, (np.array([0.3, 0.6]), np.array([0.5])), stall=(3, 1.0))  # tolerance 100 %: stops at iteration 3
    assert r.iterations == 3 and "gain of the last 3" in r.message


# ---------------------------------------------------------------- the roughness cap's λ
def test_capped_lambda_meets_the_cap_from_below_on_an_analytic_energy():
    """J(λ) = 3 λ^-0.7 + 1 (falling, not a power law): the returned λ has J within the tolerance
    below the cap, agrees with the analytic inverse, and the bounds are honoured both ways."""
    from nurbsfit.fit.refine import capped_lambda

    J = lambda lam: (3.0 * lam ** -0.7 + 1.0, lam)  # noqa: E731
    for cap, start in ((5.0, 1.0), (5.0, 1e-3), (1.5, 10.0), (40.0, 3.0)):
        lam, j, payload, fits = capped_lambda(J, cap, start, lo=1e-6, hi=1e6, rtol=0.01)
        exact = (3.0 / (cap - 1.0)) ** (1 / 0.7)
        assert cap * 0.99 <= j <= cap and payload == lam and fits <= 12
        assert lam == pytest.approx(exact, rel=0.03)
    # not binding at lo: lo itself; not reachable at hi: hi (the smoothest)
    lam, j, _, _ = capped_lambda(J, 1e9, 1.0, lo=1e-3, hi=1e3)
    assert lam == pytest.approx(1e-3) and j < 1e9
    lam, j, _, _ = capped_lambda(J, 1.0, 1.0, lo=1e-3, hi=1e3)
    assert lam == pytest.approx(1e3) and j > 1.0


def test_capped_lambda_gives_the_most_accurate_fit_no_rougher_than_the_cap():
    """On a real least-squares problem: the capped fit's energy is ≤ the cap and its residual is the
    smallest of all fits on a λ grid whose energy is ≤ the cap (the residual rises with λ)."""
    from nurbsfit.fit.refine import capped_lambda

    P, uv, _ = _data(n=900)
    prob = LeastSquaresProblem(P, uv)
    kn = (clamped_knots(3, [0.2, 0.3, 0.7]), clamped_knots(3, [0.5, 0.6]))
    J0 = prob.solve((3, 3), kn, smoothing=0.0).energy
    cap = 0.5 * J0

    def at(lam):
        s = prob.solve((3, 3), kn, smoothing=lam)
        return s.energy, s

    lam, j, sol, _ = capped_lambda(at, cap, 1e-4, lo=1e-8, hi=1e4)
    assert j <= cap and j >= 0.97 * cap
    grid = [prob.solve((3, 3), kn, smoothing=x) for x in np.geomspace(1e-8, 1e4, 61)]
    feasible = [s.data_term for s in grid if s.energy <= cap]
    assert feasible and sol.data_term <= min(feasible) * (1 + 1e-9)
