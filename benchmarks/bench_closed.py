"""Benchmark (issue 12): closed and genus-g scans to a watertight C1 poly-NURBS and a STEP solid.

For every mesh: the segmentation (patches, worst aspect ratio and angle distortion), then
``reconstruct`` (what ``nurbsfit surface`` runs) once with a fixed fit (bicubic, the
default knots for N/CP >= 8: ``default_closed_knots``) and once with the default (the
poly-NURBS search), each with ``--formats step``; the STEP file is read back with
OpenCascade (``check_step_solid``: BRepCheck_Analyzer validity, closed shell, volume)
and its volume compared with the mesh's enclosed volume (trimesh ``mesh.volume``).
A mesh the segmentation does not handle yet is listed with the reason.

Aims: RMS <= 0.3 % and max <= 2 % of the bounding-box diagonal at N/CP >= 8; seam gaps
<= 1e-9 of the diagonal; STEP valid on every closed mesh with volume error < 1 %;
fixed fit <= 10 s and default <= 90 s for a 10k-vertex mesh.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src .venv/bin/python benchmarks/bench_closed.py [--fixed-only | --default-only] [NAME ...]

``--generated``: also the generated plates of ``GENERATED`` (genus 2, pants, genus 1 with two holes,
a coarse genus 2), which take the general layout of :mod:`nurbsfit.segment._general`; with a name, e.g.
``--generated pretzel2``, only those.

``--holed``: also shared closed scans with round holes punched (``HOLED``: name -> mesh, holes, radius
as a fraction of the diagonal; ``bench_segment_general.punched``), and femur_sack (a hole of its own): the
segmentation fills small holes for the layout and cuts each out with a frame of four
(:mod:`nurbsfit.segment._holes`), or takes the surface's own layout (a disk's rings, an annulus, the
general layout) where framing fails or breaks more of the layout rules.

``--dense``: the dense closed scans of issue 12's brief beside the meshes they come from: duck_gismo and
femur_gfx as read and subdivided once and twice (``DENSE``: ``trimesh.remesh.subdivide``, ~36-41k and
~145-160k vertices), each row in a process of its own so that its peak memory (``MB``, the resident set's
maximum) is its own; a line per row with the degrees and knot counts against the original's (issue 11's
rule: within 20 %) and the aims (the whole run <= 90 s below 50k vertices, <= 180 s below 200k, <= 2 GB).
With ``--default-only`` (recommended: the dense rows take minutes) only the default run.  ``--carry``: the
twice-subdivided rows (~145-160k vertices) in mode ``carried``, the default run with the original mesh's segmentation carried over to the
subdivision (each child face its parent's label, the same corner vertices), which times the fitting stages
apart from the segmentation (on ~145k vertices the segmentation's minimum-degree SuperLU took > 3 minutes
and > 3.6 GB, 12/2026); e.g. ``--dense --default-only --carry duck femur``.

``--default-only``: only the default run (no fixed fit).  The default run ends with the two-sided fit
(:mod:`nurbsfit.fit.multipatch_twosided`); its line gives the surface-to-mesh max before -> after (to the
triangles, as ``summary.json["surface_to_mesh"]``; the table's ``s>m%`` is the nearest-vertex bound of a
subdivided mesh below, up to 0.1 % of the diagonal more), RMS and max before -> after, rounds and seconds.

``--six``: the default run twice per mesh, first with the six-patch cube layout forced
(``patches=6``, mode ``six``) and then as ``nurbsfit surface`` runs it (mode ``default``:
``nurbsfit.segment(patches="fit")``, the six unless a patch's map squeezes a protrusion, then
rings and inset splits: the penguin), so the before/after figures come from one run.  The
``fixed`` mode takes its knots for six patches (``default_closed_knots`` of V/6 each), so on a
mesh that gets more patches its N/CP is below 8.

``--dop2``: the default run three times per mesh: mode ``bspline`` without the DOP-II weights
(``reconstruct_closed(dop2=False)``), mode ``cr3`` the same with three rounds of parameter correction
(as many as the DOP-II run does: two, DOP-II, one more), and mode ``dop2`` with them (the default), with
a line of the DOP-II stage's figures.

``--dop``: the search twice per mesh, mode ``search`` without the DOP-I knot refinement after it
(``reconstruct_closed(dop=False)``) and mode ``dop`` with it (the default), with a line of the DOP-I
stage's own figures (f̃, RMS and max before/after it, solves, seconds).
"""

from __future__ import annotations

import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
MESHES = ["closed/duck_gismo.stl", "closed/femur_gfx.stl", "closed/tooth_molar_t8.stl", "closed/penguin.stl",
          "closed/mushroom_gismo.off", "genus1/torus_oded.stl", "genus1/torus_open_genus1.stl"]
#: ``--generated``: topologies the shared data lacks (the general layout), from
#: nurbsfit.examples.handles.holed_plate: genus 2 closed, a pair of pants (genus 0, three loops),
#: genus 1 with two holes, and a coarse genus-2 plate (subdivided by the closed pipeline)
HOLED = {"holed:duck_1x4pct": ("closed/duck_gismo.stl", 1, 0.04), "holed:duck_2x1pct": ("closed/duck_gismo.stl", 2, 0.01),
         "holed:duck_3x4pct": ("closed/duck_gismo.stl", 3, 0.04), "holed:penguin_1x3pct": ("closed/penguin.stl", 1, 0.03),
         "holed:penguin_3x3pct": ("closed/penguin.stl", 3, 0.03), "holed:tooth_3x4pct": ("closed/tooth_molar_t8.stl", 3, 0.04),
         "holed:femur_4x4pct": ("closed/femur_gfx.stl", 4, 0.04),
         # a shared scan with a hole of its own (0 holes punched)
         "holed:femur_sack": ("open/femur_sack.stl", 0, 0.0)}
#: ``--dense``: name -> (mesh, subdivisions by trimesh.remesh.subdivide: midpoint, the same triangles)
DENSE = {"dense:duck_s1": ("closed/duck_gismo.stl", 1), "dense:femur_s1": ("closed/femur_gfx.stl", 1),
         "dense:duck_s2": ("closed/duck_gismo.stl", 2), "dense:femur_s2": ("closed/femur_gfx.stl", 2)}
GENERATED = {"gen:pretzel2": dict(holes=2, resolution=16), "gen:pants": dict(holes=2, closed=False, resolution=16),
             "gen:torus_2holes": dict(holes=1, punched=2, resolution=16), "gen:pretzel2_coarse": dict(holes=2)}


def _gain_text(d) -> str:
    """f̃, RMS and max of a refinement stage before -> after (one line of the DOP report)."""
    return (f"f~ {d['f_tilde_before']:.4e} -> {d['f_tilde']:.4e} ({100 * d['gain']:.1f} %), "
            f"RMS% {100 * d['rms_distance_rel_before']:.4f} -> {100 * d['rms_distance_rel']:.4f}, "
            f"max% {100 * d['max_distance_rel_before']:.3f} -> {100 * d['max_distance_rel']:.3f}")


def surface_to_mesh(surface_json, mesh, *, samples=61, resolution=1e-3):
    """Max and RMS distance from the fitted surface to the mesh, relative to the mesh's diagonal.

    The other direction than the fit points': ``samples x samples`` points per patch, each to the
    nearest vertex of the mesh refined by midpoint subdivision until its mean edge is below
    ``resolution`` of the diagonal (an upper bound of the distance to the triangles, by at most
    about that much).  It sees what the points cannot: a part of a patch that bulges away from the
    mesh between the points (a squeezed part of a map, where few points hold the surface).
    """
    import numpy as np
    from scipy.spatial import cKDTree

    from nurbsfit.solid.faces import midpoint_subdivide
    from nurbsfit.spline.io import read_nurbsfit

    x = np.asarray(mesh.vertices, float)
    diag = float(np.linalg.norm(x.max(axis=0) - x.min(axis=0)))
    m = mesh
    f = np.asarray(m.faces)
    edge = float(np.mean(np.linalg.norm(x[f[:, 0]] - x[f[:, 1]], axis=1)))
    while edge > resolution * diag and m.n_vertices < 2_000_000:
        m = midpoint_subdivide(m)
        edge *= 0.5
    tree = cKDTree(np.asarray(m.vertices, float))
    t = np.linspace(0.0, 1.0, samples)
    uv = np.stack(np.meshgrid(t, t, indexing="ij"), -1).reshape(-1, 2)
    d = np.concatenate([tree.query(np.asarray(srf.evaluate(uv), float))[0]
                        for srf in read_nurbsfit(surface_json).patches])
    return 100 * float(d.max()) / diag, 100 * float(np.sqrt(np.mean(d * d))) / diag


def run_one(rel, mode):
    import numpy as np
    import trimesh

    from nurbsfit.errors import NurbsfitError
    from nurbsfit.io.cad import check_step_solid, have_ocp
    from nurbsfit.mesh import read_mesh
    from nurbsfit.pipeline.surface import reconstruct

    if rel in GENERATED:
        from nurbsfit.examples.handles import holed_plate

        mesh = holed_plate(**GENERATED[rel])
    elif rel in DENSE:
        import trimesh.remesh

        from nurbsfit.mesh import TriMesh

        src, levels = DENSE[rel]
        base = read_mesh(DATA / src)
        v, f = np.asarray(base.vertices), np.asarray(base.faces)
        carried = None
        if mode == "carried":
            # the original mesh's segmentation carried to the subdivision (a child face takes its parent's
            # label, the corners are the same vertices: subdivide keeps the vertices first), so that the row
            # times the fitting stages apart from the segmentation
            import nurbsfit
            from nurbsfit.mesh import normalise

            seg0 = nurbsfit.segment(TriMesh(normalise(v, name=src)[0], f), patches="fit", seed=0)
            lab = np.asarray(seg0.labels)
        for _ in range(levels):
            if mode == "carried":
                v, f, parent = trimesh.remesh.subdivide(v, f, return_index=True)
                child = np.empty(len(f), lab.dtype)
                for k, faces in parent.items():
                    child[np.asarray(faces)] = lab[int(k)]
                lab = child
            else:
                v, f = trimesh.remesh.subdivide(v, f)
        if mode == "carried":
            from types import SimpleNamespace

            carried = SimpleNamespace(labels=lab, corners=seg0.corners, method=getattr(seg0, "method", "carried"))
        mesh = TriMesh(v, f, name=rel.replace("dense:", ""))
    elif rel in HOLED:
        import importlib.util

        spec = importlib.util.spec_from_file_location("bench_segment_general",
                                                      Path(__file__).with_name("bench_segment_general.py"))
        seg_bench = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(seg_bench)
        src, holes, radius = HOLED[rel]
        mesh = seg_bench.punched(str(DATA / src), holes, radius) if holes else read_mesh(DATA / src)
    else:
        mesh = read_mesh(DATA / rel)
    row = {"mesh": Path(rel).stem.replace("gen:", "").replace("holed:", "").replace("dense:", ""), "mode": mode,
           "V": mesh.n_vertices}
    out = Path(tempfile.mkdtemp(prefix="bench_closed_"))
    kw = {"formats": "step" if have_ocp() else ""}
    if mode == "six":
        kw["patches"] = 6
    if mode in ("search", "dop", "bspline", "cr3", "dop2"):
        # the search without (mode search) and with (mode dop) the DOP-I knot refinement after it;
        # --dop2: without (mode bspline) and with (mode dop2) the DOP-II weights after DOP-I
        from nurbsfit.pipeline.closed import reconstruct_closed as reconstruct

        kw["dop"] = False if mode == "search" else None
        kw["dop2"] = None if mode == "dop2" else False
        if mode == "cr3":        # the B-spline with as many correction rounds as DOP-II's run (2 + 1)
            kw["correction_rounds"] = 3
    if mode == "carried":
        from nurbsfit.pipeline.closed import reconstruct_closed as reconstruct

        kw["segmentation"] = carried
    if mode == "fixed":
        from nurbsfit.pipeline.closed import default_closed_knots

        # the default knots for the mesh's size, given explicitly: one least-squares fit
        r = default_closed_knots([mesh.n_vertices / 6.0] * 6, 3)
        kw.update(degrees=(3, 3), knots=(r, r))
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run = reconstruct(mesh, out, quiet=True, **kw)
    except NurbsfitError as exc:
        row["error"] = str(exc).split(";")[0][:110]
        return row
    row["s"] = time.perf_counter() - t0
    import resource

    # the process's resident-set maximum so far (a row of --dense runs in a process of its own)
    row["MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    s = run.summary
    seg = s.get("segmentation") or {}
    worst = seg.get("worst", {})
    row.update(patches=s["n_patches"], aspect=worst.get("aspect_ratio", float("nan")),
               angle=worst.get("angle_distortion_deg", float("nan")), cp=s["n_control_points"],
               n_per_cp=s["n_points"] / s["n_control_points"],
               rms=100 * s["rms_distance_rel"], max=100 * s["max_distance_rel"],
               own=100 * s.get("max_distance_own_patch_rel", s["max_distance_rel"]), gap=s["max_seam_gap_rel"],
               normal=s["max_normal_angle_deg"], corner=s["corner_normal_jump_near_deg"],
               seg_s=sum(st["seconds"] for st in s["stages"] if st["stage"] == "segment"))
    row["degrees"], row["knots"] = s["degrees"], s["interior_knots"]
    best = (s.get("search") or {}).get("best") or {}
    # per class of coupled directions (the search's genes): (degree, interior knots), sorted, since two
    # segmentations of the same shape may number their classes differently
    row["classes"] = sorted(zip(best.get("degrees", []), best.get("n_interior_knots", [])))
    row["stage_s"] = {st["stage"]: st["seconds"] for st in s["stages"]}
    row["s2m"], row["s2m_rms"] = surface_to_mesh(out / "surface.json", mesh)
    sm = s.get("sampling") or {}
    if sm.get("subdivisions"):
        # the small-mesh rule: N/CP above is on the samples; here the counts on what was fitted and on the vertices
        row["sampled"] = (f"   sampled: {sm['n_mesh_vertices']} vertices -> {sm['n_samples']} points on the triangles "
                          f"({sm['subdivisions']} subdivisions); samples / independent CP "
                          f"{sm['n_samples'] / s['n_independent_control_points']:.1f}, vertices / independent CP "
                          f"{s['vertices_per_control_point']:.1f}; on the vertices RMS% "
                          f"{100 * sm['rms_distance_rel_vertices']:.3f}, max% {100 * sm['max_distance_rel_vertices']:.2f}"
                          f" ({sm.get('reason') or 'few vertices'}: facets stand {100 * sm.get('facet_bulge_rel', 0):.2f} %"
                          " of the volume off the smooth surface through the vertices)")
    vol = s.get("volume") or {}
    if vol.get("error_rel") is not None:
        row["sampled"] = (row.get("sampled", "") + ("\n" if row.get("sampled") else "")
                          + f"   volume (own quadrature, no OpenCascade): {100 * vol['error_rel']:.3f} % off the mesh's")
    lines = []
    d = next((st for st in s["stages"] if st["stage"].startswith("DOP-I (")), None)
    if d:
        lines.append(f"   DOP-I: {_gain_text(d)} (before the correction), {d['evaluations']} solves, "
                     f"{d['seconds']:.1f} s, {d['stop_reason']}")
    d = next((st for st in s["stages"] if st["stage"].startswith("DOP-II")), None)
    if d:
        lines.append(f"   DOP-II: {_gain_text(d)} (after the correction: the final fit), {d['n_variables']} weights in "
                     f"{d['weight_range']} (result {d['weights_min']:.3f}..{d['weights_max']:.3f}), "
                     f"{d['evaluations']} solves, {d['seconds']:.1f} s; {d['decision']} (weighted: RMS% "
                     f"{100 * d['rms_distance_rel_weighted']:.4f}, max% {100 * d['max_distance_rel_weighted']:.3f})")
    d = next((st for st in s["stages"] if st["stage"].startswith("two-sided")), None)
    if d:
        lines.append(f"   two-sided: s>m% (61 x 61 samples to the triangles) {100 * d['surface_to_mesh_max_rel_before']:.2f} -> "
                     f"{100 * d['surface_to_mesh_max_rel']:.2f}, RMS% {100 * d['rms_distance_rel_before']:.4f} -> "
                     f"{100 * d['rms_distance_rel']:.4f}, max% {100 * d['max_distance_rel_before']:.3f} -> "
                     f"{100 * d['max_distance_rel']:.3f}; round {d['kept_round']} of {d['rounds']} kept, "
                     f"{sum(d['added_points'])} mesh points added, {d['seconds']:.1f} s")
    # seconds per stage (and the coupled solves where the stage counts them), the order of summary.json
    short = {"segment": "seg", "poly-NURBS least squares (C1)": "lsq", "poly-NURBS search": "search",
             "DOP-II": "dop2", "DOP-I": "dop1", "parameter correction": "corr", "two-sided fit": "2side",
             "report": "report"}
    parts = []
    for st in s["stages"]:
        key = next((v for k, v in short.items() if st["stage"].startswith(k)), st["stage"][:8])
        n = st.get("evaluations", len(st["history"]) if key == "corr" and isinstance(st.get("history"), list) else None)
        parts.append(f"{key} {st['seconds']:.1f}" + (f" ({n})" if n is not None else ""))
    lines.append(f"   stages s (solves / rounds): {', '.join(parts)}; {s['n_patches']} patches")
    if lines:
        row["dop"] = "\n".join(lines)
    step = out / "surface.step"
    if s["topology"]["boundary_loops"]:
        row["step"] = "open"       # a surface with holes: faces, no solid to check
    elif step.is_file():
        f = check_step_solid(step)
        vol = abs(trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False).volume)
        row["step"] = "yes" if (f["valid"] and f["closed"] and f["n_solids"] == 1) else "NO"
        row["vol_err"] = 100 * abs(abs(f["volume"]) - vol) / vol
    else:
        row["step"] = "-"
    return row


def _isolated(rel, mode):
    """``run_one(rel, mode)`` in a fresh Python process (its peak memory its own); the row back as JSON."""
    import json
    import os
    import subprocess

    env = dict(os.environ, OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "1"))
    p = subprocess.run([sys.executable, __file__, "--row", rel, mode], capture_output=True, text=True, env=env)
    line = next((x for x in reversed(p.stdout.splitlines()) if x.startswith("ROW ")), None)
    if line is None:
        return {"mesh": Path(rel).stem.replace("dense:", ""), "mode": mode, "V": 0,
                "error": (p.stderr.strip().splitlines() or ["no output"])[-1][:110]}
    return json.loads(line[4:])


def _dense_lines(r, rows):
    """The --dense line of a row: nets against the original mesh's (issue 11's 20 % rule), the aims."""
    src = next((DENSE[k][0] for k in DENSE if k.replace("dense:", "") == r["mesh"]), None)
    if src is None:
        return None
    base = next((b for b in rows if b["mesh"] == Path(src).stem and "error" not in b
                 and (b["mode"] == r["mode"] or (r["mode"] == "carried" and b["mode"] == "default"))), None)
    out = []
    if base is not None:
        import numpy as np

        cb, cd = base.get("classes") or [], r.get("classes") or []
        same_deg = [d for d, _ in cb] == [d for d, _ in cd]
        kb = np.sort(np.array([k for _, k in cb], float))
        kd = np.sort(np.array([k for _, k in cd], float))
        ratio = float(np.max(np.abs(kd - kb) / np.maximum(kb, 1.0))) if kb.shape == kd.shape and kb.size \
            else float("nan")
        out.append(f"   nets vs {base['mesh']} ({base['V']} vertices), per class (degree, interior knots), sorted: "
                   f"{[tuple(c) for c in cb]} -> {[tuple(c) for c in cd]}: degrees "
                   f"{'the same' if same_deg else 'DIFFER'}, knot counts (sorted) largest change {100 * ratio:.0f} % "
                   f"({'OK' if same_deg and ratio <= 0.2 else 'MISSED'}, aim <= 20 %); CP "
                   f"{base['cp']} -> {r['cp']}; RMS% {base['rms']:.3f} -> {r['rms']:.3f}, max% {base['max']:.2f} -> "
                   f"{r['max']:.2f}, s>m% {base['s2m']:.2f} -> {r['s2m']:.2f}")
    lim = 90 if r["V"] < 50_000 else 180
    out.append(f"   aims: {r['s']:.1f} s (<= {lim} s: {'OK' if r['s'] <= lim else 'MISSED'}), peak {r['MB']:.0f} MB "
               f"(<= 2048: {'OK' if r['MB'] <= 2048 else 'MISSED'}); seconds per stage: "
               + ", ".join(f"{k.split(' (')[0]} {v:.1f}" for k, v in r["stage_s"].items()))
    return "\n".join(out)


def main(argv):
    if argv[:1] == ["--row"]:
        import json

        print("ROW " + json.dumps(run_one(argv[1], argv[2]), default=str))
        return
    fixed_only = "--fixed-only" in argv
    names = [a for a in argv if not a.startswith("--")]
    dense = "--dense" in argv
    pool = MESHES + (list(GENERATED) if "--generated" in argv else []) + (list(HOLED) if "--holed" in argv else [])
    if dense:
        # the meshes the dense rows come from, then the dense rows (each in a process of its own)
        pool = [m for m in MESHES if any(m == src for src, _ in DENSE.values())] + list(DENSE)
    # a name that is a mesh of the pool exactly selects that one (gen:pretzel2 and not gen:pretzel2_coarse too)
    meshes = [m for m in pool if not names or m in names or any(n in m for n in names if n not in pool)]
    head = (f"{'mesh':<18} {'mode':<7} {'V':>6} {'P':>2} {'aspect':>6} {'angle':>6} {'CP':>5} {'N/CP':>5} "
            f"{'RMS%':>6} {'max%':>6} {'own%':>6} {'s>m%':>6} {'gap/diag':>9} {'n.ang°':>8} {'corner°':>8} {'STEP':>4} {'vol%':>6} {'s':>6} "
            f"{'seg s':>6}")
    print(head)
    print("(RMS%, max%: point to the poly-NURBS (own patch and the patches across its seams), own%: the max to\n"
          " the own patch alone, Newton from the point's parameters (the figure before 12/2026: larger at the seams);\n"
          " s>m%: max from the surface (61 x 61 samples per patch) to the mesh, an upper bound (surface_to_mesh);\n"
          " n.ang°: max normal angle across the seams away from the corners; corner°: at 1 % of a side from the\n"
          " corners where three patches meet; s: the whole run, seg s: its segmentation part)")
    rows = []
    for rel in meshes:
        if rel not in GENERATED and rel not in HOLED and rel not in DENSE and not (DATA / rel).exists():
            print(f"{Path(rel).stem:<18} missing ({DATA / rel})")
            continue
        if dense and rel in DENSE and "--carry" in argv and DENSE[rel][1] >= 2:
            modes = ("carried",)
        else:
            modes = None
        modes = modes or (("fixed",) if fixed_only else ("default",) if "--default-only" in argv else ("six", "default") if "--six" in argv else ("search", "dop")
                 if "--dop" in argv else ("bspline", "cr3", "dop2") if "--dop2" in argv else ("fixed", "default"))
        for mode in modes:
            r = _isolated(rel, mode) if dense else run_one(rel, mode)
            rows.append(r)
            if "error" in r:
                print(f"{r['mesh']:<18} {mode:<7} {r['V']:>6} not fitted: {r['error']}")
                continue
            print(f"{r['mesh']:<18} {mode:<7} {r['V']:>6} {r['patches']:>2} {r['aspect']:>6.2f} {r['angle']:>6.1f} "
                  f"{r['cp']:>5} {r['n_per_cp']:>5.1f} {r['rms']:>6.3f} {r['max']:>6.2f} {r['own']:>6.2f} {r['s2m']:>6.2f} {r['gap']:>9.1e} "
                  f"{r['normal']:>8.1e} {r['corner']:>8.1e} {r['step']:>4} "
                  f"{r.get('vol_err', float('nan')):>6.3f} {r['s']:>6.1f} {r['seg_s']:>6.1f}", flush=True)
            if "sampled" in r:
                print(r["sampled"], flush=True)
            if "dop" in r:
                print(r["dop"], flush=True)
            if dense and _dense_lines(r, rows):
                print(_dense_lines(r, rows), flush=True)
    ok = [r for r in rows if "error" not in r]
    print(f"\naims: RMS <= 0.3 %: {sum(r['rms'] <= 0.3 for r in ok)}/{len(ok)}; max <= 2 %: "
          f"{sum(r['max'] <= 2 for r in ok)}/{len(ok)}; gap <= 1e-9: {sum(r['gap'] <= 1e-9 for r in ok)}/{len(ok)}; "
          f"STEP valid, volume < 1 %: {sum(r['step'] == 'yes' and r.get('vol_err', 99) < 1 for r in ok)}/"
          f"{sum(r['step'] != 'open' for r in ok)} closed; "
          f"not fitted: {len(rows) - len(ok)}")
    for r in ok:
        if r["mode"] == "six":
            continue
        if r["V"] >= 9000:
            lim = 10 if r["mode"] == "fixed" else 90 if r["V"] < 50_000 else 180
            print(f"  {r['mesh']} ({r['V']} vertices) {r['mode']}: {r['s']:.1f} s (aim <= {lim} s): "
                  f"{'OK' if r['s'] <= lim else 'MISSED'}")


if __name__ == "__main__":
    main(sys.argv[1:])
