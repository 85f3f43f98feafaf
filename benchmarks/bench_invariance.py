"""Same shape, same answer: the default ``surface`` run under 4× resampling and under a change of units.

Issue 11, item 1: sampling the same surface with 4× the points (every triangle split into four at
its edge midpoints) must give the same degrees and knot counts within 20 %, and scaling the mesh
by 1e-3 or 1e3 the same result.  For each mesh this runs the whole default reconstruction
(:func:`nurbsfit.pipeline.surface.reconstruct`: map, search, refinement, correction) on the mesh,
its subdivision and its scaled copies, and prints degrees, interior knots, control points, the
RMS distance relative to the bounding-box diagonal and the seconds, with "ok" where the degrees
and knot counts lie within 20 % (knot counts: within max(1, 20 %)) of the original's.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_invariance.py [--meshes open/ear_nefertiti.stl ...]``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

DATA = Path(os.environ.get("NURBSFIT_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))
DEFAULT = ["open/face_fran_cut.stl", "patches/femur4_patch0.stl", "open/ear_nefertiti.stl"]


def subdivide(mesh):
    """Midpoint subdivision: every triangle into four (new vertices at the edge midpoints)."""
    from nurbsfit.mesh import TriMesh

    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    inv = inv.ravel()
    n, m = len(V), len(F)
    V2 = np.vstack([V, 0.5 * (V[uniq[:, 0]] + V[uniq[:, 1]])])
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = n + inv[:m], n + inv[m:2 * m], n + inv[2 * m:]
    F2 = np.vstack([np.c_[a, ab, ca], np.c_[ab, b, bc], np.c_[ca, bc, c], np.c_[ab, bc, ca]])
    return TriMesh(V2, F2, name=f"{mesh.name} (4x)")


def run(mesh, seed):
    from nurbsfit.pipeline.surface import reconstruct

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        r = reconstruct(mesh, tmp, seed=seed, quiet=True, jobs=2)
        s = r.summary
        return {"p": tuple(s["degrees"]), "r": tuple(s["interior_knots"]), "cp": s["n_control_points"],
                "rms": s["rms_distance_rel"], "s": time.perf_counter() - t0}


def within(a, b):
    return all(abs(x - y) <= 0.2 * x for x, y in zip(a["p"], b["p"])) and \
        all(abs(x - y) <= max(1, 0.2 * x) for x, y in zip(a["r"], b["r"]))


def main(argv=None):
    from nurbsfit.mesh import TriMesh, read_mesh

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", nargs="+", default=DEFAULT)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rows = []
    for rel in args.meshes:
        path = DATA / rel
        if not path.exists():
            print(f"skip {rel}: not found under {DATA}", file=sys.stderr)
            continue
        m = read_mesh(path)
        V = np.asarray(m.vertices)
        variants = [("original", m), ("4x subdivided", subdivide(m)),
                    ("x 1e-3", TriMesh(V * 1e-3, m.faces, name=m.name)), ("x 1e3", TriMesh(V * 1e3, m.faces, name=m.name))]
        base = None
        for label, mm in variants:
            res = run(mm, args.seed)
            base = base or res
            rows.append((Path(rel).stem, label, mm.n_vertices, res, "—" if res is base else ("ok" if within(base, res) else "NO")))
            print(f"{Path(rel).stem} {label}: {res['s']:.1f} s", file=sys.stderr, flush=True)
    print("\n| mesh | variant | N | degrees | interior knots | CP | RMS / diag | s | within 20 % |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, label, n, r, ok in rows:
        print(f"| {name} | {label} | {n} | {r['p'][0]},{r['p'][1]} | {r['r'][0]},{r['r'][1]} | {r['cp']} | "
              f"{r['rms']:.3e} | {r['s']:.1f} | {ok} |")


if __name__ == "__main__":
    main()
