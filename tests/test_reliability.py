"""Reliability: the large-mesh solve of Eq. 11, hostile coordinates, bad input classes, memory checks."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import data_path
from nurbsfit.errors import InputError, MeshFileError
from nurbsfit.mesh import TriMesh, denormalise, normalise, read_mesh, topology
from nurbsfit.mesh.memory import estimate_fit_memory, require_memory, require_memory_for_file
from nurbsfit.param import core, parametrize
from nurbsfit.param import _meshops
from nurbsfit.param.boundary import boundary_sides, resolve_corners, square_boundary_map
from nurbsfit.param.weights import ring_weights


def _grid(n, *, seed=0, amp=0.3):
    """(n x n)-vertex height field over the unit square, jittered, with a convex boundary."""
    rng = np.random.default_rng(seed)
    s, t = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    j = rng.uniform(-0.3, 0.3, (n, n, 2)) / (n - 1)
    j[[0, -1], :, :] = 0
    j[:, [0, -1], :] = 0
    x, y = s + j[..., 0], t + j[..., 1]
    z = amp * np.sin(3 * x) * np.cos(2 * y)
    v = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return TriMesh(v, f, name="grid")


def _system(mesh):
    info = _meshops.analyse(mesh)
    c = resolve_corners(mesh, info.boundary, None)
    bnd, _ = boundary_sides(info.boundary, c)
    bnd, uvb = square_boundary_map(mesh.vertices, bnd, c)
    rows, cols, vals, _ = ring_weights(mesh.vertices, info.rings)
    return info, rows, cols, vals, bnd, uvb


# --------------------------------------------------------------------------- Eq. 11 solvers

def test_amg_solve_equals_dense_and_direct_solves():
    mesh = _grid(60, seed=1)
    info, rows, cols, vals, bnd, uvb = _system(mesh)
    n = mesh.n_vertices
    t_amg, t_dir = {}, {}
    uv_amg = core.solve_interior(n, info.interior, rows, cols, vals, bnd, uvb, solver="amg", timings=t_amg)
    uv_dir = core.solve_interior(n, info.interior, rows, cols, vals, bnd, uvb, solver="direct", timings=t_dir)
    assert (t_amg["solver"], t_dir["solver"]) == ("amg", "direct")
    # dense oracle: (I - L_II) u_I = L_IB u_B
    lam = np.zeros((n, n))
    np.add.at(lam, (rows, cols), vals)
    ii = info.interior
    a = np.eye(len(ii)) - lam[np.ix_(ii, ii)]
    uvb_full = np.zeros((n, 2))
    uvb_full[bnd] = uvb
    b = lam[np.ix_(ii, bnd)] @ uvb
    dense = np.linalg.solve(a, b)
    np.testing.assert_allclose(uv_dir[ii], dense, atol=1e-12)
    np.testing.assert_allclose(uv_amg[ii], dense, atol=1e-10)
    np.testing.assert_array_equal(uv_amg[bnd], uvb)


def test_unknown_solver_is_refused():
    mesh = _grid(5)
    info, rows, cols, vals, bnd, uvb = _system(mesh)
    with pytest.raises(InputError, match="solver must be one of auto, direct, amg"):
        core.solve_interior(mesh.n_vertices, info.interior, rows, cols, vals, bnd, uvb, solver="lu")


@pytest.mark.parametrize("seed", [0, 3])
def test_amg_map_of_convex_boundary_mesh_has_no_flips(monkeypatch, seed):
    monkeypatch.setattr(core, "DIRECT_MAX", 0)
    p = parametrize(_grid(45, seed=seed, amp=1.0))
    assert p.info["solver"] == "amg"
    assert p.flipped == 0
    assert p.uv.min() >= 0 and p.uv.max() <= 1


def test_amg_and_direct_maps_of_a_scan_agree(monkeypatch):
    mesh = read_mesh(data_path("open/face_fran_cut.stl"))
    p_dir = parametrize(mesh)
    monkeypatch.setattr(core, "DIRECT_MAX", 0)
    p_amg = parametrize(mesh)
    assert (p_dir.info["solver"], p_amg.info["solver"]) == ("direct", "amg")
    np.testing.assert_allclose(p_amg.uv, p_dir.uv, atol=1e-10)
    assert p_amg.flipped == 0


# --------------------------------------------------------------------------- hostile numbers

def test_normalise_round_trip_and_range():
    rng = np.random.default_rng(2)
    for scale, shift in [(1.0, 0.0), (1e-300, 0.0), (1e300, 0.0), (1.0, 1e6), (1e307, -1e307)]:
        v = rng.uniform(-1, 1, (50, 3)) * scale + shift
        x, c, s = normalise(v)
        assert np.isfinite(x).all() and np.abs(x).max() <= 1.0 + 1e-15
        assert np.isclose(np.abs(x).max(), 1.0)
        np.testing.assert_allclose(denormalise(x, c, s), v, rtol=1e-12, atol=1e-15 * abs(shift))


def test_normalise_refuses_points_and_non_finite_values():
    with pytest.raises(InputError, match="collapses to a point"):
        normalise(np.ones((4, 3)))
    with pytest.raises(InputError, match="NaN or infinite"):
        normalise(np.array([[0.0, 0, 0], [np.nan, 0, 0]]))


@pytest.mark.parametrize("scale,shift", [(1e-3, 0.0), (1e3, 0.0), (1e-250, 0.0), (1e250, 0.0), (1.0, 1e6)])
def test_uv_invariant_under_scaling_and_shift(scale, shift):
    mesh = read_mesh(data_path("open/face_fran_cut.stl"))
    ref = parametrize(mesh)
    moved = TriMesh(mesh.vertices * scale + shift, mesh.faces, name="moved")
    p = parametrize(moved)
    np.testing.assert_array_equal(p.corners, ref.corners)
    np.testing.assert_allclose(p.uv, ref.uv, atol=1e-9)
    assert p.flipped == 0
    # the topology report sees the same (no) degenerate faces at any scale
    assert len(topology(moved).degenerate_faces) == len(topology(mesh).degenerate_faces)


def _ascii_stl(path, v, f):
    lines = ["solid t"]
    for tri in f:
        lines += ["facet normal 0 0 0", " outer loop"]
        lines += [f"  vertex {float(v[i, 0])!r} {float(v[i, 1])!r} {float(v[i, 2])!r}" for i in tri]
        lines += [" endloop", "endfacet"]
    lines.append("endsolid t")
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("scale", [1e-300, 1e300, 1e-3])
def test_ascii_stl_at_extreme_scales_reads_welds_and_maps(tmp_path, scale):
    mesh = _grid(12, seed=4)
    ref = parametrize(mesh)
    _ascii_stl(tmp_path / "m.stl", mesh.vertices * scale, mesh.faces)
    got, info = read_mesh(tmp_path / "m.stl", return_info=True)
    assert got.n_vertices == mesh.n_vertices and info.welded_vertices == 3 * mesh.n_faces - mesh.n_vertices
    assert np.isfinite(info.weld_distance) and info.weld_distance > 0
    # welding numbers vertices by first occurrence: compare per face corner
    np.testing.assert_array_equal(got.vertices[got.faces], (mesh.vertices * scale)[mesh.faces])
    p = parametrize(got)
    np.testing.assert_allclose(p.uv[got.faces], ref.uv[mesh.faces], atol=1e-9)


def test_millimetre_and_metre_versions_read_alike(tmp_path):
    mesh = _grid(10, seed=5)
    _ascii_stl(tmp_path / "m.stl", mesh.vertices, mesh.faces)
    _ascii_stl(tmp_path / "mm.stl", mesh.vertices * 1000.0, mesh.faces)
    a, ia = read_mesh(tmp_path / "m.stl", return_info=True)
    b, ib = read_mesh(tmp_path / "mm.stl", return_info=True)
    np.testing.assert_array_equal(a.faces, b.faces)
    assert ia.welded_vertices == ib.welded_vertices
    np.testing.assert_allclose(ib.weld_distance, 1000 * ia.weld_distance, rtol=1e-12)


# --------------------------------------------------------------------------- bad input classes

def _obj(path, v, f):
    path.write_text("".join(f"v {float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in v)
                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))


def test_non_finite_coordinates_are_refused(tmp_path):
    _obj(tmp_path / "nan.obj", [(0, 0, 0), (1, 0, 0), (float("nan"), 1, 0)], [(0, 1, 2)])
    with pytest.raises(MeshFileError, match="NaN or infinite"):
        read_mesh(tmp_path / "nan.obj")


def test_mesh_collapsing_to_a_point_is_refused(tmp_path):
    _obj(tmp_path / "pt.obj", [(1e300, 1e300, 1e300)] * 3 + [(1e300, 1e300, 1e300 * (1 + 1e-15))],
         [(0, 1, 3), (1, 2, 3)])
    with pytest.raises(MeshFileError, match="collapse"):
        read_mesh(tmp_path / "pt.obj")


def test_mesh_collapsing_to_a_line_is_refused(tmp_path):
    _obj(tmp_path / "line.obj", [(0, 0, 0), (1e300, 0, 0), (2e300, 0, 0), (3e300, 0, 0)], [(0, 1, 2), (1, 2, 3)])
    with pytest.raises(MeshFileError, match="collapses to a line"):
        read_mesh(tmp_path / "line.obj")


def test_duplicate_and_welded_faces_are_counted(tmp_path):
    mesh = _grid(6)
    f = np.concatenate([mesh.faces, mesh.faces[:3, ::-1], [[0, 0, 1]]])
    _obj(tmp_path / "dup.obj", mesh.vertices, f)
    got, info = read_mesh(tmp_path / "dup.obj", return_info=True)
    assert (info.duplicate_faces, info.collapsed_faces) == (3, 1)
    np.testing.assert_array_equal(got.faces, mesh.faces)


def test_sliver_triangles_map_without_flips():
    mesh = _grid(20, seed=6)
    v = mesh.vertices.copy()
    # squash the triangles around one interior vertex row into slivers (1e-9 of an edge)
    idx = np.arange(20 * 20).reshape(20, 20)
    v[idx[5, 1:-1], 0] = v[idx[4, 1:-1], 0] + 1e-9 / 19
    p = parametrize(TriMesh(v, mesh.faces, name="slivers"))
    assert p.flipped == 0
    assert np.isfinite(p.uv).all()


def test_strip_one_triangle_wide_is_mapped_without_flips():
    k = 12
    v = np.array([[i, 0.1 * i * i, 0] for i in range(k)] + [[i, 1 + 0.1 * i * i, 0.5] for i in range(k)], float)
    f = [t for i in range(k - 1) for t in ([i, i + 1, k + i + 1], [i, k + i + 1, k + i])]
    p = parametrize(TriMesh(v, np.array(f), name="strip"))
    # every vertex is on the boundary: collapsing triangles are split to get interior vertices
    assert p.n_split > 0 and p.flipped == 0
    assert p.uv.min() >= 0 and p.uv.max() <= 1


# --------------------------------------------------------------------------- memory estimate

def test_memory_estimate_refuses_a_mesh_too_large(tmp_path):
    est = estimate_fit_memory(5_000_000)
    assert require_memory(5_000_000, available=est + 1) == est
    with pytest.raises(InputError, match=r"5,000,000 triangles need an estimated .* GiB.*only 1\.0 GiB"):
        require_memory(5_000_000, available=2**30)
    # binary STL: the header's count, before reading the triangles
    p = tmp_path / "big.stl"
    p.write_bytes(b"\0" * 80 + (1000).to_bytes(4, "little") + b"\0" * 50 * 1000)
    assert require_memory_for_file(p, available=2**40) == estimate_fit_memory(1000)
    with pytest.raises(InputError, match="1,000 triangles"):
        require_memory_for_file(p, available=1)


@pytest.mark.parametrize("command", ["surface", "parametrize"])  # solid reads no meshes
def test_commands_refuse_a_mesh_too_large_before_reading_it(tmp_path, monkeypatch, capsys, command):
    import nurbsfit.mesh
    import nurbsfit.mesh.memory as memory
    from nurbsfit.cli import main

    p = tmp_path / "big.stl"  # a binary STL header saying 1000 triangles
    p.write_bytes(b"\0" * 80 + (1000).to_bytes(4, "little") + b"\0" * 50 * 1000)
    monkeypatch.setattr(memory, "available_memory", lambda: 2**20)  # 1 MiB left

    def no_read(*a, **k):
        raise RuntimeError("reader reached")

    monkeypatch.setattr(nurbsfit.mesh, "read_mesh", no_read)
    out = tmp_path / "out"
    assert main([command, str(p), "-o", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "1,000 triangles need an estimated" in err and "GiB are available" in err and "decimate" in err
    assert not out.exists()
    # with enough memory the check passes and the (patched) reader is reached
    monkeypatch.setattr(memory, "available_memory", lambda: 2**40)
    assert main([command, str(p), "-o", str(out), "--quiet"]) == 1  # the RuntimeError: an "internal error"
    assert "reader reached" in capsys.readouterr().err


@pytest.mark.parametrize("how", ["1e300", "1e-300", "shift1e6", "mm"])
def test_surface_command_on_hostile_coordinates_gives_the_same_fit_up_to_scale(tmp_path, how):
    """Issue 14 item 2 end to end: the CLI fits in normalised coordinates and reports in the mesh's
    units; lengths scale with the mesh, relative figures agree, squared lengths that a float64 cannot
    hold are reported as null instead of crashing."""
    import json

    from nurbsfit.cli import main
    from nurbsfit.examples import carpet_sheet
    from nurbsfit.mesh import TriMesh, write_mesh

    base = carpet_sheet(n=14, seed=2)
    v = np.asarray(base.vertices, dtype=float)
    factor, shift = {"1e300": (1e300, 0.0), "1e-300": (1e-300, 0.0), "shift1e6": (1.0, 1e6), "mm": (1e3, 0.0)}[how]
    runs = {}
    for name, verts in (("ref", v), (how, v * factor + shift)):
        path = tmp_path / f"{name}.obj"
        write_mesh(TriMesh(verts, base.faces), path)
        out = tmp_path / f"out_{name}"
        assert main(["surface", str(path), "-o", str(out), "--degrees", "3", "3", "--knots", "3", "3",
                     "--quiet", "--formats", "xml"]) == 0
        runs[name] = json.loads((out / "summary.json").read_text())
    a, b = runs["ref"], runs[how]
    for k in ("rms_distance_rel", "max_distance_rel", "f_tilde", "phi"):
        assert b[k] == pytest.approx(a[k], rel=1e-6, abs=1e-12), k
    assert b["rms_distance"] == pytest.approx(a["rms_distance"] * factor, rel=1e-6)
    if how in ("1e300", "1e-300"):
        assert b["f"] is None and b["k_max"] is None       # squared lengths beyond float64: null, not inf
    else:
        assert b["f"] == pytest.approx(a["f"] * factor ** 2, rel=1e-6)


def test_surface_summary_counts_the_repairs_of_the_input(tmp_path):
    """Duplicated and collapsed faces are dropped with a count in summary.json (issue 14 item 2)."""
    import json

    from nurbsfit.cli import main
    from nurbsfit.examples import carpet_sheet

    base = carpet_sheet(n=10, seed=1)
    v, f = np.asarray(base.vertices), np.asarray(base.faces)
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in v]
    lines.append(f"v {v[5, 0]:.17g} {v[5, 1]:.17g} {v[5, 2]:.17g}")        # a duplicate of vertex 5 (welded)
    faces = [list(t) for t in f] + [list(f[3]), list(f[7])]                 # two duplicated faces
    faces.append([5, len(v), 6])                                            # collapses when 5 and its copy weld
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path = tmp_path / "dirty.obj"
    path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    assert main(["surface", str(path), "-o", str(out), "--degrees", "2", "2", "--knots", "2", "2", "--quiet",
                 "--formats", "xml"]) == 0
    rep = json.loads((out / "summary.json").read_text())["repairs"]
    assert rep["welded_vertices"] == 1 and rep["duplicate_faces_removed"] == 2
    assert rep["collapsed_faces_removed"] == 1
    assert set(rep) >= {"collapsed_boundary_triangles", "edges_split", "unreferenced_vertices_removed"}
