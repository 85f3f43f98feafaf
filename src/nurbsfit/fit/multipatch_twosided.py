"""The two-sided fit of a poly-NURBS: the surface pulled back onto the mesh where it bulges away from it.

A least-squares fit to the mesh's points sees one direction only, the distance from every point to the
surface.  Where no points hold a part of a patch (a part of the square that the parameter correction
let the points leave: a strip beside a seam, the rim of a squeezed cap) only the thin-plate smoothing
holds the surface there, and it may stand off the mesh by more than any point sees (issue 12: the
converged correction raised the surface-to-mesh max of femur_gfx from 0.49 to 1.87 % of the diagonal,
the mushroom's from 1.62 to 2.33 %, while the point-to-surface max stayed at 0.50 and 1.54 %).

The cure measured here is the other direction as data (:func:`two_sided_refit`): after the
correction, each round

1. samples every patch on an ``n x n`` grid of its square and finds each sample's nearest point on
   the mesh's triangles (:func:`mesh_closest_points`);
2. marks the samples farther from the mesh than the local data support explains: farther than
   ``support_factor`` (2, then 1: below) times the largest point-to-surface distance of the ``support_points`` (8)
   points of the patch nearest to the sample in uv (a neighbourhood as wide as the points are sparse),
   and farther than ``floor`` (3) times the RMS distance of all points (so that the samples of a
   well-held surface, which stand off the mesh by the fit's own error, are left alone; the tooth's
   worst sample, 1.62 %, lies where its worst points are, 1.36 %, so phase 1 leaves it and phase 2
   takes it);
3. adds the mesh points of the marked samples as data of the sample's patch, at the sample's own
   parameter (the foot point of the surface sample on the surface is the sample itself), with the
   data weight ``weight`` times the patch's points per sample (the same density per area of the
   square as the patch's own points); the points added in earlier rounds stay (they are points of
   the mesh), and a sample marked again takes its new nearest point with ``growth`` (2) times its
   last weight, at most ``max_weight`` (16): a fixed weight stalls where the smoothing balances the
   pull (mushroom: 2.33 -> 1.92 % and no further; growing, 1.50 %);
4. refits all patches at once (:func:`nurbsfit.fit.multipatch.fit_multipatch` with
   ``point_weights``; the same degrees, knots, weights and constraints, so seams stay exact and C1),
   the mesh's own points at their corrected parameters.

Two phases: first the mark threshold at ``support_factor[0]`` = 2 times the local support (the surface
farther from the mesh than its data could explain: the drift's strips), and when a round marks nothing
or stalls, at ``support_factor[1]`` = 1 (farther than its nearest points are: the surface overshooting
between them, the tooth's crown).  At most ``rounds`` (8) rounds in all; a round that comes less than
``stall`` (1 %) nearer the mesh ends a phase; a round that raises the points' RMS distance by more than
``rms_tol`` (3 %) or their largest distance at all (``max_tol`` 0; both on ``measure``, the pipeline's
distances to the poly-NURBS) is not kept: the first such round is refitted once with its added points
at half their weights (a guard this close to the line otherwise flips on rounding: penguin s>m 1.12 or
1.61 % from solves that differ in the last digits), a second ends the rounds; the kept round whose largest sample
distance is the smallest is returned.  The marking is a yes/no test per sample (two inputs that differ
by rounding can mark different samples at the threshold).

Measured (captured default runs after DOP-II, then this stage alone; % of the diagonal, point-to-surface
RMS / max, surface-to-mesh max; a loaded 2-core machine): femur_gfx 0.0815 / 0.502 / 1.87 ->
0.0810 / 0.427 / 0.50 (five rounds of phase 1, 408 points); mushroom 0.2450 / 1.540 / 2.33 -> 0.2476 /
1.536 / 1.50; penguin (26 patches) 0.0909 / 0.673 / 1.58 -> 0.0935 / 0.652 / 1.12 (the RMS guard
stops it after one round; at-uv residuals as the guard: 0.0956 / 0.615 / 1.03; no guard 0.0982 /
0.615 / 0.87); tooth 0.2649 / 1.359 / 1.62 -> 0.2657 / 1.161 / 1.33 (phase 1 marks nothing, phase 2
four rounds); duck unchanged (0.0799 / 0.899 / 0.81).  Tried and not kept: one phase at factor 1.5
(mushroom max 1.54 -> 1.61 %) or 1 (mushroom max 1.64 %, femur 0.56 %; with the max guard the
mushroom keeps nothing, 2.33 %); two correction rounds after the stage, the added points included
(penguin RMS 0.0956 -> 0.0921 %, but the drift comes back: femur s>m 0.50 -> 0.73 %, max 0.43 ->
0.59 %, mushroom s>m 1.50 -> 1.91 %); a minimum density instead (the points of a cell of a 30 x 30
grid of the square that the correction emptied put back at their map parameters, one refit): femur
0.0870 / 0.580 / 0.84, mushroom 0.2823 / 1.621 / 1.85 (15 x 15: 0.0836 / 0.685 / 1.46 and 0.2512 /
1.565 / 1.87) -- the held-back points pull tangentially, the mesh points at the samples' own
parameters do not.

Why points of the mesh at the sample's parameter, and not a minimum number of points per uv cell:
the mesh point nearest to a bulging sample lies (about) along the mesh's normal from it, so the pull
moves the surface towards the mesh without a tangential pull; a kept point density would hold the
parameters of points that want to leave (the correction's gain) and the tried growth limit of a
triangle per round measured that this costs the tooth RMS / max 0.265 / 1.36 -> 0.336 / 2.04 %.

The mesh's nearest points: the triangles around the ``k`` nearest vertices of each sample (a k-d
tree on the vertices), each triangle's exact closest point (Ericson, *Real-Time Collision Detection*
§5.1.5), vectorised; exact where the nearest triangle has one of those vertices (it does on any mesh
whose triangles are not much longer than the distance, which these fits are).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["mesh_closest_points", "surface_to_mesh", "two_sided_refit", "TWO_SIDED_ROUNDS", "TWO_SIDED_SAMPLES",
           "TWO_SIDED_WEIGHT", "TWO_SIDED_GROWTH", "TWO_SIDED_MAX_WEIGHT", "TWO_SIDED_SUPPORT_POINTS",
           "TWO_SIDED_SUPPORT_FACTOR", "TWO_SIDED_FLOOR", "TWO_SIDED_STALL",
           "TWO_SIDED_RMS_TOL", "TWO_SIDED_MAX_TOL"]

TWO_SIDED_ROUNDS = 8
"""Rounds of :func:`two_sided_refit` (each: sample, mark, add mesh points, refit), over all its phases."""

TWO_SIDED_SAMPLES = 61
"""Samples per direction and patch (bench_closed's surface-to-mesh measure uses 61 too)."""

TWO_SIDED_WEIGHT = 1.0
"""Data weight of an added mesh point, in units of the patch's points per sample."""

TWO_SIDED_GROWTH = 2.0
"""A sample marked again in a later round gets its (new) mesh point with this many times its last weight ..."""

TWO_SIDED_MAX_WEIGHT = 16.0
"""... at most this (in units of the patch's points per sample)."""

TWO_SIDED_SUPPORT_POINTS = 8
"""The local data support of a sample: the points of its patch whose parameters are the nearest to it."""

TWO_SIDED_STALL = 0.01
"""The rounds stop after one that brings the largest sample distance less than this share nearer the mesh."""

TWO_SIDED_RMS_TOL = 0.03
"""A round may raise the RMS distance of the mesh's own points by at most this share ..."""

TWO_SIDED_MAX_TOL = 0.0
"""... and their largest distance by at most this share (no rise: the point-to-surface max is an aim too)."""

TWO_SIDED_SUPPORT_FACTOR = (2.0, 1.0)
"""A sample is marked when its distance to the mesh is above this many times the largest distance of the
patch's points in its uv neighbourhood (one factor per phase: first 2, the surface farther than its data
could explain; then 1, farther than its nearest points are, under the guards) ..."""

TWO_SIDED_FLOOR = 3.0
"""... and above this many times the RMS distance of all points."""


def _closest_on_triangles(P, A, B, C):
    """Closest points of P (n, 3) on triangles (A, B, C) (n, 3) each (Ericson §5.1.5), vectorised."""
    ab, ac, ap = B - A, C - A, P - A
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = P - B
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = P - C
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        v = np.where(den != 0, vb / den, 0.0)
        w = np.where(den != 0, vc / den, 0.0)
        out = A + ab * v[:, None] + ac * w[:, None]          # inside the face
        # edges
        t_ab = np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0)
        e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t_ac = np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0)
        e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t_bc = np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
        e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    out = np.where(e_bc[:, None], B + (C - B) * t_bc[:, None], out)
    out = np.where(e_ac[:, None], A + ac * t_ac[:, None], out)
    out = np.where(e_ab[:, None], A + ab * t_ab[:, None], out)
    # vertices (last: they take precedence)
    out = np.where(((d6 >= 0) & (d5 <= d6))[:, None], C, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[:, None], B, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[:, None], A, out)
    return out


class _MeshQuery:
    """Nearest points on a triangle mesh (a k-d tree on the vertices, the triangles around the nearest)."""

    def __init__(self, vertices, faces, k: int = 6):
        from scipy.spatial import cKDTree

        self.X = np.asarray(vertices, dtype=np.float64)
        self.F = np.asarray(faces, dtype=np.int64)
        if self.X.ndim != 2 or self.X.shape[1] != 3 or self.F.ndim != 2 or self.F.shape[1] != 3 or not len(self.F):
            raise InputError(f"the mesh must be (V, 3) vertices and (F, 3) triangles, got {self.X.shape} and "
                             f"{self.F.shape}")
        self.tree = cKDTree(self.X)
        self.k = int(min(max(1, k), len(self.X)))
        nv = len(self.X)
        vf = np.repeat(np.arange(len(self.F)), 3)
        order = np.argsort(self.F.ravel(), kind="stable")
        self.vf = vf[order]
        self.start = np.searchsorted(self.F.ravel()[order], np.arange(nv + 1))

    def query(self, Q, chunk: int = 20000):
        from .multipatch_kernels import nearest_on_faces

        Q = np.ascontiguousarray(Q, dtype=np.float64)
        dist = np.empty(len(Q))
        near = np.empty((len(Q), 3))
        for s in range(0, len(Q), chunk):
            q = Q[s:s + chunk]
            _, kv = self.tree.query(q, k=self.k)
            kv = np.ascontiguousarray(np.asarray(kv, np.int64).reshape(len(q), -1))
            # every triangle around the k nearest vertices, the nearest point of each (numba: one pass, no
            # (samples x candidates) temporaries), the first of equal distances kept
            nearest_on_faces(q, self.X, self.F, kv, self.start, self.vf, dist[s:s + len(q)], near[s:s + len(q)])
        return dist, near


def mesh_closest_points(vertices, faces, points, *, k: int = 6):
    """Nearest points on a triangle mesh and their distances.

    Parameters
    ----------
    vertices : (V, 3);  faces : (F, 3) triangles;  points : (n, 3) query points
    k : int, the triangles around this many nearest vertices are tried per point

    Returns
    -------
    (dist (n,), nearest (n, 3))
    """
    return _MeshQuery(vertices, faces, k=k).query(points)


def _grid(n):
    t = np.linspace(0.0, 1.0, int(n))
    return np.stack(np.meshgrid(t, t, indexing="ij"), -1).reshape(-1, 2)


def surface_to_mesh(multipatch, vertices, faces, *, samples: int = TWO_SIDED_SAMPLES, query=None):
    """Distances from ``samples x samples`` samples per patch to the mesh (its triangles).

    Parameters
    ----------
    multipatch : MultiPatch;  vertices, faces : the mesh;  samples : int per direction
    query : a ``_MeshQuery`` to reuse (optional)

    Returns
    -------
    list of (samples², ) distance arrays, one per patch (grid order ``ij``: u outer, v inner)
    """
    q = query if query is not None else _MeshQuery(vertices, faces)
    uv = _grid(samples)
    return [q.query(np.asarray(s.evaluate(uv), float))[0] for s in multipatch.patches]


def _local_support(uv, d, samples_uv, k: int = 8):
    """(n,) the largest of ``d`` over the ``k`` points whose ``uv`` are nearest to each sample's
    (the local data support: as wide as the points are sparse; 0 where the patch has no points)."""
    from scipy.spatial import cKDTree

    uv = np.asarray(uv, float)
    if not len(uv):
        return np.zeros(len(samples_uv))
    k = int(min(k, len(uv)))
    _, idx = cKDTree(uv).query(np.asarray(samples_uv, float), k=k)
    return np.asarray(d, float)[np.asarray(idx).reshape(len(samples_uv), k)].max(axis=1)


def two_sided_refit(fit, points, uv, vertices, faces, *, degrees, knots, interfaces, continuity="C1",
                    smoothing=0.0, boundaries=(), weights=None, distances=None,
                    rounds: int = TWO_SIDED_ROUNDS, samples: int = TWO_SIDED_SAMPLES,
                    weight: float = TWO_SIDED_WEIGHT, growth: float = TWO_SIDED_GROWTH,
                    max_weight: float = TWO_SIDED_MAX_WEIGHT, support_factor: float = TWO_SIDED_SUPPORT_FACTOR,
                    support_points: int = TWO_SIDED_SUPPORT_POINTS, floor: float = TWO_SIDED_FLOOR,
                    stall: float = TWO_SIDED_STALL, rms_tol: float = TWO_SIDED_RMS_TOL, max_tol=TWO_SIDED_MAX_TOL, measure=None,
                    query=None):
    """Rounds of surface samples pulled to the mesh as extra data (module docstring).

    Parameters
    ----------
    fit : MultiPatchFit at ``uv`` (the corrected fit)
    points, uv : lists per patch of (N_i, 3) points and their (N_i, 2) parameters (kept)
    vertices, faces : the mesh (the same units as ``points``)
    degrees, knots, interfaces, continuity, smoothing, boundaries, weights : as for ``fit_multipatch``
    distances : optional list of (N_i,) point-to-surface distances of ``fit`` (default: each to its own patch,
        Newton from ``uv``)
    rounds, samples, weight, growth, max_weight, support_points, floor : module docstring
    support_factor : float or a sequence of floats, decreasing: the phases' mark thresholds (a phase ends
        when nothing is marked or a round stalls; the rounds are counted over all phases)
    stall : float, stop after a round whose largest sample distance is above ``1 - stall`` times the best before it
    rms_tol : float, a round whose RMS residual of the points (at ``uv``) is above ``1 + rms_tol`` times the
        input's is not kept, and ends the rounds
    max_tol : None or float, the same for the largest (None: not checked)
    measure : None or a callable ``measure(fit) -> list of (N_i,)`` point distances (e.g. to the poly-NURBS,
        :func:`nurbsfit.fit.multipatch.union_distances`) that the two checks use instead of the residuals

    Returns
    -------
    fit : MultiPatchFit of the round whose surface is nearest the mesh (largest sample distance; ``fit``
        itself when no sample was marked or no round came nearer)
    extra : list per patch of dict ``points`` (m_i, 3), ``uv`` (m_i, 2), ``weights`` (m_i,): the added data
        of that round's fit
    history : list of dict: round 0 the input, then one per refit: ``max`` (largest sample distance to the
        mesh of that fit), ``marked`` (samples marked on it), ``added`` (extra points of the next refit); the
        last entry ``best`` (index of the round returned), ``samples`` (n) and ``sample_distances`` (per patch
        the (n²,) distances of that round's samples to the mesh: :func:`surface_to_mesh` of the fit returned)
    """
    from .multipatch import fit_multipatch

    if not int(rounds) >= 0 or not int(samples) >= 2 or not int(support_points) >= 1:
        raise InputError(f"rounds must be >= 0, samples >= 2 and support_points >= 1, got {rounds}, {samples} and "
                         f"{support_points}", parameter="rounds")
    factors = tuple(float(f) for f in np.atleast_1d(support_factor))
    if not (float(weight) > 0 and factors and min(factors) > 0 and float(floor) >= 0 and float(growth) >= 1
            and float(max_weight) >= float(weight)):
        raise InputError(f"weight and support_factor must be > 0, floor >= 0, growth >= 1 and max_weight >= weight, "
                         f"got {weight}, {support_factor}, {floor}, {growth}, {max_weight}", parameter="weight")
    if not 0.0 <= float(stall) < 1.0:
        raise InputError(f"stall must be in [0, 1), got {stall}", parameter="stall")
    if not float(rms_tol) >= 0.0:
        raise InputError(f"rms_tol must be >= 0, got {rms_tol}", parameter="rms_tol")
    n = int(samples)
    q = query if query is not None else _MeshQuery(vertices, faces)
    grid = _grid(n)
    n_p = len(points)
    P = [np.asarray(p, float) for p in points]
    U = [np.asarray(u, float) for u in uv]
    if distances is None:
        from .distance import point_distances

        distances = [point_distances(s, P[i], U[i]) for i, s in enumerate(fit.multipatch.patches)]
    dall = np.concatenate([np.asarray(d, float) for d in distances])
    rms = float(np.sqrt(np.mean(dall * dall))) if dall.size else 0.0
    support = [_local_support(U[i], distances[i], grid, int(support_points)) for i in range(n_p)]
    # per patch and sample: the added mesh point (nan: none) and its weight (in the patch's points per sample)
    unit = [len(P[i]) / float(n * n) for i in range(n_p)]
    ex_p = [np.full((n * n, 3), np.nan) for _ in range(n_p)]
    ex_w = [np.zeros(n * n) for _ in range(n_p)]
    kw = dict(degrees=degrees, knots=knots, interfaces=interfaces, continuity=continuity, smoothing=smoothing,
              boundaries=boundaries, weights=weights)
    history = []
    best = (np.inf, 0, fit, [{"points": np.zeros((0, 3)), "uv": np.zeros((0, 2)), "weights": np.zeros(0)}] * n_p)
    best_before = np.inf
    best_samples = None
    phase = 0
    retried = False
    for r in range(int(rounds) + 1):
        marked, dmax = 0, 0.0
        near_of = []        # this fit's samples to the mesh, kept for a second marking on the same surface
        for i, s in enumerate(fit.multipatch.patches):
            d, near = q.query(np.asarray(s.evaluate(grid), float))
            near_of.append((d, near))
            dmax = max(dmax, float(d.max()))
            m = (d > factors[phase] * support[i]) & (d > float(floor) * rms)
            marked += int(m.sum())
            if r < int(rounds):
                # a sample marked again: its new nearest point, and a weight ``growth`` times the last one
                ex_w[i][m] = np.where(ex_w[i][m] > 0, np.minimum(ex_w[i][m] * float(growth), float(max_weight)),
                                      float(weight))
                ex_p[i][m] = near[m]
        # the mesh's own points: their distances (``measure``) or residuals at their parameters (an upper bound)
        if measure is not None:
            res_r = np.concatenate([np.asarray(x, float) for x in measure(fit)])
        else:
            res_r = np.concatenate([np.linalg.norm(np.asarray(s.evaluate(U[i]), float) - P[i], axis=1)
                                    for i, s in enumerate(fit.multipatch.patches)])
        rms_r = float(np.sqrt(np.mean(res_r * res_r))) if res_r.size else 0.0
        max_r = float(res_r.max()) if res_r.size else 0.0
        if r == 0:
            rms_0, max_0 = rms_r, max_r
        ok = r == 0 or (rms_r <= (1.0 + float(rms_tol)) * rms_0
                        and (max_tol is None or max_r <= (1.0 + float(max_tol)) * max_0))
        if ok and dmax < best[0]:
            best = (dmax, r, fit, best[3] if r == 0 else extra_prev)
            best_samples = [d_ for d_, _ in near_of]
        history.append({"max": dmax, "marked": marked, "rms_residual": rms_r, "max_residual": max_r,
                        "support_factor": factors[phase],
                        "added": int(sum(np.count_nonzero(w) for w in ex_w)) if r < int(rounds) else 0})
        # done: the last round, or one that cost the points more than ``rms_tol`` / ``max_tol`` (a harder pull
        # would cost more); nothing marked or a round that came no nearer the mesh than ``stall`` of the best
        # ends a phase (the next, lower support factor marks on the same surface in the next round)
        if not ok and not retried and r < int(rounds):
            # the round pulled too hard (the points' RMS or max rose past the guard): once, the same added
            # points at half their weights (a guard this close to the line flips on rounding otherwise)
            retried = True
            for i in range(n_p):
                ex_w[i] *= 0.5
            extra_prev = [{"points": e["points"], "uv": e["uv"], "weights": 0.5 * e["weights"]} for e in extra_prev]
            pw = [np.concatenate([np.ones(len(P[i])), extra_prev[i]["weights"]]) for i in range(n_p)]
            fit = fit_multipatch(pts, uvs, point_weights=pw, **kw)
            history[-1]["retried_at_half_weight"] = True
            continue
        if r == int(rounds) or not ok:
            break
        if not marked or (r > 0 and dmax > (1.0 - float(stall)) * best_before):
            if phase + 1 == len(factors):
                break
            phase += 1
            if not marked:
                # mark again on the same surface with the next factor (no refit without new points)
                for i in range(n_p):
                    d, near = near_of[i]
                    m = (d > factors[phase] * support[i]) & (d > float(floor) * rms)
                    ex_w[i][m] = np.where(ex_w[i][m] > 0, np.minimum(ex_w[i][m] * float(growth),
                                                                     float(max_weight)), float(weight))
                    ex_p[i][m] = near[m]
                    marked += int(m.sum())
                if not marked:
                    break
        best_before = best[0]
        sel = [np.flatnonzero(w > 0) for w in ex_w]
        extra_prev = [{"points": ex_p[i][sel[i]], "uv": grid[sel[i]], "weights": ex_w[i][sel[i]] * unit[i]}
                      for i in range(n_p)]
        pts = [np.vstack([P[i], extra_prev[i]["points"]]) for i in range(n_p)]
        uvs = [np.vstack([U[i], extra_prev[i]["uv"]]) for i in range(n_p)]
        pw = [np.concatenate([np.ones(len(P[i])), extra_prev[i]["weights"]]) for i in range(n_p)]
        fit = fit_multipatch(pts, uvs, point_weights=pw, **kw)
    history.append({"best": best[1], "samples": n, "sample_distances": best_samples})
    return best[2], best[3], history
