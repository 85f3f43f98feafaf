"""Closed meshes to a watertight C1 poly-NURBS and a closed STEP solid (issue 12 items 2-4).

The segmentation here is a stand-in made in the tests (a cube-sphere labelling of an
ellipsoid by the dominant axis of the face centre on the unit sphere: six disks in a
cube layout, four corners each); the pipeline takes any object with ``labels`` and
``corners``.
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

AXES = np.array([1.0, 0.7, 0.5])


def _ellipsoid(subdivisions=4):
    trimesh = pytest.importorskip("trimesh")
    from nurbsfit.mesh import TriMesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return TriMesh(np.asarray(s.vertices) * AXES, np.asarray(s.faces), name="ellipsoid"), s


def _cube_sphere_labels(sphere):
    """Label = 2 * axis + (sign > 0) of the face centre's dominant coordinate (a cube layout)."""
    c = np.asarray(sphere.triangles_center)
    ax = np.argmax(np.abs(c), axis=1)
    return ax * 2 + (c[np.arange(len(c)), ax] > 0)


@pytest.fixture(scope="module")
def ellipsoid_run(tmp_path_factory):
    from nurbsfit.pipeline.closed import reconstruct_closed

    mesh, sphere = _ellipsoid(4)
    seg = SimpleNamespace(labels=_cube_sphere_labels(sphere), corners=None)
    out = tmp_path_factory.mktemp("ellipsoid")
    run = reconstruct_closed(mesh, out, segmentation=seg, degrees=(3, 3), knots=(6, 6), formats="json")
    return mesh, run, out


def test_closed_fit_is_watertight_and_c1(ellipsoid_run):
    mesh, run, out = ellipsoid_run
    s = run.summary
    assert s["n_patches"] == 6 and s["continuity"] == "C1"
    # every patch side is a seam: a closed layout has no free side, 12 seams of a cube
    assert s["layout"]["free_sides"] == [] and len(s["seams"]) == 12
    assert s["max_seam_gap_rel"] <= 1e-9 and s["max_seam_gap_written"] <= 1e-9 * s["bbox_diagonal"]
    assert s["max_normal_angle_deg"] < 1e-3           # normals continuous away from the corners
    assert s["rms_distance_rel"] < 3e-3 and s["max_distance_rel"] < 2e-2
    # an independent oracle for the distances: the exact ellipsoid is within the fit's reach
    from nurbsfit.spline import read_nurbsfit

    mp = read_nurbsfit(out / "surface.json")
    uv = np.stack(np.meshgrid(np.linspace(0, 1, 15), np.linspace(0, 1, 15)), -1).reshape(-1, 2)
    for surf in mp.patches:
        x = surf.evaluate(uv)
        r = np.linalg.norm(x / AXES, axis=1)            # 1 on the ellipsoid
        assert np.max(np.abs(r - 1.0)) < 0.03
    summ = json.loads((out / "summary.json").read_text())
    # the distances are to the poly-NURBS (own patch and the patches across its seams): at most the
    # own-patch figure, and per patch the max of the distances of its points
    assert s["max_distance_rel"] <= s["max_distance_own_patch_rel"] + 1e-15
    assert all(p["max_distance_rel"] <= p["max_distance_own_patch_rel"] + 1e-15 for p in s["patches"])
    assert s["max_distance_rel"] == pytest.approx(max(p["max_distance_rel"] for p in s["patches"]), rel=1e-12)
    assert summ["n_control_points"] == 6 * (3 + 6 + 1) ** 2
    assert summ["n_independent_control_points"] < summ["n_control_points"]


def test_written_seams_coincide_exactly(ellipsoid_run):
    """Sampled seam points of the two patches meet (watertight), reading the file back."""
    from nurbsfit.fit.multipatch import seam_defects
    from nurbsfit.spline import read_nurbsfit

    mesh, run, out = ellipsoid_run
    mp = read_nurbsfit(out / "surface.json")
    itf = run.summary["layout"]["interfaces"]
    d = seam_defects(mp, itf, samples=101)
    assert max(x["max_gap"] for x in d) <= 1e-9 * run.summary["bbox_diagonal"]


def test_default_knots_keep_eight_points_per_control_point():
    from nurbsfit.pipeline.closed import default_closed_knots

    sizes = [1676, 1676, 3252, 3252, 5312, 5312]
    r = default_closed_knots(sizes, 3)
    n = sum(sizes)
    assert 6 * (3 + 1 + r) ** 2 * 8 <= n < 6 * (3 + 2 + r) ** 2 * 8
    assert default_closed_knots([50] * 6, 3) == 2          # at least six control points per direction
    assert default_closed_knots([10 ** 7] * 6, 3) == 20


def test_surface_refuses_tolerance_on_closed(tmp_path):
    from nurbsfit.errors import InputError
    from nurbsfit.pipeline.surface import reconstruct

    mesh, _ = _ellipsoid(2)
    with pytest.raises(InputError) as exc:
        reconstruct(mesh, tmp_path / "o", tolerance="0.1%")
    assert exc.value.parameter == "tolerance"
    assert not (tmp_path / "o").exists()


def test_mesh_volume_matches_trimesh():
    trimesh = pytest.importorskip("trimesh")
    from nurbsfit.mesh.facets import mesh_volume as _mesh_volume

    mesh, s = _ellipsoid(3)
    tm = trimesh.Trimesh(np.asarray(mesh.vertices) + 5.0, np.asarray(mesh.faces), process=False)
    assert _mesh_volume(tm.vertices, tm.faces) == pytest.approx(tm.volume, rel=1e-12)


# ------------------------------------------------------------------ STEP closed shell


def test_step_solid_is_closed_valid_and_keeps_the_volume(tmp_path):
    pytest.importorskip("OCP")
    trimesh = pytest.importorskip("trimesh")
    from nurbsfit.io.cad import check_step_solid
    from nurbsfit.pipeline.closed import reconstruct_closed

    mesh, sphere = _ellipsoid(4)
    # far from the origin and in other units: the file must hold the mesh's coordinates
    mesh = type(mesh)(np.asarray(mesh.vertices) * 40.0 + [1000.0, -20.0, 3.0], mesh.faces, name="ell")
    seg = SimpleNamespace(labels=_cube_sphere_labels(sphere), corners=None)
    run = reconstruct_closed(mesh, tmp_path, segmentation=seg, degrees=(3, 3), knots=(6, 6), formats="step")
    assert (tmp_path / "surface.step").is_file()
    facts = check_step_solid(tmp_path / "surface.step")    # read back with STEPControl_Reader
    assert facts["valid"] and facts["closed"]
    assert facts["n_solids"] == 1 and facts["n_shells"] == 1 and facts["n_faces"] == 6
    vol = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).volume
    assert abs(facts["volume"] - vol) <= 0.01 * vol
    assert run.summary["step"]["valid"] and run.summary["step"]["volume_error"] < 0.01


def test_step_solid_of_deformed_box_faces(tmp_path):
    """The six faces of a deformed box (nurbsfit.examples.boxes) sew into a valid closed solid."""
    pytest.importorskip("OCP")
    from nurbsfit.examples import deformed_box
    from nurbsfit.io.cad import check_step_solid, write_step_solid

    box = deformed_box() if callable(deformed_box) else deformed_box
    faces = _box_faces(box)
    path, facts = write_step_solid(faces, tmp_path / "box.step", tolerance=1e-6)
    back = check_step_solid(path)
    assert facts["valid"] and back["valid"] and back["closed"] and back["n_faces"] == 6
    assert back["volume"] == pytest.approx(facts["volume"], rel=1e-9) and back["volume"] > 0


def _box_faces(box):
    from nurbsfit.spline import Surface

    if hasattr(box, "patches"):
        return list(box.patches)
    if isinstance(box, (list, tuple)):
        return list(box)
    if hasattr(box, "faces"):
        f = box.faces
        return list(f.values()) if isinstance(f, dict) else list(f)
    if isinstance(box, dict):
        return [v for v in box.values() if isinstance(v, Surface)]
    raise TypeError(type(box))


def test_open_faces_are_refused_by_sewing(tmp_path):
    pytest.importorskip("OCP")
    from nurbsfit.errors import InvalidGeometryError
    from nurbsfit.examples import deformed_box
    from nurbsfit.io.cad import write_step_solid

    faces = _box_faces(deformed_box())[:5]
    with pytest.raises(InvalidGeometryError, match="free edge"):
        write_step_solid(faces, tmp_path / "open.step", tolerance=1e-6)
    assert not (tmp_path / "open.step").exists()


# ------------------------------------------------------------------ the poly-NURBS search (item 3)


def _small_layout():
    from nurbsfit.fit.multipatch import fit_patches, split_by_labels

    mesh, sphere = _ellipsoid(3)
    res = fit_patches(split_by_labels(mesh, _cube_sphere_labels(sphere)), degrees=(2, 2), knots=(2, 2),
                      continuity="C1")
    pts = [np.asarray(p.mesh.vertices, float) for p in res.params]
    uvs = [np.clip(np.asarray(p.uv, float), 0, 1) for p in res.params]
    return res, pts, uvs


def test_poly_search_shares_knots_across_seams_and_beats_its_start():
    from nurbsfit.fit.multipatch import continuity_map, direction_classes
    from nurbsfit.fit.multipatch_search import PolyGenotype, poly_fitness, poly_nurbs_search

    res, pts, uvs = _small_layout()
    classes = direction_classes(res.layout)
    assert len(classes) == 3                    # a cube layout: three belts of four directions
    kw = dict(population=6, generations=3, patience=None, seed=3, start=(3, 2), points_per_cp=3.0)
    a = poly_nurbs_search(pts, uvs, res.layout, **kw)
    b = poly_nurbs_search(pts, uvs, res.layout, **kw)
    assert a.best.key() == b.best.key() and a.phi == b.phi          # the seed fixes the run
    start = PolyGenotype(degrees=(3, 3, 3), betas=tuple(np.full(2, 0.5) for _ in range(3)))
    # elitism with the start seeded: never worse than the uniform start (same L_max: the diameter)
    from nurbsfit.fit.objectives import diameter

    phi0, feas0, _ = poly_fitness(start, points=pts, uv=uvs, classes=classes, interfaces=res.layout.interfaces,
                                  points_per_cp=3.0, l_max=diameter(np.concatenate(pts)))
    assert feas0 and a.phi <= phi0 * (1 + 1e-12)
    # the per-patch knot vectors agree along every shared side: the C1 map builds without a mismatch
    shapes = [(len(t[0]) - d[0] - 1, len(t[1]) - d[1] - 1) for t, d in zip(a.knots, a.degrees)]
    continuity_map(shapes, a.degrees, a.knots, res.layout.interfaces, continuity="C1")
    # the constraints of this run: N/CP >= 3 overall, N_i/CP_i >= 2, six rows per direction at least
    assert sum(len(p) for p in pts) >= 3 * sum(n[0] * n[1] for n in shapes)
    assert all(len(p) >= 2 * n[0] * n[1] and min(n) >= 6 for p, n in zip(pts, shapes))


def test_poly_fitness_matches_a_direct_solve():
    """Φ's data term is the multipatch least squares' residual (oracle: fit_multipatch)."""
    from nurbsfit.fit.multipatch import direction_classes, expand_class_genes, fit_multipatch
    from nurbsfit.fit.multipatch_search import PolyGenotype, poly_fitness

    res, pts, uvs = _small_layout()
    classes = direction_classes(res.layout)
    g = PolyGenotype(degrees=(3, 2, 3), betas=(np.array([0.4]), np.array([0.5, 0.6]), np.array([])))
    phi, feas, info = poly_fitness(g, points=pts, uv=uvs, classes=classes, interfaces=res.layout.interfaces,
                                   points_per_cp=4.0, l_max=1.0, weight=0.0)
    degs, kn = expand_class_genes(classes, 6, [3, 2, 3], g.interior_knots())
    fit = fit_multipatch(pts, uvs, degrees=degs, knots=kn, interfaces=res.layout.interfaces, continuity="C1",
                         smoothing=0.0)
    n = sum(len(p) for p in pts)
    assert info["n_free"] == fit.n_free
    assert phi == pytest.approx(fit.f / n * fit.n_free ** 0.5, rel=1e-10)
    # nets of 5, 5 and 4 rows: below the six rows per direction a C1 net needs -> infeasible
    assert not feas and info["violation"] >= 1 + 1 + 2


# ------------------------------------------------------------------ the CLI on a real closed scan


def test_cli_surface_on_a_closed_scan_writes_a_watertight_c1_multipatch_and_a_valid_solid(tmp_path, capsys):
    pytest.importorskip("OCP")
    trimesh = pytest.importorskip("trimesh")
    from conftest import data_path
    from nurbsfit.cli import main
    from nurbsfit.io.cad import check_step_solid
    from nurbsfit.mesh import read_mesh
    from nurbsfit.spline import read_nurbsfit

    src = data_path("closed/tooth_molar_t8.stl")
    out = tmp_path / "tooth"
    rc = main(["surface", str(src), "-o", str(out), "--degrees", "3", "3", "--knots", "3", "3",
               "--formats", "step", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert s["n_patches"] == 6 and s["topology"]["closed"] and s["continuity"] == "C1"
    assert s["max_seam_gap"] <= 1e-9 * s["bbox_diagonal"]
    assert s["max_normal_angle_deg"] < 1e-3
    assert s["segmentation"]["n_patches"] == 6 and "worst" in s["segmentation"]
    # the number of patches was chosen (patches="fit": more only where a map squeezes) and the decision recorded
    assert s["patch_count"]["patches"] == 6 and "area distortion" in s["patch_count"]["decision"]
    assert s["segmentation"]["info"]["inset"]["splits"] == 0
    mp = read_nurbsfit(out / "surface.json")
    assert len(mp.patches) == 6 and len(mp.interfaces) == 12
    mesh = read_mesh(src)
    vol = abs(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).volume)
    facts = check_step_solid(out / "surface.step")
    assert facts["valid"] and facts["closed"] and facts["n_solids"] == 1
    assert abs(abs(facts["volume"]) - vol) <= 0.01 * vol


def test_surface_of_a_long_closed_shape_gets_rings_and_stays_watertight(tmp_path):
    """patches="auto": a capsule's six-patch layout has quarters of aspect > 4, so rings of four are
    added (the default stays six); the poly-NURBS over them is still watertight and C1;
    patches=6 forces the cube layout (the count is recorded as asked)."""
    from test_segment import _capsule

    from nurbsfit.pipeline.surface import reconstruct
    from nurbsfit.segment import CLOSED_RING_ASPECT

    mesh = _capsule(8.0, 0.25)
    assert reconstruct(mesh, tmp_path / "dflt", degrees=(3, 3), knots=(3, 3), formats="").summary["n_patches"] == 6
    run = reconstruct(mesh, tmp_path / "auto", degrees=(3, 3), knots=(3, 3), formats="", patches="auto")
    s = run.summary
    pc = s["patch_count"]
    assert s["n_patches"] == pc["patches"] > 6 and pc["tried"][0]["worst_aspect_ratio"] > CLOSED_RING_ASPECT
    assert s["segmentation"]["worst"]["aspect_ratio"] <= CLOSED_RING_ASPECT
    assert s["layout"]["free_sides"] == [] and s["max_seam_gap"] <= 1e-9 * s["bbox_diagonal"]
    assert s["max_normal_angle_deg"] < 1e-3
    six = reconstruct(mesh, tmp_path / "six", degrees=(3, 3), knots=(3, 3), formats="", patches=6).summary
    assert six["n_patches"] == 6 and six["patch_count"]["decision"] == "asked (patches=6)"


def test_badly_mapped_disk_is_split_and_a_good_disk_stays_one_patch(tmp_path):
    """femur_sack (a disk whose one-patch map squeezes the bone) goes to patches; the face stays one."""
    from conftest import data_path
    from nurbsfit.mesh import read_mesh
    from nurbsfit.param import parametrize
    from nurbsfit.pipeline.surface import _too_distorted

    assert _too_distorted(parametrize(read_mesh(data_path("open/femur_sack.stl")))) is not None
    assert _too_distorted(parametrize(read_mesh(data_path("open/face_fran_cut.stl")))) is None
    # paper 1's own femur patches (BK4) are sheared (mean angle distortion 52-64 deg) but fit as one
    # patch each, better than split (femur4_patch0: RMS 1.1 % of the diagonal as one patch, 2.9 % as
    # five): shear alone is no reason to split
    for k in range(4):
        assert _too_distorted(parametrize(read_mesh(data_path(f"patches/femur4_patch{k}.stl")))) is None


def test_genus_one_torus_gives_a_closed_valid_solid(tmp_path):
    pytest.importorskip("OCP")
    from conftest import data_path
    from nurbsfit.mesh import read_mesh
    from nurbsfit.pipeline.surface import reconstruct

    mesh = read_mesh(data_path("genus1/torus_oded.stl"))
    run = reconstruct(mesh, tmp_path, degrees=(3, 3), knots=(6, 6), formats="step")
    s = run.summary
    assert s["topology"]["genus"] == 1 and s["n_patches"] == 4 and s["layout"]["free_sides"] == []
    assert s["max_seam_gap"] <= 1e-9 * s["bbox_diagonal"] and s["max_normal_angle_deg"] < 1e-3
    # oracle: the exact torus (R = 1, r = 0.25 from the bounding box) 2 pi^2 R r^2; the coarse mesh's
    # inscribed polyhedron holds 1.2 % less, the smooth surface follows the torus itself
    from nurbsfit.io.cad import check_step_solid

    f = check_step_solid(tmp_path / "surface.step")
    assert f["valid"] and f["closed"] and f["n_faces"] == 4
    exact = 2 * np.pi ** 2 * 1.0 * 0.25 ** 2
    assert abs(abs(f["volume"]) - exact) <= 0.001 * exact
    assert abs(abs(s["step"]["mesh_volume"]) - exact) <= 0.015 * exact


def test_two_components_are_refused_naming_them(tmp_path, capsys):
    trimesh = pytest.importorskip("trimesh")
    from nurbsfit.cli import main
    from nurbsfit.mesh import TriMesh, write_mesh

    a = trimesh.creation.icosphere(subdivisions=2)
    b = trimesh.creation.icosphere(subdivisions=1)
    v = np.vstack([a.vertices, np.asarray(b.vertices) + [3.0, 0, 0]])
    f = np.vstack([a.faces, np.asarray(b.faces) + len(a.vertices)])
    path = write_mesh(TriMesh(v, f, name="two"), tmp_path / "two.stl")
    out = tmp_path / "o"
    rc = main(["surface", str(path), "-o", str(out), "--degrees", "3", "3", "--knots", "2", "2"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "2 separate components" in err and "320" in err and "80" in err     # their triangle counts
    assert not out.exists()


def test_patches_flag_splits_a_disk(tmp_path, capsys):
    from conftest import data_path
    from nurbsfit.cli import main

    out = tmp_path / "face"
    rc = main(["surface", str(data_path("open/face_fran_cut.stl")), "-o", str(out), "--patches", "5",
               "--degrees", "3", "3", "--knots", "3", "3", "--formats", "json", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert s["n_patches"] == 5 and len(s["layout"]["free_sides"]) == 4      # the disk's boundary: 4 sides
    assert s["max_seam_gap"] <= 1e-9 * s["bbox_diagonal"] and s["step"] is None
    rc = main(["surface", str(data_path("open/face_fran_cut.stl")), "-o", str(tmp_path / "x"), "--patches", "7"])
    assert rc == 2 and "--patches" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_summary_reports_the_surface_to_mesh_distance(ellipsoid_run):
    """summary.json["surface_to_mesh"]: 61 x 61 samples per patch to the mesh's triangles, per patch and in all.

    Oracle: the distance to the nearest vertex is an upper bound of the distance to the triangles, and
    at most an edge length more than it."""
    from scipy.spatial import cKDTree

    from nurbsfit.spline import read_nurbsfit

    mesh, run, out = ellipsoid_run
    s = json.loads((out / "summary.json").read_text())
    s2m = s["surface_to_mesh"]
    assert s2m["samples_per_direction"] == 61 and len(s["patches"]) == 6
    per = [p["surface_to_mesh"]["max_distance_rel"] for p in s["patches"]]
    assert s2m["max_distance_rel"] == pytest.approx(max(per), rel=1e-12)
    assert s2m["max_distance"] == pytest.approx(s2m["max_distance_rel"] * s["bbox_diagonal"], rel=1e-9)
    X, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    edge = float(np.linalg.norm(X[F[:, 0]] - X[F[:, 1]], axis=1).max())
    t = np.linspace(0.0, 1.0, 61)
    uv = np.stack(np.meshgrid(t, t, indexing="ij"), -1).reshape(-1, 2)
    tree = cKDTree(X)
    for srf, p in zip(read_nurbsfit(out / "surface.json").patches, s["patches"]):
        dv = tree.query(srf.evaluate(uv))[0].max()
        d = p["surface_to_mesh"]["max_distance_rel"] * s["bbox_diagonal"]
        assert d <= dv + 1e-12 and d >= dv - edge


def test_two_sided_stage_is_recorded_and_comes_no_farther_from_the_mesh(tmp_path):
    """two_sided=True on a fixed fit (the default runs it after a converged correction only)."""
    from nurbsfit.pipeline.closed import reconstruct_closed

    mesh, sphere = _ellipsoid(3)
    seg = SimpleNamespace(labels=_cube_sphere_labels(sphere), corners=None)
    s = reconstruct_closed(mesh, tmp_path, segmentation=seg, degrees=(3, 3), knots=(4, 4), formats="",
                           two_sided={"floor": 1.0}).summary
    st = next(x for x in s["stages"] if x["stage"].startswith("two-sided"))
    assert st["surface_to_mesh_max_rel"] <= st["surface_to_mesh_max_rel_before"]
    assert s["surface_to_mesh"]["max_distance_rel"] == pytest.approx(st["surface_to_mesh_max_rel"], rel=1e-9)
    assert st["history"][0]["surface_to_mesh_max_rel"] == st["surface_to_mesh_max_rel_before"]
    assert s["max_seam_gap_rel"] <= 1e-9 and s["max_normal_angle_deg"] < 1e-3
    off = reconstruct_closed(mesh, tmp_path / "off", segmentation=seg, degrees=(3, 3), knots=(4, 4),
                             formats="").summary
    assert not any(x["stage"].startswith("two-sided") for x in off["stages"])
    assert off["surface_to_mesh"]["max_distance_rel"] == pytest.approx(st["surface_to_mesh_max_rel_before"],
                                                                       rel=1e-9)


def test_two_sided_option_is_checked_up_front(tmp_path):
    from nurbsfit.errors import InputError
    from nurbsfit.pipeline.closed import reconstruct_closed

    mesh, sphere = _ellipsoid(2)
    seg = SimpleNamespace(labels=_cube_sphere_labels(sphere), corners=None)
    with pytest.raises(InputError, match="unknown option") as exc:
        reconstruct_closed(mesh, tmp_path, segmentation=seg, degrees=(3, 3), knots=(2, 2), two_sided={"round": 2})
    assert exc.value.parameter == "two_sided"
    with pytest.raises(InputError, match="two_sided must be"):
        reconstruct_closed(mesh, tmp_path, segmentation=seg, degrees=(3, 3), knots=(2, 2), two_sided="yes")
    assert not any(tmp_path.iterdir())


def test_corner_normal_jump_uses_the_limit_normal_at_a_straight_corner():
    """A patch corner of 180 degrees (a layout midpoint on a straight side) has parallel S_u and S_v and no
    normal of its own; the jump there is measured with the normal the patch has just inside the corner, so two
    coplanar patches show no jump (the raw cross product there is near zero, here pointing the other way:
    180 degrees before)."""
    from nurbsfit.pipeline.closed import corner_normal_jumps
    from nurbsfit.spline.multipatch import MultiPatch
    from nurbsfit.spline.tensor import Surface

    k2 = np.array([0.0, 0, 0, 1, 1, 1])
    # a half disk in z = 0: corner (0, 0) at the origin, side v = 0 along +x, side u = 0 along -x
    P = np.zeros((3, 3, 3))
    P[:, 0] = [[0, 0, 0], [1, 0, 0], [2, 0, 0]]
    P[0, :] = [[0, 0, 0], [-1, -1e-4, 0], [-2, 0, 0]]      # a hair off straight: S_u x S_v flips there
    P[1, 1], P[2, 1], P[1, 2], P[2, 2] = [0.5, 1, 0], [2, 1.5, 0], [-2, 1.5, 0], [0, 2.5, 0]
    a = Surface(knots=(k2, k2), degrees=(2, 2), control_points=P)
    # below it, the strip y in [-1, 0] whose side v = 1 is a's side v = 0
    k1 = np.array([0.0, 0, 1, 1])
    Q = np.array([[[0, -1, 0], [0, 0, 0]], [[2, -1, 0], [2, 0, 0]]], float)
    b = Surface(knots=(k1, k1), degrees=(1, 1), control_points=Q)
    mid = np.array([[0.5, 0.5]])
    na = np.cross(*a.derivatives(mid, order=1)[0, [1, 0], [0, 1]])
    nb = np.cross(*b.derivatives(mid, order=1)[0, [1, 0], [0, 1]])
    assert na[2] * nb[2] > 0                                      # the two patches agree on the side
    d0 = a.derivatives(np.array([[0.0, 0.0]]), order=1)[0]
    n0 = np.cross(d0[1, 0], d0[0, 1])
    assert np.linalg.norm(n0) < 1e-3 * np.linalg.norm(d0[1, 0]) * np.linalg.norm(d0[0, 1])   # singular
    assert n0[2] * nb[2] < 0                                      # its raw normal points the wrong way
    mp = MultiPatch(patches=(a, b), interfaces=({"patches": [0, 1], "sides": ["v0", "v1"]},))
    out = corner_normal_jumps(mp, [{"patches": [0, 1], "edges": [0, 2], "flip": False}])
    assert out["singular_corners"] == 1
    assert out["at_corners_deg"] < 1e-3 and out["near_corners_deg"] < 1e-6


def test_corner_normal_jump_at_a_collapsed_corner_uses_the_second_order_normal():
    """Where C1 seams meet at a corner of three patches, the 2 x 2 corner control points collapse into one
    (S_u = S_v = S_uv = 0 there); the normal just inside is then S_uu x S_vv (the second-order term), and two
    coplanar patches show no jump (the raw cross product, of rounding-size vectors, points the other way)."""
    from nurbsfit.pipeline.closed import corner_normal_jumps
    from nurbsfit.spline.multipatch import MultiPatch
    from nurbsfit.spline.tensor import Surface

    k3 = np.array([0.0, 0, 0, 0, 1, 1, 1, 1])
    g = np.linspace(0.0, 3.0, 4)
    P = np.zeros((4, 4, 3))
    P[..., 0], P[..., 1] = np.meshgrid(g, g, indexing="ij")
    P[:2, :2] = 0.0                                               # the corner block collapsed,
    P[1, 0], P[0, 1] = [1e-13, 0, 0], [0, -1e-13, 0]              # to rounding: S_u x S_v points down
    a = Surface(knots=(k3, k3), degrees=(3, 3), control_points=P)
    k1 = np.array([0.0, 0, 1, 1])
    Q = np.array([[[0, -1, 0], [0, 0, 0]], [[3, -1, 0], [3, 0, 0]]], float)
    b = Surface(knots=(k1, k1), degrees=(1, 1), control_points=Q)
    d0 = a.derivatives(np.array([[0.0, 0.0]]), order=1)[0]
    assert np.linalg.norm(d0[1, 0]) < 1e-12 and np.linalg.norm(d0[0, 1]) < 1e-12
    assert np.cross(d0[1, 0], d0[0, 1])[2] < 0
    mp = MultiPatch(patches=(a, b), interfaces=({"patches": [0, 1], "sides": ["v0", "v1"]},))
    out = corner_normal_jumps(mp, [{"patches": [0, 1], "edges": [0, 2], "flip": False}])
    assert out["singular_corners"] == 1
    assert out["at_corners_deg"] < 1e-6


def test_closed_surface_with_one_small_hole_is_split_not_squeezed_into_one_patch(tmp_path):
    """A closed scan with one small hole is a disk, but its one-patch map puts the whole body into a corner
    of the square (almost all of the area under a tenth of its share), which the mean area distortion
    misses.  It is split (rings around the hole and a cap), and the fit is accurate; fitted as the one
    patch anyway (the map given), the same degrees and knots miss the surface by far."""
    from nurbsfit.mesh import TriMesh
    from nurbsfit.param import parametrize
    from nurbsfit.pipeline.surface import reconstruct
    from nurbsfit.segment import SPLIT_AREA_DISTORTION, SPLIT_SQUEEZED_SHARE, segment, squeezed_share

    mesh, _ = _ellipsoid(4)
    c = mesh.vertices[mesh.faces].mean(axis=1)
    keep = np.linalg.norm(c - c[0], axis=1) > 0.05                 # a hole of ~2 % of the diagonal
    used = np.unique(mesh.faces[keep])
    remap = np.full(mesh.n_vertices, -1)
    remap[used] = np.arange(len(used))
    holed = TriMesh(mesh.vertices[used], remap[mesh.faces[keep]], name="ellipsoid with a hole")
    par = parametrize(holed)
    assert par.quality.area_distortion_mean < SPLIT_AREA_DISTORTION          # the mean does not see it
    assert squeezed_share(holed, par) > SPLIT_SQUEEZED_SHARE
    seg = segment(holed, patches="fit")
    assert seg.method.startswith("disk split") and seg.n_patches >= 5
    split = reconstruct(holed, tmp_path / "split", degrees=(3, 3), knots=(6, 6), formats="json").summary
    one = reconstruct(holed, tmp_path / "one", param=par, degrees=(3, 3), knots=(6, 6), formats="json").summary
    assert split["max_seam_gap_rel"] <= 1e-9
    assert split["rms_distance_rel"] < 0.005 and split["max_distance_rel"] < 0.03
    assert one["rms_distance_rel"] > 5 * split["rms_distance_rel"]


def test_closed_surface_with_two_small_holes_gets_rings_not_hole_to_hole_strips():
    """Two small holes make an annulus whose four quarters would run from hole to hole, thin at both ends
    (sides on the holes tiny); rings of four are added while the worst aspect ratio is above RING_ASPECT."""
    from nurbsfit.mesh import TriMesh
    from nurbsfit.segment import RING_ASPECT, segment

    mesh, _ = _ellipsoid(4)
    c = mesh.vertices[mesh.faces].mean(axis=1)
    far = int(np.argmax(np.linalg.norm(c - c[0], axis=1)))
    keep = (np.linalg.norm(c - c[0], axis=1) > 0.05) & (np.linalg.norm(c - c[far], axis=1) > 0.05)
    used = np.unique(mesh.faces[keep])
    remap = np.full(mesh.n_vertices, -1)
    remap[used] = np.arange(len(used))
    holed = TriMesh(mesh.vertices[used], remap[mesh.faces[keep]], name="ellipsoid with two holes")
    one_ring = segment(holed, patches=4)
    seg = segment(holed, patches="fit")
    assert seg.method.startswith("annulus") and seg.n_patches >= 8 and seg.n_patches % 4 == 0
    assert one_ring.aspect_ratio.max() > 5 * RING_ASPECT
    assert seg.aspect_ratio.max() < one_ring.aspect_ratio.max() / 3


def test_work_subsample_keeps_each_patch_in_proportion_and_spread():
    """work_subsample: n_work points in all, per patch in proportion, every cell of its square represented."""
    from nurbsfit.pipeline.closed import work_points, work_subsample

    rng = np.random.default_rng(3)
    uv = [rng.random((n, 2)) for n in (4000, 12000, 8000)]
    pts = [np.column_stack([u, u[:, :1] * u[:, 1:]]) for u in uv]
    pw, uw, iw = work_subsample(pts, uv, 6000, seed=1)
    sizes = [len(p) for p in pw]
    assert abs(sum(sizes) - 6000) < 0.02 * 6000
    assert all(abs(s - 6000 * n / 24000) < 0.03 * 6000 * n / 24000 for s, n in zip(sizes, (4000, 12000, 8000)))
    for P, U, i, Pa, Ua in zip(pw, uw, iw, pts, uv):
        np.testing.assert_array_equal(P, Pa[i])
        np.testing.assert_array_equal(U, Ua[i])
        assert len(np.unique(i)) == len(i)
        # well spread: every cell of a 10 x 10 grid of the square keeps points
        cells = np.unique(np.minimum((U * 10).astype(int), 9) @ np.array([10, 1]))
        assert len(cells) == 100
    same = work_subsample(pts, uv, 10 ** 6)
    assert all(np.array_equal(a, b) for a, b in zip(same[0], pts))
    # the cap: all points of a small mesh, at least 4 x 8 points per control point of the smallest nets
    assert work_points(5000, 6) == 5000
    assert work_points(10 ** 6, 6) == 12000
    assert work_points(10 ** 6, 64) == 4 * 8 * 64 * 36


def test_dense_sampling_of_the_same_shape_gives_the_same_nets(tmp_path, monkeypatch):
    """Issue 11's rule on the closed pipeline: a mesh and its midpoint subdivision (4x the vertices, the same
    triangles) get the same default nets and the search the same degrees and knot counts (within 20 %), as the
    search works on a subsample of the same size (CLOSED_WORK_POINTS, here made small); without the subsample
    the start alone differs by a factor of three."""
    import nurbsfit.pipeline.closed as closed
    from nurbsfit.solid.faces import midpoint_subdivide

    mesh, sphere = _ellipsoid(4)
    labels = _cube_sphere_labels(sphere)
    dense = midpoint_subdivide(mesh)
    assert dense.n_vertices > 3.9 * mesh.n_vertices
    kw = dict(search={"population": 8, "generations": 3}, dop=False, dop2=False, correction_rounds=0,
              two_sided=False, formats="")

    def run(m, lab, out):
        s = closed.reconstruct_closed(m, out, segmentation=SimpleNamespace(labels=lab, corners=None), **kw).summary
        return s, s["stages"][1]["interior_knots"][0]

    monkeypatch.setattr(closed, "CLOSED_WORK_POINTS", 2000)
    monkeypatch.setattr(closed, "WORK_FLOOR_FACTOR", 1.0)
    s0, r0 = run(mesh, labels, tmp_path / "coarse")
    s1, r1 = run(dense, np.tile(labels, 4), tmp_path / "dense")
    assert r0 == r1
    search = [next(x for x in s["stages"] if x["stage"].startswith("poly-NURBS search")) for s in (s0, s1)]
    assert all(abs(x["work_points"] - 2000) < 60 for x in search)
    assert s0["degrees"] == s1["degrees"]
    k0, k1 = np.array(s0["interior_knots"], float), np.array(s1["interior_knots"], float)
    assert np.all(np.abs(k1 - k0) <= 0.2 * k0 + 1e-9), (k0.tolist(), k1.tolist())
    # the same surface: the fit on all points of the dense mesh is as close as the coarse one's
    assert s1["rms_distance_rel"] < 1.2 * s0["rms_distance_rel"] and s1["max_seam_gap_rel"] <= 1e-9
    # the rule matters: counted on all points, the dense mesh's default net starts three times as fine
    assert closed.default_closed_knots([dense.n_vertices / 6.0] * 6, 3) >= 3 * r0


def test_surface_of_a_closed_scan_with_a_hole_frames_it_and_stays_watertight(tmp_path):
    """The penguin with a hole of 3 % of the diagonal (its own layout breaks the layout rules): `surface`
    runs on the framed layout (the holes filled, the rings, a frame of four around the hole, the insets
    on the scan); summary.json says how the patches were chosen, the four frame patches have their free
    side on the rim, and the seams are watertight."""
    import importlib.util

    from conftest import ROOT, data_path
    from nurbsfit.pipeline.surface import reconstruct

    spec = importlib.util.spec_from_file_location("bench_seg", ROOT / "benchmarks" / "bench_segment_general.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    mesh = bench.punched(str(data_path("closed/penguin.stl")), 1, 0.03)
    s = reconstruct(mesh, tmp_path, degrees=(3, 3), knots=(2, 2), formats="").summary
    pc = s["patch_count"]
    assert "small hole" in pc["decision"] and pc["patches"] == s["n_patches"]
    assert s["max_seam_gap_rel"] <= 1e-9
    assert sum(1 for p in s["segmentation"]["side_neighbours"] for n in p if n == -1) == 4
