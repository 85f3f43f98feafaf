"""hybrid_fit (MEP → DOP-I → DOP-II) and its outputs, on small synthetic data."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nurbsfit.errors import InputError
from nurbsfit.fit._gradients import clamped_knots
from nurbsfit.fit.hybrid import LSQFitness, hybrid_fit, write_hybrid_outputs
from nurbsfit.fit.lsq import LeastSquaresProblem
from nurbsfit.fit.search import Genotype


def _problem(n=600, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.random((n, 2))
    # a bump concentrated near u = 0.25: non-uniform knots pay off
    z = np.exp(-((uv[:, 0] - 0.25) / 0.08) ** 2) * np.cos(2 * uv[:, 1])
    P = np.c_[uv[:, 0] * 3, uv[:, 1] * 2, z]
    return LeastSquaresProblem(P, uv)


# these tests check the paper's formulation (Eq. 34); the scan objective: tests/test_fit_objective_scan.py
SMALL = dict(degree_range=(2, 3), knot_range=(2, 5), population=16, generations=4, quiet=True, objective="paper")


@pytest.fixture(scope="module")
def result():
    return hybrid_fit(_problem(), seed=3, jobs=1, dop_max_iter=25, **SMALL)


def test_stages_and_monotone_f_tilde(result):
    names = [s["name"] for s in result.stages]
    assert names == ["MEP", "DOP-I", "DOP-II"]
    ft = [s["f_tilde"] for s in result.stages]
    assert ft[1] <= ft[0] and ft[2] <= ft[1]
    for a, b in zip(result.stages[1:], result.stages[:-1]):
        np.testing.assert_allclose(a["merit"], a["f_tilde"] / b["f_tilde"], rtol=1e-12)
    for s in result.stages:
        for k in ("phi", "rms_distance", "max_distance", "seconds", "evaluations"):
            assert np.isfinite(s[k])
        assert s["max_distance"] >= s["rms_distance"] > 0
    # Φ = f̃^(1/(r1+r2)) (Eq. 34)
    s = result.stages[-1]
    np.testing.assert_allclose(s["phi"], s["f_tilde"] ** (1.0 / sum(s["n_interior_knots"])), rtol=1e-12)
    assert result.evaluations == sum(s["evaluations"] for s in result.stages)


def test_final_solution_is_the_least_squares_core_at_the_result(result):
    sol = result.solution
    prob = _problem()
    again = prob.solve(sol.degrees, sol.knots, weights=sol.weights)
    np.testing.assert_allclose(again.f_tilde, result.stages[-1]["f_tilde"], rtol=1e-12)
    assert sol.weights is None or (sol.weights.min() >= 1.0 and sol.weights.max() <= 10.0)


def test_mep_best_is_the_best_phi_seen(result):
    h = result.history["mep"]
    assert len(h["best_phi"]) == SMALL["generations"] + 1
    np.testing.assert_allclose(result.stages[0]["phi"], h["best_phi"][-1], rtol=1e-12)
    assert np.all(np.diff(h["best_phi"]) <= 0)


def test_same_seed_same_surface_any_jobs():
    prob = _problem(n=400, seed=1)
    kw = dict(SMALL, refine=False, seed=9)
    a = hybrid_fit(prob, jobs=1, **kw)
    b = hybrid_fit(prob, jobs=2, **kw)
    np.testing.assert_array_equal(a.solution.control_points, b.solution.control_points)
    for ka, kb in zip(a.solution.knots, b.solution.knots):
        np.testing.assert_array_equal(ka, kb)
    assert a.history == b.history


def test_fixed_degrees_and_knots_skip_the_search():
    prob = _problem(n=400, seed=2)
    res = hybrid_fit(prob, degrees=(3, 2), knots=(4, 3), refine=False, quiet=True, objective="paper")
    assert [s["name"] for s in res.stages] == ["fixed"]
    ref = prob.solve((3, 2), (clamped_knots(3, np.arange(1, 5) / 5), clamped_knots(2, np.arange(1, 4) / 4)))
    np.testing.assert_allclose(res.solution.control_points, ref.control_points, rtol=1e-12)


def test_fitness_reports_violation_for_empty_spans():
    prob = _problem(n=300)
    fit = LSQFitness(prob)
    # 5 knots crowded into [0.5, 0.5+ε]: empty spans
    g = Genotype((2, 2), (np.array([0.5, 0.001, 0.001, 0.5]), np.array([0.5])))
    phi, ok, info = fit(g)
    assert not ok and info["violation"] >= 1
    g2 = Genotype((2, 2), (np.full(3, 0.5), np.full(2, 0.5)))
    phi2, ok2, info2 = fit(g2)
    sol = prob.solve((2, 2), (clamped_knots(2, [0.25, 0.5, 0.75]), clamped_knots(2, [1 / 3, 2 / 3])))
    assert ok2
    np.testing.assert_allclose(phi2, sol.phi, rtol=1e-12)


def test_write_outputs(tmp_path, result):
    paths = write_hybrid_outputs(result, tmp_path)
    assert (tmp_path / "convergence.png").stat().st_size > 1000
    h = json.loads((tmp_path / "history.json").read_text())
    assert h["mep"]["best_phi"] == result.history["mep"]["best_phi"]
    assert h["dop1"] == pytest.approx(result.history["dop1"])
    assert [s["name"] for s in h["stages"]] == ["MEP", "DOP-I", "DOP-II"]
    assert len(paths) == 2
    assert not list(tmp_path.glob(".*tmp*"))


def test_bad_knots_override():
    with pytest.raises(InputError, match="one entry per direction"):
        hybrid_fit(_problem(n=200), degrees=(2, 2), knots=(1, 2, 3), quiet=True)


def test_mep_profile_accounts_for_every_evaluation(result):
    mep = result.stages[0]
    prof = mep["profile"]
    assert sum(v["evaluations"] for v in prof.values()) == mep["evaluations"]
    assert set(int(k) for k in prof) <= {2, 3}                      # SMALL's degree range
    assert all(v["seconds"] > 0 for v in prof.values())
    # mean control points of a degree bin lie within what the bounds allow: (r + p + 1)² with r in [2, 5]
    for k, v in prof.items():
        assert (2 + 1 + 1) ** 2 <= v["mean_n_cp"] <= (5 + int(k) + 1) ** 2


def test_screened_fitness_skips_only_individuals_with_empty_spans():
    rng = np.random.default_rng(5)
    uv = rng.random((400, 2)) ** 6          # sparse near u, v = 1
    prob = LeastSquaresProblem(np.column_stack([uv, np.sin(uv[:, 0])]), uv)
    screened, full = LSQFitness(prob, screen=True), LSQFitness(prob, screen=False)
    kinds = set()
    for r in (2, 6, 40, 80):
        g = Genotype((2, 3), (np.full(r, 0.5), np.full(r, 0.5)))
        a, b = screened(g), full(g)
        assert a[1] == b[1]                                   # same feasibility
        if a[1]:
            assert a[0] == b[0] and not a[2].get("screened")  # same Φ, solved
        else:
            assert a[0] == float("inf") and a[2]["screened"]
            assert a[2]["violation"] == b[2]["violation"]     # the number of empty spans
        kinds.add(a[1])
    assert kinds == {True, False}


def test_uniform_smoothing_keeps_one_lambda_through_every_stage():
    prob = _problem()
    res = hybrid_fit(prob, seed=1, jobs=1, dop_max_iter=15, smoothing="uniform", **SMALL)
    lams = [s["lambda"] for s in res.stages]
    p, q = res.stages[0]["degrees"]
    expected = prob.uniform_lambda((p, q), res.stages[0]["n_interior_knots"])
    np.testing.assert_allclose(lams, expected, rtol=1e-12)
    ft = [s["f_tilde"] for s in res.stages]
    assert ft[0] >= ft[1] >= ft[2]
