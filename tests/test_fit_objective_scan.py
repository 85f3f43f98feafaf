"""The scan objective of :mod:`nurbsfit.fit.objectives` (issue 11, item 1): scale-free and size-free,
and what each of its terms does to the search."""

from __future__ import annotations

import numpy as np
import pytest

from nurbsfit.errors import InputError
from nurbsfit.examples import carpet_sheet
from nurbsfit.fit import objectives as O
from nurbsfit.fit.hybrid import LSQFitness, hybrid_fit
from nurbsfit.fit.lsq import LeastSquaresProblem, resolve_knots
from nurbsfit.fit.search import Genotype


def _subdivide(points, uv, faces):
    """Midpoint subdivision (every triangle into 4), the new vertices' uv the edge midpoints'."""
    F = np.asarray(faces)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    inv = inv.ravel()
    n = len(points)
    P = np.vstack([points, 0.5 * (points[uniq[:, 0]] + points[uniq[:, 1]])])
    U = np.vstack([uv, 0.5 * (uv[uniq[:, 0]] + uv[uniq[:, 1]])])
    m = len(F)
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = n + inv[:m], n + inv[m:2 * m], n + inv[2 * m:]
    F2 = np.vstack([np.c_[a, ab, ca], np.c_[ab, b, bc], np.c_[ca, bc, c], np.c_[ab, bc, ca]])
    return P, U, F2


def _scan(seed=0, n=28, noise=2e-3):
    mesh, uv = carpet_sheet(n, seed, return_params=True)
    P = np.array(mesh.vertices, dtype=float)
    P[:, 2] += noise * np.random.default_rng(seed).standard_normal(len(P))
    return P, np.array(uv), np.array(mesh.faces)


def _grid_best(prob, degrees=range(2, 6), knots=range(1, 13)):
    """argmin of Φ_s over square species with uniform knots (the objective alone, no GA noise)."""
    N = prob.n_points
    best = None
    for p in degrees:
        for r in knots:
            s = prob.solve((p, p), resolve_knots((r, r), (p, p)), smoothing=O.scan_lambda(N), check=False)
            if not s.ok:
                continue
            _, ph = O.objective_values("scan", f=s.f, f_tilde_paper=s.f_tilde, phi_paper=s.phi, n_points=N,
                                       l_max=prob.l_max, degrees=(p, p), interior=(r, r))
            if best is None or ph < best[0]:
                best = (ph, p, r)
    return best


def test_four_times_the_points_same_species():
    P, U, F = _scan()
    P4, U4, F4 = _subdivide(P, U, F)
    assert len(P4) > 3.8 * len(P)
    a = _grid_best(LeastSquaresProblem(P, U, k_max="length"))
    b = _grid_best(LeastSquaresProblem(P4, U4, k_max="length"))
    n_cp = lambda t: (t[1] + t[2] + 1) ** 2  # noqa: E731
    assert abs(b[1] - a[1]) <= 0.2 * a[1] + 1e-9 and abs(b[2] - a[2]) <= max(1, 0.2 * a[2]), (a, b)
    assert abs(n_cp(b) - n_cp(a)) <= 0.2 * n_cp(a), (a, b)


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_unit_of_length_changes_nothing(scale):
    P, U, F = _scan(n=18)
    kw = dict(population=16, generations=4, knot_range=(1, 6), jobs=1, seed=2, quiet=True, dop_max_iter=10)
    a = hybrid_fit(LeastSquaresProblem(P, U, faces=F), **kw)
    b = hybrid_fit(LeastSquaresProblem(P * scale, U, faces=F), **kw)
    sa_, sb_ = [st.as_dict() for st in a.stages], [st.as_dict() for st in b.stages]
    assert [st["name"] for st in sa_] == ["MEP", "DOP-I", "DOP-II", "correction"]
    c = sa_[-1]
    assert c["rounds"][-1]["rms_param"] < c["rounds"][0]["rms_param"]  # the correction lowered the residuals
    for sa, sb in zip(sa_, sb_):
        assert sa["degrees"] == sb["degrees"] and sa["n_interior_knots"] == sb["n_interior_knots"]
        np.testing.assert_allclose(sb["f_tilde"], sa["f_tilde"], rtol=1e-6)
        np.testing.assert_allclose(sb["rms_distance"], scale * sa["rms_distance"], rtol=1e-6)


def test_data_term_is_the_mean_dimensionless_residual():
    P, U, F = _scan(n=14)
    prob = LeastSquaresProblem(P, U, k_max="length")
    kn = resolve_knots((3, 3), (3, 3))
    s = prob.solve((3, 3), kn, smoothing=0.0, residual="exact")
    surf = s.surface()
    res = surf.evaluate(U) - P
    ft = O.scan_f_tilde(s.f, prob.n_points, prob.l_max)
    np.testing.assert_allclose(ft, np.mean(np.sum(res * res, axis=1)) / prob.l_max ** 2, rtol=1e-9)
    # the parsimony factor: n_CP^β
    np.testing.assert_allclose(O.scan_phi(ft, (3, 3), (3, 3)), ft * 49 ** O.SCAN_PARSIMONY, rtol=1e-12)


def test_parsimony_term_lets_the_smaller_net_win_at_equal_error():
    # data on an exact bicubic polynomial patch (no knots needed) plus small noise:
    # every net has (nearly) the same error; the parsimony factor picks the smallest
    rng = np.random.default_rng(4)
    U = rng.random((1500, 2))
    z = (U[:, 0] ** 3 - 0.5 * U[:, 1] ** 2 + U[:, 0] * U[:, 1])
    P = np.c_[U, z + 1e-3 * rng.standard_normal(len(U))]
    prob = LeastSquaresProblem(P, U, k_max="length")
    best = _grid_best(prob, degrees=[3], knots=range(1, 9))
    assert best[2] == 1
    # without it (β = 0) a larger net wins: its error is a hair smaller (it fits more noise)
    N = prob.n_points
    ft = {r: O.scan_f_tilde(prob.solve((3, 3), resolve_knots((r, r), (3, 3)), smoothing=O.scan_lambda(N)).f, N,
                            prob.l_max) for r in range(1, 9)}
    assert min(ft, key=ft.get) > 1
    assert max(ft.values()) / min(ft.values()) < 1.05  # "equal error"


def test_smoothing_term_cannot_be_switched_off_by_the_knots():
    P, U, F = _scan(n=20)
    prob = LeastSquaresProblem(P, U, k_max="length")
    N = prob.n_points
    fit = LSQFitness(O.scan_problem(prob), O.scan_lambda(N), objective="scan")
    # a span squeezed at the clamped end: Eq. 30's λ collapses, the scan objective's does not
    g_uni = Genotype((3, 3), (np.full(4, 0.5), np.full(4, 0.5)))
    g_sq = Genotype((3, 3), (np.r_[0.002, np.full(3, 0.5)], np.full(4, 0.5)))
    lam_paper = [prob.solve((3, 3), (np.r_[[0.0] * 4, g.interior_knots()[0], [1.0] * 4],
                                     np.r_[[0.0] * 4, g.interior_knots()[1], [1.0] * 4])).lam for g in (g_uni, g_sq)]
    assert lam_paper[1] < 0.1 * lam_paper[0]
    # with λ = λ̂ N the smoothing stays: on noisy data it lowers the thin-plate energy of the fit
    kn = resolve_knots((10, 10), (3, 3))
    on = prob.solve((3, 3), kn, smoothing=O.scan_lambda(N))
    off = prob.solve((3, 3), kn, smoothing=0.0)
    assert on.energy < off.energy
    phi, ok, info = fit(g_uni)
    assert ok and np.isfinite(phi)


def test_defaults_are_cad_grade():
    d = O.search_defaults("scan", 5000)
    assert d["degree_range"] == (2, 6)
    hi = d["knot_range"][1]
    assert 5000 / (hi + 3) ** 2 >= 8 > 5000 / (hi + 4) ** 2
    assert O.search_defaults("paper", 5000) == {"degree_range": (1, 6), "knot_range": (1, 38)}
    with pytest.raises(InputError, match="objective"):
        O.check_objective("fast")


def test_paper_objective_reproduces_the_paper_formulation():
    P, U, F = _scan(n=16)
    prob = LeastSquaresProblem(P, U, faces=F)
    kw = dict(population=12, generations=3, degree_range=(1, 4), jobs=1, seed=5, quiet=True, refine=False)
    res = hybrid_fit(prob, objective="paper", **kw)
    sol = res.solution
    again = prob.solve(sol.degrees, sol.knots, smoothing="paper")
    np.testing.assert_allclose(res.stages[0].f_tilde, again.f_tilde, rtol=1e-12)
    np.testing.assert_allclose(res.stages[0].phi, again.f_tilde ** (1 / sum(sol.interior_knots)), rtol=1e-12)


def test_smoothness_summary():
    P, U, F = _scan(n=14)
    prob = LeastSquaresProblem(P, U, k_max="length")
    s = prob.solve((3, 2), resolve_knots(([0.3, 0.3, 0.6], [0.5]), (3, 2)), smoothing=0.0)
    out = O.smoothness(s.surface(), s.energy, prob.l_max)
    assert out["degrees"] == [3, 2] and out["continuity"] == [1, 1]
    np.testing.assert_allclose(out["thin_plate_energy_rel"], s.energy / prob.l_max ** 2)


def _bump(n, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.random((n, 2))
    z = np.exp(-((uv[:, 0] - 0.3) / 0.15) ** 2) * np.cos(2 * uv[:, 1]) + 1e-3 * rng.standard_normal(n)
    return LeastSquaresProblem(np.c_[uv[:, 0] * 3, uv[:, 1] * 2, z], uv)


def test_work_subsample_keeps_the_result_and_reports_on_all_points():
    """hybrid_fit(work_points=n): the DOP runs on a stratified subsample, yet every stage is a solve
    on all points (the least-squares core at the stage's knots and weights reproduces it) and the
    final f̃_s is within 2 % of the fit on all points."""
    from nurbsfit.spline import clamped_knots

    prob = _bump(3000)
    # at the search's λ throughout (the roughness cap re-chooses λ per fit: checked at the end)
    kw = dict(degrees=(3, 3), n_knots=(4, 3), quiet=True, dop_max_iter=40, correction=False, jobs=1,
              roughness_cap=False)
    full = hybrid_fit(prob, work_points=0, **kw)
    sub = hybrid_fit(prob, work_points=1200, **kw)
    sol = sub.solution
    lam = O.scan_lambda(prob.n_points)
    ref = O.scan_problem(prob).solve(sol.degrees, sol.knots, weights=sol.weights, smoothing=lam)
    np.testing.assert_allclose(sol.control_points, ref.control_points, rtol=1e-9, atol=1e-12)
    assert sub.stages[-1].f_tilde == pytest.approx(O.scan_f_tilde(ref.f, prob.n_points, prob.l_max), rel=1e-9)
    assert sub.stages[-1].f_tilde <= sub.stages[0].f_tilde          # the guard: never worse than the start
    assert sub.stages[-1].f_tilde <= 1.02 * full.stages[-1].f_tilde
    # with the roughness cap: still a solve on all points, at the λ the cap chose
    capped = hybrid_fit(prob, work_points=1200, **{**kw, "roughness_cap": True})
    sol = capped.solution
    ref = O.scan_problem(prob).solve(sol.degrees, sol.knots, weights=sol.weights, smoothing=sol.lam)
    np.testing.assert_allclose(sol.control_points, ref.control_points, rtol=1e-9, atol=1e-12)
    with pytest.raises(InputError, match="work_points"):
        hybrid_fit(prob, work_points=-1, **kw)


def test_same_seed_same_surface_any_jobs_with_work_subsample():
    """The subsampled search (work_points, screen_points) is seeded: same seed → same result for any jobs."""
    prob = _bump(2500, seed=1)
    kw = dict(degree_range=(2, 3), knot_range=(1, 4), population=12, generations=3, quiet=True, seed=5,
              work_points=1500, screen_points=700, dop_max_iter=5, correction=False)
    a, b = hybrid_fit(prob, jobs=1, **kw), hybrid_fit(prob, jobs=2, **kw)
    np.testing.assert_array_equal(a.solution.control_points, b.solution.control_points)
    assert a.history == b.history
    assert a.stages[0].extra["work_points"] > 0


@pytest.mark.parametrize("seed", [0, 1])
def test_whole_search_four_times_the_points_same_result(seed):
    """The whole hybrid search (MEP, DOP, correction) on a scan and on its 4× subdivision picks the
    same degrees and knot counts within 20 % (issue 11, item 1), for more than one seed."""
    P, U, F = _scan(n=20)
    P4, U4, F4 = _subdivide(P, U, F)
    out = []
    for p_, u_, f_ in ((P, U, F), (P4, U4, F4)):
        r = hybrid_fit(LeastSquaresProblem(p_, u_, faces=f_), jobs=1, seed=seed, quiet=True, dop_max_iter=30)
        s = r.surface
        out.append((s.degrees, tuple(len(k) - 2 * (d + 1) for k, d in zip(s.knots, s.degrees))))
    (da, ra), (db, rb) = out
    for j in (0, 1):
        assert abs(db[j] - da[j]) <= 0.2 * da[j], out
        assert abs(rb[j] - ra[j]) <= max(1, 0.2 * ra[j]), out


def test_seeded_search_is_never_worse_than_the_best_uniform_species():
    """species_sweep seeds the MEP: its Φ_s is at most that of the best uniform-knot species, and the
    sweep's best is the grid minimum over the square species it visits."""
    from nurbsfit.fit.search import species_sweep

    P, U, F = _scan(n=22, seed=3)
    prob = O.scan_problem(LeastSquaresProblem(P, U, faces=F))
    fit = LSQFitness(prob, O.scan_lambda(prob.n_points), objective="scan")
    seeds, n_eval = species_sweep(fit, (2, 5), (0, 6), keep=4)
    assert 0 < len(seeds) <= 4 and n_eval > 20
    phis = [fit(g)[0] for g in seeds]
    assert phis == sorted(phis)
    for p in range(2, 6):  # the coordinate search ends no worse than every square species
        for r in (0, 1, 2, 3, 6):
            g = Genotype((p, p), (np.full(r, 0.5), np.full(r, 0.5)))
            ph, ok, _ = fit(g)
            if ok:
                assert phis[0] <= ph * (1 + 1e-12)
    res = hybrid_fit(prob, degree_range=(2, 5), knot_range=(0, 6), jobs=1, seed=0, quiet=True, refine=False,
                     correction=False, generations=3)
    assert res.stages[0].phi <= phis[0] * (1 + 1e-9)
    assert res.stages[0].as_dict()["sweep"]["evaluations"] > 20


def test_roughness_cap_gives_the_most_accurate_fit_no_rougher_than_plain_least_squares():
    """The default refinement (roughness cap): the final fit's thin-plate energy is at most that of
    uniform-knot λ = 0 least squares of its net on the mapped uv, and on it (within the rule's
    tolerance): half the smoothing at the same knots, weights and parameters fits closer but is
    rougher than the cap; without the cap λ stays λ̂ N throughout."""
    from nurbsfit.spline import clamped_knots

    # a narrow bump on a small net: the knots move to it and buy accuracy with roughness (as on
    # femur4_patch0's 24-CP net), so the cap binds
    rng = np.random.default_rng(0)
    uv = rng.random((1200, 2))
    z = np.exp(-((uv[:, 0] - 0.3) / 0.06) ** 2) * np.cos(2 * uv[:, 1]) + 1e-3 * rng.standard_normal(1200)
    prob = LeastSquaresProblem(np.c_[uv[:, 0] * 3, uv[:, 1] * 2, z], uv)
    kw = dict(degrees=(3, 3), n_knots=(3, 2), quiet=True, dop_max_iter=25, jobs=1)
    res = hybrid_fit(prob, **kw)
    sol = res.solution
    uni = (clamped_knots(3, np.arange(1, 4) / 4.0), clamped_knots(3, np.arange(1, 3) / 3.0))
    j_cap = O.scan_problem(prob).solve((3, 3), uni, smoothing=0.0).energy
    assert sol.energy <= j_cap * (1 + 1e-9)
    cap = res.stages[2].extra["roughness_cap"]
    assert cap["energy_cap"] == pytest.approx(j_cap, rel=1e-12)
    final = LeastSquaresProblem(prob.points, prob.uv if res.uv is None else res.uv)
    lam_lo = cap["lambda_bounds"][0]
    assert sol.lam > 10 * lam_lo                                        # the cap binds here
    from nurbsfit.fit.refine import CAP_RTOL

    assert sol.energy >= (1 - CAP_RTOL) * j_cap                         # on the cap, within its tolerance
    rougher = final.solve(sol.degrees, sol.knots, weights=sol.weights, smoothing=0.5 * sol.lam)
    assert rougher.energy > j_cap and rougher.data_term < sol.data_term
    off = hybrid_fit(prob, roughness_cap=False, **kw)
    assert off.solution.lam == pytest.approx(O.scan_lambda(prob.n_points), rel=1e-12)
    assert "roughness_cap" not in off.stages[2].extra
