"""Solids from closed triangulations (paper 2 §5-6; its Tables 1, 2 and 4), all in one run.

For each closed mesh of ``../shared/data/closed`` it runs the whole command
``nurbsfit solid MESH -o OUT --quiet`` (a subprocess: imports, faces, solid, outputs),
times it, reads ``OUT/summary.json`` and prints

* Table 1: degrees, control net, Bezier elements;
* Table 2: invalid Bezier elements after each of the four initialisations (Coons,
  elasticity, Poisson, Laplace) of the fitted faces (``OUT/faces.json``);
* Table 4: seconds of the validity stage by technique (D+C+H from the command; D and D+C
  with ``--techniques``, O with ``--with-o``, each limited to ``--time-limit`` s, '/' when
  not finished or refused);
* the result: valid or not, certified min Bezier coefficient and sampled min det J of the
  final volume, boundary RMS / max deviation of the faces from the mesh (relative to the
  bounding-box diagonal), smallest and largest edge dihedral angle, whole-command seconds,
  the fallback rung chosen (knots / edge angle), the layout (a principal axis or
  ``segment``) and the midpoint subdivisions of a small mesh.

Aims (issue 13): every one valid, boundary RMS <= 0.5 % and max <= 3 % of the diagonal,
whole command <= 60 s each.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_solid_mesh.py``
(``--meshes duck_gismo.stl,tooth_molar_t8.stl``; ``--args "--knots 8"`` passed to the command;
``--args "--reweight 20"`` for the face-map reweighting, its table in ``nurbsfit.solid.faces``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

DATA = Path(os.environ.get("NURBSFIT_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
MESHES = ["duck_gismo.stl", "femur_gfx.stl", "tooth_molar_t8.stl", "penguin.stl", "mushroom_gismo.off"]
INITS = ["coons", "elasticity", "poisson", "laplace"]


def run_command(mesh: Path, out: Path, extra: list) -> tuple[float, int, str]:
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "nurbsfit", "solid", str(mesh), "-o", str(out), "--quiet", *extra],
                       env=env, capture_output=True, text=True)
    return time.perf_counter() - t, p.returncode, (p.stderr or "").strip().splitlines()[-1:] and p.stderr.strip().splitlines()[-1] or ""


def init_counts(faces_path: Path) -> dict:
    from nurbsfit.solid import initialise, invalid_elements
    from nurbsfit.spline.io import read_nurbsfit

    faces = read_nurbsfit(faces_path)
    out = {}
    for m in INITS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            v = initialise(faces, m)
        out[m] = int(np.count_nonzero(invalid_elements(v)))
    return out


def technique_seconds(faces_path: Path, techniques: list, limit: float) -> dict:
    from nurbsfit.solid import initialise, make_valid
    from nurbsfit.solid.build import certify_by_refinement
    from nurbsfit.spline.io import read_nurbsfit

    faces = read_nurbsfit(faces_path)
    v0 = initialise(faces, "elasticity")
    v0, _ = certify_by_refinement(v0, fixed_only=True)
    out = {}
    for tech in techniques:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = time.perf_counter()
            try:
                r = make_valid(v0, techniques=tuple(tech) if tech != "O" else ("O",), quiet=True, time_limit=limit)
                ok = bool(r.success)
            except Exception:   # noqa: BLE001 - refused (memory) or failed: reported as '/'
                ok = False
            dt = time.perf_counter() - t
        out[tech] = f"{dt:.1f}" if ok else "/"
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", default=",".join(MESHES))
    ap.add_argument("--args", default="", help="extra arguments of the solid command, e.g. '--knots 8'")
    ap.add_argument("--techniques", action="store_true", help="also time D and D+C (Table 4)")
    ap.add_argument("--with-o", action="store_true", help="also time O (direct optimisation, Table 4)")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--no-init-table", action="store_true", help="skip Table 2 (the four initialisations)")
    a = ap.parse_args(argv)
    rows = []
    for name in [m for m in a.meshes.split(",") if m]:
        mesh = DATA / "closed" / name
        if not mesh.exists():
            print(f"{name}: not found under {DATA / 'closed'}; skipped")
            continue
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "out"
            secs, rc, err = run_command(mesh, out, a.args.split())
            row = {"mesh": name, "rc": rc, "seconds": secs, "error": err}
            sp = out / "summary.json"
            if sp.exists():
                s = json.loads(sp.read_text())
                ff = s.get("faces_fit", {})
                fin = s.get("improved") or s.get("valid") or s.get("attempted") or s.get("initial") or {}
                row.update({
                    "degrees": s.get("degrees"), "n_control": s.get("n_control"),
                    "n_elements": (s.get("initial") or {}).get("n_elements"),
                    "valid": bool(s.get("is_valid")), "certified": bool(s.get("certified")),
                    "min_bez": fin.get("min_bezier_coefficient"), "min_det": fin.get("sampled_min_det_j"),
                    "rms": ff.get("total", {}).get("rms_distance_rel"), "max": ff.get("total", {}).get("max_distance_rel"),
                    "dih_min": ff.get("min_edge_dihedral_deg"), "dih_max": ff.get("max_edge_dihedral_deg"),
                    "t_faces": s.get("seconds", {}).get("fit_faces"), "t_validity": s.get("seconds", {}).get("validity"),
                    "t_improve": s.get("seconds", {}).get("improve"),
                    "inv_init": (s.get("invalid_elements") or {}).get("initial"),
                    "rung": next((f"{e['knots']}/{e['edge_angle_deg']:g}" for e in ff.get("fallback", [])
                                  if e.get("chosen")), "-"),
                    "layout": str((ff.get("layout") or {}).get("axis", "-"))[:7] if isinstance(
                        (ff.get("layout") or {}).get("axis"), str) else "axis",
                    "subdiv": ff.get("subdivisions", 0),
                })
                if (out / "faces.json").exists():
                    if not a.no_init_table:
                        row["inits"] = init_counts(out / "faces.json")
                    techs = (["O"] if a.with_o else []) + (["D", "DC"] if a.techniques else [])
                    if techs:
                        row["tech"] = technique_seconds(out / "faces.json", techs, a.time_limit)
            rows.append(row)
            print(f"{name}: rc {rc}, {secs:.1f} s" + (f" ({err})" if rc else ""), flush=True)

    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    print("\nTable 1 (statistics of the solids)")
    print(f"{'mesh':22s} {'degrees':>9s} {'control net':>16s} {'Bezier el.':>10s}")
    for r in rows:
        n = r.get("n_control")
        print(f"{r['mesh']:22s} {str(r.get('degrees')):>9s} "
              f"{('x'.join(map(str, n)) + '=' + str(int(np.prod(n)))) if n else '-':>16s} {f(r.get('n_elements'), 'd'):>10s}")
    if any("inits" in r for r in rows):
        print("\nTable 2 (invalid Bezier elements after each initialisation)")
        print(f"{'mesh':22s} " + " ".join(f"{m:>10s}" for m in INITS))
        for r in rows:
            if "inits" in r:
                print(f"{r['mesh']:22s} " + " ".join(f"{r['inits'][m]:>10d}" for m in INITS))
    print("\nTable 4 (seconds of the validity stage by technique; elasticity initialisation)")
    print(f"{'mesh':22s} {'O':>7s} {'D':>7s} {'D+C':>7s} {'D+C+H':>7s}")
    for r in rows:
        t = r.get("tech", {})
        print(f"{r['mesh']:22s} {t.get('O', '-'):>7s} {t.get('D', '-'):>7s} {t.get('DC', '-'):>7s} "
              f"{(f(r.get('t_validity'), '.1f') if r.get('valid') else '/'):>7s}")
    print("\nResult (aims: valid; RMS <= 0.5 %, max <= 3 % of the diagonal; command <= 60 s)")
    print(f"{'mesh':22s} {'valid':>5s} {'min Bez':>10s} {'min detJ':>10s} {'RMS %':>6s} {'max %':>6s} "
          f"{'dih min':>7s} {'dih max':>7s} {'faces s':>7s} {'valid s':>7s} {'impr s':>7s} {'cmd s':>6s} "
          f"{'knots/ang':>9s} {'layout':>7s} {'subdiv':>6s}")
    for r in rows:
        print(f"{r['mesh']:22s} {('yes' if r.get('valid') else 'NO'):>5s} {f(r.get('min_bez'), '.3g'):>10s} "
              f"{f(r.get('min_det'), '.3g'):>10s} {f(None if r.get('rms') is None else 100 * r['rms'], '.2f'):>6s} "
              f"{f(None if r.get('max') is None else 100 * r['max'], '.2f'):>6s} {f(r.get('dih_min'), '.1f'):>7s} "
              f"{f(r.get('dih_max'), '.1f'):>7s} {f(r.get('t_faces'), '.1f'):>7s} {f(r.get('t_validity'), '.1f'):>7s} "
              f"{f(r.get('t_improve'), '.1f'):>7s} {r['seconds']:6.1f} {r.get('rung', '-'):>9s} "
              f"{r.get('layout', '-'):>7s} {r.get('subdiv', 0):>6d}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
