"""numba kernels of nurbsfit.fit._kernels against plain numpy/scipy references."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline

from nurbsfit.fit import _kernels as K
from _oracles import assemble_band_moments, energy_frobenius2
from nurbsfit.fit.lsq import _GAUSS, _NODES, _TMATS, _band_to_dense
from nurbsfit.spline import Surface, find_spans, gram_1d

KNOTS = [
    (2, np.r_[0, 0, 0, 0.2, 0.5, 0.5, 0.9, 1, 1, 1.0]),
    (3, np.r_[0, 0, 0, 0, 0.1, 0.15, 0.6, 1, 1, 1, 1.0]),
    (1, np.r_[0, 0, 0.3, 0.7, 1, 1.0]),
    (5, np.r_[np.zeros(6), 0.4, np.ones(6)]),
]


def _scipy_basis(t, p, x, der=0):
    n = len(t) - p - 1
    out = np.empty((len(x), n))
    for i in range(n):
        c = np.zeros(n)
        c[i] = 1
        out[:, i] = BSpline(t, c, p)(x, nu=der)
    return out


@pytest.mark.parametrize("p,t", KNOTS)
def test_span_lookup_matches_binary_search(p, t):
    x = np.r_[np.random.default_rng(0).random(2000), np.unique(t), 0.0, 1.0]
    tab = K.span_table(t, p, 4 * (len(t) - 2 * p - 1) + 4)
    n = len(t) - p - 1
    lo, sc = t[p], tab.shape[0] / (t[n] - t[p])
    got = np.array([K.find_span(t, p, n, tab, lo, sc, xi) for xi in x])
    np.testing.assert_array_equal(got, find_spans(t, p, x))


@pytest.mark.parametrize("p,t", KNOTS)
def test_basis_pass_and_derivatives_match_scipy(p, t):
    x = np.random.default_rng(1).random(300)
    n = len(t) - p - 1
    tab = K.span_table(t, p, 64)
    outa = np.empty((300, p + 1))
    outb = np.empty((300, p + 1))
    K.basis_pass(x, x, t, p, tab, t, p, tab, outa, outb)
    s = find_spans(t, p, x)
    for der in range(min(p, 2) + 1):
        ref = _scipy_basis(t, p, x, der)
        for k in range(300):
            d = np.zeros((3, p + 1))
            K.ders_basis_funs(t, p, s[k], x[k], min(p, 2), d)
            np.testing.assert_allclose(d[der], ref[k, s[k] - p: s[k] + 1], rtol=1e-11, atol=1e-9)
            if der == 0:
                np.testing.assert_allclose(outa[k], ref[k, s[k] - p: s[k] + 1], rtol=1e-12, atol=1e-14)
    assert n == ref.shape[1]


@pytest.mark.parametrize("p,t", KNOTS)
def test_chebyshev_coefficients_reproduce_the_basis_on_each_span(p, t):
    c, mid, ih = K.chebyshev_coefficients(t, p, _NODES[p], _TMATS[p])
    cp = K.product_coefficients(c)
    ref_all = None
    for i in range(len(t) - 2 * p - 1):
        a0, a1 = t[i + p], t[i + p + 1]
        if a1 <= a0:
            assert np.all(c[i] == 0)
            continue
        x = np.linspace(a0, a1, 17)[:-1]
        s = (x - mid[i]) * ih[i]
        ref_all = _scipy_basis(t, p, x)[:, i: i + p + 1]
        got = np.polynomial.chebyshev.chebval(s, c[i].T).T
        np.testing.assert_allclose(got, ref_all, atol=1e-13)
        for a in range(p + 1):
            for b in range(p + 1):
                prod = np.polynomial.chebyshev.chebval(s, cp[i, a, b])
                np.testing.assert_allclose(prod, ref_all[:, a] * ref_all[:, b], atol=1e-13)


def gram_matrices(t, p):
    """The banded numba Gram kernel as the least-squares solve calls it."""
    return K.gram_matrices(np.ascontiguousarray(t, dtype=np.float64), p, *_GAUSS[p])


@pytest.mark.parametrize("p,t", KNOTS)
def test_gram_kernel_matches_the_spline_gram_routine(p, t):
    """The compiled banded Gram kernel against its numpy reference nurbsfit.spline.gram_1d
    (itself tested against scipy in tests/test_spline_gram.py)."""
    g = gram_matrices(t, p)
    ref = gram_1d(t, p, derivatives=(0, 1, 2))[0]
    for r in range(3):
        M = ref[r]
        np.testing.assert_allclose(_band_to_dense(g[r]), M, atol=1e-12 * max(1.0, np.abs(M).max()))


def _random_problem(seed, pa, pb, ta, tb, n=500):
    rng = np.random.default_rng(seed)
    a, b = rng.random(n), rng.random(n)
    xyz = rng.normal(size=(n, 3))
    return a, b, xyz


@pytest.mark.parametrize("pa,pb", [(2, 3), (3, 1), (5, 2)])
def test_moment_assembly_equals_dense_normal_equations(pa, pb):
    ta = [t for p, t in KNOTS if p == pa][0]
    tb = [t for p, t in KNOTS if p == pb][0]
    a, b, xyz = _random_problem(3, pa, pb, ta, tb)
    na, nb = len(ta) - pa - 1, len(tb) - pb - 1
    ca, ma, ia = K.chebyshev_coefficients(ta, pa, _NODES[pa], _TMATS[pa])
    cb, mb, ib = K.chebyshev_coefficients(tb, pb, _NODES[pb], _TMATS[pb])
    mu = np.zeros((na - pa, 2 * pa + 1, nb - pb, 2 * pb + 1))
    mx = np.zeros((na - pa, nb - pb, pa + 1, pb + 1, 3))
    cnt = np.zeros((na - pa, nb - pb), np.int64)
    K.accumulate_moments(a, b, xyz, ta, pa, K.span_table(ta, pa, 32), ma, ia, tb, pb,
                         K.span_table(tb, pb, 32), mb, ib, mu, mx, cnt)
    kd = pa * nb + pb
    band = np.zeros((na * nb, kd + 1))
    H = np.zeros((na, pa + 1, nb - pb, 2 * pb + 1))
    used = np.zeros((na, pa + 1, nb - pb), np.bool_)
    assemble_band_moments(mu, cnt, K.product_coefficients(ca), K.product_coefficients(cb), pa, pb, na, nb, band,
                          H, used)
    rhs = np.zeros((na * nb, 3))
    K.assemble_rhs_moments(mx, cnt, ca, cb, pa, pb, na, nb, rhs)
    D = (_scipy_basis(ta, pa, a)[:, :, None] * _scipy_basis(tb, pb, b)[:, None, :]).reshape(len(a), -1)
    G = D.T @ D
    np.testing.assert_allclose(_band_to_dense(band), G, atol=1e-11 * np.abs(G).max())
    np.testing.assert_allclose(rhs, D.T @ xyz, atol=1e-11 * np.abs(D.T @ xyz).max())
    assert cnt.sum() == len(a)
    # rational assembly with unit weights gives the same matrices
    band2 = np.zeros_like(band)
    rhs2 = np.zeros_like(rhs)
    K.assemble_rational(a, b, xyz, ta, pa, K.span_table(ta, pa, 32), tb, pb, K.span_table(tb, pb, 32),
                        np.ones((na, nb)), band2, rhs2, np.zeros_like(cnt))
    np.testing.assert_allclose(band2, band, atol=1e-11 * np.abs(G).max())
    np.testing.assert_allclose(rhs2, rhs, atol=1e-11 * np.abs(rhs).max())
    # ‖G‖_F² from the band
    assert K.band_frobenius2(band) == pytest.approx(np.sum(G * G), rel=1e-12)


def test_energy_band_and_quadratic_match_kronecker_products():
    pa, ta = KNOTS[0]
    pb, tb = KNOTS[1]
    na, nb = len(ta) - pa - 1, len(tb) - pb - 1
    ga, gb = gram_matrices(ta, pa), gram_matrices(tb, pb)
    Ua = [_band_to_dense(ga[r]) for r in range(3)]
    Vb = [_band_to_dense(gb[r]) for r in range(3)]
    E = np.kron(Ua[2], Vb[0]) + 2 * np.kron(Ua[1], Vb[1]) + np.kron(Ua[0], Vb[2])
    band = np.zeros((na * nb, pa * nb + pb + 1))
    K.add_scaled_energy(band, ga, gb, pa, pb, na, nb, 0.7)
    np.testing.assert_allclose(_band_to_dense(band), 0.7 * E, atol=1e-12 * np.abs(E).max())
    X = np.random.default_rng(0).normal(size=(na, nb, 3))
    Xf = X.reshape(-1, 3)
    assert K.energy_quadratic(ga, gb, X) == pytest.approx(float(np.einsum("ij,ij->", Xf, E @ Xf)), rel=1e-11)
    assert energy_frobenius2(ga, gb) == pytest.approx(K.energy_frobenius2(ga, gb), rel=1e-12)
    assert energy_frobenius2(ga, gb) == pytest.approx(float(np.sum(E * E)), rel=1e-12)


def test_rational_surface_evaluation_matches_spline_kernel():
    p, tu = KNOTS[0]
    q, tv = KNOTS[1]
    nu, nv = len(tu) - p - 1, len(tv) - q - 1
    rng = np.random.default_rng(4)
    cp = rng.normal(size=(nu, nv, 3))
    w = rng.uniform(0.5, 3.0, (nu, nv))
    s = Surface(knots=(tu, tv), degrees=(p, q), control_points=cp, weights=w)
    uv = rng.random((200, 2))
    Pw = np.concatenate([cp * w[..., None], w[..., None]], axis=-1)
    out = np.zeros((200, 3, 3, 3))
    K.evaluate_surface_ders(tu, p, tv, q, Pw, uv[:, 0].copy(), uv[:, 1].copy(), 2, out)
    ref = s.derivatives(uv, order=2)
    for a in range(3):
        for b in range(3 - a):
            np.testing.assert_allclose(out[:, a, b], ref[:, a, b], rtol=1e-9, atol=1e-9)
    res = np.empty((200, 3))
    Q = rng.normal(size=(200, 3))
    K.point_residuals(uv[:, 0].copy(), uv[:, 1].copy(), Q, tu, p, K.span_table(tu, p, 16), tv, q,
                      K.span_table(tv, q, 16), Pw, res)
    np.testing.assert_allclose(res, s.evaluate(uv) - Q, atol=1e-12)


def test_newton_projection_on_a_cylinder_patch_gives_exact_distances():
    # quadratic rational circle arc (quarter) times a line: a quarter cylinder of radius 2
    r = 2.0
    tu = np.r_[0, 0, 0, 1, 1, 1.0]
    tv = np.r_[0, 0, 1, 1.0]
    cp = np.zeros((3, 2, 3))
    w = np.ones((3, 2))
    for j, z in enumerate((0.0, 3.0)):
        cp[0, j] = [r, 0, z]
        cp[1, j] = [r, r, z]
        cp[2, j] = [0, r, z]
        w[1, j] = np.sqrt(0.5)
    Pw = np.concatenate([cp * w[..., None], w[..., None]], axis=-1)
    rng = np.random.default_rng(5)
    n = 300
    ang = rng.uniform(0.05, np.pi / 2 - 0.05, n)
    z = rng.uniform(0.1, 2.9, n)
    rad = r + rng.uniform(-0.5, 0.5, n)
    Q = np.column_stack([rad * np.cos(ang), rad * np.sin(ang), z])
    u0 = np.clip(ang / (np.pi / 2) + rng.uniform(-0.1, 0.1, n), 0, 1)
    v0 = np.clip(z / 3 + rng.uniform(-0.1, 0.1, n), 0, 1)
    d, u, v = K.project_points(tu, 2, tv, 1, Pw, Q, u0, v0, 30, 1e-13)
    np.testing.assert_allclose(d, np.abs(rad - r), atol=1e-9)


@pytest.mark.parametrize("pa,pb", [(2, 3), (5, 2), (3, 3)])
def test_blas_band_assembly_equals_the_loop_kernel(pa, pb):
    from nurbsfit.fit.lsq import _assemble_band

    ta = [t for p, t in KNOTS if p == pa][0]
    tb = [t for p, t in KNOTS if p == pb][0] if pb != pa else np.r_[np.zeros(pb + 1), 0.3, 0.5, np.ones(pb + 1)]
    a, b, xyz = _random_problem(4, pa, pb, ta, tb, n=800)
    na, nb = len(ta) - pa - 1, len(tb) - pb - 1
    ca, ma, ia = K.chebyshev_coefficients(ta, pa, _NODES[pa], _TMATS[pa])
    cb, mb, ib = K.chebyshev_coefficients(tb, pb, _NODES[pb], _TMATS[pb])
    mu = np.zeros((na - pa, 2 * pa + 1, nb - pb, 2 * pb + 1))
    mx = np.zeros((na - pa, nb - pb, pa + 1, pb + 1, 3))
    cnt = np.zeros((na - pa, nb - pb), np.int64)
    K.accumulate_moments(a, b, xyz, ta, pa, K.span_table(ta, pa, 32), ma, ia, tb, pb,
                         K.span_table(tb, pb, 32), mb, ib, mu, mx, cnt)
    cua, cub = K.product_coefficients(ca), K.product_coefficients(cb)
    kd = pa * nb + pb
    b1 = np.zeros((na * nb, kd + 1))
    b2 = np.zeros((na * nb, kd + 1))
    assemble_band_moments(mu, cnt, cua, cub, pa, pb, na, nb, b1, np.zeros((na, pa + 1, nb - pb, 2 * pb + 1)),
                          np.zeros((na, pa + 1, nb - pb), np.bool_))
    _assemble_band(mu, cnt, cua, cub, pa, pb, na, nb, b2)
    D = (_scipy_basis(ta, pa, a)[:, :, None] * _scipy_basis(tb, pb, b)[:, None, :]).reshape(len(a), -1)
    G = D.T @ D
    np.testing.assert_allclose(_band_to_dense(b2), G, atol=1e-11 * np.abs(G).max())
    np.testing.assert_allclose(b1, b2, atol=1e-11 * np.abs(G).max())
