"""Point clouds as input (issue 17): read_points, parametrized clouds to the fit, raw clouds, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import data_path
from nurbsfit.cli import main
from nurbsfit.errors import MeshFileError
from nurbsfit.io.points import PointSet, is_point_file, read_points


def _sheet(n=30, seed=0, noise=0.0):
    """A curved sheet z = f(x, y) sampled at jittered points, with its exact (u, v) in [0, 1]²."""
    rng = np.random.default_rng(seed)
    g = (np.arange(n) + 0.5) / n
    U, V = np.meshgrid(g, g, indexing="ij")
    uv = np.column_stack([U.ravel(), V.ravel()]) + rng.uniform(-0.3, 0.3, (n * n, 2)) / n
    uv = np.clip(uv, 0, 1)
    x, y = 2 * uv[:, 0], 1.5 * uv[:, 1]
    P = np.column_stack([x, y, 0.3 * np.sin(2 * x) * np.cos(1.5 * y)])
    if noise:
        P = P + rng.normal(0, noise, P.shape)
    return uv, P


# ----------------------------------------------------------------------------- reading
def test_tables_npz_ply_round_trip_with_and_without_parameters(tmp_path):
    uv, P = _sheet(8)
    np.savetxt(tmp_path / "a.csv", np.column_stack([uv, P]), delimiter=",", header="u,v,x,y,z", comments="")
    np.savetxt(tmp_path / "b.txt", P)
    np.savetxt(tmp_path / "c.xyz", np.column_stack([P, np.ones((len(P), 3))]))       # normals ignored
    rows = (" ".join(repr(float(c)) for c in p) + " 7 1 2 3" for p in P)   # Leica PTS: count, x y z i r g b
    (tmp_path / "d.pts").write_text(f"{len(P)}\n" + "\n".join(rows))
    np.savez(tmp_path / "e.npz", uv=uv, points=P)
    np.savez(tmp_path / "f.npz", xyz=P.T)                                               # 3 x n, as G+Smo stores it
    import trimesh

    trimesh.PointCloud(P).export(tmp_path / "g.ply")
    for name, has_uv in (("a.csv", True), ("b.txt", False), ("c.xyz", False), ("d.pts", False), ("e.npz", True),
                         ("f.npz", False), ("g.ply", False)):
        assert is_point_file(tmp_path / name), name
        c = read_points(tmp_path / name)
        np.testing.assert_allclose(c.points, P, rtol=1e-7, atol=1e-12, err_msg=name)
        assert c.parametrized == has_uv, name
        if has_uv:
            np.testing.assert_allclose(c.uv, uv, rtol=1e-7, atol=1e-12)


def test_gismo_xml_point_cloud_is_read_with_its_parameters():
    c = read_points(data_path("splines/deepdrawingC_pointcloud_gismo.xml"))
    assert c.points.shape == (2969, 3) and c.uv.shape == (2969, 2) and c.format == "gismo-xml"


def test_a_ply_mesh_is_not_a_point_cloud(tmp_path):
    from nurbsfit.examples import carpet_sheet
    from nurbsfit.mesh import write_mesh

    write_mesh(carpet_sheet(n=6, seed=0), tmp_path / "m.ply")
    assert not is_point_file(tmp_path / "m.ply")


@pytest.mark.parametrize("content, match", [
    ("1 2 3\n4 5 6\n7 8\n", r"line 3 has 2 columns"),
    ("1 2 3 4\n" * 12, r"has 4 columns; a table needs 3 .* or 5"),
    ("".join(f"{k} {k * k} 1\n" for k in range(11)) + "nan 1 2\n1 inf 3\n",
     r"2 point\(s\) with NaN or inf at line 12, 13"),
    ("1 2 3\n4 5 6\n", r"only 2 points"),
    ("# only a comment\n\n", r"no points"),
    ("x,y,z\n1,2,abc\n", r"line 2 is not numbers"),
])
def test_bad_tables_get_one_line_errors_naming_the_place(tmp_path, content, match):
    path = tmp_path / "bad.txt"
    path.write_text(content)
    with pytest.raises(MeshFileError, match=match) as ei:
        read_points(path)
    assert "\n" not in str(ei.value) and str(path) in str(ei.value)


def test_empty_truncated_and_unknown_files(tmp_path):
    (tmp_path / "e.xyz").write_bytes(b"")
    with pytest.raises(MeshFileError, match="empty"):
        read_points(tmp_path / "e.xyz")
    (tmp_path / "t.npz").write_bytes(b"PK\x03\x04garbage")
    with pytest.raises(MeshFileError, match="truncated or corrupt"):
        read_points(tmp_path / "t.npz")
    (tmp_path / "c.pts").write_text("20\n1 2 3\n4 5 6\n")
    with pytest.raises(MeshFileError, match="announces 20 points but 2"):
        read_points(tmp_path / "c.pts")
    with pytest.raises(MeshFileError, match="unknown point-cloud format"):
        read_points(tmp_path / "x.abc")


# ----------------------------------------------------------------------------- parametrized clouds
def test_given_parameters_outside_the_unit_square_are_mapped_affinely_and_fit_the_same():
    from nurbsfit.fit import fit_surface
    from nurbsfit.pipeline.points import cloud_parametrization

    uv, P = _sheet(20)
    fits = []
    for scale, shift in (([4.0, 0.5], [-1.0, 3.0]), ([-2.0, 7.0], [0.5, -9.0])):   # a reflection in u too
        param, info = cloud_parametrization(PointSet(points=P, uv=uv * scale + shift))
        assert info["uv_scaled_from"] is not None
        assert param.uv.min() == 0.0 and param.uv.max() == 1.0
        fits.append((param.uv, fit_surface(param, degrees=(3, 2), n_knots=(3, 4), smoothing=0.0, distances=False)))
    (u1, a), (u2, b) = fits
    # the same B-spline space up to the affine map of the domain: the same fitted values at every point
    np.testing.assert_allclose(a.surface.evaluate(u1), b.surface.evaluate(u2), atol=1e-10)


def test_deepdrawing_cloud_error_equals_gismo_gsfitting():
    gs = pytest.importorskip("pygismo", reason="G+Smo (pygismo) not installed")
    from nurbsfit.fit import fit_surface
    from nurbsfit.pipeline.points import cloud_parametrization

    c = read_points(data_path("splines/deepdrawingC_pointcloud_gismo.xml"))
    p, r = 3, 4
    lo, hi = c.uv.min(0), c.uv.max(0)
    kv = [gs.nurbs.gsKnotVector(list(np.r_[[lo[d]] * (p + 1), np.linspace(lo[d], hi[d], r + 2)[1:-1],
                                         [hi[d]] * (p + 1)]), p) for d in range(2)]
    basis = gs.nurbs.gsTensorBSplineBasis2(kv[0], kv[1])   # held: gsFitting keeps a reference only
    F = gs.modelling.gsFitting(np.ascontiguousarray(c.uv.T), np.ascontiguousarray(c.points.T), basis)
    F.compute(0.0)
    eg = np.linalg.norm(np.asarray(F.result().eval(np.ascontiguousarray(c.uv.T))).T - c.points, axis=1)
    param, _ = cloud_parametrization(c)
    res = fit_surface(param, degrees=(p, p), n_knots=(r, r), smoothing=0.0, distances=False, k_max="length")
    en = np.linalg.norm(res.surface.evaluate(param.uv) - c.points, axis=1)
    assert np.sqrt(np.mean(en ** 2)) == pytest.approx(np.sqrt(np.mean(eg ** 2)), rel=1e-6)
    assert en.max() == pytest.approx(eg.max(), rel=1e-6)


def test_cli_surface_takes_a_parametrized_csv_and_writes_the_usual_files(tmp_path):
    uv, P = _sheet(20)
    path = tmp_path / "cloud.csv"
    np.savetxt(path, np.column_stack([uv, P]), delimiter=",")
    out = tmp_path / "out"
    assert main(["surface", str(path), "-o", str(out), "--degrees", "3", "3", "--knots", "4", "4", "--quiet",
                 "--formats", ""]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["cloud"]["kind"] == "parametrized" and s["cloud"]["uv_scaled_from"] is None
    assert s["n_points"] == len(P)
    from nurbsfit.fit import fit_surface
    from nurbsfit.io.parametrization import read_parametrization
    from nurbsfit.spline.io import read_nurbsfit

    surf = read_nurbsfit(out / "surface.json")
    d = np.linalg.norm(surf.evaluate(uv) - P, axis=1)
    assert s["rms_param"] == pytest.approx(float(np.sqrt(np.mean(d * d))), rel=1e-9)
    ref = fit_surface(P, uv, degrees=3, n_knots=4, smoothing=s["lambda"] * 1.0, distances=False)
    assert ref.surface.degrees == surf.degrees
    back = read_parametrization(out / "parametrization.json")
    assert back.mesh is None and np.array_equal(back.uv, uv)


def test_cli_tolerance_mode_on_a_parametrized_cloud_meets_the_tolerance(tmp_path):
    uv, P = _sheet(25)
    path = tmp_path / "cloud.npz"
    np.savez(path, uv=uv, points=P)
    out = tmp_path / "out"
    assert main(["surface", str(path), "-o", str(out), "--tolerance", "0.2%", "--quiet", "--formats", ""]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["tolerance_met"] and s["max_distance"] <= s["tolerance"] * (1 + 1e-9)


# ----------------------------------------------------------------------------- raw clouds
def test_raw_cloud_parametrization_is_a_valid_disk_map_and_counts_the_outliers():
    from nurbsfit.param.cloud import parametrize_cloud

    uv, P = _sheet(28, noise=1e-3)
    rng = np.random.default_rng(5)
    lo, hi = P.min(0), P.max(0)
    far = lo + rng.random((6, 3)) * (hi - lo) + [0, 0, 0.8]           # well off the sheet
    X = np.vstack([P, far])
    param, info = parametrize_cloud(X, seed=0)
    assert info["outliers"] >= 6
    assert not np.isin(np.arange(len(P), len(X)), info["kept"]).any()   # every planted outlier dropped
    assert info["n_input"] == len(X) and param.quality.flipped == 0
    assert np.all((param.uv >= 0) & (param.uv <= 1))
    # the map keeps the sheet's layout: the uv are close to an affine image of the true parameters
    k = info["kept"]
    A = np.column_stack([uv[k], np.ones(len(k))])
    for flip in (False, True):
        t = param.uv[: len(k)][:, ::-1] if flip else param.uv[: len(k)]
        coef, *_ = np.linalg.lstsq(A, t, rcond=None)
        if np.sqrt(np.mean((A @ coef - t) ** 2)) < 0.03:
            break
    else:
        pytest.fail("the cloud's map is not close to the sheet's own parameters")
    pn, info2 = parametrize_cloud(X, outliers="none")
    assert info2["outliers"] == 0


@pytest.mark.parametrize("noisy", [False, True])
def test_cli_surface_on_a_raw_xyz_fits_as_well_as_the_mesh(tmp_path, noisy):
    """The issue's aims: from the clean points within 1.2x the mesh-based RMS, from noisy ones (0.1 % noise,
    0.5 % outliers) within 2x, both measured at the original vertices."""
    from nurbsfit.fit.distance import closest_points
    from nurbsfit.mesh import read_mesh
    from nurbsfit.spline.io import read_nurbsfit

    mesh = read_mesh(data_path("open/face_fran_cut.stl"))
    V = np.asarray(mesh.vertices)
    X = V
    if noisy:
        rng = np.random.default_rng(0)
        X = V + rng.normal(0, 1e-3 * np.linalg.norm(np.ptp(V, 0)), V.shape)
        X = np.vstack([X, V.min(0) + rng.random((11, 3)) * np.ptp(V, 0)])
    path = tmp_path / "face.xyz"
    np.savetxt(path, X)
    out, ref = tmp_path / "cloud", tmp_path / "mesh"
    opts = ["--degrees", "3", "3", "--knots", "6", "6", "--quiet", "--formats", ""]
    assert main(["surface", str(path), "-o", str(out), *opts]) == 0
    assert main(["surface", str(data_path("open/face_fran_cut.stl")), "-o", str(ref), *opts]) == 0
    s, m = (json.loads((d / "summary.json").read_text()) for d in (out, ref))
    assert s["cloud"]["kind"] == "raw" and "correction" in s["cloud"]
    # the correction runs the hybrid fit's stopping rule (not a fixed 3 rounds) and lowers the RMS distance
    from nurbsfit.fit.correction import CORRECTION_MAX_ROUNDS

    assert 1 <= s["cloud"]["correction"]["rounds"] <= CORRECTION_MAX_ROUNDS
    assert s["rms_distance"] < s["cloud"]["correction"]["rms_before"]
    assert s["cloud"]["dropped"] == (0 if not noisy else s["cloud"]["outliers"]) and s["cloud"]["outliers"] <= 11

    def rms_at_vertices(d):   # distances of the original vertices, Newton from the nearest point's uv
        from scipy.spatial import cKDTree

        from nurbsfit.io.parametrization import read_parametrization

        surf = read_nurbsfit(d / "surface.json")
        param = read_parametrization(d / "parametrization.json")
        _, j = cKDTree(param.points).query(V)
        dist, _ = closest_points(surf, V, np.clip(param.uv[j], 0, 1))
        return float(np.sqrt(np.mean(dist ** 2)))

    assert rms_at_vertices(out) <= (2.0 if noisy else 1.2) * rms_at_vertices(ref)


def test_cli_refuses_bad_clouds_with_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("1,2,3\n4,5\n")
    assert main(["surface", str(path), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "line 2 has 2 columns" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
    good = tmp_path / "ok.xyz"
    np.savetxt(good, _sheet(5)[1])
    assert main(["surface", str(good), "-o", str(tmp_path / "o2"), "--outliers", "0.5"]) == 2
    assert "--outliers" in capsys.readouterr().err


def test_cli_hybrid_search_on_a_parametrized_cloud_writes_its_history(tmp_path):
    uv, P = _sheet(22)
    path = tmp_path / "cloud.csv"
    np.savetxt(path, np.column_stack([uv, P]))
    out = tmp_path / "out"
    assert main(["surface", str(path), "-o", str(out), "--population", "8", "--generations", "3",
                 "--dop-iterations", "5", "--jobs", "1", "--quiet", "--formats", ""]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["mode"] == "hybrid optimisation" and (out / "history.json").exists()
    assert s["rms_distance"] < 0.01 * s["bbox_diagonal"]


def test_cli_inspect_and_parametrize_take_clouds(tmp_path, capsys):
    uv, P = _sheet(24, noise=2e-3)
    path = tmp_path / "raw.xyz"
    np.savetxt(path, P)
    assert main(["inspect", str(path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["points"] == len(P) and not d["parametrized"] and d["outliers"] == 0
    # the noise estimate sees the planted noise (sigma 2e-3; the sheet's curvature adds a little)
    assert 1e-3 < d["noise"] < 4e-3
    np.testing.assert_allclose(d["bbox"]["min"], P.min(0))
    out = tmp_path / "p"
    assert main(["parametrize", str(path), "-o", str(out), "--quiet", "--no-png"]) == 0
    from nurbsfit.io.parametrization import read_parametrization

    param = read_parametrization(out / "parametrization.json")
    assert param.mesh.n_vertices == len(P) and param.quality.flipped == 0


def test_las_points_are_read_with_laspy(tmp_path):
    laspy = pytest.importorskip("laspy", reason="laspy (extra 'las') not installed")
    _, P = _sheet(6)
    hdr = laspy.LasHeader(point_format=3, version="1.2")
    hdr.scales = np.array([1e-6, 1e-6, 1e-6])
    hdr.offsets = np.zeros(3)
    las = laspy.LasData(hdr)
    las.x, las.y, las.z = P[:, 0], P[:, 1], P[:, 2]
    las.write(tmp_path / "c.las")
    c = read_points(tmp_path / "c.las")
    assert c.format == "las" and not c.parametrized
    np.testing.assert_allclose(c.points, P, atol=1e-6)


def test_a_raw_cloud_along_a_curve_is_refused_with_exit_2(tmp_path, capsys):
    t = np.linspace(0, 1, 50)
    path = tmp_path / "line.xyz"
    np.savetxt(path, np.column_stack([t, 2 * t, np.sin(t)]))
    assert main(["surface", str(path), "-o", str(tmp_path / "o"), "--degrees", "2", "2", "--knots", "1", "1"]) == 2
    err = capsys.readouterr().err
    assert "curve" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def _surface_of(uv):
    u, v = uv[:, 0], uv[:, 1]
    return np.column_stack([2 * u, 1.5 * v, 0.3 * np.sin(4 * u) * np.cos(2.25 * v)])


@pytest.mark.parametrize("layout", ["uneven", "scan-lines"])
def test_raw_clouds_of_uneven_density_and_far_apart_scan_lines_fit_like_their_true_parameters(tmp_path, layout):
    from nurbsfit.pipeline.points import reconstruct_points

    rng = np.random.default_rng(1)
    if layout == "uneven":                       # 20x denser at u = 0 than at u = 1
        uv = np.column_stack([rng.random(2500) ** 3, rng.random(2500)])
    else:                                        # lines 10x farther apart than the points on them
        U, V = np.meshgrid(np.linspace(0, 1, 100), np.linspace(0, 1, 11), indexing="ij")
        uv = np.column_stack([U.ravel(), V.ravel()])
    P = _surface_of(uv)
    run = reconstruct_points(PointSet(points=P, name=layout), tmp_path / "o", degrees=(3, 3), knots=(4, 4),
                             formats="")
    s = run.summary
    assert s["cloud"]["dropped"] == 0 and s["cloud"]["kept"] == len(P)
    # against the same points meshed by their true parameters (Delaunay in uv), mapped and fitted
    from scipy.spatial import Delaunay

    from nurbsfit.mesh import TriMesh
    from nurbsfit.pipeline.surface import reconstruct

    mesh = TriMesh(P, Delaunay(uv).simplices, name=layout)
    m = reconstruct(mesh, tmp_path / "m", degrees=(3, 3), knots=(4, 4), formats="").summary
    assert s["rms_distance"] <= 1.2 * m["rms_distance"]


def _cloud_seeds(tmp):
    uv, P = _sheet(4)
    np.savetxt(tmp / "s.csv", np.column_stack([uv, P]), delimiter=",", header="u,v,x,y,z", comments="")
    np.savetxt(tmp / "s.xyz", P)
    (tmp / "s.pts").write_text(f"{len(P)}\n" + "\n".join(" ".join(repr(float(c)) for c in p) for p in P))
    np.savez(tmp / "s.npz", uv=uv, points=P)
    from nurbsfit.io import write_gismo
    from nurbsfit.io._geom import PointCloud

    write_gismo(PointCloud(uv, P), tmp / "s.xml")
    return {s: (tmp / f"s{s}").read_bytes() for s in (".csv", ".xyz", ".pts", ".npz", ".xml")}


def test_mutated_cloud_files_raise_only_input_errors(tmp_path):
    """Truncations, bit flips and random bytes of each format: an InputError or a valid cloud, nothing else."""
    from nurbsfit.errors import InputError

    seeds = _cloud_seeds(tmp_path)
    rng = np.random.default_rng(17)
    for suffix, data in seeds.items():
        for trial in range(60):
            b = bytearray(data)
            kind = trial % 4
            if kind == 0:
                b = b[: int(rng.integers(0, len(b)))]
            elif kind == 1:
                for _ in range(int(rng.integers(1, 8))):
                    b[int(rng.integers(len(b)))] ^= 1 << int(rng.integers(8))
            elif kind == 2:
                b = bytearray(rng.integers(0, 256, int(rng.integers(1, 400)), dtype=np.uint8).tobytes())
            else:
                i = int(rng.integers(len(b)))
                b = b[:i] + b[i: i + int(rng.integers(1, 50))] * 3 + b[i:]
            path = tmp_path / f"m{trial}{suffix}"
            path.write_bytes(bytes(b))
            try:
                c = read_points(path)
            except InputError as exc:
                assert "\n" not in str(exc).strip(), (suffix, trial, str(exc))
            else:
                assert np.all(np.isfinite(c.points)) and c.n_points >= 10
