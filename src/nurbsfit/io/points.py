"""Point clouds as input: :func:`read_points` and the :class:`PointSet` value.

Scanners and other tools deliver points, not triangles.  Two kinds are read:

* **parametrized** clouds, points with a (u, v) each, which go straight to the least-squares
  fit: G+Smo's point-cloud XML (``<Matrix id="0">`` 2 x N parameters, ``<Matrix id="1">`` 3 x N
  points, as read by :func:`nurbsfit.read_gismo`), a table of five columns ``u v x y z``
  (``.csv`` / ``.txt``) and ``.npz`` archives with arrays ``uv`` and ``xyz`` (or ``points``);
* **raw** clouds, points only, which are parametrized first
  (:func:`nurbsfit.param.cloud.parametrize_cloud`): tables of three columns ``x y z``
  (``.csv`` / ``.txt``), ``.xyz`` and ``.pts`` files (the first three columns; the extra
  columns of normals, intensity or colour are ignored; a first line holding only the point
  count, as Leica PTS writes it, is skipped), ``.npz`` with ``points`` / ``xyz`` only, ``.ply``
  files with vertices and no faces, and ``.las`` / ``.laz`` (the extra ``las``, ``laspy``).

A table may start with a header line of column names (any line that is not all numbers is a
header); with names it may hold more columns, ``u v x y z`` are then taken by name.  Columns
are separated by commas, semicolons, tabs or spaces; ``#`` starts a comment.

Every bad file is refused with one line naming the file, what is wrong and where (the line of
a wrong column count, the first rows with NaN or inf, the count that was found), as a
:class:`~nurbsfit.errors.MeshFileError` (the CLI exits with code 2).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MeshFileError, MissingDependencyError

__all__ = ["PointSet", "read_points", "is_point_file", "POINT_EXTENSIONS", "MIN_POINTS"]

#: extensions :func:`read_points` reads (``.ply`` only without faces, see :func:`is_point_file`)
POINT_EXTENSIONS = (".xml", ".csv", ".txt", ".npz", ".xyz", ".pts", ".ply", ".las", ".laz")

#: fewest points a fit can use: a bilinear patch has four control points and the rim
#: search needs a triangle besides
MIN_POINTS = 10


@dataclass(frozen=True, eq=False)
class PointSet:
    """Points read from a file, with their parameters where the file holds them.

    Attributes
    ----------
    points : (n, 3) float64, read-only
    uv : (n, 2) float64, read-only, or None (a raw cloud)
    name : str, the file name
    format : str, ``"gismo-xml"``, ``"csv"``, ``"npz"``, ``"xyz"``, ``"pts"``, ``"ply"`` or ``"las"``
    info : dict, what reading found: ``columns`` (names used), ``ignored_columns``, ``header``
    """

    points: np.ndarray
    uv: np.ndarray | None = None
    name: str = "<points>"
    format: str = "array"
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        p = np.array(self.points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise MeshFileError(f"{self.name}: points must have shape (n, 3), got {p.shape}", parameter="points")
        p.setflags(write=False)
        object.__setattr__(self, "points", p)
        if self.uv is not None:
            u = np.array(self.uv, dtype=np.float64)
            if u.shape != (len(p), 2):
                raise MeshFileError(f"{self.name}: uv must have shape ({len(p)}, 2) (one (u, v) per point), "
                                    f"got {u.shape}", parameter="uv")
            u.setflags(write=False)
            object.__setattr__(self, "uv", u)

    @property
    def n_points(self) -> int:
        return int(len(self.points))

    @property
    def parametrized(self) -> bool:
        """Whether every point has a given (u, v)."""
        return self.uv is not None


def _ply_has_faces(path: Path) -> bool:
    with open(path, "rb") as fh:
        head = fh.read(4096)
    end = head.find(b"end_header")
    header = head[:end if end >= 0 else len(head)].decode("ascii", errors="replace")
    m = re.search(r"element\s+face\s+(\d+)", header)
    return bool(m and int(m.group(1)) > 0)


def is_point_file(path) -> bool:
    """Whether ``path`` names a point cloud (by extension; a ``.ply`` only when it has no faces).

    ``.xml`` counts as a point cloud: a G+Smo XML file holding geometries instead is refused by
    :func:`read_points` with a message saying so.
    """
    p = Path(os.fspath(path))
    ext = p.suffix.lower()
    if ext not in POINT_EXTENSIONS:
        return False
    if ext == ".ply":
        try:
            return p.is_file() and not _ply_has_faces(p)
        except OSError:
            return False
    return True


def _rows_text(rows) -> str:
    rows = [int(r) for r in rows]
    shown = ", ".join(str(r) for r in rows[:5])
    return shown + (f" and {len(rows) - 5} more" if len(rows) > 5 else "")


def _finalise(name, fmt, pts, uv, info) -> PointSet:
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise MeshFileError(f"{name}: expected points with 3 coordinates (x y z), got an array of shape "
                            f"{pts.shape}; write one point per row")
    if len(pts) == 0:
        raise MeshFileError(f"{name}: holds no points; export the point cloud again")
    if len(pts) < MIN_POINTS:
        raise MeshFileError(f"{name}: holds only {len(pts)} points; a surface fit needs at least {MIN_POINTS} "
                            "(a bicubic patch without inner knots needs 16)")
    row_of = info.pop("_rows", None)   # file line (or row) number of each point, for messages
    arrays = [("point", pts)] + ([("parameter", np.asarray(uv, dtype=np.float64))] if uv is not None else [])
    for what, a in arrays:
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
        if bad.size:
            where = "line" if row_of is not None else "row"
            rows = row_of[bad] if row_of is not None else bad
            raise MeshFileError(f"{name}: {bad.size} {what}(s) with NaN or inf at {where} {_rows_text(rows)}; "
                                "remove or repair those rows")
    if np.all(np.ptp(pts, axis=0) == 0):
        raise MeshFileError(f"{name}: all {len(pts)} points coincide; nothing to fit")
    return PointSet(points=pts, uv=uv, name=name, format=fmt, info=info)





def _split(line: str) -> list:
    return [t for t in re.split(r"[,;\s]+", line.strip()) if t]


def _is_number(tok: str) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


def _read_table(path: Path, name: str, ext: str) -> PointSet:
    try:
        text = path.read_bytes().decode("utf-8", errors="strict")
    except UnicodeDecodeError:
        raise MeshFileError(f"{name}: is not a text table (not UTF-8/ASCII); expected columns x y z or "
                            "u v x y z, one point per line") from None
    lines = text.splitlines()
    header = None
    rows, line_no = [], []
    ncol = None
    count_line = None
    for i, raw in enumerate(lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        toks = _split(line)
        if not all(_is_number(t) for t in toks):
            if header is None and not rows and count_line is None:
                header = [t.strip().strip('"').strip("'").lower() for t in toks]
                continue
            raise MeshFileError(f"{name}: line {i} is not numbers ({raw.strip()[:60]!r}); expected "
                                f"{ncol or 'x y z or u v x y z'} numbers per line")
        if ext == ".pts" and not rows and count_line is None and header is None and len(toks) == 1:
            count_line = int(float(toks[0]))   # Leica PTS: the number of points
            continue
        if ncol is None:
            ncol = len(toks)
        elif len(toks) != ncol:
            raise MeshFileError(f"{name}: line {i} has {len(toks)} columns, the lines before it {ncol}; "
                                "every line needs the same columns (x y z, or u v x y z)")
        rows.append(toks)
        line_no.append(i)
    if not rows:
        raise MeshFileError(f"{name}: holds no points (no numeric lines); expected one point per line: "
                            "x y z, or u v x y z")
    try:
        a = np.array(rows, dtype=np.float64)
    except ValueError:  # 'nan'/'inf' parse; anything else was caught above
        raise MeshFileError(f"{name}: holds values that are not numbers") from None
    info = {"_rows": np.asarray(line_no)}
    if count_line is not None and count_line != len(a):
        raise MeshFileError(f"{name}: the first line announces {count_line} points but {len(a)} were read; "
                            "the file is truncated or the count is wrong")
    fmt = {".csv": "csv", ".txt": "csv", ".xyz": "xyz", ".pts": "pts"}[ext]
    if header is not None and len(header) == ncol and {"x", "y", "z"} <= set(header):
        cols = {h: k for k, h in enumerate(header)}
        pts = a[:, [cols["x"], cols["y"], cols["z"]]]
        uv = a[:, [cols["u"], cols["v"]]] if {"u", "v"} <= set(header) else None
        used = ["u", "v", "x", "y", "z"] if uv is not None else ["x", "y", "z"]
        info.update(columns=used, ignored_columns=[h for h in header if h not in used], header=header)
        return _finalise(name, fmt, pts, uv, info)
    if header is not None and len(header) != ncol:
        raise MeshFileError(f"{name}: the header names {len(header)} columns but the lines hold {ncol}; "
                            "fix the header or drop it")
    if fmt in ("xyz", "pts"):
        if ncol < 3:
            raise MeshFileError(f"{name}: line {line_no[0]} has {ncol} columns; a .{fmt} file needs x y z first")
        info.update(columns=["x", "y", "z"], ignored_columns=[f"column {k + 1}" for k in range(3, ncol)],
                    header=header)
        return _finalise(name, fmt, a[:, :3], None, info)
    if ncol == 3:
        info.update(columns=["x", "y", "z"], ignored_columns=[], header=header)
        return _finalise(name, fmt, a, None, info)
    if ncol == 5:
        info.update(columns=["u", "v", "x", "y", "z"], ignored_columns=[], header=header)
        return _finalise(name, fmt, a[:, 2:], a[:, :2], info)
    raise MeshFileError(f"{name}: line {line_no[0]} has {ncol} columns; a table needs 3 (x y z: a raw cloud) "
                        "or 5 (u v x y z: a parametrized cloud), or a header naming the columns x y z (u v)")


def _read_npz(path: Path, name: str) -> PointSet:
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: np.asarray(z[k]) for k in z.files}
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
        raise MeshFileError(f"{name}: cannot be read as .npz ({type(exc).__name__}: "
                            f"{' '.join(str(exc).split())[:100]}); the file is truncated or corrupt") from None
    key = next((k for k in ("points", "xyz", "vertices", "P") if k in arrays), None)
    if key is None:
        raise MeshFileError(f"{name}: holds arrays {sorted(arrays)} but none named 'points' or 'xyz'; "
                            "save the points (n, 3) as 'points' (and their parameters (n, 2) as 'uv')")
    pts = arrays[key]
    if pts.ndim == 2 and pts.shape[0] == 3 and pts.shape[1] != 3:
        pts = pts.T   # stored 3 x n, as G+Smo does
    uv = arrays.get("uv")
    if uv is not None:
        if uv.ndim == 2 and uv.shape[0] == 2 and uv.shape[1] != 2:
            uv = uv.T
        if uv.ndim != 2 or uv.shape[1] != 2 or len(uv) != len(pts):
            raise MeshFileError(f"{name}: 'uv' has shape {uv.shape} but '{key}' {pts.shape}; "
                                "uv needs one (u, v) per point: shape (n, 2)")
        uv = uv.astype(np.float64)
    return _finalise(name, "npz", pts, uv, {"columns": [key] + (["uv"] if uv is not None else [])})


def _read_ply(path: Path, name: str) -> PointSet:
    if _ply_has_faces(path):
        raise MeshFileError(f"{name}: is a PLY mesh with faces, not a point cloud; read it with read_mesh")
    from ..mesh.read import _parse_ply

    v, _ = _parse_ply(path, path.read_bytes(), name)
    return _finalise(name, "ply", v, None, {"columns": ["x", "y", "z"]})


def _read_las(path: Path, name: str) -> PointSet:
    try:
        import laspy
    except ImportError:
        raise MissingDependencyError("laspy", "las", f"reading {name}") from None
    try:
        las = laspy.read(str(path))
    except Exception as exc:  # laspy raises its own kinds for corrupt files
        raise MeshFileError(f"{name}: cannot be read as LAS ({type(exc).__name__}: "
                            f"{' '.join(str(exc).split())[:100]}); the file is truncated or corrupt") from None
    pts = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])
    return _finalise(name, "las", pts, None, {"columns": ["x", "y", "z"]})


def _read_xml(path: Path, name: str) -> PointSet:
    from ._geom import PointCloud
    from .gismo import read_gismo

    obj = read_gismo(path)
    if not isinstance(obj, PointCloud):
        raise MeshFileError(f"{name}: is a G+Smo file of {type(obj).__name__}, not a point cloud (two <Matrix> "
                            "elements: 2 x N parameters and 3 x N points)")
    uv, pts = obj.uv, obj.points
    if uv.shape[1] != 2 or pts.shape[1] != 3:
        raise MeshFileError(f"{name}: the point cloud has {uv.shape[1]} parameters and {pts.shape[1]} "
                            "coordinates per point; a surface fit needs 2 and 3")
    return _finalise(name, "gismo-xml", pts, uv, {"columns": ["u", "v", "x", "y", "z"]})


def read_points(path) -> PointSet:
    """Read a point cloud, with its parameters where the file holds them.

    Parameters
    ----------
    path : str or os.PathLike
        ``.xml`` (G+Smo point cloud), ``.csv`` / ``.txt`` (columns ``x y z`` or ``u v x y z``,
        header optional), ``.npz`` (``points`` or ``xyz``, optional ``uv``), ``.xyz``, ``.pts``,
        ``.ply`` (vertices only), ``.las`` / ``.laz`` (extra ``las``).  See the module docstring.

    Returns
    -------
    PointSet
        ``uv`` is None for a raw cloud; given parameters are returned as stored (not scaled).

    Raises
    ------
    MeshFileError
        Missing, empty or truncated file, an unknown extension, a wrong column count (names the
        line), NaN or inf (names the rows), fewer than :data:`MIN_POINTS` points.
    MissingDependencyError
        ``.las`` / ``.laz`` without ``laspy`` (``pip install nurbsfit[las]``).
    """
    p = Path(os.fspath(path))
    name = str(p)
    ext = p.suffix.lower()
    if ext not in POINT_EXTENSIONS:
        found = f"'{p.suffix}'" if p.suffix else "no extension"
        raise MeshFileError(f"{name}: unknown point-cloud format ({found}); supported extensions are "
                            f"{', '.join(POINT_EXTENSIONS)}")
    if p.is_dir():
        raise MeshFileError(f"{name}: is a folder, not a point-cloud file")
    if not p.exists():
        raise MeshFileError(f"{name}: no such file; check the path")
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise MeshFileError(f"{name}: cannot be read ({exc.strerror or exc})") from None
    if size == 0:
        raise MeshFileError(f"{name}: the file is empty (0 bytes); export the point cloud again")
    try:
        if ext in (".csv", ".txt", ".xyz", ".pts"):
            return _read_table(p, name, ext)
        if ext == ".npz":
            return _read_npz(p, name)
        if ext == ".ply":
            return _read_ply(p, name)
        if ext in (".las", ".laz"):
            return _read_las(p, name)
        return _read_xml(p, name)
    except MeshFileError:
        raise
    except OSError as exc:
        raise MeshFileError(f"{name}: cannot be read ({exc.strerror or exc})") from None
