"""Tests of ``nurbsfit parametrize`` (in-process)."""

from __future__ import annotations

import json

import numpy as np
from conftest import data_path, have_matplotlib

from nurbsfit.cli import main
from nurbsfit.mesh import read_mesh
from nurbsfit.io.parametrization import read_parametrization
from nurbsfit.param import parametrize

KEYS = ["format", "kind", "method", "vertices", "faces", "uv", "boundary", "corners", "flipped", "angle_distortion"]


def test_parametrize_writes_json_png_and_summary(tmp_path, capsys):
    src = data_path("open/face_fran_cut.stl")
    out = tmp_path / "out"
    rc = main(["parametrize", str(src), "-o", str(out), "--method", "mean-value"])
    assert rc == 0
    d = json.loads((out / "parametrization.json").read_text())
    assert all(k in d for k in KEYS)
    assert (d["format"], d["kind"], d["method"]) == ("nurbsfit/1", "parametrization", "mean-value")
    # the file holds the welded mesh the uv belong to, and the same map as the library gives
    mesh = read_mesh(src)
    ref = parametrize(mesh, method="mean-value")
    np.testing.assert_array_equal(np.asarray(d["vertices"]), ref.mesh.vertices)
    np.testing.assert_array_equal(np.asarray(d["faces"]), ref.mesh.faces)
    np.testing.assert_array_equal(np.asarray(d["uv"]), ref.uv)
    assert d["corners"] == ref.corners.tolist() and d["boundary"] == ref.boundary.tolist()
    assert d["flipped"] == 0
    assert d["angle_distortion"]["mean"] == ref.quality.angle_distortion_mean
    uv = np.asarray(d["uv"])
    assert uv.min() >= 0 and uv.max() <= 1
    if have_matplotlib():
        assert (out / "parametrization.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    else:  # the bare install: skipped (with one warning, tests/test_pipeline.py)
        assert not (out / "parametrization.png").exists()
    text = capsys.readouterr().out
    assert "flipped triangles: 0" in text and "angle distortion" in text
    # the reader gives the same map back
    back = read_parametrization(out / "parametrization.json")
    np.testing.assert_array_equal(back.uv, ref.uv)


def test_parametrize_with_corners_and_quiet(tmp_path, capsys):
    src = data_path("open/face_fran_cut.stl")
    mesh = read_mesh(src)
    auto = parametrize(mesh)
    c = np.roll(auto.corners, 1).tolist()    # another valid counter-clockwise choice
    rc = main(["parametrize", str(src), "-o", str(tmp_path), "--corners", *map(str, c), "--quiet", "--no-png"])
    assert rc == 0
    assert capsys.readouterr().out == ""
    d = json.loads((tmp_path / "parametrization.json").read_text())
    assert d["corners"] == c
    uv = np.asarray(d["uv"])
    np.testing.assert_array_equal(uv[c], [[0, 0], [1, 0], [1, 1], [0, 1]])
    assert not (tmp_path / "parametrization.png").exists()


def test_parametrize_bad_input_exits_2(tmp_path, capsys):
    rc = main(["parametrize", str(data_path("open/powerplant_annulus_gismo.stl")), "-o", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "2 boundary loops" in err and "patches" in err
    assert not (tmp_path / "parametrization.json").exists()
    src = data_path("open/face_fran_cut.stl")
    auto = parametrize(read_mesh(src))
    inner = int(np.setdiff1d(np.arange(auto.mesh.n_vertices), auto.boundary)[0])
    c = [*map(str, auto.corners[:3]), str(inner)]
    rc = main(["parametrize", str(src), "-o", str(tmp_path), "--corners", *c])
    assert rc == 2
    assert "not on the boundary" in capsys.readouterr().err


def test_parametrize_corner_points_snap_to_boundary(tmp_path, capsys):
    src = data_path("open/face_fran_cut.stl")
    auto = parametrize(read_mesh(src))
    pts = (auto.mesh.vertices[auto.corners] + 1e-4).ravel()
    rc = main(["parametrize", str(src), "-o", str(tmp_path), "--quiet", "--no-png",
               "--corner-points", *map(repr, pts.tolist())])
    assert rc == 0
    d = json.loads((tmp_path / "parametrization.json").read_text())
    assert d["corners"] == auto.corners.tolist()
    rc = main(["parametrize", str(src), "-o", str(tmp_path), "--corners", "0", "1", "2", "3",
               "--corner-points", *map(repr, pts.tolist())])
    assert rc == 2
    assert "not both" in capsys.readouterr().err
