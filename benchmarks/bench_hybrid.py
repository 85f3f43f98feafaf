"""Benchmark of the hybrid optimisation (paper 1 §3.2): MEP → DOP-I → DOP-II → parameter correction.

For each input: read, parametrize (shape-preserving map), prepare the least-squares
problem, run :func:`nurbsfit.fit.hybrid.hybrid_fit` with the given settings (defaults: the
library's, ``objective="scan"``, 2 jobs) and print per stage: degrees, knot counts, f̃, Φ,
merit (Eq. 45), RMS / max true point-to-surface distance, seconds, evaluations.

Then ONE comparison table, all inputs of the same run: the final surface's degrees, knot
counts, control points, N/CP, seconds (parametrize + fit), RMS and max distance, thin-plate
energy J (Eq. 21, on the unit parameter square, in the mesh's length²) — against
uniform-knot least squares with the same degrees and control-point count on the same uv,
with λ = 0 (the minimum-norm solution where a uniform span holds no parameter) and with λ
of Eq. 30; and against SciPy's ``SmoothBivariateSpline`` where it applies (a height field
h(a, b) along one axis (:func:`height_axis`): the terrain, the carpet, the large terrain; degrees capped at 5; its ``s`` chosen
by bisection so that it has about the same number of control points; its distances are
true point-to-surface distances too, its energy that of the surface
(x, y, z(x, y)) on the unit square).  The aim ratios (issue 11): RMS ≤ 0.5× and max ≤ 0.7×
the λ = 0 uniform fit, energy no higher.

Inputs: mesh paths under the data folder, ``carpet`` (:func:`nurbsfit.examples.carpet_sheet`)
and ``large`` (terrain_mountain subdivided twice with ``trimesh.remesh.subdivide`` and cropped
to its central part: ~250k points, a height field; generated in a temporary folder;
``--no-large`` skips it).

Usage::

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python benchmarks/bench_hybrid.py
    python benchmarks/bench_hybrid.py --no-large --meshes open/ear_nefertiti.stl carpet
    python benchmarks/bench_hybrid.py --population 40 --generations 20 --profile
    python benchmarks/bench_hybrid.py --dop-stall none          # DOP with Table 4's tolerances only
    python benchmarks/bench_hybrid.py --objective paper --degree-range 1 3 --dop-iterations 100

Besides the tables it prints where the MEP's evaluation time goes: evaluations, seconds and
mean control points per larger degree.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

DATA = Path(os.environ.get("NURBSFIT_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))


DEFAULT_INPUTS = ["open/ear_nefertiti.stl", "open/face_fran_cut.stl", "open/terrain_mountain.stl",
                  "patches/femur4_patch0.stl", "carpet", "large"]
LARGE_POINTS = 250_000


def _uv(mesh):
    from nurbsfit.param import parametrize

    par = parametrize(mesh)
    return par.mesh, par.uv


def large_mesh(target=LARGE_POINTS):
    """terrain_mountain subdivided twice (trimesh.remesh.subdivide, ~404k vertices), cropped to
    the central box in its horizontal plane that keeps about ``target`` vertices (an open height field)."""
    import trimesh.remesh

    from nurbsfit.mesh import TriMesh, read_mesh

    m = read_mesh(DATA / "open" / "terrain_mountain.stl")
    V, F = np.asarray(m.vertices), np.asarray(m.faces)
    for _ in range(2):
        V, F = trimesh.remesh.subdivide(V, F)
    flat = [k for k in range(3) if k != height_axis(m)]  # the terrain's horizontal axes (it is y-up)
    H = V[:, flat]
    lo, hi = H.min(0), H.max(0)
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    a, b = 0.5, 1.0  # bisection on the box's half-width fraction
    for _ in range(30):
        f = 0.5 * (a + b)
        n = int(np.all(np.abs(H - c) <= f * h, axis=1).sum())
        a, b = (f, b) if n < target else (a, f)
    keep = np.all(np.abs(H - c) <= b * h, axis=1)
    faces = F[keep[F].all(axis=1)]
    used = np.unique(faces)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(used.size)
    return TriMesh(np.asarray(V[used], dtype=float), np.asarray(remap[faces], dtype=np.int64), name="terrain_x16_crop")


def load_input(rel):
    """(name, TriMesh) of one input, or None where the file is missing."""
    from nurbsfit.mesh import read_mesh

    if rel == "carpet":
        from nurbsfit.examples import carpet_sheet

        return "carpet_sheet", carpet_sheet()
    if rel == "large":
        return "terrain ×16 crop", large_mesh()
    path = DATA / rel
    if not path.exists():
        print(f"{rel}: not found under {DATA}, skipped")
        return None
    return Path(rel).stem, read_mesh(path)


def thin_plate_energy(surface) -> float:
    """J = Σ over x, y, z of Xᵀ E X (paper 1 Eq. 21, 24) of a (rational) surface on its parameter square."""
    from nurbsfit.fit.lsq import energy_matrix

    E = energy_matrix(surface.knots, surface.degrees, surface.weights)
    X = np.asarray(surface.control_points, dtype=float).reshape(-1, 3)
    return float(sum(X[:, c] @ (E @ X[:, c]) for c in range(3)))


def _min_norm_fit(prob, degrees, knots):
    """Uniform-knot λ = 0 least squares where the banded system is singular (empty knot spans).

    The minimum-norm solution of min ‖D X − b‖: dense SVD (LAPACK gelsd) for small systems,
    LSQR from zero (which converges to the minimum-norm solution) for large ones.
    """
    from scipy.linalg import lstsq
    from scipy.sparse.linalg import lsqr

    from nurbsfit.spline import Surface
    from nurbsfit.spline.basis import surface_design_matrix

    D = surface_design_matrix(knots, degrees, prob.uv)
    if D.shape[0] * D.shape[1] <= 4e7:
        X = lstsq(D.toarray(), prob.points, lapack_driver="gelsd", check_finite=False)[0]
    else:
        X = np.column_stack([lsqr(D, prob.points[:, c], atol=1e-14, btol=1e-14, iter_lim=20000)[0] for c in range(3)])
    nu, nv = len(knots[0]) - degrees[0] - 1, len(knots[1]) - degrees[1] - 1
    return Surface(knots=knots, degrees=degrees, control_points=X.reshape(nu, nv, 3))


def height_axis(mesh):
    """The axis (0, 1, 2) along which the mesh is a height field — every face normal at least ~3°
    off the perpendicular plane, so that each point of the other two coordinates has one height — or None."""
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n = np.abs(n) / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    ax = int(np.argmax(n.min(axis=0)))
    return ax if n[:, ax].min() > 0.05 else None


def scipy_smooth_fit(points, degrees, n_cp, axis=2, *, s0=None, max_fits=4, max_seconds=300.0):
    """SciPy's SmoothBivariateSpline h(a, b) (h the ``axis`` coordinate) with ``s`` bisected (in log,
    within s0·10^±3, first at ``s0``: default N var(h) / 1e4) towards ``n_cp`` control points (at most
    ``max_fits`` fits; no new fit after ``max_seconds``).  FITPACK's knot placement is slow: one fit
    on the 25.6k-point terrain takes minutes.

    Returns (Surface on the unit square, its uv (N, 2), note); the spline's control points
    are (Greville a, Greville b, coefficient) put back in the points' axis order, so that a and b are exact.
    """
    import warnings

    from scipy.interpolate import SmoothBivariateSpline

    from nurbsfit.spline import Surface

    P = np.asarray(points, dtype=float)
    ia, ib = [k for k in range(3) if k != axis]
    x, y, z = P[:, ia], P[:, ib], P[:, axis]
    kx, ky = min(int(degrees[0]), 5), min(int(degrees[1]), 5)
    t0 = time.perf_counter()
    n = len(P)
    s0 = float(s0) if s0 else 1e-4 * n * float(np.var(z))
    lo, hi = np.log(s0) - 3 * np.log(10), np.log(s0) + 3 * np.log(10)
    best, fits = None, 0
    for fits in range(1, max_fits + 1):
        s = float(np.exp(0.5 * (lo + hi)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            spl = SmoothBivariateSpline(x, y, z, kx=kx, ky=ky, s=s)
        tx, ty = spl.get_knots()
        ncp = (len(tx) - kx - 1) * (len(ty) - ky - 1)
        if best is None or abs(ncp - n_cp) < abs(best[1] - n_cp):
            best = (spl, ncp, s)
        if ncp == n_cp or time.perf_counter() - t0 > max_seconds:
            break
        lo, hi = (lo, np.log(s)) if ncp < n_cp else (np.log(s), hi)
    spl, ncp, s = best
    tx, ty = spl.get_knots()
    x0, x1, y0, y1 = tx[0], tx[-1], ty[0], ty[-1]
    nx, ny = len(tx) - kx - 1, len(ty) - ky - 1
    gx = np.array([tx[i + 1:i + kx + 1].mean() for i in range(nx)])
    gy = np.array([ty[j + 1:j + ky + 1].mean() for j in range(ny)])
    cp = np.zeros((nx, ny, 3))
    cp[..., ia], cp[..., ib] = gx[:, None], gy[None, :]
    cp[..., axis] = spl.get_coeffs().reshape(nx, ny)
    surf = Surface(knots=((tx - x0) / (x1 - x0), (ty - y0) / (y1 - y0)), degrees=(kx, ky), control_points=cp)
    uv = np.clip(np.column_stack([(x - x0) / (x1 - x0), (y - y0) / (y1 - y0)]), 0.0, 1.0)
    return surf, uv, f"degrees {kx},{ky}, s={s:.3g} ({fits} fits, {time.perf_counter() - t0:.0f} s)"


def _fit_kw(args):
    kw = dict(population=args.population, generations=args.generations, jobs=args.jobs, seed=args.seed,
              quiet=not args.progress, refine=not args.no_refine,
              degree_range=None if args.degree_range is None else tuple(args.degree_range),
              dop_max_iter=args.dop_iterations, smoothing=args.smoothing, screen=not args.no_screen,
              objective=args.objective)
    if args.work_points is not None:
        kw["work_points"] = args.work_points
    if args.dop_stall is not None:
        kw["dop_stall"] = None if args.dop_stall == "none" else tuple(float(t) for t in args.dop_stall.split(","))
    return kw


def run_one(rel, args):
    from nurbsfit.fit.distance import point_distances
    from nurbsfit.fit.hybrid import hybrid_fit
    from nurbsfit.fit.lsq import LeastSquaresProblem
    from nurbsfit.spline.knots import clamped_knots

    got = load_input(rel)
    if got is None:
        return None
    name, mesh0 = got
    t0 = time.perf_counter()
    mesh, uv = _uv(mesh0)
    prob = LeastSquaresProblem(mesh.vertices, uv, faces=mesh.faces, k_max=args.k_max)
    t_prep = time.perf_counter() - t0
    t1 = time.perf_counter()
    res = hybrid_fit(prob, **_fit_kw(args))
    t_fit = time.perf_counter() - t1
    sol = res.solution
    p, q = sol.degrees
    r1, r2 = sol.interior_knots
    final = dict(rms=res.metrics["rms_distance"], max=res.metrics["max_distance"],
                 energy=thin_plate_energy(res.surface))
    tb = time.perf_counter()
    knots_u = (clamped_knots(p, np.arange(1, r1 + 1) / (r1 + 1)), clamped_knots(q, np.arange(1, r2 + 1) / (r2 + 1)))
    bases = {}
    for key, lam in (("lambda0", 0.0), ("paper", "paper")):
        base = prob.solve((p, q), knots_u, smoothing=lam)
        surf, how = (base.surface(), "banded") if base.ok else (None, "")
        if surf is None and lam == 0.0:
            surf, how = _min_norm_fit(prob, (p, q), knots_u), "min-norm"
        if surf is not None:
            d = point_distances(surf, prob.points, prob.uv)
            ft = base.f_tilde if base.ok else float("nan")
            bases[key] = dict(rms=float(np.sqrt(np.mean(d * d))), max=float(d.max()), ok=True, f_tilde=ft, how=how,
                              energy=thin_plate_energy(surf))
        else:
            bases[key] = dict(rms=float("nan"), max=float("nan"), ok=False, f_tilde=float("nan"),
                              how="rank-deficient", energy=float("nan"))
    axis = None if args.no_scipy else height_axis(mesh)
    if axis is not None and prob.n_points > args.scipy_max_points:
        bases["scipy"] = f"n/a: N > --scipy-max-points {args.scipy_max_points}"
    elif axis is not None:
        n_cp = (r1 + p + 1) * (r2 + q + 1)
        # first s: the final surface's sum of squared distances (the residual it reaches)
        surf, suv, note = scipy_smooth_fit(prob.points, (p, q), n_cp, axis, s0=prob.n_points * final["rms"] ** 2,
                                           max_fits=args.scipy_fits)
        d = point_distances(surf, prob.points, suv)
        nx, ny = surf.control_points.shape[:2]
        bases["scipy"] = dict(rms=float(np.sqrt(np.mean(d * d))), max=float(d.max()), ok=True, how=note,
                              energy=thin_plate_energy(surf), n_cp=nx * ny)
        print(f"{name}: SmoothBivariateSpline {note}", flush=True)
    else:
        bases["scipy"] = None
    t_base = time.perf_counter() - tb
    return dict(mesh=name, n=prob.n_points, prep=t_prep, fit=t_fit, res=res, base=bases, t_base=t_base,
                bbox=prob.bbox_diagonal, final=final)


def print_report(rows, args):
    print(f"\nhybrid_fit: population {args.population}, generations {args.generations}, jobs {args.jobs}, "
          f"seed {args.seed}, objective {args.objective}, K_max rule {args.k_max}, smoothing {args.smoothing}, "
          f"degrees {args.degree_range}, DOP iterations {args.dop_iterations}, DOP stall {args.dop_stall or 'default'}, "
          f"screen {not args.no_screen}; OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}\n")
    hdr = ("| mesh | N | stage | p | r | f̃ | Φ | merit | RMS dist | max dist | s | evals | iterations |")
    print(hdr)
    print("|" + "---|" * (hdr.count("|") - 1))
    for row in rows:
        for st in [s.as_dict() for s in row["res"].stages]:
            print(f"| {row['mesh']} | {row['n']} | {st['name']} | {st['degrees'][0]},{st['degrees'][1]} | "
                  f"{st['n_interior_knots'][0]},{st['n_interior_knots'][1]} | {st['f_tilde']:.6g} | {st['phi']:.6g} | "
                  f"{st.get('merit', float('nan')):.4f} | {st['rms_distance']:.4g} | {st['max_distance']:.4g} | "
                  f"{st['seconds']:.2f} | {st['evaluations']} | {st.get('iterations', '')} |")
    print("\nFinal surface vs uniform-knot least squares with the same degrees and control points on the same uv "
          "(λ = 0, min-norm where a span is empty; λ of Eq. 30) and vs SciPy SmoothBivariateSpline z(x, y) "
          "(height fields only; s bisected to about the same control points).  Ratios: final / reference; "
          "aims RMS ≤ 0.5, max ≤ 0.7, energy ≤ 1 against λ = 0.  J: thin-plate energy on the unit square.\n")
    cols = ["mesh", "N", "p", "r", "CP", "N/CP", "s (param+fit)", "RMS", "max", "J",
            "λ=0 RMS", "λ=0 max", "λ=0 J", "RMS ratio ≤0.5", "max ratio ≤0.7", "J ratio ≤1",
            "Eq.30 RMS", "Eq.30 max", "Eq.30 J", "scipy CP", "scipy RMS", "scipy max", "scipy J", "aims met"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))

    def g(v):
        return f"{v:.4g}" if np.isfinite(v) else "—"

    for row in rows:
        fin, st = row["final"], row["res"].stages[-1]
        p, q = row["res"].solution.degrees
        r1, r2 = row["res"].solution.interior_knots
        n_cp = (r1 + p + 1) * (r2 + q + 1)
        b0, bp, bs = row["base"]["lambda0"], row["base"]["paper"], row["base"]["scipy"]
        ratios = (fin["rms"] / b0["rms"], fin["max"] / b0["max"], fin["energy"] / b0["energy"])
        met = [ratios[0] <= 0.5, ratios[1] <= 0.7, ratios[2] <= 1.0]
        aims = "yes" if all(met) else "no: " + ", ".join(k for k, m in zip(("RMS", "max", "J"), met) if not m)
        if isinstance(bs, dict):
            scipy_cells = [str(bs["n_cp"]), g(bs["rms"]), g(bs["max"]), g(bs["energy"])]
        else:
            scipy_cells = [bs or "n/a (not a height field)"] + ["—"] * 3
        cells = [row["mesh"], str(row["n"]), f"{p},{q}", f"{r1},{r2}", str(n_cp), f"{row['n'] / n_cp:.1f}",
                 f"{row['prep'] + row['fit']:.1f}", g(fin["rms"]), g(fin["max"]), g(fin["energy"]),
                 g(b0["rms"]) + (" (min-norm)" if b0["how"] == "min-norm" else ""), g(b0["max"]), g(b0["energy"]),
                 f"{ratios[0]:.3f}", f"{ratios[1]:.3f}", f"{ratios[2]:.3g}",
                 g(bp["rms"]), g(bp["max"]), g(bp["energy"])] + scipy_cells + [aims]
        print("| " + " | ".join(cells) + " |")
    print("\nWhere the MEP's evaluation time goes (per larger degree max(p1, p2); seconds summed over workers)\n")
    print("| mesh | max degree | evaluations | share of evaluations | seconds | share of time | ms / evaluation | "
          "mean control points |")
    print("|---|---|---|---|---|---|---|---|")
    for row in rows:
        prof = next((st.get("profile", {}) for st in [s.as_dict() for s in row["res"].stages] if st["name"] == "MEP"), {})
        n_all = sum(v["evaluations"] for v in prof.values()) or 1
        s_all = sum(v["seconds"] for v in prof.values()) or 1.0
        for d, v in prof.items():
            n = v["evaluations"]
            print(f"| {row['mesh']} | {d} | {n} | {n / n_all:.1%} | {v['seconds']:.2f} | {v['seconds'] / s_all:.1%} | "
                  f"{1e3 * v['seconds'] / max(n, 1):.2f} | {v['mean_n_cp']:.0f} |")
    if args.json:
        from nurbsfit._atomic import write_json

        write_json(args.json, [{"mesh": r["mesh"], "n": r["n"], "stages": [s.as_dict() for s in r["res"].stages],
                                "baselines": r["base"], "final": r["final"], "seconds": r["prep"] + r["fit"],
                                "history": r["res"].history} for r in rows])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", nargs="+", default=DEFAULT_INPUTS,
                    help="mesh paths under the data folder, 'carpet', 'large' (default: all six inputs)")
    ap.add_argument("--no-large", action="store_true", help="skip the ~250k-point subdivided terrain")
    ap.add_argument("--no-scipy", action="store_true", help="skip the SmoothBivariateSpline reference")
    ap.add_argument("--scipy-fits", type=int, default=4, help="SmoothBivariateSpline fits of the s bisection")
    ap.add_argument("--scipy-max-points", type=int, default=30000,
                    help="no SmoothBivariateSpline above this many points (FITPACK's knot search is slow)")
    ap.add_argument("--population", type=int, default=None, help="default: hybrid_fit's")
    ap.add_argument("--generations", type=int, default=150)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-refine", action="store_true")
    ap.add_argument("--no-screen", action="store_true",
                    help="solve individuals with empty knot spans too (hybrid_fit(screen=False))")
    ap.add_argument("--smoothing", default=None, type=lambda t: t if t in ("paper", "uniform") else float(t),
                    help="λ: the objective's default (scan: λ̂ N; paper: Eq. 30), paper, uniform (Eq. 30 at "
                         "uniform knots per species) or a number")
    ap.add_argument("--degree-range", type=int, nargs=2, default=None, metavar=("LO", "HI"),
                    help="default: the objective's (scan 2 6, paper 1 6)")
    ap.add_argument("--objective", default="scan", choices=("scan", "paper"),
                    help="what the search minimises (hybrid_fit(objective=...)); paper: Eq. 34 as published")
    ap.add_argument("--dop-iterations", type=int, default=1000, help="iteration limit per DOP step (Table 4: 1000)")
    ap.add_argument("--dop-stall", default=None, metavar="W,TOL|none",
                    help="DOP stall rule hybrid_fit(dop_stall=(W, TOL)); none: off; default: the objective's")
    ap.add_argument("--work-points", type=int, default=None,
                    help="hybrid_fit(work_points=...): MEP and DOP on a subsample of this many points; 0: all")
    ap.add_argument("--k-max", default="paper", help="K_max of Eq. 34: paper (default), length, qQ or a number")
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--profile", action="store_true", help="cProfile the parent process, print the top entries")
    ap.add_argument("--json", help="also write the rows (stages, baselines, history) to this JSON file")
    args = ap.parse_args(argv)
    rows = []
    for rel in args.meshes:
        if rel == "large" and args.no_large:
            continue
        if args.profile:
            import cProfile
            import pstats

            pr = cProfile.Profile()
            pr.enable()
            row = run_one(rel, args)
            pr.disable()
            pstats.Stats(pr).sort_stats("cumulative").print_stats(25)
        else:
            row = run_one(rel, args)
        if row is not None:
            rows.append(row)
            print(f"{row['mesh']}: {row['prep'] + row['fit']:.1f} s", flush=True)
    print_report(rows, args)
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"\npeak RSS: this process {own:.0f} MiB, largest worker {child:.0f} MiB (Linux ru_maxrss)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
