"""DOP-II numba path (nurbsfit.fit._gradients_kernels via SurfaceModel.weights) against the
plain numpy reference tests/_oracles.weights_numpy (oracle), to rounding (1e-12 relative)."""

from __future__ import annotations

import numpy as np
import pytest

from _oracles import dg_pattern, weights_numpy
from nurbsfit.fit._gradients import SurfaceModel
from nurbsfit.fit.lsq import LeastSquaresProblem


def _case(degrees, n_int=(4, 3), n=600, seed=3):
    rng = np.random.default_rng(seed)
    uv = rng.random((n, 2))
    P = np.c_[2 * uv, np.sin(3 * uv[:, 0]) * np.cos(2 * uv[:, 1]) + 0.01 * rng.standard_normal(n)]
    iu = np.sort(np.linspace(0, 1, n_int[0] + 2)[1:-1] + rng.uniform(-0.03, 0.03, n_int[0]))
    iv = np.sort(np.linspace(0, 1, n_int[1] + 2)[1:-1] + rng.uniform(-0.03, 0.03, n_int[1]))
    w = rng.uniform(1, 3, (iu.size + degrees[0] + 1, iv.size + degrees[1] + 1))
    return P, uv, iu, iv, w


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(np.max(np.abs(np.asarray(b))), 1e-300)


@pytest.mark.parametrize("degrees", [(3, 2), (2, 3), (1, 2), (6, 4)])
@pytest.mark.parametrize("smoothing", ["paper", 0.01])
def test_kernel_path_matches_numpy_reference(degrees, smoothing):
    P, uv, iu, iv, w = _case(degrees)
    prob = LeastSquaresProblem(P, uv)
    m = SurfaceModel(P, uv, degrees, L_max=prob.l_max, K_max=prob.k_max, smoothing=smoothing)
    new = m.weights(iu, iv, w, grad=True)
    ref = weights_numpy(m, iu, iv, w, grad=True)
    assert new.ok and ref.ok
    # The reference's own rounding sensitivity: weights moved by ~1e-16 relative (the (6, 4) case
    # with few knots is ill-conditioned: f̃ moves by ~6e-13 for that).  Tolerance 1e-12 unless the
    # problem itself is noisier than that.
    ref_p = weights_numpy(m, iu, iv, w * (1 + 1e-16 * np.random.default_rng(0).standard_normal(w.shape)))
    tol = max(1e-12, 20 * abs(ref_p.f_tilde - ref.f_tilde) / abs(ref.f_tilde), 20 * _rel(ref_p.grad, ref.grad))
    assert abs(new.f_tilde - ref.f_tilde) <= tol * abs(ref.f_tilde)
    assert abs(new.lam - ref.lam) <= tol * abs(ref.lam)
    assert abs(new.energy - ref.energy) <= tol * abs(ref.energy)
    assert _rel(new.control_points, ref.control_points) <= tol
    assert _rel(new.grad, ref.grad) <= tol
    val = m.weights(iu, iv, w, grad=False)
    assert val.grad is None and abs(val.f_tilde - ref.f_tilde) <= tol * abs(ref.f_tilde)
    if degrees != (6, 4):
        assert tol == 1e-12


def test_knot_cache_gives_a_fresh_models_values():
    """DOP-II's per-knot cache (_knot_pieces): one model evaluated at knots A, B, A again and after new
    parameters are assigned gives bit-for-bit what a fresh model gives each time (and the D of the
    cached pattern equals _design's COO-built one)."""
    degrees = (3, 2)
    P, uv, iu, iv, w = _case(degrees)
    prob = LeastSquaresProblem(P, uv)
    kw = dict(L_max=prob.l_max, K_max=prob.k_max, smoothing=0.01)
    m = SurfaceModel(P, uv, degrees, **kw)
    iu2 = np.sort(iu + 0.01)
    for a, b in [(iu, iv), (iu2, iv), (iu, iv)]:
        got = m.weights(a, b, w, grad=True)
        ref = SurfaceModel(P, uv, degrees, **kw).weights(a, b, w, grad=True)
        assert got.f_tilde == ref.f_tilde and np.array_equal(got.grad, ref.grad)
    uv2 = np.clip(uv + 0.003, 0, 1)
    m.uv = np.ascontiguousarray(uv2)
    got = m.weights(iu, iv, w, grad=True)
    ref = SurfaceModel(P, uv2, degrees, **kw).weights(iu, iv, w, grad=True)
    assert got.f_tilde == ref.f_tilde and np.array_equal(got.grad, ref.grad)
    # the pattern-built D against _design's
    from nurbsfit.spline.basis import basis_jet
    from nurbsfit.spline import clamped_knots

    tu, tv, nu, nv, _, D, _, _, _ = m._weights_setup(iu, iv, w)
    su, bu, _ = basis_jet(tu, 3, m.uv[:, 0], 0, tangents=False)
    sv, bv, _ = basis_jet(tv, 2, m.uv[:, 1], 0, tangents=False)
    D2 = m._design(su, bu[:, :, 0], sv, bv[:, :, 0], nu, nv, w)[0]
    assert np.array_equal(D.toarray(), D2.toarray())
    assert np.array_equal(tu, clamped_knots(3, iu))


def test_kernel_path_many_elements_matches_reference(monkeypatch):
    """Several element chunks, the last one partial (80 elements in blocks of 7), unequal weights."""
    monkeypatch.setattr(SurfaceModel, "_KCHUNK", 7)
    degrees = (4, 3)
    P, uv, iu, iv, w = _case(degrees, n_int=(9, 7), n=2500, seed=8)
    prob = LeastSquaresProblem(P, uv)
    m = SurfaceModel(P, uv, degrees, L_max=prob.l_max, K_max=prob.k_max)
    assert (iu.size + 1) * (iv.size + 1) > 3 * SurfaceModel._KCHUNK
    new = m.weights(iu, iv, w)
    ref = weights_numpy(m, iu, iv, w)
    assert abs(new.f_tilde - ref.f_tilde) <= 1e-12 * abs(ref.f_tilde)
    assert _rel(new.grad, ref.grad) <= 1e-12


def test_kernel_path_infeasible_like_reference():
    """An empty knot span is reported the same way by both paths."""
    degrees = (2, 2)
    P, uv, _, _, _ = _case(degrees)
    keep = ~((uv[:, 0] > 0.4) & (uv[:, 0] < 0.45))
    P, uv = P[keep], uv[keep]
    m = SurfaceModel(P, uv, degrees, L_max=1.0, K_max=1.0)
    iu, iv = np.array([0.41, 0.44]), np.array([0.5])
    w = np.ones((iu.size + 3, iv.size + 3))
    new, ref = m.weights(iu, iv, w), weights_numpy(m, iu, iv, w)
    assert not new.ok and not ref.ok and new.reason == ref.reason and np.isinf(new.f_tilde)


def test_band_kernels_equal_dense_numpy():
    """Row-major band storage (B[i, d] = A[i, i+d]) of G and E against dense numpy."""
    from nurbsfit.fit import _gradients_kernels as gk
    from nurbsfit.fit._kernels import band_frobenius2

    rng = np.random.default_rng(4)
    p, q, nu, nv = 2, 3, 7, 6
    n, kd, L = nu * nv, p * nv + q, (p + 1) * (q + 1)
    N = 50
    iu = rng.integers(0, nu - p, N)[:, None] + np.arange(p + 1)[None, :]
    iv = rng.integers(0, nv - q, N)[:, None] + np.arange(q + 1)[None, :]
    cols = np.ascontiguousarray((iu[:, :, None] * nv + iv[:, None, :]).reshape(N, L), dtype=np.int64)
    vals = rng.random((N, L))
    D = np.zeros((N, n))
    np.put_along_axis(D, cols, vals, axis=1)
    Gd = D.T @ D

    def dense(B):
        A = np.zeros((n, n))
        for i in range(n):
            for d in range(kd + 1):
                if i + d < n:
                    A[i, i + d] = A[i + d, i] = B[i, d]
        return A

    Gb = gk.gram_band(cols, vals, n, kd)
    np.testing.assert_allclose(dense(Gb), Gd, rtol=1e-13, atol=1e-13)
    assert band_frobenius2(Gb) == pytest.approx(float(np.sum(Gd * Gd)), rel=1e-13)
    X = rng.random((n, 3))
    np.testing.assert_allclose(gk.band_symm(Gb, X), Gd @ X, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(gk.dg_pattern_band(Gb, cols, vals), dg_pattern(Gd, cols, vals),
                               rtol=1e-12)
    # element blocks: scatter (symmetric blocks) and gather
    w = 1.0 + rng.random(n)
    blocks = rng.random((N, L, L))
    blocks = blocks + blocks.transpose(0, 2, 1)
    Ad = np.zeros((n, n))
    for c in range(N):
        a = cols[c]
        Ad[np.ix_(a, a)] += w[a][:, None] * w[a][None, :] * blocks[c]
    Ab = np.zeros((n, kd + 1))
    gk.scatter_blocks_band(Ab, cols, w, blocks, 0)
    np.testing.assert_allclose(dense(Ab), Ad, rtol=1e-12, atol=1e-12)
    gathered = np.stack([w[cols[c]][:, None] * Ad[np.ix_(cols[c], cols[c])] for c in range(N)])
    np.testing.assert_allclose(gk.gather_blocks_band(Ab, cols, w, 0, N), gathered, rtol=1e-12, atol=1e-12)


def _knot_contract_numpy(su, sv, p, q, Bu, Bv, pairs):
    """The numpy version that ``knot_design_contract`` replaced in ``SurfaceModel.knots`` (the oracle)."""
    N = su.size
    iu = su[:, None] - p + np.arange(p + 1)[None, :]
    iv = sv[:, None] - q + np.arange(q + 1)[None, :]
    Ku = np.zeros((N, p + 1))
    Kv = np.zeros((N, q + 1))
    for Z, Xp in pairs:
        Xl = Xp[iu[:, :, None], iv[:, None, :], :]  # (N, p+1, q+1, 3)
        Pk = np.einsum("kc,kijc->kij", Z, Xl)
        Ku += np.einsum("kij,kj->ki", Pk, Bv)
        Kv += np.einsum("kij,ki->kj", Pk, Bu)
    return Ku, Kv


def test_knot_design_contract_matches_numpy_on_every_degree_pair():
    """DOP-I's compiled <Z, dD Xp> factors give the numpy version's values (its bits on AVX2) for degrees 1..6 x 1..6
    (so that surface.json stays byte-identical), and the knot gradient still matches central
    differences of f̃ (an independent check of the whole evaluation)."""
    from nurbsfit.fit import _gradients_kernels as gk
    from nurbsfit.spline.basis import basis_jet
    from nurbsfit.spline.knots import clamped_knots

    rng = np.random.default_rng(5)
    n = 700
    for p in range(1, 7):
        for q in range(1, 7):
            uv = rng.random((n, 2))
            tu = clamped_knots(p, np.sort(rng.uniform(0.05, 0.95, 3)))
            tv = clamped_knots(q, np.sort(rng.uniform(0.05, 0.95, 4)))
            nu, nv = len(tu) - p - 1, len(tv) - q - 1
            su, bu, _ = basis_jet(tu, p, uv[:, 0], 0, tangents=False)
            sv, bv, _ = basis_jet(tv, q, uv[:, 1], 0, tangents=False)
            Bu, Bv = np.ascontiguousarray(bu[:, :, 0]), np.ascontiguousarray(bv[:, :, 0])
            X3, Y3 = rng.standard_normal((nu, nv, 3)), rng.standard_normal((nu, nv, 3))
            Z1, Z2 = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
            ref = _knot_contract_numpy(su, sv, p, q, Bu, Bv, [(Z1, X3), (Z2, Y3)])
            new = gk.knot_design_contract(su.astype(np.int64), sv.astype(np.int64), p, q, nv, Bu, Bv,
                                          Z1, X3.reshape(-1, 3), Z2, Y3.reshape(-1, 3))
            # bit for bit on this project's machines (numpy's einsum pairs its sums in AVX2 lanes, which the
            # kernel copies); another CPU may dispatch einsum otherwise, so the test allows rounding
            for a, b in zip(new, ref):
                assert np.allclose(a, b, rtol=1e-13, atol=1e-13 * np.max(np.abs(b))), (p, q)
    P, uv, iu, iv, _ = _case((3, 2))
    prob = LeastSquaresProblem(P, uv)
    m = SurfaceModel(P, uv, (3, 2), L_max=prob.l_max, K_max=prob.k_max, smoothing="paper")
    ev = m.knots(iu, iv, grad=True)
    h = 1e-6
    for k in range(iu.size):
        e = np.zeros(iu.size)
        e[k] = h
        fd = (m.knots(iu + e, iv, grad=False).f_tilde - m.knots(iu - e, iv, grad=False).f_tilde) / (2 * h)
        assert abs(ev.grad[0][k] - fd) <= 1e-5 * max(abs(fd), 1e-3 * np.max(np.abs(ev.grad[0])))


def test_design_csr_is_designs_matrix_bit_for_bit():
    """DOP-I's D built on its pattern (_design_csr) holds _design's COO-built arrays exactly."""
    from nurbsfit.spline.basis import basis_jet
    from nurbsfit.spline.knots import clamped_knots

    for degrees in [(3, 2), (1, 1), (6, 4)]:
        P, uv, iu, iv, _ = _case(degrees)
        p, q = degrees
        m = SurfaceModel(P, uv, degrees, L_max=1.0, K_max=1.0, smoothing=0.01)
        tu, tv = clamped_knots(p, iu), clamped_knots(q, iv)
        nu, nv = len(tu) - p - 1, len(tv) - q - 1
        su, bu, _ = basis_jet(tu, p, uv[:, 0], 0, tangents=False)
        sv, bv, _ = basis_jet(tv, q, uv[:, 1], 0, tangents=False)
        D, cols, Nb = m._design_csr(su, bu[:, :, 0], sv, bv[:, :, 0], nu, nv)
        D2, cols2, Nb2, _ = m._design(su, bu[:, :, 0], sv, bv[:, :, 0], nu, nv)
        assert D.shape == D2.shape
        assert np.array_equal(D.indptr, D2.indptr) and np.array_equal(D.indices, D2.indices)
        assert np.array_equal(D.data, D2.data) and np.array_equal(cols, cols2) and np.array_equal(Nb, Nb2)
        X = np.random.default_rng(0).standard_normal((nu * nv, 3))
        assert np.array_equal(D @ X, D2 @ X) and np.array_equal(D.T @ P, D2.T @ P)
