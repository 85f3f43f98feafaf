"""Variants of scans the defaults had not seen (benchmarks/bench_unseen.py): each fix with the case it fixes.

* Part of the faces wound the other way: ``surface`` refused the mesh ("edges whose faces are oriented
  inconsistently") although ``segment`` and ``solid`` orient it; now the surface pipeline orients it too
  and counts the flipped faces in ``summary.json["repairs"]["reoriented_faces"]``.  Oracle: the fit of the
  consistently oriented mesh (the same points and parameters up to the map's orientation, so the same RMS).
* An unwelded file whose copies of a vertex differ by round-off above the weld tolerance: every command
  said "3512 separate components (triangles: 1, 1, 1, ...)"; now the message names the ``--weld-tol``
  that joins it.  Oracle: the file read with that tolerance is the disk again.
"""

from __future__ import annotations

import json

import numpy as np
import pytest


def _sheet(n=12):
    from nurbsfit.examples import carpet_sheet

    return carpet_sheet(n, seed=0)


def _flip_part(mesh, share=0.3):
    from nurbsfit.mesh import TriMesh

    f = np.array(mesh.faces)
    c = np.asarray(mesh.vertices)[f].mean(axis=1)
    d = np.linalg.norm(c - c[0], axis=1)
    sel = d <= np.quantile(d, share)
    f[sel] = f[sel][:, ::-1]
    return TriMesh(vertices=np.array(mesh.vertices), faces=f, name="flipped"), int(sel.sum())


def test_surface_orients_partly_flipped_disk(tmp_path):
    from nurbsfit.mesh import topology
    from nurbsfit.pipeline.surface import reconstruct

    mesh = _sheet()
    bad, n_flipped = _flip_part(mesh)
    assert not topology(bad).oriented and n_flipped > 10
    ref = reconstruct(mesh, tmp_path / "ref", degrees=(3, 3), knots=(2, 2), formats="")
    run = reconstruct(bad, tmp_path / "bad", degrees=(3, 3), knots=(2, 2), formats="")
    s = json.loads((tmp_path / "bad" / "summary.json").read_text())
    # the smaller set is flipped back (the majority orientation is kept)
    assert s["repairs"]["reoriented_faces"] == min(n_flipped, mesh.n_faces - n_flipped)
    assert run.summary["rms_distance"] == pytest.approx(ref.summary["rms_distance"], rel=1e-6)
    assert run.summary["max_distance"] == pytest.approx(ref.summary["max_distance"], rel=1e-6)


def test_surface_still_refuses_two_components(tmp_path):
    from nurbsfit.errors import NurbsfitError
    from nurbsfit.mesh import TriMesh
    from nurbsfit.pipeline.surface import reconstruct

    mesh = _sheet()
    v = np.asarray(mesh.vertices)
    two = TriMesh(vertices=np.vstack([v, v + [5.0, 0, 0]]),
                  faces=np.vstack([mesh.faces, np.asarray(mesh.faces) + len(v)]), name="two")
    with pytest.raises(NurbsfitError, match="components"):
        reconstruct(two, tmp_path / "two", degrees=(3, 3), knots=(2, 2), formats="")
    assert not (tmp_path / "two").exists() or not any((tmp_path / "two").iterdir())


def _jittered_soup(path, mesh, rel=1e-6, seed=0):
    v = np.asarray(mesh.vertices)[np.asarray(mesh.faces)].reshape(-1, 3)
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    v = v + np.random.default_rng(seed).normal(size=v.shape) * rel * diag
    with open(path, "w") as fh:
        fh.write("".join(f"v {a!r} {b!r} {c!r}\n" for a, b, c in v.tolist()))
        fh.write("".join(f"f {3 * i + 1} {3 * i + 2} {3 * i + 3}\n" for i in range(mesh.n_faces)))
    return path


def test_unwelded_file_names_the_weld_tolerance(tmp_path):
    import re

    from nurbsfit.errors import MeshTopologyError
    from nurbsfit.mesh import read_mesh, require_welded, topology
    from nurbsfit.pipeline.surface import reconstruct

    path = _jittered_soup(tmp_path / "soup.obj", _sheet())
    soup = read_mesh(path)
    assert soup.n_vertices == 3 * soup.n_faces  # nothing welded at the default 1e-9
    with pytest.raises(MeshTopologyError, match=r"--weld-tol") as exc:
        reconstruct(soup, tmp_path / "out", degrees=(3, 3), knots=(2, 2), formats="")
    tol = float(re.search(r"--weld-tol ([0-9.e+-]+)", str(exc.value)).group(1))
    assert 1e-6 < tol <= 1e-3
    assert topology(read_mesh(path, weld_tol=tol)).is_disk  # the advice works
    require_welded(_sheet())  # a welded mesh passes


def test_separate_triangles_far_apart_are_refused_as_such():
    from nurbsfit.errors import MeshTopologyError
    from nurbsfit.mesh import TriMesh, require_welded

    v = np.array([[[i, 0, 0], [i + 0.1, 0, 0], [i, 0.1, 0]] for i in range(10)], float).reshape(-1, 3)
    with pytest.raises(MeshTopologyError, match="separate triangles, not a surface"):
        require_welded(TriMesh(vertices=v, faces=np.arange(30).reshape(-1, 3), name="apart"))


@pytest.mark.parametrize("command", ["segment", "solid"])
def test_cli_unwelded_exit_2(tmp_path, command, capsys):
    from nurbsfit.cli import main

    path = _jittered_soup(tmp_path / "soup.obj", _sheet())
    rc = main([command, str(path), "-o", str(tmp_path / "o"), "--quiet"])
    assert rc == 2
    assert "--weld-tol 0.0001" in capsys.readouterr().err  # the option exists on both commands
    assert not (tmp_path / "o").exists()


def _with_speck(mesh):
    from nurbsfit.mesh import TriMesh

    v = np.asarray(mesh.vertices)
    d = float(np.linalg.norm(np.ptp(v, axis=0)))
    t = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * 0.01 * d + v.max(axis=0) + 0.1 * d
    tf = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]) + len(v)
    return TriMesh(vertices=np.vstack([v, t]), faces=np.vstack([mesh.faces, tf]), name="speck")


def test_drop_specks_keeps_the_scan_exactly():
    from nurbsfit.mesh import drop_specks

    mesh = _sheet(30)
    out, n_comp, n_faces = drop_specks(_with_speck(mesh))
    assert (n_comp, n_faces) == (1, 4)
    np.testing.assert_array_equal(out.vertices, mesh.vertices)
    np.testing.assert_array_equal(out.faces, mesh.faces)
    assert drop_specks(mesh)[0] is mesh  # nothing to drop: the same object


def test_drop_specks_leaves_two_surfaces_alone():
    from nurbsfit.mesh import TriMesh, drop_specks

    mesh = _sheet(30)
    v = np.asarray(mesh.vertices)
    two = TriMesh(vertices=np.vstack([v, v + [5.0, 0, 0]]),
                  faces=np.vstack([mesh.faces, np.asarray(mesh.faces) + len(v)]), name="two")
    assert drop_specks(two)[1:] == (0, 0)


def test_surface_with_a_speck_fits_the_scan(tmp_path):
    from nurbsfit.pipeline.surface import reconstruct

    mesh = _sheet(30)
    ref = reconstruct(mesh, tmp_path / "ref", degrees=(3, 3), knots=(2, 2), formats="")
    run = reconstruct(_with_speck(mesh), tmp_path / "speck", degrees=(3, 3), knots=(2, 2), formats="")
    s = json.loads((tmp_path / "speck" / "summary.json").read_text())
    assert s["repairs"]["speck_components_removed"] == 1 and s["repairs"]["speck_faces_removed"] == 4
    assert run.summary["rms_distance"] == pytest.approx(ref.summary["rms_distance"], rel=1e-9)
    assert any("scanner debris" in n for n in run.notes)


def test_cli_segment_with_a_speck(tmp_path, capsys):
    from nurbsfit.cli import main
    from nurbsfit.mesh import write_mesh

    path = tmp_path / "speck.stl"
    write_mesh(_with_speck(_sheet(30)), path)
    assert main(["segment", str(path), "-o", str(tmp_path / "o"), "--quiet", "--no-png"]) == 0
    d = json.loads((tmp_path / "o" / "segments.json").read_text())
    assert d["mesh"]["speck_faces_removed"] == 4 and d["n_patches"] == 1


def test_poor_fit_is_flagged(tmp_path):
    """A fit that misses by more than POOR_RMS / POOR_MAX warns and says so in summary.json; a good one not."""
    from nurbsfit.errors import NurbsfitWarning
    from nurbsfit.examples import carpet_sheet
    from nurbsfit.pipeline.surface import POOR_MAX, POOR_RMS, reconstruct

    from nurbsfit.pipeline.surface import _flag_poor

    mesh = carpet_sheet(20, seed=0, amplitude=0.3)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", NurbsfitWarning)  # a net the caller fixed is not flagged
        run = reconstruct(mesh, tmp_path / "flat", degrees=(1, 1), knots=(0, 0), formats="")
    with pytest.warns(NurbsfitWarning, match="poor fit"):
        _flag_poor(run, tmp_path / "flat")  # what the default search's result gets
    assert run.summary["rms_distance_rel"] > POOR_RMS or run.summary["max_distance_rel"] > POOR_MAX  # the oracle
    s = json.loads((tmp_path / "flat" / "summary.json").read_text())
    assert len(s["warnings"]) == 1 and "poor fit" in s["warnings"][0]
    good = reconstruct(mesh, tmp_path / "good", degrees=(3, 3), knots=(6, 6), formats="")
    assert good.summary["rms_distance_rel"] < POOR_RMS and good.summary["max_distance_rel"] < POOR_MAX
    with warnings.catch_warnings():
        warnings.simplefilter("error", NurbsfitWarning)
        _flag_poor(good, tmp_path / "good")
    assert "warnings" not in json.loads((tmp_path / "good" / "summary.json").read_text())


def _ellipsoid(sub=3):
    import trimesh

    from nurbsfit.mesh import TriMesh

    s = trimesh.creation.icosphere(subdivisions=sub)
    return TriMesh(vertices=np.asarray(s.vertices) * [1.0, 0.8, 0.6], faces=np.asarray(s.faces), name="ellipsoid")


def _without(mesh, drop):
    from nurbsfit.mesh import TriMesh

    keep = np.ones(mesh.n_faces, bool)
    keep[drop] = False
    return TriMesh(vertices=np.array(mesh.vertices), faces=np.asarray(mesh.faces)[keep], name="holed")


def test_close_pinholes_gives_the_closed_mesh_back():
    """A closed mesh without one triangle (a 3-edge loop) or two (a 4-edge loop) is closed again: genus 0,
    no loop, every directed edge once (the new faces agree with their neighbours); one missing triangle
    comes back as itself.  Open scans and tiny meshes are left alone."""
    from nurbsfit.mesh import boundary_loops, close_pinholes, topology

    m = _ellipsoid()
    f = np.asarray(m.faces)
    nb = next(i for i in range(1, len(f)) if len(set(f[i]) & set(f[0])) == 2)
    for drop in ([0], [0, nb]):
        holed = _without(m, drop)
        assert len(boundary_loops(holed)) == 1
        out, n, k = close_pinholes(holed)
        assert (n, k) == (1, len(drop))
        t = topology(out)
        assert t.genus == 0 and not boundary_loops(out)
        g = np.asarray(out.faces)
        np.testing.assert_array_equal(g[: holed.n_faces], holed.faces)   # the file's faces first, unchanged
        e = np.concatenate([g[:, [0, 1]], g[:, [1, 2]], g[:, [2, 0]]])
        assert len(np.unique(e, axis=0)) == len(e)
        if len(drop) == 1:   # the triangle itself, with the winding of the closed mesh (up to rotation)
            a, b = list(g[-1]), list(f[0])
            assert any(a == b[i:] + b[:i] for i in range(3))
    sheet = _sheet(30)
    assert close_pinholes(sheet)[0] is sheet                    # an open scan's rim is no pinhole
    small = _without(_ellipsoid(1), [0])                        # 79 faces: left as it is
    assert close_pinholes(small)[1] == 0


def test_surface_and_segment_on_a_closed_scan_with_a_missing_triangle(tmp_path):
    """`surface` closes the pinhole and fits the closed mesh (the same fit as the closed mesh whose face
    is listed last: the repaired mesh is that mesh), says so in summary.json; `segment` gives the cube
    layout with a label for the closing face too."""
    from nurbsfit.cli import main
    from nurbsfit.mesh import TriMesh, write_mesh
    from nurbsfit.pipeline.surface import reconstruct

    m = _ellipsoid()
    holed = _without(m, [0])
    f = np.asarray(m.faces)
    last = TriMesh(vertices=np.array(m.vertices), faces=np.vstack([f[1:], f[:1]]), name="closed")
    ref = reconstruct(last, tmp_path / "ref", degrees=(3, 3), knots=(2, 2), formats="")
    run = reconstruct(holed, tmp_path / "pin", degrees=(3, 3), knots=(2, 2), formats="")
    s = json.loads((tmp_path / "pin" / "summary.json").read_text())
    assert s["repairs"]["pinholes_closed"] == 1 and s["repairs"]["pinhole_faces_added"] == 1
    assert s["n_patches"] == 6 and s["topology"]["boundary_loops"] == 0
    assert run.summary["rms_distance"] == pytest.approx(ref.summary["rms_distance"], rel=1e-9)
    assert any("pinhole" in n for n in run.notes)
    path = tmp_path / "pin.stl"
    write_mesh(holed, path)
    assert main(["segment", str(path), "-o", str(tmp_path / "o"), "--quiet", "--no-png"]) == 0
    d = json.loads((tmp_path / "o" / "segments.json").read_text())
    assert d["mesh"]["pinholes_closed"] == 1 and d["n_patches"] == 6
    assert len(d["labels"]) == holed.n_faces + 1


def test_solid_of_a_closed_scan_with_a_missing_triangle(tmp_path):
    """`solid` refused a closed scan with one triangle missing ("the mesh is not closed ... fill the holes
    first"); the pinhole is closed now and the solid is the closed scan's: valid, the same deviation."""
    from conftest import data_path
    from nurbsfit.cli import main
    from nurbsfit.mesh import read_mesh, write_mesh

    m = read_mesh(str(data_path("closed/tooth_molar_t8.stl")))
    path = tmp_path / "tooth_pin.stl"
    write_mesh(_without(m, [0]), path)
    assert main(["solid", str(path), "-o", str(tmp_path / "pin"), "--quiet"]) == 0
    s = json.loads((tmp_path / "pin" / "summary.json").read_text())
    assert s["faces_fit"]["pinholes_closed"] == 1 and s["valid"]
    assert s["faces_fit"]["total"]["rms_distance_rel"] < 0.005 and s["faces_fit"]["total"]["max_distance_rel"] < 0.03
