"""DOP-II of a poly-NURBS (issue 12 item 3): the weights of all patches, seams kept exact; small meshes sampled."""

from __future__ import annotations

import numpy as np
import pytest

from test_closed import _cube_sphere_labels, _ellipsoid, _small_layout


@pytest.fixture(scope="module")
def problem():
    from nurbsfit.fit.multipatch import direction_classes, expand_class_genes
    from nurbsfit.fit.objectives import SCAN_SMOOTHING, diameter

    res, pts, uvs = _small_layout()
    classes = direction_classes(res.layout)
    degs, kn = expand_class_genes(classes, len(pts), [3, 3, 3], [np.array([0.3, 0.5, 0.7])] * 3)
    lam = SCAN_SMOOTHING * sum(len(p) for p in pts) / len(pts)
    return res, pts, uvs, classes, degs, kn, lam, diameter(np.concatenate(pts))


def test_objective_at_unit_weights_is_the_search_objective_and_the_gradient_is_exact(problem):
    from nurbsfit.fit.multipatch_search import poly_objective
    from nurbsfit.fit.multipatch_weights import PolyWeightModel

    res, pts, uvs, classes, degs, kn, lam, L = problem
    m = PolyWeightModel(pts, uvs, degrees=degs, knots=kn, interfaces=res.layout.interfaces, smoothing=lam, l_max=L)
    # a closed cube layout: every side a seam, so of each 7 x 7 net only the inner 3 x 3 weights are free
    assert m.n_variables == 6 * 9 and all(mk[2:5, 2:5].all() and mk.sum() == 9 for mk in m.masks)
    f1, _, _ = m.evaluate(np.ones(m.n_variables), grad=False)
    f_ref, _ = poly_objective([3, 3, 3], [np.array([0.3, 0.5, 0.7])] * 3, points=pts, uv=uvs, classes=classes,
                              interfaces=res.layout.interfaces, l_max=L)
    assert f1 == pytest.approx(f_ref, rel=1e-10)           # the rational E at w = 1 is the B-spline's
    rng = np.random.default_rng(1)
    x = 1.0 + 0.4 * rng.random(m.n_variables)
    f, g, _ = m.evaluate(x)
    for k in rng.choice(m.n_variables, 6, replace=False):   # central differences, an independent oracle
        e = np.zeros_like(x)
        e[k] = 1e-6
        fd = (m.evaluate(x + e, grad=False)[0] - m.evaluate(x - e, grad=False)[0]) / 2e-6
        assert g[k] == pytest.approx(fd, rel=2e-4, abs=1e-6 * np.abs(g).max())


def test_dop2_lowers_f_keeps_the_seams_exact_and_the_weights_positive(problem):
    from nurbsfit.fit.multipatch import fit_multipatch, seam_defects
    from nurbsfit.fit.multipatch_weights import refine_poly_weights

    res, pts, uvs, classes, degs, kn, lam, L = problem
    kw = dict(degrees=degs, knots=kn, interfaces=res.layout.interfaces, smoothing=lam, l_max=L)
    r = refine_poly_weights(pts, uvs, max_evaluations=15, weight_range=(0.5, 2.0), **kw)
    assert r.f_tilde < 0.995 * r.f_tilde_before and r.evaluations <= 18
    W = np.concatenate([w.ravel() for w in r.weights])
    assert W.min() >= 0.5 and W.max() <= 2.0 and np.any(W != 1.0)
    for w in r.weights:                      # the two outer rows of every seam side stay at 1
        assert np.all(w[:2] == 1) and np.all(w[-2:] == 1) and np.all(w[:, :2] == 1) and np.all(w[:, -2:] == 1)
    # the refit with these weights reproduces the objective and is watertight and C1
    fit = fit_multipatch(pts, uvs, degrees=degs, knots=kn, interfaces=res.layout.interfaces, continuity="C1",
                         smoothing=lam, weights=r.weights)
    assert all(s.weights is not None for s in fit.multipatch.patches)
    n = sum(len(p) for p in pts)
    from nurbsfit.fit.multipatch_weights import rational_patch_matrices

    J = 0.0
    for i, s in enumerate(fit.multipatch.patches):
        _, E = rational_patch_matrices(pts[i], uvs[i], degs[i], kn[i], r.weights[i])
        X = fit.control_points[i].reshape(-1, 3)
        J += float(np.sum(X * (E @ X)))
    assert (fit.f + lam * J) / (n * L * L) == pytest.approx(r.f_tilde, rel=1e-9)
    seams = seam_defects(fit.multipatch, res.layout.interfaces, samples=41)
    assert max(s["max_gap"] for s in seams) < 1e-12
    assert max(s["max_cross_derivative_mismatch"] for s in seams) < 1e-9
    assert max(s["max_normal_angle_deg"] for s in seams) < 1e-6


def test_dop2_refuses_bad_bounds(problem):
    from nurbsfit.errors import InputError
    from nurbsfit.fit.multipatch_weights import refine_poly_weights

    res, pts, uvs, classes, degs, kn, lam, L = problem
    with pytest.raises(InputError, match="weight_range"):
        refine_poly_weights(pts, uvs, degrees=degs, knots=kn, interfaces=res.layout.interfaces, smoothing=lam,
                            weight_range=(1.5, 3.0))
    from nurbsfit.fit.multipatch import fit_multipatch

    w = [np.ones((7, 7)) for _ in pts]
    w[2][3, 3] = -1.0
    with pytest.raises(InputError, match="patch 2: weights must be > 0"):
        fit_multipatch(pts, uvs, degrees=degs, knots=kn, interfaces=res.layout.interfaces, continuity="C1",
                       smoothing=lam, weights=w)


def test_small_mesh_rule_samples_until_eight_points_per_control_point():
    """Property: the fewest midpoint subdivisions that give >= 8 points per control point of the smallest
    default nets; the original vertices keep their indices and every child face its parent's label."""
    from nurbsfit.pipeline.closed import closed_cp_floor, sample_small_mesh

    for sub in (1, 2, 3, 4):
        mesh, sphere = _ellipsoid(sub)
        lab = _cube_sphere_labels(sphere)
        want = 8.0 * closed_cp_floor(mesh.n_vertices, 6, 3)
        m2, lab2, k = sample_small_mesh(mesh, lab, 6, 3)
        assert (m2.n_vertices >= want or k == 3) and (k == 0 or mesh.n_vertices * 4 ** (k - 1) < want)
        assert (k == 0) == (mesh.n_vertices >= want)
        assert np.array_equal(np.asarray(m2.vertices)[:mesh.n_vertices], np.asarray(mesh.vertices))
        F, F2 = np.asarray(mesh.faces), np.asarray(m2.faces)
        if k == 1:                       # child block 0 of face f holds f's first vertex, with f's label
            assert np.array_equal(F2[:len(F), 0], F[:, 0]) and np.array_equal(lab2[:len(F)], lab)
            assert np.array_equal(lab2, np.tile(lab, 4))


def test_closed_pipeline_dop2_stage_and_small_mesh_sampling(tmp_path):
    import json
    from types import SimpleNamespace

    from nurbsfit.pipeline.closed import reconstruct_closed

    mesh, sphere = _ellipsoid(2)                # 162 vertices: far fewer than 8 per control point
    seg = SimpleNamespace(labels=_cube_sphere_labels(sphere), corners=None)
    run = reconstruct_closed(mesh, tmp_path, segmentation=seg, formats="json", correction_rounds=1,
                             search={"population": 4, "generations": 1}, dop={"max_evaluations": 3},
                             dop2={"max_evaluations": 8})
    s = json.loads((tmp_path / "summary.json").read_text())
    sm = s["sampling"]
    assert sm["n_mesh_vertices"] == 162 and sm["subdivisions"] >= 1 and sm["n_samples"] > 162
    # the search's N/CP >= 8 bound counts the samples (seam points on both sides, as the search does) ...
    assert s["n_points"] / s["n_control_points"] >= 8.0 and s["n_points"] >= sm["n_samples"]
    assert s["vertices_per_control_point"] == pytest.approx(162 / s["n_independent_control_points"])  # ... and not
    assert sm["n_points_vertices"] >= 162 and 0 < sm["rms_distance_rel_vertices"] <= sm["max_distance_rel_vertices"]
    st = [x for x in s["stages"] if x["stage"].startswith("DOP-II")]
    assert len(st) == 1 and st[0]["f_tilde"] <= st[0]["f_tilde_before"] and st[0]["weights_min"] > 0
    assert s["max_seam_gap_rel"] < 1e-9 and s["max_normal_angle_deg"] < 1e-3
    assert s["rms_distance_rel"] == pytest.approx(st[0]["rms_distance_rel"], rel=1e-12)   # the last stage
    # kept only when f̃ is lower and the max distance no larger; the written surface says which
    assert st[0]["kept"] == (st[0]["f_tilde"] < st[0]["f_tilde_before"]
                             and st[0]["max_distance_rel_weighted"] <= st[0]["max_distance_rel_before"])
    assert any(p.weights is not None for p in run.surface.patches) == st[0]["kept"]
