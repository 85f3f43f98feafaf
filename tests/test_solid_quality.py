"""Quality metrics and improvement of B-spline solids (paper 2, §4)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from nurbsfit.errors import InvalidGeometryError
from nurbsfit.solid.jacobian import min_bezier_coefficient, sampled_min_det_j
from nurbsfit.solid.quality import (
    energies,
    gauss_points,
    improve_quality,
    improve_quality_result,
    jacobian_matrices,
    quality_metrics,
    quality_table,
)
from nurbsfit.spline import Volume, greville, knots_from_interior, uniform_knots


def _box(a, b, c, n=(4, 5, 3), p=(2, 2, 2)):
    knots = tuple(uniform_knots(pd, nd - pd - 1) for pd, nd in zip(p, n))
    G = np.stack(np.meshgrid(*[greville(t, pd) for t, pd in zip(knots, p)], indexing="ij"), axis=-1)
    return Volume(knots, p, G * [a, b, c])


def test_cube_metrics_take_their_ideal_values():
    m = quality_metrics(_box(2.0, 2.0, 2.0))
    np.testing.assert_allclose(m["det_j"], 8.0, rtol=1e-12)
    np.testing.assert_allclose(m["condition"], 3.0, rtol=1e-12)  # ||J||_F ||J^-1||_F of an orthogonal cube
    np.testing.assert_allclose(m["oddy"], 0.0, atol=1e-12)
    np.testing.assert_allclose(m["orthogonality"], 1.0, rtol=1e-12)
    t = quality_table(m)
    assert t["condition_mean"] == pytest.approx(3.0) and t["condition_std"] < 1e-12
    assert m["det_j"].shape == (2, 3, 1, 3, 3, 3)  # (elements, Gauss points per direction)


def test_stretched_box_metrics_match_closed_forms():
    a, b, c = 3.0, 1.0, 0.5
    m = quality_metrics(_box(a, b, c))
    J = np.diag([a, b, c])
    cond = np.linalg.norm(J) * np.linalg.norm(np.linalg.inv(J))
    oddy = (np.linalg.norm(J.T @ J) ** 2 - np.linalg.norm(J) ** 4 / 3) / np.linalg.det(J) ** (4 / 3)
    np.testing.assert_allclose(m["det_j"], a * b * c, rtol=1e-12)
    np.testing.assert_allclose(m["condition"], cond, rtol=1e-12)
    np.testing.assert_allclose(m["oddy"], oddy, rtol=1e-12)
    np.testing.assert_allclose(m["orthogonality"], 1.0, rtol=1e-12)
    # size independence (§4.1): scaling the solid leaves condition, Oddy, orthogonality unchanged
    m2 = quality_metrics(_box(7 * a, 7 * b, 7 * c))
    for k in ("condition", "oddy", "orthogonality"):
        np.testing.assert_allclose(m2[k], m[k], rtol=1e-10)


def test_sheared_element_orthogonality():
    """T_u = (1,0,0), T_v = (s,1,0), T_w = (0,0,1): f_perp = 1 - s/sqrt(1+s^2)."""
    s = 0.7
    V = _box(1.0, 1.0, 1.0)
    P = np.array(V.control_points)
    P[..., 0] += s * P[..., 1]
    m = quality_metrics(V.with_control_points(P))
    np.testing.assert_allclose(m["orthogonality"], 1 - s / np.sqrt(1 + s * s), rtol=1e-12)
    np.testing.assert_allclose(m["det_j"], 1.0, rtol=1e-12)


def _random_volume(seed=0):
    rng = np.random.default_rng(seed)
    knots = (knots_from_interior(2, np.array([0.4])), knots_from_interior(3, np.array([0.3, 0.6])),
             knots_from_interior(2, np.array([])))
    p = (2, 3, 2)
    G = np.stack(np.meshgrid(*[greville(t, pd) for t, pd in zip(knots, p)], indexing="ij"), axis=-1)
    return Volume(knots, p, G + 0.08 * rng.standard_normal(G.shape))


def test_jacobian_matches_finite_differences():
    V = _random_volume(1)
    xs = [np.array([0.11, 0.5, 0.93]), np.array([0.2, 0.77]), np.array([0.05, 0.6])]
    J = jacobian_matrices(V, xs)
    grid = np.stack(np.meshgrid(*xs, indexing="ij"), axis=-1).reshape(-1, 3)
    h = 1e-6
    for d in range(3):
        e = np.zeros(3)
        e[d] = h
        fd = (V.evaluate(grid + e) - V.evaluate(grid - e)) / (2 * h)
        np.testing.assert_allclose(J[..., :, d].reshape(-1, 3), fd, atol=1e-7)


def test_energies_are_exact_quadratic_forms():
    """E_stretch and E_bend (Eq. 16) against an independent high-order quadrature of the derivatives."""
    V = _random_volume(2)
    e = energies(V)
    xs, ws = zip(*[gauss_points(t, p, 6) for t, p in zip(V.knots, V.degrees)])
    grid = np.stack(np.meshgrid(*[x.ravel() for x in xs], indexing="ij"), axis=-1).reshape(-1, 3)
    w = np.einsum("a,b,c->abc", *[x.ravel() for x in ws]).ravel()
    D = V.derivatives(grid, order=2)  # (N, 3, 3, 3, 3)
    d = lambda a, b, c: D[:, a, b, c, :]  # noqa: E731
    sq = lambda x: (x * x).sum(-1)  # noqa: E731
    st = (w * (sq(d(1, 0, 0)) + sq(d(0, 1, 0)) + sq(d(0, 0, 1)))).sum()
    be = (w * (sq(d(2, 0, 0)) + sq(d(0, 2, 0)) + sq(d(0, 0, 2))
               + 2 * (sq(d(1, 1, 0)) + sq(d(0, 1, 1)) + sq(d(1, 0, 1))))).sum()
    assert e["stretch"] == pytest.approx(st, rel=1e-11)
    assert e["bend"] == pytest.approx(be, rel=1e-11)


def _valid_bulgy_volume():
    from nurbsfit.examples import deformed_box
    from nurbsfit.solid import initialise

    return initialise(deformed_box("twist", n_control=6, amount=150.0), "elasticity")


@pytest.mark.parametrize("method", ["active-set", "barrier"])
def test_improvement_keeps_validity_and_lowers_the_energy(method):
    V = _valid_bulgy_volume()
    assert min_bezier_coefficient(V) > 0
    lam = (1.0, 1.0)
    r = improve_quality_result(V, lambdas=lam, method=method, max_iterations=8, time_limit=30)
    assert r.success
    e0, e1 = energies(V), energies(r.volume)
    assert e1["stretch"] + e1["bend"] < e0["stretch"] + e0["bend"]
    assert r.energy_after == pytest.approx(e1["stretch"] + e1["bend"], rel=1e-9)
    assert min_bezier_coefficient(r.volume) > 0 and sampled_min_det_j(r.volume) > 0
    # the boundary is untouched
    P0, P1 = np.array(V.control_points), np.array(r.volume.control_points)
    for sl in (np.s_[0], np.s_[-1], np.s_[:, 0], np.s_[:, -1], np.s_[:, :, 0], np.s_[:, :, -1]):
        np.testing.assert_array_equal(P0[sl], P1[sl])
    np.testing.assert_array_equal(improve_quality(V, lambdas=lam, method=method, max_iterations=8).control_points,
                                  r.volume.control_points)


def test_improving_an_invalid_volume_is_refused():
    V = _valid_bulgy_volume()
    P = np.array(V.control_points)
    P[2, 2, 2] = P[4, 4, 4] + [0.5, 0.5, 0.5]  # fold the interior
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(InvalidGeometryError, match="make it valid first"):
            improve_quality(V.with_control_points(P))


def test_active_set_and_trust_constr_reach_the_same_optimum():
    """Where no constraint is active, the quadratic minimiser is Eq. 16's solution: SciPy's
    trust-constr (exact Hessian, sparse constraint Jacobian) must find the same energy."""
    from nurbsfit.examples import deformed_box
    from nurbsfit.solid import initialise

    V = initialise(deformed_box("twist", n_control=4, amount=150.0), "elasticity")
    a = improve_quality_result(V, method="active-set")
    b = improve_quality_result(V, method="trust-constr", max_iterations=20, time_limit=30)
    assert a.success and b.success
    assert b.energy_after == pytest.approx(a.energy_after, rel=1e-7)
    np.testing.assert_allclose(b.volume.control_points, a.volume.control_points, atol=1e-5)


def test_banded_free_solve_matches_a_sparse_solve():
    """The banded Cholesky solve of the free points equals SuperLU on the same system."""
    from scipy.sparse.linalg import spsolve

    from nurbsfit.solid.quality import _interior_mask, _quadratic_parts, _solve_free

    vol = _random_volume(seed=2)
    K, P = _quadratic_parts(vol, (1.0, 0.5))
    free = _interior_mask(tuple(vol.n_control)).ravel()
    free[np.flatnonzero(free)[::3]] = False  # gaps, as after blocking
    fi, fx = np.flatnonzero(free), np.flatnonzero(~free)
    X = _solve_free(K, P, fi, fx)
    ref = spsolve(K[fi][:, fi].tocsc(), -(K[fi][:, fx] @ P[fx]))
    assert np.allclose(X, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
