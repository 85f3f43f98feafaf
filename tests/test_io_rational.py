"""Rationality survives the file formats: a spline written with weights is read back with
weights, even when every weight is 1 (docs/format.md); one written without stays polynomial."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nurbsfit.io import read_gismo, write_gismo
from nurbsfit.spline import (Curve, MultiPatch, Surface, Volume, from_dict, read_nurbsfit, uniform_knots,
                             write_nurbsfit)


def _spline(k, weights, seed=0):
    rng = np.random.default_rng(seed)
    degrees = (2, 3, 1)[:k]
    knots = tuple(uniform_knots(p, r) for p, r in zip(degrees, (1, 2, 0)))
    n = tuple(t.size - p - 1 for t, p in zip(knots, degrees))
    w = {"none": None, "ones": np.ones(n), "random": rng.uniform(0.5, 2.0, n)}[weights]
    return {1: Curve, 2: Surface, 3: Volume}[k](knots, degrees, rng.normal(size=n + (3,)), w)


def _same(a, b):
    assert type(a) is type(b) and a.rational == b.rational and a.degrees == b.degrees
    for ta, tb in zip(a.knots, b.knots):
        np.testing.assert_array_equal(ta, tb)
    np.testing.assert_array_equal(a.control_points, b.control_points)
    if a.rational:
        np.testing.assert_array_equal(a.weights, b.weights)
    else:
        assert b.weights is None


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("weights", ["none", "ones", "random"])
def test_json_round_trip_keeps_rationality(tmp_path, k, weights):
    s = _spline(k, weights)
    assert s.rational == (weights != "none")
    path = write_nurbsfit(s, tmp_path / "s.json")
    assert ("weights" in json.loads(path.read_text())) == s.rational
    _same(s, read_nurbsfit(path))
    _same(s, from_dict(s.to_dict()))


def test_json_multipatch_keeps_rationality_per_patch(tmp_path):
    mp = MultiPatch((_spline(2, "none"), _spline(2, "ones", 1), _spline(2, "random", 2)))
    back = read_nurbsfit(write_nurbsfit(mp, tmp_path / "mp.json"))
    assert [p.rational for p in back.patches] == [False, True, True]
    for a, b in zip(mp.patches, back.patches):
        _same(a, b)


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("weights", ["none", "ones", "random"])
def test_gismo_xml_round_trip_keeps_rationality(tmp_path, k, weights):
    s = _spline(k, weights)
    path = write_gismo(s, tmp_path / "s.xml")
    text = path.read_text()
    assert ("Nurbs" in text) == s.rational and ("<weights>" in text) == s.rational
    _same(s, read_gismo(path))


def test_rational_all_ones_evaluates_like_polynomial_and_operations_keep_it_rational():
    s1, s0 = _spline(2, "ones"), _spline(2, "none")
    x = np.random.default_rng(4).random((50, 2))
    np.testing.assert_allclose(s1.evaluate(x), s0.evaluate(x), rtol=0, atol=1e-14)
    for op in (lambda s: s.insert_knot("u", 0.3), lambda s: s.elevate_degree("v"),
               lambda s: s.boundary("v1"), lambda s: s.with_control_points(s.control_points + 1.0)):
        assert op(s1).rational and not op(s0).rational
    assert s0.to_rational().rational and not s1.with_weights(None).rational


def test_step_iges_keep_geometry_of_all_ones_rational_surface(tmp_path):
    """OpenCascade stores equal weights as a polynomial surface (docs/format.md): the geometry
    is kept exactly, the rationality is not."""
    pytest.importorskip("OCP", reason="OpenCascade (extra 'cad') is needed for STEP/IGES")
    from nurbsfit.io import read_iges, read_step, write_iges, write_step

    s = _spline(2, "ones")
    x = np.random.default_rng(5).random((50, 2))
    for write, read, name in ((write_step, read_step, "s.step"), (write_iges, read_iges, "s.igs")):
        (b,) = read(write(s, tmp_path / name))
        assert not b.rational
        np.testing.assert_allclose(b.evaluate(x), s.evaluate(x), atol=1e-12)
    w = _spline(2, "random")
    (b,) = read_step(write_step(w, tmp_path / "w.step"))
    assert b.rational
    np.testing.assert_allclose(b.weights, w.weights, rtol=1e-12)
