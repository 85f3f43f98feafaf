"""numba kernels of the DOP-II weight model (paper 1 Eq. 34 and 38, Appendix A.8–A.13).

Pure numba (no LAPACK inside), ``cache=True``, no validation: the caller
(:meth:`nurbsfit.fit._gradients.SurfaceModel.weights`) prepares consistent arrays.  The
plain numpy reference is ``tests/_oracles.weights_numpy``; ``tests/test_fit_gradients_kernels.py``
compares both.

Conventions
-----------
* Elements ``e`` are non-empty (u-span, v-span) pairs; their Gauss points ``k`` are
  ``ku * gv + kv`` (tensor grid of ``gu x gv`` Gauss–Legendre points).
* Local basis index ``l = i * (q + 1) + j`` (``i`` along u, ``j`` along v), global column
  ``cols[e, l]``.
* Derivative slots ``d`` of the rational pieces follow ``(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)``:
  ``(0,0), (1,0), (0,1), (2,0), (1,1), (0,2)``; the thin-plate operators of E (Eq. 22)
  are slots 3, 4, 5 with factors 1, 2, 1.
* ``g[e, d, k, l] = ∂^d (N_l / W)`` at Gauss point ``k`` (quotient rule, A.8–A.10),
  so that the rational basis is ``∂^d R_l = w_l g[e, d, k, l]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["rational_element_basis", "gradient_coefficients", "scatter_gradient", "design_weight_contract",
           "pattern_weight_contract", "gram_band", "band_symm", "dg_pattern_band", "scatter_blocks_band",
           "gather_blocks_band", "knot_design_contract"]

_OPS_CC = (1.0, 2.0, 1.0)
# reassociation only (vectorised sums; no change to inf/nan semantics): results move at rounding level
_FM = {"reassoc", "contract"}


@njit(cache=True, fastmath=_FM)
def rational_element_basis(bu, bv, eu, ev, cols, w, om, e0, e1, glo, ghi, hs, assemble):
    """Quotient-rule derivatives ``∂^d (N_l / W)`` on the elements ``e0 .. e1-1`` (paper 1 A.8–A.10).

    Parameters
    ----------
    bu : ndarray (n_su, gu, p+1, 3)
        u-basis and its first two derivatives at the Gauss points of each u-span.
    bv : ndarray (n_sv, gv, q+1, 3)
    eu, ev : ndarray (n_el,) int
        Span indices (into ``bu``/``bv``) of each element.
    cols : ndarray (n_el, L) int
        Global column of each local basis function.
    w : ndarray (n,)
        Weights (flat, column ``iu * nv + iv``).
    om : ndarray (n_el, nq)
        Gauss weights times the element area.
    e0, e1 : int
        Elements to process.
    assemble : bool
        True: fill ``ghi`` and ``hs`` (assembly of E); False: fill ``glo`` and ``ghi`` (gradient).
    glo : ndarray (C, nq, 3, L), output
        Slots (0,0), (1,0), (0,1).
    ghi : ndarray (C, nq, 3, L), output
        Slots (2,0), (1,1), (0,2) (the thin-plate operators of E); ``∂^d R_l = w_l ghi``.
    hs : ndarray (C, nq, 3, L), output
        ``c_d ω_k ghi`` (c = 1, 2, 1), so that ``E_el = diag(w) hsᵀ ghi diag(w)``.
    """
    gu = bu.shape[1]
    gv = bv.shape[1]
    p1 = bu.shape[2]
    q1 = bv.shape[2]
    L = p1 * q1
    nd = np.empty((6, L))
    wl = np.empty(L)
    for e in range(e0, e1):
        c = e - e0
        su = eu[e]
        sv = ev[e]
        for l in range(L):
            wl[l] = w[cols[e, l]]
        for ku in range(gu):
            for kv in range(gv):
                k = ku * gv + kv
                W0 = 0.0
                W1 = 0.0
                W2 = 0.0
                W3 = 0.0
                W4 = 0.0
                W5 = 0.0
                for i in range(p1):
                    u0 = bu[su, ku, i, 0]
                    u1 = bu[su, ku, i, 1]
                    u2 = bu[su, ku, i, 2]
                    for j in range(q1):
                        l = i * q1 + j
                        v0 = bv[sv, kv, j, 0]
                        v1 = bv[sv, kv, j, 1]
                        v2 = bv[sv, kv, j, 2]
                        a0 = u0 * v0
                        a1 = u1 * v0
                        a2 = u0 * v1
                        a3 = u2 * v0
                        a4 = u1 * v1
                        a5 = u0 * v2
                        nd[0, l] = a0
                        nd[1, l] = a1
                        nd[2, l] = a2
                        nd[3, l] = a3
                        nd[4, l] = a4
                        nd[5, l] = a5
                        x = wl[l]
                        W0 += a0 * x
                        W1 += a1 * x
                        W2 += a2 * x
                        W3 += a3 * x
                        W4 += a4 * x
                        W5 += a5 * x
                iW = 1.0 / W0
                wu = W1 * iW
                wv = W2 * iW
                w20 = W3 * iW
                w11 = W4 * iW
                w02 = W5 * iW
                omk = om[e, k]
                om2 = 2.0 * omk
                if assemble:
                    for l in range(L):
                        g00 = nd[0, l] * iW
                        g10 = nd[1, l] * iW - g00 * wu
                        g01 = nd[2, l] * iW - g00 * wv
                        g20 = nd[3, l] * iW - 2.0 * g10 * wu - g00 * w20
                        g11 = nd[4, l] * iW - g10 * wv - g01 * wu - g00 * w11
                        g02 = nd[5, l] * iW - 2.0 * g01 * wv - g00 * w02
                        ghi[c, k, 0, l] = g20
                        ghi[c, k, 1, l] = g11
                        ghi[c, k, 2, l] = g02
                        hs[c, k, 0, l] = omk * g20
                        hs[c, k, 1, l] = om2 * g11
                        hs[c, k, 2, l] = omk * g02
                else:
                    for l in range(L):
                        g00 = nd[0, l] * iW
                        g10 = nd[1, l] * iW - g00 * wu
                        g01 = nd[2, l] * iW - g00 * wv
                        glo[c, k, 0, l] = g00
                        glo[c, k, 1, l] = g10
                        glo[c, k, 2, l] = g01
                        ghi[c, k, 0, l] = nd[3, l] * iW - 2.0 * g10 * wu - g00 * w20
                        ghi[c, k, 1, l] = nd[4, l] * iW - g10 * wv - g01 * wu - g00 * w11
                        ghi[c, k, 2, l] = nd[5, l] * iW - 2.0 * g01 * wv - g00 * w02


@njit(cache=True, fastmath=_FM)
def gradient_coefficients(glo, ghi, cols, w, e0, S_lo, S_hi, V, om, cK, lam, with_e2, cf_lo, cf_hi, vterm):
    """Per-Gauss-point coefficients of the E terms of the weight gradient (paper 1 Eq. 38, A.11–A.13).

    With ``S = Σ R_l A_l`` the rational surface of control values A, the weight derivative of
    its operator-o derivative dotted with T is ``g_o[b] (A_b·T) − Σ_d κ_{o,d}(S·T) g_d[b]``.
    Summed over the Gauss points this is ``Σ_{k,d} g_d[k, b] cf[k, d, :]`` (one batched
    product with ``gᵀ``), combined by :func:`scatter_gradient`:

    * ``cf[..., 0:3]``, ``cf[..., 3:6]``: multiply ``X_b`` and ``−λ Y_b`` (the ``A_b·T`` parts of
      ``cλ d⟨X, E X⟩ − λ d⟨Y, E X⟩``);
    * ``cf[..., 6]``: the ``−Σ κ (S·T) g`` part of the same (to subtract);
    * ``cf[..., 7]``: the ``−Σ κ`` part of ``d‖E‖²`` (its ``g_o[b] V_o[b]`` part goes to ``vterm``).

    Parameters
    ----------
    glo, ghi : ndarray (C, nq, 3, L)
        From :func:`rational_element_basis`.
    S_lo, S_hi : ndarray (C, nq, 3, 6)
        ``∂^d S`` for A = X (0:3) and A = Y (3:6), slots as in ``glo`` / ``ghi``.
    V : ndarray (C, nq, 3, L)
        ``∂^o R_k · E_el`` (rows of the element block of the assembled E), per operator o.
    cK, lam : float
        K_max of Eq. 34 and λ.
    cf_lo, cf_hi : ndarray (C, nq, 3, 8), output
    vterm : ndarray (C, L), output
    """
    C = glo.shape[0]
    nq = glo.shape[1]
    L = glo.shape[3]
    SX = np.empty((6, 3))
    SY = np.empty((6, 3))
    sd = np.empty(6)
    SV = np.empty(6)
    al = np.empty(6)
    al2 = np.empty(6)
    T1 = np.empty((3, 3))
    wl = np.empty(L)
    SV[:] = 0.0
    for c in range(C):
        e = e0 + c
        for l in range(L):
            wl[l] = w[cols[e, l]]
            vterm[c, l] = 0.0
        for k in range(nq):
            omk = om[e, k]
            for d in range(3):
                for t in range(3):
                    SX[d, t] = S_lo[c, k, d, t]
                    SY[d, t] = S_lo[c, k, d, 3 + t]
                    SX[3 + d, t] = S_hi[c, k, d, t]
                    SY[3 + d, t] = S_hi[c, k, d, 3 + t]
            for d in range(6):
                al[d] = 0.0
                al2[d] = 0.0
            for o in range(3):
                cc = _OPS_CC[o]
                so = 3 + o
                for t in range(3):
                    T1[o, t] = 2.0 * cK * lam * SX[so, t] - lam * SY[so, t]
                for d in range(6):
                    s1 = 0.0
                    s2 = 0.0
                    for t in range(3):
                        s1 += SX[d, t] * T1[o, t]
                        s2 += SY[d, t] * SX[so, t]
                    sd[d] = cc * (s1 - lam * s2)
                if with_e2:
                    for d in range(3):
                        s = 0.0
                        s_ = 0.0
                        for l in range(L):
                            vl = wl[l] * V[c, k, o, l]
                            s += glo[c, k, d, l] * vl
                            s_ += ghi[c, k, d, l] * vl
                        SV[d] = 4.0 * cc * s
                        SV[3 + d] = 4.0 * cc * s_
                    for b in range(L):
                        vterm[c, b] += 4.0 * cc * omk * ghi[c, k, o, b] * V[c, k, o, b]
                if o == 0:
                    al[3] += sd[0]
                    al[1] += 2.0 * sd[1]
                    al[0] += sd[3]
                    al2[3] += SV[0]
                    al2[1] += 2.0 * SV[1]
                    al2[0] += SV[3]
                elif o == 2:
                    al[5] += sd[0]
                    al[2] += 2.0 * sd[2]
                    al[0] += sd[5]
                    al2[5] += SV[0]
                    al2[2] += 2.0 * SV[2]
                    al2[0] += SV[5]
                else:
                    al[4] += sd[0]
                    al[1] += sd[2]
                    al[2] += sd[1]
                    al[0] += sd[4]
                    al2[4] += SV[0]
                    al2[1] += SV[2]
                    al2[2] += SV[1]
                    al2[0] += SV[4]
            for d in range(3):
                f = omk * _OPS_CC[d]
                for t in range(3):
                    cf_lo[c, k, d, t] = 0.0
                    cf_lo[c, k, d, 3 + t] = 0.0
                    cf_hi[c, k, d, t] = f * T1[d, t]
                    cf_hi[c, k, d, 3 + t] = f * SX[3 + d, t]
                cf_lo[c, k, d, 6] = omk * al[d]
                cf_hi[c, k, d, 6] = omk * al[3 + d]
                cf_lo[c, k, d, 7] = -omk * al2[d] if with_e2 else 0.0
                cf_hi[c, k, d, 7] = -omk * al2[3 + d] if with_e2 else 0.0


@njit(cache=True)
def scatter_gradient(out, vterm, cols, X, Y, lam, e0, out_e, out_e2):
    """``out_e[a] += X_a·out[b,0:3] − λ Y_a·out[b,3:6] − out[b,6]``, ``out_e2[a] += out[b,7] + vterm[b]``."""
    C = out.shape[0]
    L = out.shape[1]
    for c in range(C):
        e = e0 + c
        for b in range(L):
            a = cols[e, b]
            out_e[a] += (X[a, 0] * out[c, b, 0] + X[a, 1] * out[c, b, 1] + X[a, 2] * out[c, b, 2]
                         - lam * (Y[a, 0] * out[c, b, 3] + Y[a, 1] * out[c, b, 4] + Y[a, 2] * out[c, b, 5])
                         - out[c, b, 6])
            out_e2[a] += out[c, b, 7] + vterm[c, b]


@njit(cache=True)
def design_weight_contract(cols, gb, Rl, Z, Xp, out):
    """``out[cols[k, l]] += gb[k, l] (Z_k·Xp_{cols[k,l]} − Σ_c R[k, c] Z_k·Xp_{cols[k,c]})``.

    ``Σ_k Z_k · (∂D/∂w_b Xp)_k`` (paper 1 A.8 through g_b = N_b / W), for all b at once.
    """
    N, L = cols.shape
    zx = np.empty(L)
    for k in range(N):
        s = 0.0
        for l in range(L):
            a = cols[k, l]
            v = Z[k, 0] * Xp[a, 0] + Z[k, 1] * Xp[a, 1] + Z[k, 2] * Xp[a, 2]
            zx[l] = v
            s += v * Rl[k, l]
        for l in range(L):
            out[cols[k, l]] += gb[k, l] * (zx[l] - s)


@njit(cache=True)
def pattern_weight_contract(cols, gb, Rl, M, scale, out):
    """``out[cols[k, l]] += scale gb[k, l] (M[k, l] − Σ_c R[k, c] M[k, c])`` (⟨M, ∂D/∂w_b⟩ on D's pattern)."""
    N, L = cols.shape
    for k in range(N):
        s = 0.0
        for l in range(L):
            s += M[k, l] * Rl[k, l]
        for l in range(L):
            out[cols[k, l]] += scale * gb[k, l] * (M[k, l] - s)


# ------------------------------------------------------------- symmetric band storage
# Row-major band of a symmetric matrix: ``B[i, d] = A[i, i + d]`` for ``0 <= d <= kd`` (shape (n, kd+1));
# ``B.T`` is LAPACK's lower band layout (``cholesky_banded(B.T, lower=True)``).  Keeps the O(n kd)
# entries of G and E instead of n² dense ones; a row's entries are contiguous.  It is the layout of the
# least-squares core's bands (:mod:`nurbsfit.fit._kernels`, whose ``band_frobenius2`` serves both).

@njit(cache=True)
def gram_band(cols, vals, n, kd):
    """``G = DᵀD`` as a row-major band (n, kd+1); ``D[k, cols[k, a]] = vals[k, a]``, cols increasing per row."""
    N, L = cols.shape
    B = np.zeros((n, kd + 1))
    for k in range(N):
        for a in range(L):
            ca = cols[k, a]
            va = vals[k, a]
            for b in range(a, L):
                B[ca, cols[k, b] - ca] += va * vals[k, b]
    return B


@njit(cache=True)
def band_symm(B, X):
    """``A @ X`` for the symmetric A given by its row-major band; X (n, m)."""
    n, w = B.shape
    m = X.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for c in range(m):
            out[i, c] += B[i, 0] * X[i, c]
        for k in range(1, min(w, n - i)):
            v = B[i, k]
            if v == 0.0:
                continue
            j = i + k
            for c in range(m):
                out[i, c] += v * X[j, c]
                out[j, c] += v * X[i, c]
    return out


@njit(cache=True, fastmath=_FM)
def dg_pattern_band(B, cols, Rl):
    """(D G) on D's pattern, G given by its row-major band: ``M[k, a] = Σ_c G[cols[k,a], cols[k,c]] R[k, c]``."""
    N, L = cols.shape
    M = np.empty((N, L))
    for k in range(N):
        for a in range(L):
            ca = cols[k, a]
            s = 0.0
            for c in range(L):
                cc = cols[k, c]
                if cc >= ca:
                    s += B[ca, cc - ca] * Rl[k, c]
                else:
                    s += B[cc, ca - cc] * Rl[k, c]
            M[k, a] = s
    return M


@njit(cache=True)
def scatter_blocks_band(B, cols, w, blocks, e0):
    """``A[a_l, a_m] += w_{a_l} w_{a_m} blocks[c, l, m]``, ``a = cols[e0 + c]``, into A's row-major band.

    The blocks are symmetric: only their upper entries (``m >= l``; cols increase along ``l``)
    are added.
    """
    C = blocks.shape[0]
    L = blocks.shape[1]
    for c in range(C):
        e = e0 + c
        for l in range(L):
            a = cols[e, l]
            wa = w[a]
            for m in range(l, L):
                b = cols[e, m]
                B[a, b - a] += wa * w[b] * blocks[c, l, m]


@njit(cache=True)
def gather_blocks_band(B, cols, w, e0, e1):
    """Weighted element blocks ``w_{a_l} A[a_l, a_m]``, ``a = cols[e]``, ``e = e0 .. e1-1`` -> (C, L, L),
    from A's row-major band."""
    L = cols.shape[1]
    out = np.empty((e1 - e0, L, L))
    for e in range(e0, e1):
        for l in range(L):
            a = cols[e, l]
            wa = w[a]
            for m in range(L):
                b = cols[e, m]
                if b >= a:
                    out[e - e0, l, m] = wa * B[a, b - a]
                else:
                    out[e - e0, l, m] = wa * B[b, a - b]
    return out



@njit(cache=True, inline="always")
def _sum2(x, n):
    """``Σ_l x[l]``, l < n, in two interleaved partial sums (even, odd l), then added: the order of
    numpy's einsum inner loop (``sum_of_products_contig_contig_outstride0_two``, two-lane) on this
    machine, so that :func:`knot_design_contract` reproduces its bits."""
    a0 = 0.0
    a1 = 0.0
    for l in range(0, n - 1, 2):
        a0 = a0 + x[l]
        a1 = a1 + x[l + 1]
    if n % 2:
        a0 = a0 + x[n - 1]
    return 0.0 + (a0 + a1)


@njit(cache=True)
def knot_design_contract(su, sv, p, q, nv, Bu, Bv, Z1, X1, Z2, X2):
    """Per-point factors of the DOP-I contractions ``<Z, dD Xp>`` for two pairs ``(Z1, X1)``, ``(Z2, X2)``.

    With ``P[k, i, j] = Z_k · Xp[(su_k - p + i) nv + sv_k - q + j]`` (Xp flat (n, 3)):
    ``Ku[k, i] = Σ_j P1[k, i, j] Bv[k, j] + Σ_j P2[k, i, j] Bv[k, j]`` and
    ``Kv[k, j] = Σ_i P1[k, i, j] Bu[k, i] + Σ_i P2[k, i, j] Bu[k, i]``.

    It replaces the numpy version in ``SurfaceModel.knots`` (a gather ``Xp[iu, iv]`` of
    (N, p+1, q+1, 3) and three einsums per pair, ~30 % of a DOP-I evaluation) and does its
    operations in its order: the sums over c and j as numpy's einsum does them (:func:`_sum2`),
    the sum over i (a strided reduction in numpy) in index order.  The results are the same
    bits (``tests/test_fit_gradients_kernels.py`` compares the two on every degree pair).
    """
    N = su.shape[0]
    Ku = np.zeros((N, p + 1))
    Kv = np.zeros((N, q + 1))
    P1 = np.empty((p + 1, q + 1))
    P2 = np.empty((p + 1, q + 1))
    t = np.empty(8)
    for k in range(N):
        base = (su[k] - p) * nv + sv[k] - q
        for i in range(p + 1):
            for j in range(q + 1):
                a = base + i * nv + j
                P1[i, j] = 0.0 + ((Z1[k, 0] * X1[a, 0] + Z1[k, 2] * X1[a, 2]) + Z1[k, 1] * X1[a, 1])
                P2[i, j] = 0.0 + ((Z2[k, 0] * X2[a, 0] + Z2[k, 2] * X2[a, 2]) + Z2[k, 1] * X2[a, 1])
        for i in range(p + 1):
            for j in range(q + 1):
                t[j] = P1[i, j] * Bv[k, j]
            s1 = _sum2(t, q + 1)
            for j in range(q + 1):
                t[j] = P2[i, j] * Bv[k, j]
            Ku[k, i] = s1 + _sum2(t, q + 1)
        for j in range(q + 1):
            s1 = 0.0
            s2 = 0.0
            for i in range(p + 1):
                s1 = s1 + Bu[k, i] * P1[i, j]
                s2 = s2 + Bu[k, i] * P2[i, j]
            Kv[k, j] = s1 + s2
    return Ku, Kv
