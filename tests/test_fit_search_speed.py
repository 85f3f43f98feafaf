"""Speed-ups of the MEP: early stopping, multi-fidelity screening on a stratified subsample,
the default population (fit.search, hybrid_fit)."""

from __future__ import annotations

import numpy as np
import pytest

from nurbsfit.errors import InputError
from nurbsfit.fit._gradients import clamped_knots
from nurbsfit.fit.hybrid import hybrid_fit
from nurbsfit.fit.lsq import LeastSquaresProblem
from nurbsfit.fit.objectives import objective_values, scan_lambda, scan_problem
from nurbsfit.fit.search import default_population, erasmus, stratified_subsample


def _flat(g):
    return 1.0, True, {}


def _bowl(g):
    """Φ with a unique minimum: degrees 2, 3 knots, knot genes 0.3."""
    b = np.concatenate(g.betas)
    return float((g.degrees[0] - 2) ** 2 + (len(b) - 3) ** 2 + np.sum((b - 0.3) ** 2)), True, {}


def test_early_stopping_stops_after_patience_flat_generations():
    res = erasmus(_flat, degree_range=(1, 3), knot_range=(1, 4), population=10, generations=100, patience=7,
                  seed=0)
    assert res.stop_reason == "stalled"
    assert res.generations_run == 7  # generation 0 sets the reference, 1..7 do not improve on it
    assert len(res.history["best_phi"]) == 8
    full = erasmus(_flat, degree_range=(1, 3), knot_range=(1, 4), population=10, generations=12, seed=0)
    assert full.stop_reason == "generations" and full.generations_run == 12


def test_early_stopping_only_where_the_best_is_flat_for_patience_generations():
    kw = dict(degree_range=(1, 3), knot_range=(1, 5), population=12, generations=200, seed=4)
    patience, tol = 6, 1e-4
    res = erasmus(_bowl, patience=patience, stop_tol=tol, **kw)
    best = np.array(res.history["best_phi"])
    g = res.generations_run
    assert res.stop_reason == "stalled" and g < 200
    # the last `patience` generations gained at most tol (relative) on the reference ...
    ref = best[g - patience]
    assert ref - best[g] <= tol * abs(ref)
    # ... and every earlier window of that length gained more, else it would have stopped there
    last_gain = 0
    for k in range(1, g - patience + 1):
        if best[last_gain] - best[k] > tol * abs(best[last_gain]):
            last_gain = k
        assert k - last_gain < patience
    # the run is the same as without early stopping up to where it stopped (same draws)
    full = erasmus(_bowl, generations=g, **{k: v for k, v in kw.items() if k != "generations"})
    np.testing.assert_array_equal(full.history["best_phi"], best)


def test_bad_patience():
    with pytest.raises(InputError, match="patience"):
        erasmus(_flat, population=4, generations=2, patience=0)


def test_stratified_subsample_covers_every_cell_and_is_seeded():
    rng = np.random.default_rng(1)
    # a non-uniform density: a dense corner and a sparse rest, with holes
    uv = np.r_[rng.random((6000, 2)) * 0.3, rng.random((3000, 2))]
    uv = uv[~((uv[:, 0] > 0.6) & (uv[:, 0] < 0.8) & (uv[:, 1] > 0.5))]
    n = 1000
    idx = stratified_subsample(uv, n, seed=5)
    assert np.all(np.diff(idx) > 0) and idx.min() >= 0 and idx.max() < len(uv)
    for g in (4, 10, int(np.sqrt(n // 4))):  # every non-empty cell of a grid has points (the sampler's own grid too)
        cell = lambda x: np.minimum((x * g).astype(int), g - 1) @ np.array([g, 1])  # noqa: E731
        assert set(cell(uv)) == set(cell(uv[idx])), g
    assert 0.9 * n <= len(idx) <= n + int(np.sqrt(n // 4)) ** 2
    # proportional: the dense corner keeps its share of the points
    corner = lambda x: np.mean((x[:, 0] < 0.3) & (x[:, 1] < 0.3))  # noqa: E731
    assert abs(corner(uv[idx]) - corner(uv)) < 0.02
    np.testing.assert_array_equal(idx, stratified_subsample(uv, n, seed=5))
    assert not np.array_equal(idx, stratified_subsample(uv, n, seed=6))
    np.testing.assert_array_equal(stratified_subsample(uv, len(uv) + 5), np.arange(len(uv)))


def _problem(n=1500, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.random((n, 2))
    z = np.exp(-((uv[:, 0] - 0.25) / 0.1) ** 2) * np.cos(2 * uv[:, 1]) + 0.002 * rng.standard_normal(n)
    return LeastSquaresProblem(np.c_[uv[:, 0] * 3, uv[:, 1] * 2, z], uv)


KW = dict(degree_range=(2, 3), knot_range=(1, 6), population=16, generations=12, quiet=True, refine=False,
          correction=False, screen_points=300, patience=4)


def test_multi_fidelity_result_is_a_full_data_value_and_jobs_independent():
    prob = _problem()
    a = hybrid_fit(prob, jobs=1, seed=2, **KW)
    st = a.stages[0].as_dict()
    assert 300 <= st["screen_points"] < 400 and 0 < st["full_evaluations"] < st["evaluations"]
    # the MEP's Φ is the full-data objective of its genotype: a direct solve on every point
    g = st["genotype"]
    p, q = g["degrees"]
    sprob = scan_problem(prob)
    sol = sprob.solve((p, q), (clamped_knots(p, g["interior_knots"][0]), clamped_knots(q, g["interior_knots"][1])),
                      smoothing=scan_lambda(prob.n_points))
    ft, ph = objective_values("scan", f=sol.f, f_tilde_paper=sol.f_tilde, phi_paper=sol.phi, n_points=prob.n_points,
                              l_max=prob.l_max, degrees=sol.degrees, interior=sol.interior_knots)
    assert st["phi"] == pytest.approx(ph, rel=1e-9)
    assert a.history["mep"]["best_phi"][-1] == pytest.approx(ph, rel=1e-9)
    # the same seed gives the same search with 2 worker processes
    b = hybrid_fit(prob, jobs=2, seed=2, **KW)
    assert b.stages[0].extra["genotype"] == st["genotype"]
    assert b.history["mep"] == a.history["mep"]


def test_erasmus_best_is_never_a_screening_value():
    def screen(g):  # biased low (an optimistic estimate) and with another optimum
        phi, feas, info = _bowl(g)
        return phi - 5.0 + 0.5 * abs(len(g.betas[0]) - 1), feas, info

    res = erasmus(_bowl, screen_fitness=screen, elite_fraction=0.25, degree_range=(1, 3), knot_range=(1, 5),
                  population=12, generations=15, seed=3)
    assert res.phi == _bowl(res.best)[0]
    assert all(b >= 0 for b in res.history["best_phi"])  # every best is a full value (the screen goes below 0)
    assert 0 < res.full_evaluations < res.evaluations


def test_default_population_follows_the_species_space():
    assert default_population((2, 6), (1, 22)) == 200  # a few-thousand-point scan: Table 3's size
    small = default_population(((3, 3), (3, 3)), (1, 4))
    assert small == 40  # clipped at the lower bound
    assert default_population((2, 3), (1, 8)) == 4 * (2 + 2 + 8 + 8)
