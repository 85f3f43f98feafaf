"""Least-squares core (paper 1 §3.1): oracles are dense numpy/scipy computations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline

from nurbsfit.errors import InputError, KnotVectorError, RankDeficientFitError
from nurbsfit.fit import LeastSquaresProblem, fit_surface
from nurbsfit.fit.lsq import energy_matrix, resolve_knots


def _knots(p, interior):
    return np.r_[np.zeros(p + 1), np.sort(interior), np.ones(p + 1)]


def _basis_dense(t, p, x, der=0):
    """(N, n) dense basis (derivative ``der``) by scipy's BSpline, one unit coefficient at a time."""
    n = len(t) - p - 1
    out = np.empty((len(x), n))
    for i in range(n):
        c = np.zeros(n)
        c[i] = 1.0
        b = BSpline(t, c, p, extrapolate=False)
        out[:, i] = np.nan_to_num(b(x, nu=der) if der else b(x))
    return out


def _design(tu, p, tv, q, uv):
    Bu = _basis_dense(tu, p, uv[:, 0])
    Bv = _basis_dense(tv, q, uv[:, 1])
    return (Bu[:, :, None] * Bv[:, None, :]).reshape(len(uv), -1)


def _energy_brute(tu, p, tv, q, ng=12):
    """E = A + 2B + C by a tensor 2-D Gauss rule on every cell (independent of the Kronecker form)."""
    gx, gw = np.polynomial.legendre.leggauss(ng)
    bu, bv = np.unique(tu), np.unique(tv)
    xs, ws = [], []
    for a0, a1 in zip(bu[:-1], bu[1:]):
        xs.append(0.5 * (a0 + a1) + 0.5 * (a1 - a0) * gx)
        ws.append(0.5 * (a1 - a0) * gw)
    xu, wu = np.concatenate(xs), np.concatenate(ws)
    xs, ws = [], []
    for a0, a1 in zip(bv[:-1], bv[1:]):
        xs.append(0.5 * (a0 + a1) + 0.5 * (a1 - a0) * gx)
        ws.append(0.5 * (a1 - a0) * gw)
    xv, wv = np.concatenate(xs), np.concatenate(ws)
    U, V = np.meshgrid(xu, xv, indexing="ij")
    Wq = (wu[:, None] * wv[None, :]).ravel()
    uv = np.column_stack([U.ravel(), V.ravel()])
    Bu = [_basis_dense(tu, p, uv[:, 0], d) for d in range(3)]
    Bv = [_basis_dense(tv, q, uv[:, 1], d) for d in range(3)]

    def R(du, dv):
        return (Bu[du][:, :, None] * Bv[dv][:, None, :]).reshape(len(uv), -1)

    Ruu, Ruv, Rvv = R(2, 0), R(1, 1), R(0, 2)
    return (Ruu.T * Wq) @ Ruu + 2 * (Ruv.T * Wq) @ Ruv + (Rvv.T * Wq) @ Rvv


def _psd_root(E):
    w, Q = np.linalg.eigh(E)
    return (Q * np.sqrt(np.clip(w, 0, None))).T


def _data(n, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.random((n, 2))
    P = np.column_stack([uv[:, 0] * 3.0 + 10.0, uv[:, 1] * 2.0 - 5.0,
                         np.sin(4 * uv[:, 0]) * np.cos(3 * uv[:, 1])]) + rng.normal(0, 0.02, (n, 3))
    return P, uv


CASES = [
    (2, 2, [0.3, 0.5, 0.8], [0.25, 0.5, 0.75]),
    (3, 2, [0.2, 0.45, 0.6, 0.85], [0.5]),            # nu > nv: v inner
    (2, 3, [0.5], [0.1, 0.3, 0.5, 0.7, 0.9]),          # u inner (swapped orientation)
    (1, 4, [0.3, 0.6], [0.4, 0.4, 0.7]),               # degree 1 in u, double knot in v
    (4, 4, [0.33, 0.61], [0.5, 0.5]),                  # double interior knot
]


@pytest.mark.parametrize("p,q,iu,iv", CASES)
def test_control_points_equal_dense_lstsq_of_stacked_system(p, q, iu, iv):
    P, uv = _data(600, seed=p * 10 + q)
    tu, tv = _knots(p, iu), _knots(q, iv)
    prob = LeastSquaresProblem(P, uv, k_max=1.0)
    sol = prob.solve((p, q), (tu, tv), smoothing="paper")
    assert sol.ok, sol.reason
    D = _design(tu, p, tv, q, uv)
    E = _energy_brute(tu, p, tv, q)
    lam = np.linalg.norm(D.T @ D) / np.linalg.norm(E)          # Eq. 30, dense Frobenius norms
    assert sol.lam == pytest.approx(lam, rel=1e-10)
    A = np.vstack([D, np.sqrt(lam) * _psd_root(E)])
    B = np.vstack([P, np.zeros((E.shape[0], 3))])
    X = np.linalg.lstsq(A, B, rcond=None)[0]
    got = sol.control_points.reshape(-1, 3)
    assert np.abs(got - X).max() <= 1e-9 * np.abs(X).max()
    # objectives: f (Eq. 20) and its parts against the dense oracle
    res = D @ X - P
    J = float(np.einsum("ij,ij->", X, E @ X))
    assert sol.energy == pytest.approx(J, rel=1e-8)
    assert sol.f == pytest.approx((res ** 2).sum() + lam * J, rel=1e-9)
    exact = prob.solve((p, q), (tu, tv), smoothing="paper", residual="exact")
    assert exact.data_term == pytest.approx((res ** 2).sum(), rel=1e-11)
    Lm = prob.l_max
    ft = (res ** 2).sum() / Lm ** 2 + lam * J * 1.0
    assert exact.f_tilde == pytest.approx(ft, rel=1e-11)
    r = len(iu) + len(iv)
    assert exact.phi == pytest.approx(ft ** (1 / r), rel=1e-11)
    assert exact.f_av == pytest.approx(np.sqrt(ft) / len(P), rel=1e-11)


@pytest.mark.parametrize("p,q,iu,iv", CASES[:3])
def test_energy_kronecker_form_equals_brute_force_quadrature(p, q, iu, iv):
    tu, tv = _knots(p, iu), _knots(q, iv)
    E = energy_matrix((tu, tv), (p, q)).toarray()
    Eb = _energy_brute(tu, p, tv, q)
    assert np.abs(E - Eb).max() <= 1e-10 * np.abs(Eb).max()
    # the thin-plate energy annihilates linear functions (control points at Greville abscissae)
    from nurbsfit.spline import greville

    gu, gv = greville(tu, p), greville(tv, q)
    lin = (2.0 + 3.0 * gu[:, None] - 1.5 * gv[None, :]).ravel()
    assert np.abs(E @ lin).max() <= 1e-9 * np.abs(E).max()


def test_rational_energy_with_constant_weights_equals_bspline_energy():
    p, q, tu, tv = 3, 2, _knots(3, [0.3, 0.7]), _knots(2, [0.2, 0.5, 0.9])
    nu, nv = len(tu) - p - 1, len(tv) - q - 1
    E = energy_matrix((tu, tv), (p, q)).toarray()
    Er = energy_matrix((tu, tv), (p, q), weights=np.full((nu, nv), 2.5)).toarray()
    assert np.abs(E - Er).max() <= 1e-10 * np.abs(E).max()


def test_rational_fit_equals_dense_oracle():
    p, q, tu, tv = 2, 3, _knots(2, [0.3, 0.6]), _knots(3, [0.5])
    nu, nv = len(tu) - p - 1, len(tv) - q - 1
    rng = np.random.default_rng(3)
    W = rng.uniform(1.0, 4.0, (nu, nv))
    P, uv = _data(400, seed=5)
    N = _design(tu, p, tv, q, uv) * W.ravel()
    D = N / N.sum(axis=1, keepdims=True)                      # rational basis, Eq. 2
    prob = LeastSquaresProblem(P, uv, k_max=1.0)
    # λ = 0: exact oracle
    sol0 = prob.solve((p, q), (tu, tv), weights=W, smoothing=0.0, residual="exact")
    X0 = np.linalg.lstsq(D, P, rcond=None)[0]
    assert np.abs(sol0.control_points.reshape(-1, 3) - X0).max() <= 1e-9 * np.abs(X0).max()
    assert sol0.data_term == pytest.approx(((D @ X0 - P) ** 2).sum(), rel=1e-10)
    # λ = paper with the same quadrature of E
    sol = prob.solve((p, q), (tu, tv), weights=W, smoothing="paper")
    E = energy_matrix((tu, tv), (p, q), weights=W, gauss_extra=prob.rational_gauss_extra).toarray()
    lam = np.linalg.norm(D.T @ D) / np.linalg.norm(E)
    assert sol.lam == pytest.approx(lam, rel=1e-10)
    X = np.linalg.solve(D.T @ D + lam * E, D.T @ P)
    assert np.abs(sol.control_points.reshape(-1, 3) - X).max() <= 1e-9 * np.abs(X).max()
    # the rational integrand is not polynomial: the element rule converges as it is refined
    Ef = energy_matrix((tu, tv), (p, q), weights=W, gauss_extra=10).toarray()
    errs = [np.abs(energy_matrix((tu, tv), (p, q), weights=W, gauss_extra=g).toarray() - Ef).max()
            for g in (2, 4, 6, 8)]
    assert all(e1 < 0.6 * e0 for e0, e1 in zip(errs, errs[1:]))


def test_bicubic_polynomial_is_reproduced_exactly_without_smoothing():
    rng = np.random.default_rng(7)
    uv = rng.random((500, 2))
    u, v = uv[:, 0], uv[:, 1]
    z = 1 + 2 * u - 3 * v + u * v + 4 * u ** 3 - 2 * v ** 3 + 5 * u ** 3 * v ** 3 - u ** 2 * v
    P = np.column_stack([2 * u + 1, 3 * v - u, z])
    res = fit_surface(P, uv, degrees=(3, 3), knots=([0.25, 0.6], [0.4]), smoothing=0)
    assert res.metrics["max_param"] <= 1e-11
    assert res.metrics["max_distance"] <= 1e-11
    test = rng.random((200, 2))
    tu, tv = test[:, 0], test[:, 1]
    zt = 1 + 2 * tu - 3 * tv + tu * tv + 4 * tu ** 3 - 2 * tv ** 3 + 5 * tu ** 3 * tv ** 3 - tu ** 2 * tv
    S = res.surface.evaluate(test)
    assert np.abs(S[:, 2] - zt).max() <= 1e-10
    assert np.abs(S[:, 0] - (2 * tu + 1)).max() <= 1e-11


def test_empty_knot_spans_are_reported_not_raised():
    rng = np.random.default_rng(1)
    uv = rng.random((800, 2))
    uv = uv[(uv[:, 0] < 0.3) | (uv[:, 0] > 0.6)]            # no parameters in u ∈ [0.3, 0.6]
    P = np.column_stack([uv, np.sin(uv[:, 0])])
    prob = LeastSquaresProblem(P, uv, k_max=1.0)
    tu = _knots(2, np.linspace(0, 1, 11)[1:-1])              # spans 3, 4, 5 empty: N_3 has no data
    tv = _knots(2, [0.5])
    sol = prob.solve((2, 2), (tu, tv), smoothing="paper")
    assert not sol.ok
    assert sol.empty_spans == {"u": [3, 4, 5], "v": []}
    assert "in u" in sol.reason and "[0.3, 0.4)" in sol.reason and "[0.5, 0.6)" in sol.reason
    assert np.all(np.isfinite(sol.control_points))          # smoothing keeps it solvable
    # without smoothing the system is singular: a flag, infinite objectives, no exception
    sol0 = prob.solve((2, 2), (tu, tv), smoothing=0.0)
    assert not sol0.ok and sol0.f_tilde == np.inf and sol0.phi == np.inf
    assert "singular" in sol0.reason or "rank" in sol0.reason
    with pytest.raises(RankDeficientFitError, match="no parameters"):
        fit_surface(P, uv, degrees=2, knots=(tu[3:-3], tv[3:-3]), smoothing=0)


def test_too_many_control_points_for_few_points_is_rank_deficient():
    rng = np.random.default_rng(2)
    uv = rng.random((20, 2))
    P = np.column_stack([uv, uv[:, 0] * uv[:, 1]])
    prob = LeastSquaresProblem(P, uv, k_max=0.0)
    kn = resolve_knots((6, 6), (3, 3))                       # 100 unknowns, 20 points
    sol = prob.solve((3, 3), kn, smoothing=0.0)
    assert not sol.ok
    assert sol.reason


def test_input_errors_name_the_problem():
    P, uv = _data(50)
    with pytest.raises(InputError, match=r"uv must have shape \(N, 2\)"):
        LeastSquaresProblem(P, uv[:, :1])
    bad = uv.copy()
    bad[7] = [1.5, 0.2]
    with pytest.raises(InputError, match=r"uv\[7\]"):
        LeastSquaresProblem(P, bad)
    prob = LeastSquaresProblem(P, uv, k_max=1.0)
    with pytest.raises(KnotVectorError, match="non-decreasing"):
        prob.solve((2, 2), (np.array([0, 0, 0, 0.6, 0.4, 1, 1, 1.0]), _knots(2, [])))
    with pytest.raises(InputError, match="smoothing"):
        prob.solve((2, 2), (_knots(2, []), _knots(2, [])), smoothing="auto")
    with pytest.raises(InputError, match="weights must have shape"):
        prob.solve((2, 2), (_knots(2, []), _knots(2, [])), weights=np.ones((2, 2)))


def test_solve_system_reuses_the_factorisation():
    P, uv = _data(300)
    tu, tv = _knots(3, [0.5]), _knots(2, [0.3, 0.6, 0.8])
    prob = LeastSquaresProblem(P, uv, k_max=1.0)
    sol = prob.solve((3, 2), (tu, tv), smoothing=1e-3, keep_factor=True)
    D = _design(tu, 3, tv, 2, uv)
    M = D.T @ D + 1e-3 * _energy_brute(tu, 3, tv, 2)
    rhs = np.random.default_rng(0).random(sol.control_points.shape[:2])
    y = sol.solve_system(rhs)
    assert np.abs(M @ y.ravel() - rhs.ravel()).max() <= 1e-9 * np.abs(rhs).max()


def test_fit_surface_metrics_and_uniform_knot_counts():
    P, uv = _data(2000, seed=11)
    res = fit_surface(P, uv, degrees=(3, 3), n_knots=(4, 5))
    m = res.metrics
    assert m["interior_knots"] == [4, 5]
    assert m["n_control_points"] == 8 * 9
    np.testing.assert_allclose(res.surface.knots[0], [0, 0, 0, 0, 0.2, 0.4, 0.6, 0.8, 1, 1, 1, 1])
    # the closest point is never farther than the point at the mapped parameter
    assert m["rms_distance"] <= m["rms_param"] + 1e-15
    assert m["max_distance"] <= m["max_param"] + 1e-15
    d = np.linalg.norm(res.surface.evaluate(uv) - P, axis=1)
    assert m["rms_param"] == pytest.approx(np.sqrt(np.mean(d ** 2)), rel=1e-10)
    assert m["rms_param_rel"] == pytest.approx(m["rms_param"] / m["bbox_diagonal"])


def test_unsmoothed_fit_equals_gismo_gsfitting():
    gs = pytest.importorskip("pygismo", reason="G+Smo (pygismo) not installed")
    P, uv = _data(700, seed=21)
    p, q, tu, tv = 3, 2, _knots(3, [0.3, 0.5, 0.8]), _knots(2, [0.2, 0.6])
    basis = gs.nurbs.gsTensorBSplineBasis2(gs.nurbs.gsKnotVector(list(tu), p), gs.nurbs.gsKnotVector(list(tv), q))
    F = gs.modelling.gsFitting(np.ascontiguousarray(uv.T), np.ascontiguousarray(P.T), basis)
    F.compute(0.0)
    nu, nv = len(tu) - p - 1, len(tv) - q - 1
    ref = np.asarray(F.result().coefs()).reshape(nv, nu, 3).transpose(1, 0, 2)   # G+Smo: u fastest
    sol = LeastSquaresProblem(P, uv, k_max=1.0).solve((p, q), (tu, tv), smoothing=0.0)
    assert np.abs(sol.control_points - ref).max() <= 1e-9 * np.abs(ref).max()


def test_count_empty_spans_matches_the_spans_solve_reports():
    rng = np.random.default_rng(1)
    uv = rng.random((300, 2)) ** 3          # crowded near 0: upper spans run empty
    uv[:5] = [0.0, 0.5]
    uv[5:10, 0] = 1.0                       # on the last knot: the last span
    uv[10, 0] = 0.25                        # on an interior knot: the span to its right
    prob = LeastSquaresProblem(np.column_stack([uv, uv[:, 0]]), uv)
    seen = set()
    for it in range(300):
        p, q = (int(x) for x in rng.integers(1, 5, 2))
        r1, r2 = (int(x) for x in rng.integers(0, 12, 2))
        iu, iv = np.sort(rng.random(r1)), np.sort(rng.random(r2))
        if it % 3 == 0 and r1:
            iu[0] = 0.25
            iu = np.sort(iu)
        if it % 5 == 0 and r2 > 1 and q >= 2:
            iv[1] = iv[0]                   # a degenerate span is not empty
        kn = resolve_knots((iu, iv), (p, q))
        sol = prob.solve((p, q), kn, smoothing=1.0)
        n = len(sol.empty_spans["u"]) + len(sol.empty_spans["v"])
        assert prob.count_empty_spans((p, q), kn) == n
        seen.add(n > 0)
    assert seen == {True, False}


def test_uniform_smoothing_is_eq30_at_uniform_knots_and_ignores_knot_values():
    rng = np.random.default_rng(2)
    uv = rng.random((800, 2))
    P = np.column_stack([uv * 4.0, np.sin(3 * uv[:, 0]) * uv[:, 1]])
    prob = LeastSquaresProblem(P, uv)
    p, q = 3, 2
    ref = prob.solve((p, q), resolve_knots((5, 4), (p, q))).lam          # Eq. 30 at uniform knots
    for _ in range(3):
        iu, iv = np.sort(rng.uniform(0.05, 0.95, 5)), np.sort(rng.uniform(0.05, 0.95, 4))
        kn = resolve_knots((iu, iv), (p, q))
        a = prob.solve((p, q), kn, smoothing="uniform")
        assert a.lam == pytest.approx(ref, rel=1e-13)
        b = prob.solve((p, q), kn, smoothing=ref)                        # the same as a fixed λ
        np.testing.assert_allclose(a.control_points, b.control_points, rtol=1e-12, atol=1e-12)
    # a cluster of p knots (a near-C0 kink) makes Eq. 30's λ collapse; the uniform rule does not move
    iu = np.array([0.2, 0.4, 0.4002, 0.4004, 0.8])
    kn = resolve_knots((iu, np.linspace(0.2, 0.8, 4)), (p, q))
    assert prob.solve((p, q), kn).lam < 0.05 * ref
    assert prob.solve((p, q), kn, smoothing="uniform").lam == pytest.approx(ref, rel=1e-13)


def test_objective_stays_a_real_number_on_near_singular_knot_vectors():
    """Clustered knots (gaps down to 1e-7) with a fixed λ: f̃ is >= 0 or inf (flagged), Φ is real."""
    rng = np.random.default_rng(8)
    uv = rng.random((600, 2))
    P = np.column_stack([uv * 50.0, 5 * np.sin(3 * uv[:, 0]) * uv[:, 1]])
    prob = LeastSquaresProblem(P, uv, k_max="length")
    for it in range(60):
        p, q = (int(x) for x in rng.integers(1, 7, 2))
        iu = np.sort(rng.random(int(rng.integers(2, 15))))
        iv = np.sort(rng.random(int(rng.integers(2, 15))))
        k = int(rng.integers(0, len(iv) - 1))
        iv[k + 1] = iv[k] + 10.0 ** -rng.uniform(4, 7)          # a near-double knot
        iv = np.sort(np.clip(iv, 0.0, 1.0 - 1e-9))
        for sm in ("uniform", "paper", 1e-3):
            s = prob.solve((p, q), resolve_knots((iu, iv), (p, q)), smoothing=sm, check=False)
            assert isinstance(s.phi, float) and isinstance(s.f_tilde, float)
            assert s.f_tilde >= 0.0 and s.phi >= 0.0
            if not np.isfinite(s.f_tilde):
                assert not s.ok and s.reason


def test_fit_surface_takes_a_parametrization_and_one_kind_of_knots():
    from nurbsfit.fit import StageRecord
    from nurbsfit.param import Parametrization

    P, uv = _data(900, seed=12)
    par = Parametrization.from_points(P, uv)
    assert par.mesh is None and par.points.shape == (900, 3)
    a = fit_surface(par, degrees=(3, 2), n_knots=(3, 2), smoothing=0.0)
    b = fit_surface(P, uv, degrees=(3, 2), knots=(np.array([0.25, 0.5, 0.75]), np.array([1 / 3, 2 / 3])),
                    smoothing=0.0)
    np.testing.assert_allclose(a.surface.control_points, b.surface.control_points, rtol=1e-12, atol=1e-12)
    (st,) = a.stages
    assert isinstance(st, StageRecord) and st.name == "least-squares" and st.evaluations == 1
    assert st.rms_distance == a.metrics["rms_distance"] and st.f_tilde == a.metrics["f_tilde"]
    with pytest.raises(InputError, match="use n_knots") as e:
        fit_surface(par, degrees=3, knots=(4, 4))
    assert e.value.parameter == "knots"
    with pytest.raises(InputError, match="exactly one"):
        fit_surface(par, degrees=3)
    with pytest.raises(InputError, match="two counts"):
        fit_surface(par, degrees=3, n_knots=([0.5], [0.5]))
    with pytest.raises(InputError, match="uv is missing"):
        fit_surface(P, degrees=3, n_knots=2)
