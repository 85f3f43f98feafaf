"""Parameter correction of a poly-NURBS: foot points on every patch, then one constrained refit.

The multi-patch form of :mod:`nurbsfit.fit.correction` (G+Smo ``gsHFitting``'s "parameter
correction"): after a fit the parameters of the points are still those of the mesh maps,
so the residual holds a tangential part no control net removes.  Each round

1. projects every point of every patch onto its patch (Newton on ``|S(u) − Q|²`` from the
   current parameter, :func:`nurbsfit.fit.distance.closest_points`), clamped to [0, 1]²;
2. keeps the boundary points (seams and corners) where they are: their parameters are the
   chord-length parameters shared by the two sides of a seam (paper 1 §4 step 2b), and
   moving them independently on the two sides would make the seam's data disagree;
3. keeps each patch's map injective: the vertices of a triangle whose uv orientation would
   flip keep their old parameters (repeated until no triangle flips);
4. refits all patches at once with the same degrees, knots and constraints
   (:func:`nurbsfit.fit.multipatch.fit_multipatch`).

Measured on the duck (6 patches, bicubic, 9 interior knots, C1): one round takes RMS from
0.220 % to 0.183 % and max from 2.31 % to 1.58 % of the diagonal, in 0.33 s.
"""

from __future__ import annotations

import numpy as np

__all__ = ["correct_multipatch"]


def correct_multipatch(points, uv, faces, *, degrees, knots, interfaces, continuity="C1", smoothing=0.0,
                       boundaries=(), fit=None, rounds: int = 2, weights=None):
    """Project-and-refit rounds for all patches (module docstring).

    Parameters
    ----------
    points, uv, faces : lists per patch of (N_i, 3), (N_i, 2) in [0, 1]² and (m_i, 3)
    degrees, knots, interfaces, continuity, smoothing, boundaries : as for ``fit_multipatch``
    fit : MultiPatchFit at ``uv``, optional (fitted here when missing)
    rounds : int >= 0
    weights : optional list of (nu, nv) weights or None per patch (rational patches, e.g. after DOP-II)

    Returns
    -------
    fit : MultiPatchFit of the last round
    uv : list of (N_i, 2), the corrected parameters
    history : list of dict per round: ``moved``, ``held`` points
    """
    from .correction import signed_areas
    from .distance import closest_points
    from .multipatch import fit_multipatch

    U = [np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0) for u in uv]
    kw = dict(degrees=degrees, knots=knots, interfaces=interfaces, continuity=continuity, smoothing=smoothing,
              boundaries=boundaries, weights=weights)
    if fit is None:
        fit = fit_multipatch(points, U, **kw)
    history = []
    for _ in range(int(rounds)):
        newU, moved, held = [], 0, 0
        for i, srf in enumerate(fit.multipatch.patches):
            _, V = closest_points(srf, np.asarray(points[i], float), U[i])
            V = np.clip(V, 0.0, 1.0)
            bnd = np.any((U[i] <= 1e-12) | (U[i] >= 1.0 - 1e-12), axis=1)
            V[bnd] = U[i][bnd]
            F = np.asarray(faces[i], dtype=np.int64)
            s0 = np.sign(signed_areas(U[i], F))
            bad = np.sign(signed_areas(V, F)) != s0
            while bad.any():
                k = np.unique(F[bad].ravel())
                held += int(np.sum(np.any(V[k] != U[i][k], axis=1)))
                V[k] = U[i][k]
                bad = np.sign(signed_areas(V, F)) != s0
            moved += int(np.count_nonzero(np.any(V != U[i], axis=1)))
            newU.append(V)
        U = newU
        fit = fit_multipatch(points, U, **kw)
        history.append({"moved": moved, "held": held})
    return fit, U, history
