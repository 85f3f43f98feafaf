"""The one 1-D Gram routine (nurbsfit.spline.gram_1d) against a dense quadrature of scipy's
BSpline basis, and the one span finder (nurbsfit.spline.find_spans) against searchsorted."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline

from nurbsfit.spline import clamped_knots, find_spans, gram_1d, knots_from_interior

KNOTS = [
    (1, np.r_[0, 0, 0.3, 0.7, 1, 1.0]),
    (2, np.r_[0, 0, 0, 0.2, 0.5, 0.5, 0.9, 1, 1, 1.0]),
    (3, np.r_[0, 0, 0, 0, 0.1, 0.15, 0.6, 1, 1, 1, 1.0]),
    (3, np.r_[-2.0, -2, -2, -2, -1.5, -1.5, -1.5, 0.25, 4, 4, 4, 4]),
    (4, np.r_[np.zeros(5), 0.4, np.ones(5)]),
]


def _dense_gram(t, p, a, b, n_gauss=24):
    """∫ N_i^(a) N_j^(b) by a 24-point Gauss rule per span on scipy's BSpline basis (the oracle)."""
    n = len(t) - p - 1
    gx, gw = np.polynomial.legendre.leggauss(n_gauss)
    br = np.unique(t)
    M = np.zeros((n, n))
    for lo, hi in zip(br[:-1], br[1:]):
        x = 0.5 * (lo + hi) + 0.5 * (hi - lo) * gx
        w = 0.5 * (hi - lo) * gw
        B = [np.empty((x.size, n)) for _ in range(2)]
        for i in range(n):
            c = np.zeros(n)
            c[i] = 1.0
            spl = BSpline(t, c, p)
            for k, d in enumerate((a, b)):
                B[k][:, i] = spl(x, nu=d) if d <= p else 0.0
        M += (B[0].T * w) @ B[1]
    return M


@pytest.mark.parametrize("p,t", KNOTS)
def test_gram_matches_dense_quadrature_of_scipy_basis(p, t):
    keys = (0, 1, 2, (0, 1), (1, 2), (0, 2), (2, 0))
    mats, dmats = gram_1d(t, p, derivatives=keys)
    assert dmats is None
    for key in keys:
        a, b = (key, key) if np.ndim(key) == 0 else key
        ref = _dense_gram(t, p, a, b)
        np.testing.assert_allclose(mats[key], ref, atol=1e-11 * max(1.0, np.abs(ref).max()), err_msg=str(key))


def test_gram_properties():
    p, t = KNOTS[2]
    mats = gram_1d(t, p)[0]
    n = len(t) - p - 1
    # partition of unity: sum_ij ∫ N_i N_j = the domain length; derivatives of a constant vanish
    assert mats[0].sum() == pytest.approx(t[-1] - t[0], rel=1e-13)
    np.testing.assert_allclose(mats[1] @ np.ones(n), 0.0, atol=1e-12)
    np.testing.assert_allclose(mats[2], mats[2].T, atol=0)
    # ∫ N_i' N_j = -∫ N_i N_j' + boundary terms (integration by parts): only the end rows differ
    m01 = gram_1d(t, p, derivatives=[(1, 0), (0, 1)])[0]
    bd = m01[(1, 0)] + m01[(0, 1)]
    expected = np.zeros((n, n))
    expected[-1, -1], expected[0, 0] = 1.0, -1.0
    np.testing.assert_allclose(bd, expected, atol=1e-12)


def test_gram_tangents_match_central_differences_for_mixed_pairs():
    p = 3
    iu = np.array([0.2, 0.45, 0.7])
    keys = (0, 2, (1, 2))
    _, dmats = gram_1d(clamped_knots(p, iu), p, derivatives=keys, tangents=True)
    h = 1e-6
    for l in range(iu.size):
        a, b = iu.copy(), iu.copy()
        a[l] += h
        b[l] -= h
        ma = gram_1d(clamped_knots(p, a), p, derivatives=keys)[0]
        mb = gram_1d(clamped_knots(p, b), p, derivatives=keys)[0]
        for key in keys:
            fd = (ma[key] - mb[key]) / (2 * h)
            np.testing.assert_allclose(dmats[key][l], fd, atol=1e-5 * max(1.0, np.abs(fd).max()))


def _spans_oracle(t, p, x):
    """Largest i with t_i <= x (searchsorted), moved to the last non-empty span at the right end."""
    n = len(t) - p - 1
    s = np.searchsorted(t, x, side="right") - 1
    s = np.where(x >= t[n], n - 1, s)
    while True:  # an empty span (repeated knot) below: step down to a non-empty one
        bad = (t[s + 1] <= t[s]) & (s > p)
        if not bad.any():
            return np.clip(s, p, n - 1)
        s = np.where(bad, s - 1, s)


@pytest.mark.parametrize("p,t", KNOTS)
def test_find_spans_matches_searchsorted_oracle(p, t):
    rng = np.random.default_rng(3)
    a, b = t[p], t[len(t) - p - 1]
    x = np.r_[rng.uniform(a, b, 500), np.unique(t), a, b, np.nextafter(b, a)]
    s = find_spans(t, p, x)
    np.testing.assert_array_equal(s, _spans_oracle(t, p, x))
    # the defining property: t_s <= x < t_{s+1}, with the right end in the last non-empty span
    inside = x < b
    assert np.all(t[s] <= x) and np.all(x[inside] < t[s + 1][inside])
    assert np.all(t[s] < t[s + 1])
    assert s[x == b].tolist() == [len(t) - p - 2] * int(np.sum(x == b))


def test_knot_builders_agree_and_validate():
    p, inner = 2, np.array([0.7, 0.3, 0.3])
    t = knots_from_interior(p, inner)
    np.testing.assert_array_equal(t, clamped_knots(p, np.sort(inner)))
    assert not t.flags.writeable and clamped_knots(p, inner).flags.writeable
    from nurbsfit.errors import KnotVectorError
    from nurbsfit.spline import resolve_knots, validate_knots

    with pytest.raises(KnotVectorError, match="must span the parameter domain"):
        validate_knots(clamped_knots(p, [0.5], domain=(0.0, 2.0)), p, domain=(0.0, 1.0))
    tu, tv = resolve_knots((2, [0.25, 0.5]), (3, 2))
    np.testing.assert_allclose(tu, [0, 0, 0, 0, 1 / 3, 2 / 3, 1, 1, 1, 1])
    np.testing.assert_array_equal(tv, [0, 0, 0, 0.25, 0.5, 1, 1, 1])
    np.testing.assert_array_equal(resolve_knots((tu, tv), (3, 2))[0], tu)   # full vectors pass through
