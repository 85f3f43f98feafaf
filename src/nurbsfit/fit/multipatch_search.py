"""Hybrid optimisation of a poly-NURBS as a whole (paper 1 §4, Eq. 40–44): the exploration phase.

Paper 1 §4 extends the genetic search of §3.2 to several patches: the degrees, knot counts
and knot values of all patches are design variables, but the directions that run along a
shared side must keep one degree and one knot vector (C0/C1 across the seam), so the
*independent* design variables are one ``(p_c, r_c, β_c)`` per class of coupled directions
(Eq. 40–44; :func:`~nurbsfit.fit.multipatch.direction_classes`, counted by
:func:`~nurbsfit.fit.multipatch.count_independent_design_variables`).  A cube layout of six
patches has three classes (the three belts of four faces).

Genotype (*choice*, the multi-class form of paper 1 Fig. 4): per class a degree gene and a
modular section of ``r_c`` knot genes β (Eq. 31, :func:`~nurbsfit.fit.search.knots_from_beta`);
:func:`~nurbsfit.fit.multipatch.expand_class_genes` turns it into per-patch degrees and knot
vectors (a member running against the class's reference direction gets the mirrored
vector).  The fitness is the total objective of ONE constrained least-squares solve of all
patches (:func:`~nurbsfit.fit.multipatch.fit_multipatch`, C1 by default) — the scan
objective of :mod:`nurbsfit.fit.objectives` summed over the patches:

    Φ = ( Σ_i |S_i(u_k) − Q_k|² / N + λ̂ Σ_i J_i ) / L_max² · n_free^½

with λ = λ̂ N / n_patches in the solve (one weight for all patches, as ``fit_multipatch`` takes;
λ̂ = ``SCAN_SMOOTHING``) and ``n_free`` the independent control points after the elimination
of the seam constraints (what the net really costs).

Why not ``erasmus`` itself: its genotype has exactly two modular sections (u and v of one
patch), and a layout has as many classes as it has (three for a cube, more for genus g).
The operators here are erasmus's, generalised to ``n`` sections: the ADP penalty of the
constraints (N/CP >= ``points_per_cp`` over all points and more, see :func:`poly_fitness`)
and the roulette wheel are :mod:`nurbsfit.fit.search`'s own functions; crossover swaps
whole class sections (uniform,
probability ½ each, *choice*: the sections of a class are one species gene); mutation moves
a degree to a neighbouring value, a knot gene in logit space by N(0, 0.5²) and inserts or
removes a knot (β = 0.5) with the chromosome-number probability.  Identical genotypes are
evaluated once.  Early stopping after ``patience`` generations without a relative gain of
``stop_tol``.  The individuals of the first generation include the uniform-knot fit of the
default degrees and knots, so the search never returns worse than the fixed default.

The deterministic phase (DOP-I, the knot values refined with the counts kept) is
:mod:`nurbsfit.fit.multipatch_refine` on :func:`poly_objective`; weights (DOP-II) are not refined.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

__all__ = ["PolyGenotype", "PolySearchResult", "poly_nurbs_search", "poly_fitness", "poly_objective"]


@dataclass(frozen=True, eq=False)
class PolyGenotype:
    """Degree and knot genes per class of coupled directions."""

    degrees: tuple
    betas: tuple

    def key(self) -> bytes:
        head = np.array(list(self.degrees) + [len(b) for b in self.betas], np.int64).tobytes()
        return head + b"".join(np.asarray(b, np.float64).tobytes() for b in self.betas)

    def interior_knots(self) -> list:
        from .search import knots_from_beta

        return [knots_from_beta(b) if len(b) else np.zeros(0) for b in self.betas]

    def to_dict(self) -> dict:
        return {"degrees": [int(p) for p in self.degrees], "n_interior_knots": [len(b) for b in self.betas],
                "interior_knots": [k.tolist() for k in self.interior_knots()]}


@dataclass(frozen=True, eq=False)
class PolySearchResult:
    """Outcome of :func:`poly_nurbs_search`.

    Attributes
    ----------
    best : PolyGenotype
    degrees, knots : per-patch degrees and knot vectors of the best (``expand_class_genes``)
    phi : float, its Φ;  info : dict of its fitness
    history : dict with per-generation ``best_phi``, ``mean_phi``, ``feasible``
    evaluations : int;  generations_run : int;  stop_reason : str;  seconds : float
    classes : the direction classes
    """

    best: PolyGenotype
    degrees: list
    knots: list
    phi: float
    info: dict
    history: dict
    evaluations: int
    generations_run: int
    stop_reason: str
    seconds: float
    classes: list = field(default_factory=list)


def poly_fitness(genotype, *, points, uv, classes, interfaces, continuity="C1", points_per_cp=8.0,
                 l_max=None, weight=None, min_patch_points_per_cp=2.0, min_net=6):
    """Φ of one genotype: one constrained solve of all patches (module docstring).

    Constraints (ADP penalty, summed violation): N / CP >= ``points_per_cp`` over all patches
    (CP counted per patch), N_i / CP_i >= ``min_patch_points_per_cp`` on every patch, and at
    least ``min_net`` control points per direction (a C1 net of 4-5 rows is all seam and
    first inner rows: the corners fold).

    Returns
    -------
    (phi, feasible, info) with ``info`` holding ``violation``, ``n_free``, ``rms`` (normalised
    units), ``f_tilde``
    """
    from .multipatch import expand_class_genes
    from .objectives import SCAN_PARSIMONY

    n_p = len(points)
    degs, kn = expand_class_genes(classes, n_p, list(genotype.degrees), genotype.interior_knots())
    viol = 0.0
    n = sum(len(p) for p in points)
    n_cp_all = 0
    for i in range(n_p):
        nu, nv = len(kn[i][0]) - degs[i][0] - 1, len(kn[i][1]) - degs[i][1] - 1
        n_cp_all += nu * nv
        viol += max(0.0, nu * nv * min_patch_points_per_cp / len(points[i]) - 1.0)   # each patch determined
        viol += max(0, min_net - nu) + max(0, min_net - nv)                         # no all-seam nets
    viol += max(0.0, n_cp_all * points_per_cp / n - 1.0)                            # N/CP over the poly-NURBS
    try:
        ft, info = _objective_of(points, uv, degs, kn, interfaces, continuity, weight, l_max)
    except Exception as exc:  # a singular system: infeasible, not an error of the search
        return float("inf"), False, {"violation": viol + 1.0, "reason": str(exc)[:200]}
    phi = ft * float(info["n_free"]) ** SCAN_PARSIMONY
    return phi, viol == 0.0, {"violation": viol, **info}


def _objective_of(points, uv, degs, kn, interfaces, continuity, weight, l_max):
    """f̃ and its figures of per-patch degrees and knot vectors: one constrained solve (module docstring)."""
    from .multipatch import fit_multipatch, patch_energy_matrix
    from .objectives import SCAN_SMOOTHING

    n_p = len(points)
    n = sum(len(p) for p in points)
    lam = float(SCAN_SMOOTHING if weight is None else weight) * n / n_p
    fit = fit_multipatch(points, uv, degrees=degs, knots=kn, interfaces=interfaces, continuity=continuity,
                         smoothing=lam)
    J = 0.0
    for i in range(n_p):
        E = patch_energy_matrix(kn[i], degs[i])
        X = fit.control_points[i].reshape(-1, 3)
        J += float(np.einsum("ij,ij->", X, E @ X))
    L = float(l_max) if l_max else 1.0
    ft = (fit.f / n + lam / n * J) / (L * L)
    return ft, {"n_free": int(fit.n_free), "rms": math.sqrt(fit.f / n), "f_tilde": ft}


def poly_objective(degrees, interior_knots, *, points, uv, classes, interfaces, continuity="C1", weight=None,
                   l_max=None):
    """f̃ of one degree and interior knot vector per class (no constraints, no parsimony factor).

    The objective of the knot refinement (:mod:`nurbsfit.fit.multipatch_refine`): Φ's f̃ of
    :func:`poly_fitness` for the knots given directly (not as knot genes).

    Returns
    -------
    (f_tilde, info) with ``info`` holding ``n_free``, ``rms`` (normalised units), ``f_tilde``
    """
    from .multipatch import expand_class_genes

    degs, kn = expand_class_genes(classes, len(points), [int(p) for p in degrees], list(interior_knots))
    return _objective_of(points, uv, degs, kn, interfaces, continuity, weight, l_max)


def _logit(x):
    return np.log(x / (1.0 - x))


def poly_nurbs_search(points, uv, layout, *, degree_range=(2, 5), knot_range=None, population: int = 16,
                      generations: int = 12, patience: int | None = 4, stop_tol: float = 1e-3,
                      points_per_cp: float = 8.0, continuity: str = "C1", seed: int = 0, start=None,
                      time_limit: float | None = None, l_max=None, bar=None) -> PolySearchResult:
    """Search degrees, knot counts and knot values of every class of coupled directions (module docstring).

    Parameters
    ----------
    points, uv : lists of (N_i, 3) and (N_i, 2) arrays per patch (the maps of the layout)
    layout : PatchLayout
    degree_range : (lo, hi), degrees of every class (default 2..5: at least C1 at the knots)
    knot_range : (lo, hi) interior knots per class; default 1 up to where the smallest member
        patch keeps N_i/CP_i >= 2, and at most 1.5 times the side of a net of N/CP = ``points_per_cp``
    population, generations, patience, stop_tol : the GA's size and stopping rule
    points_per_cp : float, the constraint N / CP >= this over all patches (ADP penalty)
    continuity : "C0" | "C1"
    seed : int, seed of ``numpy.random.default_rng``
    start : (degree, knots) of the individual seeded into the first generation (uniform knots)
    time_limit : float, seconds; the search stops after the generation that passes it
    l_max : float, L_max of the objective (default: the diameter of all points)
    bar : optional progress bar (``update(1)`` per generation)

    Returns
    -------
    PolySearchResult
    """
    from .multipatch import direction_classes, expand_class_genes
    from .objectives import diameter
    from .search import _penalise, _roulette

    t0 = time.perf_counter()
    lo_p, hi_p = (int(v) for v in degree_range)
    if not 1 <= lo_p <= hi_p <= 6:
        raise InputError(f"degree_range must satisfy 1 <= LO <= HI <= 6, got {lo_p} {hi_p}", parameter="degree_range")
    if population < 2 or generations < 1:
        raise InputError(f"population must be >= 2 and generations >= 1, got {population} and {generations}",
                         parameter="population")
    classes = direction_classes(layout)
    n_c = len(classes)
    n_i = [len(p) for p in points]
    r_hi = []
    n_tot = sum(n_i)
    for cls in classes:
        # upper bound: the members' patches keep N_i/CP_i >= 2 and the whole N/CP >= points_per_cp
        n_min = min(n_i[i] for (i, _, _) in cls["members"])
        side = int(min(math.sqrt(n_min / 2.0), math.sqrt(n_tot / (len(points) * points_per_cp)) * 1.5))
        r_hi.append(max(1, min(30, side - lo_p - 1)))
    if knot_range is not None:
        klo, khi = int(knot_range[0]), int(knot_range[1])
        if not 0 <= klo <= khi:
            raise InputError(f"knot_range must satisfy 0 <= LO <= HI, got {klo} {khi}", parameter="knot_range")
        r_lo, r_hi = [klo] * n_c, [khi] * n_c
    else:
        r_lo = [1] * n_c
    if l_max is None:
        l_max = diameter(np.concatenate(points))
    rng = np.random.default_rng(seed)
    cache: dict = {}
    n_eval = [0]

    def evaluate(g):
        k = g.key()
        if k not in cache:
            cache[k] = poly_fitness(g, points=points, uv=uv, classes=classes, interfaces=layout.interfaces,
                                    continuity=continuity, points_per_cp=points_per_cp, l_max=l_max)
            n_eval[0] += 1
        return cache[k]

    def symmetric(b):
        # a class reversed onto itself by a cycle needs a symmetric knot vector: mirror the genes
        r = len(b)
        out = np.array(b, float)
        out[r - r // 2:] = 1.0 - out[:r // 2][::-1] if r // 2 else out[r - r // 2:]
        if r % 2:
            out[r // 2] = 0.5
        return out

    def make(degs, betas):
        betas = [symmetric(b) if cls["symmetric"] else np.asarray(b, float) for b, cls in zip(betas, classes)]
        return PolyGenotype(degrees=tuple(int(p) for p in degs), betas=tuple(np.asarray(b, float) for b in betas))

    def random_individual():
        degs = rng.integers(lo_p, hi_p + 1, size=n_c)
        betas = [0.5 + rng.uniform(-0.1, 0.1, size=int(rng.integers(r_lo[c], r_hi[c] + 1))) for c in range(n_c)]
        return make(degs, betas)

    pop = []
    if start is not None:
        p0, r0 = int(start[0]), int(start[1])
        pop.append(make([p0] * n_c, [np.full(min(max(r0, r_lo[c]), r_hi[c]), 0.5) for c in range(n_c)]))
    while len(pop) < population:
        pop.append(random_individual())
    p_mut = 1.0 / population
    p_ch = [max((r_hi[c] - r_lo[c]) / population, p_mut) for c in range(n_c)]
    hist = {"best_phi": [], "mean_phi": [], "feasible": []}
    best, best_val, stall, reason = None, None, 0, "generations"
    gen = 0
    for gen in range(1, generations + 1):
        vals = [evaluate(g) for g in pop]
        phis = np.array([v[0] for v in vals])
        feas = np.array([v[1] for v in vals])
        viol = np.array([v[2].get("violation", 1.0) if not v[1] else 0.0 for v in vals])
        pen, _ = _penalise(phis, feas, viol)
        order = np.argsort(pen)
        cand = pop[int(order[0])]
        cval = vals[int(order[0])]
        improved = best is None or (cval[1] and (not best_val[1] or cval[0] < best_val[0] * (1 - stop_tol)))
        if best is None or (cval[1] and (not best_val[1] or cval[0] < best_val[0])):
            best, best_val = cand, cval
        stall = 0 if improved else stall + 1
        finite = phis[np.isfinite(phis)]
        hist["best_phi"].append(float(best_val[0]))
        hist["mean_phi"].append(float(finite.mean()) if len(finite) else float("inf"))
        hist["feasible"].append(int(feas.sum()))
        if bar is not None:
            bar.update(1)
        if patience is not None and stall >= patience:
            reason = "patience"
            break
        if time_limit is not None and time.perf_counter() - t0 > time_limit:
            reason = "time_limit"
            break
        if gen == generations:
            break
        # next generation: elite + children of roulette-selected parents
        new = [best]
        while len(new) < population:
            a, b = (pop[int(k)] for k in _roulette(rng, pen, 2))
            da, db = list(a.degrees), list(b.degrees)
            ba, bb = list(a.betas), list(b.betas)
            if rng.random() < 0.85:
                for c in range(n_c):
                    if rng.random() < 0.5:
                        da[c], db[c] = db[c], da[c]
                        ba[c], bb[c] = bb[c], ba[c]
            for degs, betas in ((da, ba), (db, bb)):
                for c in range(n_c):
                    if rng.random() < p_mut * 4:
                        degs[c] = int(np.clip(degs[c] + rng.choice([-1, 1]), lo_p, hi_p))
                    b = np.array(betas[c], float)
                    m = rng.random(len(b)) < max(p_mut, 1.0 / max(len(b), 1)) * 0.5
                    if m.any():
                        b[m] = 1.0 / (1.0 + np.exp(-(_logit(b[m]) + rng.normal(0.0, 0.5, m.sum()))))
                        b = np.clip(b, 0.001, 0.999)
                    if rng.random() < p_ch[c]:
                        if rng.random() < 0.5 and len(b) > r_lo[c]:
                            b = np.delete(b, int(rng.integers(len(b))))
                        elif len(b) < r_hi[c]:
                            b = np.insert(b, int(rng.integers(len(b) + 1)), 0.5)
                    betas[c] = b
                if len(new) < population:
                    new.append(make(degs, betas))
        pop = new
    degs, kn = expand_class_genes(classes, len(points), list(best.degrees), best.interior_knots())
    return PolySearchResult(best=best, degrees=degs, knots=kn, phi=float(best_val[0]), info=dict(best_val[2]),
                            history=hist, evaluations=n_eval[0], generations_run=gen, stop_reason=reason,
                            seconds=time.perf_counter() - t0, classes=classes)
