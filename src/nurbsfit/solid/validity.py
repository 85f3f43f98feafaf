"""Make a B-spline volume valid: maximise the minimal det J coefficient (paper 2, §3).

The problem (paper 2, Eq. 5)

    min_{beta, X}  -beta   s.t.  beta - J_i(X) <= 0,  X in the bounding box of the
                                                      boundary control net,

over the interior control points ``X``, where ``J_i`` are the Bézier/B-spline
coefficients of det J (:mod:`nurbsfit.solid.jacobian`), is solved with SciPy's
SLSQP and the exact gradients of the coefficients.  The techniques of §3.2 can be
switched on and off:

* ``"D"`` divide and conquer (§3.2.2, Lemma 4): invalid Bézier elements are split
  into separable groups, i.e. groups whose sets of influencing *free* control points
  are disjoint; each group is a sub-problem over those control points only, with the
  coefficients of every element they influence as constraints.  A group that cannot
  be made valid is retried with its element set grown by one layer.
* ``"C"`` constraint aggregation (§3.2.3, Eq. 13-14): the coefficients are sorted by
  value and aggregated into blocks of ``M/L`` in [300, 1000] coefficients by the
  Kreisselmeier-Steinhauser function ``G_k = -1/P ln sum exp(-P J_i)`` (a lower bound
  of the block minimum), with ``P`` adapted in [5, 25] (start at 25, halved after an SLSQP
  failure).
* ``"H"`` hierarchical coarse-to-fine optimisation (§3.2.4): coarser levels halve the
  elements per direction; a coarse level's control net is the L2 projection of the
  fine one that interpolates the ends of each direction, so its faces are the
  projections of the fine faces minimising Eq. 15 (with compatible edges).  The valid
  coarse solid is refined by knot insertion, its boundary replaced by the fine
  boundary, and optimised again.

As in §6 the coefficients are scaled by ``alpha = gamma / -min J_i`` (gamma = 6)
before each solve.  The variables are the displacements of the free points divided by
each point's distance to its grid neighbours (so SLSQP's initial identity Hessian has
the right scale), and every SLSQP run moves a point by at most that distance (move
limits; a run that ends on them is re-centred and repeated while it makes progress).
A group whose own points cannot make it valid (no progress) is grown by one layer of
elements and solved again.  The optimisation stops as soon as every coefficient that the
interior control points influence exceeds ``margin * J_ref`` (``J_ref`` = the volume
of the solid per unit parameter volume).  Coefficients on the twelve edges of the
volume depend on the boundary surfaces only (§3.1): they are not constraints, and are
accepted when zero (degenerate edges, as in the paper's Fig. 1(d)) but reported.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConvergenceWarning, InputError
from .jacobian import _JacobianModel, _edge_negative, _edge_tolerance, _model, _subdivided_bounds, _volume_data

__all__ = ["ValidityResult", "make_valid"]

_TECHNIQUES = ("O", "C", "D", "H")


@dataclass(frozen=True)
class ValidityResult:
    """Outcome of :func:`make_valid`.

    Attributes
    ----------
    volume : Volume, the optimised volume (the input when nothing was done)
    success : bool, every det J coefficient positive (edges: non-negative)
    min_coefficient : float, smallest det J Bézier coefficient of ``volume`` (Lemma 3 bound)
    n_invalid_before, n_invalid_after : int, invalid Bézier elements before / after
    seconds : float, wall time
    iterations : int, SLSQP iterations over all sub-problems and levels
    message : str
    techniques : tuple of str, the techniques used ("O" alone = plain)
    min_interior_coefficient : float, smallest coefficient the interior points influence
    min_edge_coefficient : float, smallest coefficient on the volume's edges (fixed)
    certified_min : float, lower bound of det J after subdividing the Bernstein form of
        elements with non-positive coefficients (>= min_coefficient)
    margin : float, the absolute threshold the interior coefficients had to exceed
    subproblems : tuple of dict, one per SLSQP sub-problem (level, sizes, time, outcome)
    """

    volume: object
    success: bool
    min_coefficient: float
    n_invalid_before: int
    n_invalid_after: int
    seconds: float
    iterations: int
    message: str
    techniques: tuple = ()
    min_interior_coefficient: float = float("nan")
    min_edge_coefficient: float = float("nan")
    certified_min: float = float("nan")
    margin: float = 0.0
    subproblems: tuple = field(default_factory=tuple)

    def to_dict(self) -> dict:
        """JSON-ready summary (without the volume)."""
        return {
            "success": bool(self.success),
            "min_coefficient": float(self.min_coefficient),
            "min_interior_coefficient": float(self.min_interior_coefficient),
            "min_edge_coefficient": float(self.min_edge_coefficient),
            "certified_min": float(self.certified_min),
            "n_invalid_before": int(self.n_invalid_before),
            "n_invalid_after": int(self.n_invalid_after),
            "seconds": float(self.seconds),
            "iterations": int(self.iterations),
            "techniques": list(self.techniques),
            "margin": float(self.margin),
            "message": self.message,
            "subproblems": [dict(s) for s in self.subproblems],
        }


def _parse_techniques(techniques) -> tuple:
    if techniques is None:
        techniques = ()
    if isinstance(techniques, str):
        s = techniques.replace("+", ",").replace(" ", "").upper()
        items = [c for c in (s.split(",") if "," in s else list(s)) if c]
    else:
        items = [str(t).strip().upper() for t in techniques]
    bad = [t for t in items if t not in _TECHNIQUES]
    if bad:
        raise InputError(
            f"unknown technique(s) {bad}; expected a combination of 'D' (divide and conquer), "
            f"'C' (constraint aggregation), 'H' (hierarchical) or 'O' (plain), e.g. ('D', 'C', 'H')")
    tech = {t for t in items if t != "O"}
    if "O" in items and tech:
        raise InputError(f"technique 'O' (plain optimisation) cannot be combined with {sorted(tech)}")
    return tuple(t for t in ("D", "C", "H") if t in tech) or ("O",)


# ----------------------------------------------------------------------------------
# state shared by the sub-problems of one level
# ----------------------------------------------------------------------------------
class _Level:
    """One knot layout: model, free mask, bounds, constraint bookkeeping."""

    def __init__(self, model: _JacobianModel, cp: np.ndarray, j_ref: float, margin_abs: float):
        self.model = model
        shape = model.n_control
        free = np.zeros(shape, dtype=bool)
        free[1:-1, 1:-1, 1:-1] = True
        self.free = free.ravel()
        bnd = cp.reshape(-1, 3)[~self.free]
        self.lo = bnd.min(axis=0)
        self.hi = bnd.max(axis=0)
        self.center = 0.5 * (self.lo + self.hi)
        self.length = float(np.linalg.norm(self.hi - self.lo)) or 1.0
        self.all_el = np.arange(model.n_elements)
        self.loc = model.local_control_indices(self.all_el)         # (n_el, L)
        self.edge = model.edge_mask(self.all_el)                    # (n_el, S)
        self.gidx = model.global_coefficient_index(self.all_el)     # (n_el, S)
        self.j_ref = j_ref
        self.margin_abs = margin_abs

    def classify(self, J: np.ndarray):
        """Invalid elements: ``(fixable, edge_bad, uncertified)``, three (n_el,) bool arrays.

        ``fixable``: a coefficient the interior points influence is ``<= margin``.
        ``edge_bad``: det J restricted to an edge of the volume (fixed by the boundary
        surfaces) is not certified non-negative, even after subdividing its Bernstein form.
        ``uncertified``: otherwise fine, but a negative edge coefficient remains and
        subdividing the whole element does not certify ``det J >= 0`` either.
        """
        tol = _edge_tolerance(J)
        m = self.model
        fixable = (np.where(self.edge, np.inf, J) <= self.margin_abs).any(axis=1)
        neg = np.flatnonzero((np.where(self.edge, J, np.inf) < -tol).any(axis=1))
        edge_bad = np.zeros(J.shape[0], dtype=bool)
        uncert = np.zeros(J.shape[0], dtype=bool)
        if neg.size:
            edge_bad[neg] = _edge_negative(m, neg, J[neg], tol)
            rest = neg[~edge_bad[neg] & ~fixable[neg]]
            if rest.size:
                lower, _ = _subdivided_bounds(J[rest].reshape((-1,) + m.coef_shape), 4, 0.0)
                uncert[rest] = lower < -tol
        return fixable, edge_bad, uncert

    def invalid(self, J: np.ndarray) -> np.ndarray:
        fixable, edge_bad, uncert = self.classify(J)
        return fixable | edge_bad | uncert

    def summary(self, J: np.ndarray) -> dict:
        inner = J[~self.edge]
        edge = J[self.edge]
        fixable, edge_bad, uncert = self.classify(J)
        neg = np.flatnonzero(J.min(axis=1) <= 0)
        cert = float(J.min())
        if neg.size:
            lower, _ = _subdivided_bounds(J[neg].reshape((-1,) + self.model.coef_shape), 4, 0.0)
            cert = min(float(lower.min()), float(np.delete(J, neg, axis=0).min()) if neg.size < J.shape[0] else np.inf)
        return {
            "min": float(J.min()),
            "min_interior": float(inner.min()) if inner.size else float("inf"),
            "min_edge": float(edge.min()) if edge.size else float("inf"),
            "certified_min": cert,
            "n_invalid": int((fixable | edge_bad | uncert).sum()),
            "n_fixable": int(fixable.sum()),
            "n_edge_bad": int(edge_bad.sum()),
        }


def _reference_jacobian(model: _JacobianModel, J: np.ndarray) -> float:
    """Volume per unit parameter volume: mean det J (Bernstein mean = element average)."""
    vol = np.ones(model.n_el)
    for d, e in enumerate(model.ext):
        shape = [1, 1, 1]
        shape[d] = -1
        vol = vol * e.h.reshape(shape)
    vol = vol.ravel()
    mean = float(np.abs(np.sum(J.mean(axis=1) * vol) / vol.sum()))
    med = float(np.median(np.abs(J)))
    return max(mean, med, np.finfo(float).tiny)


# ----------------------------------------------------------------------------------
# one sub-problem: a set of free control points and the coefficients they influence
# ----------------------------------------------------------------------------------
class _SubProblem:
    def __init__(self, level: _Level, cp: np.ndarray, free_idx: np.ndarray):
        m = level.model
        self.level = level
        self.m = m
        self.cp = cp.reshape(-1, 3).copy()
        self.free_idx = np.asarray(free_idx, dtype=np.int64)
        nf = self.free_idx.size
        self.nx = 3 * nf
        col_of = np.full(self.cp.shape[0], -1, dtype=np.int64)
        col_of[self.free_idx] = np.arange(nf)
        local_cols = col_of[level.loc]                                   # (n_el, L)
        self.elements = np.flatnonzero((local_cols >= 0).any(axis=1))
        S = m.n_coef_el
        g = level.gidx[self.elements].ravel()
        cand = np.flatnonzero(~level.edge[self.elements].ravel())
        # recomposed (C0) form: one representative per shared coefficient
        _, first = np.unique(g[cand], return_index=True)
        sel = np.sort(cand[first])
        self.sel_e = sel // S           # position in self.elements
        self.sel_s = sel % S
        self.M = sel.size
        lc = local_cols[self.elements]                                   # (ne, L)
        mi, li = np.nonzero(lc[self.sel_e] >= 0)
        self.ent_m, self.ent_l = mi, li
        self.ent_col = lc[self.sel_e[mi], li]
        self._cache_key = None
        self.P0 = self.cp[self.free_idx].copy()
        self.h = self.spacing()

    def spacing(self) -> np.ndarray:
        """(n_free,) mean distance of each free point to its grid neighbours."""
        shape = self.m.n_control
        P = self.cp.reshape(shape + (3,))
        ijk = np.array(np.unravel_index(self.free_idx, shape)).T
        tot = np.zeros(self.free_idx.size)
        cnt = np.zeros(self.free_idx.size)
        for d in range(3):
            for step in (-1, 1):
                nb = ijk.copy()
                nb[:, d] += step
                ok = (nb[:, d] >= 0) & (nb[:, d] < shape[d])
                dist = np.linalg.norm(P[tuple(nb[ok].T)] - P[tuple(ijk[ok].T)], axis=1)
                tot[ok] += dist
                cnt[ok] += 1
        sp = tot / np.maximum(cnt, 1)
        return np.maximum(sp, 1e-3 * float(np.median(sp)) if sp.size else 1.0)

    # -- evaluation -------------------------------------------------------------------
    # variables: x = (P - P0) / h per free point, h its spacing to the grid neighbours, so
    # that the coefficients' curvature is O(1) in x (SLSQP starts from an identity Hessian)
    def set_x(self, x: np.ndarray):
        P = self.cp.copy()
        P[self.free_idx] = self.P0 + x.reshape(-1, 3) * self.h[:, None]
        return P

    def x0(self) -> np.ndarray:
        return np.zeros(self.nx)

    def to_x(self, points: np.ndarray) -> np.ndarray:
        """(n_free, 3) positions -> variables."""
        return ((points - self.P0) / self.h[:, None]).ravel()

    def evaluate(self, x: np.ndarray, gradient: bool):
        key = (x.tobytes(), gradient)
        if self._cache_key is not None and (self._cache_key[0] == key[0]) and (self._cache_key[1] or not gradient):
            return self._cache_val
        P = self.set_x(x)
        if gradient:
            J, G = self.m.coefficients(P, self.elements, gradient=True)
            J = J.reshape(self.elements.size, -1)[self.sel_e, self.sel_s]
            vals = G[self.sel_e[self.ent_m], self.sel_s[self.ent_m], :, self.ent_l] * self.h[self.ent_col, None]
            out = (J, vals)
        else:
            J = self.m.coefficients(P, self.elements).reshape(self.elements.size, -1)[self.sel_e, self.sel_s]
            out = (J, None)
        self._cache_key, self._cache_val = key, out
        return out

    def gradient_subset(self, x: np.ndarray, rows: np.ndarray):
        """Gradient entries of the constraints ``rows`` (bool (M,)) only.

        Only the elements holding one of those coefficients are differentiated (the KS
        weights of most coefficients underflow, so their rows do not matter).

        Returns (entry indices into ent_m/ent_col, values (K', 3)).
        """
        P = self.set_x(x)
        els = np.unique(self.sel_e[rows])
        ent = np.flatnonzero(rows[self.ent_m])
        if els.size == 0:
            return ent, np.zeros((0, 3))
        _, G = self.m.coefficients(P, self.elements[els], gradient=True)
        pos = np.full(self.elements.size, -1, dtype=np.int64)
        pos[els] = np.arange(els.size)
        em = self.ent_m[ent]
        vals = G[pos[self.sel_e[em]], self.sel_s[em], :, self.ent_l[ent]] * self.h[self.ent_col[ent], None]
        return ent, vals

    def dense_jacobian(self, vals: np.ndarray, scale: float) -> np.ndarray:
        out = np.zeros((self.M, self.nx))
        cols = 3 * self.ent_col[:, None] + np.arange(3)[None, :]
        out[self.ent_m[:, None], cols] = vals * scale
        return out


def _ks(values: np.ndarray, starts: np.ndarray, P: float):
    """Block KS aggregation (paper 2, Eq. 14) of contiguous blocks; returns (G, weights)."""
    mins = np.minimum.reduceat(values, starts)
    counts = np.diff(np.append(starts, values.size))
    mrep = np.repeat(mins, counts)
    e = np.exp(-P * (values - mrep))
    s = np.add.reduceat(e, starts)
    G = mins - np.log(s) / P
    w = e / np.repeat(s, counts)
    return G, w


def _solve_subproblem(sub: _SubProblem, *, aggregate: bool, gamma: float, block_size: int,
                      ks_penalty: tuple, max_iterations: int, stop_abs: float, deadline: float | None,
                      memory_limit: float, rounds: int = 8, move_limit: float = 1.0):
    """Maximise beta s.t. beta <= J_i (or <= G_k) over the sub-problem's free points (Eq. 5).

    Returns (control points (n, 3), info dict).
    """
    from scipy.optimize import minimize

    t0 = time.perf_counter()
    level = sub.level
    x = sub.x0()
    J0, _ = sub.evaluate(x, False)
    info = {"n_free": int(sub.free_idx.size), "n_elements": int(sub.elements.size),
            "n_constraints": int(sub.M), "min_before": float(J0.min()) if sub.M else float("inf"),
            "iterations": 0, "blocks": 0, "rounds": 0, "success": False, "status": ""}
    if sub.M == 0 or J0.min() > stop_abs:
        info.update(success=True, min_after=info["min_before"], seconds=0.0, status="already valid")
        return sub.set_x(x), info
    n_var = sub.nx + 1
    nf = sub.free_idx.size
    lb = np.append(sub.to_x(np.broadcast_to(level.lo, (nf, 3))), -np.inf)
    ub_x = sub.to_x(np.broadcast_to(level.hi, (nf, 3)))
    x = np.clip(x, lb[:-1], ub_x)
    best_x, best_min = x.copy(), float(J0.min())
    # move limits: each round may move a point by a fraction of its distance to its grid
    # neighbours (SLSQP's first steps on the cubic coefficients are otherwise far too long)
    delta = move_limit
    P = float(ks_penalty[1])
    total_it = 0
    for rnd in range(max(rounds, 1)):
        J, _ = sub.evaluate(x, False)
        jmin = float(J.min())
        if jmin > stop_abs:
            break
        alpha = gamma / max(-jmin, level.margin_abs)
        cap = alpha * 0.1 * level.j_ref        # beta's upper bound (scaled units)
        if aggregate:
            order = np.argsort(J, kind="stable")
            n_blocks = max(1, int(np.ceil(sub.M / block_size)))
            bs = int(np.ceil(sub.M / n_blocks))
            blk_of = np.empty(sub.M, dtype=np.int64)
            blk_of[order] = np.arange(sub.M) // bs
            starts = np.arange(0, sub.M, bs)
            n_cons = starts.size
            # permutation to make blocks contiguous
            perm = order
            ent_blk = blk_of[sub.ent_m]
            flat_idx = ent_blk[:, None] * sub.nx + 3 * sub.ent_col[:, None] + np.arange(3)[None, :]
            info["blocks"] = int(n_cons)
        else:
            n_cons = sub.M
            if 2.0 * n_cons * n_var * 8 > memory_limit:
                info.update(status=f"memory insufficient: {n_cons} constraints x {n_var} variables "
                                   f"need ~{2 * n_cons * n_var * 8 / 1e9:.1f} GB (limit {memory_limit / 1e9:.1f} GB)",
                            min_after=best_min, seconds=time.perf_counter() - t0)
                return sub.set_x(best_x), info

        def cons_fun(z, _P=P):  # noqa: B023
            Jz, _ = sub.evaluate(z[:-1], False)
            if aggregate:
                G, _w = _ks(alpha * Jz[perm], starts, _P)
                return G - z[-1]
            return alpha * Jz - z[-1]

        def cons_jac(z, _P=P):  # noqa: B023
            if aggregate:
                Jz, _ = sub.evaluate(z[:-1], False)
                _G, w = _ks(alpha * Jz[perm], starts, _P)
                wi = np.empty(sub.M)
                wi[perm] = w
                ent, vals = sub.gradient_subset(z[:-1], wi > 1e-14)
                data = (wi[sub.ent_m[ent], None] * vals * alpha).ravel()
                A = np.bincount(flat_idx[ent].ravel(), weights=data, minlength=n_cons * sub.nx).reshape(n_cons, sub.nx)
            else:
                Jz, vals = sub.evaluate(z[:-1], True)
                A = sub.dense_jacobian(vals, alpha)
            return np.hstack([A, -np.ones((A.shape[0], 1))])

        state = {"best": None, "hist": [], "stalled": False}

        def callback(xk):
            Jz, _ = sub.evaluate(xk[:-1], False)
            mz = float(Jz.min())
            if mz > stop_abs:
                state["best"] = xk.copy()
                raise StopIteration
            if deadline is not None and time.perf_counter() > deadline:
                raise StopIteration
            hist = state["hist"]
            hist.append(mz)
            if mz >= max(hist):
                state["best"] = xk.copy()
            # stalled: the best value of the last `window` iterations barely beats the one before
            window = 8
            if len(hist) > 2 * window:
                gain = max(hist[-window:]) - max(hist[:-window])
                if gain < 0.02 * (stop_abs - hist[0]):
                    state["stalled"] = True
                    raise StopIteration

        c0 = cons_fun(np.concatenate([x, [0.0]]))
        beta0 = min(float(c0.min()), cap)
        z0 = np.concatenate([x, [beta0]])
        lo_r = np.maximum(lb[:-1], x - delta)
        hi_r = np.minimum(ub_x, x + delta)
        bounds = list(zip(np.append(lo_r, -np.inf), np.append(hi_r, cap)))
        min_round_start = jmin
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(lambda z: -z[-1], z0, jac=lambda z: np.concatenate([np.zeros(z.size - 1), [-1.0]]),
                           method="SLSQP", bounds=bounds,
                           constraints=[{"type": "ineq", "fun": cons_fun, "jac": cons_jac}],
                           options={"maxiter": max_iterations, "ftol": 1e-9}, callback=callback)
        total_it += int(getattr(res, "nit", 0) or 0)
        info["rounds"] = rnd + 1
        z = state["best"] if state["best"] is not None else res.x
        xz = np.clip(z[:-1], lb[:-1], ub_x)
        Jz, _ = sub.evaluate(xz, False)
        if float(Jz.min()) > best_min:
            best_x, best_min = xz.copy(), float(Jz.min())
        x = best_x
        info["status"] = "stalled" if state["stalled"] else str(res.message)
        if best_min > stop_abs or (deadline is not None and time.perf_counter() > deadline):
            break
        if best_min - min_round_start < 0.05 * (stop_abs - float(J0.min())):
            info["status"] = "stalled"
            break   # a whole round without progress: let the caller grow the group
        # otherwise (progress, but stalled on the move limits) re-centre and go on
        if aggregate and res.status not in (0, 9, 99):
            P = max(float(ks_penalty[0]), 0.5 * P)   # adaptive P: a failed line search -> smoother KS
    info.update(iterations=total_it, min_after=best_min, success=best_min > stop_abs,
                seconds=time.perf_counter() - t0)
    return sub.set_x(best_x), info


# ----------------------------------------------------------------------------------
# divide and conquer (Lemma 4)
# ----------------------------------------------------------------------------------
def _separable_groups(level: _Level, bad_elements: np.ndarray, radius: int) -> list:
    """Groups of (grown) invalid elements with pairwise disjoint free control points.

    Two elements are not separable when they share a free control point (paper 2,
    Definition 3 / Lemma 4: ``|i1-i2| <= p, |j1-j2| <= q, |k1-k2| <= r`` for a shared
    control point).  Returns a list of arrays of free control point indices.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    m = level.model
    n_el = m.n_el
    mask = np.zeros(n_el, dtype=bool)
    mask.ravel()[bad_elements] = True
    if radius > 0:
        from scipy.ndimage import binary_dilation

        mask = binary_dilation(mask, structure=np.ones((3, 3, 3), dtype=bool), iterations=radius)
    els = np.flatnonzero(mask.ravel())
    loc = level.loc[els]                                        # (ne, L)
    isfree = level.free[loc]
    rows = np.repeat(np.arange(els.size), loc.shape[1])[isfree.ravel()]
    cols = loc.ravel()[isfree.ravel()]
    if cols.size == 0:
        return []
    A = sp.csr_array((np.ones(cols.size), (rows, cols)), shape=(els.size, level.free.size))
    adj = (A @ A.T) > 0
    n_comp, lab = connected_components(adj, directed=False)
    groups = []
    for c in range(n_comp):
        e = np.flatnonzero(lab == c)
        cps = np.unique(A[e].indices) if hasattr(A[e], "indices") else np.unique(A[e].tocsr().indices)
        if cps.size:
            groups.append(cps)
    groups.sort(key=lambda g: g.size)
    return groups


def _solve_level(level: _Level, cp: np.ndarray, *, divide: bool, aggregate: bool, opts: dict,
                 stop_abs: float, name: str, bar=None, max_rounds: int | None = None):
    """Make one level valid; returns (cp (n, 3), list of sub-problem infos)."""
    infos = []
    m = level.model
    cp = cp.reshape(-1, 3).copy()
    deadline = opts["deadline"]
    if not divide:
        J = m.coefficients(cp).reshape(m.n_elements, -1)
        if level.classify(J)[0].any():
            sub = _SubProblem(level, cp, np.flatnonzero(level.free))
            cp, info = _solve_subproblem(sub, aggregate=aggregate, stop_abs=stop_abs, deadline=deadline, **_solver_opts(opts))
            info.update(level=name, group=0, radius=0)
            infos.append(info)
            if bar is not None:
                bar.update(1)
        return cp, infos
    prev_free = None
    prev_min = -np.inf
    for radius in range(opts["max_rounds"] if max_rounds is None else max_rounds):
        J = m.coefficients(cp).reshape(m.n_elements, -1)
        bad = np.flatnonzero(level.classify(J)[0])
        if bad.size == 0:
            break
        cur_min = float(np.where(level.edge, np.inf, J).min())
        groups = _separable_groups(level, bad, radius)
        union = np.unique(np.concatenate(groups)) if groups else np.zeros(0, dtype=np.int64)
        if prev_free is not None and (cur_min <= prev_min + 1e-3 * abs(prev_min)) and \
                np.array_equal(union, prev_free):
            break   # growing the groups changes nothing any more
        prev_free, prev_min = union, cur_min
        for gi, free_idx in enumerate(groups):
            if deadline is not None and time.perf_counter() > deadline:
                break
            sub = _SubProblem(level, cp, free_idx)
            cp, info = _solve_subproblem(sub, aggregate=aggregate, stop_abs=stop_abs, deadline=deadline, **_solver_opts(opts))
            info.update(level=name, group=gi, radius=radius)
            infos.append(info)
            if bar is not None:
                bar.update(1)
        if deadline is not None and time.perf_counter() > deadline:
            break
    return cp, infos


def _solver_opts(opts: dict) -> dict:
    return {k: opts[k] for k in ("gamma", "block_size", "ks_penalty", "max_iterations", "memory_limit")}


# ----------------------------------------------------------------------------------
# hierarchy (§3.2.4)
# ----------------------------------------------------------------------------------
def _coarsen_knots(t: np.ndarray, p: int):
    """Every other interior break removed (multiplicities kept), or None if < 4 elements."""
    t = np.asarray(t, dtype=np.float64)
    a, b = t[p], t[t.size - p - 1]
    inner = t[p + 1: t.size - p - 1]
    vals, counts = np.unique(inner, return_counts=True)
    if vals.size + 1 < 4:
        return None
    keep = np.arange(vals.size) % 2 == 1
    return np.concatenate([np.full(p + 1, a), np.repeat(vals[keep], counts[keep]), np.full(p + 1, b)])


def _refinement_matrix(tc: np.ndarray, tf: np.ndarray, p: int) -> np.ndarray:
    """(n_f, n_c) knot-insertion matrix from knots ``tc`` to the finer ``tf`` (A5.1)."""
    from ..spline import insert_knot_1d

    nc = tc.size - p - 1
    U, Q = np.asarray(tc, dtype=np.float64), np.eye(nc)
    fv, fc = np.unique(tf, return_counts=True)
    for v, c in zip(fv, fc):
        have = int(np.count_nonzero(U == v))
        if c > have:
            U, Q = insert_knot_1d(U, p, Q, float(v), int(c - have))
    return Q


def _projection_matrix(tf: np.ndarray, tc: np.ndarray, p: int) -> np.ndarray:
    """(n_c, n_f) L2 projection onto the coarse space that keeps both end points.

    Minimises ``int (sum_i c_i N^c_i - sum_j f_j N^f_j)^2`` with ``c_0 = f_0`` and
    ``c_end = f_end`` (paper 2, Eq. 15, per direction; exact Gauss quadrature per span).
    """
    from ..spline import design_matrix

    brk = np.unique(tf)
    xg, wg = np.polynomial.legendre.leggauss(p + 1)
    a, b = brk[:-1, None], brk[1:, None]
    x = (0.5 * (b - a) * xg[None, :] + 0.5 * (a + b)).ravel()
    w = (0.5 * (b - a) * wg[None, :]).ravel()
    Nf = design_matrix(tf, p, x).toarray()
    Nc = design_matrix(tc, p, x).toarray()
    Mcc = Nc.T @ (w[:, None] * Nc)
    Mcf = Nc.T @ (w[:, None] * Nf)
    nc, nf = Nc.shape[1], Nf.shape[1]
    Pm = np.zeros((nc, nf))
    Pm[0, 0] = 1.0
    Pm[-1, -1] = 1.0
    inner = np.arange(1, nc - 1)
    rhs = Mcf[inner] - Mcc[np.ix_(inner, [0, nc - 1])] @ Pm[[0, nc - 1]]
    Pm[inner] = np.linalg.solve(Mcc[np.ix_(inner, inner)], rhs)
    return Pm


def _apply_tensor(mats, cp: np.ndarray) -> np.ndarray:
    out = cp
    for d, A in enumerate(mats):
        out = np.moveaxis(np.tensordot(A, out, axes=(1, d)), 0, d)
    return out


def _hierarchy(knots, degrees, n_levels):
    """Knot vectors of the levels, finest first; stops when nothing can be coarsened."""
    levels = [tuple(knots)]
    while len(levels) < n_levels:
        prev = levels[-1]
        nxt = []
        changed = False
        for t, p in zip(prev, degrees):
            c = _coarsen_knots(t, p)
            if c is None:
                nxt.append(t)
            else:
                nxt.append(c)
                changed = True
        if not changed:
            break
        levels.append(tuple(nxt))
    return levels


# ----------------------------------------------------------------------------------
# public
# ----------------------------------------------------------------------------------
def make_valid(volume, *, techniques=("D", "C", "H"), gamma: float = 6.0, seed: int = 0, quiet: bool = True,
               margin: float = 1e-6, block_size: int = 300, ks_penalty=(5.0, 25.0), levels: int | None = None,
               max_iterations: int = 200, max_rounds: int = 4, time_limit: float | None = None,
               memory_limit: float = 2e9) -> ValidityResult:
    """Move the interior control points until every det J coefficient is positive.

    Paper 2, §3: maximise ``beta`` subject to ``beta - J_i <= 0`` (Eq. 5) over the interior
    control points, bounded by the bounding box of the boundary control net.

    Parameters
    ----------
    volume : Volume, control points (nu, nv, nw, 3), each n >= 3
    techniques : combination of "D" (divide and conquer, Lemma 4), "C" (KS block
        aggregation, Eq. 13-14) and "H" (hierarchical, §3.2.4); "O" or () = plain Eq. 5.
        A string like "D,C,H" or "DCH" is accepted.
    gamma : float, coefficients scaled so the minimum is ``-gamma`` before each solve (§6)
    seed : int, for reproducibility (the method itself is deterministic)
    quiet : bool, no progress bar
    margin : float, success when every interior-influenced coefficient exceeds
        ``margin * J_ref`` (``J_ref`` = volume of the solid per unit parameter volume)
    block_size : int, KS block size ``M/L`` (the paper uses 300 to 1000)
    ks_penalty : (P_min, P_max), KS parameter range: each solve starts at P_max (the
        tightest bound of the block minimum) and halves P, down to P_min, after an SLSQP
        failure (line search / singular step)
    levels : int, number of hierarchy levels for "H" (default: 2, or 3 for large volumes)
    max_iterations : int, SLSQP iterations per solve
    max_rounds : int, divide-and-conquer rounds (each grows unsolved groups by one layer)
    time_limit : float seconds, optional; stop (success=False) when exceeded
    memory_limit : float bytes, dense problems beyond this are refused (success=False)

    Returns
    -------
    ValidityResult; non-convergence gives ``success=False`` and a ConvergenceWarning.
    """
    from .._progress import progress

    t_start = time.perf_counter()
    tech = _parse_techniques(techniques)
    if not np.isfinite(gamma) or gamma <= 0:
        raise InputError(f"gamma must be a positive number (the paper uses 6), got {gamma!r}")
    if not (0 <= margin < 1):
        raise InputError(f"margin must lie in [0, 1) (relative to the volume scale), got {margin!r}")
    if int(block_size) < 1:
        raise InputError(f"block_size must be >= 1 (the paper uses 300-1000), got {block_size!r}")
    P0, P1 = (float(v) for v in ks_penalty)
    if not (0 < P0 <= P1):
        raise InputError(f"ks_penalty must be (P_min, P_max) with 0 < P_min <= P_max, got {ks_penalty!r}")
    knots, degrees, cp_in = _volume_data(volume)
    if min(cp_in.shape[:3]) < 3:
        raise InputError(
            f"the volume has control net {cp_in.shape[:3]}: it needs >= 3 control points in every direction "
            "to have interior control points to move; refine it (volume.refine) first")
    np.random.default_rng(seed)  # the algorithm is deterministic; seed kept for the API
    divide, aggregate, hier = "D" in tech, "C" in tech, "H" in tech
    model = _model(knots, degrees)
    J_in = model.coefficients(cp_in).reshape(model.n_elements, -1)
    j_ref = _reference_jacobian(model, J_in)
    margin_abs = margin * j_ref
    stop_abs = 2.0 * margin_abs
    fine = _Level(model, cp_in, j_ref, margin_abs)
    before = fine.summary(J_in)
    opts = {"gamma": float(gamma), "block_size": int(block_size), "ks_penalty": (P0, P1),
            "max_iterations": int(max_iterations), "memory_limit": float(memory_limit),
            "max_rounds": int(max_rounds),
            "deadline": None if time_limit is None else t_start + float(time_limit)}
    infos: list = []
    cp = cp_in.reshape(-1, 3).copy()
    if before["n_fixable"] > 0 and before["n_edge_bad"] == 0:
        with progress(None, desc="make_valid", quiet=quiet, unit="sub-problem") as bar:
            if hier:
                n_levels = levels if levels is not None else (3 if model.n_elements >= 2000 else 2)
                cp, hinfos = _solve_hierarchical(knots, degrees, cp_in, fine, int(n_levels), divide, aggregate,
                                                 opts, margin, bar)
                infos.extend(hinfos)
            cp, linfos = _solve_level(fine, cp, divide=divide, aggregate=aggregate, opts=opts,
                                      stop_abs=stop_abs, name="fine", bar=bar)
            infos.extend(linfos)
    J = model.coefficients(cp).reshape(model.n_elements, -1)
    after = fine.summary(J)
    out_volume = volume if not infos else volume.with_control_points(cp.reshape(cp_in.shape))
    success = after["n_invalid"] == 0
    edge_neg = after["n_edge_bad"] > 0
    seconds = time.perf_counter() - t_start
    if before["n_invalid"] == 0:
        msg = "already valid: every det J coefficient is positive"
    elif before["n_edge_bad"] > 0 and not infos:
        msg = (f"cannot be made valid: det J is negative on {before['n_edge_bad']} element(s) along the volume's "
               f"edges (edge coefficients down to {before['min_edge']:.4g}, not certified by subdivision); "
               "those coefficients depend on the boundary surfaces only (neighbouring faces meet at a reflex "
               "angle or are oriented against each other there), so moving interior control points cannot "
               "help - fix or re-fit those faces")
        warnings.warn(msg, ConvergenceWarning, stacklevel=2)
    elif success:
        msg = (f"valid: {before['n_invalid']} invalid Bezier element(s) repaired in {len(infos)} sub-problem(s); "
               f"min interior coefficient {after['min_interior']:.4g} > margin {margin_abs:.3g}")
        if after["min_edge"] < 0:
            msg += (f"; edge coefficients (fixed by the boundary) down to {after['min_edge']:.3g}, "
                    f"det J >= {after['certified_min']:.3g} certified by subdivision")
    else:
        reasons = []
        if edge_neg:
            reasons.append(f"det J is negative on {after['n_edge_bad']} element(s) along the volume's edges (edge "
                           f"coefficients down to {after['min_edge']:.4g}, not certified by subdivision); they "
                           "depend on the boundary surfaces only (neighbouring faces meet at a reflex angle or "
                           "are parametrised against each other there) - fix or re-fit those faces")
        mem = [i["status"] for i in infos if str(i.get("status", "")).startswith("memory")]
        if mem:
            reasons.append(mem[0])
        if opts["deadline"] is not None and time.perf_counter() > opts["deadline"]:
            reasons.append(f"time limit of {time_limit} s reached")
        if not reasons:
            reasons.append("SLSQP could not raise the minimal coefficient above the margin "
                           f"(min interior coefficient {after['min_interior']:.4g})")
        msg = (f"not valid: {after['n_invalid']} of {before['n_invalid']} invalid Bezier element(s) remain; "
               + "; ".join(reasons))
        warnings.warn(msg, ConvergenceWarning, stacklevel=2)
    return ValidityResult(
        volume=out_volume, success=bool(success), min_coefficient=after["min"],
        n_invalid_before=before["n_invalid"], n_invalid_after=after["n_invalid"], seconds=seconds,
        iterations=int(sum(i.get("iterations", 0) for i in infos)), message=msg, techniques=tech,
        min_interior_coefficient=after["min_interior"], min_edge_coefficient=after["min_edge"],
        certified_min=after["certified_min"], margin=margin_abs, subproblems=tuple(infos))


def _solve_hierarchical(knots, degrees, cp_fine, fine: _Level, n_levels, divide, aggregate, opts, margin, bar):
    """Coarse-to-fine (§3.2.4); returns the starting control net for the fine level."""
    kv = _hierarchy(knots, degrees, n_levels)
    infos = []
    if len(kv) < 2:
        return cp_fine.reshape(-1, 3).copy(), infos
    # projections of the finest net onto every coarser level (faces: Eq. 15)
    nets = [cp_fine]
    for lv in range(1, len(kv)):
        mats = [_projection_matrix(tf, tc, p) for tf, tc, p in zip(kv[lv - 1], kv[lv], degrees)]
        nets.append(_apply_tensor(mats, nets[-1]))
    cp = nets[-1]
    for lv in range(len(kv) - 1, 0, -1):
        m = _model(kv[lv], degrees)
        J = m.coefficients(cp).reshape(m.n_elements, -1)
        level = _Level(m, cp, fine.j_ref, fine.margin_abs)
        cp_opt, li = _solve_level(level, cp, divide=divide, aggregate=aggregate, opts=opts,
                                  stop_abs=2.0 * fine.margin_abs, name=f"coarse{lv}", bar=bar,
                                  max_rounds=min(2, opts["max_rounds"]))
        infos.extend(li)
        cp_opt = cp_opt.reshape(m.n_control + (3,))
        # refine to the next finer level, boundary replaced by that level's own boundary
        mats = [_refinement_matrix(tc, tf, p) for tc, tf, p in zip(kv[lv], kv[lv - 1], degrees)]
        ref = _apply_tensor(mats, cp_opt)
        target = nets[lv - 1]
        cand = target.copy()
        cand[1:-1, 1:-1, 1:-1] = ref[1:-1, 1:-1, 1:-1]
        mf = _model(kv[lv - 1], degrees)
        lvl_f = _Level(mf, target, fine.j_ref, fine.margin_abs)
        s_cand = lvl_f.summary(mf.coefficients(cand).reshape(mf.n_elements, -1))
        s_orig = lvl_f.summary(mf.coefficients(target).reshape(mf.n_elements, -1))
        better = (s_cand["n_invalid"], -s_cand["min_interior"]) < (s_orig["n_invalid"], -s_orig["min_interior"])
        infos.append({"level": f"refine{lv}", "n_invalid_refined": s_cand["n_invalid"],
                      "n_invalid_initial": s_orig["n_invalid"], "used_refined": bool(better)})
        cp = cand if better else target
        del J
    return cp.reshape(-1, 3), infos
