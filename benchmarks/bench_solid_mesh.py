"""Solids from closed triangulations (paper 2 §5-6; its Tables 1, 2 and 4), all in one run.

For each closed mesh of ``../shared/data/closed`` it runs the whole command
``nurbsfit solid MESH -o OUT --quiet`` (a subprocess: imports, faces, solid, outputs),
times it, reads ``OUT/summary.json`` and prints

* Table 1: degrees, control net, Bezier elements;
* Table 2: invalid Bezier elements after each of the four initialisations (Coons,
  elasticity, Poisson, Laplace) of the fitted faces (``OUT/faces.json``);
* Table 4: seconds to a valid solid by technique, O / D / D+C / D+C+H, each from the same
  start (the elasticity initialisation of the command's faces, edges certified as
  ``build_solid`` does) and limited to ``--time-limit`` s: '/' when not valid in time,
  "refused: memory (X GB)" where O's dense problem exceeds ``make_valid``'s memory limit
  (the paper's "memory insufficient"), "/ (edges)" where det J is negative on the volume's
  edges (fixed by the faces: no technique can help); the command's own validity seconds
  beside them;
* the result: valid or not, certified min Bezier coefficient and sampled min det J of the
  final volume, boundary RMS / max deviation of the faces from the mesh (relative to the
  bounding-box diagonal), smallest and largest edge dihedral angle, whole-command seconds
  (wall and the child's CPU seconds: the machine is shared, CPU seconds are what an idle
  single core would take),
  whether the deviation aims are met, the rung chosen (knots / edge angle) and the knots of
  every accuracy rung tried (``faces_fit.accuracy``), the refits made / skipped (the ladder's
  budget is a count, ``--max-refits``: none skipped at any load), the layout (a principal axis or
  ``segment``) and the midpoint subdivisions of a small mesh.

Aims (issue 13): every one valid, boundary RMS <= 0.5 % and max <= 3 % of the diagonal,
whole command <= 60 s each.

Measured (defaults: degree 2, knots 6 + the accuracy ladder, edge angle 4°; 2 cores, quiet,
2026-12-17; Table 4 cells 120 s each)::

    mesh      net (el.)         inv. C/E/P/L       O          D      D+C    D+C+H  valid RMS%  max%  dih min  knots  cmd s (CPU)
    duck      12x25x13 (2530)   772/135/414/402    mem 40GB   41.2   2.7    2.5    yes   0.29  2.66  41.7     10     20.7 (20.6)
    femur     14x38x10 (3456)   1535/50/105/104    mem 75GB   6.0    2.0    4.3    yes   0.54  2.97  74.4     11     29.8 (29.8)
    tooth     8x9x9   (294)     64/0/27/28         0.0        0.0    0.0    0.0    yes   0.40  2.54  131.7    6       4.3 (4.1)
    penguin   9x23x9  (1029)    349/60/108/106     mem 6.8GB  10.1   /      /      yes   1.98  6.38  55.0     6      25.3 (25.2)
    mushroom  15x15x15 (2197)   1474/224/729/730   mem 30GB   mem    /      18.0   yes   0.44  2.25  20.1     12     31.5 (31.2)

(knots 6 before the ladder: duck 0.45/3.62, femur 0.96/4.11, mushroom 1.48/5.06; the duck's
rungs above 6 knots fold an edge with the paper's smoothing, its 10-knot rung refitted with
thin-plate weight 0.003 is convex; the femur's 12 folds, so 11 is kept; the penguin's
D+C / D+C+H from elasticity fail, the command's Laplace init fallback is valid in 2.1 s.)

After the crushed-map refits, the near-cusp rule and the dihedral-family refit
(``nurbsfit.pipeline.solid``; ``--quick --no-init-table``, the main branch before them run
just before in the same conditions: 2 cores at load 6-7, so wall seconds are inflated ~2x and
the CPU seconds are the comparable figure)::

    mesh      before: RMS%  max%  knots  CPU s     after: RMS%  max%  dih min  knots  CPU s  valid
    duck              0.29  2.66  10     22.6             0.29  2.66  41.7     10     20.8   yes
    femur             0.54  2.97  11     28.3             0.23  1.10  74.1     10     33.2   yes
    tooth             0.40  2.54  6       3.9             0.40  2.54  131.7    6       3.8   yes
    penguin           1.98  6.38  6      26.5             1.23  5.02  16.8     10     43.7   yes  (49.9 in a later run)
    mushroom          0.50  2.64  11     28.2             0.44  2.25  20.1     12     30.2   yes

(the mushroom's 12-knot faces need ~18 s of validity, on a loaded machine more than the
20 wall seconds a face flagged as folded used to get: 11 knots before; with the limit
stretched by the load, 12 at load ~2.)

The final code (all of the above plus the penguin's refit at +6 knots, thin-plate 0.001 then
0.003, narrower fold bridges, knots capped at 2x the median direction class), the full run,
2 cores, quiet, 2026-12-18 01:18-01:28 UTC::

    mesh      net (el.)         inv. C/E/P/L       O           D       D+C    D+C+H  valid RMS%  max%  dih min  knots  cmd s (CPU)
    duck      12x25x13 (2530)   772/135/414/402    mem 40GB    39.1    2.6    2.4    yes   0.29  2.66  41.7     10     20.6 (20.6)
    femur     15x37x11 (2541)   1180/57/93/88      mem 105GB   10.7    3.7    11.0   yes   0.23  1.10  74.1     10     31.9 (31.8)
    tooth     8x9x9   (294)     64/0/27/28         0.0         0.0     0.0    0.0    yes   0.40  2.54  131.7    6       3.8 (3.8)
    penguin   15x27x15 (4225)   1675/169/360/379   mem 111GB   /       12.6   11.2   yes   0.87  4.39  42.9     12     43.2 (43.2)
    mushroom  15x15x15 (2197)   1474/224/729/730   mem 30GB    mem     /      16.9   yes   0.44  2.25  20.1     12     30.5 (30.2)

Soft fold bridges for the penguin's refit (``nurbsfit.solid.faces`` step 9, data weights rising
smoothly from 0 to 1 towards the bridge radius; its first refit made whatever the CPU budget),
``--quick --no-init-table``, 2 cores at load 4-6 (2026-12-18 03:26-03:29 UTC, main's code first;
main skipped its refit there, the first rung's CPU seconds inflated by the load)::

    mesh      code    valid RMS%  max%  dih min  knots  cmd s (CPU)
    penguin   main    yes   1.98  6.38  55.0     6       91.6 (63.6)
    penguin   soft    yes   0.83  4.01  57.3     12     105.7 (63.2)

(main with its refit, 12 knots, hard bridges: 0.87 / 4.39, 42.9°.)  The other four meshes do not
reach that code and keep their figures (duck 0.29 / 2.66, femur 0.23 / 1.10, tooth 0.40 / 2.54,
mushroom 0.44 / 2.25, all valid; CPU s 27.7 / 44.4 / 5.8 / 50.3 at load 7-10).

Deterministic budgets (``nurbsfit.pipeline.solid``: the ladder's refits and the solids tried are
counts, the validity / improvement stages have no time limits, only their iteration and round
counts), ``--quick --no-init-table``, 2 cores at load 5-7 (three other engineers' runs), 2026-12-18
05:11-05:22 UTC; wall seconds inflated 2-5x and CPU seconds ~1.2-1.5x by the load (the idle
figures of the same work: duck 20.6, femur 31.9, tooth 3.8, penguin 43-49, mushroom 30.5)::

    mesh      net (el.)          valid RMS%  max%  dih min  knots  refits  cmd s (CPU)
    duck      12x25x13 (2530)    yes   0.29  2.66  41.7     10     4/0      38.2 (24.9)
    femur     15x37x11 (2541)    yes   0.23  1.10  74.1     10     2/0     175.5 (41.9)
    tooth     8x9x9   (294)      yes   0.40  2.54  131.7    6      0/0      26.2 (4.9)
    penguin   15x27x15 (4225)    yes   0.83  4.01  57.3     12     1/0     292.4 (57.3)
    mushroom  15x15x15 (2197)    yes   0.44  2.25  20.1     12     4/0     115.3 (33.3)

The same figures as the idle machine's; the main branch before (CPU-time gates) on the same
machine at load ~5 (04:47 UTC) kept the duck's first rung, 0.45 % / 3.62 % (its 8-knot refit
skipped: "time budget 30 CPU s"), and earlier, at load 6-8, the penguin's (1.98 % / 6.38 %).
The mushroom's 12-knot faces are flagged folded by two samples next to a corner, so their
validity stage gets ``FOLDED_VALIDITY_WORK`` (one divide-and-conquer round, 100 SLSQP
iterations per solve: 6 sub-problems, 110 iterations, min coefficient 1.1e-3) instead of 20 wall
seconds x the load (8 sub-problems, 196 iterations, 3.7e-5): valid either way, now the same
solid on every machine.

Footprints of the folded flipper faces (``nurbsfit.solid.faces`` step 12, the dihedral refit's
default ``DIHEDRAL_FOOTPRINT``), ``--quick --no-init-table``, 2 cores at load 2.3-3.3 (other
engineers' runs), 2026-12-18 07:46-08:25 UTC; main's code (``git archive`` of main into a folder,
this script run there with ``NURBSFIT_DATA``) and this one in pairs, alternating (CPU s: the load
moves them by +-12 s either way; main alone on a quieter machine 45.9-47.7)::

    mesh      code         valid RMS%  max%  dih min  knots  min coef.  CPU s
    penguin   main         yes   0.83  4.01  57.3     12     0.0114     72.2, 48.3, 47.5
    penguin   footprints   yes   0.83  3.31  57.3     12     0.0017     48.4, 50.2 (the last paired with 47.5)

(a first version that decided on a fit with its own unfold rounds: 61.8 and 57.9 paired with 72.2 and
48.3; the decision on one plain fit gives the same faces.)

The other four do not reach that code (their first layouts are convex) and keep their figures
and seconds: duck 0.29 / 2.66 (20.4 CPU s), femur 0.23 / 1.10 (31.5), tooth 0.40 / 2.54 (3.6),
mushroom 0.44 / 2.25 (29.8), all valid.  ``--per-face`` prints where the deviation is (penguin:
the bottom cap 37 % of the squared deviation, the two flipper faces 23 % / 36 %).

Dense scans (issue 13's robustness sweep; ``--subdivide dense``: the duck and the femur midpoint-
subdivided once, 36506 / 40618 vertices, the tooth twice, 28098; the same surfaces).  Main's code
(``git archive`` of main into a folder, this script run there with ``NURBSFIT_DATA``) and this
branch at the same time, one core each, 2 cores at load ~3.5-4 (other engineers' runs), 2026-12-18
10:38-10:50 UTC; CPU seconds of the whole command (wall inflated by the load)::

    mesh       main: RMS%  max%  knots  layout   CPU s     now: RMS%  max%  dih min  knots  layout   CPU s  valid
    duck             0.29  2.66  10     axis     22.3           0.29  2.66  41.7     10     axis     18.7   yes
    femur            0.23  1.10  10     axis     35.2           0.23  1.10  74.1     10     axis     28.5   yes
    tooth            0.40  2.54  6      axis      3.7           0.40  2.54  131.7    6      axis      3.4   yes
    penguin          0.83  3.31  12     axis     51.6           0.83  3.31  57.3     12     axis     48.8   yes
    mushroom         0.44  2.25  12     axis     31.8           0.44  2.25  20.1     12     axis     28.2   yes
    duck+s1          0.41  3.76  12     dihedral 168.9          0.24  2.58  124.3    10     segment  35.3   yes
    femur+s1         0.34  1.50  8      axis     61.8           0.34  1.50  86.4     8      axis     20.7   yes
    tooth+s2         0.36  2.28  6      axis     28.1           0.36  2.28  135.0    6      axis      7.0   yes

(every solid valid on both; the five keep their rungs, solids and figures bit for bit in the table.)
This branch merged with main at a4375f6 (the lead's segment changes), 10:56-11:01 UTC, a quieter
machine: the same eight rows of figures; CPU s duck+s1 29.6, femur+s1 18.7, tooth+s2 5.1 (the
first row of a fresh tree also compiles the numba kernels: duck 44.0 there, 46.3 in main's first run from a fresh archive).
Where it went (``nurbsfit.solid.faces`` step 13): all 13 candidate layouts were made before the
first was fitted (tooth+s2: 26 s of its 28 for a first layout that is kept; ``nurbsfit.segment``'s
sparse LU ~40 CPU s on femur+s1, which never chooses it); on duck+s1 every principal layout's
Eq.-30 faces fold at the crowded corner, so it fell through to the "dihedral" layouts and their
footprint search (156 s, every point against every triangle).  Now layouts are made when fitted
and cached, the segment layout only where no principal one is convex, a well-fitting folded
layout gets the thin-plate 0.003 before the next one (duck+s1: the segment layout, then its
refits from 0.003 to 10 knots), the data term is capped at 12000 points (numeric weights
density-independent above it), and the footprint test is limited to each point's height slab.
The femur+s1 stops at 8 knots (it meets the aims there, 0.34 % / 1.50 %; the original's 8-knot
rung has a 5.7° near-cusp and climbs to 10).  Not in the table: the penguin subdivided once
(13442 vertices) is valid at 1.07 % / 4.62 %, 80 CPU s (the original 0.83 % / 3.31 %, 49 s): its
3362 vertices are under the cap, so its dihedral refit's thin-plate 0.001 weighs 3.6x less
against the data on the subdivided one, and its unfold rounds (a constrained fit on all 13442
points each) cost 47 of the 80 s.  The duck subdivided twice (146018 vertices; one run, profiled,
10:50 UTC): valid, but at its first rung, 0.43 % / 4.18 %, 64.5 CPU s: its first principal layout is
convex there, its 10-knot Eq.-30 rung meets the aims (0.21 % / 2.75 %, convex) but its solid could
not be made valid (35 s of the validity stage's tries; the 8-knot rung folds at 341° and misses the
aims, so it gets no refold weight), so the command falls back to the first rung's solid.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_solid_mesh.py``
(``--subdivide dense`` or ``--subdivide 1`` / ``NAME:K,...`` adds subdivided variants as rows
``NAME+sK``; ``--only-subdivided`` leaves out the originals)
(``--meshes duck_gismo.stl,tooth_molar_t8.stl``; ``--args "--knots 8"`` passed to the command;
``--quick``: no Table 4 runs besides the command's; ``--no-init-table``: no Table 2;
``--args "--reweight 20"`` for the face-map reweighting, its table in ``nurbsfit.solid.faces``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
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
TECH = {"O": ("O",), "D": ("D",), "DC": ("D", "C"), "DCH": ("D", "C", "H")}
LABEL = {"O": "O", "D": "D", "DC": "D+C", "DCH": "D+C+H"}


def run_command(mesh: Path, out: Path, extra: list) -> tuple[float, float, int, str]:
    """Run the whole command; (wall seconds, CPU seconds of the child, exit code, last stderr line)."""
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "nurbsfit", "solid", str(mesh), "-o", str(out), "--quiet", *extra],
                       env=env, capture_output=True, text=True)
    secs = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    err = (p.stderr or "").strip().splitlines()[-1:] and p.stderr.strip().splitlines()[-1] or ""
    return secs, cpu, p.returncode, err


def _rungs(knots: list) -> str:
    """Knot counts of the accuracy rungs tried, e.g. '6..12' (7 rungs) or '6' (one)."""
    if not knots:
        return "-"
    return str(knots[0]) if len(knots) == 1 else f"{knots[0]}..{knots[-1]}"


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


def _cell(res, dt: float) -> str:
    """Table 4 cell: seconds, or why not (memory refusal, time limit, failure)."""
    if res is None:
        return "/ (error)"
    if res.success:
        return f"{dt:.1f}"
    msg = str(res.message)
    if "memory insufficient" in msg:
        gb = msg.split("need ~")[1].split(" GB")[0] if "need ~" in msg else "?"
        return f"refused: memory ({gb} GB)"
    if "along the volume's edges" in msg:
        return "/ (edges)"   # det J < 0 on the edges: fixed by the faces, no technique can help
    if "time limit" in msg:
        return f"/ (> {dt:.0f} s)"
    return f"/ (failed {dt:.0f} s)"


def technique_seconds(faces_path: Path, techniques: list, limit: float) -> dict:
    """Seconds of ``make_valid`` per technique from the same start (elasticity, certified edges).

    The start is what ``build_solid`` hands to the validity stage; every technique
    gets ``limit`` seconds and the default memory limit of ``make_valid`` (dense
    problems beyond it are refused, as the paper's "memory insufficient" for O).
    """
    from nurbsfit.solid import initialise, make_valid
    from nurbsfit.solid.build import certify_by_refinement
    from nurbsfit.spline.io import read_nurbsfit

    faces = read_nurbsfit(faces_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        v0 = initialise(faces, "elasticity")
        v0, _ = certify_by_refinement(v0, fixed_only=True)
    out = {}
    for tech in techniques:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = time.perf_counter()
            try:
                res = make_valid(v0, techniques=TECH[tech], quiet=True, time_limit=limit)
            except MemoryError:
                res = None
            except Exception as exc:   # noqa: BLE001 - reported in the cell, the table goes on
                print(f"  {faces_path.parent.name} {tech}: {type(exc).__name__}: {exc}", flush=True)
                res = None
            out[tech] = _cell(res, time.perf_counter() - t)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", default=",".join(MESHES))
    ap.add_argument("--args", default="", help="extra arguments of the solid command, e.g. '--knots 8'")
    ap.add_argument("--techniques", default="O,D,DC,DCH",
                    help="Table 4 columns timed on the command's faces (default O,D,DC,DCH; '' for none)")
    ap.add_argument("--quick", action="store_true", help="Table 4: only D+C+H (the command's own seconds)")
    ap.add_argument("--time-limit", type=float, default=120.0, help="seconds per Table 4 cell (default 120)")
    ap.add_argument("--no-init-table", action="store_true", help="skip Table 2 (the four initialisations)")
    ap.add_argument("--subdivide", default="",
                    help="also run midpoint-subdivided variants (the same surface, 4x the vertices per step): "
                         "'K' for every mesh, or 'NAME:K,...' (e.g. 'duck_gismo.stl:1,femur_gfx.stl:1,"
                         "tooth_molar_t8.stl:2'); 'dense': that list; rows named NAME+sK")
    ap.add_argument("--only-subdivided", action="store_true", help="with --subdivide: skip the original meshes")
    ap.add_argument("--per-face", action="store_true",
                    help="also print, per mesh, each face's points, RMS / max deviation and share of the squared "
                         "deviation (where the boundary deviation is), and each cube edge's dihedral range")
    a = ap.parse_args(argv)
    rows = []
    jobs = [] if a.only_subdivided else [(m, 0) for m in a.meshes.split(",") if m]
    jobs += _subdivided_jobs(a.subdivide, [m for m in a.meshes.split(",") if m])
    for name0, k_sub in jobs:
        mesh = DATA / "closed" / name0
        name = name0 + (f"+s{k_sub}" if k_sub else "")
        if not mesh.exists():
            print(f"{name}: not found under {DATA / 'closed'}; skipped")
            continue
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "out"
            if k_sub:
                mesh = subdivided(mesh, k_sub, Path(tmp))
            secs, cpu, rc, err = run_command(mesh, out, a.args.split())
            row = {"mesh": name, "rc": rc, "seconds": secs, "cpu": cpu, "error": err}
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
                    "rung": next((f"{e['knots']}/{e['edge_angle_deg']:g}" for e in ff.get("accuracy", [])
                                  if e.get("chosen")), None) or next(
                        (f"{e['knots']}/{e['edge_angle_deg']:g}" for e in ff.get("fallback", []) if e.get("chosen")), "-"),
                    "rungs": _rungs([e["knots"] for e in sorted(
                        (e for e in ff.get("accuracy", []) if "skipped" not in e), key=lambda e: e["rung"])]),
                    "refits": "{}/{}".format(
                        sum(1 for e in ff.get("accuracy", []) if e.get("rung", 0) > 0 and "skipped" not in e),
                        sum(1 for e in ff.get("accuracy", []) if "skipped" in e)),
                    "meets": ff.get("meets_aims"),
                    "layout": str((ff.get("layout") or {}).get("axis", "-"))[:7] if isinstance(
                        (ff.get("layout") or {}).get("axis"), str) else "axis",
                    "subdiv": ff.get("subdivisions", 0),
                    "faces": ff.get("faces"), "edges": ff.get("edges"),
                })
                if (out / "faces.json").exists():
                    if not a.no_init_table:
                        row["inits"] = init_counts(out / "faces.json")
                    techs = [] if a.quick else [t for t in a.techniques.split(",") if t]
                    if techs:
                        row["tech"] = technique_seconds(out / "faces.json", techs, a.time_limit)
            rows.append(row)
            print(f"{name}: rc {rc}, {secs:.1f} s ({cpu:.1f} CPU s)" + (f" ({err})" if rc else ""), flush=True)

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
    print("\nTable 4 (seconds to a valid solid by technique, elasticity initialisation of the command's faces; "
          f"'/' = not valid within {a.time_limit:g} s, 'refused: memory' = the dense problem of O exceeds "
          "make_valid's memory limit, as the paper's 'memory insufficient')")
    print(f"{'mesh':22s} {'O':>24s} {'D':>12s} {'D+C':>12s} {'D+C+H':>12s} {'command D+C+H':>14s}")
    for r in rows:
        t = r.get("tech", {})
        print(f"{r['mesh']:22s} {t.get('O', '-'):>24s} {t.get('D', '-'):>12s} {t.get('DC', '-'):>12s} "
              f"{t.get('DCH', '-'):>12s} {(f(r.get('t_validity'), '.1f') if r.get('valid') else '/'):>14s}")
    print("\nResult (aims: valid; RMS <= 0.5 %, max <= 3 % of the diagonal; command <= 60 s)")
    print(f"{'mesh':22s} {'valid':>5s} {'min Bez':>10s} {'min detJ':>10s} {'RMS %':>6s} {'max %':>6s} "
          f"{'aims':>4s} {'dih min':>7s} {'dih max':>7s} {'faces s':>7s} {'valid s':>7s} {'impr s':>7s} "
          f"{'cmd s':>6s} {'CPU s':>6s} {'knots/ang':>9s} {'rungs':>8s} {'refits':>6s} {'layout':>7s} {'subdiv':>6s}")
    for r in rows:
        print(f"{r['mesh']:22s} {('yes' if r.get('valid') else 'NO'):>5s} {f(r.get('min_bez'), '.3g'):>10s} "
              f"{f(r.get('min_det'), '.3g'):>10s} {f(None if r.get('rms') is None else 100 * r['rms'], '.2f'):>6s} "
              f"{f(None if r.get('max') is None else 100 * r['max'], '.2f'):>6s} "
              f"{('-' if r.get('meets') is None else ('yes' if r['meets'] else 'no')):>4s} {f(r.get('dih_min'), '.1f'):>7s} "
              f"{f(r.get('dih_max'), '.1f'):>7s} {f(r.get('t_faces'), '.1f'):>7s} {f(r.get('t_validity'), '.1f'):>7s} "
              f"{f(r.get('t_improve'), '.1f'):>7s} {r['seconds']:6.1f} {r['cpu']:6.1f} {r.get('rung', '-'):>9s} {r.get('rungs', '-'):>8s} {r.get('refits', '-'):>6s} "
              f"{r.get('layout', '-'):>7s} {r.get('subdiv', 0):>6d}")
    if a.per_face:
        print("\nPer face (deviation from the mesh in % of the diagonal; share: of the squared deviation summed "
              "over all mesh points)")
        for r in rows:
            for line in per_face_lines(r.get("faces"), r.get("edges")):
                print(f"{r['mesh']:22s} {line}")
    return 0


#: the dense variants of issue 13's robustness sweep (``--subdivide dense``)
DENSE = {"duck_gismo.stl": 1, "femur_gfx.stl": 1, "tooth_molar_t8.stl": 2}


def _subdivided_jobs(spec: str, meshes: list) -> list:
    """(mesh name, subdivisions) of ``--subdivide``: '' none, 'K' every mesh, 'dense' :data:`DENSE`,
    'NAME:K,...' those."""
    spec = spec.strip()
    if not spec:
        return []
    if spec == "dense":
        return [(m, k) for m, k in DENSE.items() if m in meshes]
    if spec.isdigit():
        return [(m, int(spec)) for m in meshes] if int(spec) > 0 else []
    out = []
    for item in spec.split(","):
        name, _, k = item.partition(":")
        out.append((name, int(k or 1)))
    return out


def subdivided(mesh: Path, k: int, folder: Path) -> Path:
    """The mesh split ``k`` times by midpoint subdivision (:func:`nurbsfit.solid.faces.midpoint_subdivide`,
    as ``trimesh.remesh.subdivide``: every triangle into four, the surface unchanged), written as STL."""
    import trimesh

    from nurbsfit.mesh import read_mesh
    from nurbsfit.solid.faces import midpoint_subdivide

    m = read_mesh(mesh)
    for _ in range(int(k)):
        m = midpoint_subdivide(m)
    path = folder / f"{mesh.stem}_s{k}.stl"
    trimesh.Trimesh(np.asarray(m.vertices), np.asarray(m.faces), process=False).export(path)
    return path


def per_face_lines(faces, edges) -> list:
    """Lines of the per-face table: points, RMS / max (% of the diagonal), share of the squared
    deviation (``n rms^2`` over its sum), folded samples; then one line of the cube edges' dihedral
    ranges (smallest over the edge's interior .. largest, degrees)."""
    if not faces:
        return ["-"]
    sq = [f["n_points"] * f["rms_distance_rel"] ** 2 for f in faces]
    tot = sum(sq) or 1.0
    out = [f"face {i}: {f['n_points']:5d} points  RMS {100 * f['rms_distance_rel']:5.2f}  max "
           f"{100 * f['max_distance_rel']:5.2f}  share {100 * q / tot:5.1f} %  folded samples "
           f"{f.get('n_folded_samples', 0)}" for i, (f, q) in enumerate(zip(faces, sq))]
    if edges:
        out.append("edges: " + "  ".join(f"{e['patches'][0]}-{e['patches'][1]} {e['min_dihedral_deg']:.0f}.."
                                          f"{e['max_dihedral_deg']:.0f}" for e in edges))
    return out


if __name__ == "__main__":
    raise SystemExit(main())
