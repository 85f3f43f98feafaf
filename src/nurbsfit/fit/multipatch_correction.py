"""Parameter correction of a poly-NURBS: foot points on every patch, then one constrained refit.

The multi-patch form of :mod:`nurbsfit.fit.correction` (G+Smo ``gsHFitting``'s "parameter
correction"): after a fit the parameters of the points are still those of the mesh maps,
so the residual holds a tangential part no control net removes.  Each round

1. projects every point of every patch onto its patch (Newton on ``|S(u) − Q|²`` from the
   current parameter, :func:`nurbsfit.fit.distance.closest_points`), clamped to [0, 1]²;
2. keeps the corners where they are and lets the other boundary points (seams, free rims) slide
   only along their side (``slide_boundary``, default): the parameter across the side stays 0 or 1
   and the one along it is the foot point on the boundary curve (1-D Newton from the current
   value, :func:`_slide_along_sides`).  The two sides of a seam share that curve (the same
   control row and knots: the seam is exact), so the same point projected from the same start
   lands on the same curve point on both sides and the seam's data stay consistent; the
   chord-length parameters of the seam (paper 1 §4 step 2b) are only the start.  Without the
   slide the seam points keep their chord-length parameters and pull the surface tangentially
   (the tooth's and the torus rim's largest distances lie on seams and free rims);
3. keeps each patch's map injective: the vertices of a triangle whose uv orientation would
   flip keep their old parameters (repeated until no triangle flips).  ``keep_injective=False``
   lets every point take its foot point instead (the fit needs one parameter per point, not an
   injective map).  Where a map squeezes a protrusion into a tiny part of the square the guard
   holds every point there (penguin patch 7: 9 % of its surface in 0.4 % of the square; its worst
   points did not move at all) and without it they leave that part.  Measured (default run, % of
   the diagonal; fit points to the poly-NURBS RMS / max, and the surface to the mesh max; guard ->
   no guard): penguin 0.223 / 2.10, 3.21 -> 0.140 / 1.71, 4.07; mushroom 0.305 / 1.93, 1.63 ->
   0.300 / 1.88, 1.79; duck 0.100 / 1.05, 1.13 -> 0.096 / 1.05, 1.16; tooth 0.329 / 1.34, 1.25 ->
   0.325 / 1.35, 1.26.  The points gain, but the part of the square they leave is then held by the
   smoothing alone and the surface there moves away from the mesh (the penguin's bulge 3.2 -> 4.1 %),
   so the guard stays the default; the cure is a split of the squeezed patch (the segmentation's
   inset, which the penguin's patch 7 cannot take: a corner where six patches meet, one triangle each);
4. refits all patches at once with the same degrees, knots and constraints
   (:func:`nurbsfit.fit.multipatch.fit_multipatch`).

Measured on the duck (6 patches, bicubic, 9 interior knots, C1): one round takes RMS from
0.220 % to 0.183 % and max from 2.31 % to 1.58 % of the diagonal, in 0.33 s.

Rounds: ``tol`` stops after the first round whose refit lowers the RMS residual of all points by less than
``tol`` relative (``rounds`` the cap), the one-patch rule of :func:`nurbsfit.fit.correction.correct_parameters`.
Like the one-patch correction it converges linearly and slowly: on the tooth (6 patches, 240 control points)
the RMS distance falls 0.491 -> 0.374 % in two rounds, 0.307 % in eight and 0.270 % in 27, where the rule
(tol 1e-3) stops; the closed pipeline's default (:mod:`nurbsfit.pipeline.closed`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["correct_multipatch"]


def correct_multipatch(points, uv, faces, *, degrees, knots, interfaces, continuity="C1", smoothing=0.0,
                       boundaries=(), fit=None, rounds: int = 2, weights=None, slide_boundary: bool = True,
                       keep_injective: bool = True, tol: float | None = None):
    """Project-and-refit rounds for all patches (module docstring).

    Parameters
    ----------
    points, uv, faces : lists per patch of (N_i, 3), (N_i, 2) in [0, 1]² and (m_i, 3)
    degrees, knots, interfaces, continuity, smoothing, boundaries : as for ``fit_multipatch``
    fit : MultiPatchFit at ``uv``, optional (fitted here when missing)
    rounds : int >= 0, the rounds (with ``tol``: at most this many)
    tol : float >= 0 or None: stop after a round whose refit lowered the RMS residual of all points at
        their parameters (``sqrt(f / N)`` of the coupled fit) by less than ``tol`` relative to the fit
        before it (the one-patch rule of :func:`nurbsfit.fit.correction.correct_parameters`); None:
        always ``rounds`` rounds
    weights : optional list of (nu, nv) weights or None per patch (rational patches, e.g. after DOP-II)
    slide_boundary : bool, the boundary points (not the corners) move along their side (module docstring);
        False: all boundary points keep their parameters
    keep_injective : bool, True (default): the points of a triangle whose uv orientation would flip keep
        their old parameters (each patch's map stays injective); False: every point takes its foot point
        (module docstring, step 3)

    Returns
    -------
    fit : MultiPatchFit of the last round
    uv : list of (N_i, 2), the corrected parameters
    history : list of dict per round: ``moved``, ``held`` points, ``rms`` (the RMS residual after its refit,
        in the points' units) and ``rms_before`` (before the round)
    """
    from ..errors import InputError
    from .correction import signed_areas
    from .distance import closest_points
    from .multipatch import fit_multipatch

    U = [np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0) for u in uv]
    kw = dict(degrees=degrees, knots=knots, interfaces=interfaces, continuity=continuity, smoothing=smoothing,
              boundaries=boundaries, weights=weights)
    if tol is not None and not float(tol) >= 0:
        raise InputError(f"tol must be a number >= 0 or None, got {tol!r}", parameter="tol")
    if fit is None:
        fit = fit_multipatch(points, U, **kw)
    n_all = max(1, sum(len(p) for p in points))
    history = []
    for _ in range(int(rounds)):
        newU, moved, held = [], 0, 0
        for i, srf in enumerate(fit.multipatch.patches):
            _, V = closest_points(srf, np.asarray(points[i], float), U[i])
            V = np.clip(V, 0.0, 1.0)
            bnd = np.any((U[i] <= 1e-12) | (U[i] >= 1.0 - 1e-12), axis=1)
            V[bnd] = U[i][bnd]
            if slide_boundary:
                V[bnd] = _slide_along_sides(srf, np.asarray(points[i], float)[bnd], U[i][bnd])
            if keep_injective:
                F = np.asarray(faces[i], dtype=np.int64)
                s0 = np.sign(signed_areas(U[i], F))
                bad = np.flatnonzero(np.sign(signed_areas(V, F)) != s0)
                vf = None
                while bad.size:
                    k = np.unique(F[bad].ravel())
                    held += int(np.sum(np.any(V[k] != U[i][k], axis=1)))
                    V[k] = U[i][k]
                    # only the triangles around the vertices put back can flip now (those flipped before have
                    # all three back; the others are unchanged): the same test as over all triangles, at the
                    # cost of the few (a dense patch's guard took hundreds of passes over all its triangles)
                    if vf is None:
                        vf = _vertex_faces(F, len(V))
                    t = _faces_around(vf, k)
                    bad = t[np.sign(signed_areas(V, F[t])) != s0[t]]
            moved += int(np.count_nonzero(np.any(V != U[i], axis=1)))
            newU.append(V)
        U = newU
        prev = float(np.sqrt(fit.f / n_all))
        fit = fit_multipatch(points, U, **kw)
        cur = float(np.sqrt(fit.f / n_all))
        history.append({"moved": moved, "held": held, "rms_before": prev, "rms": cur})
        if tol is not None and not cur < prev * (1.0 - float(tol)):
            break
    return fit, U, history


def _vertex_faces(F, n):
    """(start (n + 1,), faces) the triangles around every vertex: ``faces[start[a]:start[a + 1]]``."""
    order = np.argsort(F.ravel(), kind="stable")
    start = np.searchsorted(F.ravel()[order], np.arange(n + 1))
    return start, order // 3


def _faces_around(vf, k):
    """Sorted unique ids of the triangles around the vertices ``k`` (``vf`` from :func:`_vertex_faces`)."""
    start, faces = vf
    a, b = start[k], start[np.asarray(k) + 1]
    lens = b - a
    if not lens.sum():
        return np.zeros(0, np.int64)
    off = np.repeat(a - np.concatenate([[0], np.cumsum(lens)[:-1]]), lens)
    return np.unique(faces[np.arange(int(lens.sum())) + off])


def _slide_along_sides(surface, points, uv, *, iterations: int = 8):
    """Foot points of boundary points on their side's curve: the across parameter kept, Newton along.

    A point with exactly one parameter at 0 or 1 moves along the other one (clamped to [0, 1]);
    corners (both at 0 or 1) stay.  Newton on ``f(t) = (S - Q)·S_t``, ``f' = S_t·S_t + (S - Q)·S_tt``,
    a step only where it lowers the distance.
    """
    from . import _kernels as K
    from .distance import _surface_arrays

    U = np.array(uv, dtype=np.float64)
    if not len(U):
        return U
    on = (U <= 1e-12) | (U >= 1.0 - 1e-12)
    along = np.where(on[:, 0] & ~on[:, 1], 1, np.where(on[:, 1] & ~on[:, 0], 0, -1))
    idx = np.flatnonzero(along >= 0)
    if not idx.size:
        return U
    tu, p, tv, q, Pw = _surface_arrays(surface)
    Q = np.asarray(points, float)[idx]
    a = along[idx]

    def ev(W):
        out = np.zeros((len(W), 3, 3, 3))
        K.evaluate_surface_ders(tu, p, tv, q, Pw, np.ascontiguousarray(W[:, 0]), np.ascontiguousarray(W[:, 1]),
                                2, out)
        S = out[:, 0, 0]
        St = np.where((a == 0)[:, None], out[:, 1, 0], out[:, 0, 1])
        Stt = np.where((a == 0)[:, None], out[:, 2, 0], out[:, 0, 2])
        return S, St, Stt

    W = U[idx].copy()
    rows = np.arange(len(idx))
    for _ in range(int(iterations)):
        S, St, Stt = ev(W)
        r = S - Q
        f = np.einsum("ij,ij->i", r, St)
        fp = np.einsum("ij,ij->i", St, St) + np.einsum("ij,ij->i", r, Stt)
        fp = np.where(fp > 1e-14, fp, np.einsum("ij,ij->i", St, St) + 1e-14)
        Wn = W.copy()
        Wn[rows, a] = np.clip(W[rows, a] - f / fp, 0.0, 1.0)
        Sn = ev(Wn)[0]
        better = np.linalg.norm(Sn - Q, axis=1) < np.linalg.norm(r, axis=1)
        W[better] = Wn[better]
        if not better.any():
            break
    U[idx] = W
    return U
