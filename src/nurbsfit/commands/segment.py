"""``nurbsfit segment MESH -o OUT``: cut a mesh into disk patches with four corners each.

Writes ``OUT/segments.json`` (a patch label per triangle, the four corners of every patch
as vertex ids of the welded mesh, counter-clockwise seen from outside, the side
neighbours, adjacency and M_conn, and per patch the aspect ratio, the angle distortion of
its shape-preserving map and its vertex count) and ``OUT/segments.png`` (the mesh coloured
by patch from three views, corners marked).  The labels feed ``nurbsfit patches MESH
--labels`` (with the corners); the work is :func:`nurbsfit.segment.segment`.
"""

from __future__ import annotations

__all__ = ["register", "run"]


def register(subparsers):
    p = subparsers.add_parser(
        "segment",
        help="cut a mesh into disk patches with four corners each (cube layout for closed genus-0 meshes)",
        description=(
            "Cut a triangle mesh into disk patches with four corners each, as the poly-NURBS fit "
            "(nurbsfit patches) needs them: a closed genus-0 surface into six patches in a cube "
            "layout. Writes OUT/segments.json (labels per triangle, corners, adjacency, M_conn, per "
            "patch quality) and OUT/segments.png."),
    )
    p.add_argument("mesh", metavar="MESH", help="mesh file (.stl, .obj, .ply, .off)")
    p.add_argument("--patches", type=_patches_arg, default=None, metavar="N|fit|auto",
                   help="number of patches (default: as few as the topology and the map's distortion allow); "
                        "'fit': as nurbsfit surface chooses it (a closed genus-0 mesh keeps the six of the cube "
                        "unless a patch's map squeezes a protrusion: then rings and inset splits until no mean "
                        "area distortion is above 50); 'auto': 'fit' plus rings of four while the worst patch "
                        "aspect ratio is above 4")
    p.add_argument("--labels-txt", action="store_true",
                   help="also write OUT/labels.txt (one label per line, for nurbsfit patches --labels)")
    p.add_argument("--no-png", action="store_true", help="do not draw segments.png")
    from ._common import add_weld_option

    add_weld_option(p)
    from ..cli import add_common_options

    add_common_options(p)
    p.set_defaults(func=run)
    return p


def _patches_arg(text):
    """``--patches``: a whole number, ``fit`` or ``auto``."""
    import argparse

    if text.strip().lower() in ("auto", "fit"):
        return text.strip().lower()
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, 'fit' or 'auto', got {text!r}") from None


def run(args) -> int:
    import time
    from pathlib import Path

    from .. import __version__
    from .._atomic import write_json, write_text
    from ..mesh import orient_faces, read_mesh
    from ..pipeline._common import Pictures
    from ..report import segments_png
    from ..segment import segment
    from ._common import check_memory, output_dir, say

    t0 = time.perf_counter()
    check_memory(args.mesh)
    mesh = read_mesh(args.mesh, weld_tol=args.weld_tol)
    from ..mesh import require_welded

    require_welded(mesh, weld_tol=args.weld_tol)  # an unwelded file: say which --weld-tol joins it
    from ..mesh.repair import clean_scan

    # scanner debris dropped (labels are of the faces kept), missing facets closed (their faces after the file's)
    mesh, fixed, repair_notes = clean_scan(mesh)
    seg = segment(mesh, patches=args.patches, seed=args.seed)
    seconds = time.perf_counter() - t0
    out = output_dir(args, default=f"{Path(args.mesh).stem}_segments")
    d = {"format": "nurbsfit/1", "kind": "segmentation", "input": str(args.mesh),
         "mesh": {"name": mesh.name, "vertices": int(mesh.n_vertices), "faces": int(mesh.n_faces),
                  **fixed,
                  "note": "labels are in face order and corners are vertex ids of the mesh as read "
                          f"(welded with weld tolerance {args.weld_tol:g})"
                          + ("; the specks' faces are left out" if "speck_faces_removed" in fixed else "")
                          + (f"; faces {mesh.n_faces - fixed['pinhole_faces_added']}.. are the triangles that "
                             "close the pinholes" if "pinhole_faces_added" in fixed else "")},
         **seg.as_dict(), "seed": int(args.seed), "seconds": round(seconds, 3), "version": __version__}
    written = [str(write_json(out / "segments.json", d))]
    if args.labels_txt:
        written.append(str(write_text(out / "labels.txt", "\n".join(str(int(v)) for v in seg.labels) + "\n")))
    if not args.no_png:
        om = orient_faces(mesh, outward=True)
        with Pictures() as pictures:
            png = pictures.draw(segments_png, om.vertices, om.faces, seg.labels, seg.corners, out / "segments.png",
                                title=f"{mesh.name}: {seg.n_patches} patches ({seg.method})")
        if png is not None:
            written.append(str(png))
    w = d["worst"]
    say(args,
        f"{mesh.name}: {mesh.n_vertices} vertices, {mesh.n_faces} triangles -> {seg.n_patches} patches "
        f"({seg.method})",
        f"  vertices per patch: {', '.join(str(int(v)) for v in seg.n_vertices)}",
        f"  aspect ratio: worst {w['aspect_ratio']:.3g}; angle distortion (degrees, mean per patch): worst "
        f"{w['angle_distortion_deg']:.3g}",
        *[f"  note: {n}" for n in repair_notes + list(seg.notes)],
        f"  {seconds:.2f} s; wrote {', '.join(written)}")
    return 0
