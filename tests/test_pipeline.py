"""The orchestration layer (nurbsfit.pipeline, nurbsfit.report): stages on values, files and pictures at the edge.

Properties checked: without matplotlib every command still succeeds, writes every
output except its PNGs and warns once; the stage packages (param, fit, solid) run
with matplotlib blocked and write no file; the report functions say which extra
to install; ``build_solid`` takes values only.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from nurbsfit.errors import InputError, MissingDependencyError, NurbsfitWarning

SRC = Path(__file__).resolve().parents[1] / "src" / "nurbsfit"

_BLOCK = "import sys\nsys.modules['matplotlib'] = None\nsys.modules['mpl_toolkits'] = None\n"


def _run_python(code: str, cwd, *args) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(SRC.parent) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OPENBLAS_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=900)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    from nurbsfit.examples import carpet_sheet
    from nurbsfit.mesh import write_mesh
    from nurbsfit.examples.surfaces import saddle_surface

    from test_fit_multipatch import grid_patches

    d = tmp_path_factory.mktemp("inputs")
    sheet = d / "sheet.obj"
    write_mesh(carpet_sheet(n=10, seed=3), sheet)
    patches = []
    for k, m in enumerate(grid_patches(saddle_surface, (1, 2), 7, jitter=0.1)):
        p = d / f"p{k}.ply"
        write_mesh(m, p)
        patches.append(str(p))
    return {"sheet": str(sheet), "patches": patches}


_COMMANDS_SCRIPT = _BLOCK + textwrap.dedent("""
    import contextlib, io, json, warnings
    warnings.simplefilter("always")          # a second warning would show, not be deduplicated
    from nurbsfit.cli import main

    inp = json.loads(sys.argv[1])
    runs = {
        "surface": ["surface", inp["sheet"], "-o", "surface", "--degrees", "2", "2", "--knots", "2", "2",
                    "--formats", "json,xml"],
        "hybrid": ["surface", inp["sheet"], "-o", "hybrid", "--population", "6", "--generations", "2",
                   "--jobs", "1", "--degree-range", "2", "3", "--knot-range", "1", "2", "--no-refine"],
        "solid": ["solid", "example:bulge:4", "-o", "solid", "--no-improve"],
        "patches": ["patches", *inp["patches"], "-o", "patches", "--degrees", "2", "2", "--knots", "1", "1",
                    "--formats", "json"],
        "parametrize": ["parametrize", inp["sheet"], "-o", "param"],
        "segment": ["segment", inp["sheet"], "-o", "segment"],
        "demo": ["demo", "-o", "demo", "--least-squares", "--n", "20", "--knots", "2", "2"],
    }
    result = {}
    for name, argv in runs.items():
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(argv)
        result[name] = {"rc": rc, "err": err.getvalue()}
    result["matplotlib_imported"] = sys.modules.get("matplotlib") is not None
    print(json.dumps(result))
""")


def test_every_command_runs_without_matplotlib_and_warns_once(tmp_path, inputs):
    proc = _run_python(_COMMANDS_SCRIPT, tmp_path, json.dumps(inputs))
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res.pop("matplotlib_imported") is False
    expected = {  # folder -> (files written, PNGs skipped)
        "surface": ({"surface.json", "parametrization.json", "summary.json", "surface.vtk", "surface.xml"},
                    {"deviation.png"}),
        "hybrid": ({"surface.json", "parametrization.json", "summary.json", "surface.vtk", "history.json"},
                   {"deviation.png", "convergence.png"}),
        "solid": ({"volume.json", "volume.vtu", "summary.json"}, {"quality.png"}),
        "patches": ({"surface.json", "summary.json"}, {"deviation.png"}),
        "param": ({"parametrization.json"}, {"parametrization.png"}),
        "segment": ({"segments.json"}, {"segments.png"}),
        "demo": ({"surface.json", "parametrization.json", "summary.json", "surface.vtk"}, {"deviation.png"}),
    }
    folders = {"parametrize": "param"}
    for name, r in res.items():
        assert r["rc"] == 0, (name, r["err"])
        files, skipped = expected[folders.get(name, name)]
        out = tmp_path / folders.get(name, name)
        present = {p.name for p in out.iterdir()}
        assert files <= present, (name, present)
        assert not {p for p in present if p.endswith(".png")}, (name, present)
        warned = [ln for ln in r["err"].splitlines() if "matplotlib" in ln]
        assert len(warned) == 1, (name, r["err"])      # one line for all the pictures of a run
        assert warned[0].startswith(f"nurbsfit {name.replace('hybrid', 'surface')}: warning: skipped ")
        assert "pip install 'nurbsfit[viz]'" in warned[0]
        assert all(s in warned[0] for s in skipped)
    summary = json.loads((tmp_path / "solid" / "summary.json").read_text())
    assert "quality.png" not in summary["files"] and "volume.vtu" in summary["files"]


_STAGES_SCRIPT = _BLOCK + textwrap.dedent("""
    import os, json
    import numpy as np
    from nurbsfit.examples import carpet_sheet, deformed_box
    from nurbsfit.param import parametrize
    from nurbsfit.fit import LeastSquaresProblem, fit_surface, hybrid_fit
    from nurbsfit.solid import build_solid

    param = parametrize(carpet_sheet(n=8, seed=1))
    pts, uv = np.asarray(param.mesh.vertices), np.clip(np.asarray(param.uv), 0, 1)
    fit = fit_surface(pts, uv, degrees=(2, 2), n_knots=(2, 2))
    hyb = hybrid_fit(LeastSquaresProblem(pts, uv), degree_range=(2, 2), knot_range=(1, 2), population=4,
                     generations=1, jobs=1, refine=False, quiet=True, seed=0)
    solid = build_solid(deformed_box("bulge", n_control=4), improve=False)
    print(json.dumps({"files": sorted(os.listdir(".")), "solid": bool(solid.success),
                      "hybrid_stages": [s.name for s in hyb.stages],
                      "loaded": sorted(m for m in sys.modules if m.startswith(("nurbsfit.report",
                                                                              "nurbsfit.pipeline",
                                                                              "nurbsfit.commands",
                                                                              "matplotlib")))}))
""")


def test_stages_run_on_values_without_matplotlib_and_write_nothing(tmp_path):
    proc = _run_python(_STAGES_SCRIPT, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["files"] == []                     # no stage wrote into the working folder
    assert res["solid"] is True and res["hybrid_stages"] == ["MEP", "correction"]
    assert res["loaded"] == ["matplotlib"]        # only the blocking entry: no report, pipeline or commands


@pytest.mark.parametrize("package", ["param", "fit", "solid"])
def test_stage_packages_hold_no_file_or_picture_code(package):
    """Grep: the stage packages neither draw nor write files (the orchestration layer does)."""
    banned = ("matplotlib", "_atomic", "write_json", "write_text(", "read_text(", "savefig", "meshio",
              "read_mesh(", "read_any", "read_nurbsfit", "write_nurbsfit")
    hits = []
    for path in sorted((SRC / package).rglob("*.py")):
        for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            code = line.split("#", 1)[0]
            if any(b in code for b in banned) and "nurbsfit.mesh.read_mesh" not in code:
                hits.append(f"{path.relative_to(SRC)}:{lineno}: {line.strip()}")
    assert hits == []


def _block_matplotlib(monkeypatch):
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith(("matplotlib.", "mpl_toolkits"))]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)


def test_report_functions_name_the_extra_without_matplotlib(monkeypatch, tmp_path):
    from nurbsfit import report

    _block_matplotlib(monkeypatch)
    with pytest.raises(MissingDependencyError, match=r"'matplotlib' is needed for deviation.png.*nurbsfit\[viz\]"):
        report.deviation_png(np.zeros((3, 3)), np.array([[0, 1, 2]]), np.zeros(3), tmp_path / "d.png")
    with pytest.raises(MissingDependencyError, match="convergence.png"):
        report.convergence_png({}, tmp_path / "c.png")
    assert list(tmp_path.iterdir()) == []


def test_pictures_skip_and_warn_once_for_all_skipped(monkeypatch, tmp_path):
    from nurbsfit import report
    from nurbsfit.pipeline._common import Pictures, draw

    _block_matplotlib(monkeypatch)
    with pytest.warns(NurbsfitWarning) as rec:
        with Pictures() as pics:
            assert pics.draw(report.convergence_png, {}, tmp_path / "a.png") is None
            assert draw(report.quality_png, {}, tmp_path / "b.png") is None   # the module function: same context
    assert len(rec) == 1
    msg = str(rec[0].message)
    assert msg.startswith("skipped a.png, b.png:") and "nurbsfit[viz]" in msg
    with pytest.raises(MissingDependencyError):   # outside a context: the error itself
        draw(report.convergence_png, {}, tmp_path / "c.png")


def test_pictures_are_drawn_with_matplotlib(tmp_path):
    """With matplotlib the report functions write a PNG (magic bytes) atomically and return its path."""
    pytest.importorskip("matplotlib", reason="the PNGs need the extra 'viz'")
    from nurbsfit import report

    rng = np.random.default_rng(0)
    m = {"det_j": rng.random((2, 2, 2, 8)) + 0.1, "condition": rng.random((2, 2, 2, 8)) + 1,
         "oddy": rng.random((2, 2, 2, 8)), "orthogonality": rng.random((2, 2, 2, 8))}
    paths = [report.quality_png({"initial": m}, tmp_path / "q.png"),
             report.convergence_png({"mep": {"best_phi": [3, 2, 1], "mean_phi": [4, 3, 2]}, "dop1": [2, 1.5]},
                                    tmp_path / "c.png")]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.png", "q.png"]


def test_build_solid_takes_values_not_paths(tmp_path):
    from nurbsfit.pipeline import load_faces
    from nurbsfit.solid import build_solid

    with pytest.raises(InputError, match="faces must be six boundary surfaces.*load_faces") as exc:
        build_solid("example:plain")
    assert exc.value.parameter == "faces"
    faces = load_faces("example:plain:4")
    r = build_solid(faces, name="example:plain:4", improve=False)
    assert r.success and r.summary["input"] == "example:plain:4"


def test_solid_from_source_matches_the_stage_on_values(tmp_path):
    """The pipeline adds only files: same volume as build_solid on the loaded faces."""
    from nurbsfit.examples import deformed_box
    from nurbsfit.pipeline import solid_from_source
    from nurbsfit.solid import build_solid
    from nurbsfit.spline.io import read_nurbsfit

    result, written = solid_from_source("example:bulge:4", tmp_path / "o", improve=False)
    direct = build_solid(deformed_box("bulge", n_control=4), improve=False)
    V = read_nurbsfit(tmp_path / "o" / "volume.json")
    np.testing.assert_allclose(V.control_points, direct.volume.control_points, atol=1e-12)
    assert [p.name for p in written][-1] == "summary.json"
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["input"] == "example:bulge:4"


def test_reconstruct_takes_keywords_and_names_parameters(tmp_path):
    from nurbsfit.examples import carpet_sheet
    from nurbsfit.pipeline import reconstruct

    mesh = carpet_sheet(n=8, seed=0)
    with pytest.raises(InputError, match="degree_range must satisfy") as exc:
        reconstruct(mesh, tmp_path / "x", degree_range=(0, 9))
    assert exc.value.parameter == "degree_range"
    assert not (tmp_path / "x").exists()         # refused before any file is written
    run = reconstruct(mesh, tmp_path / "y", degrees=(2, 2), knots=(1, 1), smoothing=0.0, formats="")
    from nurbsfit.fit import LeastSquaresProblem
    from nurbsfit.fit.lsq import resolve_knots

    # the same least-squares fit as the stage called directly on the parametrization's values
    from nurbsfit.io.parametrization import read_parametrization

    par = read_parametrization(tmp_path / "y" / "parametrization.json")
    sol = LeastSquaresProblem(par.mesh.vertices, np.clip(par.uv, 0, 1)).solve(
        (2, 2), resolve_knots((1, 1), (2, 2)), smoothing=0.0)
    np.testing.assert_allclose(run.surface.control_points, sol.control_points, atol=1e-10)
    assert run.summary["mode"] == "least squares" and run.summary["lambda"] == 0.0
