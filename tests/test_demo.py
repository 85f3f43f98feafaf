"""``nurbsfit demo``: reconstructs the generated scan and writes the outputs (a smaller scan, ``--n``,
keeps the suite quick; the full 24k-point demo is timed by ``make demo``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import pictures
from nurbsfit.cli import main
from nurbsfit.commands.surface import summary_keys


def test_demo_writes_outputs_that_match_the_example(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(["demo", "--n", "40"])
    assert rc == 0
    out = tmp_path / "demo-out"
    assert str(out) in capsys.readouterr().out
    for name in ("surface.json", "parametrization.json", "summary.json", *pictures("deviation.png"), "surface.vtk"):
        assert (out / name).stat().st_size > 0, name
    s = json.loads((out / "summary.json").read_text())
    assert set(summary_keys) <= set(s)
    from nurbsfit.examples import scan_sheet
    from nurbsfit.spline.io import read_nurbsfit

    mesh = scan_sheet(n_u=40, n_v=40, seed=0)
    assert s["n_points"] == mesh.n_vertices
    surf = read_nurbsfit(out / "surface.json")
    from nurbsfit.fit import point_distances
    from nurbsfit.io.parametrization import read_parametrization

    param = read_parametrization(out / "parametrization.json")
    np.testing.assert_allclose(param.mesh.vertices, mesh.vertices)
    d = point_distances(surf, mesh.vertices, np.clip(param.uv, 0, 1))
    # the summary's Newton projections start from the corrected parameters, these from the map's:
    # the same closest points to the projection's tolerance
    assert s["rms_distance"] == pytest.approx(float(np.sqrt(np.mean(d ** 2))), rel=1e-6)
    assert s["rms_distance_rel"] < 0.005         # a close reconstruction of the panel
    assert min(s["degrees"]) >= 2 and s["n_points"] / s["n_control_points"] >= 8   # CAD-grade defaults


def test_demo_runs_the_hybrid_main_job_and_beats_one_fixed_fit(tmp_path, capsys):
    hyb, lsq = tmp_path / "hyb", tmp_path / "lsq"
    assert main(["demo", "-o", str(hyb), "--quiet", "--n", "40"]) == 0
    assert main(["demo", "-o", str(lsq), "--quiet", "--n", "40", "--least-squares", "--knots", "4", "4"]) == 0
    for name in (*pictures("convergence.png"), "history.json"):
        assert (hyb / name).stat().st_size > 0
    s_h = json.loads((hyb / "summary.json").read_text())
    s_l = json.loads((lsq / "summary.json").read_text())
    assert [st["stage"] for st in s_h["stages"] if st["stage"] in ("MEP", "DOP-I", "DOP-II")] == \
        ["MEP", "DOP-I", "DOP-II"]
    f = [st["f_tilde"] for st in s_h["stages"] if st["stage"] in ("MEP", "DOP-I", "DOP-II")]
    # the optimised surface is closer to the points than a fixed 4x4-knot fit ...
    assert s_h["rms_distance"] < s_l["rms_distance"]
    # ... and than uniform knots with its own degrees and net (same objective, Eq. 30/34): the search paid off
    from nurbsfit.fit import LeastSquaresProblem, point_distances
    from nurbsfit.fit.lsq import resolve_knots
    from nurbsfit.io.parametrization import read_parametrization

    par = read_parametrization(hyb / "parametrization.json")
    prob = LeastSquaresProblem(par.mesh.vertices, np.clip(par.uv, 0, 1), k_max="length")
    degrees = tuple(s_h["degrees"])
    uni = prob.solve(degrees, resolve_knots(tuple(s_h["interior_knots"]), degrees), smoothing=s_h["lambda"])
    d = point_distances(uni.surface(), prob.points, prob.uv)
    assert s_h["rms_distance"] < float(np.sqrt(np.mean(d * d)))
    # the scan objective's f̃_s = f / (N L_max²) of DOP-II (before the correction) beats uniform knots
    assert f[2] < uni.f_tilde / prob.n_points


def test_demo_runs_with_one_blas_thread_and_restores_the_count(monkeypatch):
    # the demo's parent runs at one OpenBLAS thread (as make demo / the tests set it), then puts back
    # whatever count the process had; checked through OpenBLAS's own getter
    from nurbsfit.commands import demo
    from nurbsfit.fit.search import _blas_threads, _openblas_controls

    ctl = _openblas_controls()
    if not ctl or any(g is None for _, g in ctl):
        pytest.skip("no OpenBLAS with a thread-count getter is loaded")
    old = [g() for _, g in ctl]
    try:
        for s, _ in ctl:
            s(2)
        assert [g() for _, g in ctl] == [2] * len(ctl)
        seen = []
        monkeypatch.setattr(demo, "_run", lambda args: seen.append([g() for _, g in ctl]) or 0)
        assert demo.run(None) == 0
        assert seen == [[1] * len(ctl)]
        assert [g() for _, g in ctl] == [2] * len(ctl)
        with pytest.raises(RuntimeError):
            with _blas_threads(1):
                raise RuntimeError("restored on errors too")
        assert [g() for _, g in ctl] == [2] * len(ctl)
    finally:
        for (s, _), k in zip(ctl, old):
            s(k)
