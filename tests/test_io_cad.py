"""STEP/IGES through OpenCascade: files we write, read back by OpenCascade itself."""

from __future__ import annotations

import builtins

import numpy as np
import pytest
from conftest import data_path

from nurbsfit.errors import InputError, MissingDependencyError
from nurbsfit.io import read_gismo, read_iges, read_step, write_iges, write_step
from nurbsfit.spline import MultiPatch, Surface, knots_from_interior, uniform_knots

pytest.importorskip("OCP", reason="OpenCascade (extra 'cad') is needed for STEP/IGES")

from nurbsfit.io.cad import _s  # noqa: E402


def _occ_faces(path):
    """Faces of a file as read by OpenCascade's own STEP/IGES readers (the oracle)."""
    from OCP.BRep import BRep_Tool
    from OCP.IGESControl import IGESControl_Reader
    from OCP.STEPControl import STEPControl_Reader
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    reader = STEPControl_Reader() if str(path).endswith(".step") else IGESControl_Reader()
    reader.ReadFile(str(path))
    reader.TransferRoots()
    exp = TopExp_Explorer(reader.OneShape(), TopAbs_FACE)
    out = []
    while exp.More():
        out.append(_s(BRep_Tool, "Surface")(_s(TopoDS, "Face")(exp.Current())))
        exp.Next()
    return out


def _occ_eval(surf, uv):
    return np.array([[p.X(), p.Y(), p.Z()] for p in (surf.Value(float(u), float(v)) for u, v in uv)])


def _random_surface(seed, rational):
    rng = np.random.default_rng(seed)
    p, q = (int(d) for d in rng.integers(1, 5, size=2))
    tu = knots_from_interior(p, np.sort(rng.uniform(-1.0, 3.0, size=int(rng.integers(0, 5)))), domain=(-1.0, 3.0))
    tv = uniform_knots(q, int(rng.integers(0, 4)), domain=(0.0, 10.0))
    n = (tu.size - p - 1, tv.size - q - 1)
    cp = rng.normal(scale=50.0, size=n + (3,))
    if rational:
        return Surface((tu, tv), (p, q), cp, rng.uniform(0.2, 5.0, size=n))
    return Surface((tu, tv), (p, q), cp)


def _params(surface, n, seed):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(a, b, n) for a, b in surface.domain])


@pytest.mark.parametrize("fmt", ["step", "iges"])
@pytest.mark.parametrize("rational", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_written_file_read_by_opencascade_agrees(tmp_path, fmt, rational, seed):
    s = _random_surface(seed, rational)
    path = tmp_path / f"s.{fmt}"
    (write_step if fmt == "step" else write_iges)(s, path)
    (occ,) = _occ_faces(path)
    from nurbsfit.io.cad import _downcast_bspline

    bs = _downcast_bspline(occ)
    assert bs is not None
    assert (bs.UDegree(), bs.VDegree()) == s.degrees
    assert bool(bs.IsURational() or bs.IsVRational()) == rational
    uv = _params(s, 1000, seed)
    ours = s.evaluate(uv)
    err = np.abs(_occ_eval(occ, uv) - ours).max() / np.abs(ours).max()
    assert err < 1e-9
    # knots, weights and control points kept
    back = (read_step if fmt == "step" else read_iges)(path)[0]
    assert type(back) is type(s) and back.degrees == s.degrees and back.rational == rational
    for a, b in zip(back.knots, s.knots):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(back._weights_or_ones(), s._weights_or_ones(), rtol=1e-12)
    np.testing.assert_allclose(back.control_points, s.control_points, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("fmt", ["step", "iges"])
def test_multipatch_duck_round_trip(tmp_path, fmt):
    mp = read_gismo(data_path("splines/duck_brep_gismo.xml"))
    path = tmp_path / f"duck.{fmt}"
    (write_step if fmt == "step" else write_iges)(mp, path)
    occ = _occ_faces(path)
    assert len(occ) == len(mp.patches) == 6
    for k, (patch, face) in enumerate(zip(mp.patches, occ)):
        uv = _params(patch, 1000, k)
        ours = patch.evaluate(uv)
        assert np.abs(_occ_eval(face, uv) - ours).max() / np.abs(ours).max() < 1e-9
    back = (read_step if fmt == "step" else read_iges)(path)
    assert len(back) == 6
    for a, b in zip(back, mp.patches):
        np.testing.assert_allclose(a.control_points, b.control_points, rtol=0, atol=1e-12)


def test_step_contains_rational_bspline_surface_entities(tmp_path):
    s = _random_surface(3, rational=True)
    text = write_step(s, tmp_path / "r.step").read_text()
    assert "B_SPLINE_SURFACE_WITH_KNOTS" in text and "RATIONAL_B_SPLINE_SURFACE" in text
    text = write_step(_random_surface(3, rational=False), tmp_path / "b.step").read_text()
    assert "B_SPLINE_SURFACE_WITH_KNOTS" in text and "RATIONAL_B_SPLINE_SURFACE" not in text


def test_iges_entity_128(tmp_path):
    text = write_iges(_random_surface(4, rational=True), tmp_path / "r.iges").read_text()
    de = [line for line in text.splitlines() if line[72:73] == "D"]
    assert de and all(int(line[:8]) == 128 for line in de)


def test_cad_box_faces_become_outward_bspline_surfaces(tmp_path):
    """Six planar faces drawn in a CAD system (an OpenCascade box) feed nurbsfit as B-splines."""
    from OCP import STEPControl
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
    from OCP.gp import gp_Pnt

    from nurbsfit.io.cad import _enum

    lo, size = np.array([1.0, 2.0, 3.0]), np.array([2.0, 3.0, 4.0])
    box = BRepPrimAPI_MakeBox(gp_Pnt(*lo), *size).Shape()
    w = STEPControl.STEPControl_Writer()
    w.Transfer(box, _enum(STEPControl, "STEPControl_StepModelType", "STEPControl_AsIs"))
    path = tmp_path / "box.step"
    w.Write(str(path))
    faces = read_step(path)
    assert len(faces) == 6 and all(isinstance(f, Surface) for f in faces)
    centre = lo + size / 2
    corners = set()
    for f in faces:
        (a, b), (c, d) = f.domain
        pts = f.evaluate(np.array([[a, c], [b, c], [a, d], [b, d]]))
        # corners are box corners
        assert np.all(np.isclose(pts, lo) | np.isclose(pts, lo + size))
        corners |= {tuple(np.round(p, 9)) for p in pts}
        der = f.derivatives(np.array([[0.3 * a + 0.7 * b, 0.6 * c + 0.4 * d]]), order=1)[0]
        normal = np.cross(der[1, 0], der[0, 1])
        assert np.dot(normal, der[0, 0] - centre) > 0  # outward
    assert len(corners) == 8


def test_trimmed_bspline_face_is_segmented(tmp_path):
    from OCP import STEPControl
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace

    from nurbsfit.io.cad import _enum, to_occ_surface

    s = _random_surface(5, rational=True)
    (a, b), (c, d) = s.domain
    bounds = (a + 0.25 * (b - a), a + 0.8 * (b - a), c + 0.1 * (d - c), c + 0.5 * (d - c))
    face = BRepBuilderAPI_MakeFace(to_occ_surface(s), *bounds, 1e-9).Face()
    w = STEPControl.STEPControl_Writer()
    w.Transfer(face, _enum(STEPControl, "STEPControl_StepModelType", "STEPControl_AsIs"))
    path = tmp_path / "trim.step"
    w.Write(str(path))
    (back,) = read_step(path)
    np.testing.assert_allclose(np.ravel(back.domain), bounds, rtol=1e-9, atol=1e-9)
    uv = _params(back, 200, 0)
    ref = s.evaluate(uv)
    assert np.abs(back.evaluate(uv) - ref).max() / np.abs(ref).max() < 1e-9


def test_volume_is_refused(tmp_path):
    vol = read_gismo(data_path("splines/GshapedVolume.xml"))
    with pytest.raises(InputError, match="STEP/IGES output holds surfaces"):
        write_step(vol, tmp_path / "v.step")


def test_bad_cad_input(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_step(tmp_path / "none.step")
    bad = tmp_path / "bad.step"
    bad.write_text("this is not STEP\n")
    with pytest.raises(InputError, match="could not be read"):
        read_step(bad)


def test_missing_ocp_gives_install_hint(tmp_path, monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "OCP" or name.startswith("OCP."):
            raise ImportError(f"No module named '{name}'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    s = _random_surface(0, rational=False)
    for fn in (write_step, write_iges):
        with pytest.raises(MissingDependencyError, match=r"pip install 'nurbsfit\[cad\]'") as info:
            fn(s, tmp_path / "x.step")
        assert info.value.package == "cadquery-ocp-novtk" and info.value.extra == "cad"
    with pytest.raises(MissingDependencyError, match="cadquery-ocp-novtk"):
        read_step(tmp_path / "x.step")
    assert not (tmp_path / "x.step").exists()
    from nurbsfit.io import write_formats

    written, notes = write_formats(s, tmp_path / "out", "s")
    assert sorted(p.suffix for p in written) == [".json", ".vtu", ".xml"]
    assert any("pip install 'nurbsfit[cad]'" in n for n in notes)


def test_multipatch_object_accepted(tmp_path):
    s1, s2 = _random_surface(6, False), _random_surface(7, True)
    mp = MultiPatch((s1, s2))
    back = read_iges(write_iges(mp, tmp_path / "two.igs"))
    assert all(isinstance(b, Surface) for b in back) and [b.rational for b in back] == [False, True]


@pytest.mark.parametrize("fmt", ["step", "iges"])
def test_periodic_analytic_faces_become_clamped_nurbs(tmp_path, fmt):
    """A CAD sphere (periodic, analytic) is read as a clamped NURBS surface on the sphere."""
    from OCP import STEPControl
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeSphere
    from OCP.IGESControl import IGESControl_Writer

    from nurbsfit.io.cad import _enum

    shape = BRepPrimAPI_MakeSphere(3.0).Shape()
    path = tmp_path / f"sphere.{fmt}"
    if fmt == "step":
        w = STEPControl.STEPControl_Writer()
        w.Transfer(shape, _enum(STEPControl, "STEPControl_StepModelType", "STEPControl_AsIs"))
    else:
        w = IGESControl_Writer("MM", 1)
        w.AddShape(shape)
        w.ComputeModel()
    w.Write(str(path))
    (f,) = (read_step if fmt == "step" else read_iges)(path)
    assert isinstance(f, Surface) and f.rational
    for t, p in zip(f.knots, f.degrees):
        assert np.all(t[: p + 1] == t[0]) and np.all(t[-p - 1:] == t[-1])
    np.testing.assert_allclose(np.ravel(f.domain), [0, 2 * np.pi, -np.pi / 2, np.pi / 2], atol=1e-9)
    pts = f.evaluate(_params(f, 1000, 0))
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 3.0, rtol=1e-9)


def test_cad_box_faces_feed_the_solid_pipeline(tmp_path):
    """Six faces from a CAD STEP file are accepted by nurbsfit.solid.box_from_faces."""
    boundary = pytest.importorskip("nurbsfit.solid.boundary")
    from OCP import STEPControl
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
    from OCP.gp import gp_Pnt

    from nurbsfit.io import match_interfaces
    from nurbsfit.io.cad import _enum

    box = BRepPrimAPI_MakeBox(gp_Pnt(0.0, 0.0, 0.0), 1.0, 2.0, 3.0).Shape()
    w = STEPControl.STEPControl_Writer()
    w.Transfer(box, _enum(STEPControl, "STEPControl_StepModelType", "STEPControl_AsIs"))
    w.Write(str(tmp_path / "box.step"))
    faces = read_step(tmp_path / "box.step")
    assert len(match_interfaces(faces).interfaces) == 12
    net = boundary.box_from_faces(faces).net
    np.testing.assert_allclose(net.reshape(-1, 3).min(axis=0), [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(net.reshape(-1, 3).max(axis=0), [1, 2, 3], atol=1e-12)
