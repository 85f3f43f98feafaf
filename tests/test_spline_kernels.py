"""The compiled design-matrix kernels against the plain-numpy reference."""

import numpy as np
import pytest

from nurbsfit.spline import knots_from_interior, tensor_design_matrix
from nurbsfit.spline.basis import _tensor_design_matrix_numpy


@pytest.mark.parametrize("degrees", [(1, 2), (3, 3), (6, 2), (2, 1, 3), (0, 2, 1)])
def test_kernel_matches_numpy_reference(degrees):
    rng = np.random.default_rng(sum(degrees))
    knots = []
    for p in degrees:
        inner = np.sort(rng.uniform(0.02, 0.98, 6))
        if p >= 2:
            inner = np.sort(np.r_[inner, np.repeat(inner[3], p - 1)])
        knots.append(knots_from_interior(p, inner))
    x = rng.uniform(0, 1, (500, len(degrees)))
    x[:3] = 0.0
    x[3:6] = 1.0
    for der in [(0,) * len(degrees), tuple(min(1, p) for p in degrees), tuple(p for p in degrees)]:
        fast = tensor_design_matrix(knots, degrees, x, derivatives=der)
        ref = _tensor_design_matrix_numpy(knots, degrees, x, der)
        assert fast.shape == ref.shape
        assert np.array_equal(fast.indices, ref.indices)
        assert np.max(np.abs(fast.toarray() - ref.toarray())) <= 1e-12 * max(1.0, np.abs(ref.data).max())


@pytest.mark.parametrize("p", [0, 1, 2, 3, 4, 6])
@pytest.mark.parametrize("n_deriv", [0, 1, 2])
@pytest.mark.parametrize("tangents", [True, False])
def test_basis_jet_kernel_equals_numpy_version(p, n_deriv, tangents):
    """The compiled basis_jet (the DOP's knot tangents) against its plain-numpy version, bit for bit:
    the same operations in the same order; random clamped knots with a double knot, parameters at
    knots and at the ends included."""
    from nurbsfit.spline.basis import _basis_jet_numpy, basis_jet
    from nurbsfit.spline.knots import clamped_knots

    rng = np.random.default_rng(p * 10 + n_deriv)
    inner = np.sort(np.r_[rng.random(5), 0.5, 0.5])
    t = clamped_knots(p, inner)
    x = np.r_[rng.random(300), inner, 0.0, 1.0]
    s1, v1, g1 = basis_jet(t, p, x, n_deriv, tangents=tangents)
    s2, v2, g2 = _basis_jet_numpy(t, p, x, n_deriv, tangents=tangents)
    assert np.array_equal(s1, s2)
    assert np.array_equal(v1, v2)
    if tangents:
        assert g1.shape == g2.shape and np.array_equal(g1, g2)
    else:
        assert g1 is None and g2 is None
    # and a property: the basis sums to one (partition of unity)
    assert np.allclose(v1[:, :, 0].sum(axis=1), 1.0)
