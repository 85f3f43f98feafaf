"""Numba kernels of the poly-NURBS stages (imported lazily by their callers, ``cache=True``).

:func:`nearest_on_faces`: the nearest point on a triangle mesh of every query point among the triangles
around its ``k`` nearest vertices, the loop of :class:`nurbsfit.fit.multipatch_twosided._MeshQuery` without
its temporaries.  The vectorised NumPy form built every (sample, candidate triangle) pair as rows of
(n k valence, 3) arrays, about 36 candidates a sample, and was most of the two-sided fit's time (2.2 s per
20k samples on the loaded machine); the same candidates in the same order and the same region tests
(Ericson §5.1.5) one pair at a time give the same points (the first of equal distances kept, as the
stable sort did).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    # the precedence of the vectorised form: vertices A, B, C, then edges ab, ac, bc, then the face
    if d1 <= 0 and d2 <= 0:
        return ax, ay, az
    if d3 >= 0 and d4 <= d3:
        return bx, by, bz
    if d6 >= 0 and d5 <= d6:
        return cx, cy, cz
    if vc <= 0 and d1 >= 0 and d3 <= 0:
        t = d1 / (d1 - d3) if d1 - d3 != 0 else 0.0
        return ax + abx * t, ay + aby * t, az + abz * t
    if vb <= 0 and d2 >= 0 and d6 <= 0:
        t = d2 / (d2 - d6) if d2 - d6 != 0 else 0.0
        return ax + acx * t, ay + acy * t, az + acz * t
    if va <= 0 and (d4 - d3) >= 0 and (d5 - d6) >= 0:
        den = (d4 - d3) + (d5 - d6)
        t = (d4 - d3) / den if den != 0 else 0.0
        return bx + (cx - bx) * t, by + (cy - by) * t, bz + (cz - bz) * t
    den = va + vb + vc
    v = vb / den if den != 0 else 0.0
    w = vc / den if den != 0 else 0.0
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@njit(cache=True)
def nearest_on_faces(Q, X, F, kv, start, vf, dist, near):
    """For every row of ``Q``: the nearest point on the triangles incident to its vertices ``kv[i]`` (faces of
    vertex v: ``vf[start[v]:start[v + 1]]``); ``dist`` (n,) and ``near`` (n, 3) are written."""
    for i in range(Q.shape[0]):
        px, py, pz = Q[i, 0], Q[i, 1], Q[i, 2]
        best = np.inf
        nx = ny = nz = 0.0
        for a in range(kv.shape[1]):
            v = kv[i, a]
            for s in range(start[v], start[v + 1]):
                f = vf[s]
                i0, i1, i2 = F[f, 0], F[f, 1], F[f, 2]
                x, y, z = _closest_on_triangle(px, py, pz, X[i0, 0], X[i0, 1], X[i0, 2], X[i1, 0], X[i1, 1],
                                               X[i1, 2], X[i2, 0], X[i2, 1], X[i2, 2])
                d2 = (x - px) * (x - px) + (y - py) * (y - py) + (z - pz) * (z - pz)
                if d2 < best:
                    best = d2
                    nx, ny, nz = x, y, z
        dist[i] = math.sqrt(best)
        near[i, 0] = nx
        near[i, 1] = ny
        near[i, 2] = nz
