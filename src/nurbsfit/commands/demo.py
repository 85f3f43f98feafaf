"""``nurbsfit demo [-o demo-out]``: reconstruct a generated example surface, no data needed.

A generated scan (:func:`nurbsfit.examples.scan_sheet`: a 120 x 80 mm panel with a boss and a
groove, 24,336 unevenly spaced points with 0.03 mm scanner noise) is parametrized and fitted by
the main job, ``nurbsfit surface`` with its default settings (genetic search, knot and weight
refinement, parameter correction); the outputs of ``nurbsfit surface`` are written into the
output folder (default ``./demo-out``) and the command prints where the pictures are.
``--least-squares`` runs one fixed fit (degrees 3 3, knots 12 12) instead.

The command runs with the parent's OpenBLAS at one thread (restored afterwards), as ``make demo``
and the tests set ``OPENBLAS_NUM_THREADS=1``: the search's workers are single-threaded already,
and on the shared 2-core machine two BLAS threads in the parent spun against the workers and the
neighbours' jobs (the map's AMG coarse solve, a 500 x 500 pseudo-inverse, took 2.5 s instead of
0.2 s; the whole demo 118 s wall / 60 s CPU against 81 s / 47 s at load 5-6).  OpenBLAS rounds
differently with two threads, so this also makes ``nurbsfit demo`` give the same bytes as the
tests' setting whatever the environment (docs/performance.md).
"""

from __future__ import annotations

__all__ = ["register", "run"]


def register(subparsers):
    from .surface import add_fit_options

    p = subparsers.add_parser(
        "demo",
        help="reconstruct a generated example surface and write every output (no data needed)",
        description=("Generate a scanned panel (24k points with scanner noise, a boss and a groove), map it "
                     "onto the unit square and fit a surface with the defaults of `nurbsfit surface`; writes "
                     "surface.json, parametrization.json, summary.json, deviation.png and surface.vtk into the "
                     "output folder (default ./demo-out)."),
    )
    p.add_argument("--n", type=int, default=156,
                   help="scan lines per direction of the generated scan (default 156: 24,336 points)")
    p.add_argument("--least-squares", action="store_true",
                   help="one least-squares fit with fixed degrees and knots instead of the hybrid optimisation")
    add_fit_options(p)
    from ..cli import add_common_options

    add_common_options(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..fit.search import _blas_threads

    with _blas_threads(1):
        return _run(args)


def _run(args) -> int:
    from ..examples import scan_sheet
    from ..pipeline.surface import reconstruct
    from ._common import output_dir, say
    from .surface import fit_options, report_run

    mesh = scan_sheet(n_u=args.n, n_v=args.n, seed=args.seed)
    out = output_dir(args, default="demo-out")
    if args.least_squares:
        if args.degrees is None:
            args.degrees = (3, 3)
        if args.knots is None:
            args.knots = (12, 12)
    run = reconstruct(mesh, out, input_name=mesh.name, **fit_options(args))
    report_run(args, run)
    pngs = [str(w) for w in run.written if str(w).endswith(".png")]
    say(args, f"demo outputs are in {out.resolve()}",
        *([f"  pictures: {', '.join(pngs)}"] if pngs else []))
    return 0
