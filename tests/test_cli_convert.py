"""``nurbsfit convert`` in-process, checked by reading the outputs back with the real readers."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import data_path

from nurbsfit.cli import main
from nurbsfit.io import read_gismo, write_formats
from nurbsfit.spline import SIDES, MultiPatch, Surface, read_nurbsfit, uniform_knots


def _same_geometry(a, b, n=300, seed=0):
    pa = a.patches if isinstance(a, MultiPatch) else (a,)
    pb = b.patches if isinstance(b, MultiPatch) else (b,)
    assert len(pa) == len(pb)
    rng = np.random.default_rng(seed)
    for x, y in zip(pa, pb):
        assert x.domain == y.domain
        uv = np.column_stack([rng.uniform(lo, hi, n) for lo, hi in x.domain])
        ref = x.evaluate(uv)
        assert np.abs(y.evaluate(uv) - ref).max() <= 1e-12 * np.abs(ref).max()


def test_xml_to_json_and_back(tmp_path):
    src = data_path("splines/fichera.xml")
    assert main(["convert", str(src), str(tmp_path / "f.json"), "--quiet"]) == 0
    j = read_nurbsfit(tmp_path / "f.json")
    _same_geometry(read_gismo(src), j)
    assert len(j.interfaces) == 9
    assert main(["convert", str(tmp_path / "f.json"), str(tmp_path / "f.xml"), "--quiet"]) == 0
    x = read_gismo(tmp_path / "f.xml")
    _same_geometry(j, x)
    assert x.interfaces == j.interfaces


def test_xml_to_step_iges_and_back(tmp_path, capsys):
    pytest.importorskip("OCP", reason="STEP/IGES need the extra 'cad'")
    src = data_path("splines/duck_brep_gismo.xml")
    duck = read_gismo(src)
    for name in ("duck.step", "duck.igs"):
        assert main(["convert", str(src), str(tmp_path / name)]) == 0
        assert "6 surfaces" in capsys.readouterr().out
        assert main(["convert", str(tmp_path / name), str(tmp_path / (name + ".json")), "--quiet"]) == 0
        _same_geometry(duck, read_nurbsfit(tmp_path / (name + ".json")))


def test_volume_to_step_needs_boundary(tmp_path, capsys):
    pytest.importorskip("OCP", reason="STEP/IGES need the extra 'cad'")
    src = data_path("splines/GshapedVolume.xml")
    assert main(["convert", str(src), str(tmp_path / "g.step")]) == 2
    assert "--boundary" in capsys.readouterr().err
    assert not (tmp_path / "g.step").exists()
    assert main(["convert", str(src), str(tmp_path / "g.step"), "--boundary", "--quiet"]) == 0
    from nurbsfit.io import read_step

    faces = read_step(tmp_path / "g.step")
    vol = read_gismo(src)
    assert len(faces) == 6
    for side, f in zip(SIDES, faces):
        _same_geometry(vol.boundary(side), f)


def test_to_vtu_cell_counts(tmp_path):
    import meshio

    src = data_path("splines/GshapedVolume.xml")
    assert main(["convert", str(src), str(tmp_path / "g.vtu"), "--samples", "1", "--quiet"]) == 0
    vol = read_gismo(src)
    n_el = np.prod([np.unique(t).size - 1 for t in vol.knots])
    assert meshio.read(tmp_path / "g.vtu").cells_dict["hexahedron"].shape[0] == n_el
    pc = data_path("splines/deepdrawingC_pointcloud_gismo.xml")
    assert main(["convert", str(pc), str(tmp_path / "pc.vtu"), "--quiet"]) == 0
    m = meshio.read(tmp_path / "pc.vtu")
    np.testing.assert_allclose(m.points, read_gismo(pc).points)


@pytest.mark.parametrize("src_name, dst_name, msg", [
    ("a.vtu", "a.json", "can be written but not read back"),
    ("a.obj", "a.json", "cannot tell the format"),
    ("missing.json", "a.xml", "does not exist"),
])
def test_impossible_conversions(tmp_path, capsys, src_name, dst_name, msg):
    src = tmp_path / src_name
    if not src_name.startswith("missing"):
        src.write_text("x")
    assert main(["convert", str(src), str(tmp_path / dst_name)]) == 2
    assert msg in capsys.readouterr().err


def test_point_cloud_to_json_refused(tmp_path, capsys):
    pc = data_path("splines/deepdrawingC_pointcloud_gismo.xml")
    assert main(["convert", str(pc), str(tmp_path / "pc.json")]) == 2
    assert "not point clouds" in capsys.readouterr().err


def test_write_formats_default_and_named(tmp_path):
    s = Surface((uniform_knots(2, 1), uniform_knots(3, 0)), (2, 3),
                       np.random.default_rng(0).normal(size=(4, 4, 3)))
    written, notes = write_formats(s, tmp_path / "all", "surf")
    try:
        import OCP  # noqa: F401
        expected = [".iges", ".json", ".step", ".vtu", ".xml"]
        assert notes == []
    except ImportError:
        expected = [".json", ".vtu", ".xml"]
        assert any("nurbsfit[cad]" in n for n in notes)
    assert sorted(p.suffix for p in written) == expected
    for p in written:
        if p.suffix in (".json", ".xml"):
            _same_geometry(s, read_nurbsfit(p) if p.suffix == ".json" else read_gismo(p))
    written, _ = write_formats(s, tmp_path / "two", "surf", formats="xml,json")
    assert [p.name for p in written] == ["surf.xml", "surf.json"]
    from nurbsfit.errors import InputError

    with pytest.raises(InputError, match="unknown output format 'dwg'"):
        write_formats(s, tmp_path / "bad", "surf", formats="xml,dwg")


def test_write_formats_volume(tmp_path):
    vol = read_gismo(data_path("splines/GshapedVolume.xml"))
    written, notes = write_formats(vol, tmp_path, "vol")
    names = sorted(p.name for p in written)
    assert {"vol.json", "vol.xml", "vol.vtu"} <= set(names)
    if "vol.step" in names:
        assert any("boundary surfaces" in n for n in notes)


def test_match_interfaces_option(tmp_path):
    src = data_path("splines/duck_brep_gismo.xml")
    assert main(["convert", str(src), str(tmp_path / "d.json"), "--match-interfaces", "--quiet"]) == 0
    d = read_nurbsfit(tmp_path / "d.json")
    from nurbsfit.io import match_interfaces

    assert list(d.interfaces) == list(match_interfaces(read_gismo(src)).interfaces)
    assert d.interfaces != read_gismo(src).interfaces  # the file's stored topology is not the geometry's


def test_io_imports_optional_dependencies_lazily():
    import subprocess
    import sys

    code = ("import sys, nurbsfit.io, nurbsfit.commands.convert; "
            "print(sorted(m for m in ('OCP', 'pygismo', 'meshio') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
