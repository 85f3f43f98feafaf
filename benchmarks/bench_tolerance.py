"""Tolerance mode against the smallest uniform bicubic net that meets the same tolerance.

For each mesh and tolerance T (a fraction of the bounding-box diagonal), prints the control
points, knot counts, max distance and seconds of :func:`nurbsfit.fit_to_tolerance` (bicubic,
defaults), and — measured in the same run — the smallest uniform bicubic *square* net r x r
(every r from 0 up to the first that meets T and a few beyond, since the max distance is not
monotone in r; least squares on the same map's uv with the same small thin-plate weight as
tolerance mode, 1e-4 x Eq. 30's λ at uniform knots) whose max point-to-surface distance
is ≤ T, and the ratio of control points (aim ≤ 0.7, issue 11).

Usage::

    python benchmarks/bench_tolerance.py
    python benchmarks/bench_tolerance.py --meshes open/ear_nefertiti.stl --tolerances 0.01 0.005
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

DATA = Path(os.environ.get("NURBSFIT_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))
MESHES = ["open/ear_nefertiti.stl", "open/face_fran_cut.stl", "open/terrain_mountain.stl",
          "patches/femur4_patch0.stl", "example:scan"]


def _mesh(name):
    import nurbsfit

    if name == "example:scan":
        return nurbsfit.scan_sheet()
    p = DATA / name
    if not p.exists():
        return None
    return nurbsfit.read_mesh(p)


def smallest_uniform(par, tol, *, r_max=120, beyond=4):
    """(r, control points, max distance) of the smallest uniform bicubic r x r net meeting ``tol``."""
    from nurbsfit import LeastSquaresProblem, point_distances
    from nurbsfit.spline import uniform_knots

    prob = LeastSquaresProblem(par.points, np.clip(par.uv, 0, 1), k_max="length")
    found, r = None, 0
    while r <= r_max and (found is None or r <= found[0] + beyond):
        t = uniform_knots(3, r)
        # the same small thin-plate weight as tolerance mode (1e-4 x Eq. 30 at uniform knots), so that
        # fine uniform nets with a few empty spans are solvable too: the same rules for both sides
        lam = 1e-4 * prob.uniform_lambda((3, 3), (r, r))
        sol = prob.solve((3, 3), (t, t), smoothing=lam, residual="fast", check=False)
        if np.all(np.isfinite(sol.control_points)):
            d = point_distances(sol.surface(), prob.points, prob.uv)
            if d.max() <= tol and (found is None or (r + 4) ** 2 < found[1]):
                found = (r, (r + 4) ** 2, float(d.max()))
        r += 1
    return found


def main(argv=None):
    import nurbsfit
    from nurbsfit.fit import fit_to_tolerance

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", nargs="+", default=MESHES)
    ap.add_argument("--tolerances", nargs="+", type=float, default=[0.01, 0.005, 0.002],
                    help="fractions of the bounding-box diagonal (default 1%%, 0.5%%, 0.2%%)")
    args = ap.parse_args(argv)
    rows = []
    for name in args.meshes:
        mesh = _mesh(name)
        if mesh is None:
            print(f"skip {name}: not found under {DATA}", file=sys.stderr)
            continue
        par = nurbsfit.parametrize(mesh)
        diag = float(np.linalg.norm(np.ptp(np.asarray(par.points), axis=0)))
        for rel in args.tolerances:
            tol = rel * diag
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = fit_to_tolerance(par, tol)
            sec = time.perf_counter() - t0
            t0 = time.perf_counter()
            uni = smallest_uniform(par, tol)
            usec = time.perf_counter() - t0
            n = res.solution.n_control_points
            rows.append((Path(name).stem, f"{rel:.2%}", n, "x".join(map(str, res.solution.interior_knots)),
                         res.metrics["max_distance"] / diag, res.metrics["met"], sec,
                         uni[1] if uni else None, uni[0] if uni else None, usec,
                         (n / uni[1]) if uni else None))
            r = rows[-1]
            print(f"{r[0]:<22} T={r[1]:>6}  ours {r[2]:>5} CPs ({r[3]:>7}) max {r[4]:.3%} met={r[5]} {r[6]:6.1f}s"
                  f" | uniform {r[7]} CPs (r={r[8]}) {r[9]:6.1f}s | ratio {r[10] if r[10] is None else f'{r[10]:.2f}'}",
                  flush=True)
    print()
    print("| mesh | T (diag) | CPs | knots | max/diag | met | s | uniform bicubic CPs (r) | s | ratio (aim ≤ 0.7) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ratio = "—" if r[10] is None else f"{r[10]:.2f}"
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]:.3%} | {r[5]} | {r[6]:.1f} | {r[7]} ({r[8]}) | {r[9]:.1f} | {ratio} |")


if __name__ == "__main__":
    main()
