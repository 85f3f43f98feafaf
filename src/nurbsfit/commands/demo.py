"""``nurbsfit demo [-o demo-out]``: reconstruct a generated example surface, no data needed.

A carpet-like wavy sheet (paper 1 BK1, :func:`nurbsfit.examples.carpet_sheet`) is
parametrized and fitted by the main job, the hybrid optimisation of ``nurbsfit
surface`` with its default settings (genetic search, then knot and weight
refinement; about 10 s on 2 cores); the outputs of ``nurbsfit surface`` are
written into the output folder (default ``./demo-out``).  ``--least-squares`` runs
one fixed fit (degrees 3 3, knots 4 4) instead, in about a second.
"""

from __future__ import annotations

__all__ = ["register", "run"]


def register(subparsers):
    from .surface import add_fit_options

    p = subparsers.add_parser(
        "demo",
        help="reconstruct a generated example surface and write every output (no data needed)",
        description=("Generate a carpet-like sheet (paper 1 BK1), map it onto the unit square and fit a "
                     "surface; writes surface.json, parametrization.json, summary.json, deviation.png and "
                     "surface.vtk into the output folder (default ./demo-out)."),
    )
    p.add_argument("--n", type=int, default=12, help="grid nodes per direction of the sheet (default 12)")
    p.add_argument("--least-squares", action="store_true",
                   help="one least-squares fit with fixed degrees and knots instead of the hybrid optimisation")
    add_fit_options(p)
    from ..cli import add_common_options

    add_common_options(p)
    p.set_defaults(func=run, population=None, generations=None)
    return p


def run(args) -> int:
    from ..examples import carpet_sheet
    from ..pipeline.surface import reconstruct
    from ._common import output_dir, say
    from .surface import fit_options, report_run

    mesh = carpet_sheet(n=args.n, seed=args.seed)
    out = output_dir(args, default="demo-out")
    if args.least_squares:
        if args.degrees is None:
            args.degrees = (3, 3)
        if args.knots is None:
            args.knots = (4, 4)
    if args.population is None:
        args.population = 200
    if args.generations is None:
        args.generations = 150
    report_run(args, reconstruct(mesh, out, input_name=mesh.name, **fit_options(args)))
    say(args, f"demo outputs are in {out.resolve()}")
    return 0
