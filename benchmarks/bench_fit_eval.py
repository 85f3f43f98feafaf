"""One least-squares fitness evaluation (paper 1 Eq. 27, 30, 34) against a floor and scipy.sparse.

For each (N, p, r) — N scattered parameters, degree p and r uniform interior knots in
both directions — prints milliseconds per evaluation (best of ``--repeat``) of

* ``ours``: ``LeastSquaresProblem.solve`` (moments + banded assembly + λ of Eq. 30 +
  banded Cholesky + 3 solves + objectives; residual from ``bᵀb − XᵀDᵀb``),
* ``ours exact``: the same with the residual evaluated at every point,
* ``floor``: one pass of basis evaluation over the points (numba, A2.2, both
  directions) + one LAPACK banded Cholesky (``dpbtrf``) of the same system,
* ``scipy``: the straightforward scipy.sparse version (``BSpline.design_matrix`` per
  direction, row-wise Kronecker product, ``DᵀD``, E by ``scipy.sparse.kron``, λ by
  Frobenius norms, ``spsolve`` for x, y, z, the residual),

and the ratios ``ours/floor`` and ``scipy/ours``.  Targets (issue 4, single thread):
≤ 1.0 ms at (5.6k, 2, 19), ≤ 4 ms at (15k, 3, 30), ≤ 20 ms at (15k, 6, 35),
≤ 150 ms at (1M, 3, 30).

Run: ``OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python benchmarks/bench_fit_eval.py``
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from scipy.interpolate import BSpline  # noqa: E402
from scipy.linalg import lapack  # noqa: E402
from scipy.sparse.linalg import spsolve  # noqa: E402

from nurbsfit.fit import LeastSquaresProblem  # noqa: E402
from nurbsfit.fit import _kernels as K  # noqa: E402
from nurbsfit.fit.lsq import _assemble_band  # noqa: E402
from nurbsfit.spline import gram_1d, uniform_knots  # noqa: E402

CASES = [(5630, 2, 19), (15276, 2, 18), (15276, 3, 30), (15276, 6, 35), (100_000, 3, 30), (1_000_000, 3, 30)]
TARGET = {(5630, 2, 19): 1.0, (15276, 3, 30): 4.0, (15276, 6, 35): 20.0, (1_000_000, 3, 30): 150.0}


def data(n, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.random((n, 2))
    u, v = uv[:, 0], uv[:, 1]
    P = np.column_stack([40 * u, 30 * v, 5 * np.sin(5 * u) * np.cos(4 * v) + 0.05 * rng.normal(size=n)])
    return P, uv


def best(fn, repeat):
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * min(ts)


def scipy_eval(P, uv, p, tu, tv):
    """The straightforward scipy.sparse evaluation."""
    Du = BSpline.design_matrix(uv[:, 0], tu, p).tocsr()
    Dv = BSpline.design_matrix(uv[:, 1], tv, p).tocsr()
    n = len(uv)
    nu, nv = Du.shape[1], Dv.shape[1]
    du = Du.data.reshape(n, p + 1)
    dv = Dv.data.reshape(n, p + 1)
    iu = Du.indices.reshape(n, p + 1)
    iv = Dv.indices.reshape(n, p + 1)
    data_ = (du[:, :, None] * dv[:, None, :]).ravel()
    cols = (iu[:, :, None] * nv + iv[:, None, :]).ravel()
    rows = np.repeat(np.arange(n), (p + 1) ** 2)
    D = sp.csr_array((data_, (rows, cols)), shape=(n, nu * nv))
    G = (D.T @ D).tocsc()
    ga, gb = gram_1d(tu, p)[0], gram_1d(tv, p)[0]
    A = [sp.csr_array(ga[r]) for r in range(3)]
    B = [sp.csr_array(gb[r]) for r in range(3)]
    E = (sp.kron(A[2], B[0]) + 2 * sp.kron(A[1], B[1]) + sp.kron(A[0], B[2])).tocsc()
    lam = sp.linalg.norm(G) / sp.linalg.norm(E)
    X = spsolve((G + lam * E).tocsc(), D.T @ P)
    res = D @ X - P
    return float((res ** 2).sum())


def floor_eval(prob, p, tu, tv, band):
    a, b = prob._a_u, prob._b_u
    n = len(a)
    oa = np.empty((n, p + 1))
    ob = np.empty((n, p + 1))
    ta = K.span_table(tu, p, 4 * (len(tu) - 2 * p - 1) + 4)
    tb = K.span_table(tv, p, 4 * (len(tv) - 2 * p - 1) + 4)

    def run():
        K.basis_pass(a, b, tu, p, ta, tv, p, tb, oa, ob)
        lapack.dpbtrf(band.T, lower=1)
    return run


def system_band(prob, p, tu, tv):
    """The assembled G + λE band of the solve (for the floor's factorisation)."""
    sol = prob.solve((p, p), (tu, tv))
    nu = len(tu) - p - 1
    kd = p * nu + p
    # rebuild the band exactly as solve does (same kernels), without factorising
    from nurbsfit.fit.lsq import _GAUSS, _NODES, _TMATS

    ca, ma, ia = K.chebyshev_coefficients(tu, p, _NODES[p], _TMATS[p])
    ns = nu - p
    mu = np.zeros((ns, 2 * p + 1, ns, 2 * p + 1))
    mx = np.zeros((ns, ns, p + 1, p + 1, 3))
    cnt = np.zeros((ns, ns), np.int64)
    tab = K.span_table(tu, p, 4 * ns + 4)
    K.accumulate_moments(prob._a_u, prob._b_u, prob._xyz_u, tu, p, tab, ma, ia, tv, p, tab, ma, ia, mu, mx, cnt)
    band = np.zeros((nu * nu, kd + 1))
    cp = K.product_coefficients(ca)
    _assemble_band(mu, cnt, cp, cp, p, p, nu, nu, band)
    g = K.gram_matrices(tu, p, *_GAUSS[p])
    K.add_scaled_energy(band, g, g, p, p, nu, nu, sol.lam)
    return band


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=15, help="timings per round (best is kept)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of ours/floor/scipy (best is kept)")
    ap.add_argument("--quick", action="store_true", help="skip N = 1M and the scipy column for N >= 100k")
    args = ap.parse_args()
    rows = []
    print(f"{'N':>8} {'p':>2} {'r':>3} {'nCP':>5} {'kd':>4} | {'ours':>8} {'exact':>8} {'floor':>8} "
          f"{'scipy':>9} | {'ours/floor':>10} {'scipy/ours':>10} | {'target':>6}")
    for n, p, r in CASES:
        if args.quick and n >= 1_000_000:
            continue
        P, uv = data(n)
        prob = LeastSquaresProblem(P, uv, k_max=1.0, l_max=60.0)
        tu = np.asarray(uniform_knots(p, r), dtype=np.float64).copy()
        tv = tu.copy()
        rep = args.repeat if n < 500_000 else max(3, args.repeat // 5)
        prob.solve((p, p), (tu, tv))   # warm-up (compilation / cache load)
        band = system_band(prob, p, tu, tv)
        fl = floor_eval(prob, p, tu, tv, band)
        fl()
        ours = exact = floor = sc = float("inf")
        # interleaved rounds, best of all: the machine is shared, so load drifts
        for rnd in range(args.rounds):
            ours = min(ours, best(lambda: prob.solve((p, p), (tu, tv), check=False), rep))
            exact = min(exact, best(lambda: prob.solve((p, p), (tu, tv), check=False, residual="exact"), rep))
            floor = min(floor, best(fl, rep))
            if not (args.quick and n >= 100_000) and (n < 100_000 or rnd == 0):
                sc = min(sc, best(lambda: scipy_eval(P, uv, p, tu, tv), 1 if n >= 100_000 else 2))
        if sc == float("inf"):
            sc = float("nan")
        ncp = (r + p + 1) ** 2
        kd = p * (r + p + 1) + p
        tgt = TARGET.get((n, p, r))
        mark = "" if tgt is None else (f"{tgt:5.1f}{' ok' if ours <= tgt else ' MISS'}")
        print(f"{n:>8} {p:>2} {r:>3} {ncp:>5} {kd:>4} | {ours:8.3f} {exact:8.3f} {floor:8.3f} {sc:9.2f} | "
              f"{ours / floor:10.2f} {sc / ours:10.1f} | {mark}")
        rows.append((n, p, r, ours, exact, floor, sc))
    print(f"ms per evaluation, best of {args.rounds} interleaved rounds x {args.repeat} repeats, one thread; "
          "floor = basis pass + dpbtrf of the same system; exact = residual evaluated at every point")


if __name__ == "__main__":
    main()
