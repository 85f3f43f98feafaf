"""``nurbsfit patches PATCH.stl [PATCH.stl ...] -o OUT``: poly-NURBS fit of disk patches (paper 1 §4).

The patches (several disk meshes sharing their seam vertices by position, or one mesh
with ``--labels`` giving a patch label per face) are laid out (adjacency, corners that
coincide between neighbours, M_conn), mapped onto the unit square with consistent seam
parameters, and fitted as one least-squares problem with thin-plate smoothing and C0
or C1 continuity across the seams (:func:`nurbsfit.fit.multipatch.fit_patches`).

Writes ``OUT/surface.json`` (nurbsfit/1 multipatch with interfaces),
``OUT/summary.json`` (per patch and total RMS/max distance, seam gaps and normal
angles, the layout), ``OUT/deviation.png`` and the ``write_formats`` outputs
(``surface.xml``, ``surface.vtu``, and ``surface.step``/``surface.iges`` with OpenCascade).
The work is :func:`nurbsfit.pipeline.patches.reconstruct_patches`.
"""

from __future__ import annotations

__all__ = ["register", "run"]


def register(subparsers):
    from ._common import smoothing_option

    p = subparsers.add_parser(
        "patches",
        help="fit C0/C1-connected B-spline patches to disk patch meshes (poly-NURBS, paper 1 §4)",
        description=(
            "Fit one B-spline surface per disk patch, all in one least-squares problem with thin-plate "
            "smoothing and C0 (shared boundary control points) or C1 (also collinear first inner rows, "
            "Eq. 39) continuity across the seams. The patches are several mesh files that share their "
            "seam vertices by position, or one mesh with --labels. Writes OUT/surface.json, "
            "summary.json, deviation.png and the interchange formats."),
    )
    p.add_argument("meshes", metavar="PATCH", nargs="+", help="patch mesh files (.stl, .obj, .ply, .off)")
    p.add_argument("--labels", metavar="FILE", default=None,
                   help="with one mesh: a text file with one integer patch label per face")
    p.add_argument("--corners", metavar="FILE", default=None,
                   help="JSON file with one entry per patch: null (automatic) or four corners, as boundary "
                        "vertex indices or [x, y, z] points, counter-clockwise (paper 1 §4 step 1); corners "
                        "of adjacent patches must coincide")
    p.add_argument("--degrees", type=int, nargs=2, metavar=("P", "Q"), default=(3, 3),
                   help="degrees in u and v of every patch (default 3 3)")
    p.add_argument("--knots", type=int, nargs=2, metavar=("R1", "R2"), default=(6, 6),
                   help="uniform interior knots in u and v of every patch (default 6 6)")
    p.add_argument("--continuity", choices=("C0", "C1"), default="C0",
                   help="continuity across the seams (default C0)")
    p.add_argument("--smoothing", type=smoothing_option, default="paper", metavar="paper|VALUE",
                   help="thin-plate smoothing weight λ: 'paper' (‖G‖/‖E‖ per patch, Eq. 30) or a number >= 0")
    p.add_argument("--tol", type=float, default=1e-6, metavar="TOL",
                   help="seam vertices closer than TOL times the bounding-box diagonal are the same point "
                        "(default 1e-6)")
    p.add_argument("--collapse", type=float, default=0.02, metavar="FRAC",
                   help="seams shorter than FRAC of a patch's boundary length are collapsed into a corner "
                        "point (default 0.02)")
    from ._common import add_weld_option

    add_weld_option(p, what="vertices of each file")
    from ..io import add_formats_argument

    add_formats_argument(p)
    from ..cli import add_common_options

    add_common_options(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from pathlib import Path

    from ..errors import InputError
    from ..fit.multipatch import split_by_labels
    from ..mesh import read_mesh
    from ..pipeline.patches import check_patch_options, read_corners, read_labels, reconstruct_patches
    from ._common import output_dir, say

    opts = {"degrees": tuple(args.degrees), "knots": tuple(args.knots), "tol": args.tol, "collapse": args.collapse}
    check_patch_options(**opts)
    if args.formats:
        from ..io.formats import require_formats

        require_formats(args.formats)  # a missing extra: refused before reading
    if args.labels is not None:
        if len(args.meshes) != 1:
            raise InputError(f"--labels needs exactly one mesh, got {len(args.meshes)}")
        mesh = read_mesh(args.meshes[0], weld_tol=args.weld_tol)
        meshes = split_by_labels(mesh, read_labels(args.labels, mesh.n_faces))
        names = [m.name for m in meshes]
    else:
        meshes = [read_mesh(m, weld_tol=args.weld_tol) for m in args.meshes]
        names = [str(m) for m in args.meshes]
    out = output_dir(args, default=f"{Path(args.meshes[0]).stem}_patches")
    corners = None if args.corners is None else read_corners(args.corners, len(meshes))
    run = reconstruct_patches(meshes, out, names=names, continuity=args.continuity, smoothing=args.smoothing,
                              corners=corners, formats=args.formats, seed=args.seed, quiet=args.quiet, **opts)
    res, summary = run.result, run.summary
    tm = res.total_metrics
    say(args,
        f"{summary['n_patches']} patches, {tm['n_points']} points, {args.continuity}: degrees "
        f"{list(args.degrees)}, interior knots {list(args.knots)}, {res.fit.n_free} independent of "
        f"{res.fit.n_all} control points",
        f"  distance to the points: RMS {tm['rms_distance']:.4g}, max {tm['max_distance']:.4g} "
        f"({100 * tm['rms_distance_rel']:.3g} % / {100 * tm['max_distance_rel']:.3g} % of the bounding-box "
        f"diagonal {tm['bbox_diagonal']:.4g})",
        f"  seams: max gap {summary['max_seam_gap']:.3g}, max normal angle {summary['max_normal_angle_deg']:.3g}°"
        f"; {summary['seconds']:.2f} s",
        *[f"  note: {n}" for n in run.notes],
        f"  wrote {', '.join(str(w) for w in run.written)}")
    return 0
