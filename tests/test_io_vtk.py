"""VTK output, read back by meshio (the reader ParaView users rely on)."""

from __future__ import annotations

import meshio
import numpy as np
import pytest
from conftest import data_path

from nurbsfit.errors import InputError
from nurbsfit.io import read_gismo, write_mesh_vtk, write_surface_vtk, write_volume_vtu
from nurbsfit.spline import Surface, Volume, uniform_knots


def _surface(seed=0):
    rng = np.random.default_rng(seed)
    tu, tv = uniform_knots(3, 2), uniform_knots(2, 3, domain=(0.0, 2.0))
    cp = rng.normal(size=(6, 6, 3))
    return Surface((tu, tv), (3, 2), cp, rng.uniform(0.5, 2.0, (6, 6)))


def _n_spans(t, p):
    return np.unique(t[p: t.size - p]).size - 1


@pytest.mark.parametrize("suffix", [".vtu", ".vtk"])
@pytest.mark.parametrize("samples", [1, 3, (2, 5)])
def test_surface_vtk_cells_and_points(tmp_path, suffix, samples):
    s = _surface()
    path = write_surface_vtk(s, tmp_path / f"s{suffix}", samples=samples)
    m = meshio.read(path)
    su, sv = (samples, samples) if np.isscalar(samples) else samples
    eu, ev = _n_spans(s.knots[0], 3), _n_spans(s.knots[1], 2)
    nu, nv = eu * su + 1, ev * sv + 1
    quads = m.cells_dict["quad"]
    lines = m.cells_dict["line"]
    assert quads.shape == ((nu - 1) * (nv - 1), 4)
    n_cp = 6 * 6
    assert lines.shape[0] == 2 * 6 * 5  # control net edges
    assert m.points.shape[0] == nu * nv + n_cp
    # the surface samples are points of the surface at their uv
    uv = m.point_data["uv"][: nu * nv, :2]
    np.testing.assert_allclose(m.points[: nu * nv], s.evaluate(uv), rtol=1e-12, atol=1e-12)
    # the control net points are the control points
    np.testing.assert_array_equal(m.points[nu * nv:], s.control_points.reshape(-1, 3))
    part = np.concatenate(m.cell_data["part"])
    assert part.tolist() == [0] * quads.shape[0] + [1] * lines.shape[0]
    element = m.cell_data["element"][0]
    assert element.max() == eu * ev - 1 and np.bincount(element).tolist() == [su * sv] * (eu * ev)


def test_multipatch_surface_vtk(tmp_path):
    mp = read_gismo(data_path("splines/duck_brep_gismo.xml"))
    m = meshio.read(write_surface_vtk(mp, tmp_path / "duck.vtu", samples=2, control_net=False))
    expected = sum(_n_spans(p.knots[0], p.degrees[0]) * _n_spans(p.knots[1], p.degrees[1]) * 4 for p in mp.patches)
    assert m.cells_dict["quad"].shape[0] == expected
    assert "line" not in m.cells_dict
    assert sorted(set(m.cell_data["patch"][0].tolist())) == list(range(6))


def test_volume_vtu_hexahedra_and_cell_data(tmp_path):
    vol = read_gismo(data_path("splines/GshapedVolume.xml"))
    assert isinstance(vol, Volume)
    nel = tuple(_n_spans(t, p) for t, p in zip(vol.knots, vol.degrees))
    q = np.arange(np.prod(nel), dtype=float).reshape(nel) * 0.5
    path = write_volume_vtu(vol, tmp_path / "g.vtu", cell_data={"quality": q}, samples=2)
    m = meshio.read(path)
    hexes = m.cells_dict["hexahedron"]
    assert hexes.shape == (np.prod(nel) * 8, 8)
    element = m.cell_data["element"][0]
    np.testing.assert_array_equal(m.cell_data["quality"][0], q.ravel()[element])
    # det J at the hexahedron centres against a central-difference Jacobian
    uvw = m.point_data["uvw"]
    centres = uvw[hexes].mean(axis=1)
    h = 1e-6
    cols = [(vol.evaluate(centres + h * e) - vol.evaluate(centres - h * e)) / (2 * h) for e in np.eye(3)]
    det_fd = np.linalg.det(np.stack(cols, axis=-1))
    np.testing.assert_allclose(m.cell_data["det_J"][0], det_fd, rtol=1e-5, atol=1e-8)
    # points are the volume at their parameters
    np.testing.assert_allclose(m.points, vol.evaluate(uvw), atol=1e-12)


def test_volume_vtu_rejects_wrong_cell_data(tmp_path):
    vol = read_gismo(data_path("splines/GshapedVolume.xml"))
    with pytest.raises(InputError, match="cell_data\\['q'\\] has shape"):
        write_volume_vtu(vol, tmp_path / "g.vtu", cell_data={"q": np.ones(5)})
    assert not (tmp_path / "g.vtu").exists()


@pytest.mark.parametrize("suffix", [".vtk", ".vtu"])
def test_mesh_vtk_with_deviation(tmp_path, suffix):
    rng = np.random.default_rng(1)
    v = rng.normal(size=(10, 3))
    f = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 6], [6, 7, 8], [8, 9, 0]])
    dev = rng.uniform(size=10)
    m = meshio.read(write_mesh_vtk((v, f), tmp_path / f"m{suffix}", point_data={"deviation": dev}))
    np.testing.assert_array_equal(m.cells_dict["triangle"], f)
    np.testing.assert_allclose(m.point_data["deviation"], dev)
    np.testing.assert_allclose(m.points, v)


def test_mesh_vtk_errors(tmp_path):
    v, f = np.zeros((3, 3)), np.array([[0, 1, 2]])
    with pytest.raises(InputError, match="one value per vertex"):
        write_mesh_vtk((v, f), tmp_path / "m.vtk", point_data={"d": np.ones(4)})
    with pytest.raises(InputError, match="suffix .vtu"):
        write_mesh_vtk((v, f), tmp_path / "m.obj")
    with pytest.raises(InputError, match="samples must be"):
        write_surface_vtk(_surface(), tmp_path / "s.vtu", samples=0)
