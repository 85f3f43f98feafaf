"""Fit errors: residuals at the mapped parameters and true point-to-surface distances.

The true distance of a target point Q to the surface is found by Newton's method on
``|S(u, v) - Q|²`` starting from the point's mapped parameter (The NURBS Book §6.1,
point inversion), clamped to the domain, vectorised in a numba kernel.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from . import _kernels as K

__all__ = ["point_distances", "closest_points", "param_residuals", "distance_metrics"]


def _surface_arrays(surface):
    tu, tv = (np.ascontiguousarray(t, dtype=np.float64) for t in surface.knots)
    p, q = (int(d) for d in surface.degrees)
    cp = np.asarray(surface.control_points, dtype=np.float64)
    if cp.ndim != 3 or cp.shape[2] != 3:
        raise InputError(f"surface control points must have shape (nu, nv, 3), got {cp.shape}")
    w = np.ones(cp.shape[:2]) if surface.weights is None else np.asarray(surface.weights, dtype=np.float64)
    Pw = np.empty(cp.shape[:2] + (4,))
    Pw[..., :3] = cp * w[..., None]
    Pw[..., 3] = w
    return tu, p, tv, q, Pw


def _check(points, uv):
    Q = np.ascontiguousarray(points, dtype=np.float64)
    U = np.ascontiguousarray(uv, dtype=np.float64)
    if Q.ndim != 2 or Q.shape[1] != 3 or U.shape != (len(Q), 2):
        raise InputError(f"points must be (N, 3) and uv (N, 2); got {Q.shape} and {U.shape}")
    return Q, U


def closest_points(surface, points, uv0, *, max_iter=30, tol=1e-12):
    """Closest-point parameters and distances, Newton from ``uv0``.

    Parameters
    ----------
    surface : Surface
    points : (N, 3) array
    uv0 : (N, 2) starting parameters (e.g. the mapped parameters)

    Returns
    -------
    dist : (N,) array, uv : (N, 2) array
    """
    Q, U = _check(points, uv0)
    tu, p, tv, q, Pw = _surface_arrays(surface)
    d, u, v = K.project_points(tu, p, tv, q, Pw, Q, np.ascontiguousarray(U[:, 0]),
                               np.ascontiguousarray(U[:, 1]), int(max_iter), float(tol))
    return d, np.column_stack([u, v])


def point_distances(surface, points, uv0, **kw) -> np.ndarray:
    """(N,) true point-to-surface distances (Newton closest point from ``uv0``)."""
    return closest_points(surface, points, uv0, **kw)[0]


def param_residuals(surface, points, uv) -> np.ndarray:
    """(N,) distances |S(u_k) - Q_k| at the given parameters."""
    Q, U = _check(points, uv)
    tu, p, tv, q, Pw = _surface_arrays(surface)
    out = np.zeros((len(Q), 1, 1, 3))
    K.evaluate_surface_ders(tu, p, tv, q, Pw, np.ascontiguousarray(U[:, 0]), np.ascontiguousarray(U[:, 1]), 0, out)
    return np.linalg.norm(out[:, 0, 0] - Q, axis=1)


def distance_metrics(surface, points, uv, *, bbox_diagonal=None, distances=None) -> dict:
    """RMS and max of the parameter residuals and of the true distances (absolute and relative).

    ``distances``: the (N,) :func:`point_distances` of these points when the caller has them
    already (not computed again).

    Returns
    -------
    dict with rms_param, max_param, rms_distance, max_distance, the same with ``_rel``
    (divided by the bounding-box diagonal of the points), and bbox_diagonal.
    """
    Q, U = _check(points, uv)
    if bbox_diagonal is None:
        bbox_diagonal = float(np.linalg.norm(Q.max(axis=0) - Q.min(axis=0)))
    rp = param_residuals(surface, Q, U)
    rd = point_distances(surface, Q, U) if distances is None else np.asarray(distances, dtype=float)
    diag = bbox_diagonal if bbox_diagonal > 0 else 1.0
    m = {
        "rms_param": float(np.sqrt(np.mean(rp * rp))),
        "max_param": float(rp.max()),
        "rms_distance": float(np.sqrt(np.mean(rd * rd))),
        "max_distance": float(rd.max()),
        "bbox_diagonal": float(bbox_diagonal),
    }
    for k in ("rms_param", "max_param", "rms_distance", "max_distance"):
        m[k + "_rel"] = m[k] / diag
    return m
