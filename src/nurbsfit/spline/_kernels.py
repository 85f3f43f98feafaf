"""Compiled kernels of the spline kernel (numba), free of validation.

Used by ``basis.tensor_design_matrix``: one pass per direction computes spans and
basis derivatives per parameter (The NURBS Book A2.1 binary search, A2.3), one
pass writes the CSR arrays of the tensor product.  ``benchmarks/bench_basis.py``
shows why: plain numpy needs ~0.7 s for 10^6 (u, v) pairs at degree 3, these
kernels ~0.1 s.  Tested against the numpy reference in tests/test_spline_kernels.py.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def ders_basis_funs_w(t, p, s, x, nd, ders, ndu, left, right, a):
    """Derivatives 0..nd of the non-zero basis functions at one parameter (The NURBS Book A2.2/A2.3).

    ``x`` lies in span ``s``; the result goes into ``ders[:nd+1, :p+1]`` (nd <= p); ``ndu`` (p+1, p+1),
    ``left``, ``right`` (p+1,) and ``a`` (2, p+1) are work arrays.  Shared with ``nurbsfit.fit._kernels``.
    """
    ndu[0, 0] = 1.0
    for j in range(1, p + 1):
        left[j] = x - t[s + 1 - j]
        right[j] = t[s + j] - x
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    for j in range(p + 1):
        ders[0, j] = ndu[j, p]
    for k in range(1, nd + 1):
        for j in range(p + 1):
            ders[k, j] = 0.0
    for r in range(p + 1):
        s1 = 0
        s2 = 1
        a[0, 0] = 1.0
        for k in range(1, min(nd, p) + 1):
            d = 0.0
            rk = r - k
            pk = p - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d = a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d += a[s2, k] * ndu[r, pk]
            ders[k, r] = d
            tmp = s1
            s1 = s2
            s2 = tmp
    r = p
    for k in range(1, min(nd, p) + 1):
        for j in range(p + 1):
            ders[k, j] *= r
        r *= p - k



@njit(cache=True, nogil=True)
def basis_1d(t, p, x, der):
    """Spans (N,) and the ``der``-th derivative (N, p+1) of the non-zero basis functions."""
    N = x.shape[0]
    m = t.shape[0]
    n = m - p - 1
    spans = np.empty(N, np.int64)
    out = np.empty((N, p + 1))
    nd = min(der, p)
    ders = np.empty((nd + 1, p + 1))
    ndu = np.empty((p + 1, p + 1))
    left = np.empty(p + 1)
    right = np.empty(p + 1)
    a = np.empty((2, p + 1))
    lo_t = t[p]
    hi_t = t[n]
    for i in range(N):
        u = x[i]
        # A2.1: binary search for the span
        if u >= hi_t:
            s = n - 1
        elif u <= lo_t:
            s = p
        else:
            low = p
            high = n
            s = (low + high) // 2
            while u < t[s] or u >= t[s + 1]:
                if u < t[s]:
                    high = s
                else:
                    low = s
                s = (low + high) // 2
        spans[i] = s
        if der > p:
            for r in range(p + 1):
                out[i, r] = 0.0
            continue
        ders_basis_funs_w(t, p, s, u, nd, ders, ndu, left, right, a)
        for r in range(p + 1):
            out[i, r] = ders[nd, r]
    return spans, out


@njit(cache=True, nogil=True)
def tensor2_csr(s0, v0, p0, s1, v1, p1, n1, data, indices):
    """Fill CSR data/indices (row-major, sorted columns) of a 2-D tensor basis."""
    N = s0.shape[0]
    w = (p0 + 1) * (p1 + 1)
    for i in range(N):
        base = i * w
        c0 = s0[i] - p0
        c1 = s1[i] - p1
        k = 0
        for a in range(p0 + 1):
            va = v0[i, a]
            row = (c0 + a) * n1 + c1
            for b in range(p1 + 1):
                data[base + k] = va * v1[i, b]
                indices[base + k] = row + b
                k += 1


@njit(cache=True, nogil=True)
def tensor3_csr(s0, v0, p0, s1, v1, p1, n1, s2, v2, p2, n2, data, indices):
    """Fill CSR data/indices of a 3-D tensor basis (column (i0*n1+i1)*n2+i2)."""
    N = s0.shape[0]
    w = (p0 + 1) * (p1 + 1) * (p2 + 1)
    for i in range(N):
        base = i * w
        c0 = s0[i] - p0
        c1 = s1[i] - p1
        c2 = s2[i] - p2
        k = 0
        for a in range(p0 + 1):
            va = v0[i, a]
            for b in range(p1 + 1):
                vab = va * v1[i, b]
                row = ((c0 + a) * n1 + c1 + b) * n2 + c2
                for c in range(p2 + 1):
                    data[base + k] = vab * v2[i, c]
                    indices[base + k] = row + c
                    k += 1


@njit(cache=True)
def basis_jet_kernel(t, p, x, s, T, tangents, val, tan):
    """Per parameter, :func:`nurbsfit.spline.basis.basis_jet`'s truncated-Taylor Cox–de Boor triangle.

    The same operations in the same order as the numpy version (its oracle in
    tests/test_spline_kernels.py), one parameter at a time in work arrays instead of (N, ...)
    temporaries: ``val`` (N, p+1, T) and, with ``tangents``, ``tan`` (N, p+1, T, 2p) are written
    (without the derivative factorials, which the caller applies).
    """
    N = x.size
    M = 2 * p
    va = np.zeros((p + 1, T))
    vb = np.zeros((p + 1, T))
    ga = np.zeros((p + 1, T, max(M, 1)))
    gb = np.zeros((p + 1, T, max(M, 1)))
    sv = np.zeros(T)
    tv = np.zeros(T)
    st = np.zeros((T, max(M, 1)))
    tt = np.zeros((T, max(M, 1)))
    loc = np.zeros(max(M, 1))
    for k in range(N):
        xk = x[k]
        for i in range(M):
            loc[i] = t[s[k] - p + 1 + i]
        va[:, :] = 0.0
        va[0, 0] = 1.0
        if tangents:
            ga[:, :, :] = 0.0
        for j in range(1, p + 1):
            sv[:] = 0.0
            if tangents:
                st[:, :] = 0.0
            for r in range(j):
                mr = p + r
                ml = p - j + r
                den = loc[mr] - loc[ml]
                a = loc[mr] - xk
                b = xk - loc[ml]
                for d in range(T):
                    tv[d] = va[r, d] / den
                for d in range(T):
                    rv = a * tv[d]
                    lv = b * tv[d]
                    if d >= 1:
                        rv -= tv[d - 1]
                        lv += tv[d - 1]
                    vb[r, d] = sv[d] + rv
                    sv[d] = lv
                if tangents:
                    for d in range(T):
                        for m in range(M):
                            tt[d, m] = ga[r, d, m] / den
                        tt[d, mr] -= tv[d] / den
                        tt[d, ml] += tv[d] / den
                    for d in range(T):
                        for m in range(M):
                            rt = a * tt[d, m]
                            lt = b * tt[d, m]
                            if d >= 1:
                                rt -= tt[d - 1, m]
                                lt += tt[d - 1, m]
                            if m == mr:
                                rt += tv[d]
                            if m == ml:
                                lt -= tv[d]
                            gb[r, d, m] = st[d, m] + rt
                            st[d, m] = lt
            for d in range(T):
                vb[j, d] = sv[d]
            if tangents:
                for d in range(T):
                    for m in range(M):
                        gb[j, d, m] = st[d, m]
            for i in range(j + 1):
                for d in range(T):
                    va[i, d] = vb[i, d]
                if tangents:
                    for d in range(T):
                        for m in range(M):
                            ga[i, d, m] = gb[i, d, m]
        for i in range(p + 1):
            for d in range(T):
                val[k, i, d] = va[i, d]
            if tangents:
                for d in range(T):
                    for m in range(M):
                        tan[k, i, d, m] = ga[i, d, m]
