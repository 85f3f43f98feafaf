"""Paper 2, Table 2 and Table 5 for the duck and the generated boxes.

Table 2 form: invalid Bézier elements of the initial solid per initialisation.
Table 5 form: quality of the valid solid (1) and after the improvement of Eq. 16 (2):
det J min/max, mean/std of condition number, Oddy metric and orthogonality at the Gauss
points, plus the seconds to a valid solid and whether it is certified (min Bézier
coefficient > 0 and sampled min det J > 0).

Run (from the project root):

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/solid_tables.py [--json out.json]
        [--cases duck,plain,bulge,dent,twist,neck] [--validity-per-init duck]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DUCK = Path(os.environ.get("NURBSFIT_DATA", ROOT.parent / "shared" / "data")) / "splines" / "duck_brep_gismo.xml"


def _source(case):
    return str(DUCK) if case == "duck" else f"example:{case}"


def main(argv=None):
    from nurbsfit.pipeline import load_faces
    from nurbsfit.solid import box_from_faces, build_solid, initialise, invalid_elements

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="duck,plain,bulge,dent,twist,neck")
    ap.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    ap.add_argument("--init", default="elasticity", help="initialisation for Table 5 (default elasticity)")
    ap.add_argument("--validity-per-init", default="", metavar="CASES",
                    help="also time make_valid from every initialisation for these cases (e.g. duck; slow)")
    args = ap.parse_args(argv)
    cases = [c for c in args.cases.split(",") if c]
    if "duck" in cases and not DUCK.exists():
        print(f"(skipping duck: {DUCK} not found)", file=sys.stderr)
        cases.remove("duck")
    inits = ("coons", "elasticity", "poisson", "laplace")
    t2, t5 = {}, {}
    for case in cases:
        box = box_from_faces(load_faces(_source(case)))
        nel = None
        row = {}
        for par in ("greville", "uniform"):
            for m in inits:
                bad = invalid_elements(initialise(box, m, parameters=par))
                row[f"{m}/{par}"] = int(bad.sum())
                nel = bad.size
        t2[case] = {"n_control": list(box.n_control), "n_elements": nel, **row}
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = build_solid(load_faces(_source(case)), name=_source(case), init=args.init)
        s = r.summary
        t5[case] = {"status": s["status"], "certified": s["certified"], "seconds": s["seconds"],
                    "total_seconds": time.perf_counter() - t, "n_control_final": s["n_control"],
                    "validity": s["validity"], "improvement": s.get("improvement"),
                    "valid": s["valid"], "improved": s["improved"]}
        print(f"[{case}] {s['status']}, certified={s['certified']}, {time.perf_counter() - t:.1f} s", file=sys.stderr)

    print("\nTable 2 form: invalid Bézier elements of the initial solid (elements in total); node parameters "
          "at the Greville abscissae (default) / uniform (the paper's i/m and uniform reference elements)\n")
    print("| model | control net | Coons | Elasticity | Poisson | Laplace |")
    print("|---|---|---|---|---|---|")
    for case, r in t2.items():
        net = "x".join(str(x) for x in r["n_control"])
        cells = " | ".join(f"{r[m + '/greville']} / {r[m + '/uniform']}" for m in inits)
        print(f"| {case} | {net} ({r['n_elements']} el.) | {cells} |")
    print(f"\nTable 5 form ({args.init} initialisation): 1 = valid solid, 2 = after minimising Eq. 16 "
          "(lambda = 1, 1)\n")
    print("| model | det J min | det J max | f_cond mu | f_cond sigma | f_Oddy mu | f_Oddy sigma | f_perp mu "
          "| f_perp sigma | min Bézier coeff. | sampled min det J |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for case, r in t5.items():
        for tag, st in (("1", r["valid"]), ("2", r["improved"])):
            if st is None:
                print(f"| {case} {tag} | (not valid) | | | | | | | | | |")
                continue
            q = st["quality"]
            print(f"| {case} {tag} | {q['det_j_min']:.4g} | {q['det_j_max']:.4g} | {q['condition_mean']:.3f} "
                  f"| {q['condition_std']:.3f} | {q['oddy_mean']:.3f} | {q['oddy_std']:.3f} "
                  f"| {q['orthogonality_mean']:.3f} | {q['orthogonality_std']:.3f} "
                  f"| {st['min_bezier_coefficient']:.3g} | {st['sampled_min_det_j']:.3g} |")
    print("\nSeconds per stage (faces, initialise, validity, improve) and the validity outcome\n")
    print("| model | final net | faces | initialise | validity | improve | invalid before -> after | certified |")
    print("|---|---|---|---|---|---|---|---|")
    for case, r in t5.items():
        sec = r["seconds"]
        v = r["validity"]
        print(f"| {case} | {'x'.join(str(x) for x in r['n_control_final'])} | {sec['faces']:.2f} "
              f"| {sec['initialise']:.2f} | {sec['validity']:.2f} | {sec['improve']:.2f} "
              f"| {v['n_invalid_before']} -> {v['n_invalid_after']} | {r['certified']} |")
    per_init = {}
    for case in [c for c in args.validity_per_init.split(",") if c]:
        per_init[case] = {}
        for m in inits:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = build_solid(load_faces(_source(case)), name=_source(case), init=m, improve=False)
            per_init[case][m] = {"status": r.summary["status"], "seconds": r.summary["seconds"]["validity"],
                                 "n_invalid_before": r.summary["validity"]["n_invalid_before"]}
            print(f"[{case} / {m}] {r.summary['status']} {r.summary['seconds']['validity']:.1f} s", file=sys.stderr)
    if per_init:
        print("\nSeconds to a valid solid per initialisation (paper 2, Fig. 9 captions)\n")
        print("| model | Coons | Elasticity | Poisson | Laplace |")
        print("|---|---|---|---|---|")
        for case, row in per_init.items():
            cells = " | ".join(f"{row[m]['seconds']:.1f} s ({row[m]['n_invalid_before']} inv.)"
                               + ("" if row[m]["status"] == "valid" else " FAILED") for m in inits)
            print(f"| {case} | {cells} |")
    if args.json:
        data = {"table2": t2, "table5": t5, "validity_per_init": per_init}
        Path(args.json).write_text(json.dumps(data, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
