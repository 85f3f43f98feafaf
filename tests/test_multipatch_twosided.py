"""The two-sided fit of a poly-NURBS (nurbsfit.fit.multipatch_twosided): nearest mesh points and the pull."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest


def test_mesh_closest_points_match_a_brute_force_over_all_triangles():
    trimesh = pytest.importorskip("trimesh")
    from nurbsfit.fit.multipatch_twosided import mesh_closest_points

    s = trimesh.creation.icosphere(subdivisions=2)
    X = np.asarray(s.vertices) * np.array([1.0, 0.6, 0.4])
    F = np.asarray(s.faces)
    rng = np.random.default_rng(3)
    Q = rng.normal(size=(200, 3)) * 0.5
    d, near = mesh_closest_points(X, F, Q)
    # the oracle: trimesh's closest point on every triangle, the nearest taken
    T = X[F]
    c = trimesh.triangles.closest_point(np.tile(T, (len(Q), 1, 1)), np.repeat(Q, len(T), axis=0))
    best = np.linalg.norm(c - np.repeat(Q, len(T), axis=0), axis=1).reshape(len(Q), len(T)).min(axis=1)
    assert np.allclose(d, best, atol=1e-12)
    assert np.allclose(np.linalg.norm(near - Q, axis=1), d, atol=1e-12)


@pytest.fixture(scope="module")
def strip_case():
    """A six-patch C1 fit of an ellipsoid whose patch 0 has no points in a strip beside its seam u = 0.

    The interior points of patch 0 with u < 0.45 are left out (the correction's drift away from a
    seam, issue 12): that strip is then held by the smoothing and the seam alone and stands off the mesh.
    """
    from test_closed import _cube_sphere_labels, _ellipsoid

    from nurbsfit.fit.multipatch import fit_multipatch, fit_patches, split_by_labels

    mesh, sphere = _ellipsoid(4)
    pm = split_by_labels(mesh, _cube_sphere_labels(sphere))
    kw = dict(degrees=(3, 3), knots=(6, 6), continuity="C1", smoothing=1e-6)
    res = fit_patches(pm, distances="union", **kw)
    kw["interfaces"] = res.layout.interfaces
    pts = [np.asarray(p.mesh.vertices, float) for p in res.params]
    uvs = [np.clip(np.asarray(p.uv, float), 0.0, 1.0) for p in res.params]
    U = uvs[0]
    inner = np.all((U > 1e-12) & (U < 1 - 1e-12), axis=1) & (U[:, 0] < 0.45)
    pts[0], uvs[0] = pts[0][~inner], U[~inner]
    fit = fit_multipatch(pts, uvs, **kw)
    return SimpleNamespace(mesh=mesh, res=res, pts=pts, uvs=uvs, fit=fit, kw=kw)


def test_two_sided_refit_pulls_a_data_free_strip_onto_the_mesh_and_keeps_the_seams(strip_case):
    from nurbsfit.fit.multipatch import seam_defects
    from nurbsfit.fit.multipatch_twosided import surface_to_mesh, two_sided_refit

    c = strip_case
    X, F = np.asarray(c.mesh.vertices), np.asarray(c.mesh.faces)
    diag = float(np.linalg.norm(X.max(0) - X.min(0)))
    before = [float(d.max()) / diag for d in surface_to_mesh(c.fit.multipatch, X, F)]
    from nurbsfit.fit.multipatch import union_distances

    def measure(f):
        return union_distances(f.multipatch, c.pts, c.uvs, interfaces=c.kw["interfaces"])[0]

    # the default guard: no round that raises the points' largest distance (here the first does, by 6 %)
    fit, extra, hist = two_sided_refit(c.fit, c.pts, c.uvs, X, F, **c.kw, measure=measure)
    assert np.concatenate(measure(fit)).max() <= np.concatenate(measure(c.fit)).max() * (1 + 1e-12)
    fit, extra, hist = two_sided_refit(c.fit, c.pts, c.uvs, X, F, **c.kw, measure=measure, max_tol=None)
    after = [float(d.max()) / diag for d in surface_to_mesh(fit.multipatch, X, F)]
    # the strip of patch 0 bulged off the mesh; the pull brings it to a fraction of that
    assert before[0] == max(before) and before[0] > 5 * max(before[1:])
    assert after[0] < 0.75 * before[0]
    # the returned round is the one nearest the mesh, its figure in the history
    assert hist[hist[-1]["best"]]["max"] / diag == pytest.approx(max(after), rel=1e-9)
    # and its samples' distances, which the closed pipeline reports instead of sampling again: the same
    again = surface_to_mesh(fit.multipatch, X, F, samples=hist[-1]["samples"])
    assert all(np.array_equal(a, b) for a, b in zip(hist[-1]["sample_distances"], again))
    assert max(after) <= max(before)
    # the added points are mesh points in patch 0's strip (most of them) at the samples' parameters
    assert len(extra[0]["points"]) > 0 and np.mean(extra[0]["uv"][:, 0] < 0.45) > 0.9
    assert np.all(extra[0]["weights"] > 0)
    # the points' own residuals at their parameters do not get worse by much
    r0 = np.concatenate([np.linalg.norm(s.evaluate(u) - p, axis=1)
                         for s, p, u in zip(c.fit.multipatch.patches, c.pts, c.uvs)])
    r1 = np.concatenate([np.linalg.norm(s.evaluate(u) - p, axis=1)
                         for s, p, u in zip(fit.multipatch.patches, c.pts, c.uvs)])
    assert np.sqrt(np.mean(r1 ** 2)) < 1.1 * np.sqrt(np.mean(r0 ** 2))
    # the same constrained solve: seams exact and C1
    seams = seam_defects(fit.multipatch, c.kw["interfaces"])
    assert max(s["max_gap"] for s in seams) <= 1e-12 * diag
    assert max(s["max_normal_angle_deg"] for s in seams if np.isfinite(s["max_normal_angle_deg"])) < 1e-3


def test_two_sided_refit_leaves_a_surface_on_the_mesh_alone(strip_case):
    """No sample farther than the floor: no round, the input fit returned."""
    from nurbsfit.fit.multipatch_twosided import two_sided_refit

    c = strip_case
    X, F = np.asarray(c.mesh.vertices), np.asarray(c.mesh.faces)
    fit, extra, hist = two_sided_refit(c.fit, c.pts, c.uvs, X, F, floor=1e6, **c.kw)
    assert fit is c.fit and hist[0]["marked"] == 0 and hist[-1]["best"] == 0
    assert all(len(e["points"]) == 0 for e in extra)


def test_two_sided_refit_refuses_bad_options(strip_case):
    from nurbsfit.errors import InputError
    from nurbsfit.fit.multipatch_twosided import two_sided_refit

    c = strip_case
    X, F = np.asarray(c.mesh.vertices), np.asarray(c.mesh.faces)
    with pytest.raises(InputError, match="growth"):
        two_sided_refit(c.fit, c.pts, c.uvs, X, F, growth=0.5, **c.kw)
    with pytest.raises(InputError, match="rounds"):
        two_sided_refit(c.fit, c.pts, c.uvs, X, F, rounds=-1, **c.kw)


def test_a_refused_round_is_retried_once_at_half_weight(strip_case):
    """Here the first round raises the points' largest distance (refused by the default max guard); it is
    refitted once with its added points at half their weights, and that retry is measured as a round of its
    own; whatever is kept still meets the guard."""
    from nurbsfit.fit.multipatch import union_distances
    from nurbsfit.fit.multipatch_twosided import two_sided_refit

    c = strip_case
    X, F = np.asarray(c.mesh.vertices), np.asarray(c.mesh.faces)

    def measure(f):
        return union_distances(f.multipatch, c.pts, c.uvs, interfaces=c.kw["interfaces"])[0]

    fit, extra, hist = two_sided_refit(c.fit, c.pts, c.uvs, X, F, **c.kw, measure=measure)
    rounds = hist[:-1]
    refused = [i for i, h in enumerate(rounds) if h.get("retried_at_half_weight")]
    assert len(refused) == 1
    i = refused[0]
    assert rounds[i]["max_residual"] > rounds[0]["max_residual"]          # the refused round broke the guard
    assert len(rounds) > i + 1                                            # and the retry was measured
    assert np.concatenate(measure(fit)).max() <= np.concatenate(measure(c.fit)).max() * (1 + 1e-12)
