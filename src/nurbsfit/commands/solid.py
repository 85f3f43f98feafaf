"""``nurbsfit solid``: a valid trivariate B-spline solid from six boundary surfaces (paper 2).

The work is :func:`nurbsfit.pipeline.solid.solid_from_source` (read the faces,
:func:`nurbsfit.solid.build_solid` on values, write the outputs).
"""

from __future__ import annotations


def register(subparsers):
    p = subparsers.add_parser(
        "solid",
        help="six boundary surfaces -> valid trivariate B-spline solid",
        description=(
            "Build a trivariate B-spline solid from six B-spline surfaces bounding a topological box "
            "(paper 2): match and orient the faces, initialise the interior control points, make the "
            "Jacobian positive (divide-and-conquer, KS aggregation, hierarchy) and improve the quality. "
            "Writes OUT/volume.json, OUT/volume.vtu, OUT/quality.png and OUT/summary.json "
            "(--check-iga adds the convergence of an IGA Poisson solve on the volume). "
            "Exit code 3 when the solid cannot be made valid (summary.json says so; no volume.json)."),
    )
    p.add_argument("input", metavar="INPUT",
                   help="nurbsfit/1 multipatch (.json), G+Smo XML (.xml), example:KIND "
                        "(plain, bulge, dent, twist, neck; example:KIND:N for N control points per direction), "
                        "or a closed genus-0 triangulation (.stl, .obj, .ply, .off): its six faces are fitted "
                        "first (paper 2 §5; also writes OUT/faces.json)")
    from ._common import add_weld_option

    add_weld_option(p, what="the mesh input's vertices")
    p.add_argument("--degrees", type=int, default=2, metavar="P",
                   help="mesh input: degree of the fitted faces (and of the solid) in every direction (default 2, "
                        "as paper 2's duck and femur)")
    p.add_argument("--knots", type=int, default=6, metavar="R",
                   help="mesh input: uniform interior knots along the median of the solid's three directions; "
                        "the other two get counts in proportion to their edge lengths (default 6)")
    p.add_argument("--edge-angle", type=float, default=4.0, metavar="DEG",
                   help="mesh input: every face leaves every cube edge at least DEG degrees below the tangent "
                        "plane, so the edges are convex (default 4; 0: plain C0 fit)")
    p.add_argument("--reweight", type=int, default=0, metavar="N",
                   help="mesh input: rounds of area-stretch reweighting of every face's map onto the square "
                        "(spreads protrusions a harmonic map crushes; default 0: off)")
    p.add_argument("--no-fallback", action="store_true",
                   help="mesh input: fit the faces with the given --knots/--edge-angle only (default: while an edge "
                        "is reflex, try fewer knots and a larger edge angle; reported in summary.json)")
    p.add_argument("--no-refine", action="store_true",
                   help="mesh input: keep the first convex faces (default: while their deviation from the mesh misses "
                        "RMS 0.5 %% / max 3 %% of the diagonal, fit the same layout again with more knots, "
                        "at most --max-refits times; reported in summary.json faces_fit.accuracy)")
    p.add_argument("--max-refits", type=int, default=None, metavar="N",
                   help="mesh input: refits of the faces with more knots at most (default 6); a count, not "
                        "seconds, so that every machine at any load builds the same solid")
    p.add_argument("--init", choices=["elasticity", "coons", "poisson", "laplace"], default="elasticity",
                   help="initialisation (paper 2, §3.2.1; default elasticity)")
    p.add_argument("--techniques", default="D,C,H",
                   help="validity techniques: any of D (divide and conquer), C (constraint aggregation), "
                        "H (hierarchical), comma-separated, or O for none (default D,C,H)")
    p.add_argument("--no-improve", action="store_true", help="skip the quality improvement (Eq. 16)")
    p.add_argument("--lambdas", default="1,1", metavar="L1,L2",
                   help="weights of stretching and bending energy in Eq. 16 (default 1,1)")
    p.add_argument("--parameters", choices=["greville", "uniform"], default="greville",
                   help="node parameters of the initialisation: greville (exact for affine boxes, default) or "
                        "uniform (the paper's i/m and uniformly sized reference elements)")
    p.add_argument("--poisson-ratio", type=float, default=0.3, help="Poisson ratio of the elasticity init (0.3)")
    p.add_argument("--tol", type=float, default=1e-6,
                   help="relative tolerance for matching face corners and edges (default 1e-6)")
    p.add_argument("--formats", default=None, metavar="LIST",
                   help="also write the valid volume as OUT/volume.<suffix> in these formats "
                        "(comma-separated, e.g. xml for G+Smo; see nurbsfit.io.write_formats)")
    p.add_argument("--check-iga", action="store_true",
                   help="also solve a Poisson problem with a manufactured solution on the valid volume with nutils "
                        "(extra 'iga') under h-refinement and report the L2/H1 errors and convergence rates in "
                        "summary.json ('iga'); opt-in, nutils takes ~1-6 ms per element")
    p.add_argument("--iga-levels", type=int, default=3, metavar="N",
                   help="refinement levels of --check-iga: the volume's own knot spans and N-1 uniform "
                        "refinements (default 3)")
    from ..cli import add_common_options

    add_common_options(p)
    p.set_defaults(func=run)
    return p


def _techniques(text: str):
    from ..errors import InputError

    items = [t.strip().upper() for t in text.replace("+", ",").split(",") if t.strip()]
    if len(items) == 1 and len(items[0]) > 1:
        items = list(items[0])
    if not items or any(t not in ("O", "D", "C", "H") for t in items):
        raise InputError(f"--techniques: expected letters from D, C, H (or O), e.g. D,C,H; got {text!r}")
    if "O" in items and len(items) > 1:
        raise InputError(f"--techniques: O (no technique) cannot be combined with others; got {text!r}")
    return tuple(items)


def run(args) -> int:
    from ..errors import InputError, InvalidGeometryError
    from ..pipeline.solid import solid_from_source
    from ._common import output_dir, say

    techniques = _techniques(args.techniques)
    if args.check_iga:  # refused up front, before any work, when the extra is missing
        from ..solid.iga import require_nutils

        require_nutils("--check-iga")
        if args.iga_levels < 1:
            raise InputError(f"--iga-levels must be at least 1, got {args.iga_levels}")
    try:
        lambdas = tuple(float(x) for x in args.lambdas.split(","))
    except ValueError:
        raise InputError(f"--lambdas: expected two numbers like 1,1; got {args.lambdas!r}") from None
    if len(lambdas) != 2:
        raise InputError(f"--lambdas: expected two numbers like 1,1; got {args.lambdas!r}")
    from pathlib import Path

    from ..pipeline.solid import MESH_SUFFIXES, solid_from_mesh

    is_mesh = Path(str(args.input)).suffix.lower() in MESH_SUFFIXES
    if is_mesh and not Path(args.input).exists():
        raise InputError(f"input '{args.input}' does not exist; give a closed mesh file (.stl, .obj, .ply, .off)",
                         parameter="input")
    if args.reweight < 0:
        raise InputError(f"--reweight must be >= 0 rounds (0: off), got {args.reweight}", parameter="reweight")
    if args.max_refits is not None and args.max_refits < 0:
        raise InputError(f"--max-refits must be >= 0 (0: the first faces only), got {args.max_refits}",
                         parameter="max_refits")
    if args.degrees < 1 or args.knots < 0:
        raise InputError(f"--degrees must be >= 1 and --knots >= 0, got {args.degrees} and {args.knots}")
    out = output_dir(args, "solid-out")
    opts = dict(init=args.init, techniques=techniques, improve=not args.no_improve, lambdas=lambdas,
                poisson_ratio=args.poisson_ratio, parameters=args.parameters, tol=args.tol, seed=args.seed,
                quiet=args.quiet, check_iga=args.check_iga, iga_levels=args.iga_levels)
    fit = None
    if is_mesh:
        result, fit, written = solid_from_mesh(args.input, out, degrees=args.degrees, knots=args.knots,
                                               edge_angle=args.edge_angle, reweight=args.reweight,
                                               fallback=not args.no_fallback, accuracy=not args.no_refine,
                                               max_refits=args.max_refits, weld_tol=args.weld_tol, **opts)
    else:
        result, written = solid_from_source(args.input, out, **opts)
    s = result.summary
    if fit is not None:
        ff = s["faces_fit"]
        say(args, f"faces: {len(ff['faces'])} fitted to the mesh, deviation RMS {ff['total']['rms_distance_rel']:.3%} "
                  f"max {ff['total']['max_distance_rel']:.3%} of the diagonal; edge dihedral angles "
                  f"{ff['min_edge_dihedral_deg']:.1f}..{ff['max_edge_dihedral_deg']:.1f} deg; largest gap "
                  f"{ff['max_edge_gap_rel']:.1e} of the diagonal")
        if ff.get("speck_components_removed"):
            from ..mesh.repair import speck_note

            say(args, "note: " + speck_note(ff["speck_components_removed"], ff["speck_faces_removed"]))
        if ff.get("pinholes_closed"):
            from ..mesh.repair import pinhole_note

            say(args, "note: " + pinhole_note(ff["pinholes_closed"], ff["pinhole_faces_added"]))
    ini = s["initial"]
    say(args, f"faces: control net {tuple(s['n_control'])}, degrees {tuple(s['degrees'])}",
        f"initial ({s.get('init', args.init)}): {ini['n_invalid_elements']} invalid Bezier elements of "
        f"{ini['n_elements']}, "
        f"min Bezier coefficient {ini['min_bezier_coefficient']:.4g}")
    if not result.success:
        att = s.get("attempted") or ini
        if fit is not None and s["faces_fit"]["max_edge_dihedral_deg"] > 180.0:
            worst = max(s["faces_fit"]["edges"], key=lambda e: e["max_dihedral_deg"])
            s_extra = (f"; the fitted faces {worst['patches'][0]} and {worst['patches'][1]} meet at a reflex angle "
                       f"of up to {worst['max_dihedral_deg']:.1f} deg on their shared edge (try a larger "
                       "--edge-angle or other --knots)")
        elif fit is not None and s["faces_fit"].get("n_folded_samples", 0):
            worst = max(range(len(s["faces_fit"]["faces"])),
                        key=lambda i: s["faces_fit"]["faces"][i]["n_folded_samples"])
            at = s["faces_fit"]["faces"][worst]["fold_at"]
            s_extra = (f"; the fitted face {worst} folds over itself near ({at[0]:.4g}, {at[1]:.4g}, {at[2]:.4g}) "
                       "(a thin protrusion its control points cannot wrap), so det J changes sign on it whatever "
                       "the interior: try other --knots, or thicken or remove the protrusion")
        else:
            s_extra = ""
        raise InvalidGeometryError(
            f"the solid could not be made valid: {s['validity']['message']} "
            f"({att['n_invalid_elements']} invalid Bezier elements remain, min Bezier coefficient "
            f"{att['min_bezier_coefficient']:.4g}){s_extra}; see {out / 'summary.json'}; no volume.json was written")
    if args.formats:
        from ..io import write_formats

        more, notes = write_formats(result.volume, out, "volume", args.formats)
        say(args, *[f"wrote {p}" for p in more], *notes)
    fin = s["improved"] or s["valid"]
    q = fin["quality"]
    say(args, f"valid: min Bezier coefficient {fin['min_bezier_coefficient']:.4g}, sampled min det J "
              f"{fin['sampled_min_det_j']:.4g}; condition {q['condition_mean']:.3f}±{q['condition_std']:.3f}, "
              f"Oddy {q['oddy_mean']:.3f}±{q['oddy_std']:.3f}, orthogonality "
              f"{q['orthogonality_mean']:.3f}±{q['orthogonality_std']:.3f}",
        f"wrote {out}/{', '.join(p.name for p in written)}")
    iga = s.get("iga")
    if iga and "rates" in iga:
        errs = ", ".join(f"{r['l2_error']:.3g}" for r in iga["levels"])
        l2 = ", ".join(f"{x:.2f}" for x in iga["rates"]["l2"])
        h1 = ", ".join(f"{x:.2f}" for x in iga["rates"]["h1"])
        say(args, f"IGA check (nutils, Poisson, degree {iga['degree']}): L2 errors {errs}; rates L2 {l2} "
                  f"(optimal {iga['expected_rates']['l2']}), H1 seminorm {h1} (optimal {iga['expected_rates']['h1']})")
    return 0
