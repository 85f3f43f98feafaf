"""Tests of ``nurbsfit segment`` (in-process)."""

from __future__ import annotations

import json

import numpy as np
from conftest import have_matplotlib

from nurbsfit.cli import main
from nurbsfit.mesh import TriMesh, read_mesh, write_mesh
from nurbsfit.segment import segment


def _ico_file(tmp_path, sub=2, name="ico.stl", scale=(1.0, 1.0, 1.0)):
    import trimesh

    t = trimesh.creation.icosphere(subdivisions=sub)
    m = TriMesh(np.asarray(t.vertices) * np.asarray(scale), np.asarray(t.faces), name=name)
    return write_mesh(m, tmp_path / name)


def test_segment_writes_json_png(tmp_path, capsys):
    src = _ico_file(tmp_path, scale=(2.0, 1.0, 1.0))
    out = tmp_path / "out"
    assert main(["segment", str(src), "-o", str(out), "--labels-txt"]) == 0
    d = json.loads((out / "segments.json").read_text())
    ref = segment(read_mesh(src))
    assert d["labels"] == ref.labels.tolist() and d["corners"] == ref.corners.tolist()
    assert d["n_patches"] == 6 and len(d["adjacency"]) == 12
    assert np.array_equal(np.asarray(d["m_conn"]) > 0, ref.m_conn > 0)
    assert [p["vertices"] for p in d["patches"]] == ref.n_vertices.tolist()
    assert d["mesh"]["faces"] == len(d["labels"])
    lab = np.loadtxt(out / "labels.txt", dtype=np.int64)
    assert lab.tolist() == d["labels"]
    if have_matplotlib():
        assert (out / "segments.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    assert "6 patches" in text and "aspect ratio" in text


def test_segment_quiet_and_labels_feed_patches(tmp_path, capsys):
    src = _ico_file(tmp_path, sub=2)
    out = tmp_path / "seg"
    assert main(["segment", str(src), "-o", str(out), "--quiet", "--no-png", "--labels-txt"]) == 0
    assert capsys.readouterr().out == ""
    assert not (out / "segments.png").exists()
    d = json.loads((out / "segments.json").read_text())
    # the corners as nurbsfit patches --corners takes them: 3-D points per patch
    x = read_mesh(src).vertices
    (tmp_path / "corners.json").write_text(json.dumps([x[c].tolist() for c in d["corners"]]))
    rc = main(["patches", str(src), "--labels", str(out / "labels.txt"), "--corners", str(tmp_path / "corners.json"),
               "--continuity", "C1", "--degrees", "3", "3", "--knots", "2", "2", "-o", str(tmp_path / "fit"),
               "--quiet", "--formats", "json"])
    assert rc == 0, capsys.readouterr().err
    s = json.loads((tmp_path / "fit" / "summary.json").read_text())
    assert s["n_patches"] == 6
    assert s["max_seam_gap"] <= 1e-9 * s["total"]["bbox_diagonal"]


def test_segment_refuses_two_components(tmp_path, capsys):
    import trimesh

    a = trimesh.creation.icosphere(subdivisions=1)
    b = trimesh.creation.icosphere(subdivisions=2)
    v = np.concatenate([a.vertices, b.vertices + 5.0])
    f = np.concatenate([a.faces, b.faces + len(a.vertices)])
    src = write_mesh(TriMesh(v, f, name="two"), tmp_path / "two.stl")
    out = tmp_path / "out"
    assert main(["segment", str(src), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "2 separate components (triangles: 320, 80)" in err
    assert not out.exists()


def test_segment_refuses_nonmanifold_edge(tmp_path, capsys):
    import trimesh

    a = trimesh.creation.icosphere(subdivisions=1)
    f = np.asarray(a.faces)
    e = f[0, :2]
    v = np.concatenate([a.vertices, [[0.0, 0.0, 0.0]]])
    f = np.concatenate([f, [[e[0], e[1], len(v) - 1]]])
    src = tmp_path / "fin.obj"
    src.write_text("".join(f"v {p[0]} {p[1]} {p[2]}\n" for p in v) + "".join(f"f {t[0]+1} {t[1]+1} {t[2]+1}\n" for t in f))
    out = tmp_path / "out"
    assert main(["segment", str(src), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "non-manifold edge" in err and f"vertices {min(e)}-{max(e)}" in err
    assert not out.exists()


def test_segment_bad_patches_count_names_the_flag(tmp_path, capsys):
    src = _ico_file(tmp_path, sub=1)
    out = tmp_path / "out"
    assert main(["segment", str(src), "-o", str(out), "--patches", "7"]) == 2
    err = capsys.readouterr().err
    assert "7 is not a supported number for --patches" in err and "6, 10, 14" in err
    assert not out.exists()


def test_segment_patches_auto_keeps_six_on_a_sphere(tmp_path, capsys):
    """--patches auto and fit (the surface pipeline's choice) on a round mesh: the cube layout, the decision
    written."""
    src = _ico_file(tmp_path, sub=2)
    out = tmp_path / "out"
    assert main(["segment", str(src), "-o", str(out), "--patches", "auto", "--no-png", "--quiet"]) == 0
    d = json.loads((out / "segments.json").read_text())
    assert d["n_patches"] == 6 and d["info"]["patch_count"]["patches"] == 6
    # --patches fit (nurbsfit surface's default): no map squeezes, the six kept, the inset record written
    assert main(["segment", str(src), "-o", str(tmp_path / "fit"), "--patches", "fit", "--no-png", "--quiet"]) == 0
    d = json.loads((tmp_path / "fit" / "segments.json").read_text())
    assert d["n_patches"] == 6 and d["info"]["inset"]["splits"] == 0
    assert max(d["info"]["inset"]["area_distortion_mean_after"]) <= 50
    import pytest

    with pytest.raises(SystemExit) as exc:       # argparse: usage error, exit status 2
        main(["segment", str(src), "-o", str(tmp_path / "o2"), "--patches", "many"])
    assert exc.value.code == 2 and not (tmp_path / "o2").exists()
    assert "whole number, 'fit' or 'auto'" in capsys.readouterr().err
