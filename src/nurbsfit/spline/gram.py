"""The 1-D Gram matrices of a B-spline basis: ``G[i, j] = ∫ N_i^(a)(u) N_j^(b)(u) du``.

The one routine of the package for these integrals (paper 1 Eq. 24–26 and paper 2 Eq. 16
build their thin-plate and stretching/bending energies as Kronecker sums of them):
Gauss–Legendre quadrature per non-empty knot span, exact for ``p + 1`` points since a
product of two degree-``p`` polynomial pieces has degree ``<= 2p``.  With
``tangents=True`` it also returns the derivatives of every matrix with respect to the
interior knots (used by the knot optimisation, paper 1 §3.3), including the motion of
the Gauss points and weights with the span ends.

The banded numba variant used inside the least-squares hot loop is
``nurbsfit.fit._kernels.gram_matrices``; this routine is its tested reference.
"""

from __future__ import annotations

import numpy as np

from .basis import basis_jet

__all__ = ["gram_1d"]


def _gauss(n):
    xi, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (xi + 1.0), 0.5 * w


def _pair(d):
    if np.ndim(d) == 0:
        return int(d), int(d)
    a, b = d
    return int(a), int(b)


def gram_1d(knots, degree: int, *, derivatives=(0, 1, 2), tangents: bool = False, n_gauss: int | None = None):
    """1-D Gram matrices of basis derivatives and, optionally, their interior-knot derivatives.

    Parameters
    ----------
    knots : (n + p + 1,) float array
        Clamped knot vector (not validated: callers hold a valid one).
    degree : int
        Degree ``p``.
    derivatives : iterable of int or (a, b) pairs
        Which matrices: an int ``d`` means ``∫ N_i^(d) N_j^(d)``, a pair ``(a, b)`` means
        ``∫ N_i^(a) N_j^(b)``.  Derivatives above ``p`` give zero matrices.
    tangents : bool
        Also return the derivatives with respect to the interior knots ``t[p+1+l]``.
    n_gauss : int, optional
        Gauss points per span (default ``p + 1``, exact).

    Returns
    -------
    mats : dict key -> (n, n) float array
        Keyed by the entries of ``derivatives`` as given.
    dmats : dict key -> (r, n, n) float array, or None
        With ``tangents``: ``dmats[key][l] = ∂ mats[key] / ∂ t[p+1+l]``, ``l = 0 .. r-1``
        (``r = n - p - 1`` interior knots).
    """
    t = np.asarray(knots, dtype=np.float64)
    p = int(degree)
    n = t.size - p - 1
    r = n - p - 1
    ng = int(n_gauss) if n_gauss else p + 1
    xi, wg = _gauss(ng)
    spans = np.arange(p, n)
    h = t[spans + 1] - t[spans]
    keep = h > 0
    spans, h = spans[keep], h[keep]
    S = spans.size
    xs = (t[spans][:, None] + h[:, None] * xi[None, :]).ravel()
    ss = np.repeat(spans, ng)
    om = (h[:, None] * wg[None, :]).ravel()
    keys = list(derivatives)
    pairs = [_pair(d) for d in keys]
    dmax = max(max(ab) for ab in pairs)
    _, val, tan = basis_jet(t, p, xs, dmax + 1, tangents=tangents, spans=ss)
    rows = ss[:, None] - p + np.arange(p + 1)[None, :]  # (Q, p+1) global basis index
    if tangents:
        M = 2 * p
        # local knot m is global knot s-p+1+m; the span ends are m = p-1 and m = p
        dx = np.zeros((xs.size, M))
        dom = np.zeros((xs.size, M))
        xi_full = np.tile(xi, S)
        wg_full = np.tile(wg, S)
        if p > 0:
            dx[:, p - 1] = 1.0 - xi_full
            dx[:, p] = xi_full
            dom[:, p - 1] = -wg_full
            dom[:, p] = wg_full
        gk = ss[:, None] - p + 1 + np.arange(M)[None, :]  # (Q, M) global knot index
        li = gk - (p + 1)  # interior index

        def total(d):  # total knot derivative of N^(d)(x_g(t); t), (Q, p+1, M)
            return tan[:, :, d, :] + val[:, :, d + 1][:, :, None] * dx[:, None, :]

    mats, dmats = {}, {}
    for key, (a, b) in zip(keys, pairs):
        Na, Nb = val[:, :, a], val[:, :, b]
        G = np.zeros((n, n))
        np.add.at(G, (rows[:, :, None], rows[:, None, :]), om[:, None, None] * Na[:, :, None] * Nb[:, None, :])
        mats[key] = G
        if tangents:
            dNa, dNb = total(a), total(b)
            contrib = (dom[:, None, None, :] * (Na[:, :, None] * Nb[:, None, :])[..., None]
                       + om[:, None, None, None] * (dNa[:, :, None, :] * Nb[:, None, :, None]
                                                     + Na[:, :, None, None] * dNb[:, None, :, :]))
            dG = np.zeros((r, n, n))
            for m in range(2 * p):
                ok = (li[:, m] >= 0) & (li[:, m] < r)
                if ok.any():
                    np.add.at(dG, (li[ok, m][:, None, None], rows[ok][:, :, None], rows[ok][:, None, :]),
                              contrib[ok, :, :, m])
            dmats[key] = dG
    return mats, (dmats if tangents else None)
