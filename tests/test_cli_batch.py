"""``nurbsfit batch`` (local processes; dask where the extra ``dist`` is installed) and ``--scheduler``
on ``surface``: the same surface.json bytes as ``nurbsfit surface``, batch.json against the written
summaries, failures isolated, reruns, refusals."""

from __future__ import annotations

import importlib.util
import json
import shutil
import sys

import pytest

from nurbsfit.cli import main

FAST = ["--generations", "2", "--population", "8", "--dop-iterations", "5", "--formats", "json", "--quiet"]
HAVE_DASK = importlib.util.find_spec("distributed") is not None


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    from nurbsfit.examples import carpet_sheet
    from nurbsfit.mesh import write_mesh

    d = tmp_path_factory.mktemp("meshes")
    write_mesh(carpet_sheet(n=11, seed=3), d / "a.obj")
    write_mesh(carpet_sheet(n=10, seed=4), d / "b.obj")
    (d / "bad.stl").write_text("solid x\nendsolid x\n")  # no triangles: this mesh fails
    return d


@pytest.fixture(scope="module")
def first(inputs, tmp_path_factory):
    out = tmp_path_factory.mktemp("batch") / "out"
    rc = main(["batch", str(inputs), "-o", str(out), "--jobs", "2", *FAST])
    return rc, out


def _table(out):
    return json.loads((out / "batch.json").read_text())


def test_batch_rows_match_the_outputs_and_a_failure_is_isolated(first, inputs, tmp_path, capsys):
    rc, out = first
    assert rc == 4  # some failed, the others written
    t = _table(out)
    rows = {r["output"]: r for r in t["meshes"]}
    assert set(rows) == {"a", "b", "bad"} and (t["n_done"], t["n_failed"], t["n_pending"]) == (2, 1, 0)
    assert rows["bad"]["status"] == "failed" and "no ASCII STL" in rows["bad"]["error"]
    assert not (out / "bad").exists()
    for name in ("a", "b"):
        s = json.loads((out / name / "summary.json").read_text())
        r = rows[name]
        assert r["status"] == "done" and r["error"] is None and r["reused"] is False
        assert (r["n_control_points"], r["degrees"], r["rms_distance"], r["max_distance"]) == \
            (s["n_control_points"], s["degrees"], s["rms_distance"], s["max_distance"])
        assert r["seconds"] > 0
    # the surface command with the same options gives the same file, byte for byte
    ref = tmp_path / "ref"
    assert main(["surface", str(inputs / "b.obj"), "-o", str(ref), "--jobs", "1", *FAST]) == 0
    assert (ref / "surface.json").read_bytes() == (out / "b" / "surface.json").read_bytes()
    assert not list(out.glob(".*tmp")) and not list(out.glob(".*old"))


def test_rerun_skips_done_meshes_and_force_redoes_them(first, inputs, tmp_path):
    _, out0 = first
    out = tmp_path / "out"
    shutil.copytree(out0, out)
    before = (out / "a" / "surface.json").stat().st_mtime_ns
    (inputs / "fixed").mkdir(exist_ok=True)
    shutil.copy(inputs / "a.obj", inputs / "fixed" / "a.obj")  # same stem in another folder: its own folder
    rc = main(["batch", str(inputs / "a.obj"), str(inputs / "b.obj"), str(inputs / "fixed"), "-o", str(out),
               "--jobs", "1", *FAST])
    assert rc == 0
    rows = {r["output"]: r for r in _table(out)["meshes"]}
    assert set(rows) == {"a", "b", "fixed_a"}  # the first mesh of a stem keeps its folder
    assert rows["a"]["reused"] and rows["b"]["reused"] and not rows["fixed_a"]["reused"]
    assert all(r["status"] == "done" for r in rows.values())
    assert (out / "a" / "surface.json").stat().st_mtime_ns == before  # not written again
    assert (out / "fixed_a" / "surface.json").read_bytes() == (out / "a" / "surface.json").read_bytes()
    rc = main(["batch", str(inputs / "b.obj"), "-o", str(out), "--jobs", "1", "--force", *FAST])
    assert rc == 0 and _table(out)["meshes"][0]["reused"] is False
    shutil.rmtree(inputs / "fixed")


def test_bad_input_exits_2_and_writes_nothing(inputs, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["batch", str(inputs / "missing.stl"), "-o", str(out), "--quiet"]) == 2
    assert "does not exist" in capsys.readouterr().err and not out.exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["batch", str(empty), "-o", str(out), "--quiet"]) == 2
    assert "holds no mesh files" in capsys.readouterr().err and not out.exists()
    assert main(["batch", str(inputs / "a.obj"), "-o", str(out), "--quiet", "--degrees", "9", "9"]) == 2
    assert "--degrees must be between 1 and 6" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("cmd", ["surface", "batch"])
def test_scheduler_without_dask_is_refused_with_the_install_line(inputs, tmp_path, capsys, monkeypatch, cmd):
    if HAVE_DASK:
        monkeypatch.setitem(sys.modules, "distributed", None)  # as on the bare install
    out = tmp_path / "out"
    rc = main([cmd, str(inputs / "a.obj"), "-o", str(out), "--scheduler", "local:2", "--quiet"])
    assert rc == 2
    assert "pip install 'nurbsfit[dist]'" in capsys.readouterr().err and not out.exists()
    monkeypatch.setenv("NURBSFIT_SCHEDULER", "local:2")  # the environment's default is refused the same way
    assert main([cmd, str(inputs / "a.obj"), "-o", str(out), "--quiet"]) == 2 and not out.exists()


@pytest.mark.skipif(not HAVE_DASK, reason="needs the extra dist (pip install 'nurbsfit[dist]')")
def test_batch_on_a_local_dask_cluster_same_bytes(first, inputs, tmp_path):
    _, out0 = first
    out = tmp_path / "dask"
    rc = main(["batch", str(inputs / "a.obj"), str(inputs / "bad.stl"), "-o", str(out), "--scheduler", "local:2",
               *FAST])
    assert rc == 4
    t = _table(out)
    assert t["where"] == "dask local:2" and (t["n_done"], t["n_failed"]) == (1, 1)
    assert (out / "a" / "surface.json").read_bytes() == (out0 / "a" / "surface.json").read_bytes()


@pytest.mark.skipif(not HAVE_DASK, reason="needs the extra dist (pip install 'nurbsfit[dist]')")
def test_surface_search_on_a_local_dask_cluster_same_bytes(first, inputs, tmp_path):
    _, out0 = first
    s = tmp_path / "surface"
    assert main(["surface", str(inputs / "a.obj"), "-o", str(s), "--scheduler", "local:1", *FAST]) == 0
    assert (s / "surface.json").read_bytes() == (out0 / "a" / "surface.json").read_bytes()


def test_a_worker_process_that_dies_fails_only_its_mesh(inputs, tmp_path, monkeypatch):
    """A mesh whose local worker process dies (os._exit, as the OOM killer would) breaks the pool: the
    other meshes are fitted again and done, the mesh that killed it twice is a failed row."""
    import os

    import nurbsfit.pipeline.batch as batch

    real = batch.fit_mesh

    def fit_mesh(mesh_name, data, options, weld_tol=1e-9):
        if "crash" in mesh_name:
            os._exit(1)
        return real(mesh_name, data, options, weld_tol)

    fit_mesh.__module__, fit_mesh.__qualname__ = real.__module__, real.__qualname__  # pickled by reference
    monkeypatch.setattr(batch, "fit_mesh", fit_mesh)  # the forked workers inherit the patched module
    shutil.copy(inputs / "b.obj", tmp_path / "crash.obj")
    meshes = [inputs / "a.obj", tmp_path / "crash.obj", inputs / "b.obj"]
    t = batch.run_batch(meshes, tmp_path / "out", {"degrees": (2, 2), "knots": (2, 2), "formats": ""}, jobs=2)
    rows = {r["output"]: r for r in t["meshes"]}
    assert rows["crash"]["status"] == "failed" and "died" in rows["crash"]["error"]
    assert rows["a"]["status"] == rows["b"]["status"] == "done"
    assert (tmp_path / "out" / "a" / "surface.json").exists() and not (tmp_path / "out" / "crash").exists()


def test_batch_takes_point_clouds_like_surface(tmp_path):
    """A point-cloud file in a batch is fitted as `nurbsfit surface CLOUD` fits it: same bytes."""
    import numpy as np

    from nurbsfit.examples import carpet_sheet

    mesh, uv = carpet_sheet(n=12, seed=5, return_params=True)
    cloud = tmp_path / "c.csv"
    np.savetxt(cloud, np.column_stack([np.asarray(uv), np.asarray(mesh.vertices)]), delimiter=",",
               header="u,v,x,y,z", comments="")
    fixed = ["--degrees", "3", "3", "--knots", "2", "2", "--formats", "json", "--quiet"]
    out = tmp_path / "out"
    assert main(["batch", str(cloud), "-o", str(out), "--jobs", "1", *fixed]) == 0
    row = _table(out)["meshes"][0]
    assert row["status"] == "done" and row["n_control_points"] == 36
    ref = tmp_path / "ref"
    assert main(["surface", str(cloud), "-o", str(ref), *fixed]) == 0
    assert (ref / "surface.json").read_bytes() == (out / "c" / "surface.json").read_bytes()
