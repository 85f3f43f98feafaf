"""Benchmark (issue 12 item 3): small meshes under the closed defaults, without and with the sampling rule.

The closed search keeps at least six rows of control points per direction and patch, so a mesh
of a few hundred vertices gets about as many control points as vertices (N/CP ~ 1).  The rule
(:func:`nurbsfit.pipeline.closed.sample_small_mesh`): a mesh with fewer than 8 vertices per control
point of the smallest default nets is fitted to points on its triangles (midpoint subdivision).
For each mesh the default run (``reconstruct``, what ``nurbsfit surface`` runs) twice in one
process: mode ``vertices`` with the rule off (``SAMPLE_POINTS_PER_CP = 0``, the previous
behaviour) and mode ``sampled`` with it; RMS and max distance are measured on the mesh vertices
(% of the bounding-box diagonal) and, for the sampled run, on all the samples too.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src .venv/bin/python benchmarks/bench_small_meshes.py [NAME ...]
"""

from __future__ import annotations

import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
MESHES = ["open/powerplant_annulus_gismo.stl", "closed/mushroom_gismo.off", "closed/tooth_molar_t8.stl"]


def run_one(rel, mode):
    from nurbsfit.mesh import read_mesh
    from nurbsfit.pipeline import closed
    from nurbsfit.pipeline.surface import reconstruct

    mesh = read_mesh(DATA / rel)
    out = Path(tempfile.mkdtemp(prefix="bench_small_"))
    keep = closed.SAMPLE_POINTS_PER_CP
    closed.SAMPLE_POINTS_PER_CP = 0.0 if mode == "vertices" else keep
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run = reconstruct(mesh, out, quiet=True, formats="")
    finally:
        closed.SAMPLE_POINTS_PER_CP = keep
    s = run.summary
    sm = s["sampling"]
    return {"mesh": Path(rel).stem, "mode": mode, "V": sm["n_mesh_vertices"], "samples": sm["n_samples"],
            "levels": sm["subdivisions"], "P": s["n_patches"], "cp": s["n_independent_control_points"],
            "v_cp": s["vertices_per_control_point"], "s_cp": sm["n_samples"] / s["n_independent_control_points"],
            "rms_v": 100 * sm["rms_distance_rel_vertices"], "max_v": 100 * sm["max_distance_rel_vertices"],
            "rms_s": 100 * s["rms_distance_rel"], "max_s": 100 * s["max_distance_rel"],
            "gap": s["max_seam_gap_rel"], "s": time.perf_counter() - t0}


def main(argv):
    names = [a for a in argv if not a.startswith("--")]
    print(f"{'mesh':<28} {'mode':<8} {'V':>5} {'samples':>7} {'sub':>3} {'P':>2} {'CP':>5} {'V/CP':>5} {'S/CP':>5} "
          f"{'RMS%v':>6} {'max%v':>6} {'RMS%s':>6} {'max%s':>6} {'gap/diag':>9} {'s':>6}")
    print("(CP: independent control points; V/CP vertices, S/CP fitted points per control point; %v on the mesh\n"
          " vertices, %s on all fitted points, of the bounding-box diagonal)")
    for rel in MESHES:
        if names and not any(n in rel for n in names):
            continue
        if not (DATA / rel).exists():
            print(f"{Path(rel).stem:<28} missing")
            continue
        for mode in ("vertices", "sampled"):
            r = run_one(rel, mode)
            print(f"{r['mesh']:<28} {mode:<8} {r['V']:>5} {r['samples']:>7} {r['levels']:>3} {r['P']:>2} {r['cp']:>5} "
                  f"{r['v_cp']:>5.2f} {r['s_cp']:>5.2f} {r['rms_v']:>6.3f} {r['max_v']:>6.3f} {r['rms_s']:>6.3f} "
                  f"{r['max_s']:>6.3f} {r['gap']:>9.1e} {r['s']:>6.1f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
