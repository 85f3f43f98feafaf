"""make_valid (paper 2, §3): folded volumes become valid with every technique combination."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from nurbsfit.errors import ConvergenceWarning, InputError
from nurbsfit.solid.jacobian import _model, invalid_elements, min_bezier_coefficient, sampled_min_det_j
from nurbsfit.solid.validity import (
    _Level,
    _coarsen_knots,
    _ks,
    _parse_techniques,
    _projection_matrix,
    _reference_jacobian,
    _refinement_matrix,
    _separable_groups,
    make_valid,
)
from nurbsfit.spline import Curve, Volume, greville, uniform_knots

COMBINATIONS = ["O", "C", "D", "DC", "DCH"]


def _net(n, p=2, scale=(1.0, 1.0, 1.0)):
    kn = tuple(uniform_knots(p, k - p - 1) for k in n)
    g = [greville(t, p) for t in kn]
    return kn, np.stack(np.meshgrid(*g, indexing="ij"), axis=-1) * np.asarray(scale)


def folded_cube():
    """Unit cube, 6^3 control points, two interior points pushed through their neighbours."""
    kn, cp = _net((6, 6, 6))
    cp[2, 2, 2] += [0.45, 0.0, 0.0]
    cp[3, 3, 3] -= [0.0, 0.35, 0.35]
    return Volume(kn, (2, 2, 2), cp)


def bent_box(angle_deg=90.0):
    """A box bent through ``angle_deg``; interior points linear between the two end caps (folds)."""
    kn, cp = _net((8, 5, 5))
    a = -np.deg2rad(angle_deg) * cp[..., 0]
    R = 1.0 + cp[..., 1]
    cp = np.stack([R * np.cos(a), R * np.sin(a), cp[..., 2]], axis=-1)
    u = np.linspace(0, 1, cp.shape[0])[:, None, None, None]
    lin = (1 - u) * cp[:1] + u * cp[-1:]
    cp[1:-1, 1:-1, 1:-1] = lin[1:-1, 1:-1, 1:-1]
    return Volume(kn, (2, 2, 2), cp)


def _assert_valid_result(res, vol):
    assert res.success, res.message
    assert res.n_invalid_before > 0 and res.n_invalid_after == 0
    out = res.volume
    assert min_bezier_coefficient(out) == pytest.approx(res.min_coefficient)
    assert res.min_coefficient > 0
    assert sampled_min_det_j(out, n_per_element=4) > 0
    assert not invalid_elements(out).any()
    P0, P1 = np.asarray(vol.control_points), np.asarray(out.control_points)
    inner = np.zeros(vol.n_control, dtype=bool)
    inner[1:-1, 1:-1, 1:-1] = True
    np.testing.assert_array_equal(P1[~inner], P0[~inner])          # the boundary does not move
    lo, hi = P0[~inner].min(axis=0), P0[~inner].max(axis=0)       # Eq. 5 bounds
    assert np.all(P1[inner] >= lo - 1e-12) and np.all(P1[inner] <= hi + 1e-12)


@pytest.mark.parametrize("tech", COMBINATIONS)
def test_folded_cube_becomes_valid(tech):
    vol = folded_cube()
    assert sampled_min_det_j(vol) < 0
    res = make_valid(vol, techniques=tech)
    _assert_valid_result(res, vol)
    assert res.techniques == _parse_techniques(tech)
    levels = {s.get("level") for s in res.subproblems}
    assert ("refine1" in levels) == ("H" in tech)          # H went through a coarse level


@pytest.mark.parametrize("tech", COMBINATIONS)
def test_bent_box_becomes_valid(tech):
    vol = bent_box()
    assert sampled_min_det_j(vol) < 0
    res = make_valid(vol, techniques=tech)
    _assert_valid_result(res, vol)


def test_valid_input_is_returned_unchanged():
    kn, cp = _net((5, 5, 5), scale=(2.0, 1.0, 1.0))
    vol = Volume(kn, (2, 2, 2), cp)
    res = make_valid(vol)
    assert res.success and res.iterations == 0 and res.volume is vol
    assert res.min_coefficient == pytest.approx(2.0)


def test_inverted_volume_fails_without_exception():
    """A mirrored cube: edge coefficients (fixed by the boundary) are negative -> success=False."""
    kn, cp = _net((5, 5, 5))
    cp[..., 0] *= -1.0
    vol = Volume(kn, (2, 2, 2), cp)
    with pytest.warns(ConvergenceWarning, match="edges"):
        res = make_valid(vol, techniques="DC", max_iterations=20)
    assert not res.success and res.n_invalid_after > 0
    assert "edges" in res.message and res.min_edge_coefficient < 0


def test_separable_groups_follow_lemma4():
    """Two folds far apart in u are separable (disjoint free control points); near ones are not."""
    kn, cp = _net((12, 5, 5), scale=(3.0, 1.0, 1.0))

    def groups_of(cpx):
        m = _model(kn, (2, 2, 2))
        J = m.coefficients(cpx).reshape(m.n_elements, -1)
        lv = _Level(m, cpx, _reference_jacobian(m, J), 1e-6)
        return _separable_groups(lv, np.flatnonzero(lv.classify(J)[0]), 0)

    far = cp.copy()
    far[2, 2, 2, 0] += 0.5
    far[9, 2, 2, 0] += 0.5
    g = groups_of(far)
    assert len(g) == 2 and np.intersect1d(g[0], g[1]).size == 0
    near = cp.copy()
    near[4, 2, 2, 0] += 0.5
    near[6, 2, 2, 0] += 0.5
    assert len(groups_of(near)) == 1
    res = make_valid(Volume(kn, (2, 2, 2), far), techniques="D")
    assert res.success and len([s for s in res.subproblems if "n_free" in s]) == 2


def test_ks_aggregation_bounds_block_minimum():
    rng = np.random.default_rng(0)
    v = rng.normal(size=900)
    starts = np.array([0, 300, 600])
    for P in (5.0, 25.0, 400.0):
        G, w = _ks(v, starts, P)
        mins = np.minimum.reduceat(v, starts)
        assert np.all(G <= mins + 1e-12)                       # Eq. 14 is a lower bound
        assert np.all(mins - G <= np.log(300) / P + 1e-12)
        np.testing.assert_allclose(np.add.reduceat(w, starts), 1.0)
    # the weights are the exact gradient of G (finite differences)
    G, w = _ks(v, starts, 10.0)
    h = 1e-6
    e = np.zeros_like(v)
    e[17] = h
    assert (_ks(v + e, starts, 10.0)[0][0] - _ks(v - e, starts, 10.0)[0][0]) / (2 * h) == pytest.approx(w[17], rel=1e-6)


def test_hierarchy_operators():
    """Coarse knots halve the elements; refinement is exact; projection inverts refinement (Eq. 15)."""
    p = 2
    tf = uniform_knots(p, 7)
    tc = _coarsen_knots(tf, p)
    assert np.unique(tc).size - 1 == 4 and np.all(np.isin(tc, tf))
    R = _refinement_matrix(tc, tf, p)
    rng = np.random.default_rng(1)
    c = rng.normal(size=(tc.size - p - 1, 3))
    x = np.linspace(0, 1, 37)
    np.testing.assert_allclose(Curve((tf,), (p,), R @ c).evaluate(x), Curve((tc,), (p,), c).evaluate(x), atol=1e-13)
    Pm = _projection_matrix(tf, tc, p)
    np.testing.assert_allclose(Pm @ R, np.eye(tc.size - p - 1), atol=1e-12)
    f = rng.normal(size=tf.size - p - 1)
    g = Pm @ f
    assert g[0] == f[0] and g[-1] == f[-1]                      # ends kept: faces stay compatible
    assert _coarsen_knots(uniform_knots(p, 1), p) is None


def test_plain_problem_too_large_is_refused():
    vol = folded_cube()
    with pytest.warns(ConvergenceWarning, match="memory insufficient"):
        res = make_valid(vol, techniques="O", memory_limit=1e5)
    assert not res.success and "memory insufficient" in res.message


def test_technique_parsing_and_errors():
    assert _parse_techniques("D,C,H") == ("D", "C", "H")
    assert _parse_techniques("hcd") == ("D", "C", "H")
    assert _parse_techniques(()) == ("O",)
    assert _parse_techniques(["C"]) == ("C",)
    vol = folded_cube()
    with pytest.raises(InputError, match="unknown technique"):
        make_valid(vol, techniques="DX")
    with pytest.raises(InputError, match="cannot be combined"):
        make_valid(vol, techniques="O,D")
    with pytest.raises(InputError, match="gamma must be"):
        make_valid(vol, gamma=0.0)
    with pytest.raises(InputError, match="ks_penalty"):
        make_valid(vol, ks_penalty=(25.0, 5.0))
    kn = (uniform_knots(1, 0), uniform_knots(2, 1), uniform_knots(2, 1))
    thin = Volume(kn, (1, 2, 2), np.zeros((2, 4, 4, 3)))
    with pytest.raises(InputError, match=">= 3 control points"):
        make_valid(thin)


def test_result_to_dict_is_json_ready():
    import json

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = make_valid(folded_cube(), techniques="DC")
    d = json.loads(json.dumps(res.to_dict()))
    assert d["success"] is True and d["n_invalid_before"] == res.n_invalid_before
    assert d["subproblems"] and "n_constraints" in d["subproblems"][0]


def test_duck_becomes_valid_and_matches_paper_table3():
    """The G+Smo duck (elasticity start): valid with D+C; the full problem has the paper's sizes."""
    from conftest import data_path

    from nurbsfit.io import read_gismo
    from nurbsfit.solid import initialise
    from nurbsfit.solid.jacobian import certified_min_det_j
    from nurbsfit.solid.validity import _SubProblem

    vol = initialise(read_gismo(data_path("splines/duck_brep_gismo.xml")), method="elasticity")
    assert vol.n_control == (18, 12, 8)                                  # paper 2, Table 1
    m = _model(vol.knots, vol.degrees)
    cp = np.asarray(vol.control_points)
    J = m.coefficients(cp).reshape(m.n_elements, -1)
    lv = _Level(m, cp, _reference_jacobian(m, J), 1e-6)
    sub = _SubProblem(lv, cp.reshape(-1, 3), np.flatnonzero(lv.free))
    assert sub.free_idx.size == 960 and sub.M == 127425                  # Table 3: internal CP, Jacobians
    assert int(np.ceil(sub.M / 300)) == 425                              # Table 3: constraint blocks
    res = make_valid(vol, techniques="DC")
    assert res.success, res.message
    out = res.volume
    assert sampled_min_det_j(out, n_per_element=4) > 0
    assert res.min_interior_coefficient > 0
    # the duck's faces fix a slightly negative coefficient on one edge; subdivision certifies det J > 0
    assert res.min_edge_coefficient < 0 < res.certified_min
    assert certified_min_det_j(out) > 0


def test_time_limit_gives_unsuccessful_result():
    with pytest.warns(ConvergenceWarning, match="time limit"):
        res = make_valid(bent_box(120.0), techniques="DC", time_limit=0.0)
    assert not res.success and res.n_invalid_after > 0 and "time limit" in res.message
