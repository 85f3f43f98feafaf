"""nurbsfit.segment: disk patches with four corners (cube layout of closed genus-0 meshes)."""

from __future__ import annotations

import numpy as np
import pytest

from nurbsfit.errors import MeshTopologyError
from nurbsfit.mesh import TriMesh, topology
from nurbsfit.segment import Segmentation, patch_meshes, segment

from conftest import data_path


def _ico(sub=3, scale=(1.0, 1.0, 1.0)):
    import trimesh

    t = trimesh.creation.icosphere(subdivisions=sub)
    return TriMesh(np.asarray(t.vertices) * np.asarray(scale), np.asarray(t.faces), name="ico")


def _check_cube(mesh, seg: Segmentation):
    from nurbsfit.mesh import orient_faces

    mesh = orient_faces(mesh, outward=True)
    f = np.asarray(mesh.faces)
    assert seg.labels.shape == (mesh.n_faces,)
    assert seg.n_patches == 6
    assert set(np.unique(seg.labels).tolist()) == set(range(6))
    meshes, loc = patch_meshes(mesh, seg)
    for k, pm in enumerate(meshes):
        rep = topology(pm)
        assert rep.is_disk, (k, rep.to_dict()["euler"], len(rep.boundary_loops))
        loop = rep.boundary_loops[0]
        # corners on the boundary, in the loop's (counter-clockwise) order
        pos = [int(np.flatnonzero(loop == c)[0]) for c in loc[k]]
        r = pos.index(min(pos))
        assert pos[r:] + pos[:r] == sorted(pos), (k, pos)
        # four distinct neighbours, each side shared with one of them
        assert len(set(seg.side_neighbours[k].tolist())) == 4 and -1 not in seg.side_neighbours[k]
    # every corner is a vertex of exactly three patches
    u, cnt = np.unique(seg.corners, return_counts=True)
    assert len(u) == 8 and np.all(cnt == 3)
    for c in u:
        assert len(np.unique(seg.labels[(f == c).any(axis=1)])) == 3
    # M_conn as find_layout defines it: symmetric adjacency, four neighbours each
    assert np.array_equal(seg.m_conn > 0, (seg.m_conn > 0).T)
    assert np.all((seg.m_conn > 0).sum(axis=1) == 4)
    assert np.all(seg.aspect_ratio >= 1) and np.all(np.isfinite(seg.angle_distortion))
    for a, b in seg.info["opposite"]:       # opposite faces of the cube share no side
        assert seg.m_conn[a, b] == 0 and b not in seg.side_neighbours[a]


def test_sphere_cube_layout_and_shape():
    m = _ico(3)
    seg = segment(m)
    _check_cube(m, seg)
    # a sphere: six near-square patches of about the same size
    assert seg.aspect_ratio.max() < 1.6
    assert seg.n_faces.max() < 2.0 * seg.n_faces.min()
    assert seg.angle_distortion.max() < 25.0


def test_corners_counter_clockwise_seen_from_outside():
    m = _ico(3)
    seg = segment(m)
    x = np.asarray(m.vertices)
    for k in range(6):
        c = x[seg.corners[k]]
        n = np.cross(c[1] - c[0], c[2] - c[0]) + np.cross(c[2] - c[0], c[3] - c[0])
        assert np.dot(n, c.mean(axis=0)) > 0      # outward on a sphere centred at the origin


def test_ellipsoid_and_reproducible():
    m = _ico(3, scale=(3.0, 1.0, 0.7))
    a = segment(m, seed=1)
    b = segment(m, seed=1)
    _check_cube(m, a)
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.corners, b.corners)
    d = a.as_dict()
    assert d["n_patches"] == 6 and len(d["labels"]) == m.n_faces and len(d["patches"]) == 6
    import json

    json.dumps(d)


def test_patches_fit_c1_watertight_with_these_corners():
    """The layout find_layout builds from the labels and corners is the cube, and a C1 fit is watertight."""
    from nurbsfit.fit.multipatch import fit_patches

    m = _ico(2)
    seg = segment(m)
    meshes, loc = patch_meshes(m, seg)
    res = fit_patches(meshes, degrees=(3, 3), knots=(2, 2), continuity="C1", corners=loc, samples=21)
    lay = res.layout
    assert lay.n_patches == 6 and len(lay.interfaces) == 12 and not lay.free_sides
    assert np.array_equal(lay.m_conn > 0, seg.m_conn > 0)
    gap = max(s["max_gap"] for s in res.seams)
    assert gap <= 1e-9 * res.total_metrics["bbox_diagonal"], gap
    assert res.total_metrics["rms_distance_rel"] < 0.02


def test_refuses_two_components():
    a = _ico(1)
    b = TriMesh(np.asarray(a.vertices) + 5.0, a.faces)
    two = TriMesh(np.concatenate([a.vertices, b.vertices]), np.concatenate([a.faces, a.faces + a.n_vertices]),
                  name="two")
    with pytest.raises(MeshTopologyError, match=r"2 separate components \(triangles: 80, 80\)"):
        segment(two)


def test_refuses_nonmanifold_edge():
    a = _ico(1)
    f = np.asarray(a.faces)
    e = f[0, :2]
    x = np.concatenate([a.vertices, [[0.0, 0.0, 0.0]]])
    bad = TriMesh(x, np.concatenate([f, [[e[0], e[1], len(x) - 1]]]), name="fin")
    with pytest.raises(MeshTopologyError, match=rf"non-manifold edge.*vertices {min(e)}-{max(e)}"):
        segment(bad)


@pytest.mark.parametrize("name", ["closed/tooth_molar_t8.stl", "closed/penguin.stl"])
def test_shared_closed_meshes(name):
    from nurbsfit.mesh import read_mesh

    m = read_mesh(data_path(name))
    seg = segment(m)
    _check_cube(m, seg)
    assert seg.n_vertices.min() >= 50


def test_public_names():
    import nurbsfit
    import nurbsfit.segment as pkg

    m = _ico(1)
    assert np.array_equal(nurbsfit.segment(m).labels, pkg.segment(m).labels)
    assert nurbsfit.Segmentation is Segmentation


def _check_patches(mesh, seg: Segmentation):
    """Every patch a disk with its four corners on its boundary, counter-clockwise; labels cover all faces."""
    from nurbsfit.mesh import orient_faces

    mesh = orient_faces(mesh, outward=True)
    assert seg.labels.shape == (mesh.n_faces,)
    assert set(np.unique(seg.labels).tolist()) == set(range(seg.n_patches))
    meshes, loc = patch_meshes(mesh, seg)
    for k, pm in enumerate(meshes):
        rep = topology(pm)
        assert rep.is_disk, (k, rep.euler, len(rep.boundary_loops))
        loop = rep.boundary_loops[0]
        pos = [int(np.flatnonzero(loop == c)[0]) for c in loc[k]]
        r = pos.index(min(pos))
        assert pos[r:] + pos[:r] == sorted(pos), (k, pos)
    return meshes, loc


def _cap_disk():
    """A deep open cup (a disk whose one-patch map squeezes the bottom): a long ellipsoid without its top."""
    import trimesh

    t = trimesh.creation.icosphere(subdivisions=3)
    x = np.asarray(t.vertices) * np.array([1.0, 1.0, 3.0])
    f = np.asarray(t.faces)
    keep = ~(x[f][:, :, 2].min(axis=1) > 2.4)
    used, inv = np.unique(f[keep].reshape(-1), return_inverse=True)
    return TriMesh(x[used], inv.reshape(-1, 3), name="cup")


def _flat_disk():
    import trimesh

    t = trimesh.creation.icosphere(subdivisions=3)
    x = np.asarray(t.vertices)
    f = np.asarray(t.faces)
    keep = x[f][:, :, 2].min(axis=1) > 0.3     # a spherical cap: a well-shaped disk
    used, inv = np.unique(f[keep].reshape(-1), return_inverse=True)
    return TriMesh(x[used], inv.reshape(-1, 3), name="cap")


def test_well_shaped_disk_stays_one_patch():
    m = _flat_disk()
    seg = segment(m)
    assert seg.n_patches == 1 and np.all(seg.labels == 0)
    one = seg.info["one_patch_map"]
    assert one["decision"] == "one patch" and one["angle_distortion_mean_deg"] < 20
    _check_patches(m, seg)
    assert np.all(seg.side_neighbours == -1)


def test_deep_cup_is_split_into_five():
    # the cup's one-patch map (area distortion ~5) is no reason to split by itself: asked for five
    # (femur_sack, split by the rule, is tested below on the real mesh)
    m = _cap_disk()
    assert segment(m).n_patches == 1
    seg = segment(m, patches=5)
    assert seg.info["one_patch_map"]["decision"] == "split (asked)"
    assert seg.n_patches == 5
    _check_patches(m, seg)
    # four patches around the boundary (one free side each) and a cap with four neighbours
    free = (seg.side_neighbours == -1).sum(axis=1)
    assert sorted(free.tolist()) == [0, 1, 1, 1, 1]
    cap = int(np.flatnonzero(free == 0)[0])
    assert sorted(seg.side_neighbours[cap].tolist()) == sorted(set(range(5)) - {cap})
    # asked for one patch: one patch
    assert segment(m, patches=1).n_patches == 1
    with pytest.raises(Exception, match="patches"):
        segment(m, patches=3)


def test_annulus_four_patches():
    th = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    z = np.linspace(0, 1.5, 12)
    x = np.array([[np.cos(a), np.sin(a), h] for h in z for a in th])
    f = []
    for i in range(len(z) - 1):
        for j in range(48):
            a, b = i * 48 + j, i * 48 + (j + 1) % 48
            f += [[a, b, b + 48], [a, b + 48, a + 48]]
    m = TriMesh(x, np.array(f), name="tube")
    seg = segment(m)
    assert seg.n_patches == 4
    _check_patches(m, seg)
    assert np.all((seg.side_neighbours == -1).sum(axis=1) == 2)


def test_femur_sack_is_split():
    from nurbsfit.mesh import read_mesh

    m = read_mesh(data_path("open/femur_sack.stl"))
    seg = segment(m)
    one = seg.info["one_patch_map"]
    assert one["decision"] == "split" and one["area_distortion_mean"] > 10
    assert seg.n_patches >= 5 and seg.n_vertices.min() >= 50
    _check_patches(m, seg)


def _torus(R=1.0, r=0.4, nu=32, nv=16):
    import trimesh

    t = trimesh.creation.torus(R, r, major_sections=nu, minor_sections=nv)
    return TriMesh(np.asarray(t.vertices), np.asarray(t.faces), name="torus")


def test_closed_torus_two_by_two_and_fit():
    """Genus 1: four patches, each with two neighbours sharing two seams each; find_layout and a C1 fit accept it."""
    from nurbsfit.fit.multipatch import fit_patches

    m = _torus()
    seg = segment(m)
    assert seg.n_patches == 4
    _check_patches(m, seg)
    for k in range(4):
        sn = seg.side_neighbours[k].tolist()
        assert sn[0] == sn[2] and sn[1] == sn[3] and len(set(sn)) == 2 and k not in sn
    # every corner is shared by the four patches
    u, cnt = np.unique(seg.corners, return_counts=True)
    assert len(u) == 4 and np.all(cnt == 4)
    meshes, loc = patch_meshes(m, seg)
    res = fit_patches(meshes, degrees=(3, 3), knots=(2, 2), continuity="C1", corners=loc, samples=21)
    assert len(res.layout.interfaces) == 8 and not res.layout.free_sides
    assert max(s["max_gap"] for s in res.seams) <= 1e-9 * res.total_metrics["bbox_diagonal"]
    assert res.total_metrics["rms_distance_rel"] < 0.02
    # the long way round is cut in two, the short way in two: aspect about pi R / (pi r) / ... = R / r
    assert seg.aspect_ratio.max() < 3.0


def test_torus_oded():
    from nurbsfit.mesh import read_mesh

    m = read_mesh(data_path("genus1/torus_oded.stl"))
    seg = segment(m)
    assert seg.n_patches == 4 and seg.n_vertices.min() >= 50
    _check_patches(m, seg)


def test_rings_on_request():
    """--patches 4k+2 on a closed surface: two caps and k rings of four; each patch four sides."""
    m = _ico(3, scale=(3.0, 1.0, 1.0))
    seg = segment(m, patches=10)
    assert seg.n_patches == 10 and seg.info["rings"] == 2
    _check_patches(m, seg)
    assert np.all(seg.side_neighbours >= 0) and np.array_equal(seg.m_conn > 0, (seg.m_conn > 0).T)
    # the long quarters are cut across: better aspect than the six-patch cube layout
    assert seg.aspect_ratio.max() < segment(m).aspect_ratio.max()
    with pytest.raises(Exception, match="4 k \\+ 2"):
        segment(m, patches=7)


def test_disk_rings_on_request():
    m = _cap_disk()
    seg = segment(m, patches=9)
    assert seg.n_patches == 9
    _check_patches(m, seg)
    assert sorted((seg.side_neighbours == -1).sum(axis=1).tolist()) == [0] * 5 + [1] * 4


def test_torus_with_hole_seven_patches_and_fit():
    """Genus 1 with one hole: the 2 x 2 grid, the cell around the hole cut in four; every patch a disk with
    four corners, the hole split into four free sides, and find_layout + a C1 fit accept it (watertight)."""
    from nurbsfit.fit.multipatch import fit_patches
    from nurbsfit.mesh import read_mesh

    m = read_mesh(data_path("genus1/torus_open_genus1.stl"))
    seg = segment(m)
    assert seg.n_patches == 7 and seg.n_vertices.min() >= 50
    _check_patches(m, seg)
    assert sorted((seg.side_neighbours == -1).sum(axis=1).tolist()) == [0, 0, 0, 1, 1, 1, 1]
    meshes, loc = patch_meshes(m, seg)
    res = fit_patches(meshes, degrees=(3, 3), knots=(2, 2), continuity="C1", corners=loc, samples=11)
    assert len(res.layout.free_sides) == 4
    assert max(s["max_gap"] for s in res.seams) <= 1e-9 * res.total_metrics["bbox_diagonal"]


def test_three_holes_take_the_general_layout_and_bad_patches_are_refused():
    from nurbsfit.segment._meshgraph import edge_graph, patch_is_disk

    m = _ico(2)
    f = np.asarray(m.faces)
    x = np.asarray(m.vertices)
    c = x[f].mean(axis=1)
    # three holes far apart: genus 0 with three boundary loops (refused before the general layout)
    drop = {int(np.argmax(c @ d)) for d in np.eye(3)}
    holed = TriMesh(x, f[[i for i in range(len(f)) if i not in drop]], name="three-holes")
    seg = segment(holed)
    assert seg.method.startswith("general") and seg.info["boundary_loops"] == 3
    g = edge_graph(holed)
    assert all(patch_is_disk(g, seg.labels, k)[0] for k in range(seg.n_patches))
    with pytest.raises(Exception, match="patches must be a positive integer"):
        segment(m, patches=0)


def _revolution(profile, h):
    """Closed surface of revolution about x: ``profile(s) -> (x, r)`` for s in [0, 1] (r = 0 at both ends),
    rings about ``h`` apart along the profile with about 2 pi r / h vertices each: near-equilateral triangles."""
    s = np.linspace(0.0, 1.0, 4001)
    xr = np.array([profile(t) for t in s])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xr, axis=0), axis=1))])
    k = max(2, int(round(arc[-1] / h)))
    st = np.interp(np.linspace(0.0, arc[-1], k + 1), arc, s)[1:-1]
    verts = [[profile(0.0)[0], 0.0, 0.0]]
    rings = []
    for i, t in enumerate(st):
        x, r = profile(t)
        n = max(3, int(round(2 * np.pi * r / h)))
        a = 2 * np.pi * (np.arange(n) + 0.5 * (i % 2)) / n
        rings.append((len(verts), a))
        verts.extend(np.column_stack([np.full(n, x), r * np.cos(a), r * np.sin(a)]).tolist())
    verts.append([profile(1.0)[0], 0.0, 0.0])
    faces = []
    o, a = rings[0]
    faces += [[0, o + (j + 1) % len(a), o + j] for j in range(len(a))]
    for (oa, aa), (ob, ab) in zip(rings[:-1], rings[1:]):
        i = j = 0
        na, nb = len(aa), len(ab)
        while i < na or j < nb:
            ta = aa[i % na] + 2 * np.pi * (i // na) if i < na else np.inf
            tb = ab[j % nb] + 2 * np.pi * (j // nb) if j < nb else np.inf
            nxa = aa[(i + 1) % na] + 2 * np.pi * ((i + 1) // na)
            nxb = ab[(j + 1) % nb] + 2 * np.pi * ((j + 1) // nb)
            if j >= nb or (i < na and nxa <= nxb):
                faces.append([oa + i % na, oa + (i + 1) % na, ob + j % nb]); i += 1
            else:
                faces.append([oa + i % na, ob + (j + 1) % nb, ob + j % nb]); j += 1
    o, a = rings[-1]
    last = len(verts) - 1
    faces += [[last, o + j, o + (j + 1) % len(a)] for j in range(len(a))]
    return TriMesh(np.asarray(verts, float), np.asarray(faces, np.int64), name="revolution")

def _capsule(length, h):
    """A capsule (a cylinder of radius 1 and this length with hemispherical ends), triangles ~h wide."""
    L = float(length)
    half = np.pi / 2
    tot = 2 * half + L
    def prof(t):
        u = t * tot
        if u < half:
            return (-L / 2 - np.cos(u), np.sin(u))
        if u > half + L:
            w = u - half - L
            return (L / 2 + np.sin(w), np.cos(w))
        return (-L / 2 + (u - half), 1.0)

    return _revolution(prof, h)


def test_auto_rings_long_shape_and_sphere_stays_six():
    """patches="auto" (the surface pipeline's choice): a long capsule (a femur-like shaft) gets rings until its
    worst aspect ratio is at most CLOSED_RING_ASPECT; a sphere keeps the six-patch cube layout.

    (A capsule rather than a long ellipsoid: an ellipsoid's tapering ends make the caps reach far
    along it, and its six patches are near-square already — aspect 1.9 at 6 : 1.)"""
    from nurbsfit.segment import CLOSED_RING_ASPECT, MIN_PATCH_VERTICES

    m = _capsule(8.0, 0.25)
    rep = topology(m)
    assert rep.manifold and rep.genus == 0 and not rep.boundary_loops and rep.n_components == 1
    six = segment(m)
    assert six.n_patches == 6 and six.aspect_ratio.max() > CLOSED_RING_ASPECT
    auto = segment(m, patches="auto")
    pc = auto.info["patch_count"]
    assert auto.n_patches > 6 and (auto.n_patches - 2) % 4 == 0 and pc["patches"] == auto.n_patches
    assert auto.aspect_ratio.max() <= CLOSED_RING_ASPECT < six.aspect_ratio.max()
    assert auto.n_vertices.min() >= MIN_PATCH_VERTICES
    _check_patches(m, auto)
    # the candidates before the one kept were all above the bound (rings are added one at a time)
    assert [t["patches"] for t in pc["tried"]] == list(range(6, auto.n_patches + 1, 4))
    assert all(t["worst_aspect_ratio"] > CLOSED_RING_ASPECT for t in pc["tried"][:-1])
    assert np.isclose(pc["tried"][-1]["worst_aspect_ratio"], auto.aspect_ratio.max())
    s = _ico(3)
    a = segment(s, patches="auto")
    assert a.n_patches == 6 and np.array_equal(a.labels, segment(s).labels)
    assert a.info["patch_count"]["rings"] == 1 and len(a.info["patch_count"]["tried"]) == 1
    with pytest.raises(Exception, match="positive integer, 'auto' or 'fit'"):
        segment(s, patches="many")


def test_fit_mode_splits_the_penguins_squeezed_patches():
    """patches="fit" (what nurbsfit surface uses): the penguin's six-patch maps squeeze a flipper and the feet
    (mean area distortion > 1e3); rings and inset splits (a cap and a frame of four) leave no patch above
    INSET_AREA_DISTORTION, every patch a disk with four corners in a valid layout, and the record says so."""
    from nurbsfit.mesh import orient_faces, read_mesh
    from nurbsfit.segment import INSET_AREA_DISTORTION, MIN_PATCH_VERTICES
    from nurbsfit.segment._inset import patch_area_distortion

    mesh = read_mesh(data_path("closed/penguin.stl"))
    om = orient_faces(mesh, outward=True)
    x, f = np.asarray(om.vertices), np.asarray(om.faces)
    six = segment(mesh)
    before = [patch_area_distortion(x, f, six.labels, k, six.corners[k])[0] for k in range(6)]
    assert max(before) > 1e3 > INSET_AREA_DISTORTION
    seg = segment(mesh, patches="fit")
    assert seg.n_patches > 6 and seg.info["inset"]["splits"] >= 1
    _check_patches(mesh, seg)
    # four junctions per patch, M_conn symmetric: the layout find_layout accepted
    assert np.array_equal(seg.m_conn > 0, (seg.m_conn > 0).T)
    after = [patch_area_distortion(x, f, seg.labels, k, seg.corners[k])[0] for k in range(seg.n_patches)]
    assert max(after) <= INSET_AREA_DISTORTION
    assert np.allclose(sorted(after), sorted(seg.info["inset"]["area_distortion_mean_after"]), rtol=0, atol=1e-4)
    assert seg.n_vertices.min() >= MIN_PATCH_VERTICES
    pc = seg.info["patch_count"]
    assert pc["patches"] == seg.n_patches and pc["inset_splits"] == seg.info["inset"]["splits"]
    assert "inset" in pc["decision"] and "area distortion" in pc["rule"]
    # a concentrated squeeze that the mean hides (patch 7: 9 % of its area under 1/10 of its fair share of the
    # square, mean area distortion 4.8) is a candidate too; tried after the large means, split or refused with a
    # reason (penguin: a saturated corner, every face at that vertex another patch's)
    from nurbsfit.segment import CONCENTRATED_SQUEEZE_SHARE

    conc = [t for t in seg.info["inset"]["tried"] if "patch" in t and t["area_distortion_mean"] <= INSET_AREA_DISTORTION]
    assert conc and all(t["squeeze_share"] > CONCENTRATED_SQUEEZE_SHARE for t in conc)
    assert all("new_patches" in t or t["rejected"] for t in conc)


def test_fit_mode_keeps_a_well_mapped_cube_layout():
    """A sphere and a long capsule map well: "fit" keeps the six patches of the default, label for label
    (rings for the aspect ratio only with "auto")."""
    for m in (_ico(3), _capsule(8.0, 0.25)):
        a = segment(m, patches="fit")
        assert a.n_patches == 6 and np.array_equal(a.labels, segment(m).labels)
        assert a.info["inset"]["splits"] == 0 and a.info["patch_count"]["rings"] == 1


def test_inset_split_keeps_the_neighbours_corners():
    """An inset split of one patch of a sphere's cube layout (forced, the sphere is not squeezed): five
    disks with four corners each where the patch was, and every other patch keeps its corners."""
    from nurbsfit.mesh import orient_faces
    from nurbsfit.segment._cube import checked_corners
    from nurbsfit.segment._inset import inset_split
    from nurbsfit.segment._meshgraph import edge_graph

    m = orient_faces(_ico(4), outward=True)
    g = edge_graph(m)
    seg = segment(m)
    lab, why = inset_split(np.asarray(m.vertices), g, np.asarray(seg.labels), 0, seg.corners[0], [6, 7, 8, 9],
                           squeeze=2.0)
    assert lab is not None, why
    assert set(np.unique(lab).tolist()) == set(range(10))
    assert np.all(np.isin(np.flatnonzero(lab != seg.labels), np.flatnonzero(seg.labels == 0)))
    corners, problems = checked_corners(g, lab, 10)
    assert not problems
    for k in range(1, 6):
        assert sorted(corners[k]) == sorted(seg.corners[k].tolist())
    # the frame patches' outer corners are the old patch's corners; the cap's four are new, three patches each
    frame_corners = set().union(*(set(corners[k]) for k in (0, 6, 7, 8)))
    assert set(seg.corners[0].tolist()) <= frame_corners
    f = np.asarray(m.faces)
    for c in corners[9]:
        assert c not in seg.corners[0] and len(np.unique(lab[(f == c).any(axis=1)])) == 3


def test_a_closed_scan_with_a_hole_is_laid_out_as_the_closed_scan_with_a_frame_and_insets():
    """The penguin with one hole (3 % of the diagonal) is a disk whose one-patch map is too distorted; the
    hole is filled for the layout (the closed penguin's rings), cut out with a frame of four, and the
    patches that squeeze a protrusion (the flippers, the feet) are split by insets on the scan itself.  The
    layout is one that the poly-NURBS accepts (every patch a disk with four corners, conforming seams:
    find_layout), the frame's four inner sides make up the hole's rim, and no patch is a sliver (the
    cylinder map from the hole gave a patch of 21 vertices and aspect ratio 5.8)."""
    import importlib.util

    from conftest import ROOT, data_path

    spec = importlib.util.spec_from_file_location("bench_seg", ROOT / "benchmarks" / "bench_segment_general.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    mesh = bench.punched(str(data_path("closed/penguin.stl")), 1, 0.03)
    seg = segment(mesh, patches="fit")
    assert "small hole(s) filled" in seg.method
    assert len(seg.info["holes"]["framed"]) == 1
    ins = seg.info["inset"]
    rings = seg.info["patch_count"]["rings"]
    assert ins["splits"] >= 1 and seg.n_patches == 4 * rings + 2 + 3 + 4 * ins["splits"]
    assert seg.n_vertices.min() >= 50 and seg.aspect_ratio.max() < 4.0
    from nurbsfit.fit.multipatch import fit_patches
    from nurbsfit.mesh import boundary_loops, orient_faces

    _check_patches(mesh, seg)
    meshes, loc = patch_meshes(mesh, seg)
    res = fit_patches(meshes, degrees=(3, 3), knots=(2, 2), continuity="C1", corners=loc, samples=11)
    assert len(res.layout.free_sides) == 4                        # the four frame patches on the hole
    assert max(s["max_gap"] for s in res.seams) <= 1e-9 * res.total_metrics["bbox_diagonal"]
    # the sides without a neighbour run along the rim: every rim vertex is on a frame patch
    rim = set(np.asarray(boundary_loops(orient_faces(mesh, outward=True))[0]).tolist())
    f = np.asarray(mesh.faces)
    on_free = set()
    for k in np.flatnonzero((seg.side_neighbours == -1).any(axis=1)):
        on_free |= set(np.unique(f[seg.labels == k]).tolist())
    assert rim <= on_free and (seg.side_neighbours == -1).sum() == 4


def test_a_disk_with_a_small_hole_gets_no_sliver_patches():
    """A face scan with a small hole (two loops: an annulus) cut by the cylinder map would get quarters
    meeting at the hole as slivers (12 and 28 of 2199 vertices); the general layout is taken instead when
    it keeps every patch at >= 50 vertices and aspect <= 4."""
    import sys

    from conftest import ROOT

    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_unseen
    finally:
        sys.path.pop(0)
    from nurbsfit.mesh import read_mesh

    face = read_mesh(data_path("open/face_fran_cut.stl"))
    v, f = bench_unseen.punched(face.vertices, face.faces, 3, 0.02)
    m = TriMesh(v, f, name="face with holes")
    assert len(topology(m).boundary_loops) == 2
    seg = segment(m, patches="fit")
    assert seg.n_vertices.min() >= 50 and seg.aspect_ratio.max() <= 4.0
    # the annulus' own layout is the general one (no slivers), kept: it breaks no rule and the face's rim
    # is no hole (a framed layout is preferred on a tie only where every loop is a hole)
    assert seg.method.startswith("general")
    assert any("patch of 12 vertices" in n for n in seg.notes)
    _check_patches(m, seg)
    # the annulus layout itself (both loops kept) takes the general layout over the slivers
    from nurbsfit.mesh import boundary_loops, orient_faces
    from nurbsfit.segment import _annulus
    from nurbsfit.segment._meshgraph import edge_graph

    mo = orient_faces(m, outward=True)
    notes = []
    lab, cor, info = _annulus(mo, edge_graph(mo), boundary_loops(mo), notes, 0)
    assert any("patch of 12 vertices" in n for n in notes) and "regions" in info


def _punched_ico(centres, radius, sub=4):
    m = _ico(sub, scale=(1.0, 0.8, 0.6))
    x, f = np.asarray(m.vertices), np.asarray(m.faces)
    c = x[f].mean(axis=1)
    keep = np.ones(len(f), bool)
    for p in centres:
        p = np.asarray(p, float)
        keep &= np.linalg.norm(c - p * np.array([1.0, 0.8, 0.6]), axis=1) > radius
    used, inv = np.unique(f[keep].reshape(-1), return_inverse=True)
    return TriMesh(x[used], inv.reshape(-1, 3), name="punched ellipsoid")


def test_fill_holes_closes_the_mesh_with_consistent_fans():
    from nurbsfit.mesh import boundary_loops, orient_faces
    from nurbsfit.segment._holes import fan_shares, fill_holes

    m = orient_faces(_punched_ico([(0, 0, 1), (1, 0, 0)], 0.2), outward=True)
    loops = boundary_loops(m)
    assert len(loops) == 2
    x2, f2, holes = fill_holes(m.vertices, m.faces, loops)
    filled = TriMesh(x2, f2, name="filled")
    rep = topology(filled)
    assert not rep.boundary_loops and rep.genus == 0
    # consistently oriented: every directed edge once
    e = np.concatenate([f2[:, [0, 1]], f2[:, [1, 2]], f2[:, [2, 0]]])
    assert len(np.unique(e, axis=0)) == len(e)
    assert [len(h["faces"]) for h in holes] == [len(lp) for lp in loops]
    # the fan shares: the holes' fans against the surface area (a hole of radius 0.2 on an ellipsoid of
    # area ~ 7.9: pi 0.2^2 scaled by the axes it lies across, well under the 5 % rule)
    sh = fan_shares(np.asarray(m.vertices), np.asarray(m.faces), loops)
    a = 0.5 * np.linalg.norm(np.cross(x2[f2[:, 1]] - x2[f2[:, 0]], x2[f2[:, 2]] - x2[f2[:, 0]]), axis=1)
    total = a[: m.n_faces].sum()
    for h, s_ in zip(holes, sh):
        assert abs(a[h["faces"]].sum() / total - s_) < 1e-12
        assert 0.002 < s_ < 0.05


def _framed(m, notes):
    """segment's framed layout (segment._holes) of the oriented mesh ``m``, patches unset, seed 0."""
    import sys

    from nurbsfit.mesh import boundary_loops
    from nurbsfit.segment._holes import fan_shares
    from nurbsfit.segment._meshgraph import edge_graph

    loops = boundary_loops(m)
    shares = fan_shares(np.asarray(m.vertices, np.float64), np.asarray(m.faces), loops)
    return sys.modules["nurbsfit.segment"]._with_holes_filled(m, edge_graph(m), loops, shares, 0, None, notes)


@pytest.mark.parametrize("centres", [[(0, 0, 1)], [(0, 0, 1), (0.6, 0.6, -0.5)], [(1, 0, 0), (-1, 0, 0), (0, 1, 0)]])
def test_a_closed_surface_with_small_holes_framed_is_the_cube_layout_and_a_frame_per_hole(centres):
    """The framed layout (segment._holes, which segment() takes where the surface's own layout breaks a
    layout rule): the filled ellipsoid's cube layout, each hole cut out of its patch with a frame of four."""
    import sys

    from nurbsfit.mesh import boundary_loops, orient_faces
    from nurbsfit.segment._meshgraph import edge_graph

    seg_mod = sys.modules["nurbsfit.segment"]
    m = orient_faces(_punched_ico(centres, 0.25), outward=True)
    notes = []
    got = _framed(m, notes)
    assert got is not None, notes
    labels, corners, info, method = got
    assert "small hole(s) filled" in method and len(corners) == 6 + 3 * len(centres)
    seg = seg_mod._measure(m, edge_graph(m), labels, corners, method, notes, dict(info))
    _check_patches(m, seg)
    # four sides without a neighbour per hole, and every rim vertex on one of the frame patches there
    assert (seg.side_neighbours == -1).sum() == 4 * len(centres)
    f = np.asarray(m.faces)
    for lp in boundary_loops(m):
        around = np.unique(seg.labels[np.isin(f, lp).any(axis=1)])
        assert len(around) == 4 and all((seg.side_neighbours[k] == -1).sum() == 1 for k in around)
    # the same layout from a vertex-shuffled copy (the fill and the frame depend on positions only)
    rng = np.random.default_rng(0)
    perm = rng.permutation(m.n_vertices)
    inv = np.argsort(perm)
    m2 = orient_faces(TriMesh(np.asarray(m.vertices)[perm], inv[np.asarray(m.faces)], name="shuffled"), outward=True)
    got2 = _framed(m2, [])
    assert got2 is not None and len(got2[1]) == len(corners)


def test_a_hole_small_in_its_patch_is_framed_inside_a_cap_around_it():
    """A hole holding under HOLE_CAP_SHARE of its patch gets an inset cap around it first (its centre the
    tip), then the frame inside that cap: 6 + 4 + 3 patches, every frame patch touching the rim, and the
    frame patches no longer taper from a whole cube side to the tiny rim (the worst aspect ratio stays low)."""
    import sys

    from nurbsfit.mesh import boundary_loops, orient_faces
    from nurbsfit.segment._holes import HOLE_CAP_SHARE
    from nurbsfit.segment._meshgraph import edge_graph

    seg_mod = sys.modules["nurbsfit.segment"]
    m = orient_faces(_punched_ico([(1.0, 0.0, 0.0)], 0.07, sub=5), outward=True)
    got = _framed(m, [])
    assert got is not None
    labels, corners, info, method = got
    rec = info["holes"]["framed"][0]
    assert rec["share_of_patch"] < HOLE_CAP_SHARE and len(rec["cap_inset"]) == 4
    assert len(corners) == 6 + 4 + 3
    seg = seg_mod._measure(m, edge_graph(m), labels, corners, method, [], dict(info))
    _check_patches(m, seg)
    f = np.asarray(m.faces)
    lp = boundary_loops(m)[0]
    around = np.unique(seg.labels[np.isin(f, lp).any(axis=1)])
    assert sorted(around.tolist()) == sorted(rec["frame"]) or len(around) == 4
    assert all((seg.side_neighbours[k] == -1).sum() == 1 for k in around)
    assert seg.aspect_ratio.max() < 3.0


def _grid_cube(n=4):
    """A cube's surface, each face an n x n grid of quads cut by one diagonal direction; labels = faces.

    At the corner (1, 1, 1) (with these diagonals) some faces hold one triangle whose vertices all lie on
    the face's sides: a corner a frame's cut cannot start from."""
    import trimesh

    verts, faces, labs = [], [], []
    t = np.linspace(-1.0, 1.0, n + 1)
    for axis in range(3):
        for sgn in (-1.0, 1.0):
            a, b = [i for i in range(3) if i != axis]
            base = len(verts)
            for i in range(n + 1):
                for j in range(n + 1):
                    p = np.zeros(3)
                    p[axis], p[a], p[b] = sgn, t[i], t[j]
                    verts.append(p)
            for i in range(n):
                for j in range(n):
                    v00, v10 = base + i * (n + 1) + j, base + (i + 1) * (n + 1) + j
                    v01, v11 = v00 + 1, v10 + 1
                    faces += [[v00, v10, v11], [v00, v11, v01]]
                    labs += [2 * axis + (sgn > 0)] * 2
    tm = trimesh.Trimesh(np.array(verts), np.array(faces), process=False)
    tm.merge_vertices()
    x, f = np.asarray(tm.vertices), np.asarray(tm.faces).copy()
    nrm = np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]])
    inward = (nrm * x[f].mean(axis=1)).sum(axis=1) < 0      # convex: outward normals point away from 0
    f[inward] = f[inward][:, ::-1]
    return x, f, np.array(labs)


def test_corner_slides_move_a_one_triangle_corner_for_all_its_patches():
    """segment._holes.corner_slides: a patch corner held by one triangle (no vertex of the patch inside
    there) is moved one edge along a seam for all the patches at it; every patch that changes stays a
    disk with four junctions, and the patch then has a vertex inside at each of its corners."""
    from nurbsfit.segment._cube import patch_junctions
    from nurbsfit.segment._holes import _bare_corners, corner_slides
    from nurbsfit.segment._meshgraph import EdgeGraph, patch_is_disk

    x, f, lab = _grid_cube(4)
    g = EdgeGraph(f, len(x))
    corners = [patch_junctions(g, lab, k)[0] for k in range(6)]
    assert all(len(c) == 4 for c in corners)
    bad = [(k, c) for k in range(6) for c in _bare_corners(g, lab, k, corners[k])]
    assert bad, "the grid cube must have a one-triangle corner"
    k = bad[0][0]
    got = list(corner_slides(g, lab, corners, k))
    assert got
    for lab2, cor2 in got:
        assert (lab2 != lab).sum() <= 2 * 6 * 2        # only faces at the moved corners change
        for q in range(6):
            assert patch_is_disk(g, lab2, q)[0]
            j = patch_junctions(g, lab2, q)[0]
            assert sorted(j) == sorted(cor2[q]) and len(j) == 4
        assert not _bare_corners(g, lab2, k, cor2[k])
        # a layout corner moved for all its patches: still eight corners of three patches each
        allc = [c for cc in cor2 for c in cc]
        assert len(set(allc)) == 8 and all(allc.count(c) == 3 for c in set(allc))


def test_a_coarse_closed_scan_with_three_holes_is_framed_after_corner_slides():
    """The tooth with three holes of 2 % of the diagonal (benchmarks/bench_unseen.py's tooth_holes3): its
    framed layout needs corners moved (one-triangle corners of the hole's patch); with them it is kept,
    every patch a disk with four corners and aspect ratio under 4 (was 23 patches, aspect 5.9, its own
    layout kept)."""
    import importlib.util
    import pathlib

    data_path("closed/tooth_molar_t8.stl")      # skips where the shared data is missing
    spec = importlib.util.spec_from_file_location(
        "bench_unseen", pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "bench_unseen.py")
    bu = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bu)
    v, f = bu.punched(*bu._read("closed/tooth_molar_t8.stl"), 3, 0.02)
    m = TriMesh(v, f, name="tooth with three holes")
    seg = segment(m, patches="fit")
    assert any("framed" in n and "kept" in n for n in seg.notes), seg.notes
    # the cube, three more patches per hole (a frame of four in place of one) and the insets' patches
    assert seg.n_patches >= 6 + 3 * 3 and float(seg.aspect_ratio.max()) < 4.0
    assert (seg.side_neighbours == -1).sum() == 4 * 3
    _check_patches(m, seg)


def test_a_framed_layout_with_small_frame_patches_still_takes_part(monkeypatch):
    """Where no layout of the filled surface keeps every frame patch at MIN_PATCH_VERTICES (a coarse scan),
    segment._with_holes_filled still returns the framed layout breaking the fewest rules, with a note, for
    segment() to weigh against the surface's own layout (it returned None: the penguin with two 1 % holes
    then kept a layout squeezing both flippers, RMS 1.8 % / max 10 %)."""
    import sys

    from nurbsfit.mesh import orient_faces
    from nurbsfit.segment._meshgraph import edge_graph

    seg_mod = sys.modules["nurbsfit.segment"]
    m = orient_faces(_punched_ico([(0, 0, 1)], 0.25), outward=True)
    assert m.n_vertices >= 2000
    monkeypatch.setattr(seg_mod, "MIN_PATCH_VERTICES", 10 ** 6)   # every frame patch is then too small
    notes = []
    got = _framed(m, notes)
    assert got is not None, notes
    labels, corners, info, method = got
    assert any("keeps every frame patch" in n for n in notes)
    assert len(corners) == 6 + 3
    seg = seg_mod._measure(m, edge_graph(m), labels, corners, method, notes, dict(info))
    _check_patches(m, seg)
    assert (seg.side_neighbours == -1).sum() == 4
