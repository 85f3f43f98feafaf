"""det J in Bernstein / B-spline form (paper 2, §2): oracles and properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nurbsfit.errors import InputError
from nurbsfit.solid.jacobian import (
    _model,
    _subdivided_bounds,
    certified_min_det_j,
    coefficients_and_gradient,
    invalid_elements,
    jacobian_bezier_coefficients,
    jacobian_bspline_coefficients,
    min_bezier_coefficient,
    sampled_det_j,
    sampled_min_det_j,
)
from nurbsfit.spline import Volume, greville, knots_from_interior, uniform_knots


def _greville_net(knots, degrees):
    g = [greville(t, p) for t, p in zip(knots, degrees)]
    return np.stack(np.meshgrid(*g, indexing="ij"), axis=-1)


def _det_j_oracle(volume, x):
    """det J at parameters x (N, 3) from the spline kernel's derivatives (A3.x/A4.4)."""
    d = volume.derivatives(x, order=1)
    Tu, Tv, Tw = d[:, 1, 0, 0], d[:, 0, 1, 0], d[:, 0, 0, 1]
    return np.einsum("ij,ij->i", Tu, np.cross(Tv, Tw))


def _random_volume(rng, degrees, n, noise, double_knot=False):
    knots = []
    for p, k in zip(degrees, n):
        inner = np.sort(rng.uniform(0.1, 0.9, k - p - 1))
        if double_knot and p >= 2 and inner.size >= 1:
            inner = np.sort(np.append(inner, inner[0]))[: k - p - 1]
        knots.append(knots_from_interior(p, inner))
    cp = _greville_net(knots, degrees) * np.array([2.0, 1.0, 1.5])
    cp = cp + noise * rng.normal(size=cp.shape)
    return Volume(tuple(knots), tuple(degrees), cp)


# --------------------------------------------------------------------------- oracles
@pytest.mark.parametrize("degrees", [(2, 2, 2), (1, 2, 3), (3, 2, 1)])
def test_affine_map_coefficients_are_exact(degrees):
    """On an affine map x = A u + b every coefficient equals det A (known exact answer)."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3)) + 3 * np.eye(3)
    knots = (knots_from_interior(degrees[0], [0.3, 0.5, 0.5][: max(degrees[0], 1)]),
             uniform_knots(degrees[1], 3),
             knots_from_interior(degrees[2], [0.2, 0.7]))
    cp = _greville_net(knots, degrees) @ A.T + np.array([1.0, -2.0, 0.5])
    vol = Volume(knots, degrees, cp)
    J = jacobian_bezier_coefficients(vol)
    assert J.shape[3:] == tuple(3 * p for p in degrees)
    np.testing.assert_allclose(J, np.linalg.det(A), rtol=1e-12)
    c, _ = jacobian_bspline_coefficients(vol)
    np.testing.assert_allclose(c, np.linalg.det(A), rtol=1e-12)
    assert sampled_min_det_j(vol) == pytest.approx(np.linalg.det(A), rel=1e-12)


@pytest.mark.parametrize("double_knot", [False, True])
def test_bspline_form_evaluates_to_det_j(double_knot):
    """The recomposed C0 B-spline of degrees (3p-1, 3q-1, 3r-1) equals det J (scipy NdBSpline oracle)."""
    from scipy.interpolate import NdBSpline

    rng = np.random.default_rng(5)
    vol = _random_volume(rng, (2, 3, 2), (6, 6, 5), 0.03, double_knot=double_knot)
    c, kv = jacobian_bspline_coefficients(vol)
    degs = tuple(3 * p - 1 for p in vol.degrees)
    m = _model(vol.knots, vol.degrees)
    for d in range(3):
        e = m.ext[d]
        assert c.shape[d] == (e.n_el * (3 * e.p - 1) + 1 if e.c0 else e.n_el * 3 * e.p)
    x = rng.random((300, 3))
    np.testing.assert_allclose(NdBSpline(kv, c, degs)(x), _det_j_oracle(vol, x), atol=1e-11)


def test_bezier_coefficients_evaluate_to_det_j():
    """Each element's Bernstein polynomial (Eq. 3) equals det J at points of that element."""
    from math import comb

    rng = np.random.default_rng(7)
    vol = _random_volume(rng, (3, 2, 2), (5, 6, 4), 0.05)
    J = jacobian_bezier_coefficients(vol)
    m = _model(vol.knots, vol.degrees)
    for _ in range(20):
        e = [rng.integers(n) for n in m.n_el]
        loc = rng.random(3)
        x = np.array([m.ext[d].breaks[e[d]] + loc[d] * m.ext[d].h[e[d]] for d in range(3)])
        B = []
        for d in range(3):
            n = J.shape[3 + d] - 1
            B.append(np.array([comb(n, i) * loc[d] ** i * (1 - loc[d]) ** (n - i) for i in range(n + 1)]))
        val = np.einsum("abc,a,b,c", J[e[0], e[1], e[2]], *B)
        assert val == pytest.approx(_det_j_oracle(vol, x[None])[0], abs=1e-11)


def test_bezier_nets_match_spline_kernel_extraction():
    rng = np.random.default_rng(11)
    vol = _random_volume(rng, (2, 3, 1), (6, 5, 4), 0.05, double_knot=True)
    m = _model(vol.knots, vol.degrees)
    mine = m.bezier_nets(np.asarray(vol.control_points), np.arange(m.n_elements))
    ref, _, _ = vol.bezier_extraction()
    np.testing.assert_allclose(mine.reshape(ref.shape), ref, atol=1e-13)


def test_sampled_grid_contains_element_corners():
    rng = np.random.default_rng(2)
    vol = _random_volume(rng, (2, 2, 2), (5, 4, 4), 0.05)
    det, params = sampled_det_j(vol, n_per_element=4)
    m = _model(vol.knots, vol.degrees)
    for d in range(3):
        assert np.all(np.isin(m.ext[d].breaks, params[d]))
        assert params[d].size == m.ext[d].n_el * 3 + 1
    X = np.stack(np.meshgrid(*params, indexing="ij"), -1).reshape(-1, 3)
    np.testing.assert_allclose(det.ravel(), _det_j_oracle(vol, X), atol=1e-11)


# --------------------------------------------------------------------------- property
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), p=st.integers(1, 3), q=st.integers(1, 3), r=st.integers(1, 2),
       noise=st.floats(0.0, 0.25))
def test_bezier_bound_below_sampled_min(seed, p, q, r, noise):
    """Lemma 3: min coefficient <= certified (subdivided) bound <= sampled min det J."""
    rng = np.random.default_rng(seed)
    n = (p + 1 + rng.integers(0, 3), q + 1 + rng.integers(0, 3), r + 1 + rng.integers(0, 3))
    vol = _random_volume(rng, (p, q, r), n, noise)
    lo = min_bezier_coefficient(vol)
    cert = certified_min_det_j(vol, depth=2)
    smin = sampled_min_det_j(vol, n_per_element=4)
    scale = max(1.0, abs(smin))
    assert lo <= cert + 1e-12 * scale
    assert cert <= smin + 1e-12 * scale


def test_subdivision_bound_of_random_polynomials():
    """The subdivided lower bound lies between the plain bound and the true minimum."""
    from math import comb

    rng = np.random.default_rng(4)
    C = rng.normal(size=(4, 4, 3, 5)) + 0.5
    lower, corner = _subdivided_bounds(C, 3, 0.0)
    g = np.linspace(0, 1, 17)
    for e in range(C.shape[0]):
        B = [np.array([[comb(n, i) * x ** i * (1 - x) ** (n - i) for i in range(n + 1)] for x in g])
             for n in (3, 2, 4)]
        vals = np.einsum("abc,ia,jb,kc->ijk", C[e], *B)
        assert C[e].min() - 1e-14 <= lower[e] <= vals.min() + 1e-12
        assert corner[e] >= vals.min() - 1e-12


# --------------------------------------------------------------------------- gradient
@pytest.mark.parametrize("form", ["bezier", "bspline"])
def test_gradient_matches_central_differences(form):
    rng = np.random.default_rng(9)
    vol = _random_volume(rng, (2, 2, 3), (5, 6, 5), 0.05)
    cp = np.asarray(vol.control_points)
    free = np.zeros(cp.shape[:3], dtype=bool)
    free[1:-1, 1:-1, 1:-1] = True
    free[0, 2, 2] = True  # a boundary point may be free too
    c, D = coefficients_and_gradient(vol, free, form=form)

    def coefs(P):
        v = vol.with_control_points(P)
        return (jacobian_bezier_coefficients(v) if form == "bezier" else jacobian_bspline_coefficients(v)[0]).ravel()

    np.testing.assert_allclose(c, coefs(cp))
    idx = np.argwhere(free)
    h = 1e-6
    for j in rng.choice(len(idx), 6, replace=False):
        for d in range(3):
            Pp, Pm = cp.copy(), cp.copy()
            Pp[tuple(idx[j])][d] += h
            Pm[tuple(idx[j])][d] -= h
            fd = (coefs(Pp) - coefs(Pm)) / (2 * h)
            an = D[:, [3 * j + d]].toarray().ravel()
            np.testing.assert_allclose(an, fd, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_edge_coefficients_do_not_depend_on_interior_points():
    """Coefficients on the 12 edges depend on boundary control points only (paper 2, §3.1)."""
    rng = np.random.default_rng(1)
    vol = _random_volume(rng, (2, 2, 2), (5, 5, 5), 0.08)
    free = np.zeros(vol.n_control, dtype=bool)
    free[1:-1, 1:-1, 1:-1] = True
    _, D = coefficients_and_gradient(vol, free, form="bezier")
    m = _model(vol.knots, vol.degrees)
    edge = m.edge_mask(np.arange(m.n_elements)).ravel()
    rows = np.abs(D).sum(axis=1)
    assert np.all(rows[edge] == 0)
    assert np.count_nonzero(rows[~edge]) > 0.9 * np.count_nonzero(~edge)


def test_duck_layout_constraint_count_matches_paper_table3():
    """18 x 12 x 8 control points, degree 2: the C0 form minus its edges has 127425 coefficients (Table 3)."""
    knots = (uniform_knots(2, 15), uniform_knots(2, 9), uniform_knots(2, 5))
    m = _model(knots, (2, 2, 2))
    assert m.n_elements == 960                                   # Table 1
    g = m.global_coefficient_index(np.arange(m.n_elements)).ravel()
    edge = m.edge_mask(np.arange(m.n_elements)).ravel()
    assert np.unique(g).size == (16 * 5 + 1) * (10 * 5 + 1) * (6 * 5 + 1)
    assert np.unique(g[~edge]).size == 127425


# --------------------------------------------------------------------------- validity helpers
def test_invalid_elements_of_a_fold():
    knots = tuple(uniform_knots(2, 3) for _ in range(3))
    cp = _greville_net(knots, (2, 2, 2))
    vol = Volume(knots, (2, 2, 2), cp)
    assert not invalid_elements(vol).any()
    cp[2, 2, 2, 0] += 0.6
    folded = Volume(knots, (2, 2, 2), cp)
    bad = invalid_elements(folded)
    J = jacobian_bezier_coefficients(folded)
    assert bad.any()
    np.testing.assert_array_equal(bad, J.min(axis=(3, 4, 5)) <= 0)   # no edge coefficient is involved
    assert sampled_min_det_j(folded) < 0


# --------------------------------------------------------------------------- errors
def test_errors():
    knots = tuple(uniform_knots(2, 1) for _ in range(3))
    cp = _greville_net(knots, (2, 2, 2))
    w = np.ones(cp.shape[:3])
    w[1, 1, 1] = 2.0
    with pytest.raises(InputError, match="rational"):
        jacobian_bezier_coefficients(Volume(knots, (2, 2, 2), cp, w))
    vol = Volume(knots, (2, 2, 2), cp)
    with pytest.raises(InputError, match="free must be a bool array of shape"):
        coefficients_and_gradient(vol, np.ones((2, 2, 2), dtype=bool))
    with pytest.raises(InputError, match="form must be"):
        coefficients_and_gradient(vol, np.ones(vol.n_control, dtype=bool), form="dense")
    with pytest.raises(InputError, match="n_per_element must be >= 2"):
        sampled_min_det_j(vol, n_per_element=1)
    with pytest.raises(InputError, match="expected a Volume"):
        min_bezier_coefficient(object())
    # a NURBS volume with equal weights is a B-spline volume: accepted
    J = jacobian_bezier_coefficients(Volume(knots, (2, 2, 2), cp, np.full(cp.shape[:3], 3.0)))
    np.testing.assert_allclose(J, 1.0)


# ------------------------------------------------------------- compiled kernels
@pytest.mark.parametrize("degrees, double_knot", [((2, 2, 2), False), ((1, 2, 3), False), ((3, 2, 2), True)])
def test_compiled_kernels_match_the_numpy_reference(degrees, double_knot):
    """The numba product and gradient kernels (solid/_kernels.py) = the numpy reference formulas."""
    from nurbsfit.solid import _kernels
    from nurbsfit.solid.jacobian import _conv_cross, _conv_dot

    rng = np.random.default_rng(11)
    vol = _random_volume(rng, degrees, (5, 4, 6), 0.08, double_knot=double_knot)
    m = _model(vol.knots, vol.degrees)
    els = np.arange(m.n_elements)
    B = m.bezier_nets(np.asarray(vol.control_points), els)
    Du, Dv, Dw = (np.ascontiguousarray(D) for D in m._scaled_derivative_nets(B, els))
    X, Y, Z = _conv_cross(Dv, Dw), _conv_cross(Dw, Du), _conv_cross(Du, Dv)
    scale = np.abs(X).max()
    assert np.abs(_kernels.conv_cross(Dv, Dw) - X).max() <= 1e-13 * scale
    J = _conv_dot(Du, X)
    assert np.abs(_kernels.conv_dot(Du, X) - J).max() <= 1e-13 * np.abs(J).max()
    G = m._gradient(els, X, Y, Z)
    assert np.abs(m._gradient_separable(els, X, Y, Z) - G).max() <= 1e-12 * np.abs(G).max()


def test_edge_coefficients_are_exactly_the_gradient_free_ones():
    """The structural edge mask = the zero rows of the exact gradient w.r.t. the interior points."""
    from nurbsfit.solid.build import _fixed_coefficient_mask
    from nurbsfit.solid.quality import _interior_mask, _varying_rows

    rng = np.random.default_rng(5)
    vol = _random_volume(rng, (2, 2, 2), (6, 5, 4), 0.05)
    _, G = coefficients_and_gradient(vol, _interior_mask(tuple(vol.n_control)), form="bezier")
    J, fixed = _fixed_coefficient_mask(vol)
    assert np.array_equal(fixed.ravel(), ~_varying_rows(G))
    assert np.allclose(J.ravel(), jacobian_bezier_coefficients(vol).ravel())
