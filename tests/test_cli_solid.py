"""``nurbsfit solid`` end to end: outputs, summary, exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import pictures
from nurbsfit.cli import main
from nurbsfit.solid.boundary import SIDES
from nurbsfit.spline import MultiPatch, Volume, greville, uniform_knots
from nurbsfit.spline.io import read_nurbsfit, write_nurbsfit


def test_solid_example_writes_all_outputs(tmp_path):
    out = tmp_path / "out"
    rc = main(["solid", "example:twist:6", "-o", str(out), "--quiet", "--formats", "xml"])
    assert rc == 0
    for name in ("volume.json", "volume.vtu", *pictures("quality.png"), "summary.json"):
        assert (out / name).stat().st_size > 0
    s = json.loads((out / "summary.json").read_text())
    assert s["is_valid"] and s["certified"]
    for stage in ("initial", "valid", "improved"):
        assert {"min_bezier_coefficient", "sampled_min_det_j", "n_invalid_elements", "quality"} <= set(s[stage])
    assert s["improved"]["min_bezier_coefficient"] > 0 and s["improved"]["sampled_min_det_j"] > 0
    assert set(s["seconds"]) >= {"faces", "initialise", "validity", "improve", "outputs"}
    assert set(s["metric_table"]["improved"]) >= {"det_j_min", "det_j_max", "condition_mean", "condition_std",
                                                   "oddy_mean", "oddy_std", "orthogonality_mean",
                                                   "orthogonality_std"}
    # the written volume is the improved one: its Bézier bound is the summary's
    from nurbsfit.solid.jacobian import min_bezier_coefficient

    V = read_nurbsfit(out / "volume.json")
    assert isinstance(V, Volume) and not V.rational
    assert min_bezier_coefficient(V) == pytest.approx(s["improved"]["min_bezier_coefficient"], rel=1e-12)
    from nurbsfit.io import read_gismo

    np.testing.assert_allclose(read_gismo(out / "volume.xml").control_points, V.control_points, atol=1e-12)
    import meshio

    m = meshio.read(out / "volume.vtu")
    names = set(m.cell_data)
    assert {"det_J", "condition", "oddy", "orthogonality"} <= names


def _folded_edge_box(tmp_path):
    """A box whose face v0 folds back over its edge u = 0: det J < 0 there whatever the interior."""
    n, p = 5, 2
    t = uniform_knots(p, n - p - 1)
    G = np.stack(np.meshgrid(*[greville(t, p)] * 3, indexing="ij"), axis=-1)
    V = Volume((t, t, t), (p, p, p), G)
    faces = [V.boundary(s) for s in SIDES]
    cp = np.array(faces[2].control_points)  # v0, parametrised by (u, w)
    cp[1, 1:-1, 0] = -0.3  # the row next to the edge u = 0 goes beyond it
    faces[2] = faces[2].with_control_points(cp)
    path = tmp_path / "folded.json"
    write_nurbsfit(MultiPatch(tuple(faces)), path)
    return path


def test_unfixable_input_exits_3_with_a_summary_and_no_volume(tmp_path, capsys):
    src = _folded_edge_box(tmp_path)
    out = tmp_path / "bad"
    rc = main(["solid", str(src), "-o", str(out), "--quiet", "--no-improve"])
    assert rc == 3
    assert not (out / "volume.json").exists()
    s = json.loads((out / "summary.json").read_text())
    assert s["is_valid"] is False and s["status"].startswith("invalid")
    assert s["valid"] is None and s["improved"] is None
    assert "could not be made valid" in capsys.readouterr().err


def test_bad_input_exits_2(tmp_path, capsys):
    assert main(["solid", "example:sphere", "-o", str(tmp_path / "x"), "--quiet"]) == 2
    assert "unknown example" in capsys.readouterr().err
    assert main(["solid", "example:plain", "-o", str(tmp_path / "x"), "--quiet", "--techniques", "D,X"]) == 2
    assert main(["solid", str(tmp_path / "missing.json"), "-o", str(tmp_path / "x"), "--quiet"]) == 2


def test_load_faces_from_gismo_xml_and_from_a_volume(tmp_path):
    from conftest import data_path
    from nurbsfit.pipeline import load_faces
    from nurbsfit.solid import box_from_faces

    duck = load_faces(str(data_path("splines/duck_brep_gismo.xml")))
    assert len(duck) == 6 and box_from_faces(duck).n_control == (18, 12, 8)
    t = uniform_knots(2, 2)
    G = np.stack(np.meshgrid(*[greville(t, 2)] * 3, indexing="ij"), axis=-1)
    V = Volume((t, t, t), (2, 2, 2), G * [1.0, 2.0, 3.0])
    write_nurbsfit(V, tmp_path / "v.json")
    box = box_from_faces(load_faces(str(tmp_path / "v.json")))
    np.testing.assert_allclose(box.net[box.boundary_mask()], np.array(V.control_points)[box.boundary_mask()])


def test_solid_from_a_step_box(tmp_path):
    """Six faces of a CAD box (STEP, the 'cad' extra) give the exact box."""
    pytest.importorskip("OCP", reason="STEP needs the extra 'cad'")
    from OCP import STEPControl
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
    from OCP.gp import gp_Pnt

    from nurbsfit.io.cad import _enum

    shape = BRepPrimAPI_MakeBox(gp_Pnt(1.0, 0.0, 0.0), 2.0, 1.0, 0.5).Shape()
    w = STEPControl.STEPControl_Writer()
    w.Transfer(shape, _enum(STEPControl, "STEPControl_StepModelType", "STEPControl_AsIs"))
    w.Write(str(tmp_path / "box.step"))
    out = tmp_path / "o"
    assert main(["solid", str(tmp_path / "box.step"), "-o", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    q = s["improved"]["quality"]
    assert q["det_j_min"] == pytest.approx(1.0, rel=1e-9) and q["det_j_max"] == pytest.approx(1.0, rel=1e-9)
    assert q["orthogonality_mean"] == pytest.approx(1.0, rel=1e-12)
