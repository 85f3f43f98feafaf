"""Curves, surfaces and volumes: geomdl oracle, finite differences, and invariance properties."""

import json
from math import comb

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from nurbsfit.errors import InputError
from nurbsfit.spline import (
    Curve, MultiPatch, Surface, Volume, from_dict, knots_from_interior, read_nurbsfit, uniform_knots,
    write_nurbsfit,
)


def rand_surface(rng, p=3, q=2, rational=True, ni=(3, 4)):
    tu = knots_from_interior(p, np.sort(rng.uniform(0.05, 0.95, ni[0])))
    tv = knots_from_interior(q, np.sort(rng.uniform(0.05, 0.95, ni[1])))
    cp = rng.normal(size=(len(tu) - p - 1, len(tv) - q - 1, 3))
    if rational:
        return Surface((tu, tv), (p, q), cp, rng.uniform(0.3, 3.0, cp.shape[:2]))
    return Surface((tu, tv), (p, q), cp)


def rand_volume(rng, degs=(2, 3, 1), rational=False):
    ts = [knots_from_interior(p, np.sort(rng.uniform(0.05, 0.95, 2))) for p in degs]
    cp = rng.normal(size=tuple(len(t) - p - 1 for t, p in zip(ts, degs)) + (3,))
    if rational:
        return Volume(tuple(ts), degs, cp, rng.uniform(0.5, 2.0, cp.shape[:-1]))
    return Volume(tuple(ts), degs, cp)


def bernstein(n, x):
    return np.stack([comb(n, i) * x**i * (1 - x) ** (n - i) for i in range(n + 1)], axis=-1)


def test_nurbs_surface_matches_geomdl():
    geomdl = pytest.importorskip("geomdl.NURBS", reason="geomdl (test extra) not installed")
    rng = np.random.default_rng(0)
    for p, q in [(1, 1), (2, 3), (3, 3), (5, 2)]:
        s = rand_surface(rng, p, q)
        g = geomdl.Surface()
        g.degree_u, g.degree_v = p, q
        nu, nv = s.n_control
        g.ctrlpts_size_u, g.ctrlpts_size_v = nu, nv
        w = s.weights
        g.ctrlptsw = [list(np.r_[s.control_points[i, j] * w[i, j], w[i, j]]) for i in range(nu) for j in range(nv)]
        g.knotvector_u, g.knotvector_v = list(s.knots[0]), list(s.knots[1])
        uv = rng.uniform(0, 1, (200, 2))
        ref = np.array(g.evaluate_list([tuple(x) for x in uv]))
        assert np.max(np.abs(s.evaluate(uv) - ref)) <= 1e-12 * np.abs(ref).max()
        # first derivatives too
        d = np.array([g.derivatives(u, v, order=1) for u, v in uv[:20]])  # (20, 2, 2, 3)
        ours = s.derivatives(uv[:20], 1)
        assert np.allclose(ours, d, rtol=1e-10, atol=1e-10)


def test_nurbs_curve_matches_geomdl():
    geomdl = pytest.importorskip("geomdl.NURBS", reason="geomdl (test extra) not installed")
    rng = np.random.default_rng(1)
    t = knots_from_interior(3, [0.2, 0.5, 0.5, 0.8])
    cp = rng.normal(size=(len(t) - 4, 3))
    w = rng.uniform(0.5, 2, len(cp))
    c = Curve((t,), (3,), cp, w)
    g = geomdl.Curve()
    g.degree = 3
    g.ctrlptsw = [list(np.r_[cp[i] * w[i], w[i]]) for i in range(len(cp))]
    g.knotvector = list(t)
    x = rng.uniform(0, 1, 100)
    ref = np.array(g.evaluate_list(list(x)))
    assert np.max(np.abs(c.evaluate(x) - ref)) <= 1e-12


@pytest.mark.parametrize("rational", [False, True])
def test_derivatives_against_central_differences(rational):
    rng = np.random.default_rng(2)
    s = rand_surface(rng, 3, 3, rational)
    uv = rng.uniform(0.05, 0.95, (100, 2))
    D = s.derivatives(uv, 2)
    h = 1e-5
    eu, ev = np.array([h, 0]), np.array([0, h])
    scale = np.abs(D).max()
    # first derivatives from values, second from first derivatives
    assert np.allclose((s.evaluate(uv + eu) - s.evaluate(uv - eu)) / (2 * h), D[:, 1, 0], atol=1e-7 * scale)
    assert np.allclose((s.evaluate(uv + ev) - s.evaluate(uv - ev)) / (2 * h), D[:, 0, 1], atol=1e-7 * scale)
    Dp, Dm = s.derivatives(uv + eu, 1), s.derivatives(uv - eu, 1)
    assert np.allclose((Dp[:, 1, 0] - Dm[:, 1, 0]) / (2 * h), D[:, 2, 0], atol=1e-6 * scale)
    assert np.allclose((Dp[:, 0, 1] - Dm[:, 0, 1]) / (2 * h), D[:, 1, 1], atol=1e-6 * scale)
    Dp, Dm = s.derivatives(uv + ev, 1), s.derivatives(uv - ev, 1)
    assert np.allclose((Dp[:, 0, 1] - Dm[:, 0, 1]) / (2 * h), D[:, 0, 2], atol=1e-6 * scale)


def test_volume_derivatives_against_central_differences():
    rng = np.random.default_rng(3)
    v = rand_volume(rng, rational=True)
    x = rng.uniform(0.05, 0.95, (50, 3))
    D = v.derivatives(x, 1)
    h = 1e-6
    for d, idx in enumerate([(1, 0, 0), (0, 1, 0), (0, 0, 1)]):
        e = np.zeros(3)
        e[d] = h
        fd = (v.evaluate(x + e) - v.evaluate(x - e)) / (2 * h)
        assert np.allclose(fd, D[(slice(None),) + idx], atol=1e-7 * np.abs(D).max())


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), value=st.floats(0.01, 0.99), times=st.integers(1, 2),
       rational=st.booleans())
def test_knot_insertion_keeps_geometry(seed, value, times, rational):
    rng = np.random.default_rng(seed)
    s = rand_surface(rng, 3, 2, rational)
    uv = rng.uniform(0, 1, (50, 2))
    ref = s.evaluate(uv)
    for d in (0, 1):
        s2 = s.insert_knot(d, value, times)
        assert s2.n_control[d] == s.n_control[d] + times
        assert np.max(np.abs(s2.evaluate(uv) - ref)) <= 1e-12 * (1 + np.abs(ref).max())


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31), rational=st.booleans())
def test_bezier_extraction_keeps_geometry(seed, rational):
    rng = np.random.default_rng(seed)
    v = rand_volume(rng, (2, 3, 1), rational)
    cps, ws, breaks = v.bezier_extraction()
    assert cps.shape[:3] == tuple(len(b) - 1 for b in breaks)
    x = rng.uniform(0, 1, (40, 3))
    ref = v.evaluate(x)
    # evaluate each point on its Bezier element with Bernstein polynomials
    el = [np.clip(np.searchsorted(b, x[:, d], side="right") - 1, 0, len(b) - 2) for d, b in enumerate(breaks)]
    loc = [(x[:, d] - breaks[d][el[d]]) / (breaks[d][el[d] + 1] - breaks[d][el[d]]) for d in range(3)]
    Bs = [bernstein(p, loc[d]) for d, p in enumerate(v.degrees)]
    P = cps[el[0], el[1], el[2]]
    W = np.ones(P.shape[:-1]) if ws is None else ws[el[0], el[1], el[2]]
    num = np.einsum("ni,nj,nk,nijkc->nc", *Bs, P * W[..., None])
    den = np.einsum("ni,nj,nk,nijk->n", *Bs, W)
    assert np.max(np.abs(num / den[:, None] - ref)) <= 1e-12 * (1 + np.abs(ref).max())


@pytest.mark.parametrize("rational", [False, True])
def test_degree_elevation_and_refinement_keep_geometry(rational):
    rng = np.random.default_rng(4)
    s = rand_surface(rng, 2, 1, rational)
    uv = rng.uniform(0, 1, (100, 2))
    ref = s.evaluate(uv)
    s2 = s.elevate_degree("u", 2).elevate_degree("v", 1).refine("v", [0.11, 0.11, 0.5])
    assert s2.degrees == (4, 2)
    assert np.max(np.abs(s2.evaluate(uv) - ref)) <= 1e-11 * (1 + np.abs(ref).max())


@pytest.mark.parametrize("p,q", [(1, 1), (2, 3), (3, 3), (4, 2)])
def test_polynomial_reproduction(p, q):
    # any polynomial of degree (p, q) is a B-spline of those degrees: interpolate at
    # Greville points and check the surface equals the polynomial everywhere
    rng = np.random.default_rng(p * 10 + q)
    tu = knots_from_interior(p, [0.3, 0.6])
    tv = knots_from_interior(q, [0.25, 0.5, 0.8])
    coef = rng.normal(size=(p + 1, q + 1))
    f = lambda u, v: sum(coef[i, j] * u**i * v**j for i in range(p + 1) for j in range(q + 1))  # noqa: E731
    s0 = Surface((tu, tv), (p, q), np.zeros((len(tu) - p - 1, len(tv) - q - 1, 1)))
    gu, gv = s0.greville()
    G = np.array(np.meshgrid(gu, gv, indexing="ij")).reshape(2, -1).T
    D = s0.design_matrix(G).toarray()
    cp = np.linalg.solve(D, f(G[:, 0], G[:, 1])).reshape(len(gu), len(gv), 1)
    s = s0.with_control_points(cp)
    uv = rng.uniform(0, 1, (200, 2))
    assert np.max(np.abs(s.evaluate(uv)[:, 0] - f(uv[:, 0], uv[:, 1]))) <= 1e-12 * np.abs(coef).sum()


def test_boundaries_of_volume():
    rng = np.random.default_rng(6)
    v = rand_volume(rng, rational=True)
    x = rng.uniform(0, 1, (30, 2))
    for side, build in {"u0": lambda a, b: np.c_[np.zeros(len(a)), a, b],
                        "v1": lambda a, b: np.c_[a, np.ones(len(a)), b],
                        "w0": lambda a, b: np.c_[a, b, np.zeros(len(a))]}.items():
        f = v.boundary(side)
        assert np.allclose(f.evaluate(x), v.evaluate(build(x[:, 0], x[:, 1])), atol=1e-13)


def test_json_round_trip(tmp_path):
    rng = np.random.default_rng(7)
    s = rand_surface(rng)
    v = rand_volume(rng, rational=True)
    mp = MultiPatch((rand_surface(rng, rational=False), s),
                    ({"patches": [0, 1], "sides": ["u1", "u0"], "continuity": "C0"},))
    for obj in (s, v, mp):
        path = tmp_path / f"{obj._kind}.json"
        write_nurbsfit(obj, path)
        back = read_nurbsfit(path)
        assert json.loads(path.read_text())["format"] == "nurbsfit/1"
        a, b = (obj.patches[1], back.patches[1]) if obj is mp else (obj, back)
        x = rng.uniform(0, 1, (20, a._k))
        assert np.array_equal(a.evaluate(x), b.evaluate(x))
    assert back.interfaces[0]["sides"] == ["u1", "u0"]


@pytest.mark.parametrize("mutate,match", [
    (lambda d: d.update(format="other/2"), "'format' must be 'nurbsfit/1'"),
    (lambda d: d.update(kind="blob"), "'kind' must be one of"),
    (lambda d: d.pop("knots"), "missing key 'knots'"),
    (lambda d: d["knots"][0].pop(), "expected .* knots"),
    (lambda d: d.update(weights=(-np.ones(np.shape(d["control_points"])[:2])).tolist()), "weights must be finite and positive"),
])
def test_json_validation_errors(mutate, match):
    d = rand_surface(np.random.default_rng(8)).to_dict()
    mutate(d)
    with pytest.raises(InputError, match=match):
        from_dict(d)


def test_read_bad_files(tmp_path):
    empty = tmp_path / "e.json"
    empty.write_text("")
    with pytest.raises(InputError, match="empty"):
        read_nurbsfit(empty)
    trunc = tmp_path / "t.json"
    trunc.write_text(json.dumps(rand_surface(np.random.default_rng(9)).to_dict())[:100])
    with pytest.raises(InputError, match="truncated"):
        read_nurbsfit(trunc)


def test_knot_insertion_beyond_degree_is_refused():
    s = rand_surface(np.random.default_rng(10), 2, 2, False)
    with pytest.raises(InputError, match="multiplicity 3 > degree 2"):
        s.insert_knot("u", 0.5, 3)


def test_inputs_are_not_mutated_and_outputs_immutable():
    rng = np.random.default_rng(11)
    cp = rng.normal(size=(4, 4, 3))
    keep = cp.copy()
    s = Surface((uniform_knots(3, 0), uniform_knots(3, 0)), (3, 3), cp)
    s.insert_knot(0, 0.5)
    cp[0, 0, 0] = 99.0
    assert s.control_points[0, 0, 0] == keep[0, 0, 0]
    with pytest.raises(ValueError):
        s.control_points[0, 0, 0] = 1.0


def test_curve_api():
    t = uniform_knots(2, 2)
    c = Curve((t,), (2,), np.c_[np.arange(5.0), np.zeros(5)])
    x = np.linspace(0, 1, 11)
    assert c.evaluate(x).shape == (11, 2)
    assert np.allclose(c.insert_knot(0, 0.1).evaluate(x), c.evaluate(x))


def test_one_family_with_tuple_knots_and_degrees():
    t = uniform_knots(2, 1)
    cp = np.zeros((4, 3))
    c = Curve((t,), (2,), cp)
    assert c.degrees == (2,) and len(c.knots) == 1 and not c.rational and c.weights is None
    with pytest.raises(InputError, match=r"knots=\(t,\)"):
        Curve(t, (2,), cp)
    with pytest.raises(InputError, match=r"degrees=\(p,\)"):
        Curve((t,), 2, cp)
    with pytest.raises(InputError, match="weights must have shape"):
        Curve((t,), (2,), cp, np.ones(3))
    w = np.ones(4)
    r = Curve((t,), (2,), cp, w)
    w[0] = 5.0                                              # inputs are copied, outputs read-only
    assert r.rational and r.weights[0] == 1.0 and not r.weights.flags.writeable


def test_old_class_names_are_gone():
    import nurbsfit
    import nurbsfit.spline as spline

    for name in ("BSplineCurve", "NurbsCurve", "BSplineSurface", "NurbsSurface", "BSplineVolume", "NurbsVolume"):
        assert not hasattr(spline, name) and name not in nurbsfit.__all__
    assert nurbsfit.Surface is Surface and nurbsfit.SIDES == ("u0", "u1", "v0", "v1", "w0", "w1")
