"""Compiled kernels of the det J machinery (numba), free of validation.

:func:`separable_gradient` is the gradient of the det J Bernstein coefficients with
respect to an element's control points (paper 2, Eq. 3), for the SLSQP sub-problems of
:mod:`nurbsfit.solid.validity`.  One term of ``dJ[s] / dP_l`` is the 3-D convolution
``sum_t R[t, l] F[s - t]`` of a cross-product net ``F`` (e.g. ``D_v x D_w``) with the
extraction kernel ``R`` of one derivative net, and ``R`` is a Kronecker product of 1-D
matrices (``R[t, l] = a[t1, l1] b[t2, l2] c[t3, l3]``, the per-direction extraction
operators).  The convolution therefore runs as three 1-D convolutions, one direction
after the other: ~66k multiply-adds per element and term at degree 2 instead of the
~315k of the dense window-times-matrix product of the numpy reference
(:meth:`nurbsfit.solid.jacobian._JacobianModel._gradient`, which the tests compare it
with), and no large temporaries.  ``benchmarks/bench_solid_command.py`` shows the need:
the gradient was ~60 % of the validity stage on the duck.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def separable_gradient(F, ku, kv, kw, G):  # pragma: no cover - compiled; tested through the reference
    """Add ``sum_t ku[t1,l1] kv[t2,l2] kw[t3,l3] F[s - t]`` to ``G`` for every element.

    Parameters
    ----------
    F : (ne, F1, F2, F3, 3) float64, a cross-product net per element
    ku, kv, kw : (ne, T1, L1), (ne, T2, L2), (ne, T3, L3) float64, the 1-D kernels
    G : (ne, S1, S2, S3, 3, L1, L2, L3) float64 with ``S_d = F_d + T_d - 1``; updated in place
    """
    ne, F1, F2, F3, _ = F.shape
    T1, L1 = ku.shape[1], ku.shape[2]
    T2, L2 = kv.shape[1], kv.shape[2]
    T3, L3 = kw.shape[1], kw.shape[2]
    S1, S2 = F1 + T1 - 1, F2 + T2 - 1
    A1 = np.empty((S1, F2, F3, 3, L1))
    A2 = np.empty((S1, S2, F3, 3, L1, L2))
    for e in range(ne):
        A1[:] = 0.0
        for f1 in range(F1):
            for t1 in range(T1):
                s1 = f1 + t1
                for l1 in range(L1):
                    c = ku[e, t1, l1]
                    if c == 0.0:
                        continue
                    for f2 in range(F2):
                        for f3 in range(F3):
                            for d in range(3):
                                A1[s1, f2, f3, d, l1] += c * F[e, f1, f2, f3, d]
        A2[:] = 0.0
        for s1 in range(S1):
            for f2 in range(F2):
                for t2 in range(T2):
                    s2 = f2 + t2
                    for l2 in range(L2):
                        c = kv[e, t2, l2]
                        if c == 0.0:
                            continue
                        for f3 in range(F3):
                            for d in range(3):
                                for l1 in range(L1):
                                    A2[s1, s2, f3, d, l1, l2] += c * A1[s1, f2, f3, d, l1]
        for s1 in range(S1):
            for s2 in range(S2):
                for f3 in range(F3):
                    for t3 in range(T3):
                        s3 = f3 + t3
                        for l3 in range(L3):
                            c = kw[e, t3, l3]
                            if c == 0.0:
                                continue
                            for d in range(3):
                                for l1 in range(L1):
                                    for l2 in range(L2):
                                        G[e, s1, s2, s3, d, l1, l2, l3] += c * A2[s1, s2, f3, d, l1, l2]


@njit(cache=True)
def conv_cross(A, B):  # pragma: no cover - compiled; tested against jacobian._conv_cross
    """``out[s] = sum_{t + t' = s} A[t] x B[t']`` per element (scaled-Bernstein product with the cross product).

    A : (ne, a1, a2, a3, 3), B : (ne, b1, b2, b3, 3) -> (ne, a1+b1-1, a2+b2-1, a3+b3-1, 3)
    """
    ne, a1, a2, a3, _ = A.shape
    b1, b2, b3 = B.shape[1], B.shape[2], B.shape[3]
    out = np.zeros((ne, a1 + b1 - 1, a2 + b2 - 1, a3 + b3 - 1, 3))
    for e in range(ne):
        for i1 in range(a1):
            for i2 in range(a2):
                for i3 in range(a3):
                    x0 = A[e, i1, i2, i3, 0]
                    x1 = A[e, i1, i2, i3, 1]
                    x2 = A[e, i1, i2, i3, 2]
                    for j1 in range(b1):
                        for j2 in range(b2):
                            for j3 in range(b3):
                                y0 = B[e, j1, j2, j3, 0]
                                y1 = B[e, j1, j2, j3, 1]
                                y2 = B[e, j1, j2, j3, 2]
                                o = out[e, i1 + j1, i2 + j2, i3 + j3]
                                o[0] += x1 * y2 - x2 * y1
                                o[1] += x2 * y0 - x0 * y2
                                o[2] += x0 * y1 - x1 * y0
    return out


@njit(cache=True)
def conv_dot(A, B):  # pragma: no cover - compiled; tested against jacobian._conv_dot
    """``out[s] = sum_{t + t' = s} A[t] . B[t']`` per element: (ne, a1+b1-1, a2+b2-1, a3+b3-1)."""
    ne, a1, a2, a3, _ = A.shape
    b1, b2, b3 = B.shape[1], B.shape[2], B.shape[3]
    out = np.zeros((ne, a1 + b1 - 1, a2 + b2 - 1, a3 + b3 - 1))
    for e in range(ne):
        for i1 in range(a1):
            for i2 in range(a2):
                for i3 in range(a3):
                    x0 = A[e, i1, i2, i3, 0]
                    x1 = A[e, i1, i2, i3, 1]
                    x2 = A[e, i1, i2, i3, 2]
                    for j1 in range(b1):
                        for j2 in range(b2):
                            for j3 in range(b3):
                                out[e, i1 + j1, i2 + j2, i3 + j3] += (x0 * B[e, j1, j2, j3, 0] + x1 * B[e, j1, j2, j3, 1]
                                                                      + x2 * B[e, j1, j2, j3, 2])
    return out
