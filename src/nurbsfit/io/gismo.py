"""G+Smo XML input and output (``<xml><Geometry .../><MultiPatch .../></xml>``).

Supported objects: ``BSpline``/``Nurbs`` curves, ``TensorBSpline2/3`` and
``TensorNurbs2/3`` geometries, ``MultiPatch`` with interfaces and boundaries, and the
parametrised point cloud of G+Smo's fitting examples (``Matrix`` id 0: k x N
parameters, ``Matrix`` id 1: d x N points).

Coefficient order: G+Smo stores the control points (and weights) of a tensor-product
spline with the *first* direction running fastest, i.e. coefficient ``k = i_u + n_u
(i_v + n_v i_w)``.  nurbsfit keeps them in C order ``(n_u, n_v[, n_w], 3)``, so a
G+Smo coefficient block is reshaped to ``(n_w, n_v, n_u, 3)`` and its axes reversed.

Sides: G+Smo numbers box sides 1..6 = west, east, south, north, front, back, which are
``u0, u1, v0, v1, w0, w1`` here.  An interface line ``p1 s1 p2 s2 m_0..m_{d-1}
o_0..o_{d-1}`` becomes the ``nurbsfit.spline.MultiPatch`` interface dict
``{"patches": [p1, p2], "sides": [s1, s2], "orientation": [m_0, ...], "flip":
[not o_0, ...]}``: direction ``k`` of the first patch corresponds to direction
``m_k`` of the second, reversed where ``flip[k]`` is true (G+Smo's ``directionMap``
and ``dirOrientation``); patch ids are renumbered to positions in the multipatch.
``<boundary>`` pairs become ``{"patch": a, "side": s}`` dicts.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .._atomic import write_text
from ..errors import InputError
from ..spline.knots import find_spans
from ..spline.tensor import Curve, Surface, Volume
from ._geom import SIDES, PointCloud, as_spline, interfaces_of, is_multipatch, multipatch, patches_of

__all__ = ["read_gismo", "write_gismo", "read_gismo_all"]


# --------------------------------------------------------------------------------------
# reading

def _err(path, msg):
    return InputError(f"G+Smo file '{path}': {msg}")


def _numbers(text, path, what):
    try:
        return np.array((text or "").split(), dtype=np.float64)
    except ValueError as exc:
        raise _err(path, f"{what} holds a value that is not a number ({exc}); "
                         "expected whitespace-separated numbers") from None


def _read_knot_vector(basis, path):
    kv = basis.find("KnotVector")
    if kv is None:
        raise _err(path, f"a <Basis type=\"{basis.get('type')}\"> has no <KnotVector>; "
                         "expected <KnotVector degree=\"p\">knots</KnotVector>")
    if kv.get("degree") is None:
        raise _err(path, "a <KnotVector> has no 'degree' attribute")
    p = int(kv.get("degree"))
    knots = _numbers(kv.text, path, "a <KnotVector>")
    if knots.size < 2 * (p + 1) or np.any(np.diff(knots) < 0):
        raise _err(path, f"a <KnotVector degree=\"{p}\"> with {knots.size} knots is not a "
                         f"non-decreasing vector of at least {2 * (p + 1)} knots")
    return knots, p


def _read_bspline_bases(basis, path):
    """The (knots, degree) list of a BSplineBasis or TensorBSplineBasisN node."""
    btype = basis.get("type", "")
    if btype == "BSplineBasis":
        return [_read_knot_vector(basis, path)]
    if btype.startswith("TensorBSplineBasis"):
        subs = basis.findall("Basis")
        subs = sorted(subs, key=lambda b: int(b.get("index", subs.index(b))))
        out = []
        for b in subs:
            out.extend(_read_bspline_bases(b, path))
        return out
    raise _err(path, f"unsupported basis type '{btype}'; expected BSplineBasis, "
                     "TensorBSplineBasis2/3, NurbsBasis or TensorNurbsBasis2/3")


def _read_basis(basis, path):
    """(knots list, degrees list, weights flat array or None) of a Basis node."""
    btype = basis.get("type", "")
    if btype in ("NurbsBasis",) or btype.startswith("TensorNurbsBasis"):
        inner = basis.find("Basis")
        if inner is None:
            raise _err(path, f"<Basis type=\"{btype}\"> has no inner B-spline <Basis>")
        kp = _read_bspline_bases(inner, path)
        wnode = basis.find("weights")
        if wnode is None:
            raise _err(path, f"<Basis type=\"{btype}\"> has no <weights>")
        weights = _numbers(wnode.text, path, "<weights>")
        return kp, weights
    return _read_bspline_bases(basis, path), None


def _to_c_order(flat, n, dim):
    """G+Smo first-direction-fastest (prod(n), dim) -> C order (n_u, n_v, ..., dim)."""
    d = len(n)
    arr = flat.reshape(tuple(reversed(n)) + ((dim,) if dim else ()))
    axes = tuple(reversed(range(d))) + ((d,) if dim else ())
    return np.ascontiguousarray(arr.transpose(axes))


def _from_c_order(arr, par_dim):
    """C order (n_u, ..., [dim]) -> G+Smo order (prod(n), [dim])."""
    extra = arr.ndim - par_dim
    axes = tuple(reversed(range(par_dim))) + tuple(range(par_dim, arr.ndim))
    out = np.ascontiguousarray(np.transpose(arr, axes))
    return out.reshape((-1,) + arr.shape[par_dim:]) if extra else out.reshape(-1)


_GEOMETRY_TYPES = {"BSpline": (1, False), "Nurbs": (1, True),
                   "TensorBSpline1": (1, False), "TensorBSpline2": (2, False),
                   "TensorBSpline3": (3, False), "TensorNurbs1": (1, True),
                   "TensorNurbs2": (2, True), "TensorNurbs3": (3, True)}


def _insert_once(U, p, Pw, u):
    """Insert ``u`` (``U[p] <= u < U[-p-1]``) once along axis 0 of ``Pw`` (Boehm; The NURBS Book A5.1)."""
    k = int(find_spans(U, p, np.array([u]))[0])
    s = int(np.count_nonzero(U == u))
    Q = np.empty((Pw.shape[0] + 1,) + Pw.shape[1:])
    Q[: k - p + 1] = Pw[: k - p + 1]
    Q[k - s + 1:] = Pw[k - s:]
    for i in range(k - p + 1, k - s + 1):
        a = (u - U[i]) / (U[i + p] - U[i])
        Q[i] = a * Pw[i] + (1.0 - a) * Pw[i - 1]
    return np.insert(U, k + 1, u), Q


def _clamp_left(U, p, Pw):
    a = U[p]
    while np.count_nonzero(U == a) < p:
        U, Pw = _insert_once(U, p, Pw, a)
    f = int(np.argmax(U == a))
    if f == 0:
        return U, Pw
    return np.concatenate([[a], U[f:]]), Pw[f - 1:]


def _clamp(knots, degrees, control_points, weights):
    """The same spline with clamped (open) knot vectors, by knot insertion at the domain ends.

    G+Smo accepts unclamped knot vectors; nurbsfit's splines are clamped.  Inserting the
    end knots until they have multiplicity ``p`` and dropping the outside control points
    leaves the geometry on the domain ``[U[p], U[-p-1]]`` unchanged (The NURBS Book §5.2).

    Returns
    -------
    (knots tuple, control_points, weights or None)
    """
    knots = list(knots)
    w = np.ones(control_points.shape[:-1]) if weights is None else weights
    H = np.concatenate([control_points * w[..., None], w[..., None]], axis=-1)
    changed = False
    for d, (U, p) in enumerate(zip(tuple(knots), degrees)):
        if np.all(U[: p + 1] == U[0]) and np.all(U[-p - 1:] == U[-1]):
            continue
        changed = True
        Hd = np.moveaxis(H, d, 0)
        U, Hd = _clamp_left(np.asarray(U, float), p, Hd)
        Ur, Hr = _clamp_left(-U[::-1], p, Hd[::-1])
        U, Hd = -Ur[::-1], Hr[::-1]
        H = np.moveaxis(np.ascontiguousarray(Hd), 0, d)
        knots[d] = U
    if not changed:
        return tuple(knots), control_points, weights
    w = H[..., -1]
    return tuple(knots), H[..., :-1] / w[..., None], None if weights is None else w


_CLASSES = {1: Curve, 2: Surface, 3: Volume}


def _read_geometry(node, path, gid):
    """The spline of a ``<Geometry>``: rational iff its type is a NURBS one (weights kept, even all 1)."""
    gtype = node.get("type", "")
    if gtype not in _GEOMETRY_TYPES:
        raise _err(path, f"<Geometry type=\"{gtype}\"> (id {node.get('id')}) is not supported; "
                         f"supported types: {', '.join(_GEOMETRY_TYPES)}")
    par_dim, rational = _GEOMETRY_TYPES[gtype]
    basis = node.find("Basis")
    if basis is None:
        raise _err(path, f"<Geometry type=\"{gtype}\"> (id {node.get('id')}) has no <Basis>")
    kp, weights = _read_basis(basis, path)
    if len(kp) != par_dim:
        raise _err(path, f"<Geometry type=\"{gtype}\"> needs {par_dim} knot vectors; found {len(kp)}")
    if rational and weights is None:
        raise _err(path, f"<Geometry type=\"{gtype}\"> needs a NURBS basis with <weights>")
    knots = tuple(k for k, _ in kp)
    degrees = tuple(p for _, p in kp)
    n = tuple(k.size - p - 1 for k, p in kp)
    coefs = node.find("coefs")
    if coefs is None:
        raise _err(path, f"<Geometry type=\"{gtype}\"> (id {node.get('id')}) has no <coefs>")
    flat = _numbers(coefs.text, path, "<coefs>")
    ncoef = int(np.prod(n))
    dim = int(coefs.get("geoDim", flat.size // ncoef if ncoef else 0))
    if dim < 1 or flat.size != ncoef * dim:
        raise _err(path, f"<coefs> of geometry id {node.get('id')} holds {flat.size} numbers; "
                         f"expected {ncoef} control points x geoDim {dim} = {ncoef * dim} "
                         f"(basis sizes {n})")
    cp = _to_c_order(flat.reshape(ncoef, dim), n, dim)
    w = None
    if weights is not None:
        if weights.size != ncoef:
            raise _err(path, f"<weights> of geometry id {node.get('id')} holds {weights.size} "
                             f"values; expected one per control point ({ncoef})")
        if np.any(weights <= 0):
            i = int(np.argmax(weights <= 0))
            raise _err(path, f"weight {i} of geometry id {node.get('id')} is {weights[i]:g}; "
                             "NURBS weights must be positive")
        w = _to_c_order(weights, n, 0)
    knots, cp, w = _clamp(knots, degrees, cp, w)
    try:
        return _CLASSES[par_dim](knots, degrees, cp, w)
    except InputError as exc:
        raise type(exc)(f"G+Smo file '{path}', geometry id {gid}: {exc}") from None


def _ids(node, path):
    ptype = node.get("type", "id_range")
    vals = [int(round(v)) for v in _numbers(node.text, path, "<patches>")]
    if ptype == "id_range":
        if len(vals) != 2:
            raise _err(path, f"<patches type=\"id_range\"> needs 'first last'; found {vals}")
        return list(range(vals[0], vals[1] + 1))
    if ptype == "id_index":
        return vals
    raise _err(path, f"<patches type=\"{ptype}\"> is not supported; expected id_range or id_index")


def _side_name(index, path):
    if not 1 <= index <= 6:
        raise _err(path, f"side index {index} is not a box side; expected 1..6 "
                         "(west, east, south, north, front, back)")
    return SIDES[index - 1]


def _read_multipatch(node, geoms, path):
    par_dim = int(node.get("parDim", 0))
    pnode = node.find("patches")
    if pnode is None:
        raise _err(path, "<MultiPatch> has no <patches>")
    ids = _ids(pnode, path)
    missing = [i for i in ids if i not in geoms]
    if missing:
        raise _err(path, f"<MultiPatch> names patch id {missing[0]}, which is no <Geometry> id in the file")
    position = {gid: k for k, gid in enumerate(ids)}
    patches = [geoms[i] for i in ids]
    if not par_dim:
        par_dim = len(patches[0].degrees)
    if any(len(p.degrees) != par_dim for p in patches):
        raise _err(path, f"<MultiPatch parDim=\"{par_dim}\"> holds patches of another parametric dimension")
    interfaces = []
    inode = node.find("interfaces")
    if inode is not None and (inode.text or "").strip():
        vals = [int(round(v)) for v in _numbers(inode.text, path, "<interfaces>")]
        width = 4 + 2 * par_dim
        if len(vals) % width:
            raise _err(path, f"<interfaces> holds {len(vals)} numbers; expected lines of {width} "
                             f"(patch side patch side, {par_dim} direction-map and "
                             f"{par_dim} orientation flags)")
        for r in range(0, len(vals), width):
            row = vals[r:r + width]
            for gid in (row[0], row[2]):
                if gid not in position:
                    raise _err(path, f"interface {r // width} names patch id {gid}, not in <patches>")
            interfaces.append({
                "patches": [position[row[0]], position[row[2]]],
                "sides": [_side_name(row[1], path), _side_name(row[3], path)],
                "orientation": [int(v) for v in row[4:4 + par_dim]],
                "flip": [not bool(v) for v in row[4 + par_dim:]],
            })
    boundaries = []
    bnode = node.find("boundary")
    if bnode is not None and (bnode.text or "").strip():
        vals = [int(round(v)) for v in _numbers(bnode.text, path, "<boundary>")]
        if len(vals) % 2:
            raise _err(path, "<boundary> must hold 'patch side' pairs")
        for r in range(0, len(vals), 2):
            if vals[r] not in position:
                raise _err(path, f"<boundary> names patch id {vals[r]}, not in <patches>")
            boundaries.append({"patch": position[vals[r]], "side": _side_name(vals[r + 1], path)})
    return patches, interfaces, boundaries


def _parse(path):
    path = Path(path)
    if not path.is_file():
        raise InputError(f"G+Smo file '{path}' does not exist; pass the path of a .xml file")
    try:
        # G+Smo tolerates comments before the XML declaration; so do we
        raw = re.sub(rb"<\?xml[^>]*\?>", b"", path.read_bytes(), count=1)
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        raise _err(path, f"not well-formed XML ({exc})") from None
    if root.tag != "xml":
        raise _err(path, f"the root element is <{root.tag}>; a G+Smo file has the root <xml>")
    return root


def read_gismo_all(path) -> dict:
    """Everything supported in a G+Smo XML file.

    Returns
    -------
    dict with keys ``geometries`` ({id: Curve, Surface or Volume}, file order), ``multipatches``
    (list of (patches, interfaces, boundaries)), ``matrices`` ({id: (rows, cols) array}).
    """
    with _malformed(path):
        return _read_gismo_all(path)


_MALFORMED = (ValueError, TypeError, KeyError, IndexError, AttributeError, OverflowError, ZeroDivisionError)


class _malformed:
    """Turn what a corrupt file makes the parsing code raise into an InputError naming the file."""

    def __init__(self, path):
        self.path = path

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if exc is None or isinstance(exc, InputError) or not isinstance(exc, _MALFORMED):
            return False
        raise _err(self.path, f"malformed content ({type(exc).__name__}: {' '.join(str(exc).split())[:120]}); "
                              "the file is corrupt or not written by G+Smo") from None


def _read_gismo_all(path) -> dict:
    root = _parse(path)
    geoms, mps, mats = {}, [], {}
    for k, node in enumerate(root):
        if node.tag == "Geometry":
            gid = int(node.get("id", k))
            geoms[gid] = _read_geometry(node, path, gid)
        elif node.tag == "Matrix":
            rows, cols = int(node.get("rows", 0)), int(node.get("cols", 0))
            vals = _numbers(node.text, path, "<Matrix>")
            if vals.size != rows * cols:
                raise _err(path, f"<Matrix id=\"{node.get('id')}\"> declares {rows} x {cols} "
                                 f"but holds {vals.size} numbers")
            mats[int(node.get("id", k))] = vals.reshape(rows, cols)  # row by row
    for node in root.findall("MultiPatch"):
        mps.append(_read_multipatch(node, geoms, path))
    return {"geometries": geoms, "multipatches": mps, "matrices": mats}


def read_gismo(path):
    """Read a G+Smo XML file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Curve, Surface or Volume
        for a file with one geometry (rational for the ``Nurbs`` types, even if every
        weight is 1);
    MultiPatch
        for a file with a ``<MultiPatch>`` (its patches, interfaces and boundaries as
        documented in the module docstring) or with several
        geometries of one parametric dimension (no interfaces);
    list
        of the geometries where they differ in parametric dimension;
    PointCloud
        for a file of matrices: id 0 (k x N parameters) and id 1 (d x N points).

    Raises
    ------
    InputError
        For a missing or malformed file, naming the element that is wrong.
    """
    with _malformed(path):
        return _read_gismo(path)


def _read_gismo(path):
    data = read_gismo_all(path)
    geoms, mps, mats = data["geometries"], data["multipatches"], data["matrices"]

    if mps:
        patches, interfaces, boundaries = mps[0]
        return multipatch(patches, interfaces, boundaries)
    if geoms:
        objs = list(geoms.values())
        if len(objs) == 1:
            return objs[0]
        if len({len(g.degrees) for g in objs}) == 1 and len(objs[0].degrees) > 1:
            return multipatch(objs, ())
        return objs
    if mats:
        if 0 in mats and 1 in mats:
            uv, pts = mats[0], mats[1]
        elif len(mats) == 2:
            a, b = (mats[k] for k in sorted(mats))
            uv, pts = (a, b) if a.shape[0] <= b.shape[0] else (b, a)
        else:
            raise _err(path, f"found {len(mats)} <Matrix> elements; a point cloud needs two "
                             "(id 0: parameters, id 1: points)")
        if uv.shape[1] != pts.shape[1]:
            raise _err(path, f"the parameter matrix has {uv.shape[1]} columns but the point "
                             f"matrix {pts.shape[1]}; expected one column per point")
        return PointCloud(uv.T.copy(), pts.T.copy())
    raise _err(path, "holds no <Geometry>, <MultiPatch> or <Matrix> that nurbsfit can read")


# --------------------------------------------------------------------------------------
# writing

def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(values, dtype=np.float64).ravel())


def _geometry_element(sd, gid: int) -> ET.Element:
    d = len(sd.degrees)
    if d not in (1, 2, 3):
        raise InputError(f"G+Smo output supports curves, surfaces and volumes; found a "
                         f"{d}-variate spline")
    rational = sd.rational
    if d == 1:
        gtype, ttype = ("Nurbs", "NurbsBasis") if rational else ("BSpline", None)
    else:
        gtype = f"TensorNurbs{d}" if rational else f"TensorBSpline{d}"
        ttype = f"TensorNurbsBasis{d}" if rational else None
    geom = ET.Element("Geometry", type=gtype, id=str(gid))
    if d == 1:
        bs = ET.Element("Basis", type="BSplineBasis")
        kv = ET.SubElement(bs, "KnotVector", degree=str(int(sd.degrees[0])))
        kv.text = _fmt(sd.knots[0])
    else:
        bs = ET.Element("Basis", type=f"TensorBSplineBasis{d}")
        for i in range(d):
            b = ET.SubElement(bs, "Basis", type="BSplineBasis", index=str(i))
            kv = ET.SubElement(b, "KnotVector", degree=str(int(sd.degrees[i])))
            kv.text = _fmt(sd.knots[i])
    if rational:
        outer = ET.SubElement(geom, "Basis", type=ttype)
        outer.append(bs)
        w = ET.SubElement(outer, "weights")
        w.text = "\n" + "\n".join(_fmt([v]) for v in _from_c_order(np.asarray(sd.weights), d)) + "\n"
    else:
        geom.append(bs)
    cp = np.asarray(sd.control_points, dtype=np.float64)
    coefs = ET.SubElement(geom, "coefs", geoDim=str(cp.shape[-1]))
    rows = _from_c_order(cp, d)
    coefs.text = "\n" + "\n".join(_fmt(r) for r in rows) + "\n"
    return geom


def _side_index(side) -> int:
    if isinstance(side, (int, np.integer)):
        return int(side)
    try:
        return SIDES.index(str(side)) + 1
    except ValueError:
        raise InputError(f"interface side '{side}' is not one of {', '.join(SIDES)}") from None


def _default_orientation(sides, par_dim):
    """Direction map and flips of an interface given only its sides.

    The normal direction of the first side maps to that of the second and runs on
    (``u1`` -> ``u0``) or backwards (``u0`` -> ``u0``); the tangential directions
    map in increasing order without flips.
    """
    na, nb = ("uvw".index(str(x)[0]) for x in sides)
    ta = [d for d in range(par_dim) if d != na]
    tb = [d for d in range(par_dim) if d != nb]
    dmap, flip = [0] * par_dim, [False] * par_dim
    dmap[na], flip[na] = nb, str(sides[0])[1] == str(sides[1])[1]
    for x, y in zip(ta, tb):
        dmap[x] = y
    return dmap, flip


def _interface_row(itf, par_dim):
    if isinstance(itf, dict):
        p = itf.get("patches")
        s = itf.get("sides")
        if p is None or s is None:
            raise InputError(f"an interface needs 'patches' and 'sides'; found keys {sorted(itf)}")
        dmap, flip = _default_orientation(s, par_dim)
        dmap = itf.get("orientation", dmap)
        orient = [not bool(f) for f in itf.get("flip", flip)]
        if len(dmap) != par_dim or len(orient) != par_dim:
            raise InputError(f"interface {itf} needs 'orientation' and 'flip' of length {par_dim}")
    else:
        raise InputError(f"an interface must be a dict with 'patches' and 'sides'; found {type(itf).__name__}")
    return ([int(p[0]), _side_index(s[0]), int(p[1]), _side_index(s[1])]
            + [int(v) for v in dmap] + [int(bool(v)) for v in orient])


def write_gismo(obj, path) -> Path:
    """Write a spline, a multipatch or a :class:`PointCloud` as G+Smo XML (atomically).

    Parameters
    ----------
    obj : curve, surface, volume (B-spline or NURBS), MultiPatch, list of splines, or PointCloud
    path : str or Path

    Notes
    -----
    Numbers are written with ``repr`` (shortest round-trip form), so reading the file
    back reproduces every knot, weight and control point bit for bit.  A multipatch is
    written as its geometries (ids 0..n-1) and a ``<MultiPatch>`` (id n) with its
    interfaces and boundaries (where it has none, every side in no interface).
    """
    root = ET.Element("xml")
    root.append(ET.Comment(" written by nurbsfit "))
    if isinstance(obj, PointCloud):
        for mid, mat in ((0, obj.uv.T), (1, obj.points.T)):
            m = ET.SubElement(root, "Matrix", rows=str(mat.shape[0]), cols=str(mat.shape[1]), id=str(mid))
            m.text = "\n" + "\n".join(_fmt(r) for r in mat) + "\n"
    else:
        patches = [as_spline(p) for p in patches_of(obj)]
        if not patches:
            raise InputError("nothing to write: the multipatch holds no patches")
        for k, sd in enumerate(patches):
            root.append(_geometry_element(sd, k))
        if is_multipatch(obj) or isinstance(obj, (list, tuple)) and len(patches) > 1:
            par_dim = len(patches[0].degrees)
            if any(len(p.degrees) != par_dim for p in patches):
                raise InputError("a G+Smo multipatch needs patches of one parametric dimension; "
                                 f"found {sorted({len(p.degrees) for p in patches})}")
            mp = ET.SubElement(root, "MultiPatch", parDim=str(par_dim), id=str(len(patches)))
            pe = ET.SubElement(mp, "patches", type="id_range")
            pe.text = f"0 {len(patches) - 1}"
            rows = [_interface_row(i, par_dim) for i in interfaces_of(obj)]
            for r in rows:
                for pi in (r[0], r[2]):
                    if not 0 <= pi < len(patches):
                        raise InputError(f"an interface names patch {pi}; the multipatch has "
                                         f"patches 0..{len(patches) - 1}")
            ie = ET.SubElement(mp, "interfaces")
            ie.text = "\n" + "".join(" ".join(map(str, r)) + "\n" for r in rows)
            given = tuple(getattr(obj, "boundaries", ()) or ())
            if given:
                bnd = [(int(b["patch"]), _side_index(b["side"])) for b in given]
            else:
                used = {(r[0], r[1]) for r in rows} | {(r[2], r[3]) for r in rows}
                bnd = [(k, s) for k in range(len(patches)) for s in range(1, 2 * par_dim + 1)
                       if (k, s) not in used]
            be = ET.SubElement(mp, "boundary")
            be.text = "\n" + "".join(f"{k} {s}\n" for k, s in bnd)
    ET.indent(root, space=" ")
    text = '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    return write_text(os.fspath(path), text)
