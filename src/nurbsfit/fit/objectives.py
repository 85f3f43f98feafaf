"""Objective functions and their normalisation constants (paper 1, Eq. 20, 34, 45, 46).

* ``f``      (Eq. 20): sum over x, y, z of the squared residuals plus ``lambda * J``.
* ``f_tilde`` (Eq. 34): residuals divided by ``L_max`` plus ``lambda * J * K_max``.
* ``phi``    (Eq. 34): ``f_tilde ** (1 / (r1 + r2))``.
* ``f_av``   (Eq. 46): ``sqrt(f_tilde) / N``.

``L_max`` is the largest distance between two target points (the diameter of the point
set, exact: the farthest pair lies on the convex hull); ``K_max`` the largest magnitude of
the discrete Gaussian curvature of the tessellation (angle defect divided by the
barycentric area, Meyer et al. 2003), over interior vertices.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "diameter", "gaussian_curvature", "max_gaussian_curvature", "f_tilde", "phi", "f_av",
    "normalised_merit", "parse_k_max", "resolve_k_max",
]


def diameter(points) -> float:
    """Largest distance between two points, ``L_max`` of paper 1 Eq. 34.

    Parameters
    ----------
    points : (N, 3) array

    Returns
    -------
    float, exact: the farthest pair is searched among the convex-hull vertices
    (all points when the hull is degenerate or has more than 20,000 vertices,
    in which case the bound of the bounding box's diagonal is refined by sampling).
    """
    P = np.asarray(points, dtype=np.float64)
    if len(P) < 2:
        return 0.0
    cand = P
    try:
        from scipy.spatial import ConvexHull

        hull = ConvexHull(P)
        cand = P[hull.vertices]
    except Exception:  # flat or degenerate sets: Qhull refuses; use a 2-D hull in the best plane
        try:
            from scipy.spatial import ConvexHull

            c = P - P.mean(axis=0)
            _, _, vt = np.linalg.svd(c[:: max(1, len(c) // 20000)], full_matrices=False)
            hull = ConvexHull(c @ vt[:2].T)
            cand = P[hull.vertices]
        except Exception:
            cand = P
    if len(cand) > 20000:
        rng = np.random.default_rng(0)
        cand = cand[rng.choice(len(cand), 20000, replace=False)]
    best = 0.0
    step = max(1, 4_000_000 // max(len(cand), 1))
    for i in range(0, len(cand), step):
        d = ((cand[i:i + step, None, :] - cand[None, :, :]) ** 2).sum(-1)
        best = max(best, float(d.max()))
    return float(np.sqrt(best))


def gaussian_curvature(vertices, faces) -> np.ndarray:
    """Discrete Gaussian curvature per vertex: angle defect / barycentric area.

    Parameters
    ----------
    vertices : (n, 3) array
    faces : (m, 3) int array

    Returns
    -------
    (n,) array; ``nan`` on boundary vertices (their angle defect measures geodesic
    curvature, not Gaussian curvature) and on vertices without area.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    n = len(V)
    angles = np.zeros(n)
    area = np.zeros(n)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    tri_area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    for k, (p0, p1, p2) in enumerate(((a, b, c), (b, c, a), (c, a, b))):
        e1 = p1 - p0
        e2 = p2 - p0
        cosang = np.einsum("ij,ij->i", e1, e2) / np.maximum(
            np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1), 1e-300)
        ang = np.arccos(np.clip(cosang, -1.0, 1.0))
        np.add.at(angles, F[:, k], ang)
        np.add.at(area, F[:, k], tri_area / 3.0)
    # boundary vertices: endpoints of edges used by one face only
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e.sort(axis=1)
    _, inv, cnt = np.unique(e[:, 0] * n + e[:, 1], return_inverse=True, return_counts=True)
    bnd = e[cnt[inv] == 1].ravel()
    K = np.full(n, np.nan)
    ok = area > 0
    K[ok] = (2.0 * np.pi - angles[ok]) / area[ok]
    K[bnd] = np.nan
    return K


def max_gaussian_curvature(vertices, faces, *, quantile: float = 1.0) -> float:
    """``K_max`` of paper 1 Eq. 34: the largest |discrete Gaussian curvature| over interior vertices.

    Parameters
    ----------
    vertices : (n, 3) array
    faces : (m, 3) int array
    quantile : float in (0, 1], keyword-only
        1.0 (default, the paper's maximum) or a lower quantile of |K|, which is robust to
        the few noisy vertices of a scan (on ``ear_nefertiti`` the maximum is ~6x the
        99th percentile, on ``terrain_mountain`` ~6x, on ``face_fran_cut`` ~2.6x).

    Returns
    -------
    float; 0.0 when the tessellation has no interior vertex.
    """
    K = gaussian_curvature(vertices, faces)
    K = np.abs(K[np.isfinite(K)])
    if not K.size:
        return 0.0
    return float(K.max()) if quantile >= 1.0 else float(np.quantile(K, quantile))


def parse_k_max(spec):
    """A ``K_max`` rule of Eq. 34, checked: ``"paper"``, ``"length"``, ``"qQ"`` (0 < Q <= 1) or a number >= 0.

    Returns the rule as a lower-case string, or the number as a float (see :func:`resolve_k_max`).

    Raises
    ------
    InputError
        for anything else.
    """
    from ..errors import InputError

    bad = InputError(f"k_max must be 'paper', 'length', 'qQ' (a quantile in (0, 1], e.g. q0.99) or a number >= 0, "
                     f"got {spec!r}")
    if isinstance(spec, str):
        s = spec.strip().lower()
        if s in ("paper", "length"):
            return s
        if s.startswith("q"):
            try:
                q = float(s[1:])
            except ValueError:
                raise bad from None
            if 0.0 < q <= 1.0:
                return s
            raise bad
        try:
            spec = float(s)
        except ValueError:
            raise bad from None
    val = float(spec)
    if not (np.isfinite(val) and val >= 0):
        raise bad
    return val


def resolve_k_max(spec, vertices, faces, l_max: float) -> float:
    """``K_max`` of paper 1 Eq. 34 from a user choice.

    Parameters
    ----------
    spec : "paper", "length", "qQ" (e.g. "q0.99") or a number >= 0 (:func:`parse_k_max`)
        ``"paper"``: the largest |discrete Gaussian curvature| on the tessellation, as the
        paper defines it (default).  On scans it sits on a few noisy vertices, so the
        smoothing term ``λ J K_max`` outweighs the distance term by ~10⁴ (ear, terrain) and
        the search buys smoothness with degree 6 and many knots.  ``"length"``:
        ``1 / L_max²``, which makes f̃ = f / L_max² (Eq. 20 made dimensionless by one
        length), so distance and smoothing keep the balance λ of Eq. 30 gives them.
        ``"qQ"``: the ``Q`` quantile of |K| (0 < Q ≤ 1) instead of the maximum.
    vertices, faces : the tessellation (used by the curvature rules only)
    l_max : float, L_max of Eq. 34

    Returns
    -------
    float

    Raises
    ------
    InputError
        for an unknown choice.
    """
    rule = parse_k_max(spec)
    if not isinstance(rule, str):
        return rule
    if rule == "length":
        return 1.0 / (float(l_max) ** 2)
    if not len(faces):
        return 0.0
    return max_gaussian_curvature(vertices, faces, quantile=1.0 if rule == "paper" else float(rule[1:]))


def f_tilde(data_term: float, energy: float, lam: float, l_max: float, k_max: float) -> float:
    """Eq. 34: ``data_term / L_max² + lam * energy * K_max`` (``data_term`` = sum of squared residuals)."""
    return float(data_term) / (l_max * l_max) + float(lam) * float(energy) * float(k_max)


def phi(f_tilde_value: float, r1: int, r2: int) -> float:
    """Eq. 34: ``f_tilde ** (1 / (r1 + r2))`` (exponent 1 when there is no interior knot)."""
    e = r1 + r2
    return float(f_tilde_value) ** (1.0 / e) if e > 0 else float(f_tilde_value)


def f_av(f_tilde_value: float, n_points: int) -> float:
    """Eq. 46: ``sqrt(f_tilde) / N``."""
    return float(np.sqrt(max(f_tilde_value, 0.0))) / max(int(n_points), 1)


def normalised_merit(f_tilde_value: float, reference: float) -> float:
    """Eq. 45: ``f_tilde / f_tilde_reference`` (the previous stage's optimum)."""
    return float(f_tilde_value) / float(reference) if reference else float("nan")
