"""``nurbsfit inspect MESH [--json]``: read a mesh file and report its topology."""

from __future__ import annotations

import json

__all__ = ["register", "run", "inspect_report", "cloud_report"]


def register(subparsers):
    p = subparsers.add_parser(
        "inspect",
        help="report vertices, faces, boundary loops, genus and defects of a mesh file",
        description=(
            "Read a triangle mesh (STL ASCII/binary, OBJ, PLY, OFF), weld duplicate vertices, "
            "drop duplicate faces and report its topology: connected components, boundary loops, "
            "Euler characteristic, genus, non-manifold edges and vertices, degenerate faces, "
            "watertightness, and whether it is a disk (what `nurbsfit surface` needs)."),
    )
    p.add_argument("mesh", metavar="MESH", help="mesh file (.stl, .obj, .ply, .off), or a point cloud (.xml, .csv, "
                   ".txt, .npz, .xyz, .pts, .ply without faces, .las): points, bounding box, density, noise")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the summary")
    from ._common import add_weld_option

    add_weld_option(p)
    from ..cli import add_common_options

    add_common_options(p)
    p.set_defaults(func=run)
    return p


def cloud_report(path) -> dict:
    """The JSON-ready report of ``nurbsfit inspect CLOUD`` (a point cloud, :func:`nurbsfit.read_points`).

    Keys: ``file``, ``format``, ``points``, ``parametrized``, ``uv_range`` (given parameters) ,
    ``bbox`` (min, max, diagonal), ``duplicates``, ``spacing`` (median distance to the nearest
    neighbour), ``density`` (points per unit area, ``1 / spacing²``), ``noise`` (median RMS
    distance of a point's 16 nearest neighbours to their least-squares plane: the scan noise
    plus the curvature over that patch, an upper estimate), ``noise_rel`` (over the diagonal),
    ``outliers`` (what ``surface --outliers auto`` would drop).
    """
    import numpy as np
    from scipy.spatial import cKDTree

    from ..io.points import read_points
    from ..mesh.normalise import bbox_diagonal
    from ..param.cloud import remove_outliers

    c = read_points(path)
    P = c.points
    lo, hi = P.min(axis=0), P.max(axis=0)
    diag = bbox_diagonal(P)
    n_unique = len(np.unique(P, axis=0))
    X = (P - 0.5 * (lo + hi)) / max(float(np.max(hi - lo)) / 2, 1e-300)   # unit-free numerics
    s = max(float(np.max(hi - lo)) / 2, 1e-300)
    tree = cKDTree(X)
    k = min(16, len(X) - 1)
    d, idx = tree.query(X, k + 1)
    spacing = float(np.median(d[:, 1])) * s
    nb = X[idx] - X[idx].mean(axis=1, keepdims=True)
    ev = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", nb, nb) / (k + 1))
    noise = float(np.median(np.sqrt(np.maximum(ev[:, 0], 0.0)))) * s
    keep, _ = remove_outliers(X)
    rep = {"file": str(path), "format": c.format, "points": c.n_points, "parametrized": c.parametrized,
           "bbox": {"min": lo.tolist(), "max": hi.tolist(), "diagonal": diag},
           "duplicates": int(c.n_points - n_unique), "spacing": spacing,
           "density": 1.0 / spacing ** 2 if spacing > 0 else float("inf"), "noise": noise,
           "noise_rel": noise / diag if diag > 0 else 0.0, "outliers": int(len(X) - len(keep)),
           "ignored_columns": list(c.info.get("ignored_columns", []))}
    if c.parametrized:
        rep["uv_range"] = [[float(c.uv[:, j].min()), float(c.uv[:, j].max())] for j in range(2)]
    return rep


def _cloud_summary(d: dict) -> list:
    lo, hi = d["bbox"]["min"], d["bbox"]["max"]
    lines = [f"{d['file']} ({d['format']} point cloud): {d['points']} points, "
             + ("with parameters on [" + ", ".join(f"{a:.6g}..{b:.6g}" for a, b in d["uv_range"]) + "]"
                if d["parametrized"] else "raw (no parameters, no triangles)"),
             "  bounding box: [" + ", ".join(f"{x:.6g}" for x in lo) + "] .. [" + ", ".join(f"{x:.6g}" for x in hi)
             + f"]  (diagonal {d['bbox']['diagonal']:.6g})",
             f"  spacing:     {d['spacing']:.4g} (median nearest-neighbour distance); density {d['density']:.4g} "
             "points per unit area",
             f"  noise:       {d['noise']:.4g} ({100 * d['noise_rel']:.3g} % of the diagonal; RMS off the local plane "
             "of 16 neighbours, curvature included)",
             f"  outliers:    {d['outliers']} (dropped by `nurbsfit surface --outliers auto`); duplicates "
             f"{d['duplicates']}"]
    if d["ignored_columns"]:
        lines.append(f"  ignored columns: {', '.join(d['ignored_columns'])}")
    return lines


def inspect_report(path, *, weld_tol: float = 1e-9) -> dict:
    """Read ``path`` and return the JSON-ready report that ``nurbsfit inspect`` prints.

    The keys of :meth:`nurbsfit.mesh.TopologyReport.to_dict` plus ``file``,
    ``format``, ``stored_vertices``, ``stored_faces``, ``welded_vertices``,
    ``duplicate_faces_removed``, ``collapsed_faces_removed``,
    ``unreferenced_vertices_removed`` and ``weld_distance``.
    """
    from ..mesh import read_mesh, topology

    mesh, info = read_mesh(path, weld_tol=weld_tol, return_info=True)
    d = {"file": info.path, "format": info.format}
    d.update(topology(mesh).to_dict())
    d.update({
        "stored_vertices": info.raw_vertices,
        "stored_faces": info.raw_faces,
        "welded_vertices": info.welded_vertices,
        "duplicate_faces_removed": info.duplicate_faces,
        "collapsed_faces_removed": info.collapsed_faces,
        "unreferenced_vertices_removed": info.unreferenced_vertices,
        "weld_distance": info.weld_distance,
    })
    return d


_FORMATS = {"stl-binary": "binary STL", "stl-ascii": "ASCII STL", "obj": "OBJ", "ply": "PLY", "off": "OFF"}


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def _summary(d: dict) -> list[str]:
    lengths = d["boundary_loop_lengths"]
    shown = ", ".join(str(n) for n in lengths[:8]) + (", ..." if len(lengths) > 8 else "")
    loops = f"{d['boundary_loops']}" + (f" (lengths {shown})" if lengths else "")
    lo, hi = d["bbox"]["min"], d["bbox"]["max"]
    lines = [
        f"{d['file']} ({_FORMATS.get(d['format'], d['format'])}): {d['vertices']} vertices, "
        f"{d['faces']} faces, {d['edges']} edges",
        f"  read:        {d['stored_vertices']} stored vertices, {d['welded_vertices']} welded "
        f"(distance {d['weld_distance']:.3g}); {d['duplicate_faces_removed']} duplicate and "
        f"{d['collapsed_faces_removed']} collapsed faces removed",
        f"  components:  {d['components']}",
        f"  boundary loops: {loops}",
        f"  genus:       {d['genus']}   (Euler characteristic V - E + F = {d['euler']})",
        f"  watertight:  {_yes(d['watertight'])}   oriented: {_yes(d['oriented'])}"
        + (f" ({d['inconsistent_edges']} inconsistent edges)" if d["inconsistent_edges"] else ""),
        f"  non-manifold: {d['nonmanifold_edges']} edges, {d['nonmanifold_vertices']} vertices",
        f"  degenerate faces: {d['degenerate_faces']}",
        "  bounding box: [" + ", ".join(f"{x:.6g}" for x in lo) + "] .. ["
        + ", ".join(f"{x:.6g}" for x in hi) + f"]  (diagonal {d['bbox']['diagonal']:.6g})",
    ]
    if d.get("nonmanifold_edge_positions"):
        x, y, z = d["nonmanifold_edge_positions"][0]
        lines.append(f"  first non-manifold edge at ({x:.6g}, {y:.6g}, {z:.6g})")
    if d.get("nonmanifold_vertex_positions"):
        x, y, z = d["nonmanifold_vertex_positions"][0]
        lines.append(f"  first non-manifold vertex at ({x:.6g}, {y:.6g}, {z:.6g})")
    if d["disk"]:
        lines.append("  disk:        yes (one NURBS surface can be fitted: `nurbsfit surface`)")
    elif d["watertight"] or d["boundary_loops"] != 1 or d["genus"] != 0:
        lines.append("  disk:        no (split it into disk patches: `nurbsfit patches`)")
    else:
        lines.append("  disk:        no (repair the non-manifold or inconsistently oriented parts)")
    return lines


def run(args) -> int:
    from .._atomic import write_json
    from ._common import output_dir, say

    from ..io.points import is_point_file

    cloud = is_point_file(args.mesh)
    d = cloud_report(args.mesh) if cloud else inspect_report(args.mesh, weld_tol=args.weld_tol)
    if args.json:
        print(json.dumps(d))
    else:
        say(args, *(_cloud_summary(d) if cloud else _summary(d)))
    if args.output:
        from pathlib import Path

        out = output_dir(args, args.output) / f"{Path(args.mesh).stem}.inspect.json"
        write_json(out, d)
        if not args.json:
            say(args, f"  report written to {out}")
    return 0
