"""``nurbsfit parametrize MESH -o OUT``: map a disk-like mesh onto the unit square.

Writes ``OUT/parametrization.json`` (format ``nurbsfit/1``, kind ``parametrization``:
the welded mesh, uv per vertex, boundary, corners, flips and distortion; see
:mod:`nurbsfit.io.parametrization`), ``OUT/parametrization.png`` (the 3-D mesh beside the uv
mesh) and prints a short summary.
"""

from __future__ import annotations

__all__ = ["register", "run"]


def register(subparsers):
    from ..param.weights import METHODS

    p = subparsers.add_parser(
        "parametrize",
        help="map a disk-like mesh onto the unit square (shape-preserving, paper 1 §2.2)",
        description=(
            "Read a triangle mesh of an open disk, map its boundary onto the unit square by chord "
            "length between four corners and its interior by convex combinations (Floater's "
            "shape-preserving weights by default). Writes OUT/parametrization.json and "
            "OUT/parametrization.png and prints a summary."),
    )
    p.add_argument("mesh", metavar="MESH", help="mesh file (.stl, .obj, .ply, .off) of a disk")
    p.add_argument("--method", choices=METHODS, default="shape-preserving",
                   help="interior weights (default shape-preserving)")
    p.add_argument("--corners", type=int, nargs=4, metavar=("I0", "I1", "I2", "I3"), default=None,
                   help="four boundary vertex indices (of the welded mesh), counter-clockwise w.r.t. "
                        "the surface normal, mapped to (0,0), (1,0), (1,1), (0,1); default: chosen "
                        "automatically at the sharpest boundary turns")
    p.add_argument("--corner-points", type=float, nargs=12, metavar="X", default=None,
                   help="four 3-D points x0 y0 z0 ... x3 y3 z3 instead of --corners; each is replaced by "
                        "the nearest boundary vertex")
    p.add_argument("--no-png", action="store_true", help="do not draw parametrization.png")
    from ._common import add_weld_option

    add_weld_option(p)
    from ..cli import add_common_options

    add_common_options(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import time
    from pathlib import Path

    from ..io.parametrization import write_parametrization
    from ..mesh import read_mesh
    from ..param import parametrize
    from ..pipeline._common import Pictures
    from ..report import parametrization_png
    from ._common import check_memory, output_dir, say

    t0 = time.perf_counter()
    check_memory(args.mesh)
    mesh = read_mesh(args.mesh, weld_tol=args.weld_tol)
    corners = args.corners
    if args.corner_points is not None:
        if corners is not None:
            from ..errors import InputError

            raise InputError("give either --corners (vertex indices) or --corner-points (3-D points), not both")
        import numpy as np

        corners = np.asarray(args.corner_points, dtype=np.float64).reshape(4, 3)
    param = parametrize(mesh, method=args.method, corners=corners)
    seconds = time.perf_counter() - t0
    out = output_dir(args, default=f"{Path(args.mesh).stem}_parametrization")
    json_path = write_parametrization(param, out / "parametrization.json")
    written = [str(json_path)]
    if not args.no_png:
        with Pictures() as pictures:
            png = pictures.draw(parametrization_png, param, out / "parametrization.png")
        if png is not None:
            written.append(str(png))
    q = param.quality
    split = (f"; split {param.n_split} edge(s) to fix {param.n_collapsed} collapsing boundary triangle(s)"
             if param.n_collapsed else "")
    say(args,
        f"{mesh.name}: {mesh.n_vertices} vertices, {mesh.n_faces} triangles, "
        f"boundary {len(param.boundary)} vertices{split}",
        f"  method {param.method}, corners {param.corners.tolist()} -> (0,0) (1,0) (1,1) (0,1)",
        f"  flipped triangles: {q.flipped}",
        f"  angle distortion (degrees): mean {q.angle_distortion_mean:.3g}, max {q.angle_distortion_max:.3g}; "
        f"area distortion: mean {q.area_distortion_mean:.3g}, max {q.area_distortion_max:.3g}",
        f"  {seconds:.2f} s; wrote {', '.join(written)}")
    return 0
