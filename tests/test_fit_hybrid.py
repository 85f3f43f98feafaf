"""hybrid_fit (MEP → DOP-I → DOP-II): its FitResult / StageRecords and outputs, on small synthetic data."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nurbsfit.errors import InputError
from nurbsfit.spline import clamped_knots
from nurbsfit.fit.hybrid import LSQFitness, hybrid_fit
from nurbsfit.fit.lsq import FitResult, LeastSquaresProblem, StageRecord
from nurbsfit.fit.search import Genotype
from nurbsfit.pipeline.surface import write_hybrid_outputs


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


def test_stages_are_records_with_consistent_numbers(result):
    assert isinstance(result, FitResult) and result.seed == 3
    assert all(isinstance(s, StageRecord) for s in result.stages)
    assert [s.name for s in result.stages] == ["MEP", "DOP-I", "DOP-II"]
    for a, b in zip(result.stages[1:], result.stages[:-1]):
        np.testing.assert_allclose(a.merit, a.f_tilde / b.f_tilde, rtol=1e-12)
    for s in result.stages:
        for k in ("phi", "rms_distance", "max_distance", "seconds", "evaluations"):
            assert np.isfinite(getattr(s, k))
        assert s.max_distance >= s.rms_distance > 0
    # Φ = f̃^(1/(r1+r2)) (Eq. 34)
    s = result.stages[-1]
    np.testing.assert_allclose(s.phi, s.f_tilde ** (1.0 / sum(s.n_interior_knots)), rtol=1e-12)
    assert result.evaluations == sum(s.evaluations for s in result.stages)
    assert result.metrics["f_tilde"] == s.f_tilde and result.metrics["rms_distance"] == s.rms_distance
    # the JSON form keeps the keys of history.json / summary.json
    d = s.as_dict()
    assert {"name", "degrees", "n_interior_knots", "n_control_points", "lambda", "f_tilde", "phi", "merit",
            "f_av", "seconds", "evaluations", "ok", "rms_distance", "max_distance", "iterations",
            "message"} <= set(d)
    assert d["lambda"] == s.lam and d["degrees"] == list(s.degrees)


def test_each_dop_stage_improves_on_its_own_start(result):
    """DOP-I moves the knots and DOP-II the weights to a strictly lower f̃ on the bump (where
    non-uniform knots and weights pay off): a merit (Eq. 45) clearly below 1, at a point that is
    not the start, so the keep-better guard of hybrid_fit is not what the numbers show."""
    mep, dop1, dop2 = result.stages
    assert dop1.merit < 0.99 and dop2.merit < 0.999
    h1, h2 = result.history["dop1"], result.history["dop2"]
    np.testing.assert_allclose(h1[0], mep.f_tilde, rtol=1e-8)        # DOP-I starts at the MEP's best
    np.testing.assert_allclose(min(h1), dop1.f_tilde, rtol=1e-8)     # and ends at its best iterate
    np.testing.assert_allclose(h2[0], dop1.f_tilde, rtol=1e-8)       # DOP-II starts where DOP-I ended
    np.testing.assert_allclose(min(h2), dop2.f_tilde, rtol=1e-8)
    w = result.solution.weights
    assert w is not None and np.ptp(w) > 1e-3                        # weights moved off the B-spline


def test_final_solution_is_the_least_squares_core_at_the_result(result):
    sol = result.solution
    prob = _problem()
    again = prob.solve(sol.degrees, sol.knots, weights=sol.weights)
    np.testing.assert_allclose(again.f_tilde, result.stages[-1].f_tilde, rtol=1e-12)
    assert sol.weights is None or (sol.weights.min() >= 1.0 and sol.weights.max() <= 10.0)


def test_mep_best_is_the_best_phi_seen(result):
    h = result.history["mep"]
    assert len(h["best_phi"]) == SMALL["generations"] + 1
    np.testing.assert_allclose(result.stages[0].phi, h["best_phi"][-1], rtol=1e-12)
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
    res = hybrid_fit(prob, degrees=(3, 2), n_knots=(4, 3), refine=False, quiet=True, objective="paper")
    assert [s.name for s in res.stages] == ["fixed"]
    ref = prob.solve((3, 2), (clamped_knots(3, np.arange(1, 5) / 5), clamped_knots(2, np.arange(1, 4) / 4)))
    np.testing.assert_allclose(res.solution.control_points, ref.control_points, rtol=1e-12)
    # explicit knot vectors (full or interior) start there
    tu, tv = clamped_knots(3, [0.2, 0.3, 0.7]), clamped_knots(2, [0.5])
    for kn in ((tu, tv), (tu[4:-4], tv[3:-3])):
        res2 = hybrid_fit(prob, degrees=(3, 2), knots=kn, refine=False, quiet=True)
        np.testing.assert_array_equal(res2.solution.knots[0], tu)
        np.testing.assert_array_equal(res2.solution.knots[1], tv)


def test_a_parametrization_is_accepted_and_fits_like_its_points():
    from nurbsfit.param import Parametrization

    prob = _problem(n=400, seed=2)
    par = Parametrization.from_points(prob.points, prob.uv)
    a = hybrid_fit(par, degrees=(3, 2), n_knots=(4, 3), refine=False, quiet=True)
    b = hybrid_fit(prob, degrees=(3, 2), n_knots=(4, 3), refine=False, quiet=True)
    np.testing.assert_allclose(a.solution.control_points, b.solution.control_points, rtol=1e-13)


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
    assert h["stages"][1]["f_tilde"] == result.stages[1].f_tilde
    assert len(paths) == 2
    assert not list(tmp_path.glob(".*tmp*"))


def test_bad_knots_override():
    prob = _problem(n=200)
    with pytest.raises(InputError, match="two counts") as e:
        hybrid_fit(prob, degrees=(2, 2), n_knots=(1, 2, 3), quiet=True)
    assert e.value.parameter == "n_knots"
    with pytest.raises(InputError, match="use n_knots") as e:           # counts passed as knot vectors
        hybrid_fit(prob, degrees=(2, 2), knots=(3, 4), quiet=True)
    assert e.value.parameter == "knots"
    with pytest.raises(InputError, match="at most one"):
        hybrid_fit(prob, degrees=(2, 2), knots=([0.5], [0.5]), n_knots=(1, 1), quiet=True)


def test_mep_profile_accounts_for_every_evaluation(result):
    mep = result.stages[0]
    prof = mep.extra["profile"]
    assert sum(v["evaluations"] for v in prof.values()) == mep.evaluations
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
    lams = [s.lam for s in res.stages]
    p, q = res.stages[0].degrees
    expected = prob.uniform_lambda((p, q), res.stages[0].n_interior_knots)
    np.testing.assert_allclose(lams, expected, rtol=1e-12)
    # the final f̃ is the least-squares core's at that fixed λ
    sol = res.solution
    again = prob.solve(sol.degrees, sol.knots, weights=sol.weights, smoothing=expected)
    np.testing.assert_allclose(again.f_tilde, res.stages[-1].f_tilde, rtol=1e-12)


# Regression values recorded from the code before issue 11 (commit db5e5cb, the paper's objective
# being the only one then): carpet_sheet(n=12, seed=0), population 40, 15 generations, seed 0,
# one job, 50 DOP iterations.  objective="paper" must reproduce them.
_RECORDED_PAPER_RUN = [
    ("MEP", [6, 1], [1, 1], 24, 0.24603252659919833, 0.49601665959844365, 0.0011748228086525833),
    ("DOP-I", [6, 1], [1, 1], 24, 0.18523074563968833, 0.43038441612085393, 1.475867396309562e-10),
    ("DOP-II", [6, 1], [1, 1], 24, 0.17811595030020536, 0.422037854108142, 1.5448957691254295e-10),
]


def test_paper_objective_reproduces_the_recorded_run():
    from nurbsfit.examples import carpet_sheet
    from nurbsfit.param import parametrize

    par = parametrize(carpet_sheet(n=12, seed=0))
    prob = LeastSquaresProblem(par.mesh.vertices, np.clip(par.uv, 0, 1), faces=par.mesh.faces)
    res = hybrid_fit(prob, population=40, generations=15, seed=0, jobs=1, quiet=True, dop_max_iter=50,
                     objective="paper")
    got = [(s.name, list(s.degrees), list(s.n_interior_knots), s.n_control_points, s.f_tilde, s.phi, s.lam)
           for s in res.stages]
    assert [g[:4] for g in got] == [r[:4] for r in _RECORDED_PAPER_RUN]
    for g, r in zip(got, _RECORDED_PAPER_RUN):
        assert g[4:] == pytest.approx(r[4:], rel=1e-6)
    assert float(np.sum(res.surface.control_points)) == pytest.approx(26.321339835478405, rel=1e-6)
    assert float(np.sum(res.surface.weights)) == pytest.approx(28.167394663133308, rel=1e-6)
