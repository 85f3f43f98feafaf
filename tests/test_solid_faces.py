"""Six faces of a solid fitted to a closed triangulation (paper 2 §5): fit_box_faces, dihedrals, CLI."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from nurbsfit.errors import MeshTopologyError
from nurbsfit.mesh import TriMesh

AXES = np.array([1.5, 1.0, 0.8])


def icosphere(level: int = 3):
    """Unit icosphere (vertices, faces), faces counter-clockwise seen from outside."""
    t = (1 + 5 ** 0.5) / 2
    v = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6],
         [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
         [8, 6, 7], [9, 8, 1]]
    v = [np.array(p, float) / np.linalg.norm(p) for p in v]
    for _ in range(level):
        cache, nf = {}, []

        def mid(a, b):
            k = (min(a, b), max(a, b))
            if k not in cache:
                p = v[a] + v[b]
                v.append(p / np.linalg.norm(p))
                cache[k] = len(v) - 1
            return cache[k]

        for a, b, c in f:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        f = nf
    return np.array(v), np.array(f, np.int64)


def ellipsoid_mesh(level: int = 3) -> TriMesh:
    v, f = icosphere(level)
    return TriMesh(v * AXES, f, name="ellipsoid")


def ellipsoid_distance(x):
    """Distance of points to the ellipsoid x²/a² + y²/b² + z²/c² = 1 (dense oracle: 1-D root per point)."""
    from scipy.optimize import brentq

    a2 = AXES ** 2
    out = np.empty(len(x))
    for k, p in enumerate(np.asarray(x, float)):
        def g(s, p=p):   # closest point q = p a² / (a² + s), on the ellipsoid where g(s) = 0
            return float(np.sum(a2 * p * p / (a2 + s) ** 2) - 1.0)
        lo, hi = -a2.min() + 1e-12, 10.0
        lo_s = lo
        if g(0.0) > 0:   # outside: root in (0, hi)
            s = brentq(g, 0.0, hi)
        else:
            s = brentq(g, lo_s, 0.0)
        q = p * a2 / (a2 + s)
        out[k] = np.linalg.norm(p - q)
    return out


@pytest.fixture(scope="module")
def ellipsoid_fit():
    from nurbsfit.solid.faces import fit_box_faces

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_box_faces(ellipsoid_mesh(3), degrees=3, knots=3)


def test_faces_close_exactly(ellipsoid_fit):
    from nurbsfit.fit.multipatch import side_indices

    r = ellipsoid_fit
    assert len(r.layout.interfaces) == 12 and not r.layout.free_sides
    assert sorted(np.unique(r.labels).tolist()) == list(range(6))
    for itf in r.layout.interfaces:
        (i, j), (ki, kj) = itf["patches"], itf["edges"]
        pi, pj = r.multipatch.patches[i].control_points, r.multipatch.patches[j].control_points
        bi, _ = side_indices(pi.shape[:2], ki)
        bj, _ = side_indices(pj.shape[:2], kj)
        if itf["flip"]:
            bj = bj[::-1]
        xi = pi.reshape(-1, 3)[bi]
        xj = pj.reshape(-1, 3)[bj]
        assert np.array_equal(xi, xj)   # shared edge control points are the same numbers
    assert r.info["max_edge_gap_rel"] < 1e-13


def test_boundary_distance_against_the_exact_ellipsoid(ellipsoid_fit):
    """Reported deviation (mesh vertices to the faces) against an oracle: dense samples of the
    faces and their exact distance to the ellipsoid the mesh was taken from."""
    r = ellipsoid_fit
    diag = r.total_metrics["bbox_diagonal"]
    assert diag == pytest.approx(2 * np.linalg.norm(AXES), rel=1e-3)
    t = np.linspace(0, 1, 25)
    U, V = np.meshgrid(t, t, indexing="ij")
    uv = np.column_stack([U.ravel(), V.ravel()])
    pts = np.concatenate([s.evaluate(uv) if hasattr(s, "evaluate") else s.derivatives(uv, order=0)[:, 0, 0]
                          for s in r.multipatch.patches])
    d = ellipsoid_distance(pts)
    # the faces stay near the exact surface everywhere (not only at the mesh vertices) ...
    assert d.max() / diag < 0.01
    # ... and the reported figures agree with the oracle: both are deviations of the same
    # fitted faces from the same ellipsoid; the mesh's own chord error (level 3) is ~0.2 %
    chord = 1 - np.cos(np.pi / 40)   # generous bound of the flat-triangle error, relative to the radius
    assert r.total_metrics["max_distance_rel"] <= d.max() / diag + chord * AXES.max() / diag + 1e-3
    assert r.total_metrics["rms_distance_rel"] < 0.005
    assert abs(r.total_metrics["rms_distance_rel"] - np.sqrt(np.mean(d ** 2)) / diag) < 0.003
    for fm in r.face_metrics:
        assert fm["rms_distance_rel"] <= r.total_metrics["max_distance_rel"] + 1e-12


def test_ellipsoid_edges_convex_and_solid_valid(ellipsoid_fit):
    from nurbsfit.solid import build_solid

    r = ellipsoid_fit
    s = r.summary()
    assert len(s["edges"]) == 12
    assert s["max_edge_dihedral_deg"] < 180.0        # no reflex edge: the convex-edge constraints hold
    assert all(e["n_reflex"] == 0 for e in s["edges"])
    res = build_solid(r.multipatch, improve=False, quiet=True)
    assert res.success
    assert res.summary["valid"]["min_bezier_coefficient"] > 0 or res.summary["valid"]["sampled_min_det_j"] > 0


def test_edge_angle_tilts_every_edge():
    """Every face leaves every edge at least edge_angle below the tangent plane: the dihedral
    angles drop to about 180° - 2 edge_angle (the ellipsoid is convex already: ~168° plain)."""
    from nurbsfit.solid.faces import fit_box_faces

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = fit_box_faces(ellipsoid_mesh(3), degrees=3, knots=3, edge_angle=0.0).summary()
        tilt = fit_box_faces(ellipsoid_mesh(3), degrees=3, knots=3, edge_angle=10.0).summary()
    assert plain["n_edge_constraints"] == 0 and tilt["n_edge_constraints"] > 0
    for a, b in zip(plain["edges"], tilt["edges"]):
        assert b["max_dihedral_deg"] < a["max_dihedral_deg"]
        assert b["max_dihedral_deg"] < 180.0 - 2 * 10.0 + 5.0


def test_duck_plain_fit_is_reflex_somewhere_constrained_fit_is_not():
    from conftest import data_path
    from nurbsfit.mesh import read_mesh
    from nurbsfit.solid.faces import fit_box_faces

    mesh = read_mesh(data_path("closed/duck_gismo.stl"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = fit_box_faces(mesh, edge_angle=0.0, axis=0, corner_angle=30.0).summary()
        conv = fit_box_faces(mesh).summary()
    assert plain["max_edge_dihedral_deg"] > 180.0
    assert conv["max_edge_dihedral_deg"] < 180.0
    assert all(e["n_reflex"] == 0 for e in conv["edges"])
    assert conv["total"]["rms_distance_rel"] < 0.005


def _box_faces():
    """Six bilinear faces of the box [0,2]x[0,1]x[0,1] laid out by find_layout from triangulated squares."""
    from nurbsfit.fit import find_layout
    from nurbsfit.spline import MultiPatch, Surface

    n = 4
    g = np.linspace(0, 1, n + 1)
    A, B = np.meshgrid(g, g, indexing="ij")
    a, b = A.ravel(), B.ravel()
    tri = []
    for i in range(n):
        for j in range(n):
            k = i * (n + 1) + j
            tri += [[k, k + n + 1, k + n + 2], [k, k + n + 2, k + 1]]
    tri = np.array(tri)
    one, zero = np.ones_like(a), np.zeros_like(a)
    # (points, outward orientation by the order of the parameters)
    faces = [np.column_stack([zero, b, a]), np.column_stack([one, a, b]), np.column_stack([a, zero, b]),
             np.column_stack([b, one, a]), np.column_stack([b, a, zero]), np.column_stack([a, b, one])]
    scale = np.array([2.0, 1.0, 1.0])
    meshes = [TriMesh(p * scale, tri, name=f"face{k}") for k, p in enumerate(faces)]
    lay = find_layout(meshes)
    surfs = []
    for k, m in enumerate(meshes):
        c = np.asarray(m.vertices)[lay.corners[k]]
        cp = np.array([[c[0], c[3]], [c[1], c[2]]])
        surfs.append(Surface(knots=(np.array([0, 0, 1, 1.0]), np.array([0, 0, 1, 1.0])), degrees=(1, 1),
                             control_points=cp))
    return MultiPatch(patches=tuple(surfs)), lay


def test_dihedral_of_a_box_is_90_degrees():
    from nurbsfit.solid.faces import edge_dihedrals, face_orientation

    mp, lay = _box_faces()
    assert len(lay.interfaces) == 12
    sign = face_orientation(mp)
    e = edge_dihedrals(mp, lay.interfaces, samples=11)
    for x in e:
        assert x["min_dihedral_deg"] == pytest.approx(90.0, abs=1e-9)
        assert x["max_dihedral_deg"] == pytest.approx(90.0, abs=1e-9)
        assert x["n_reflex"] == 0
    # seen from the other side (normals flipped: the complement of the solid) every edge is reflex
    e2 = edge_dihedrals(mp, lay.interfaces, samples=11, orientation=-sign)
    for x in e2:
        assert x["min_dihedral_deg"] == pytest.approx(270.0, abs=1e-9)
        assert x["n_reflex"] == 11


def test_refuses_open_and_genus_one_meshes():
    from nurbsfit.solid.faces import fit_box_faces

    m = ellipsoid_mesh(2)
    open_mesh = TriMesh(m.vertices, np.asarray(m.faces)[5:], name="holey")
    with pytest.raises(MeshTopologyError, match="not closed"):
        fit_box_faces(open_mesh)
    # torus
    nu, nv = 24, 12
    u, v = np.meshgrid(np.arange(nu) * 2 * np.pi / nu, np.arange(nv) * 2 * np.pi / nv, indexing="ij")
    x = np.column_stack([((2 + np.cos(v)) * np.cos(u)).ravel(), ((2 + np.cos(v)) * np.sin(u)).ravel(),
                         np.sin(v).ravel()])
    f = []
    for i in range(nu):
        for j in range(nv):
            a, b, c, d = i * nv + j, ((i + 1) % nu) * nv + j, ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
            f += [[a, b, c], [a, c, d]]
    with pytest.raises(MeshTopologyError, match="genus 1"):
        fit_box_faces(TriMesh(x, np.array(f), name="torus"))


def _write_stl(mesh, path):
    from nurbsfit.mesh import write_mesh

    write_mesh(mesh, path)
    return path


def test_cli_solid_from_a_mesh(tmp_path):
    from nurbsfit.cli import main

    src = _write_stl(ellipsoid_mesh(3), tmp_path / "ell.stl")
    out = tmp_path / "out"
    rc = main(["solid", str(src), "-o", str(out), "--quiet", "--knots", "2", "--no-improve"])
    assert rc == 0
    for name in ("faces.json", "volume.json", "volume.vtu", "summary.json"):
        assert (out / name).exists()
    s = json.loads((out / "summary.json").read_text())
    assert s["is_valid"] is True
    ff = s["faces_fit"]
    assert len(ff["edges"]) == 12 and len(ff["faces"]) == 6
    assert ff["max_edge_dihedral_deg"] < 180.0
    assert ff["total"]["rms_distance_rel"] < 0.01
    assert "faces.json" in s["files"]
    from nurbsfit.spline.io import read_nurbsfit

    faces = read_nurbsfit(out / "faces.json")
    assert len(faces.patches) == 6 and faces.patches[0].degrees == (2, 2)


def test_cli_refuses_open_mesh_with_exit_2(tmp_path, capsys):
    from nurbsfit.cli import main

    m = ellipsoid_mesh(2)
    src = _write_stl(TriMesh(m.vertices, np.asarray(m.faces)[3:], name="holey"), tmp_path / "holey.stl")
    out = tmp_path / "out"
    rc = main(["solid", str(src), "-o", str(out), "--quiet"])
    assert rc == 2
    assert "not closed" in capsys.readouterr().err
    assert not out.exists()


def test_fit_multipatch_linear_constraints_are_met_and_optimal(ellipsoid_fit):
    """The KKT solve: C x = d holds to rounding, and no feasible perturbation lowers Eq. 17."""
    import scipy.sparse as sp

    from nurbsfit.fit.lsq import energy_matrix
    from nurbsfit.fit.multipatch import fit_multipatch
    from nurbsfit.spline import surface_design_matrix

    r = ellipsoid_fit
    pts = [np.asarray(q.mesh.vertices, float) for q in r.params]
    uvs = [np.clip(np.asarray(q.uv, float), 0, 1) for q in r.params]
    kw = dict(degrees=(2, 2), knots=(2, 2), interfaces=r.layout.interfaces, smoothing="paper")
    base = fit_multipatch(pts, uvs, **kw)
    n_all = base.n_all
    rng = np.random.default_rng(0)
    rows = rng.integers(0, 3 * n_all, size=(5, 4))
    C = sp.csr_array((rng.normal(size=20), (np.repeat(np.arange(5), 4), rows.ravel())), shape=(5, 3 * n_all))
    d = rng.normal(size=5) * 0.01
    fit = fit_multipatch(pts, uvs, linear_constraints=(C, d), **kw)
    x = np.concatenate([c.reshape(-1, 3) for c in fit.control_points]).ravel()
    assert np.allclose(C @ x, d, atol=1e-10)

    def objective(xflat):
        X = xflat.reshape(-1, 3)
        tot = 0.0
        for i, s in enumerate(fit.multipatch.patches):
            Xi = X[base.cmap.offsets[i]:base.cmap.offsets[i + 1]]
            D = surface_design_matrix(s.knots, s.degrees, uvs[i])
            E = energy_matrix(s.knots, s.degrees)
            tot += float(np.sum((D @ Xi - pts[i]) ** 2) + fit.lambdas[i] * np.sum(Xi * (E @ Xi)))
        return tot

    T3 = sp.kron(base.cmap.T, sp.identity(3)).tocsr()
    B = (C @ T3).toarray()
    _, sv, vt = np.linalg.svd(B)
    null = vt[len(sv):]          # feasible directions in the independent unknowns
    f0 = objective(x)
    for k in range(5):
        dy = null.T @ rng.normal(size=null.shape[0])
        dx = T3 @ (1e-3 * dy / np.linalg.norm(dy))
        assert objective(x + dx) >= f0 - 1e-12 * max(1.0, f0)
        assert objective(x - dx) >= f0 - 1e-12 * max(1.0, f0)
    xb = np.concatenate([c.reshape(-1, 3) for c in base.control_points]).ravel()
    assert f0 >= objective(xb) - 1e-12 * max(1.0, f0)   # constraints cannot lower the unconstrained optimum


def test_midpoint_subdivide_keeps_the_surface_and_orientation():
    from nurbsfit.solid.faces import midpoint_subdivide

    m = ellipsoid_mesh(1)
    s = midpoint_subdivide(m)
    V, F = np.asarray(m.vertices), np.asarray(m.faces)
    V2, F2 = np.asarray(s.vertices), np.asarray(s.faces)
    n_edges = len(F) * 3 // 2
    assert len(V2) == len(V) + n_edges and len(F2) == 4 * len(F)
    assert np.array_equal(V2[:len(V)], V)

    def area_volume(v, f):
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        cr = np.cross(b - a, c - a)
        return 0.5 * np.linalg.norm(cr, axis=1).sum(), np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0

    (a0, vol0), (a1, vol1) = area_volume(V, F), area_volume(V2, F2)
    assert a1 == pytest.approx(a0, rel=1e-12) and vol1 == pytest.approx(vol0, rel=1e-12) and vol0 > 0
    # closed manifold still: every edge in exactly two triangles, with opposite directions
    e = np.concatenate([F2[:, [0, 1]], F2[:, [1, 2]], F2[:, [2, 0]]])
    assert len({tuple(x) for x in e}) == len(e)
    assert {tuple(x) for x in e} == {tuple(x) for x in e[:, ::-1]}


def test_fallback_ladder_rungs_and_first_rung_kept_when_convex():
    from nurbsfit.pipeline.solid import fallback_ladder, fit_faces_with_fallback

    assert fallback_ladder(6, 4.0) == [(6, 4.0), (4, 8.0), (3, 8.0)]
    assert fallback_ladder(3, 8.0) == [(3, 8.0), (3, 12.0)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit, tried = fit_faces_with_fallback(ellipsoid_mesh(2), degrees=2, knots=2)
    assert len(tried) == 1 and tried[0]["chosen"] and tried[0]["max_edge_dihedral_deg"] < 180.0
    assert fit.info["knots"] == [2, 2]


def test_small_mesh_is_refined_and_mushroom_has_no_reflex_edge():
    from conftest import data_path
    from nurbsfit.mesh import read_mesh
    from nurbsfit.solid.faces import fit_box_faces

    path = data_path("closed/mushroom_gismo.off")
    m = read_mesh(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = fit_box_faces(m, layouts=1).summary()   # the first layout (and segment's, if needed)
    assert s["subdivisions"] == 2 and s["n_vertices_fitted"] > 1000
    assert s["max_edge_dihedral_deg"] < 180.0   # 359 deg (folded faces) on the 226 vertices as read


def test_cli_reweight_reaches_the_face_maps(tmp_path):
    """``--reweight N`` is passed to every face map (recorded, and the faces change); off by default."""
    from nurbsfit.cli import main
    from nurbsfit.spline.io import read_nurbsfit

    src = _write_stl(ellipsoid_mesh(3), tmp_path / "ell.stl")
    nets = {}
    for n in (0, 3):
        out = tmp_path / f"out{n}"
        args = ["solid", str(src), "-o", str(out), "--quiet", "--knots", "2", "--no-improve", "--no-fallback",
                "--no-refine"]
        rc = main(args + (["--reweight", str(n)] if n else []))
        assert rc == 0
        s = json.loads((out / "summary.json").read_text())
        assert s["faces_fit"]["reweight_rounds"] == n
        assert s["is_valid"] is True
        nets[n] = np.concatenate([np.asarray(p.control_points).ravel()
                                  for p in read_nurbsfit(out / "faces.json").patches])
    assert nets[0].shape == nets[3].shape and not np.allclose(nets[0], nets[3])


def test_cli_refuses_negative_reweight_with_exit_2(tmp_path, capsys):
    from nurbsfit.cli import main

    src = _write_stl(ellipsoid_mesh(2), tmp_path / "ell.stl")
    out = tmp_path / "out"
    rc = main(["solid", str(src), "-o", str(out), "--quiet", "--reweight", "-1"])
    assert rc == 2
    assert "--reweight" in capsys.readouterr().err
    assert not out.exists()


def _grid(x0, lo, hi, n):
    """A flat grid at x = x0 over [lo, hi]^2 in (y, z): vertices, triangles."""
    t = np.linspace(lo, hi, n)
    Y, Z = np.meshgrid(t, t, indexing="ij")
    v = np.column_stack([np.full(n * n, x0), Y.ravel(), Z.ravel()])
    f = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
            f += [[a, b, c], [a, c, d]]
    return v, np.array(f, np.int64)


def test_footprint_moves_an_overhang_onto_the_wall_behind_it():
    """A flap at x = 1.3 in front of a wall at x = 1 (one face, the axis the z line through the
    origin): every flap point gets the face map's parameters of the wall point behind it on the
    segment to the axis (a linear map: exactly its (y, z) there), the wall keeps its own."""
    from types import SimpleNamespace

    from nurbsfit.solid.faces import _footprint_uvs

    wv, wf = _grid(1.0, -1.0, 1.0, 9)
    fv, ff = _grid(1.3, -0.4, 0.4, 5)
    v = np.vstack([wv, fv])
    f = np.vstack([wf, ff + len(wv)])
    face = TriMesh(v, f, name="face")
    mirror = TriMesh(np.vstack([v, v * [-1, 1, 1]]), np.vstack([f, f[:, ::-1] + len(v)]), name="both")
    # the face map: the wall's (y, z) scaled to [0, 1]^2; the flap somewhere else (as a harmonic map puts it)
    uv = np.vstack([(wv[:, 1:] + 1.0) / 2.0, np.full((len(fv), 2), 0.9)])
    out, moved = _footprint_uvs(mirror, [SimpleNamespace(mesh=face)], [uv], [0], axis=[0.0, 0.0, 1.0])
    # the segment from a flap point (1.3, y, z) to the axis point (0, 0, z) crosses the wall at (1, y / 1.3, z)
    exp = np.column_stack([(fv[:, 1] / 1.3 + 1.0) / 2.0, (fv[:, 2] + 1.0) / 2.0])
    assert moved == len(fv)
    assert np.allclose(out[0][len(wv):], exp, atol=1e-9)
    assert np.array_equal(out[0][:len(wv)], uv[:len(wv)])


def test_footprint_kept_per_face_where_its_max_gain_beats_its_rms_cost():
    from nurbsfit.solid.faces import _footprint_choice

    rng = np.random.default_rng(0)
    base = [np.abs(rng.normal(0.01, 0.004, 200)) for _ in range(3)]
    bridged = [b.copy() for b in base]
    bridged[0][0], bridged[1][0], bridged[2][0] = 0.040, 0.033, 0.040
    fp = [b.copy() for b in base]
    fp[0][0] = 0.032                     # max -20 %, RMS about the same: taken
    fp[1][0] = 0.0332                    # max +0.6 %: not taken
    fp[2] *= 1.5                         # RMS +50 % for a smaller max (0.040 -> 0.038 of the rest): not taken
    fp[2][0] = 0.038
    assert _footprint_choice(bridged, fp, [0, 1, 2]) == [0]
    assert _footprint_choice(bridged, fp, [1, 2]) == []
