"""Objective functions and their normalisation constants (paper 1, Eq. 20, 34, 45, 46),
and the scale-free, size-free default objective of the search (``objective="scan"``).

* ``f``      (Eq. 20): sum over x, y, z of the squared residuals plus ``lambda * J``.
* ``f_tilde`` (Eq. 34): residuals divided by ``L_max`` plus ``lambda * J * K_max``.
* ``phi``    (Eq. 34): ``f_tilde ** (1 / (r1 + r2))``.
* ``f_av``   (Eq. 46): ``sqrt(f_tilde) / N``.

``L_max`` is the largest distance between two target points (the diameter of the point
set, exact: the farthest pair lies on the convex hull); ``K_max`` the largest magnitude of
the discrete Gaussian curvature of the tessellation (angle defect divided by the
barycentric area, Meyer et al. 2003), over interior vertices.

The two objectives of the search (``objective=`` of :func:`nurbsfit.fit.hybrid.hybrid_fit`)
-----------------------------------------------------------------------------------------
``"paper"`` (the reproduction mode) is Eq. 34 as written: f̃ *sums* the squared residuals
over the N points, with λ of Eq. 30, degrees 1–6 and the knot bound N/CP ≥ 3 of paper 1 §5.
On a scan of a few thousand points f̃ > 1 for any net that is not large, and then
Φ = f̃^(1/(r1+r2)) *falls* as knots are added: the parsimony pressure inverts and the
balance point moves to ever larger nets as N grows; λ of Eq. 30 falls as a knot span
shrinks, so the search can switch the smoothing off (on the ear λ ≈ 2e-10).

``"scan"`` (the default) keeps Eq. 34's data and smoothing terms and gives every term a meaning that
does not depend on the number of points, on the unit of length or on the knot values:

    f̃_s = ( Σ_k |S(u_k) − Q_k|² / N  +  λ̂ J ) / L_max²        (:func:`scan_f_tilde`)
    Φ_s = f̃_s · n_CP^β,   β = 1/2                              (:func:`scan_phi`)

* **Data term**: the *mean* squared residual over L_max² — a dimensionless accuracy that
  converges as the sampling gets denser (4× the points of the same surface: the same
  value), and is exactly invariant under a change of unit (points × s: residuals × s,
  L_max × s).  It pulls the search towards nets that follow the shape.
* **Smoothing term**: the thin-plate energy J (Eq. 21, 24; length² on the unit square)
  with a fixed dimensionless weight λ̂ (:data:`SCAN_SMOOTHING`, 1e-7).  In the
  least-squares solve (Eq. 27) this is λ = λ̂ N, the same for every knot vector and degree,
  so the search cannot switch it off by narrowing a span (as it does with Eq. 30), and the
  balance of fit against smoothness is the same for 1k and 100k points.  λ̂ = h⁴ damps
  oscillations of parameter wavelength below h ≈ 0.018 (a thin plate's smoothing length;
  a 5k-point scan has a point spacing of ~0.014 on the square): noise at the scale of the
  points is smoothed, the shape is not.  It keeps large nets from chasing the noise
  (the energy of a net that interpolates noise grows with the net).
* **Parsimony**: the factor n_CP^β (:data:`SCAN_PARSIMONY`).  Minimising log f̃_s + β log n_CP,
  a net grows while 1 % more control points lower f̃_s by more than β %: with β = 1/2, a
  net of 4× the control points (half the knot spacing) must halve f̃_s.  A fit that
  converges (smooth shape, error of order h^(p+1), f̃_s falling like n_CP^-(p+1), p + 1 ≥ 3)
  passes easily; noise and parametrization error (f̃_s flat) do not, so the balance point
  is where the error curve flattens, which depends on the shape, not on N or the unit.
  Of two nets with the same error the smaller wins, and a degree costs control points
  like a knot does.  *Why not the paper's exponent*: with f̃_s < 1 (always, for a mean
  dimensionless error), f̃_s^(1/(r1+r2)) or f̃_s^(1/(n_u+n_v)) tends to 1 as the net grows
  whatever the error, so the smallest net wins (measured on the ear, femur4_patch0 and
  face_fran_cut with uniform knots: 16 control points, RMS 4 % of L_max on the ear); with
  β = 1 (first-order convergence demanded) the ear and the femur patch also get 16.
* Defaults that come with it (CAD grade, :func:`search_defaults`): degrees 2–6 (no creases
  at the knots: at least C¹), and knot counts up to where N/CP ≥ 8
  (:func:`nurbsfit.fit.search.default_knot_range` with ``points_per_cp=8, p_lb=2``).

The search (MEP) minimises Φ_s with λ = λ̂ N; with K_max = 1/L_max² and λ = λ̂ N, Eq. 34's
f̃ equals N f̃_s, a constant multiple at fixed data.  After the species is chosen, the
refinement (DOP-I, DOP-II, the parameter correction) keeps this f̃ but re-chooses λ for
each fit by the *roughness cap* of :func:`nurbsfit.fit.hybrid.hybrid_fit`: the smallest λ
whose thin-plate energy is no higher than that of uniform-knot, λ = 0 least squares of the
same net (:func:`nurbsfit.fit.refine.capped_lambda`).  λ̂ N is the right *search* weight
(one λ for every species, so that species compare fairly and a narrow span cannot switch
the smoothing off), but at a fixed net it is not the right *fit* weight: it leaves energy
unused on the ear (J 0.55× that of plain least squares, RMS 0.54×) and on a 24-CP net it
damps nothing (femur4_patch0: J 7.7×).  Both are dimensionless rules, so the result stays
scale- and size-free.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "diameter", "gaussian_curvature", "max_gaussian_curvature", "f_tilde", "phi", "f_av",
    "normalised_merit", "parse_k_max", "resolve_k_max",
    "OBJECTIVES", "SCAN_SMOOTHING", "SCAN_PARSIMONY", "check_objective", "scan_lambda", "scan_f_tilde", "scan_phi",
    "objective_values", "search_defaults", "default_smoothing", "smoothness", "scan_problem",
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


# ---------------------------------------------------------------------- the scan objective
#: the objectives of the search: ``"scan"`` (default, scale- and size-free), ``"paper"`` (Eq. 34 as written)
OBJECTIVES = ("scan", "paper")

#: λ̂ of the scan objective: the dimensionless thin-plate weight (λ = λ̂ N in Eq. 27)
SCAN_SMOOTHING = 1e-7

#: β of the scan objective: Φ_s = f̃_s · n_CP^β
SCAN_PARSIMONY = 0.5


def check_objective(objective) -> str:
    """The objective's name, checked (``"scan"`` or ``"paper"``).

    Raises
    ------
    InputError
        for another value.
    """
    from ..errors import InputError

    if objective not in OBJECTIVES:
        raise InputError(f"objective must be one of {', '.join(OBJECTIVES)} (scan: the scale- and size-free "
                         f"default; paper: Eq. 34 as published), got {objective!r}", parameter="objective")
    return objective


def scan_lambda(n_points: int, weight: float = SCAN_SMOOTHING) -> float:
    """λ of Eq. 27 for the scan objective: ``λ̂ N``, so that ``f / N = mean residual² + λ̂ J``."""
    return float(weight) * int(n_points)


def default_smoothing(objective: str, n_points: int):
    """The smoothing of Eq. 27 that goes with an objective: ``λ̂ N`` (scan) or ``"paper"`` (Eq. 30)."""
    return scan_lambda(n_points) if check_objective(objective) == "scan" else "paper"


def scan_f_tilde(f: float, n_points: int, l_max: float) -> float:
    """f̃_s = f / (N L_max²), ``f`` = Σ residual² + λ J of Eq. 20 (module docstring).

    With λ = λ̂ N (:func:`scan_lambda`) this is ``(mean residual² + λ̂ J) / L_max²``.
    """
    return float(f) / (max(int(n_points), 1) * float(l_max) ** 2)


def scan_phi(f_tilde_value: float, degrees, interior, beta: float = SCAN_PARSIMONY) -> float:
    """Φ_s = f̃_s · n_CP^β, ``n_CP = (r1 + p1 + 1)(r2 + p2 + 1)`` (module docstring)."""
    n_cp = 1
    for p, r in zip(degrees, interior):
        n_cp *= int(r) + int(p) + 1
    return float(f_tilde_value) * float(n_cp) ** float(beta)


def objective_values(objective: str, *, f: float, f_tilde_paper: float, phi_paper: float, n_points: int,
                     l_max: float, degrees, interior) -> tuple:
    """(f̃, Φ) of an objective from what a least-squares solve returns.

    Parameters
    ----------
    objective : "scan" or "paper"
    f : float, Eq. 20 (``LSQSolution.f``)
    f_tilde_paper, phi_paper : float, Eq. 34 as the solve computed them (returned for ``"paper"``)
    n_points : int
    l_max : float
    degrees, interior : (p1, p2), (r1, r2)

    Returns
    -------
    (float, float); ``(inf, inf)`` where the solve failed (``f`` not finite).
    """
    if objective == "paper":
        return float(f_tilde_paper), float(phi_paper)
    if not (np.isfinite(f) and np.isfinite(f_tilde_paper)) or f < 0:
        return float("inf"), float("inf")
    ft = scan_f_tilde(f, n_points, l_max)
    return ft, scan_phi(ft, degrees, interior)


def search_defaults(objective: str, n_points: int) -> dict:
    """Default ``degree_range`` and ``knot_range`` of the search for an objective.

    ``"paper"``: degrees 1–6, knots up to N/CP ≥ 3 (paper 1 §5); ``"scan"``: degrees 2–6
    (at least C¹ at every knot, no creases) and knots up to N/CP ≥ 8.
    """
    from .search import default_knot_range

    if check_objective(objective) == "paper":
        return {"degree_range": (1, 6), "knot_range": default_knot_range(n_points)}
    return {"degree_range": (2, 6), "knot_range": default_knot_range(n_points, points_per_cp=8, p_lb=2)}


def smoothness(surface, energy: float | None, l_max: float) -> dict:
    """How smooth a surface is, for summary.json: degrees, continuity at the knots, thin-plate energy.

    Parameters
    ----------
    surface : Surface
    energy : float or None, J = Σ over x, y, z of Xᵀ E X (Eq. 21, 24; ``LSQSolution.energy``)
    l_max : float, L_max (for the dimensionless energy J / L_max²)

    Returns
    -------
    dict: ``degrees``, ``continuity`` (per direction the order k of C^k at the interior knots,
    ``p − m`` for the largest multiplicity m; ``p`` when there is no interior knot, meaning a
    polynomial), ``thin_plate_energy`` and ``thin_plate_energy_rel`` (J / L_max²).
    """
    cont = []
    for t, p in zip(surface.knots, surface.degrees):
        t = np.asarray(t, dtype=float)
        inner = t[p + 1:len(t) - p - 1]
        if inner.size:
            _, m = np.unique(inner, return_counts=True)
            cont.append(int(p - m.max()))
        else:
            cont.append(int(p))
    out = {"degrees": [int(d) for d in surface.degrees], "continuity": cont}
    if energy is not None and np.isfinite(energy):
        out["thin_plate_energy"] = float(energy)
        out["thin_plate_energy_rel"] = float(energy) / float(l_max) ** 2
    return out


def scan_problem(problem):
    """The same prepared least-squares problem with K_max = 1/L_max² (shared read-only data).

    Its solves give Eq. 34's f̃ = f / L_max² = N f̃_s, so the DOP models built from it
    (:func:`nurbsfit.fit.refine.model_for`) minimise the scan objective.
    """
    import copy

    prob = copy.copy(problem)
    prob.k_max = 1.0 / float(problem.l_max) ** 2
    prob.__setstate__(prob.__getstate__())  # own work arrays and v-sorted cache
    prob._uniform_lam = {}
    return prob
