"""DOP-I of a poly-NURBS (issue 12 item 3): the knot values per class of coupled directions refined."""

from __future__ import annotations

import numpy as np
import pytest

from test_closed import _small_layout


@pytest.fixture(scope="module")
def layout():
    return _small_layout()


def test_refined_knots_lower_the_objective_and_stay_shared_and_watertight(layout):
    from nurbsfit.fit.multipatch import continuity_map, direction_classes, fit_multipatch, seam_defects
    from nurbsfit.fit.multipatch_refine import refine_poly_knots
    from nurbsfit.fit.multipatch_search import poly_objective

    res, pts, uvs = layout
    classes = direction_classes(res.layout)
    # a poor start: the knots of every class bunched towards one end
    start = [np.array([0.15, 0.3]), np.array([0.6, 0.85]), np.array([0.2, 0.4])]
    start = [1.0 - k[::-1] if c["symmetric"] else k for k, c in zip(start, classes)]
    start = [np.array([0.3, 0.7]) if c["symmetric"] else k for k, c in zip(start, classes)]
    r = refine_poly_knots(pts, uvs, classes=classes, interfaces=res.layout.interfaces, degrees=[3, 3, 3],
                          interior_knots=start, time_limit=None, max_sweeps=3, stall_tol=1e-4)
    f0, _ = poly_objective([3, 3, 3], start, points=pts, uv=uvs, classes=classes, interfaces=res.layout.interfaces)
    f1, _ = poly_objective([3, 3, 3], r.interior_knots, points=pts, uv=uvs, classes=classes,
                           interfaces=res.layout.interfaces)
    assert r.f_tilde_before == pytest.approx(f0, rel=1e-12) and r.f_tilde == pytest.approx(f1, rel=1e-12)
    assert f1 < 0.97 * f0                                   # a real gain from the bunched start
    assert r.history == sorted(r.history, reverse=True)     # only improvements accepted
    for k, c in zip(r.interior_knots, classes):
        assert len(k) == 2 and np.all(np.diff(k) > 0) and 0 < k[0] and k[-1] < 1
        if c["symmetric"]:
            assert np.allclose(k, 1.0 - k[::-1], atol=1e-14)
    # one knot vector per class: every member direction has it (mirrored where reversed)
    for k, c in zip(r.interior_knots, classes):
        for (i, d, rev) in c["members"]:
            p = r.degrees[i][d]
            inner = np.asarray(r.knots[i][d])[p + 1:-p - 1]
            assert np.allclose(inner, 1.0 - k[::-1] if rev else k, atol=1e-15)
    # the seams of the refined fit stay watertight (C1 map builds: shared sides agree)
    shapes = [(len(t[0]) - d[0] - 1, len(t[1]) - d[1] - 1) for t, d in zip(r.knots, r.degrees)]
    continuity_map(shapes, r.degrees, r.knots, res.layout.interfaces, continuity="C1")
    fit = fit_multipatch(pts, uvs, degrees=r.degrees, knots=r.knots, interfaces=res.layout.interfaces,
                         continuity="C1", smoothing=0.0)
    assert max(s["max_gap"] for s in seam_defects(fit.multipatch, res.layout.interfaces, samples=21)) < 1e-12


def test_refinement_keeps_a_stationary_start_and_honours_the_time_limit(layout):
    from nurbsfit.fit.multipatch import direction_classes
    from nurbsfit.fit.multipatch_refine import refine_poly_knots

    res, pts, uvs = layout
    classes = direction_classes(res.layout)
    kw = dict(classes=classes, interfaces=res.layout.interfaces, degrees=[2, 2, 2])
    r = refine_poly_knots(pts, uvs, interior_knots=[np.array([0.5])] * 3, time_limit=0.0, **kw)
    assert r.stop_reason == "time_limit" and r.evaluations == 1 and r.f_tilde == r.f_tilde_before
    # a budget of solves instead: the same knots twice, whatever the machine's speed
    a, b = (refine_poly_knots(pts, uvs, interior_knots=[np.array([0.3])] * 3, time_limit=None, max_evaluations=5,
                              **kw) for _ in range(2))
    assert a.evaluations == 5 and a.stop_reason == "evaluations" and a.f_tilde < a.f_tilde_before
    assert all(np.array_equal(x, y) for x, y in zip(a.interior_knots, b.interior_knots))
    from nurbsfit.errors import InputError

    with pytest.raises(InputError, match="increase strictly"):
        refine_poly_knots(pts, uvs, interior_knots=[np.array([0.6, 0.4])] * 3, **kw)


def test_closed_pipeline_records_the_dop_stage_and_stays_watertight(tmp_path):
    import json
    from types import SimpleNamespace

    from test_closed import _cube_sphere_labels, _ellipsoid

    from nurbsfit.pipeline.closed import reconstruct_closed

    mesh, sphere = _ellipsoid(3)
    seg = SimpleNamespace(labels=_cube_sphere_labels(sphere), corners=None)
    run = reconstruct_closed(mesh, tmp_path, segmentation=seg, formats="json", correction_rounds=0,
                             search={"population": 4, "generations": 1, "points_per_cp": 3.0},
                             dop={"time_limit": 3.0, "max_sweeps": 1}, dop2=False)
    s = json.loads((tmp_path / "summary.json").read_text())
    st = [x for x in s["stages"] if x["stage"].startswith("DOP-I (")]
    assert len(st) == 1 and st[0]["f_tilde"] <= st[0]["f_tilde_before"] and st[0]["evaluations"] >= 1
    assert s["search"]["dop"]["interior_knots"] == st[0]["interior_knots"]
    # the written surface carries the refined knots (class 0's reference member) and stays watertight
    c0 = s["search"]["classes"][0][0]
    p = run.surface.patches[c0[0]]
    inner = np.asarray(p.knots[c0[1]])[p.degrees[c0[1]] + 1:-p.degrees[c0[1]] - 1]
    k0 = np.asarray(st[0]["interior_knots"][0])
    assert np.allclose(inner, 1.0 - k0[::-1] if c0[2] else k0, atol=1e-12)
    assert s["max_seam_gap_rel"] < 1e-12
    assert s["rms_distance_rel"] == pytest.approx(st[0]["rms_distance_rel"], rel=1e-12)   # no correction after


def test_a_symmetric_class_moves_its_knots_in_mirrored_pairs(layout):
    from nurbsfit.fit.multipatch import direction_classes
    from nurbsfit.fit.multipatch_refine import refine_poly_knots

    res, pts, uvs = layout
    classes = [dict(c) for c in direction_classes(res.layout)]
    classes[0]["symmetric"] = True          # as a class reversed onto itself by a cycle of seams
    start = [np.array([0.2, 0.5, 0.8]), np.array([0.3, 0.6]), np.array([0.5])]
    r = refine_poly_knots(pts, uvs, classes=classes, interfaces=res.layout.interfaces, degrees=[3, 3, 3],
                          interior_knots=start, time_limit=None, max_evaluations=8)
    k = r.interior_knots[0]
    assert np.allclose(k, 1.0 - k[::-1], atol=1e-15) and k[1] == 0.5 and 0 < k[0] < 0.5
    assert r.f_tilde <= r.f_tilde_before


def test_closed_pipeline_defaults_are_reproducible(tmp_path):
    """The closed search and its DOP-I end on budgets of solves, not seconds: the same input and seed
    give the same surface.json bytes (the brief: every result reproducible)."""
    from types import SimpleNamespace

    from test_closed import _cube_sphere_labels, _ellipsoid

    from nurbsfit.pipeline.closed import reconstruct_closed

    mesh, sphere = _ellipsoid(3)
    seg = SimpleNamespace(labels=_cube_sphere_labels(sphere), corners=None)
    kw = dict(segmentation=seg, formats="json", correction_rounds=0,
              search={"population": 4, "generations": 1, "points_per_cp": 3.0, "knot_range": (1, 3)},
              dop={"max_sweeps": 1}, dop2={"max_evaluations": 4})
    reconstruct_closed(mesh, tmp_path / "a", **kw)
    reconstruct_closed(mesh, tmp_path / "b", **kw)
    assert (tmp_path / "a" / "surface.json").read_bytes() == (tmp_path / "b" / "surface.json").read_bytes()
