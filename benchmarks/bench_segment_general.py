"""Benchmark (issue 12, item 1): the general layout on generated plates of every topology it serves.

``nurbsfit.examples.holed_plate`` at several sizes: genus 2 and 3 closed, genus 2 with a hole, genus 1
with two holes, a pair of pants (genus 0, three loops); then shared closed scans with holes punched
(``--no-scans`` skips them; three to four round holes of 4 % of the diagonal at farthest-point spread
triangles: genus 0 with three or more loops, irregular triangles).  Where every boundary loop is a small
hole (the punched scans and plates), ``segment`` also makes the layout of the surface with its holes
filled and each cut out with a frame of four (:mod:`nurbsfit.segment._holes`) and keeps it on a tie of
the layout rules, so those rows can show the framed layout rather than the general one.  For each: whether ``nurbsfit.segment``
(``patches="fit"``, what ``nurbsfit surface`` uses) cuts it, the patches, the smallest patch's vertex
count (the issue's rule: >= 50 on a mesh of >= 2000 vertices), the worst aspect ratio, the partitions
tried and the seconds.  No data files needed.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src .venv/bin/python benchmarks/bench_segment_general.py [--no-scans | --scans-only]
"""

from __future__ import annotations

import time

CASES = [dict(holes=2), dict(holes=2, closed=False), dict(holes=1, punched=2), dict(holes=2, punched=1),
         dict(holes=2, resolution=12), dict(holes=2, resolution=16), dict(holes=2, closed=False, resolution=16),
         dict(holes=1, punched=2, resolution=16), dict(holes=2, punched=1, resolution=16),
         dict(holes=3, resolution=12)]


SCANS = [("closed/duck_gismo.stl", 3), ("closed/femur_gfx.stl", 4), ("closed/tooth_molar_t8.stl", 3)]


def punched(path, holes: int, radius: float = 0.04):
    """The mesh at ``path`` with ``holes`` round holes (``radius`` times the diagonal) around triangles
    spread by farthest-point sampling from triangle 0 (``bench_unseen.punched`` on the mesh's arrays)."""
    import sys
    from pathlib import Path

    from nurbsfit.mesh import TriMesh, read_mesh

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    try:
        from bench_unseen import punched as punch
    finally:
        sys.path.pop(0)
    m = read_mesh(path)
    v, f = punch(m.vertices, m.faces, holes, radius)
    return TriMesh(vertices=v, faces=f, name=f"{path.rsplit('/', 1)[-1]}, {holes} holes")


def main() -> int:
    import sys

    from nurbsfit.examples.handles import holed_plate
    from nurbsfit.mesh import topology
    from nurbsfit.segment import segment

    meshes = [] if "--scans-only" in sys.argv else [(str(kw), lambda kw=kw: holed_plate(**kw)) for kw in CASES]
    if "--no-scans" not in sys.argv:
        from pathlib import Path

        root = Path(__file__).resolve().parents[2] / "shared" / "data"
        for rel, k in SCANS:
            if (root / rel).exists():
                meshes.append((f"{rel.rsplit('/', 1)[-1]}, {k} holes", lambda p=str(root / rel), k=k: punched(p, k)))
            else:
                print(f"{rel}: not found under {root}, skipped")

    print(f"{'plate':<46} {'V':>6} {'genus':>5} {'loops':>5} {'patches':>7} {'min V':>6} {'aspect':>6} "
          f"{'tries':>5} {'s':>6}  layout")
    ok, t_all = 0, time.perf_counter()
    for name, make in meshes:
        m = make()
        rep = topology(m)
        t0 = time.perf_counter()
        head = f"{name:<46} {m.n_vertices:>6} {rep.genus:>5} {len(rep.boundary_loops):>5}"
        try:
            s = segment(m, patches="fit")
        except Exception as exc:  # noqa: BLE001 (reported as a row)
            print(f"{head} {'no':>7}  {str(exc)[:80]}  {time.perf_counter() - t0:.1f} s", flush=True)
            continue
        ok += 1
        print(f"{head} {s.n_patches:>7} {int(s.n_vertices.min()):>6} {float(s.aspect_ratio.max()):>6.2f} "
              f"{s.info.get('partitions_tried', '-'):>5} {time.perf_counter() - t0:>6.1f}  "
              f"{'framed' if 'holes' in s.info else s.method.split(' ')[0]}", flush=True)
    print(f"cut: {ok} of {len(meshes)} meshes, {time.perf_counter() - t_all:.0f} s in all")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
