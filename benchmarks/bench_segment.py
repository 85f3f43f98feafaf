"""Benchmark: automatic segmentation (``nurbsfit.segment``) of the shared closed, genus-1 and open meshes.

Per mesh: patches, worst patch aspect ratio, worst (per-patch mean) angle distortion of the
shape-preserving maps, fewest vertices in a patch, seconds of ``segment``; then, as the
end-to-end check that the patches are what the poly-NURBS fit consumes, one
``reconstruct_patches`` run (C1, degrees 3 3, 4 x 4 interior knots, no interchange formats):
its largest seam gap relative to the bounding-box diagonal (aim <= 1e-9: watertight), RMS
distance relative to the diagonal, and seconds.  For the open disks, the one-patch map's
distortion that decided the split is printed too.  Aims: valid layout on every mesh,
>= 50 vertices per patch on meshes of >= 2,000 vertices.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src .venv/bin/python benchmarks/bench_segment.py [--no-fit]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
MESHES = ["closed/duck_gismo.stl", "closed/femur_gfx.stl", "closed/tooth_molar_t8.stl", "closed/penguin.stl",
          "closed/mushroom_gismo.off", "genus1/torus_oded.stl", "genus1/torus_open_genus1.stl",
          "open/femur_sack.stl", "open/ear_nefertiti.stl", "open/face_fran_cut.stl"]


def main(fit: bool = True):
    import warnings

    from nurbsfit.errors import NurbsfitError
    from nurbsfit.mesh import orient_faces, read_mesh
    from nurbsfit.pipeline.patches import reconstruct_patches
    from nurbsfit.segment import patch_meshes, segment

    warnings.simplefilter("ignore")
    head = (f"{'mesh':<26} {'V':>6} {'patches':>7} {'worst AR':>8} {'worst AD°':>9} {'min V':>6} {'seg s':>6}"
            + (f" {'seam gap/diag':>13} {'RMS/diag':>9} {'fit s':>6}" if fit else "") + "  notes")
    print(head)
    bad = 0
    for rel in MESHES:
        p = DATA / rel
        if not p.exists():
            print(f"{rel:<26} (missing)")
            continue
        m = orient_faces(read_mesh(p), outward=True)
        t0 = time.perf_counter()
        try:
            seg = segment(m)
        except NurbsfitError as exc:
            bad += 1
            print(f"{Path(rel).name:<26} {m.n_vertices:>6} {'FAILED':>7}  {str(exc)[:150]}")
            continue
        ts = time.perf_counter() - t0
        line = (f"{Path(rel).name:<26} {m.n_vertices:>6} {seg.n_patches:>7} {seg.aspect_ratio.max():>8.2f} "
                f"{seg.angle_distortion.max():>9.1f} {int(seg.n_vertices.min()):>6} {ts:>6.1f}")
        if m.n_vertices >= 2000 and seg.n_vertices.min() < 50:
            bad += 1
        if fit:
            meshes, loc = patch_meshes(m, seg)
            with tempfile.TemporaryDirectory() as d:
                t1 = time.perf_counter()
                try:
                    run = reconstruct_patches(meshes, d, degrees=(3, 3), knots=(4, 4), continuity="C1", corners=loc,
                                              formats=[])
                    import json

                    s = json.loads((Path(d) / "summary.json").read_text())
                    diag = s["total"]["bbox_diagonal"]
                    line += (f" {s['max_seam_gap'] / diag:>13.1e} {s['total']['rms_distance_rel']:>9.4f} "
                             f"{time.perf_counter() - t1:>6.1f}")
                    del run
                except NurbsfitError as exc:
                    bad += 1
                    line += f" fit FAILED: {str(exc)[:100]}"
        one = seg.info.get("one_patch_map")
        if one:
            line += (f"  one-patch map: AD {one['angle_distortion_mean_deg']:.1f}°, area dist. "
                     f"{one['area_distortion_mean']:.3g} -> {one['decision']}")
        print(line, flush=True)
    print(f"{bad} mesh(es) failed or missed an aim")


if __name__ == "__main__":
    main(fit="--no-fit" not in sys.argv[1:])
