"""Least-squares surface fits of the open meshes of ../shared/data against scipy and G+Smo.

For each mesh (ear_nefertiti, face_fran_cut, terrain_mountain): the shape-preserving
parametrization (``nurbsfit.param.parametrize``), then at the same degrees and uniform
interior knots:

* ``nurbsfit λ=0``      ``LeastSquaresProblem.solve`` without smoothing,
* ``nurbsfit λ=paper``  with λ = ‖G‖/‖E‖ (paper 1 Eq. 30),
* ``scipy``             ``scipy.interpolate.LSQBivariateSpline`` per coordinate (x, y, z of (u, v)),
* ``G+Smo``             ``pygismo.modelling.gsFitting.compute(0)`` (skipped when pygismo is missing).

Columns: time (ms, best of 3; nurbsfit: the solve of a prepared problem), RMS and max of
|S(u_k) − Q_k| at the mapped parameters and of the true point-to-surface distance (Newton
closest point), in model units and in % of the bounding-box diagonal.

Run: ``OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python benchmarks/bench_fit_baselines.py``
"""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from nurbsfit.fit import LeastSquaresProblem, distance_metrics  # noqa: E402
from nurbsfit.fit.lsq import resolve_knots  # noqa: E402
from nurbsfit.mesh import read_mesh  # noqa: E402
from nurbsfit.param import parametrize  # noqa: E402
from nurbsfit.spline import Surface  # noqa: E402

DATA = Path(os.environ.get("NURBSFIT_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
CASES = [("open/ear_nefertiti.stl", (2, 2), (19, 19)),      # paper 1 BK2 MEP optimum (Table 5)
         ("open/face_fran_cut.stl", (2, 2), (18, 18)),      # BK3
         ("open/terrain_mountain.stl", (3, 3), (30, 30))]


def best_of(fn, k=3):
    t_best, out = np.inf, None
    for _ in range(k):
        t = time.perf_counter()
        out = fn()
        t_best = min(t_best, time.perf_counter() - t)
    return 1e3 * t_best, out


def scipy_fit(P, uv, degrees, knots):
    from scipy.interpolate import LSQBivariateSpline

    tu, tv = knots
    p, q = degrees
    cps = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for c in range(3):
            s = LSQBivariateSpline(uv[:, 0], uv[:, 1], P[:, c], tu[p + 1:-p - 1], tv[q + 1:-q - 1],
                                   kx=p, ky=q, bbox=[0, 1, 0, 1])
            cps.append(s.get_coeffs())
    nu, nv = len(tu) - p - 1, len(tv) - q - 1
    return Surface(knots=(tu, tv), degrees=degrees,
                          control_points=np.stack([c.reshape(nu, nv) for c in cps], axis=-1))


def gismo_fit(P, uv, degrees, knots):
    import pygismo as gs

    tu, tv = knots
    basis = gs.nurbs.gsTensorBSplineBasis2(gs.nurbs.gsKnotVector(list(tu), degrees[0]),
                                          gs.nurbs.gsKnotVector(list(tv), degrees[1]))
    F = gs.modelling.gsFitting(np.ascontiguousarray(uv.T), np.ascontiguousarray(P.T), basis)
    F.compute(0.0)
    c = np.asarray(F.result().coefs())                  # G+Smo: u index fastest
    nu, nv = len(tu) - degrees[0] - 1, len(tv) - degrees[1] - 1
    return Surface(knots=(tu, tv), degrees=degrees,
                          control_points=c.reshape(nv, nu, 3).transpose(1, 0, 2))


def main():
    try:
        import pygismo  # noqa: F401
        have_gismo = True
    except ImportError:
        have_gismo = False
    head = (f"{'mesh':<18} {'N':>6} {'p,q':>5} {'r1,r2':>6} {'method':<16} {'ms':>8} {'rms_par':>9} "
            f"{'max_par':>9} {'rms_dist':>9} {'max_dist':>9} {'rms %diag':>9} {'max %diag':>9}")
    print(head)
    print("-" * len(head))
    for rel, degrees, counts in CASES:
        path = DATA / rel
        if not path.exists():
            print(f"{rel}: not found in {DATA}; skipped")
            continue
        mesh = read_mesh(path)
        param = parametrize(mesh)
        P = np.asarray(param.mesh.vertices, dtype=np.float64)
        uv = np.clip(np.asarray(param.uv, dtype=np.float64), 0, 1)
        prob = LeastSquaresProblem(P, uv, faces=param.mesh.faces)
        knots = resolve_knots(counts, degrees)
        prob.solve(degrees, knots)                     # warm-up
        rows = []
        ms, sol = best_of(lambda: prob.solve(degrees, knots, smoothing=0.0))
        rows.append(("nurbsfit λ=0", ms, sol.surface()))
        ms, sol = best_of(lambda: prob.solve(degrees, knots, smoothing="paper"))
        rows.append((f"nurbsfit λ=paper", ms, sol.surface()))
        ms, s = best_of(lambda: scipy_fit(P, uv, degrees, knots))
        rows.append(("scipy LSQBivSpl", ms, s))
        if have_gismo:
            ms, s = best_of(lambda: gismo_fit(P, uv, degrees, knots))
            rows.append(("G+Smo gsFitting", ms, s))
        for name, ms, surf in rows:
            m = distance_metrics(surf, P, uv, bbox_diagonal=prob.bbox_diagonal)
            print(f"{Path(rel).stem[:18]:<18} {len(P):>6} {degrees[0]},{degrees[1]:<3} {counts[0]:>2},{counts[1]:<3} "
                  f"{name:<16} {ms:8.2f} {m['rms_param']:9.4g} {m['max_param']:9.4g} {m['rms_distance']:9.4g} "
                  f"{m['max_distance']:9.4g} {100 * m['rms_distance_rel']:9.4f} {100 * m['max_distance_rel']:9.4f}")
        print(f"{'':<18} λ(paper) = {sol.lam:.4g}, bbox diagonal {prob.bbox_diagonal:.4g}")
    if not have_gismo:
        print("G+Smo: pygismo not installed; column skipped (pip install 'nurbsfit[gismo]')")


if __name__ == "__main__":
    main()
