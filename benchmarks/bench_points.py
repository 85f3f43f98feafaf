"""Point clouds against meshes, and the deepdrawing cloud against G+Smo's gsFitting (issue 17).

Part 1: the shared single-boundary open meshes with their triangles thrown away, fitted from
points alone (:func:`nurbsfit.pipeline.points.cloud_parametrization`: outliers, landmark
Isomap, rim-peeled Delaunay, shape-preserving map; then the fixed fit and the foot-point
parameter correction with the hybrid fit's stopping rule, as ``nurbsfit surface CLOUD --degrees
--knots`` does), against
the same mesh fitted from its triangles (shape-preserving map of the mesh, the same fixed
degrees and knots, λ of the scan objective).  Clouds: ``clean`` (the vertices) and ``noisy``
(Gaussian noise of 0.1 % of the bounding-box diagonal per coordinate plus 0.5 % outliers
uniform in the bounding box, seed 0).  The errors are distances of the *original* (clean) mesh
vertices to each fitted surface (Newton closest point, started from the parameter of the
nearest fitted point), RMS and max, as a percentage of the bounding-box diagonal; ``ratio`` is
the RMS over the mesh-based RMS.  Aim: clean <= 1.2, noisy <= 2.

Part 2: the deepdrawing point cloud (G+Smo ``filedata/fitting/deepdrawingC.xml``, parameters on
[-1, 0.935]²) at equal degrees and knots, λ = 0, no correction: nurbsfit (parameters mapped
affinely onto [0, 1]²) against ``gsFitting`` on the parameters as given; RMS and max error at
the given parameters, seconds (best of 5).

Run::

    PYTHONPATH=src OPENBLAS_NUM_THREADS=1 python benchmarks/bench_points.py [--quick]
    PYTHONPATH=src OPENBLAS_NUM_THREADS=1 python benchmarks/bench_points.py --defaults --quick   # hybrid search

``--defaults``: the same comparison for the default job (hybrid optimisation, scan objective,
parameter correction) from triangles and from points; ``--quick`` leaves out the terrain.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
CASES = [("open/face_fran_cut.stl", (3, 3), (8, 8)),
         ("open/ear_nefertiti.stl", (3, 3), (10, 10)),
         ("patches/femur4_patch0.stl", (3, 3), (8, 8)),
         ("open/terrain_mountain.stl", (3, 3), (16, 16))]


def noisy_cloud(V, seed=0):
    rng = np.random.default_rng(seed)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    X = V + rng.normal(0.0, 1e-3 * diag, V.shape)
    n_out = int(round(0.005 * len(V)))
    lo, hi = V.min(axis=0), V.max(axis=0)
    return np.vstack([X, lo + rng.random((n_out, 3)) * (hi - lo)])


def distances_to(surface, fitted_points, fitted_uv, targets):
    """Closest-point distances of ``targets`` to ``surface``, Newton from the nearest fitted point's uv."""
    from scipy.spatial import cKDTree

    from nurbsfit.fit.distance import closest_points

    _, j = cKDTree(fitted_points).query(targets)
    d, _ = closest_points(surface, targets, np.clip(fitted_uv[j], 0, 1))
    return d


def fit_fixed(param, degrees, knots, *, correction):
    """Fixed fit in normalised coordinates (as the pipeline), optional correction (as the pipeline); user units back."""
    from nurbsfit.fit import LeastSquaresProblem
    from nurbsfit.fit.correction import CORRECTION_MAX_ROUNDS, CORRECTION_TOL, correct_parameters
    from nurbsfit.fit.lsq import resolve_knots
    from nurbsfit.fit.objectives import default_smoothing
    from nurbsfit.mesh import normalise

    P = np.asarray(param.points, dtype=np.float64)
    X, centre, scale = normalise(P)
    uv = np.clip(np.asarray(param.uv), 0, 1)
    lam = default_smoothing("scan", len(X))
    prob = LeastSquaresProblem(X, uv, faces=param.mesh.faces, k_max="length")
    sol = prob.solve(degrees, resolve_knots(knots, degrees), smoothing=lam)
    surf = sol.surface()
    if correction:
        cres = correct_parameters(surf, X, uv, faces=np.asarray(param.mesh.faces),
                                   rounds=CORRECTION_MAX_ROUNDS, tol=CORRECTION_TOL, smoothing=sol.lam)
        surf, uv = cres.surface, cres.uv
    surf = surf.with_control_points(np.asarray(surf.control_points) * scale + centre)
    return surf, P, uv


def part1(quick=False):
    from nurbsfit.io.points import PointSet
    from nurbsfit.mesh import read_mesh
    from nurbsfit.param import parametrize
    from nurbsfit.pipeline.points import cloud_parametrization

    head = (f"{'mesh':<16} {'input':<8} {'N':>6} {'drop':>5} {'p,q':>4} {'r1,r2':>6} {'CP':>5} {'rms %':>8} "
            f"{'max %':>8} {'ratio':>6} {'param s':>8} {'fit s':>7}")
    print(head)
    print("-" * len(head))
    cases = CASES[:2] if quick else CASES
    for rel, degrees, knots in cases:
        path = DATA / rel
        if not path.exists():
            print(f"{rel}: not found; skipped")
            continue
        mesh = read_mesh(path)
        V = np.asarray(mesh.vertices)
        diag = float(np.linalg.norm(np.ptp(V, axis=0)))
        n_cp = (degrees[0] + knots[0] + 1) * (degrees[1] + knots[1] + 1)
        rows = []
        t0 = time.perf_counter()
        pm = parametrize(mesh)
        tp = time.perf_counter() - t0
        t0 = time.perf_counter()
        surf, P, uv = fit_fixed(pm, degrees, knots, correction=False)
        tf = time.perf_counter() - t0
        d = distances_to(surf, P, uv, V)
        base = float(np.sqrt(np.mean(d * d)))
        rows.append(("mesh", len(V), 0, d, tp, tf))
        t0 = time.perf_counter()
        surf, P, uv = fit_fixed(pm, degrees, knots, correction=True)
        d = distances_to(surf, P, uv, V)
        rows.append(("mesh+corr", len(V), 0, d, tp, time.perf_counter() - t0))
        for kind in ("clean", "noisy"):
            X = V if kind == "clean" else noisy_cloud(V)
            t0 = time.perf_counter()
            param, info = cloud_parametrization(PointSet(points=X, name=rel))
            tp = time.perf_counter() - t0
            t0 = time.perf_counter()
            surf, P, uv = fit_fixed(param, degrees, knots, correction=True)
            tf = time.perf_counter() - t0
            d = distances_to(surf, P, uv, V)
            rows.append((kind, len(X), info["dropped"], d, tp, tf))
        for kind, n, drop, d, tp, tf in rows:
            rms = float(np.sqrt(np.mean(d * d)))
            print(f"{Path(rel).stem[:16]:<16} {kind:<8} {n:>6} {drop:>5} {degrees[0]},{degrees[1]:<2} "
                  f"{knots[0]:>2},{knots[1]:<3} {n_cp:>5} {100 * rms / diag:8.4f} {100 * d.max() / diag:8.4f} "
                  f"{rms / base:6.2f} {tp:8.2f} {tf:7.2f}")
        sys.stdout.flush()


def part1_defaults(names):
    """The default job (hybrid optimisation with the scan objective) from triangles and from points."""
    import tempfile

    from nurbsfit.io.points import PointSet
    from nurbsfit.mesh import read_mesh
    from nurbsfit.pipeline.points import reconstruct_points
    from nurbsfit.pipeline.surface import reconstruct

    print()
    head = (f"{'defaults':<16} {'input':<8} {'N':>6} {'drop':>5} {'p,q':>5} {'r1,r2':>7} {'CP':>5} {'rms %':>8} "
            f"{'max %':>8} {'ratio':>6} {'total s':>8}")
    print(head)
    print("-" * len(head))
    for rel, _, _ in CASES:
        if not any(n in rel for n in names):
            continue
        mesh = read_mesh(DATA / rel)
        V = np.asarray(mesh.vertices)
        diag = float(np.linalg.norm(np.ptp(V, axis=0)))
        base = None
        for kind in ("mesh", "clean", "noisy"):
            out = Path(tempfile.mkdtemp(prefix="bench-points-"))
            t0 = time.perf_counter()
            if kind == "mesh":
                run = reconstruct(mesh, out, formats="", quiet=True)
                P, uv = np.asarray(mesh.vertices), None
            else:
                X = V if kind == "clean" else noisy_cloud(V)
                run = reconstruct_points(PointSet(points=X, name=rel), out, formats="", quiet=True)
            sec = time.perf_counter() - t0
            from nurbsfit.io.parametrization import read_parametrization

            param = read_parametrization(out / "parametrization.json")
            P, uv = np.asarray(param.points), np.asarray(param.uv)
            d = distances_to(run.surface, P, uv, V)
            rms = float(np.sqrt(np.mean(d * d)))
            base = rms if base is None else base
            s = run.summary
            drop = s.get("cloud", {}).get("dropped", 0)
            print(f"{Path(rel).stem[:16]:<16} {kind:<8} {len(X) if kind != 'mesh' else len(V):>6} {drop:>5} "
                  f"{s['degrees'][0]},{s['degrees'][1]:<3} {s['interior_knots'][0]:>3},{s['interior_knots'][1]:<3} "
                  f"{s['n_control_points']:>5} {100 * rms / diag:8.4f} {100 * d.max() / diag:8.4f} {rms / base:6.2f} "
                  f"{sec:8.1f}")
            sys.stdout.flush()


def gismo_fit(uv, P, degrees, knots):
    """gsFitting (λ = 0) on the parameters as given, uniform knots over their range.

    Returns (errors at the points or None where its solver gave up, seconds of the fit).  The
    basis and the fitter are kept alive until the result is evaluated (pygismo holds references).
    """
    import pygismo as gs

    lo, hi = uv.min(axis=0), uv.max(axis=0)

    def kv(a, b, r, p):
        return list(np.r_[[a] * (p + 1), np.linspace(a, b, r + 2)[1:-1], [b] * (p + 1)])

    t0 = time.perf_counter()
    ku = gs.nurbs.gsKnotVector(kv(lo[0], hi[0], knots[0], degrees[0]), degrees[0])
    kw = gs.nurbs.gsKnotVector(kv(lo[1], hi[1], knots[1], degrees[1]), degrees[1])
    basis = gs.nurbs.gsTensorBSplineBasis2(ku, kw)
    F = gs.modelling.gsFitting(np.ascontiguousarray(uv.T), np.ascontiguousarray(P.T), basis)
    F.compute(0.0)
    sec = time.perf_counter() - t0
    g = F.result()
    if g is None:
        return None, sec
    ev = np.asarray(g.eval(np.ascontiguousarray(uv.T))).T
    return np.linalg.norm(ev - P, axis=1), sec


def nurbsfit_fit(cloud, degrees, knots):
    from nurbsfit.fit import fit_surface
    from nurbsfit.pipeline.points import cloud_parametrization

    t0 = time.perf_counter()
    param, _ = cloud_parametrization(cloud)
    res = fit_surface(param, degrees=degrees, n_knots=knots, smoothing=0.0, distances=False, k_max="length")
    return res, param, time.perf_counter() - t0


def part2():
    from nurbsfit.io.points import read_points

    path = DATA / "splines" / "deepdrawingC_pointcloud_gismo.xml"
    if not path.exists():
        print(f"{path}: not found; skipped")
        return
    cloud = read_points(path)
    try:
        import pygismo  # noqa: F401
        have = True
    except ImportError:
        have = False
    head = f"{'deepdrawing':<12} {'p,q':>4} {'r1,r2':>6} {'method':<18} {'rms err':>12} {'max err':>12} {'ms':>8}"
    print()
    print(head)
    print("-" * len(head))
    for degrees, knots in (((3, 3), (4, 4)), ((2, 2), (4, 4)), ((4, 4), (3, 3)), ((3, 3), (6, 6))):
        from nurbsfit.errors import RankDeficientFitError
        from nurbsfit.fit.lsq import resolve_knots

        try:
            best = min((nurbsfit_fit(cloud, degrees, knots) for _ in range(5)), key=lambda r: r[2])
        except RankDeficientFitError as exc:
            print(f"{'':<12} {degrees[0]},{degrees[1]:<2} {knots[0]:>2},{knots[1]:<3} nurbsfit: {exc}")
            rows = []
        else:
            res, param, sec = best
            r = np.linalg.norm(res.surface.evaluate(np.clip(param.uv, 0, 1)) - cloud.points, axis=1)
            from nurbsfit.fit import LeastSquaresProblem

            prob = LeastSquaresProblem(cloud.points, param.uv, k_max="length")
            kn = resolve_knots(knots, degrees)
            solve = []
            for _ in range(5):
                t0 = time.perf_counter()
                prob.solve(degrees, kn, smoothing=0.0)
                solve.append(time.perf_counter() - t0)
            rows = [("nurbsfit λ=0", float(np.sqrt(np.mean(r * r))), float(r.max()), sec),
                    ("  (solve only)", float(np.sqrt(np.mean(r * r))), float(r.max()), min(solve))]
        if have:
            rg, sec = min((gismo_fit(cloud.uv, cloud.points, degrees, knots) for _ in range(5)), key=lambda r: r[1])
            if rg is None:   # its solver gave up ("The preconditioner failed")
                print(f"{'':<12} {degrees[0]},{degrees[1]:<2} {knots[0]:>2},{knots[1]:<3} G+Smo gsFitting: no result")
                for name, rms, mx, s in rows:
                    print(f"{'':<12} {degrees[0]},{degrees[1]:<2} {knots[0]:>2},{knots[1]:<3} {name:<18} {rms:12.9g} "
                          f"{mx:12.9g} {1000 * s:8.2f}")
                continue
            rows.append(("G+Smo gsFitting", float(np.sqrt(np.mean(rg * rg))), float(rg.max()), sec))
        for name, rms, mx, s in rows:
            print(f"{'':<12} {degrees[0]},{degrees[1]:<2} {knots[0]:>2},{knots[1]:<3} {name:<18} {rms:12.9g} "
                  f"{mx:12.9g} {1000 * s:8.2f}")
        if have and rows:
            print(f"{'':<12} relative difference of the RMS errors: {abs(rows[0][1] - rows[1][1]) / rows[1][1]:.2e}")


def main():
    quick = "--quick" in sys.argv
    if "--defaults" in sys.argv:   # the default job (hybrid search), minutes per scan
        part1_defaults(("face", "ear", "femur") if quick else ("face", "ear", "femur", "terrain"))
        return
    if "--part2" not in sys.argv:
        part1(quick)
    part2()


if __name__ == "__main__":
    main()
