"""Helpers shared by the readers and writers: the spline family's type check, multipatch
plumbing, and the parametrised point cloud of G+Smo.

Readers build :class:`nurbsfit.spline.Curve` / ``Surface`` / ``Volume`` objects directly
(C-ordered Cartesian control points, ``weights=None`` for a polynomial spline, an array
for a rational one, kept even if every weight is 1); writers take them through
:func:`as_spline`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..spline.multipatch import MultiPatch
from ..spline.tensor import SIDES, Curve, Surface, Volume

__all__ = ["PointCloud", "as_spline", "multipatch", "is_multipatch", "patches_of", "interfaces_of",
           "evaluate", "SIDES"]

_SPLINES = (Curve, Surface, Volume)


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


def as_spline(obj):
    """``obj`` itself if it is a :class:`~nurbsfit.spline.Curve`, ``Surface`` or ``Volume``.

    Raises
    ------
    InputError
        For anything else (what was found, and what is expected).
    """
    if isinstance(obj, _SPLINES):
        return obj
    raise InputError(
        f"expected a spline curve, surface or volume (nurbsfit.spline.Curve, Surface or Volume); "
        f"found {type(obj).__name__}")


def multipatch(patches, interfaces=(), boundaries=()) -> MultiPatch:
    """A :class:`nurbsfit.spline.MultiPatch` of ``patches``."""
    return MultiPatch(patches=tuple(patches), interfaces=tuple(interfaces), boundaries=tuple(boundaries))


def is_multipatch(obj) -> bool:
    return isinstance(obj, MultiPatch)


def patches_of(obj) -> tuple:
    """The patches of a multipatch, or ``(obj,)`` for a single spline; lists pass through."""
    if isinstance(obj, (list, tuple)):
        return tuple(obj)
    if is_multipatch(obj):
        return tuple(obj.patches)
    return (obj,)


def interfaces_of(obj) -> tuple:
    if is_multipatch(obj):
        return tuple(obj.interfaces or ())
    return ()


def evaluate(obj, params) -> np.ndarray:
    """Points of the spline ``obj`` at ``params`` (N, k) -> (N, dim)."""
    return np.asarray(as_spline(obj).evaluate(np.atleast_2d(np.asarray(params, dtype=np.float64))))
