"""``nurbsfit surface``: outputs, summary keys and numbers checked against the written files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import pictures
from nurbsfit.cli import main
from nurbsfit.commands.surface import summary_keys


@pytest.fixture(scope="module")
def sheet_file(tmp_path_factory):
    from nurbsfit.examples import carpet_sheet
    from nurbsfit.mesh import write_mesh

    path = tmp_path_factory.mktemp("mesh") / "sheet.obj"
    write_mesh(carpet_sheet(n=14, seed=3), path)
    return path


def _recompute(out):
    """RMS/max |S(u_k) − Q_k| from surface.json and parametrization.json (independent of the summary)."""
    from nurbsfit.io.parametrization import read_parametrization
    from nurbsfit.spline.io import read_nurbsfit

    surf = read_nurbsfit(out / "surface.json")
    param = read_parametrization(out / "parametrization.json")
    d = np.linalg.norm(surf.evaluate(np.clip(param.uv, 0, 1)) - param.mesh.vertices, axis=1)
    return surf, param, float(np.sqrt(np.mean(d ** 2))), float(d.max())


def test_fixed_fit_writes_every_output_and_consistent_summary(sheet_file, tmp_path):
    out = tmp_path / "out"
    rc = main(["surface", str(sheet_file), "-o", str(out), "--degrees", "3", "2", "--knots", "3", "4", "--quiet",
               "--objective", "paper"])
    assert rc == 0
    for name in ("surface.json", "parametrization.json", "summary.json", *pictures("deviation.png"), "surface.vtk"):
        assert (out / name).stat().st_size > 0, name
    s = json.loads((out / "summary.json").read_text())
    assert set(summary_keys) <= set(s)
    assert s["degrees"] == [3, 2] and s["interior_knots"] == [3, 4]
    assert s["n_control_points"] == (3 + 3 + 1) * (4 + 2 + 1)
    surf, param, rms, mx = _recompute(out)
    assert s["n_points"] == param.mesh.n_vertices
    assert s["rms_param"] == pytest.approx(rms, rel=1e-9)
    assert s["max_param"] == pytest.approx(mx, rel=1e-9)
    assert s["rms_distance"] <= s["rms_param"] + 1e-15
    V = param.mesh.vertices
    assert s["bbox_diagonal"] == pytest.approx(float(np.linalg.norm(V.max(0) - V.min(0))))
    assert [st["stage"] for st in s["stages"]][:3] == ["parametrize", "prepare", "least-squares"]
    assert s["seed"] == 0 and s["version"]
    # λ of Eq. 30 and the objectives agree with a fresh solve of the same data
    from nurbsfit.fit import LeastSquaresProblem

    sol = LeastSquaresProblem(V, np.clip(param.uv, 0, 1), faces=param.mesh.faces).solve(
        (3, 2), surf.knots, smoothing="paper", residual="exact")
    assert s["lambda"] == pytest.approx(sol.lam, rel=1e-12)
    assert s["f_tilde"] == pytest.approx(sol.f_tilde, rel=1e-9)
    assert s["phi"] == pytest.approx(sol.f_tilde ** (1 / 7), rel=1e-9)
    np.testing.assert_allclose(surf.control_points, sol.control_points, atol=1e-12)


def test_smoothing_value_is_used(sheet_file, tmp_path):
    rc = main(["surface", str(sheet_file), "-o", str(tmp_path), "--degrees", "2", "2", "--knots", "2", "2",
               "--smoothing", "0", "--quiet"])
    assert rc == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["lambda"] == 0.0
    assert s["f"] == pytest.approx(s["rms_param"] ** 2 * s["n_points"], rel=1e-9)


@pytest.mark.parametrize("argv,msg", [
    (["--degrees", "7", "2", "--knots", "2", "2"], "--degrees must be between 1 and 6"),
    (["--degrees", "3", "3", "--knots", "30", "30", "--smoothing", "0"], "1156 control points for only 196 points"),
])
def test_bad_options_exit_2_with_a_message(sheet_file, tmp_path, capsys, argv, msg):
    rc = main(["surface", str(sheet_file), "-o", str(tmp_path), "--quiet", *argv])
    assert rc == 2
    assert msg in capsys.readouterr().err


def test_missing_mesh_exits_2(tmp_path, capsys):
    rc = main(["surface", str(tmp_path / "nope.stl"), "-o", str(tmp_path / "o"), "--degrees", "2", "2",
               "--knots", "1", "1"])
    assert rc == 2
    assert "nope.stl" in capsys.readouterr().err


def test_default_runs_the_hybrid_optimisation_with_the_options(sheet_file, tmp_path, monkeypatch):
    """Without --degrees/--knots the command hands the options to hybrid_fit (contract of the brief)."""
    import nurbsfit.fit.hybrid as hybrid
    from nurbsfit.fit.lsq import resolve_knots

    seen = {}

    def fake_hybrid_fit(problem, **kw):
        seen.update(kw)
        sol = problem.solve((2, 3), resolve_knots((2, 1), (2, 3)), smoothing=kw["smoothing"])
        from nurbsfit.fit.lsq import FitResult, StageRecord

        return FitResult(surface=sol.surface(), metrics={}, solution=sol, seed=kw["seed"],
                         stages=(StageRecord.of_solution("MEP", sol, 0.0, 1),), history={}, evaluations=1)

    def fake_outputs(result, outdir):
        p = outdir / "history.json"
        p.write_text("{}")
        return [p]

    monkeypatch.setattr(hybrid, "hybrid_fit", fake_hybrid_fit)
    import nurbsfit.pipeline.surface as pipeline_surface

    monkeypatch.setattr(pipeline_surface, "write_hybrid_outputs", fake_outputs)
    rc = main(["surface", str(sheet_file), "-o", str(tmp_path), "--quiet", "--population", "12", "--generations",
               "3", "--degree-range", "2", "4", "--knot-range", "1", "3", "--weight-range", "1", "5", "--jobs", "1",
               "--seed", "7", "--no-refine", "--smoothing", "0.01", "--dop-iterations", "17", "--k-max", "length"])
    assert rc == 0
    assert seen == {"degree_range": (2, 4), "knot_range": (1, 3), "weight_range": (1.0, 5.0), "population": 12,
                    "generations": 3, "jobs": 1, "seed": 7, "refine": False, "smoothing": 0.01, "quiet": True,
                    "degrees": None, "n_knots": None, "dop_max_iter": 17, "objective": "scan",
                    "correction": None}
    s = json.loads((tmp_path / "summary.json").read_text())
    prep = [st for st in s["stages"] if st["stage"] == "prepare"][0]
    assert prep["k_max_rule"] == "length" and prep["k_max"] == pytest.approx(1.0 / prep["l_max"] ** 2)
    assert s["degrees"] == [2, 3] and s["interior_knots"] == [2, 1] and s["seed"] == 7
    assert "MEP" in [st["stage"] for st in s["stages"]]
    assert (tmp_path / "history.json").exists()


def test_library_warnings_are_one_line_and_quiet_silences_them(sheet_file, tmp_path, capsys):
    opts = ["--population", "8", "--generations", "2", "--jobs", "1", "--degree-range", "2", "3",
            "--knot-range", "1", "3", "--dop-iterations", "1"]
    assert main(["surface", str(sheet_file), "-o", str(tmp_path / "a"), *opts]) == 0
    err = capsys.readouterr().err
    notes = [ln for ln in err.splitlines() if "stopped before convergence" in ln]
    assert notes and all(ln.startswith("nurbsfit surface: warning: DOP-") for ln in notes)
    assert "warnings.warn" not in err and "ConvergenceWarning" not in err
    assert main(["surface", str(sheet_file), "-o", str(tmp_path / "b"), *opts, "--quiet"]) == 0
    assert "stopped before convergence" not in capsys.readouterr().err


def test_without_smoothing_the_default_lambda_is_hybrid_fits_own(sheet_file, tmp_path, monkeypatch):
    """No --smoothing: the command hands hybrid_fit smoothing=None, so hybrid_fit's default applies (λ̂ N
    for the search, then the roughness cap); with --smoothing the given λ is handed on (test above)."""
    import nurbsfit.fit.hybrid as hybrid
    import nurbsfit.pipeline.surface as pipeline_surface
    from nurbsfit.fit.lsq import FitResult, StageRecord, resolve_knots

    seen = {}

    def fake_hybrid_fit(problem, **kw):
        seen.update(kw)
        sol = problem.solve((2, 2), resolve_knots((1, 1), (2, 2)), smoothing=1e-3)
        return FitResult(surface=sol.surface(), metrics={}, solution=sol, seed=kw["seed"],
                         stages=(StageRecord.of_solution("MEP", sol, 0.0, 1),), history={}, evaluations=1)

    monkeypatch.setattr(hybrid, "hybrid_fit", fake_hybrid_fit)
    monkeypatch.setattr(pipeline_surface, "write_hybrid_outputs", lambda result, outdir: [])
    assert main(["surface", str(sheet_file), "-o", str(tmp_path), "--quiet", "--jobs", "1"]) == 0
    assert "smoothing" in seen and seen["smoothing"] is None
