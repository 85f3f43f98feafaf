"""Stretch reweighting of a face map and the balanced / ray-pole cube layouts (solid.faces)."""

import numpy as np
import pytest


def _bump_disk(n=24, height=3.0):
    """A unit square grid with a tall narrow Gaussian protrusion in the middle (a finger)."""
    from nurbsfit.mesh import TriMesh

    t = np.linspace(0.0, 1.0, n + 1)
    U, V = np.meshgrid(t, t, indexing="ij")
    Z = height * np.exp(-((U - 0.5) ** 2 + (V - 0.5) ** 2) / 0.01)
    X = np.column_stack([U.ravel(), V.ravel(), Z.ravel()])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return TriMesh(X, F, name="bump")


def _area_ratio(q):
    X = np.asarray(q.mesh.vertices)
    F = np.asarray(q.mesh.faces)
    U = np.asarray(q.uv)
    A3 = 0.5 * np.linalg.norm(np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]]), axis=1)
    d1, d2 = U[F[:, 1]] - U[F[:, 0]], U[F[:, 2]] - U[F[:, 0]]
    A2 = 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    return (A2 / np.abs(A2).sum()) / (A3 / A3.sum())


def test_stretch_reweight_spreads_a_crushed_protrusion_and_keeps_the_boundary():
    from nurbsfit.param import parametrize
    from nurbsfit.solid.faces import _stretch_reweight

    q = parametrize(_bump_disk(), method="shape-preserving")
    r0 = _area_ratio(q)
    q2 = _stretch_reweight(q, 10)
    r2 = _area_ratio(q2)
    bnd = np.asarray(q.boundary)
    assert np.array_equal(np.asarray(q2.uv)[bnd], np.asarray(q.uv)[bnd])   # shared-edge parameters unchanged
    sgn = np.sign(np.median(r0))
    assert np.all(sgn * r2 > 0)                                             # no flipped triangle
    assert np.min(sgn * r2) > 3.0 * np.min(sgn * r0)                        # the crushed top gets area back
    assert np.mean(np.abs(np.log(np.abs(r2)))) < 0.7 * np.mean(np.abs(np.log(np.abs(r0))))


def test_crushed_area_share_and_keep_best_rounds():
    """The share of 3-D area under 1/10 of its fair parameter area; keep_best = the best of the rounds
    (here the first round, from the cotangent weights, crushes the finger more: 0.03 -> 0.55 -> 0.23 -> 0.01)."""
    from nurbsfit.param import parametrize
    from nurbsfit.solid.faces import _crushed_area_share, _stretch_reweight

    q = parametrize(_bump_disk(), method="shape-preserving")
    r = _area_ratio(q)
    X, F = np.asarray(q.mesh.vertices), np.asarray(q.mesh.faces)
    A3 = 0.5 * np.linalg.norm(np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]]), axis=1)
    assert np.isclose(_crushed_area_share(q), A3[np.abs(r) < 0.1].sum() / A3.sum())
    assert _crushed_area_share(q) > 0.02                      # the finger: partly crushed (0.032)
    shares = [_crushed_area_share(_stretch_reweight(q, k)) if k else _crushed_area_share(q) for k in range(4)]
    best = _crushed_area_share(_stretch_reweight(q, 3, keep_best=True))
    assert np.isclose(best, min(shares)) and best < shares[0]
    flat = parametrize(_bump_disk(height=0.0), method="shape-preserving")
    assert _crushed_area_share(flat) == 0.0


def test_face_folds_ignores_a_degenerate_corner():
    """A bilinear quad whose corner spans 180°: S_u x S_v = 0 there only (det = u + v), no fold."""
    from types import SimpleNamespace

    from nurbsfit.solid.faces import face_folds
    from nurbsfit.spline import Surface

    t = np.array([0.0, 0, 1, 1])
    cp = np.array([[[0.0, 0, 0], [-1.0, 0, 0]], [[1.0, 0, 0], [1.0, 1, 0]]])   # cp[i][j]: u index i, v index j
    s = Surface(knots=(t, t), degrees=(1, 1), control_points=cp)
    d = s.derivatives(np.array([[0.0, 0.0], [0.5, 0.5]]), order=1)
    n = np.cross(d[:, 1, 0], d[:, 0, 1])
    assert np.allclose(n[0], 0.0) and n[1, 2] > 0             # degenerate at the corner, regular inside
    assert face_folds(SimpleNamespace(patches=(s,)), n=21, orientation=1.0)[0]["n_folded_samples"] == 0


def test_balanced_belt_quarters_have_equal_area():
    from conftest import data_path

    import nurbsfit
    from nurbsfit.solid._cube_layout import cube_labels, require_closed_genus0

    m = require_closed_genus0(nurbsfit.read_mesh(data_path("closed/penguin.stl")))
    x = np.asarray(m.vertices)
    c = x.mean(0)
    E = np.linalg.eigh((x - c).T @ (x - c))[1]
    _, plain = cube_labels(m, axis=E[:, 1], corner_angle=0.0)
    _, bal = cube_labels(m, axis=E[:, 1], corner_angle=0.0, poles="ray", balance=True)
    assert min(plain["face_area_fractions"][2:]) < 0.05          # the angular coordinate's quarters: 2 % .. 49 %
    assert np.allclose(bal["face_area_fractions"][2:], 1.0 / 6.0, atol=0.03)
    with pytest.raises(nurbsfit.errors.InputError):
        cube_labels(m, poles="tips")


def test_convex_caps_end_on_a_more_convex_band_than_fixed_area_caps():
    """The penguin's 1/6 caps end at the neck and the ankles (concave); "convex" caps do not."""
    from conftest import data_path

    import nurbsfit
    from nurbsfit.solid._cube_layout import _face_adjacency, _signed_bending, cube_labels, require_closed_genus0

    m = require_closed_genus0(nurbsfit.read_mesh(data_path("closed/penguin.stl")))
    x, f = np.asarray(m.vertices), np.asarray(m.faces)
    fa, fb, va, vb = _face_adjacency(f)
    w = np.linalg.norm(x[va] - x[vb], axis=1) * _signed_bending(x, f, fa, fb, va, vb)
    c = x.mean(0)
    E = np.linalg.eigh((x - c).T @ (x - c))[1]

    def rim_bending(cf):
        lab, info = cube_labels(m, axis=E[:, 2], corner_angle=0.0, cap_fraction=cf)
        out = []
        for k in (0, 1):
            rim = (lab[fa] == k) != (lab[fb] == k)
            out.append(w[rim].sum() / np.linalg.norm(x[va] - x[vb], axis=1)[rim].sum())
        return np.array(out), info

    fixed, _ = rim_bending(1.0 / 6.0)
    convex, info = rim_bending("convex")
    assert all(0.06 <= fr <= 0.30 for fr in info["cap_fractions"])
    assert fixed.min() < -0.05          # a 1/6 cap ends at a concave groove (measured: -0.11 rad mean bending)
    assert convex.min() > 0.1           # both "convex" rims bend outward (measured: 0.16, 0.16)


def _flippered_ellipsoid(angle_deg=45.0):
    """An upright ellipsoid (long axis z) with a flipper-like bump on its side at ``angle_deg``.

    The bump's base is a concave groove; at 45 deg it sits on a diagonal of the cross-section,
    where the quarter cuts of the belt put a vertical cube edge.
    """
    from test_solid_faces import icosphere

    from nurbsfit.mesh import TriMesh

    v, f = icosphere(4)
    th = np.arctan2(v[:, 1], v[:, 0])
    dth = np.angle(np.exp(1j * (th - np.radians(angle_deg))))
    bump = 0.6 * np.exp(-(dth / 0.3) ** 2 - (v[:, 2] / 0.35) ** 2)
    return TriMesh(v * (1.0 + bump)[:, None] * np.array([1.0, 0.8, 2.0]), f, name="flippered")


def test_dihedral_cuts_move_the_vertical_edges_off_a_protrusion():
    """Quarter cuts run through the flipper's groove (a reflex edge predicted); "dihedral" cuts do not."""
    from nurbsfit.solid._cube_layout import cube_labels, layout_bends, require_closed_genus0

    m = require_closed_genus0(_flippered_ellipsoid(45.0))
    lab_q, info_q = cube_labels(m, axis=[0.0, 0.0, 1.0], corner_angle=0.0)
    lab_d, info_d = cube_labels(m, axis=[0.0, 0.0, 1.0], corner_angle=0.0, cuts="dihedral")
    bq, bd = layout_bends(m, lab_q), layout_bends(m, lab_d)
    side_pairs = [k for k in bd if k != "min" and min(k) >= 2]
    assert len(side_pairs) == 4                                   # still four vertical edges
    assert bq["min"] < -5.0                                       # measured: -9.3 deg (a quarter cut on the groove)
    assert bd["min"] > 0.0                                        # measured: 3.5 deg, every side convex
    assert min(bd[k] for k in side_pairs) > max(min(bq[k] for k in side_pairs), 0.0)
    gaps = np.diff(np.r_[info_d["cuts"], info_d["cuts"][0] + 1.0])
    assert np.all((gaps >= 0.15 - 1e-9) & (gaps <= 0.40 + 1e-9))  # no sliver and no half-belt face
    assert np.allclose(info_q["cuts"], [0.0, 0.25, 0.5, 0.75])


def test_predicted_bend_signs_on_a_box_edge_and_a_groove():
    """A cube's edge bends by +90 deg; the inside corner of an L-shaped prism by -90 deg."""
    from nurbsfit.solid._cube_layout import _face_adjacency, predicted_bends

    # a unit cube, two triangles per face, split into the top face (side 0) and the +x face (side 1)
    x = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    f = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5],
                  [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]], np.int64)
    fa, fb, _, _ = _face_adjacency(f)
    side = np.full(len(f), -1)
    side[[2, 3]] = 0                       # z = 1
    side[[6, 7]] = 1                       # x = 1
    bends, on = predicted_bends(x, f, side, fa, fb, radius=1.0)
    assert on.size == 1 and np.isclose(bends[0], 90.0)
    # the same two faces seen from inside (normals flipped): a groove
    bends_in, _ = predicted_bends(x, f[:, ::-1], side, *_face_adjacency(f[:, ::-1])[:2], radius=1.0)
    assert np.isclose(bends_in[0], -90.0)


def test_crushed_fraction_of_the_penguin_face_maps_and_after_reweighting():
    """The penguin's face maps crush its protrusions (what switches on the automatic reweighting)."""
    from conftest import data_path

    import nurbsfit
    from nurbsfit.fit.multipatch import parametrize_patches
    from nurbsfit.solid._cube_layout import require_closed_genus0
    from nurbsfit.solid.faces import _CRUSHED_LIMIT, _crushed_fraction, _make_layout, _stretch_reweight

    m = require_closed_genus0(nurbsfit.read_mesh(data_path("closed/penguin.stl")))
    lay = _make_layout(m, 0, 30.0, 0.125, 1.0 / 6.0)
    params, _ = parametrize_patches(lay["parts"], lay["layout"], method="shape-preserving")
    c0 = max(_crushed_fraction(q) for q in params)
    c1 = max(_crushed_fraction(_stretch_reweight(q, 20)) for q in params)
    assert c0 > 4 * _CRUSHED_LIMIT      # measured 0.47: most of a face's triangles get ~no parameter area
    assert c1 < 0.5 * c0


def test_face_folds_finds_a_fold_and_not_a_tight_regular_turn():
    """x = (u - 1/2)^2 folds along u = 1/2 (S_u x S_v changes sign); a half-turn bend does not fold."""
    from types import SimpleNamespace

    from nurbsfit.solid.faces import face_folds
    from nurbsfit.spline import Surface

    tu, tv = np.array([0.0, 0, 0, 1, 1, 1]), np.array([0.0, 0, 1, 1])

    def surf(xs, zs):
        cp = np.array([[[x, v, z] for v in (0.0, 1.0)] for x, z in zip(xs, zs)], float)
        return Surface(knots=(tu, tv), degrees=(2, 1), control_points=cp)

    folded = surf([0.25, -0.25, 0.25], [0.0, 0.0, 0.0])      # x(u) = (u - 1/2)^2, back and forth
    bent = surf([0.0, 0.5, 0.0], [0.0, 0.5, 1.0])            # a parabola turning by ~180 deg
    res = face_folds(SimpleNamespace(patches=(folded, bent)), n=41, orientation=1.0)
    assert res[0]["n_folded_samples"] >= 41                   # the sample column on u = 1/2 (at least)
    assert abs(res[0]["at"][0] - 0.0) < 0.01                  # ... at x = (1/2 - 1/2)^2 = 0
    assert res[1]["n_folded_samples"] == 0 and res[1]["at"] is None


def test_mesh_solid_retries_other_initialisations_when_the_first_stalls(tmp_path, monkeypatch):
    """Faces without a reflex edge or a fold: a failed initialisation is followed by the others."""
    import dataclasses

    from test_solid_faces import ellipsoid_mesh

    import nurbsfit.solid
    from nurbsfit.mesh import write_mesh
    from nurbsfit.pipeline.solid import _INIT_FALLBACK, solid_from_mesh

    path = write_mesh(ellipsoid_mesh(3), tmp_path / "ell.stl")
    real = nurbsfit.solid.build_solid
    calls = []

    def stalls_unless_coons(faces, **kw):          # as the penguin's elasticity / Poisson inits stall
        calls.append(kw.get("init", "elasticity"))
        r = real(faces, **dict(kw, improve=False))
        if kw.get("init", "elasticity") != "coons":
            r = dataclasses.replace(r, success=False, valid=None, improved=None)
        return r

    monkeypatch.setattr(nurbsfit.solid, "build_solid", stalls_unless_coons)
    res, fit, written = solid_from_mesh(path, tmp_path / "out", knots=3, improve=False)
    assert fit.summary()["max_edge_dihedral_deg"] < 180.0 and fit.info["n_folded_samples"] == 0
    order = [i for i in _INIT_FALLBACK if i != "elasticity"]
    assert calls == ["elasticity"] + order[:order.index("coons") + 1]
    last = res.summary["init_fallback"][-1]
    assert res.success and last["init"] == "coons" and last["success"] is True
    assert (tmp_path / "out" / "volume.json").exists()
    calls.clear()
    res2, _, _ = solid_from_mesh(path, tmp_path / "out2", knots=3, fallback=False, improve=False)
    assert calls == ["elasticity"] and not res2.success and "init_fallback" not in res2.summary
