"""Reference implementations kept as test oracles (not part of the library).

* :func:`weights_numpy`: plain numpy version of ``SurfaceModel.weights`` (DOP-II, paper 1
  Eq. 38; dense G and E, element quadrature in numpy), same results to rounding.
* :func:`dg_pattern`: dense ``(D G)`` on D's pattern (twin of ``_gradients_kernels.dg_pattern_band``).
* :func:`energy_frobenius2`: ``‖E‖_F²`` from the 1-D Gram factors in Python (twin of
  ``_kernels.energy_frobenius2``).
* :func:`assemble_band_moments`: loop version of the B-spline band assembly from cell
  moments (twin of the BLAS path ``lsq._assemble_band``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from nurbsfit.fit._gradients import Evaluation

_OPS = (((2, 0), 1.0), ((1, 1), 2.0), ((0, 2), 1.0))
_DERIVS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))
_CHUNK = 2 ** 16  # entries of a (chunk, nq, L) work array

def _quot(Nd, Wd):
    """Derivatives of g = N/W up to second order (quotient rule; W broadcast against N)."""
    iW = 1.0 / Wd[0, 0]
    wu, wv = Wd[1, 0] * iW, Wd[0, 1] * iW
    g = {(0, 0): Nd[0, 0] * iW}
    g[1, 0] = Nd[1, 0] * iW - g[0, 0] * wu
    g[0, 1] = Nd[0, 1] * iW - g[0, 0] * wv
    g[2, 0] = Nd[2, 0] * iW - 2 * g[1, 0] * wu - g[0, 0] * (Wd[2, 0] * iW)
    g[0, 2] = Nd[0, 2] * iW - 2 * g[0, 1] * wv - g[0, 0] * (Wd[0, 2] * iW)
    g[1, 1] = Nd[1, 1] * iW - g[1, 0] * wv - g[0, 1] * wu - g[0, 0] * (Wd[1, 1] * iW)
    return g


def _element_chunk(self, bu, bv, eu, ev, cols, w, sl):
    """Rational basis pieces on the elements ``sl``: Nd (C, nq, L), wl (C, L), Wd (C, nq, 1), g."""
    p, q = self.p, self.q
    C = eu[sl].size
    Nd, Wd = {}, {}
    wl = w.reshape(-1)[cols[sl]]
    for a, b in _DERIVS:
        A = bu[eu[sl]][:, :, None, :, None, a] * bv[ev[sl]][:, None, :, None, :, b]  # (C, gu, gv, p+1, q+1)
        Nd[a, b] = A.reshape(C, -1, (p + 1) * (q + 1))
        Wd[a, b] = np.matmul(Nd[a, b], wl[:, :, None])
    return Nd, wl, Wd, _quot(Nd, Wd)


def dg_pattern(Gd, cols, Rl):
    """(D G) on D's pattern: ``M[k, a] = Σ_{c ∈ supp k} G[cols[k,a], cols[k,c]] R[k, c]`` (chunked)."""
    N, L = cols.shape
    M = np.empty((N, L))
    step = max(1, _CHUNK // (L * L))
    for i in range(0, N, step):
        c_ = cols[i:i + step]
        M[i:i + step] = np.einsum("kac,kc->ka", Gd[c_[:, :, None], c_[:, None, :]], Rl[i:i + step])
    return M


def _band_from_dense(Hd, kd):
    """Row-major band ``B[i, d] = H[i, i + d]`` (n, kd+1) of a dense symmetric H."""
    n = Hd.shape[0]
    B = np.zeros((n, kd + 1))
    for k in range(min(kd, n - 1) + 1):
        B[:n - k, k] = np.diagonal(Hd, k)
    return B


def weights_numpy(self, interior_u, interior_v, w, *, grad=True) -> Evaluation:
    """Plain numpy reference of ``SurfaceModel.weights`` (``self``: the model; same results to rounding; slower)."""
    p, q = self.p, self.q
    setup = self._weights_setup(interior_u, interior_v, w)
    if isinstance(setup, Evaluation):
        return setup
    tu, tv, nu, nv, w, D, cols, Nb, W = setup   # the same set-up as the compiled path; the oracle is what follows
    n = nu * nv
    N, L = cols.shape
    Gd = (D.T @ D).toarray()
    bu, bv, eu, ev, ecols, om = self._elements(tu, tv, nu, nv)
    nel, nq = om.shape
    step = max(1, _CHUNK // (nq * L))
    chunks = [slice(i, min(i + step, nel)) for i in range(0, nel, step)]
    Ed = np.zeros(n * n)
    flat_idx = (ecols[:, :, None] * n + ecols[:, None, :]).reshape(nel, -1)
    for sl in chunks:
        _, wl, _, g = _element_chunk(self, bu, bv, eu, ev, ecols, w, sl)
        Eel = 0.0
        for ab, cc in _OPS:
            LR = g[ab] * wl[:, None, :]
            Eel = Eel + cc * np.matmul((LR * om[sl][:, :, None]).transpose(0, 2, 1), LR)
        Ed += np.bincount(flat_idx[sl].ravel(), weights=Eel.ravel(), minlength=n * n)
    Ed = Ed.reshape(n, n)
    G2 = float(np.sum(Gd * Gd))
    E2 = float(np.sum(Ed * Ed))
    lam = self._lam(G2, E2)
    DtQ = D.T @ self.Q
    kd = p * nv + q
    cf, reason = self._solve_rowband(_band_from_dense(Gd + lam * Ed, kd))
    if cf is None:
        return Evaluation(np.inf, None, False, reason, None, lam, np.nan, np.nan, np.nan)
    X, r, EX, res2, J, ft, f = self._fit_at(cf, D, DtQ, lambda X_: Ed @ X_, lam)
    if not grad:
        return Evaluation(ft, None, True, "", X.reshape(nu, nv, 3), lam, f, res2, J)
    Y = self._adjoint(cf, D, r, EX, lam)
    DY = D @ Y
    gb = Nb / W[:, None]  # (N, L) = N_b / W at the points
    Rl = gb * w.reshape(-1)[cols]  # D's values on its pattern
    cflat = cols.ravel()

    def acc(idx, vals):
        return np.bincount(idx.ravel(), weights=vals.ravel(), minlength=n)

    def dD_pair(Z, Xp):
        # Σ_k (N_b/W) Z_k · (Xp_b − (D Xp)_k)      (A.8 through g_b = N_b / W)
        ZX = np.einsum("kc,klc->kl", Z, Xp[cols])
        return acc(cflat, gb * (ZX - np.sum(ZX * Rl, axis=1)[:, None]))

    gw = dD_pair(2 * self.a * r - DY, X) + dD_pair(-r, Y)
    lam_var = isinstance(self.smoothing, str) and lam > 0
    if lam_var:
        YEX = float(np.sum(Y * EX))
        coef = self.c * J - YEX
        # <G, dG> = 2 <DG, dD>; (DG)_{k,a} = Σ_{c ∈ supp k} G_{a c} R_{k c} on D's pattern
        M = dg_pattern(Gd, cols, Rl)
        dG2 = acc(cflat, 4.0 * gb * (M - np.sum(Rl * M, axis=1)[:, None]))
        dE2 = np.zeros(n)

    def surf(Nd, wl, Wd, A_loc):
        # rational surface with control values A_loc (C, L, m) or per point (C, nq, L, m)
        if A_loc.ndim == 3:
            Aw = A_loc * wl[:, :, None]
            Ad = {ab: np.matmul(Nd[ab], Aw) for ab in Nd}
        else:
            Aw = A_loc[..., 0] * wl[:, None, :]
            Ad = {ab: np.sum(Nd[ab] * Aw, axis=-1)[..., None] for ab in Nd}
        return _quot(Ad, Wd)

    def dLS_dot(g, AT, S, ab, T):
        # (∂/∂w_b of L S_A)·T at the Gauss points (C, nq, L), L = ∂^ab (A.11–A.13 via g_b = N_b/W);
        # AT = A_b·T (C, nq, L)
        sd = {k: np.sum(S[k] * T, axis=-1)[:, :, None] for k in S}
        if ab == (2, 0):
            return g[2, 0] * (AT - sd[0, 0]) - 2 * g[1, 0] * sd[1, 0] - g[0, 0] * sd[2, 0]
        if ab == (0, 2):
            return g[0, 2] * (AT - sd[0, 0]) - 2 * g[0, 1] * sd[0, 1] - g[0, 0] * sd[0, 2]
        return g[1, 1] * (AT - sd[0, 0]) - g[1, 0] * sd[0, 1] - g[0, 1] * sd[1, 0] - g[0, 0] * sd[1, 1]

    X3, Y3 = X, Y
    for sl in chunks:
        Nd, wl, Wd, g = _element_chunk(self, bu, bv, eu, ev, ecols, w, sl)
        c_ = ecols[sl]
        XL, YL = X3[c_], Y3[c_]
        SX, SY = surf(Nd, wl, Wd, XL), surf(Nd, wl, Wd, YL)
        qv = 0.0
        # cλ d<X, E X> − λ d<Y, E X> = Σ_L c_L Σ_q ω_q [dLS_X·(2cλ S_X − λ S_Y) − λ dLS_Y·S_X]
        for ab, cc in _OPS:
            T1 = 2 * self.c * lam * SX[ab] - lam * SY[ab]
            v = (dLS_dot(g, np.matmul(T1, XL.transpose(0, 2, 1)), SX, ab, T1)
                 - lam * dLS_dot(g, np.matmul(SX[ab], YL.transpose(0, 2, 1)), SY, ab, SX[ab]))
            qv = qv + cc * v
        gw += acc(c_, np.matmul(om[sl][:, None, :], qv)[:, 0, :])
        if lam_var:
            # <E, dE> = 2 Σ_L c_L Σ_q ω_q Σ_a ∂_b(L R_a) (E L R_q)_a, E L R_q from the element block of E
            Eb = Ed[c_[:, :, None], c_[:, None, :]]  # (C, L, L)
            qv = 0.0
            for ab, cc in _OPS:
                LR = g[ab] * wl[:, None, :]
                V = np.matmul(LR, Eb)  # (C, nq, L); Eb symmetric
                SV = surf(Nd, wl, Wd, V[..., None])
                qv = qv + 4.0 * cc * dLS_dot(g, V, SV, ab, np.ones(V.shape[:2] + (1,)))
            dE2 += acc(c_, np.matmul(om[sl][:, None, :], qv)[:, 0, :])
    if lam_var:
        dl = lam * 0.5 * (dG2 / G2 - dE2 / E2)
        gw += dl * coef
    return Evaluation(ft, gw.reshape(nu, nv), True, "", X.reshape(nu, nv, 3), lam, f, res2, J)


def energy_frobenius2(ga, gb):
    """‖E‖_F² = Σ_{s,t} c_s c_t ⟨Ua_s, Ua_t⟩⟨Ub_s, Ub_t⟩ from the 1-D Gram factors (Eq. 30)."""
    terms = ((2, 0, 1.0), (1, 1, 2.0), (0, 2, 1.0))

    def inner(g, i, j):
        x, y = g[i], g[j]
        return float((x[:, 0] * y[:, 0]).sum() + 2.0 * (x[:, 1:] * y[:, 1:]).sum())

    tot = 0.0
    for (ra, rb, ws) in terms:
        for (sa, sb, wt) in terms:
            tot += ws * wt * inner(ga, ra, sa) * inner(gb, rb, sb)
    return tot


@njit(fastmath={"reassoc", "contract"})
def assemble_band_moments(mu, cnt, cua, cub, pa, pb, na, nb, band, H, used):
    """G = DᵀD (paper 1 Eq. 29) in lower band form from the cell moments.

    ``G[(ia,ib),(ja,jb)] = sum_cells sum_{m,l} Cua[i,a,a',m] Cub[j,b,b',l] mu[i,j,m,l]``;
    the first-direction contraction is summed over cells first (array ``H``), then
    contracted with the second direction's product coefficients.

    ``cua`` : (nsa, pa+1, pa+1, 2pa+1) product coefficients; ``band`` (na*nb, kd+1)
    zeroed on entry, ``kd = pa*nb + pb``; linear index ``ia*nb + ib``.  Work arrays
    (zeroed on entry): ``H`` (na, pa+1, nsb, 2pb+1), ``used`` (na, pa+1, nsb) bool.
    """
    nsa = mu.shape[0]
    nsb = mu.shape[2]
    ma = 2 * pa + 1
    mb = 2 * pb + 1
    acc = np.empty(mb)
    for i in range(nsa):
        for j in range(nsb):
            if cnt[i, j] == 0:
                continue
            for aa in range(pa + 1):
                for bb in range(aa, pa + 1):
                    for l in range(mb):
                        acc[l] = 0.0
                    for m in range(ma):
                        c = cua[i, aa, bb, m]
                        for l in range(mb):
                            acc[l] += c * mu[i, m, j, l]
                    h = H[i + aa, bb - aa, j]
                    for l in range(mb):
                        h[l] += acc[l]
                    used[i + aa, bb - aa, j] = True
    for ia in range(na):
        for du in range(pa + 1):
            if ia + du >= na:
                break
            for j in range(nsb):
                if not used[ia, du, j]:
                    continue
                h = H[ia, du, j]
                for c in range(pb + 1):
                    k1 = ia * nb + j + c
                    d0 = c if du == 0 else 0
                    for d in range(d0, pb + 1):
                        cc = cub[j, c, d]
                        v = 0.0
                        for l in range(mb):
                            v += h[l] * cc[l]
                        band[k1, du * nb + d - c] += v
