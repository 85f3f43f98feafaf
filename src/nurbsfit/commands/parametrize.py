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
    p.add_argument("mesh", metavar="MESH", help="mesh file (.stl, .obj, .ply, .off) of a disk, or a raw point cloud "
                   "(.xyz, .pts, .csv/.txt, .npz, .ply without faces, .las): triangulated on its own rim first")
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
    from .surface import add_cloud_options

    add_cloud_options(p)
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
    from ..io.points import is_point_file

    if is_point_file(args.mesh):
        return _run_cloud(args, t0)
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


def _run_cloud(args, t0) -> int:
    """``parametrize CLOUD``: a raw cloud is triangulated and mapped; given parameters are written as read."""
    import time
    from pathlib import Path

    from ..errors import InputError
    from ..io.parametrization import write_parametrization
    from ..io.points import read_points
    from ..pipeline._common import Pictures
    from ..pipeline.points import cloud_parametrization
    from ..report import parametrization_png
    from ._common import output_dir, say

    if args.corners is not None or args.corner_points is not None or args.method != "shape-preserving":
        raise InputError("--corners, --corner-points and --method apply to meshes; a point cloud is triangulated "
                         "and mapped shape-preserving with automatic corners", parameter="corners")
    cloud = read_points(args.mesh)
    param, info = cloud_parametrization(cloud, outliers=args.outliers, seed=args.seed)
    seconds = time.perf_counter() - t0
    out = output_dir(args, default=f"{Path(args.mesh).stem}_parametrization")
    written = [str(write_parametrization(param, out / "parametrization.json"))]
    if not args.no_png and param.mesh is not None:
        with Pictures() as pictures:
            png = pictures.draw(parametrization_png, param, out / "parametrization.png")
        if png is not None:
            written.append(str(png))
    if info["kind"] == "parametrized":
        scaled = info["uv_scaled_from"]
        say(args, f"{cloud.name}: {cloud.n_points} points with given parameters"
            + (f", mapped affinely from [{scaled[0][0]:.6g}, {scaled[0][1]:.6g}] x [{scaled[1][0]:.6g}, "
               f"{scaled[1][1]:.6g}] onto [0, 1]²" if scaled else " in [0, 1]² (kept as they are)"),
            f"  {seconds:.2f} s; wrote {', '.join(written)}")
        return 0
    q = param.quality
    say(args,
        f"{cloud.name}: {info['n_input']} points, {info['dropped']} dropped ({info['outliers']} outliers, "
        f"{info['duplicates']} duplicates, {info['disconnected']} detached, {info['rim']} off the rim)",
        f"  triangulated: {info['triangles']} triangles (Isomap with {info['neighbours']} neighbours, "
        f"{100 * info['folds']:.2g} % folded edges), boundary {len(param.boundary)} points",
        f"  method {param.method}, corners {param.corners.tolist()} -> (0,0) (1,0) (1,1) (0,1); flipped "
        f"triangles: {q.flipped}",
        f"  angle distortion (degrees): mean {q.angle_distortion_mean:.3g}, max {q.angle_distortion_max:.3g}",
        f"  {seconds:.2f} s; wrote {', '.join(written)}")
    return 0
