"""The accuracy ladder of the solid from a mesh (issue 13): rungs, choice, graded knots, CLI record."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from test_solid_faces import _write_stl, ellipsoid_mesh


def test_rungs_aims_and_order():
    from nurbsfit.pipeline.solid import DEVIATION_AIMS, _rung_score, accuracy_rungs, meets_aims

    assert accuracy_rungs(6) == [6, 8, 10, 11, 12]
    assert accuracy_rungs((4, 4), steps=(2,)) == [4, 6]
    assert DEVIATION_AIMS == {"rms": 0.005, "max": 0.03}
    ok = {"rms_distance_rel": 0.004, "max_distance_rel": 0.029, "max_edge_dihedral_deg": 176.0}
    assert meets_aims(ok) and not meets_aims(dict(ok, max_distance_rel=0.031))
    assert not meets_aims(dict(ok, rms_distance_rel=0.0051))
    # a reflex rung never beats a convex one, however accurate; among convex ones the aims first
    reflex = dict(ok, rms_distance_rel=1e-4, max_distance_rel=1e-3, max_edge_dihedral_deg=190.0)
    coarse = dict(ok, rms_distance_rel=0.01, max_distance_rel=0.05)
    finer = dict(ok, rms_distance_rel=0.006, max_distance_rel=0.031)
    rungs = [reflex, coarse, finer, ok]
    order = sorted(range(4), key=lambda i: _rung_score(rungs[i], None))
    assert order == [3, 2, 1, 0]


@pytest.fixture(scope="module")
def ladder_fits():
    from nurbsfit.pipeline.solid import fit_faces_accurate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loose = fit_faces_accurate(ellipsoid_mesh(2), knots=2, aims={"rms": 0.05, "max": 0.2})
        tight = fit_faces_accurate(ellipsoid_mesh(2), knots=2, aims={"rms": 1e-6, "max": 1e-6}, steps=(2, 4))
    return loose, tight


def test_first_rung_kept_when_it_meets_the_aims(ladder_fits):
    fits, rungs, ladder = ladder_fits[0]
    assert len(fits) == 1 and len(rungs) == 1
    assert rungs[0]["rung"] == 0 and rungs[0]["meets_aims"] and rungs[0]["knots"] == 2
    assert fits[0].info["knots"] == [2, 2] and ladder[0]["chosen"]


def test_more_knots_on_the_same_layout_deviate_less(ladder_fits):
    fits, rungs, _ = ladder_fits[1]
    by_rung = sorted(zip(rungs, fits), key=lambda rf: rf[0]["rung"])
    assert [r["knots"] for r, _ in by_rung] == [2, 4, 6]
    assert not any(r["meets_aims"] for r, _ in by_rung)
    rms = [r["rms_distance_rel"] for r, _ in by_rung]
    assert rms[2] < rms[1] < rms[0]                         # a smooth ellipsoid: refinement pays
    lay = [f.info["layout"] for _, f in by_rung]
    assert all(np.allclose(lay[0]["axis"], x["axis"]) and x["phase"] == lay[0]["phase"] for x in lay)
    # best first: all convex here, none meets the aims, so the smallest deviation ratio leads
    assert rungs[0]["knots"] == 6 and all(r["max_edge_dihedral_deg"] < 180.0 for r in rungs)


def test_graded_end_knots():
    from nurbsfit.solid.faces import _class_knots  # noqa: F401  (the hook under test)
    from nurbsfit.solid.faces import fit_box_faces

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = fit_box_faces(ellipsoid_mesh(2), knots=3, end_knots=1, anisotropic=False)
    for s in f.multipatch.patches:
        for k in s.knots:
            inner = np.unique(np.asarray(k, float))[1:-1]
            assert np.allclose(inner, [0.125, 0.25, 0.5, 0.75, 0.875])   # h = 1/4, halved at both ends
    assert f.info["end_knots"] == 1


def test_cli_records_every_rung_and_no_refine(tmp_path):
    from nurbsfit.cli import main

    src = _write_stl(ellipsoid_mesh(2), tmp_path / "ell.stl")
    for extra, n_rungs in (([], None), (["--no-refine"], 1)):
        out = tmp_path / ("out" + str(len(extra)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rc = main(["solid", str(src), "-o", str(out), "--quiet", "--knots", "2", "--no-improve", *extra])
        assert rc == 0
        ff = json.loads((out / "summary.json").read_text())["faces_fit"]
        acc = ff["accuracy"]
        assert sum(e["chosen"] for e in acc) == 1
        chosen = next(e for e in acc if e["chosen"])
        assert chosen["solid"] == "valid" and ff["meets_aims"] == chosen["meets_aims"]
        assert ff["knots"][0] == chosen["knots"]
        if n_rungs is not None:
            assert len(acc) == n_rungs


class _FakeFit:
    """Stands in for a BoxFacesFit: deviation 0.04/k RMS, 0.2/k max; the paper weights fold at k > 6."""

    def __init__(self, knots, smoothing, **kw):
        self.knots, self.smoothing, self.kw = int(knots), smoothing, kw
        fold = smoothing == "paper" and self.knots > 6
        grow = 1.0 if smoothing == "paper" else 1.1
        self._s = {"max_edge_dihedral_deg": 359.0 if fold else 175.0, "min_edge_dihedral_deg": 60.0,
                   "total": {"rms_distance_rel": grow * 0.04 / self.knots, "max_distance_rel": grow * 0.2 / self.knots}}
        self.info = {"layout": {"axis": 0, "corner_angle_deg": None, "phase": 0.125}, "layouts_tried": [{}]}

    def summary(self):
        return self._s


def test_folding_rung_refitted_with_thin_plate_weight(monkeypatch):
    import nurbsfit.solid.faces as faces
    from nurbsfit.pipeline.solid import REFOLD_SMOOTHING, fit_faces_accurate

    monkeypatch.setattr(faces, "fit_box_faces", lambda mesh, **kw: _FakeFit(**kw))
    fits, rungs, _ = fit_faces_accurate(None, knots=6, steps=(1, 2, 4, 6), max_refits=99)
    tried = [(e["knots"], e["smoothing"]) for e in sorted(rungs, key=lambda e: e["rung"])]
    w = REFOLD_SMOOTHING[0]
    # 7: paper folds and misses (0.0057 RMS): not refitted; 8: paper folds but meets, w is convex
    # and misses (0.0055 RMS); 10: paper folds, w meets the aims: stop
    assert tried == [(6, "paper"), (7, "paper"), (8, "paper"), (8, w), (10, "paper"), (10, w)]
    assert (rungs[0]["knots"], rungs[0]["smoothing"]) == (10, w) and rungs[0]["meets_aims"]
    assert fits[0].knots == 10 and fits[0].smoothing == w
    # without the refit every refined rung folds: two in a row end the climb, the first rung is kept
    fits, rungs, _ = fit_faces_accurate(None, knots=6, steps=(2, 4, 6), max_refits=99, refold_smoothing=())
    assert [e["knots"] for e in sorted(rungs, key=lambda e: e["rung"])] == [6, 8, 10]
    assert rungs[0]["knots"] == 6 and fits[0].knots == 6


class _CrushedFit(_FakeFit):
    """Never folds; one face map crushed (share 0.4); a near-cusp (5°) edge at 8 knots."""

    def __init__(self, knots, smoothing, **kw):
        super().__init__(knots, smoothing, **kw)
        self._s["max_edge_dihedral_deg"] = 175.0
        self._s["min_edge_dihedral_deg"] = 5.0 if self.knots == 8 else 60.0
        self.info["crushed_area_shares"] = [0.4, 0.0, 0.0, 0.0, 0.0, 0.0]
        self.info["reweighted_faces"] = [0] if kw.get("reweight") else []


def test_crushed_faces_reweighted_on_refits_and_near_cusp_climbs_on(monkeypatch):
    import nurbsfit.solid.faces as faces
    from nurbsfit.pipeline.solid import (CRUSHED_AREA_LIMIT, CRUSHED_REWEIGHT_ROUNDS, NEAR_CUSP_DEG, _rung_score,
                                         fit_faces_accurate)

    made = []

    def fake(mesh, **kw):
        made.append(_CrushedFit(**kw))
        return made[-1]

    monkeypatch.setattr(faces, "fit_box_faces", fake)
    # deviation 0.04/k: 8 knots meets the aims (0.005) but has a 5° edge, 10 meets them without one
    fits, rungs, _ = fit_faces_accurate(None, knots=6, steps=(2, 4, 6), max_refits=99)
    assert [f.knots for f in made] == [6, 8, 10]
    assert not made[0].kw.get("reweight")                    # the first rung (layout search) as before
    for f in made[1:]:                                       # refits: the crushed faces' maps spread
        assert f.kw["reweight"] == CRUSHED_REWEIGHT_ROUNDS and f.kw["reweight_crushed"] == CRUSHED_AREA_LIMIT
    assert fits[0].knots == 10 and rungs[0]["reweighted_faces"] == [0]
    assert [e["knots"] for e in rungs] == [10, 8, 6]         # the near-cusp rung only as a fallback
    assert 5.0 < NEAR_CUSP_DEG < 20.0
    # a user-given reweighting is left alone (every face, as asked)
    made.clear()
    fit_faces_accurate(None, knots=6, steps=(2,), max_refits=99, reweight=5)
    assert all(f.kw["reweight"] == 5 and "reweight_crushed" not in f.kw for f in made)
    # a near-cusp rung meeting the aims still beats rungs that miss them
    ok = {"rms_distance_rel": 0.004, "max_distance_rel": 0.02, "max_edge_dihedral_deg": 175.0}
    cusp, miss = dict(ok, min_edge_dihedral_deg=4.0), dict(ok, rms_distance_rel=0.006, min_edge_dihedral_deg=60.0)
    assert _rung_score(cusp, None) < _rung_score(miss, None)
    assert _rung_score(dict(ok, min_edge_dihedral_deg=60.0), None) < _rung_score(cusp, None)


def test_unfold_radii_schedules():
    from nurbsfit.solid.faces import _unfold_radii

    assert _unfold_radii(0.08, 3) == [0.08] * 3                       # one radius, every round
    assert np.allclose(_unfold_radii((0.02, 0.08), 4), [0.02, 0.04, 0.06, 0.08])   # linear
    assert _unfold_radii((0.06, 0.06, 0.07), 5) == [0.06, 0.06, 0.07, 0.07, 0.07]  # per round, last kept


def test_bridge_weights_fall_off_smoothly_to_the_fold():
    from nurbsfit.solid.faces import _bridge_weights

    s = np.linspace(0.0, 2.0, 2001)
    w = _bridge_weights(s, 0.6)
    assert np.all(w[s <= 0.6] == 0.0) and np.all(w[s >= 1.0] == 1.0)
    assert np.all(np.diff(w) >= 0.0)                                  # monotone in the distance
    assert abs(float(_bridge_weights(0.8, 0.6)) - 0.5) < 1e-12        # smoothstep: 1/2 half way
    d = np.diff(w) / np.diff(s)
    assert np.max(np.abs(np.diff(d))) < 0.05 and d.max() <= 1.5 / 0.4 + 1e-9   # C1, slope 3/2 / width
    assert np.array_equal(_bridge_weights(s, 1.0), (s > 1.0).astype(float))   # the hard cut
    assert _bridge_weights(np.array([np.inf]), 0.6)[0] == 1.0          # no fold: full weight


class _DihedralFit(_FakeFit):
    """A "dihedral"-family first rung; its refits fold a face when ``fold_refit``."""

    fold_refit = False

    def __init__(self, knots, smoothing, **kw):
        super().__init__(knots, smoothing, **kw)
        self._s["max_edge_dihedral_deg"] = 178.0
        self.info.update(layout_family="dihedral",
                         n_folded_samples=7 if (self.fold_refit and "unfold" in kw) else 0)


def test_dihedral_layout_refitted_on_its_own_layout(monkeypatch):
    import nurbsfit.solid.faces as faces
    from nurbsfit.pipeline.solid import (DIHEDRAL_BRIDGE_SOFT, DIHEDRAL_MAX_ANISOTROPY, DIHEDRAL_SMOOTHING,
                                         DIHEDRAL_STEPS, fit_faces_accurate)

    made = []

    def fake(mesh, **kw):
        made.append(_DihedralFit(**kw))
        return made[-1]

    monkeypatch.setattr(faces, "fit_box_faces", fake)
    fits, rungs, _ = fit_faces_accurate(None, knots=6, max_refits=99)
    assert [f.knots for f in made] == [6, 6 + DIHEDRAL_STEPS[0]]
    kw = made[1].kw
    assert (kw["cap_fraction"], kw["cuts"], kw["poles"], kw["reweight"]) == ("dihedral", "dihedral", "ray", "auto")
    assert made[1].smoothing == DIHEDRAL_SMOOTHING[0]
    # the refit's bridges: one radius per round, starting narrower than the first fit's and
    # widening to it (a fold that a narrow bridge removes keeps the data around it)
    assert kw["unfold"] == len(faces._UNFOLD_RADII_REFIT) and kw["unfold_radius"] == faces._UNFOLD_RADII_REFIT
    radii = faces._unfold_radii(kw["unfold_radius"], kw["unfold"])
    assert radii[0] < faces._UNFOLD_RADIUS == radii[-1] and radii == sorted(radii)
    assert kw["max_anisotropy"] == DIHEDRAL_MAX_ANISOTROPY
    assert kw["unfold_soft"] == DIHEDRAL_BRIDGE_SOFT is not None   # soft bridges first
    assert fits[0] is made[1] and rungs[0]["knots"] == 6 + DIHEDRAL_STEPS[0] and rungs[0]["folds"] == 0
    # a refit that folds a face is tried with the hard-cut bridges, then with the next weight, and
    # loses to the unfolded first rung however close it fits
    made.clear()
    monkeypatch.setattr(_DihedralFit, "fold_refit", True)
    fits, rungs, _ = fit_faces_accurate(None, knots=6, max_refits=99)
    assert [(f.smoothing, f.kw["unfold_soft"]) for f in made[1:]] == \
        [(w, b) for w in DIHEDRAL_SMOOTHING for b in (DIHEDRAL_BRIDGE_SOFT, None)] and len(DIHEDRAL_SMOOTHING) >= 2
    assert fits[0] is made[0] and rungs[0]["rung"] == 0 and all(e["folds"] == 7 for e in rungs[1:])
    # one refit allowed: the first one is made, the fallbacks are recorded as skipped
    made.clear()
    fits, rungs, _ = fit_faces_accurate(None, knots=6, max_refits=1)
    assert len(made) == 2 and made[1].kw["unfold_soft"] == DIHEDRAL_BRIDGE_SOFT
    assert [e["knots"] for e in rungs if "skipped" in e] == [6 + DIHEDRAL_STEPS[0]]


def test_out_of_budget_the_first_rung_still_gets_its_solid(tmp_path, monkeypatch):
    """Best rung's solid invalid and one solid left: the first rung's faces are built, not the ones between."""
    import dataclasses

    import nurbsfit.pipeline.solid as ps
    from nurbsfit.mesh import write_mesh
    from nurbsfit.solid.faces import fit_box_faces

    path = write_mesh(ellipsoid_mesh(2), tmp_path / "ell.stl")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = fit_box_faces(ellipsoid_mesh(2), knots=2)
    rungs = [{"rung": r, "knots": 2 + r, "max_edge_dihedral_deg": 175.0, "meets_aims": False} for r in (2, 1, 0)]
    monkeypatch.setattr(ps, "fit_faces_accurate", lambda mesh, **kw: ([f, f, f], [dict(e) for e in rungs], []))
    real, built = ps._build_with_init_fallback, []

    def build(fit, path_, quiet, fallback, options):
        built.append(len(built))
        r, tried = real(fit, path_, quiet, False, dict(options, improve=False))
        return (r if len(built) == 2 else dataclasses.replace(r, success=False)), tried

    monkeypatch.setattr(ps, "_build_with_init_fallback", build)
    res, _, _ = ps.solid_from_mesh(path, tmp_path / "out", max_solids=2)
    acc = json.loads((tmp_path / "out" / "summary.json").read_text())["faces_fit"]["accuracy"]
    assert len(built) == 2 and res.success
    chosen = [e for e in acc if e["chosen"]]
    assert len(chosen) == 1 and chosen[0]["rung"] == 0
    assert "solid" in next(e for e in acc if e["rung"] == 2) and "solid" not in next(e for e in acc if e["rung"] == 1)


def test_validity_work_limits_are_counts_not_seconds(monkeypatch):
    """The validity stage gets work limits (make_valid's round / iteration counts) and no time limit."""
    from types import SimpleNamespace

    import nurbsfit.solid
    from nurbsfit.pipeline.solid import FALLBACK_VALIDITY_WORK, FOLDED_VALIDITY_WORK, _build_with_init_fallback

    seen = []

    def fake(faces, **kw):
        seen.append(kw)
        return SimpleNamespace(success=kw.get("init") == "laplace", summary={})

    monkeypatch.setattr(nurbsfit.solid, "build_solid", fake)
    folded = SimpleNamespace(info={"n_folded_samples": 3}, multipatch=None)
    _build_with_init_fallback(folded, "x", True, True, {})
    assert len(seen) == 1 and seen[-1]["validity_options"] == FOLDED_VALIDITY_WORK
    assert seen[-1]["validity_time_limit"] is None and seen[-1]["improve_time_limit"] == float("inf")
    seen.clear()
    _build_with_init_fallback(folded, "x", True, True, {"validity_options": {"max_rounds": 3}})
    assert seen[-1]["validity_options"] == {"max_rounds": 3}           # given limits are the user's
    # unfolded, convex, invalid from elasticity: the other initialisations with the fallback's limits
    seen.clear()
    ok = SimpleNamespace(info={}, multipatch=None, summary=lambda: {"max_edge_dihedral_deg": 170.0})
    res, tried = _build_with_init_fallback(ok, "x", True, True, {})
    assert "validity_options" not in seen[0] and seen[0]["validity_time_limit"] is None
    assert [kw.get("init") for kw in seen] == [None, "laplace"] and res.success
    assert seen[1]["validity_options"] == FALLBACK_VALIDITY_WORK and seen[1]["validity_time_limit"] is None
    assert [t["init"] for t in tried] == ["elasticity", "laplace"]


def test_max_anisotropy_caps_the_long_direction_class():
    """A long shape's class along its length is held at max_anisotropy x knots; the others keep theirs."""
    from nurbsfit.fit.multipatch import parametrize_patches
    from nurbsfit.mesh import TriMesh
    from nurbsfit.solid._cube_layout import require_closed_genus0
    from nurbsfit.solid.faces import _class_knots, _make_layout

    from test_solid_faces import icosphere

    v, f = icosphere(2)
    m = require_closed_genus0(TriMesh(v * np.array([4.0, 1.0, 1.0]), f, name="rod"))
    lay = _make_layout(m, 0, 30.0, 0.125, 1.0 / 6.0)
    params, _ = parametrize_patches(lay["parts"], lay["layout"], method="shape-preserving")
    free = _class_knots(lay["layout"], params, 2, 4, True)[2]
    held = _class_knots(lay["layout"], params, 2, 4, True, max_anisotropy=1.5)[2]
    assert max(free) > 6                                   # the rod's length: more knots than 1.5 x 4
    assert max(held) == 6 and sorted(held)[:2] == sorted(free)[:2]


def _slow_clock(monkeypatch, factor):
    """Every clock of the ``time`` module runs ``factor`` times fast: each step seems ``factor`` x slower."""
    import time

    for name in ("perf_counter", "process_time", "monotonic", "time"):
        real = getattr(time, name)
        t0 = real()
        monkeypatch.setattr(time, name, lambda real=real, t0=t0: t0 + factor * (real() - t0))


def test_ladder_does_not_depend_on_the_clock(monkeypatch):
    """A machine 1000x slower (every clock patched) tries the same rungs and fits the same faces.

    The aims are set out of reach so that the ladder climbs until its refit count is spent; a
    gate in seconds (the CPU budget of the rungs it had before) would cut the slow run short.
    """
    from nurbsfit.pipeline.solid import fit_faces_accurate

    runs = []
    for factor in (1.0, 1000.0):
        with monkeypatch.context() as m:
            if factor != 1.0:
                _slow_clock(m, factor)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                runs.append(fit_faces_accurate(ellipsoid_mesh(2), knots=2, aims={"rms": 1e-6, "max": 1e-6},
                                               max_refits=1, layouts=1))
    (f1, a1, _), (f2, a2, _) = runs
    drop = ("seconds",)
    assert [{k: v for k, v in e.items() if k not in drop} for e in a1] == \
        [{k: v for k, v in e.items() if k not in drop} for e in a2]
    assert sorted(e["knots"] for e in a1 if "skipped" not in e) == [2, 4]        # one refit, the rest skipped
    assert [e["knots"] for e in a1 if "skipped" in e] == [6]
    for g1, g2 in zip(f1, f2):
        for s1, s2 in zip(g1.multipatch.patches, g2.multipatch.patches):
            assert np.array_equal(np.asarray(s1.control_points), np.asarray(s2.control_points))


def test_local_refinement_splits_the_spans_holding_the_deviation():
    """adapted_class_knots splits the span with the most squared deviation per class (an independent
    per-point sum as the oracle), merges the pair with the least; the refit on those knots closes."""
    from nurbsfit.fit.multipatch import direction_classes, seam_defects
    from nurbsfit.solid.faces import _union_distances, adapted_class_knots, fit_box_faces

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = fit_box_faces(ellipsoid_mesh(2), knots=3, anisotropic=False)
    classes = direction_classes(f.layout)
    uvs = [np.clip(np.asarray(q.uv, float), 0.0, 1.0) for q in f.params]
    dists = _union_distances(f.multipatch, [np.asarray(q.mesh.vertices, float) for q in f.params], uvs)
    old = np.array([0.25, 0.5, 0.75])
    assert not any(cls["symmetric"] for cls in classes)
    split = adapted_class_knots(f, split=1)
    merged = adapted_class_knots(f, split=0, merge=1)
    halves = adapted_class_knots(f, split=1, base=[[0.5]] * len(classes))   # another net refined

    def span_sums(cls, inner):
        brk = np.concatenate([[0.0], inner, [1.0]])
        e = np.zeros(len(brk) - 1)
        for (i, d, rev) in cls["members"]:
            for t, dd in zip(uvs[i][:, d], dists[i]):
                t = 1.0 - t if rev else t
                e[min(int(np.searchsorted(brk, t, side="right")) - 1, len(e) - 1)] += dd * dd
        return brk, e

    for c, cls in enumerate(classes):
        brk, e = span_sums(cls, old)
        k = int(np.argmax(e))
        assert np.allclose(split[c], np.sort(np.append(old, 0.5 * (brk[k] + brk[k + 1]))))
        pair = int(np.argmin(e[:-1] + e[1:]))                  # knot between spans pair, pair + 1
        assert np.allclose(merged[c], np.delete(old, pair))
        _, e2 = span_sums(cls, [0.5])
        assert np.allclose(halves[c], [0.25, 0.5] if e2[0] > e2[1] else [0.5, 0.75])
    lay = f.info["layout"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        g = fit_box_faces(ellipsoid_mesh(2), axis=lay["axis"], corner_angle=lay["corner_angle_deg"],
                          phase=lay["phase"], class_knots=split)
    for c, cls in enumerate(classes):
        for (i, d, rev) in cls["members"]:
            inner = np.unique(np.asarray(g.multipatch.patches[i].knots[d], float))[1:-1]
            assert np.allclose(inner, (1.0 - split[c][::-1]) if rev else split[c])
    assert max(s["max_gap"] for s in seam_defects(g.multipatch, g.layout.interfaces)) < 1e-9
    assert g.info["knots_per_direction_class"] == [4] * len(classes)


def test_solid_stages_do_not_depend_on_the_clock(monkeypatch):
    """The validity and improvement stages of the mesh pipeline run on counts: a 1000x slow clock
    repairs the twisted box (4 invalid elements) to the same control points; with a limit in
    seconds (what they had before) the slow clock changes the result, so the comparison can fail."""
    from types import SimpleNamespace

    from nurbsfit.pipeline.solid import _build_with_init_fallback, load_faces

    faces = load_faces("example:twist:6")
    fit = SimpleNamespace(info={}, multipatch=faces, summary=lambda: {"max_edge_dihedral_deg": 170.0})

    def build(factor, **options):
        with monkeypatch.context() as m:
            if factor != 1.0:
                _slow_clock(m, factor)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res, _ = _build_with_init_fallback(fit, "twist", True, False, options)
        return res

    fast, slow = build(1.0), build(1000.0)
    assert fast.success and fast.summary["validity"]["n_invalid_before"] > 0
    assert np.array_equal(np.asarray(fast.volume.control_points), np.asarray(slow.volume.control_points))
    timed = build(1000.0, validity_time_limit=1.0, improve_time_limit=1.0)
    assert not timed.success or not np.array_equal(np.asarray(timed.volume.control_points),
                                                   np.asarray(fast.volume.control_points))


def test_faces_file_path_does_not_depend_on_the_clock(tmp_path, monkeypatch):
    """``nurbsfit solid faces.json`` (six given faces, :func:`solid_from_source`) runs its validity and
    improvement stages on counts as the mesh path does: a 10^6 x slow clock gives the same solid; with
    build_solid's limits in seconds (300 / 120 s, what this path had before) it does not."""
    from nurbsfit.pipeline.solid import load_faces, solid_from_source
    from nurbsfit.spline.io import write_nurbsfit

    src = write_nurbsfit(load_faces("example:twist:6"), tmp_path / "faces.json")

    def build(factor, tag, **options):
        with monkeypatch.context() as m:
            if factor != 1.0:
                _slow_clock(m, factor)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res, _ = solid_from_source(src, tmp_path / tag, **options)
        return res

    fast, slow = build(1.0, "fast"), build(1e6, "slow")
    assert fast.success and fast.summary["validity"]["n_invalid_before"] > 0
    assert np.array_equal(np.asarray(fast.volume.control_points), np.asarray(slow.volume.control_points))
    timed = build(1e6, "timed", validity_time_limit=300.0, improve_time_limit=120.0)
    assert not timed.success or not np.array_equal(np.asarray(timed.volume.control_points),
                                                   np.asarray(fast.volume.control_points))


def test_cli_max_refits(tmp_path, capsys):
    """--max-refits bounds the ladder by a count (0: the first faces only); negative: exit 2, no output."""
    from nurbsfit.cli import main

    src = _write_stl(ellipsoid_mesh(2), tmp_path / "ell.stl")
    bad = tmp_path / "bad"
    assert main(["solid", str(src), "-o", str(bad), "--quiet", "--max-refits", "-1"]) == 2
    assert "--max-refits" in capsys.readouterr().err and not bad.exists()
    out = tmp_path / "out"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(["solid", str(src), "-o", str(out), "--quiet", "--knots", "2", "--no-improve", "--max-refits", "0"])
    assert rc == 0
    acc = json.loads((out / "summary.json").read_text())["faces_fit"]["accuracy"]
    made = [e for e in acc if "skipped" not in e]
    assert [e["rung"] for e in made] == [0] and made[0]["chosen"]
    assert all("refit budget" in e["skipped"] for e in acc if "skipped" in e)
