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
