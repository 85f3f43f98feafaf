"""``nurbsfit surface MESH -o OUT``: fit a NURBS surface to a disk-like mesh (paper 1, §3).

With ``--degrees P1 P2 --knots R1 R2`` one least-squares fit with uniform knots
(paper 1 Eq. 27, thin-plate smoothing Eq. 30); otherwise the hybrid optimisation
(genetic algorithm over degrees and knots, then knot and weight refinement;
:func:`nurbsfit.fit.hybrid.hybrid_fit`), with the fixed values as overrides.

Writes ``OUT/surface.json`` (nurbsfit/1), ``OUT/parametrization.json``,
``OUT/summary.json``, ``OUT/deviation.png`` (mesh coloured by the point-to-surface
distance), ``OUT/surface.vtk`` (sampled surface + control net) and, for the hybrid
optimisation, its ``convergence.png`` and ``history.json``.
"""

from __future__ import annotations

import argparse

__all__ = ["register", "run", "reconstruct", "summary_keys"]

#: Keys every summary.json has (issue 4).
summary_keys = ("input", "n_points", "degrees", "interior_knots", "n_control_points", "lambda", "f",
                "f_tilde", "phi", "f_av", "rms_param", "max_param", "rms_distance", "max_distance",
                "bbox_diagonal", "seconds", "seed", "version", "stages")


def _smoothing(text):
    if text in ("paper", "uniform"):
        return text
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'paper', 'uniform' or a number >= 0, got {text!r}") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected 'paper', 'uniform' or a number >= 0, got {text!r}")
    return v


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
                        "2-6, N/CP >= 8) or 'paper' (Eq. 34 as published, degrees 1-6, N/CP >= 3: the "
                        "reproduction mode)")
    g.add_argument("--smoothing", type=_smoothing, default=None, metavar="paper|uniform|VALUE",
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
                   help="individuals (default: 200 for --objective paper; from the species space, at most 200, for scan)")
    h.add_argument("--generations", type=int, default=150, help="generations (default 150)")
    h.add_argument("--degree-range", type=int, nargs=2, metavar=("LO", "HI"), default=None,
                   help="bounds of the degrees (default 2 6; 1 6 with --objective paper)")
    h.add_argument("--knot-range", type=int, nargs=2, metavar=("LO", "HI"), default=None,
                   help="bounds of the numbers of interior knots (default: 1 up to where the points "
                        "number three times the control points)")
    h.add_argument("--weight-range", type=float, nargs=2, metavar=("LO", "HI"), default=(1.0, 10.0),
                   help="bounds of the weights in the weight refinement (default 1 10)")
    h.add_argument("--jobs", type=int, default=None, help="worker processes (default: the machine's cores)")
    h.add_argument("--no-refine", action="store_true", help="skip the knot and weight refinement (DOP)")
    h.add_argument("--no-correction", action="store_true",
                   help="skip the parameter correction after the refinement (foot points, refit; on by default "
                        "with --objective scan)")
    h.add_argument("--dop-iterations", type=int, default=1000, metavar="N",
                   help="iteration limit of each refinement step (default 1000, the paper's Table 4; "
                        "100 is much quicker on large nets)")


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
    p.add_argument("mesh", metavar="MESH", help="mesh file (.stl, .obj, .ply, .off) of an open disk")
    add_fit_options(p)
    from ..io import add_formats_argument

    add_formats_argument(p)
    p.add_argument("--weld-tol", type=float, default=1e-9, metavar="TOL",
                   help="weld vertices closer than TOL times the bounding-box diagonal (default 1e-9)")
    from ..cli import add_common_options

    add_common_options(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from pathlib import Path

    from ..mesh import read_mesh
    from ._common import output_dir

    mesh = read_mesh(args.mesh, weld_tol=args.weld_tol)
    out = output_dir(args, default=f"{Path(args.mesh).stem}_surface")
    reconstruct(mesh, out, args, input_name=str(args.mesh))
    return 0


def _check_options(args, n_points):
    from ..errors import InputError

    if args.degrees is not None:
        for d in args.degrees:
            if not 1 <= d <= 6:
                raise InputError(f"--degrees must be between 1 and 6, got {list(args.degrees)}")
    if args.knots is not None:
        for r in args.knots:
            if r < 0:
                raise InputError(f"--knots must be >= 0 interior knots, got {list(args.knots)}")
    lo, hi = args.degree_range if args.degree_range is not None else (1, 6)
    if not 1 <= lo <= hi <= 6:
        raise InputError(f"--degree-range must satisfy 1 <= LO <= HI <= 6, got {lo} {hi}")
    if args.knot_range is not None and not 0 <= args.knot_range[0] <= args.knot_range[1]:
        raise InputError(f"--knot-range must satisfy 0 <= LO <= HI, got {list(args.knot_range)}")
    if args.degrees is not None and args.knots is not None:
        n_cp = (args.degrees[0] + args.knots[0] + 1) * (args.degrees[1] + args.knots[1] + 1)
        if n_cp > n_points:
            # more unknowns than data: only the smoothing term would decide the surface
            side = max(0, int((n_points / 3.0) ** 0.5))
            raise InputError(
                f"--degrees {args.degrees[0]} {args.degrees[1]} --knots {args.knots[0]} {args.knots[1]} give "
                f"{n_cp} control points for only {n_points} points; use fewer knots (--knots "
                f"{max(0, side - args.degrees[0] - 1)} {max(0, side - args.degrees[1] - 1)} keeps about three "
                "points per control point, the paper's bound)")
    if getattr(args, "formats", None):
        from ..io.formats import parse_formats

        parse_formats(args.formats)  # an unknown name is bad input before any work is done
    if (args.population is not None and args.population < 2) or args.generations < 1:
        raise InputError(f"--population must be >= 2 and --generations >= 1, got {args.population} "
                         f"and {args.generations}")
    if getattr(args, "dop_iterations", 1) < 1:
        raise InputError(f"--dop-iterations must be >= 1, got {args.dop_iterations}")


def _default_knots(n_points, degrees):
    """Uniform knot counts with about 10 points per control point, at most 20 interior knots."""
    import math

    out = []
    for p in degrees:
        n_side = int(math.sqrt(max(n_points, 1) / 10.0))
        out.append(max(1, min(20, n_side - p - 1)))
    return tuple(out)


def reconstruct(mesh, out, args, *, input_name, param=None) -> dict:
    """Parametrize, fit and write every output into ``out``; return the summary dict.

    ``args`` carries the options of :func:`add_fit_options` plus ``seed`` and ``quiet``.
    """
    import time
    from pathlib import Path

    import numpy as np

    from .. import __version__
    from .._atomic import write_json
    from ..fit import LeastSquaresProblem, distance_metrics
    from ..fit.distance import closest_points
    from ..fit.lsq import resolve_knots, solution_metrics
    from ..fit.objectives import objective_values, smoothness
    from ..param import parametrize, write_parametrization
    from ..spline.io import write_nurbsfit
    from ._common import say

    t_all = time.perf_counter()
    stages = []
    t0 = time.perf_counter()
    if param is None:
        param = parametrize(mesh)
    stages.append({"stage": "parametrize", "method": param.method, "flipped": int(param.flipped),
                   "seconds": time.perf_counter() - t0})
    pts = np.asarray(param.mesh.vertices, dtype=np.float64)
    uv = np.clip(np.asarray(param.uv, dtype=np.float64), 0.0, 1.0)
    faces = np.asarray(param.mesh.faces, dtype=np.int64)
    _check_options(args, len(pts))
    t0 = time.perf_counter()
    from ..fit.objectives import default_smoothing

    objective = getattr(args, "objective", "paper")
    if getattr(args, "smoothing", None) is None:
        args.smoothing = default_smoothing(objective, len(pts))
    problem = LeastSquaresProblem(pts, uv, faces=faces, k_max=getattr(args, "k_max", "paper"))
    stages.append({"stage": "prepare", "l_max": problem.l_max, "k_max": problem.k_max,
                   "k_max_rule": str(getattr(args, "k_max", "paper")),
                   "seconds": time.perf_counter() - t0})
    hybrid_fit = None
    fixed = args.degrees is not None and args.knots is not None
    if not fixed:
        try:
            from ..fit.hybrid import hybrid_fit, write_hybrid_outputs
        except ImportError:
            hybrid_fit = None
    extra_written = []
    if hybrid_fit is not None:
        res = hybrid_fit(problem, degree_range=None if args.degree_range is None else tuple(args.degree_range),
                         objective=objective,
                         knot_range=None if args.knot_range is None else tuple(args.knot_range),
                         weight_range=tuple(args.weight_range), population=args.population,
                         generations=args.generations, jobs=args.jobs, seed=args.seed,
                         refine=not args.no_refine, smoothing=args.smoothing, quiet=args.quiet,
                         degrees=None if args.degrees is None else tuple(args.degrees),
                         knots=None if args.knots is None else tuple(args.knots),
                         dop_max_iter=getattr(args, "dop_iterations", 1000),
                         **({"correction": False} if getattr(args, "no_correction", False) else {}))
        surface = res.surface
        sol = res.solution
        if sol is None or not np.all(np.isfinite(sol.control_points)):
            w = np.asarray(surface.weights) if getattr(surface, "is_rational", False) else None
            sol = problem.solve(surface.degrees, surface.knots, weights=w, smoothing=args.smoothing,
                                residual="exact")
        for st in res.stages:
            st = dict(st)
            st.setdefault("stage", st.get("name", "hybrid"))
            stages.append(st)
        written = write_hybrid_outputs(res, out)
        if written:
            extra_written = [str(w) for w in (written if isinstance(written, (list, tuple)) else [written])]
        mode = "hybrid optimisation"
    else:
        degrees = tuple(args.degrees) if args.degrees is not None else (3, 3)
        knots = tuple(args.knots) if args.knots is not None else _default_knots(len(pts), degrees)
        if not fixed:
            say(args, "note: the hybrid optimisation (nurbsfit.fit.hybrid) is not available in this "
                      f"installation; fitting with fixed --degrees {degrees[0]} {degrees[1]} "
                      f"--knots {knots[0]} {knots[1]} instead")
        t0 = time.perf_counter()
        sol = problem.solve(degrees, resolve_knots(knots, degrees), smoothing=args.smoothing, residual="exact")
        if not np.all(np.isfinite(sol.control_points)):
            from ..errors import RankDeficientFitError

            raise RankDeficientFitError(
                f"{input_name}: degrees {list(degrees)} with {list(knots)} interior knots cannot be fitted to "
                f"{len(pts)} points: {sol.reason}; use fewer --knots or a smoothing > 0")
        surface = sol.surface()
        dm = distance_metrics(surface, pts, uv, bbox_diagonal=problem.bbox_diagonal)
        stages.append({"stage": "least-squares", "f_tilde": sol.f_tilde, "phi": sol.phi,
                       "rms_distance": dm["rms_distance"], "max_distance": dm["max_distance"],
                       "seconds": time.perf_counter() - t0, "evaluations": 1})
        mode = "least squares"
    t0 = time.perf_counter()
    metrics = solution_metrics(sol, problem)
    metrics["f_tilde"], metrics["phi"] = objective_values(
        objective, f=sol.f, f_tilde_paper=sol.f_tilde, phi_paper=sol.phi, n_points=problem.n_points,
        l_max=problem.l_max, degrees=sol.degrees, interior=sol.interior_knots)
    metrics.update(distance_metrics(surface, pts, uv, bbox_diagonal=problem.bbox_diagonal))
    dist, _ = closest_points(surface, pts, uv)
    written = [write_nurbsfit(surface, out / "surface.json"),
               write_parametrization(param, out / "parametrization.json")]
    written.append(_write_deviation_png(pts, faces, dist, out / "deviation.png",
                                        title=f"{Path(str(input_name)).name}: point-to-surface distance"))
    written.append(_write_vtk(surface, out / "surface.vtk"))
    notes = []
    if getattr(args, "formats", "") != "":
        # interchange formats (STEP, IGES, G+Smo XML) beside the native JSON and VTK written above
        from ..io import write_formats
        from ..io.cad import have_ocp
        from ..io.formats import _CAD_NOTE, parse_formats

        asked = getattr(args, "formats", None)
        names = [n for n in parse_formats(asked) if n not in ("json", "vtk")]
        if asked is None and not have_ocp():  # default: what is installed, and say what is not
            names = [n for n in names if n not in ("step", "iges")]
            notes.append(_CAD_NOTE)
        if names:
            more, more_notes = write_formats(surface, out, "surface", names)
            written.extend(more)
            notes.extend(more_notes)
    stages.append({"stage": "report", "seconds": time.perf_counter() - t0})
    summary = {
        "input": str(input_name),
        "mode": mode,
        **{k: metrics[k] for k in ("n_points", "degrees", "interior_knots", "n_control_points")},
        "lambda": metrics["lambda"],
        **{k: metrics[k] for k in ("f", "f_tilde", "phi", "f_av", "rms_param", "max_param", "rms_distance",
                                   "max_distance", "rms_param_rel", "max_param_rel", "rms_distance_rel",
                                   "max_distance_rel", "bbox_diagonal", "l_max", "k_max", "ok", "reason")},
        "rational": bool(getattr(surface, "is_rational", False)),
        "objective": objective,
        "smoothness": smoothness(surface, sol.energy, problem.l_max),
        "seconds": time.perf_counter() - t_all,
        "seed": int(args.seed),
        "version": __version__,
        "stages": stages,
    }
    written.insert(2, write_json(out / "summary.json", summary))
    say(args,
        f"{input_name}: {summary['n_points']} points, {mode}: degrees {summary['degrees']}, "
        f"interior knots {summary['interior_knots']}, {summary['n_control_points']} control points",
        f"  distance to the points: RMS {summary['rms_distance']:.4g}, max {summary['max_distance']:.4g} "
        f"({100 * summary['rms_distance_rel']:.3g} % / {100 * summary['max_distance_rel']:.3g} % of the "
        f"bounding-box diagonal {summary['bbox_diagonal']:.4g})",
        f"  f_tilde {summary['f_tilde']:.4g}, phi {summary['phi']:.4g}, lambda {summary['lambda']:.4g}; "
        f"{summary['seconds']:.2f} s",
        f"  wrote {', '.join(str(w) for w in written + extra_written)}", *(f"  note: {n}" for n in notes))
    return summary


def _write_vtk(surface, path):
    try:
        from ..io import write_surface_vtk
    except ImportError:
        write_surface_vtk = None
    if write_surface_vtk is not None:
        return write_surface_vtk(surface, path)
    import meshio
    import numpy as np

    from .._atomic import atomic_path

    nu = nv = 60
    g = np.linspace(0.0, 1.0, nu)
    U, V = np.meshgrid(g, g, indexing="ij")
    P = surface.evaluate(np.column_stack([U.ravel(), V.ravel()]))
    idx = np.arange(nu * nv).reshape(nu, nv)
    quads = np.column_stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(),
                             idx[:-1, 1:].ravel()])
    with atomic_path(path) as tmp:
        meshio.write(str(tmp), meshio.Mesh(P, [("quad", quads)]), file_format="vtk")
    return path


def _write_deviation_png(points, faces, dist, path, *, title=""):
    """The mesh, viewed along its least-variance axis, coloured by distance (colour bar in model units)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.tri as mtri
    import numpy as np

    from .._atomic import atomic_path

    P = np.asarray(points, dtype=np.float64)
    c = P - P.mean(axis=0)
    _, _, vt = np.linalg.svd(c[:: max(1, len(c) // 20000)], full_matrices=False)
    xy = c @ vt[:2].T
    fig, ax = plt.subplots(figsize=(7.0, 6.0), dpi=110)
    tri = mtri.Triangulation(xy[:, 0], xy[:, 1], np.asarray(faces))
    tp = ax.tripcolor(tri, np.asarray(dist), shading="gouraud", cmap="viridis")
    cb = fig.colorbar(tp, ax=ax)
    cb.set_label("distance to the fitted surface (model units)")
    ax.set_aspect("equal")
    ax.set_xlabel("first principal direction")
    ax.set_ylabel("second principal direction")
    ax.set_title(f"{title}\nRMS {np.sqrt(np.mean(np.square(dist))):.3g}, max {np.max(dist):.3g}", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path
