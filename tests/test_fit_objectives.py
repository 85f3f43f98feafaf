"""Normalisation constants and objectives of paper 1 Eq. 34, 45, 46."""

from __future__ import annotations

import numpy as np
import pytest

from nurbsfit.errors import InputError
from nurbsfit.fit.objectives import (diameter, f_av, f_tilde, gaussian_curvature, max_gaussian_curvature,
                                     normalised_merit, phi, resolve_k_max)


def test_diameter_equals_brute_force_pairwise_maximum():
    rng = np.random.default_rng(0)
    for P in (rng.normal(size=(400, 3)), np.column_stack([rng.random((300, 2)), np.zeros(300)])):
        d = np.sqrt(((P[:, None] - P[None]) ** 2).sum(-1)).max()
        assert diameter(P) == pytest.approx(d, rel=1e-12)


def test_discrete_gaussian_curvature_of_a_sphere_is_one_over_radius_squared():
    trimesh = pytest.importorskip("trimesh")
    s = trimesh.creation.icosphere(subdivisions=4, radius=2.0)
    K = gaussian_curvature(s.vertices, s.faces)
    assert np.all(np.isfinite(K))                       # closed: no boundary vertex
    assert np.median(K) == pytest.approx(0.25, rel=0.01)
    np.testing.assert_allclose(K, 0.25, rtol=0.2)       # the 12 valence-5 vertices deviate most
    assert max_gaussian_curvature(s.vertices, s.faces) == pytest.approx(np.nanmax(np.abs(K)))


def test_boundary_vertices_are_excluded_and_a_flat_sheet_has_zero_curvature():
    from nurbsfit.examples import carpet_sheet

    m = carpet_sheet(n=8, seed=1, amplitude=0.0)
    K = gaussian_curvature(m.vertices, m.faces)
    on_bnd = (m.vertices[:, :2].min(1) <= 1e-12) | (m.vertices[:, :2].max(1) >= 1 - 1e-12)
    assert np.all(np.isnan(K[on_bnd]))
    np.testing.assert_allclose(K[~on_bnd], 0.0, atol=1e-9)
    assert max_gaussian_curvature(m.vertices, m.faces, quantile=0.5) == pytest.approx(0.0, abs=1e-9)


def test_objective_formulas():
    assert f_tilde(8.0, 3.0, 0.5, 2.0, 0.1) == pytest.approx(8 / 4 + 0.5 * 3 * 0.1)
    assert phi(16.0, 2, 2) == pytest.approx(2.0)
    assert phi(5.0, 0, 0) == 5.0
    assert f_av(16.0, 8) == pytest.approx(0.5)
    assert normalised_merit(3.0, 6.0) == 0.5


def test_k_max_rules():
    trimesh = pytest.importorskip("trimesh")
    s = trimesh.creation.icosphere(subdivisions=3, radius=2.0)
    V, F = s.vertices, s.faces
    K = np.abs(gaussian_curvature(V, F))
    assert resolve_k_max("paper", V, F, 4.0) == pytest.approx(K.max())
    assert resolve_k_max("q0.5", V, F, 4.0) == pytest.approx(np.quantile(K, 0.5))
    assert resolve_k_max("length", V, F, 4.0) == pytest.approx(1 / 16)
    assert resolve_k_max(0.3, V, F, 4.0) == 0.3
    for bad in ("q0", "q1.5", "banana", -1.0):
        with pytest.raises(InputError, match="k_max must be"):
            resolve_k_max(bad, V, F, 4.0)


def test_length_rule_makes_f_tilde_eq20_over_l_max_squared():
    from nurbsfit.fit.lsq import LeastSquaresProblem, resolve_knots

    rng = np.random.default_rng(3)
    uv = rng.random((400, 2))
    P = np.column_stack([uv * 5.0, np.sin(3 * uv[:, 0]) * np.cos(2 * uv[:, 1])])
    prob = LeastSquaresProblem(P, uv, k_max="length")
    sol = prob.solve((3, 2), resolve_knots((3, 4), (3, 2)))
    assert sol.lam > 0
    assert sol.f_tilde == pytest.approx(sol.f / prob.l_max ** 2, rel=1e-10)
