"""VTK output through meshio: sampled surfaces with their control nets, volumes as
hexahedra with cell data, triangle meshes with per-vertex data.

The format follows the file name: ``.vtu`` (VTK XML unstructured grid) or ``.vtk``
(legacy VTK).  Every file is written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from ..errors import InputError
from ._geom import as_spline, evaluate, patches_of

__all__ = ["write_surface_vtk", "write_volume_vtu", "write_mesh_vtk", "sample_grid"]


def _file_format(path) -> str:
    suffix = Path(path).suffix.lower()
    if suffix not in (".vtk", ".vtu"):
        raise InputError(f"VTK output '{path}' needs the suffix .vtu (XML) or .vtk (legacy); "
                         f"found '{suffix or 'none'}'")
    return "vtu" if suffix == ".vtu" else "vtk"


def _write(path, points, cells, *, point_data=None, cell_data=None) -> Path:
    import meshio

    fmt = _file_format(path)
    if fmt == "vtk":  # legacy VTK vectors have three components
        point_data = {k: (np.column_stack([v, np.zeros((v.shape[0], 3 - v.shape[1]))])
                          if v.ndim == 2 and v.shape[1] < 3 else v) for k, v in (point_data or {}).items()}
    mesh = meshio.Mesh(np.ascontiguousarray(points, dtype=np.float64), cells,
                       point_data=point_data or {}, cell_data=cell_data or {})
    with atomic_path(os.fspath(path)) as tmp:
        if fmt == "vtk":
            meshio.write(tmp, mesh, file_format="vtk", binary=True)
        else:
            meshio.write(tmp, mesh, file_format="vtu")
    return Path(path)


def _per_direction(samples, k, name):
    s = (samples,) * k if np.isscalar(samples) else tuple(samples)
    if len(s) != k or any(int(v) != v or v < 1 for v in s):
        raise InputError(f"{name} must be a positive integer or {k} positive integers; got {samples!r}")
    return tuple(int(v) for v in s)


def sample_grid(knots, degree, per_span: int) -> tuple[np.ndarray, np.ndarray]:
    """Parameters that split every non-empty knot span into ``per_span`` equal parts.

    Returns
    -------
    params : (M,) increasing parameters, knots included
    span_of_cell : (M - 1,) index of the knot span (element) of each parameter interval
    """
    t = np.asarray(knots, dtype=np.float64)
    brk = np.unique(t[degree: t.size - degree])
    pieces = [np.linspace(a, b, per_span + 1)[:-1] for a, b in zip(brk[:-1], brk[1:])]
    params = np.concatenate(pieces + [brk[-1:]])
    span = np.repeat(np.arange(brk.size - 1), per_span)
    return params, span


def _grid_params(sd, samples):
    grids = [sample_grid(t, p, s) for t, p, s in zip(sd.knots, sd.degrees, samples)]
    axes = [g[0] for g in grids]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([m.ravel() for m in mesh]), [a.size for a in axes], [g[1] for g in grids]


def _quad_cells(nu, nv, offset=0):
    idx = np.arange(nu * nv).reshape(nu, nv) + offset
    return np.column_stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(),
                            idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()])


def _net_lines(shape, offset=0):
    idx = np.arange(int(np.prod(shape))).reshape(shape) + offset
    lines = []
    for ax in range(len(shape)):
        a = np.moveaxis(idx, ax, 0)
        lines.append(np.column_stack([a[:-1].ravel(), a[1:].ravel()]))
    return np.concatenate(lines) if lines else np.zeros((0, 2), int)


def write_surface_vtk(surface, path, *, samples=8, control_net=True) -> Path:
    """Write a sampled surface (or every patch of a multipatch) with its control net.

    Parameters
    ----------
    surface : Surface or MultiPatch of surfaces
    path : str or Path ending in ``.vtu`` or ``.vtk``
    samples : int or (int, int)
        Quads per knot span in u and v (knot lines are always sample lines).
    control_net : bool
        Also write the control polygon as line cells.

    Returns
    -------
    Path

    Notes
    -----
    Cell blocks: ``quad`` (the surface), then ``line`` (the control net).  Cell data:
    ``patch`` (patch index), ``part`` (0 surface, 1 control net), ``element`` (knot-span
    index ``i_u * n_el_v + i_v`` within the patch, -1 for the net).  Point data:
    ``uv`` parameters (control points get the Greville abscissae).
    """
    s = _per_direction(samples, 2, "samples")
    points, quads, lines, uv = [], [], [], []
    cq, cl = {"patch": [], "element": []}, {"patch": [], "element": []}
    n = 0
    for k, obj in enumerate(patches_of(surface)):
        sd = as_spline(obj)
        if len(sd.degrees) != 2:
            raise InputError(f"write_surface_vtk needs surfaces; patch {k} has {len(sd.degrees)} parameters")
        prm, (nu, nv), (su, sv) = _grid_params(sd, s)
        pts = evaluate(obj, prm)
        points.append(pts)
        uv.append(prm)
        quads.append(_quad_cells(nu, nv, n))
        nel_v = int(sv.max()) + 1
        cq["patch"].append(np.full((nu - 1) * (nv - 1), k))
        cq["element"].append((su[:, None] * nel_v + sv[None, :]).ravel())
        n += pts.shape[0]
        if control_net:
            cp = np.asarray(sd.control_points, dtype=np.float64)
            points.append(cp.reshape(-1, cp.shape[-1]))
            gu, gv = (_greville(t, p) for t, p in zip(sd.knots, sd.degrees))
            g = np.meshgrid(gu, gv, indexing="ij")
            uv.append(np.column_stack([g[0].ravel(), g[1].ravel()]))
            ln = _net_lines(cp.shape[:-1], n)
            lines.append(ln)
            cl["patch"].append(np.full(ln.shape[0], k))
            cl["element"].append(np.full(ln.shape[0], -1))
            n += cp.shape[0] * cp.shape[1]
    pts = _to3(np.concatenate(points))
    cells = [("quad", np.concatenate(quads))]
    cell_data = {"patch": [np.concatenate(cq["patch"])], "element": [np.concatenate(cq["element"])],
                 "part": [np.zeros(cells[0][1].shape[0], dtype=np.int64)]}
    if control_net:
        cells.append(("line", np.concatenate(lines)))
        cell_data["patch"].append(np.concatenate(cl["patch"]))
        cell_data["element"].append(np.concatenate(cl["element"]))
        cell_data["part"].append(np.ones(cells[1][1].shape[0], dtype=np.int64))
    cell_data = {k: [np.asarray(a, dtype=np.int64) for a in v] for k, v in cell_data.items()}
    return _write(path, pts, cells, point_data={"uv": np.concatenate(uv)}, cell_data=cell_data)


def _greville(t, p):
    t = np.asarray(t, dtype=np.float64)
    n = t.size - p - 1
    if p == 0:
        return 0.5 * (t[:-1] + t[1:])
    return np.array([t[i + 1: i + p + 1].mean() for i in range(n)])


def _to3(pts):
    pts = np.asarray(pts, dtype=np.float64)
    if pts.shape[1] < 3:
        pts = np.column_stack([pts, np.zeros((pts.shape[0], 3 - pts.shape[1]))])
    return pts


def _hex_cells(n0, n1, n2):
    idx = np.arange(n0 * n1 * n2).reshape(n0, n1, n2)
    c = lambda a, b, d: idx[a: n0 - 1 + a, b: n1 - 1 + b, d: n2 - 1 + d].ravel()  # noqa: E731
    # VTK_HEXAHEDRON: bottom face (w low) counter-clockwise, then top face
    return np.column_stack([c(0, 0, 0), c(1, 0, 0), c(1, 1, 0), c(0, 1, 0),
                            c(0, 0, 1), c(1, 0, 1), c(1, 1, 1), c(0, 1, 1)])


def write_volume_vtu(volume, path, *, cell_data=None, samples=2, jacobian=True) -> Path:
    """Write a sampled volume as hexahedra with cell data.

    Parameters
    ----------
    volume : Volume or MultiPatch of volumes
    path : str or Path ending in ``.vtu`` (or ``.vtk``)
    cell_data : dict of name -> array, optional
        Per-element values of shape ``(n_el_u, n_el_v, n_el_w)`` (or flattened, C
        order; knot-span elements of the volume), spread over the hexahedra of each
        element; or one value per hexahedron, shape ``(n_hex,)``.  For a multipatch,
        a list with one such array per patch.
    samples : int or (int, int, int)
        Hexahedra per knot span in u, v and w.
    jacobian : bool
        Add ``det_J`` (Jacobian determinant at each hexahedron's centre) as cell data.

    Returns
    -------
    Path

    Notes
    -----
    Cell data always holds ``patch`` and ``element`` (``(i_u * n_el_v + i_v) * n_el_w
    + i_w``); point data holds the parameters ``uvw``.
    """
    s = _per_direction(samples, 3, "samples")
    pats = patches_of(volume)
    user = dict(cell_data or {})
    points, hexes, uvw, n = [], [], [], 0
    data = {"patch": [], "element": []}
    if jacobian:
        data["det_J"] = []
    for name in user:
        data[name] = []
    for k, obj in enumerate(pats):
        sd = as_spline(obj)
        if len(sd.degrees) != 3:
            raise InputError(f"write_volume_vtu needs volumes; patch {k} has {len(sd.degrees)} parameters")
        prm, (n0, n1, n2), spans = _grid_params(sd, s)
        pts = evaluate(obj, prm)
        hx = _hex_cells(n0, n1, n2)
        points.append(pts)
        uvw.append(prm)
        hexes.append(hx + n)
        n += pts.shape[0]
        nel = tuple(int(sp.max()) + 1 for sp in spans)
        el = ((spans[0][:, None, None] * nel[1] + spans[1][None, :, None]) * nel[2]
              + spans[2][None, None, :]).ravel()
        data["patch"].append(np.full(hx.shape[0], k, dtype=np.int64))
        data["element"].append(el.astype(np.int64))
        if jacobian:
            centres = prm[hx].mean(axis=1)
            data["det_J"].append(_det_j(obj, sd, centres))
        for name, val in user.items():
            v = val[k] if (len(pats) > 1 and isinstance(val, (list, tuple))) else val
            v = np.asarray(v, dtype=np.float64)
            if v.size == int(np.prod(nel)) and v.size != hx.shape[0]:
                v = v.reshape(-1)[el]
            elif v.shape[0] == hx.shape[0] and v.ndim == 1:
                pass
            else:
                raise InputError(
                    f"cell_data['{name}'] has shape {v.shape}; expected per-element values "
                    f"{nel} ({int(np.prod(nel))} values) or one per hexahedron ({hx.shape[0]})")
            data[name].append(v)
    cells = [("hexahedron", np.concatenate(hexes))]
    cd = {name: [np.concatenate(v)] for name, v in data.items()}
    return _write(path, _to3(np.concatenate(points)), cells, point_data={"uvw": np.concatenate(uvw)},
                  cell_data=cd)


def _det_j(obj, sd, params):
    if hasattr(obj, "derivatives"):
        d = np.asarray(obj.derivatives(params, order=1))
        J = np.stack([d[:, 1, 0, 0], d[:, 0, 1, 0], d[:, 0, 0, 1]], axis=-1)
    else:  # finite differences on the record (fallback only)
        h = 1e-6
        cols = []
        for i in range(3):
            e = np.zeros(3)
            e[i] = h
            cols.append((evaluate(sd, params + e) - evaluate(sd, params - e)) / (2 * h))
        J = np.stack(cols, axis=-1)
    return np.linalg.det(J)


def write_mesh_vtk(mesh, path, point_data=None, *, cell_data=None) -> Path:
    """Write a triangle mesh with per-vertex (and per-face) data.

    Parameters
    ----------
    mesh : TriMesh (``vertices (n, 3)``, ``faces (m, 3)``) or a (vertices, faces) pair
    path : str or Path ending in ``.vtk`` or ``.vtu``
    point_data : dict of name -> (n,) or (n, k) array, e.g. ``{"deviation": d}``
    cell_data : dict of name -> (m,) or (m, k) array

    Returns
    -------
    Path
    """
    if hasattr(mesh, "vertices"):
        vertices, faces = mesh.vertices, mesh.faces
    else:
        vertices, faces = mesh
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or f.ndim != 2 or f.shape[1] != 3:
        raise InputError(f"write_mesh_vtk needs vertices (n, 3) and faces (m, 3); "
                         f"found {v.shape} and {f.shape}")
    pd = {}
    for name, val in (point_data or {}).items():
        a = np.asarray(val, dtype=np.float64)
        if a.shape[0] != v.shape[0]:
            raise InputError(f"point_data['{name}'] has {a.shape[0]} values; the mesh has "
                             f"{v.shape[0]} vertices (one value per vertex expected)")
        pd[name] = a
    cd = {}
    for name, val in (cell_data or {}).items():
        a = np.asarray(val, dtype=np.float64)
        if a.shape[0] != f.shape[0]:
            raise InputError(f"cell_data['{name}'] has {a.shape[0]} values; the mesh has "
                             f"{f.shape[0]} faces")
        cd[name] = [a]
    return _write(path, _to3(v), [("triangle", f)], point_data=pd, cell_data=cd)
