"""Plain spline records shared by the readers and writers, and the bridge to ``nurbsfit.spline``.

Every reader builds a :class:`SplineData` (knots, degrees, Cartesian control points in
C order ``(n_u[, n_v[, n_w]], dim)``, weights or ``None``) and wraps it once with
:func:`to_object`; every writer unwraps its input with :func:`from_object`.  This keeps
the file formats independent of the spline classes' constructors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

__all__ = ["SplineData", "MultiPatchData", "PointCloud", "to_object", "from_object",
           "evaluate_data", "patches_of", "interfaces_of", "SIDES"]

#: side names in the order of G+Smo's side indices 1..6 (west, east, south, north, front, back)
SIDES = ("u0", "u1", "v0", "v1", "w0", "w1")


@dataclass(frozen=True)
class SplineData:
    """A tensor-product B-spline or NURBS of any parametric dimension.

    Attributes
    ----------
    knots : tuple of (n_i + p_i + 1,) float64 arrays, one per direction u, v, w
    degrees : tuple of int
    control_points : (n_u[, n_v[, n_w]], dim) float64, Cartesian (not homogeneous)
    weights : (n_u[, n_v[, n_w]]) float64 or None for a non-rational spline
    """

    knots: tuple
    degrees: tuple
    control_points: np.ndarray
    weights: np.ndarray | None = None

    @property
    def par_dim(self) -> int:
        return len(self.degrees)

    @property
    def rational(self) -> bool:
        return self.weights is not None


@dataclass(frozen=True)
class MultiPatchData:
    """Fallback multipatch container (patches and interface dicts)."""

    patches: tuple
    interfaces: tuple = ()
    boundaries: tuple = ()


@dataclass(frozen=True)
class PointCloud:
    """A parametrised point cloud (G+Smo fitting input).

    Attributes
    ----------
    uv : (N, k) float64 parameters (k = 2 for a surface)
    points : (N, d) float64 points
    """

    uv: np.ndarray
    points: np.ndarray
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        uv = np.asarray(self.uv, dtype=np.float64)
        pts = np.asarray(self.points, dtype=np.float64)
        if uv.ndim != 2 or pts.ndim != 2 or uv.shape[0] != pts.shape[0]:
            raise InputError(
                f"a point cloud needs uv (N, k) and points (N, d) with the same N; "
                f"found uv {uv.shape} and points {pts.shape}")
        uv.flags.writeable = False
        pts.flags.writeable = False
        object.__setattr__(self, "uv", uv)
        object.__setattr__(self, "points", pts)


# --------------------------------------------------------------------------------------
# bridge to nurbsfit.spline

def _class(name):
    from .. import spline

    return getattr(spline, name, None)


def to_object(sd: SplineData):
    """Wrap a :class:`SplineData` into the matching ``nurbsfit.spline`` class.

    Curves become ``BSplineCurve``/``NurbsCurve``, surfaces ``BSplineSurface``/
    ``NurbsSurface``, volumes ``BSplineVolume``/``NurbsVolume``.  Falls back to the
    record itself where the class is not available.
    """
    d = sd.par_dim
    rational = sd.rational
    name = {1: "Curve", 2: "Surface", 3: "Volume"}.get(d)
    if name is None:
        return sd
    cls = _class(("Nurbs" if rational else "BSpline") + name)
    if cls is None:
        return sd
    cp = np.array(sd.control_points, dtype=np.float64)
    if d == 1:
        args = dict(knots=np.array(sd.knots[0]), degree=int(sd.degrees[0]), control_points=cp)
    else:
        args = dict(knots=tuple(np.array(k) for k in sd.knots),
                    degrees=tuple(int(p) for p in sd.degrees), control_points=cp)
    if rational:
        args["weights"] = np.array(sd.weights, dtype=np.float64)
    return cls(**args)


def multipatch(patches, interfaces=(), boundaries=()):
    """Build a ``nurbsfit.spline.MultiPatch`` (or the fallback record)."""
    cls = _class("MultiPatch")
    if cls is None or any(isinstance(p, SplineData) for p in patches):
        return MultiPatchData(tuple(patches), tuple(interfaces))
    return cls(patches=tuple(patches), interfaces=tuple(interfaces), boundaries=tuple(boundaries))


def is_multipatch(obj) -> bool:
    return getattr(obj, "_kind", None) == "multipatch" or isinstance(obj, MultiPatchData)


def patches_of(obj) -> tuple:
    """The patches of a multipatch, or ``(obj,)`` for a single spline; lists pass through."""
    if isinstance(obj, (list, tuple)):
        return tuple(obj)
    if is_multipatch(obj):
        return tuple(obj.patches)
    return (obj,)


def interfaces_of(obj) -> tuple:
    if is_multipatch(obj):
        return tuple(getattr(obj, "interfaces", ()) or ())
    return ()


def from_object(obj) -> SplineData:
    """Unwrap a ``nurbsfit.spline`` curve/surface/volume (or a :class:`SplineData`).

    Raises
    ------
    InputError
        For an object that is not a tensor-product spline.
    """
    if isinstance(obj, SplineData):
        return obj
    if not hasattr(obj, "control_points") or not hasattr(obj, "knots"):
        raise InputError(
            f"expected a B-spline or NURBS curve, surface or volume; found {type(obj).__name__}")
    cp = np.asarray(obj.control_points, dtype=np.float64)
    if hasattr(obj, "degrees"):
        degrees = tuple(int(p) for p in obj.degrees)
        knots = tuple(np.asarray(k, dtype=np.float64) for k in obj.knots)
    else:
        degrees = (int(obj.degree),)
        knots = (np.asarray(obj.knots, dtype=np.float64),)
    rational = bool(getattr(obj, "is_rational", type(obj).__name__.startswith("Nurbs")))
    w = getattr(obj, "weights", None)
    weights = np.asarray(w, dtype=np.float64) if (rational and w is not None) else None
    if cp.ndim != len(degrees) + 1:
        raise InputError(
            f"control points of a {len(degrees)}-variate spline must have {len(degrees) + 1} "
            f"axes; found shape {cp.shape}")
    return SplineData(knots, degrees, cp, weights)


# --------------------------------------------------------------------------------------
# evaluation of a record (used to sample for VTK when the object has no .evaluate)

def _basis_matrix(knots, degree, x):
    from scipy.interpolate import BSpline

    t = np.asarray(knots, dtype=np.float64)
    x = np.clip(np.asarray(x, dtype=np.float64), t[degree], t[-degree - 1])
    return BSpline.design_matrix(x, t, degree, extrapolate=False).toarray()


def evaluate_data(sd: SplineData, params) -> np.ndarray:
    """Evaluate a record at ``params`` (N, par_dim) -> (N, dim) by basis contraction."""
    params = np.atleast_2d(np.asarray(params, dtype=np.float64))
    mats = [_basis_matrix(sd.knots[i], sd.degrees[i], params[:, i]) for i in range(sd.par_dim)]
    cp = np.asarray(sd.control_points)
    dim = cp.shape[-1]
    w = np.ones(cp.shape[:-1]) if sd.weights is None else np.asarray(sd.weights)
    hom = np.concatenate([cp * w[..., None], w[..., None]], axis=-1)
    # row-wise tensor contraction
    letters = "abc"[: sd.par_dim]
    expr = ",".join(f"n{l}" for l in letters) + f",{letters}k->nk"
    res = np.einsum(expr, *mats, hom)
    return res[:, :dim] / res[:, dim:]


def evaluate(obj, params) -> np.ndarray:
    """Evaluate ``obj`` at ``params`` (N, k): the object's own method where it has one."""
    params = np.atleast_2d(np.asarray(params, dtype=np.float64))
    if hasattr(obj, "evaluate"):
        return np.asarray(obj.evaluate(params))
    return evaluate_data(from_object(obj), params)


def domain_of(sd: SplineData):
    return tuple((float(t[p]), float(t[-p - 1])) for t, p in zip(sd.knots, sd.degrees))
