"""Is the produced solid analysis-suitable?  IGA Poisson convergence rates (issue 13 item 4).

For each case the solid is built as ``nurbsfit solid`` builds it
(:func:`nurbsfit.solid.build_solid`, elasticity initialisation, D+C+H, improvement), then
:func:`nurbsfit.solid.iga.poisson_convergence` solves ``-Δu = f`` with the smooth
manufactured solution by nutils (extra ``iga``) on the volume and on ``--levels - 1``
uniform h-refinements of it, and prints the L2 and H1 errors per level and the rates
(``log2`` of successive error ratios; optimal for degree p: L2 p+1, H1 p; the aim is
within 0.3 at the finest pair).

Cases: ``box`` = ``example:bulge:5`` (a deformed box, 3 x 3 x 3 elements), ``duck`` =
``../shared/data/splines/duck_brep_gismo.xml`` (17 x 11 x 7 elements after the edge
refinement; its third level has 84k elements and takes tens of minutes in nutils),
``tooth`` = a volume *produced from a mesh*, ``../shared/data/closed/tooth_molar_t8.stl``
through the whole mesh pipeline as ``nurbsfit solid tooth_molar_t8.stl --check-iga`` runs it
(:func:`nurbsfit.pipeline.solid.solid_from_mesh`: faces fitted with the accuracy ladder,
elasticity, D+C+H, improvement).

Measured (2 loaded cores, degree 2, the smooth solution; rates of the two refinements):

    case   net        elements (levels)      L2 rates     H1 rates     IGA s
    box    5x5x5      27 / 216 / 1728        2.86, 3.13   2.05, 2.06
    duck   18x12x8    1309 / 10472 / 83776   3.38, 3.18   2.44, 2.16   608
    tooth  8x9x9      294 / 2352 / 18816     3.23, 3.16   2.76, 2.32   255

The tooth (a volume produced from a mesh) meets the 0.3 aim in L2 (3.16 vs 3) and misses it in
H1 by 0.02 (2.32 vs 2): pre-asymptotic from above, falling by 0.44 per level; a fourth level
(150k elements, ~8x the third's 215 s) is beyond this machine.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_solid_iga.py --cases box,duck,tooth --levels 3``
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

HERE = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("NURBSFIT_DATA", HERE.parent / "shared" / "data"))
CASES = {"box": "example:bulge:5", "duck": str(DATA / "splines" / "duck_brep_gismo.xml"),
         "tooth": str(DATA / "closed" / "tooth_molar_t8.stl")}


def main(argv=None):
    from nurbsfit.pipeline.solid import MESH_SUFFIXES, load_faces, solid_from_mesh
    from nurbsfit.solid import build_solid
    from nurbsfit.solid.iga import poisson_convergence

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="box,duck,tooth")
    ap.add_argument("--levels", type=int, default=3)
    a = ap.parse_args(argv)
    for case in a.cases.split(","):
        t = time.perf_counter()
        if not Path(CASES[case]).exists() and not CASES[case].startswith("example:"):
            print(f"{case}: {CASES[case]} not found; skipped")
            continue
        if Path(CASES[case]).suffix.lower() in MESH_SUFFIXES:   # produced from a mesh, as the command does
            with tempfile.TemporaryDirectory() as tmp:
                res, _, _ = solid_from_mesh(CASES[case], tmp, quiet=True)
        else:
            res = build_solid(load_faces(CASES[case]))
        if not res.success:
            print(f"{case}: no valid volume ({res.summary['validity']['message']})")
            continue
        r = poisson_convergence(res.volume, levels=a.levels)
        print(f"{case}: net {tuple(res.volume.n_control)}, degree {r['degree']}, {r['solution']} "
              f"(solid {time.perf_counter() - t - r['seconds']:.1f} s, IGA {r['seconds']:.1f} s)")
        print(f"{'level':>5s} {'elements':>9s} {'dofs':>8s} {'L2 error':>11s} {'H1 error':>11s} "
              f"{'rate L2':>8s} {'rate H1':>8s} {'seconds':>8s}")
        for k, lv in enumerate(r["levels"]):
            rl = f"{r['rates']['l2'][k - 1]:8.2f}" if k else f"{'':8s}"
            rh = f"{r['rates']['h1'][k - 1]:8.2f}" if k else f"{'':8s}"
            print(f"{k:5d} {lv['n_elements']:9d} {lv['n_dofs']:8d} {lv['l2_error']:11.4e} {lv['h1_error']:11.4e} "
                  f"{rl} {rh} {lv['seconds']:8.1f}")
        print(f"optimal rates L2 {r['expected_rates']['l2']}, H1 {r['expected_rates']['h1']}; "
              f"finest pair within 0.3: {r['within_0.3']}")


if __name__ == "__main__":
    main()
