"""Reading triangle meshes (STL ASCII/binary, OBJ, PLY, OFF) and welding vertices.

Every file is validated here, whatever parsed it: an empty file, a truncated binary
STL, text that is no mesh, NaN/inf coordinates, face indices out of range and an
unknown extension each raise :class:`~nurbsfit.errors.MeshFileError` with a one-line
message that names the file, says what is wrong and how to fix it.

Binary STL stores each triangle with its own three vertices, so vertices are welded:
points closer than ``weld_tol`` times the bounding-box diagonal become one vertex.
Exact duplicate faces (the same three vertices, in any order) are dropped, as are
faces that welding collapses (two equal vertex indices), and vertices no face uses.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MeshFileError, NurbsfitWarning
from ._types import TriMesh

__all__ = ["read_mesh", "MeshReadInfo", "weld_vertices", "clean_faces", "SUPPORTED_EXTENSIONS"]

#: File extensions read_mesh understands (lower case).
SUPPORTED_EXTENSIONS = (".stl", ".obj", ".ply", ".off")


@dataclass(frozen=True)
class MeshReadInfo:
    """What :func:`read_mesh` found and changed while reading a file.

    Attributes
    ----------
    path : str
        The file read.
    format : str
        ``"stl-binary"``, ``"stl-ascii"``, ``"obj"``, ``"ply"`` or ``"off"``.
    raw_vertices, raw_faces : int
        Vertex and triangle counts as stored in the file (polygons fan-triangulated).
    welded_vertices : int
        Vertices merged into another one by welding.
    duplicate_faces : int
        Exact duplicate faces dropped (same vertex set as an earlier face).
    collapsed_faces : int
        Faces dropped because welding made two of their vertices equal.
    unreferenced_vertices : int
        Vertices that no face uses, dropped.
    weld_tol : float
        The relative weld tolerance used; ``weld_distance`` the absolute one.
    weld_distance : float
    """

    path: str
    format: str
    raw_vertices: int
    raw_faces: int
    welded_vertices: int
    duplicate_faces: int
    collapsed_faces: int
    unreferenced_vertices: int
    weld_tol: float
    weld_distance: float

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def read_mesh(path, *, weld_tol: float = 1e-9, return_info: bool = False):
    """Read a triangle mesh file, weld duplicate vertices and drop duplicate faces.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.stl`` (ASCII or binary), ``.obj``, ``.ply`` or ``.off`` file.
    weld_tol : float, keyword-only
        Vertices closer than ``weld_tol * d`` merge, with ``d`` the diagonal of the
        bounding box (``0`` merges only bit-identical positions).
    return_info : bool, keyword-only
        Also return a :class:`MeshReadInfo` with what was found and changed.

    Returns
    -------
    TriMesh
        Vertices (n, 3) float64, faces (m, 3) int64, ``name`` = the file name.
        With ``return_info=True``: ``(mesh, info)``.

    Raises
    ------
    MeshFileError
        Missing, empty, truncated or unreadable file, a file that is no mesh,
        NaN/inf coordinates, face indices out of range, an unknown extension.
    """
    p = Path(os.fspath(path))
    name = str(p)
    if not (np.isfinite(weld_tol) and weld_tol >= 0):
        raise MeshFileError(f"{name}: weld_tol must be a finite number >= 0, got {weld_tol!r}")
    ext = p.suffix.lower()
    if p.is_dir():
        raise MeshFileError(f"{name}: is a folder, not a mesh file; pass a "
                            f"{'/'.join(SUPPORTED_EXTENSIONS)} file")
    if ext not in SUPPORTED_EXTENSIONS:
        found = f"'{p.suffix}'" if p.suffix else "no extension"
        raise MeshFileError(
            f"{name}: unknown mesh format ({found}); supported extensions are "
            f"{', '.join(SUPPORTED_EXTENSIONS)}: convert the file or rename it if the extension is wrong")
    if not p.exists():
        raise MeshFileError(f"{name}: no such file; check the path")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise MeshFileError(f"{name}: cannot be read ({exc.strerror or exc}); check its permissions") from None
    if len(data) == 0:
        raise MeshFileError(f"{name}: the file is empty (0 bytes); export the mesh again")
    if len(data) < 4096 and len(data.strip()) == 0:
        raise MeshFileError(f"{name}: the file is empty (only {len(data)} bytes of whitespace); "
                            "export the mesh again")

    if ext == ".stl":
        vertices, faces, fmt = _parse_stl(data, name)
    elif ext == ".obj":
        vertices, faces = _parse_obj(data, name)
        fmt = "obj"
    elif ext == ".off":
        vertices, faces = _parse_off(data, name)
        fmt = "off"
    else:
        vertices, faces = _parse_ply(p, data, name)
        fmt = "ply"

    _check_arrays(vertices, faces, name, fmt)
    raw_v, raw_f = len(vertices), len(faces)

    from .normalise import bbox_diagonal

    lo, hi = vertices.min(axis=0), vertices.max(axis=0)   # one pass each, shared below
    diag = bbox_diagonal(vertices, bounds=(lo, hi))   # no overflow near 1e308
    dist = weld_tol * diag
    half = float(np.max(hi / 2 - lo / 2))
    index, keep = weld_vertices(vertices, dist, _half=half)
    welded = raw_v - len(keep)
    vertices = vertices[keep]
    faces = index[faces]
    faces, n_collapsed, n_dup = clean_faces(faces)
    if len(faces) == 0:
        raise MeshFileError(
            f"{name}: all {raw_f} triangles collapse to lines or points after welding vertices closer "
            f"than {dist:.3g}; pass a smaller weld_tol (now {weld_tol:g}) or repair the file")
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    n_unref = int(len(vertices) - used.sum())
    if n_unref:
        remap = np.cumsum(used) - 1
        vertices = vertices[used]
        faces = remap[faces]
    _require_extent(vertices, faces, name, half=half)
    mesh = TriMesh._unchecked(_readonly(np.ascontiguousarray(vertices, dtype=np.float64)),
                              _readonly(np.ascontiguousarray(faces, dtype=np.int64)), p.name)
    if not return_info:
        return mesh
    info = MeshReadInfo(path=name, format=fmt, raw_vertices=raw_v, raw_faces=raw_f,
                        welded_vertices=int(welded), duplicate_faces=int(n_dup),
                        collapsed_faces=int(n_collapsed), unreferenced_vertices=n_unref,
                        weld_tol=float(weld_tol), weld_distance=float(dist))
    return mesh, info


# --------------------------------------------------------------------------- welding

def weld_vertices(points: np.ndarray, distance: float = 0.0, *, _half=None) -> tuple[np.ndarray, np.ndarray]:
    """Merge points closer than ``distance``.

    Bit-identical positions are merged by sorting (a lexsort of the bit patterns);
    for ``distance > 0`` the unique positions are then merged by a k-d tree
    (``scipy.spatial.cKDTree.query_pairs``) and connected components, so that
    chains of close points become one vertex.  Each merged vertex keeps the position
    of its first occurrence.

    Parameters
    ----------
    points : (n, 3) float64 array
    distance : float
        Absolute merge distance (>= 0).

    Returns
    -------
    index : (n,) int64 array
        New vertex index of every input point.
    keep : (k,) int64 array
        Input index of each new vertex (``points[keep]`` are the new vertices);
        ``keep`` is increasing, so the first occurrence order is preserved.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64) + 0.0  # -0.0 -> 0.0
    n = len(pts)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    # exact duplicates: sort the coordinate bit patterns (a stable lexsort keeps, within
    # a group of equal points, the input order, so a group's first element is its first
    # occurrence)
    bits = pts.view(np.uint64).reshape(n, 3)
    order = np.lexsort((bits[:, 2], bits[:, 1], bits[:, 0]))
    sb = bits[order]
    new = np.ones(n, dtype=bool)
    new[1:] = np.any(sb[1:] != sb[:-1], axis=1)
    gid = np.cumsum(new) - 1
    first = order[new]
    inverse = np.empty(n, dtype=np.int64)
    inverse[order] = gid
    # relabel unique groups in order of first occurrence
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    group = rank[inverse]
    first = first[order]
    if distance > 0 and len(first) > 1:
        from scipy.sparse import coo_array
        from scipy.sparse.csgraph import connected_components
        from scipy.spatial import cKDTree

        from .normalise import _centre_half, moderate_scale, normalise

        # distances in normalised coordinates where the size is extreme: squared distances of
        # points near 1e300 overflow, near 1e-300 underflow
        q = pts[first]
        half = _centre_half(q)[1] if _half is None else _half   # the distinct points span the same box
        if moderate_scale(half):
            pairs = cKDTree(q).query_pairs(r=distance, output_type="ndarray")
        else:
            q, _, scale = normalise(q)   # distinct points: scale > 0
            pairs = cKDTree(q).query_pairs(r=distance / scale, output_type="ndarray")
        if len(pairs):
            k = len(first)
            graph = coo_array((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(k, k))
            _, comp = connected_components(graph, directed=False)
            # components numbered by their smallest member -> order of first occurrence kept
            cfirst = np.full(comp.max() + 1, k, dtype=np.int64)
            np.minimum.at(cfirst, comp, np.arange(k))
            corder = np.argsort(cfirst, kind="stable")
            crank = np.empty_like(corder)
            crank[corder] = np.arange(len(corder))
            group = crank[comp][group]
            first = first[cfirst[corder]]
    return group.astype(np.int64, copy=False), first.astype(np.int64, copy=False)


def clean_faces(faces: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Drop collapsed faces (repeated vertex index) and exact duplicate faces.

    Two faces are duplicates when they use the same three vertices in any order;
    the first one is kept.

    Parameters
    ----------
    faces : (m, 3) int64 array

    Returns
    -------
    faces : (m', 3) int64 array
        The remaining faces, in their original order.
    n_collapsed, n_duplicate : int
    """
    f = np.asarray(faces, dtype=np.int64)
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    n_collapsed = int(len(f) - ok.sum())
    f = f[ok]
    if len(f) == 0:
        return f.reshape(0, 3), n_collapsed, 0
    key = np.sort(f, axis=1)
    n = int(key.max()) + 1
    if n < 2**21:  # one int64 key per face
        _, first = np.unique((key[:, 0] * n + key[:, 1]) * n + key[:, 2], return_index=True)
    else:
        rows = np.ascontiguousarray(key).view(np.dtype((np.void, key.dtype.itemsize * 3))).ravel()
        _, first = np.unique(rows, return_index=True)
    n_dup = len(f) - len(first)
    if n_dup:
        f = f[np.sort(first)]
    return f, n_collapsed, int(n_dup)


# --------------------------------------------------------------------------- checks

def _require_extent(vertices: np.ndarray, faces: np.ndarray, name: str, *, half=None) -> None:
    """Refuse a mesh whose triangles all have zero area (it collapsed to a point or a line).

    ``vertices`` are all used by ``faces``; ``half``: the largest half-side of their bounding box
    (or of a box holding them), if known.
    """
    from .normalise import _centre_half, moderate_scale, normalise

    if half is None:
        _, half = _centre_half(vertices)
    if not half > 0:
        raise MeshFileError(f"{name}: all {len(vertices)} vertices coincide at {vertices[0].tolist()} after "
                            "welding: the mesh collapses to a point; pass a real surface (or a smaller weld_tol)")
    x = vertices if moderate_scale(half) else normalise(vertices)[0]   # no overflow at 1e300, no underflow at 1e-300

    def any_area(f):
        p0, p1, p2 = x[f[:, 0]], x[f[:, 1]], x[f[:, 2]]
        a, b = p1 - p0, p2 - p0
        cr = np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                       a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)
        return bool(np.any(np.abs(cr).max(axis=1) > 1e-13 * np.maximum((a * a).sum(1), (b * b).sum(1))))

    if any_area(faces[:64]) or any_area(faces[64:]):   # the first few faces settle real meshes
        return
    if not (vertices.max(axis=0) != vertices.min(axis=0)).any():
        raise MeshFileError(f"{name}: all {len(vertices)} vertices coincide at {vertices[0].tolist()} after "
                            "welding: the mesh collapses to a point; pass a real surface (or a smaller weld_tol)")
    raise MeshFileError(f"{name}: all {len(faces)} triangles have zero area: the mesh collapses to a "
                        "line (its vertices are collinear); pass a real surface")


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _check_arrays(vertices: np.ndarray, faces: np.ndarray, name: str, fmt: str) -> None:
    """Validate parsed arrays; raise MeshFileError naming the first bad entry."""
    if len(vertices) == 0:
        raise MeshFileError(f"{name}: the file contains no vertices; it is no mesh or the export failed")
    if len(faces) == 0:
        raise MeshFileError(f"{name}: the file contains {len(vertices)} vertices but no faces; "
                            "export the triangles (a point cloud is no mesh)")
    bad = ~np.isfinite(vertices)
    if bad.any():
        i = int(np.argwhere(bad)[0, 0])
        what = "triangle %d, corner %d" % divmod(i, 3) if fmt == "stl-binary" or fmt == "stl-ascii" else f"vertex {i}"
        n_bad = int(bad.any(axis=1).sum())
        raise MeshFileError(
            f"{name}: {what} has a NaN or infinite coordinate ({vertices[i].tolist()}), "
            f"{n_bad} such point(s) in all; repair or re-export the mesh")
    if faces.min() < 0 or faces.max() >= len(vertices):
        fi = int(np.argwhere((faces < 0) | (faces >= len(vertices)))[0, 0])
        base = 1 if fmt == "obj" else 0
        shown = (faces[fi] + base).tolist()
        raise MeshFileError(
            f"{name}: face {fi + base} refers to vertex {shown}, but the file has only {len(vertices)} "
            f"vertices (valid indices {base}..{len(vertices) - 1 + base}); fix the face list or re-export")


# --------------------------------------------------------------------------- STL

_STL_DTYPE = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def _looks_like_text(data: bytes) -> bool:
    sample = data[:4096]
    if b"\x00" in sample:
        return False
    try:
        sample.decode("ascii")
    except UnicodeDecodeError:
        return False
    return True


def _parse_stl(data: bytes, name: str):
    size = len(data)
    head = data.lstrip()[:5].lower()
    count = int(np.frombuffer(data, "<u4", count=1, offset=80)[0]) if size >= 84 else -1
    expected = 84 + 50 * count if count >= 0 else -1
    if count > 0 and size == expected:
        return _parse_stl_binary(data, count, name), np.arange(3 * count, dtype=np.int64).reshape(-1, 3), "stl-binary"
    if head == b"solid" and _looks_like_text(data):
        v = _parse_stl_ascii(data, name)
        return v, np.arange(len(v), dtype=np.int64).reshape(-1, 3), "stl-ascii"
    if _looks_like_text(data):
        raise MeshFileError(
            f"{name}: text file that is no ASCII STL (expected 'solid', then 'facet normal ... "
            f"outer loop vertex x y z ...' blocks); pass a real STL file")
    if size < 84:
        raise MeshFileError(
            f"{name}: truncated binary STL: {size} bytes, shorter than the 84-byte header and "
            f"triangle count; re-export or copy the file again")
    if count == 0:
        raise MeshFileError(f"{name}: binary STL with 0 triangles; export the mesh again")
    if size < expected:
        have = (size - 84) // 50
        raise MeshFileError(
            f"{name}: truncated binary STL: the header announces {count} triangles ({expected} bytes) "
            f"but the file has {size} bytes ({have} complete triangles); re-export or copy the file again")
    warnings.warn(f"{name}: binary STL has {size - expected} bytes after its {count} triangles; "
                  "they are ignored", NurbsfitWarning, stacklevel=3)
    v = _parse_stl_binary(data, count, name)
    return v, np.arange(3 * count, dtype=np.int64).reshape(-1, 3), "stl-binary"


def _parse_stl_binary(data: bytes, count: int, name: str) -> np.ndarray:
    tri = np.frombuffer(data, dtype=_STL_DTYPE, count=count, offset=84)
    return tri["v"].reshape(-1, 3).astype(np.float64)


_VERTEX_RE = re.compile(rb"vertex\s+(\S+)\s+(\S+)\s+(\S+)", re.IGNORECASE)


def _parse_stl_ascii(data: bytes, name: str) -> np.ndarray:
    low = data.lower()
    n_facet = low.count(b"facet normal")
    n_loop = low.count(b"endloop")
    found = _VERTEX_RE.findall(data)
    if n_facet == 0 or not found:
        raise MeshFileError(
            f"{name}: starts with 'solid' but contains no 'facet normal ... vertex x y z' blocks; "
            f"it is no ASCII STL (or an empty one): export the mesh again")
    if len(found) != 3 * n_facet or n_loop != n_facet:
        raise MeshFileError(
            f"{name}: ASCII STL with {n_facet} facets but {len(found)} vertex lines and {n_loop} "
            f"'endloop' lines (expected 3 vertices per facet); the file is truncated or not "
            f"triangulated: re-export it")
    try:
        v = np.array(found, dtype=np.float64)
    except ValueError:
        arr = np.array(found)
        for i, row in enumerate(arr):
            try:
                [float(x) for x in row]
            except ValueError:
                t, c = divmod(i, 3)
                raise MeshFileError(
                    f"{name}: facet {t}, vertex {c}: '{b' '.join(row).decode(errors='replace')}' is not "
                    f"three numbers; repair or re-export the file") from None
        raise  # pragma: no cover
    return v


# --------------------------------------------------------------------------- OBJ

def _parse_obj(data: bytes, name: str):
    text = data.decode("utf-8", errors="replace")
    verts: list[str] = []
    faces: list[list[int]] = []
    n_v_seen = 0
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s[0] == "#":
            continue
        if s.startswith("v ") or s.startswith("v\t"):
            parts = s.split()
            if len(parts) < 4:
                raise MeshFileError(f"{name}: line {lineno}: vertex '{s[:60]}' has fewer than 3 coordinates; "
                                    "repair the file")
            verts.append(" ".join(parts[1:4]))
            n_v_seen += 1
        elif s.startswith("f ") or s.startswith("f\t"):
            parts = s.split()[1:]
            if len(parts) < 3:
                raise MeshFileError(f"{name}: line {lineno}: face '{s[:60]}' has fewer than 3 vertices; "
                                    "repair the file")
            try:
                idx = [int(tok.split("/", 1)[0]) for tok in parts]
            except ValueError:
                raise MeshFileError(f"{name}: line {lineno}: face '{s[:60]}' has an index that is no "
                                    "integer; repair the file") from None
            if 0 in idx:
                raise MeshFileError(f"{name}: line {lineno}: face '{s[:60]}' uses vertex index 0, but OBJ "
                                    "indices start at 1; fix the face list (add 1 to every index)")
            # OBJ indices are 1-based; negative ones count back from the last vertex read
            idx = [i - 1 if i > 0 else n_v_seen + i for i in idx]
            for k in range(1, len(idx) - 1):
                faces.append([idx[0], idx[k], idx[k + 1]])
    if not verts and not faces:
        kind = "text" if _looks_like_text(data) else "binary data"
        raise MeshFileError(f"{name}: {kind} without 'v x y z' or 'f i j k' lines: it is no OBJ mesh; "
                            "pass a real OBJ file")
    try:
        v = np.array(" ".join(verts).split(), dtype=np.float64).reshape(-1, 3)
    except ValueError:
        for i, row in enumerate(verts):
            try:
                [float(x) for x in row.split()]
            except ValueError:
                raise MeshFileError(f"{name}: vertex {i + 1} '{row}' is not three numbers; "
                                    "repair the file") from None
        raise  # pragma: no cover
    f = np.array(faces, dtype=np.int64).reshape(-1, 3)
    return v, f


# --------------------------------------------------------------------------- OFF

def _parse_off(data: bytes, name: str):
    text = data.decode("utf-8", errors="replace")
    lines = []
    for line in text.splitlines():
        s = line.split("#", 1)[0].strip()
        if s:
            lines.append(s)
    if not lines:
        raise MeshFileError(f"{name}: contains only comments; it is no OFF mesh")
    first = lines[0].split()
    keyword = first[0].upper()
    if not keyword.endswith("OFF"):
        raise MeshFileError(f"{name}: does not start with the keyword 'OFF' (found '{lines[0][:40]}'); "
                            "it is no OFF mesh: pass a real OFF file")
    if keyword not in ("OFF", "COFF", "NOFF", "CNOFF"):
        raise MeshFileError(f"{name}: OFF variant '{first[0]}' is not supported (only OFF, COFF, NOFF); "
                            "convert it to plain OFF")
    rest = first[1:]
    pos = 1
    if not rest:
        if len(lines) < 2:
            raise MeshFileError(f"{name}: OFF header without the 'nV nF nE' counts line; the file is truncated")
        rest = lines[1].split()
        pos = 2
    try:
        nv, nf = int(rest[0]), int(rest[1])
    except (ValueError, IndexError):
        raise MeshFileError(f"{name}: OFF counts line '{' '.join(rest)[:40]}' is not 'nV nF nE'; "
                            "repair the header") from None
    if nv < 0 or nf < 0:
        raise MeshFileError(f"{name}: OFF header gives negative counts ({nv} vertices, {nf} faces); "
                            "repair the header")
    if len(lines) < pos + nv + nf:
        raise MeshFileError(
            f"{name}: OFF header announces {nv} vertices and {nf} faces but the file has only "
            f"{len(lines) - pos} data lines; the file is truncated: export it again")
    vlines = lines[pos:pos + nv]
    try:
        v = np.array([ln.split()[:3] for ln in vlines], dtype=np.float64).reshape(nv, 3)
    except ValueError:
        for i, ln in enumerate(vlines):
            try:
                xyz = [float(x) for x in ln.split()[:3]]
                if len(xyz) != 3:
                    raise ValueError
            except ValueError:
                raise MeshFileError(f"{name}: vertex {i} '{ln[:60]}' is not three numbers; "
                                    "repair the file") from None
        raise  # pragma: no cover
    faces: list[list[int]] = []
    for j, ln in enumerate(lines[pos + nv:pos + nv + nf]):
        parts = ln.split()
        try:
            k = int(parts[0])
            idx = [int(x) for x in parts[1:1 + k]]
        except ValueError:
            raise MeshFileError(f"{name}: face {j} '{ln[:60]}' is not 'k i1 ... ik' integers; "
                                "repair the file") from None
        if k < 3 or len(idx) != k:
            raise MeshFileError(f"{name}: face {j} '{ln[:60]}' does not list k >= 3 vertex indices; "
                                "repair the file")
        for a in range(1, k - 1):
            faces.append([idx[0], idx[a], idx[a + 1]])
    return v, np.array(faces, dtype=np.int64).reshape(-1, 3)


# --------------------------------------------------------------------------- PLY

def _parse_ply(path: Path, data: bytes, name: str):
    if not data.startswith(b"ply"):
        raise MeshFileError(f"{name}: does not start with the keyword 'ply'; it is no PLY mesh: "
                            "pass a real PLY file")
    end = data.find(b"end_header")
    if end < 0:
        raise MeshFileError(f"{name}: PLY header has no 'end_header' line; the file is truncated or "
                            "no PLY mesh")
    header = data[:end].decode("ascii", errors="replace")
    counts = dict(re.findall(r"element\s+(\w+)\s+(\d+)", header))
    nv, nf = int(counts.get("vertex", 0)), int(counts.get("face", 0))
    if "format ascii" in header:
        n_lines = sum(1 for ln in data[end:].splitlines()[1:] if ln.strip())
        if n_lines < nv + nf:
            raise MeshFileError(
                f"{name}: PLY header announces {nv} vertices and {nf} faces but the file has only "
                f"{n_lines} data lines; the file is truncated: export it again")
    import io as _io

    import trimesh

    try:
        loaded = trimesh.load(_io.BytesIO(data), file_type="ply", process=False, maintain_order=True)
    except Exception as exc:  # trimesh raises many kinds; all mean an unreadable file
        raise MeshFileError(f"{name}: PLY file cannot be parsed ({type(exc).__name__}: "
                            f"{' '.join(str(exc).split())[:120]}); the file is truncated or corrupt: "
                            "export it again") from None
    v = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    f = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    if f.size == 0:
        f = f.reshape(0, 3)
    if len(v) != nv or (nf and len(f) < nf):
        raise MeshFileError(
            f"{name}: PLY header announces {nv} vertices and {nf} faces but {len(v)} vertices and "
            f"{len(f)} triangles could be read; the file is truncated or corrupt: export it again")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshFileError(f"{name}: PLY faces are not triangles or polygons; export a triangle mesh")
    return v, f
