"""Poly-NURBS fitting of disk patches (paper 1 §4): layout, C0/C1 elimination, Eq. 40."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from nurbsfit.errors import InputError, MeshTopologyError
from nurbsfit.examples.surfaces import grid_triangles, hemisphere_surface, saddle_surface
from nurbsfit.fit.multipatch import (
    continuity_map,
    count_design_variables,
    count_independent_design_variables,
    find_layout,
    fit_multipatch,
    fit_patches,
    seam_defects,
    side_indices,
    split_by_labels,
)
from nurbsfit.fit.lsq import energy_matrix, resolve_knots
from nurbsfit.mesh import TriMesh
from nurbsfit.spline import surface_design_matrix


def grid_patches(surface, n_cells=(2, 2), n=9, *, seed=0, jitter=0.0):
    """A surface over the unit square split into a grid of disk patches sharing seam nodes.

    Each patch has ``n x n`` nodes; neighbouring patches share their seam row of nodes.
    Interior nodes may be jittered (seeded) so that the maps are not trivial.
    """
    cu, cv = n_cells
    N_u, N_v = cu * (n - 1) + 1, cv * (n - 1) + 1
    u, v = np.meshgrid(np.linspace(0, 1, N_u), np.linspace(0, 1, N_v), indexing="ij")
    uv = np.stack([u, v], axis=-1)
    if jitter:
        rng = np.random.default_rng(seed)
        h = 1.0 / (N_u - 1)
        inner = np.ones((N_u, N_v), bool)
        inner[:: n - 1, :] = False
        inner[:, :: n - 1] = False
        uv[inner] += rng.uniform(-jitter * h, jitter * h, size=(int(inner.sum()), 2))
    X = surface(uv.reshape(-1, 2)).reshape(N_u, N_v, 3)
    tri = grid_triangles(n, n)
    out = []
    for a in range(cu):
        for b in range(cv):
            P = X[a * (n - 1): (a + 1) * (n - 1) + 1, b * (n - 1): (b + 1) * (n - 1) + 1].reshape(-1, 3)
            out.append(TriMesh(P, tri, name=f"patch({a},{b})"))
    return out


@pytest.fixture(scope="module")
def saddle4():
    return grid_patches(saddle_surface, (2, 2), 9, jitter=0.15)


# --------------------------------------------------------------------------- layout

def test_layout_of_a_2x2_grid(saddle4):
    lay = find_layout(saddle4)
    assert lay.n_patches == 4
    assert len(lay.interfaces) == 4          # four seams, each one side of two patches
    assert len(lay.free_sides) == 8
    # corners of adjacent patches coincide: the ends of every shared side are the same points
    for itf in lay.interfaces:
        i, j = itf["patches"]
        ki, kj = itf["edges"]
        ci = saddle4[i].vertices[lay.corners[i][[ki, (ki + 1) % 4]]]
        cj = saddle4[j].vertices[lay.corners[j][[kj, (kj + 1) % 4]]]
        assert np.allclose(ci, cj[::-1], atol=1e-12) if not itf["flip"] else np.allclose(ci, cj, atol=1e-12)
    # the centre (0, 0, 0) of the saddle is a corner of all four patches
    centre = [np.min(np.linalg.norm(m.vertices[lay.corners[i]], axis=1)) for i, m in enumerate(saddle4)]
    assert np.max(centre) < 1e-12
    # M_conn: nonzero exactly for the 4 neighbouring pairs (grid neighbours), values are side ids 1..4
    nz = {(int(a), int(b)) for a, b in zip(*np.nonzero(lay.m_conn))}
    assert nz == {(0, 1), (1, 0), (0, 2), (2, 0), (1, 3), (3, 1), (2, 3), (3, 2)}
    assert set(lay.m_conn[lay.m_conn > 0].tolist()) <= {1, 2, 3, 4}


def test_seam_parameters_are_identical_on_both_sides(saddle4):
    res = fit_patches(saddle4, degrees=(2, 2), knots=(2, 2))
    lay = res.layout
    assert res.info["seams_matched"] == 4
    for itf in lay.interfaces:
        i, j = itf["patches"]
        gi, gj = lay.gids[i], lay.gids[j]
        common = np.intersect1d(gi[gi >= 0], gj[gj >= 0])
        ai = {g: k for k, g in enumerate(gi) if g >= 0}
        aj = {g: k for k, g in enumerate(gj) if g >= 0}
        ki, kj = itf["edges"]
        along_i = np.array([res.params[i].uv[ai[g], 0 if ki in (0, 2) else 1] for g in common])
        along_j = np.array([res.params[j].uv[aj[g], 0 if kj in (0, 2) else 1] for g in common])
        want = 1.0 - along_i if itf["flip"] else along_i
        assert len(common) == 9 and np.array_equal(along_j, want)
        # and they are the chord-length parameters of the seam (paper 1 Eq. 9)
        order = np.argsort(along_i)
        P = saddle4[i].vertices[[ai[g] for g in common]][order]
        chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
        assert np.allclose(along_i[order], chord / chord[-1], rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- continuity

@pytest.mark.parametrize("cells", [(2, 1), (2, 2)])
def test_c0_fit_has_no_seam_gap(cells):
    meshes = grid_patches(hemisphere_surface, cells, 9, jitter=0.1)
    res = fit_patches(meshes, degrees=(3, 3), knots=(3, 3), continuity="C0", samples=301)
    assert len(res.seams) == {(2, 1): 1, (2, 2): 4}[cells]
    for s in res.seams:
        assert s["max_gap"] <= 1e-12
    # constraints can only raise the objective: C1 >= C0 >= the patches fitted separately
    pts = [np.asarray(p.mesh.vertices) for p in res.params]
    uvs = [np.asarray(p.uv) for p in res.params]
    lay = res.layout
    c1 = fit_multipatch(pts, uvs, degrees=(3, 3), knots=(3, 3), interfaces=lay.interfaces, continuity="C1")
    free = fit_multipatch(pts, uvs, degrees=(3, 3), knots=(3, 3), interfaces=(), continuity="C0")
    obj = [_objective(f, pts, uvs) for f in (free, res.fit, c1)]
    assert obj[0] <= obj[1] * (1 + 1e-12) and obj[1] <= obj[2] * (1 + 1e-12)
    assert obj[0] < obj[1] < obj[2]
    # independent control points = all minus the slave copies (C0: one side per seam, corners once)
    n_all = res.fit.n_all
    nu = 3 + 3 + 1
    if cells == (2, 1):
        assert res.fit.n_free == n_all - nu
    else:
        # 4 seams of nu points; the centre point is shared by 4 patches (3 slaves, not 4)
        assert res.fit.n_free == n_all - 4 * nu + 1


def _objective(fit, pts, uvs):
    """Paper 1 Eq. 20 summed over the patches: data term + lambda_i * thin-plate energy."""
    tot = 0.0
    for s, P, U, lam in zip(fit.multipatch.patches, pts, uvs, fit.lambdas):
        X = np.asarray(s.control_points).reshape(-1, 3)
        D = surface_design_matrix(s.knots, s.degrees, U)
        E = energy_matrix(s.knots, s.degrees)
        tot += float(((D @ X - P) ** 2).sum() + lam * np.einsum("ij,ij->", X, E @ X))
    return tot


def test_c1_fit_has_collinear_rows_and_matching_derivatives(saddle4):
    res = fit_patches(saddle4, degrees=(3, 3), knots=(3, 3), continuity="C1")
    cps = [np.asarray(s.control_points).reshape(-1, 3) for s in res.multipatch.patches]
    shape = res.multipatch.patches[0].control_points.shape[:2]
    for itf in res.layout.interfaces:
        i, j = itf["patches"]
        bi, ii = side_indices(shape, itf["edges"][0])
        bj, ij = side_indices(shape, itf["edges"][1])
        if itf["flip"]:
            bj, ij = bj[::-1], ij[::-1]
        assert np.abs(cps[i][bi] - cps[j][bj]).max() <= 1e-12
        # Eq. 39: s_1 = 2 b - m_1 (equal knots), i.e. the three rows are collinear with equal steps
        assert np.abs(cps[j][ij] - (2 * cps[i][bi] - cps[i][ii])).max() <= 1e-10
    for s in res.seams:
        assert s["max_gap"] <= 1e-12
        assert s["max_cross_derivative_mismatch"] <= 1e-10
        assert s["max_normal_angle_deg"] <= 1e-8


def test_c1_cross_derivatives_match_with_different_cross_knots():
    """rho = c_m / c_s generalises Eq. 39 to unequal end spans across the seam."""
    meshes = grid_patches(saddle_surface, (2, 1), 9, jitter=0.1)
    lay = find_layout(meshes)
    res = fit_patches(meshes, degrees=(3, 3), knots=(3, 3))
    pts = [np.asarray(p.mesh.vertices) for p in res.params]
    uvs = [np.asarray(p.uv) for p in res.params]
    # patch 0 gets 2 cross knots, patch 1 gets 5: the along-seam direction keeps 3
    itf = lay.interfaces[0]
    along0, along1 = itf["edges"][0] % 2, itf["edges"][1] % 2      # 0: along u (sides v0/v1), 1: along v
    k0 = [3, 3]
    k1 = [3, 3]
    k0[1 - along0] = 2
    k1[1 - along1] = 5
    fit = fit_multipatch(pts, uvs, degrees=(3, 3), knots=[tuple(k0), tuple(k1)], interfaces=lay.interfaces,
                         continuity="C1")
    s = seam_defects(fit.multipatch, lay.interfaces)[0]
    assert s["max_gap"] <= 1e-12
    assert s["max_cross_derivative_mismatch"] <= 1e-10


def _dense_oracle(points, uvs, degrees, knots, C, lams):
    """Null-space solution of the constrained smoothed least squares, dense numpy."""
    Hs, Rs = [], []
    for P, U, lam in zip(points, uvs, lams):
        kn = resolve_knots(knots, degrees)
        D = surface_design_matrix(kn, degrees, U).toarray()
        E = energy_matrix(kn, degrees).toarray()
        Hs.append(D.T @ D + lam * E)
        Rs.append(D.T @ P)
    H = scipy.linalg.block_diag(*Hs)
    R = np.vstack(Rs)
    Z = scipy.linalg.null_space(C.toarray())
    y = np.linalg.lstsq(Z.T @ H @ Z, Z.T @ R, rcond=None)[0]
    return Z @ y


@pytest.mark.parametrize("continuity", ["C0", "C1"])
@pytest.mark.parametrize("smoothing", ["paper", 0.0])
def test_constrained_solution_equals_dense_oracle(saddle4, continuity, smoothing):
    lay = find_layout(saddle4)
    res = fit_patches(saddle4, degrees=(2, 3), knots=(2, 2), continuity=continuity, smoothing=smoothing)
    pts = [np.asarray(p.mesh.vertices) for p in res.params]
    uvs = [np.asarray(p.uv) for p in res.params]
    x = np.vstack([np.asarray(s.control_points).reshape(-1, 3) for s in res.multipatch.patches])
    C = res.fit.cmap.constraints
    assert np.abs(C @ x).max() <= 1e-12
    ref = _dense_oracle(pts, uvs, (2, 3), (2, 2), C, res.fit.lambdas)
    assert np.linalg.norm(x - ref) <= 1e-9 * np.linalg.norm(ref)
    del lay


def test_kkt_oracle_c0_two_patches():
    """The KKT formulation (Lagrange multipliers) gives the same control points."""
    meshes = grid_patches(hemisphere_surface, (2, 1), 7, jitter=0.1)
    res = fit_patches(meshes, degrees=(3, 2), knots=(1, 2), continuity="C0", smoothing=1e-3)
    pts = [np.asarray(p.mesh.vertices) for p in res.params]
    uvs = [np.asarray(p.uv) for p in res.params]
    Hs, Rs = [], []
    for P, U in zip(pts, uvs):
        kn = resolve_knots((1, 2), (3, 2))
        D = surface_design_matrix(kn, (3, 2), U).toarray()
        Hs.append(D.T @ D + 1e-3 * energy_matrix(kn, (3, 2)).toarray())
        Rs.append(D.T @ P)
    H = scipy.linalg.block_diag(*Hs)
    C = res.fit.cmap.constraints.toarray()
    K = np.block([[H, C.T], [C, np.zeros((len(C), len(C)))]])
    sol = np.linalg.lstsq(K, np.vstack([np.vstack(Rs), np.zeros((len(C), 3))]), rcond=None)[0][: H.shape[0]]
    x = np.vstack([np.asarray(s.control_points).reshape(-1, 3) for s in res.multipatch.patches])
    assert np.linalg.norm(x - sol) <= 1e-9 * np.linalg.norm(sol)


def test_continuity_map_rejects_incompatible_knots():
    itf = [{"patches": [0, 1], "edges": [1, 3], "flip": False}]
    kn = [resolve_knots((2, 3), (3, 3)), resolve_knots((2, 4), (3, 3))]
    with pytest.raises(InputError, match="same degree and knot vector along the shared side"):
        continuity_map([(6, 7), (6, 8)], [(3, 3), (3, 3)], kn, itf)
    with pytest.raises(InputError, match="continuity must be 'C0' or 'C1'"):
        continuity_map([(6, 7), (6, 7)], [(3, 3), (3, 3)], kn[:1] * 2, itf, continuity="G1")


def test_multipatch_output_has_interfaces(saddle4):
    res = fit_patches(saddle4, degrees=(2, 2), knots=(1, 1), continuity="C1")
    d = res.multipatch.to_dict()
    assert d["kind"] == "multipatch" and len(d["interfaces"]) == 4 and len(d["boundaries"]) == 8
    assert all(i["continuity"] == "C1" for i in d["interfaces"])
    # the interface orientation matches the geometry: match_interfaces (io) finds the same pairs
    from nurbsfit.io import match_interfaces

    found = match_interfaces(res.multipatch, tol=1e-8)

    def key(i):
        return (tuple(i["patches"]), tuple(i["sides"]))

    theirs = {key(i): (list(i["orientation"]), [bool(f) for f in i["flip"]]) for i in found.interfaces}
    ours = {key(i): (list(i["orientation"]), list(i["flip"])) for i in d["interfaces"]}
    assert theirs == ours


# --------------------------------------------------------------------------- Eq. 40

def _strip_coupling(n_p, cycle=False):
    """Patches side by side in u: v directions coupled along the shared sides u1|u0."""
    M = np.zeros((2 * n_p, 2 * n_p), np.int64)
    for i in range(n_p - 1 + int(cycle)):
        a, b = n_p + i, n_p + (i + 1) % n_p
        M[a, b] = M[b, a] = 1
    return M


def test_eq40_count_on_a_strip_of_three_patches():
    # by hand: p1, r1 of each patch (6 integers) + one shared (p2, r2) (2), knot values
    # r1 of each patch plus the shared r2
    r1, r2 = (2, 5, 3), 4
    M = _strip_coupling(3)
    r = np.array([*r1, r2, r2, r2])
    want = 6 + 2 + sum(r1) + r2
    assert count_design_variables(M, r) == want
    assert count_independent_design_variables(M, r) == want


def test_eq40_count_on_the_2x2_grid_layout(saddle4):
    lay = find_layout(saddle4)
    M = lay.direction_coupling()
    assert np.array_equal(M, M.T) and M.sum() == 8        # 4 seams, each couples two directions
    r = np.array([3, 3, 3, 3, 2, 2, 2, 2]) if _u_coupled_with_u(M, 4) else np.full(8, 3)
    # 4 classes of 2 coupled directions: 4 * (2 integers) + one r per class
    n_classes = 4
    want = 2 * n_classes + sum(int(r[np.flatnonzero(M[k])[0]]) for k in range(8) if k < np.flatnonzero(M[k])[0])
    assert count_independent_design_variables(M, r) == want
    assert count_design_variables(M, r) == want


def _u_coupled_with_u(M, n_p):
    return not M[:n_p, n_p:].any()


def test_eq40_overcounts_couplings_around_a_cycle():
    # four patches around a tube: the v directions form one class of four linked in a cycle;
    # Eq. 40 subtracts four couplings where three are independent
    M = _strip_coupling(4, cycle=True)
    r = np.array([1, 2, 3, 4, 5, 5, 5, 5])
    exact = count_independent_design_variables(M, r)
    assert exact == (2 + 1) + (2 + 2) + (2 + 3) + (2 + 4) + (2 + 5)
    assert count_design_variables(M, r) == exact - (2 + 5)


def test_eq40_input_checks():
    with pytest.raises(InputError, match="symmetric"):
        count_design_variables(np.triu(np.ones((4, 4), int), 1), [1, 1, 1, 1])
    with pytest.raises(InputError, match="different numbers of interior knots"):
        count_independent_design_variables(_strip_coupling(2), [1, 1, 2, 3])


# --------------------------------------------------------------------------- errors

def test_patch_that_is_not_a_disk():
    m = grid_patches(saddle_surface, (2, 1), 7)
    # punch a hole into patch 1: drop the two faces of one interior cell
    f = np.asarray(m[1].faces)
    keep = np.ones(len(f), bool)
    cell = 2 * 6 + 2
    keep[[cell, cell + 36]] = False
    used = np.unique(f[keep])
    remap = np.full(len(m[1].vertices), -1)
    remap[used] = np.arange(len(used))
    holed = TriMesh(m[1].vertices[used], remap[f[keep]], name="holed")
    with pytest.raises(MeshTopologyError, match=r"patch 1 \(holed\).*2 boundary loops.*every patch must be a disk"):
        find_layout([m[0], holed])


def test_edge_shared_by_three_patches():
    m = grid_patches(saddle_surface, (2, 1), 5)
    # a third patch: a copy of patch 1 lifted off the surface but sharing its seam with patch 0
    v = np.array(m[1].vertices)
    seam = np.isclose(v[:, 0], 0.0)       # x = 0 is the seam of the saddle split at u = 1/2
    v[~seam, 2] += 0.5
    third = TriMesh(v, m[1].faces, name="third")
    with pytest.raises(MeshTopologyError, match=r"edge at \(.*belongs to 3 patches.*patch 0.*patch 1.*patch 2"):
        find_layout([m[0], m[1], third])


def test_inconsistent_orientation():
    m = grid_patches(saddle_surface, (2, 1), 5)
    flipped = TriMesh(m[1].vertices, np.asarray(m[1].faces)[:, ::-1], name="flipped")
    with pytest.raises(MeshTopologyError, match="oriented inconsistently; flip the faces"):
        find_layout([m[0], flipped])


def test_patch_with_more_than_four_junctions():
    # one long patch below four patches: it meets them at 5 junctions along its top side
    top = grid_patches(saddle_surface, (4, 2), 5)
    upper = [top[k] for k in (1, 3, 5, 7)]
    lower = [top[k] for k in (0, 2, 4, 6)]
    # weld the four lower patches into one
    V = np.concatenate([p.vertices for p in lower])
    F = np.concatenate([np.asarray(p.faces) + 25 * k for k, p in enumerate(lower)])
    from nurbsfit.mesh import weld_vertices

    inv, keep = weld_vertices(V, 1e-9)
    Vw = V[keep]
    strip = TriMesh(Vw, inv[F], name="strip")
    with pytest.raises(MeshTopologyError,
                       match=r"patch 0 \(strip\) meets its neighbours at 5 junctions .*four corners"):
        find_layout([strip, *upper])


def test_split_by_labels_round_trip(saddle4):
    V = np.concatenate([m.vertices for m in saddle4])
    F = np.concatenate([np.asarray(m.faces) + 81 * k for k, m in enumerate(saddle4)])
    labels = np.repeat(np.arange(4), [len(m.faces) for m in saddle4])
    parts = split_by_labels(TriMesh(V, F, name="all"), labels)
    assert len(parts) == 4
    for a, b in zip(parts, saddle4):
        assert np.array_equal(np.sort(a.vertices, axis=0), np.sort(b.vertices, axis=0))
    with pytest.raises(InputError, match="gives 3 labels but the mesh has"):
        split_by_labels(TriMesh(V, F, name="all"), [0, 1, 2])


def test_femur_patches_layout_and_c1_fit():
    from conftest import data_path
    from nurbsfit.mesh import read_mesh

    meshes = [read_mesh(data_path(f"patches/femur4_patch{i}.stl")) for i in range(4)]
    res = fit_patches(meshes, degrees=(3, 3), knots=(4, 4), continuity="C1")
    assert len(res.layout.interfaces) == 8      # 4 seams, each split at a corner into 2 sides
    assert all(p["flipped_triangles"] == 0 for p in res.patch_metrics)
    assert max(s["max_gap"] for s in res.seams) <= 1e-9 * res.total_metrics["bbox_diagonal"]
    assert max(s["max_normal_angle_deg"] for s in res.seams) < 1e-3
    assert res.total_metrics["rms_distance_rel"] < 0.02


def test_class_genes_give_compatible_nonuniform_knots(saddle4):
    """GA-style genes: one degree and random interior knots per direction class (Fig. 7)."""
    from nurbsfit.fit.multipatch import direction_classes, expand_class_genes

    lay = find_layout(saddle4)
    classes = direction_classes(lay)
    M = lay.direction_coupling()
    assert len(classes) == 4 and all(len(c["members"]) == 2 for c in classes)
    r = np.zeros(8, int)
    rng = np.random.default_rng(1)
    degs, iks = [], []
    for c in classes:
        n = int(rng.integers(1, 4))
        degs.append(int(rng.integers(2, 4)))
        iks.append(np.sort(rng.uniform(0.05, 0.95, n)))
        for (i, d, _) in c["members"]:
            r[i + 4 * d] = n
    assert count_independent_design_variables(M, r) == sum(2 + len(k) for k in iks)
    degrees, knots = expand_class_genes(classes, 4, degs, iks)
    res = fit_patches(saddle4, degrees=(2, 2), knots=(1, 1))
    pts = [np.asarray(p.mesh.vertices) for p in res.params]
    uvs = [np.asarray(p.uv) for p in res.params]
    for cont in ("C0", "C1"):
        fit = fit_multipatch(pts, uvs, degrees=degrees, knots=knots, interfaces=lay.interfaces, continuity=cont)
        for s in seam_defects(fit.multipatch, lay.interfaces):
            assert s["max_gap"] <= 1e-12
            if cont == "C1":
                assert s["max_cross_derivative_mismatch"] <= 1e-10


def test_single_patch_equals_single_surface_fit():
    """One free disk: the layout falls back to choose_corners and the fit equals fit_surface."""
    from nurbsfit.examples import carpet_sheet
    from nurbsfit.fit import fit_surface
    from nurbsfit.param import parametrize

    mesh = carpet_sheet()
    res = fit_patches([mesh], degrees=(3, 2), knots=(4, 3), continuity="C1")
    p = parametrize(mesh)
    assert np.array_equal(res.layout.corners[0], p.corners)
    assert np.allclose(res.params[0].uv, p.uv, rtol=0, atol=1e-14)
    ref = fit_surface(p, degrees=(3, 2), n_knots=(4, 3))
    a = np.asarray(res.multipatch.patches[0].control_points)
    b = np.asarray(ref.surface.control_points)
    assert np.linalg.norm(a - b) <= 1e-9 * np.linalg.norm(b)
    assert res.seams == [] and len(res.layout.free_sides) == 4


def test_user_corners_that_do_not_coincide():
    m = grid_patches(saddle_surface, (2, 1), 5)
    auto = find_layout(m)
    # the automatic corners given back explicitly reproduce the layout
    same = find_layout(m, corners=[m[i].vertices[auto.corners[i]] for i in range(2)])
    assert np.array_equal(same.corners, auto.corners)
    # move one seam-end corner of patch 1 one vertex along its boundary: the seam's ends no longer agree
    c1 = [int(v) for v in auto.corners[1]]
    itf = auto.interfaces[0]
    k = itf["edges"][1]
    b = list(auto.boundaries[1])
    pos = b.index(c1[k])
    c1[k] = int(b[(pos + 1) % len(b)])
    with pytest.raises(MeshTopologyError, match=r"patch 1 .*corners do not coincide.*at \(.*put a corner of both"):
        find_layout(m, corners=[None, c1])
    with pytest.raises(InputError, match="one entry .* per patch"):
        find_layout(m, corners=[None])


def test_femur_class_genes_with_reversed_members():
    """Non-uniform knots per direction class on the femur layout, whose classes have reversed members."""
    from conftest import data_path
    from nurbsfit.fit.multipatch import direction_classes, expand_class_genes, parametrize_patches
    from nurbsfit.mesh import read_mesh

    meshes = [read_mesh(data_path(f"patches/femur4_patch{i}.stl")) for i in range(4)]
    lay = find_layout(meshes)
    classes = direction_classes(lay)
    assert any(rev for c in classes for (_, _, rev) in c["members"])
    params, _ = parametrize_patches(meshes, lay)
    pts = [np.asarray(p.mesh.vertices) for p in params]
    uvs = [np.asarray(p.uv) for p in params]
    rng = np.random.default_rng(3)
    iks = [np.sort(rng.uniform(0.05, 0.95, 5)) for _ in classes]
    degrees, knots = expand_class_genes(classes, 4, [3] * len(classes), iks)
    fit = fit_multipatch(pts, uvs, degrees=degrees, knots=knots, interfaces=lay.interfaces, continuity="C1")
    diag = float(np.linalg.norm(np.ptp(np.concatenate(pts), axis=0)))
    for s in seam_defects(fit.multipatch, lay.interfaces):
        assert s["max_gap"] <= 1e-12 * diag
        assert s["max_normal_angle_deg"] <= 1e-6


def test_sphere_cut_into_two_hemispheres():
    """Two disks glued along their whole boundaries: shared corners, four shared sides, no gap."""
    upper = grid_patches(hemisphere_surface, (1, 1), 13)[0]
    v = np.array(upper.vertices)
    v[:, 2] *= -1.0
    lower = TriMesh(v, np.asarray(upper.faces)[:, ::-1], name="lower")   # outward normals
    res = fit_patches([upper, lower], degrees=(3, 3), knots=(2, 2), continuity="C1")
    lay = res.layout
    assert len(lay.interfaces) == 4 and lay.free_sides == ()
    assert np.allclose(np.sort(upper.vertices[lay.corners[0]], axis=0),
                       np.sort(lower.vertices[lay.corners[1]], axis=0), atol=1e-12)
    for s in res.seams:
        assert s["max_gap"] <= 1e-12
        assert s["max_cross_derivative_mismatch"] <= 1e-10


@pytest.mark.parametrize("seed", [0, 1])
def test_rigid_motion_invariance(saddle4, seed):
    """Layout, maps and the constrained fit commute with a rotation + translation of the data."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))            # a rotation (keeps the orientation)
    shift = rng.normal(size=3) * 10
    moved = [TriMesh(m.vertices @ Q.T + shift, m.faces, name=m.name) for m in saddle4]
    a = fit_patches(saddle4, degrees=(3, 2), knots=(2, 3), continuity="C1")
    b = fit_patches(moved, degrees=(3, 2), knots=(2, 3), continuity="C1")
    assert np.array_equal(a.layout.corners, b.layout.corners)
    for sa, sb in zip(a.multipatch.patches, b.multipatch.patches):
        ca = np.asarray(sa.control_points) @ Q.T + shift
        assert np.abs(ca - np.asarray(sb.control_points)).max() <= 1e-9 * (1 + np.abs(shift).max())


def test_given_corners_any_first_corner_same_fit():
    """Given corners whose first corner is not the first junction along the loop (a quarter turn of the
    patch) must give the same layout sides and the same fit: find_layout is idempotent on its own corners
    and a C0 fit of a closed six-patch sphere does not fold (regression: the side remap ignored the
    preferred first corner, the seams paired wrong sides and the RMS rose tenfold with zero gap)."""
    import trimesh

    from nurbsfit.fit.multipatch import fit_patches
    from nurbsfit.mesh import TriMesh
    from nurbsfit.segment import patch_meshes, segment

    t = trimesh.creation.icosphere(subdivisions=2)
    m = TriMesh(np.asarray(t.vertices), np.asarray(t.faces))
    seg = segment(m)
    meshes, loc = patch_meshes(m, seg)
    auto = fit_patches(meshes, degrees=(3, 3), knots=(2, 2), corners=None, samples=11)
    for shift in (1, 2, 3):
        rolled = [list(np.roll(c, -shift if k % 2 else 0)) for k, c in enumerate(loc)]
        res = fit_patches(meshes, degrees=(3, 3), knots=(2, 2), corners=rolled, samples=11)
        again = find_layout(meshes, corners=[list(c) for c in res.layout.corners])
        np.testing.assert_array_equal(again.corners, res.layout.corners)
        assert res.total_metrics["rms_distance_rel"] == pytest.approx(auto.total_metrics["rms_distance_rel"],
                                                                       rel=1e-6)


def test_union_distances_see_the_neighbour_across_the_seam_only():
    """A seam point beside the fitted seam is measured to the surface, not to its own patch's side;
    a patch that shares no seam (a thin part's other side) is not searched."""
    from nurbsfit.fit.multipatch import union_distances
    from nurbsfit.spline import MultiPatch
    from nurbsfit.spline.tensor import Surface

    t = np.array([0.0, 0.0, 1.0, 1.0])

    def plane(x0, z):
        cp = np.array([[[x0, 0.0, z], [x0, 1.0, z]], [[x0 + 1.0, 0.0, z], [x0 + 1.0, 1.0, z]]])
        return Surface(knots=(t, t), degrees=(1, 1), control_points=cp)

    mp = MultiPatch(patches=(plane(0.0, 0.0), plane(1.0, 0.0), plane(0.0, -0.3)),
                    interfaces=({"patches": [0, 1], "sides": ["u1", "u0"]},))
    pts = [np.array([[1.1, 0.5, 0.02], [0.5, 0.5, -0.2], [0.25, 0.75, 0.05]]), np.zeros((0, 3)),
           np.array([[0.5, 0.5, -0.25]])]
    uvs = [np.array([[1.0, 0.5], [0.5, 0.5], [0.2, 0.7]]), np.zeros((0, 2)), np.array([[0.5, 0.5]])]
    union, own = union_distances(mp, pts, uvs)
    # own patch: the seam point's foot is the side u = 1 (clamped), 0.1 beside and 0.02 above it
    np.testing.assert_allclose(own[0], [np.hypot(0.1, 0.02), 0.2, 0.05], atol=1e-9)
    # the surface: 0.02 above patch 1; the thin part's other side (patch 2, 0.1 away) is no neighbour
    np.testing.assert_allclose(union[0], [0.02, 0.2, 0.05], atol=1e-9)
    np.testing.assert_allclose(union[2], [0.05], atol=1e-9)
    assert union[1].shape == (0,)


def test_union_distances_of_many_points_equal_the_distance_to_the_union():
    """Many points of patch 0, some far beyond the seam: each union distance is the distance to the union of the
    two planes (oracle: the rectangle [0, 2] x [0, 1], closed form), whichever samples the bounded neighbour
    queries leave out."""
    from nurbsfit.fit.multipatch import union_distances
    from nurbsfit.spline import MultiPatch
    from nurbsfit.spline.tensor import Surface

    t = np.array([0.0, 0.0, 1.0, 1.0])

    def plane(x0):
        cp = np.array([[[x0, 0.0, 0.0], [x0, 1.0, 0.0]], [[x0 + 1.0, 0.0, 0.0], [x0 + 1.0, 1.0, 0.0]]])
        return Surface(knots=(t, t), degrees=(1, 1), control_points=cp)

    mp = MultiPatch(patches=(plane(0.0), plane(1.0)), interfaces=({"patches": [0, 1], "sides": ["u1", "u0"]},))
    rng = np.random.default_rng(2)
    P = np.column_stack([rng.uniform(-0.2, 1.6, 3000), rng.uniform(-0.1, 1.1, 3000), rng.normal(0.0, 0.05, 3000)])
    uv = np.clip(P[:, :2], 0.0, 1.0)
    union, own = union_distances(mp, [P, np.zeros((0, 3))], [uv, np.zeros((0, 2))])
    dx = np.maximum(0.0, np.maximum(-P[:, 0], P[:, 0] - 2.0))
    dy = np.maximum(0.0, np.maximum(-P[:, 1], P[:, 1] - 1.0))
    np.testing.assert_allclose(union[0], np.sqrt(dx ** 2 + dy ** 2 + P[:, 2] ** 2), atol=1e-9)
    assert np.all(union[0] <= own[0] + 1e-15) and np.any(union[0] < own[0] - 0.1)


def test_squeeze_share_against_a_known_map():
    """squeeze_share: the 3-D area share of the faces whose map has under 1/10 of their fair parameter area,
    faces mapped flat left out; oracle: a plane whose map compresses a strip by a known factor."""
    from types import SimpleNamespace

    from nurbsfit.fit.multipatch import squeeze_share

    n = 11
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    X = np.column_stack([x.ravel(), y.ravel(), np.zeros(n * n)])
    F = grid_triangles(n, n)
    m = TriMesh(X, F)
    assert squeeze_share(SimpleNamespace(mesh=m, uv=X[:, :2])) == 0.0
    # u = g(x): slope 1 on x < 0.2, slope 40 after: the strip (area 0.2) gets 0.2 / 32.2 of the square
    g = np.where(x.ravel() < 0.2 + 1e-9, x.ravel(), 0.2 + 40 * (x.ravel() - 0.2))
    uv = np.column_stack([g / g.max(), y.ravel()])
    # its faces' ratio (0.2/32.2) / 0.2 = 0.031 < 0.1; the others' 40/32.2 > 1
    assert squeeze_share(SimpleNamespace(mesh=m, uv=uv)) == pytest.approx(0.2, abs=1e-12)
    assert squeeze_share(SimpleNamespace(mesh=m, uv=uv), factor=0.02) == 0.0
    # a face mapped flat (a corner triangle on the sides) is the corners' shape, not a squeeze
    uv2 = uv.copy()
    uv2[n + 1] = uv2[0]          # the first cell's inner node onto the corner: its faces mapped to no area
    flat = squeeze_share(SimpleNamespace(mesh=m, uv=uv2))
    assert flat < 0.2
    # one measure: the solid faces' share counts the flat faces too, the segmentation's takes given ratios
    from nurbsfit.param.quality import area_share_ratios
    from nurbsfit.segment import _squeeze_share
    from nurbsfit.solid.faces import _crushed_area_share

    q2 = SimpleNamespace(mesh=m, uv=uv2)
    assert _crushed_area_share(q2) == squeeze_share(q2, flat=0.0) > flat
    _, r2 = area_share_ratios(X, F, uv2)
    assert _squeeze_share(X, np.asarray(F), np.zeros(len(F), int), 0, r2) == flat


def test_fit_patches_reweights_the_penguins_squeezed_map():
    """reweight_squeezed (what the closed pipeline passes): the penguin's patch that the segmentation could not
    split (a protrusion mapped into a sliver, mean area distortion < 5) gets a stretch-reweighted map with a
    smaller squeezed share; its boundary parameters stay (the seams keep theirs: C0 gap 0), every other map
    stays, and that patch's fit gets closer."""
    from nurbsfit.fit.multipatch import squeeze_share
    from nurbsfit.mesh import read_mesh
    from nurbsfit.segment import CONCENTRATED_SQUEEZE_SHARE, patch_meshes, segment

    from conftest import data_path

    mesh = read_mesh(data_path("closed/penguin.stl"))
    seg = segment(mesh, patches="fit")
    meshes, corners = patch_meshes(mesh, seg)
    kw = dict(degrees=(3, 3), knots=(4, 4), continuity="C0", smoothing=1e-6, corners=corners)
    base = fit_patches(meshes, **kw)
    shares = np.array([squeeze_share(q) for q in base.params])
    assert (shares > CONCENTRATED_SQUEEZE_SHARE).sum() >= 1
    res = fit_patches(meshes, reweight_squeezed=CONCENTRATED_SQUEEZE_SHARE, **kw)
    rec = res.info["reweighted"]
    assert [r["patch"] for r in rec] == np.flatnonzero(shares > CONCENTRATED_SQUEEZE_SHARE).tolist()
    for r in rec:
        k = r["patch"]
        assert r["kept"] and r["after"] == pytest.approx(squeeze_share(res.params[k]), abs=1e-4)
        assert squeeze_share(res.params[k]) < shares[k]
        b = np.asarray(base.params[k].boundary)
        np.testing.assert_array_equal(np.asarray(res.params[k].uv)[b], np.asarray(base.params[k].uv)[b])
        assert res.patch_metrics[k]["rms_distance"] < base.patch_metrics[k]["rms_distance"]
    for k in set(range(len(meshes))) - {r["patch"] for r in rec}:
        np.testing.assert_array_equal(res.params[k].uv, base.params[k].uv)
    assert max(s["max_gap"] for s in res.seams) <= 1e-12


def test_point_weights_equal_duplicated_and_dropped_points():
    """Data weight 2 = the point given twice, weight 0 = the point left out (same control points);
    bad weights are refused naming the keyword."""
    meshes = grid_patches(hemisphere_surface, (2, 1), 7, jitter=0.1)
    res = fit_patches(meshes, degrees=(2, 2), knots=(2, 2), continuity="C0", smoothing=1e-3)
    pts = [np.asarray(p.mesh.vertices) for p in res.params]
    uvs = [np.asarray(p.uv) for p in res.params]
    lay = find_layout(meshes)
    kw = dict(degrees=(2, 2), knots=(2, 2), interfaces=lay.interfaces, continuity="C0", smoothing=1e-3)
    rng = np.random.default_rng(3)
    w = [rng.integers(0, 3, len(P)).astype(float) for P in pts]
    fw = fit_multipatch(pts, uvs, point_weights=w, **kw)
    dup_p = [np.repeat(P, w_.astype(int), axis=0) for P, w_ in zip(pts, w)]
    dup_u = [np.repeat(U, w_.astype(int), axis=0) for U, w_ in zip(uvs, w)]
    fd = fit_multipatch(dup_p, dup_u, **kw)
    for a, b in zip(fw.control_points, fd.control_points):
        assert np.abs(a - b).max() <= 1e-10 * np.abs(b).max()
    assert abs(fw.f - fd.f) <= 1e-9 * fd.f          # the weighted residual
    with pytest.raises(InputError) as e:
        fit_multipatch(pts, uvs, point_weights=[-w[0], None], **kw)
    assert e.value.parameter == "point_weights"


# --------------------------------------------------------------------------- speed: factorisation and caches (#12)

def test_spd_factor_solves_as_dense_and_keeps_the_symmetric_order():
    """Diagonal pivots: the same solution as a dense solve, and no more fill than partial pivoting."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    from nurbsfit.fit.multipatch import spd_factor

    rng = np.random.default_rng(3)
    B = sp.random(300, 300, density=0.02, random_state=4, format="csr")
    A = (B @ B.T + 0.05 * sp.identity(300)).tocsc()
    b = rng.normal(size=(300, 3))
    lu = spd_factor(A)
    x = lu.solve(b)
    ref = np.linalg.solve(A.toarray(), b)
    assert np.abs(x - ref).max() <= 1e-10 * np.abs(ref).max()
    lu1 = splu(A, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
    assert lu.L.nnz + lu.U.nnz <= lu1.L.nnz + lu1.U.nnz
    # a singular matrix still raises (the callers turn it into RankDeficientFitError)
    S = sp.csc_array(np.diag([1.0, 0.0, 2.0]))
    with pytest.raises(RuntimeError):
        spd_factor(S)


def test_patch_energy_matrix_is_energy_matrix_memoised():
    from nurbsfit.fit.multipatch import patch_energy_matrix

    kn = resolve_knots((3, 2), (3, 2))
    E = patch_energy_matrix(kn, (3, 2))
    assert np.array_equal(E.toarray(), energy_matrix(kn, (3, 2)).toarray())
    assert patch_energy_matrix(tuple(np.array(t) for t in kn), (3, 2)) is E     # the same values: cached
    kn2 = (kn[0], np.array([0, 0, 0, 0.3, 0.8, 1, 1, 1.0]))
    assert kn2[1].shape == np.asarray(kn[1]).shape
    E2 = patch_energy_matrix(kn2, (3, 2))
    assert np.array_equal(E2.toarray(), energy_matrix(kn2, (3, 2)).toarray())
    assert not np.allclose(E2.toarray(), E.toarray())


def test_cached_continuity_map_equals_continuity_map(saddle4):
    """Keyed on the seams' C1 ratios: a move of a knot away from the ends reuses the map, an end span's
    move gives a new one; either way the map of continuity_map, and the seam check still refuses."""
    from nurbsfit.fit.multipatch import cached_continuity_map

    lay = find_layout(saddle4)
    deg = [(3, 3)] * 4

    def knots(a, b):
        t = np.array([0, 0, 0, 0, a, 0.5, b, 1, 1, 1, 1.0])
        return [(t, t)] * 4

    shapes = [(7, 7)] * 4
    for kk in (knots(0.25, 0.75), knots(0.25, 0.7), knots(0.2, 0.75)):
        ref = continuity_map(shapes, deg, kk, lay.interfaces, continuity="C1")
        got = cached_continuity_map(shapes, deg, kk, lay.interfaces, continuity="C1")
        assert got.T.shape == ref.T.shape and abs(got.T - ref.T).max() == 0.0
        assert np.array_equal(got.free, ref.free)
    a = cached_continuity_map(shapes, deg, knots(0.3, 0.5001), lay.interfaces, continuity="C1")
    b = cached_continuity_map(shapes, deg, [(t[0], t[1]) for t in knots(0.3, 0.6)], lay.interfaces, continuity="C1")
    assert a is not b          # the end spans differ (0.5001 vs 0.6 next to 1): other ratios
    c = cached_continuity_map(shapes, deg, knots(0.3, 0.6), lay.interfaces, continuity="C1")
    assert c is b
    bad = knots(0.25, 0.75)
    bad[1] = (bad[1][0], np.array([0, 0, 0, 0, 0.2, 0.5, 0.8, 1, 1, 1, 1.0]))
    with pytest.raises(InputError):
        cached_continuity_map(shapes, deg, bad, lay.interfaces, continuity="C1")


def test_normal_matrix_equals_the_sparse_product():
    """The banded kernel's DᵀD against SciPy's, rows at the knots (exact zeros) and at the ends included."""
    from nurbsfit.fit.multipatch import _normal_matrix

    rng = np.random.default_rng(5)
    kn = resolve_knots((5, 4), (3, 2))
    uv = rng.uniform(size=(800, 2))
    uv[:10] = 0.0
    uv[10:20] = 1.0
    uv[20:30, 0] = kn[0][5]
    D = surface_design_matrix(kn, (3, 2), uv)
    ref = (D.T @ D).toarray()
    G = _normal_matrix(D)
    assert np.abs(G.toarray() - ref).max() <= 1e-13 * np.abs(ref).max()
    assert np.array_equal(G.toarray(), G.toarray().T)
    # rows of unequal length: the SciPy product
    import scipy.sparse as sp

    M = sp.csr_array(np.triu(rng.uniform(size=(6, 5))))
    assert np.allclose(_normal_matrix(M).toarray(), M.toarray().T @ M.toarray(), rtol=0, atol=1e-14)
