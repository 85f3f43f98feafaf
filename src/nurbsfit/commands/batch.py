"""``nurbsfit batch INPUTS... -o OUT``: one surface per mesh, for many scans (:mod:`nurbsfit.pipeline.batch`).

INPUTS are mesh files or folders of meshes.  Every mesh is fitted as by ``nurbsfit surface``
(the same options: :func:`nurbsfit.commands.surface.add_fit_options`, ``--formats``,
``--weld-tol``, ``--seed``) into ``OUT/NAME/``; ``OUT/batch.json`` lists every mesh with its
status, seconds, control points, RMS/max distance and the error of the failures, updated as
meshes finish.  ``--scheduler ADDRESS|local:N`` (or ``$NURBSFIT_SCHEDULER``) runs the meshes
as dask tasks (extra ``dist``); without it ``--jobs`` local processes fit meshes at once.  A
rerun skips the meshes already done (``--force`` fits them again).

Exit codes: 0 every mesh done; 4 some meshes failed (the others are written; batch.json and
one line per failure on stderr say which and why); 2 bad input before any work (a missing
input, a folder without meshes, a bad option, ``--scheduler`` without dask); 130 interrupted.
"""

from __future__ import annotations

__all__ = ["register", "run", "EXIT_SOME_FAILED"]

#: exit code of a batch in which some meshes failed
EXIT_SOME_FAILED = 4


def register(subparsers):
    from .surface import add_fit_options

    p = subparsers.add_parser(
        "batch",
        help="fit one NURBS surface per mesh for many scans (local processes or dask.distributed)",
        description=(
            "Fit a surface to every mesh of INPUTS (files or folders of meshes) with the options of "
            "`nurbsfit surface`, one output folder OUT/NAME per mesh and a table OUT/batch.json. The meshes "
            "run in --jobs local processes, or as tasks on a dask cluster with --scheduler. A failed mesh "
            "does not stop the others (exit 4 at the end); a rerun skips the meshes already done."),
    )
    p.add_argument("inputs", metavar="INPUT", nargs="+",
                   help="mesh files (.stl, .obj, .ply, .off) or folders of them, or point-cloud files (as for "
                        "`nurbsfit surface`: .xml, .csv, .txt, .npz, .xyz, .pts, .ply without faces, .las)")
    add_fit_options(p)
    from .surface import add_cloud_options

    add_cloud_options(p)
    for action in p._actions:  # same flag, one meaning per command: here meshes at once
        if action.dest == "jobs":
            action.help = ("meshes fitted at once in local processes, each search in its own process (default: "
                           "the machine's cores; ignored with --scheduler)")
    from ..io import add_formats_argument

    add_formats_argument(p)
    from ._common import add_scheduler_option, add_weld_option

    add_weld_option(p)
    add_scheduler_option(p, what="fit the meshes (one task each)")
    p.add_argument("--force", action="store_true", help="fit again the meshes that an earlier run finished")
    from ..cli import add_common_options

    add_common_options(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import sys

    from ..pipeline.batch import collect_meshes, run_batch
    from ..pipeline.surface import check_fit_options
    from ._common import output_dir, say, scheduler_of
    from .surface import fit_options

    if getattr(args, "formats", None):
        from ..io.formats import require_formats

        require_formats(args.formats)
    scheduler = scheduler_of(args)  # dask missing or a bad value: refused before any work
    meshes = collect_meshes(args.inputs)
    opts = fit_options(args)
    opts["outliers"] = args.outliers
    # the options that do not depend on the mesh: refused once, up front, not once per mesh
    check_fit_options(10 ** 9, degrees=opts["degrees"], knots=None,
                      degree_range=opts["degree_range"] or (1, 6), knot_range=opts["knot_range"],
                      population=opts["population"] or 200, generations=opts["generations"],
                      dop_iterations=opts["dop_iterations"], formats=opts["formats"])
    if opts["tolerance"] is not None:
        from ..fit.tolerance import parse_tolerance

        parse_tolerance(opts["tolerance"])
    if args.jobs is not None and args.jobs < 1:
        from ..errors import InputError

        raise InputError(f"jobs must be >= 1, got {args.jobs}", parameter="jobs")
    out = output_dir(args, default="nurbsfit_batch")

    def on_row(row):
        if row["status"] == "failed":
            err = str(row["error"])
            where = "" if err.startswith(row["mesh"]) else f"{row['mesh']}: "
            print(f"nurbsfit batch: failed: {where}{err}", file=sys.stderr)

    table = run_batch(meshes, out, opts, scheduler=scheduler, jobs=args.jobs, force=args.force, quiet=args.quiet,
                      weld_tol=args.weld_tol, on_row=on_row)
    reused = sum(bool(r.get("reused")) for r in table["meshes"])
    say(args, f"{table['n_meshes']} meshes: {table['n_done']} done ({reused} from an earlier run), "
              f"{table['n_failed']} failed; {table['where']}; wrote {out / 'batch.json'}")
    return EXIT_SOME_FAILED if table["n_failed"] else 0
