"""Similarity normalisation of point sets: hostile coordinates (1e-300 .. 1e300, far from the origin).

Scale-dependent arithmetic (cross products, squared lengths, k-d tree distances) over-
or underflows on coordinates near the ends of the float64 range: ``(1e300)**2`` is
``inf`` and ``(1e-300)**2`` is ``0``.  Every such step in nurbsfit works on
``(x - centre) / scale``, which lies in [-1, 1]³, and reports results in the user's
units with :func:`denormalise`.  Maps onto the unit square are invariant under
similarities, so they do not change (up to rounding).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["normalise", "denormalise", "bbox_diagonal"]


def _centre_half(v: np.ndarray):
    lo = v.min(axis=0)
    hi = v.max(axis=0)
    # halves first: hi - lo itself can overflow (-1e308 .. 1e308)
    centre = lo / 2 + hi / 2
    half = float(np.max(hi / 2 - lo / 2))
    return centre, half


def normalise(vertices, *, name: str = "<mesh>"):
    """Centre the points on their bounding box and scale its largest half-side to 1.

    Parameters
    ----------
    vertices : (n, 3) float64 array, finite
    name : str, keyword-only
        For messages.

    Returns
    -------
    normalised : (n, 3) float64 array
        ``(vertices - centre) / scale``, in [-1, 1]³.
    centre : (3,) float64 array
        Centre of the bounding box.
    scale : float
        Half of the longest bounding-box side (> 0).

    Raises
    ------
    InputError
        No points, a NaN or infinite coordinate, or all points equal (the set
        collapses to one point: no scale exists).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[0] == 0:
        raise InputError(f"{name}: normalise needs an (n, d) array of n >= 1 points, got shape {v.shape}",
                         parameter="vertices")
    if not np.all(np.isfinite(v)):
        i = int(np.argwhere(~np.isfinite(v))[0, 0])
        raise InputError(f"{name}: point {i} has a NaN or infinite coordinate ({v[i].tolist()}); "
                         "remove or repair it", parameter="vertices")
    centre, half = _centre_half(v)
    if not half > 0:
        raise InputError(f"{name}: all {len(v)} points coincide at {centre.tolist()}: the mesh collapses "
                         "to a point and has no size; pass a mesh with extent", parameter="vertices")
    out = (v - centre) / half
    return out, centre, half


def denormalise(points, centre, scale) -> np.ndarray:
    """Inverse of :func:`normalise`: ``points * scale + centre`` (any (..., d) array)."""
    return np.asarray(points, dtype=np.float64) * float(scale) + np.asarray(centre, dtype=np.float64)


def bbox_diagonal(vertices, *, bounds=None) -> float:
    """Length of the bounding-box diagonal, without overflow (``inf`` only beyond float64).

    ``bounds``: ``(lo, hi)`` of the points where already known (saves two passes).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if len(v) == 0:
        return 0.0
    lo, hi = (v.min(axis=0), v.max(axis=0)) if bounds is None else bounds
    halves = hi / 2 - lo / 2          # halves first: hi - lo itself can overflow
    half = float(np.max(halves))
    if half == 0:
        return 0.0
    with np.errstate(over="ignore"):
        return float(2.0 * half * np.linalg.norm(halves / half))


def moderate_scale(scale: float) -> bool:
    """True where coordinates of this size square and sum without overflow or underflow
    (1e-100 .. 1e100): there the plain coordinates serve and normalising can be skipped."""
    return 1e-100 <= float(scale) <= 1e100
