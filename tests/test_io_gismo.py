"""G+Smo XML input/output, checked against G+Smo itself (pygismo) as the oracle."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import data_path

from nurbsfit.errors import InputError
from nurbsfit.io import PointCloud, read_gismo, write_gismo
from nurbsfit.spline import SIDES, Curve, MultiPatch, Surface, Volume, uniform_knots

gs = pytest.importorskip("pygismo", reason="pygismo (extra 'gismo') is needed as the G+Smo oracle")


def _params(obj, n, seed):
    rng = np.random.default_rng(seed)
    dom = obj.domain
    return np.column_stack([rng.uniform(a, b, n) for a, b in dom])


def _gismo_geometries(path):
    return gs.io.gsFileData(str(path)).getAll()


def _rel_err(ours, ref):
    return np.abs(ours - ref).max() / max(np.abs(ref).max(), 1e-300)


def _patches(obj):  # noqa: D103
    return list(obj.patches) if isinstance(obj, MultiPatch) else [obj]


@pytest.mark.parametrize("name", ["duck_brep_gismo.xml", "GshapedVolume.xml", "fichera.xml",
                                  "twisted_fichera.xml"])
def test_gismo_files_agree_with_pygismo(name):
    path = data_path(f"splines/{name}")
    ours = _patches(read_gismo(path))
    ref = _gismo_geometries(path)
    assert len(ours) == len(ref)
    for k, (obj, g) in enumerate(zip(ours, ref)):
        assert obj.control_points.shape[-1] == g.geoDim()
        x = _params(obj, 1000, seed=k)
        got = obj.evaluate(x)
        want = g.eval(np.ascontiguousarray(x.T)).T
        assert _rel_err(got, want) < 1e-12




def _side_set(pairs):
    return {tuple(x) if x[:2] < x[2:] else (x[2], x[3], x[0], x[1]) for x in pairs}


def _pygismo_multipatch(path):
    ref = gs.core.gsMultiPatch()
    assert gs.io.gsFileData(str(path)).getFirst(ref)
    itfs = set()
    for itf in ref.interfaces():
        f, s = itf.first(), itf.second()
        itfs.add((f.patchIndex(), SIDES[f.side().index() - 1], s.patchIndex(), SIDES[s.side().index() - 1]))
    bnds = {(b.patchIndex(), SIDES[b.side().index() - 1]) for b in ref.boundaries()}
    return ref, _side_set(itfs), bnds


def _our_sets(mp):
    itfs = _side_set((i["patches"][0], i["sides"][0], i["patches"][1], i["sides"][1]) for i in mp.interfaces)
    return itfs, {(b["patch"], b["side"]) for b in mp.boundaries}


def test_duck_is_six_surfaces_with_the_files_interfaces():
    # note: the interfaces stored in G+Smo's duck file do not match its geometry (G+Smo's own
    # computeTopology finds other side pairs); a reader must report what the file says.
    path = data_path("splines/duck_brep_gismo.xml")
    mp = read_gismo(path)
    assert isinstance(mp, MultiPatch) and len(mp.patches) == 6
    assert all(isinstance(p, Surface) and not p.rational for p in mp.patches)
    ref, itfs, bnds = _pygismo_multipatch(path)
    assert ref.nPatches() == 6
    assert _our_sets(mp) == (itfs, bnds)


def test_fichera_interfaces_and_boundaries_match_pygismo(tmp_path):
    path = data_path("splines/fichera.xml")
    mp = read_gismo(path)
    ref, itfs, bnds = _pygismo_multipatch(path)
    assert len(mp.patches) == ref.nPatches() == 7
    assert len(bnds) == 24
    assert _our_sets(mp) == (itfs, bnds)
    # written back: G+Smo sees the same topology and geometry
    out = write_gismo(mp, tmp_path / "fichera_out.xml")
    back, itfs2, bnds2 = _pygismo_multipatch(out)
    assert back.nPatches() == 7 and (itfs2, bnds2) == (itfs, bnds)
    again = read_gismo(out)
    assert again.interfaces == mp.interfaces and again.boundaries == mp.boundaries


def _random_spline(kind, rational, seed):
    rng = np.random.default_rng(seed)
    k = {"curve": 1, "surface": 2, "volume": 3}[kind]
    degrees = tuple(int(d) for d in rng.integers(1, 4, size=k))
    knots = tuple(uniform_knots(p, int(rng.integers(0, 4)), domain=(-0.5, 2.0)) for p in degrees)
    n = tuple(t.size - p - 1 for t, p in zip(knots, degrees))
    cp = rng.normal(size=n + (3,))
    w = rng.uniform(0.3, 3.0, size=n) if rational else None
    return {1: Curve, 2: Surface, 3: Volume}[k](knots, degrees, cp, w)


@pytest.mark.parametrize("kind", ["curve", "surface", "volume"])
@pytest.mark.parametrize("rational", [False, True])
@pytest.mark.parametrize("seed", [0, 1])
def test_written_xml_read_by_pygismo_agrees(tmp_path, kind, rational, seed):
    obj = _random_spline(kind, rational, seed)
    path = write_gismo(obj, tmp_path / f"{kind}.xml")
    (g,) = _gismo_geometries(path)
    assert g.parDim() == {"curve": 1, "surface": 2, "volume": 3}[kind]
    x = _params(obj, 1000, seed)
    want = g.eval(np.ascontiguousarray(x.T)).T
    assert _rel_err(obj.evaluate(x), want) < 1e-12
    back = read_gismo(path)
    assert type(back) is type(obj) and back.rational == rational
    np.testing.assert_array_equal(back.control_points, obj.control_points)
    np.testing.assert_array_equal(back.weights, obj.weights)
    for a, b in zip(back.knots, obj.knots):
        np.testing.assert_array_equal(a, b)


def test_point_cloud_matrices(tmp_path):
    path = data_path("splines/deepdrawingC_pointcloud_gismo.xml")
    pc = read_gismo(path)
    assert isinstance(pc, PointCloud)
    import xml.etree.ElementTree as ET

    root = ET.fromstring(path.read_text().split("?>", 1)[1])
    shapes = {m.get("id"): (int(m.get("rows")), int(m.get("cols"))) for m in root.iter("Matrix")}
    assert pc.uv.shape == shapes["0"][::-1] and pc.points.shape == shapes["1"][::-1]
    # row-major matrix: first row of matrix 1 = the x coordinates of the points
    first_row = np.array(root.find("Matrix[@id='1']").text.split()[: shapes["1"][1]], float)
    np.testing.assert_array_equal(pc.points[:, 0], first_row)
    back = read_gismo(write_gismo(pc, tmp_path / "pc.xml"))
    np.testing.assert_array_equal(back.uv, pc.uv)
    np.testing.assert_array_equal(back.points, pc.points)


@pytest.mark.parametrize("text, match", [
    ("<xml><Geometry type='TensorBSpline2'><coefs geoDim='3'>1 2 3</coefs></Geometry></xml>", "has no <Basis>"),
    ("<xml><Geometry type='Weird'/></xml>", "not supported"),
    ("<xml><Geometry type='BSpline'><Basis type='BSplineBasis'><KnotVector degree='1'>0 0 1 1"
     "</KnotVector></Basis><coefs geoDim='3'>1 2 3</coefs></Geometry></xml>", "expected 2 control points"),
    ("<xml><Geometry type='Nurbs'><Basis type='NurbsBasis'><Basis type='BSplineBasis'><KnotVector "
     "degree='1'>0 0 1 1</KnotVector></Basis><weights>1 -1</weights></Basis><coefs geoDim='1'>1 2"
     "</coefs></Geometry></xml>", "must be positive"),
    ("<xml><Geometry", "not well-formed"),
    ("<root/>", "root element"),
    ("<xml/>", "holds no"),
])
def test_bad_files_raise_input_error(tmp_path, text, match):
    p = tmp_path / "bad.xml"
    p.write_text(text)
    with pytest.raises(InputError, match=match):
        read_gismo(p)


def test_missing_file():
    with pytest.raises(InputError, match="does not exist"):
        read_gismo("/nonexistent/file.xml")


def test_interface_without_orientation_gets_gismo_defaults(tmp_path):
    rng = np.random.default_rng(3)
    t = uniform_knots(2, 1)
    a = rng.normal(size=(4, 4, 3))
    b = rng.normal(size=(4, 4, 3))
    b[0] = a[-1]  # u1 of a is u0 of b
    mp = MultiPatch((Surface((t, t), (2, 2), a), Surface((t, t), (2, 2), b)),
                    ({"patches": [0, 1], "sides": ["u1", "u0"]},))
    path = write_gismo(mp, tmp_path / "two.xml")
    ref, itfs, bnds = _pygismo_multipatch(path)
    assert itfs == {(0, "u1", 1, "u0")} and len(bnds) == 6
    back = read_gismo(path)
    assert back.interfaces == ({"patches": [0, 1], "sides": ["u1", "u0"], "orientation": [0, 1],
                                "flip": [False, False]},)


_UNCLAMPED = """<xml>
 <Geometry type="TensorNurbs2" id="0">
  <Basis type="TensorNurbsBasis2">
   <Basis type="TensorBSplineBasis2">
    <Basis type="BSplineBasis" index="0"><KnotVector degree="2">0 1 2 3 4 5 6.5</KnotVector></Basis>
    <Basis type="BSplineBasis" index="1"><KnotVector degree="3">0 0 0.5 1 2 3 4 5 5</KnotVector></Basis>
   </Basis>
   <weights>1 2 1 0.5 1 1 2 3 1 1 1 1 0.7 0.8 0.9 1 1.1 1.2 1.3 1.4</weights>
  </Basis>
  <coefs geoDim="3">%s</coefs>
 </Geometry>
</xml>
"""


def test_unclamped_gismo_knots_are_clamped_exactly(tmp_path):
    cp = np.random.default_rng(5).normal(size=(20, 3))
    path = tmp_path / "unclamped.xml"
    path.write_text(_UNCLAMPED % " ".join(repr(float(v)) for v in cp.ravel()))
    s = read_gismo(path)
    assert isinstance(s, Surface) and s.rational and s.domain == ((2.0, 4.0), (1.0, 3.0))
    for t, p in zip(s.knots, s.degrees):
        assert np.all(t[: p + 1] == t[0]) and np.all(t[-p - 1:] == t[-1])
    (g,) = _gismo_geometries(path)
    x = _params(s, 1000, 0)
    assert _rel_err(s.evaluate(x), g.eval(np.ascontiguousarray(x.T)).T) < 1e-12


def test_kernel_errors_name_the_file(tmp_path):
    path = tmp_path / "dec.xml"
    path.write_text("<xml><Geometry type='BSpline' id='7'><Basis type='BSplineBasis'><KnotVector "
                    "degree='1'>0 0 0 1 1 1</KnotVector></Basis><coefs geoDim='1'>1 2 3 4</coefs>"
                    "</Geometry></xml>")
    with pytest.raises(InputError, match=r"dec.xml', geometry id 7: .*knot"):
        read_gismo(path)


def test_multipatch_id_index_renumbers_patches(tmp_path):
    """Patch ids listed with id_index (any order) become positions 0..n-1, also in interfaces."""
    src = write_gismo(read_gismo(data_path("splines/fichera.xml")), tmp_path / "f.xml").read_text()
    import re

    # give the geometries ids 10..16 and list them in reverse order (boundary dropped)

    text = re.sub(r'<Geometry type="TensorBSpline3" id="(\d+)"',
                  lambda m: f'<Geometry type="TensorBSpline3" id="{10 + int(m.group(1))}"', src)
    text = text.replace('<patches type="id_range">0 6</patches>',
                        '<patches type="id_index">16 15 14 13 12 11 10</patches>')
    lines = text.split("<interfaces>")[1].split("</interfaces>")[0].split("\n")
    new = []
    for line in lines:
        v = line.split()
        if v:
            v[0], v[2] = str(10 + int(v[0])), str(10 + int(v[2]))
        new.append(" ".join(v))
    text = text.split("<interfaces>")[0] + "<interfaces>" + "\n".join(new) + "</interfaces>" + \
        text.split("</interfaces>")[1].split("<boundary>")[0] + "</MultiPatch>\n</xml>\n"
    path = tmp_path / "renumbered.xml"
    path.write_text(text)
    orig = read_gismo(data_path("splines/fichera.xml"))
    mp = read_gismo(path)
    assert len(mp.patches) == 7
    for k in range(7):  # position k holds geometry id 16 - k, i.e. original patch 6 - k
        np.testing.assert_array_equal(mp.patches[k].control_points, orig.patches[6 - k].control_points)
    pos = {(6 - i["patches"][0], i["sides"][0], 6 - i["patches"][1], i["sides"][1]) for i in mp.interfaces}
    assert pos == {(i["patches"][0], i["sides"][0], i["patches"][1], i["sides"][1]) for i in orig.interfaces}
