"""The faces of a solid do not depend on the mesh's density (issue 13, dense closed scans).

A midpoint-subdivided mesh (:func:`nurbsfit.solid.faces.midpoint_subdivide`) is the same surface
with four times the vertices; the face fit of it must match the original's.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from nurbsfit.mesh import TriMesh

from test_solid_faces import AXES, icosphere


def bumpy_ellipsoid(seed: int, level: int = 3) -> TriMesh:
    """An ellipsoid with three smooth random bumps (a closed genus-0 mesh, 642 vertices at level 3)."""
    rng = np.random.default_rng(seed)
    v, f = icosphere(level)
    r = np.ones(len(v))
    for _ in range(3):
        c = rng.normal(size=3)
        c /= np.linalg.norm(c)
        r += rng.uniform(0.05, 0.12) * np.exp(-np.sum((v - c) ** 2, axis=1) / 0.3)
    return TriMesh(v * r[:, None] * AXES, f, name=f"bumpy{seed}")


def _fit(mesh, **kw):
    from nurbsfit.solid.faces import fit_box_faces

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_box_faces(mesh, knots=4, axis=0, corner_angle=30.0, phase=0.125, min_vertices=0, anisotropic=False,
                             **kw)


def _face_gap(a, b, n: int = 40, dense: int = 240) -> float:
    """Largest distance between the two fits' faces (either way, sampled), relative to the diagonal.

    ``n x n`` samples per face of one fit against the nearest of ``dense x dense`` samples per face
    of the other (a sampling error under 0.1 % of the diagonal here): the faces as point sets, so a
    face numbered or parametrized the other way round is still the same face.
    """
    from scipy.spatial import cKDTree

    def samples(fit, k):
        t = np.linspace(0.0, 1.0, k)
        U, V = np.meshgrid(t, t, indexing="ij")
        uv = np.column_stack([U.ravel(), V.ravel()])
        return np.concatenate([s.evaluate(uv) for s in fit.multipatch.patches])

    d = np.concatenate([cKDTree(samples(b, dense)).query(samples(a, n))[0],
                        cKDTree(samples(a, dense)).query(samples(b, n))[0]])
    return float(d.max()) / a.total_metrics["bbox_diagonal"]


@pytest.mark.parametrize("seed", [0, 1])
def test_subdivided_mesh_gives_the_same_faces(seed):
    from nurbsfit.solid.faces import _data_scale, midpoint_subdivide

    m0 = bumpy_ellipsoid(seed)
    m1 = midpoint_subdivide(m0)
    cap = m0.n_vertices
    assert _data_scale(m1.n_vertices, cap) == pytest.approx(cap / m1.n_vertices)
    fits = {}
    for smoothing in ("paper", 0.01):
        f0 = _fit(m0, smoothing=smoothing, max_data_points=cap)
        f1 = fits[smoothing] = _fit(m1, smoothing=smoothing, max_data_points=cap)
        # the same surface: the same faces up to the layout's staircase along the cube edges
        assert _face_gap(f0, f1) < 0.01
        r0, r1 = f0.total_metrics["rms_distance_rel"], f1.total_metrics["rms_distance_rel"]
        assert abs(r1 - r0) <= 0.15 * r0 + 2e-4
        assert f1.total_metrics["max_distance_rel"] <= 1.3 * f0.total_metrics["max_distance_rel"] + 1e-3
        assert (f0.summary()["max_edge_dihedral_deg"] < 180.0) == (f1.summary()["max_edge_dihedral_deg"] < 180.0)
        # every mesh point measured (the deviation is of the dense mesh, not of a subsample)
        assert f1.total_metrics["n_points"] >= m1.n_vertices
    # the cap is what makes a numeric weight density-independent: without it the dense mesh's data
    # term weighs 4x, its faces follow the data closer (measured: about half the original's RMS
    # deviation) and the same weight no longer means the same smoothing
    r0 = _fit(m0, smoothing=0.01, max_data_points=cap).total_metrics["rms_distance_rel"]
    r_cap = fits[0.01].total_metrics["rms_distance_rel"]
    r_free = _fit(m1, smoothing=0.01, max_data_points=0).total_metrics["rms_distance_rel"]
    assert r_free < 0.7 * r0
    assert abs(r_cap - r0) < 0.5 * abs(r_free - r0)


def test_data_scale_is_one_up_to_the_cap():
    from nurbsfit.solid.faces import MAX_DATA_POINTS, _data_scale

    assert _data_scale(MAX_DATA_POINTS) == 1.0
    assert _data_scale(10156) == 1.0          # the femur, the densest shared mesh: unchanged
    assert _data_scale(4 * MAX_DATA_POINTS) == pytest.approx(0.25)
    assert _data_scale(10 ** 6, 0) == 1.0


def test_cached_caps_and_belt_give_the_same_labels():
    """cube_labels keeps the caps and belt per axis (its layouts differ in the corner turn and the
    phase only): the labels with the cache are those made from scratch."""
    from nurbsfit.solid import _cube_layout as cl

    m = cl.require_closed_genus0(bumpy_ellipsoid(2))
    cl._BELT_CACHE.clear()
    cached = [cl.cube_labels(m, corner_angle=ca, phase=ph)[0] for ca, ph in ((30.0, 0.125), (0.0, 0.0), (30.0, 0.0))]
    assert len(cl._BELT_CACHE) == 1
    for (ca, ph), lab in zip(((30.0, 0.125), (0.0, 0.0), (30.0, 0.0)), cached):
        cl._BELT_CACHE.clear()
        assert np.array_equal(cl.cube_labels(m, corner_angle=ca, phase=ph)[0], lab)
    assert not np.array_equal(cached[0], cached[1])   # the settings do change the layout
