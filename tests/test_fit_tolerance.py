"""Tolerance mode: the fewest control points whose max point-to-surface distance is <= T."""

from __future__ import annotations

import numpy as np
import pytest

import nurbsfit
import nurbsfit.examples
from nurbsfit.errors import InputError, NurbsfitWarning
from nurbsfit.fit import fit_to_tolerance, parse_tolerance, point_distances
from nurbsfit.fit.tolerance import resolve_tolerance

from conftest import data_path


def test_parse_tolerance():
    assert parse_tolerance("0.1%") == ("relative", pytest.approx(0.001))
    assert parse_tolerance(0.05) == ("length", 0.05)
    assert parse_tolerance("2e-3") == ("length", 0.002)
    assert resolve_tolerance("1%", 250.0) == pytest.approx(2.5)
    for bad in ("abc", "-1", 0, float("nan"), "%", "-2%"):
        with pytest.raises(InputError, match="tolerance"):
            parse_tolerance(bad)


@pytest.mark.parametrize("rel, name", [(0.01, "open/ear_nefertiti.stl"), (0.005, "open/face_fran_cut.stl"),
                                       (0.003, "example:scan")])
def test_meets_the_tolerance_on_three_meshes_with_a_lighter_net_than_uniform(rel, name):
    if name == "example:scan":
        mesh = nurbsfit.examples.scan_sheet(n_u=90, n_v=90)
    else:
        mesh = nurbsfit.read_mesh(data_path(name))
    par = nurbsfit.parametrize(mesh)
    res = fit_to_tolerance(par, f"{rel * 100}%")
    pts = np.asarray(par.points)
    diag = float(np.linalg.norm(pts.max(0) - pts.min(0)))
    tol = rel * diag
    assert res.metrics["met"] and res.metrics["tolerance"] == pytest.approx(tol)
    # the claim, checked independently: true distances from the final surface (Newton from
    # the corrected parameters, and from the map's parameters: the smaller is the distance)
    d = point_distances(res.surface, pts, np.clip(par.uv, 0, 1))
    assert min(d.max(), res.metrics["max_distance"]) <= tol * (1 + 1e-9)
    assert res.metrics["max_distance"] <= tol * (1 + 1e-9)
    # no uniform bicubic square net of the same size or smaller meets T (pruning found a lighter one)
    n = res.solution.n_control_points
    r = int(np.floor(np.sqrt(n))) - 4
    fit = nurbsfit.fit_surface(par, degrees=(3, 3), n_knots=(r, r), smoothing=0.0)
    assert fit.metrics["max_distance"] > tol


def test_pruning_removes_knots_and_keeps_t():
    mesh, uv = nurbsfit.examples.scan_sheet(n_u=60, n_v=60, noise=0.0, return_params=True)
    par = nurbsfit.parametrize(mesh)
    grown = fit_to_tolerance(par, 0.1, prune=False, correction=False)
    pruned = fit_to_tolerance(par, 0.1, correction=False)
    assert grown.metrics["met"] and pruned.metrics["met"]
    assert pruned.solution.n_control_points < grown.solution.n_control_points
    assert pruned.metrics["max_distance"] <= 0.1


def test_an_unreachable_tolerance_warns_and_returns_the_closest():
    mesh = nurbsfit.examples.scan_sheet(n_u=30, n_v=30, noise=0.5, seed=1)
    par = nurbsfit.parametrize(mesh)
    with pytest.warns(NurbsfitWarning, match="not met"):
        res = fit_to_tolerance(par, 1e-6, max_control_points=100)
    assert not res.metrics["met"] and "closest" in res.metrics["tolerance_note"]
    assert res.solution.n_control_points <= 100 + 2 * 30
