"""Tests of nurbsfit.param: maps of disk meshes onto the unit square (paper 1 §2.2)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import data_path
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from nurbsfit.errors import InputError, MeshFileError, MeshTopologyError
from nurbsfit.mesh import TriMesh, read_mesh
from nurbsfit.param import (
    METHODS,
    choose_corners,
    collapsed_triangles,
    map_quality,
    parametrize,
    ring_weights,
)
from nurbsfit.io.parametrization import read_parametrization, write_parametrization
from nurbsfit.param import _meshops
from nurbsfit.param.boundary import boundary_sides

DISKS = ["open/face_fran_cut.stl", "open/ear_nefertiti.stl", "open/terrain_mountain.stl",
         "patches/femur4_patch0.stl", "patches/femur4_patch1.stl", "patches/femur4_patch2.stl",
         "patches/femur4_patch3.stl"]


# ----------------------------------------------------------------------------- helpers

def square_points(n_side: int, n_interior: int, seed: int) -> tuple[np.ndarray, list[int]]:
    """Points of the unit square: n_side per side on the boundary plus random interior points."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n_side + 1)[:-1]
    z, o = np.zeros_like(t), np.ones_like(t)
    bnd = np.concatenate([np.c_[t, z], np.c_[o, t], np.c_[1 - t, o], np.c_[z, 1 - t]])
    inner = rng.uniform(0.04, 0.96, size=(n_interior, 2))
    corners = [0, n_side, 2 * n_side, 3 * n_side]
    return np.vstack([bnd, inner]), corners


def delaunay_faces(pts2: np.ndarray) -> np.ndarray:
    """Counter-clockwise Delaunay triangles of 2-D points (all points used)."""
    f = Delaunay(pts2).simplices.astype(np.int64)
    a = pts2[f[:, 1]] - pts2[f[:, 0]]
    b = pts2[f[:, 2]] - pts2[f[:, 0]]
    cw = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] < 0
    f[cw] = f[cw][:, [0, 2, 1]]
    assert len(np.unique(f)) == len(pts2)
    return f


def planar_square(n_side=6, n_interior=40, seed=0, affine=None):
    """A triangulated unit square, optionally mapped into 3-D by x -> A [x, y] + c."""
    pts, corners = square_points(n_side, n_interior, seed)
    f = delaunay_faces(pts)
    if affine is None:
        x = np.c_[pts, np.zeros(len(pts))]
    else:
        A, c = affine
        x = pts @ A.T + c
    return TriMesh(x, f, name="square"), pts, corners


def grid_mesh(nx, ny, lx=1.0, ly=1.0):
    """Regular grid on [0, lx] x [0, ly], each cell split along its diagonal (CCW faces)."""
    xs, ys = np.meshgrid(np.linspace(0, lx, nx + 1), np.linspace(0, ly, ny + 1), indexing="ij")
    pts = np.c_[xs.ravel(), ys.ravel(), np.zeros(xs.size)]
    idx = np.arange(xs.size).reshape(nx + 1, ny + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.c_[a, b, c], np.c_[a, c, d]])
    return pts, f, idx


# ----------------------------------------------------------------------------- real data

@pytest.fixture(scope="module")
def disk_meshes():
    return {rel: read_mesh(data_path(rel)) for rel in DISKS}


@pytest.mark.parametrize("rel", DISKS)
def test_every_disk_mesh_maps_without_flips_for_every_method(rel, disk_meshes):
    mesh = disk_meshes[rel]
    angle = {}
    for method in METHODS:
        p = parametrize(mesh, method=method)
        uv = p.uv
        assert p.quality.flipped == 0, (rel, method)
        assert uv.min() >= 0.0 and uv.max() <= 1.0
        # the input's vertices keep their ids; added vertices lie on split edges
        assert p.mesh.n_vertices == mesh.n_vertices + p.n_split
        np.testing.assert_array_equal(p.mesh.vertices[: mesh.n_vertices], mesh.vertices)
        # corners on the square's corners, boundary on the square's boundary, interior strictly inside
        np.testing.assert_array_equal(uv[p.corners], [[0, 0], [1, 0], [1, 1], [0, 1]])
        ub = uv[p.boundary]
        on_edge = np.min(np.c_[ub, 1 - ub], axis=1)
        assert np.all(on_edge == 0.0)
        inner = np.setdiff1d(np.arange(p.mesh.n_vertices), p.boundary)
        assert np.min(np.c_[uv[inner], 1 - uv[inner]]) > 0.0
        # oracle: every interior vertex is the convex combination of Eq. 10 of its neighbours
        info = _meshops.analyse(p.mesh)
        r, c, v, _ = ring_weights(p.mesh.vertices, info.rings, method=method)
        assert v.min() >= 0.0
        np.testing.assert_allclose(np.bincount(r, weights=v, minlength=p.mesh.n_vertices)[info.interior], 1.0,
                                   atol=1e-12)
        combo = np.zeros_like(uv)
        np.add.at(combo, r, v[:, None] * uv[c])
        np.testing.assert_allclose(combo[info.interior], uv[info.interior], atol=1e-10)
        angle[method] = p.quality.angle_distortion_mean
    assert angle["shape-preserving"] < angle["uniform"], angle


def test_annulus_raises_topology_error_with_numbers():
    mesh = read_mesh(data_path("open/powerplant_annulus_gismo.stl"))
    with pytest.raises(MeshTopologyError, match=r"2 boundary loops.*patches"):
        parametrize(mesh)


def test_open_torus_and_closed_mesh_raise_topology_error():
    torus = read_mesh(data_path("genus1/torus_open_genus1.stl"))
    with pytest.raises(MeshTopologyError, match=r"genus 1"):
        parametrize(torus)
    closed = read_mesh(data_path("closed/mushroom_gismo.off"))
    with pytest.raises(MeshTopologyError, match=r"0 boundary loops"):
        parametrize(closed)


# ----------------------------------------------------------------------------- exact maps

def _random_affine(seed):
    rng = np.random.default_rng(seed)
    while True:
        A = rng.normal(size=(3, 2))
        if np.linalg.svd(A, compute_uv=False).min() > 0.3:
            return A, rng.normal(size=3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shape_preserving_reproduces_planar_square_exactly(seed):
    mesh, pts, corners = planar_square(n_side=7, n_interior=60, seed=seed)
    p = parametrize(mesh, corners=corners)
    assert p.n_split == 0
    np.testing.assert_allclose(p.uv, pts, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [3, 4])
def test_shape_preserving_reproduces_affine_image_of_planar_mesh(seed):
    # linear precision: the map of an affinely mapped planar mesh is the inverse affine map
    mesh, pts, corners = planar_square(n_side=6, n_interior=50, seed=seed, affine=_random_affine(seed))
    for method in ("shape-preserving", "mean-value"):
        p = parametrize(mesh, corners=corners, method=method)
        np.testing.assert_allclose(p.uv, pts, rtol=0, atol=1e-12)
    # the uniform (Tutte) weights have no linear precision: the test can tell
    p = parametrize(mesh, corners=corners, method="uniform")
    assert np.abs(p.uv - pts).max() > 1e-3


def test_harmonic_reproduces_rigidly_moved_planar_delaunay_mesh():
    # cotangent weights of a Delaunay mesh are non-negative, so nothing is clamped there
    rng = np.random.default_rng(7)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    mesh, pts, corners = planar_square(n_side=6, n_interior=50, seed=7, affine=(2.5 * q[:, :2], rng.normal(size=3)))
    p = parametrize(mesh, corners=corners, method="harmonic")
    np.testing.assert_allclose(p.uv, pts, rtol=0, atol=1e-10)


def test_shape_preserving_weights_of_planar_rings():
    # valence 3: the weights are the barycentric coordinates of the centre (unique)
    x = np.array([[0.2, 0.3, 0.0], [1.0, 0.0, 0.0], [0.1, 1.2, 0.0], [-0.8, -0.5, 0.0]])
    rings = [(np.array([0]), np.array([[1, 2, 3]]))]
    r, c, v, _ = ring_weights(x, rings)
    tri = x[1:, :2]
    bary = np.linalg.solve(np.vstack([tri.T, np.ones(3)]), np.r_[x[0, :2], 1.0])
    np.testing.assert_allclose(v, bary, atol=1e-14)
    # regular hexagon: by symmetry all six weights are 1/6
    ang = np.arange(6) * np.pi / 3
    xh = np.vstack([[0, 0, 0], np.c_[np.cos(ang), np.sin(ang), np.zeros(6)]])
    r, c, v, _ = ring_weights(xh, [(np.array([0]), np.arange(1, 7)[None, :])])
    np.testing.assert_allclose(v, np.full(6, 1 / 6), atol=1e-14)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.floats(0.1, 10.0), valence=st.integers(3, 9))
def test_ring_weights_convex_and_similarity_invariant(seed, scale, valence):
    # a random star-shaped, non-planar one-ring (theta != 2 pi)
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, valence))
    gaps = np.diff(np.r_[ang, ang[0] + 2 * np.pi])
    if gaps.max() > 0.9 * np.pi:
        ang = np.linspace(0, 2 * np.pi, valence, endpoint=False) + rng.uniform(-0.2, 0.2, valence)
    rad = rng.uniform(0.5, 2.0, valence)
    ring = np.c_[rad * np.cos(ang), rad * np.sin(ang), rng.normal(0, 0.7, valence)]
    x = np.vstack([[0, 0, 0], ring])
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    y = scale * x @ q.T + rng.normal(size=3)
    rings = [(np.array([0]), np.arange(1, valence + 1)[None, :])]
    for method in METHODS:
        _, _, v1, _ = ring_weights(x, rings, method=method)
        _, _, v2, _ = ring_weights(y, rings, method=method)
        assert v1.min() >= 0 and abs(v1.sum() - 1) < 1e-12
        np.testing.assert_allclose(v1, v2, atol=1e-9)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), amp=st.floats(0.0, 2.0))
def test_convex_boundary_height_field_maps_without_flips(seed, amp):
    # Floater / Tutte: convex-combination weights + convex boundary map -> one-to-one map
    pts, corners = square_points(5, 40, seed)
    f = delaunay_faces(pts)
    rng = np.random.default_rng(seed)
    k = rng.uniform(1, 4, size=2)
    z = amp * np.sin(k[0] * pts[:, 0] * np.pi) * np.cos(k[1] * pts[:, 1] * np.pi)
    mesh = TriMesh(np.c_[pts, z], f)
    for method in ("shape-preserving", "mean-value"):
        p = parametrize(mesh, corners=corners, method=method)
        assert p.quality.flipped == 0
        assert p.uv.min() >= 0 and p.uv.max() <= 1


# ----------------------------------------------------------------------------- corners

def test_automatic_corners_of_a_rectangle_are_its_corners():
    pts, f, idx = grid_mesh(16, 8, lx=2.0, ly=1.0)
    mesh = TriMesh(pts, f)
    info = _meshops.analyse(mesh)
    c = choose_corners(mesh, info.boundary)
    assert set(c.tolist()) == {idx[0, 0], idx[-1, 0], idx[-1, -1], idx[0, -1]}
    # counter-clockwise order in the plane (normal +z)
    p = pts[c, :2]
    area = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    assert area > 0
    # the map then equals the (scaled) grid coordinates, up to the square's symmetry
    par = parametrize(mesh)
    k0 = c[0]
    lo = pts[k0, :2]
    target = np.abs(pts[:, :2] - lo) / np.array([2.0, 1.0])
    got = par.uv
    # uv is target or target with u, v swapped, depending on which corner comes first
    err = min(np.abs(got - target).max(), np.abs(got - target[:, ::-1]).max())
    assert err < 1e-12


def test_automatic_corners_of_a_disk_are_quarter_points():
    # a round planar disk: no sharp turn, the four arcs come out of equal length
    n = 64
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pts = np.vstack([np.c_[np.cos(ang), np.sin(ang)], 0.6 * np.c_[np.cos(ang[::2] + 0.05), np.sin(ang[::2] + 0.05)],
                     [[0.0, 0.0]]])
    f = delaunay_faces(pts)
    mesh = TriMesh(np.c_[pts, np.zeros(len(pts))], f)
    info = _meshops.analyse(mesh)
    c = choose_corners(mesh, info.boundary)
    pos = np.sort(np.flatnonzero(np.isin(info.boundary, c)))
    arcs = np.diff(np.r_[pos, pos[0] + n])
    assert arcs.min() >= n // 4 - 1 and arcs.max() <= n // 4 + 1


def test_corner_options_indices_points_and_errors():
    mesh, pts, corners = planar_square(n_side=5, n_interior=30, seed=1)
    p_idx = parametrize(mesh, corners=corners)
    np.testing.assert_array_equal(p_idx.corners, corners)
    assert p_idx.boundary[0] == corners[0]
    # starting at another corner rotates the map
    p_rot = parametrize(mesh, corners=corners[1:] + corners[:1])
    np.testing.assert_allclose(p_rot.uv, np.c_[pts[:, 1], 1 - pts[:, 0]], atol=1e-12)
    # 3-D points snap to the nearest boundary vertex
    near = mesh.vertices[corners] + np.array([0.01, -0.02, 0.03])
    p_pts = parametrize(mesh, corners=near)
    np.testing.assert_array_equal(p_pts.corners, corners)
    interior = len(pts) - 1
    with pytest.raises(InputError, match=r"corner vertex .* is not on the boundary; the nearest"):
        parametrize(mesh, corners=[corners[0], corners[1], corners[2], interior])
    with pytest.raises(InputError, match=r"four different vertices"):
        parametrize(mesh, corners=[corners[0]] * 2 + corners[2:])
    with pytest.raises(InputError, match=r"counter-clockwise"):
        parametrize(mesh, corners=[corners[0], corners[3], corners[2], corners[1]])
    with pytest.raises(InputError, match=r"shape \(3,\)"):
        parametrize(mesh, corners=corners[:3])
    with pytest.raises(InputError, match=r"does not exist"):
        parametrize(mesh, corners=corners[:3] + [10_000])
    with pytest.raises(InputError, match=r"not distinct"):
        parametrize(mesh, corners=np.repeat(mesh.vertices[corners[:1]], 4, axis=0))
    with pytest.raises(InputError, match=r"unknown parametrization method"):
        parametrize(mesh, method="conformal")


# ----------------------------------------------------------------------------- collapse repair

def _grid_with_ears(n_ears: int):
    """A 6x6 grid of the unit square with extra vertices below the bottom side.

    ``n_ears=1``: one vertex e below edge (a, b) -> ear triangle (a, e, b) with all
    three vertices on side 0.  ``n_ears=2``: two vertices -> a flap of two
    collapsing triangles (a, e1, e2), (a, e2, b) sharing the interior edge a-e2.
    """
    pts, f, idx = grid_mesh(6, 6)
    a, b = idx[2, 0], idx[3, 0]
    x = pts.copy()
    if n_ears == 1:
        e = len(x)
        x = np.vstack([x, [[0.41, -0.08, 0.0]]])
        f = np.vstack([f, [[a, e, b]]])
    else:
        e1, e2 = len(x), len(x) + 1
        x = np.vstack([x, [[0.37, -0.06, 0.0], [0.45, -0.07, 0.0]]])
        f = np.vstack([f, [[a, e1, e2], [a, e2, b]]])
    corners = [idx[0, 0], idx[-1, 0], idx[-1, -1], idx[0, -1]]
    return TriMesh(x, f), corners


@pytest.mark.parametrize("n_ears", [1, 2])
def test_collapsing_boundary_triangles_are_detected_and_split(n_ears):
    mesh, corners = _grid_with_ears(n_ears)
    info = _meshops.analyse(mesh)
    from nurbsfit.param.boundary import resolve_corners

    c = resolve_corners(mesh, info.boundary, corners)
    bnd, side = boundary_sides(info.boundary, c)
    bad = collapsed_triangles(mesh.faces, bnd, side, c, mesh.n_vertices)
    np.testing.assert_array_equal(bad, np.arange(mesh.n_faces - n_ears, mesh.n_faces))
    # without the repair they collapse to zero area ...
    raw = parametrize(mesh, corners=corners, fix_collapsed=False)
    assert raw.quality.flipped == n_ears
    # ... with it the map is one-to-one; new vertices are edge midpoints appended at the end
    p = parametrize(mesh, corners=corners)
    assert p.n_collapsed == n_ears and p.n_split == n_ears
    assert p.quality.flipped == 0
    assert p.mesh.n_vertices == mesh.n_vertices + n_ears
    assert p.mesh.n_faces == mesh.n_faces + 2 * n_ears
    np.testing.assert_array_equal(p.mesh.vertices[: mesh.n_vertices], mesh.vertices)
    # the surface is unchanged: same total area, and the input mesh is not modified
    def area(m):
        v = m.vertices[m.faces]
        return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1).sum()

    assert area(p.mesh) == pytest.approx(area(mesh), rel=1e-14)
    assert mesh.n_vertices == 49 + n_ears and not mesh.vertices.flags.writeable


# ----------------------------------------------------------------------------- quality

def test_map_quality_of_known_maps():
    x = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2]])
    q = map_quality(x, f, x[:, :2])
    assert (q.flipped, q.angle_distortion_mean, q.conformal_distortion_mean, q.area_distortion_mean) == (0, 0, 1, 1)
    # u = 2 x: singular values 2 and 1; angles 90, 45, 45 -> 90, atan(1/2), atan(2)
    q = map_quality(x, f, x[:, :2] * [2.0, 1.0])
    assert q.conformal_distortion_max == pytest.approx(2.0, rel=1e-14)
    expected = np.degrees(np.pi / 4 - np.arctan(0.5)) * 2 / 3
    assert q.angle_distortion_mean == pytest.approx(expected, rel=1e-12)
    # two triangles, one with twice its share of uv area: r = 4/3 and 2/3
    x2 = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    f2 = np.array([[0, 1, 2], [0, 2, 3]])
    uv2 = np.array([[0.0, 0], [1, 0], [1, 2], [0, 1]])
    q = map_quality(x2, f2, uv2)
    assert q.area_distortion_max == pytest.approx(1.5, rel=1e-14)
    # mirrored map: every triangle flipped; a collapsed one too
    assert map_quality(x, f, x[:, :2] * [-1.0, 1.0]).flipped == 1
    assert map_quality(x, f, np.array([[0.0, 0], [1, 0], [2, 0]])).flipped == 1


# ----------------------------------------------------------------------------- topology and input checks

def test_nonmanifold_and_misoriented_meshes_are_rejected():
    pts, f, idx = grid_mesh(3, 3)
    flip = f.copy()
    flip[0] = flip[0, [0, 2, 1]]
    with pytest.raises(MeshTopologyError, match=r"orient"):
        parametrize(TriMesh(pts, flip))
    # a fin: a third triangle on an interior edge
    x = np.vstack([pts, [[0.5, 0.5, 1.0]]])
    a, b = f[0, 0], f[0, 2]
    fin = np.vstack([f, [[a, b, len(pts)]]])
    with pytest.raises(MeshTopologyError, match=r"non-manifold"):
        parametrize(TriMesh(x, fin))
    # two components
    two = TriMesh(np.vstack([pts, pts + 5.0]), np.vstack([f, f + len(pts)]))
    with pytest.raises(MeshTopologyError, match=r"2 components"):
        parametrize(two)
    with pytest.raises(InputError, match=r"TriMesh"):
        parametrize(pts)


# ----------------------------------------------------------------------------- file round trip

def test_write_read_parametrization_round_trip(tmp_path):
    mesh, corners = _grid_with_ears(1)
    p = parametrize(mesh, corners=corners)
    path = write_parametrization(p, tmp_path / "parametrization.json")
    q = read_parametrization(path)
    np.testing.assert_array_equal(q.uv, p.uv)
    np.testing.assert_array_equal(q.mesh.vertices, p.mesh.vertices)
    np.testing.assert_array_equal(q.mesh.faces, p.mesh.faces)
    np.testing.assert_array_equal(q.boundary, p.boundary)
    np.testing.assert_array_equal(q.corners, p.corners)
    assert (q.method, q.n_split, q.quality) == (p.method, p.n_split, p.quality)
    import json

    d = json.loads(path.read_text())
    assert d["format"] == "nurbsfit/1" and d["kind"] == "parametrization"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "nurbsfit/1", "kind": "surface"}))
    with pytest.raises(MeshFileError, match=r"kind 'parametrization'"):
        read_parametrization(bad)
    bad.write_text("{not json")
    with pytest.raises(MeshFileError, match=r"not a readable JSON"):
        read_parametrization(bad)
    d.pop("uv")
    bad.write_text(json.dumps(d))
    with pytest.raises(MeshFileError, match=r"missing key\(s\) uv"):
        read_parametrization(bad)
    with pytest.raises(MeshFileError, match=r"no such file"):
        read_parametrization(tmp_path / "nothing.json")


def test_parametrization_is_immutable():
    mesh, pts, corners = planar_square(seed=5)
    p = parametrize(mesh, corners=corners)
    with pytest.raises(ValueError):
        p.uv[0, 0] = 0.5
    with pytest.raises(AttributeError):
        p.method = "uniform"


def test_reversed_face_orientation_maps_without_flips():
    # counter-clockwise w.r.t. the normal: reversing every face reverses the boundary walk
    mesh, pts, corners = planar_square(n_side=5, n_interior=30, seed=11)
    rev = TriMesh(mesh.vertices, mesh.faces[:, ::-1].copy())
    c = [corners[0], corners[3], corners[2], corners[1]]
    p = parametrize(rev, corners=c)
    assert p.quality.flipped == 0
    np.testing.assert_allclose(p.uv, pts[:, ::-1], atol=1e-12)   # the mirror image, u <-> v
    with pytest.raises(InputError, match="counter-clockwise"):
        parametrize(rev, corners=corners)


def _floater_reference(x, i, ring):
    """Floater's shape-preserving weights of one vertex, written plainly (loop, explicit
    ray/segment intersection, barycentric coordinates by a 3x3 solve)."""
    d = len(ring)
    p = [x[j] - x[i] for j in ring]
    ang = [np.arccos(np.clip(np.dot(p[k], p[(k + 1) % d]) / np.linalg.norm(p[k]) / np.linalg.norm(p[(k + 1) % d]),
                             -1, 1)) for k in range(d)]
    theta = sum(ang)
    u, phi = [], 0.0
    for k in range(d):
        r = np.linalg.norm(p[k])
        u.append(np.array([r * np.cos(phi), r * np.sin(phi)]))
        phi += ang[k] * 2 * np.pi / theta
    lam = np.zeros(d)
    for k in range(d):
        direction = -u[k]
        for r in range(d):
            s = (r + 1) % d
            if k in (r, s):
                continue
            # solve t * direction = u_r + a (u_s - u_r), t > 0, 0 <= a <= 1
            m = np.column_stack([direction, u[r] - u[s]])
            t, a = np.linalg.solve(m, u[r])
            if t > 0 and -1e-12 <= a <= 1 + 1e-12:
                bary = np.linalg.solve(np.vstack([np.column_stack([u[k], u[r], u[s]]), np.ones(3)]), [0, 0, 1])
                lam[[k, r, s]] += bary
                break
    return lam / d


def test_vectorised_shape_preserving_weights_match_a_plain_loop():
    # the ear mesh has interior valences 3..12 or so, and non-planar one-rings
    mesh = read_mesh(data_path("open/ear_nefertiti.stl"))
    info = _meshops.analyse(mesh)
    assert len(info.rings) >= 4
    rows, cols, vals, _ = ring_weights(mesh.vertices, info.rings)
    rng = np.random.default_rng(0)
    checked = 0
    for vids, nbrs in info.rings:
        for t in rng.choice(len(vids), size=min(len(vids), 40), replace=False):
            i = vids[t]
            ref = _floater_reference(mesh.vertices, i, nbrs[t])
            sel = rows == i
            got = dict(zip(cols[sel].tolist(), vals[sel].tolist()))
            np.testing.assert_allclose([got[j] for j in nbrs[t]], ref, atol=1e-12)
            checked += 1
    assert checked >= 100


def test_rings_and_boundary_agree_with_the_mesh_package():
    # nurbsfit.mesh computes ordered one-rings and boundary loops independently
    from nurbsfit.mesh import boundary_loops, vertex_rings

    mesh = read_mesh(data_path("open/ear_nefertiti.stl"))
    info = _meshops.analyse(mesh)
    theirs = vertex_rings(mesh)
    for vids, nbrs in info.rings:
        for v, ring in zip(vids[:200], nbrs[:200]):
            other = theirs.ring(v)
            assert theirs.closed[v] and len(other) == len(ring)
            k = int(np.flatnonzero(other == ring[0])[0])
            np.testing.assert_array_equal(np.roll(other, -k), ring)
    (loop,) = boundary_loops(mesh)
    k = int(np.flatnonzero(loop == info.boundary[0])[0])
    np.testing.assert_array_equal(np.roll(loop, -k), info.boundary)


def test_zero_area_triangle_in_the_input_still_maps():
    # an interior vertex moved onto the line of two neighbours: one 3-D triangle has zero area
    pts, f, idx = grid_mesh(4, 4)
    v = idx[2, 2]
    pts = pts.copy()
    pts[v, :2] = [0.75, 0.625]
    mesh = TriMesh(pts, f)
    corners = [idx[0, 0], idx[-1, 0], idx[-1, -1], idx[0, -1]]
    for method in METHODS:
        p = parametrize(mesh, method=method, corners=corners)
        assert np.isfinite(p.uv).all() and p.quality.flipped == 0
        assert np.isfinite(p.quality.angle_distortion_mean)
    # the vertex's angle of pi leaves no Floater triangle: it falls back (and is counted)
    assert parametrize(mesh, corners=corners).info["fallback_vertices"] == 1


def test_own_disk_checks_of_the_half_edge_analysis():
    # _meshops.analyse re-checks what nurbsfit.mesh.require_disk checks first
    pts, f, idx = grid_mesh(3, 3)
    assert len(_meshops.analyse(TriMesh(pts, f)).boundary) == 12
    ann = read_mesh(data_path("open/powerplant_annulus_gismo.stl"))
    with pytest.raises(MeshTopologyError, match=r"2 boundary loop\(s\).*patches"):
        _meshops.analyse(ann)
    flip = f.copy()
    flip[0] = flip[0, [0, 2, 1]]
    with pytest.raises(MeshTopologyError, match=r"oriented inconsistently"):
        _meshops.analyse(TriMesh(pts, flip))
    # bow-tie: two squares sharing one vertex
    bow_x = np.vstack([pts, pts[:, :] + [0.75, 0.75, 0.0]])
    bow_f = np.vstack([f, f + len(pts)])
    bow_f[bow_f == len(pts) + idx[0, 0]] = idx[-1, -1]
    used = np.unique(bow_f)
    remap = np.full(len(bow_x), -1)
    remap[used] = np.arange(len(used))
    with pytest.raises(MeshTopologyError, match=r"non-manifold vertices"):
        _meshops.analyse(TriMesh(bow_x[used], remap[bow_f]))
    with pytest.raises(InputError, match=r"belong to no face"):
        _meshops.analyse(TriMesh(np.vstack([pts, [[5.0, 5, 5]]]), f))
    dup = pts.copy()
    dup[idx[1, 1]] = dup[idx[1, 2]]
    with pytest.raises(InputError, match=r"zero length"):
        _meshops.analyse(TriMesh(dup, f))
