"""The facets' stand-off from the smooth surface through the vertices, the enclosed volume of a
poly-NURBS, and the closed pipeline fitting a coarse mesh's triangles (issue 12, the STEP volume)."""

from __future__ import annotations

import numpy as np
import pytest


def _icosphere(k):
    trimesh = pytest.importorskip("trimesh")
    from nurbsfit.mesh import TriMesh

    s = trimesh.creation.icosphere(subdivisions=k)
    return TriMesh(np.asarray(s.vertices), np.asarray(s.faces), name=f"icosphere{k}")


@pytest.mark.parametrize("k", [2, 3, 4])
def test_facet_bulge_is_the_volume_the_sphere_adds_over_its_inscribed_polyhedron(k):
    from nurbsfit.mesh.facets import facet_bulge

    m = _icosphere(k)
    b = facet_bulge(m)
    deficit = 4.0 / 3.0 * np.pi - b["volume"]          # oracle: the unit sphere the vertices lie on
    assert b["bulge"] > 0
    assert abs(b["bulge"] - deficit) <= 0.04 * deficit     # 3.3, 1.0, 0.3 %: it converges
    # either orientation gives the same relative figure
    from nurbsfit.mesh import TriMesh

    flipped = facet_bulge(TriMesh(np.asarray(m.vertices), np.asarray(m.faces)[:, ::-1]))
    assert flipped["relative"] == pytest.approx(b["relative"], rel=1e-12)


def test_facet_bulge_falls_with_the_square_of_the_edge_length():
    from nurbsfit.mesh.facets import facet_bulge

    r = [facet_bulge(_icosphere(k))["relative"] for k in (2, 3, 4)]
    assert 3.6 < r[0] / r[1] < 4.4 and 3.6 < r[1] / r[2] < 4.4


def test_facet_bulge_of_the_coarse_torus_matches_the_exact_torus():
    from conftest import data_path
    from nurbsfit.mesh import read_mesh
    from nurbsfit.mesh.facets import facet_bulge

    b = facet_bulge(read_mesh(data_path("genus1/torus_oded.stl")))
    exact = 2 * np.pi ** 2 * 1.0 * 0.25 ** 2                # R = 1, r = 0.25 (its vertices lie on it)
    assert abs(b["volume"] + b["bulge"] - exact) <= 0.05 * (exact - b["volume"])


def _graph_box(z_top, degree=3, n=7):
    """Six B-spline faces of {0 <= x, y <= 1, 0 <= z <= top(x, y)}, outward normals.

    The top is a bicubic graph with control heights ``z_top`` (n x n) on its Greville abscissae;
    the four sides are ruled (degree 1 upward) between the bottom edge and the top's boundary curve.
    """
    from nurbsfit.spline import MultiPatch, Surface

    p = degree
    t = np.concatenate([np.zeros(p + 1), np.linspace(0, 1, n - p + 1)[1:-1], np.ones(p + 1)])
    g = np.array([t[i + 1:i + p + 1].mean() for i in range(n)])
    lin = np.array([0.0, 0.0, 1.0, 1.0])
    X, Y = np.meshgrid(g, g, indexing="ij")
    top = Surface(knots=(t, t), degrees=(p, p), control_points=np.stack([X, Y, z_top], -1))
    bottom = Surface(knots=(t, t), degrees=(p, p), control_points=np.stack([Y, X, np.zeros_like(X)], -1))
    sides = []
    for row, fix, val, flip in ((z_top[:, 0], 1, 0.0, False), (z_top[:, -1], 1, 1.0, True),
                                (z_top[0, :], 0, 0.0, True), (z_top[-1, :], 0, 1.0, False)):
        cp = np.zeros((n, 2, 3))
        cp[:, :, 1 - fix] = g[:, None]
        cp[:, :, fix] = val
        cp[:, 1, 2] = row
        if flip:
            cp = cp[::-1]
        sides.append(Surface(knots=(t if not flip else 1 - t[::-1], lin), degrees=(p, 1), control_points=cp))
    return MultiPatch(patches=(top, bottom, *sides)), t


def test_enclosed_volume_of_a_curved_box_matches_the_bspline_integral():
    from nurbsfit.spline.multipatch import enclosed_volume

    rng = np.random.default_rng(3)
    p, n = 3, 7
    z = 1.0 + 0.3 * rng.standard_normal((n, n))
    mp, t = _graph_box(z, p, n)
    # oracle: the integral of a B-spline, sum of coefficients times (t_{i+p+1} - t_i) / (p + 1)
    w = (t[p + 1:p + 1 + n] - t[:n]) / (p + 1)
    exact = float(w @ z @ w)
    assert enclosed_volume(mp) == pytest.approx(exact, rel=1e-12)
    # and it is not the midpoint-rule flux: a rational top with weights != 1 still converges
    top = mp.patches[0]
    wts = np.ones((n, n))
    wts[2:5, 2:5] = 1.7
    from nurbsfit.spline import MultiPatch

    rat = MultiPatch(patches=(top.with_weights(wts), *mp.patches[1:]))
    v1, v2 = enclosed_volume(rat, extra_points=2), enclosed_volume(rat, extra_points=8)
    assert abs(v1 - v2) <= 1e-8 * abs(v2)


def test_coarse_closed_mesh_is_fitted_to_its_triangles_and_keeps_its_volume(tmp_path):
    from conftest import data_path
    from nurbsfit.mesh import read_mesh
    from nurbsfit.pipeline.closed import FACET_VOLUME_LIMIT, reconstruct_closed

    mesh = read_mesh(data_path("genus1/torus_oded.stl"))
    run = reconstruct_closed(mesh, tmp_path / "d", formats="json", search=False)
    s = run.summary
    assert s["sampling"]["reason"] == "coarse facets" and s["sampling"]["facet_bulge_rel"] > FACET_VOLUME_LIMIT
    assert s["sampling"]["n_samples"] > s["sampling"]["n_mesh_vertices"]
    assert s["volume"]["error_rel"] < 0.005
    # the fixed fit (knots given) fits the vertices: it follows the torus they lie on, 1.2 % more than the mesh
    fixed = reconstruct_closed(mesh, tmp_path / "f", formats="json", degrees=(3, 3), knots=(6, 6)).summary
    assert fixed["sampling"]["reason"] is None and fixed["volume"]["error_rel"] > 0.01
    # the N/CP >= 8 bound counts the vertices, not the four times as many samples
    assert s["vertices_per_control_point"] >= 8.0
