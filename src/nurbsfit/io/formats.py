"""Writing one result in several interchange formats (``--formats`` of ``surface``/``solid``),
and reading/writing by file suffix (``nurbsfit convert``).

What each format holds:

========  =========================  =========================================  ===============
format    suffix                     holds                                      needs
========  =========================  =========================================  ===============
json      ``.json``                  curves, surfaces, volumes, multipatches    (core)
xml       ``.xml``                   the same, and point clouds (G+Smo XML)     (core)
step      ``.step`` / ``.stp``       surfaces, multipatch surfaces              extra ``cad``
iges      ``.iges`` / ``.igs``       surfaces, multipatch surfaces              extra ``cad``
vtk       ``.vtu`` / ``.vtk``        sampled surfaces, volumes, point clouds    (core, meshio)
                                     (output only)
========  =========================  =========================================  ===============

A volume written as STEP or IGES by :func:`write_formats` gives its six boundary
surfaces (``u0, u1, v0, v1, w0, w1``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..spline.tensor import SIDES
from ._geom import PointCloud, as_spline, multipatch, patches_of

__all__ = ["FORMATS", "write_formats", "read_any", "write_any", "parse_formats", "require_formats", "kind_of",
           "add_formats_argument"]

#: format name -> file suffix written by :func:`write_formats`
FORMATS = {"json": ".json", "xml": ".xml", "step": ".step", "iges": ".iges", "vtk": ".vtu"}
_ALIASES = {"stp": "step", "igs": "iges", "vtu": "vtk", "gismo": "xml", "nurbsfit": "json"}
_SUFFIX = {".json": "json", ".xml": "xml", ".step": "step", ".stp": "step", ".iges": "iges",
           ".igs": "iges", ".vtu": "vtk", ".vtk": "vtk"}
_CAD_NOTE = "STEP/IGES output skipped: install OpenCascade with pip install 'nurbsfit[cad]'"


def parse_formats(formats) -> list[str]:
    """Normalise ``"step,iges"`` / ``["STEP", "xml"]`` to format names; InputError for unknown ones."""
    if formats is None:
        return list(FORMATS)
    items = formats.split(",") if isinstance(formats, str) else list(formats)
    out = []
    for item in items:
        name = str(item).strip().lower().lstrip(".")
        if not name:
            continue
        name = _ALIASES.get(name, name)
        if name == "all":
            out.extend(FORMATS)
            continue
        if name not in FORMATS:
            raise InputError(f"unknown output format '{item}'; choose from "
                             f"{', '.join(FORMATS)} (comma separated, or 'all')")
        out.append(name)
    return list(dict.fromkeys(out))


def require_formats(formats) -> list[str]:
    """:func:`parse_formats`, refusing up front a format named explicitly whose extra is missing.

    ``None`` (the default set) and ``""`` ask for nothing that needs an extra (STEP/IGES are
    then skipped with a note).  Call it before any work, so that the run is refused at once.

    Raises
    ------
    InputError
        An unknown format name.
    MissingDependencyError
        ``step`` or ``iges`` asked for without OpenCascade (extra ``cad``).
    """
    if formats is None or formats == "":
        return [] if formats == "" else list(FORMATS)
    names = parse_formats(formats)
    if {"step", "iges"} & set(names):
        from .cad import _require

        _require("STEP/IGES output")
    return names


def kind_of(obj) -> str:
    """``"curve"``, ``"surface"``, ``"volume"`` or ``"pointcloud"``."""
    if isinstance(obj, PointCloud):
        return "pointcloud"
    pats = patches_of(obj)
    if not pats:
        raise InputError("nothing to write: no patches")
    dims = {len(as_spline(p).degrees) for p in pats}
    if len(dims) != 1:
        raise InputError(f"patches of mixed parametric dimensions {sorted(dims)} cannot be written together")
    return {1: "curve", 2: "surface", 3: "volume"}[dims.pop()]


def _boundary_surfaces(obj):
    faces = []
    for p in patches_of(obj):
        for side in SIDES:
            faces.append(p.boundary(side))
    return multipatch(faces, ())


def _as_single(obj):
    if isinstance(obj, (list, tuple)):
        return obj[0] if len(obj) == 1 else multipatch(list(obj), ())
    return obj


def write_any(obj, path, *, fmt=None, samples=None, boundary=False) -> Path:
    """Write ``obj`` in the format named by ``fmt`` or by the suffix of ``path``.

    Raises
    ------
    InputError
        For a format that cannot hold the object (e.g. a volume as STEP without
        ``boundary=True``, a curve as VTK) or an unknown suffix.
    MissingDependencyError
        For STEP/IGES without OpenCascade.
    """
    path = Path(path)
    fmt = fmt or _SUFFIX.get(path.suffix.lower())
    if fmt is None:
        raise InputError(f"cannot tell the format of '{path}' from its suffix; use one of "
                         f"{', '.join(sorted(_SUFFIX))}")
    obj = _as_single(obj)
    kind = kind_of(obj)
    if fmt == "json":
        if kind == "pointcloud":
            raise InputError(f"'{path}': nurbsfit/1 JSON holds splines, not point clouds; write .xml or .vtu")
        from ..spline.io import write_nurbsfit

        return write_nurbsfit(obj, path)
    if fmt == "xml":
        from .gismo import write_gismo

        return write_gismo(obj, path)
    if fmt in ("step", "iges"):
        if kind == "volume":
            if not boundary:
                raise InputError(f"'{path}': {fmt.upper()} holds surfaces, and the input is a volume; "
                                 "write .xml, .json or .vtu, or ask for its boundary surfaces "
                                 "(nurbsfit convert --boundary)")
            obj = _boundary_surfaces(obj)
        elif kind != "surface":
            raise InputError(f"'{path}': {fmt.upper()} output holds surfaces; the input is a {kind}")
        from .cad import write_iges, write_step

        return (write_step if fmt == "step" else write_iges)(obj, path)
    if fmt == "vtk":
        from . import vtk

        if kind == "surface":
            return vtk.write_surface_vtk(obj, path, **({"samples": samples} if samples else {}))
        if kind == "volume":
            return vtk.write_volume_vtu(obj, path, **({"samples": samples} if samples else {}))
        if kind == "pointcloud":
            pts = obj.points
            cells = [("vertex", np.arange(pts.shape[0]).reshape(-1, 1))]
            return vtk._write(path, vtk._to3(pts), cells, point_data={"uv": obj.uv})
        raise InputError(f"'{path}': VTK output holds surfaces, volumes and point clouds; the input is a {kind}")
    raise InputError(f"unknown format '{fmt}'")  # pragma: no cover


def read_any(path):
    """Read splines from ``.json``, ``.xml``, ``.step/.stp`` or ``.iges/.igs`` (by suffix).

    STEP/IGES files give a single surface or a MultiPatch of their faces.
    """
    path = Path(path)
    fmt = _SUFFIX.get(path.suffix.lower())
    if fmt is None:
        raise InputError(f"cannot tell the format of '{path}' from its suffix; nurbsfit reads "
                         ".json, .xml, .step/.stp and .iges/.igs")
    if not path.is_file():
        raise InputError(f"input file '{path}' does not exist")
    if fmt == "json":
        from ..spline.io import read_nurbsfit

        return read_nurbsfit(path)
    if fmt == "xml":
        from .gismo import read_gismo

        return read_gismo(path)
    if fmt in ("step", "iges"):
        from .cad import read_iges, read_step

        faces = (read_step if fmt == "step" else read_iges)(path)
        return _as_single(faces)
    raise InputError(f"'{path}': VTK files hold sampled geometry (points and cells), not splines, "
                     "so they can be written but not read back; convert from .json, .xml, .step or .iges")


def write_formats(obj, outdir, basename, formats=None, *, samples=None):
    """Write ``obj`` as ``outdir/basename.<suffix>`` in several formats.

    Parameters
    ----------
    obj : surface, volume, MultiPatch (or list of surfaces)
    outdir : str or Path (created if missing)
    basename : str
    formats : None, str ("step,iges,xml,vtk") or list of str
        None: every format whose extra is installed (json, xml, vtk always; step and iges
        with OpenCascade), with a note naming the extra for the others.  Named formats
        that cannot be written raise (MissingDependencyError for a missing extra).

    Returns
    -------
    written : list of Path
    notes : list of str, one line each (skipped formats and why, what a file holds)
    """
    from .cad import have_ocp

    explicit = formats is not None
    names = parse_formats(formats)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    obj = _as_single(obj)
    kind = kind_of(obj)
    written, notes = [], []
    if not explicit and not have_ocp() and {"step", "iges"} & set(names):
        names = [n for n in names if n not in ("step", "iges")]
        notes.append(_CAD_NOTE)
    for name in names:
        path = outdir / f"{basename}{FORMATS[name]}"
        if name in ("step", "iges") and kind != "surface":
            if kind == "volume":
                written.append(write_any(obj, path, fmt=name, boundary=True))
                notes.append(f"{path.name}: {name.upper()} holds surfaces; wrote the six boundary "
                             "surfaces of the volume")
                continue
            if not explicit:
                notes.append(f"{name.upper()} skipped: it holds surfaces, not a {kind}")
                continue
        if name == "json" and kind == "pointcloud" and not explicit:
            continue
        written.append(write_any(obj, path, fmt=name, samples=samples))
    return written, notes


def add_formats_argument(parser) -> None:
    """Add ``--formats`` to a sub-command (``surface``, ``solid``); pass ``args.formats`` on.

    ``args.formats`` is None (every format whose extra is installed) or the string given,
    which :func:`write_formats` parses.
    """
    parser.add_argument(
        "--formats", default=None, metavar="LIST",
        help="comma-separated output formats from " + ", ".join(FORMATS)
             + " (default: every format whose extra is installed; step and iges need "
               "pip install 'nurbsfit[cad]')")
