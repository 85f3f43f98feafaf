"""Benchmark of the hybrid optimisation (paper 1 §3.2): MEP → DOP-I → DOP-II.

For each mesh: read, parametrize (shape-preserving map), prepare the least-squares
problem, run :func:`nurbsfit.fit.hybrid.hybrid_fit` with the given settings (defaults:
Table 3, 200 individuals × 150 generations, 2 jobs) and print per stage: degrees, knot
counts, f̃, Φ, merit (Eq. 45), RMS / max true point-to-surface distance, seconds,
evaluations and evaluations per second.  Beside the final surface, a baseline measured
in the same run: a uniform-knot least-squares fit with the same degrees and numbers of
control points on the same uv with λ = 0, and the ratio RMS(final)/RMS(baseline)
(aim ≤ 0.5).  Aims (issue 5): whole run ≤ 20 s on ear_nefertiti and ≤ 60 s on
terrain_mountain with 2 cores.

Usage::

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python benchmarks/bench_hybrid.py
    python benchmarks/bench_hybrid.py --meshes open/ear_nefertiti.stl open/face_fran_cut.stl \\
        open/terrain_mountain.stl patches/femur4_patch0.stl
    python benchmarks/bench_hybrid.py --population 40 --generations 20 --profile
    python benchmarks/bench_hybrid.py --k-max length           # K_max = 1/L_max² (README)
    python benchmarks/bench_hybrid.py --degree-range 1 3 --dop-iterations 100   # a quicker search

Besides the stage table and the baseline table it prints where the MEP's evaluation time
goes: evaluations, seconds and mean control points per larger degree.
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


def _uv(mesh):
    from nurbsfit.param import parametrize

    par = parametrize(mesh)
    return par.mesh, par.uv


def _min_norm_fit(prob, degrees, knots):
    """Uniform-knot λ = 0 least squares where the banded system is singular (empty knot spans).

    The minimum-norm solution of min ‖D X − b‖ (dense SVD, LAPACK gelsd): the best
    distance a uniform net of this size can give the data at all.
    """
    from scipy.linalg import lstsq

    from nurbsfit.spline import Surface
    from nurbsfit.spline.basis import surface_design_matrix

    D = surface_design_matrix(knots, degrees, prob.uv).toarray()
    X = lstsq(D, prob.points, lapack_driver="gelsd", check_finite=False)[0]
    nu, nv = len(knots[0]) - degrees[0] - 1, len(knots[1]) - degrees[1] - 1
    return Surface(knots=knots, degrees=degrees, control_points=X.reshape(nu, nv, 3))


def run_one(rel, args):
    from nurbsfit.spline.knots import clamped_knots
    from nurbsfit.fit.distance import point_distances
    from nurbsfit.fit.hybrid import hybrid_fit
    from nurbsfit.fit.lsq import LeastSquaresProblem
    from nurbsfit.mesh import read_mesh

    path = DATA / rel
    if not path.exists():
        print(f"{rel}: not found under {DATA}, skipped")
        return None
    t0 = time.perf_counter()
    mesh, uv = _uv(read_mesh(path))
    prob = LeastSquaresProblem(mesh.vertices, uv, faces=mesh.faces, k_max=args.k_max)
    t_prep = time.perf_counter() - t0
    t1 = time.perf_counter()
    res = hybrid_fit(prob, population=args.population, generations=args.generations, jobs=args.jobs,
                     seed=args.seed, quiet=not args.progress, refine=not args.no_refine,
                     degree_range=None if args.degree_range is None else tuple(args.degree_range),
                     dop_max_iter=args.dop_iterations, smoothing=args.smoothing, screen=not args.no_screen,
                     objective=args.objective)
    t_fit = time.perf_counter() - t1
    sol = res.solution
    p, q = sol.degrees
    r1, r2 = sol.interior_knots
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
            bases[key] = (float(np.sqrt(np.mean(d * d))), float(d.max()), True, ft, how)
        else:
            bases[key] = (float("nan"), float("nan"), False, float("nan"), "rank-deficient")
    t_base = time.perf_counter() - tb
    return dict(mesh=rel, n=prob.n_points, prep=t_prep, fit=t_fit, res=res, base=bases, t_base=t_base,
                bbox=prob.bbox_diagonal)


def print_report(rows, args):
    print(f"\nhybrid_fit: population {args.population}, generations {args.generations}, jobs {args.jobs}, "
          f"seed {args.seed}, objective {args.objective}, K_max rule {args.k_max}, smoothing {args.smoothing}, degrees {args.degree_range}, "
          f"DOP iterations {args.dop_iterations}, screen {not args.no_screen}; OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}\n")
    hdr = ("| mesh | N | stage | p | r | f̃ | Φ | merit | RMS dist | max dist | s | evals | evals/s |")
    print(hdr)
    print("|" + "---|" * (hdr.count("|") - 1))
    for row in rows:
        for st in [s.as_dict() for s in row["res"].stages]:
            eps = st["evaluations"] / st["seconds"] if st["seconds"] > 0 else float("nan")
            print(f"| {row['mesh']} | {row['n']} | {st['name']} | {st['degrees'][0]},{st['degrees'][1]} | "
                  f"{st['n_interior_knots'][0]},{st['n_interior_knots'][1]} | {st['f_tilde']:.6g} | {st['phi']:.6g} | "
                  f"{st.get('merit', float('nan')):.4f} | {st['rms_distance']:.4g} | {st['max_distance']:.4g} | {st['seconds']:.2f} | "
                  f"{st['evaluations']} | {eps:.0f} |")
    print("\nFinal surface vs uniform-knot least squares with the same degrees and control points on the same uv:"
          " λ = 0 (the issue's baseline; where a uniform span holds no parameter, the minimum-norm solution of the singular system) and λ of Eq. 30\n")
    print("| mesh | bbox diag | p | r | RMS final | RMS uniform λ=0 | ratio | RMS uniform λ=Eq.30 | ratio | "
          "max final | max λ=0 | max λ=Eq.30 | f̃ final / f̃ uniform λ=Eq.30 | f̃ non-increasing | whole run s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")

    def fmt(b):
        return (f"{b[0]:.4g}" + (" (min-norm)" if b[4] == "min-norm" else "")) if b[2] else "rank-deficient"

    for row in rows:
        st = [s.as_dict() for s in row["res"].stages]
        fin = st[-1]
        b0, bp = row["base"]["lambda0"], row["base"]["paper"]
        mono = all(b["f_tilde"] <= a["f_tilde"] for a, b in zip(st, st[1:]))
        print(f"| {row['mesh']} | {row['bbox']:.4g} | {fin['degrees'][0]},{fin['degrees'][1]} | "
              f"{fin['n_interior_knots'][0]},{fin['n_interior_knots'][1]} | {fin['rms_distance']:.4g} | "
              f"{fmt(b0)} | {fin['rms_distance'] / b0[0]:.3f} | {fmt(bp)} | {fin['rms_distance'] / bp[0]:.3f} | "
              f"{fin['max_distance']:.4g} | {b0[1]:.4g} | {bp[1]:.4g} | {fin['f_tilde'] / bp[3]:.3g} | "
              f"{'yes' if mono else 'NO'} | {row['fit']:.1f} |")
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

        write_json(args.json, [{"mesh": r["mesh"], "n": r["n"], "stages": [s.as_dict() for s in r["res"].stages], "baselines": r["base"],
                                "seconds": r["fit"], "history": r["res"].history} for r in rows])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", nargs="+", default=["open/ear_nefertiti.stl", "open/terrain_mountain.stl"])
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
    ap.add_argument("--k-max", default="paper", help="K_max of Eq. 34: paper (default), length, qQ or a number")
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--profile", action="store_true", help="cProfile the parent process, print the top entries")
    ap.add_argument("--json", help="also write the rows (stages, baselines, history) to this JSON file")
    args = ap.parse_args(argv)
    rows = []
    for rel in args.meshes:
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
    print_report(rows, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
