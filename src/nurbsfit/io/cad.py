"""STEP and IGES through OpenCascade (``cadquery-ocp-novtk``, extra ``cad``).

Output: every surface becomes one ``Geom_BSplineSurface`` (rational where the surface
has weights), so STEP files hold ``B_SPLINE_SURFACE_WITH_KNOTS`` (with
``RATIONAL_B_SPLINE_SURFACE`` for NURBS) inside an advanced face, and IGES files
hold entity 128 (rational B-spline surface).  A multipatch becomes a compound of
faces (STEP) or one entity 128 per patch (IGES).

Closed shells (issue 12): :func:`write_step_solid` sews the faces of a closed poly-NURBS
(``BRepBuilderAPI_Sewing``: shared edges found by geometry within a tolerance, so the
file holds one edge per seam and the faces reference it), makes a shell and a solid
(``BRepBuilderAPI_MakeSolid``, oriented outward by ``ShapeFix_Solid``), checks it with
``BRepCheck_Analyzer`` and writes that one B-rep; :func:`check_step_solid` reads a file
back and reports validity, closedness and the enclosed volume (``BRepGProp``).

Input: every face of the file whose surface is a B-spline surface is returned as a
``Surface`` (restricted to the face's parameter bounds);
other analytic faces (planes, cylinders, spheres, ...) are converted to B-spline
surfaces by OpenCascade over the face's bounds; periodic surfaces are made
non-periodic and clamped.  Trimming curves are not kept: a trimmed face gives the
untrimmed patch over the bounding box of its trimmed parameter domain.  A reversed face has its u direction reversed so
that the normal ``S_u x S_v`` points the way the face does.

OCP 7.x and 8.x differ in their array classes (``TColgp_Array2OfPnt`` vs
``OCP.collections.Array2_gp_Pnt``) and enum locations; both are detected at run time.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from ..errors import InputError, MissingDependencyError
from ..spline.tensor import Surface
from ._geom import as_spline, multipatch, patches_of

__all__ = ["write_step", "write_iges", "read_step", "read_iges", "have_ocp",
           "to_occ_surface", "from_occ_surface", "sew_solid", "write_step_solid", "check_step_solid"]

_PACKAGE, _EXTRA = "cadquery-ocp-novtk", "cad"


def _require(what: str):
    """Import OCP or raise the missing-dependency error naming the extra."""
    try:
        import OCP  # noqa: F401
        from OCP.Geom import Geom_BSplineSurface  # noqa: F401
    except ImportError:
        raise MissingDependencyError(_PACKAGE, _EXTRA, what) from None
    _quiet()


def preload() -> None:
    """Import OpenCascade's libraries now, if installed (~1.5 s); for a background thread (``nurbsfit._idle``).

    Done while the search's workers compute, the STEP/IGES child forked afterwards finds them loaded.
    Nothing is written or set.
    """
    try:
        import OCP  # noqa: F401
        from OCP.Geom import Geom_BSplineSurface  # noqa: F401
    except ImportError:
        pass


def have_ocp() -> bool:
    """Whether OpenCascade (OCP) can be imported."""
    try:
        _require("")
    except MissingDependencyError:
        return False
    return True


def _arrays():
    """(Array2 of gp_Pnt, Array2 of double, Array1 of double, Array1 of int) classes."""
    try:  # OCP 8.x
        from OCP.collections import Array1_double, Array1_int, Array2_double, Array2_gp_Pnt
        return Array2_gp_Pnt, Array2_double, Array1_double, Array1_int
    except ImportError:  # OCP 7.x
        from OCP.TColgp import TColgp_Array2OfPnt
        from OCP.TColStd import TColStd_Array1OfInteger, TColStd_Array1OfReal, TColStd_Array2OfReal
        return TColgp_Array2OfPnt, TColStd_Array2OfReal, TColStd_Array1OfReal, TColStd_Array1OfInteger


def _enum(module, enum_name, member):
    """An enum member, at module level (OCP 7.x) or inside its enum class."""
    if hasattr(module, member):
        return getattr(module, member)
    return getattr(getattr(module, enum_name), member)


def _s(owner, name):
    """A static method ``Name_s`` (OCP's suffix for statics), else the plain ``Name``
    (namespace functions such as ``TopoDS.Face`` in OCP 8.x)."""
    fn = getattr(owner, name + "_s", None)
    return fn if fn is not None else getattr(owner, name)


def _quiet():
    """Keep OpenCascade's translators from printing progress to stdout."""
    try:
        from OCP.Message import Message, Message_Gravity
    except ImportError:  # pragma: no cover
        return
    fail = getattr(Message_Gravity, "Message_Fail", None)
    if fail is None:  # pragma: no cover
        from OCP.Message import Message_Fail as fail
    try:
        printers = _s(Message, "DefaultMessenger")().Printers()
        for printer in printers:
            printer.SetTraceLevel(fail)
    except Exception:  # pragma: no cover - cosmetic only
        pass


# --------------------------------------------------------------------------------------
# conversion to and from Geom_BSplineSurface

def _distinct(knots):
    vals, counts = np.unique(np.asarray(knots, dtype=np.float64), return_counts=True)
    return vals, counts


def to_occ_surface(surface):
    """A ``Geom_BSplineSurface`` with the knots, degrees, control points and weights of ``surface``.

    Parameters
    ----------
    surface : Surface (control points (nu, nv, 3))
    """
    _require("STEP/IGES output")
    from OCP.Geom import Geom_BSplineSurface
    from OCP.gp import gp_Pnt

    sd = as_spline(surface)
    if len(sd.degrees) != 2:
        raise InputError(f"STEP/IGES output holds surfaces; found a {len(sd.degrees)}-variate spline "
                         "(write volumes as G+Smo XML, JSON or VTU)")
    cp = np.asarray(sd.control_points, dtype=np.float64)
    if cp.shape[-1] != 3:
        if cp.shape[-1] > 3:
            raise InputError(f"STEP/IGES surfaces live in 3-D; found control points of dimension {cp.shape[-1]}")
        cp = np.concatenate([cp, np.zeros(cp.shape[:-1] + (3 - cp.shape[-1],))], axis=-1)
    A2P, A2R, A1R, A1I = _arrays()
    nu, nv = cp.shape[:2]
    poles = A2P(1, nu, 1, nv)
    for i in range(nu):
        for j in range(nv):
            x, y, z = cp[i, j]
            poles.SetValue(i + 1, j + 1, gp_Pnt(float(x), float(y), float(z)))
    arrs = []
    for t in sd.knots:
        vals, mults = _distinct(t)
        ak, am = A1R(1, vals.size), A1I(1, vals.size)
        for k, (v, m) in enumerate(zip(vals, mults)):
            ak.SetValue(k + 1, float(v))
            am.SetValue(k + 1, int(m))
        arrs.append((ak, am))
    (uk, um), (vk, vm) = arrs
    p, q = (int(d) for d in sd.degrees)
    if sd.rational:
        w = A2R(1, nu, 1, nv)
        for i in range(nu):
            for j in range(nv):
                w.SetValue(i + 1, j + 1, float(sd.weights[i, j]))
        return Geom_BSplineSurface(poles, w, uk, vk, um, vm, p, q, False, False)
    return Geom_BSplineSurface(poles, uk, vk, um, vm, p, q, False, False)


def from_occ_surface(bs, *, rational=None) -> Surface:
    """The :class:`~nurbsfit.spline.Surface` of a ``Geom_BSplineSurface`` (periodic ones made non-periodic).

    ``rational=None`` follows OpenCascade's ``IsURational() or IsVRational()`` (which is false
    when all weights are equal, so STEP/IGES keep no constant weights).
    """
    if bs.IsUPeriodic() or bs.IsVPeriodic():
        bs = _downcast_bspline(bs.Copy())
        if bs.IsUPeriodic():
            bs.SetUNotPeriodic()
        if bs.IsVPeriodic():
            bs.SetVNotPeriodic()
    if not _clamped(bs):
        # unclamped (e.g. a periodic surface made non-periodic): cut at the end knots,
        # which gives end knots of full multiplicity and the same geometry
        bs = _downcast_bspline(bs.Copy())
        bs.Segment(*bs.Bounds())
        if not _clamped(bs):
            raise InputError("OpenCascade returned a B-spline surface with unclamped knots "
                             "that could not be clamped")
    nu, nv = bs.NbUPoles(), bs.NbVPoles()
    cp = np.empty((nu, nv, 3))
    w = np.empty((nu, nv))
    for i in range(nu):
        for j in range(nv):
            pt = bs.Pole(i + 1, j + 1)
            cp[i, j] = (pt.X(), pt.Y(), pt.Z())
            w[i, j] = bs.Weight(i + 1, j + 1)
    knots = []
    for nk, kf, mf in ((bs.NbUKnots(), bs.UKnot, bs.UMultiplicity),
                       (bs.NbVKnots(), bs.VKnot, bs.VMultiplicity)):
        knots.append(np.repeat([kf(k + 1) for k in range(nk)], [mf(k + 1) for k in range(nk)]).astype(np.float64))
    if rational is None:
        rational = bool(bs.IsURational() or bs.IsVRational())
    return Surface(tuple(knots), (bs.UDegree(), bs.VDegree()), cp, w if rational else None)


def _clamped(bs) -> bool:
    p, q = bs.UDegree(), bs.VDegree()
    return (bs.UMultiplicity(1) == p + 1 and bs.UMultiplicity(bs.NbUKnots()) == p + 1
            and bs.VMultiplicity(1) == q + 1 and bs.VMultiplicity(bs.NbVKnots()) == q + 1)


def _downcast_bspline(surf):
    """A Geom_Surface handle as Geom_BSplineSurface, or None for another surface type."""
    from OCP import GeomAbs
    from OCP.Geom import Geom_BSplineSurface
    from OCP.GeomAdaptor import GeomAdaptor_Surface

    if isinstance(surf, Geom_BSplineSurface):
        return surf
    bspline = _enum(GeomAbs, "GeomAbs_SurfaceType", "GeomAbs_BSplineSurface")
    adaptor = GeomAdaptor_Surface(surf)
    return adaptor.BSpline() if adaptor.GetType() == bspline else None


# --------------------------------------------------------------------------------------
# writing

def _faces(obj):
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace

    faces = []
    for k, patch in enumerate(patches_of(obj)):
        surf = to_occ_surface(patch)
        mk = BRepBuilderAPI_MakeFace(surf, 1e-9)
        if not mk.IsDone():
            raise InputError(f"OpenCascade could not make a face of patch {k}")
        faces.append(mk.Face())
    return faces


def _compound(faces):
    from OCP.BRep import BRep_Builder
    from OCP.TopoDS import TopoDS_Compound

    if len(faces) == 1:
        return faces[0]
    comp = TopoDS_Compound()
    b = BRep_Builder()
    b.MakeCompound(comp)
    for f in faces:
        b.Add(comp, f)
    return comp


def _check_written(path, status, what):
    from OCP import IFSelect

    done = _enum(IFSelect, "IFSelect_ReturnStatus", "IFSelect_RetDone")
    if status not in (True, done) or not Path(path).is_file():
        raise InputError(f"OpenCascade failed to write the {what} file '{path}' (status {status})")


def write_step(obj, path, *, schema="AP214") -> Path:
    """Write surfaces as STEP (``B_SPLINE_SURFACE_WITH_KNOTS``; rational for NURBS), atomically.

    Parameters
    ----------
    obj : Surface, MultiPatch of surfaces or list of surfaces
    path : str or Path (``.step`` / ``.stp``)
    schema : "AP214" or "AP203" (``write.step.schema``)

    Raises
    ------
    MissingDependencyError
        Without OCP: ``pip install 'nurbsfit[cad]'``.
    """
    _require("STEP/IGES output")
    _write_step_shape(_compound(_faces(obj)), path, schema)
    return Path(path)


def _write_step_shape(shape, path, schema) -> None:
    """Write one OpenCascade shape as a STEP file, atomically (``schema``: AP214 or AP203)."""
    from OCP import STEPControl
    from OCP.Interface import Interface_Static

    _s(Interface_Static, "SetCVal")("write.step.schema", {"AP214": "AP214IS", "AP203": "AP203"}.get(schema, schema))
    _s(Interface_Static, "SetCVal")("write.step.unit", "MM")
    writer = STEPControl.STEPControl_Writer()
    as_is = _enum(STEPControl, "STEPControl_StepModelType", "STEPControl_AsIs")
    writer.Transfer(shape, as_is)
    data = _step_bytes(writer.Model())
    with atomic_path(os.fspath(path)) as tmp:
        if data is not None:
            Path(tmp).write_bytes(data)
            _check_written(tmp, True, "STEP")
        else:  # pragma: no cover - OCP builds without the StepData writer bindings
            _check_written(tmp, writer.Write(str(tmp)), "STEP")


def _step_bytes(model):
    """The STEP text of ``model`` with reals at 17 significant digits (None if unavailable).

    ``STEPControl_Writer.Write`` keeps about 12 digits; ``%.16E`` keeps every bit and
    the decimal point that ISO 10303-21 requires of reals.
    """
    try:
        import io

        from OCP.StepAP214 import StepAP214_Protocol
        from OCP.StepData import StepData_StepWriter

        sw = StepData_StepWriter(model)
        sw.FloatWriter().SetFormat("%.16E")
        sw.SendModel(StepAP214_Protocol())
        buf = io.BytesIO()
        if not sw.Print(buf):
            return None
        return buf.getvalue()
    except (ImportError, TypeError, AttributeError):  # pragma: no cover
        return None


def write_iges(obj, path) -> Path:
    """Write surfaces as IGES entity 128 (rational B-spline surface), atomically.

    Parameters
    ----------
    obj : Surface, MultiPatch of surfaces or list of surfaces
    path : str or Path (``.iges`` / ``.igs``)
    """
    _require("STEP/IGES output")
    from OCP.IGESControl import IGESControl_Controller, IGESControl_Writer

    _s(IGESControl_Controller, "Init")()
    writer = IGESControl_Writer("MM", 0)
    for k, patch in enumerate(patches_of(obj)):
        surf = to_occ_surface(patch)
        # AddGeom returns False for every surface in OCP 8.0; GeomToIGES works in 7.x and 8.x
        try:
            from OCP.GeomToIGES import GeomToIGES_GeomSurface

            conv = GeomToIGES_GeomSurface()
            conv.SetModel(writer.Model())
            entity = conv.TransferSurface(surf, *surf.Bounds())
            ok = entity is not None and writer.AddEntity(entity)
        except ImportError:  # pragma: no cover
            ok = writer.AddGeom(surf)
        if not ok:
            raise InputError(f"OpenCascade could not convert patch {k} to IGES entity 128")
    writer.ComputeModel()
    data = _iges_bytes(writer.Model())
    with atomic_path(os.fspath(path)) as tmp:
        if data is not None:
            Path(tmp).write_bytes(data)
            ok = True
        else:  # pragma: no cover - OCP builds without the IGESData writer bindings
            ok = writer.Write(str(tmp))
        _check_written(tmp, True if ok else False, "IGES")
    return Path(path)


def _iges_bytes(model):
    """The IGES text of ``model`` with reals at 17 significant digits (None if unavailable).

    ``IGESControl_Writer.Write`` keeps about 10 digits, too few for a 1e-9 round trip
    on every model; the embedded float writer is set to ``%.16E``.
    """
    try:
        import io

        from OCP.IGESData import IGESData_IGESWriter
        from OCP.IGESSelect import IGESSelect_WorkLibrary

        iw = IGESData_IGESWriter(model)
        fw = iw.FloatWriter()
        fw.SetFormat("%.16E")  # (its zero suppression drops exponents: keep it off)
        iw.SendModel(_s(IGESSelect_WorkLibrary, "DefineProtocol")())
        buf = io.BytesIO()
        if not iw.Print(buf):
            return None
        return buf.getvalue()
    except (ImportError, TypeError, AttributeError):  # pragma: no cover
        return None


# --------------------------------------------------------------------------------------
# reading

def _read_shape(path, kind):
    _require(f"{kind} input")
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{kind} file '{path}' does not exist")
    from OCP import IFSelect

    if kind == "STEP":
        from OCP.STEPControl import STEPControl_Reader as Reader
    else:
        from OCP.IGESControl import IGESControl_Reader as Reader
    reader = Reader()
    status = reader.ReadFile(str(path))
    done = _enum(IFSelect, "IFSelect_ReturnStatus", "IFSelect_RetDone")
    if status != done:
        raise InputError(f"{kind} file '{path}' could not be read by OpenCascade (status {status}); "
                         f"is it a valid {kind} file?")
    reader.TransferRoots()
    return reader.OneShape(), reader


def _faces_of(shape):
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    exp = TopExp_Explorer(shape, TopAbs_FACE)
    out = []
    while exp.More():
        out.append(_s(TopoDS, "Face")(exp.Current()))
        exp.Next()
    return out


def _face_to_surface(face, tol=1e-9) -> Surface:
    from OCP.BRep import BRep_Tool
    from OCP.BRepTools import BRepTools
    from OCP.TopAbs import TopAbs_REVERSED

    surf = _s(BRep_Tool, "Surface")(face)
    u0, u1, v0, v1 = _s(BRepTools, "UVBounds")(face)
    bs = _downcast_bspline(surf)
    if bs is None:
        from OCP.Geom import Geom_RectangularTrimmedSurface
        from OCP.GeomConvert import GeomConvert

        trimmed = Geom_RectangularTrimmedSurface(surf, u0, u1, v0, v1)
        bs = _s(GeomConvert, "SurfaceToBSplineSurface")(trimmed)
    else:
        a0, a1, b0, b1 = bs.Bounds()
        span = max(a1 - a0, b1 - b0, 1.0)
        if (u0 - a0 > tol * span or a1 - u1 > tol * span or v0 - b0 > tol * span
                or b1 - v1 > tol * span):
            bs = _downcast_bspline(bs.Copy())
            bs.Segment(max(u0, a0), min(u1, a1), max(v0, b0), min(v1, b1))
    sd = from_occ_surface(bs)
    if face.Orientation() == TopAbs_REVERSED:
        sd = Surface((sd.knots[0][0] + sd.knots[0][-1] - sd.knots[0][::-1], sd.knots[1]),
                     sd.degrees, sd.control_points[::-1].copy(),
                     None if sd.weights is None else sd.weights[::-1].copy())
    return sd


def _read(path, kind):
    shape, _ = _read_shape(path, kind)
    faces = _faces_of(shape)
    if not faces:
        raise InputError(f"{kind} file '{path}' holds no faces (surfaces); nurbsfit reads "
                         "B-spline/NURBS (and analytic) faces")
    return [_face_to_surface(f) for f in faces]


def read_step(path) -> list:
    """The faces of a STEP file as a list of ``Surface`` objects.

    Coordinates come in millimetres (OpenCascade converts the file's unit).

    Raises
    ------
    InputError
        For a missing or unreadable file, or one without faces.
    MissingDependencyError
        Without OCP: ``pip install 'nurbsfit[cad]'``.
    """
    return _read(path, "STEP")


def read_iges(path) -> list:
    """The surfaces (entity 128 and other faces) of an IGES file as a list of surfaces."""
    return _read(path, "IGES")


def read_cad_multipatch(path):
    """STEP/IGES faces as a ``MultiPatch`` (no interfaces), e.g. the six faces of a solid."""
    suffix = Path(path).suffix.lower()
    surfaces = read_iges(path) if suffix in (".iges", ".igs") else read_step(path)
    return multipatch(surfaces, ())


# --------------------------------------------------------------------------------------
# closed shells and solids (issue 12)

def _shape_facts(shape) -> dict:
    """Validity, shells, solids, free edges and volume of an OCC shape."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_FACE, TopAbs_SHELL, TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    def count(kind):
        exp, n = TopExp_Explorer(shape, kind), 0
        while exp.More():
            n += 1
            exp.Next()
        return n

    exp = TopExp_Explorer(shape, TopAbs_SHELL)
    closed = []
    while exp.More():
        closed.append(bool(_s(BRep_Tool, "IsClosed")(_s(TopoDS, "Shell")(exp.Current()))))
        exp.Next()
    props = GProp_GProps()
    _s(BRepGProp, "VolumeProperties")(shape, props)
    return {"valid": bool(BRepCheck_Analyzer(shape).IsValid()), "n_faces": count(TopAbs_FACE),
            "n_shells": len(closed), "n_solids": count(TopAbs_SOLID),
            "closed": bool(closed) and all(closed), "volume": float(props.Mass())}


def sew_solid(obj, *, tolerance: float):
    """Sew the faces of a closed multipatch into one closed shell and a solid.

    Parameters
    ----------
    obj : MultiPatch of surfaces (or a list of surfaces) whose sides meet in pairs
    tolerance : float, sewing tolerance (a length: edges closer than this are one edge)

    Returns
    -------
    solid : TopoDS_Solid (outward oriented)
    facts : dict ``valid``, ``closed``, ``n_faces``, ``n_shells``, ``n_solids``, ``volume``,
        ``free_edges`` (edges the sewing left unpaired: 0 for a closed shell), ``multiple_edges``

    Raises
    ------
    InvalidGeometryError
        The faces do not sew into one closed shell (free edges, several shells).
    """
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeSolid, BRepBuilderAPI_Sewing
    from OCP.ShapeFix import ShapeFix_Solid
    from OCP.TopAbs import TopAbs_SHELL
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    from ..errors import InvalidGeometryError

    _require("STEP output of a closed shell")
    if not tolerance > 0:
        raise InputError(f"tolerance must be > 0, got {tolerance}", parameter="tolerance")
    sew = BRepBuilderAPI_Sewing(float(tolerance))
    for f in _faces(obj):
        sew.Add(f)
    sew.Perform()
    sewn = sew.SewedShape()
    free, multiple = int(sew.NbFreeEdges()), int(sew.NbMultipleEdges())
    shells = []
    exp = TopExp_Explorer(sewn, TopAbs_SHELL)
    while exp.More():
        shells.append(_s(TopoDS, "Shell")(exp.Current()))
        exp.Next()
    if len(shells) != 1 or free:
        raise InvalidGeometryError(
            f"the {len(patches_of(obj))} faces sew into {len(shells)} shell(s) with {free} free edge(s) at "
            f"tolerance {tolerance:.3g}; a closed shell needs every side shared by two faces: fit with C0 or C1 "
            "seams (the seam gaps must be below the tolerance)")
    mk = BRepBuilderAPI_MakeSolid(shells[0])
    fix = ShapeFix_Solid(mk.Solid())
    fix.Perform()
    solid = fix.Solid()
    facts = _shape_facts(solid)
    facts.update(free_edges=free, multiple_edges=multiple)
    return solid, facts


def write_step_solid(obj, path, *, tolerance: float, schema="AP214"):
    """Write a closed multipatch as one STEP solid (sewn shell), atomically.

    Parameters
    ----------
    obj : MultiPatch of surfaces forming a closed surface
    path : str or Path
    tolerance : float, sewing tolerance (see :func:`sew_solid`)
    schema : "AP214" or "AP203"

    Returns
    -------
    path : Path
    facts : dict of :func:`sew_solid` (validity, closedness, volume of what was written)
    """
    solid, facts = sew_solid(obj, tolerance=tolerance)
    _write_step_shape(solid, path, schema)
    return Path(path), facts


def check_step_solid(path) -> dict:
    """Read a STEP file back (``STEPControl_Reader``) and report what OpenCascade finds.

    Returns
    -------
    dict ``valid`` (``BRepCheck_Analyzer``), ``closed`` (every shell closed), ``n_faces``,
    ``n_shells``, ``n_solids``, ``volume`` (enclosed volume in the file's units, millimetres)
    """
    shape, _ = _read_shape(path, "STEP")
    return _shape_facts(shape)
