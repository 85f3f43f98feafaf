"""The boundary slide of the poly-NURBS parameter correction (fit/multipatch_correction.py)."""

from __future__ import annotations

import numpy as np
import pytest

from nurbsfit.errors import InputError

from nurbsfit.fit.distance import param_residuals
from nurbsfit.fit.multipatch_correction import _slide_along_sides
from nurbsfit.spline.tensor import Surface


def _surface():
    rng = np.random.default_rng(3)
    t = np.array([0, 0, 0, 0, 0.4, 1, 1, 1, 1.0])
    g = np.linspace(0, 1, 5)
    cp = np.stack(list(np.meshgrid(g, g, indexing="ij")) + [np.zeros((5, 5))], axis=-1)
    cp[..., 2] = 0.3 * rng.standard_normal((5, 5))
    return Surface(knots=(t, t), degrees=(3, 3), control_points=cp)


def test_slide_is_the_foot_point_on_the_side_curve_and_keeps_corners():
    srf = _surface()
    rng = np.random.default_rng(0)
    n = 40
    s = rng.uniform(0.05, 0.95, n)
    side = rng.integers(0, 4, n)
    uv = np.where(side[:, None] == 0, np.c_[np.zeros(n), s], np.where(side[:, None] == 1, np.c_[np.ones(n), s],
                  np.where(side[:, None] == 2, np.c_[s, np.zeros(n)], np.c_[s, np.ones(n)])))
    # targets near the side curve at a shifted parameter, off the surface
    true = uv.copy()
    shift = rng.uniform(-0.04, 0.04, n)
    true[side < 2, 1] += shift[side < 2]
    true[side >= 2, 0] += shift[side >= 2]
    Q = srf.evaluate(true) + 0.01 * rng.standard_normal((n, 3))
    corners = np.array([[0.0, 0.0], [1.0, 1.0]])
    Qc = srf.evaluate(corners) + 0.05
    out = _slide_along_sides(srf, np.r_[Q, Qc], np.r_[uv, corners])
    np.testing.assert_array_equal(out[n:], corners)                         # corners stay
    across = np.where(side < 2, 0, 1)
    np.testing.assert_array_equal(out[np.arange(n), across], uv[np.arange(n), across])   # stay on the side
    # oracle: dense search along the side curve
    grid = np.linspace(0, 1, 20001)
    for k in range(n):
        W = np.repeat(uv[k][None], grid.size, axis=0)
        W[:, 1 - across[k]] = grid
        d = np.linalg.norm(srf.evaluate(W) - Q[k], axis=1)
        assert abs(out[k, 1 - across[k]] - grid[np.argmin(d)]) < 2e-4
    assert np.all(param_residuals(srf, Q, out[:n]) <= param_residuals(srf, Q, uv) + 1e-15)


def test_slide_gives_the_same_point_on_both_sides_of_a_seam():
    """The same curve run backwards (the other side of a reversed seam): the same curve point."""
    srf = _surface()
    cp = np.asarray(srf.control_points)
    tu, tv = srf.knots
    rev = Surface(knots=(1.0 - np.asarray(tu)[::-1], tv), degrees=srf.degrees, control_points=cp[::-1].copy())   # u -> 1 - u
    t = np.array([0.2, 0.5, 0.7])
    uv_a = np.c_[t, np.zeros(3)]
    uv_b = np.c_[1 - t, np.zeros(3)]
    Q = srf.evaluate(uv_a + [0.03, 0.0]) + [0.0, 0.0, 0.02]
    a = _slide_along_sides(srf, Q, uv_a)
    b = _slide_along_sides(rev, Q, uv_b)
    np.testing.assert_allclose(srf.evaluate(a), rev.evaluate(b), atol=1e-10)


def test_correction_keeps_the_map_injective_unless_told_not_to():
    """Points whose foot points cross each other (tangential jitter of a flat grid): with
    ``keep_injective=False`` every inner point takes its foot point on the fit it was projected onto
    (oracle: the projection done here), folding the uv map; by default the points of the flipped
    triangles are held and no triangle flips."""
    from nurbsfit.examples.surfaces import grid_triangles
    from nurbsfit.fit.correction import signed_areas
    from nurbsfit.fit.distance import closest_points
    from nurbsfit.fit.multipatch import fit_multipatch
    from nurbsfit.fit.multipatch_correction import correct_multipatch

    n = 13
    g = np.linspace(0.0, 1.0, n)
    U0 = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    inner = np.all((U0 > 0) & (U0 < 1), axis=1)
    rng = np.random.default_rng(1)
    Q = np.c_[U0, np.zeros(len(U0))]
    Q[inner, :2] += rng.uniform(-0.7, 0.7, (int(inner.sum()), 2)) / (n - 1)
    Q[:, 2] = 0.05 * np.sin(3.0 * Q[:, 0]) * np.cos(2.0 * Q[:, 1])
    F = grid_triangles(n, n)
    kw = dict(degrees=(3, 3), knots=(3, 3), interfaces=[], continuity="C1", smoothing=0.0)
    start = fit_multipatch([Q], [U0], **kw)
    _, foot = closest_points(start.multipatch.patches[0], Q, U0)
    fit, U, hist = correct_multipatch([Q], [U0], [F], rounds=1, keep_injective=False, **kw)
    np.testing.assert_allclose(U[0][inner], np.clip(foot, 0, 1)[inner], atol=1e-12)
    assert hist[0]["held"] == 0
    assert np.any(np.sign(signed_areas(U[0], F)) != np.sign(signed_areas(U0, F)))     # the map folded
    fit_i, U_i, hist_i = correct_multipatch([Q], [U0], [F], rounds=1, **kw)
    assert hist_i[0]["held"] > 0
    assert np.all(np.sign(signed_areas(U_i[0], F)) == np.sign(signed_areas(U0, F)))
    # the free foot points fit the data at least as well as the held ones (same knots, one refit)
    r = param_residuals(fit.multipatch.patches[0], Q, U[0])
    r_i = param_residuals(fit_i.multipatch.patches[0], Q, U_i[0])
    assert np.sqrt(np.mean(r * r)) <= np.sqrt(np.mean(r_i * r_i))


def test_correction_tol_stops_at_the_first_round_that_gains_less_than_tol():
    """``tol``: the rounds run until one lowers the RMS residual (of the refit, at the new parameters)
    by less than ``tol`` relative; every earlier round gained more, and the result is exactly that of
    as many fixed rounds.  Oracle: the RMS recomputed from the returned fit and parameters."""
    from nurbsfit.examples.surfaces import grid_triangles
    from nurbsfit.fit.multipatch_correction import correct_multipatch

    n = 15
    g = np.linspace(0.0, 1.0, n)
    U0 = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    inner = np.all((U0 > 0) & (U0 < 1), axis=1)
    rng = np.random.default_rng(4)
    Ut = U0.copy()
    Ut[inner] += rng.uniform(-0.25, 0.25, (int(inner.sum()), 2)) / (n - 1)
    Q = np.c_[Ut, 0.2 * np.sin(3.0 * Ut[:, 0]) * np.cos(2.0 * Ut[:, 1])]
    F = grid_triangles(n, n)
    kw = dict(degrees=(3, 3), knots=(4, 4), interfaces=[], continuity="C1", smoothing=0.0)
    tol = 0.02
    fit, U, hist = correct_multipatch([Q], [U0], [F], rounds=30, tol=tol, **kw)
    assert 2 <= len(hist) < 30
    gains = [1.0 - h["rms"] / h["rms_before"] for h in hist]
    assert all(gn >= tol for gn in gains[:-1]) and gains[-1] < tol
    r = param_residuals(fit.multipatch.patches[0], Q, U[0])
    assert abs(np.sqrt(np.mean(r * r)) - hist[-1]["rms"]) < 1e-12
    fit_n, U_n, _ = correct_multipatch([Q], [U0], [F], rounds=len(hist), **kw)
    np.testing.assert_array_equal(U_n[0], U[0])
    with pytest.raises(InputError):
        correct_multipatch([Q], [U0], [F], rounds=3, tol=-1.0, **kw)


def test_closed_default_corrects_until_a_round_gains_less_than_the_tol(tmp_path):
    """reconstruct_closed's default correction (``correction_rounds=None``): the one-patch rule, rounds
    until one lowers the RMS residual by less than CORRECTION_TOL, at most hybrid.correction_rounds;
    every round before the last gained at least the tol.  A fixed fit keeps FIXED_CORRECTION_ROUNDS."""
    from types import SimpleNamespace

    from test_closed import _cube_sphere_labels, _ellipsoid

    from nurbsfit.fit.correction import CORRECTION_TOL
    from nurbsfit.fit.hybrid import correction_rounds
    from nurbsfit.pipeline.closed import FIXED_CORRECTION_ROUNDS, reconstruct_closed

    mesh, sphere = _ellipsoid(3)
    seg = SimpleNamespace(labels=_cube_sphere_labels(sphere), corners=None)
    run = reconstruct_closed(mesh, tmp_path / "a", segmentation=seg, formats="json",
                             search={"population": 4, "generations": 1, "points_per_cp": 3.0, "knot_range": (2, 2)},
                             dop=False, dop2=False)
    st = [x for x in run.summary["stages"] if x["stage"].startswith("parameter correction")]
    assert len(st) == 1
    hist = st[0]["history"]
    cap = correction_rounds(run.summary["n_points"])
    gains = [1.0 - h["rms"] / h["rms_before"] for h in hist]
    assert len(hist) > FIXED_CORRECTION_ROUNDS
    assert all(g >= CORRECTION_TOL for g in gains[:-1])
    assert gains[-1] < CORRECTION_TOL or len(hist) == cap
    assert st[0]["rms_distance_rel"] < st[0]["rms_distance_rel_before"]
    fixed = reconstruct_closed(mesh, tmp_path / "b", segmentation=seg, formats="json", degrees=(3, 3), knots=(2, 2))
    st = [x for x in fixed.summary["stages"] if x["stage"].startswith("parameter correction")]
    assert len(st[0]["history"]) == FIXED_CORRECTION_ROUNDS


def test_faces_around_vertices_equal_a_scan_of_all_triangles():
    """The injectivity guard re-tests only the triangles around the vertices it put back: the lookup equals
    the scan of every triangle for those vertices (oracle: numpy.isin over the whole face array)."""
    from nurbsfit.fit.multipatch_correction import _faces_around, _vertex_faces

    rng = np.random.default_rng(5)
    F = rng.integers(0, 400, size=(1500, 3))
    vf = _vertex_faces(F, 420)                  # vertices 400..419 in no triangle
    for _ in range(25):
        k = np.unique(rng.integers(0, 420, size=rng.integers(1, 250)))
        np.testing.assert_array_equal(_faces_around(vf, k), np.flatnonzero(np.isin(F, k).any(axis=1)))
    assert _faces_around(vf, np.array([405, 410])).size == 0
