"""Example meshes: the topology they claim, orientation against the analytic normal
(central differences), and independent geometric identities of each surface."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import nurbsfit.examples as ex
from nurbsfit.errors import InputError
from nurbsfit.mesh import TriMesh, topology

GENERATORS = {
    "carpet": (ex.carpet_sheet, ex.carpet_surface, lambda n: (n * n, 2 * (n - 1) ** 2)),
    "hemisphere": (ex.hemisphere_cap, ex.hemisphere_surface, lambda n: (n * n, 2 * (n - 1) ** 2)),
    "saddle": (ex.saddle, ex.saddle_surface, lambda n: (n * n, 2 * (n - 1) ** 2)),
    "torus": (ex.quarter_torus_strip, ex.quarter_torus_surface, lambda n: (2 * n * n, 2 * (2 * n - 1) * (n - 1))),
}


def test_public_names():
    for name in ("carpet_sheet", "hemisphere_cap", "saddle", "quarter_torus_strip", "carpet_surface",
                 "hemisphere_surface", "saddle_surface", "quarter_torus_surface"):
        assert name in ex.__all__ and callable(getattr(ex, name))
    assert set(ex.SURFACE_EXAMPLES) == {"carpet", "hemisphere", "saddle", "quarter-torus"}


@pytest.mark.parametrize("kind", sorted(GENERATORS))
@pytest.mark.parametrize("n", [3, 7, 12])
def test_examples_are_oriented_disks(kind, n):
    gen, surf, counts = GENERATORS[kind]
    mesh, uv = gen(n, return_params=True)
    assert isinstance(mesh, TriMesh)
    assert (mesh.n_vertices, mesh.n_faces) == counts(n)
    t = topology(mesh)
    assert (t.n_components, t.n_boundary_loops, t.genus, t.euler) == (1, 1, 0, 1)
    assert t.is_disk and t.oriented and t.manifold and not t.watertight
    assert len(t.degenerate_faces) == 0
    n_u, n_v = (2 * n, n) if kind == "torus" else (n, n)
    assert len(t.boundary_loops[0]) == 2 * (n_u - 1) + 2 * (n_v - 1)
    np.testing.assert_allclose(surf(uv), mesh.vertices, rtol=0, atol=1e-15)
    # face normals agree with S_u x S_v (central differences at the face's parameter centroid)
    c = uv[mesh.faces].mean(axis=1)
    h = 1e-6
    su = (surf(c + [h, 0]) - surf(c - [h, 0])) / (2 * h)
    sv = (surf(c + [0, h]) - surf(c - [0, h])) / (2 * h)
    p = mesh.vertices[mesh.faces]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert np.all(np.einsum("ij,ij->i", fn, np.cross(su, sv)) > 0)


def test_carpet_like_bk1():
    mesh, uv = ex.carpet_sheet(return_params=True)
    assert abs(mesh.n_vertices - 142) <= 2           # paper 1 §5, Table 1: N = 142
    np.testing.assert_array_equal(mesh.vertices[:, :2], uv)
    assert uv.min() == 0.0 and uv.max() == 1.0
    # boundary nodes stay on the unit square's edges, interior ones are jittered
    on_edge = (uv == 0).any(1) | (uv == 1).any(1)
    assert on_edge.sum() == 44
    grid = ex.carpet_sheet(jitter=0.0, return_params=True)[1]
    dev = np.abs(uv - grid)
    assert dev[on_edge].max() == 0.0
    assert 0.1 / 11 < dev[~on_edge].max() <= 0.2 / 11
    # waves: z spans a visible range
    assert np.ptp(mesh.vertices[:, 2]) > 0.2
    # seeded: same seed same mesh, other seed other mesh
    np.testing.assert_array_equal(ex.carpet_sheet(seed=0).vertices, mesh.vertices)
    assert not np.array_equal(ex.carpet_sheet(seed=1).vertices, mesh.vertices)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(3, 16), seed=st.integers(0, 2**32 - 1), jitter=st.floats(0.0, 0.2499))
def test_carpet_jitter_never_flips_a_triangle(n, seed, jitter):
    mesh, uv = ex.carpet_sheet(n, seed=seed, jitter=jitter, return_params=True)
    t = uv[mesh.faces]
    area = _cross2(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    assert area.min() > 0


def test_hemisphere_geometry():
    mesh = ex.hemisphere_cap(9, radius=2.0)
    v = mesh.vertices
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 2.0, rtol=1e-14)
    (loop,) = topology(mesh).boundary_loops
    np.testing.assert_allclose(v[loop, 2], 0.0, atol=1e-14)     # rim on the equator
    assert v[:, 2].min() >= -1e-14
    np.testing.assert_allclose(v[4 * 9 + 4], [0, 0, 2.0], atol=1e-15)  # centre node at the pole
    cap = ex.hemisphere_cap(5, polar_angle=np.pi / 6).vertices
    assert cap[:, 2].min() == pytest.approx(np.cos(np.pi / 6))


def test_saddle_geometry():
    v = ex.saddle(6, size=2.0, height=0.3).vertices
    np.testing.assert_allclose(v[:, 2], 0.3 * (v[:, 0] ** 2 - v[:, 1] ** 2) / 4.0, rtol=0, atol=1e-15)
    assert (v[:, 0].min(), v[:, 0].max(), v[:, 1].min(), v[:, 1].max()) == (-2, 2, -2, 2)


def test_quarter_torus_geometry():
    mesh = ex.quarter_torus_strip(5, 9, major_radius=3.0, minor_radius=1.0)
    assert mesh.n_vertices == 45
    v = mesh.vertices
    rho = np.hypot(v[:, 0], v[:, 1])
    np.testing.assert_allclose(np.hypot(rho - 3.0, v[:, 2]), 1.0, rtol=1e-14)
    assert rho.min() == pytest.approx(3.0) and rho.max() == pytest.approx(4.0)   # outer half of the tube
    assert v[:, 0].min() >= -1e-12 and v[:, 1].min() >= -1e-12                   # a quarter turn


@pytest.mark.parametrize("call,pattern", [
    (lambda: ex.carpet_sheet(1), r"n must be an integer >= 2 .*got 1"),
    (lambda: ex.carpet_sheet(5, jitter=0.3), r"jitter must be in \[0, 0.25\)"),
    (lambda: ex.hemisphere_cap(2), r"n must be an integer >= 3"),
    (lambda: ex.hemisphere_cap(5, polar_angle=4.0), r"polar_angle must be in \(0, pi\)"),
    (lambda: ex.quarter_torus_strip(4, major_radius=1.0, minor_radius=2.0), r"0 < minor_radius < major_radius"),
    (lambda: ex.saddle(4.5), r"n must be an integer"),
    (lambda: ex.saddle_surface(np.zeros((3, 3))), r"uv must have shape \(N, 2\), got \(3, 3\)"),
])
def test_bad_arguments(call, pattern):
    with pytest.raises(InputError, match=pattern):
        call()


def _cross2(a, b):
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def test_grid_triangles_counter_clockwise_and_chequerboard():
    f = ex.grid_triangles(3, 4)
    assert f.shape == (12, 3)
    uv = np.stack(np.meshgrid(np.arange(3.0), np.arange(4.0), indexing="ij"), -1).reshape(-1, 2)
    t = uv[f]
    assert np.all(_cross2(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]) > 0)
    diag = {tuple(sorted(map(int, e))) for tri in f for e in zip(tri, np.roll(tri, -1))
            if abs(uv[e[0]] - uv[e[1]]).sum() == 2}
    # cell (i, j): diagonal (i, j)-(i+1, j+1) when i + j is even, else (i+1, j)-(i, j+1)
    expected = {tuple(sorted((i * 4 + j, (i + 1) * 4 + j + 1) if (i + j) % 2 == 0
                             else ((i + 1) * 4 + j, i * 4 + j + 1))) for i in range(2) for j in range(3)}
    assert diag == expected


def test_saddle_bspline_is_exact():
    uv = np.random.default_rng(0).random((200, 2))
    sf = ex.saddle_bspline(size=1.5, height=0.7)
    np.testing.assert_allclose(sf.evaluate(uv), ex.saddle_surface(uv, size=1.5, height=0.7), rtol=0, atol=1e-14)


def test_quarter_torus_nurbs_lies_on_the_torus_and_spans_the_strip():
    uv = np.random.default_rng(1).random((300, 2))
    sf = ex.quarter_torus_nurbs(major_radius=3.0, minor_radius=1.0)
    p = sf.evaluate(uv)
    rho = np.hypot(p[:, 0], p[:, 1])
    np.testing.assert_allclose(np.hypot(rho - 3.0, p[:, 2]), 1.0, rtol=1e-13)
    assert rho.min() >= 3.0 - 1e-12 and p[:, 0].min() >= -1e-12 and p[:, 1].min() >= -1e-12
    # same surface patch: corners and mid-lines agree with the analytic parametrisation
    grid = np.array([[a, b] for a in (0.0, 0.5, 1.0) for b in (0.0, 0.25, 0.5, 0.75, 1.0)])
    exact = ex.quarter_torus_surface(grid, major_radius=3.0, minor_radius=1.0)
    np.testing.assert_allclose(sf.evaluate(grid), exact, atol=1e-14)
    assert np.abs(sf.evaluate([[0.3, 0.6]]) - ex.quarter_torus_surface([[0.3, 0.6]], major_radius=3.0,
                                                                       minor_radius=1.0)).max() > 1e-4


def test_scan_sheet_is_a_noisy_oriented_disk_of_the_panel():
    """The demo's scan: >= 20k points, one boundary loop, normal noise of the requested size."""
    mesh, uv = ex.scan_sheet(seed=3, return_params=True)
    assert mesh.n_vertices >= 20_000
    t = topology(mesh)
    assert (t.n_components, t.n_boundary_loops, t.genus) == (1, 1, 0) and t.oriented and t.manifold
    clean = ex.scan_surface(uv)
    dev = mesh.vertices - clean
    # the noise is along the normal: its tangential part is zero up to rounding
    h = 1e-6
    su = (ex.scan_surface(uv + [h, 0]) - ex.scan_surface(uv - [h, 0]))
    tang = np.einsum("ij,ij->i", dev, su / np.linalg.norm(su, axis=1, keepdims=True))
    assert np.abs(tang).max() < 1e-6
    sd = np.linalg.norm(dev, axis=1).std()
    rms = np.sqrt((np.linalg.norm(dev, axis=1) ** 2).mean())
    assert 0.028 < rms < 0.032 and sd > 0
    # uneven sampling: the cells near (0, 0) are smaller than near (1, 1)
    near0 = (uv < 0.1).all(1)
    near1 = (uv > 0.9).all(1)
    assert near0.sum() > 1.5 * near1.sum()
    # the same seed gives the same scan; noise=0 gives the panel itself
    np.testing.assert_array_equal(ex.scan_sheet(seed=3).vertices, mesh.vertices)
    m0, uv0 = ex.scan_sheet(seed=3, noise=0.0, return_params=True)
    np.testing.assert_allclose(m0.vertices, ex.scan_surface(uv0), atol=1e-12)
    with pytest.raises(InputError, match="noise"):
        ex.scan_sheet(noise=-1)
