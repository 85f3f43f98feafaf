"""``nurbsfit surface MESH -o OUT``: fit a NURBS surface to a disk-like mesh (paper 1, §3).

With ``--degrees P1 P2 --knots R1 R2`` one least-squares fit with uniform knots
(paper 1 Eq. 27, thin-plate smoothing Eq. 30); otherwise the hybrid optimisation
(genetic algorithm over degrees and knots, then knot and weight refinement;
:func:`nurbsfit.fit.hybrid.hybrid_fit`), with the fixed values as overrides.

Writes ``OUT/surface.json`` (nurbsfit/1), ``OUT/parametrization.json``,
``OUT/summary.json``, ``OUT/deviation.png`` (mesh coloured by the point-to-surface
distance), ``OUT/surface.vtk`` (sampled surface + control net) and, for the hybrid
optimisation, its ``convergence.png`` and ``history.json``.  The work is
:func:`nurbsfit.pipeline.surface.reconstruct`; this module turns the flags into its
keyword options (:func:`fit_options`) and prints the summary (:func:`report_run`).
"""

from __future__ import annotations

import argparse

from ..pipeline.surface import SUMMARY_KEYS as summary_keys  # noqa: N811 - the name tests and users know
from ._common import smoothing_option

__all__ = ["register", "run", "fit_options", "report_run", "summary_keys", "add_fit_options", "add_cloud_options"]


def _k_max(text):
    from ..errors import InputError
    from ..fit.objectives import parse_k_max

    try:
        return parse_k_max(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc).replace("k_max must be", "expected", 1)) from None


def add_fit_options(p) -> None:
    """Options shared by ``surface`` and ``demo``."""
    g = p.add_argument_group("least squares (paper 1 §3.1)")
    g.add_argument("--degrees", type=int, nargs=2, metavar=("P1", "P2"), default=None,
                   help="fix the degrees in u and v (1..6)")
    g.add_argument("--knots", type=int, nargs=2, metavar=("R1", "R2"), default=None,
                   help="fix the numbers of uniform interior knots in u and v")
    g.add_argument("--objective", choices=("scan", "paper"), default="scan",
                   help="what the search minimises: 'scan' (default: mean dimensionless residual + fixed "
                        "thin-plate weight, times n_CP^0.5; the same answer for any unit and sampling; degrees "
                        "2-6, N/CP >= 8) or 'paper' (Eq. 34 as published, degrees 1-6, N/CP >= 3, no "
                        "correction: the reproduction mode)")
    g.add_argument("--tolerance", default=None, metavar="T",
                   help="the surface with the fewest control points whose max point-to-surface distance is "
                        "<= T: a length in the mesh's units, or a percentage of the bounding-box diagonal "
                        "(e.g. 0.1%%); bicubic unless --degrees is given")
    g.add_argument("--smoothing", type=smoothing_option, default=None, metavar="paper|uniform|VALUE",
                   help="thin-plate smoothing weight λ (default: the objective's, 1e-7 N for scan, 'paper' for "
                        "paper): 'paper' (‖G‖/‖E‖, Eq. 30), 'uniform' "
                        "(Eq. 30 at uniform knots of the same degrees and counts, so that knot values cannot "
                        "switch the smoothing off) or a number >= 0")
    g.add_argument("--k-max", type=_k_max, default="paper", metavar="paper|length|qQ|VALUE",
                   help="K_max of the objective (Eq. 34): 'paper' (largest discrete Gaussian curvature, "
                        "default), 'length' (1/L_max²: distance and smoothing in one unit, recommended "
                        "for noisy scans), 'qQ' (the Q quantile of |K|, e.g. q0.99) or a number")
    h = p.add_argument_group("hybrid optimisation (paper 1 §3.2; used unless --degrees and --knots are given)")
    h.add_argument("--population", type=int, default=None,
                   help="individuals (default: 200 for --objective paper; from the species space, at most 200, "
                        "for scan)")
    h.add_argument("--generations", type=int, default=150, help="generations (default 150)")
    h.add_argument("--degree-range", type=int, nargs=2, metavar=("LO", "HI"), default=None,
                   help="bounds of the degrees (default 2 6; 1 6 with --objective paper)")
    h.add_argument("--knot-range", type=int, nargs=2, metavar=("LO", "HI"), default=None,
                   help="bounds of the numbers of interior knots (default: 1 up to where the points "
                        "number eight times the control points; three times with --objective paper)")
    h.add_argument("--weight-range", type=float, nargs=2, metavar=("LO", "HI"), default=(1.0, 10.0),
                   help="bounds of the weights in the weight refinement (default 1 10)")
    h.add_argument("--jobs", type=int, default=None, help="worker processes (default: the machine's cores)")
    h.add_argument("--no-refine", action="store_true", help="skip the knot and weight refinement (DOP)")
    h.add_argument("--no-correction", action="store_true",
                   help="skip the parameter correction after the refinement (foot points, refit; on by default "
                        "with --objective scan and in tolerance mode)")
    h.add_argument("--dop-iterations", type=int, default=1000, metavar="N",
                   help="iteration limit of each refinement step (default 1000, the paper's Table 4; "
                        "100 is much quicker on large nets)")


def add_cloud_options(p) -> None:
    """``--outliers``: what a raw point cloud drops before it is triangulated (issue 17)."""
    g = p.add_argument_group("point clouds (raw: no triangles, no parameters)")
    g.add_argument("--outliers", default="auto", metavar="auto|none|RATIO",
                   help="drop points whose mean distance to their 8 nearest neighbours exceeds RATIO times their "
                        "neighbours' (auto: 3) or 10 times the cloud's median; 'none' keeps all. The summary counts "
                        "what was dropped. Given parameters (u v x y z) keep every point")


def register(subparsers):
    p = subparsers.add_parser(
        "surface",
        help="fit a NURBS surface to a disk-like mesh (least squares + hybrid optimisation, paper 1)",
        description=(
            "Map a disk-like mesh onto the unit square (shape-preserving), then fit a B-spline/NURBS "
            "surface with thin-plate smoothing. With --degrees and --knots: one least-squares fit with "
            "uniform knots; otherwise the hybrid optimisation of degrees, knots and weights. Writes "
            "OUT/surface.json, parametrization.json, summary.json, deviation.png and surface.vtk."),
    )
    p.add_argument("--patches", type=_patches_option, default=None, metavar="N|auto",
                   help="cut the mesh into N patches (nurbsfit.segment) and fit a C1 poly-NURBS; default: one "
                        "patch for a well-mapped disk, as few as the topology allows otherwise (a closed genus-0 "
                        "mesh: six, more where a patch's map squeezes a protrusion: rings and inset splits until "
                        "no patch's mean area distortion is above 50); auto: also rings of four while the worst "
                        "patch aspect ratio is above 4")
    p.add_argument("mesh", metavar="MESH",
                   help="mesh file (.stl, .obj, .ply, .off): an open disk, or a closed / genus-g mesh "
                        "(segmented into patches and fitted as a C1 poly-NURBS); or a point cloud: with "
                        "parameters (G+Smo .xml, .csv/.txt with columns u v x y z, .npz with uv) or raw "
                        "(.xyz, .pts, .csv/.txt with x y z, .ply without faces, .las)")
    add_fit_options(p)
    add_cloud_options(p)
    from ..io import add_formats_argument

    add_formats_argument(p)
    from ._common import add_weld_option

    add_weld_option(p)
    from ._common import add_scheduler_option

    add_scheduler_option(p)
    from ..cli import add_common_options

    add_common_options(p)
    p.set_defaults(func=run)
    return p


def _patches_option(text):
    import argparse

    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of patches or 'auto', got {text!r}") from None


def run(args) -> int:
    import contextlib
    from pathlib import Path

    from ..mesh import read_mesh
    from ..pipeline.surface import reconstruct
    from ._common import check_memory, output_dir, scheduler_of

    if getattr(args, "formats", None):
        from ..io.formats import require_formats

        require_formats(args.formats)  # a missing extra: refused before reading
    scheduler = scheduler_of(args)  # dask missing or a bad value: refused before reading
    check_memory(args.mesh)
    from ..io.points import is_point_file

    from ..fit.search import _blas_threads

    with contextlib.ExitStack() as stack:
        # the parent's OpenBLAS at one thread, as the search's workers: two threads spin against the
        # workers on a busy machine, and the bytes of the result would depend on the core count
        stack.enter_context(_blas_threads(1))
        executor = {}  # the search's population on dask (--scheduler), else local processes (--jobs)
        if scheduler is not None:
            from ..fit.distributed import dask_executor

            executor = {"executor": stack.enter_context(dask_executor(scheduler))}
        if is_point_file(args.mesh):
            from ..io.points import read_points
            from ..pipeline.points import reconstruct_points

            cloud = read_points(args.mesh)
            out = output_dir(args, default=f"{Path(args.mesh).stem}_surface")
            opts = fit_options(args)
            result = reconstruct_points(cloud, out, outliers=getattr(args, "outliers", "auto"), **opts, **executor)
        else:
            mesh, info = read_mesh(args.mesh, weld_tol=args.weld_tol, return_info=True)
            out = output_dir(args, default=f"{Path(args.mesh).stem}_surface")
            repairs = {"welded_vertices": info.welded_vertices, "duplicate_faces_removed": info.duplicate_faces,
                       "collapsed_faces_removed": info.collapsed_faces,
                       "unreferenced_vertices_removed": info.unreferenced_vertices}
            result = reconstruct(mesh, out, input_name=str(args.mesh), repairs=repairs, patches=args.patches,
                                 **fit_options(args), **executor)
    report_run(args, result)
    return 0


def fit_options(args) -> dict:
    """Keyword options of :func:`nurbsfit.pipeline.surface.reconstruct` from the flags of :func:`add_fit_options`.

    The keywords are the flags' ``dest`` names, so an error naming a parameter is shown with its flag.
    """
    tup = (lambda v: None if v is None else tuple(v))
    return {"degrees": tup(args.degrees), "knots": tup(args.knots), "smoothing": args.smoothing,
            "k_max": args.k_max, "population": args.population, "generations": args.generations,
            "degree_range": tup(args.degree_range), "knot_range": tup(args.knot_range),
            "objective": args.objective, "correction": False if args.no_correction else None,
            "tolerance": args.tolerance,
            "weight_range": tuple(args.weight_range), "jobs": args.jobs, "refine": not args.no_refine,
            "dop_iterations": args.dop_iterations, "formats": getattr(args, "formats", ""),
            "seed": args.seed, "quiet": args.quiet}


def report_run(args, run) -> None:
    """Print the summary lines of a :class:`~nurbsfit.pipeline.surface.SurfaceRun` unless ``--quiet``."""
    from ._common import say

    s = run.summary
    if "n_patches" in s:  # a closed / genus-g mesh: the C1 poly-NURBS of pipeline/closed.py
        say(args,
            f"{s['input']}: {s['n_points']} points, genus {s['topology']['genus']}, "
            f"{s['topology']['boundary_loops']} boundary loop(s): {s['n_patches']} patches, {s['mode']}, "
            f"degrees {s['degrees']}, interior knots {s['interior_knots']}, {s['n_control_points']} control points",
            f"  distance to the points: RMS {s['rms_distance']:.4g}, max {s['max_distance']:.4g} "
            f"({100 * s['rms_distance_rel']:.3g} % / {100 * s['max_distance_rel']:.3g} % of the "
            f"bounding-box diagonal {s['bbox_diagonal']:.4g})",
            f"  seams (C1): max gap {s['max_seam_gap']:.3g}, max normal angle {s['max_normal_angle_deg']:.3g} deg "
            f"away from the corners, {s['corner_normal_jump_near_deg']:.3g} deg at 1 % from the corners; "
            f"{s['seconds']:.2f} s",
            *([f"  STEP: {'valid' if s['step']['valid'] else 'INVALID'} "
               f"{'closed' if s['step']['closed'] else 'open'} solid, volume error "
               f"{100 * s['step']['volume_error']:.3g} %"] if s.get("step") and s["step"].get("volume_error")
              is not None else ["  STEP: the faces only, no solid (see the note)"] if s.get("step") else []),
            f"  wrote {', '.join(str(w) for w in run.written)}", *(f"  note: {n}" for n in run.notes))
        return
    cloud = s.get("cloud")
    cloud_lines = []
    if cloud and cloud.get("kind") == "raw":
        cloud_lines.append(f"  raw point cloud: {cloud['n_input']} points read, {cloud['dropped']} dropped "
                           f"({cloud['outliers']} outliers, {cloud['duplicates']} duplicates, {cloud['disconnected']} "
                           f"detached, {cloud['rim']} off the rim); triangulated into {cloud['triangles']} triangles "
                           "and mapped shape-preserving"
                           + (f"; parameters corrected ({cloud['correction'].get('rounds', '?')} rounds)"
                              if "correction" in cloud else ""))
    elif cloud and cloud.get("uv_scaled_from"):
        (a, b), (c, d) = cloud["uv_scaled_from"]
        cloud_lines.append(f"  given parameters on [{a:.6g}, {b:.6g}] x [{c:.6g}, {d:.6g}] mapped affinely "
                           "onto [0, 1]²")
    say(args, *cloud_lines,
        f"{s['input']}: {s['n_points']} points, {s['mode']}: degrees {s['degrees']}, "
        f"interior knots {s['interior_knots']}, {s['n_control_points']} control points",
        f"  distance to the points: RMS {s['rms_distance']:.4g}, max {s['max_distance']:.4g} "
        f"({100 * s['rms_distance_rel']:.3g} % / {100 * s['max_distance_rel']:.3g} % of the "
        f"bounding-box diagonal {s['bbox_diagonal']:.4g})",
        f"  f_tilde {s['f_tilde']:.4g}, phi {s['phi']:.4g}, lambda {s['lambda']:.4g}; {s['seconds']:.2f} s",
        f"  wrote {', '.join(str(w) for w in run.written)}", *(f"  note: {n}" for n in run.notes))
