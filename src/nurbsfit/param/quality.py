"""Quality of a map from a triangle mesh to the plane: flips and distortion.

Per triangle t the map is affine; let J_t be its 2x2 Jacobian from the triangle's
own orthonormal 2-D frame to (u, v), with singular values s1 >= s2 >= 0.

* **flipped**: uv triangles with signed area <= eps (flipped or degenerate), eps =
  1e-12 times the mean absolute uv triangle area (rounding level).
* **angle distortion** of t: the mean over its three corners of
  ``|angle in uv - angle in 3-D|``, in degrees (0 where the triangle keeps its
  shape; bounded by 180, so a few slivers cannot dominate the mean).
* **conformal distortion** of t: ``s1 / s2`` (>= 1; 1 for a conformal, i.e.
  angle-preserving, triangle; the quasi-conformal dilatation; unbounded).
* **area distortion** of t: ``max(r, 1/r)`` with ``r = (A_uv / sum A_uv) / (A_3d / sum A_3d)``
  (>= 1; 1 where the triangle keeps its share of the total area).
* ``mean`` is the 3-D-area-weighted mean over the triangles that are not flipped
  (and not degenerate in 3-D), ``max`` the largest value over them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..mesh.facets import triangle_areas
from .weights import _cross3

__all__ = ["MapQuality", "map_quality", "uv_signed_areas", "triangle_distortions", "area_share_ratios",
           "squeezed_area_share"]


@dataclass(frozen=True)
class MapQuality:
    """Flip count and distortion statistics of a map (see module docstring)."""

    flipped: int
    angle_distortion_mean: float
    angle_distortion_max: float
    conformal_distortion_mean: float
    conformal_distortion_max: float
    area_distortion_mean: float
    area_distortion_max: float

    def to_dict(self) -> dict:
        return {
            "flipped": int(self.flipped),
            "angle_distortion": {"mean": _num(self.angle_distortion_mean), "max": _num(self.angle_distortion_max),
                                 "unit": "degrees"},
            "conformal_distortion": {"mean": _num(self.conformal_distortion_mean),
                                     "max": _num(self.conformal_distortion_max)},
            "area_distortion": {"mean": _num(self.area_distortion_mean), "max": _num(self.area_distortion_max)},
        }


def _num(x):
    x = float(x)
    return x if np.isfinite(x) else None


def _corner_angles(points, faces) -> np.ndarray:
    """(m, 3) angles of each triangle at its corners (points (n, 2) or (n, 3))."""
    p = np.asarray(points, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    out = np.empty(p.shape[:2])
    for k in range(3):
        a = p[:, (k + 1) % 3] - p[:, k]
        b = p[:, (k + 2) % 3] - p[:, k]
        if p.shape[2] == 2:
            crs = np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
        else:
            crs = np.linalg.norm(_cross3(a, b), axis=1)
        out[:, k] = np.arctan2(crs, np.einsum("ij,ij->i", a, b))
    return out


def uv_signed_areas(uv, faces) -> np.ndarray:
    """(m,) signed uv areas (positive = counter-clockwise)."""
    uv = np.asarray(uv, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    a = uv[f[:, 1]] - uv[f[:, 0]]
    b = uv[f[:, 2]] - uv[f[:, 0]]
    return 0.5 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])


def triangle_distortions(vertices, faces, uv):
    """Per-triangle singular values of the map's Jacobian.

    Returns
    -------
    s1, s2 : (m,) float64, s1 >= s2 >= 0 (s2 is signed: negative for a flipped triangle)
    area3d : (m,) float64, 3-D triangle areas
    area_uv : (m,) float64, signed uv areas
    """
    x = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    uv = np.asarray(uv, dtype=np.float64)
    e1 = x[f[:, 1]] - x[f[:, 0]]
    e2 = x[f[:, 2]] - x[f[:, 0]]
    l1 = np.linalg.norm(e1, axis=1)
    n = _cross3(e1, e2)
    area3 = 0.5 * np.linalg.norm(n, axis=1)
    t1 = e1 / np.where(l1 > 0, l1, 1.0)[:, None]
    # local 2-D coordinates: p0 = (0,0), p1 = (l1, 0), p2 = (q, h)
    q = np.einsum("ij,ij->i", e2, t1)
    hgt = 2.0 * area3 / np.where(l1 > 0, l1, 1.0)
    du1 = uv[f[:, 1]] - uv[f[:, 0]]
    du2 = uv[f[:, 2]] - uv[f[:, 0]]
    # J [l1, q; 0, h] = [du1, du2]  ->  J = [du1, du2] inv([[l1, q], [0, h]])
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_l1 = 1.0 / l1
        inv_h = 1.0 / hgt
        j00 = du1[:, 0] * inv_l1
        j10 = du1[:, 1] * inv_l1
        j01 = (du2[:, 0] - j00 * q) * inv_h
        j11 = (du2[:, 1] - j10 * q) * inv_h
        # closed-form singular values of a 2x2 matrix (nan for degenerate 3-D triangles)
        E = 0.5 * (j00 + j11)
        F = 0.5 * (j00 - j11)
        G = 0.5 * (j10 + j01)
        H = 0.5 * (j10 - j01)
        Q = np.hypot(E, H)
        R = np.hypot(F, G)
        s1, s2 = Q + R, Q - R
    return s1, s2, area3, uv_signed_areas(uv, f)


def area_share_ratios(vertices, faces, uv):
    """Per triangle, its share of the uv area over its share of the 3-D area (the area distortion's ``r``).

    Returns
    -------
    area3d : (m,) float64, 3-D triangle areas
    ratio : (m,) float64 ``(|A_uv| / sum |A_uv|) / (A_3d / sum A_3d)`` (1 where a triangle keeps
        its share; small where the map squeezes it), or None where either total area is 0
    """
    x = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    u = np.asarray(uv, dtype=np.float64)[: len(x)]
    a3 = triangle_areas(x, f)
    d1, d2 = u[f[:, 1]] - u[f[:, 0]], u[f[:, 2]] - u[f[:, 0]]
    a2 = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    if a3.sum() <= 0 or a2.sum() <= 0:
        return a3, None
    return a3, (a2 / a2.sum()) / np.maximum(a3 / a3.sum(), 1e-300)


def squeezed_area_share(vertices, faces, uv, factor: float = 0.1, flat: float = 0.0) -> float:
    """Share of the 3-D area that the map puts under ``factor`` of its fair share of the square.

    Triangles with ratio below ``flat`` (mapped to almost no area, e.g. a corner triangle with
    its three vertices on the square's sides) are left out.  The one measure of a *concentrated*
    squeeze used by the solid faces' reweighting, the closed pipeline's patch reweighting and
    the segmentation's split rule.

    Returns
    -------
    float in [0, 1] (0 where the map or the mesh has no area)
    """
    a3, r = area_share_ratios(vertices, faces, uv)
    if r is None:
        return 0.0
    return share_below(a3, r, factor, flat)


def share_below(area3d, ratio, factor: float = 0.1, flat: float = 0.0) -> float:
    """``sum(area3d[flat <= ratio < factor]) / sum(area3d)`` (see :func:`squeezed_area_share`)."""
    a3 = np.asarray(area3d, dtype=np.float64)
    r = np.asarray(ratio)
    return float(a3[(r < factor) & (r >= flat)].sum() / max(a3.sum(), 1e-300))


def map_quality(vertices, faces, uv) -> MapQuality:
    """Flips and distortion of the map ``vertices -> uv`` (definitions in the module docstring).

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    uv : (n, 2) float64
    """
    faces = np.asarray(faces, dtype=np.int64)
    s1, s2, a3, auv = triangle_distortions(vertices, faces, uv)
    eps = 1e-12 * max(float(np.abs(auv).mean()) if len(auv) else 0.0, 1e-300)
    flipped = auv <= eps
    with np.errstate(invalid="ignore"):
        ok = ~flipped & (a3 > 1e-14 * max(float(a3.mean()) if len(a3) else 0.0, 1e-300)) & (s2 > 0)
    if not ok.any():
        nan = float("nan")
        return MapQuality(int(flipped.sum()), nan, nan, nan, nan, nan, nan)
    w = a3[ok]
    err = np.degrees(np.abs(_corner_angles(vertices, faces[ok]) - _corner_angles(uv, faces[ok]))).mean(axis=1)
    ang = s1[ok] / s2[ok]
    r = (auv[ok] / auv[ok].sum()) / (a3[ok] / a3[ok].sum())
    area = np.maximum(r, 1.0 / r)
    return MapQuality(
        flipped=int(flipped.sum()),
        angle_distortion_mean=float(np.average(err, weights=w)),
        angle_distortion_max=float(err.max()),
        conformal_distortion_mean=float(np.average(ang, weights=w)),
        conformal_distortion_max=float(ang.max()),
        area_distortion_mean=float(np.average(area, weights=w)),
        area_distortion_max=float(area.max()),
    )
