"""``nurbsfit patches``: files written, numbers consistent with the written surface, exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import pictures
from nurbsfit.cli import main
from nurbsfit.examples.surfaces import saddle_surface
from nurbsfit.mesh import TriMesh, write_mesh

from test_fit_multipatch import grid_patches


@pytest.fixture(scope="module")
def patch_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("patches")
    paths = []
    for k, m in enumerate(grid_patches(saddle_surface, (2, 2), 9, jitter=0.15)):
        p = d / f"p{k}.ply"      # float64 coordinates: seam vertices coincide exactly
        write_mesh(m, p)
        paths.append(str(p))
    return paths


@pytest.mark.parametrize("continuity", ["C0", "C1"])
def test_patches_cli_writes_outputs(tmp_path, patch_files, continuity):
    from nurbsfit.fit.multipatch import seam_defects
    from nurbsfit.fit import point_distances
    from nurbsfit.spline.io import read_nurbsfit

    out = tmp_path / "out"
    rc = main(["patches", *patch_files, "-o", str(out), "--degrees", "3", "3", "--knots", "2", "2",
               "--continuity", continuity, "--quiet", "--formats", "json,xml,vtk"])
    assert rc == 0
    for name in ("surface.json", "summary.json", *pictures("deviation.png"), "surface.xml", "surface.vtu"):
        assert (out / name).stat().st_size > 0
    assert not list(out.glob(".*tmp*"))          # atomic writes leave no temporary files
    s = json.loads((out / "summary.json").read_text())
    mp = read_nurbsfit(out / "surface.json")
    assert len(mp.patches) == 4 and len(mp.interfaces) == 4
    assert all(i["continuity"] == continuity for i in mp.interfaces)
    # the seam measures recomputed from the written file (interfaces as written)
    seams = seam_defects(mp, mp.interfaces)
    assert max(x["max_gap"] for x in seams) <= 1e-12
    assert s["max_seam_gap"] <= 1e-12
    if continuity == "C1":
        assert s["max_normal_angle_deg"] <= 1e-8
        assert max(x["max_normal_angle_deg"] for x in seams) <= 1e-8
    # the reported distances are to the poly-NURBS (union of the patches): each point's figure is at most
    # its own-patch distance (Newton from its parameters, recomputed from the written surfaces) and agrees
    # with a brute-force oracle, the nearest of 301 x 301 samples of every patch: a sample is a point of the
    # surface (brute >= true distance), and the foot point is within a sample spacing h of a sample
    # (brute^2 <= true^2 + h^2)
    from scipy.spatial import cKDTree
    from nurbsfit.mesh import read_mesh
    from nurbsfit.fit.multipatch import find_layout, parametrize_patches

    meshes = [read_mesh(p) for p in patch_files]
    params, _ = parametrize_patches(meshes, find_layout(meshes))
    t = np.linspace(0.0, 1.0, 301)
    U, V = np.meshgrid(t, t, indexing="ij")
    grid = np.column_stack([U.ravel(), V.ravel()])
    X = np.concatenate([np.asarray(surf.evaluate(grid)) for surf in mp.patches])
    spacing = max(np.linalg.norm(np.diff(np.asarray(surf.evaluate(grid)).reshape(301, 301, 3), axis=a),
                                 axis=2).max() for surf in mp.patches for a in (0, 1))
    tree = cKDTree(X)
    own_all, brute_all = [], []
    for k, (surf, prm) in enumerate(zip(mp.patches, params)):
        P = np.asarray(prm.mesh.vertices)
        own = point_distances(surf, P, np.asarray(prm.uv))
        brute = tree.query(P)[0]
        pk = s["patches"][k]
        assert pk["max_distance_own_patch_rel"] * s["total"]["bbox_diagonal"] == pytest.approx(own.max(), rel=1e-9)
        assert pk["rms_distance"] <= np.sqrt(np.mean(own * own)) * (1 + 1e-12)
        assert pk["max_distance"] <= own.max() * (1 + 1e-12)
        assert pk["rms_distance"] ** 2 <= np.mean(brute * brute) * (1 + 1e-9) <= pk["rms_distance"] ** 2 + spacing ** 2
        assert pk["max_distance"] ** 2 <= brute.max() ** 2 * (1 + 1e-9) <= pk["max_distance"] ** 2 + spacing ** 2
        own_all.append(own)
        brute_all.append(brute)
    own_all, brute_all = np.concatenate(own_all), np.concatenate(brute_all)
    assert s["total"]["max_distance_own_patch"] == pytest.approx(own_all.max(), rel=1e-9)
    rt, mt = s["total"]["rms_distance"], s["total"]["max_distance"]
    assert rt ** 2 <= np.mean(brute_all ** 2) * (1 + 1e-9) <= rt ** 2 + spacing ** 2
    assert mt ** 2 <= brute_all.max() ** 2 * (1 + 1e-9) <= mt ** 2 + spacing ** 2
    assert s["total"]["max_distance"] <= s["total"]["max_distance_own_patch"] * (1 + 1e-12)
    assert s["n_independent_control_points"] < s["n_control_points"] == 4 * 36
    assert s["design_variables_eq40"] == s["design_variables_by_classes"]   # the 2x2 grid has no cycle


def test_patches_cli_labels(tmp_path, patch_files):
    from nurbsfit.mesh import read_mesh

    meshes = [read_mesh(p) for p in patch_files]
    V = np.concatenate([m.vertices for m in meshes])
    F = np.concatenate([np.asarray(m.faces) + sum(x.n_vertices for x in meshes[:k]) for k, m in enumerate(meshes)])
    one = tmp_path / "all.ply"
    write_mesh(TriMesh(V, F, name="all"), one)      # read_mesh welds the seams
    lab = tmp_path / "labels.txt"
    np.savetxt(lab, np.repeat(np.arange(4), [m.n_faces for m in meshes]), fmt="%d")
    out = tmp_path / "out"
    assert main(["patches", str(one), "--labels", str(lab), "-o", str(out), "--degrees", "2", "2",
                 "--knots", "1", "1", "--quiet", "--formats", "json"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["n_patches"] == 4 and len(s["seams"]) == 4 and s["max_seam_gap"] <= 1e-12


def test_patches_cli_bad_input(tmp_path, patch_files, capsys):
    out = str(tmp_path / "o")
    assert main(["patches", str(tmp_path / "missing.stl"), "-o", out, "--quiet"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["patches", *patch_files, "-o", out, "--degrees", "0", "3", "--quiet"]) == 2
    assert "--degrees must be between 1 and 6" in capsys.readouterr().err
    # a patch given twice: every seam edge then belongs to three patches
    assert main(["patches", *patch_files, patch_files[0], "-o", out, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "belongs to 3 patches" in err and "a seam joins exactly two patches" in err
    lab = tmp_path / "bad.txt"
    lab.write_text("0 1 2\n")
    assert main(["patches", patch_files[0], "--labels", str(lab), "-o", out, "--quiet"]) == 2
    assert "labels for" in capsys.readouterr().err
    cf = tmp_path / "corners.json"
    cf.write_text("[null, null]")
    assert main(["patches", *patch_files, "--corners", str(cf), "-o", out, "--quiet"]) == 2
    assert "expected a JSON list of 4 entries" in capsys.readouterr().err
    assert not (tmp_path / "o" / "surface.json").exists()
