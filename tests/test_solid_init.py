"""Initial solids (paper 2, §3.2.1): Coons, elasticity, Poisson, Laplace."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from conftest import data_path
from nurbsfit.errors import InputError
from nurbsfit.solid.boundary import SIDES, box_from_faces
from nurbsfit.solid.init import (
    _elasticity_matrix,
    _laplace_fem_matrix,
    coons_net,
    initialise,
    reference_grid,
)
from nurbsfit.spline import Volume, greville, knots_from_interior


def _grid(knots, degrees):
    g = [greville(t, p) for t, p in zip(knots, degrees)]
    return np.stack(np.meshgrid(*g, indexing="ij"), axis=-1)


KNOTS = (knots_from_interior(2, np.array([0.2, 0.5, 0.55])), knots_from_interior(3, np.array([0.4])),
         knots_from_interior(2, np.array([0.3, 0.6, 0.9])))
DEGREES = (2, 3, 2)


@pytest.mark.parametrize("method", ["coons", "elasticity", "poisson", "laplace"])
@pytest.mark.parametrize("seed", [0, 1])
def test_every_initialisation_reproduces_an_affine_volume(method, seed):
    rng = np.random.default_rng(seed)
    A = np.eye(3) + 0.4 * rng.standard_normal((3, 3))
    if np.linalg.det(A) < 0:
        A[:, 2] *= -1
    P = _grid(KNOTS, DEGREES) @ A.T + rng.standard_normal(3)
    V = Volume(KNOTS, DEGREES, P)
    W = initialise([V.boundary(s) for s in SIDES], method)
    np.testing.assert_allclose(W.control_points, P, atol=1e-12)


def test_coons_reproduces_a_trilinear_box():
    """A trilinear map of the Greville grid (8 random corners) is reproduced exactly by Eq. 6."""
    rng = np.random.default_rng(5)
    C = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1]], float)
    C = C * [3.0, 2.0, 1.0] + 0.3 * rng.standard_normal((8, 3))
    G = _grid(KNOTS, DEGREES)
    a = [(G[..., d] - G[..., d].min()) / np.ptp(G[..., d]) for d in range(3)]
    P = np.zeros(G.shape)
    for n, (i, j, k) in enumerate([(i, j, k) for k in (0, 1) for j in (0, 1) for i in (0, 1)]):
        w = (a[0] if i else 1 - a[0]) * (a[1] if j else 1 - a[1]) * (a[2] if k else 1 - a[2])
        P += w[..., None] * C[n]
    V = Volume(KNOTS, DEGREES, P)
    W = initialise([V.boundary(s) for s in SIDES], "coons")
    np.testing.assert_allclose(W.control_points, P, atol=1e-12)


@pytest.mark.parametrize("parameters", ["greville", "uniform"])
def test_coons_net_is_eq6_term_by_term(parameters):
    """Interior control points = paper 2, Eq. 6 written out (6 faces - 12 edges + 8 corners of the
    surfaces S1..S6) evaluated at the node parameters."""
    rng = np.random.default_rng(2)
    n = tuple(len(t) - p - 1 for t, p in zip(KNOTS, DEGREES))
    V = Volume(KNOTS, DEGREES, _grid(KNOTS, DEGREES) * [2, 1, 1] + 0.1 * rng.standard_normal(n + (3,)))
    box = box_from_faces([V.boundary(s) for s in SIDES])
    if parameters == "greville":
        g = [greville(t, p) for t, p in zip(KNOTS, DEGREES)]
    else:
        g = [np.linspace(0, 1, k) for k in n]
    A, B, C = np.meshgrid(*g, indexing="ij")
    Z, O = np.zeros_like(A), np.ones_like(A)
    surf = {"S1": V.boundary("w0"), "S2": V.boundary("w1"), "S3": V.boundary("v0"), "S4": V.boundary("v1"),
            "S5": V.boundary("u0"), "S6": V.boundary("u1")}

    def S(name, x, y):
        return surf[name].evaluate(np.stack([x.ravel(), y.ravel()], 1)).reshape(x.shape + (3,))

    e = lambda x: x[..., None]  # noqa: E731
    T = (e(1 - C) * S("S1", A, B) + e(C) * S("S2", A, B) + e(1 - B) * S("S3", A, C) + e(B) * S("S4", A, C)
         + e(1 - A) * S("S5", B, C) + e(A) * S("S6", B, C))
    T -= (e((1 - B) * (1 - C)) * S("S1", A, Z) + e(B * (1 - C)) * S("S1", A, O)
          + e((1 - B) * C) * S("S2", A, Z) + e(B * C) * S("S2", A, O)
          + e((1 - A) * (1 - C)) * S("S1", Z, B) + e(A * (1 - C)) * S("S1", O, B)
          + e((1 - A) * C) * S("S2", Z, B) + e(A * C) * S("S2", O, B)
          + e((1 - A) * (1 - B)) * S("S3", Z, C) + e(A * (1 - B)) * S("S3", O, C)
          + e((1 - A) * B) * S("S4", Z, C) + e(A * B) * S("S4", O, C))
    for i in (0, 1):
        for j in (0, 1):
            for k in (0, 1):
                w = (A if i else 1 - A) * (B if j else 1 - B) * (C if k else 1 - C)
                T += e(w) * S("S2" if k else "S1", O * i, O * j)
    mask = box.boundary_mask()
    got = coons_net(box, parameters=parameters)
    np.testing.assert_allclose(got[~mask], T[~mask], atol=1e-12)
    np.testing.assert_allclose(got[mask], np.array(V.control_points)[mask], atol=1e-15)


def test_uniform_parameters_are_the_papers_recipe_and_not_affine_exact():
    """i/m parameters / uniform reference elements (Fig. 4) do not sit at the Greville abscissae,
    so an affine box is reproduced only up to the Greville-vs-uniform offset (but it stays valid)."""
    from nurbsfit.solid.jacobian import min_bezier_coefficient

    P = _grid(KNOTS, DEGREES) * [2.0, 1.0, 3.0]
    V = Volume(KNOTS, DEGREES, P)
    for m in ("coons", "elasticity", "laplace"):
        W = initialise([V.boundary(s) for s in SIDES], m, parameters="uniform")
        assert np.abs(W.control_points - P).max() > 1e-3
        assert min_bezier_coefficient(W) > 0
    with pytest.raises(InputError, match="parameters"):
        initialise([V.boundary(s) for s in SIDES], "coons", parameters="chebyshev")


def test_fem_matrices_are_symmetric_and_annihilate_rigid_motions():
    box = box_from_faces([Volume(KNOTS, DEGREES, _grid(KNOTS, DEGREES)).boundary(s) for s in SIDES])
    X = reference_grid(box)
    K = _elasticity_matrix(X, 0.3)
    assert abs(K - K.T).max() < 1e-12 * abs(K).max()
    nodes = X.reshape(-1, 3)
    rot = np.cross(np.array([0.3, -0.5, 0.8]), nodes)  # an infinitesimal rotation
    for field in (np.tile([1.0, 2.0, -1.0], (nodes.shape[0], 1)), rot):
        assert np.abs(K @ field.ravel()).max() < 1e-11
    L = _laplace_fem_matrix(X)
    assert np.abs(L @ np.ones(L.shape[0])).max() < 1e-12
    # positive definite on the interior (the Dirichlet problem is well posed)
    ev = np.linalg.eigvalsh(sp.csr_array(L).toarray())
    assert ev[0] > -1e-12 and np.sum(ev < 1e-12) == 1


def test_single_element_stiffness_matches_a_dense_gauss_oracle():
    """Q1 elasticity stiffness of one box element vs an independent B^T D B quadrature."""
    from nurbsfit.solid import init as m

    h = np.array([0.7, 1.3, 0.4])
    X = np.stack(np.meshgrid(*[np.array([0.0, hd]) for hd in h], indexing="ij"), axis=-1)
    nu = 0.3
    K = m._elasticity_matrix(X, nu).toarray()
    lam = nu / ((1 + nu) * (1 - 2 * nu))
    mu = 1 / (2 * (1 + nu))
    D = np.zeros((6, 6))
    D[:3, :3] = lam
    D[range(3), range(3)] += 2 * mu
    D[range(3, 6), range(3, 6)] = mu
    g = (1 + np.array([-1, 1]) / np.sqrt(3)) / 2
    corners = [(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    Kd = np.zeros((24, 24))
    for x in g:
        for y in g:
            for z in g:
                B = np.zeros((6, 24))
                for a, c in enumerate(corners):
                    f = [(q if ci else 1 - q) for q, ci in zip((x, y, z), c)]
                    df = [(1 if ci else -1) / hd for ci, hd in zip(c, h)]
                    gx, gy, gz = df[0] * f[1] * f[2], f[0] * df[1] * f[2], f[0] * f[1] * df[2]
                    B[0, 3 * a], B[1, 3 * a + 1], B[2, 3 * a + 2] = gx, gy, gz
                    B[3, 3 * a], B[3, 3 * a + 1] = gy, gx
                    B[4, 3 * a + 1], B[4, 3 * a + 2] = gz, gy
                    B[5, 3 * a], B[5, 3 * a + 2] = gz, gx
                Kd += B.T @ D @ B * h.prod() / 8
    np.testing.assert_allclose(K, Kd, atol=1e-12)


def test_bad_options_raise():
    V = Volume(KNOTS, DEGREES, _grid(KNOTS, DEGREES))
    faces = [V.boundary(s) for s in SIDES]
    with pytest.raises(InputError, match="unknown initialisation"):
        initialise(faces, "spectral")
    with pytest.raises(InputError, match="poisson_ratio"):
        initialise(faces, "elasticity", poisson_ratio=0.5)


def test_duck_elasticity_gives_fewest_invalid_elements():
    """Paper 2, Table 2 (duck: Coons 128, elasticity 30, Poisson 129, Laplace 106): the ranking."""
    from nurbsfit.io.gismo import read_gismo
    from nurbsfit.solid.jacobian import invalid_elements

    box = box_from_faces(read_gismo(data_path("splines/duck_brep_gismo.xml")))
    assert box.n_control == (18, 12, 8) and box.degrees == (2, 2, 2)  # 1728 control points, as Table 1
    n = {m: int(invalid_elements(initialise(box, m)).sum()) for m in ("coons", "elasticity", "poisson", "laplace")}
    assert n["elasticity"] < min(n["poisson"], n["laplace"]) <= max(n["poisson"], n["laplace"]) < n["coons"]


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


def _random_box_volume(seed):
    rng = np.random.default_rng(seed)
    n = tuple(len(t) - p - 1 for t, p in zip(KNOTS, DEGREES))
    return Volume(KNOTS, DEGREES, _grid(KNOTS, DEGREES) * [2, 1, 1.5] + 0.06 * rng.standard_normal(n + (3,)))


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.floats(0.1, 10.0),
       angles=st.tuples(*[st.floats(-3.1, 3.1)] * 3), shift=st.tuples(*[st.floats(-5, 5)] * 3))
def test_initialisations_commute_with_similarity_maps(seed, scale, angles, shift):
    """Moving / rotating / scaling the faces moves the initial solid the same way (every method);
    Coons (Eq. 6) even commutes with every affine map."""
    from scipy.spatial.transform import Rotation

    V = _random_box_volume(seed)
    R = Rotation.from_euler("xyz", angles).as_matrix()
    b = np.array(shift)
    faces = [V.boundary(s) for s in SIDES]
    moved = [f.with_control_points(scale * np.array(f.control_points) @ R.T + b) for f in faces]
    for m in ("coons", "elasticity", "poisson", "laplace"):
        P = np.array(initialise(faces, m).control_points)
        Q = np.array(initialise(moved, m).control_points)
        np.testing.assert_allclose(Q, scale * P @ R.T + b, atol=1e-9 * max(1.0, scale) * 10)
    A = np.array([[1.0, 0.4, 0.0], [0.0, 2.0, 0.3], [0.2, 0.0, 0.5]])
    sheared = [f.with_control_points(np.array(f.control_points) @ A.T + b) for f in faces]
    np.testing.assert_allclose(np.array(initialise(sheared, "coons").control_points),
                               np.array(initialise(faces, "coons").control_points) @ A.T + b, atol=1e-10)
