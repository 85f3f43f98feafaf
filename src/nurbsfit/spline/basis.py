"""B-spline basis functions, their derivatives and sparse design matrices.

Vectorised over many parameters: The NURBS Book A2.2 (non-zero basis functions)
and A2.3 (their derivatives), evaluated for all parameters at once with numpy.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from .knots import find_spans

__all__ = [
    "basis_functions",
    "design_matrix",
    "surface_design_matrix",
    "volume_design_matrix",
    "tensor_design_matrix",
    "basis_jet",
]

_DOMAIN_TOL = 1e-12


def _as_params(x, knots, degree, name="x") -> np.ndarray:
    x = np.ascontiguousarray(x, dtype=np.float64).ravel()
    t = np.asarray(knots)
    a, b = t[degree], t[t.size - degree - 1]
    if x.size:
        lo, hi = x.min(), x.max()
        tol = _DOMAIN_TOL * max(1.0, abs(b - a))
        if not (np.isfinite(lo) and np.isfinite(hi)):
            i = int(np.flatnonzero(~np.isfinite(x))[0])
            raise InputError(f"{name}: parameter {i} is not finite ({x[i]})")
        if lo < a - tol or hi > b + tol:
            i = int(np.flatnonzero((x < a - tol) | (x > b + tol))[0])
            raise InputError(f"{name}: parameter {i} = {x[i]!r} lies outside the domain [{a}, {b}]")
    return x


def _basis_derivs(t: np.ndarray, p: int, x: np.ndarray, s: np.ndarray, n: int) -> np.ndarray:
    """A2.2 + A2.3 vectorised: (N, n+1, p+1) derivatives 0..n of the non-zero basis functions."""
    N = x.size
    ders = np.zeros((N, n + 1, p + 1))
    ndu = np.empty((p + 1, p + 1, N))
    ndu[0, 0] = 1.0
    left = np.empty((p + 1, N))
    right = np.empty((p + 1, N))
    for j in range(1, p + 1):
        left[j] = x - t[s + 1 - j]
        right[j] = t[s + j] - x
        saved = np.zeros(N)
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    ders[:, 0, :] = ndu[:, p, :].T
    nn = min(n, p)
    a = np.empty((2, p + 1, N))
    for r in range(p + 1):
        s1, s2 = 0, 1
        a[0, 0] = 1.0
        for k in range(1, nn + 1):
            d = np.zeros(N)
            rk, pk = r - k, p - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d += a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d += a[s2, k] * ndu[r, pk]
            ders[:, k, r] = d
            s1, s2 = s2, s1
    fac = float(p)
    for k in range(1, nn + 1):
        ders[:, k, :] *= fac
        fac *= p - k
    return ders


def basis_functions(knots, degree: int, x, *, derivatives: int = 0):
    """Non-zero basis functions (and derivatives) at many parameters.

    The NURBS Book A2.2 / A2.3, vectorised over the parameters.

    Parameters
    ----------
    knots : (m,) float array, a valid clamped knot vector
    degree : int
    x : (N,) float array inside the domain ``[t_p, t_{m-p-1}]``
    derivatives : int
        Highest derivative order ``k`` wanted (0 = values only).

    Returns
    -------
    spans : (N,) int64
        Knot span of each parameter; the non-zero functions are
        ``N_{span-p}, ..., N_{span}``.
    values : (N, k+1, p+1) float64
        ``values[i, j, a]`` = j-th derivative of ``N_{span_i - p + a}`` at ``x_i``.
    """
    t = np.asarray(knots, dtype=np.float64)
    p = int(degree)
    x = _as_params(x, t, p)
    s = find_spans(t, p, x)
    return s, _basis_derivs(t, p, x, s, int(derivatives))


def design_matrix(knots, degree: int, x, *, derivative: int = 0) -> sp.csr_array:
    """Sparse collocation matrix ``B[i, j] = N_j^{(derivative)}(x_i)``.

    Returns
    -------
    (N, n) scipy.sparse.csr_array with ``n = len(knots) - degree - 1``.
    """
    t = np.asarray(knots, dtype=np.float64)
    p = int(degree)
    s, vals = basis_functions(t, p, x, derivatives=derivative)
    N = s.size
    n = t.size - p - 1
    idx_t = np.int32 if n < 2**31 and N * (p + 1) < 2**31 else np.int64
    indices = (s[:, None] - p + np.arange(p + 1)).astype(idx_t).ravel()
    indptr = np.arange(0, N * (p + 1) + 1, p + 1, dtype=idx_t)
    return sp.csr_array((vals[:, derivative, :].ravel(), indices, indptr), shape=(N, n))


def tensor_design_matrix(knots, degrees, params, *, derivatives=None) -> sp.csr_array:
    """Design matrix of a tensor-product basis at scattered parameter tuples.

    Parameters
    ----------
    knots : sequence of k knot vectors
    degrees : sequence of k ints
    params : (N, k) float array
    derivatives : sequence of k ints, optional (default all 0)

    Returns
    -------
    (N, n_1 * ... * n_k) csr_array; the column of control point
    ``(i_1, ..., i_k)`` is its C-order flat index (last direction fastest).
    """
    k = len(degrees)
    params = np.asarray(params, dtype=np.float64)
    if params.ndim != 2 or params.shape[1] != k:
        raise InputError(f"params must have shape (N, {k}), got {params.shape}")
    derivatives = (0,) * k if derivatives is None else tuple(int(d) for d in derivatives)
    N = params.shape[0]
    degrees = tuple(int(p) for p in degrees)
    knots = [np.ascontiguousarray(t, dtype=np.float64) for t in knots]
    ns = [len(t) - p - 1 for t, p in zip(knots, degrees)]
    total_cols = int(np.prod(ns))
    nnz_row = int(np.prod([p + 1 for p in degrees]))
    idx_t = np.int32 if total_cols < 2**31 and N * nnz_row < 2**31 else np.int64
    indptr = np.arange(0, N * nnz_row + 1, nnz_row, dtype=idx_t)
    if k in (2, 3):
        from . import _kernels

        per_dir = []
        for d in range(k):
            x = _as_params(params[:, d], knots[d], degrees[d], name=f"parameter {'uvw'[d]}")
            per_dir.append(_kernels.basis_1d(knots[d], degrees[d], x, derivatives[d]))
        data = np.empty(N * nnz_row)
        indices = np.empty(N * nnz_row, dtype=idx_t)
        if k == 2:
            (s0, v0), (s1, v1) = per_dir
            _kernels.tensor2_csr(s0, v0, degrees[0], s1, v1, degrees[1], ns[1], data, indices)
        else:
            (s0, v0), (s1, v1), (s2, v2) = per_dir
            _kernels.tensor3_csr(s0, v0, degrees[0], s1, v1, degrees[1], ns[1], s2, v2, degrees[2], ns[2],
                                 data, indices)
        return sp.csr_array((data, indices, indptr), shape=(N, total_cols))
    return _tensor_design_matrix_numpy(knots, degrees, params, derivatives)


def _tensor_design_matrix_numpy(knots, degrees, params, derivatives) -> sp.csr_array:
    """Plain-numpy reference of :func:`tensor_design_matrix` (any k)."""
    k = len(degrees)
    N = params.shape[0]
    ns = [len(t) - p - 1 for t, p in zip(knots, degrees)]
    total_cols = int(np.prod(ns))
    nnz_row = int(np.prod([p + 1 for p in degrees]))
    idx_t = np.int32 if total_cols < 2**31 and N * nnz_row < 2**31 else np.int64
    data = None
    cols = None
    stride = 1
    strides = []
    for n in reversed(ns):
        strides.append(stride)
        stride *= n
    strides = strides[::-1]
    for d in range(k):
        t = np.asarray(knots[d], dtype=np.float64)
        p = int(degrees[d])
        s, vals = basis_functions(t, p, params[:, d], derivatives=derivatives[d])
        v = vals[:, derivatives[d], :]
        c = ((s - p)[:, None] + np.arange(p + 1)).astype(idx_t) * idx_t(strides[d])
        if data is None:
            data, cols = v, c
        else:
            data = (data[:, :, None] * v[:, None, :]).reshape(N, -1)
            cols = (cols[:, :, None] + c[:, None, :]).reshape(N, -1)
    indptr = np.arange(0, N * nnz_row + 1, nnz_row, dtype=idx_t)
    return sp.csr_array((data.ravel(), cols.ravel(), indptr), shape=(N, total_cols))


def surface_design_matrix(knots, degrees, uv, *, derivatives=(0, 0)) -> sp.csr_array:
    """Design matrix of a tensor-product surface basis at scattered (u, v) pairs.

    Parameters
    ----------
    knots : (tu, tv)
    degrees : (p, q)
    uv : (N, 2) float array
    derivatives : (a, b)
        Partial derivative orders in u and v.

    Returns
    -------
    (N, nu * nv) csr_array; column ``iu * nv + iv`` belongs to control point ``[iu, iv]``.
    """
    return tensor_design_matrix(knots, degrees, uv, derivatives=derivatives)


def volume_design_matrix(knots, degrees, uvw, *, derivatives=(0, 0, 0)) -> sp.csr_array:
    """Design matrix of a trivariate basis at scattered (u, v, w) triples.

    Returns
    -------
    (N, nu * nv * nw) csr_array; column ``(iu * nv + iv) * nw + iw``.
    """
    return tensor_design_matrix(knots, degrees, uvw, derivatives=derivatives)


def basis_jet(t, p, x, n_deriv=0, *, tangents=True, spans=None):
    """B-spline basis, its u-derivatives and their knot derivatives (NURBS Book A2.2, forward mode).

    Forward differentiation of the Cox–de Boor triangle in truncated-Taylor arithmetic:
    the u-derivatives up to ``n_deriv`` and their exact derivatives with respect to the
    2p local knots in one pass (the quantity Piegl & Tiller 1998 compute through a knot
    inserted once more; paper 1, Appendix A.4–A.7).  No validation (a kernel).

    Parameters
    ----------
    t : ndarray (m+1,)
        Clamped knot vector.
    p : int
        Degree.
    x : ndarray (N,)
        Parameters.
    n_deriv : int
        Highest u-derivative.
    tangents : bool
        Also return the derivatives with respect to the local knots.

    Returns
    -------
    spans : ndarray (N,) int
    val : ndarray (N, p+1, n_deriv+1)
        ``val[k, i, d] = d^d N_{s-p+i,p}/du^d (x_k)``.
    tan : ndarray (N, p+1, n_deriv+1, 2p) or None
        ``tan[k, i, d, m] = ∂/∂t_{s-p+1+m} of val[k, i, d]`` at fixed x.
    """
    x = np.ascontiguousarray(x, dtype=float)
    N = x.size
    s = find_spans(t, p, x) if spans is None else spans
    s = np.ascontiguousarray(s, dtype=np.int64)
    T = n_deriv + 1
    M = 2 * p
    from ._kernels import basis_jet_kernel

    val = np.empty((N, p + 1, T))
    tan = np.empty((N, p + 1, T, M)) if tangents else np.empty((1, 1, 1, 1))
    basis_jet_kernel(np.ascontiguousarray(t, dtype=float), int(p), x, s, T, bool(tangents), val, tan)
    fact = np.array([float(np.prod(np.arange(1, d + 1))) for d in range(T)])
    val *= fact
    if tangents:
        tan *= fact[None, None, :, None]
    return s, val, (tan if tangents else None)


def _basis_jet_numpy(t, p, x, n_deriv=0, *, tangents=True, spans=None):
    """:func:`basis_jet` in plain numpy, (N, ...) arrays per step: the compiled kernel's oracle (tests)."""
    x = np.asarray(x, dtype=float)
    N = x.size
    s = find_spans(t, p, x) if spans is None else spans
    T = n_deriv + 1
    M = 2 * p
    loc = t[s[:, None] + np.arange(-p + 1, p + 1)[None, :]] if p > 0 else np.zeros((N, 0))
    v = [np.zeros((N, T))]
    v[0][:, 0] = 1.0
    tg = [np.zeros((N, T, M))] if tangents else None
    for j in range(1, p + 1):
        nv, nt = [None] * (j + 1), [None] * (j + 1)
        sv = np.zeros((N, T))
        st = np.zeros((N, T, M)) if tangents else None
        for r in range(j):
            mr, ml = p + r, p - j + r  # local indices of t_{s+r+1} (right[r+1]) and t_{s+1-j+r} (left[j-r])
            den = loc[:, mr] - loc[:, ml]
            tv = v[r] / den[:, None]
            a = loc[:, mr] - x  # right[r+1]
            b = x - loc[:, ml]  # left[j-r]
            # right * temp and left * temp (series times a linear polynomial in δ)
            rv = a[:, None] * tv
            rv[:, 1:] -= tv[:, :-1]
            lv = b[:, None] * tv
            lv[:, 1:] += tv[:, :-1]
            if tangents:
                tt = tg[r] / den[:, None, None]
                tt[:, :, mr] -= tv / den[:, None]
                tt[:, :, ml] += tv / den[:, None]
                rt = a[:, None, None] * tt
                rt[:, 1:, :] -= tt[:, :-1, :]
                rt[:, :, mr] += tv
                lt = b[:, None, None] * tt
                lt[:, 1:, :] += tt[:, :-1, :]
                lt[:, :, ml] -= tv
                nt[r] = st + rt
                st = lt
            nv[r] = sv + rv
            sv = lv
        nv[j] = sv
        if tangents:
            nt[j] = st
        v, tg = nv, nt
    fact = np.array([float(np.prod(np.arange(1, d + 1))) for d in range(T)])
    val = np.stack(v, axis=1) * fact
    tan = (np.stack(tg, axis=1) * fact[None, None, :, None]) if tangents else None
    return s, val, tan
