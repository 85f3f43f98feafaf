"""Objective f̃ (paper 1 Eq. 34) with the control points re-solved (Eq. 27), and its exact
gradient with respect to the interior knots (B-spline) or the weights (NURBS).

This is the model of the deterministic phase (DOP, Eq. 37–38); it uses plain scipy.sparse
and banded LAPACK (a few hundred evaluations per run, not the GA's tens of thousands).

Objective.  For design variables θ (interior knots, or weights):

    H(θ) X = Dᵀ Q,        H = G + λ E,  G = DᵀD,  λ = ‖G‖_F / ‖E‖_F        (Eq. 27, 30)
    f̃(θ) = a ‖D X − Q‖²  +  c λ tr(Xᵀ E X),   a = 1/L_max²,  c = K_max      (Eq. 34)

Why the paper's gradient (Appendix A, control points held fixed) is not the gradient of
f̃.  The envelope argument (∂f̃/∂X = 0 at the solution, so dX/dθ drops out) holds only for
the function the control points minimise.  X minimises f = ‖DX − Q‖² + λ tr(XᵀEX) of
Eq. 20 at fixed λ, not f̃: the two weight the residual and the thin-plate energy
differently (a vs c, equal only if K_max L_max² = 1), so ∂f̃/∂X ≠ 0.  And λ of Eq. 30
itself depends on the knots and the weights through ‖G‖ and ‖E‖.  The exact gradient is
therefore computed with the adjoint of Eq. 27: with

    r = D X − Q,   R = ∂f̃/∂X = 2a Dᵀ r + 2cλ E X,   H Y = R   (one extra solve),

    df̃ = ⟨2a r − D Y, dD X⟩ − ⟨r, dD Y⟩ + cλ d⟨X, E X⟩ − λ d⟨Y, E X⟩
          + dλ (c ⟨X, E X⟩ − ⟨Y, E X⟩),
    dλ = λ (⟨G, dG⟩/‖G‖² − ⟨E, dE⟩/‖E‖²),   ⟨G, dG⟩ = 2 ⟨D G, dD⟩,

where ``d⟨A, E B⟩`` differentiates E only.  The terms ``−D Y``, ``−⟨r, dD Y⟩``,
``−λ d⟨Y, EX⟩`` and the dλ term are the ones Appendix A misses.

Knot derivatives of the basis (the quantity Piegl & Tiller 1998 compute through a knot
inserted once more, A.4–A.7) are obtained here by forward differentiation of the
Cox–de Boor triangle (The NURBS Book A2.2) in truncated-Taylor arithmetic, which gives
the u-derivatives up to order 3 and their exact derivatives with respect to the 2p local
knots in one pass.  E is the Kronecker sum of 1-D Gram matrices (Gauss–Legendre per span);
its knot derivative includes the motion of the Gauss points and weights with the span
ends.  Weight derivatives of the rational basis and of its second derivatives follow
A.8–A.13 (quotient rule, written through g_b = N_b / W); for non-unit weights E is
integrated by element-wise 2-D Gauss quadrature.  The basis jet is
:func:`nurbsfit.spline.basis.basis_jet`, the Gram matrices :func:`nurbsfit.spline.gram.gram_1d`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..spline.basis import basis_jet
from ..spline.gram import gram_1d
from ..spline.knots import clamped_knots, find_spans
from .lsq import factor_banded, merit_tilde, smoothing_weight, solve_banded

__all__ = ["SurfaceModel", "Evaluation", "WeightSystem", "empty_spans"]


def empty_spans(t, p, x) -> np.ndarray:
    """Indices ``s`` of the non-degenerate knot spans that hold none of the parameters ``x``."""
    n = len(t) - p - 1
    counts = np.bincount(find_spans(t, p, x), minlength=n)
    spans = np.arange(p, n)
    nondeg = t[spans + 1] > t[spans]
    return spans[nondeg & (counts[p:n] == 0)]


def _gauss(n):
    xi, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (xi + 1.0), 0.5 * w


@dataclass
class Evaluation:
    """One evaluation of f̃: value, gradient, the solution and its pieces."""

    f_tilde: float
    grad: object
    ok: bool
    reason: str
    control_points: np.ndarray | None
    lam: float
    f: float
    residual_sq: float
    energy: float


class SurfaceModel:
    """f̃ of paper 1 Eq. 34 with X from Eq. 27, for fixed data, degrees and normalisation.

    Parameters
    ----------
    points : ndarray (N, 3)
    uv : ndarray (N, 2)
    degrees : (p1, p2)
    L_max, K_max : float
        Normalisations of Eq. 34.
    smoothing : "paper" | float
        λ of Eq. 30 (``"paper"``) or a fixed value.
    gauss_extra : int
        Gauss points per element and direction for the rational E: degree + 1 + gauss_extra
        (2, as :class:`nurbsfit.fit.lsq.LeastSquaresProblem`, so both compute the same f̃).
    pivot_tol : float
        A pivot ratio ``U_ii² / H_ii`` below this fails the rank check (Eq. 35).
    """

    def __init__(self, points, uv, degrees, *, L_max, K_max, smoothing="paper", gauss_extra=2, pivot_tol=1e-10):
        self.Q = np.ascontiguousarray(points, dtype=float)
        self.uv = np.ascontiguousarray(uv, dtype=float)
        self.p, self.q = int(degrees[0]), int(degrees[1])
        self.l_max = float(L_max)
        self.a = 1.0 / self.l_max ** 2
        self.c = float(K_max)
        self.smoothing = smoothing
        self.gauss_extra = int(gauss_extra)
        self.pivot_tol = pivot_tol

    # ------------------------------------------------------------------ shared pieces
    # The least-squares steps are those of :mod:`nurbsfit.fit.lsq` (λ: smoothing_weight,
    # banded Cholesky + rank check: factor_banded / solve_banded, f̃: merit_tilde); the model
    # assembles D explicitly (the adjoints need it) and adds only the gradient code.
    def _lam(self, G2, E2):
        """λ (Eq. 30 for ``"paper"``, else the fixed value) from ‖G‖_F², ‖E‖_F²."""
        return smoothing_weight(self.smoothing, G2, E2)

    @staticmethod
    def _cho_solve(cf, b):
        return solve_banded(cf, b)

    def _fit_at(self, cf, D, DtQ, apply_E, lam):
        """Control points X of Eq. 27 from the factor of G + λE, and f̃ (Eq. 34) with its pieces.

        Returns ``X, r = D X − Q, E X, ‖r‖², J = ⟨X, E X⟩, f̃, f``; ``apply_E(X)`` gives ``E X``.
        """
        X = self._cho_solve(cf, DtQ)
        r = D @ X - self.Q
        EX = apply_E(X)
        res2 = float(np.sum(r * r))
        J = float(np.sum(X * EX))
        return X, r, EX, res2, J, merit_tilde(res2, J, lam, self.l_max, self.c), res2 + lam * J

    def _adjoint(self, cf, D, r, EX, lam):
        """Y of the adjoint system ``(G + λE) Y = ∂f̃/∂X = 2a Dᵀr + 2cλ E X``."""
        return self._cho_solve(cf, 2 * self.a * (D.T @ r) + 2 * self.c * lam * EX)

    def _design(self, su, Bu, sv, Bv, nu, nv, w=None):
        """Sparse D (N, nu*nv), column iu*nv+iv, and local index arrays."""
        p, q = self.p, self.q
        N = su.size
        iu = su[:, None] - p + np.arange(p + 1)[None, :]
        iv = sv[:, None] - q + np.arange(q + 1)[None, :]
        cols = (iu[:, :, None] * nv + iv[:, None, :]).reshape(N, -1)
        Nb = (Bu[:, :, None] * Bv[:, None, :]).reshape(N, -1)
        if w is None:
            vals, W = Nb, np.ones(N)
        else:
            wl = w.reshape(-1)[cols]
            W = np.sum(Nb * wl, axis=1)
            vals = Nb * wl / W[:, None]
        rows = np.repeat(np.arange(N), cols.shape[1])
        D = sp.csr_array((vals.ravel(), (rows, cols.ravel())), shape=(N, nu * nv))
        return D, cols, Nb, W

    def _design_csr(self, su, Bu, sv, Bv, nu, nv):
        """:meth:`_design` at unit weights, its CSR built straight from the tensor-product pattern.

        Each row's columns are ascending and distinct, so these are the arrays that ``_design``'s
        COO -> CSR conversion gives (the same D, bit for bit, tested), without the conversion
        (~1/6 of a DOP-I evaluation on the demo's 24k points).  Returns ``D, cols (N, L) int64,
        Nb (N, L)``, both C-contiguous (D's data is a view of Nb).
        """
        p, q = self.p, self.q
        N, L = su.size, (p + 1) * (q + 1)
        ju = su[:, None] - p + np.arange(p + 1)[None, :]
        jv = sv[:, None] - q + np.arange(q + 1)[None, :]
        cols = np.ascontiguousarray((ju[:, :, None] * nv + jv[:, None, :]).reshape(N, L), dtype=np.int64)
        Nb = np.ascontiguousarray((Bu[:, :, None] * Bv[:, None, :]).reshape(N, L))
        D = sp.csr_array((Nb.reshape(-1), cols.reshape(-1), np.arange(0, N * L + 1, L, dtype=np.int64)),
                         shape=(N, nu * nv))
        return D, cols, Nb

    # ------------------------------------------------------------------ knots (B-spline)
    def knots(self, interior_u, interior_v, *, grad=True) -> Evaluation:
        """f̃ and ``(∂f̃/∂v^(1) (r1,), ∂f̃/∂v^(2) (r2,))`` at unit weights (DOP-I, Eq. 37)."""
        p, q = self.p, self.q
        tu, tv = clamped_knots(p, interior_u), clamped_knots(q, interior_v)
        nu, nv = len(tu) - p - 1, len(tv) - q - 1
        ru, rv = nu - p - 1, nv - q - 1
        if np.any(np.diff(tu) < 0) or np.any(np.diff(tv) < 0):
            return Evaluation(np.inf, None, False, "knots not non-decreasing", None, np.nan, np.nan, np.nan, np.nan)
        eu, ev = empty_spans(tu, p, self.uv[:, 0]), empty_spans(tv, q, self.uv[:, 1])
        if eu.size or ev.size:
            return Evaluation(np.inf, None, False, f"knot spans with no parameters: u {eu.tolist()}, v {ev.tolist()} (Eq. 35)",
                              None, np.nan, np.nan, np.nan, np.nan)
        su, bu, tgu = basis_jet(tu, p, self.uv[:, 0], 0, tangents=grad)
        sv, bv, tgv = basis_jet(tv, q, self.uv[:, 1], 0, tangents=grad)
        Bu, Bv = bu[:, :, 0], bv[:, :, 0]
        D, cols, Nb_ = self._design_csr(su, Bu, sv, Bv, nu, nv)
        Mu, dMu = gram_1d(tu, p, tangents=grad)
        Mv, dMv = gram_1d(tv, q, tangents=grad)
        terms = [(1.0, 2, 0), (2.0, 1, 1), (1.0, 0, 2)]  # E = K2u⊗M0v + 2 K1u⊗K1v + M0u⊗K2v
        E = sum(cc * sp.kron(sp.csr_array(Mu[du]), sp.csr_array(Mv[dv]), format="csr") for cc, du, dv in terms)
        from . import _gradients_kernels as gk
        from ._kernels import band_frobenius2

        kd = p * nv + q
        Gb = gk.gram_band(cols, Nb_, nu * nv, kd)   # G = DᵀD as a row-major band (also for ⟨G, dG⟩)
        G2 = band_frobenius2(Gb)
        # ‖E‖² by the Kronecker factors (docs/performance.md, "The Frobenius norm of E"):
        # Σ_st c_s c_t <U_s,U_t><V_s,V_t>
        Uip = np.array([[np.sum(Mu[a] * Mu[b]) for _, b, _ in terms] for _, a, _ in terms])
        Vip = np.array([[np.sum(Mv[a] * Mv[b]) for _, _, b in terms] for _, _, a in terms])
        cvec = np.array([t_[0] for t_ in terms])
        E2 = float(cvec @ (Uip * Vip) @ cvec)
        lam = self._lam(G2, E2)
        DtQ = D.T @ self.Q
        Hb = Gb.copy()
        if lam > 0:
            Ec = E.tocoo()
            up = Ec.col >= Ec.row
            np.add.at(Hb, (Ec.row[up], Ec.col[up] - Ec.row[up]), lam * Ec.data[up])
        cf, reason = self._solve_rowband(Hb)
        if cf is None:
            return Evaluation(np.inf, None, False, reason, None, lam, np.nan, np.nan, np.nan)
        X, r, EX, res2, J, ft, f = self._fit_at(cf, D, DtQ, lambda X_: E @ X_, lam)
        if not grad:
            return Evaluation(ft, None, True, "", X.reshape(nu, nv, 3), lam, f, res2, J)
        Y = self._adjoint(cf, D, r, EX, lam)
        DY = D @ Y
        X3, Y3 = X.reshape(nu, nv, 3), Y.reshape(nu, nv, 3)

        # pieces of dD contractions: <Z, dD Xp> for (Z, Xp) pairs; the dλ piece uses M = (D G) on D's pattern
        N = su.size
        pairs = [(2 * self.a * r - DY, X3, 1.0), (-r, Y3, 1.0)]
        lam_var = isinstance(self.smoothing, str) and lam > 0
        if lam_var:
            Mpat = gk.dg_pattern_band(Gb, cols, Nb_)
            Mpat = Mpat.reshape(N, p + 1, q + 1)

        # per-point weights Ku (N, p+1) (contracted over v) and Kv (N, q+1) of Σ_pairs <Z, dD Xp>, compiled
        # (the numpy version, a gather of (N, p+1, q+1, 3) and einsums, is the kernel's oracle in the tests)
        (Z1, X1, _), (Z2, X2, _) = pairs
        Ku, Kv = gk.knot_design_contract(np.ascontiguousarray(su, dtype=np.int64),
                                         np.ascontiguousarray(sv, dtype=np.int64), p, q, nv,
                                         np.ascontiguousarray(Bu), np.ascontiguousarray(Bv),
                                         np.ascontiguousarray(Z1), np.ascontiguousarray(X1.reshape(-1, 3)),
                                         np.ascontiguousarray(Z2), np.ascontiguousarray(X2.reshape(-1, 3)))
        gu = self._scatter_knots(su, p, ru, np.einsum("kim,ki->km", tgu[:, :, 0, :], Ku))
        gv = self._scatter_knots(sv, q, rv, np.einsum("kim,ki->km", tgv[:, :, 0, :], Kv))
        # E contractions: cλ d<X,EX> − λ d<Y,EX>
        def dE_pair(A3, B3):
            outu = np.zeros(ru)
            outv = np.zeros(rv)
            nu_, nv_ = A3.shape[0], A3.shape[1]
            Aj = A3.transpose(1, 0, 2).reshape(nv_, nu_ * 3)
            for cc, du, dv in terms:
                # Cu[i,m] = Σ A[i,j,c] Mv[j,l] B[m,l,c];  Cv[j,l] = Σ A[i,j,c] Mu[i,m] B[m,l,c] (as BLAS products)
                T = np.matmul(Mv[dv], B3)                       # (nu, nv, 3): Σ_l Mv[j,l] B[m,l,c]
                Cu = A3.reshape(nu_, -1) @ T.reshape(nu_, -1).T
                S = (Mu[du] @ B3.reshape(nu_, -1)).reshape(nu_, nv_, 3)
                Cv = Aj @ S.transpose(1, 0, 2).reshape(nv_, nu_ * 3).T
                if ru:
                    outu += cc * np.einsum("kim,im->k", dMu[du], Cu)
                if rv:
                    outv += cc * np.einsum("kjl,jl->k", dMv[dv], Cv)
            return outu, outv

        axu, axv = dE_pair(X3, X3)
        ayu, ayv = dE_pair(Y3, X3)
        gu += self.c * lam * axu - lam * ayu
        gv += self.c * lam * axv - lam * ayv
        if lam_var:
            YEX = float(np.sum(Y * EX))
            # <G, dG> = 2 <DG, dD>
            Mu_k = np.einsum("kij,kj->ki", Mpat, Bv)
            Mv_k = np.einsum("kij,ki->kj", Mpat, Bu)
            dG2u = 4.0 * self._scatter_knots(su, p, ru, np.einsum("kim,ki->km", tgu[:, :, 0, :], Mu_k))
            dG2v = 4.0 * self._scatter_knots(sv, q, rv, np.einsum("kim,ki->km", tgv[:, :, 0, :], Mv_k))
            # d‖E‖² = 2 Σ_st c_s c_t <dU_s,U_t><V_s,V_t>
            dE2u = np.zeros(ru)
            dE2v = np.zeros(rv)
            for si, (cs, aus, avs) in enumerate(terms):
                for ti, (ct, aut, avt) in enumerate(terms):
                    if ru:
                        dE2u += 2 * cs * ct * np.einsum("kij,ij->k", dMu[aus], Mu[aut]) * Vip[si, ti]
                    if rv:
                        dE2v += 2 * cs * ct * np.einsum("kij,ij->k", dMv[avs], Mv[avt]) * Uip[si, ti]
            dlu = lam * 0.5 * (dG2u / G2 - dE2u / E2)
            dlv = lam * 0.5 * (dG2v / G2 - dE2v / E2)
            gu += dlu * (self.c * J - YEX)
            gv += dlv * (self.c * J - YEX)
        return Evaluation(ft, (gu, gv), True, "", X3, lam, f, res2, J)

    @staticmethod
    def _scatter_knots(s, p, r, gloc):
        """Sum per-point local-knot contributions (N, 2p) into interior knots (r,)."""
        out = np.zeros(r)
        if r == 0 or p == 0:
            return out
        gk = s[:, None] - p + 1 + np.arange(2 * p)[None, :] - (p + 1)
        ok = (gk >= 0) & (gk < r)
        np.add.at(out, gk[ok], gloc[ok])
        return out

    # ------------------------------------------------------------------ weights (NURBS)
    # ------------------------------------------------------------------ weights (NURBS)
    def _elements(self, tu, tv, nu, nv):
        """Gauss points per element (element-major): 1-D jets per span and element index arrays."""
        p, q = self.p, self.q
        gu_, gv_ = p + 1 + self.gauss_extra, q + 1 + self.gauss_extra
        xu, wu = _gauss(gu_)
        xv, wv = _gauss(gv_)
        su_ = np.arange(p, nu)
        su_ = su_[tu[su_ + 1] > tu[su_]]
        sv_ = np.arange(q, nv)
        sv_ = sv_[tv[sv_ + 1] > tv[sv_]]
        hu = tu[su_ + 1] - tu[su_]
        hv = tv[sv_ + 1] - tv[sv_]
        U = (tu[su_][:, None] + hu[:, None] * xu).ravel()
        V = (tv[sv_][:, None] + hv[:, None] * xv).ravel()
        _, bu, _ = basis_jet(tu, p, U, 2, tangents=False, spans=np.repeat(su_, gu_))
        _, bv, _ = basis_jet(tv, q, V, 2, tangents=False, spans=np.repeat(sv_, gv_))
        bu = bu.reshape(su_.size, gu_, p + 1, 3)
        bv = bv.reshape(sv_.size, gv_, q + 1, 3)
        eu, ev = np.meshgrid(np.arange(su_.size), np.arange(sv_.size), indexing="ij")
        eu, ev = eu.ravel(), ev.ravel()
        iu = su_[eu][:, None] - p + np.arange(p + 1)[None, :]
        iv = sv_[ev][:, None] - q + np.arange(q + 1)[None, :]
        cols = (iu[:, :, None] * nv + iv[:, None, :]).reshape(eu.size, -1)
        om = (hu[eu] * hv[ev])[:, None] * (wu[:, None] * wv[None, :]).ravel()[None, :]  # (n_el, nq)
        return bu, bv, eu, ev, cols, om

    def _solve_rowband(self, Hb):
        """Cholesky of H from its row-major band ``Hb[i, d] = H[i, i + d]``; (factor, "") or (None, reason).

        ``Hb`` is also H's lower band ``H[i + d, i]`` (H symmetric), the layout of
        :func:`nurbsfit.fit.lsq.factor_banded`, which factors it in place; a pivot ratio
        below ``pivot_tol`` fails the rank check (Eq. 35).
        """
        fac = factor_banded(Hb, self.pivot_tol)
        if fac.factor is None or fac.reason:
            return None, f"{fac.reason} (rank condition Eq. 35)"
        return fac.factor, ""

    _KCHUNK = 32  # elements per block of the numba path

    def _knot_pieces(self, interior_u, interior_v):
        """What DOP-II needs of the knots alone, cached for the last knots seen.

        DOP-II moves only the weights: its hundreds of evaluations share one knot vector, so the
        B-spline basis at the points, D's sparsity pattern, the empty-span check and the Gauss
        elements are computed once per knot vector (each evaluation then only reweights them:
        ~35 % of an evaluation on the demo's 24k points, measured).  Keyed by the knot values and
        the parameter array object (assigning new parameters misses); the arrays returned are shared, not to be written.
        """
        iu = np.ascontiguousarray(interior_u, dtype=float)
        iv = np.ascontiguousarray(interior_v, dtype=float)
        key = (iu.tobytes(), iv.tobytes())
        hit = getattr(self, "_knot_cache", None)
        if hit is not None and hit[0] == key and hit[2] is self.uv:   # the cache holds uv: its id stays unique
            return hit[1]
        p, q = self.p, self.q
        tu, tv = clamped_knots(p, iu), clamped_knots(q, iv)
        nu, nv = len(tu) - p - 1, len(tv) - q - 1
        eu_, ev_ = empty_spans(tu, p, self.uv[:, 0]), empty_spans(tv, q, self.uv[:, 1])
        su, bu0, _ = basis_jet(tu, p, self.uv[:, 0], 0, tangents=False)
        sv, bv0, _ = basis_jet(tv, q, self.uv[:, 1], 0, tangents=False)
        N = su.size
        ju = su[:, None] - p + np.arange(p + 1)[None, :]
        jv = sv[:, None] - q + np.arange(q + 1)[None, :]
        cols = (ju[:, :, None] * nv + jv[:, None, :]).reshape(N, -1)   # ascending in each row
        Nb = (bu0[:, :, 0][:, :, None] * bv0[:, :, 0][:, None, :]).reshape(N, -1)
        indptr = np.arange(0, N * cols.shape[1] + 1, cols.shape[1], dtype=np.int64)
        pieces = {"tu": tu, "tv": tv, "nu": nu, "nv": nv, "eu": eu_, "ev": ev_, "cols": cols, "Nb": Nb,
                  "indices": np.ascontiguousarray(cols.ravel(), dtype=np.int64), "indptr": indptr,
                  "elements": self._elements(tu, tv, nu, nv)}
        self._knot_cache = (key, pieces, self.uv)
        return pieces

    def _weights_setup(self, interior_u, interior_v, w, check_spans=True):
        """Knots, the weights as (nu, nv) and the rational design matrix of DOP-II at these knots, or
        the infeasible :class:`Evaluation` where a knot span holds no parameters (Eq. 35).

        Returns ``(tu, tv, nu, nv, w, D, cols, Nb, W)`` (see :meth:`_design`, whose D this is,
        built on the cached pattern of :meth:`_knot_pieces`); shared by :meth:`weights` and its
        numpy oracle in the tests.
        """
        k = self._knot_pieces(interior_u, interior_v)
        tu, tv, nu, nv, eu_, ev_ = k["tu"], k["tv"], k["nu"], k["nv"], k["eu"], k["ev"]
        w = np.asarray(w, dtype=float).reshape(nu, nv)
        if check_spans and (eu_.size or ev_.size):
            return Evaluation(np.inf, None, False, f"knot spans with no parameters: u {eu_.tolist()}, v {ev_.tolist()} (Eq. 35)",
                              None, np.nan, np.nan, np.nan, np.nan)
        cols, Nb = k["cols"], k["Nb"]
        wl = w.reshape(-1)[cols]
        W = np.sum(Nb * wl, axis=1)
        vals = Nb * wl / W[:, None]
        D = sp.csr_array((vals.ravel(), k["indices"], k["indptr"]), shape=(cols.shape[0], nu * nv))
        return tu, tv, nu, nv, w, D, cols, Nb, W

    def weights_system(self, interior_u, interior_v, w, *, check_spans=True):
        """The pieces of DOP-II at these weights: the rational D, G = DᵀD and E (Eq. 22, element-wise Gauss).

        Returns a :class:`WeightSystem` (its ``gradient`` contracts an adjoint into ∂f̃/∂w), or the
        infeasible :class:`Evaluation` where a knot span holds no parameters (Eq. 35; ``check_spans=False``:
        no such check, for a system that the smoothing keeps determined).  Shared by
        :meth:`weights` (one patch) and the poly-NURBS DOP-II
        (:mod:`nurbsfit.fit.multipatch_weights`, one coupled solve of all patches).
        """
        from . import _gradients_kernels as gk
        from ._kernels import band_frobenius2

        p, q = self.p, self.q
        setup = self._weights_setup(interior_u, interior_v, w, check_spans)
        if isinstance(setup, Evaluation):
            return setup
        tu, tv, nu, nv, w, D, cols, Nb, W = setup
        n = nu * nv
        wf = np.ascontiguousarray(w.reshape(-1))
        cols = np.ascontiguousarray(cols, dtype=np.int64)
        Rl = np.ascontiguousarray(Nb * (wf[cols] / W[:, None]))  # D's values on its pattern
        kd = p * nv + q
        Gb = gk.gram_band(cols, Rl, n, kd)         # G and E in upper band form (O(n kd), not n²)
        bu, bv, eu, ev, ecols, om = self._knot_pieces(interior_u, interior_v)["elements"]
        sysw = WeightSystem(model=self, nu=nu, nv=nv, kd=kd, D=D, cols=cols, Nb=Nb, W=W, wf=wf, Rl=Rl, Gb=Gb,
                            Eb=np.zeros((n, kd + 1)), bu=np.ascontiguousarray(bu), bv=np.ascontiguousarray(bv),
                            eu=np.ascontiguousarray(eu, dtype=np.int64), ev=np.ascontiguousarray(ev, dtype=np.int64),
                            ecols=np.ascontiguousarray(ecols, dtype=np.int64), om=np.ascontiguousarray(om))
        # E = Σ_el diag(w) (Σ_k ω_k Σ_o c_o g_o g_oᵀ) diag(w)   (Eq. 22, element-wise Gauss)
        for e0, e1 in sysw.chunks:
            C = e1 - e0
            _, ghi_, hs_ = sysw.basis(e0, e1, True)
            F = np.matmul(hs_.reshape(C, 3 * sysw.nq, -1).transpose(0, 2, 1), ghi_.reshape(C, 3 * sysw.nq, -1))
            gk.scatter_blocks_band(sysw.Eb, sysw.ecols, wf, F, e0)
        sysw.G2 = band_frobenius2(Gb)
        sysw.E2 = band_frobenius2(sysw.Eb)
        return sysw

    def weights(self, interior_u, interior_v, w, *, grad=True) -> Evaluation:
        """f̃ and ``∂f̃/∂w (nu, nv)`` at fixed knots (DOP-II, Eq. 38).

        E is integrated element by element (2-D Gauss, degree + 1 + gauss_extra points per
        direction) into a dense matrix; the gradient's E terms use the element blocks of E.
        The per-Gauss-point work runs in the numba kernels of
        :mod:`nurbsfit.fit._gradients_kernels`, the dense element products ``E_el = Σ ω c RᵀR``
        and ``∂R · E_el`` in batched BLAS (a plain numpy oracle is in the tests).
        """
        from . import _gradients_kernels as gk

        sysw = self.weights_system(interior_u, interior_v, w)
        if isinstance(sysw, Evaluation):
            return sysw
        nu, nv, D, Eb = sysw.nu, sysw.nv, sysw.D, sysw.Eb
        lam = self._lam(sysw.G2, sysw.E2)
        DtQ = D.T @ self.Q
        cf, reason = self._solve_rowband(sysw.Gb + lam * Eb)
        if cf is None:
            return Evaluation(np.inf, None, False, reason, None, lam, np.nan, np.nan, np.nan)
        X, r, EX, res2, J, ft, f = self._fit_at(cf, D, DtQ, lambda X_: gk.band_symm(Eb, np.ascontiguousarray(X_)), lam)
        if not grad:
            return Evaluation(ft, None, True, "", X.reshape(nu, nv, 3), lam, f, res2, J)
        Y = self._adjoint(cf, D, r, EX, lam)
        lam_var = isinstance(self.smoothing, str) and lam > 0
        gw = sysw.gradient(X, Y, r, EX, J, lam, lam_var=lam_var)
        return Evaluation(ft, gw.reshape(nu, nv), True, "", X.reshape(nu, nv, 3), lam, f, res2, J)


class WeightSystem:
    """DOP-II pieces of one patch at one set of weights (built by :meth:`SurfaceModel.weights_system`).

    Attributes
    ----------
    D : sparse (N, nu nv), the rational design matrix;  Gb, Eb : (n, kd+1) row-major upper bands of
    G = DᵀD and of the thin-plate matrix E;  G2, E2 : their squared Frobenius norms;  nu, nv, kd
    """

    def __init__(self, *, model, nu, nv, kd, D, cols, Nb, W, wf, Rl, Gb, Eb, bu, bv, eu, ev, ecols, om):
        self.model, self.nu, self.nv, self.kd = model, nu, nv, kd
        self.D, self.cols, self.Nb, self.W, self.wf, self.Rl, self.Gb, self.Eb = D, cols, Nb, W, wf, Rl, Gb, Eb
        self.bu, self.bv, self.eu, self.ev, self.ecols, self.om = bu, bv, eu, ev, ecols, om
        self.G2 = self.E2 = float("nan")
        nel, self.nq = om.shape
        L = cols.shape[1]
        self.C0 = max(1, min(SurfaceModel._KCHUNK, nel))
        self._glo = np.empty((self.C0, self.nq, 3, L))
        self._ghi = np.empty((self.C0, self.nq, 3, L))
        self._hs = np.empty((self.C0, self.nq, 3, L))
        self.chunks = [(i, min(i + self.C0, nel)) for i in range(0, nel, self.C0)]

    def basis(self, e0, e1, assemble):
        """Rational basis (and second derivatives) at the Gauss points of elements ``e0:e1``."""
        from . import _gradients_kernels as gk

        C = e1 - e0
        gk.rational_element_basis(self.bu, self.bv, self.eu, self.ev, self.ecols, self.wf, self.om, e0, e1,
                                  self._glo, self._ghi, self._hs, assemble)
        return self._glo[:C], self._ghi[:C], self._hs[:C]

    def E_times(self, X):
        """``E X`` for X (n, 3)."""
        from . import _gradients_kernels as gk

        return gk.band_symm(self.Eb, np.ascontiguousarray(X))

    def gradient(self, X, Y, r, EX, J, lam, *, lam_var=False):
        """∂f̃/∂w (n,) from the solution X, the adjoint Y (``H Y = ∂f̃/∂X``), r = D X − Q, E X and J = ⟨X, E X⟩.

        The adjoint form of the module docstring with the model's a = 1/L_max², c = K_max;
        ``lam_var``: λ = ‖G‖/‖E‖ (Eq. 30) moves with the weights (its dλ term added).
        With several patches coupled by ``x = T y`` the same formula holds per patch with
        ``Y`` the patch's rows of ``T Y_free`` (:mod:`nurbsfit.fit.multipatch_weights`).
        """
        from . import _gradients_kernels as gk

        m = self.model
        n, L = self.nu * self.nv, self.cols.shape[1]
        D, cols, wf, Rl, ecols, om, nq = self.D, self.cols, self.wf, self.Rl, self.ecols, self.om, self.nq
        DY = D @ Y
        gb = np.ascontiguousarray(self.Nb / self.W[:, None])  # (N, L) = N_b / W at the points
        # Σ_k (N_b/W) Z_k · (Xp_b − (D Xp)_k)      (A.8 through g_b = N_b / W)
        gw = np.zeros(n)
        gk.design_weight_contract(cols, gb, Rl, np.ascontiguousarray(2 * m.a * r - DY), np.ascontiguousarray(X), gw)
        gk.design_weight_contract(cols, gb, Rl, np.ascontiguousarray(-r), np.ascontiguousarray(Y), gw)
        gE = np.zeros(n)
        dE2 = np.zeros(n)
        Xc, Yc = np.ascontiguousarray(X), np.ascontiguousarray(Y)
        XY = np.concatenate([X, Y], axis=1)
        C0 = self.C0
        cf_lo = np.empty((C0, nq, 3, 8))
        cf_hi = np.empty((C0, nq, 3, 8))
        vterm = np.empty((C0, L))
        Vdummy = np.zeros((C0, nq, 3, L)) if not lam_var else None
        for e0, e1 in self.chunks:
            C = e1 - e0
            glo_, ghi_, _ = self.basis(e0, e1, False)
            c_ = ecols[e0:e1]
            WXY = XY[c_] * wf[c_][:, :, None]  # (C, L, 6)
            S_lo = np.matmul(glo_.reshape(C, 3 * nq, L), WXY).reshape(C, nq, 3, 6)
            S_hi = np.matmul(ghi_.reshape(C, 3 * nq, L), WXY).reshape(C, nq, 3, 6)
            if lam_var:
                Ebw = gk.gather_blocks_band(self.Eb, ecols, wf, e0, e1)  # (C, L, L): w_l E[l, m]
                V = np.matmul(ghi_.reshape(C, 3 * nq, L), Ebw).reshape(C, nq, 3, L)
            else:
                V = Vdummy[:C]
            gk.gradient_coefficients(glo_, ghi_, ecols, wf, e0, S_lo, S_hi, V, om, m.c, lam, lam_var,
                                     cf_lo[:C], cf_hi[:C], vterm[:C])
            out = (np.matmul(glo_.reshape(C, 3 * nq, L).transpose(0, 2, 1), cf_lo[:C].reshape(C, 3 * nq, 8))
                   + np.matmul(ghi_.reshape(C, 3 * nq, L).transpose(0, 2, 1), cf_hi[:C].reshape(C, 3 * nq, 8)))
            gk.scatter_gradient(out, vterm[:C], ecols, Xc, Yc, lam, e0, gE, dE2)
        gw += gE
        if lam_var:
            YEX = float(np.sum(Y * EX))
            coef = m.c * J - YEX
            # <G, dG> = 2 <DG, dD>; (DG)_{k,a} = Σ_{c ∈ supp k} G_{a c} R_{k c} on D's pattern
            M = gk.dg_pattern_band(self.Gb, cols, Rl)
            dG2 = np.zeros(n)
            gk.pattern_weight_contract(cols, gb, Rl, M, 4.0, dG2)
            dl = lam * 0.5 * (dG2 / self.G2 - dE2 / self.E2)
            gw += dl * coef
        return gw
