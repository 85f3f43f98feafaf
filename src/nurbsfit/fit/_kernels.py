"""numba kernels of the least-squares core (paper 1, §3.1, Eq. 20–30).

Pure numba (no LAPACK inside), ``cache=True``, free of validation: the callers in
:mod:`nurbsfit.fit.lsq` check the inputs.  Every kernel has a plain numpy/scipy
reference in ``tests/test_fit_kernels.py`` (loop twins of the BLAS paths in ``tests/_oracles.py``).

Conventions
-----------
* A knot vector ``t`` of degree ``p`` has ``n = len(t) - p - 1`` basis functions; its
  knot intervals are numbered ``i = 0 .. n - p - 1`` (interval ``i`` is
  ``[t[i + p], t[i + p + 1])``, where the basis functions ``i .. i + p`` are nonzero).
* A "cell" is a pair (interval in the first direction, interval in the second).
* Local coordinate in an interval: ``s = (x - mid) / half`` in ``[-1, 1]``.
* Moments are Chebyshev moments ``sum_k T_m(s_k) T_l(t_k)`` per cell: a product of two
  basis functions is a polynomial of degree ``2p`` on an interval, so its sum over the
  points of a cell is an exact linear combination of these moments (well conditioned,
  since Chebyshev coefficients of a function bounded by 1 on ``[-1, 1]`` are bounded by 2).
* Banded matrices use LAPACK's lower band layout stored C-ordered as ``(n, kd + 1)``:
  ``band[k, d] = A[k + d, k]`` (passing ``band.T`` to ``dpbtrf(lower=1)`` needs no copy).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..spline._kernels import ders_basis_funs_w  # noqa: F401  (The NURBS Book A2.2/A2.3, shared)

__all__ = [
    "span_table", "find_span", "basis_funs", "ders_basis_funs", "chebyshev_coefficients",
    "product_coefficients", "gram_matrices", "accumulate_moments",
    "assemble_rhs_moments", "scatter_first_contraction", "scatter_band", "add_scaled_energy", "energy_quadratic", "band_frobenius2",
    "assemble_rational", "assemble_rational_energy", "evaluate_surface_ders",
    "project_points", "basis_pass", "point_residuals",
]


# --------------------------------------------------------------------------- spans
@njit(cache=True)
def span_table(t, p, nbins):
    """Table ``tab[b]`` = knot interval index (``i + p`` form) at the left edge of bin ``b``.

    Lookup by table then a short linear walk (``docs/performance.md``, "Span lookup":
    ~2 ns vs ~30 ns for a binary search, The NURBS Book A2.1).  Bins cover ``[t[p], t[n]]``.
    """
    n = t.shape[0] - p - 1
    lo = t[p]
    hi = t[n]
    tab = np.empty(nbins, np.int64)
    s = p
    for b in range(nbins):
        x = lo + (hi - lo) * b / nbins
        while s < n - 1 and x >= t[s + 1]:
            s += 1
        tab[b] = s
    return tab


@njit(cache=True, inline="always")
def find_span(t, p, n, tab, lo, scale, x):
    """Knot span ``s`` with ``t[s] <= x < t[s+1]`` (``s = n-1`` at the right end), The NURBS Book A2.1."""
    b = int((x - lo) * scale)
    nb = tab.shape[0]
    if b < 0:
        b = 0
    elif b >= nb:
        b = nb - 1
    s = tab[b]
    while s < n - 1 and x >= t[s + 1]:
        s += 1
    while s > p and x < t[s]:
        s -= 1
    return s


@njit(cache=True, inline="always")
def basis_funs(t, p, s, x, out, left, right):
    """The ``p + 1`` nonzero basis functions at ``x`` in span ``s`` (The NURBS Book A2.2)."""
    out[0] = 1.0
    for j in range(1, p + 1):
        left[j] = x - t[s + 1 - j]
        right[j] = t[s + j] - x
        saved = 0.0
        for r in range(j):
            temp = out[r] / (right[r + 1] + left[j - r])
            out[r] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        out[j] = saved


@njit(cache=True)
def ders_basis_funs(t, p, s, x, nd, ders):
    """Basis functions and derivatives up to ``nd`` at ``x`` in span ``s`` (The NURBS Book A2.3).

    ``ders`` : (nd + 1, p + 1) output, ``ders[k, j]`` = k-th derivative of N_{s-p+j}.
    """
    ndu = np.empty((p + 1, p + 1))
    left = np.empty(p + 1)
    right = np.empty(p + 1)
    a = np.empty((2, p + 1))
    ders_basis_funs_w(t, p, s, x, nd, ders, ndu, left, right, a)


# ------------------------------------------------------------- per-span polynomials
@njit(cache=True)
def chebyshev_coefficients(t, p, nodes, tmat):
    """Chebyshev coefficients of the nonzero basis functions on every knot interval.

    Interpolation at the ``p + 1`` Chebyshev points of the first kind is exact for a
    polynomial of degree ``p``.  ``nodes`` (p+1,) are ``cos(pi (j + 1/2) / (p + 1))``,
    ``tmat[m, j] = T_m(nodes[j])``.

    Returns
    -------
    c : (n - p, p + 1, p + 1) ``c[i, a, m]``: coefficient of T_m of N_{i+a} on interval i
        (zero for an empty interval).
    mid, inv_half : (n - p,) centre and inverse half-width of each interval (0 if empty).
    """
    n = t.shape[0] - p - 1
    ns = n - p
    c = np.zeros((ns, p + 1, p + 1))
    mid = np.zeros(ns)
    ih = np.zeros(ns)
    vals = np.empty(p + 1)
    left = np.empty(p + 1)
    right = np.empty(p + 1)
    for i in range(ns):
        s = i + p
        a0 = t[s]
        a1 = t[s + 1]
        if a1 <= a0:
            continue
        mid[i] = 0.5 * (a0 + a1)
        half = 0.5 * (a1 - a0)
        ih[i] = 1.0 / half
        for j in range(p + 1):
            x = mid[i] + half * nodes[j]
            basis_funs(t, p, s, x, vals, left, right)
            for a in range(p + 1):
                for m in range(p + 1):
                    c[i, a, m] += vals[a] * tmat[m, j]
        for a in range(p + 1):
            c[i, a, 0] *= 1.0 / (p + 1)
            for m in range(1, p + 1):
                c[i, a, m] *= 2.0 / (p + 1)
    return c, mid, ih


@njit(cache=True)
def product_coefficients(c):
    """Chebyshev coefficients of products N_a N_b per interval: (ns, p+1, p+1, 2p+1).

    ``T_m T_n = (T_{m+n} + T_{|m-n|}) / 2``.
    """
    ns, p1, _ = c.shape
    p = p1 - 1
    out = np.zeros((ns, p1, p1, 2 * p + 1))
    for i in range(ns):
        for a in range(p1):
            for b in range(a, p1):
                for m in range(p1):
                    cam = c[i, a, m]
                    if cam == 0.0:
                        continue
                    for k in range(p1):
                        v = 0.5 * cam * c[i, b, k]
                        out[i, a, b, m + k] += v
                        out[i, a, b, abs(m - k)] += v
                for k in range(2 * p + 1):
                    out[i, b, a, k] = out[i, a, b, k]
    return out


@njit(cache=True)
def gram_matrices(t, p, gx, gw):
    """1-D Gram matrices of basis derivatives, banded: (3, n, p + 1).

    ``out[r, a, d] = integral of N_a^(r) N_{a+d}^(r)`` over the domain, r = 0, 1, 2,
    exact by Gauss–Legendre per knot interval (``gx, gw``: nodes and weights on
    [-1, 1] with at least p + 1 points; products of degree <= 2p); paper 1 Eq. 25
    through its Kronecker factors.
    """
    n = t.shape[0] - p - 1
    out = np.zeros((3, n, p + 1))
    ders = np.zeros((3, p + 1))
    ndu = np.empty((p + 1, p + 1))
    left = np.empty(p + 1)
    right = np.empty(p + 1)
    aw = np.empty((2, p + 1))
    nd = 2 if p >= 2 else p
    for s in range(p, n):
        a0 = t[s]
        a1 = t[s + 1]
        if a1 <= a0:
            continue
        half = 0.5 * (a1 - a0)
        mid = 0.5 * (a0 + a1)
        for g in range(gx.shape[0]):
            x = mid + half * gx[g]
            w = gw[g] * half
            for k in range(3):
                for j in range(p + 1):
                    ders[k, j] = 0.0
            ders_basis_funs_w(t, p, s, x, nd, ders, ndu, left, right, aw)
            for r in range(3):
                for a in range(p + 1):
                    va = ders[r, a] * w
                    if va == 0.0:
                        continue
                    for b in range(a, p + 1):
                        out[r, s - p + a, b - a] += va * ders[r, b]
    return out


# ----------------------------------------------------------- B-spline (moment) path
@njit(cache=True)
def accumulate_moments(a, b, xyz, ta, pa, taba, mida, iha, tb, pb, tabb, midb, ihb, mu, mx, cnt):
    """One pass over the points: Chebyshev moments per cell (paper 1 Eq. 27–29 via moments).

    Parameters
    ----------
    a, b : (N,) parameters in the first and second direction (fastest when sorted by ``a``:
        the first direction's span is then found by a forward walk).
    xyz : (N, 3) target points.
    ta, pa, taba, mida, iha : knots, degree, span table, interval centres and inverse
        half-widths of the first direction (same for ``tb...``).

    Outputs (accumulated, must be zero on entry)
    -------------------------------------------
    mu : (nsa, 2pa+1, nsb, 2pb+1)  sum T_m(s) T_l(t) (this layout makes a row of cells
        one matrix for the BLAS contraction)
    mx : (nsa, nsb, pa+1, pb+1, 3) sum (x, y, z) T_m(s) T_l(t)
    cnt : (nsa, nsb) int64 number of points per cell
    """
    n = a.shape[0]
    na = ta.shape[0] - pa - 1
    nb = tb.shape[0] - pb - 1
    loa = ta[pa]
    sca = taba.shape[0] / (ta[na] - loa)
    lob = tb[pb]
    scb = tabb.shape[0] / (tb[nb] - lob)
    ma = 2 * pa + 1
    mb = 2 * pb + 1
    Ta = np.empty(ma)
    Tb = np.empty(mb)
    si = pa
    for k in range(n):
        x = a[k]
        y = b[k]
        if x < ta[si]:
            si = find_span(ta, pa, na, taba, loa, sca, x)
        while si < na - 1 and x >= ta[si + 1]:
            si += 1
        sj = find_span(tb, pb, nb, tabb, lob, scb, y)
        i = si - pa
        j = sj - pb
        s = (x - mida[i]) * iha[i]
        u = (y - midb[j]) * ihb[j]
        Ta[0] = 1.0
        Ta[1] = s
        s2 = s + s
        for m in range(2, ma):
            Ta[m] = s2 * Ta[m - 1] - Ta[m - 2]
        Tb[0] = 1.0
        Tb[1] = u
        u2 = u + u
        for m in range(2, mb):
            Tb[m] = u2 * Tb[m - 1] - Tb[m - 2]
        X = xyz[k, 0]
        Y = xyz[k, 1]
        Z = xyz[k, 2]
        for m in range(ma):
            tm = Ta[m]
            for l in range(mb):
                mu[i, m, j, l] += tm * Tb[l]
        for m in range(pa + 1):
            tm = Ta[m]
            for l in range(pb + 1):
                w = tm * Tb[l]
                mx[i, j, m, l, 0] += w * X
                mx[i, j, m, l, 1] += w * Y
                mx[i, j, m, l, 2] += w * Z
        cnt[i, j] += 1


@njit(cache=True)
def scatter_first_contraction(T, pairs, nsb, mb, H):
    """H[i+a, b-a] += T[i, q] for the pairs q = (a, b), b >= a: the first-direction contraction summed over cells.

    ``T`` : (nsa, n_pairs, nsb*mb) = Cua[i, pairs] @ mu[i] per row of cells (a BLAS product);
    ``pairs`` : (n_pairs, 2) int64; ``H`` : (na, pa+1, nsb*mb).  Step 1 of
    the loop assembly (``tests/_oracles.assemble_band_moments``) in matrix form.
    """
    nsa = T.shape[0]
    w = nsb * mb
    for i in range(nsa):
        for q in range(pairs.shape[0]):
            aa = pairs[q, 0]
            bb = pairs[q, 1]
            src = T[i, q]
            dst = H[i + aa, bb - aa]
            for k in range(w):
                dst[k] += src[k]


@njit(cache=True)
def scatter_band(O, pa, pb, na, nb, band):
    """band[ia*nb + j + c, du*nb + d - c] += O[j, ia(pa+1)+du, c(pb+1)+d] (lower band of G).

    ``O`` : (nsb, na*(pa+1), (pb+1)²) = H_j @ Cub_jᵀ (a BLAS product).  Step 2 of
    the loop assembly (``tests/_oracles.assemble_band_moments``) in matrix form; loops ordered for locality in the band.
    """
    nsb = O.shape[0]
    for ia in range(na):
        for du in range(pa + 1):
            if ia + du >= na:
                break
            r = ia * (pa + 1) + du
            for j in range(nsb):
                row = O[j, r]
                for c in range(pb + 1):
                    k1 = ia * nb + j + c
                    d0 = c if du == 0 else 0
                    base = du * nb - c
                    for d in range(d0, pb + 1):
                        band[k1, base + d] += row[c * (pb + 1) + d]


@njit(cache=True)
def assemble_rhs_moments(mx, cnt, ca, cb, pa, pb, na, nb, rhs):
    """Dᵀb (paper 1 Eq. 27–28) from the cell moments; ``rhs`` (na*nb, 3) zeroed on entry."""
    nsa = mx.shape[0]
    nsb = mx.shape[1]
    Y = np.empty((pb + 1, 3))
    for i in range(nsa):
        for j in range(nsb):
            if cnt[i, j] == 0:
                continue
            for aa in range(pa + 1):
                for l in range(pb + 1):
                    Y[l, 0] = 0.0
                    Y[l, 1] = 0.0
                    Y[l, 2] = 0.0
                for m in range(pa + 1):
                    c = ca[i, aa, m]
                    for l in range(pb + 1):
                        Y[l, 0] += c * mx[i, j, m, l, 0]
                        Y[l, 1] += c * mx[i, j, m, l, 1]
                        Y[l, 2] += c * mx[i, j, m, l, 2]
                for cc in range(pb + 1):
                    k = (i + aa) * nb + j + cc
                    v0 = 0.0
                    v1 = 0.0
                    v2 = 0.0
                    for l in range(pb + 1):
                        w = cb[j, cc, l]
                        v0 += w * Y[l, 0]
                        v1 += w * Y[l, 1]
                        v2 += w * Y[l, 2]
                    rhs[k, 0] += v0
                    rhs[k, 1] += v1
                    rhs[k, 2] += v2


# ------------------------------------------------------------------- energy (E)
@njit(cache=True)
def add_scaled_energy(band, ga, gb, pa, pb, na, nb, lam):
    """band += lam * E, E = A + 2B + C (paper 1 Eq. 24–26) as Kronecker products.

    ``E = Ga2 ⊗ Gb0 + 2 Ga1 ⊗ Gb1 + Ga0 ⊗ Gb2`` with banded 1-D Gram matrices
    ``ga`` (3, na, pa+1), ``gb`` (3, nb, pb+1) from :func:`gram_matrices`.
    """
    for ia in range(na):
        for du in range(pa + 1):
            ja = ia + du
            if ja >= na:
                break
            a0 = ga[0, ia, du]
            a1 = ga[1, ia, du]
            a2 = ga[2, ia, du]
            for ib in range(nb):
                k1 = ia * nb + ib
                lo = 0 if du == 0 else -pb
                for dv in range(lo, pb + 1):
                    jb = ib + dv
                    if jb < 0 or jb >= nb:
                        continue
                    if dv >= 0:
                        b0 = gb[0, ib, dv]
                        b1 = gb[1, ib, dv]
                        b2 = gb[2, ib, dv]
                    else:
                        b0 = gb[0, jb, -dv]
                        b1 = gb[1, jb, -dv]
                        b2 = gb[2, jb, -dv]
                    band[k1, du * nb + dv] += lam * (a2 * b0 + 2.0 * a1 * b1 + a0 * b2)


@njit(cache=True, fastmath={"reassoc", "contract"})
def _sym_band_matvec(g, x, out):
    """out = M x for a symmetric 1-D banded ``g`` (n, p+1) (upper diagonals) and x (n, k)."""
    n, p1 = g.shape
    k = x.shape[1]
    for i in range(n):
        for c in range(k):
            out[i, c] = g[i, 0] * x[i, c]
    for i in range(n):
        for d in range(1, p1):
            j = i + d
            if j >= n:
                break
            v = g[i, d]
            for c in range(k):
                out[i, c] += v * x[j, c]
                out[j, c] += v * x[i, c]


@njit(cache=True, fastmath={"reassoc", "contract"})
def energy_quadratic(ga, gb, X):
    """Sum over x, y, z of Xᵀ E X (paper 1 Eq. 24) for X (na, nb, 3), Kronecker form.

    ``kron(U, V) vec(X) = U X Vᵀ`` for row-major vec; the trace is taken per coordinate.
    """
    na, nb, _ = X.shape
    tot = 0.0
    ua = np.empty((na, nb))
    uv = np.empty((nb, na))
    for c in range(3):
        Xc = np.ascontiguousarray(X[:, :, c])
        XcT = np.ascontiguousarray(Xc.T)
        for (ra, rb, w) in ((2, 0, 1.0), (1, 1, 2.0), (0, 2, 1.0)):
            _sym_band_matvec(ga[ra], Xc, ua)          # U X   (na, nb)
            _sym_band_matvec(gb[rb], XcT, uv)         # V Xᵀ  (nb, na)
            # trace(Xᵀ U X V) = sum_{i,j} (U X)[i,j] (X V)[i,j] ; (X V)[i,j] = (V Xᵀ)[j,i]
            s = 0.0
            for i in range(na):
                for j in range(nb):
                    s += ua[i, j] * uv[j, i]
            tot += w * s
    return tot


@njit(cache=True, fastmath={"reassoc", "contract"})
def energy_frobenius2(ga, gb):
    """‖E‖_F² = Σ_{s,t} c_s c_t ⟨Ga_s, Ga_t⟩⟨Gb_s, Gb_t⟩ from the 1-D Gram factors (paper 1 Eq. 30).

    Terms s, t over (Ga2⊗Gb0, 2 Ga1⊗Gb1, Ga0⊗Gb2); ⟨X, Y⟩ = trace(XᵀY) of symmetric
    banded matrices.
    """
    ia = np.zeros((3, 3))
    ib = np.zeros((3, 3))
    for g, out in ((ga, ia), (gb, ib)):
        n, w = g.shape[1], g.shape[2]
        for r in range(3):
            for s in range(r, 3):
                acc = 0.0
                for k in range(n):
                    acc += g[r, k, 0] * g[s, k, 0]
                    for d in range(1, w):
                        acc += 2.0 * g[r, k, d] * g[s, k, d]
                out[r, s] = acc
                out[s, r] = acc
    ra = (2, 1, 0)
    rb = (0, 1, 2)
    cw = (1.0, 2.0, 1.0)
    tot = 0.0
    for x in range(3):
        for y in range(3):
            tot += cw[x] * cw[y] * ia[ra[x], ra[y]] * ib[rb[x], rb[y]]
    return tot


@njit(cache=True, fastmath={"reassoc", "contract"})
def band_frobenius2(band):
    """Squared Frobenius norm of a symmetric matrix in lower band form."""
    n, w = band.shape
    s0 = 0.0
    s1 = 0.0
    for k in range(n):
        s0 += band[k, 0] * band[k, 0]
        for d in range(1, w):
            s1 += band[k, d] * band[k, d]
    return s0 + 2.0 * s1


# ------------------------------------------------------------- rational (NURBS) path
@njit(cache=True, fastmath={"reassoc", "contract"})
def assemble_rational(a, b, xyz, ta, pa, taba, tb, pb, tabb, w, band, rhs, cnt):
    """G and Dᵀb for the rational basis R = N w / W (paper 1 Eq. 2, 27–29), per point.

    ``w`` : (na, nb) weights; ``band`` (na*nb, kd+1), ``rhs`` (na*nb, 3), ``cnt``
    (nsa, nsb) accumulated (zero on entry).
    """
    n = a.shape[0]
    na = ta.shape[0] - pa - 1
    nb = tb.shape[0] - pb - 1
    loa = ta[pa]
    sca = taba.shape[0] / (ta[na] - loa)
    lob = tb[pb]
    scb = tabb.shape[0] / (tb[nb] - lob)
    Na = np.empty(pa + 1)
    Nb = np.empty(pb + 1)
    la = np.empty(pa + 1)
    ra = np.empty(pa + 1)
    lb = np.empty(pb + 1)
    rb = np.empty(pb + 1)
    nl = (pa + 1) * (pb + 1)
    R = np.empty(nl)
    kk = np.empty(nl, np.int64)
    for k in range(n):
        si = find_span(ta, pa, na, taba, loa, sca, a[k])
        sj = find_span(tb, pb, nb, tabb, lob, scb, b[k])
        basis_funs(ta, pa, si, a[k], Na, la, ra)
        basis_funs(tb, pb, sj, b[k], Nb, lb, rb)
        i0 = si - pa
        j0 = sj - pb
        W = 0.0
        q = 0
        for aa in range(pa + 1):
            for bb in range(pb + 1):
                v = Na[aa] * Nb[bb] * w[i0 + aa, j0 + bb]
                R[q] = v
                kk[q] = (i0 + aa) * nb + j0 + bb
                W += v
                q += 1
        iw = 1.0 / W
        for q in range(nl):
            R[q] *= iw
        X = xyz[k, 0]
        Y = xyz[k, 1]
        Z = xyz[k, 2]
        for q in range(nl):
            rq = R[q]
            k1 = kk[q]
            rhs[k1, 0] += rq * X
            rhs[k1, 1] += rq * Y
            rhs[k1, 2] += rq * Z
            for q2 in range(q, nl):
                band[k1, kk[q2] - k1] += rq * R[q2]
        cnt[i0, j0] += 1


@njit(cache=True)
def assemble_rational_energy(ta, pa, tb, pb, w, gxa, gwa, gxb, gwb, eband):
    """E = A + 2B + C (paper 1 Eq. 24–26) of the rational basis by element-wise 2-D Gauss quadrature.

    Quotient rule for R = N w / W up to second derivatives; ``eband`` (na*nb, kd+1)
    accumulated (zero on entry).
    """
    na = ta.shape[0] - pa - 1
    nb = tb.shape[0] - pb - 1
    da = np.zeros((3, pa + 1))
    db = np.zeros((3, pb + 1))
    nl = (pa + 1) * (pb + 1)
    R = np.empty(nl)
    Ru = np.empty(nl)
    Rv = np.empty(nl)
    Ruu = np.empty(nl)
    Ruv = np.empty(nl)
    Rvv = np.empty(nl)
    kk = np.empty(nl, np.int64)
    nda = 2 if pa >= 2 else pa
    ndb = 2 if pb >= 2 else pb
    wa = (np.empty((pa + 1, pa + 1)), np.empty(pa + 1), np.empty(pa + 1), np.empty((2, pa + 1)))
    wb = (np.empty((pb + 1, pb + 1)), np.empty(pb + 1), np.empty(pb + 1), np.empty((2, pb + 1)))
    for si in range(pa, na):
        if ta[si + 1] <= ta[si]:
            continue
        ha = 0.5 * (ta[si + 1] - ta[si])
        ma = 0.5 * (ta[si + 1] + ta[si])
        for sj in range(pb, nb):
            if tb[sj + 1] <= tb[sj]:
                continue
            hb = 0.5 * (tb[sj + 1] - tb[sj])
            mb = 0.5 * (tb[sj + 1] + tb[sj])
            for ga in range(gxa.shape[0]):
                x = ma + ha * gxa[ga]
                for r in range(3):
                    for c in range(pa + 1):
                        da[r, c] = 0.0
                ders_basis_funs_w(ta, pa, si, x, nda, da, wa[0], wa[1], wa[2], wa[3])
                for gb in range(gxb.shape[0]):
                    y = mb + hb * gxb[gb]
                    wq = gwa[ga] * gwb[gb] * ha * hb
                    for r in range(3):
                        for c in range(pb + 1):
                            db[r, c] = 0.0
                    ders_basis_funs_w(tb, pb, sj, y, ndb, db, wb[0], wb[1], wb[2], wb[3])
                    W = 0.0
                    Wu = 0.0
                    Wv = 0.0
                    Wuu = 0.0
                    Wuv = 0.0
                    Wvv = 0.0
                    q = 0
                    for aa in range(pa + 1):
                        for bb in range(pb + 1):
                            ww = w[si - pa + aa, sj - pb + bb]
                            kk[q] = (si - pa + aa) * nb + sj - pb + bb
                            R[q] = da[0, aa] * db[0, bb] * ww
                            Ru[q] = da[1, aa] * db[0, bb] * ww
                            Rv[q] = da[0, aa] * db[1, bb] * ww
                            Ruu[q] = da[2, aa] * db[0, bb] * ww
                            Ruv[q] = da[1, aa] * db[1, bb] * ww
                            Rvv[q] = da[0, aa] * db[2, bb] * ww
                            W += R[q]
                            Wu += Ru[q]
                            Wv += Rv[q]
                            Wuu += Ruu[q]
                            Wuv += Ruv[q]
                            Wvv += Rvv[q]
                            q += 1
                    iw = 1.0 / W
                    for q in range(nl):
                        r0 = R[q] * iw
                        ru = (Ru[q] - r0 * Wu) * iw
                        rv = (Rv[q] - r0 * Wv) * iw
                        Ruu[q] = (Ruu[q] - 2.0 * ru * Wu - r0 * Wuu) * iw
                        Ruv[q] = (Ruv[q] - ru * Wv - rv * Wu - r0 * Wuv) * iw
                        Rvv[q] = (Rvv[q] - 2.0 * rv * Wv - r0 * Wvv) * iw
                    for q in range(nl):
                        k1 = kk[q]
                        e1 = Ruu[q] * wq
                        e2 = Ruv[q] * wq
                        e3 = Rvv[q] * wq
                        for q2 in range(q, nl):
                            eband[k1, kk[q2] - k1] += e1 * Ruu[q2] + 2.0 * e2 * Ruv[q2] + e3 * Rvv[q2]


# ------------------------------------------------------------- surface evaluation
@njit(cache=True, inline="always")
def _binom(n, k):
    r = 1.0
    for i in range(1, k + 1):
        r = r * (n - k + i) / i
    return r


@njit(cache=True)
def _surface_point_ders(tu, p, nu, tabu, lou, scu, tv, q, nv, tabv, lov, scv, Pw, u, v, nd,
                        du, dv, A, S, wu, wv):
    """S[a, b] = d^(a+b) S / du^a dv^b at one point, a + b <= nd (The NURBS Book A3.6, A4.4)."""
    su = find_span(tu, p, nu, tabu, lou, scu, u)
    sv = find_span(tv, q, nv, tabv, lov, scv, v)
    du[:, :] = 0.0
    dv[:, :] = 0.0
    ders_basis_funs_w(tu, p, su, u, min(nd, p), du, wu[0], wu[1], wu[2], wu[3])
    ders_basis_funs_w(tv, q, sv, v, min(nd, q), dv, wv[0], wv[1], wv[2], wv[3])
    A[:, :, :] = 0.0
    for a in range(p + 1):
        for b in range(q + 1):
            cp = Pw[su - p + a, sv - q + b]
            for ka in range(nd + 1):
                fa = du[ka, a]
                if fa == 0.0:
                    continue
                for kb in range(nd + 1 - ka):
                    f = fa * dv[kb, b]
                    for c in range(4):
                        A[ka, kb, c] += f * cp[c]
    w0 = A[0, 0, 3]
    for ka in range(nd + 1):
        for kb in range(nd + 1 - ka):
            for c in range(3):
                val = A[ka, kb, c]
                for j in range(1, kb + 1):
                    val -= _binom(kb, j) * A[0, j, 3] * S[ka, kb - j, c]
                for i in range(1, ka + 1):
                    val -= _binom(ka, i) * A[i, 0, 3] * S[ka - i, kb, c]
                    for j in range(1, kb + 1):
                        val -= _binom(ka, i) * _binom(kb, j) * A[i, j, 3] * S[ka - i, kb - j, c]
                S[ka, kb, c] = val / w0


@njit(cache=True)
def evaluate_surface_ders(tu, p, tv, q, Pw, u, v, nd, out):
    """Points and derivatives of a (rational) surface, The NURBS Book A3.6 + A4.4.

    ``Pw`` : (nu, nv, 4) homogeneous control points (w x, w y, w z, w);
    ``out`` : (N, nd+1, nd+1, 3) with ``out[k, a, b] = d^(a+b) S / du^a dv^b`` for
    ``a + b <= nd`` (nd <= 2; other entries untouched).
    """
    nu = tu.shape[0] - p - 1
    nv = tv.shape[0] - q - 1
    tabu = span_table(tu, p, 4 * (nu - p) + 4)
    tabv = span_table(tv, q, 4 * (nv - q) + 4)
    lou = tu[p]
    scu = tabu.shape[0] / (tu[nu] - lou)
    lov = tv[q]
    scv = tabv.shape[0] / (tv[nv] - lov)
    du = np.zeros((nd + 1, p + 1))
    dv = np.zeros((nd + 1, q + 1))
    A = np.zeros((nd + 1, nd + 1, 4))
    wu = (np.empty((p + 1, p + 1)), np.empty(p + 1), np.empty(p + 1), np.empty((2, p + 1)))
    wv = (np.empty((q + 1, q + 1)), np.empty(q + 1), np.empty(q + 1), np.empty((2, q + 1)))
    for k in range(u.shape[0]):
        _surface_point_ders(tu, p, nu, tabu, lou, scu, tv, q, nv, tabv, lov, scv, Pw, u[k], v[k],
                            nd, du, dv, A, out[k], wu, wv)


@njit(cache=True)
def project_points(tu, p, tv, q, Pw, Q, u0, v0, max_iter, tol):
    """Closest points on the surface by Newton's method from (u0, v0) (The NURBS Book §6.1).

    Minimises |S(u, v) - Q|² with the full Hessian (Gauss–Newton where that is not
    positive definite), clamped to the domain; the result is never worse than the
    starting point.

    Returns
    -------
    dist : (N,) distances;  u, v : (N,) parameters of the closest points.
    """
    n = Q.shape[0]
    nu = tu.shape[0] - p - 1
    nv = tv.shape[0] - q - 1
    tabu = span_table(tu, p, 4 * (nu - p) + 4)
    tabv = span_table(tv, q, 4 * (nv - q) + 4)
    lou = tu[p]
    scu = tabu.shape[0] / (tu[nu] - lou)
    lov = tv[q]
    scv = tabv.shape[0] / (tv[nv] - lov)
    hi_u = tu[nu]
    hi_v = tv[nv]
    du = np.zeros((3, p + 1))
    dv = np.zeros((3, q + 1))
    A = np.zeros((3, 3, 4))
    S = np.zeros((3, 3, 3))
    wu = (np.empty((p + 1, p + 1)), np.empty(p + 1), np.empty(p + 1), np.empty((2, p + 1)))
    wv = (np.empty((q + 1, q + 1)), np.empty(q + 1), np.empty(q + 1), np.empty((2, q + 1)))
    dist = np.empty(n)
    uo = np.empty(n)
    vo = np.empty(n)
    for k in range(n):
        u = u0[k]
        v = v0[k]
        best = np.inf
        bu = u
        bv = v
        for it in range(max_iter + 1):
            _surface_point_ders(tu, p, nu, tabu, lou, scu, tv, q, nv, tabv, lov, scv, Pw, u, v,
                                2, du, dv, A, S, wu, wv)
            r0 = S[0, 0, 0] - Q[k, 0]
            r1 = S[0, 0, 1] - Q[k, 1]
            r2 = S[0, 0, 2] - Q[k, 2]
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            if d2 < best:
                best = d2
                bu = u
                bv = v
            if it == max_iter:
                break
            gu = r0 * S[1, 0, 0] + r1 * S[1, 0, 1] + r2 * S[1, 0, 2]
            gv = r0 * S[0, 1, 0] + r1 * S[0, 1, 1] + r2 * S[0, 1, 2]
            huu = S[1, 0, 0] ** 2 + S[1, 0, 1] ** 2 + S[1, 0, 2] ** 2
            huv = S[1, 0, 0] * S[0, 1, 0] + S[1, 0, 1] * S[0, 1, 1] + S[1, 0, 2] * S[0, 1, 2]
            hvv = S[0, 1, 0] ** 2 + S[0, 1, 1] ** 2 + S[0, 1, 2] ** 2
            fuu = huu + r0 * S[2, 0, 0] + r1 * S[2, 0, 1] + r2 * S[2, 0, 2]
            fuv = huv + r0 * S[1, 1, 0] + r1 * S[1, 1, 1] + r2 * S[1, 1, 2]
            fvv = hvv + r0 * S[0, 2, 0] + r1 * S[0, 2, 1] + r2 * S[0, 2, 2]
            det = fuu * fvv - fuv * fuv
            if not (fuu > 0.0 and det > 1e-12 * fuu * fvv):
                fuu = huu
                fuv = huv
                fvv = hvv
                det = fuu * fvv - fuv * fuv
                if det <= 0.0:
                    break
            su = -(fvv * gu - fuv * gv) / det
            sv = -(fuu * gv - fuv * gu) / det
            un = min(max(u + su, lou), hi_u)
            vn = min(max(v + sv, lov), hi_v)
            if abs(un - u) < tol and abs(vn - v) < tol:
                u = un
                v = vn
                _surface_point_ders(tu, p, nu, tabu, lou, scu, tv, q, nv, tabv, lov, scv, Pw, u, v,
                                    0, du, dv, A, S, wu, wv)
                r0 = S[0, 0, 0] - Q[k, 0]
                r1 = S[0, 0, 1] - Q[k, 1]
                r2 = S[0, 0, 2] - Q[k, 2]
                d2 = r0 * r0 + r1 * r1 + r2 * r2
                if d2 < best:
                    best = d2
                    bu = u
                    bv = v
                break
            u = un
            v = vn
        dist[k] = np.sqrt(best)
        uo[k] = bu
        vo[k] = bv
    return dist, uo, vo


# ------------------------------------------------------------- floor and residual
@njit(cache=True)
def basis_pass(a, b, ta, pa, taba, tb, pb, tabb, outa, outb):
    """Basis values at every point in both directions (A2.1 + A2.2): the benchmark floor.

    ``outa`` (N, pa+1), ``outb`` (N, pb+1); returns nothing.
    """
    n = a.shape[0]
    na = ta.shape[0] - pa - 1
    nb = tb.shape[0] - pb - 1
    loa = ta[pa]
    sca = taba.shape[0] / (ta[na] - loa)
    lob = tb[pb]
    scb = tabb.shape[0] / (tb[nb] - lob)
    la = np.empty(pa + 1)
    ra = np.empty(pa + 1)
    lb = np.empty(pb + 1)
    rb = np.empty(pb + 1)
    for k in range(n):
        si = find_span(ta, pa, na, taba, loa, sca, a[k])
        sj = find_span(tb, pb, nb, tabb, lob, scb, b[k])
        basis_funs(ta, pa, si, a[k], outa[k], la, ra)
        basis_funs(tb, pb, sj, b[k], outb[k], lb, rb)


@njit(cache=True)
def point_residuals(a, b, xyz, ta, pa, taba, tb, pb, tabb, Pw, res):
    """Residual vectors S(u_k) - Q_k at the mapped parameters (paper 1 Eq. 20), res (N, 3)."""
    n = a.shape[0]
    na = ta.shape[0] - pa - 1
    nb = tb.shape[0] - pb - 1
    loa = ta[pa]
    sca = taba.shape[0] / (ta[na] - loa)
    lob = tb[pb]
    scb = tabb.shape[0] / (tb[nb] - lob)
    Na = np.empty(pa + 1)
    Nb = np.empty(pb + 1)
    la = np.empty(pa + 1)
    ra = np.empty(pa + 1)
    lb = np.empty(pb + 1)
    rb = np.empty(pb + 1)
    for k in range(n):
        si = find_span(ta, pa, na, taba, loa, sca, a[k])
        sj = find_span(tb, pb, nb, tabb, lob, scb, b[k])
        basis_funs(ta, pa, si, a[k], Na, la, ra)
        basis_funs(tb, pb, sj, b[k], Nb, lb, rb)
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        sw = 0.0
        for aa in range(pa + 1):
            for bb in range(pb + 1):
                f = Na[aa] * Nb[bb]
                cp = Pw[si - pa + aa, sj - pb + bb]
                s0 += f * cp[0]
                s1 += f * cp[1]
                s2 += f * cp[2]
                sw += f * cp[3]
        res[k, 0] = s0 / sw - xyz[k, 0]
        res[k, 1] = s1 / sw - xyz[k, 1]
        res[k, 2] = s2 / sw - xyz[k, 2]
