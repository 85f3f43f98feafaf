"""Benchmark (issue 12 item 3): small meshes under the closed defaults, without and with the sampling rule.

The closed search keeps at least six rows of control points per direction and patch, so a mesh
of a few hundred vertices gets about as many control points as vertices (N/CP ~ 1).  The rule
(:func:`nurbsfit.pipeline.closed.sample_small_mesh`): a mesh with fewer than 8 vertices per control
point of the smallest default nets is fitted to points on its triangles (midpoint subdivision).
For each mesh the default run (``reconstruct``, what ``nurbsfit surface`` runs) twice in one
process: mode ``vertices`` with the rule off (``SAMPLE_POINTS_PER_CP = 0``, the previous
behaviour), mode ``sampled`` with it (the default) and mode ``uncapped`` with the samples but the
search not kept to the vertices' nets (``SAMPLE_KEEP_VERTEX_NETS = False``); RMS and max distance are measured on the mesh vertices
(% of the bounding-box diagonal), on all the fitted points, and between the surface and the mesh's
triangles both ways (exact point-to-triangle distances): surface -> mesh shows wiggles between the vertices.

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


def _closest_on_triangles(P, A, B, C):
    """Closest points of P (n, 3) on triangles (A, B, C) (n, 3) each (Ericson, Real-Time Collision Detection 5.1.5)."""
    import numpy as np

    ab, ac, ap = B - A, C - A, P - A
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = P - B
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = P - C
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    den = np.where(va + vb + vc == 0, 1.0, va + vb + vc)
    v, w = vb / den, vc / den
    out = A + ab * v[:, None] + ac * w[:, None]                     # inside the face
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    cases = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), B + (C - B) * t_bc[:, None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), A + ac * t_ac[:, None]),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), A + ab * t_ab[:, None]),
        ((d6 >= 0) & (d5 <= d6), C), ((d3 >= 0) & (d4 <= d3), B), ((d1 <= 0) & (d2 <= 0), A)]
    for mask, q in cases:            # the vertex regions last: they take precedence
        out = np.where(mask[:, None], q, out)
    return out


def point_mesh_distance(points, vertices, faces, k=24):
    """Distance of every point to a triangle mesh: exact to the best of the k triangles with the nearest centroids."""
    import numpy as np
    from scipy.spatial import cKDTree

    V, F = np.asarray(vertices, float), np.asarray(faces, np.int64)
    k = min(k, len(F))
    _, idx = cKDTree(V[F].mean(axis=1)).query(points, k=k)
    idx = idx.reshape(len(points), k)
    best = np.full(len(points), np.inf)
    for j in range(k):
        f = F[idx[:, j]]
        q = _closest_on_triangles(points, V[f[:, 0]], V[f[:, 1]], V[f[:, 2]])
        best = np.minimum(best, np.linalg.norm(points - q, axis=1))
    return best


def run_one(rel, mode):
    from nurbsfit.mesh import read_mesh
    from nurbsfit.pipeline import closed
    from nurbsfit.pipeline.surface import reconstruct

    mesh = read_mesh(DATA / rel)
    out = Path(tempfile.mkdtemp(prefix="bench_small_"))
    keep, keep_nets = closed.SAMPLE_POINTS_PER_CP, closed.SAMPLE_KEEP_VERTEX_NETS
    closed.SAMPLE_POINTS_PER_CP = 0.0 if mode == "vertices" else keep
    closed.SAMPLE_KEEP_VERTEX_NETS = mode != "uncapped"
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run = reconstruct(mesh, out, quiet=True, formats="")
    finally:
        closed.SAMPLE_POINTS_PER_CP, closed.SAMPLE_KEEP_VERTEX_NETS = keep, keep_nets
    secs = time.perf_counter() - t0
    s = run.summary
    # the surface against the mesh's triangles, both ways (exact point-to-triangle distances):
    # surface -> mesh on a 40 x 40 grid per patch shows wiggles between the vertices (over-fitting);
    # mesh -> surface on 2-level midpoint samples of the triangles, by the foot points of a dense
    # 120 x 120 tessellation of every patch
    import numpy as np

    g = np.linspace(0.0, 1.0, 40)
    uv = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    sp = np.concatenate([p.evaluate(uv) for p in run.surface.patches])
    d_sm = point_mesh_distance(sp, mesh.vertices, mesh.faces)
    from nurbsfit.solid.faces import midpoint_subdivide

    fine = midpoint_subdivide(midpoint_subdivide(mesh))
    h = np.linspace(0.0, 1.0, 121)
    tess = []
    for p in run.surface.patches:
        P = p.evaluate(np.stack(np.meshgrid(h, h, indexing="ij"), -1).reshape(-1, 2))
        i, j = np.meshgrid(np.arange(120), np.arange(120), indexing="ij")
        a = (i * 121 + j).ravel()
        tess.append((P, np.concatenate([np.c_[a, a + 121, a + 1], np.c_[a + 1, a + 121, a + 122]])))
    offs = np.cumsum([0] + [len(t[0]) for t in tess])
    d_ms = point_mesh_distance(np.asarray(fine.vertices, float), np.concatenate([t[0] for t in tess]),
                               np.concatenate([t[1] + o for t, o in zip(tess, offs)]))
    diag = s["bbox_diagonal"]
    sm = s["sampling"]
    return {"mesh": Path(rel).stem, "mode": mode, "V": sm["n_mesh_vertices"], "samples": sm["n_samples"],
            "levels": sm["subdivisions"], "P": s["n_patches"], "cp": s["n_independent_control_points"],
            "v_cp": s["vertices_per_control_point"], "s_cp": sm["n_samples"] / s["n_independent_control_points"],
            "rms_v": 100 * sm["rms_distance_rel_vertices"], "max_v": 100 * sm["max_distance_rel_vertices"],
            "rms_s": 100 * s["rms_distance_rel"], "max_s": 100 * s["max_distance_rel"],
            "gap": s["max_seam_gap_rel"], "s": secs, "cp_all": s["n_control_points"],
            "sm_rms": 100 * np.sqrt(np.mean(d_sm ** 2)) / diag, "sm_max": 100 * d_sm.max() / diag,
            "ms_rms": 100 * np.sqrt(np.mean(d_ms ** 2)) / diag, "ms_max": 100 * d_ms.max() / diag}


def main(argv):
    names = [a for a in argv if not a.startswith("--")]
    print(f"{'mesh':<26} {'mode':<8} {'V':>5} {'samples':>7} {'sub':>3} {'P':>2} {'CP':>4} {'CPall':>5} {'V/CP':>5} "
          f"{'S/CP':>5} {'RMS%v':>6} {'max%v':>6} {'RMS%s':>6} {'max%s':>6} {'S>M rms':>7} {'S>M max':>7} "
          f"{'M>S rms':>7} {'M>S max':>7} {'gap/diag':>9} {'s':>6}")
    print("(CP: independent control points, CPall: all; V/CP vertices, S/CP fitted points per independent control\n"
          " point; %v on the mesh vertices, %s on all fitted points; S>M: surface grid to the mesh triangles,\n"
          " M>S: points on the triangles to the surface; all % of the bounding-box diagonal)")
    for rel in MESHES:
        if names and not any(n in rel for n in names):
            continue
        if not (DATA / rel).exists():
            print(f"{Path(rel).stem:<28} missing")
            continue
        for mode in ("vertices", "sampled", "uncapped"):
            r = run_one(rel, mode)
            print(f"{r['mesh']:<26} {mode:<8} {r['V']:>5} {r['samples']:>7} {r['levels']:>3} {r['P']:>2} {r['cp']:>4} "
                  f"{r['cp_all']:>5} {r['v_cp']:>5.2f} {r['s_cp']:>5.2f} {r['rms_v']:>6.3f} {r['max_v']:>6.3f} "
                  f"{r['rms_s']:>6.3f} {r['max_s']:>6.3f} {r['sm_rms']:>7.3f} {r['sm_max']:>7.3f} {r['ms_rms']:>7.3f} "
                  f"{r['ms_max']:>7.3f} {r['gap']:>9.1e} {r['s']:>6.1f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
