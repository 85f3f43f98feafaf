"""Scale: every stage of a fixed surface fit on subdivided scans of 100k, 1M, 5M triangles.

The meshes are ``../shared/data/open/face_fran_cut.stl`` subdivided (each level of
``trimesh.remesh.subdivide`` quadruples the triangles) to the level nearest the
requested size, written as binary STL to a cache folder (default a temp folder; never
in the repository).  For each size a child process (so that its peak RSS is that
size's alone) times, calling the library functions directly:

  read     - ``read_mesh`` (parse + validate + weld + drop duplicate faces), and
  weld     - of that, ``weld_vertices`` alone (exact + k-d tree merge),
  topo     - ``topology`` (loops, genus, non-manifold checks),
  map      - ``parametrize`` (its own check / weights / factor / solves / quality split),
  fit      - ``fit_surface``, degrees (3, 3), 30 x 30 interior knots, no distances,
  dist     - ``point_distances`` (Newton closest points) of all vertices,
  pictures - optional (``--pictures``): the uv map and the fitted surface as PNGs,

(after an untimed fit of the unsubdivided scan that compiles the numba kernels)

and its peak RSS (``resource.getrusage``).  The baseline in the same run is the
previous map solve, SuperLU with minimum-degree ordering on AᵀA + A
(``permc_spec="MMD_AT_PLUS_A"``), in another child process stopped after
``--baseline-timeout`` seconds; the ratio is baseline / new map solve (factor + solves).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_scale.py                 # 100k, 1M
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_scale.py --sizes 100k 1M 5M
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT.parent / "shared" / "data" / "open" / "face_fran_cut.stl"


def _size(s: str) -> int:
    s = s.lower()
    mult = {"k": 10**3, "m": 10**6}.get(s[-1], 1)
    return int(float(s.rstrip("km")) * mult)


def _rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20   # KiB -> GiB


def make_mesh(target: int, cache: Path) -> Path:
    """Binary STL of the source subdivided to the level nearest ``target`` triangles."""
    import trimesh

    from nurbsfit.mesh import read_mesh, write_mesh
    from nurbsfit.mesh import TriMesh

    base = read_mesh(SOURCE)
    level = max(0, int(round(np.log(target / base.n_faces) / np.log(4))))
    path = cache / f"{SOURCE.stem}_sub{level}.stl"
    if not path.exists():
        v, f = np.asarray(base.vertices), np.asarray(base.faces)
        for _ in range(level):
            v, f = trimesh.remesh.subdivide(v, f)
        write_mesh(TriMesh(v, f, name=path.stem), path)
    return path


def _child_stages(path: Path, pictures: bool) -> dict:
    from nurbsfit import fit_surface, point_distances
    from nurbsfit.mesh import read_mesh, topology, weld_vertices
    from nurbsfit.mesh.read import _parse_stl
    from nurbsfit.param import parametrize

    # compile the numba kernels first (not timed): a small fit and its distances
    small = read_mesh(SOURCE)
    sp = parametrize(small)
    sf = fit_surface(sp.mesh.vertices, sp.uv, degrees=(3, 3), n_knots=(30, 30), distances=False)
    point_distances(sf.surface, sp.mesh.vertices, sp.uv)
    out = {}
    t = time.perf_counter()
    mesh = read_mesh(path)
    out["read"] = time.perf_counter() - t
    raw, _, _ = _parse_stl(path.read_bytes(), str(path))
    t = time.perf_counter()
    weld_vertices(raw, 1e-9 * float(np.linalg.norm(np.ptp(raw, axis=0))))
    out["weld"] = time.perf_counter() - t
    del raw
    t = time.perf_counter()
    topology(mesh)
    out["topo"] = time.perf_counter() - t
    t = time.perf_counter()
    par = parametrize(mesh)
    out["map"] = time.perf_counter() - t
    out["map_split"] = par.info["seconds"]
    out["solver"] = par.info["solver"]
    out["flipped"] = par.flipped
    t = time.perf_counter()
    fit = fit_surface(par.mesh.vertices, par.uv, degrees=(3, 3), n_knots=(30, 30), distances=False)
    out["fit"] = time.perf_counter() - t
    t = time.perf_counter()
    d = point_distances(fit.surface, par.mesh.vertices, par.uv)
    out["dist"] = time.perf_counter() - t
    out["max_dist_rel"] = float(d.max() / np.linalg.norm(np.ptp(par.mesh.vertices, axis=0)))
    if pictures:
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib import pyplot as plt

        t = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            fig, ax = plt.subplots(figsize=(6, 6))
            ax.triplot(par.uv[:, 0], par.uv[:, 1], par.mesh.faces, lw=0.1)
            fig.savefig(Path(tmp) / "uv.png", dpi=100)
            plt.close(fig)
            uu, vv = np.meshgrid(np.linspace(0, 1, 200), np.linspace(0, 1, 200), indexing="ij")
            pts = fit.surface.evaluate(np.stack([uu.ravel(), vv.ravel()], 1)) if hasattr(
                fit.surface, "evaluate") else None
            if pts is not None:
                fig = plt.figure(figsize=(6, 6))
                fig.add_subplot(projection="3d").plot_surface(*np.asarray(pts).reshape(200, 200, 3).T)
                fig.savefig(Path(tmp) / "surface.png", dpi=100)
                plt.close(fig)
        out["pictures"] = time.perf_counter() - t
    out["n_faces"] = mesh.n_faces
    out["n_vertices"] = mesh.n_vertices
    out["peak_gb"] = _rss_gb()
    return out


def _child_baseline(path: Path) -> dict:
    """The previous map solve: SuperLU, MMD on A^T + A, SymmetricMode (same system)."""
    from scipy.sparse import csc_array
    from scipy.sparse.linalg import splu

    from nurbsfit.mesh import read_mesh
    from nurbsfit.param import _meshops
    from nurbsfit.param.boundary import boundary_sides, resolve_corners, square_boundary_map
    from nurbsfit.param.core import _assemble
    from nurbsfit.param.weights import ring_weights

    mesh = read_mesh(path)
    info = _meshops.analyse(mesh)
    c = resolve_corners(mesh, info.boundary, None)
    bnd, _ = boundary_sides(info.boundary, c)
    bnd, uvb = square_boundary_map(mesh.vertices, bnd, c)
    rows, cols, vals, _ = ring_weights(mesh.vertices, info.rings)
    a, rhs, _ = _assemble(mesh.n_vertices, info.interior, rows, cols, vals, bnd, uvb)
    rss0 = _rss_gb()
    t = time.perf_counter()
    lu = splu(csc_array(a), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
    lu.solve(rhs)
    return {"seconds": time.perf_counter() - t, "peak_gb": _rss_gb(), "rss_before_gb": rss0}


def _run_child(args: list[str], timeout: float):
    try:
        proc = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    if proc.returncode != 0:
        raise RuntimeError(f"child {args} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", nargs="+", default=["100k", "1M"], help="triangle counts (100k, 1M, 5M, ...)")
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "nurbsfit-bench-scale")
    ap.add_argument("--baseline-timeout", type=float, default=300.0,
                    help="seconds after which the old SuperLU solve is stopped (reported as '>')")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--pictures", action="store_true", help="also time the two pictures")
    ap.add_argument("--child", choices=["stages", "baseline"], help=argparse.SUPPRESS)
    ap.add_argument("--path", type=Path, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        res = _child_stages(a.path, a.pictures) if a.child == "stages" else _child_baseline(a.path)
        print(json.dumps(res))
        return 0
    a.cache.mkdir(parents=True, exist_ok=True)
    cols = ["read", "weld", "topo", "map", "fit", "dist"] + (["pictures"] if a.pictures else [])
    print(f"{'triangles':>10s} {'vertices':>9s} " + " ".join(f"{c:>7s}" for c in cols)
          + f" {'total':>7s} {'peakGB':>6s} | map: {'check':>6s} {'weights':>7s} {'factor':>6s} {'solves':>6s}"
          f" {'quality':>7s} solver | old solve {'s':>7s} {'GB':>5s} ratio", flush=True)
    for s in a.sizes:
        path = make_mesh(_size(s), a.cache)
        r = _run_child(["--child", "stages", "--path", str(path)] + (["--pictures"] if a.pictures else []), 3600)
        ms = r["map_split"]
        new_solve = ms["factorisation"] + ms["solves"]
        base = "skipped"
        if not a.no_baseline:
            b = _run_child(["--child", "baseline", "--path", str(path)], a.baseline_timeout + 120)
            if b is None or b["seconds"] > a.baseline_timeout:
                base = f"{'>' + format(a.baseline_timeout, '.0f'):>9s} {'?':>5s} >{a.baseline_timeout / new_solve:.1f}x"
            else:
                base = f"{b['seconds']:9.2f} {b['peak_gb']:5.2f} {b['seconds'] / new_solve:5.1f}x"
        total = sum(r[c] for c in cols if c != "weld")   # weld is part of read
        print(f"{r['n_faces']:10d} {r['n_vertices']:9d} " + " ".join(f"{r[c]:7.2f}" for c in cols)
              + f" {total:7.2f} {r['peak_gb']:6.2f} |      {ms['check']:6.2f} {ms['weights']:7.2f} "
              f"{ms['factorisation']:6.2f} {ms['solves']:6.2f} {ms['quality']:7.2f} {r['solver']:6s} | {base}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
