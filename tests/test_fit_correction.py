"""Parameter correction (fit.correction): foot points, refit, boundary sides, no flipped triangle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nurbsfit.errors import InputError
from nurbsfit.fit.correction import boundary_sides_from_uv, correct_parameters, signed_areas
from nurbsfit.fit.distance import param_residuals
from nurbsfit.fit.lsq import LeastSquaresProblem, resolve_knots

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="module", params=["open/ear_nefertiti.stl", "patches/femur4_patch0.stl",
                                        "open/face_fran_cut.stl"])
def fitted(request):
    from nurbsfit.mesh import read_mesh
    from nurbsfit.param import parametrize

    path = DATA / request.param
    if not path.exists():
        pytest.skip(f"{path} not available")
    par = parametrize(read_mesh(path))
    P = np.asarray(par.mesh.vertices, dtype=float)
    U = np.clip(np.asarray(par.uv, dtype=float), 0, 1)
    F = np.asarray(par.mesh.faces)
    prob = LeastSquaresProblem(P, U, k_max=0.0)
    sol = prob.solve((3, 3), resolve_knots((8, 8), (3, 3)), smoothing=0.0)
    return P, U, F, sol.surface()


def test_correction_lowers_the_rms_of_the_refit(fitted):
    P, U, F, surf = fitted
    before = param_residuals(surf, P, U)
    res = correct_parameters(surf, P, U, faces=F, rounds=2)
    after = param_residuals(res.surface, P, res.uv)
    rms_b, rms_a = np.sqrt(np.mean(before ** 2)), np.sqrt(np.mean(after ** 2))
    assert rms_a < 0.95 * rms_b
    h = [r["rms_param"] for r in res.history]
    assert h[0] == pytest.approx(rms_b) and h[-1] == pytest.approx(rms_a)
    assert all(b <= a * (1 + 1e-9) for a, b in zip(h, h[1:]))  # every round helps
    assert res.surface.degrees == surf.degrees
    for a, b in zip(res.surface.knots, surf.knots):
        np.testing.assert_array_equal(a, b)


def test_boundary_points_stay_on_their_side_and_no_triangle_flips(fitted):
    P, U, F, surf = fitted
    res = correct_parameters(surf, P, U, faces=F, rounds=2)
    fixed = boundary_sides_from_uv(U)
    assert fixed.any()
    np.testing.assert_array_equal(res.uv[fixed], U[fixed])
    assert res.uv.min() >= 0.0 and res.uv.max() <= 1.0
    s0, s1 = np.sign(signed_areas(U, F)), np.sign(signed_areas(res.uv, F))
    assert np.all(s1 == s0)
    assert res.history[-1]["moved"] > 0.5 * len(P)


def test_flips_are_prevented_where_the_free_projection_would_cause_them():
    # a fold: points of a thin strip mapped in reverse order, so free foot points would cross
    rng = np.random.default_rng(0)
    from nurbsfit.examples import carpet_sheet

    mesh, uv = carpet_sheet(12, 0, return_params=True)
    P = np.array(mesh.vertices)
    U = np.array(uv)
    F = np.array(mesh.faces)
    interior = np.flatnonzero(~boundary_sides_from_uv(U).any(axis=1))
    Uj = U.copy()
    Uj[interior] += rng.uniform(-0.02, 0.02, (interior.size, 2))  # parameters off their foot points
    prob = LeastSquaresProblem(P, U, k_max=0.0)
    surf = prob.solve((3, 3), resolve_knots((3, 3), (3, 3)), smoothing=0.0).surface()
    assert np.all(np.sign(signed_areas(Uj, F)) == np.sign(signed_areas(U, F)))
    res = correct_parameters(surf, P, Uj, faces=F, rounds=1)
    assert np.all(np.sign(signed_areas(res.uv, F)) == np.sign(signed_areas(Uj, F)))
    # the surface is the one the points were sampled from (up to the fit): foot points land near U
    assert np.abs(res.uv[interior] - U[interior]).mean() < np.abs(Uj[interior] - U[interior]).mean()


def test_bad_input():
    P = np.zeros((10, 3))
    with pytest.raises(InputError, match="rounds"):
        from nurbsfit.examples import saddle_bspline

        correct_parameters(saddle_bspline(), P, np.zeros((10, 2)), rounds=0)


def test_a_rational_surface_keeps_its_weights_through_the_refit(fitted):
    """The refit is at fixed knots *and weights* (DOP-II's weights must survive the correction)."""
    P, U, F, surf = fitted
    w = np.random.default_rng(0).uniform(1.0, 3.0, size=surf.control_points.shape[:2])
    prob = LeastSquaresProblem(P, U, k_max=0.0)
    rat = prob.solve(surf.degrees, surf.knots, weights=w, smoothing=0.0).surface()
    assert rat.rational
    res = correct_parameters(rat, P, U, faces=F, rounds=1)
    assert res.surface.rational
    np.testing.assert_array_equal(res.surface.weights, w)
    assert res.history[-1]["rms_param"] < res.history[0]["rms_param"]


def test_tol_stops_at_the_first_round_that_gains_less_and_equals_that_many_fixed_rounds(fitted):
    P, U, F, surf = fitted
    tol = 5e-3
    res = correct_parameters(surf, P, U, faces=F, rounds=12, tol=tol)
    h = [r["rms_param"] for r in res.history]
    n = len(h) - 1
    assert 1 <= n <= 12
    gains = [1 - b / a for a, b in zip(h, h[1:])]
    assert all(g >= tol for g in gains[:-1])  # every round before the last gained at least tol
    assert n == 12 or gains[-1] < tol
    fixed = correct_parameters(surf, P, U, faces=F, rounds=n)  # the oracle: the same rounds, no rule
    np.testing.assert_array_equal(res.uv, fixed.uv)
    np.testing.assert_array_equal(res.surface.control_points, fixed.surface.control_points)
    with pytest.raises(InputError, match="tol"):
        correct_parameters(surf, P, U, rounds=2, tol=-1.0)


def test_the_reused_rational_energy_is_the_energy_of_those_weights(fitted):
    """lsq reuses the last rational energy band for the same knots and weights: solves on other
    parameters, and with other weights in between, equal solves with the cache emptied."""
    from nurbsfit.fit import lsq

    P, U, F, surf = fitted
    rng = np.random.default_rng(1)
    w1, w2 = (rng.uniform(1.0, 3.0, size=surf.control_points.shape[:2]) for _ in range(2))
    U2 = np.clip(U + rng.normal(0, 1e-4, U.shape), 0, 1)
    probs = [LeastSquaresProblem(P, U, k_max=0.0), LeastSquaresProblem(P, U2, k_max=0.0)]

    def cp(prob, w):
        return prob.solve(surf.degrees, surf.knots, weights=w, smoothing=1e-3).control_points

    got = [cp(probs[0], w1), cp(probs[1], w1), cp(probs[1], w2), cp(probs[0], w2)]
    want = []
    for prob, w in [(probs[0], w1), (probs[1], w1), (probs[1], w2), (probs[0], w2)]:
        lsq._LAST_ENERGY[:] = [None, None]
        want.append(cp(prob, w))
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)


def test_default_round_cap_keeps_the_work_of_the_subsample_size():
    """hybrid_fit's correction cap: 30 rounds up to SCAN_WORK_POINTS points, then rounds x points
    within that of 30 rounds on SCAN_WORK_POINTS (half a round of rounding), never below 3."""
    from nurbsfit.fit.correction import CORRECTION_MAX_ROUNDS
    from nurbsfit.fit.hybrid import SCAN_WORK_POINTS, correction_rounds

    budget = CORRECTION_MAX_ROUNDS * SCAN_WORK_POINTS
    ns = [1, 144, 5273, SCAN_WORK_POINTS, 45_000, 250_000, 10**6, 10**8]
    caps = [correction_rounds(n) for n in ns]
    assert caps[:4] == [CORRECTION_MAX_ROUNDS] * 4
    assert all(a >= b for a, b in zip(caps, caps[1:]))
    for n, c in zip(ns, caps):
        assert c >= 3
        assert c == 3 or (c - 0.5) * n <= budget


def test_roughness_cap_keeps_every_refit_no_rougher_than_the_cap_at_the_smallest_lambda(fitted):
    """correct_parameters(roughness_cap=J, lambda_bounds=...): the refit's energy is ≤ J and, where
    its λ is above the lower bound, within the rule's tolerance of J; half its λ at the same
    parameters is rougher than J (the most accurate refit within the cap)."""
    from nurbsfit.spline import clamped_knots

    P, U, F, surf = fitted
    prob = LeastSquaresProblem(P, U, k_max=0.0)
    kn = tuple(clamped_knots(3, np.arange(1, 9) / 9.0) for _ in range(2))
    cap = 0.8 * prob.solve((3, 3), kn, smoothing=0.0).energy       # binding: below the λ = 0 fit's
    lam0 = 1e-7 * len(P)
    res = correct_parameters(surf, P, U, faces=F, rounds=3, smoothing=lam0, roughness_cap=cap,
                             lambda_bounds=(lam0 * 1e-4, lam0 * 1e4))
    assert res.solution.energy <= cap
    assert len(res.history) == 4 and all("lambda" in h for h in res.history[1:])
    lam = res.solution.lam
    assert lam > lam0 * 1e-4 * 1.01
    from nurbsfit.fit.refine import CAP_RTOL

    assert res.solution.energy >= (1 - CAP_RTOL) * cap
    rougher = LeastSquaresProblem(P, res.uv, k_max=0.0).solve((3, 3), res.surface.knots, smoothing=0.5 * lam)
    assert rougher.energy > cap
    with pytest.raises(InputError, match="lambda_bounds"):
        correct_parameters(surf, P, U, rounds=1, smoothing=lam0, roughness_cap=cap)


@pytest.mark.parametrize("lam_cap", [False, True])
def test_a_change_of_units_changes_the_correction_only_by_rounding(lam_cap):
    # femur4_patch0 and its × 1e-3 copy, normalised as the pipeline does: inputs equal up to
    # rounding (~1e-16).  A coarse net (24 CP) leaves steps as large as the triangles, where the
    # old rounds (Newton's closest point with its stop test and best-iterate pick, step halving
    # for would-be flips) compounded yes/no choices: RMS 1.3e-3 apart and parameters 1.5e-2 apart
    # after 10 rounds (the old code's figures), 17 % in the default run.  Continuous rounds: rounding.
    from nurbsfit.mesh import TriMesh, normalise, read_mesh
    from nurbsfit.param import parametrize
    from nurbsfit.fit.distance import point_distances

    path = DATA / "patches/femur4_patch0.stl"
    if not path.exists():
        pytest.skip(f"{path} not available")
    m = read_mesh(path)
    out = []
    for f in (1.0, 1e-3):
        par = parametrize(TriMesh(np.asarray(m.vertices) * f, m.faces))
        P, _, _ = normalise(np.asarray(par.points, dtype=float))
        U = np.clip(np.asarray(par.uv, dtype=float), 0, 1)
        F = np.asarray(par.mesh.faces)
        sol = LeastSquaresProblem(P, U, k_max=0.0).solve((2, 3), resolve_knots((1, 2), (2, 3)), smoothing=1e-3)
        kw = dict(roughness_cap=0.99 * sol.energy, lambda_bounds=(1e-7, 10.0)) if lam_cap else {}
        res = correct_parameters(sol.surface(), P, U, faces=F, rounds=10, smoothing=1e-3, **kw)
        d = point_distances(res.surface, P, res.uv)
        out.append((np.sqrt(np.mean(d * d)), res.uv, res.solution.lam, res.history))
        assert not np.any(np.sign(signed_areas(res.uv, F)) != np.sign(signed_areas(U, F)))
    (a, ua, la, ha), (b, ub, lb, hb) = out
    assert ha[-1]["rms_param"] < 0.9 * ha[0]["rms_param"]  # it does correct
    np.testing.assert_allclose(b, a, rtol=1e-6)
    np.testing.assert_allclose(lb, la, rtol=1e-6)
    assert np.abs(ua - ub).max() < 1e-4  # old: 1.5e-2 (no cap), 0.27 (cap)


def test_no_flip_limiter_bounds_every_triangle_whatever_the_neighbours_do():
    # the oracle: random per-vertex scales in [0, s_v] (any mix of the allowed moves) keep each
    # triangle's area >= (1 - shrink) A0 and >= the floor
    from nurbsfit.fit.correction import _no_flip_scale

    rng = np.random.default_rng(5)
    g = np.linspace(0, 1, 9)
    U = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2) + 0.02 * rng.standard_normal((81, 2))
    idx = np.arange(81).reshape(9, 9)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.c_[a, b, c], np.c_[a, c, d]])
    A0 = signed_areas(U, F)
    assert np.all(A0 > 0)
    step = 0.2 * rng.standard_normal(U.shape)  # steps larger than the triangles
    floor = 0.3 * A0
    s = _no_flip_scale(U, step, F, np.sign(A0), 0.75, floor=floor)
    assert 0 < s.min() and s.max() <= 1 and s.min() < 1
    for _ in range(200):
        t = rng.random(len(U)) ** rng.choice([0.2, 1.0, 5.0]) * s
        A = signed_areas(U + t[:, None] * step, F)
        assert np.all(A >= 0.25 * A0 - 1e-15) and np.all(A >= floor - 1e-15)
    # and it is continuous: a 1e-12 change of the steps changes the scales by ~1e-12
    s2 = _no_flip_scale(U, step * (1 + 1e-12), F, np.sign(A0), 0.75, floor=floor)
    assert np.abs(s2 - s).max() < 1e-9


def test_foot_point_steps_reach_newtons_closest_point(fitted):
    from nurbsfit.fit.correction import _foot_point_step
    from nurbsfit.fit.distance import closest_points

    P, U, F, surf = fitted
    fixed = np.zeros(U.shape, dtype=bool)
    # Gauss-Newton converges linearly where the residual is not small: many steps here (a round
    # takes FOOT_POINT_STEPS, the rounds go on from there); measured: ear 98 %, femur 87 % within 1e-6
    V = U + _foot_point_step(surf, P, U, fixed, steps=30)
    _, Vn = closest_points(surf, P, U)
    inside = np.all((Vn > 1e-6) & (Vn < 1 - 1e-6), axis=1)  # where no clamp decides
    err = np.abs(V - Vn).max(axis=1)[inside]
    assert (err < 1e-6).mean() > 0.8 and np.median(err) < 1e-9
